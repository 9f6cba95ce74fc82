#!/usr/bin/env python3
"""Two checkouts of drumsim timed side by side (before and after a change): for each round and
case, the "before" tree then the "after" tree, each a fresh process of scripts/bench.py's
``bench_case`` run in that tree (its working directory, so that its drumsim is the one imported:
PYTHONPATH alone came after the child's working directory, this script's own tree, on sys.path), on
each ``--threads`` count. The same-round pairs meet the same machine, which is what makes the ratio
mean something on a shared VM.

    python scripts/bench_ab.py BEFORE_TREE AFTER_TREE [--cases n250 disks compound] [--rounds 3]
                               [--steps-scale 1.0] [--threads 1 2] [--windows 1]

BEFORE_TREE, AFTER_TREE: checkouts (e.g. ``git worktree add --detach ../before c7c696a``). Prints
steps/s per round and per case the best, the median and the after/before same-round ratio; with
several thread counts also each tree's threads/1-thread same-round ratio. ``--windows W`` times
each process's steps in W equal windows and takes its fastest (a shared host's bursts of load
only slow a window down; 2026-12-24 on this VM, a case's rate swung by 30–45 % from one process
to the next, and the fastest window of 5 by a few %).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before")
    ap.add_argument("after")
    ap.add_argument("--cases", nargs="+", default=["n250", "disks", "compound"], choices=sorted(bench.CASES))
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps-scale", type=float, default=1.0)
    ap.add_argument("--threads", type=int, nargs="+", default=[1],
                    help="thread counts (more than 1: the parallel path), each timed in every round")
    ap.add_argument("--windows", type=int, default=1,
                    help="time each process's steps in this many windows and take the fastest")
    a = ap.parse_args(argv)
    trees = {"before": str(Path(a.before).resolve()), "after": str(Path(a.after).resolve())}
    res: dict = {}
    for r in range(a.rounds):
        for name in a.cases:
            for t in a.threads:
                for label, tree in trees.items():
                    # the child runs in ``tree``, so that its drumsim is imported (PYTHONPATH alone
                    # comes after the child's working directory on sys.path)
                    os.environ["PYTHONPATH"] = tree
                    out = bench.bench_case(name, t, int(bench.CASES[name]["steps"] * a.steps_scale), tree=tree,
                                           windows=a.windows)
                    rate = out["best_window_steps_per_s"] if a.windows > 1 else out["steps_per_s"]
                    res.setdefault((name, t, label), []).append(rate)
                    print(f"round {r + 1} {name} threads={t} {label}: {rate:.1f} steps/s", flush=True)
    print("| case | threads | before: best, median (steps/s) | after: best, median | after/before (same-round median, "
          "bests) |")
    print("|---|---|---|---|---|")
    for name in a.cases:
        for t in a.threads:
            b, f = res[(name, t, "before")], res[(name, t, "after")]
            same = statistics.median(x / y for x, y in zip(f, b))
            print(f"| {name} | {t} | {max(b):,.0f}, {statistics.median(b):,.0f} | {max(f):,.0f}, "
                  f"{statistics.median(f):,.0f} | {same:.3f}, {max(f) / max(b):.3f} |")
    if len(a.threads) > 1 and 1 in a.threads:
        print("| case | threads | before: threads/1 thread (same-round median) | after |")
        print("|---|---|---|---|")
        for name in a.cases:
            for t in a.threads:
                if t == 1:
                    continue
                ratios = {label: statistics.median(x / y for x, y in zip(res[(name, t, label)], res[(name, 1, label)]))
                          for label in trees}
                print(f"| {name} | {t} | {ratios['before']:.2f} | {ratios['after']:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

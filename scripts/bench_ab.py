#!/usr/bin/env python3
"""Two checkouts of drumsim timed side by side (before and after a change): for each round and
case, the "before" tree then the "after" tree, each a fresh process of scripts/bench.py's
``bench_case`` with that tree first on PYTHONPATH, on one thread. The same-round pairs meet the
same machine, which is what makes the ratio mean something on a shared VM.

    python scripts/bench_ab.py BEFORE_TREE AFTER_TREE [--cases n250 disks compound] [--rounds 3]
                               [--steps-scale 1.0]

BEFORE_TREE, AFTER_TREE: checkouts (e.g. ``git worktree add --detach ../before c7c696a``). Prints
steps/s per round and per case the best, the median and the after/before ratio of the medians.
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
    a = ap.parse_args(argv)
    trees = {"before": str(Path(a.before).resolve()), "after": str(Path(a.after).resolve())}
    res: dict = {}
    for r in range(a.rounds):
        for name in a.cases:
            for label, tree in trees.items():
                os.environ["PYTHONPATH"] = tree
                out = bench.bench_case(name, 1, int(bench.CASES[name]["steps"] * a.steps_scale))
                res.setdefault((name, label), []).append(out["steps_per_s"])
                print(f"round {r + 1} {name} {label}: {out['steps_per_s']:.1f} steps/s", flush=True)
    print("| case | before: best, median (steps/s) | after: best, median | after/before (medians, bests) |")
    print("|---|---|---|---|")
    for name in a.cases:
        b, f = res[(name, "before")], res[(name, "after")]
        print(f"| {name} | {max(b):,.0f}, {statistics.median(b):,.0f} | {max(f):,.0f}, {statistics.median(f):,.0f} | "
              f"{statistics.median(f) / statistics.median(b):.3f}, {max(f) / max(b):.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""The δt margin at the default grains (issue 22 item 1, docs/STABILITY.md §6): a table per
time.dt_safety from the finished points of one or more sweeps (dt-margin, dt-margin-long,
dt-margin-n500, dt-margin-n2000, and the 0.6 baselines transition-wall and transition-n500).

Each point's dt_safety and every other key are read from its own config.toml (a baseline sweep that
did not vary dt_safety counts at its default); ``--where KEY=VALUE`` keeps the points whose config
has that value (e.g. ``drum.wall_per_link=2``). Per dt_safety, mean ± standard error over the points
(seeds): the resolved δt; how many finished (exit 0: no blow-up) of how many ran (a point with
failed-state.h5 counts as failed, one stopped by a signal or still running as neither); θ_c (Eq. 23
fit over both branches); σ_excess over 0.5 s blocks at each Ω of ``--omegas`` (the mean of the
branches' stages at that Ω); the largest overlap depth over the run (``overlap_max``, of the grain
size) and the grains' link compression at the run's last state (mean and maximum,
``Simulation.link_strain``).

    python scripts/dt_margin_study.py --sweep results/sweeps/dt-margin-long \
        --sweep results/sweeps/transition-wall --where drum.wall_per_link=2 --omegas 0.3 0.7 1.3

CGS units; angles in degrees.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drumsim.analysis.transition import mean_sem  # noqa: E402


def fmt(ms, scale=1.0, digits=2) -> str:
    m, s = ms[0], ms[1]
    if m is None or not math.isfinite(m):
        return "–"
    m *= scale
    return f"{m:.{digits}f} ± {s * scale:.{digits}f}" if math.isfinite(s) else f"{m:.{digits}f}"


def _value(cfg: dict, dotted: str):
    sec, key = dotted.split(".", 1)
    return cfg.get(sec, {}).get(key)


def _matches(cfg: dict, where: list[str]) -> bool:
    for w in where:
        key, val = w.split("=", 1)
        have = _value(cfg, key)
        try:
            if float(have) != float(val):
                return False
        except (TypeError, ValueError):
            if str(have) != val:
                return False
    return True


def point_record(pdir: Path, omegas: list[float]) -> dict:
    """What the table needs of one point directory (its summary, its last state)."""
    from drumsim.simulation import Simulation

    sj = pdir / "analysis" / "summary.json"
    rec = {"done": sj.is_file() and not (pdir / "failed-state.h5").exists(),
           "failed": (pdir / "failed-state.h5").exists()}
    if not rec["done"]:
        return rec
    s = json.loads(sj.read_text())
    rec["theta_c"] = s.get("theta_c_deg")
    rec["overlap_max"] = s.get("overlap_max")
    for w in omegas:
        vals = [st.get("sigma_flow_excess") for st in s.get("stages", []) if abs(st["omega"] - w) < 1e-6]
        vals = [v for v in vals if v is not None and math.isfinite(v)]
        rec[f"sigma_{w:g}"] = sum(vals) / len(vals) if vals else None
    sim = Simulation.from_run(pdir, threads=1)
    rec["dt"] = sim.dt
    bs = sim.link_strain()
    rec["mean_c"], rec["max_c"] = bs.mean_compression, bs.max_compression
    return rec


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", type=Path, action="append",
                    help="a sweep directory (repeatable; default results/sweeps/dt-margin)")
    ap.add_argument("--where", action="append", default=[], help="KEY=VALUE a point's config must have")
    ap.add_argument("--omegas", type=float, nargs="+", default=[1.3], help="Ω (1/s) of the σ_excess columns")
    a = ap.parse_args(argv)
    sweeps = a.sweep or [ROOT / "results" / "sweeps" / "dt-margin"]
    rows: dict[float, list] = {}
    for sweep in sweeps:
        for pj in sorted(sweep.glob("points/*/point.json")):
            pdir = pj.parent
            cfg_path = pdir / "config.toml"
            if not cfg_path.is_file():
                continue
            cfg = tomllib.loads(cfg_path.read_text())
            if not _matches(cfg, a.where):
                continue
            rows.setdefault(float(_value(cfg, "time.dt_safety")), []).append(point_record(pdir, a.omegas))
    if not rows:
        print(f"no points under {', '.join(map(str, sweeps))}", file=sys.stderr)
        return 2
    sig = [f"σ_excess at Ω = {w:g}" for w in a.omegas]
    head = ["dt_safety", "δt (s)", "runs finished", "θ_c (°)", *sig, "max overlap / size (%)",
            "link compression, mean (%)", "max (%)"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for f, recs in sorted(rows.items()):
        done = [r for r in recs if r["done"]]
        failed = sum(r["failed"] for r in recs)
        stopped = len(recs) - len(done) - failed      # interrupted (exit 75) or still running: no verdict
        dts = sorted({r["dt"] for r in done})
        cells = [f"{f:g}", ", ".join(f"{d:.3g}" for d in dts) or "–",
                 f"{len(done)} of {len(recs)}" + (f" ({failed} failed)" if failed else "")
                 + (f" ({stopped} stopped before the end, no failure)" if stopped else ""),
                 fmt(mean_sem([r["theta_c"] for r in done]))]
        cells += [fmt(mean_sem([r[f"sigma_{w:g}"] for r in done])) for w in a.omegas]
        cells += [fmt(mean_sem([r["overlap_max"] for r in done]), 100),
                  fmt(mean_sem([r["mean_c"] for r in done]), 100), fmt(mean_sem([r["max_c"] for r in done]), 100)]
        print("| " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

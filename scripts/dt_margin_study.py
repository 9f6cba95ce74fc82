#!/usr/bin/env python3
"""The δt margin at the default grains (issue 22 item 1, docs/STABILITY.md §6): a table from the
finished points of configs/sweeps/dt-margin.toml (dt_safety 0.6 … 0.9, three seeds each).

Per dt_safety, mean ± standard error over the seeds: the resolved δt, whether every run finished
(exit 0: no blow-up), θ_c (Eq. 23 fit over both branches), σ_excess over 0.5 s blocks at Ω = 1.3
s⁻¹, the largest overlap depth over the run (``overlap_max``, of the grain size) and the grains'
link compression at the run's last state (mean and maximum, ``Simulation.link_strain``).

    python scripts/dt_margin_study.py [--sweep results/sweeps/dt-margin]

CGS units; angles in degrees.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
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


def main(argv=None) -> int:
    from drumsim.simulation import Simulation

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", type=Path, default=ROOT / "results" / "sweeps" / "dt-margin")
    a = ap.parse_args(argv)
    rows: dict[float, list] = {}
    for pj in sorted(a.sweep.glob("points/*/point.json")):
        pdir = pj.parent
        over = json.loads(pj.read_text())["overrides"]
        sj = pdir / "analysis" / "summary.json"
        rec = {"done": sj.is_file()}
        if sj.is_file():
            s = json.loads(sj.read_text())
            rec["theta_c"] = s.get("theta_c_deg")
            rec["overlap_max"] = s.get("overlap_max")
            top = [st.get("sigma_flow_excess") for st in s.get("stages", []) if abs(st["omega"] - 1.3) < 1e-6]
            rec["sigma13"] = top[0] if top else None
            sim = Simulation.from_run(pdir, threads=1)
            rec["dt"] = sim.dt
            bs = sim.link_strain()
            rec["mean_c"], rec["max_c"] = bs.mean_compression, bs.max_compression
        rows.setdefault(float(over["time.dt_safety"]), []).append(rec)
    if not rows:
        print(f"no points under {a.sweep}", file=sys.stderr)
        return 2
    print("| dt_safety | δt (s) | runs done | θ_c (°) | σ_excess at Ω = 1.3 | max overlap / size (%) | "
          "link compression, mean (%) | max (%) |")
    print("|---|---|---|---|---|---|---|---|")
    for f, recs in sorted(rows.items()):
        done = [r for r in recs if r["done"]]
        dts = sorted({r["dt"] for r in done})
        print(f"| {f:g} | {', '.join(f'{d:.3g}' for d in dts) or '–'} | {len(done)} of {len(recs)} | "
              f"{fmt(mean_sem([r['theta_c'] for r in done]))} | {fmt(mean_sem([r['sigma13'] for r in done]))} | "
              f"{fmt(mean_sem([r['overlap_max'] for r in done]), 100)} | "
              f"{fmt(mean_sem([r['mean_c'] for r in done]), 100)} | {fmt(mean_sem([r['max_c'] for r in done]), 100)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

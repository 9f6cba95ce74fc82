#!/usr/bin/env python3
"""The ablation study of the frictional contact law (issue 20, docs/FIDELITY.md §6).

Two parts:

``--restitution``: the head-on restitution e of two default grains (P = 0.15 cm, 4 g/cm², beams as
configs/paper.toml) meeting face to face at 10 cm/s in free space, for contact.damping values: e =
(relative speed after)/(before), from the grains' centre-of-mass velocities once they are apart.
Gives the γ_n of the study's e ≈ 0.8 and 0.5 by bisection.

Default: tables and figures from the finished points of configs/sweeps/friction-ablation.toml (4 cm
drum, 3 seeds) and friction-large.toml (8 cm drum), each point's analysis/summary.json (written by
``drumsim analyze``, which the sweep runs), aggregated over the seeds as mean ± standard error:

- θ_c (paper Eq. 23 fit over the stages), θ̄ (the stages' mean θ_COM), the θ swing inside a stage
  (the stages' mean std of θ_COM), σ_flow over 0.5 s blocks and its excess over the grain-stream
  floor at each Ω (docs/MODEL.md §10), and the fraction of stages in the continuous regime
  (σ_excess < analysis.sigma_threshold);
- figures docs/figures/fidelity/friction_{theta,sigma,size}.png.

    .venv/bin/python scripts/friction_study.py --restitution
    .venv/bin/python scripts/friction_study.py [--sweeps results/sweeps]

CGS units; angles in degrees.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drumsim.analysis.transition import mean_sem  # noqa: E402

FIG = ROOT / "docs" / "figures" / "fidelity"


# ------------------------------------------------------------------------------------ restitution
def restitution(damping: float, speed: float = 10.0, P: float = 0.15, friction: float = 0.0) -> float:
    """e of a head-on face contact of two grains of side P (cm) at closing speed ``speed`` (cm/s)."""
    from drumsim.simulation import Simulation
    from drumsim.models.common import constants as K

    over = {"grains.n_grains": 2, "grains.size_min": P, "grains.size_max": P, "schedule.settle_time": 0.0,
            "schedule.relax_time": 0.0, "schedule.omega_min": 0.0, "schedule.omega_max": 0.0,
            "schedule.stage_time": 10.0, "drum.diameter": 4.0, "contact.law": "frictional",
            "contact.damping": float(damping), "contact.friction": float(friction),
            "contact.tangential_stiffness": 8.6e5 if friction else 0.0,
            "contact.tangential_damping": 0.0}
    sim = Simulation.from_config(ROOT / "configs" / "paper.toml", overrides=over, threads=1)
    sim.prm[K.P_GY] = 0.0
    pos = sim.state.position.copy()
    ang = sim.state.angle.copy()
    vel = np.zeros_like(pos)
    g = sim.bodies.grain
    for k, (cx, v) in enumerate(((-0.5 * P - 0.01, speed / 2), (0.5 * P + 0.01, -speed / 2))):
        sel = g == k
        c = pos[sel].mean(axis=0)
        pos[sel] += np.array([cx, 0.0]) - c
        ang[sel] = 0.0   # every triangle of a grain carries the grain's angle: the grain unturned
        vel[sel] = (v, 0.0)
    sim.set_state(position=pos, angle=ang, velocity=vel, angular_velocity=np.zeros(sim.n))
    m = sim.bodies.mass

    def com_v(k):
        sel = g == k
        return float(np.sum(m[sel] * sim.state.velocity[sel, 0]) / np.sum(m[sel]))

    touched = False
    for _ in range(4000):
        sim.run(5)
        nc = sim.measure()[0]["n_contacts"]
        touched |= nc > 0
        if touched and nc == 0:
            break
    return (com_v(1) - com_v(0)) / speed


def find_damping(e_target: float) -> float:
    lo, hi = 0.0, 5000.0
    for _ in range(14):
        mid = 0.5 * (lo + hi)
        if restitution(mid) > e_target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


# ------------------------------------------------------------------------------------ the sweeps
CASE_KEYS = ("contact.friction", "contact.damping", "drum.diameter")


def load_points(sweeps: Path) -> list[dict]:
    out = []
    for sj in sorted(sweeps.glob("friction-*/points/*/analysis/summary.json")):
        pdir = sj.parent.parent
        pj = pdir / "point.json"
        if not pj.is_file():
            continue
        point = json.loads(pj.read_text())
        over = point.get("overrides", point)
        out.append({"over": over, "summary": json.loads(sj.read_text()), "dir": pdir})
    return out


def case_of(over: dict) -> tuple:
    return (float(over.get("contact.friction", 0.0)), float(over.get("contact.damping", 0.0)),
            float(over.get("drum.diameter", 4.0)))


def label(case: tuple, e_of: dict) -> str:
    mu, gn, d = case
    e = e_of.get(gn)
    damp = "no damping" if gn == 0 else (f"e ≈ {e:.2f}" if e else f"γ_n = {gn:g}")
    return f"μ = {mu:g}, {damp}, D = {d:g} cm"


def aggregate(points: list[dict], threshold: float) -> dict:
    by: dict[tuple, list] = {}
    for p in points:
        by.setdefault(case_of(p["over"]), []).append(p)
    table = {}
    for case, pts in sorted(by.items()):
        thc = [p["summary"].get("theta_c_deg") for p in pts]
        thc = [x for x in thc if x is not None and math.isfinite(x)]
        th_mean, swing, cont = [], [], []
        per_omega: dict[float, list] = {}
        for p in pts:
            st = p["summary"].get("stages", [])
            th_mean.append(np.mean([s["theta_com_deg"] for s in st]))
            swing.append(np.mean([s["theta_com_std_deg"] for s in st]))
            ex = [s.get("sigma_flow_excess") for s in st]
            cont.append(np.mean([x is not None and x < threshold for x in ex]))
            for s in st:
                per_omega.setdefault(round(s["omega"], 3), []).append(
                    (s.get("sigma_flow_blocks", {}).get("0.5"), s.get("sigma_flow_excess")))
        row = {"n": len(pts), "theta_c": mean_sem(thc), "theta_mean": mean_sem(th_mean), "swing": mean_sem(swing),
               "continuous": mean_sem(cont), "sigma": {}}
        for om, vals in sorted(per_omega.items()):
            s05 = [v[0] for v in vals if v[0] is not None]
            exc = [v[1] for v in vals if v[1] is not None]
            row["sigma"][om] = (mean_sem(s05), mean_sem(exc))
        table[case] = row
    return table


def fmt(ms) -> str:
    m, s = ms[0], ms[1]
    if m is None or not math.isfinite(m):
        return "–"
    return f"{m:.2f} ± {s:.2f}" if s is not None and math.isfinite(s) else f"{m:.2f}"


def figures(table: dict, e_of: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    FIG.mkdir(parents=True, exist_ok=True)
    small = {c: r for c, r in table.items() if c[2] == 4.0}
    # θ_c and the swing per case
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    names = [label(c, e_of).replace(", D = 4 cm", "") for c in small]
    x = np.arange(len(small))
    for a, key, title in ((ax[0], "theta_c", "θ_c (°)"), (ax[1], "swing", "θ swing in a stage: std of θ_COM (°)")):
        m = [r[key][0] for r in small.values()]
        e = [r[key][1] or 0.0 for r in small.values()]
        a.errorbar(x, m, yerr=e, fmt="o", capsize=3)
        a.set_xticks(x, names, rotation=30, ha="right", fontsize=8)
        a.set_ylabel(title)
        if key == "theta_c":
            a.axhline(22.3, ls="--", color="k", lw=0.8, label="the paper, 22.3°")
            a.legend(fontsize=8)
    fig.suptitle("4 cm drum, 187 grains, 3 seeds (mean ± s.e.)")
    fig.tight_layout()
    fig.savefig(FIG / "friction_theta.png", dpi=120)
    plt.close(fig)
    # σ_excess(Ω) per case
    fig, ax = plt.subplots(figsize=(6, 4))
    for c, r in small.items():
        om = sorted(r["sigma"])
        m = [r["sigma"][o][1][0] for o in om]
        e = [r["sigma"][o][1][1] or 0.0 for o in om]
        ax.errorbar(om, m, yerr=e, marker="o", capsize=3, label=label(c, e_of).replace(", D = 4 cm", ""))
    ax.axhline(0.1, ls="--", color="k", lw=0.8, label="threshold 0.1")
    ax.set_xlabel("Ω (1/s)")
    ax.set_ylabel("σ_excess over 0.5 s blocks")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(FIG / "friction_sigma.png", dpi=120)
    plt.close(fig)
    # θ̄ against the drum size
    fig, ax = plt.subplots(figsize=(5, 4))
    for (mu, gn) in sorted({(c[0], c[1]) for c in table}):
        rows = sorted((c[2], r) for c, r in table.items() if (c[0], c[1]) == (mu, gn))
        if len(rows) < 2:
            continue
        ax.errorbar([d for d, _ in rows], [r["theta_mean"][0] for _, r in rows],
                    yerr=[r["theta_mean"][1] or 0.0 for _, r in rows], marker="o", capsize=3,
                    label=label((mu, gn, 0), e_of).split(", D")[0])
    ax.set_xlabel("drum diameter D (cm)")
    ax.set_ylabel("θ̄ over the stages (°)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(FIG / "friction_size.png", dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--restitution", action="store_true", help="measure e(γ_n) and the study's γ_n")
    ap.add_argument("--sweeps", type=Path, default=ROOT / "results" / "sweeps")
    ap.add_argument("--threshold", type=float, default=0.1)
    a = ap.parse_args(argv)
    if a.restitution:
        for gn in (0.0, 200.0, 400.0, 800.0, 1600.0):
            print(f"contact.damping = {gn:6g} g/(cm·s): e = {restitution(gn):.3f}")
        for e in (0.8, 0.5):
            print(f"e = {e}: contact.damping = {find_damping(e):.0f} g/(cm·s)")
        return 0
    points = load_points(a.sweeps)
    if not points:
        print(f"no finished points under {a.sweeps}/friction-*", file=sys.stderr)
        return 2
    e_of = {}
    meta = ROOT / "configs" / "sweeps" / "friction-ablation.toml"
    for line in meta.read_text().splitlines():   # "# e = 0.80 ... contact.damping = 330"
        if line.startswith("# restitution"):
            for part in line.split(":", 1)[1].split(";"):
                e, gn = part.split("@")
                e_of[float(gn)] = float(e)
    table = aggregate(points, a.threshold)
    print("| case | seeds | θ_c (°) | θ̄ (°) | θ swing (°) | continuous stages |")
    print("|---|---|---|---|---|---|")
    for c, r in table.items():
        print(f"| {label(c, e_of)} | {r['n']} | {fmt(r['theta_c'])} | {fmt(r['theta_mean'])} | {fmt(r['swing'])} | "
              f"{fmt(r['continuous'])} |")
    print()
    oms = sorted({o for r in table.values() for o in r["sigma"]})
    print("| case | " + " | ".join(f"Ω = {o:g}: σ(0.5 s) / σ_excess" for o in oms) + " |")
    print("|---|" + "---|" * len(oms))
    for c, r in table.items():
        cells = [f"{fmt(r['sigma'][o][0])} / {fmt(r['sigma'][o][1])}" if o in r["sigma"] else "–" for o in oms]
        print(f"| {label(c, e_of)} | " + " | ".join(cells) + " |")
    figures(table, e_of)
    print(f"\nfigures: {FIG}/friction_theta.png, friction_sigma.png, friction_size.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""θ(Ω) of the three grain models in one figure, and a table of θ_c (paper §4, Eq. 23).

The runs are ``configs/compare/{squares,disks,compound}.toml`` in ``OUT/<shape>/`` (``make compare``
runs and analyses them; ``--run`` here does the same in this process, one run after the other).
A run without ``analysis/summary.json`` is analysed first. Writes

    OUT/theta_omega_shapes.png   θ_COM per stage against Ω (up filled, down open), with the fits
                                 θ = θ_c + a·Ω² and the paper's θ_c of each model
    OUT/theta_c.md               the θ_c table (also printed)

    .venv/bin/python scripts/compare.py [--out results/compare] [--run] [--set KEY=VALUE]… [--threads N]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHAPES = ("squares", "disks", "compound")
# the paper's critical angles: 22.3° (its squares), ≈ 8° disks and ≈ 18° compound grains (ref. 19)
PAPER_THETA_C = {"squares": 22.3, "disks": 8.0, "compound": 18.0}
LABEL = {"squares": "squares (4 triangles, 8 beams)", "disks": "disks (Eqs. 2–6)",
         "compound": "compound (5 disks, 8 springs)"}
COLOR = {"squares": "tab:blue", "disks": "tab:orange", "compound": "tab:green"}


def config_path(shape: str) -> Path:
    return ROOT / "configs" / "compare" / f"{shape}.toml"


def ensure_run(shape: str, run_dir: Path, overrides: dict, threads: int | None) -> int:
    """Run (or resume) one comparison run; returns drumsim's exit code."""
    from drumsim.runner import execute_run
    resume = (run_dir / "checkpoint.h5").is_file()
    return execute_run(config_path(shape), run_dir, overrides, resume=resume, quiet=True, threads=threads)


def load_summary(run_dir: Path) -> dict | None:
    """The run's analysis summary (analysing it first if needed), or None without a run."""
    summ = run_dir / "analysis" / "summary.json"
    traj = run_dir / "trajectory.h5"
    if not traj.is_file():
        return None
    if not summ.is_file() or summ.stat().st_mtime < traj.stat().st_mtime:
        from drumsim.analysis import analyze_run
        analyze_run(run_dir, figures=False, xdmf=False)
    return json.loads(summ.read_text(encoding="utf-8"))


def _num(v):
    return v if isinstance(v, (int, float)) and v is not None and math.isfinite(v) else None


def _fmt(v, spec=".1f"):
    v = _num(v)
    return "—" if v is None else format(v, spec)


def theta_c_table(summaries: dict) -> str:
    """Markdown table of θ_c per shape, with the paper's values."""
    lines = ["| model | grains | stages | θ_c (°) | θ_c ↑ (°) | θ_c ↓ (°) | a (°·s²) | paper θ_c (°) "
             "| Ω_cr ↑ | Ω_cr ↓ (1/s) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for shape in SHAPES:
        s = summaries.get(shape)
        if s is None:
            lines.append(f"| {shape} | no run | | | | | | {PAPER_THETA_C[shape]:g} | | |")
            continue
        err = _num(s.get("theta_c_err_deg"))
        tc = _fmt(s.get("theta_c_deg"), ".2f") + (f" ± {err:.2f}" if err is not None else "")
        lines.append(
            f"| {shape} | {s.get('n_grains', '—')} | {s.get('n_stages_complete', 0)} | {tc} "
            f"| {_fmt(s.get('theta_c_up_deg'), '.2f')} | {_fmt(s.get('theta_c_down_deg'), '.2f')} "
            f"| {_fmt(s.get('theta_quadratic_a'), '.3g')} | {PAPER_THETA_C[shape]:g} "
            f"| {_fmt(s.get('omega_cr_up'), '.2g')} | {_fmt(s.get('omega_cr_down'), '.2g')} |")
    notes = ["", "θ_c from the fit θ = θ_c + a·Ω² (paper Eq. 23) to θ_COM of all complete stages, both "
             "branches; ↑/↓ the same fit per branch. Paper: 22.3° for its squares; ≈ 8° for disks and "
             "≈ 18° for compound grains from ref. 19, quoted in §4."]
    return "\n".join(lines + notes) + "\n"


def order_table(summaries: dict) -> str:
    """θ_COM of each model at every stage, and whether disks < compound < squares holds there."""
    stages = {}
    for shape in SHAPES:
        for x in (summaries.get(shape) or {}).get("stages", []):
            stages.setdefault((x.get("branch"), x.get("omega")), {})[shape] = _num(x.get("theta_com_deg"))
    lines = ["| branch | Ω (1/s) | " + " | ".join(f"θ_COM {s} (°)" for s in SHAPES) + " | disks < compound < squares |",
             "|---|---:|" + "---:|" * len(SHAPES) + "---|"]
    held = total = 0
    for (branch, w), th in stages.items():
        vals = [th.get(s) for s in ("disks", "compound", "squares")]
        ok = None not in vals and vals[0] < vals[1] < vals[2]
        total += None not in vals
        held += bool(ok)
        lines.append(f"| {branch} | {w:g} | " + " | ".join(_fmt(th.get(s)) for s in SHAPES)
                     + f" | {'yes' if ok else ('no' if None not in vals else '—')} |")
    lines += ["", f"The order holds at {held} of {total} stages."]
    return "\n".join(lines) + "\n"


def seeds_order_table(runs: dict) -> str:
    """θ_COM per stage, mean ± standard error over each model's runs (seeds), and whether
    disks < compound < squares holds at that stage, and within the errors."""
    import numpy as np

    per = {}
    for shape, dirs in runs.items():
        for d in dirs:
            for x in load_summary(Path(d)).get("stages", []):
                per.setdefault((x.get("branch"), x.get("omega")), {}).setdefault(shape, []).append(
                    _num(x.get("theta_com_deg")))
    lines = ["| branch | Ω (1/s) | " + " | ".join(f"θ_COM {s} (°)" for s in ("disks", "compound", "squares"))
             + " | order holds |", "|---|---:|---:|---:|---:|---|"]
    held = within = total = 0
    for (branch, w), by in per.items():
        m = {}
        for shape in ("disks", "compound", "squares"):
            v = np.array([x for x in by.get(shape, []) if x is not None])
            m[shape] = (v.mean(), v.std(ddof=1) / np.sqrt(v.size) if v.size > 1 else 0.0) if v.size else None
        if None in m.values():
            continue
        (d, sd), (c, sc), (q, sq) = m["disks"], m["compound"], m["squares"]
        ok = d < c < q
        # within the errors: no pair in the wrong order by more than its combined standard error
        ok_err = (c - d) > -np.hypot(sd, sc) and (q - c) > -np.hypot(sc, sq)
        total += 1
        held += ok
        within += ok_err
        lines.append(f"| {branch} | {w:g} | {d:.1f} ± {sd:.1f} | {c:.1f} ± {sc:.1f} | {q:.1f} ± {sq:.1f} | "
                     f"{'yes' if ok else ('within the errors' if ok_err else 'no')} |")
    n = {k: len(v) for k, v in runs.items()}
    lines += ["", f"Runs per model: {n}. The order holds at {held} of {total} stages, and within one "
              f"combined standard error at {within} of {total}."]
    return "\n".join(lines) + "\n"


def plot(summaries: dict, path: Path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(7.5, 6.2))
    wmax = 0.0
    for shape in SHAPES:
        s = summaries.get(shape)
        if not s:
            continue
        c = COLOR[shape]
        st = [x for x in s.get("stages", []) if _num(x.get("theta_com_deg")) is not None]
        for branch, face in (("up", c), ("down", "none")):
            pts = [(x["omega"], x["theta_com_deg"]) for x in st if x.get("branch") == branch]
            if pts:
                w, th = np.array(pts).T
                wmax = max(wmax, w.max())
                ax.plot(w, th, "o" if branch == "up" else "s", mfc=face, mec=c, ms=6, ls="none",
                        label=f"{LABEL[shape]}, {branch}")
        tc, a = _num(s.get("theta_c_deg")), _num(s.get("theta_quadratic_a"))
        if tc is not None and a is not None:
            ww = np.linspace(0.0, max(wmax, 1.3), 100)
            ax.plot(ww, tc + a * ww ** 2, "-", color=c, lw=1.2, label=f"fit: θ_c = {tc:.1f}°")
        ax.plot([0.0], [PAPER_THETA_C[shape]], marker="*", color=c, ms=12, ls="none",
                label=f"paper θ_c ≈ {PAPER_THETA_C[shape]:g}°")
    ax.set_xlabel("Ω (1/s)")
    ax.set_ylabel("θ_COM (°)")
    ax.set_xlim(left=-0.05)
    ax.set_title("Inclination against drum speed, three grain models")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.13), frameon=False)
    fig.tight_layout()
    from drumsim.io.atomic import atomic_path

    with atomic_path(path) as tmp:   # the temporary name ends in .tmp: say the format
        fig.savefig(tmp, dpi=130, format="png")
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "results" / "compare"), help="directory of the runs")
    ap.add_argument("--run", action="store_true", help="run or resume missing runs first")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="config override for --run (TOML value), as drumsim run --set")
    ap.add_argument("--threads", type=int, default=None, help="Numba threads for --run")
    ap.add_argument("--seeds", nargs="*", action="extend", default=[], metavar="SHAPE=RUN",
                    help="more analysed runs of a model (other seeds); adds the per-stage order over all of them")
    a = ap.parse_args(argv)
    out = Path(a.out)
    if a.run:
        from drumsim.config import parse_set
        overrides = parse_set(a.sets)
        for shape in SHAPES:
            code = ensure_run(shape, out / shape, overrides, a.threads)
            if code != 0:
                print(f"error: the {shape} run failed (exit {code})", file=sys.stderr)
                return code
    summaries = {shape: load_summary(out / shape) for shape in SHAPES}
    if not any(summaries.values()):
        print(f"error: no comparison runs in {out} (make compare, or --run)", file=sys.stderr)
        return 2
    table = theta_c_table(summaries) + "\n" + order_table(summaries)
    out.mkdir(parents=True, exist_ok=True)
    (out / "theta_c.md").write_text(table, encoding="utf-8")
    if a.seeds:
        runs = {shape: [out / shape] for shape in SHAPES if summaries.get(shape)}
        for item in a.seeds:
            shape, _, d = item.partition("=")
            if shape not in SHAPES or not d:
                print(f"error: --seeds {item!r}: expected SHAPE=RUN with SHAPE one of {', '.join(SHAPES)}",
                      file=sys.stderr)
                return 2
            runs.setdefault(shape, []).append(Path(d))
        table += "\n" + seeds_order_table(runs)
        (out / "theta_c.md").write_text(table, encoding="utf-8")
    plot(summaries, out / "theta_omega_shapes.png")
    print(table, end="")
    print(f"wrote {out / 'theta_omega_shapes.png'} and {out / 'theta_c.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

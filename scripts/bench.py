#!/usr/bin/env python3
"""Benchmark (``make bench``): drumsim against the LAMMPS peers, side by side in the same rounds.

Cases (``--cases``; each at Ω = 0.5 1/s, grains of P uniform in [0.1, 0.2] cm):

    legacy     250 grains, D = 4 cm, 25 g/cm², δt = 2e-5 s: the bench before the fidelity study
               (0.3 s of settling and 0.2 s of spin-up), for continuity
    n250       250 grains, D = 4.62 cm  } the default grains (4 g/cm², δt = "auto" = 8.5e-6 s),
    n1000      1,000 grains, D = 9.25 cm } D grown with √N so that the fill stays 0.5, the wall
    n2000      2,000 grains, D = 13.1 cm } ring grown with D; settled until at rest, then 0.2 s turning
    friction   n250 under the frictional contact law (contact.law = "frictional": μ = 0.5, γ_n for
               e ≈ 0.5, k_t = 8.6e5 g/s², γ_t = 10 g/s; configs/sweeps/friction-ablation.toml) at the
               n250 δt: against the LAMMPS rounded polygons, which have friction, and against n250
    disks      250 disks, D = 4 cm, δt = 2e-5 s (configs/compare/disks.toml), against LAMMPS disks
    compound   250 compound grains, the same drum and δt, against LAMMPS disks
    disks1000, disks2000, compound1000, compound2000
               the disk models in the comparison drum grown with √N at fill 0.5 (D = 8.08, 11.43 cm
               for disks, 8.25, 11.67 cm for compound grains; the wall ring "auto"), settled 0.5 s

Every case's starting state is computed once and kept in ~/.cache/drumsim/bench/ (keyed by the
resolved configuration), so a bench run times steps, not settling. The peer,
``../shared/peers/lammps_drum.py --shape squares|disks --N … --drum-d … --dt … --density …``, has no
such cache: it settles its own bed each round (0.3 s of simulated time, spin-up 0.02 s).

A round times every case on each ``--threads`` count (each a fresh process, so that Numba's thread
count is set before it starts; wall-clock over ``steps`` steps after 200 warm steps) and then runs
the peer once, so that both meet the same machine (identical runs on the 2-vCPU machine this was
written on differ by 20–30 % minutes apart). Reported: per round the ratio drumsim / peer; per case
the best and the median round, and the BENCH lines (docs/CLI.md "BENCH lines", docs/PERFORMANCE.md) with N, δt,
steps/s, triangle- (or particle-) steps/s and ns per triangle-step (bodies of the grains only, as the
peers count).

    python scripts/bench.py [--cases legacy n250 friction n1000 n2000 disks compound disks1000 …] [--rounds 3]
                            [--threads 1 2] [--steps-scale 1.0] [--no-peer]

The peer's Python (with the ``lammps`` wheel) is taken from $PEER_PYTHON, else
~/.cache/drumsim/peers-venv/bin/python (``make peers-venv`` creates it).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PEERS = ROOT.parent / "shared" / "peers"
DEFAULT_PEER_PY = Path.home() / ".cache" / "drumsim" / "peers-venv" / "bin" / "python"
CACHE = Path(os.environ.get("DRUMSIM_BENCH_CACHE", Path.home() / ".cache" / "drumsim" / "bench"))

OMEGA = 0.5            # 1/s
SPINUP = 0.2           # s of turning after the bed is at rest, before timing
D0, N0, WALL0 = 4.0, 187, 56   # the paper's drum: fill 0.5 holds 187 grains, 56 wall elements
WARM_STEPS = 200


def _grown(n: int) -> dict:
    """The default drum grown to n grains at the same fill: D ∝ √N, wall elements ∝ D."""
    d = round(D0 * math.sqrt(n / N0), 2)
    return {"grains.n_grains": n, "drum.diameter": d, "drum.wall_elements": int(round(WALL0 * d / D0))}


def _grown_disks(n: int, n0: int) -> dict:
    """The comparison drum (configs/compare/, D0 = 4 cm, which holds n0 grains of the shape at fill
    0.5) grown to n grains at the same fill: D ∝ √N; its wall ring ("auto") grows with D."""
    return {"grains.n_grains": n, "drum.diameter": round(D0 * math.sqrt(n / n0), 2)}


# grains of the disk models in the 4 cm comparison drum at fill 0.5 (configs/compare/*.toml)
N0_DISKS, N0_COMPOUND = 245, 235

_TURN = {"schedule.omega_min": OMEGA, "schedule.omega_max": OMEGA, "schedule.branches": "up",
         "schedule.relax_time": SPINUP, "schedule.stage_time": 1000.0}
CASES = {
    "legacy": dict(shape="squares", config="paper.toml", steps=20000, peer="squares",
                   over={**_TURN, "grains.n_grains": 250, "grains.density": 25.0, "time.dt": 2e-5,
                         "schedule.settle_time": 0.3, "schedule.settle_speed": 0.0,
                         "run.max_bed_strain": 1.0}),
    "n250": dict(shape="squares", config="paper.toml", steps=20000, peer="squares", over={**_TURN, **_grown(250)}),
    "friction": dict(shape="squares", config="paper.toml", steps=20000, peer="squares",
                     over={**_TURN, **_grown(250), "contact.law": "frictional", "contact.friction": 0.5,
                           "contact.damping": 1055.0, "contact.tangential_stiffness": 8.6e5,
                           "contact.tangential_damping": 10.0, "time.dt": 6.4e-6}),
    "n1000": dict(shape="squares", config="paper.toml", steps=5000, peer="squares", over={**_TURN, **_grown(1000)}),
    "n2000": dict(shape="squares", config="paper.toml", steps=2500, peer="squares", over={**_TURN, **_grown(2000)}),
    "disks": dict(shape="disks", config="compare/disks.toml", steps=20000, peer="disks",
                  over={**_TURN, "grains.n_grains": 250, "schedule.settle_time": 0.3,
                        "schedule.settle_speed": 0.0}),
    "compound": dict(shape="compound", config="compare/compound.toml", steps=20000, peer="disks",
                     over={**_TURN, "grains.n_grains": 250, "schedule.settle_time": 0.3,
                           "schedule.settle_speed": 0.0}),
}
# the disk models grown (issue 22): settled for 0.5 s (a deeper bed falls further), then SPINUP turning
for _n, _steps in ((1000, 10000), (2000, 5000)):
    CASES[f"disks{_n}"] = dict(shape="disks", config="compare/disks.toml", steps=_steps, peer="disks",
                               over={**_TURN, **_grown_disks(_n, N0_DISKS), "schedule.settle_time": 0.5,
                                     "schedule.settle_speed": 0.0})
    CASES[f"compound{_n}"] = dict(shape="compound", config="compare/compound.toml", steps=_steps // 2, peer="disks",
                                  over={**_TURN, **_grown_disks(_n, N0_COMPOUND), "schedule.settle_time": 0.5,
                                        "schedule.settle_speed": 0.0})


def case_simulation(name: str, threads: int = 1):
    """A Simulation of case ``name`` at its cached starting state (made and cached on first use:
    settled, then SPINUP s turning), on ``threads`` Numba threads (more than 1: the parallel path).
    Returns (sim, seconds it took to make the state, or 0.0 when it came from the cache)."""
    import hashlib

    import numpy as np

    from drumsim.config import load_config
    from drumsim.simulation import Simulation

    c = CASES[name]
    config = ROOT / "configs" / c["config"]
    cfg = load_config(config, c["over"])
    # keyed by the case (the config file and the overrides) and the step it resolves to (the Gear
    # stack holds δt^k/k!·x^(k): a state made at another δt is not this case's), not by the code:
    # so that an older checkout of drumsim can be timed on the same state (profile_step.py,
    # "before" figures); remove the cache after a change to how scenarios are built
    sim = Simulation(cfg, threads=threads, parallel=threads > 1)
    text = config.read_text() + json.dumps(c["over"], sort_keys=True) + f"dt={sim.dt!r}"
    path = CACHE / f"{name}-{hashlib.sha256(text.encode()).hexdigest()[:16]}.npz"
    if path.exists():
        try:
            z = np.load(path)
            sim.restore({k: z[k] for k in z.files if k not in ("step", "settle_steps")}, int(z["step"]),
                        int(z["settle_steps"]))
            return sim, 0.0
        except Exception as exc:   # a cache file cut short or from another scenario: make it again
            print(f"# {path}: unusable ({type(exc).__name__}); making the state again", file=sys.stderr)
            sim = Simulation(cfg, threads=threads, parallel=threads > 1)
    t0 = time.perf_counter()
    # settle: until at rest (settle_steps is set then), or the fixed time (the settle segment's end)
    while sim.settle_steps is None and sim.step < sim.schedule[0].end:
        sim.run(steps=max(1, int(round(0.01 / sim.dt))))
    sim.run(steps=int(round(SPINUP / sim.dt)))            # turning before the timed steps
    CACHE.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.npz")
    settled = -1 if sim.settle_steps is None else sim.settle_steps   # None: a fixed-time settle
    np.savez(tmp, step=sim.step, settle_steps=settled, **sim.checkpoint_arrays())
    tmp.replace(path)
    return sim, time.perf_counter() - t0


# the child process: the case's Simulation, warmed up, then timed
CHILD = r"""
import json, sys, time
sys.path.insert(0, sys.argv[4])
import numba
from bench import WARM_STEPS, case_simulation
name, steps, threads = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
windows = int(sys.argv[5]) if len(sys.argv) > 5 else 1
sim, made = case_simulation(name, threads)
sim.advance(WARM_STEPS)                                # compiles the kernels, first rebuild
wall = 0.0
best = 0.0
for w in range(windows):                               # the steps in equal windows, each timed
    n = steps // windows + (1 if w < steps % windows else 0)
    t0 = time.perf_counter()
    sim.advance(n)
    dw = time.perf_counter() - t0
    wall += dw
    best = max(best, n / dw)
grains = int((sim.bodies.grain >= 0).sum())
print("RESULT " + json.dumps({"wall_s": wall, "best_window_steps_per_s": best, "grain_bodies": grains,
                              "bodies": sim.n, "dt": sim.dt, "threads": numba.get_num_threads(),
                              "parallel": sim.parallel, "made_cache_s": made}))
"""


def bench_case(name: str, threads: int, steps: int, tree: str | Path | None = None, windows: int = 1) -> dict:
    """Time ``steps`` steps of case ``name`` on ``threads`` Numba threads (1: the serial path, more:
    the parallel path) in a fresh process, with the drumsim of checkout ``tree`` (default: this
    one; the child runs in that directory, which comes first on its sys.path). Returns the BENCH
    fields, and ``best_window_steps_per_s``: the steps timed in ``windows`` equal windows, the
    fastest one's rate (a burst of a shared host's load only slows a window down)."""
    c = CASES[name]
    env = dict(os.environ, NUMBA_NUM_THREADS=str(threads), OMP_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", CHILD, name, str(steps), str(threads), str(Path(__file__).parent),
                          str(windows)],
                         capture_output=True, text=True, env=env, cwd=tree or ROOT, check=False)
    m = re.search(r"RESULT (.*)", out.stdout)
    if not m:
        raise RuntimeError(f"benchmark {name}/threads={threads} failed:\n{out.stderr[-2000:]}")
    r = json.loads(m.group(1))
    if r["made_cache_s"]:
        print(f"# {name}: starting state made in {r['made_cache_s']:.0f} s and cached in {CACHE}", flush=True)
    sps = steps / r["wall_s"]
    unit = "triangle" if c["shape"] == "squares" else "particle"
    return {"name": f"drumsim-{c['shape']}", "case": name, "N": c["over"]["grains.n_grains"], "threads": threads,
            "steps": steps, "dt": r["dt"], "wall_s": r["wall_s"], "steps_per_s": sps, "unit": unit,
            "body_steps_per_s": sps * r["grain_bodies"], "ns_per_body_step": 1e9 / (sps * r["grain_bodies"]),
            "bodies": r["bodies"], "best_window_steps_per_s": r["best_window_steps_per_s"]}


def bench_line(r: dict) -> str:
    u = r["unit"]
    return (f"BENCH {r['name']} case={r['case']} N={r['N']} dt={r['dt']:g} threads={r['threads']} steps={r['steps']} "
            f"wall_s={r['wall_s']:.4f} steps_per_s={r['steps_per_s']:.1f} {u}_steps_per_s={r['body_steps_per_s']:.4g} "
            f"ns_per_{u}_step={r['ns_per_body_step']:.1f}")


def peer_args(name: str, steps: int) -> list[str]:
    """The peer's command-line arguments for the same drum, grains, density and δt as case ``name``
    (as drumsim resolves its config: "auto" values included)."""
    c = CASES[name]
    cfg = case_config(name)
    dt = cfg["time.dt"]
    return ["--shape", c["peer"], "--N", str(cfg["grains.n_grains"]), "--steps", str(steps), "--omega", str(OMEGA),
            "--dt", f"{dt:g}", "--drum-d", f"{cfg['drum.diameter']:g}", "--density", f"{cfg['grains.density']:g}",
            "--dmin", f"{cfg['grains.size_min']:g}", "--dmax", f"{cfg['grains.size_max']:g}",
            "--settle-steps", str(int(round(0.3 / dt))), "--spinup-time", "0.02"]


_CFG = {}


def case_config(name: str):
    """The resolved drumsim config of case ``name``."""
    if name not in _CFG:
        sys.path.insert(0, str(ROOT))
        from drumsim.config import load_config
        c = CASES[name]
        from drumsim.stability import resolve
        _CFG[name] = resolve(load_config(ROOT / "configs" / c["config"], c["over"]))
    return _CFG[name]


def run_peer(name: str, steps: int) -> dict | None:
    py = Path(os.environ.get("PEER_PYTHON", DEFAULT_PEER_PY))
    script = PEERS / "lammps_drum.py"
    if not py.exists() or not script.exists():
        return None
    env = dict(os.environ, OMP_NUM_THREADS="1")
    out = subprocess.run([str(py), str(script), *peer_args(name, steps)], capture_output=True, text=True, env=env,
                         check=False, timeout=3600)
    line = next((ln for ln in out.stdout.splitlines() if ln.startswith("PEER")), None)
    if line is None:
        print(f"# peer for {name} failed: {out.stderr[-500:]}", flush=True)
        return None
    fields = dict(kv.split("=", 1) for kv in line.split()[2:] if "=" in kv)
    return {"line": line, "steps_per_s": float(fields["steps_per_s"])}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=["legacy", "n250", "friction", "n1000", "n2000", "disks", "compound"],
                    choices=list(CASES))
    ap.add_argument("--rounds", type=int, default=3,
                    help="rounds; each times every thread count of a case and then its peer once")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--steps-scale", type=float, default=1.0, help="multiplies every case's timed steps")
    ap.add_argument("--no-peer", action="store_true")
    a = ap.parse_args(argv)
    if a.rounds < 1 or a.steps_scale <= 0 or any(t < 1 for t in a.threads):
        ap.error(f"--rounds {a.rounds}, --steps-scale {a.steps_scale}, --threads {a.threads}: "
                 "rounds and threads at least 1, steps-scale > 0")
    py = Path(os.environ.get("PEER_PYTHON", DEFAULT_PEER_PY))
    if not a.no_peer and not py.exists():
        print(f"# peer skipped: {py} missing (make peers-venv)")
        a.no_peer = True
    print(f"# {time.strftime('%Y-%m-%d %H:%M %Z')} on {os.cpu_count()} cores ({_cpu_name()}); "
          f"{a.rounds} rounds; git {_git()}")
    lines, summary = [], []
    for name in a.cases:
        steps = max(100, int(CASES[name]["steps"] * a.steps_scale))
        peer_name = f"lammps-{CASES[name]['peer']}"
        rounds = []
        for k in range(a.rounds):
            try:
                res = {t: bench_case(name, t, steps) for t in a.threads}
            except RuntimeError as exc:   # one case failing does not lose the others' figures
                print(f"# {name}: {exc}", flush=True)
                break
            peer = None if a.no_peer else run_peer(name, steps)
            rounds.append((res, peer))
            msg = ", ".join(f"threads={t} {r['steps_per_s']:.0f}" for t, r in res.items())
            if peer:
                msg += f"; {peer_name} {peer['steps_per_s']:.0f}; ratios " + ", ".join(
                    f"{r['steps_per_s'] / peer['steps_per_s']:.2f}" for r in res.values())
            print(f"# round {k + 1} {name}: {msg}", flush=True)
        if not rounds:
            continue
        for t in a.threads:
            runs = [rd[0][t] for rd in rounds]
            best = max(runs, key=lambda r: r["steps_per_s"])
            med = statistics.median(r["steps_per_s"] for r in runs)
            lines.append(bench_line(best))
            row = {"case": name, "threads": t, "best": best["steps_per_s"], "median": med,
                   "ns_per_body_step": best["ns_per_body_step"], "dt": best["dt"], "N": best["N"]}
            if t != 1 and 1 in a.threads:
                row["vs_1_thread"] = statistics.median(rd[0][t]["steps_per_s"] / rd[0][1]["steps_per_s"]
                                                       for rd in rounds)
            peers = [rd for rd in rounds if rd[1]]
            if peers:
                row["ratio_median"] = statistics.median(rd[0][t]["steps_per_s"] / rd[1]["steps_per_s"] for rd in peers)
                row["ratio_best"] = best["steps_per_s"] / max(rd[1]["steps_per_s"] for rd in peers)
            summary.append(row)
        peers = [rd[1] for rd in rounds if rd[1]]
        if peers:
            bp = max(peers, key=lambda r: r["steps_per_s"])
            lines.append(bp["line"])
            summary.append({"case": name, "peer": peer_name, "best": bp["steps_per_s"],
                            "median": statistics.median(p["steps_per_s"] for p in peers)})
        _print_summary([r for r in summary if r["case"] == name], lines[-len(a.threads) - (1 if peers else 0):])
    print("# all cases:")
    _print_summary(summary, lines)


def _print_summary(summary: list, lines: list) -> None:
    """The table of best and median rounds, ratios, and the BENCH/PEER lines."""
    print("# case      threads  δt (s)   steps/s best  median   ns/body-step  vs peer (same-round median, best/best)"
          "  vs 1 thread")
    for r in summary:
        if "peer" in r:
            print(f"# {r['case']:9s} {r['peer']:>15s}           {r['best']:9.0f} {r['median']:9.0f}")
            continue
        ratio = (f"{r['ratio_median']:.2f}, {r['ratio_best']:.2f}" if "ratio_median" in r else "—")
        vs1 = f"{r['vs_1_thread']:.2f}" if "vs_1_thread" in r else ""
        print(f"# {r['case']:9s} {r['threads']:7d}  {r['dt']:.2g}  {r['best']:9.0f} {r['median']:9.0f}"
              f"  {r['ns_per_body_step']:12.1f}   {ratio:>22s}   {vs1}")
    for ln in lines:
        print(ln, flush=True)


def _git() -> str:
    try:
        return subprocess.run(["git", "-C", str(ROOT), "describe", "--always", "--dirty"], capture_output=True,
                              text=True, check=False).stdout.strip() or "unknown"
    except OSError:
        return "unknown"


def _cpu_name():
    try:
        for ln in open("/proc/cpuinfo"):
            if ln.startswith("model name"):
                return ln.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Benchmark (``make bench``): drumsim against the LAMMPS peer in the same run (issue 2 §9, 4 §4).

Case: 250 grains of P uniform in [0.1, 0.2] cm in the D = 4 cm drum, Ω = 0.5 1/s, δt = 2e-5 s.
Warm-up (untimed): the placed rows settle for 0.3 s and the drum turns for 0.2 s, and the kernels are
compiled. Timed: 20,000 steps on 1 and on 2 Numba threads. Then the peer
``../shared/peers/lammps_drum.py --shape squares --N 250`` (and ``--shape disks`` for the disk model)
runs in the same invocation, and the ratio is printed. Ends with one ``BENCH`` line per case in the
peers' format (DESIGN §7).

    python scripts/bench.py [--steps 20000] [--repeat 5] [--threads 1 2] [--no-peer] [--shapes squares disks]

The cases and the peer are timed in --repeat rounds, each round running every case and then the
peer once, so that the two meet the same machine: the one this was written on swings by 20–30 %
between identical runs minutes apart (other tenants; the SIMD-bound squares kernels more than
LAMMPS's scalar code). Reported: the fastest round of each (BENCH/PEER lines) and, per round, the
ratio drumsim / peer, with their median.

The peer's Python (with the ``lammps`` wheel) is taken from $PEER_PYTHON, else
~/.cache/drumsim/peers-venv/bin/python (``make peers-venv`` creates it).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PEERS = ROOT.parent / "shared" / "peers"
DEFAULT_PEER_PY = Path.home() / ".cache" / "drumsim" / "peers-venv" / "bin" / "python"


def bench_case(shape: str, threads: int, steps: int, n_grains: int = 250, repeat: int = 3) -> dict:
    """Time ``steps`` steps of the warmed-up drum on ``threads`` Numba threads in a fresh process
    (so the thread count is set before Numba starts), ``repeat`` times in a row. Returns the parsed
    BENCH fields of the fastest repetition and all repetitions' steps/s."""
    code = f"""
import time, numba
from drumsim.simulation import Simulation
over = {{"grains.shape": {shape!r}, "grains.n_grains": {n_grains}, "schedule.omega_min": 0.5,
        "schedule.omega_max": 0.5, "schedule.branches": "up", "schedule.settle_time": 0.3,
        "schedule.relax_time": 0.2, "schedule.stage_time": 100.0, "time.dt": 2e-5}}
if {shape!r} != "squares":
    over["drum.wall_elements"] = 80   # the disk models' wall: touching disks of 0.15 cm
sim = Simulation.from_config("{ROOT / 'configs' / 'paper.toml'}", overrides=over, threads={threads})
sim.run(int(round(0.5 / 2e-5)))          # settle + spin-up, compiles the kernels
walls = []
for _ in range({repeat}):
    t0 = time.perf_counter()
    sim.run({steps})
    walls.append(time.perf_counter() - t0)
bodies = int((sim.scenario.grain >= 0).sum())
print(f"RESULT {{min(walls)}} {{bodies}} {{sim.n}} {{numba.get_num_threads()}}")
print("WALLS " + " ".join(str(w) for w in walls))
"""
    env = dict(os.environ, NUMBA_NUM_THREADS=str(threads), OMP_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         cwd=ROOT, check=False)
    m = re.search(r"RESULT (\S+) (\d+) (\d+) (\d+)", out.stdout)
    if not m:
        raise RuntimeError(f"benchmark {shape}/{threads} failed:\n{out.stderr[-2000:]}")
    wall = float(m.group(1))
    grain_bodies = int(m.group(2))
    walls = [float(w) for w in re.search(r"WALLS (.*)", out.stdout).group(1).split()]
    sps = steps / wall
    unit = "triangle" if shape == "squares" else "particle"
    return {"name": f"drumsim-{shape}", "N": n_grains, "threads": threads, "steps": steps, "wall_s": wall,
            "steps_per_s": sps, f"{unit}_steps_per_s": sps * grain_bodies, "bodies": int(m.group(3)),
            "all_steps_per_s": [steps / w for w in walls]}


def bench_line(r: dict) -> str:
    unit = "triangle_steps_per_s" if "triangle_steps_per_s" in r else "particle_steps_per_s"
    return (f"BENCH {r['name']} N={r['N']} threads={r['threads']} steps={r['steps']} wall_s={r['wall_s']:.4f} "
            f"steps_per_s={r['steps_per_s']:.1f} {unit}={r[unit]:.4g}")


def run_peer(shape: str, steps: int, n: int = 250, repeat: int = 3) -> dict | None:
    """The peer ``repeat`` times; the fastest run's PEER line and all runs' steps/s."""
    runs = [r for r in (_run_peer_once(shape, steps, n) for _ in range(repeat)) if r]
    if not runs:
        return None
    best = max(runs, key=lambda r: r["steps_per_s"])
    return {**best, "all_steps_per_s": [r["steps_per_s"] for r in runs]}


def _run_peer_once(shape: str, steps: int, n: int) -> dict | None:
    py = Path(os.environ.get("PEER_PYTHON", DEFAULT_PEER_PY))
    script = PEERS / "lammps_drum.py"
    if not py.exists() or not script.exists():
        print(f"# peer skipped: {py} or {script} missing (make peers-venv)")
        return None
    env = dict(os.environ, OMP_NUM_THREADS="1")
    out = subprocess.run([str(py), str(script), "--shape", shape, "--N", str(n), "--steps", str(steps)],
                         capture_output=True, text=True, env=env, check=False, timeout=900)
    line = next((ln for ln in out.stdout.splitlines() if ln.startswith("PEER")), None)
    if line is None:
        print(f"# peer {shape} failed: {out.stderr[-500:]}")
        return None
    fields = dict(kv.split("=", 1) for kv in line.split()[2:] if "=" in kv)
    return {"line": line, "steps_per_s": float(fields["steps_per_s"])}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=5,
                    help="rounds; each times every case and the peer once, one after the other")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--shapes", nargs="+", default=["squares", "disks"], choices=["squares", "disks", "compound"])
    ap.add_argument("--no-peer", action="store_true")
    a = ap.parse_args(argv)
    if a.repeat < 1 or a.steps < 1:
        ap.error(f"--repeat {a.repeat} and --steps {a.steps}: both must be at least 1")
    print(f"# {time.strftime('%Y-%m-%d %H:%M')} on {os.cpu_count()} cores ({_cpu_name()})")
    lines = []
    for shape in a.shapes:
        peer_shape = "squares" if shape == "squares" else "disks"
        want_peer = not a.no_peer and shape != "compound"
        rounds = []       # per round: {threads: result}, peer result
        for k in range(a.repeat):
            res = {t: bench_case(shape, t, a.steps, repeat=1) for t in a.threads}
            peer = run_peer(peer_shape, a.steps, repeat=1) if want_peer else None
            rounds.append((res, peer))
            msg = ", ".join(f"threads={t} {r['steps_per_s']:.0f}" for t, r in res.items())
            if peer:
                msg += f"; lammps-{peer_shape} {peer['steps_per_s']:.0f}; ratios " + ", ".join(
                    f"{r['steps_per_s'] / peer['steps_per_s']:.2f}" for r in res.values())
            print(f"# round {k + 1} {shape}: {msg}", flush=True)
        for t in a.threads:
            best = max((rd[0][t] for rd in rounds), key=lambda r: r["steps_per_s"])
            print(f"# drumsim {shape} threads={t}: {best['steps_per_s']:.0f} steps/s, best of {a.repeat} "
                  f"({best['bodies']} bodies)")
            lines.append(bench_line(best))
        peers = [rd[1] for rd in rounds if rd[1]]
        if peers:
            bp = max(peers, key=lambda r: r["steps_per_s"])
            lines.append(bp["line"])
            print(f"# lammps-{peer_shape}: {bp['steps_per_s']:.0f} steps/s, best of {len(peers)}")
            for t in a.threads:
                per_round = sorted(rd[0][t]["steps_per_s"] / rd[1]["steps_per_s"] for rd in rounds if rd[1])
                best_t = max(rd[0][t]["steps_per_s"] for rd in rounds)
                print(f"# ratio drumsim-{shape} threads={t} / lammps-{peer_shape}: best/best "
                      f"{best_t / bp['steps_per_s']:.2f}, same-round median {per_round[len(per_round) // 2]:.2f}"
                      f" (rounds {', '.join(f'{x:.2f}' for x in per_round)})")
    for ln in lines:
        print(ln)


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

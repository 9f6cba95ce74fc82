#!/usr/bin/env python3
"""Benchmark (``make bench``): drumsim against the LAMMPS peer in the same run (issue 2 §9, 4 §4).

Case: 250 grains of P uniform in [0.1, 0.2] cm in the D = 4 cm drum, Ω = 0.5 1/s, δt = 2e-5 s.
Warm-up (untimed): the placed rows settle for 0.3 s and the drum turns for 0.2 s, and the kernels are
compiled. Timed: 20,000 steps on 1 and on 2 Numba threads. Then the peer
``../shared/peers/lammps_drum.py --shape squares --N 250`` (and ``--shape disks`` for the disk model)
runs in the same invocation, and the ratio is printed. Ends with one ``BENCH`` line per case in the
peers' format (DESIGN §7).

    python scripts/bench.py [--steps 20000] [--repeat 3] [--threads 1 2] [--no-peer] [--shapes squares disks]

Each case (and each peer) is timed --repeat times and the fastest repetition is reported, with all
of them in the comment lines: the machine this was written on swings by ±20 % between
identical runs (other tenants), and the best of a few is the stable measure of what the code does.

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
    ap.add_argument("--repeat", type=int, default=3, help="timed repetitions per case (the fastest is reported)")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--shapes", nargs="+", default=["squares", "disks"], choices=["squares", "disks", "compound"])
    ap.add_argument("--no-peer", action="store_true")
    a = ap.parse_args(argv)
    print(f"# {time.strftime('%Y-%m-%d %H:%M')} on {os.cpu_count()} cores ({_cpu_name()})")
    lines = []
    for shape in a.shapes:
        results = []
        for t in a.threads:
            r = bench_case(shape, t, a.steps, repeat=a.repeat)
            results.append(r)
            print(f"# drumsim {shape} threads={t}: {r['steps_per_s']:.0f} steps/s ({r['bodies']} bodies; "
                  f"repetitions {', '.join(f'{v:.0f}' for v in r['all_steps_per_s'])})")
            lines.append(bench_line(r))
        peer_shape = "squares" if shape == "squares" else "disks"
        peer = None if a.no_peer or shape == "compound" else run_peer(peer_shape, a.steps, repeat=a.repeat)
        if peer:
            lines.append(peer["line"])
            print(f"# lammps-{peer_shape}: {peer['steps_per_s']:.0f} steps/s (repetitions "
                  f"{', '.join(f'{v:.0f}' for v in peer['all_steps_per_s'])})")
            for r in results:
                print(f"# ratio drumsim-{shape} threads={r['threads']} / lammps-{peer_shape}: "
                      f"{r['steps_per_s'] / peer['steps_per_s']:.2f}")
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

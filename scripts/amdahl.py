#!/usr/bin/env python3
"""The serial fraction of the parallel step and its Amdahl bound on many cores.

Each part of a model's parallel step (``advance_parallel`` for squares, ``advance_disks_parallel``
for disks and compound grains) is timed alone on a frozen state of a bench case (scripts/bench.py:
its cached starting states), on one thread, every kernel ``--reps`` times inside one compiled loop
(profile_step.py's method; a kernel that changes the state it reads, such as the corrector,
from the same state every call, the copy's time subtracted). The parts are either serial (the ring drive, the pair-list check the
driver runs on one thread, the rebuild, amortised over the measured rebuild interval, the per-call
work of the driver and Python's overhead per call, at the run's sample interval, which is how
often a run returns to Python) or parallel regions. Then

    s = serial / (serial + parallel),   speed-up on p cores  S(p) ≤ 1 / (s + (1 − s)/p)

and, since the force region is dealt to a fixed number of lanes (engine.LANES = 4 in both models),
the tighter bound with that region never faster than on LANES cores:

    S_lanes(p) = T / (serial + rest/p + lanes/min(p, LANES))

The whole step is timed too (``Simulation.advance`` over ``--reps`` steps): the parts should add up
to it; what they miss is printed as "unaccounted" and counted as serial in ``s_conservative``.
The samples (``Simulation.measure``, one per output.sample_interval) are not part of the step and
are listed apart.

    python scripts/amdahl.py [--cases n2000 disks2000 compound2000] [--reps 300] [--cpu-time]
                             [--cores 16 32 64] [--json out.json]

One thread (NUMBA_NUM_THREADS=1 is set before Numba starts); --cpu-time times with the process's CPU
time, which on a shared machine leaves out the time it waited for a core.
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import sys
import time
from pathlib import Path


def _args():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=["n2000", "disks2000", "compound2000"])
    ap.add_argument("--reps", type=int, default=300)
    ap.add_argument("--cpu-time", action="store_true")
    ap.add_argument("--cores", type=int, nargs="+", default=[16, 32, 64])
    ap.add_argument("--json", help="also write the table to this file")
    return ap.parse_args()


ARGS = _args()
os.environ["NUMBA_NUM_THREADS"] = "1"   # before Numba starts

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from drumsim.integrate import predict_parallel  # noqa: E402
from drumsim.models.common import constants as K  # noqa: E402
from drumsim.models.common.drive import drive_all  # noqa: E402
from drumsim.models.common.rebuild import maybe_rebuild  # noqa: E402
from drumsim.models.disks import engine as ED  # noqa: E402
from drumsim.models.squares import engine as E  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from bench import CASES, case_simulation  # noqa: E402

clock = time.process_time if ARGS.cpu_time else time.perf_counter


@njit
def _repeat(reps, kernel, args):
    for _ in range(reps):
        kernel(*args)


@njit
def _repeat_from(reps, kernel, args, state, start):
    """kernel(*args) ``reps`` times, each from state[:] = start (a kernel that changes the state
    it reads, as the corrector and predictor do, would otherwise run on a drifting state)."""
    for _ in range(reps):
        state[:] = start
        kernel(*args)


@njit
def _copies(reps, state, start):
    for _ in range(reps):
        state[:] = start


def timed_from(kernel, *args, state, reps):
    """µs per call of kernel(*args) from the same ``state`` every call (the copy's time taken off)."""
    start = state.copy()
    _repeat_from(1, kernel, args, state, start)
    _copies(1, state, start)
    t0 = clock()
    _repeat_from(reps, kernel, args, state, start)
    t1 = clock()
    _copies(reps, state, start)
    t2 = clock()
    return max((t1 - t0) - (t2 - t1), 0.0) / reps * 1e6


def _im3(st):
    """The per-coordinate inverse masses of the flat Gear passes (integrate.fill_inverse_masses)."""
    from drumsim.integrate import fill_inverse_masses

    im3 = np.zeros((2, st.n, 3))
    fill_inverse_masses(st.inv_mass, st.inv_inertia, im3)
    return im3


def timed(kernel, *args, reps):
    """µs per call of kernel(*args) over ``reps`` calls after a compiling one."""
    _repeat(1, kernel, args)
    t0 = clock()
    _repeat(reps, kernel, args)
    return (clock() - t0) / reps * 1e6


@njit
def _check(gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int, cell_start, cell_next, cell_tmp):
    """The rebuild check alone (nobody moved: the whole scan)."""
    maybe_rebuild(gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int, cell_start, cell_next,
                  cell_tmp, False, False)


@njit
def _rebuild(gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int, cell_start, cell_next,
             cell_tmp):
    maybe_rebuild(gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int, cell_start, cell_next,
                  cell_tmp, True, False)


@njit
def _drive(gear, driven, drive_ref, clock, omega, dt):
    clock[0] += omega * dt
    drive_all(gear, driven, drive_ref, clock[0], omega, dt)


def _call_overhead(sim, n=300):
    """µs per call of the driver that advances no step (Simulation._advance(0): Python, the
    dispatch of the driver's arguments, and the driver's per-call work, the compound grains'
    orientations): what a run pays each time it returns to Python."""
    sim._advance(0)
    t0 = clock()
    for _ in range(n):
        sim._advance(0)
    return (clock() - t0) / n * 1e6


def profile(name, reps):
    sim, _ = case_simulation(name, 1)
    # the parallel path on one thread: the same kernels as on p threads
    from drumsim.simulation import Simulation
    c = CASES[name]
    sim2 = Simulation(sim.cfg, threads=1, parallel=True)
    sim2.restore({k: np.array(v) for k, v in sim.checkpoint_arrays().items()}, sim.step,
                 sim.settle_steps if sim.settle_steps is not None else None)
    sim = sim2
    st = sim.stepper
    b = st.nb
    sim.advance(200)
    builds0, steps0 = int(b.nl_int[2]), sim.step
    t0 = clock()
    sim.advance(reps)
    t_step = (clock() - t0) / reps * 1e6
    interval = (sim.step - steps0) / max(int(b.nl_int[2]) - builds0, 1)
    g = st.gear.copy()
    f = st.force_buf.copy()
    half_dt2 = 0.5 * st.dt ** 2
    inv_dt = 1.0 / st.dt
    npairs = int(b.nl_int[0])
    omega = float(st.prm[K.P_OMEGA])
    nbuild = max(reps // 20, 3)
    t_build = timed(_rebuild, st.gear.copy(), st.rb, st.grain, st.prm, b.pairs.copy(), b.body_start.copy(),
                    b.body_entries.copy(), b.nl_ref.copy(), b.nl_int.copy(), st.cell_start.copy(),
                    b.cell_next.copy(), b.cell_tmp.copy(), reps=nbuild)
    ref = st.gear[0, :, :2].copy()      # a list built here: nobody has moved
    t_drive = timed(_drive, g, st.driven, st.drive_ref, st.clock.copy(), omega, st.dt, reps=reps)
    serial, parallel, lanes = {}, {}, {}
    serial["ring drive"] = t_drive
    if c["shape"] == "squares":
        t_check = timed(_check, st.gear, st.rb, st.grain, st.prm, b.pairs.copy(), b.body_start.copy(),
                        b.body_entries.copy(), np.ascontiguousarray(ref), b.nl_int.copy(), st.cell_start.copy(),
                        b.cell_next.copy(), b.cell_tmp.copy(), reps=reps)
        serial["pair-list check (all bodies)"] = t_check
        parallel["predict"] = timed_from(predict_parallel, g, state=g, reps=reps)
        parallel["frames"] = timed(E.frames_parallel, st.gear, st.verts, st.wv.copy(), st.box.copy(), st.mass,
                                   st.prm, f, st.trig.copy(), reps=reps)
        near = st.near_list()
        # the lanes' link gather reads cos φ, sin φ from trig since 2026-12-25, from box before
        angles = st.trig if "trig" in inspect.signature(E.gather_link_block.py_func).parameters else st.box
        near_args = (*near, npairs, st.gear, st.wv, angles, st.size, st.prm)
        if not hasattr(E, "gather_near_all"):   # before 2026-12-25 the lanes also took pairs and cand
            near_args = (b.pairs, *near_args, b.cand)
        lanes["force lanes (pairs, links)"] = timed(
            E.forces_lanes_parallel, *near_args, b.pX, b.pR, st.link_ij, st.link_blk, inv_dt, st.lX, st.lR,
            st.lane_force, b.hist, reps=reps)
        parallel["sum lanes, correct, predict"] = timed_from(E.reduce_correct_parallel, f, st.lane_force, g, _im3(st),
                                                             half_dt2, st.coef, True, state=g, reps=reps)
    else:
        serial["pair-list check (driven bodies)"] = timed(ED.driven_moved, st.gear, st.driven,
                                                          np.ascontiguousarray(ref), st.prm, reps=reps)
        lanes["force lanes (pairs)"] = timed(
            ED.forces_lanes_disks_parallel, b.pairs, npairs, st.gear, st.rb, st.inv_mass, st.grain,
            st.cg_state.copy(), st.prm, st.lane_force, reps=reps)
        # correct then predict on a copy: the state drifts over the repetitions, the work does not
        parallel["sum lanes, springs, couples, correct, predict, spins, check"] = timed_from(
            ED.bodies_disks_parallel, True, True, f, st.lane_force, g, st.mass, st.inv_mass, st.inv_inertia, _im3(st),
            st.prm, st.cg_start, st.cg_state.copy(), st.cg_link_start, st.link_ij, st.link_par,
            np.ascontiguousarray(ref), half_dt2, st.coef, state=g, reps=reps)
    serial[f"rebuild ({t_build:.0f} µs every {interval:.0f} steps)"] = t_build / interval
    every = max(1, int(round(sim.cfg["output.sample_interval"] / sim.dt)))
    per_call = _call_overhead(sim)
    serial[f"per call of the driver ({per_call:.0f} µs every {every} steps)"] = per_call / every
    t0 = clock()
    nm = 20
    for _ in range(nm):
        sim.measure()
    t_sample = (clock() - t0) / nm * 1e6
    S = sum(serial.values())
    P = sum(parallel.values()) + sum(lanes.values())
    T = S + P
    return {"case": name, "shape": c["shape"], "bodies": sim.n, "pairs": npairs, "whole_step_us": t_step,
            "serial": serial, "parallel": parallel, "lanes": lanes, "serial_us": S, "parallel_us": P,
            "parts_us": T, "unaccounted_us": t_step - T, "sample_us": t_sample, "sample_every": every}


def bounds(r, cores):
    S, P, T = r["serial_us"], r["parallel_us"], r["parts_us"]
    L = sum(r["lanes"].values())
    s = S / T
    sc = min(1.0, (S + max(r["unaccounted_us"], 0.0)) / max(r["whole_step_us"], T))
    out = {"s": s, "s_conservative": sc}
    for p in cores:
        out[f"amdahl_{p}"] = 1.0 / (s + (1.0 - s) / p)
        out[f"amdahl_cons_{p}"] = 1.0 / (sc + (1.0 - sc) / p)
        out[f"lanes_{p}"] = T / (S + (P - L) / p + L / min(p, E.LANES))
    return out


def main():
    a = ARGS
    rows = []
    print(f"# {time.strftime('%Y-%m-%d %H:%M %Z')}, one thread, {'CPU' if a.cpu_time else 'wall'} time, "
          f"load average {os.getloadavg()[0]:.1f}, --reps {a.reps}")
    for name in a.cases:
        r = profile(name, a.reps)
        r.update(bounds(r, a.cores))
        rows.append(r)
        print(f"\n## {name}: {r['bodies']} bodies, {r['pairs']} listed pairs; whole step {r['whole_step_us']:.1f} µs, "
              f"parts {r['parts_us']:.1f} µs (unaccounted {r['unaccounted_us']:+.1f} µs)")
        for kind, d in (("serial", r["serial"]), ("parallel", r["parallel"]), ("parallel, LANES", r["lanes"])):
            for k, v in d.items():
                print(f"   {kind:16s} {k:58s} {v:9.2f} µs")
        print(f"   (a sample, Simulation.measure: {r['sample_us']:.0f} µs every {r['sample_every']} steps, "
              f"{r['sample_us'] / r['sample_every']:.2f} µs per step; not counted)")
        print(f"   s = {r['s']:.4f} (conservative {r['s_conservative']:.4f}); Amdahl " +
              ", ".join(f"p={p}: {r[f'amdahl_{p}']:.1f} ({r[f'amdahl_cons_{p}']:.1f}), with LANES = {E.LANES}: "
                        f"{r[f'lanes_{p}']:.1f}" for p in a.cores))
    print("\n| case | bodies | whole step (µs) | serial (µs) | parallel (µs) | s | " +
          " | ".join(f"S({p})" for p in a.cores) + " | " + " | ".join(f"S({p}), lanes capped" for p in a.cores) + " |")
    print("|---|---|---|---|---|---|" + "---|" * (2 * len(a.cores)))
    for r in rows:
        print(f"| {r['case']} | {r['bodies']:,} | {r['whole_step_us']:.0f} | {r['serial_us']:.1f} | "
              f"{r['parallel_us']:.1f} | {r['s']:.4f} | " + " | ".join(f"{r[f'amdahl_{p}']:.1f}" for p in a.cores)
              + " | " + " | ".join(f"{r[f'lanes_{p}']:.2f}" for p in a.cores) + " |")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()

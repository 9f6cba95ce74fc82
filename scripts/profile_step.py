#!/usr/bin/env python3
"""Where a squares step spends its time: each per-step kernel of advance_serial timed alone.

The bench's drum (250 grains, Ω = 0.5 1/s, δt = 2e-5 s) is settled and spun up, then every kernel
is called ``--reps`` times inside one compiled loop on the frozen state (so Python's call overhead
is not counted), and the whole step is timed the same way. Prints µs per call and the pair
statistics (listed, passing the box test, overlapping).

    python scripts/profile_step.py [--reps 2000] [--warm 0.5] [--threads 1]

With --threads > 1 the parallel path's kernels are timed instead (rows, gather, prange loops).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path


def _args():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=2000)
    ap.add_argument("--warm", type=float, default=0.5, help="simulated seconds before timing")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--run", help="profile the last checkpoint of this run directory instead")
    return ap.parse_args()


ARGS = _args()
os.environ["NUMBA_NUM_THREADS"] = str(ARGS.threads)   # before Numba starts

from numba import njit  # noqa: E402

from drumsim import engine as E  # noqa: E402
from drumsim.forces.contacts import SOA_CHUNK, contact_forces_soa  # noqa: E402
from drumsim.integrate import correct, correct_parallel, predict, predict_parallel  # noqa: E402
from drumsim.simulation import Simulation  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@njit
def _repeat(reps, kernel, args):
    """kernel(*args) ``reps`` times in one compiled loop (no Python call overhead per call)."""
    for _ in range(reps):
        kernel(*args)


@njit
def _rebuild(gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int, cell_start, cell_next,
             cell_tmp):
    E.maybe_rebuild(gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int, cell_start,
                    cell_next, cell_tmp, True, False)


@njit
def _pair_gather(pairs, npairs, gear, wv, box, size, cand, X):
    """The box test and gather of every chunk (the first half of pairs_scatter)."""
    for lo in range(0, npairs, SOA_CHUNK):
        E.gather_pair_block(pairs, lo, min(lo + SOA_CHUNK, npairs), gear, wv, box, size, cand[0], X[0])


@njit
def _hot_kernel(m, X, Y, R, times):
    """The SIMD kernel ``times`` times over one gathered block (in cache, as in the step)."""
    for _ in range(times):
        contact_forces_soa(m, X, Y, R)


@njit
def _box_pass(pairs, npairs, box):
    m = 0
    for k in range(npairs):
        a = pairs[k, 0]
        b = pairs[k, 1]
        if not (box[a, 2] > box[b, 3] or box[b, 2] > box[a, 3] or box[a, 4] > box[b, 5]
                or box[b, 4] > box[a, 5]):
            m += 1
    return m


def timed(kernel, *args, reps):
    """µs per call of kernel(*args), timed over ``reps`` calls after a compiling one."""
    _repeat(1, kernel, args)
    t0 = time.perf_counter()
    _repeat(reps, kernel, args)
    return (time.perf_counter() - t0) / reps * 1e6


def main():
    args = ARGS
    over = {"grains.n_grains": 250, "schedule.omega_min": 0.5, "schedule.omega_max": 0.5,
            "schedule.branches": "up", "schedule.settle_time": 0.3, "schedule.relax_time": 0.2,
            "schedule.stage_time": 100.0, "time.dt": 2e-5}
    if args.run:
        sim = Simulation.from_run(args.run, threads=args.threads)
    else:
        sim = Simulation.from_config(ROOT / "configs" / "paper.toml", overrides=over, threads=args.threads)
        sim.run(int(round(args.warm / 2e-5)))
    b = sim.nb
    reps = args.reps
    sim.advance(10)
    t0 = time.perf_counter()
    sim.advance(reps)
    t_step = (time.perf_counter() - t0) / reps * 1e6
    g = sim.gear.copy()
    f = sim.force_buf.copy()
    half_dt2 = 0.5 * sim.dt ** 2
    inv_dt = 1.0 / sim.dt
    state = (sim.gear, sim.wv, sim.box)
    if sim.parallel:
        rows = [
            ("predict", timed(predict_parallel, g, reps=reps)),
            ("correct", timed(correct_parallel, g, f, sim.inv_mass, sim.inv_inertia, half_dt2, sim.coef,
                              reps=reps)),
            ("frames", timed(E.frames_parallel, sim.gear, sim.verts, sim.wv, sim.box, sim.mass, sim.prm, f,
                             sim.trig, reps=reps)),
            ("pair rows", timed(E.pairs_rows_parallel, b.pairs, b.nl_int[0], *state, sim.size, sim.prm[E.P_Y],
                                b.cand, b.pX, b.pR, b.pair_out, reps=reps)),
            ("link rows", timed(E.links_rows_parallel, sim.link_ij, sim.link_blk, sim.gear, sim.box, inv_dt,
                                sim.lX, sim.lR, sim.link_out, reps=reps)),
            ("gather", timed(E.gather_parallel, sim.link_start, sim.link_entries, sim.link_out, b.body_start,
                             b.body_entries, b.pair_out, f, reps=reps)),
        ]
    else:
        rows = [
            ("predict", timed(predict, g, reps=reps)),
            ("correct", timed(correct, g, f, sim.inv_mass, sim.inv_inertia, half_dt2, sim.coef, reps=reps)),
            ("frames", timed(E.frames, sim.gear, sim.verts, sim.wv, sim.box, sim.mass, sim.prm, f, sim.trig,
                             reps=reps)),
            ("pairs", timed(E.pairs_scatter, b.pairs, b.nl_int[0], *state, sim.size, sim.prm[E.P_Y], b.cand,
                            b.pX, b.pR, f, reps=reps)),
            ("links", timed(E.links_scatter, sim.link_ij, sim.link_blk, sim.gear, sim.box, inv_dt, sim.lX,
                            sim.lR, f, reps=reps)),
        ]
    nb = b
    nl_int = nb.nl_int.copy()
    t_build = timed(_rebuild, sim.gear, sim.rb, sim.grain, sim.prm, nb.pairs.copy(),
                    nb.body_start.copy(), nb.body_entries.copy(), nb.nl_ref.copy(), nl_int,
                    sim.cell_start.copy(), nb.cell_next.copy(), nb.cell_tmp.copy(), reps=max(reps // 10, 1))
    rows.append(("one rebuild", t_build))
    extra = []
    if not sim.parallel:
        # the contacts' parts: box test and gather timed alone, the rest (SIMD kernel and sums) by
        # difference; the kernel's cost per pair on one gathered block, in cache as in the step
        npairs = int(b.nl_int[0])
        t_gather = timed(_pair_gather, b.pairs, npairs, *state, sim.size, b.cand, b.pX, reps=reps)
        t_pairs = dict(rows)["pairs"]
        m = E.gather_pair_block(b.pairs, 0, min(SOA_CHUNK, npairs), *state, sim.size, b.cand[0], b.pX[0])
        ns = timed(_hot_kernel, m, b.pX[0], sim.prm[E.P_Y], b.pR[0], 10, reps=reps) * 1e3 / (10 * m)
        extra = [f"pairs = box test and gather {t_gather:.1f} µs + SIMD kernel and sums {t_pairs - t_gather:.1f} µs;"
                 f" the kernel takes {ns:.1f} ns per box-passing pair"]
    npairs = int(b.nl_int[0])
    npass = _box_pass(b.pairs, npairs, sim.box)
    sim._evaluate(force_build=False)
    nover = int((sim.nb_api.pair_out[:int(sim.nb_api.nl_int[0]), 4] > 0).sum())
    rebuilds = int(b.nl_int[2])
    print(f"bodies {sim.n}, links {len(sim.link_ij)}, listed pairs {npairs}, box-pass {npass}, "
          f"overlapping {nover}, rebuilds so far {rebuilds} in {sim.step} steps")
    print(f"{'whole step':>14s} {t_step:8.1f} µs  ({1e6 / t_step:,.0f} steps/s)")
    for name, t in rows:
        print(f"{name:>14s} {t:8.1f} µs")
    for line in extra:
        print(line)


if __name__ == "__main__":
    main()

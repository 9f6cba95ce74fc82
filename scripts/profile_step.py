#!/usr/bin/env python3
"""Where a squares step spends its time: each per-step kernel timed alone, on a frozen state.

The state is one of the bench's cases (scripts/bench.py: legacy, n250, n1000, n2000; cached
starting states) or a run directory's last checkpoint (``--run``). Every kernel is called
``--reps`` times inside one compiled loop (so Python's call overhead is not counted), and the whole
step is timed the same way. Prints µs per call and the pair statistics (listed, passing the box
test, overlapping), and the pair-list rebuild's cost and interval.

    python scripts/profile_step.py [--case n250] [--run RUN] [--reps 2000] [--threads 1] [--cpu-time]

With --threads > 1 the parallel path's kernels are timed instead (its three regions). --cpu-time
times with the process's CPU time instead of the wall clock: on a machine shared with other jobs it
leaves out the time the process waited for a core.
"""

from __future__ import annotations

import argparse
import inspect
import os
import sys
import time
from pathlib import Path


def _args():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default="n250", help="a case of scripts/bench.py (legacy, n250, n1000, n2000)")
    ap.add_argument("--run", help="profile the last checkpoint of this run directory instead")
    ap.add_argument("--reps", type=int, default=2000)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--cpu-time", action="store_true", help="CPU time of this process instead of the wall clock")
    return ap.parse_args()


ARGS = _args()
os.environ["NUMBA_NUM_THREADS"] = str(ARGS.threads)   # before Numba starts

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from drumsim.models.squares import engine as E  # noqa: E402
from drumsim.models.common import constants as K  # noqa: E402
from drumsim.models.squares.contact import SOA_CHUNK, contact_forces_soa  # noqa: E402
from drumsim.integrate import correct, predict, predict_parallel  # noqa: E402

try:   # the fused corrector–predictor of the serial step (issue 22); absent in older checkouts
    from drumsim.integrate import correct_predict, fill_inverse_masses  # noqa: E402
except ImportError:
    correct_predict = None
from drumsim.simulation import Simulation  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).parent))
from bench import case_simulation  # noqa: E402

clock = time.process_time if ARGS.cpu_time else time.perf_counter


def link_angles(st):
    """What the link gather reads cos φ, sin φ from: trig [2, N] since 2026-12-25 (the serial step
    makes the box only for its near list), box [N, BOX_COLS] before."""
    return st.trig if "trig" in inspect.signature(E.gather_link_block.py_func).parameters else st.box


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


# the gather the step uses for a list of this length (a drumsim before 2026-12-15 has one gather)
_GATHER_BRANCHY = getattr(E, "gather_pair_block_branchy", E.gather_pair_block)
_PREDICTABLE = getattr(E, "PREDICTABLE_PAIRS", 1 << 62)
_NEAR_ALL = hasattr(E, "gather_near_all")
# 2026-12-24's gather_near_block took the branch choice as an eleventh argument, its first version did not
_NEAR_BRANCHY_ARG = (not _NEAR_ALL and hasattr(E, "gather_near_block")
                     and "branchy" in inspect.signature(E.gather_near_block.py_func).parameters)


@njit
def _pair_gather(pairs, npairs, gear, wv, box, size, cand, X):
    """The box test and gather of every chunk (the first half of pairs_scatter)."""
    for lo in range(0, npairs, SOA_CHUNK):
        if npairs <= _PREDICTABLE:
            _GATHER_BRANCHY(pairs, lo, min(lo + SOA_CHUNK, npairs), gear, wv, box, size, cand[0], X[0])
        else:
            E.gather_pair_block(pairs, lo, min(lo + SOA_CHUNK, npairs), gear, wv, box, size, cand[0], X[0])


@njit
def _gather_with(branchy, pairs, npairs, gear, wv, box, size, cand, X):
    """Every chunk's box test and gather with one of the two gathers (PREDICTABLE_PAIRS picks)."""
    for lo in range(0, npairs, SOA_CHUNK):
        if branchy:
            _GATHER_BRANCHY(pairs, lo, min(lo + SOA_CHUNK, npairs), gear, wv, box, size, cand[0], X[0])
        else:
            E.gather_pair_block(pairs, lo, min(lo + SOA_CHUNK, npairs), gear, wv, box, size, cand[0], X[0])


@njit
def _near_gather(pairs, near, near_count, npairs, gear, wv, box, size, cand, X):
    """The near list's gather of every chunk (the first part of pairs_scatter_near; before 2026-12-25
    the octagon test came first, gather_near_block)."""
    for c in range((npairs + SOA_CHUNK - 1) // SOA_CHUNK):
        if _NEAR_ALL:
            E.gather_near_all(near, c * SOA_CHUNK, near_count[c], gear, wv, size, X[0])
        elif _NEAR_BRANCHY_ARG:
            E.gather_near_block(pairs, near, c * SOA_CHUNK, near_count[c], gear, wv, box, size, cand[0], X[0],
                                npairs <= _PREDICTABLE)
        else:
            E.gather_near_block(pairs, near, c * SOA_CHUNK, near_count[c], gear, wv, box, size, cand[0], X[0])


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



def _reduce_masses(st):
    """reduce_correct_parallel's mass arguments: im3 [2, N, 3] since 2026-12-24 (the flat passes),
    (inv_mass, inv_inertia) in older checkouts."""
    import inspect

    if "im3" in inspect.signature(E.reduce_correct_parallel.py_func).parameters:
        im3 = np.zeros((2, st.n, 3))
        fill_inverse_masses(st.inv_mass, st.inv_inertia, im3)
        return (im3,)
    return st.inv_mass, st.inv_inertia


def timed(kernel, *args, reps):
    """µs per call of kernel(*args), timed over ``reps`` calls after a compiling one."""
    _repeat(1, kernel, args)
    t0 = clock()
    _repeat(reps, kernel, args)
    return (clock() - t0) / reps * 1e6


def main():
    args = ARGS
    if args.run:
        sim = Simulation.from_run(args.run, threads=args.threads)
        label = args.run
    else:
        sim, _ = case_simulation(args.case, args.threads)
        label = f"case {args.case}"
    # the squares model's arrays (drumsim/models/squares/step.py); a drumsim from before the model
    # registry (commit ec7de82 and older) kept them on the Simulation itself: the "before" figures
    st = getattr(sim, "stepper", sim)
    b = st.nb
    reps = args.reps
    steps0, builds0 = sim.step, int(b.nl_int[2])
    near0 = int(st.near_int[0]) if hasattr(st, "near_int") else 0
    sim.advance(200)
    t0 = clock()
    sim.advance(reps)
    t_step = (clock() - t0) / reps * 1e6
    interval = (sim.step - steps0) / max(int(b.nl_int[2]) - builds0, 1)
    near_made = int(st.near_int[0]) - near0 if hasattr(st, "near_int") else 0
    g = st.gear.copy()
    f = st.force_buf.copy()
    half_dt2 = 0.5 * st.dt ** 2
    inv_dt = 1.0 / st.dt
    state = (st.gear, st.wv, st.box)
    npairs = int(b.nl_int[0])
    if sim.parallel:
        rows = [
            ("predict", timed(predict_parallel, g, reps=reps)),
            ("frames", timed(E.frames_parallel, st.gear, st.verts, st.wv.copy(), st.box.copy(), st.mass, st.prm, f,
                             st.trig.copy(), reps=reps)),
            ("force lanes (pairs, links)",
             timed(E.forces_lanes_parallel, *st.near_list(), npairs, st.gear, st.wv, link_angles(st), st.size, st.prm,
                   b.pX, b.pR,
                   st.link_ij, st.link_blk, inv_dt, st.lX, st.lR, st.lane_force, b.hist,
                   reps=reps) if _NEAR_ALL else   # since 2026-12-25
             timed(E.forces_lanes_parallel, b.pairs, *st.near_list(), npairs, *state, st.size, st.prm,
                   b.cand, b.pX, b.pR, st.link_ij, st.link_blk, inv_dt, st.lX, st.lR, st.lane_force, b.hist,
                   reps=reps) if hasattr(E, "update_near") else   # a checkout before the near list
             timed(E.forces_lanes_parallel, b.pairs, npairs, *state, st.size, st.prm[K.P_Y], b.cand, b.pX, b.pR,
                   st.link_ij, st.link_blk, inv_dt, st.lX, st.lR, st.lane_force, st.prm, b.hist, reps=reps)),
            ("sum lanes, correct" + (", predict" if correct_predict else ""),
             timed(E.reduce_correct_parallel, f, st.lane_force, g, *_reduce_masses(st), half_dt2, st.coef,
                   *((True,) if correct_predict else ()), reps=reps)),
        ]
    else:
        if correct_predict is not None:
            im3 = np.zeros((2, st.n, 3))
            fill_inverse_masses(st.inv_mass, st.inv_inertia, im3)
            rows = [("correct + next predict, one pass", timed(correct_predict, g, f, im3, half_dt2, st.coef,
                                                               reps=reps))]
        else:
            rows = [("predict", timed(predict, g, reps=reps)),
                    ("correct", timed(correct, g, f, st.inv_mass, st.inv_inertia, half_dt2, st.coef, reps=reps))]
        rows += [
            ("frames", timed(E.frames, st.gear, st.verts, st.wv, st.box, st.mass, st.prm, f, st.trig,
                             reps=reps)),
            ("pairs", timed(E.pairs_scatter, b.pairs, npairs, *state, st.size, st.prm[K.P_Y], b.cand,
                            b.pX, b.pR, f, reps=reps)),
            ("links", timed(E.links_scatter, st.link_ij, st.link_blk, st.gear, link_angles(st), inv_dt, st.lX,
                            st.lR, f, reps=reps)),
        ]
    if not sim.parallel and hasattr(E, "boxes"):
        # since 2026-12-25 the serial step's frames leave out the octagons (box): boxes makes them
        # only at the steps that make the near list anew (engine.near_due)
        t_lean = timed(E.frames_moved, st.gear, st.verts, st.wv.copy(), st.mass, st.prm, f, st.trig.copy(), b.nl_ref,
                       st.near_ref, st.rb, reps=reps)
        t_boxes = timed(E.boxes, st.wv.copy(), st.box.copy(), st.prm, st.trig, reps=reps)
        every = (sim.step - steps0) / max(near_made, 1)
        early_extra = [f"the step's frames = frames_moved {t_lean:.1f} µs (vertices, forces, both lists' motion checks) + "
                       f"boxes {t_boxes:.1f} µs at each making of the near list (every {every:.1f} steps over the timed "
                       f"steps: {t_boxes / every:.1f} µs per step)"]
    else:
        early_extra = []
    nl_int = b.nl_int.copy()
    t_build = timed(_rebuild, st.gear, st.rb, st.grain, st.prm, b.pairs.copy(),
                    b.body_start.copy(), b.body_entries.copy(), b.nl_ref.copy(), nl_int,
                    st.cell_start.copy(), b.cell_next.copy(), b.cell_tmp.copy(), reps=max(reps // 10, 1))
    rows.append(("one rebuild", t_build))
    extra = [f"the list was rebuilt every {interval:.0f} steps over the {sim.step - steps0} timed steps: "
             f"{t_build / interval:.1f} µs per step"] + early_extra
    if not sim.parallel:
        # the contacts' parts: box test and gather timed alone, the rest (SIMD kernel and sums) by
        # difference; the kernel's cost per pair on one gathered block, in cache as in the step
        t_gather = timed(_pair_gather, b.pairs, npairs, *state, st.size, b.cand, b.pX, reps=reps)
        t_pairs = dict(rows)["pairs"]
        m = E.gather_pair_block(b.pairs, 0, min(SOA_CHUNK, npairs), *state, st.size, b.cand[0], b.pX[0])
        ns = timed(_hot_kernel, m, b.pX[0], st.prm[K.P_Y], b.pR[0], 10, reps=reps) * 1e3 / (10 * m)
        if hasattr(E, "update_near"):   # the step's path since 2026-12-24: through the near list
            near, near_count = st.near_list()[:2]
            if _NEAR_ALL:
                t_near = timed(E.pairs_scatter_near, near, near_count, npairs, st.gear, st.wv, st.size, st.prm,
                               b.pX, b.pR, f, b.hist, reps=reps)
            else:                        # 2026-12-24: the near list with the octagon test first
                t_near = timed(E.pairs_scatter_near, b.pairs, near, near_count, npairs, *state, st.size, st.prm,
                               b.cand, b.pX, b.pR, f, b.hist, reps=reps)
            t_ng = timed(_near_gather, b.pairs, near, near_count, npairs, *state, st.size, b.cand, b.pX,
                         reps=reps)
            nn = int(near_count.sum())
            rows.insert(3, ("pairs through the near list", t_near))
            what = "gather" if _NEAR_ALL else "test and gather"
            extra.append(f"the step's pairs = near-list {what} {t_ng:.1f} µs ({nn} near pairs, "
                         f"{t_ng * 1e3 / max(nn, 1):.1f} ns each) + SIMD kernel and sums {t_near - t_ng:.1f} µs")
        extra.append(f"pairs = box test and gather {t_gather:.1f} µs ({t_gather * 1e3 / npairs:.1f} ns per listed "
                     f"pair) + SIMD kernel and sums {t_pairs - t_gather:.1f} µs; the kernel takes {ns:.1f} ns per "
                     f"box-passing pair")
        if hasattr(E, "gather_pair_block_branchy"):
            t_br = timed(_gather_with, True, b.pairs, npairs, *state, st.size, b.cand, b.pX, reps=reps)
            t_bf = timed(_gather_with, False, b.pairs, npairs, *state, st.size, b.cand, b.pX, reps=reps)
            extra.append(f"the two gathers on this list: the box test as a branch {t_br * 1e3 / npairs:.2f}, "
                         f"branch-free {t_bf * 1e3 / npairs:.2f} ns per listed pair (the step takes the "
                         f"{'branch' if npairs <= E.PREDICTABLE_PAIRS else 'branch-free'} one: "
                         f"PREDICTABLE_PAIRS = {E.PREDICTABLE_PAIRS:,})")
    npass = _box_pass(b.pairs, npairs, st.box)
    if hasattr(E, "diagonals_apart"):   # the octagon test (issue 22): the pairs the contact kernel gets
        noct = sum(E.gather_pair_block(b.pairs, lo, min(lo + SOA_CHUNK, npairs), *state, st.size, b.cand[0],
                                       b.pX[0]) for lo in range(0, npairs, SOA_CHUNK))
        npass = f"{npass} (octagon-pass {noct})"
    if hasattr(st, "evaluate"):
        ev = st.evaluate(force_build=False)
        nover = int((ev.pair_out[:ev.n_pairs, 4] > 0).sum())
    else:                 # an older drumsim: its evaluator was not public
        nover = "n/a"
    # what the runner adds at every sample (output.sample_interval): the observables, whose force
    # evaluation is its own whole-list pass, and the health checks
    if hasattr(sim, "measure"):
        sim.measure()     # both compiled before they are timed
        sim.health()
        t0 = clock()
        for _ in range(max(reps // 20, 5)):
            sim.measure()
        t_meas = (clock() - t0) / max(reps // 20, 5) * 1e6
        t0 = clock()
        for _ in range(max(reps // 20, 5)):
            sim.health()
        t_health = (clock() - t0) / max(reps // 20, 5) * 1e6
        extra.append(f"a sample (the runner, every output.sample_interval): Simulation.measure() {t_meas:.1f} µs, "
                     f"Simulation.health() {t_health:.1f} µs per call")
    grains = int((st.grain >= 0).sum())
    print(f"{label}: {sim.n} bodies ({grains} in grains), {len(st.link_ij)} links, listed pairs {npairs}, "
          f"box-pass {npass}, overlapping {nover}; δt = {st.dt:g} s; {'CPU' if args.cpu_time else 'wall'} time, "
          f"{args.threads} thread(s)")
    print(f"{'whole step':>32s} {t_step:8.1f} µs  ({1e6 / t_step:,.0f} steps/s, "
          f"{t_step * 1e3 / grains:.1f} ns per triangle-step)")
    for name, t in rows:
        print(f"{name:>32s} {t:8.1f} µs")
    for line in extra:
        print(line)


if __name__ == "__main__":
    main()

"""Issue #10: every speed change keeps the physics. Each optimised kernel is held to its frozen
pre-change copy (tests/reference_kernels.py) on random and on settled states."""

import numpy as np
import pytest

from drumsim.models.squares import engine as E
from drumsim.models.common import constants as K
from drumsim.neighbors import build_body_index
from drumsim.models.squares.contact import SOA_CHUNK, SOA_STRIDE, X_ROWS
from drumsim.simulation import Simulation

from conftest import TINY
from reference_kernels import (advance_parallel_old, gather_pair_block_branchy, links_scatter_old,
                               pairs_scatter_old)


@pytest.fixture(scope="module")
def settled_sim():
    """tiny.toml settled and turning: a pair list longer than one block, boxes that overlap and
    boxes that do not."""
    sim = Simulation.from_config(TINY, overrides={"schedule.settle_time": 0.2}, threads=1)
    sim.run(until=0.3)
    return sim


def _random_state(rng, n=300, npairs=2000):
    """Bodies with random world vertices (bounding boxes from them) and a random pair list with
    repeats and both orders, about half the boxes overlapping."""
    wv = rng.uniform(0.0, 1.0, (n, 3, 2)) * 0.3 + rng.uniform(0.0, 0.4, (n, 1, 2))
    box = np.zeros((n, 6))
    box[:, 2] = wv[:, :, 0].min(1)
    box[:, 3] = wv[:, :, 0].max(1)
    box[:, 4] = wv[:, :, 1].min(1)
    box[:, 5] = wv[:, :, 1].max(1)
    gear = rng.normal(size=(6, n, 3))
    size = rng.uniform(0.1, 0.2, n)
    pairs = rng.integers(0, n, (npairs, 2)).astype(np.int64)
    return pairs, gear, wv, box, size


def _blocks(kernel, pairs, npairs, gear, wv, box, size):
    out = []
    for lo in range(0, npairs, SOA_CHUNK):
        hi = min(lo + SOA_CHUNK, npairs)
        cand = np.full(SOA_CHUNK, -1, dtype=np.int64)
        X = np.full(X_ROWS * SOA_STRIDE, np.nan)
        m = kernel(pairs, lo, hi, gear, wv, box, size, cand, X)
        rows = X.reshape(X_ROWS, SOA_STRIDE)[:, :m]
        out.append((m, cand[:m].copy(), rows.copy()))
    return out


def _assert_same_blocks(new, old):
    assert len(new) == len(old)
    for (m1, c1, x1), (m2, c2, x2) in zip(new, old):
        assert m1 == m2
        assert np.array_equal(c1, c2)
        assert np.array_equal(x1, x2)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("kernel", ["gather_pair_block", "gather_pair_block_branchy"])
def test_gather_equals_branchy_gather_random(seed, kernel):
    """Both gathers of the engine (the branch-free one and the branch one it uses for short lists)
    give the pre-change blocks bit for bit, so the choice between them changes no result."""
    pairs, gear, wv, box, size = _random_state(np.random.default_rng(seed))
    new = _blocks(getattr(E, kernel), pairs, len(pairs), gear, wv, box, size)
    old = _blocks(gather_pair_block_branchy, pairs, len(pairs), gear, wv, box, size)
    passing = sum(b[0] for b in old)
    assert 0.1 * len(pairs) < passing < 0.9 * len(pairs)   # both outcomes of the box test occur
    _assert_same_blocks(new, old)


def test_gather_equals_branchy_gather_settled(settled_sim):
    sim = settled_sim
    npairs = int(sim.nb.nl_int[0])
    assert npairs > SOA_CHUNK
    new = _blocks(E.gather_pair_block, sim.nb.pairs, npairs, sim.gear, sim.wv, sim.box, sim.size)
    old = _blocks(gather_pair_block_branchy, sim.nb.pairs, npairs, sim.gear, sim.wv, sim.box, sim.size)
    assert 0 < sum(b[0] for b in old) < npairs
    _assert_same_blocks(new, old)


def _copy_state(st):
    """A deep copy of the arrays one step changes (gear, clock, the pair list, scratch)."""
    return {k: np.array(getattr(st, k), copy=True) for k in ("gear", "clock", "force_buf")}


def test_serial_scatter_equals_old_scatter(settled_sim):
    """pairs_scatter and links_scatter (now one chunk/block function shared with the lanes)
    add the same forces, bit for bit, as the pre-change kernels."""
    st = settled_sim.stepper
    n = st.n
    wv, box, trig, f0 = np.zeros((n, 3, 2)), np.zeros((n, 6)), np.zeros((2, n)), np.zeros((n, 3))
    E.frames(st.gear, st.verts, wv, box, st.mass, st.prm, f0, trig)
    npairs = int(st.nb.nl_int[0])
    inv_dt = 1.0 / st.dt
    got, ref = f0.copy(), f0.copy()
    E.pairs_scatter(st.nb.pairs, npairs, st.gear, wv, box, st.size, st.prm[K.P_Y], st.nb.cand, st.nb.pX,
                    st.nb.pR, got)
    E.links_scatter(st.link_ij, st.link_blk, st.gear, box, inv_dt, st.lX, st.lR, got)
    pairs_scatter_old(st.nb.pairs, npairs, st.gear, wv, box, st.size, st.prm[K.P_Y], st.nb.cand, st.nb.pX,
                      st.nb.pR, ref)
    links_scatter_old(st.link_ij, st.link_blk, st.gear, box, inv_dt, st.lX, st.lR, ref)
    assert not np.array_equal(got, f0)        # contacts and beams did add something
    assert np.array_equal(got, ref)


@pytest.mark.parametrize("threads", [1, 2])
def test_fused_parallel_step_equals_old_parallel_step(settled_sim, threads):
    """One step of the parallel path (four regions, force lanes) against one step of the
    pre-change parallel path (six regions, per-pair rows and the CSR gather), from the same state
    with the ring turning: forces within 1e-12 of their scale, and the state after the step too."""
    import numba

    st = settled_sim.stepper
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    st.prm[K.P_OMEGA] = 1.0
    st.prm[K.P_DRAG] = 0.0
    saved = _copy_state(st)
    b = st.nb
    # the serial run never needed the CSR body index that the old parallel step gathers through
    body_start, body_entries = b.body_start.copy(), b.body_entries.copy()
    build_body_index(b.pairs, int(b.nl_int[0]), st.n, body_start, body_entries)
    arrays = {}
    for which in ("new", "old"):
        gear = saved["gear"].copy()
        clock = saved["clock"].copy()
        force = np.zeros_like(saved["force_buf"])
        nl_ref = b.nl_ref.copy()
        nl_int = b.nl_int.copy()
        pairs = b.pairs.copy()
        if which == "new":
            status = E.advance_parallel(
                1, gear, st.inv_mass, st.inv_inertia, st.mass, st.verts, st.rb, st.size, st.grain, st.species,
                st.driven, st.drive_ref, st.link_ij, st.link_blk, st.link_start, st.link_entries, pairs,
                b.body_start.copy(), b.body_entries.copy(), nl_ref, nl_int, st.cell_start.copy(), b.cell_next.copy(),
                b.cell_tmp.copy(), np.zeros_like(st.wv), np.zeros_like(st.box), np.zeros_like(st.trig), b.cand, b.pX,
                b.pR, st.lX, st.lR, np.zeros_like(st.lane_force), force, st.prm, clock, st.coef, b.hist,
                st.pairs_old, st.hist_old)
        else:
            status = advance_parallel_old(
                1, gear, st.inv_mass, st.inv_inertia, st.mass, st.verts, st.rb, st.size, st.grain, st.driven,
                st.drive_ref, st.link_ij, st.link_blk, st.link_start, st.link_entries, pairs,
                body_start, body_entries, nl_ref, nl_int, st.cell_start.copy(), b.cell_next.copy(),
                b.cell_tmp.copy(), np.zeros_like(st.wv), np.zeros_like(st.box), np.zeros_like(st.trig), b.cand, b.pX,
                b.pR, st.lX, st.lR, np.zeros_like(b.pair_out), np.zeros_like(st.link_out), force, st.prm, clock,
                st.coef)
        assert status == K.STATUS_OK
        arrays[which] = (gear, force, clock)
    (g1, f1, c1), (g2, f2, c2) = arrays["new"], arrays["old"]
    assert c1[0] == c2[0]
    scale = np.abs(f2).max(axis=0)
    assert np.all(scale > 0)
    assert np.all(np.abs(f1 - f2) <= 1e-12 * scale)
    assert np.array_equal(f1 != 0, f2 != 0)
    for k in range(6):
        s = np.abs(g2[k]).max(axis=0) + 1e-300
        assert np.all(np.abs(g1[k] - g2[k]) <= 1e-12 * s), k
    # the driven ring moved exactly as before (no summation involved)
    d = st.driven
    assert np.array_equal(g1[:, d], g2[:, d])


@pytest.mark.parametrize("seed", range(3))
def test_serial_pair_scatter_equals_old_scatter_random(seed):
    """pairs_scatter against the pre-change kernel on random triangles (both branches of the box
    test, lists both shorter and longer than PREDICTABLE_PAIRS): the same forces bit for bit."""
    rng = np.random.default_rng(100 + seed)
    n = 400
    centres = rng.uniform(0.0, 0.5, (n, 2))
    ang = rng.uniform(0, 2 * np.pi, (n, 3))
    ang.sort(axis=1)                                  # counter-clockwise vertices
    wv = centres[:, None, :] + 0.05 * np.stack([np.cos(ang), np.sin(ang)], axis=2)
    box = np.zeros((n, 6))
    box[:, 2], box[:, 3] = wv[:, :, 0].min(1), wv[:, :, 0].max(1)
    box[:, 4], box[:, 5] = wv[:, :, 1].min(1), wv[:, :, 1].max(1)
    gear = np.zeros((6, n, 3))
    gear[0, :, :2] = wv.mean(axis=1)
    size = rng.uniform(0.1, 0.2, n)
    for npairs in (3000, E.PREDICTABLE_PAIRS + 3000):
        pairs = np.sort(rng.integers(0, n, (npairs, 2)), axis=1).astype(np.int64)
        pairs = pairs[pairs[:, 0] != pairs[:, 1]]
        k = len(pairs)
        cand = np.zeros((1, SOA_CHUNK), dtype=np.int64)
        X, R = np.zeros((1, X_ROWS * SOA_STRIDE)), np.zeros((1, 7 * SOA_STRIDE))
        got, ref = np.zeros((n, 3)), np.zeros((n, 3))
        E.pairs_scatter(pairs, k, gear, wv, box, size, 2e7, cand, X, R, got)
        pairs_scatter_old(pairs, k, gear, wv, box, size, 2e7, cand, X, R, ref)
        assert np.count_nonzero(ref) > 100
        assert np.array_equal(got, ref)


# ------------------------------------------------------------------------------------------ lanes
@pytest.fixture(scope="module")
def crowded_sim():
    """1100 grains (4624 bodies, 4512 links) placed in an 8 cm drum, then pushed 15 % towards the
    centre: some 4000 contacts over about 24,000 listed pairs. That is 47 pair chunks and 9 link
    blocks, so every one of the LANES = 4 force lanes of the parallel step carries at least 11
    pair chunks and 2 link blocks (tiny.toml gives 2 chunks and 1 block: lanes 2 and 3 idle)."""
    o = {"grains.n_grains": 1100, "drum.diameter": 8.0, "time.dt": 2e-5}
    sim = Simulation.from_config(TINY, overrides=o, threads=1, check_stability=False)
    pos = sim.state.position.copy()
    pos[sim.bodies.grain >= 0] *= 0.85
    sim.set_state(position=pos)
    sim.run(1)          # the run's own pair list (nb), built at the pushed positions
    return sim


def _one_path_steps(st, parallel, nsteps, threads):
    """``nsteps`` steps of the serial or the parallel driver from a copy of the stepper's state,
    the ring turning at Ω = 1 1/s; returns (gear, force, lane_force) after them."""
    import numba

    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    b = st.nb
    gear, clock, force = st.gear.copy(), st.clock.copy(), np.zeros_like(st.force_buf)
    prm = st.prm.copy()
    prm[K.P_OMEGA] = 1.0
    prm[K.P_DRAG] = 0.0
    lane_force = np.zeros_like(st.lane_force)
    args = (nsteps, gear, st.inv_mass, st.inv_inertia, st.mass, st.verts, st.rb, st.size, st.grain, st.species,
            st.driven, st.drive_ref, st.link_ij, st.link_blk, st.link_start, st.link_entries, b.pairs.copy(),
            b.body_start.copy(), b.body_entries.copy(), b.nl_ref.copy(), b.nl_int.copy(), st.cell_start.copy(),
            b.cell_next.copy(), b.cell_tmp.copy(), np.zeros_like(st.wv), np.zeros_like(st.box),
            np.zeros_like(st.trig), b.cand.copy(), b.pX.copy(), b.pR.copy(), st.lX.copy(), st.lR.copy())
    if parallel:
        status = E.advance_parallel(*args, lane_force, force, prm, clock, st.coef, b.hist, st.pairs_old, st.hist_old)
    else:
        status = E.advance_serial(*args, b.pair_out.copy(), st.link_out.copy(), force, prm, clock, st.coef, b.hist,
                                  st.pairs_old, st.hist_old)
    assert status == K.STATUS_OK
    return gear, force, lane_force


@pytest.mark.parametrize("threads", [1, 2])
def test_parallel_step_equals_serial_step_on_every_lane(crowded_sim, threads):
    """Two steps of advance_parallel against two of advance_serial on a state where every force
    lane works: forces and the whole Gear stack within 1e-12 of their scale (the lanes' partial
    sums are the only difference). Dropping a lane from the reduction (range(LANES − 1)) or
    from the dealing changes the forces by a whole lane's share."""
    st = crowded_sim.stepper
    npairs = int(st.nb.nl_int[0])
    nchunks = -(-npairs // SOA_CHUNK)
    nblocks = -(-len(st.link_ij) // SOA_CHUNK)
    assert nchunks >= 4 * E.LANES and nblocks >= 2 * E.LANES, (nchunks, nblocks)
    vals, _ = crowded_sim.measure()
    assert vals["n_contacts"] > 1000
    g_s, f_s, _ = _one_path_steps(st, False, 2, threads)
    g_p, f_p, lanes = _one_path_steps(st, True, 2, threads)
    # every lane carried pair and link forces at the last step
    for lane in range(E.LANES):
        assert np.count_nonzero(lanes[lane]) > 0.1 * lanes[lane].size, lane
    scale = np.abs(f_s).max(axis=0)
    assert np.all(scale > 0)
    assert np.all(np.abs(f_p - f_s) <= 1e-12 * scale), np.abs(f_p - f_s).max(axis=0) / scale
    for k in range(6):
        s = np.abs(g_s[k]).max(axis=0) + 1e-300
        assert np.all(np.abs(g_p[k] - g_s[k]) <= 1e-12 * s), k

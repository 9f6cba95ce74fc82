"""Issues #10 and #22: every speed change keeps the physics. Each optimised kernel is held to its
frozen pre-change copy (tests/reference_kernels.py) on random and on settled states."""

import numpy as np
import pytest

from drumsim.models.squares import engine as E
from drumsim.models.common import constants as K
from drumsim.neighbors import build_body_index
from drumsim.models.squares.contact import OUT_ROWS, SOA_CHUNK, SOA_STRIDE, X_ROWS, contact_forces_soa
from drumsim.simulation import Simulation

from conftest import TINY
from reference_kernels import (advance_parallel_before_22, advance_parallel_old, advance_serial_old,
                               gather_pair_block_branchy, links_scatter_old, pairs_scatter_old)


@pytest.fixture(scope="module")
def settled_sim():
    """tiny.toml settled and turning: a pair list longer than one block, boxes that overlap and
    boxes that do not."""
    sim = Simulation.from_config(TINY, overrides={"schedule.settle_time": 0.2}, threads=1)
    sim.run(until=0.3)
    return sim


def _extents(wv, h=None):
    """box [N, BOX_COLS] as engine.frames makes it from world vertices wv [N, 3, 2] (cos, sin left 0),
    the diagonal extents widened by h (default: engine.dop_half_margin of these triangles)."""
    if h is None:
        h = E.dop_half_margin(wv - wv.mean(axis=1, keepdims=True))
    box = np.zeros((len(wv), E.BOX_COLS))
    x, y = wv[:, :, 0], wv[:, :, 1]
    for col, w, pad in ((2, x, 0.0), (4, y, 0.0), (6, x + y, h), (8, x - y, h)):
        box[:, col] = w.min(1) - pad
        box[:, col + 1] = w.max(1) + pad
    return box


def _random_state(rng, n=300, npairs=2000):
    """Bodies with random counter-clockwise triangles (bounding boxes from them) and a random pair
    list with repeats and both orders, about half the boxes overlapping."""
    wv = rng.uniform(0.0, 1.0, (n, 3, 2)) * 0.3 + rng.uniform(0.0, 0.4, (n, 1, 2))
    e1, e2 = wv[:, 1] - wv[:, 0], wv[:, 2] - wv[:, 0]
    cw = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0      # the kernel takes CCW triangles
    wv[cw] = wv[cw][:, ::-1]
    box = _extents(wv)
    gear = rng.normal(size=(6, n, 3))
    size = rng.uniform(0.1, 0.2, n)
    pairs = rng.integers(0, n, (npairs, 2)).astype(np.int64)
    return pairs, gear, wv, box, size


def _same_bytes(a, b):
    """Equal bit for bit: the same shape, dtype and bytes (np.array_equal counts −0.0 and +0.0 as
    equal, the one difference a cut pair could make)."""
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def _near(st):
    """Fresh near-list arrays (near, near_count, near_ref, near_int) for the stepper st's drivers."""
    return (np.zeros_like(st.near), np.zeros_like(st.near_count), np.zeros_like(st.near_ref),
            np.zeros_like(st.near_int))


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


def _assert_old_blocks_less_zeros(new, old):
    """The octagon test's blocks (new) are the box test's blocks (old) less some columns, in the
    same order, and every column left out is one whose contact kernel output is exactly zero, under
    the paper's law and under the frictional one (forces, torques, Q, depth, fallback and the new
    history, with a relative motion and a stored history in every column): so the forces and the
    history are the same bits. Returns how many columns were left out."""
    from drumsim.models.squares.friction import FOUT_ROWS, FX_ROWS, frictional_forces_soa

    dropped = 0
    assert len(new) == len(old)
    for (m1, c1, x1), (m2, c2, x2) in zip(new, old):
        keep = np.isin(c2, c1)
        assert np.array_equal(c2[keep], c1)               # a subset, in the old order
        assert np.array_equal(x2[:, keep], x1)            # with the same columns
        X = np.zeros(X_ROWS * SOA_STRIDE)
        X.reshape(X_ROWS, SOA_STRIDE)[:, :m2] = x2
        R = np.full(OUT_ROWS * SOA_STRIDE, np.nan)
        contact_forces_soa(m2, X, 2e7, R)
        out = R.reshape(OUT_ROWS, SOA_STRIDE)[:, :m2]
        assert np.all(out[:, ~keep] == 0.0)               # what was left out contributes nothing
        XF = np.zeros(FX_ROWS * SOA_STRIDE)
        XF.reshape(FX_ROWS, SOA_STRIDE)[:X_ROWS, :m2] = x2
        XF.reshape(FX_ROWS, SOA_STRIDE)[X_ROWS:, :m2] = np.array([[3.0], [-2.0], [5.0], [-4.0], [1e-4], [2e-4]])
        RF = np.full(FOUT_ROWS * SOA_STRIDE, np.nan)
        frictional_forces_soa(m2, XF, 2e7, 500.0, 0.5, 5e5, 5.0, 6.4e-6, RF)
        assert np.all(RF.reshape(FOUT_ROWS, SOA_STRIDE)[:, :m2][:, ~keep] == 0.0)
        dropped += int((~keep).sum())
    return dropped


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("kernel", ["gather_pair_block", "gather_pair_block_branchy"])
def test_gather_equals_branchy_gather_random(seed, kernel):
    """Both gathers of the engine (the branch-free one and the branch one it uses for short lists)
    give the same blocks bit for bit, so the choice between them changes no result; and those
    blocks are the pre-change (box test) blocks less pairs the kernel gives exactly zero."""
    pairs, gear, wv, box, size = _random_state(np.random.default_rng(seed))
    new = _blocks(getattr(E, kernel), pairs, len(pairs), gear, wv, box, size)
    other = _blocks(E.gather_pair_block_branchy if kernel == "gather_pair_block" else E.gather_pair_block,
                    pairs, len(pairs), gear, wv, box, size)
    _assert_same_blocks(new, other)
    old = _blocks(gather_pair_block_branchy, pairs, len(pairs), gear, wv, box, size)
    passing = sum(b[0] for b in old)
    assert 0.1 * len(pairs) < passing < 0.9 * len(pairs)   # both outcomes of the box test occur
    assert _assert_old_blocks_less_zeros(new, old) > 0      # and the diagonals stop some of the rest


def test_gather_equals_branchy_gather_settled(settled_sim):
    sim = settled_sim
    E.boxes(sim.wv, sim.box, sim.prm, sim.trig)   # the step makes the box only for its near list
    npairs = int(sim.nb.nl_int[0])
    assert npairs > SOA_CHUNK
    new = _blocks(E.gather_pair_block, sim.nb.pairs, npairs, sim.gear, sim.wv, sim.box, sim.size)
    branchy = _blocks(E.gather_pair_block_branchy, sim.nb.pairs, npairs, sim.gear, sim.wv, sim.box, sim.size)
    _assert_same_blocks(new, branchy)
    old = _blocks(gather_pair_block_branchy, sim.nb.pairs, npairs, sim.gear, sim.wv, sim.box, sim.size)
    assert 0 < sum(b[0] for b in old) < npairs
    assert _assert_old_blocks_less_zeros(new, old) > 0


def test_octagon_test_stops_only_pairs_that_are_apart():
    """diagonals_apart against the definition: two triangles are apart along a diagonal when the
    extents of x + y (or x − y) of their vertices, each widened by the half margin, do not meet; a
    pair that overlaps is never stopped, and a pair apart only along a diagonal (boxes meet) is."""
    a = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])          # x + y ≤ 1
    b = np.array([[1.0, 1.0], [0.6, 1.0], [1.0, 0.6]]) + 0.01   # x + y ≥ 1.62
    wv = np.stack([a, b])
    box = _extents(wv)
    assert not E.boxes_apart(box, 0, 1)                       # the boxes overlap
    assert E.diagonals_apart(box, 0, 1) and E.diagonals_apart(box, 1, 0)
    wv2 = np.stack([a, b - 0.5])                                # now they overlap
    box2 = _extents(wv2)
    assert not E.diagonals_apart(box2, 0, 1) and not E.diagonals_apart(box2, 1, 0)
    e = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])          # x − y ≥ 0
    f = np.array([[0.0, 0.7], [0.2, 1.0], [0.0, 1.0]])          # x − y ≤ −0.7, boxes meet
    box3 = _extents(np.stack([e, f]))
    assert not E.boxes_apart(box3, 0, 1)
    assert E.diagonals_apart(box3, 0, 1) and E.diagonals_apart(box3, 1, 0)
    # touching within the margin is not "apart": the kernel decides
    d = np.stack([a, a + [0.5, 0.5 + 0.5 * E.DOP_MARGIN]])
    assert not E.diagonals_apart(_extents(d), 0, 1)
    assert E.DOP_MARGIN > 0.0 and E.dop_half_margin(a[None] - a.mean(0)) > 0.5 * E.DOP_MARGIN


def _snap_pair(P, eps, g):
    """Two quarter-square triangles of side P (cm), a's hypotenuse on the diagonal y = x and b's leg
    on the same line running the same way, beyond a's end by g along it and eps off it: the contact
    kernel's collinear-edge decision can count such a pair as touching (Q > 0) when both are within
    geometry.COLLINEAR_TOL of a's edge (the case an absolute margin missed for large grains)."""
    s = P / np.sqrt(2.0)
    d = np.array([1.0, 1.0]) / np.sqrt(2.0)
    n = np.array([-1.0, 1.0]) / np.sqrt(2.0)
    a = np.array([[0.0, 0.0], [s, s], [0.0, s]])
    b0 = a[1] + g * d - eps * n
    b = np.array([b0, b0 + s * d, b0 + s * n])
    return np.stack([a, b])


@pytest.mark.parametrize("P", [0.1, 0.2, 1.0, 10.0, 25.0])
def test_octagon_test_never_stops_a_pair_the_kernel_counts(P):
    """Pairs at the edge of the kernel's collinear-edge tolerance, from well inside it to well
    outside, for grain sides from the default's 0.1 cm to 25 cm (a legal size_max in a 100 cm
    drum): whenever the octagons are apart, both laws give exactly zero in every output row; and
    some of these pairs do have Q > 0 with boxes that meet (the margin is what keeps them)."""
    from drumsim.geometry import COLLINEAR_TOL
    from drumsim.models.squares.contact import contact_force_xy
    from drumsim.models.squares.friction import frictional_force_xy

    counted = stopped = 0
    tol = COLLINEAR_TOL * P
    h = E.dop_half_margin(_snap_pair(P, 0.0, 0.0)[:1] - _snap_pair(P, 0.0, 0.0)[0].mean(0))
    gaps = np.concatenate([tol * np.array([0.05, 0.3, 0.6, 0.9, 0.99, 1.5, 3.0, 10.0, 30.0]),
                           h * np.array([0.9, 1.1, 1.5, 2.0, 3.0, 10.0])])    # and beyond the margin
    for eps in tol * np.array([0.05, 0.3, 0.6, 0.9, 0.99, 1.5, 3.0, 10.0]):
        for g in gaps:
            wv = _snap_pair(P, eps, g)
            box = _extents(wv)
            c = wv.mean(axis=1)
            out = contact_force_xy(*wv[0].ravel(), *wv[1].ravel(), c[0, 0], c[0, 1], c[1, 0], c[1, 1], 2e7, P)
            outf = frictional_force_xy(*wv[0].ravel(), *wv[1].ravel(), c[0, 0], c[0, 1], c[1, 0], c[1, 1], 1.0, -2.0,
                                       3.0, 4.0, 1e-4, 2e-4, 2e7, 500.0, 0.5, 5e5, 5.0, 6.4e-6, P)
            counted += out[4] > 0.0 and not E.boxes_apart(box, 0, 1)
            if E.diagonals_apart(box, 0, 1) or E.diagonals_apart(box, 1, 0):
                stopped += 1
                assert all(v == 0.0 for v in out), (P, eps, g, out)
                assert all(v == 0.0 for v in outf), (P, eps, g, outf)
    assert counted > 0 and stopped > 0


def _copy_state(st):
    """A deep copy of the arrays one step changes (gear, clock, the pair list, scratch)."""
    return {k: np.array(getattr(st, k), copy=True) for k in ("gear", "clock", "force_buf")}


def test_serial_scatter_equals_old_scatter(settled_sim):
    """pairs_scatter and links_scatter (now one chunk/block function shared with the lanes)
    add the same forces, bit for bit, as the pre-change kernels."""
    st = settled_sim.stepper
    n = st.n
    wv, box, trig, f0 = np.zeros((n, 3, 2)), np.zeros((n, E.BOX_COLS)), np.zeros((2, n)), np.zeros((n, 3))
    E.frames(st.gear, st.verts, wv, box, st.mass, st.prm, f0, trig)
    npairs = int(st.nb.nl_int[0])
    inv_dt = 1.0 / st.dt
    got, ref = f0.copy(), f0.copy()
    E.pairs_scatter(st.nb.pairs, npairs, st.gear, wv, box, st.size, st.prm[K.P_Y], st.nb.cand, st.nb.pX,
                    st.nb.pR, got)
    E.links_scatter(st.link_ij, st.link_blk, st.gear, trig, inv_dt, st.lX, st.lR, got)
    pairs_scatter_old(st.nb.pairs, npairs, st.gear, wv, box, st.size, st.prm[K.P_Y], st.nb.cand, st.nb.pX,
                      st.nb.pR, ref)
    links_scatter_old(st.link_ij, st.link_blk, st.gear, trig, inv_dt, st.lX, st.lR, ref)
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
                st.pairs_old, st.hist_old, *_near(st), st.im3.copy())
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
    box = _extents(wv)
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
        status = E.advance_parallel(*args, lane_force, force, prm, clock, st.coef, b.hist, st.pairs_old, st.hist_old,
                                    *_near(st), st.im3.copy())
    else:
        status = E.advance_serial(*args, b.pair_out.copy(), st.link_out.copy(), force, prm, clock, st.coef, b.hist,
                                  st.pairs_old, st.hist_old, st.im3, *_near(st))
    assert status == K.STATUS_OK
    return gear, force, lane_force


def test_near_list_pairs_equal_the_whole_list_on_a_long_list(crowded_sim):
    """pairs_scatter_near (every near pair gathered, the octagon test on the lanes) on a list longer
    than PREDICTABLE_PAIRS against pairs_scatter over the whole list (its branch-free compaction):
    the same forces bit for bit."""
    st = crowded_sim.stepper
    b = st.nb
    npairs = int(b.nl_int[0])
    assert npairs > E.PREDICTABLE_PAIRS
    wv, box, trig, f0 = np.zeros_like(st.wv), np.zeros_like(st.box), np.zeros_like(st.trig), np.zeros_like(st.force_buf)
    E.frames(st.gear, st.verts, wv, box, st.mass, st.prm, f0, trig)
    near, count, ref, nint = _near(st)
    E.update_near(st.gear, b.pairs, npairs, box, st.prm, near, count, ref, nint, True, 0.0, b.hist, False)
    assert nint[1] < 0.8 * npairs
    got, want = f0.copy(), f0.copy()
    E.pairs_scatter_near(near, count, npairs, st.gear, wv, st.size, st.prm, b.pX.copy(), b.pR.copy(), got, b.hist)
    E.pairs_scatter(b.pairs, npairs, st.gear, wv, box, st.size, st.prm[K.P_Y], b.cand.copy(), b.pX.copy(),
                    b.pR.copy(), want)
    assert np.count_nonzero(got != f0) > 1000
    assert _same_bytes(got, want)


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


# ------------------------------------------------------------------- issue #22: integrator, whole step
@pytest.mark.parametrize("seed", range(3))
def test_flat_corrector_and_predictor_equal_the_per_body_ones(seed):
    """integrate.correct_predict (this step's corrector and the next step's predictor in one pass),
    correct_flat and predict_flat against correct and predict, bit for bit: driven bodies (inverse
    mass 0) untouched by the corrector, bodies with inverse inertia 0 corrected in x and y and
    their angle's acceleration set to 0, as correct_body does."""
    from drumsim import integrate as I

    rng = np.random.default_rng(seed)
    n = 257
    gear = rng.normal(size=(6, n, 3)) * np.array([1.0, 1e-3, 1e-6, 1e-9, 1e-12, 1e-15])[:, None, None]
    force = rng.normal(size=(n, 3))
    inv_mass = rng.uniform(0.5, 2.0, n)
    inv_inertia = rng.uniform(10.0, 20.0, n)
    inv_mass[rng.choice(n, 20, replace=False)] = 0.0
    inv_inertia[rng.choice(n, 20, replace=False)] = 0.0
    coef = I.corrector_coefficients(3.0 / 16.0)
    h = 0.5 * 6.4e-6 ** 2
    im3 = np.zeros((2, n, 3))
    I.fill_inverse_masses(inv_mass, inv_inertia, im3)
    ref = gear.copy()
    I.correct(ref, force, inv_mass, inv_inertia, h, coef)
    got = gear.copy()
    I.correct_flat(got, force, im3, h, coef)
    assert np.array_equal(got, ref)
    assert np.array_equal(got[:, inv_mass == 0], gear[:, inv_mass == 0])     # driven: untouched
    I.predict(ref)
    I.predict_flat(got)
    assert np.array_equal(got, ref)
    fused = gear.copy()
    I.correct_predict(fused, force, im3, h, coef)
    assert np.array_equal(fused, ref)
    body = gear.copy()
    for i in range(n):
        I.correct_body(body, force, inv_mass, inv_inertia, h, coef, i)
        I.predict_body(body, i)
    assert np.array_equal(body, ref)


@pytest.mark.parametrize("block", [1, 7, 64])
def test_gear_range_in_blocks_equals_the_flat_passes(block):
    """integrate.gear_range (the disks' parallel region corrects and predicts its bodies in blocks)
    over consecutive blocks of bodies: correct_predict, correct_flat and predict_flat bit for bit,
    driven bodies (inverse mass 0) left to the predictor alone."""
    from drumsim import integrate as I

    rng = np.random.default_rng(block)
    n = 203
    gear = rng.normal(size=(6, n, 3)) * np.array([1.0, 1e-3, 1e-6, 1e-9, 1e-12, 1e-15])[:, None, None]
    force = rng.normal(size=(n, 3))
    inv_mass = rng.uniform(0.5, 2.0, n)
    inv_inertia = rng.uniform(10.0, 20.0, n)
    inv_mass[rng.choice(n, 20, replace=False)] = 0.0
    coef = I.corrector_coefficients(3.0 / 16.0)
    h = 0.5 * 8.5e-6 ** 2
    im3 = np.zeros((2, n, 3))
    I.fill_inverse_masses(inv_mass, inv_inertia, im3)
    refs = {(True, True): I.correct_predict, (True, False): I.correct_flat}
    for do_correct, do_predict in ((True, True), (True, False), (False, True)):
        ref = gear.copy()
        if do_correct:
            refs[(True, do_predict)](ref, force, im3, h, coef)
        else:
            I.predict_flat(ref)
        got = gear.copy()
        g, f = got.reshape(6, 3 * n), force.reshape(3 * n)
        for lo in range(0, n, block):
            I.gear_range(g, f, im3[0].reshape(3 * n), im3[1].reshape(3 * n), h, coef, lo, min(lo + block, n),
                         do_correct, do_predict)
        assert np.array_equal(got, ref), (do_correct, do_predict)
        assert not np.array_equal(got, gear)


def _serial_steps(st, nsteps, old, near_margin=None, chunk=None):
    """``nsteps`` of engine.advance_serial (or of its frozen pre-#22 copy) from a copy of the stepper's
    state with the ring turning, in calls of ``chunk`` steps (default: one call); near_margin
    replaces prm[P_NEAR] (cm). Returns (gear, force, clock, hist, rebuilds, near lists made)."""
    b = st.nb
    prm = st.prm.copy()
    if near_margin is not None:
        prm[K.P_NEAR] = near_margin
    prm[K.P_OMEGA] = 1.0
    prm[K.P_DRAG] = 0.0
    prm[K.P_SKIN] *= 0.25            # rebuilds inside the window
    gear, clock, force, hist = st.gear.copy(), st.clock.copy(), np.zeros_like(st.force_buf), b.hist.copy()
    nl_int = b.nl_int.copy()
    common = (st.link_ij, st.link_blk)
    lists = (b.pairs.copy(), b.body_start.copy(), b.body_entries.copy(), b.nl_ref.copy(), nl_int,
             st.cell_start.copy(), b.cell_next.copy(), b.cell_tmp.copy(), np.zeros_like(st.wv),
             np.zeros_like(st.box), np.zeros_like(st.trig), b.cand.copy(), b.pX.copy(), b.pR.copy(), st.lX.copy(),
             st.lR.copy())
    status = K.STATUS_OK
    if old:
        status = advance_serial_old(nsteps, gear, st.inv_mass, st.inv_inertia, st.mass, st.verts, st.rb, st.size,
                                    st.grain, st.driven, st.drive_ref, *common, *lists, force, prm, clock, st.coef,
                                    hist, st.pairs_old.copy(), st.hist_old.copy())
    near = _near(st)
    if not old:
        done = 0
        while done < nsteps or done == 0:
            n = min(chunk or nsteps, nsteps - done)
            status = E.advance_serial(n, gear, st.inv_mass, st.inv_inertia, st.mass, st.verts, st.rb, st.size,
                                      st.grain, st.species, st.driven, st.drive_ref, *common, st.link_start,
                                      st.link_entries, *lists, b.pair_out.copy(), st.link_out.copy(), force, prm,
                                      clock, st.coef, hist, st.pairs_old.copy(), st.hist_old.copy(), st.im3.copy(),
                                      *near)
            assert status == K.STATUS_OK
            done += max(n, 1)
    assert status == K.STATUS_OK
    return gear, force, clock, hist, int(nl_int[2] - b.nl_int[2]), int(near[3][0])


@pytest.mark.parametrize("law", ["paper", "frictional"])
def test_serial_step_equals_the_step_before_issue_22(law):
    """200 steps of advance_serial (fused corrector–predictor, octagon pair test) against the frozen
    pre-#22 step, on a settled turning bed with pair-list rebuilds inside the window, under the
    paper's law and the frictional one: the whole Gear stack, the forces and the frictional
    history bit for bit."""
    over = {"schedule.settle_time": 0.2}
    if law == "frictional":
        over.update({"contact.law": "frictional", "contact.friction": 0.5, "contact.damping": 500.0,
                     "contact.tangential_stiffness": 5e5, "contact.tangential_damping": 5.0})
    sim = Simulation.from_config(TINY, overrides=over, threads=1)
    sim.run(until=0.25)
    st = sim.stepper
    g1, f1, c1, h1, r1, _ = _serial_steps(st, 200, old=False)
    g2, f2, c2, h2, r2, _ = _serial_steps(st, 200, old=True)
    assert r1 == r2 >= 1
    assert _same_bytes(g1, g2)
    assert _same_bytes(f1, f2)
    assert c1[0] == c2[0]
    assert _same_bytes(h1, h2)
    assert not np.array_equal(g1, st.gear)
    if law == "frictional":
        assert np.count_nonzero(h1) > 0


@pytest.mark.parametrize("law", ["paper", "frictional"])
@pytest.mark.parametrize("margin", [1e-7, None, 0.05])
def test_serial_step_through_the_near_list_equals_the_whole_list(law, margin):
    """The near list (engine.update_near) at margins from 1e-7 cm (made anew by motion nearly every
    step) to 0.05 cm (half a grain: nearly the whole list), the steps in calls of 37 (a new list
    at every call): 200 steps bit for bit those of the frozen pre-#22 step, which tests every
    listed pair, under both laws (the frictional history of the pairs that leave the near list is
    zeroed as the old step zeroed it)."""
    over = {"schedule.settle_time": 0.2}
    if law == "frictional":
        over.update({"contact.law": "frictional", "contact.friction": 0.5, "contact.damping": 500.0,
                     "contact.tangential_stiffness": 5e5, "contact.tangential_damping": 5.0})
    sim = Simulation.from_config(TINY, overrides=over, threads=1)
    sim.run(until=0.25)
    st = sim.stepper
    g1, f1, c1, h1, r1, made = _serial_steps(st, 200, old=False, near_margin=margin, chunk=37)
    g2, f2, c2, h2, r2, _ = _serial_steps(st, 200, old=True)
    assert r1 == r2 >= 1
    # the lists made: one per call at least (6 calls), and by motion at the small margin
    assert made >= 6
    if margin == 1e-7:
        assert made > 150
    assert _same_bytes(g1, g2) and _same_bytes(f1, f2) and _same_bytes(h1, h2) and c1[0] == c2[0]


def _bodies(rng, n):
    """n random triangles (sizes 0.1–0.2 cm, CCW) about centroids at random positions in a 1.2 cm
    square and random angles: gear [6, n, 3], verts [n, 3, 2] (body frame), rb [n]."""
    ang = np.sort(rng.uniform(0, 2 * np.pi, (n, 3)), axis=1)
    r = rng.uniform(0.05, 0.1, (n, 1))
    v = r[:, :, None] * np.stack([np.cos(ang), np.sin(ang)], axis=2)
    v -= v.mean(axis=1, keepdims=True)
    gear = np.zeros((6, n, 3))
    gear[0, :, :2] = rng.uniform(0.0, 1.2, (n, 2))
    gear[0, :, 2] = rng.uniform(-50.0, 50.0, n)
    return gear, np.ascontiguousarray(v), np.sqrt((v ** 2).sum(axis=2)).max(axis=1)


def _octagons(gear, verts, h):
    """wv, box of engine.frames for these bodies (prm[P_DOP] = h, no gravity)."""
    n = gear.shape[1]
    wv, box, trig, force = np.zeros((n, 3, 2)), np.zeros((n, E.BOX_COLS)), np.zeros((2, n)), np.zeros((n, 3))
    prm = K.empty_prm()
    prm[K.P_DT] = 1e-5
    prm[K.P_DOP] = h
    E.frames(gear, verts, wv, box, np.ones(n), prm, force, trig)
    return wv, box


@pytest.mark.parametrize("seed", range(4))
def test_near_list_holds_every_pair_that_can_meet_until_it_is_made_anew(seed):
    """The near list's promise, on random triangles and every pair: made at one state with margin
    m, it holds every pair whose octagons meet at any state where near_moved stays below
    NEAR_SLACK·2m, whether the bodies moved by translation, by rotation (up to the bound's rb·|Δφ|
    share) or both, all alike or one of them three times as far; and near_moved is that bound, the
    sum of the two largest shifts. A list made with gap m instead of 2m, or a bound without the
    rotation's share, misses pairs here."""
    rng = np.random.default_rng(seed)
    n, m = 400, 0.01
    gear, verts, rb = _bodies(rng, n)
    h = E.dop_half_margin(verts)
    wv, box = _octagons(gear, verts, h)
    i, j = np.triu_indices(n, 1)
    pairs = np.ascontiguousarray(np.stack([i, j], axis=1).astype(np.int64))
    near = np.zeros((len(pairs), 3), dtype=np.int64)
    count = np.zeros(len(pairs) // SOA_CHUNK + 1, dtype=np.int64)
    E.build_near(pairs, len(pairs), box, 2.0 * m, near, count, np.zeros((1, 2)), False)
    kept = np.concatenate([near[c * SOA_CHUNK:c * SOA_CHUNK + count[c], 0] for c in range(len(count))])
    assert np.all(np.diff(kept) > 0)                      # in list order
    # exactly the pairs whose octagons are at most 2m apart along an axis or a diagonal
    a, b = pairs[:, 0], pairs[:, 1]
    gap = np.max([box[a, lo] - box[b, lo + 1] for lo in (2, 4, 6, 8)]
                 + [box[b, lo] - box[a, lo + 1] for lo in (2, 4, 6, 8)], axis=0)
    assert np.array_equal(kept, np.flatnonzero(gap <= 2.0 * m))
    assert np.any((gap > m) & (gap <= 2.0 * m))
    missed = 0
    for share in (0.0, 0.5, 1.0):                         # the bound's part that is rotation
        for trial in range(8):
            moved = gear.copy()
            step = rng.normal(size=(n, 3))
            step[:, :2] *= (1.0 - share)
            step[:, 2] *= share
            shift = np.abs(step[:, 0]) + np.abs(step[:, 1]) + E.NEAR_ROT * rb * np.abs(step[:, 2])
            # every body just inside the bound, or one body moving 3 times as far as the others
            # (the bound is the sum of the two largest shifts, not twice the largest)
            target = np.full(n, 0.989 * m)
            if trial % 2:
                target[:] = 0.4945 * m
                target[rng.integers(n)] = 3.0 * 0.4945 * m
            step *= (target / shift)[:, None]
            moved[0] += step
            got = E.near_moved(moved, np.ascontiguousarray(gear[0]), rb)
            top2 = np.sort(np.abs(step[:, 0]) + np.abs(step[:, 1]) + E.NEAR_ROT * rb * np.abs(step[:, 2]))[-2:]
            assert got == pytest.approx(top2.sum(), rel=1e-12)
            assert 1.96 * m < got < E.NEAR_SLACK * 2.0 * m
            wv2, box2 = _octagons(moved, verts, h)
            meet = ~(np.array([E.boxes_apart(box2, a, b) or E.diagonals_apart(box2, a, b) for a, b in pairs]))
            assert meet.sum() > 50
            missed += np.setdiff1d(np.flatnonzero(meet), kept).size
            # the pairs whose octagons meet now and were more than m apart then: the margin is used
    assert missed == 0
    # the list is much shorter than the whole list, and longer than what meets at the start
    meet0 = ~(np.array([E.boxes_apart(box, a, b) or E.diagonals_apart(box, a, b) for a, b in pairs]))
    assert meet0.sum() < kept.size < 0.2 * len(pairs)
    assert set(np.flatnonzero(meet0)) <= set(kept)


def test_frames_moved_is_frames_and_both_motion_checks(settled_sim):
    """engine.frames_moved (the serial step's frames without the box, with the two lists' motion
    checks in the same pass): wv, force and trig bit for bit those of frames, the box untouched, and
    engine.boxes then makes frames' box bit for bit (NaN vertices included); the squared
    displacement the pair list's check (rebuild._moved) compares with (skin/2)², and the near list's
    bound, near_moved."""
    from drumsim.models.common.rebuild import maybe_rebuild

    st = settled_sim.stepper
    rng = np.random.default_rng(5)
    gear = st.gear.copy()
    gear[0, 7, 0] = np.nan              # one body's frame of NaN: the fold keeps frames' outcome
    nl_ref = np.ascontiguousarray(gear[0, :, :2] + rng.normal(scale=1e-3, size=(st.n, 2)))
    near_ref = np.ascontiguousarray(gear[0] + rng.normal(scale=1e-3, size=(st.n, 3)))
    out = [np.zeros_like(a) for a in (st.wv, st.force_buf, st.trig)]
    ref = [np.zeros_like(a) for a in (st.wv, st.box, st.force_buf, st.trig)]
    d2, dn = E.frames_moved(gear, st.verts, out[0], st.mass, st.prm, out[1], out[2], nl_ref, near_ref, st.rb)
    E.frames(gear, st.verts, ref[0], ref[1], st.mass, st.prm, ref[2], ref[3])
    for a, b in zip(out, (ref[0], ref[2], ref[3])):
        assert a.tobytes() == b.tobytes()
    box = np.full_like(st.box, -7.0)
    E.boxes(out[0], box, st.prm, out[2])
    assert box.tobytes() == ref[1].tobytes()
    gear[0, 7, 0] = st.gear[0, 7, 0]
    nl_ref[7] = gear[0, 7, :2]
    near_ref[7] = gear[0, 7]
    d2, dn = E.frames_moved(gear, st.verts, out[0], st.mass, st.prm, out[1], out[2], nl_ref, near_ref, st.rb)
    assert d2 == ((gear[0, :, :2] - nl_ref) ** 2).sum(axis=1).max()
    assert dn == E.near_moved(gear, near_ref, st.rb) > 0
    # the pair list's own check agrees on which side of (skin/2)² this is
    prm = st.prm.copy()
    for skin in (1.9 * np.sqrt(d2), 2.1 * np.sqrt(d2)):
        prm[K.P_SKIN] = skin
        nl_int = st.nb.nl_int.copy()
        maybe_rebuild(gear, st.rb, st.grain, prm, st.nb.pairs.copy(), st.nb.body_start.copy(),
                      st.nb.body_entries.copy(), nl_ref.copy(), nl_int, st.cell_start.copy(), st.nb.cell_next.copy(),
                      st.nb.cell_tmp.copy(), False, False)
        assert (nl_int[2] > st.nb.nl_int[2]) == (d2 > (0.5 * skin) ** 2)


def test_near_list_zeroes_the_history_of_the_pairs_it_leaves_out():
    """update_near (a new list: the pairs within 2·prm[P_NEAR]) with zero_hist: the frictional
    history of every listed pair left out is 0 (as the whole-list step set it, those pairs not
    touching), the others' untouched."""
    rng = np.random.default_rng(7)
    gear, verts, rb = _bodies(rng, 300)
    wv, box = _octagons(gear, verts, E.dop_half_margin(verts))
    i, j = np.triu_indices(300, 1)
    pairs = np.ascontiguousarray(np.stack([i, j], axis=1).astype(np.int64))
    hist = rng.normal(size=(len(pairs), 2))
    before = hist.copy()
    near = np.zeros((len(pairs), 3), dtype=np.int64)
    count = np.zeros(len(pairs) // SOA_CHUNK + 1, dtype=np.int64)
    prm = K.empty_prm()
    prm[K.P_NEAR] = 0.01
    ref, nint = np.zeros((300, 3)), np.zeros(2, dtype=np.int64)
    E.update_near(gear, pairs, len(pairs), box, prm, near, count, ref, nint, True, 0.0, hist, True)
    kept = np.concatenate([near[c * SOA_CHUNK:c * SOA_CHUNK + count[c], 0] for c in range(len(count))])
    out = np.setdiff1d(np.arange(len(pairs)), kept)
    assert len(out) > 1000 and len(kept) > 100
    # update_near's gap is 2·prm[P_NEAR]; it records where it made the list and how long it is
    a, b = pairs[:, 0], pairs[:, 1]
    gap = np.max([box[a, lo] - box[b, lo + 1] for lo in (2, 4, 6, 8)]
                 + [box[b, lo] - box[a, lo + 1] for lo in (2, 4, 6, 8)], axis=0)
    assert np.array_equal(kept, np.flatnonzero(gap <= 0.02)) and np.any((gap > 0.01) & (gap <= 0.02))
    assert np.array_equal(ref, gear[0]) and nint[0] == 1 and nint[1] == len(kept)
    assert np.all(hist[out] == 0.0)
    assert np.array_equal(hist[kept], before[kept])


def test_frictional_pairs_through_the_near_list_equal_the_whole_list():
    """pairs_scatter_near under the frictional law, every listed pair given a history (so that a
    pair left out of the near list or passed over by the octagon test must have it zeroed),
    against the whole-list kernel of before the near list (reference_kernels): forces and the
    whole history bit for bit, on a settled turning bed."""
    from reference_kernels import pairs_scatter_frictional_old

    over = {"schedule.settle_time": 0.2, "contact.law": "frictional", "contact.friction": 0.5,
            "contact.damping": 500.0, "contact.tangential_stiffness": 5e5, "contact.tangential_damping": 5.0}
    sim = Simulation.from_config(TINY, overrides=over, threads=1)
    sim.run(until=0.25)
    st = sim.stepper
    b = st.nb
    npairs = int(b.nl_int[0])
    wv, box, trig, f0 = np.zeros_like(st.wv), np.zeros_like(st.box), np.zeros_like(st.trig), np.zeros_like(st.force_buf)
    E.frames(st.gear, st.verts, wv, box, st.mass, st.prm, f0, trig)
    hist = np.random.default_rng(3).normal(size=b.hist.shape) * 1e-4
    h_new, h_old = hist.copy(), hist.copy()
    f_new, f_old = f0.copy(), f0.copy()
    near, count, ref, nint = _near(st)
    E.update_near(st.gear, b.pairs, npairs, box, st.prm, near, count, ref, nint, True, 0.0, h_new, True)
    assert 0 < nint[1] < npairs
    E.pairs_scatter_near(near, count, npairs, st.gear, wv, st.size, st.prm, b.pX.copy(), b.pR.copy(), f_new, h_new)
    pairs_scatter_frictional_old(b.pairs, npairs, st.gear, wv, box, st.size, st.prm, b.cand.copy(), b.pX.copy(),
                                 b.pR.copy(), f_old, h_old)
    assert np.count_nonzero(h_old[:npairs]) > 0 and np.count_nonzero(h_old[:npairs] == 0) > 0
    assert _same_bytes(f_new, f_old) and _same_bytes(h_new, h_old)


@pytest.mark.parametrize("threads", [1, 2])
def test_parallel_step_equals_the_parallel_step_before_issue_22(threads):
    """60 steps of advance_parallel (the corrector and the next predictor in the last region, the
    octagon test) against the frozen pre-#22 parallel step (a predictor region per step, the box
    test alone), with rebuilds inside the window, on 1 and 2 threads: the same bits."""
    import numba

    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    sim = Simulation.from_config(TINY, overrides={"schedule.settle_time": 0.2}, threads=1)
    sim.run(until=0.25)
    st = sim.stepper
    b = st.nb
    prm = st.prm.copy()
    prm[K.P_OMEGA] = 1.0
    prm[K.P_DRAG] = 0.0
    prm[K.P_SKIN] *= 0.25
    out = {}
    for which in ("new", "old"):
        gear, clock, force, nl_int = st.gear.copy(), st.clock.copy(), np.zeros_like(st.force_buf), b.nl_int.copy()
        lists = (b.pairs.copy(), b.body_start.copy(), b.body_entries.copy(), b.nl_ref.copy(), nl_int,
                 st.cell_start.copy(), b.cell_next.copy(), b.cell_tmp.copy(), np.zeros_like(st.wv),
                 np.zeros_like(st.box), np.zeros_like(st.trig), b.cand.copy(), b.pX.copy(), b.pR.copy(),
                 st.lX.copy(), st.lR.copy(), np.zeros_like(st.lane_force), force)
        if which == "new":
            status = E.advance_parallel(60, gear, st.inv_mass, st.inv_inertia, st.mass, st.verts, st.rb, st.size,
                                        st.grain, st.species, st.driven, st.drive_ref, st.link_ij, st.link_blk,
                                        st.link_start, st.link_entries, *lists, prm, clock, st.coef, b.hist,
                                        st.pairs_old, st.hist_old, *_near(st), st.im3.copy())
        else:
            status = advance_parallel_before_22(60, gear, st.inv_mass, st.inv_inertia, st.mass, st.verts, st.rb,
                                                st.size, st.grain, st.driven, st.drive_ref, st.link_ij, st.link_blk,
                                                *lists, prm, clock, st.coef)
        assert status == K.STATUS_OK
        out[which] = (gear, force, clock, int(nl_int[2] - b.nl_int[2]))
    (g1, f1, c1, r1), (g2, f2, c2, r2) = out["new"], out["old"]
    assert r1 == r2 >= 1
    assert _same_bytes(g1, g2) and _same_bytes(f1, f2) and c1[0] == c2[0]
    assert not np.array_equal(g1, st.gear)


def test_serial_step_of_no_steps_changes_nothing(settled_sim):
    """advance_serial(0, …) leaves the state as it was (no predictor without a step)."""
    st = settled_sim.stepper
    gear_before = st.gear.copy()
    g, f, c, h, r, _ = _serial_steps(st, 0, old=False)
    assert np.array_equal(g, gear_before) and r == 0


def test_frames_write_the_octagon_the_tests_assume(settled_sim):
    """engine.frames' box columns on a settled bed are _extents' (the boxes exactly; the diagonal
    extents widened by prm[P_DOP], which the stepper sets from its longest edge)."""
    st = settled_sim.stepper
    assert st.prm[K.P_DOP] == E.dop_half_margin(st.verts) > 0.5 * E.DOP_MARGIN
    wv, box = np.zeros_like(st.wv), np.zeros_like(st.box)
    E.frames(st.gear, st.verts, wv, box, st.mass, st.prm, np.zeros_like(st.force_buf), st.trig.copy())
    assert np.array_equal(box[:, 2:], _extents(wv, st.prm[K.P_DOP])[:, 2:])


# ---------------------------------------------------------------- 2026-12-25: gather all, then cut

@pytest.mark.parametrize("h_case", ["dop", "wide"])
@pytest.mark.parametrize("seed", range(3))
def test_octagons_apart_xy_is_the_octagon_test_on_box(seed, h_case):
    """octagon.octagons_apart_xy on a pair's vertices gives, pair for pair, the outcome of
    boxes_apart | diagonals_apart on the box frames writes (here _extents, the same operations),
    with the default half margin and with a wide one (h = 0.02 cm, so that a term without its h
    or with its sides swapped changes outcomes)."""
    from drumsim.models.squares.octagon import octagons_apart_xy

    rng = np.random.default_rng(40 + seed)
    pairs, gear, wv, box, size = _random_state(rng, n=300, npairs=4000)
    h = E.dop_half_margin(wv - wv.mean(axis=1, keepdims=True)) if h_case == "dop" else 0.02
    box = _extents(wv, h)
    want = np.array([E.boxes_apart(box, a, b) or E.diagonals_apart(box, a, b) for a, b in pairs])
    got = np.array([octagons_apart_xy(*wv[a].ravel(), *wv[b].ravel(), h) for a, b in pairs])
    assert np.array_equal(got, want)
    # both outcomes, and pairs whose boxes meet but whose diagonals do not
    diag_only = np.array([not E.boxes_apart(box, a, b) and E.diagonals_apart(box, a, b) for a, b in pairs])
    assert 0 < want.sum() < len(pairs) and diag_only.sum() > 10


def _block_of(rng, m=SOA_CHUNK):
    """A pair block (X [23·SOA_STRIDE]: the paper's 17 rows, motion and history rows) of m random
    pairs of random CCW triangles, about half of whose octagons meet, and the pairs' vertices."""
    from drumsim.models.squares.friction import FX_ROWS

    pairs, gear, wv, box, size = _random_state(rng, n=200, npairs=m)
    X = np.zeros(FX_ROWS * SOA_STRIDE)
    rows = X.reshape(FX_ROWS, SOA_STRIDE)
    a, b = pairs[:, 0], pairs[:, 1]
    rows[0:6, :m] = wv[a].reshape(m, 6).T
    rows[6:12, :m] = wv[b].reshape(m, 6).T
    rows[12:14, :m] = wv[a].mean(axis=1).T
    rows[14:16, :m] = wv[b].mean(axis=1).T
    rows[16, :m] = np.minimum(size[a], size[b])
    rows[17:23, :m] = rng.normal(size=(6, m)) * np.array([[3.0], [2.0], [5.0], [4.0], [1e-4], [1e-4]])
    return X, wv[a], wv[b]


@pytest.mark.parametrize("seed", range(3))
def test_cut_kernels_are_the_kernels_where_octagons_meet_and_plus_zero_elsewhere(seed):
    """contact_forces_cut_soa and frictional_forces_cut_soa (the step's kernels over a near-list
    block): where the pair's octagons meet, rows fbx, fby, ta, tb (and the new history) are the
    bits of contact_forces_soa / frictional_forces_soa; where they do not, +0.0 (not −0.0), and
    the uncut kernels give 0 there too. Some pairs of each kind overlap or are cut."""
    from drumsim.models.squares.contact import contact_forces_cut_soa
    from drumsim.models.squares.friction import FOUT_ROWS, frictional_forces_cut_soa, frictional_forces_soa
    from drumsim.models.squares.octagon import octagons_apart_xy

    rng = np.random.default_rng(70 + seed)
    m = SOA_CHUNK
    X, va, vb = _block_of(rng, m)
    h = 1e-3
    cut = np.array([octagons_apart_xy(*va[i].ravel(), *vb[i].ravel(), h) for i in range(m)])
    assert 50 < cut.sum() < m - 50
    law = (2e7, 500.0, 0.5, 5e5, 5.0, 6.4e-6)
    for name, full, part, nrows, rows in (
            ("paper", lambda R: contact_forces_soa(m, X, 2e7, R), lambda R: contact_forces_cut_soa(m, X, 2e7, h, R),
             OUT_ROWS, (0, 1, 2, 3)),
            ("frictional", lambda R: frictional_forces_soa(m, X, *law, R),
             lambda R: frictional_forces_cut_soa(m, X, *law, h, R), FOUT_ROWS, (0, 1, 2, 3, 7, 8))):
        R1 = np.full(nrows * SOA_STRIDE, np.nan)
        R2 = np.full(nrows * SOA_STRIDE, np.nan)
        full(R1)
        part(R2)
        r1 = R1.reshape(nrows, SOA_STRIDE)[:, :m]
        r2 = R2.reshape(nrows, SOA_STRIDE)[:, :m]
        assert (r1[4, ~cut] > 0).sum() > 20, name               # pairs that overlap are kept
        for r in rows:
            assert r1[r, ~cut].tobytes() == r2[r, ~cut].tobytes(), (name, r)
            assert np.all(r2[r, cut] == 0.0) and not np.any(np.signbit(r2[r, cut])), (name, r)
            assert np.all(r1[r, cut] == 0.0), (name, r)


def test_near_scatter_is_the_pair_by_pair_sum():
    """engine._near_scatter (a run of equal first bodies summed in registers) adds, bit for bit,
    what adding pair by pair into force does, on a list sorted by its first body with runs of
    every length and on an unsorted one, from forces that are not zero."""
    from numba import njit

    @njit
    def scatter(near, lo, n, R, force):
        E._near_scatter(near, lo, n, R, force)

    @njit
    def pair_by_pair(near, lo, n, R, force):
        C = SOA_STRIDE
        for i in range(n):
            a = near[lo + i, 1]
            b = near[lo + i, 2]
            force[a, 0] -= R[i]
            force[a, 1] -= R[C + i]
            force[a, 2] += R[2 * C + i]
            force[b, 0] += R[i]
            force[b, 1] += R[C + i]
            force[b, 2] += R[3 * C + i]

    rng = np.random.default_rng(9)
    n_bodies, n = 60, 400
    i, j = np.triu_indices(n_bodies, 1)
    pick = np.sort(rng.choice(len(i), n, replace=False))
    for order in ("sorted", "shuffled"):
        ab = np.stack([i[pick], j[pick]], axis=1)
        if order == "shuffled":
            ab = ab[rng.permutation(n)]
            ab[::3] = ab[::3, ::-1]
        near = np.zeros((n + 7, 3), dtype=np.int64)
        near[7:, 1:] = ab
        R = rng.normal(size=4 * SOA_STRIDE) * 10.0 ** rng.integers(-8, 3, 4 * SOA_STRIDE)
        f0 = rng.normal(size=(n_bodies, 3))
        f1, f2 = f0.copy(), f0.copy()
        scatter(near, 7, n, R, f1)
        pair_by_pair(near, 7, n, R, f2)
        assert f1.tobytes() == f2.tobytes(), order
        assert not np.array_equal(f1, f0)
    f3 = f0.copy()
    scatter(near, 7, 0, R, f3)                              # an empty chunk changes nothing
    assert f3.tobytes() == f0.tobytes()


def _health_before(gear, grain, mass):
    """Simulation.health's checks as numpy formulas (before 2026-12-25): finite, the largest
    distance of a grain body from the centre, the largest grain centre-of-mass speed (cm per δt)."""
    sel = grain >= 0
    r = np.hypot(gear[0, sel, 0], gear[0, sel, 1])
    m = mass[sel]
    gm = np.bincount(grain[sel], weights=m)
    vx = np.bincount(grain[sel], weights=m * gear[1, sel, 0]) / gm
    vy = np.bincount(grain[sel], weights=m * gear[1, sel, 1]) / gm
    return bool(np.all(np.isfinite(gear[:2]))), float(r.max()), float(np.sqrt(vx * vx + vy * vy).max())


@pytest.mark.parametrize("seed", range(3))
def test_grain_scan_is_the_health_checks(seed):
    """models.common.health.grain_scan (one pass for Simulation.health and max_grain_speed) gives the numpy
    formulas' values bit for bit on random states of 4-body grains and wall bodies (grain −1), and
    flags NaN and ±inf in positions and velocities (gear[0:2]) but not in higher derivatives."""
    from drumsim.models.common.health import grain_scan

    rng = np.random.default_rng(seed)
    n = 403
    grain = np.repeat(np.arange(90), 4)
    grain = np.concatenate([grain, -np.ones(n - len(grain), dtype=np.int64)])
    rng.shuffle(grain[:360])
    mass = rng.uniform(0.01, 0.05, n)
    gear = rng.normal(size=(6, n, 3)) * np.array([1.0, 1e-4, 1e-8, 0, 0, 0])[:, None, None]
    gear[0, grain < 0, :2] *= 5.0                      # the wall, farther out than any grain
    got = grain_scan(gear, grain, mass)
    want = _health_before(gear, grain, mass)
    assert got[0] is True and want[0]
    assert got[1] == want[1] and got[2] == want[2] and got[2] > 0
    for d, c, bad in ((0, 0, np.nan), (0, 2, np.inf), (1, 1, -np.inf), (1, 2, np.nan)):
        g = gear.copy()
        g[d, 17, c] = bad
        assert grain_scan(g, grain, mass)[0] is False
    g = gear.copy()
    g[3, 17, 0] = np.nan                                # not a position or a velocity
    assert grain_scan(g, grain, mass)[0] is True
    assert grain_scan(gear, -np.ones(n, dtype=np.int64), mass)[1:] == (0.0, 0.0)
    g = gear.copy()
    g[1, 17, 0] = np.nan                                # a NaN speed is the maximum, as in numpy
    assert np.isnan(grain_scan(g, grain, mass)[2]) and np.isnan(_health_before(g, grain, mass)[2])


def test_octagons_apart_xy_is_the_octagon_test_on_frames_box_with_nan():
    """With a NaN coordinate frames' folds skip it (from ±1e300) where a plain min would not:
    octagons_apart_xy folds the same way, so its outcome is still that of the test on box."""
    from drumsim.models.squares.octagon import octagons_apart_xy

    rng = np.random.default_rng(12)
    gear, verts, rb = _bodies(rng, 60)
    gear[0, 5, 0] = np.nan
    verts = verts.copy()
    verts[9, 1, 1] = np.nan
    h = E.dop_half_margin(np.nan_to_num(verts))
    wv, box = _octagons(gear, verts, h)
    for a in (5, 9):
        for b in range(60):
            if b != a:
                want = E.boxes_apart(box, a, b) or E.diagonals_apart(box, a, b)
                assert octagons_apart_xy(*wv[a].ravel(), *wv[b].ravel(), h) == want
                assert octagons_apart_xy(*wv[b].ravel(), *wv[a].ravel(), h) == (
                    E.boxes_apart(box, b, a) or E.diagonals_apart(box, b, a))


def test_near_due_is_update_nears_rule_nan_included():
    """engine.near_due, the rule the serial step makes the octagons by, is update_near's: stale, or
    near_moved's bound not below NEAR_SLACK·2·prm[P_NEAR]; a NaN bound makes the list anew."""
    prm = np.zeros(K.P_NEAR + 1)
    prm[K.P_NEAR] = 0.002
    edge = E.NEAR_SLACK * 2.0 * 0.002
    assert E.near_due(prm, True, 0.0)
    assert not E.near_due(prm, False, 0.0) and not E.near_due(prm, False, np.nextafter(edge, 0.0))
    assert E.near_due(prm, False, edge) and E.near_due(prm, False, np.inf) and E.near_due(prm, False, np.nan)

"""The squares model's step loop: neighbours → forces → Gear, one Numba call for many steps.

One call of ``advance_*`` runs ``nsteps`` steps without returning to Python, so the cost per step is
the kernels' alone. Each step calls a handful of per-step kernels that loop over all bodies, pairs or
links; inside those loops only scalar functions are called (contact_force_xy, link_force): passing
arrays into a function per item makes Numba reference-count them, which costs more than the physics.
Contacts go through structure-of-arrays blocks: the step gathers the pairs of its near list (the
listed pairs whose bounding octagons were close when it was made) into columns, and the branch-free
overlap-and-force kernel runs over them on SIMD lanes, cutting the pairs whose octagons do not meet
(contact_forces_cut_soa); the API's evaluation gathers the listed pairs whose octagons meet.

Two builds: ``advance_serial`` adds every pair's and link's force straight into the per-body array
(one thread, in the canonical pair order); ``advance_parallel`` computes per-pair and per-link rows
over Numba's threads and then gathers them per body through CSR indices in a fixed order, so no
parallel loop scatters into shared arrays and the sums do not depend on the number of threads. The
two agree to round-off. The parallel kernels are distinct functions from the serial ones because
Numba's disk cache can hand a ``parallel=True`` build the serial code of the same function (docs/ARCHITECTURE.md, "Pitfalls").

Array arguments (N bodies, L links, K pair capacity, T threads); units CGS:

    gear [6, N, 3]        Gear stack of (x, y, φ)                                 (integrate.py)
    inv_mass, inv_inertia [N]   1/g and 1/(g·cm²); 0 for driven bodies
    mass [N]              g (gravity)
    verts [N, 3, 2]       body-frame vertices (cm); zeros for disks
    rb [N]                bounding radius (cm); the disk radius for disks
    size [N]              grain size (cm) setting tolerances and overlap ratios
    grain, species [N]    int64
    driven [D]            indices of driven wall bodies; drive_ref [D, 3] their (x, y, φ) at phase 0
    link_ij [L, 2], link_start [N+1], link_entries [2L]; link_blk [B, 9·W] static parameter blocks
                          of link_par, lX [S, 14·W], lR [S, 5·W] link scratch   (beams.py)
    pairs [K, 2], body_start [N+1], body_entries [2K], nl_ref [N, 2]; nl_int [4]: npairs, ncell, rebuilds, overflow
    cell_start, cell_next, cell_tmp   neighbour scratch
    wv [N, 3, 2]          world vertices scratch
    box [N, BOX_COLS]     cos φ, sin φ, bounding box and diagonal extents of every body, scratch
                          (the serial step makes it only when its near list is made anew: boxes)
    trig [2, N]           cos φ, sin φ scratch (contiguous rows, for the SIMD loop body_trig; the
                          link gather reads them here)
    cand [S, C], pX [S, 17·W], pR [S, 7·W]   pair blocks (cand: the evaluation's indices of its pairs;
                          the step's blocks are the near rows in order):
                          inputs and results, S slots of C = SOA_CHUNK columns with rows
                          W = SOA_STRIDE apart (contact.contact_forces_soa)
    near [K, 3], near_count [K // SOA_CHUNK + 1], near_ref [N, 3] (cm, rad), near_int [2]
                          the near list: per chunk of listed pairs, rows (k, a, b) of the pairs whose
                          octagons were within 2·prm[P_NEAR] at near_ref (update_near)
    im3 [2, N, 3]         per-coordinate inverse masses of the flat Gear passes (1/g, 1/(g·cm²))
    pair_out [K, 7]       per pair: fbx, fby, ta, tb, Q, depth ratio, fallback
    link_out [L, 5]       per link: fax, fay, ta, tb, energy
    force [N, 3]          total force (dyn) and torque (dyn·cm) per body at the last evaluation
    prm [NPRM]            step parameters (models/common/constants.py, P_*)
    clock [2]             (phase = ∫Ω dt, rad; unused)
"""

from numba import njit, prange

from ...integrate import (correct_flat, correct_predict, fill_inverse_masses, gear_range, predict_flat,
                          predict_parallel)
from ...geometry import COLLINEAR_TOL
from ...simd_math import sincos
from ..common.constants import (CONTACT_PAPER, P_CDAMP, P_DOP, P_DRAG, P_DT, P_GT, P_GX, P_GY, P_KT, P_LAW, P_MU,
                                P_NEAR, P_OMEGA, P_SKIN, P_Y, STATUS_OK)
from ..common.drive import drive_all
from ..common.gather import gather_parallel
from ..common.rebuild import maybe_rebuild, maybe_rebuild_history
from .beams import LINK_OUT_ROWS, link_forces_soa
from .contact import OUT_ROWS, SOA_CHUNK, SOA_STRIDE, contact_forces_cut_soa, contact_forces_soa
from .friction import frictional_forces_cut_soa, frictional_forces_soa

# the parallel step's force lanes (advance_parallel), each with its own buffer and scratch slot:
# the sums depend on this number, not on the thread count
LANES = 4
# the parallel step's last region takes the bodies in blocks of this many, each corrected and
# predicted by the flat passes (integrate.gear_range, which vectorise)
BODY_BLOCK = 64
# up to this many listed pairs the box test is a branch (gather_pair_block_branchy): the branch
# predictor learns its outcomes, which change little from one step to the next; beyond, it cannot,
# and the branch-free compaction (gather_pair_block) is faster. Measured on the 2-vCPU Xeon of
# docs/PERFORMANCE.md between 6,000 (branch 5.4, compaction 5.8 ns per pair) and 26,000 pairs
# (10.0 against 6.0; scripts/profile_step.py prints both for a case). The two give the same
# blocks, so the choice changes no result.
PREDICTABLE_PAIRS = 12_000
# box [N, BOX_COLS] per body (frames): cos φ, sin φ, x_min, x_max, y_min, y_max, then the extents
# along the two diagonals, (x + y)_min, (x + y)_max, (x − y)_min, (x − y)_max (cm), each widened by
# prm[P_DOP]: with them the pair test is an octagon (8-DOP) instead of a box, which stops about 60 %
# of the box-passing pairs that do not overlap before the contact kernel (docs/PERFORMANCE.md,
# 2026-12-20, issue 22)
BOX_COLS = 10
# a pair is stopped by a diagonal only when its extents are apart by more than DOP_MARGIN plus four
# times the contact kernel's collinear-edge tolerance times the longest edge (dop_half_margin): far
# above the round-off of x ± y, and above the gap (≤ 2·COLLINEAR_TOL·edge) across which the kernel
# can still count two triangles as touching along a shared edge line (geometry.tri_overlap_xy), so
# every pair stopped is one the kernel gives exactly zero (tests/test_speed_paths.py)
DOP_MARGIN = 1e-7
# The near list (near, near_count; docs/PERFORMANCE.md, 2026-12-24 and 2026-12-25): the listed
# pairs whose octagons are at most 2·m apart, m = prm[P_NEAR] = NEAR_MARGIN × grains.size_min. It
# is made from the pair list when that is rebuilt, at the start of every advance call, and when
# two bodies' octagons may have come 2m closer since (near_moved: the two largest shifts); until
# then no pair outside it can meet, so the step gathers it alone (a third of the listed pairs),
# computes every pair of it and cuts those whose octagons do not meet (contact_forces_cut_soa):
# the forces of the whole list's blocks, bit for bit. Larger m: a longer list, made less often;
# 0.02 (m = 0.002 cm at the default grains) was 1–9 % faster per step than 0.05 on the paper
# protocol's states at Ω = 0.1 and 1.3 s⁻¹, never slower, where the list is made every ~140 and
# ~4 steps; 0.015 and 0.01 gained more at 0.1 s⁻¹ and nothing at 1.3 (scripts/near_margin.py,
# docs/PERFORMANCE.md, 2026-12-25).
NEAR_MARGIN = 0.02
# a body's octagon moves by at most |Δx| + |Δy| + NEAR_ROT·rb·|Δφ| along x, y, x + y and x − y: a
# vertex at distance ≤ rb from the centroid turns through a chord ≤ rb·|Δφ|, which changes x + y
# or x − y by at most √2 times its length
NEAR_ROT = 1.5
# the list is made anew once that bound reaches this fraction of 2m: the rest covers the round-off
# of the octagons' extents (~1e-16 of the coordinates) with room to spare
NEAR_SLACK = 0.99


def dop_half_margin(verts):
    """prm[P_DOP] (cm) for bodies with body-frame vertices verts [N, 3, 2] (cm): half the octagon
    test's margin, DOP_MARGIN / 2 + 2·COLLINEAR_TOL·(the longest edge)."""
    import numpy as np

    edges = verts - np.roll(verts, 1, axis=1)
    longest = float(np.sqrt((edges ** 2).sum(axis=2)).max()) if len(verts) else 0.0
    return 0.5 * DOP_MARGIN + 2.0 * COLLINEAR_TOL * longest


@njit(cache=True, error_model="numpy")
def body_trig(gear, cos_out, sin_out):
    """cos φ and sin φ of every body into cos_out, sin_out [N] (contiguous), on SIMD lanes: libm's
    sin and cos cost more than the rest of frames together."""
    for i in range(gear.shape[1]):
        s, c = sincos(gear[0, i, 2])
        cos_out[i] = c
        sin_out[i] = s


@njit(cache=True, inline="always")
def _frame_vertices(i, gear, verts, wv, mass, prm, force, trig):
    """Body i's world vertices into wv and its external force into force (frames without the box)."""
    c = trig[0, i]
    s = trig[1, i]
    x = gear[0, i, 0]
    y = gear[0, i, 1]
    for k in range(3):
        vx = verts[i, k, 0]
        vy = verts[i, k, 1]
        wv[i, k, 0] = x + c * vx - s * vy
        wv[i, k, 1] = y + s * vx + c * vy
    # (no division once the settling drag is off, as after settling: m·0/δt is 0.0 itself)
    drag = mass[i] * prm[P_DRAG] / prm[P_DT] if prm[P_DRAG] != 0.0 else 0.0
    force[i, 0] = mass[i] * prm[P_GX] - drag * gear[1, i, 0]
    force[i, 1] = mass[i] * prm[P_GY] - drag * gear[1, i, 1]
    force[i, 2] = 0.0


@njit(cache=True, inline="always")
def _frame_box(i, wv, box, prm, trig):
    """Body i's row of box from its world vertices wv and trig (frames' box: the extents folded
    from ±1e300 over the vertices in order)."""
    x0 = 1e300
    x1 = -1e300
    y0 = 1e300
    y1 = -1e300
    u0 = 1e300
    u1 = -1e300
    v0 = 1e300
    v1 = -1e300
    for k in range(3):
        px = wv[i, k, 0]
        py = wv[i, k, 1]
        x0 = min(x0, px)
        x1 = max(x1, px)
        y0 = min(y0, py)
        y1 = max(y1, py)
        u0 = min(u0, px + py)
        u1 = max(u1, px + py)
        v0 = min(v0, px - py)
        v1 = max(v1, px - py)
    box[i, 0] = trig[0, i]
    box[i, 1] = trig[1, i]
    box[i, 2] = x0
    box[i, 3] = x1
    box[i, 4] = y0
    box[i, 5] = y1
    h = prm[P_DOP]
    box[i, 6] = u0 - h
    box[i, 7] = u1 + h
    box[i, 8] = v0 - h
    box[i, 9] = v1 + h


@njit(cache=True, inline="always")
def _frame(i, gear, verts, wv, box, mass, prm, force, trig):
    """frames for body i (shared by the serial and parallel loops)."""
    _frame_vertices(i, gear, verts, wv, mass, prm, force, trig)
    _frame_box(i, wv, box, prm, trig)


@njit(cache=True)
def boxes(wv, box, prm, trig):
    """frames' box [N, BOX_COLS] of every body from its world vertices wv [N, 3, 2] (cm) and trig
    [2, N]: the serial step makes it only when the near list is made anew (near_due), the one step
    that reads it."""
    for i in range(wv.shape[0]):
        _frame_box(i, wv, box, prm, trig)


@njit(cache=True)
def frames(gear, verts, wv, box, mass, prm, force, trig):
    """World vertices wv [N, 3, 2] of every body; box [N, BOX_COLS] = cos φ, sin φ, the axis-aligned
    bounding box (x_min, x_max, y_min, y_max, cm) and the extents along the diagonals (min and max
    of x + y, of x − y, cm, widened by prm[P_DOP]); force [N, 3] set to the external forces: gravity, and the settling
    drag −m·c·v (only while the placed rows settle). trig [2, N] scratch."""
    body_trig(gear, trig[0], trig[1])
    for i in range(gear.shape[1]):
        _frame(i, gear, verts, wv, box, mass, prm, force, trig)


@njit(cache=True, parallel=True)
def frames_parallel(gear, verts, wv, box, mass, prm, force, trig):
    """``frames`` over Numba's threads."""
    body_trig(gear, trig[0], trig[1])
    for i in prange(gear.shape[1]):
        _frame(i, gear, verts, wv, box, mass, prm, force, trig)


@njit(cache=True, error_model="numpy")
def frames_moved(gear, verts, wv, mass, prm, force, trig, nl_ref, near_ref, rb):
    """``frames`` without the box (trig, wv, force; ``boxes`` makes the box when the near list
    needs it), and in the same pass over the bodies the two lists' motion checks: returns
    (the largest squared displacement since the pair list's build, nl_ref [N, 2], cm², as
    rebuild._moved computes it; near_moved's bound since the near list's, near_ref [N, 3], cm).
    The serial step's: one pass over the bodies instead of three."""
    body_trig(gear, trig[0], trig[1])
    d2max = 0.0
    d1 = 0.0
    d2 = 0.0
    for i in range(gear.shape[1]):
        _frame_vertices(i, gear, verts, wv, mass, prm, force, trig)
        dx = gear[0, i, 0] - nl_ref[i, 0]
        dy = gear[0, i, 1] - nl_ref[i, 1]
        r2 = dx * dx + dy * dy
        d2max = r2 if r2 > d2max else d2max
        d = _near_shift(gear, near_ref, rb, i)
        d2 = max(d2, min(d, d1))
        d1 = max(d1, d)
    return d2max, d1 + d2


@njit(cache=True, inline="always")
def _gather_column(X, m, a, b, gear, wv, size):
    """Column m of a pair block X [17·SOA_STRIDE]: the world vertices of bodies a and b, their
    centroids and the smaller size (rows as in contact.contact_forces_soa)."""
    C = SOA_STRIDE
    X[m] = wv[a, 0, 0]
    X[C + m] = wv[a, 0, 1]
    X[2 * C + m] = wv[a, 1, 0]
    X[3 * C + m] = wv[a, 1, 1]
    X[4 * C + m] = wv[a, 2, 0]
    X[5 * C + m] = wv[a, 2, 1]
    X[6 * C + m] = wv[b, 0, 0]
    X[7 * C + m] = wv[b, 0, 1]
    X[8 * C + m] = wv[b, 1, 0]
    X[9 * C + m] = wv[b, 1, 1]
    X[10 * C + m] = wv[b, 2, 0]
    X[11 * C + m] = wv[b, 2, 1]
    X[12 * C + m] = gear[0, a, 0]
    X[13 * C + m] = gear[0, a, 1]
    X[14 * C + m] = gear[0, b, 0]
    X[15 * C + m] = gear[0, b, 1]
    X[16 * C + m] = min(size[a], size[b])


@njit(cache=True, inline="always")
def boxes_apart(box, a, b):
    """True when the bounding boxes of bodies a and b do not meet (box [N, BOX_COLS] from frames).
    Written with | (no short cut) so that it compiles to selects."""
    return (box[a, 2] > box[b, 3]) | (box[b, 2] > box[a, 3]) | (box[a, 4] > box[b, 5]) | (box[b, 4] > box[a, 5])


@njit(cache=True, inline="always")
def diagonals_apart(box, a, b):
    """True when the extents of bodies a and b along a diagonal (x + y or x − y), each widened by
    prm[P_DOP] in frames, do not meet: with boxes_apart, the octagon test."""
    return (box[a, 6] > box[b, 7]) | (box[b, 6] > box[a, 7]) | (box[a, 8] > box[b, 9]) | (box[b, 8] > box[a, 9])


@njit(cache=True)
def gather_pair_block_branchy(pairs, lo, hi, gear, wv, box, size, cand, X):
    """``gather_pair_block`` with the octagon test as a branch: the same block, bit for bit. Faster
    while the pair list is short enough for the branch predictor to learn the test's outcomes from
    one step to the next (they change little between steps); see PREDICTABLE_PAIRS."""
    m = 0
    for k in range(lo, hi):
        a = pairs[k, 0]
        b = pairs[k, 1]
        if boxes_apart(box, a, b) or diagonals_apart(box, a, b):
            continue
        cand[m] = k
        _gather_column(X, m, a, b, gear, wv, size)
        m += 1
    return m


@njit(cache=True)
def gather_pair_block(pairs, lo, hi, gear, wv, box, size, cand, X):
    """Structure-of-arrays block of the listed pairs lo..hi−1 whose bounding octagons overlap
    (boxes_apart, diagonals_apart): their indices into cand[0:m] and their vertices, centroids and
    sizes into columns 0..m−1 of X (rows as in contact.contact_forces_soa). Returns m. Keeps the
    pair order. A pair left out is one whose triangles are apart by more than the margin
    (dop_half_margin), for which the contact kernel gives exactly zero, so the forces are the same
    bits as with every pair in the block.

    Three passes: the box test compacts the passing indices without a branch, the diagonal test
    compacts those again, then their data are gathered. Bounding boxes are tighter than the list's
    circles for triangles, and about half of the listed pairs stop at the box test, at random: as
    a branch the test is mispredicted every other pair once the list is too long for the
    predictor to learn its pattern (11.1 against 6.2 ns per
    listed pair at 54,000 pairs, 10.0 against 6.0 at 26,000; at 6,000 the branch wins, 5.4 against
    5.8: gather_pair_block_branchy, PREDICTABLE_PAIRS; scripts/profile_step.py, docs/PERFORMANCE.md).
    """
    m = 0
    for k in range(lo, hi):
        a = pairs[k, 0]
        b = pairs[k, 1]
        miss = boxes_apart(box, a, b)
        cand[m] = k
        m += 0 if miss else 1
    # the diagonals only for the pairs whose boxes meet (about half): compacted in place
    m1 = m
    m = 0
    for i in range(m1):
        k = cand[i]
        miss = diagonals_apart(box, pairs[k, 0], pairs[k, 1])
        cand[m] = k
        m += 0 if miss else 1
    for i in range(m):
        k = cand[i]
        a = pairs[k, 0]
        b = pairs[k, 1]
        _gather_column(X, i, a, b, gear, wv, size)
    return m


@njit(cache=True, inline="always")
def octagons_apart_by(box, a, b, gap):
    """True when the octagons of bodies a and b (box [N, BOX_COLS] from frames) are more than gap
    (cm) apart along x, y, x + y or x − y."""
    return ((box[a, 2] - box[b, 3] > gap) | (box[b, 2] - box[a, 3] > gap) | (box[a, 4] - box[b, 5] > gap)
            | (box[b, 4] - box[a, 5] > gap) | (box[a, 6] - box[b, 7] > gap) | (box[b, 6] - box[a, 7] > gap)
            | (box[a, 8] - box[b, 9] > gap) | (box[b, 8] - box[a, 9] > gap))


@njit(cache=True, inline="always")
def _near_shift(gear, near_ref, rb, i):
    """How far (cm) body i's octagon can have moved along x, y, x + y or x − y since near_ref
    [N, 3] (x, y, φ at the near list's making): |Δx| + |Δy| + NEAR_ROT·rb·|Δφ|."""
    return (abs(gear[0, i, 0] - near_ref[i, 0]) + abs(gear[0, i, 1] - near_ref[i, 1])
            + NEAR_ROT * rb[i] * abs(gear[0, i, 2] - near_ref[i, 2]))


@njit(cache=True, error_model="numpy")
def near_moved(gear, near_ref, rb):
    """The bound (cm) on how much closer any two bodies' octagons can have come along x, y, x + y
    or x − y since near_ref [N, 3]: the sum of the two largest _near_shift over the bodies (a pair
    closes by at most the shifts of its two bodies). No early exit and no branch, so that the loop
    vectorises."""
    d1 = 0.0
    d2 = 0.0
    for i in range(gear.shape[1]):
        d = _near_shift(gear, near_ref, rb, i)
        d2 = max(d2, min(d, d1))
        d1 = max(d1, d)
    return d1 + d2


@njit(cache=True)
def build_near(pairs, npairs, box, gap, near, near_count, hist, zero_hist):
    """The near list of the listed pairs 0..npairs−1: for chunk c of SOA_CHUNK listed pairs, the
    listed pairs whose octagons are at most ``gap`` (cm) apart, in list order, as rows (k, a, b)
    (index into pairs, the two bodies) of near[c·SOA_CHUNK : c·SOA_CHUNK + near_count[c]]
    (near [K, 3], near_count [K // SOA_CHUNK + 1]); the bodies are copied so that the step reads
    them without going through pairs.
    With ``zero_hist`` the frictional history hist [K, 2] of the pairs left out is set to 0, as the
    step sets it for every listed pair that does not touch."""
    for c in range((npairs + SOA_CHUNK - 1) // SOA_CHUNK):
        lo = c * SOA_CHUNK
        hi = min(lo + SOA_CHUNK, npairs)
        j = lo
        for k in range(lo, hi):
            a = pairs[k, 0]
            b = pairs[k, 1]
            far = octagons_apart_by(box, a, b, gap)
            near[j, 0] = k
            near[j, 1] = a
            near[j, 2] = b
            j += 0 if far else 1
        near_count[c] = j - lo
        if zero_hist:
            p = lo
            for k in range(lo, hi):
                if p < j and near[p, 0] == k:
                    p += 1
                else:
                    hist[k, 0] = 0.0
                    hist[k, 1] = 0.0


@njit(cache=True, inline="always")
def near_due(prm, stale, moved):
    """Whether update_near makes the near list anew: ``stale``, or near_moved's bound ``moved`` (cm)
    has reached NEAR_SLACK·2·prm[P_NEAR] (or is NaN: written as "not below", so a NaN state makes it
    anew, as it always has)."""
    return stale or not moved < NEAR_SLACK * 2.0 * prm[P_NEAR]


@njit(cache=True)
def update_near(gear, pairs, npairs, box, prm, near, near_count, near_ref, near_int, stale, moved, hist,
                zero_hist):
    """Make the near list anew (build_near, gap 2·prm[P_NEAR]) when ``stale`` (the pair list was
    just rebuilt, or the advance call is new) or when ``moved``, near_moved's bound at this state
    (cm), reaches NEAR_SLACK·2·prm[P_NEAR]; near_ref [N, 3] takes the positions it was made at.
    near_int [2]: lists made, and the pairs in the latest (statistics)."""
    if not near_due(prm, stale, moved):
        return
    build_near(pairs, npairs, box, 2.0 * prm[P_NEAR], near, near_count, hist, zero_hist)
    for i in range(gear.shape[1]):
        near_ref[i, 0] = gear[0, i, 0]
        near_ref[i, 1] = gear[0, i, 1]
        near_ref[i, 2] = gear[0, i, 2]
    near_int[0] += 1
    total = 0
    for c in range((npairs + SOA_CHUNK - 1) // SOA_CHUNK):
        total += near_count[c]
    near_int[1] = total


@njit(cache=True)
def gather_near_all(near, lo, n, gear, wv, size, X):
    """Columns 0..n−1 of X [17·SOA_STRIDE] from the near rows near[lo:lo+n] (one chunk of the
    near list), every row, in list order: no pair test, so the loop has no data-dependent branch
    and its loads run ahead (contact_forces_cut_soa then zeroes the columns the test would have
    left out)."""
    for i in range(n):
        _gather_column(X, i, near[lo + i, 1], near[lo + i, 2], gear, wv, size)


@njit(cache=True, inline="always")
def _near_scatter(near, lo, n, R, force):
    """Add the forces of a near chunk's block (R rows 0–3, columns 0..n−1 = near rows lo..lo+n−1)
    into force [N, 3], in list order. Over a run of consecutive pairs with the same first body a
    (the list is sorted by a: neighbors.build_pairs) only the sums on a are kept in registers and
    stored at the run's end: no pair of the run has b = a, so these are the same operations in
    the same order as adding into force[a] pair by pair, without the store and reload between."""
    C = SOA_STRIDE
    if n == 0:
        return
    cur = near[lo, 1]
    sx = force[cur, 0]
    sy = force[cur, 1]
    sz = force[cur, 2]
    for i in range(n):
        a = near[lo + i, 1]
        b = near[lo + i, 2]
        if a != cur:
            force[cur, 0] = sx
            force[cur, 1] = sy
            force[cur, 2] = sz
            cur = a
            sx = force[a, 0]
            sy = force[a, 1]
            sz = force[a, 2]
        fbx = R[i]
        fby = R[C + i]
        sx -= fbx
        sy -= fby
        sz += R[2 * C + i]
        force[b, 0] += fbx
        force[b, 1] += fby
        force[b, 2] += R[3 * C + i]
    force[cur, 0] = sx
    force[cur, 1] = sy
    force[cur, 2] = sz


@njit(cache=True, inline="always")
def _block_forces(pairs, m, Y, cand, X, R, force):
    """The contact forces of a gathered block of m pairs (columns of X, their indices in cand),
    computed on SIMD lanes into R and added into force [N, 3] in block order."""
    C = SOA_STRIDE
    contact_forces_soa(m, X, Y, R)
    for i in range(m):
        k = cand[i]
        a = pairs[k, 0]
        b = pairs[k, 1]
        fbx = R[i]
        fby = R[C + i]
        force[a, 0] -= fbx
        force[a, 1] -= fby
        force[a, 2] += R[2 * C + i]
        force[b, 0] += fbx
        force[b, 1] += fby
        force[b, 2] += R[3 * C + i]


@njit(cache=True, inline="always")
def _near_chunk(near, near_count, c, gear, wv, size, prm, inv_dt, X, R, force, hist, paper):
    """Chunk c of the listed pairs through the near list: gather all its near pairs, compute their
    forces on SIMD lanes, cut the ones whose octagons do not meet (contact_forces_cut_soa), add them
    (and under the frictional law write their history: 0 for the cut ones; the pairs outside the
    near list were zeroed when it was made). The same forces and history, bit for bit, as the
    whole list's chunk c, which tests before it gathers (_pair_chunk; tests/test_speed_paths.py)."""
    lo = c * SOA_CHUNK
    n = near_count[c]
    gather_near_all(near, lo, n, gear, wv, size, X)
    if paper:
        contact_forces_cut_soa(n, X, prm[P_Y], prm[P_DOP], R)
    else:
        C = SOA_STRIDE
        for i in range(n):
            _motion_column(X, i, near[lo + i, 0], near[lo + i, 1], near[lo + i, 2], gear, inv_dt, hist)
        frictional_forces_cut_soa(n, X, prm[P_Y], prm[P_CDAMP], prm[P_MU], prm[P_KT], prm[P_GT], prm[P_DT],
                                  prm[P_DOP], R)
        for i in range(n):
            k = near[lo + i, 0]
            hist[k, 0] = R[7 * C + i]
            hist[k, 1] = R[8 * C + i]
    _near_scatter(near, lo, n, R, force)


@njit(cache=True)
def pairs_scatter_near(near, near_count, npairs, gear, wv, size, prm, X, R, force, hist):
    """Contact forces of the listed pairs added into force [N, 3], in pair order, through the near
    list (update_near): the serial step's pairs. Scratch slot 0 of X, R. Under the
    frictional law (prm[P_LAW]) updates hist [K, 2]. The same bits as pairs_scatter over the
    whole list (and, frictional, the step before the near list: tests/test_speed_paths.py)."""
    paper = prm[P_LAW] == CONTACT_PAPER
    inv_dt = 1.0 / prm[P_DT]
    for c in range((npairs + SOA_CHUNK - 1) // SOA_CHUNK):
        _near_chunk(near, near_count, c, gear, wv, size, prm, inv_dt, X[0], R[0], force, hist, paper)


@njit(cache=True, inline="always")
def _pair_chunk(pairs, lo, hi, gear, wv, box, size, Y, cand, X, R, force, branchy):
    """Contact forces of the listed pairs lo..hi−1 added into force [N, 3], in pair order: gather
    the box-overlapping ones into one scratch slot (cand [C], X [17·W], R [7·W]), compute them on
    SIMD lanes, add. ``branchy``: gather with gather_pair_block_branchy (the same block)."""
    if branchy:
        m = gather_pair_block_branchy(pairs, lo, hi, gear, wv, box, size, cand, X)
    else:
        m = gather_pair_block(pairs, lo, hi, gear, wv, box, size, cand, X)
    _block_forces(pairs, m, Y, cand, X, R, force)


@njit(cache=True, inline="always")
def _gather_motion(X, m, pairs, cand, gear, inv_dt, hist):
    """Rows 17–22 of the frictional block (friction.frictional_forces_soa) for its columns 0..m−1:
    v_b − v_a (cm/s), the spins ω_a, ω_b (rad/s) and the pair's stored history ξ (cm)."""
    for i in range(m):
        k = cand[i]
        _motion_column(X, i, k, pairs[k, 0], pairs[k, 1], gear, inv_dt, hist)


@njit(cache=True, inline="always")
def _motion_column(X, i, k, a, b, gear, inv_dt, hist):
    """Rows 17–22 of column i of a frictional block for listed pair k of bodies a, b (_gather_motion)."""
    C = SOA_STRIDE
    X[17 * C + i] = (gear[1, b, 0] - gear[1, a, 0]) * inv_dt
    X[18 * C + i] = (gear[1, b, 1] - gear[1, a, 1]) * inv_dt
    X[19 * C + i] = gear[1, a, 2] * inv_dt
    X[20 * C + i] = gear[1, b, 2] * inv_dt
    X[21 * C + i] = hist[k, 0]
    X[22 * C + i] = hist[k, 1]


@njit(cache=True, parallel=True)
def pairs_rows_frictional_parallel(pairs, npairs, gear, wv, box, size, prm, cand, X, R, pair_out, hist):
    """``pairs_rows_parallel`` under the frictional law, reading hist [K, 2] (the stored history of
    this list's pairs) and changing nothing: the evaluation of the API and the observables."""
    nchunks = (npairs + SOA_CHUNK - 1) // SOA_CHUNK
    nslots = X.shape[0]
    inv_dt = 1.0 / prm[P_DT]
    for t in prange(nslots):
        for c in range(t, nchunks, nslots):
            lo = c * SOA_CHUNK
            hi = min(lo + SOA_CHUNK, npairs)
            m = gather_pair_block(pairs, lo, hi, gear, wv, box, size, cand[t], X[t])
            _gather_motion(X[t], m, pairs, cand[t], gear, inv_dt, hist)
            frictional_forces_soa(m, X[t], prm[P_Y], prm[P_CDAMP], prm[P_MU], prm[P_KT], prm[P_GT], prm[P_DT],
                                  R[t])
            for k in range(lo, hi):
                for col in range(OUT_ROWS):
                    pair_out[k, col] = 0.0
            for i in range(m):
                k = cand[t, i]
                for col in range(OUT_ROWS):
                    pair_out[k, col] = R[t, col * SOA_STRIDE + i]


@njit(cache=True)
def pairs_scatter(pairs, npairs, gear, wv, box, size, Y, cand, X, R, force):
    """Contact forces of the listed pairs added into force [N, 3], in pair order. Works through
    chunks of SOA_CHUNK listed pairs: gather the box-overlapping ones into the scratch block
    (cand [S, C], X [S, 17·W], R [S, 7·W], C = SOA_CHUNK, W = SOA_STRIDE; slot 0 is used),
    compute them on SIMD lanes, add."""
    branchy = npairs <= PREDICTABLE_PAIRS
    for lo in range(0, npairs, SOA_CHUNK):
        _pair_chunk(pairs, lo, min(lo + SOA_CHUNK, npairs), gear, wv, box, size, Y, cand[0], X[0], R[0], force,
                    branchy)


@njit(cache=True, parallel=True)
def pairs_rows_parallel(pairs, npairs, gear, wv, box, size, Y, cand, X, R, pair_out):
    """Per pair k: pair_out[k] = (fbx, fby, ta, tb, Q, depth ratio, fallback), over Numba's threads.
    Scratch slot t (of cand [S, C], X [S, 17·W], R [S, 7·W]) takes chunks t, t + S, …; each chunk
    of listed pairs is computed as in pairs_scatter and owns its rows of pair_out."""
    nchunks = (npairs + SOA_CHUNK - 1) // SOA_CHUNK
    nslots = X.shape[0]
    for t in prange(nslots):
        for c in range(t, nchunks, nslots):
            lo = c * SOA_CHUNK
            hi = min(lo + SOA_CHUNK, npairs)
            m = gather_pair_block(pairs, lo, hi, gear, wv, box, size, cand[t], X[t])
            contact_forces_soa(m, X[t], Y, R[t])
            for k in range(lo, hi):
                for col in range(OUT_ROWS):
                    pair_out[k, col] = 0.0
            for i in range(m):
                k = cand[t, i]
                for col in range(OUT_ROWS):
                    pair_out[k, col] = R[t, col * SOA_STRIDE + i]


@njit(cache=True)
def gather_link_block(link_ij, lo, n, gear, trig, inv_dt, X):
    """Body state of links lo..lo+n−1 into columns 0..n−1 of a link block X [14·SOA_STRIDE]
    (rows as in beams.link_forces_soa; cos φ and sin φ from trig [2, N], frames' body_trig)."""
    C = SOA_STRIDE
    for i in range(n):
        a = link_ij[lo + i, 0]
        b = link_ij[lo + i, 1]
        X[i] = gear[0, a, 0]
        X[C + i] = gear[0, a, 1]
        X[2 * C + i] = trig[0, a]
        X[3 * C + i] = trig[1, a]
        X[4 * C + i] = gear[1, a, 0] * inv_dt
        X[5 * C + i] = gear[1, a, 1] * inv_dt
        X[6 * C + i] = gear[1, a, 2] * inv_dt
        X[7 * C + i] = gear[0, b, 0]
        X[8 * C + i] = gear[0, b, 1]
        X[9 * C + i] = trig[0, b]
        X[10 * C + i] = trig[1, b]
        X[11 * C + i] = gear[1, b, 0] * inv_dt
        X[12 * C + i] = gear[1, b, 1] * inv_dt
        X[13 * C + i] = gear[1, b, 2] * inv_dt


@njit(cache=True, inline="always")
def _link_block(link_ij, c, link_blk, gear, trig, inv_dt, X, R, force):
    """Beam forces of link block c (links c·SOA_CHUNK …) added into force [N, 3], in link order,
    with one scratch slot (X [14·W], R [5·W])."""
    C = SOA_STRIDE
    lo = c * SOA_CHUNK
    n = min(SOA_CHUNK, link_ij.shape[0] - lo)
    gather_link_block(link_ij, lo, n, gear, trig, inv_dt, X)
    link_forces_soa(n, X, link_blk[c], R)
    for i in range(n):
        a = link_ij[lo + i, 0]
        b = link_ij[lo + i, 1]
        fax = R[i]
        fay = R[C + i]
        force[a, 0] += fax
        force[a, 1] += fay
        force[a, 2] += R[2 * C + i]
        force[b, 0] -= fax
        force[b, 1] -= fay
        force[b, 2] += R[3 * C + i]


@njit(cache=True)
def links_scatter(link_ij, link_blk, gear, trig, inv_dt, lX, lR, force):
    """Beam forces of every link added into force [N, 3], in link order, block by block: gather the
    state (lX [S, 14·W], slot 0), compute on SIMD lanes with the static parameter blocks
    link_blk [B, 9·W] (lR [S, 5·W]), add."""
    for c in range((link_ij.shape[0] + SOA_CHUNK - 1) // SOA_CHUNK):
        _link_block(link_ij, c, link_blk, gear, trig, inv_dt, lX[0], lR[0], force)


@njit(cache=True, parallel=True)
def links_rows_parallel(link_ij, link_blk, gear, trig, inv_dt, lX, lR, link_out):
    """Per link l: link_out[l] = (fax, fay, ta, tb, energy), over Numba's threads; scratch slot t
    takes blocks t, t + S, … as in pairs_rows_parallel."""
    nl = link_ij.shape[0]
    nblocks = (nl + SOA_CHUNK - 1) // SOA_CHUNK
    nslots = lX.shape[0]
    for t in prange(nslots):
        for c in range(t, nblocks, nslots):
            lo = c * SOA_CHUNK
            n = min(SOA_CHUNK, nl - lo)
            gather_link_block(link_ij, lo, n, gear, trig, inv_dt, lX[t])
            link_forces_soa(n, lX[t], link_blk[c], lR[t])
            for i in range(n):
                for col in range(LINK_OUT_ROWS):
                    link_out[lo + i, col] = lR[t, col * SOA_STRIDE + i]


@njit(cache=True, parallel=True)
def forces_lanes_parallel(near, near_count, npairs, gear, wv, trig, size, prm, pX, pR, link_ij, link_blk, inv_dt, lX,
                          lR, lane_force, hist):
    """The parallel step's force region: the pair chunks (through the near list, _near_chunk) and
    link blocks dealt to LANES lanes (chunk c to lane c mod LANES), each adding into its own force
    buffer lane_force [LANES, N, 3] with its own scratch slot. Which lane adds what depends on
    LANES and the pair list alone, not on the number of threads or on when the near list was made,
    so the sums (and a resumed run) are the same on any thread count. Under the frictional law
    (prm[P_LAW]) each chunk updates its pairs' rows of hist [K, 2]."""
    nchunks = (npairs + SOA_CHUNK - 1) // SOA_CHUNK
    nblocks = (link_ij.shape[0] + SOA_CHUNK - 1) // SOA_CHUNK
    paper = prm[P_LAW] == CONTACT_PAPER
    for lane in prange(LANES):
        f = lane_force[lane]
        for i in range(f.shape[0]):
            f[i, 0] = 0.0
            f[i, 1] = 0.0
            f[i, 2] = 0.0
        for c in range(lane, nchunks, LANES):
            _near_chunk(near, near_count, c, gear, wv, size, prm, inv_dt, pX[lane], pR[lane], f, hist, paper)
        for c in range(lane, nblocks, LANES):
            _link_block(link_ij, c, link_blk, gear, trig, inv_dt, lX[lane], lR[lane], f)


@njit(cache=True, parallel=True)
def reduce_correct_parallel(force, lane_force, gear, im3, half_dt2, coef, then_predict):
    """The parallel step's last region, over blocks of BODY_BLOCK bodies: force += the lanes' sums
    (lane 0 first), then the corrector, and with ``then_predict`` the next step's predictor, as the
    flat passes over the block (integrate.gear_range; im3 [2, N, 3] from fill_inverse_masses): bit
    for bit the separate calls."""
    n = force.shape[0]
    n3 = 3 * n
    g = gear.reshape((6, n3))
    f = force.reshape(n3)
    inv = im3[0].reshape(n3)
    on = im3[1].reshape(n3)
    for blk in prange((n + BODY_BLOCK - 1) // BODY_BLOCK):
        lo = blk * BODY_BLOCK
        hi = min(lo + BODY_BLOCK, n)
        for i in range(lo, hi):
            for d in range(3):
                s = force[i, d]
                for lane in range(LANES):
                    s += lane_force[lane, i, d]
                force[i, d] = s
        gear_range(g, f, inv, on, half_dt2, coef, lo, hi, True, then_predict)


@njit(cache=True, inline="always")
def _rebuild_list(paper, force_build, gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int,
                  cell_start, cell_next, cell_tmp, hist, pairs_old, hist_old):
    """The step's pair-list check and rebuild (rebuild.maybe_rebuild; under the frictional law
    maybe_rebuild_history, which carries hist across), without the CSR index. Returns the status."""
    if paper:
        return maybe_rebuild(gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int, cell_start,
                             cell_next, cell_tmp, force_build, False)
    return maybe_rebuild_history(gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int, cell_start,
                                 cell_next, cell_tmp, force_build, False, hist, pairs_old, hist_old)


@njit(cache=True)
def advance_serial(nsteps, gear, inv_mass, inv_inertia, mass, verts, rb, size, grain, species,
                   driven, drive_ref, link_ij, link_blk, link_start, link_entries,
                   pairs, body_start, body_entries, nl_ref, nl_int, cell_start, cell_next, cell_tmp,
                   wv, box, trig, cand, pX, pR, lX, lR, pair_out, link_out, force, prm, clock, coef,
                   hist, pairs_old, hist_old, im3, near, near_count, near_ref, near_int):
    """Run nsteps steps on one thread. Returns STATUS_OK or STATUS_OVERFLOW (pair list too small).
    Under the frictional law (prm[P_LAW]) hist [K, 2] holds the listed pairs' tangential
    displacement, carried across rebuilds with the scratch pairs_old [K, 2], hist_old [K, 2].
    im3 [2, N, 3] scratch (integrate.fill_inverse_masses). Each step's corrector and the next
    step's predictor run as one pass (integrate.correct_predict): the same bits as the two apart.
    The pairs go through the near list (update_near; near [K, 3], near_count [K // SOA_CHUNK + 1],
    near_ref [N, 3], near_int [2] scratch), made anew at the start of the call: the same bits as
    through the whole list. frames_moved checks both lists' motion in its pass over the bodies, so
    the pair list is rebuilt after the frames (which do not depend on it) at the same steps as
    before. Only the near list's making reads the octagons (box): they are made (boxes) at the
    steps that make it (near_due), not at every step; the beams read cos φ, sin φ from trig."""
    dt = prm[P_DT]
    inv_dt = 1.0 / dt
    half_dt2 = 0.5 * dt * dt
    omega = prm[P_OMEGA]
    paper = prm[P_LAW] == CONTACT_PAPER
    fill_inverse_masses(inv_mass, inv_inertia, im3)
    half_skin = 0.5 * prm[P_SKIN]
    stale = True
    if nsteps > 0:
        predict_flat(gear)
    for step in range(nsteps):
        clock[0] += omega * dt
        drive_all(gear, driven, drive_ref, clock[0], omega, dt)
        # frames and both lists' motion checks in one pass (the list is not an input of frames)
        d2, dnear = frames_moved(gear, verts, wv, mass, prm, force, trig, nl_ref, near_ref, rb)
        if d2 > half_skin * half_skin:
            st = _rebuild_list(paper, True, gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int,
                               cell_start, cell_next, cell_tmp, hist, pairs_old, hist_old)
            if st != STATUS_OK:
                return st
            stale = True
        if near_due(prm, stale, dnear):   # the box is read only by the near list's making
            boxes(wv, box, prm, trig)
        update_near(gear, pairs, nl_int[0], box, prm, near, near_count, near_ref, near_int, stale, dnear, hist,
                    not paper)
        stale = False
        pairs_scatter_near(near, near_count, nl_int[0], gear, wv, size, prm, pX, pR, force, hist)
        links_scatter(link_ij, link_blk, gear, trig, inv_dt, lX, lR, force)
        if step == nsteps - 1:
            correct_flat(gear, force, im3, half_dt2, coef)
        else:
            correct_predict(gear, force, im3, half_dt2, coef)
    return STATUS_OK


@njit(cache=True)
def advance_parallel(nsteps, gear, inv_mass, inv_inertia, mass, verts, rb, size, grain, species,
                     driven, drive_ref, link_ij, link_blk, link_start, link_entries,
                     pairs, body_start, body_entries, nl_ref, nl_int, cell_start, cell_next, cell_tmp,
                     wv, box, trig, cand, pX, pR, lX, lR, lane_force, force, prm, clock, coef,
                     hist, pairs_old, hist_old, near, near_count, near_ref, near_int, im3):
    """Same as advance_serial over Numba's threads, in four parallel regions per step: predict,
    frames, the force lanes (pairs and links), and the sum of the lanes with the corrector. (One
    region per kernel: Numba has no barrier inside one, and the per-body kernels only vectorise as
    loops over all bodies from index 0; blocks of them ran slower.) The ring drive and the
    pair-list rebuild run on one thread between them. lane_force [LANES, N, 3] scratch; cand, pX,
    pR, lX, lR need at least LANES slots. Equal to advance_serial to round-off (the lanes' partial
    sums). hist, pairs_old, hist_old, im3 and the near list as in advance_serial (the near list
    made on one thread between the regions)."""
    dt = prm[P_DT]
    inv_dt = 1.0 / dt
    half_dt2 = 0.5 * dt * dt
    omega = prm[P_OMEGA]
    paper = prm[P_LAW] == CONTACT_PAPER
    fill_inverse_masses(inv_mass, inv_inertia, im3)
    stale = True
    builds = nl_int[2]
    if nsteps > 0:
        predict_parallel(gear)
    for step in range(nsteps):
        clock[0] += omega * dt
        drive_all(gear, driven, drive_ref, clock[0], omega, dt)
        st = _rebuild_list(paper, False, gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int,
                           cell_start, cell_next, cell_tmp, hist, pairs_old, hist_old)
        if st != STATUS_OK:
            return st
        frames_parallel(gear, verts, wv, box, mass, prm, force, trig)
        update_near(gear, pairs, nl_int[0], box, prm, near, near_count, near_ref, near_int,
                    stale or nl_int[2] != builds, near_moved(gear, near_ref, rb), hist, not paper)
        stale = False
        builds = nl_int[2]
        forces_lanes_parallel(near, near_count, nl_int[0], gear, wv, trig, size, prm, pX, pR, link_ij,
                              link_blk, inv_dt, lX, lR, lane_force, hist)
        reduce_correct_parallel(force, lane_force, gear, im3, half_dt2, coef, step < nsteps - 1)
    return STATUS_OK


@njit(cache=True)
def evaluate_forces(gear, mass, verts, rb, size, grain, species, link_ij, link_blk, link_start,
                    link_entries, pairs, body_start, body_entries, nl_ref, nl_int, cell_start,
                    cell_next, cell_tmp, wv, box, trig, cand, pX, pR, lX, lR, pair_out, link_out, force, prm,
                    force_build, hist):
    """Forces and torques on every body at the current state; fills ``force`` [N, 3], ``pair_out``
    [K, 7] (all columns) and ``link_out``. The pair list is rebuilt if ``force_build`` or if a body
    moved more than skin/2 since this list's last build. Under the frictional law hist [K, 2] is
    this list's pairs' stored history (read, not changed)."""
    st = maybe_rebuild(gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int,
                       cell_start, cell_next, cell_tmp, force_build, True)
    if st != STATUS_OK:
        return st
    inv_dt = 1.0 / prm[P_DT]
    frames(gear, verts, wv, box, mass, prm, force, trig)
    if prm[P_LAW] == CONTACT_PAPER:
        pairs_rows_parallel(pairs, nl_int[0], gear, wv, box, size, prm[P_Y], cand, pX, pR, pair_out)
    else:
        pairs_rows_frictional_parallel(pairs, nl_int[0], gear, wv, box, size, prm, cand, pX, pR, pair_out, hist)
    links_rows_parallel(link_ij, link_blk, gear, trig, inv_dt, lX, lR, link_out)
    gather_parallel(link_start, link_entries, link_out, body_start, body_entries, pair_out, force)
    return STATUS_OK

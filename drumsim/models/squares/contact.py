"""Triangle–triangle overlap contacts (paper Eq. 20, Fig. 2; docs/MODEL.md §4).

Two triangles of different grains (or a grain triangle and a wall triangle) that overlap repel with
|F| = Y·Q, Q the overlap area (cm²), Y in g/(cm·s²), so F is in dyn (per cm of depth). The force is
normal to the crossing chord S1S2 and pushes B out of A; it acts at the overlap's centroid with equal
and opposite forces, so it exerts torques about both centroids and conserves angular momentum. With 4
or 6 crossings the chord is the sum of the portions of B's boundary inside A (the gradient of Q, see
geometry.tri_overlap). With no crossing (containment) the force falls back to the centroid line.
No friction, no damping: the paper's collisions conserve energy; dissipation is in the beams.
"""

import math

from numba import njit

from ...geometry import tri_overlap_xy
from ..common.constants import PAIR_OUT_COLS
from .octagon import octagons_apart_xy


# Structure-of-arrays pair blocks (contact_forces_soa): up to SOA_CHUNK columns, rows of X and out
# stored one after the other in a flat array, SOA_STRIDE apart. Rows at a constant distance (not a
# runtime stride) let LLVM prove that the block's loads and stores do not overlap, so it
# vectorises the loop; the padding keeps the rows off the same L1 cache sets (at 512 × 8 bytes
# apart all 17 rows would map to one set, and filling the block would cost ten times more).
SOA_CHUNK = 512
SOA_STRIDE = SOA_CHUNK + 8
X_ROWS = 17
OUT_ROWS = PAIR_OUT_COLS   # the block's result rows are the evaluator's pair_out columns


@njit(cache=True, inline="always", error_model="numpy")
def contact_force_xy(a0x, a0y, a1x, a1y, a2x, a2y, b0x, b0y, b1x, b1y, b2x, b2y,
                     xa, ya, xb, yb, Y, size):
    """Force of triangle a on triangle b, from world vertices (cm, CCW) and centroids (xa, ya),
    (xb, yb); ``size`` the smaller grain size (cm), which sets the geometric tolerance and the
    overlap depth ratio.

    Returns (fbx, fby, ta, tb, Q, depth_ratio, fallback): force on b (dyn; on a it is the negative),
    torques on a and b about their centroids (dyn·cm), overlap area (cm²), overlap depth Q/|chord|
    over ``size``, and 1.0 when the containment fallback was used (all 0 without overlap).
    Branch-free like tri_overlap_xy: chord or centroid line is selected, then normalised.
    """
    q, cx, cy, chx, chy, ncross = tri_overlap_xy(a0x, a0y, a1x, a1y, a2x, a2y, b0x, b0y, b1x, b1y, b2x, b2y)
    hit = q > 0.0
    chord = chx * chx + chy * chy > (1e-9 * size) * (1e-9 * size)
    # the force on b opposes the outward normal (chy, −chx)/|ch| of b's boundary inside a; in
    # containment (no chord) it falls back to the centroid line, a fixed axis if concentric
    vx = -chy if chord else xb - xa
    vy = chx if chord else yb - ya
    v2 = vx * vx + vy * vy
    some = v2 > 0.0
    inv = 1.0 / math.sqrt(v2 if some else 1.0)
    nx = vx * inv if some else 1.0
    ny = vy * inv if some else 0.0
    # (the root's argument is written non-negative so that it compiles to the SIMD instruction)
    depth = (q * inv if chord else math.sqrt(q if hit else 0.0)) / size
    f = Y * q
    fbx = f * nx
    fby = f * ny
    tb = (cx - xb) * fby - (cy - yb) * fbx
    ta = -((cx - xa) * fby - (cy - ya) * fbx)
    fallback = 0.0 if chord else 1.0
    # selects, not an early return: keeps the pair loop branch-free
    return (fbx if hit else 0.0, fby if hit else 0.0, ta if hit else 0.0, tb if hit else 0.0, q,
            depth if hit else 0.0, fallback if hit else 0.0)


@njit(cache=True, error_model="numpy")
def contact_forces_soa(m, X, Y, out):
    """contact_force_xy for the pairs in columns 0..m−1 (m ≤ SOA_CHUNK) of a structure-of-arrays
    block; the loop has no branch, so it runs on SIMD lanes. (Its indices start at 0 so that Numba
    knows they are not negative: a possible wrap-around would make the addresses non-consecutive.)

    X [17·SOA_STRIDE], row r at X[r·SOA_STRIDE:]: rows 0–5 a's vertices (x0, y0, x1, y1, x2, y2), rows
    6–11 b's, rows 12–15 the centroids (xa, ya, xb, yb), cm; row 16 the smaller grain size, cm.
    Y in g/(cm·s²). out [7·SOA_STRIDE]: rows fbx, fby (dyn, on b), ta, tb (dyn·cm), Q (cm²),
    depth ratio, fallback.
    """
    C = SOA_STRIDE
    for i in range(m):
        fbx, fby, ta, tb, q, depth, fb = contact_force_xy(
            X[i], X[C + i], X[2 * C + i], X[3 * C + i], X[4 * C + i], X[5 * C + i],
            X[6 * C + i], X[7 * C + i], X[8 * C + i], X[9 * C + i], X[10 * C + i], X[11 * C + i],
            X[12 * C + i], X[13 * C + i], X[14 * C + i], X[15 * C + i], Y, X[16 * C + i])
        out[i] = fbx
        out[C + i] = fby
        out[2 * C + i] = ta
        out[3 * C + i] = tb
        out[4 * C + i] = q
        out[5 * C + i] = depth
        out[6 * C + i] = fb


@njit(cache=True, error_model="numpy")
def contact_forces_cut_soa(m, X, Y, h, out):
    """The step's contact_forces_soa over a near-list block (engine.gather_near_all), which holds
    pairs whose bounding octagons may not meet: rows fbx, fby, ta, tb of out only, each set to +0.0
    where octagons_apart_xy (h = prm[P_DOP], cm) says the octagons do not meet. The force there is
    zero anyway (engine.dop_half_margin); the cut makes it +0.0, which added to or taken from a
    force sum leaves it as it is, so the sums are the bits of a block that leaves those pairs out."""
    C = SOA_STRIDE
    for i in range(m):
        a0x, a0y, a1x, a1y, a2x, a2y = X[i], X[C + i], X[2 * C + i], X[3 * C + i], X[4 * C + i], X[5 * C + i]
        b0x, b0y, b1x, b1y = X[6 * C + i], X[7 * C + i], X[8 * C + i], X[9 * C + i]
        b2x, b2y = X[10 * C + i], X[11 * C + i]
        fbx, fby, ta, tb, q, depth, fb = contact_force_xy(
            a0x, a0y, a1x, a1y, a2x, a2y, b0x, b0y, b1x, b1y, b2x, b2y,
            X[12 * C + i], X[13 * C + i], X[14 * C + i], X[15 * C + i], Y, X[16 * C + i])
        cut = octagons_apart_xy(a0x, a0y, a1x, a1y, a2x, a2y, b0x, b0y, b1x, b1y, b2x, b2y, h)
        out[i] = 0.0 if cut else fbx
        out[C + i] = 0.0 if cut else fby
        out[2 * C + i] = 0.0 if cut else ta
        out[3 * C + i] = 0.0 if cut else tb


@njit(cache=True)
def contact_force(wv, pos, a, b, Y, size):
    """contact_force_xy for bodies a, b given world vertices wv [N, 3, 2] and centroids pos [N, ≥2]."""
    return contact_force_xy(wv[a, 0, 0], wv[a, 0, 1], wv[a, 1, 0], wv[a, 1, 1], wv[a, 2, 0], wv[a, 2, 1],
                            wv[b, 0, 0], wv[b, 0, 1], wv[b, 1, 0], wv[b, 1, 1], wv[b, 2, 0], wv[b, 2, 1],
                            pos[a, 0], pos[a, 1], pos[b, 0], pos[b, 1], Y, size)

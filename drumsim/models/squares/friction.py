"""The frictional contact law of the triangles (``contact.law = "frictional"``; docs/MODEL.md §4b):
the paper's overlap-area repulsion (Eq. 20) with a normal damping on the rate of change of the
overlap area, and a Cundall–Strack tangential spring with a Coulomb limit and a tangential damping.

Per overlapping pair of triangles a, b (world vertices, CCW; centroids x_a, x_b; velocities v and
spins ω, counter-clockwise), with Q the overlap area (cm²), c its centroid, n the unit normal of the
paper's law (the force on b is along +n) and t = (−n_y, n_x) the tangent (along the crossing chord):

    u    = v_b − v_a + ω_b ẑ×(c − x_b) − ω_a ẑ×(c − x_a)     velocity of b relative to a at c (cm/s)
    L    = |chord| (the containment fallback: √Q)             length of the overlap front (cm)
    Q̇    = −L·(u·n)                                          rate of change of the overlap (cm²/s)
    F_n  = max(0, Y·Q + γ_n·Q̇)                               never attracts (dyn per cm of depth)
    s    = ±|ξ| + (u·t)·δt                                   the stored displacement ξ turned onto t
    F_t  = −k_t·s − γ_t·(u·t),  |F_t| ≤ μ·F_n                at the limit s = −(F_t + γ_t·u·t)/k_t
    F_b  = F_n·n + F_t·t at c,  F_a = −F_b                   torques (c − x)×F about each centroid

Units: Y g/(cm·s²), γ_n g/(cm·s) (``contact.damping``), μ 1 (``contact.friction``), k_t g/s² =
dyn/cm (``contact.tangential_stiffness``), γ_t g/s (``contact.tangential_damping``), δt s. The
history ξ = s·t (cm, a 2-vector) lives per listed pair, is carried across pair-list rebuilds
(models/common/rebuild.py) and is 0 while the triangles do not overlap. With γ_n = μ = k_t = γ_t = 0
the force is the paper's, bit for bit (the added terms are exact zeros).
"""

import math

from numba import njit

from ...geometry import tri_overlap_xy
from .contact import OUT_ROWS, SOA_STRIDE, X_ROWS
from .octagon import octagons_apart_xy

# the frictional block's extra input rows after the paper's X_ROWS: the relative velocity of the
# centroids (v_b − v_a), the spins ω_a, ω_b and the stored history (ξx, ξy); extra output rows
# after OUT_ROWS: the new history
FX_ROWS = X_ROWS + 6
FOUT_ROWS = OUT_ROWS + 2


@njit(cache=True, inline="always", error_model="numpy")
def frictional_force_xy(a0x, a0y, a1x, a1y, a2x, a2y, b0x, b0y, b1x, b1y, b2x, b2y,
                        xa, ya, xb, yb, dvx, dvy, wa, wb, hx, hy, Y, gn, mu, kt, gt, dt, size):
    """Force of triangle a on triangle b under the frictional law (module docstring); (dvx, dvy) =
    v_b − v_a (cm/s), wa, wb the spins (rad/s), (hx, hy) the stored history ξ (cm).

    Returns (fbx, fby, ta, tb, Q, depth_ratio, fallback, ξx, ξy): as contact.contact_force_xy, and
    the pair's new tangential displacement (cm). Branch-free (selects), so that a loop over pairs
    runs on SIMD lanes.
    """
    q, cx, cy, chx, chy, ncross = tri_overlap_xy(a0x, a0y, a1x, a1y, a2x, a2y, b0x, b0y, b1x, b1y, b2x, b2y)
    hit = q > 0.0
    chord = chx * chx + chy * chy > (1e-9 * size) * (1e-9 * size)
    # normal, depth and fallback exactly as the paper's law (contact.contact_force_xy)
    vx = -chy if chord else xb - xa
    vy = chx if chord else yb - ya
    v2 = vx * vx + vy * vy
    some = v2 > 0.0
    inv = 1.0 / math.sqrt(v2 if some else 1.0)
    nx = vx * inv if some else 1.0
    ny = vy * inv if some else 0.0
    qq = q if hit else 0.0
    depth = (q * inv if chord else math.sqrt(qq)) / size
    front = v2 * inv if chord else math.sqrt(qq)
    # velocity of b relative to a at the overlap's centroid
    rax = cx - xa
    ray = cy - ya
    rbx = cx - xb
    rby = cy - yb
    ux = dvx - wb * rby + wa * ray
    uy = dvy + wb * rbx - wa * rax
    un = ux * nx + uy * ny
    ut = uy * nx - ux * ny
    fn = Y * q - gn * front * un
    fn = fn if fn > 0.0 else 0.0
    # the stored displacement turned onto the current tangent (its length kept), then advanced
    hmag = math.sqrt(hx * hx + hy * hy)
    s = (hmag if hy * nx - hx * ny >= 0.0 else -hmag) + ut * dt
    ft = -kt * s - gt * ut
    lim = mu * fn
    slip = abs(ft) > lim
    fc = lim if ft > 0.0 else -lim
    kinv = 1.0 / (kt if kt > 0.0 else 1.0)
    s = -(fc + gt * ut) * kinv if slip else s
    s = s if kt > 0.0 else 0.0          # no spring, no history
    ft = fc if slip else ft
    fbx = fn * nx - ft * ny
    fby = fn * ny + ft * nx
    tb = rbx * fby - rby * fbx
    ta = -(rax * fby - ray * fbx)
    fallback = 0.0 if chord else 1.0
    return (fbx if hit else 0.0, fby if hit else 0.0, ta if hit else 0.0, tb if hit else 0.0, q,
            depth if hit else 0.0, fallback if hit else 0.0, -s * ny if hit else 0.0, s * nx if hit else 0.0)


@njit(cache=True, error_model="numpy")
def frictional_forces_soa(m, X, Y, gn, mu, kt, gt, dt, out):
    """frictional_force_xy for the pairs in columns 0..m−1 of a structure-of-arrays block, on SIMD
    lanes. X [FX_ROWS·SOA_STRIDE]: the paper's rows (contact.contact_forces_soa), then rows 17–20
    v_b − v_a (x, y; cm/s), ω_a, ω_b (rad/s), and rows 21–22 the stored history (ξx, ξy; cm).
    out [FOUT_ROWS·SOA_STRIDE]: the paper's rows, then the new history (ξx, ξy)."""
    C = SOA_STRIDE
    for i in range(m):
        fbx, fby, ta, tb, q, depth, fb, hx, hy = frictional_force_xy(
            X[i], X[C + i], X[2 * C + i], X[3 * C + i], X[4 * C + i], X[5 * C + i],
            X[6 * C + i], X[7 * C + i], X[8 * C + i], X[9 * C + i], X[10 * C + i], X[11 * C + i],
            X[12 * C + i], X[13 * C + i], X[14 * C + i], X[15 * C + i],
            X[17 * C + i], X[18 * C + i], X[19 * C + i], X[20 * C + i], X[21 * C + i], X[22 * C + i],
            Y, gn, mu, kt, gt, dt, X[16 * C + i])
        out[i] = fbx
        out[C + i] = fby
        out[2 * C + i] = ta
        out[3 * C + i] = tb
        out[4 * C + i] = q
        out[5 * C + i] = depth
        out[6 * C + i] = fb
        out[7 * C + i] = hx
        out[8 * C + i] = hy


@njit(cache=True, error_model="numpy")
def frictional_forces_cut_soa(m, X, Y, gn, mu, kt, gt, dt, h, out):
    """The step's frictional_forces_soa over a near-list block (contact.contact_forces_cut_soa):
    rows fbx, fby, ta, tb and the new history (ξx, ξy) of out only, each set to +0.0 where the
    pair's octagons do not meet (octagons_apart_xy, h = prm[P_DOP]), as for a pair left out."""
    C = SOA_STRIDE
    for i in range(m):
        a0x, a0y, a1x, a1y, a2x, a2y = X[i], X[C + i], X[2 * C + i], X[3 * C + i], X[4 * C + i], X[5 * C + i]
        b0x, b0y, b1x, b1y = X[6 * C + i], X[7 * C + i], X[8 * C + i], X[9 * C + i]
        b2x, b2y = X[10 * C + i], X[11 * C + i]
        fbx, fby, ta, tb, q, depth, fb, hx, hy = frictional_force_xy(
            a0x, a0y, a1x, a1y, a2x, a2y, b0x, b0y, b1x, b1y, b2x, b2y,
            X[12 * C + i], X[13 * C + i], X[14 * C + i], X[15 * C + i],
            X[17 * C + i], X[18 * C + i], X[19 * C + i], X[20 * C + i], X[21 * C + i], X[22 * C + i],
            Y, gn, mu, kt, gt, dt, X[16 * C + i])
        cut = octagons_apart_xy(a0x, a0y, a1x, a1y, a2x, a2y, b0x, b0y, b1x, b1y, b2x, b2y, h)
        out[i] = 0.0 if cut else fbx
        out[C + i] = 0.0 if cut else fby
        out[2 * C + i] = 0.0 if cut else ta
        out[3 * C + i] = 0.0 if cut else tb
        out[7 * C + i] = 0.0 if cut else hx
        out[8 * C + i] = 0.0 if cut else hy

"""Triangle geometry kernels: overlap polygon, area, centroid, crossing chord (Eq. 20, Fig. 2); and
plain-Python helpers of the drum's geometry (``segment_depth``).

All coordinates in cm. Triangles are given by world vertices ``wv[k] = [[x0, y0], [x1, y1], [x2, y2]]``,
counter-clockwise. Kernels are allocation-free and the pair kernel is branch-free, so that loops
over many pairs compile to SIMD code.
"""

import math

import numpy as np
from numba import njit



# tri_overlap_xy: an edge of b is on an edge line of a when both its ends are within this fraction of
# a's edge length of that line (the collinear-edge decision); the squares' octagon pair test
# (models/squares/engine.py) keeps its margin above twice this
COLLINEAR_TOL = 1e-8

@njit(cache=True, inline="always", error_model="numpy")
def _cross(ax, ay, bx, by):
    return ax * by - ay * bx


@njit(cache=True, inline="always", error_model="numpy")
def _clip3(fa0, fb0, t0, fa1, fb1, t1, fa2, fb2, t2):
    """Part of a segment p→q inside a convex triangle whose three edge functions take the values
    (fa_k, fb_k) at p and q (inside: ≥ 0) and whose edge lines cross the segment's line at the
    parameters t_k = fa_k / (fa_k − fb_k). Returns (t_in, t_out, crossings) with t_out == t_in when
    the part is empty, and crossings the number of its ends that are boundary crossings (0–2).

    Branch-free (every case computed, the right values selected) so that loops over many pairs
    compile to SIMD code.
    """
    # entering where an edge function goes from < 0 to ≥ 0, leaving where it goes below 0
    i0 = t0 if fa0 < 0.0 else 0.0
    i1 = t1 if fa1 < 0.0 else 0.0
    i2 = t2 if fa2 < 0.0 else 0.0
    o0 = t0 if fb0 < 0.0 else 1.0
    o1 = t1 if fb1 < 0.0 else 1.0
    o2 = t2 if fb2 < 0.0 else 1.0
    t_in = i0 if i0 > i1 else i1
    t_in = t_in if t_in > i2 else i2
    t_out = o0 if o0 < o1 else o1
    t_out = t_out if t_out < o2 else o2
    # both ends outside one edge selects that t_k as entry and exit: an empty part
    t_out = t_out if t_out > t_in else t_in
    n = (1.0 if t_in > 0.0 else 0.0) + (1.0 if t_out < 1.0 else 0.0)
    n = n if t_out > t_in else 0.0
    return t_in, t_out, n


@njit(cache=True, inline="always", error_model="numpy")
def _inv(d):
    """1/d, and 0 for d = 0 (parallel edges: the crossing parameter is then never an end)."""
    return 1.0 / (d if d != 0.0 else 1.0) if d != 0.0 else 0.0


@njit(cache=True, inline="always", error_model="numpy")
def _on_line(fa, fb, tol):
    """Both ends of a segment within tol of an edge line (edge-function values fa, fb)."""
    return (abs(fa) <= tol) & (abs(fb) <= tol)


@njit(cache=True, inline="always", error_model="numpy")
def _snap(fa, fb, on, keep):
    """The edge-function values (fa, fb) of a segment's ends against one edge line, except for a
    segment on that line (``on``): then it counts as inside (+1, +1) if ``keep``, else as outside
    (−1, −1), decided once instead of by the signs of two round-off residues."""
    v = 1.0 if keep else -1.0
    return (v if on else fa), (v if on else fb)


@njit(cache=True, inline="always", error_model="numpy")
def _piece(px, py, qx, qy, t_in, t_out):
    """Boundary-integral terms of the piece [t_in, t_out] of the segment p→q: (x0 y1 − x1 y0, its
    first moments' weights in x and y, and the piece's vector). All exactly 0 for an empty piece."""
    dx = qx - px
    dy = qy - py
    x0 = px + t_in * dx
    y0 = py + t_in * dy
    x1 = px + t_out * dx
    y1 = py + t_out * dy
    w = x0 * y1 - x1 * y0
    return w, w * (x0 + x1), w * (y0 + y1), x1 - x0, y1 - y0


@njit(cache=True)
def tri_overlap(wv, a, b, buf):
    """Overlap of triangles ``a`` and ``b`` (rows of ``wv`` [N, 3, 2], CCW, cm); see tri_overlap_xy.
    ``buf`` is unused (kept for a uniform signature)."""
    return tri_overlap_xy(wv[a, 0, 0], wv[a, 0, 1], wv[a, 1, 0], wv[a, 1, 1], wv[a, 2, 0], wv[a, 2, 1],
                          wv[b, 0, 0], wv[b, 0, 1], wv[b, 1, 0], wv[b, 1, 1], wv[b, 2, 0], wv[b, 2, 1])


@njit(cache=True, inline="always", error_model="numpy")
def tri_overlap_xy(ox, oy, wa1x, wa1y, wa2x, wa2y, wb0x, wb0y, wb1x, wb1y, wb2x, wb2y):
    """Overlap of triangle a = (o, wa1, wa2) and triangle b = (wb0, wb1, wb2), both CCW, cm.

    Returns ``(Q, cx, cy, chx, chy, ncross)``:

    - ``Q``: overlap area, cm² (0 when disjoint; then the other values are 0)
    - ``cx, cy``: centroid of the overlap polygon, cm
    - ``chx, chy``: the crossing chord, cm: the sum of the portions of b's boundary that lie inside a,
      traversed counter-clockwise. For two boundary crossings it is S2 − S1 (Fig. 2); in general it
      is the gradient of Q under a translation of b, rotated by −90°, so the rule extends to 4 and 6
      crossings. It vanishes when one triangle contains the other.
    - ``ncross``: number of points where the two boundaries cross (0, 2, 4 or 6 generically), as a
      float

    The overlap's boundary is the part of ∂a inside b plus the part of ∂b inside a, both
    counter-clockwise, so area and centroid follow from the boundary integrals ½∮(x dy − y dx) and
    ⅓∮… over those pieces without assembling the polygon (no buffer, no branches on vertex order).
    Each piece is found by clipping an edge against the other triangle's three half-planes. Disjoint
    triangles give empty pieces, so no separate rejection test is needed. Scalars in, scalars out,
    and no branch: a loop over pairs of it vectorises (models/squares/contact.py, contact_forces_soa).
    Coordinates are taken relative to a's first vertex to limit round-off.
    """
    ax1 = wa1x - ox
    ay1 = wa1y - oy
    ax2 = wa2x - ox
    ay2 = wa2y - oy
    bx0 = wb0x - ox
    by0 = wb0y - oy
    bx1 = wb1x - ox
    by1 = wb1y - oy
    bx2 = wb2x - ox
    by2 = wb2y - oy
    # sKV: edge function of a's edge K at b's vertex V (> 0 inside a); a's vertex 0 is the origin
    s00 = _cross(ax1, ay1, bx0, by0)
    s01 = _cross(ax1, ay1, bx1, by1)
    s02 = _cross(ax1, ay1, bx2, by2)
    e1x = ax2 - ax1
    e1y = ay2 - ay1
    s10 = _cross(e1x, e1y, bx0 - ax1, by0 - ay1)
    s11 = _cross(e1x, e1y, bx1 - ax1, by1 - ay1)
    s12 = _cross(e1x, e1y, bx2 - ax1, by2 - ay1)
    s20 = _cross(-ax2, -ay2, bx0 - ax2, by0 - ay2)
    s21 = _cross(-ax2, -ay2, bx1 - ax2, by1 - ay2)
    s22 = _cross(-ax2, -ay2, bx2 - ax2, by2 - ay2)
    # rKV: edge function of b's edge K at a's vertex V (> 0 inside b)
    g0x = bx1 - bx0
    g0y = by1 - by0
    r00 = _cross(g0x, g0y, -bx0, -by0)
    r01 = _cross(g0x, g0y, ax1 - bx0, ay1 - by0)
    r02 = _cross(g0x, g0y, ax2 - bx0, ay2 - by0)
    g1x = bx2 - bx1
    g1y = by2 - by1
    r10 = _cross(g1x, g1y, -bx1, -by1)
    r11 = _cross(g1x, g1y, ax1 - bx1, ay1 - by1)
    r12 = _cross(g1x, g1y, ax2 - bx1, ay2 - by1)
    g2x = bx0 - bx2
    g2y = by0 - by2
    r20 = _cross(g2x, g2y, -bx2, -by2)
    r21 = _cross(g2x, g2y, ax1 - bx2, ay1 - by2)
    r22 = _cross(g2x, g2y, ax2 - bx2, ay2 - by2)
    # Edge lines a_k and b_v cross at t = s_kv / (s_kv − s_k,v+1) along b's edge v and at
    # u = r_vk / (r_vk − r_v,k+1) along a's edge k; both denominators are ∓ D_kv = ∓ e_k × g_v,
    # so 9 reciprocals serve the 18 crossing parameters (division is this kernel's bottleneck).
    i00 = _inv(_cross(ax1, ay1, g0x, g0y))
    i01 = _inv(_cross(ax1, ay1, g1x, g1y))
    i02 = _inv(_cross(ax1, ay1, g2x, g2y))
    i10 = _inv(_cross(e1x, e1y, g0x, g0y))
    i11 = _inv(_cross(e1x, e1y, g1x, g1y))
    i12 = _inv(_cross(e1x, e1y, g2x, g2y))
    i20 = _inv(_cross(-ax2, -ay2, g0x, g0y))
    i21 = _inv(_cross(-ax2, -ay2, g1x, g1y))
    i22 = _inv(_cross(-ax2, -ay2, g2x, g2y))
    # Collinear edges. Where an edge of b lies on an edge line of a, the signs of the
    # edge-function residues are round-off, and deciding them independently for a's and b's
    # pieces breaks the boundary loop: a spurious area of up to the triangle (origin, segment),
    # several % of P² for two squares touching face to face at the same angle. One decision per pair
    # of edges (oKV: both ends of b's edge V within 1e-8 of a's edge K's length of its line)
    # serves both: b's piece is inside a when the two edges run the same way (both triangles on
    # the same side; the overlap's boundary has that stretch once) and outside when they run
    # opposite ways (the triangles meet only along the line); a's piece is then outside. 1e-8
    # also covers the near-parallel edges whose crossing would be ill-conditioned; what it
    # ignores is a sliver under 1e-8·P thick (area < 1e-8·P², a force < 1e-5 of a grain's weight).
    ta0 = COLLINEAR_TOL * (ax1 * ax1 + ay1 * ay1)
    ta1 = COLLINEAR_TOL * (e1x * e1x + e1y * e1y)
    ta2 = COLLINEAR_TOL * (ax2 * ax2 + ay2 * ay2)
    o00 = _on_line(s00, s01, ta0)
    o01 = _on_line(s01, s02, ta0)
    o02 = _on_line(s02, s00, ta0)
    o10 = _on_line(s10, s11, ta1)
    o11 = _on_line(s11, s12, ta1)
    o12 = _on_line(s12, s10, ta1)
    o20 = _on_line(s20, s21, ta2)
    o21 = _on_line(s21, s22, ta2)
    o22 = _on_line(s22, s20, ta2)
    # b's edges inside a: they carry the chord and the crossings
    f0a, f0b = _snap(s00, s01, o00, ax1 * g0x + ay1 * g0y > 0.0)
    f1a, f1b = _snap(s10, s11, o10, e1x * g0x + e1y * g0y > 0.0)
    f2a, f2b = _snap(s20, s21, o20, -ax2 * g0x - ay2 * g0y > 0.0)
    ti, to, nc = _clip3(f0a, f0b, -s00 * i00, f1a, f1b, -s10 * i10, f2a, f2b, -s20 * i20)
    area2, mx, my, chx, chy = _piece(bx0, by0, bx1, by1, ti, to)
    f0a, f0b = _snap(s01, s02, o01, ax1 * g1x + ay1 * g1y > 0.0)
    f1a, f1b = _snap(s11, s12, o11, e1x * g1x + e1y * g1y > 0.0)
    f2a, f2b = _snap(s21, s22, o21, -ax2 * g1x - ay2 * g1y > 0.0)
    ti, to, n1 = _clip3(f0a, f0b, -s01 * i01, f1a, f1b, -s11 * i11, f2a, f2b, -s21 * i21)
    w, sx, sy, dx, dy = _piece(bx1, by1, bx2, by2, ti, to)
    area2 += w
    mx += sx
    my += sy
    chx += dx
    chy += dy
    f0a, f0b = _snap(s02, s00, o02, ax1 * g2x + ay1 * g2y > 0.0)
    f1a, f1b = _snap(s12, s10, o12, e1x * g2x + e1y * g2y > 0.0)
    f2a, f2b = _snap(s22, s20, o22, -ax2 * g2x - ay2 * g2y > 0.0)
    ti, to, n2 = _clip3(f0a, f0b, -s02 * i02, f1a, f1b, -s12 * i12, f2a, f2b, -s22 * i22)
    w, sx, sy, dx, dy = _piece(bx2, by2, bx0, by0, ti, to)
    area2 += w
    mx += sx
    my += sy
    chx += dx
    chy += dy
    nc += n1 + n2
    # a's edges inside b
    f0a, f0b = _snap(r00, r01, o00, False)
    f1a, f1b = _snap(r10, r11, o01, False)
    f2a, f2b = _snap(r20, r21, o02, False)
    ti, to, n1 = _clip3(f0a, f0b, r00 * i00, f1a, f1b, r10 * i01, f2a, f2b, r20 * i02)
    w, sx, sy, dx, dy = _piece(0.0, 0.0, ax1, ay1, ti, to)
    area2 += w
    mx += sx
    my += sy
    f0a, f0b = _snap(r01, r02, o10, False)
    f1a, f1b = _snap(r11, r12, o11, False)
    f2a, f2b = _snap(r21, r22, o12, False)
    ti, to, n1 = _clip3(f0a, f0b, r01 * i10, f1a, f1b, r11 * i11, f2a, f2b, r21 * i12)
    w, sx, sy, dx, dy = _piece(ax1, ay1, ax2, ay2, ti, to)
    area2 += w
    mx += sx
    my += sy
    f0a, f0b = _snap(r02, r00, o20, False)
    f1a, f1b = _snap(r12, r10, o21, False)
    f2a, f2b = _snap(r22, r20, o22, False)
    ti, to, n1 = _clip3(f0a, f0b, r02 * i20, f1a, f1b, r12 * i21, f2a, f2b, r22 * i22)
    w, sx, sy, dx, dy = _piece(ax2, ay2, 0.0, 0.0, ti, to)
    area2 += w
    mx += sx
    my += sy
    hit = area2 > 0.0
    inv3 = 1.0 / (3.0 * area2 if hit else 1.0)
    q = 0.5 * area2 if hit else 0.0
    cx = ox + mx * inv3 if hit else 0.0
    cy = oy + my * inv3 if hit else 0.0
    chx = chx if hit else 0.0
    chy = chy if hit else 0.0
    nc = nc if hit else 0.0
    return q, cx, cy, chx, chy, nc


@njit(cache=True)
def world_vertices(pos, ang, verts, out):
    """World vertices of every body: out[i, k] = pos[i] + R(ang[i]) · verts[i, k].

    pos [N, 2] cm, ang [N] rad, verts [N, 3, 2] cm (body frame, about the centroid), out [N, 3, 2] cm.
    """
    for i in range(pos.shape[0]):
        c = np.cos(ang[i])
        s = np.sin(ang[i])
        for k in range(3):
            vx = verts[i, k, 0]
            vy = verts[i, k, 1]
            out[i, k, 0] = pos[i, 0] + c * vx - s * vy
            out[i, k, 1] = pos[i, 1] + s * vx + c * vy


def triangle_inertia(mass, verts):
    """Moment of inertia about the centroid, g·cm²: J = m/12 · Σ|v_k|² for vertices v_k about the centroid."""
    return mass / 12.0 * np.sum(verts ** 2, axis=(-1, -2))


def segment_depth(area: float, radius: float) -> float:
    """Depth h (cm) of the circular segment of area ``area`` (cm²) in a circle of ``radius`` (cm)."""
    full = math.pi * radius * radius
    if area >= full:
        return 2.0 * radius
    lo, hi = 0.0, 2.0 * radius
    for _ in range(80):
        h = 0.5 * (lo + hi)
        d = radius - h
        a = radius * radius * math.acos(max(-1.0, min(1.0, d / radius))) - d * math.sqrt(max(0.0, 2 * radius * h - h * h))
        lo, hi = (h, hi) if a < area else (lo, h)
    return 0.5 * (lo + hi)

"""geometry.tri_overlap against shapely (issue 2, item 8.1), and the grain's own geometry.

The reference of every value is computed independently with shapely: overlap area and centroid of
the intersection, the number of points where the boundaries cross, and the chord (the sum of the
portions of b's boundary inside a, each along b's counter-clockwise edge direction). The chord is
also checked against finite differences of shapely's area: moving b by t changes Q by the flux of
b's boundary inside a through its outward normal, and the outward normal of a CCW boundary with
tangent τ is τ rotated by −90°, (τy, −τx). So ∂Q/∂t = (chy, −chx).
"""

import math

import numpy as np
import pytest

from conftest import ccw, random_triangle, rot, shapely_area, shapely_reference
from drumsim.geometry import tri_overlap, triangle_inertia, world_vertices

BUF = np.zeros((2, 8, 2))


def overlap(A, B):
    q, cx, cy, chx, chy, nc = tri_overlap(np.array([A, B], dtype=np.float64), 0, 1, BUF)
    return q, np.array([cx, cy]), int(nc), np.array([chx, chy])


def check_against_shapely(A, B, scale, cen_tol=1e-9, ch_tol=1e-9, check_ncross=True):
    q, c, nc, ch = overlap(A, B)
    Q, C, NC, CH = shapely_reference(A, B)
    assert q == pytest.approx(Q, abs=1e-12 * scale * scale, rel=1e-9)
    if Q > 1e-8 * scale * scale:
        assert np.allclose(c, C, atol=cen_tol * scale, rtol=0), (c, C)
        assert np.allclose(ch, CH, atol=ch_tol * scale, rtol=0), (ch, CH)
        if check_ncross and NC >= 0:
            assert nc == NC
    if Q == 0.0:
        assert q == 0.0 and np.all(c == 0.0) and np.all(ch == 0.0) and nc == 0
    return q, c, nc, ch


def test_random_pairs_against_shapely():
    rng = np.random.default_rng(1)
    counts = {}
    n_overlap = 0
    for _ in range(3000):
        sa = 10 ** rng.uniform(-1.3, 0.3)
        sb = sa * 10 ** rng.uniform(-1.0, 1.0)
        A = random_triangle(rng, sa) + rng.uniform(-2, 2, 2)
        B = random_triangle(rng, sb) + A.mean(axis=0) + rng.normal(size=2) * 0.4 * max(sa, sb)
        q, c, nc, ch = check_against_shapely(A, B, max(sa, sb))
        if q > 0:
            n_overlap += 1
            counts[nc] = counts.get(nc, 0) + 1
    # a good share overlaps, and every topology occurs
    assert n_overlap > 1500
    # 6 crossings are rare at random; the star tests below construct them
    assert counts.get(0, 0) > 50 and counts.get(2, 0) > 200 and counts.get(4, 0) > 100
    assert counts.get(6, 0) >= 3, counts


def test_real_scale_far_from_origin():
    """Grain-sized triangles (0.05 cm) at drum coordinates (~2 cm): round-off stays at 1e-9 of the
    size."""
    rng = np.random.default_rng(2)
    for _ in range(1000):
        s = 0.05
        A = random_triangle(rng, s) + rng.uniform(-2, 2, 2)
        B = random_triangle(rng, s) + A.mean(axis=0) + rng.normal(size=2) * 0.6 * s
        check_against_shapely(A, B, s, cen_tol=1e-8, ch_tol=1e-8)


@pytest.mark.parametrize("theta_deg", [60.0, 23.0, 97.0])
def test_star_of_david_six_crossings(theta_deg):
    """An equilateral triangle and the same one turned about its centroid: 6 crossings. At 60° (the
    star of David) the overlap is the central hexagon, 2/3 of the triangle, centred at the common
    centroid, and the 6 pieces of the chord cancel."""
    rng = np.random.default_rng(3)
    base = np.array([[math.cos(a), math.sin(a)] for a in (math.pi / 2 + k * 2 * math.pi / 3 for k in range(3))])
    area = 0.75 * math.sqrt(3.0)          # side √3 for circumradius 1
    for _ in range(40):
        s = 10 ** rng.uniform(-1.5, 0.5)
        phi = rng.uniform(0, 2 * math.pi)
        c0 = rng.uniform(-3, 3, 2)
        A = c0 + s * base @ rot(phi).T
        B = c0 + s * base @ rot(phi + math.radians(theta_deg)).T
        q, c, nc, ch = check_against_shapely(A, B, s)
        assert nc == 6
        assert np.allclose(c, c0, atol=1e-12 * (1 + abs(c0).max()))
        assert np.linalg.norm(ch) < 1e-12 * s
        if theta_deg == 60.0:
            assert q == pytest.approx(2.0 / 3.0 * area * s * s, rel=1e-12)
        # a small offset keeps 6 crossings and gives a non-zero chord
        B2 = B + rng.normal(size=2) * 0.02 * s
        q, c, nc, ch = check_against_shapely(A, B2, s)
        assert nc == 6 and np.linalg.norm(ch) > 1e-3 * s


def test_point_reflection_six_crossings():
    """Any triangle and its reflection through its centroid overlap in the medial hexagon: area
    2/3 of the triangle, 6 crossings."""
    rng = np.random.default_rng(4)
    for _ in range(100):
        A = random_triangle(rng, 1.0, min_area_ratio=0.1) + rng.uniform(-1, 1, 2)
        g = A.mean(axis=0)
        B = ccw(2 * g - A)
        q, c, nc, ch = check_against_shapely(A, B, 1.0)
        assert nc == 6
        a2 = (A[1] - A[0])[0] * (A[2] - A[0])[1] - (A[1] - A[0])[1] * (A[2] - A[0])[0]
        assert q == pytest.approx(2.0 / 3.0 * 0.5 * a2, rel=1e-12)
        assert np.allclose(c, g, atol=1e-12)


def test_strip_four_crossings():
    """A thin triangle that passes right through a (two vertices beyond one side, one beyond the
    other): each long edge crosses ∂a twice, 4 crossings, and the two pieces of the chord point
    in nearly opposite directions."""
    rng = np.random.default_rng(5)
    n4 = 0
    for _ in range(200):
        A = random_triangle(rng, 1.0, min_area_ratio=0.2)
        g = A.mean(axis=0)
        # inradius bound: half the smallest altitude
        a2 = abs((A[1] - A[0])[0] * (A[2] - A[0])[1] - (A[1] - A[0])[1] * (A[2] - A[0])[0])
        hmin = a2 / max(np.linalg.norm(A[(k + 1) % 3] - A[k]) for k in range(3))
        u = np.array([math.cos(t := rng.uniform(0, 2 * math.pi)), math.sin(t)])
        n = np.array([-u[1], u[0]])
        w = 0.1 * hmin
        R = 10 * np.abs(A).max()
        B = ccw(np.array([g - R * u - w * n, g + R * u, g - R * u + w * n]))
        q, c, nc, ch = check_against_shapely(A, B, 1.0)
        assert nc == 4
        n4 += 1
    assert n4 == 200


@pytest.mark.parametrize("inner_is_b", [True, False])
def test_containment(inner_is_b):
    """One triangle inside the other: no crossing, Q = area of the smaller, centroid its centroid,
    chord 0 (b's boundary is a closed loop inside a, or not inside a at all)."""
    from shapely.geometry import Polygon

    rng = np.random.default_rng(6)
    n = 0
    while n < 200:
        big = random_triangle(rng, 1.0, min_area_ratio=0.1) + rng.uniform(-2, 2, 2)
        g = big.mean(axis=0)
        small = g + 0.3 * (big - g) @ rot(rng.uniform(-0.2, 0.2)).T + rng.normal(size=2) * 0.01
        if not Polygon(big).buffer(-1e-6).contains(Polygon(small)):
            continue
        n += 1
        A, B = (big, small) if inner_is_b else (small, big)
        q, c, nc, ch = check_against_shapely(A, B, 1.0)
        e1, e2 = small[1] - small[0], small[2] - small[0]
        assert q == pytest.approx(0.5 * (e1[0] * e2[1] - e1[1] * e2[0]), rel=1e-12)
        assert np.allclose(c, small.mean(axis=0), atol=1e-12)
        assert nc == 0
        assert np.linalg.norm(ch) < 1e-12


def test_slivers_and_grazing_contacts():
    """Near-degenerate slivers (aspect 1e-3..1e-6) and barely touching pairs."""
    rng = np.random.default_rng(7)
    for _ in range(500):
        A = random_triangle(rng, 1.0, min_area_ratio=0.1)
        p = A.mean(axis=0) + rng.normal(size=2) * 0.5
        u = rng.normal(size=2)
        u /= np.linalg.norm(u)
        n = np.array([-u[1], u[0]])
        thin = 10 ** rng.uniform(-6, -3)
        B = ccw(np.array([p - u, p + u, p + rng.uniform(-0.9, 0.9) * u + thin * n]))
        q, c, nc, ch = overlap(A, B)
        Q, C, NC, CH = shapely_reference(A, B)
        assert q == pytest.approx(Q, abs=1e-13, rel=1e-7)
        if Q > 1e-12:
            assert np.allclose(c, C, atol=1e-8)
            assert np.allclose(ch, CH, atol=1e-8)
            if NC >= 0:
                assert nc == NC
    # grazing: b's vertex pokes a depth 10^-k into a's edge
    for _ in range(300):
        A = random_triangle(rng, 1.0, min_area_ratio=0.1)
        k = rng.integers(3)
        p, qv = A[k], A[(k + 1) % 3]
        e = (qv - p) / np.linalg.norm(qv - p)
        out = np.array([e[1], -e[0]])            # outward normal of a's edge k (CCW)
        tip = p + rng.uniform(0.3, 0.7) * (qv - p) - 10 ** rng.uniform(-7, -3) * out
        B = ccw(np.array([tip, tip + out + 0.3 * e, tip + out - 0.3 * e]))
        q, c, nc, ch = overlap(A, B)
        Q, C, NC, CH = shapely_reference(A, B)
        assert q == pytest.approx(Q, rel=1e-6, abs=1e-15)   # round-off of ~1 coordinates
        assert q > 0 and nc == 2
        assert np.allclose(ch, CH, atol=1e-9)


def test_disjoint_gives_zeros():
    """Separated pairs, including ones whose bounding boxes overlap (b beyond a's hypotenuse)."""
    rng = np.random.default_rng(8)
    n = 0
    for _ in range(600):
        A = random_triangle(rng, 1.0)
        B = random_triangle(rng, 1.0) + rng.normal(size=2) * 2.0
        if shapely_area(A, B) > 0.0:
            continue
        n += 1
        q, c, nc, ch = overlap(A, B)
        assert q == 0.0 and nc == 0 and not c.any() and not ch.any()
    assert n > 100
    A = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    assert overlap(A, np.array([[0.6, 0.6], [1.6, 0.6], [0.6, 1.6]]))[0] == 0.0   # boxes overlap, triangles not


def test_chord_is_rotated_gradient_of_area():
    """∂Q/∂t_x = chy and ∂Q/∂t_y = −chx for a translation t of b (finite differences of shapely's
    area), with 2, 4 and 6 crossings."""
    rng = np.random.default_rng(9)
    seen = set()
    checked = 0
    for _ in range(1500):
        s = 10 ** rng.uniform(-1, 0.5)
        A = random_triangle(rng, s, min_area_ratio=0.05)
        B = random_triangle(rng, s, min_area_ratio=0.05) + A.mean(axis=0) + rng.normal(size=2) * 0.5 * s
        q, c, nc, ch = overlap(A, B)
        if q < 1e-4 * s * s or nc == 0:
            continue
        h = 1e-6 * s
        grad = np.zeros(2)
        for d in range(2):
            e = np.zeros(2)
            e[d] = h
            grad[d] = (shapely_area(A, B + e) - shapely_area(A, B - e)) / (2 * h)
        assert np.allclose(grad, [ch[1], -ch[0]], atol=1e-5 * s, rtol=1e-5), (grad, ch, nc)
        # and not the other sign / the other rotation
        assert not np.allclose(grad, [-ch[1], ch[0]], atol=1e-3 * s)
        seen.add(nc)
        checked += 1
    assert checked > 300 and {2, 4, 6} <= seen


def test_swapping_a_and_b():
    """Q and centroid are symmetric; the chord of a's boundary inside b is minus that of b's
    boundary inside a (∇_a Q = −∇_b Q)."""
    rng = np.random.default_rng(10)
    for _ in range(1000):
        A = random_triangle(rng, 1.0)
        B = random_triangle(rng, 1.0) + rng.normal(size=2) * 0.6
        q1, c1, n1, ch1 = overlap(A, B)
        q2, c2, n2, ch2 = overlap(B, A)
        assert q1 == pytest.approx(q2, rel=1e-12, abs=1e-15)
        if q1 > 1e-9:
            assert np.allclose(c1, c2, atol=1e-11)
            assert np.allclose(ch1, -ch2, atol=1e-11)
            assert n1 == n2


def test_vertex_order_does_not_matter():
    """Cyclic relabelling of either triangle's vertices (the kernel works relative to a's first
    vertex) changes nothing beyond round-off."""
    rng = np.random.default_rng(11)
    for _ in range(500):
        A = random_triangle(rng, 1.0) + rng.uniform(-2, 2, 2)
        B = random_triangle(rng, 1.0) + A.mean(axis=0) + rng.normal(size=2) * 0.6
        ref = overlap(A, B)
        for ka in range(3):
            for kb in range(3):
                r = overlap(np.roll(A, ka, axis=0), np.roll(B, kb, axis=0))
                assert r[0] == pytest.approx(ref[0], rel=1e-11, abs=1e-14)
                if ref[0] > 1e-9:
                    assert np.allclose(r[1], ref[1], atol=1e-10)
                    assert np.allclose(r[3], ref[3], atol=1e-10)
                    assert r[2] == ref[2]


def test_hand_computed_overlap():
    """a = (0,0),(2,0),(0,2); b = a shifted by (d, −e), d = 0.5 > e = 0.25: the overlap is the
    triangle (d,0),(2,0),(d,2−d): Q = (2−d)²/2 = 1.125, centroid ((2+2d)/3, (2−d)/3) = (1, 0.5);
    b's boundary inside a is its left leg, run downwards: chord (0, −(2−d)); 2 crossings."""
    A = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]])
    B = A + np.array([0.5, -0.25])
    q, c, nc, ch = overlap(A, B)
    assert q == pytest.approx(1.125, rel=1e-14)
    assert np.allclose(c, [1.0, 0.5], atol=1e-14)
    assert nc == 2
    assert np.allclose(ch, [0.0, -1.5], atol=1e-14)


def test_world_vertices():
    rng = np.random.default_rng(12)
    n = 20
    pos = rng.normal(size=(n, 2))
    ang = rng.uniform(-4, 4, n)
    verts = rng.normal(size=(n, 3, 2))
    out = np.zeros((n, 3, 2))
    world_vertices(pos, ang, verts, out)
    for i in range(n):
        z = (verts[i, :, 0] + 1j * verts[i, :, 1]) * np.exp(1j * ang[i]) + (pos[i, 0] + 1j * pos[i, 1])
        assert np.allclose(out[i, :, 0], z.real, atol=1e-14)
        assert np.allclose(out[i, :, 1], z.imag, atol=1e-14)


def test_triangle_inertia_side_formula():
    """J about the centroid = m (a² + b² + c²)/36 for sides a, b, c; the grain triangle (sides P,
    P/√2, P/√2) has J = m P²/18 (docs/MODEL.md §2)."""
    rng = np.random.default_rng(13)
    verts = np.array([random_triangle(rng, 1.0) for _ in range(50)])
    verts -= verts.mean(axis=1, keepdims=True)
    m = rng.uniform(0.1, 2.0, 50)
    J = triangle_inertia(m, verts)
    sides2 = sum(np.sum((verts[:, (k + 1) % 3] - verts[:, k]) ** 2, axis=1) for k in range(3))
    assert np.allclose(J, m * sides2 / 36.0, rtol=1e-13)


def test_grain_triangles_tile_the_square():
    """scenario.square_triangles: 4 CCW triangles of area P²/4 about their centroids, centroids at
    P/3 on the axes, union the square of side P, J = mP²/18, link rest length P√2/3."""
    from shapely.geometry import Polygon, box
    from shapely.ops import unary_union

    from drumsim.models.squares.build import square_triangles

    P = 0.137
    verts, cents = square_triangles(P)
    assert np.allclose(verts.mean(axis=1), 0.0, atol=1e-15)
    polys = []
    for k in range(4):
        w = verts[k] + cents[k]
        e1, e2 = w[1] - w[0], w[2] - w[0]
        assert e1[0] * e2[1] - e1[1] * e2[0] == pytest.approx(2 * P * P / 4, rel=1e-12)   # CCW
        polys.append(Polygon(w))
    th = [-0.5 * math.pi + 0.5 * math.pi * k for k in range(4)]
    assert np.allclose(cents, [[P / 3 * math.cos(t), P / 3 * math.sin(t)] for t in th], atol=1e-15)
    u = unary_union(polys)
    assert u.symmetric_difference(box(-P / 2, -P / 2, P / 2, P / 2)).area < 1e-14
    assert sum(p.area for p in polys) == pytest.approx(P * P, rel=1e-12)
    J = triangle_inertia(np.ones(4), verts)
    assert np.allclose(J, P * P / 18.0, rtol=1e-12)
    L0 = np.linalg.norm(cents[1] - cents[0])
    assert L0 == pytest.approx(P * math.sqrt(2.0) / 3.0, rel=1e-14)


def test_faces_at_the_same_angle_touching_or_barely_overlapping():
    """Two grains' quarter-squares face to face at (nearly) the same angle, as placed rows are when
    they land: the facing edges are collinear up to round-off, exactly touching, or overlapping by
    1e-16 … 1e-1 of P, tilted against each other by 0 … 1e-9 rad, anywhere in the drum. Against
    shapely the area stays within 1e-8 P², the most a sliver under the collinearity tolerance
    (1e-8 of the edge) can hold: deciding the two collinear pieces separately from the signs of
    round-off residues (the first kernel, git show 2ba0704:drumsim/geometry.py) gave 6.9 % of P²
    here."""
    rng = np.random.default_rng(12)

    def quarter(P, k):
        c = [np.array([P / 2, -P / 2]), np.array([P / 2, P / 2]), np.array([-P / 2, P / 2]),
             np.array([-P / 2, -P / 2])]
        return np.array([[0.0, 0.0], c[k], c[(k + 1) % 4]])

    worst = 0.0
    exact = 0
    for trial in range(4000):
        P = rng.uniform(0.1, 0.2)
        phi = rng.uniform(0, 2 * math.pi) if trial % 2 else rng.choice([0.0, math.pi / 2, math.pi])
        dphi = 0.0 if trial % 3 == 0 else rng.choice([-1, 1]) * 10 ** rng.uniform(-17, -9)
        delta = P * (rng.choice([0.0, 1e-16, -1e-16, 1e-13]) if trial % 4 == 0 else 10 ** rng.uniform(-16, -1))
        cen = rng.uniform(-2, 2, 2)
        A = quarter(P, 0) @ rot(phi).T + cen                                  # its side at x = P/2
        B = (quarter(P, 2) @ rot(dphi).T + [P - delta, P * rng.uniform(-0.6, 0.6)]) @ rot(phi).T + cen
        Q = shapely_reference(A, B)[0]
        q = overlap(A, B)[0]
        worst = max(worst, abs(q - Q) / (P * P))
        exact += Q < 1e-12 * P * P
    assert worst < 1e-8, worst
    assert exact > 500                     # the touching cases were there


def exact_overlap(A, B):
    """Area and centroid of A ∩ B (both CCW) in exact rational arithmetic: Sutherland–Hodgman
    clipping of B by A's three closed half-planes, then the shoelace sums. Independent of the kernel
    and of shapely (which misjudges some exactly collinear cases)."""
    from fractions import Fraction as Fr

    poly = [(Fr(float(x)), Fr(float(y))) for x, y in B]
    av = [(Fr(float(x)), Fr(float(y))) for x, y in A]
    for k in range(3):
        (px, py), (qx, qy) = av[k], av[(k + 1) % 3]
        side = [(qx - px) * (p[1] - py) - (qy - py) * (p[0] - px) for p in poly]
        out = []
        for i, c in enumerate(poly):
            d, fc, fd = poly[(i + 1) % len(poly)], side[i], side[(i + 1) % len(poly)]
            if fc >= 0:
                out.append(c)
            if fc * fd < 0:
                t = fc / (fc - fd)
                out.append((c[0] + t * (d[0] - c[0]), c[1] + t * (d[1] - c[1])))
        poly = out
        if len(poly) < 3:
            return 0.0, np.zeros(2)
    a2 = mx = my = Fr(0)
    for i, (x0, y0) in enumerate(poly):
        x1, y1 = poly[(i + 1) % len(poly)]
        w = x0 * y1 - x1 * y0
        a2, mx, my = a2 + w, mx + w * (x0 + x1), my + w * (y0 + y1)
    if a2 == 0:
        return 0.0, np.zeros(2)
    return float(a2 / 2), np.array([float(mx / (3 * a2)), float(my / (3 * a2))])


@pytest.mark.parametrize("family", ["identical", "shared edge, same side", "shared edge, opposite sides",
                                    "b's edge on a's edge line", "b inside a, touching an edge"])
def test_exactly_degenerate_pairs_against_exact_arithmetic(family):
    """Exactly collinear edges, built from the same floating-point vertices, rotated and placed
    anywhere, vertex order rolled: the first kernel (git show 2ba0704:drumsim/geometry.py) fails four
    of the five families. Every family is now within 1e-7 of the
    size² (area) and 1e-8 of the size (centroid) of the exact result. Not better: an edge whose
    ends sit within the collinearity band (1e-8 of its length) but not on the line leaves its
    neighbours' pieces a gap of about that offset over the sine of their angle (bounded in the
    test below; docs/ARCHITECTURE.md)."""
    rng = np.random.default_rng(13)

    def third(p, q, side):
        e = q - p
        return p + rng.uniform(-0.5, 1.5) * e + side * rng.uniform(0.05, 1.5) * np.array([-e[1], e[0]])

    worst_q = worst_c = 0.0
    for _ in range(300):
        A = random_triangle(rng, 1.0, min_area_ratio=0.05)
        k = rng.integers(3)
        p, q = A[k], A[(k + 1) % 3]
        if family == "identical":
            B = A.copy()
        elif family == "shared edge, same side":
            B = np.array([p, q, third(p, q, +1)])
        elif family == "shared edge, opposite sides":
            B = np.array([q, p, third(q, p, +1)])
        elif family == "b's edge on a's edge line":
            t1, t2 = np.sort(rng.uniform(-0.7, 1.7, 2))
            P1, P2 = p + t1 * (q - p), p + (t2 + 0.05) * (q - p)
            B = np.array([P1, P2, third(P1, P2, +1)]) if rng.random() < 0.5 else np.array([P2, P1, third(P2, P1, +1)])
        else:
            # a smaller copy of A moved along edge k's normal until its edge k lies on A's edge k
            c = A.mean(axis=0)
            B = c + (A - c) * rng.uniform(0.2, 0.9)
            e = q - p
            n = np.array([e[1], -e[0]]) / np.linalg.norm(e)                  # outward normal of edge k
            B = B + n * ((p - B[k]) @ n)
        phi, s, off = rng.uniform(0, 2 * math.pi), 10 ** rng.uniform(-3, 0), rng.uniform(-3, 3, 2)
        A, B = (np.roll(T @ rot(phi).T * s + off, rng.integers(3), axis=0) for T in (A, B))
        q_k, c_k, _, _ = overlap(A, B)
        Q, C = exact_overlap(A, B)
        L = s * max(np.linalg.norm(A[i] - A[i - 1]) for i in range(3))
        worst_q = max(worst_q, abs(q_k - Q) / L ** 2)
        if Q > 1e-6 * L ** 2:
            worst_c = max(worst_c, np.abs(c_k - C).max() / L)
    assert worst_q < 1e-7 and worst_c < 1e-8, (worst_q, worst_c)


def test_edge_inside_the_collinearity_band_but_off_the_line_is_bounded():
    """The kernel's known error (docs/ARCHITECTURE.md): an edge of b whose ends lie within the
    collinearity band of an edge line of a (1e-8 of that edge's length) but not on it is snapped
    onto the line, while b's two adjacent edges keep their raw residues; the boundary loop then
    misses two pieces of length ≈ offset / sin θ (θ: b's angle between the snapped edge and an
    adjacent one), an area error of at most about 1e-8·L²/sin θ (L: a's longest edge). Bounded
    here against exact arithmetic:

    - the sliver of the first report: b's edge 5e-9 inside a's edge x = 1, running the other way,
      θ = 3.3e-3 rad: 1.5e-6 instead of 3.0e-9, within 1e-8/sin θ = 3e-6;
    - the shapes the model has (grain and wall triangles are right isosceles, θ ≥ 45°), face to
      face at offsets from 1e-13 to 1e-6 of P, inside and outside the band, both directions: at
      most 1e-8·P²/sin 45° ≈ 1.5e-8 P².

    Why that is harmless: a spurious area of 1.5e-8 P² gives a force Y·1.5e-8·P², against a
    grain's weight ρ·P²·g: 0.3/(ρ·981) ≈ 8e-5 of it at ρ = 4 g/cm² (Y = 2e7), and it acts only while
    the edges are collinear to 1e-8 (a new kernel that moves the band widens the error in
    proportion and fails here)."""
    A = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    B = np.array([[0.999999995, 0.8], [0.999999995, 0.2], [1.001, 0.5]])
    Q, _ = exact_overlap(A, B)
    assert Q == pytest.approx(2.999992481805178e-09, rel=1e-12)
    err = abs(overlap(A, B)[0] - Q)
    theta = math.atan2(0.001, 0.3)
    assert 100 * Q < err < 1e-8 / math.sin(theta)          # the error is real, and within its bound

    rng = np.random.default_rng(14)

    def quarter(P, k):
        c = [np.array([P / 2, -P / 2]), np.array([P / 2, P / 2]), np.array([-P / 2, P / 2]),
             np.array([-P / 2, -P / 2])]
        return np.array([[0.0, 0.0], c[k], c[(k + 1) % 4]])

    worst = 0.0
    inside_band = snapped_wrong = 0
    for _ in range(600):
        P = rng.uniform(0.1, 0.2)
        A = quarter(P, 0)                                   # its edge on x = P/2, upwards
        Pb = P * rng.uniform(0.5, 1.5)
        off = rng.choice([-1.0, 1.0]) * 10 ** rng.uniform(-13, -6) * P
        B = quarter(Pb, 2) + [P / 2 + Pb / 2 - off, rng.uniform(-0.8, 0.8) * P]   # edge x = P/2 − off, downwards
        if rng.random() < 0.5:                              # mirrored: the same direction, overlapping
            B = np.c_[P - B[:, 0], B[:, 1]][[0, 2, 1]]
        phi, cen = rng.uniform(0, 2 * math.pi), rng.uniform(-2, 2, 2)
        A, B = (np.roll(T @ rot(phi).T + cen, rng.integers(3), axis=0) for T in (A, B))
        Q, _ = exact_overlap(A, B)
        e = abs(overlap(A, B)[0] - Q) / (P * P)
        worst = max(worst, e)
        inside_band += abs(off) < 1e-8 * P
        snapped_wrong += e > 1e-10
    assert inside_band > 200 and snapped_wrong > 20, (inside_band, snapped_wrong)   # the family reaches the error
    assert worst < 1e-8 / math.sin(math.pi / 4), (worst, inside_band, snapped_wrong)

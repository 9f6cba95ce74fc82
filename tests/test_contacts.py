"""Triangle–triangle contacts, Eq. 20 (issue 2, item 8.2).

Equal and opposite forces at the overlap centroid, angular momentum balance about the origin,
|F| = Y·Q exactly, direction normal to the chord and pushing b out of a (checked with shapely's
area, not with the kernel), the containment fallback along the centroid line, and a case computed
by hand.
"""

import math

import numpy as np
import pytest

from conftest import random_triangle, rot, shapely_area, shapely_reference
from drumsim.models.squares.contact import contact_force, contact_force_xy

Y = 2.0e7


def force(A, B, ra=None, rb=None, size=1.0, Yc=Y):
    ra = A.mean(axis=0) if ra is None else ra
    rb = B.mean(axis=0) if rb is None else rb
    wv = np.array([A, B], dtype=np.float64)
    pos = np.array([ra, rb], dtype=np.float64)
    return contact_force(wv, pos, 0, 1, Yc, size)


def random_pairs(rng, n, scale=0.1):
    out = []
    while len(out) < n:
        A = random_triangle(rng, scale, min_area_ratio=0.03) + rng.uniform(-2, 2, 2)
        B = random_triangle(rng, scale, min_area_ratio=0.03) + A.mean(axis=0) + rng.normal(size=2) * 0.5 * scale
        if shapely_area(A, B) > 1e-6 * scale * scale:
            out.append((A, B))
    return out


def test_xy_and_array_forms_agree():
    rng = np.random.default_rng(1)
    for A, B in random_pairs(rng, 50):
        r1 = force(A, B)
        r2 = contact_force_xy(*A.ravel(), *B.ravel(), *A.mean(axis=0), *B.mean(axis=0), Y, 1.0)
        assert r1 == r2


def test_magnitude_direction_and_balance():
    """|F| = Y·Q; F ⟂ chord; moving b along F decreases Q (shapely); torques about the origin
    τa + τb + ra×Fa + rb×Fb = 0; swapping the roles of a and b reverses the force."""
    rng = np.random.default_rng(2)
    for A, B in random_pairs(rng, 400):
        fbx, fby, ta, tb, q, depth, fb = force(A, B)
        Q, C, nc, ch = shapely_reference(A, B)
        F = np.array([fbx, fby])
        assert q == pytest.approx(Q, rel=1e-9)
        if nc == 0:
            continue
        assert fb == 0
        assert np.linalg.norm(F) == pytest.approx(Y * q, rel=1e-13)
        assert abs(F @ ch) <= 1e-12 * np.linalg.norm(F) * np.linalg.norm(ch)
        # pushing b out of a: a small move of b along F lowers the overlap (to first order by
        # |∇Q|·h, the length of the chord times h)
        h = 1e-5 * 0.1
        u = F / np.linalg.norm(F)
        assert shapely_area(A, B + h * u) < Q
        slope = (shapely_area(A, B + h * u) - shapely_area(A, B - h * u)) / (2 * h)
        assert slope == pytest.approx(-np.linalg.norm(ch), rel=1e-4)
        # depth ratio Q / |chord| / size
        assert depth == pytest.approx(Q / np.linalg.norm(ch), rel=1e-8)
        # torques about each centroid from the force at the overlap centroid
        ra, rb = A.mean(axis=0), B.mean(axis=0)
        cr = lambda r, f: r[0] * f[1] - r[1] * f[0]   # noqa: E731
        assert tb == pytest.approx(cr(C - rb, F), rel=1e-7, abs=1e-9 * Y * q * 0.1)
        assert ta == pytest.approx(cr(C - ra, -F), rel=1e-7, abs=1e-9 * Y * q * 0.1)
        total = ta + tb + cr(ra, -F) + cr(rb, F)
        scale = np.linalg.norm(F) * (np.abs(A).max() + np.abs(B).max())
        assert abs(total) < 1e-13 * scale
        # roles swapped: force on a (now "b") is −F, torques exchanged
        fax2, fay2, tb2, ta2, q2, _, _ = force(B, A)
        assert np.allclose([fax2, fay2], -F, rtol=1e-10, atol=1e-10 * np.linalg.norm(F))
        assert ta2 == pytest.approx(ta, rel=1e-8, abs=1e-10 * scale)
        assert tb2 == pytest.approx(tb, rel=1e-8, abs=1e-10 * scale)


def test_no_overlap_no_force():
    A = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    for B in (A + [1.01, 0.0], A + [0.0, 1.01], A + [0.51, 0.51], -A - 0.01):   # −A: turned by π
        assert force(A, B) == (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0)


def test_hand_computed_contact():
    """a = (0,0),(2,0),(0,2), b = a + (0.5, −0.25). Overlap: the triangle (0.5,0),(2,0),(0.5,1.5),
    Q = 1.125, centroid (1, 0.5). b's boundary inside a is its left leg (x = 0.5), so the force is
    horizontal and pushes b to +x: F_b = (Y·Q, 0). Centroids ra = (2/3, 2/3), rb = (7/6, 5/12).
    τb = (c − rb) × F_b = −(0.5 − 5/12)·YQ = −YQ/12; τa = (c − ra) × (−F_b) = (0.5 − 2/3)·YQ = −YQ/6.
    Depth: Q/|chord| = 1.125/1.5 = 0.75, over size 0.5 → 1.5."""
    A = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]])
    B = A + np.array([0.5, -0.25])
    Yc = 3.0
    fbx, fby, ta, tb, q, depth, fb = force(A, B, size=0.5, Yc=Yc)
    YQ = Yc * 1.125
    assert q == pytest.approx(1.125, rel=1e-14)
    assert fbx == pytest.approx(YQ, rel=1e-14)
    assert fby == pytest.approx(0.0, abs=1e-14)
    assert tb == pytest.approx(-YQ / 12.0, rel=1e-12)
    assert ta == pytest.approx(-YQ / 6.0, rel=1e-12)
    assert depth == pytest.approx(1.5, rel=1e-13)
    assert fb == 0


def test_hand_computed_contact_mirrored():
    """The same overlap seen with b on the left of a (mirror x → −x): the force on b points to −x
    and the torques change sign."""
    M = np.array([[-1.0, 0.0], [0.0, 1.0]])
    A = (np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]]) @ M.T)[[0, 2, 1]]
    B = A + np.array([-0.5, -0.25])
    fbx, fby, ta, tb, q, depth, fb = force(A, B, Yc=1.0)
    assert fbx == pytest.approx(-1.125, rel=1e-14)
    assert fby == pytest.approx(0.0, abs=1e-14)
    assert tb == pytest.approx(1.125 / 12.0, rel=1e-12)
    assert ta == pytest.approx(1.125 / 6.0, rel=1e-12)


def test_face_contact_of_two_grains_triangles():
    """The right triangle of a grain (apex at its centre, face x = P/2) pressed by d into the left
    triangle of a neighbour (apex at P − d). The overlap is the hexagon between the faces,
    x ∈ [P/2 − d, P/2], |y| ≤ min(x, P − d − x): Q = 2·2∫ x dx over [P/2 − d, P/2 − d/2] = Pd − 3d²/2.
    Its 6 vertices are all crossings; by the y-symmetry the force is along +x on the right-hand body,
    with |F| = Y·Q and no torque about either centroid (both on y = 0)."""
    P = 0.1
    d = 1e-3
    A = np.array([[0.0, 0.0], [P / 2, -P / 2], [P / 2, P / 2]])          # right triangle of grain 1
    B = np.array([[P - d, 0.0], [P / 2 - d, P / 2], [P / 2 - d, -P / 2]])   # left triangle of grain 2
    fbx, fby, ta, tb, q, depth, fb = force(A, B, size=P)
    Q = P * d - 1.5 * d * d
    assert q == pytest.approx(Q, rel=1e-10)
    assert shapely_area(A, B) == pytest.approx(Q, rel=1e-10)
    assert depth == pytest.approx(Q / (P - 3 * d) / P, rel=1e-10)   # chord (0, −(P − 3d))
    assert fbx == pytest.approx(Y * Q, rel=1e-12)
    assert fby == pytest.approx(0.0, abs=1e-9 * Y * Q)
    assert abs(ta) < 1e-9 * Y * Q * P and abs(tb) < 1e-9 * Y * Q * P


@pytest.mark.parametrize("inner_is_b", [True, False])
def test_containment_fallback(inner_is_b):
    """No crossing: the force falls back to the centroid line (a → b), is flagged, |F| = Y·Q with
    Q the smaller area, depth ratio √Q/size; momentum still balances."""
    rng = np.random.default_rng(3)
    from shapely.geometry import Polygon

    n = 0
    while n < 100:
        big = random_triangle(rng, 1.0, min_area_ratio=0.1)
        g = big.mean(axis=0)
        small = g + 0.25 * (big - g) @ rot(rng.uniform(-0.3, 0.3)).T + rng.normal(size=2) * 0.02
        if not Polygon(big).buffer(-1e-6).contains(Polygon(small)):
            continue
        n += 1
        A, B = (big, small) if inner_is_b else (small, big)
        fbx, fby, ta, tb, q, depth, fb = force(A, B, size=0.7)
        F = np.array([fbx, fby])
        e1, e2 = small[1] - small[0], small[2] - small[0]
        Qs = 0.5 * (e1[0] * e2[1] - e1[1] * e2[0])
        assert fb == 1
        assert q == pytest.approx(Qs, rel=1e-12)
        d = B.mean(axis=0) - A.mean(axis=0)
        assert np.allclose(F, Y * Qs * d / np.linalg.norm(d), rtol=1e-12, atol=1e-9 * Y * Qs)
        assert depth == pytest.approx(math.sqrt(Qs) / 0.7, rel=1e-12)
        ra, rb = A.mean(axis=0), B.mean(axis=0)
        cr = lambda r, f: r[0] * f[1] - r[1] * f[0]   # noqa: E731
        total = ta + tb + cr(ra, -F) + cr(rb, F)
        assert abs(total) < 1e-12 * np.linalg.norm(F) * (1 + np.abs(A).max())
        # the torque is that of the force applied at the inner triangle's centroid
        assert tb == pytest.approx(cr(small.mean(axis=0) - rb, F), abs=1e-9 * Y * Qs)


def test_concentric_containment_has_a_finite_direction():
    """Same centroid (d = 0): the fallback still gives a finite force of magnitude Y·Q."""
    A = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 3.0]])
    B = (A - 1.0) * 0.5 + 1.0
    fbx, fby, ta, tb, q, depth, fb = force(A, B)
    assert fb == 1 and np.isfinite([fbx, fby, ta, tb]).all()
    assert math.hypot(fbx, fby) == pytest.approx(Y * 1.125, rel=1e-12)


def test_soa_block_equals_scalar_kernel():
    """contact_forces_soa (the SIMD loop the engine runs) gives, column by column, exactly the
    values of contact_force_xy: overlapping, disjoint, containment and concentric pairs mixed, and
    a column count that leaves a remainder after the SIMD lanes."""
    from drumsim.models.squares.contact import OUT_ROWS, SOA_CHUNK, SOA_STRIDE, X_ROWS, contact_forces_soa

    rng = np.random.default_rng(11)
    rows = []
    for A, B in random_pairs(rng, 120):
        rows.append((A, B, A.mean(axis=0), B.mean(axis=0), 0.1))
    for _ in range(60):                       # mostly disjoint
        A = random_triangle(rng, 0.1) + rng.uniform(-2, 2, 2)
        rows.append((A, random_triangle(rng, 0.1) + A.mean(axis=0) + rng.normal(size=2) * 0.3,
                     A.mean(axis=0), None, 0.08))
    for _ in range(20):                       # b inside a, and concentric
        A = random_triangle(rng, 1.0)
        c = A.mean(axis=0)
        B = (A - c) * 0.3 + c
        rows.append((A, B, c, B.mean(axis=0) + rng.normal(size=2) * 1e-3, 0.5))
        rows.append((A, B, c, c, 0.5))
    m = len(rows)
    assert m % 8 != 0 and m <= SOA_CHUNK
    X = np.zeros(X_ROWS * SOA_STRIDE)
    for i, (A, B, ra, rb, size) in enumerate(rows):
        rb = B.mean(axis=0) if rb is None else rb
        vals = [*A.ravel(), *B.ravel(), *ra, *rb, size]
        X[np.arange(X_ROWS) * SOA_STRIDE + i] = vals
    out = np.full(OUT_ROWS * SOA_STRIDE, np.nan)
    contact_forces_soa(m, X, Y, out)
    out = out.reshape(OUT_ROWS, SOA_STRIDE)
    kinds = {"overlap": 0, "none": 0, "fallback": 0}
    for i, (A, B, ra, rb, size) in enumerate(rows):
        rb = B.mean(axis=0) if rb is None else rb
        ref = contact_force_xy(*A.ravel(), *B.ravel(), *ra, *rb, Y, size)
        assert tuple(out[:, i]) == ref, i
        kinds["none" if ref[4] == 0 else ("fallback" if ref[6] else "overlap")] += 1
    assert np.all(np.isnan(out[:, m:m + 1]))            # columns past m untouched
    assert min(kinds.values()) >= 15, kinds

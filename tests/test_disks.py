"""Tests of drumsim/forces/disks.py: disk contacts (paper Eqs. 2-6) and compound-grain springs.

Each test is built so that a wrong sign, factor or index makes it fail: exact hand-computed
forces, conservation laws about arbitrary origins, collision restitution against an independent
1-D integration, the two friction regimes on a slope, and the rigidity of the compound grain.
"""

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from numba import njit

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drumsim.models.disks.forces import (  # noqa: E402
    HERTZ_OMEGA_FACTOR,
    compound_layout,
    compound_spin,
    compound_stiffness_eigenvalues,
    compound_torque_forces,
    disk_pair_force,
    disk_restitution,
    disk_wall_force,
    hertz_energy,
    hertz_max_overlap,
    hertz_omega,
    spring_energy,
    spring_force,
)

Y = 2.0e7
G = 981.0


def cross(ax, ay, bx, by):
    return ax * by - ay * bx


# ---------------------------------------------------------------------------------------------
# hand-computed contact
# ---------------------------------------------------------------------------------------------
#
# Disk i: r = (0.1, 0), v = (-1, 2), omega = 10, R = 0.06, m = 0.3
# Disk j: r = (0, 0),   v = (1, -1), omega = -20, R = 0.05, m = 0.6
# Y = 2e7, gamma_n = 1000, gamma_s = 500, mu = 0.5
#
# d = 0.1, overlap xi = 0.06 + 0.05 - 0.1 = 0.01, n = (1, 0) (from j to i), t = z x n = (0, 1)
# m_eff = 0.3*0.6/0.9 = 0.2
# elastic: Y xi^1.5 = 2e7 * 1e-3 = 20000
# dxi/dt = (v_j - v_i).n = (2, -3).(1, 0) = 2 (approaching): dashpot 0.2*1000*2 = 400
# F_N = 20400 (along +n on i)
# levers a_i = 0.06 - 0.005 = 0.055, a_j = 0.05 - 0.005 = 0.045 (a_i + a_j = d)
# v_t = (v_j - v_i).t + a_i w_i + a_j w_j = -3 + 0.55 - 0.9 = -3.35
# viscous m_eff gamma_s |v_t| = 0.2*500*3.35 = 335 < mu F_N = 10200 -> F_S = sign(v_t)*335 = -335
# force on i = F_N n + F_S t = (20400, -335)
# torques tau_i = -a_i F_S = 0.055*335 = 18.425, tau_j = -a_j F_S = 0.045*335 = 15.075
# (j's surface slides down past i's left side and drags it down: torque on i counter-clockwise.)
# angular momentum about the origin: r_i x F + tau_i + tau_j = 0.1*(-335) + 33.5 = 0.
HAND_I = (0.1, 0.0, -1.0, 2.0, 10.0, 0.06, 0.3)
HAND_J = (0.0, 0.0, 1.0, -1.0, -20.0, 0.05, 0.6)


def test_hand_computed_pair():
    fx, fy, ti, tj, ov = disk_pair_force(*HAND_I, *HAND_J, Y, 1000.0, 500.0, 0.5)
    assert ov == pytest.approx(0.01, rel=1e-12)
    assert fx == pytest.approx(20400.0, rel=1e-12)
    assert fy == pytest.approx(-335.0, rel=1e-12)
    assert ti == pytest.approx(18.425, rel=1e-12)
    assert tj == pytest.approx(15.075, rel=1e-12)


def test_hand_computed_swapped_order():
    # Same contact seen from j: force on j is -(20400, -335), torques exchanged.
    fx, fy, ti, tj, ov = disk_pair_force(*HAND_J, *HAND_I, Y, 1000.0, 500.0, 0.5)
    assert (fx, fy) == (pytest.approx(-20400.0, rel=1e-12), pytest.approx(335.0, rel=1e-12))
    assert ti == pytest.approx(15.075, rel=1e-12)
    assert tj == pytest.approx(18.425, rel=1e-12)
    assert ov == pytest.approx(0.01, rel=1e-12)


def test_hand_computed_coulomb_cap():
    # gamma_s = 1e5: viscous 0.2*1e5*3.35 = 67000 > mu F_N = 10200, so F_S = -10200;
    # tau_i = 0.055*10200 = 561, tau_j = 0.045*10200 = 459.
    fx, fy, ti, tj, ov = disk_pair_force(*HAND_I, *HAND_J, Y, 1000.0, 1.0e5, 0.5)
    assert fx == pytest.approx(20400.0, rel=1e-12)
    assert fy == pytest.approx(-10200.0, rel=1e-12)
    assert ti == pytest.approx(561.0, rel=1e-12)
    assert tj == pytest.approx(459.0, rel=1e-12)


def test_hand_computed_wall():
    # j as a kinematic wall disk: m_eff = m_i = 0.3. Dashpot 0.3*1000*2 = 600 -> F_N = 20600;
    # viscous 0.3*500*3.35 = 502.5 -> F_S = -502.5; tau_i = 0.055*502.5 = 27.6375,
    # tau_w = 0.045*502.5 = 22.6125.
    xj, yj, vxj, vyj, wj, rj, _ = HAND_J
    expected = (20600.0, -502.5, 27.6375, 22.6125, 0.01)
    got = disk_wall_force(*HAND_I, xj, yj, vxj, vyj, wj, rj, Y, 1000.0, 500.0, 0.5)
    got_inf = disk_pair_force(*HAND_I, xj, yj, vxj, vyj, wj, rj, math.inf, Y, 1000.0, 500.0, 0.5)
    for a, b, c in zip(got, got_inf, expected):
        assert a == pytest.approx(c, rel=1e-12)
        assert b == a
    # infinite mass as the first body: m_eff = mass of the other body, 0.3; force on the wall
    # disk = -(20000 + 0.3*1000*2)
    got_first = disk_pair_force(xj, yj, vxj, vyj, wj, rj, math.inf, *HAND_I, Y, 1000.0, 500.0, 0.5)
    assert got_first[0] == pytest.approx(-(20000.0 + 0.3 * 1000.0 * 2.0), rel=1e-12)
    # two kinematic bodies do not interact
    assert disk_pair_force(*HAND_I[:6], math.inf, xj, yj, vxj, vyj, wj, rj, math.inf,
                           Y, 1000.0, 500.0, 0.5)[:4] == (0.0, 0.0, 0.0, 0.0)


def test_no_contact_and_never_attractive():
    # apart: all zeros
    assert disk_pair_force(0.2, 0, 0, 0, 0, 0.05, 1, 0, 0, 0, 0, 0, 0.05, 1, Y, 1e3, 1e3, 0.5) == (0.0,) * 5
    # touching exactly: zero
    assert disk_pair_force(0.1, 0, -1, 0, 0, 0.05, 1, 0, 0, 0, 0, 0, 0.05, 1, Y, 1e3, 1e3, 0.5)[:4] == (0.0,) * 4
    # hand case, but i leaves at 150 cm/s: dxi/dt = 1 - 150 = -149, 20000 - 0.2*1000*149 < 0
    # -> clipped to 0, and with F_N = 0 the Coulomb cap removes the shear force too
    xi_, yi_, _, _, wi, ri, mi = HAND_I
    fx, fy, ti, tj, ov = disk_pair_force(xi_, yi_, 150.0, 2.0, wi, ri, mi, *HAND_J, Y, 1000.0, 500.0, 0.5)
    assert (fx, fy, ti, tj) == (0.0, 0.0, 0.0, 0.0)
    assert ov == pytest.approx(0.01)
    # leaving slower, v_i = (5, 2): dxi/dt = 1 - 5 = -4 -> F_N = 20000 - 0.2*1000*4 = 19200
    fx, *_ = disk_pair_force(xi_, yi_, 5.0, 2.0, wi, ri, mi, *HAND_J, Y, 1000.0, 500.0, 0.0)
    assert fx == pytest.approx(20000.0 - 0.2 * 1000.0 * 4.0, rel=1e-12)


def _rot(th, x, y):
    c, s = math.cos(th), math.sin(th)
    return c * x - s * y, s * x + c * y


def test_rotation_and_translation_invariance():
    # Rotate the hand case by 2.1 rad about the origin, then shift by (3, -7) and add a common
    # velocity (0.4, 0.9) plus nothing else (a common translation velocity does not change the
    # relative velocities). Forces rotate, torques do not change.
    th, sx, sy, ux, uy = 2.1, 3.0, -7.0, 0.4, 0.9
    args = []
    for (x, y, vx, vy, w, r, m) in (HAND_I, HAND_J):
        X, Yy = _rot(th, x, y)
        VX, VY = _rot(th, vx, vy)
        args += [X + sx, Yy + sy, VX + ux, VY + uy, w, r, m]
    fx, fy, ti, tj, ov = disk_pair_force(*args, Y, 1000.0, 500.0, 0.5)
    ex, ey = _rot(th, 20400.0, -335.0)
    assert fx == pytest.approx(ex, rel=1e-10, abs=1e-8)
    assert fy == pytest.approx(ey, rel=1e-10, abs=1e-8)
    assert ti == pytest.approx(18.425, rel=1e-9)
    assert tj == pytest.approx(15.075, rel=1e-9)


# ---------------------------------------------------------------------------------------------
# Coulomb cap, momentum balance, dissipation
# ---------------------------------------------------------------------------------------------


def _random_pair(rng):
    ri, rj = rng.uniform(0.03, 0.12, 2)
    th = rng.uniform(0, 2 * math.pi)
    d = (ri + rj) * rng.uniform(0.85, 0.999)
    xj, yj = rng.uniform(-3, 3, 2)
    xi, yi = xj + d * math.cos(th), yj + d * math.sin(th)
    vxi, vyi, vxj, vyj = rng.normal(0, 30, 4)
    wi, wj = rng.normal(0, 300, 2)
    mi, mj = rng.uniform(0.01, 1.0, 2)
    return (xi, yi, vxi, vyi, wi, ri, mi), (xj, yj, vxj, vyj, wj, rj, mj)


def _geometry(I, J):
    dx, dy = I[0] - J[0], I[1] - J[1]
    d = math.hypot(dx, dy)
    nx, ny = dx / d, dy / d
    ov = I[5] + J[5] - d
    ai, aj = I[5] - ov / 2, J[5] - ov / 2
    vt = (J[2] - I[2]) * (-ny) + (J[3] - I[3]) * nx + ai * I[4] + aj * J[4]
    return nx, ny, ov, ai, aj, vt


def test_coulomb_cap_and_viscous_branch():
    rng = np.random.default_rng(7)
    n_cap = n_visc = 0
    for _ in range(300):
        I, J = _random_pair(rng)
        meff = I[6] * J[6] / (I[6] + J[6])
        nx, ny, ov, ai, aj, vt = _geometry(I, J)
        for gs in (1.0e9, 1.0e-3):
            fx, fy, ti, tj, _ = disk_pair_force(*I, *J, Y, 500.0, gs, 0.4)
            fn = fx * nx + fy * ny
            fs_proj = -fx * ny + fy * nx  # component along t = (-ny, nx)
            if fn == 0.0:
                assert fs_proj == 0.0 and ti == 0.0 and tj == 0.0
                continue
            # the kernel's shear force, recovered without the round-off of F_N: tau_i = -a_i F_S
            fs = -ti / ai
            assert fs_proj == pytest.approx(fs, rel=1e-9, abs=1e-14 * fn)
            assert tj == pytest.approx(-aj * fs, rel=1e-12)
            if gs > 1:  # huge gamma_s: capped exactly at mu F_N, along sign(v_t)
                assert abs(fs) == pytest.approx(0.4 * fn, rel=1e-12)
                n_cap += 1
            else:  # tiny gamma_s: viscous m_eff gamma_s |v_t|
                assert abs(fs) == pytest.approx(meff * gs * abs(vt), rel=1e-12)
                n_visc += 1
            assert fs * vt > 0
    assert n_cap > 100 and n_visc > 100


def test_momentum_balance_random_pairs():
    rng = np.random.default_rng(11)
    for _ in range(2000):
        I, J = _random_pair(rng)
        mu = rng.uniform(0, 1)
        gn, gs = rng.uniform(0, 5000, 2)
        fx, fy, ti, tj, ov = disk_pair_force(*I, *J, Y, gn, gs, mu)
        assert ov > 0
        ox, oy = rng.uniform(-50, 50, 2)  # arbitrary origin
        # force on j is -F; angular momentum rate about O
        L = (cross(I[0] - ox, I[1] - oy, fx, fy) + ti + cross(J[0] - ox, J[1] - oy, -fx, -fy) + tj)
        scale = math.hypot(fx, fy) * (math.hypot(I[0] - ox, I[1] - oy) + 1.0) + abs(ti) + abs(tj)
        assert abs(L) <= 1e-13 * scale
        # the same about the origin of the coordinates
        L0 = cross(I[0], I[1], fx, fy) + ti - cross(J[0], J[1], fx, fy) + tj
        assert abs(L0) <= 1e-13 * (math.hypot(fx, fy) * (abs(I[0]) + abs(I[1]) + 1) + abs(ti) + abs(tj))


def test_shear_power_is_dissipative_and_total_power_with_Y0():
    rng = np.random.default_rng(3)
    for _ in range(2000):
        I, J = _random_pair(rng)
        nx, ny, ov, ai, aj, vt = _geometry(I, J)
        fx, fy, ti, tj, _ = disk_pair_force(*I, *J, Y, 2000.0, 2000.0, 0.5)
        fn = fx * nx + fy * ny
        fs = -fx * ny + fy * nx
        # shear power: F_S t.(v_i - v_j) + tau_i w_i + tau_j w_j = -|F_S||v_t|
        p_shear = fs * (-ny * (I[2] - J[2]) + nx * (I[3] - J[3])) + ti * I[4] + tj * J[4]
        tol = 1e-12 * (abs(fn) + abs(fs)) * (abs(vt) + 100.0)
        assert p_shear == pytest.approx(-abs(fs) * abs(vt), rel=1e-9, abs=tol)
        assert p_shear <= tol
        # without elasticity every force is dissipative
        fx, fy, ti, tj, _ = disk_pair_force(*I, *J, 0.0, 2000.0, 2000.0, 0.5)
        p = fx * (I[2] - J[2]) + fy * (I[3] - J[3]) + ti * I[4] + tj * J[4]
        assert p <= 1e-9 * (abs(fx) + abs(fy)) * 100


# ---------------------------------------------------------------------------------------------
# restitution
# ---------------------------------------------------------------------------------------------


@njit(cache=False)
def _collide_2d(ri, mi, rj, mj, th, v, Y, gn, gs, mu, h):
    """Head-on collision along direction th, RK4 on both disks' (x, y, phi, vx, vy, w).

    Starts at first touch with relative normal speed v. Returns (normal relative velocity
    after / before, largest overlap).
    """
    nx, ny = math.cos(th), math.sin(th)
    s = np.zeros(12)
    d0 = ri + rj
    s[0], s[1] = 0.3 + d0 * nx, -0.2 + d0 * ny  # i
    s[6], s[7] = 0.3, -0.2  # j
    # i moves toward j with v*mj/(mi+mj), j toward i with v*mi/(mi+mj) (zero total momentum
    # plus a common drift (1.5, -0.7) to make it non-trivial)
    s[3], s[4] = -v * mj / (mi + mj) * nx + 1.5, -v * mj / (mi + mj) * ny - 0.7
    s[9], s[10] = v * mi / (mi + mj) * nx + 1.5, v * mi / (mi + mj) * ny - 0.7
    Ji, Jj = 0.5 * mi * ri * ri, 0.5 * mj * rj * rj
    k = np.zeros((4, 12))
    started = False
    ovmax = 0.0
    for step in range(10_000_000):
        for st in range(4):
            if st == 0:
                u = s.copy()
            elif st == 3:
                u = s + h * k[2]
            else:
                u = s + 0.5 * h * k[st - 1]
            fx, fy, ti, tj, ov = disk_pair_force(u[0], u[1], u[3], u[4], u[5], ri, mi,
                                                 u[6], u[7], u[9], u[10], u[11], rj, mj, Y, gn, gs, mu)
            k[st, 0], k[st, 1], k[st, 2] = u[3], u[4], u[5]
            k[st, 3], k[st, 4], k[st, 5] = fx / mi, fy / mi, ti / Ji
            k[st, 6], k[st, 7], k[st, 8] = u[9], u[10], u[11]
            k[st, 9], k[st, 10], k[st, 11] = -fx / mj, -fy / mj, tj / Jj
        s = s + h / 6.0 * (k[0] + 2 * k[1] + 2 * k[2] + k[3])
        dx, dy = s[0] - s[6], s[1] - s[7]
        ovn = ri + rj - math.sqrt(dx * dx + dy * dy)
        ovmax = max(ovmax, ovn)
        if ovn > 0:
            started = True
        elif started:
            break
    vn_after = (s[3] - s[9]) * nx + (s[4] - s[10]) * ny  # > 0 when separating
    return vn_after / v, ovmax


@njit(cache=False)
def _ode_1d(meff, v, Y, gn, h):
    """Independent 1-D integration of m xi'' = -max(0, Y xi^1.5 + m gn xi'), RK4."""
    x, u = 0.0, v
    xmax = 0.0
    for _ in range(100_000_000):
        a = np.empty(4)
        b = np.empty(4)
        xs, us = x, u
        for st in range(4):
            if st == 1 or st == 2:
                xs, us = x + 0.5 * h * a[st - 1], u + 0.5 * h * b[st - 1]
            elif st == 3:
                xs, us = x + h * a[2], u + h * b[2]
            f = 0.0
            if xs > 0:
                f = Y * xs ** 1.5 + meff * gn * us
                if f < 0:
                    f = 0.0
            a[st] = us
            b[st] = -f / meff
        x += h / 6 * (a[0] + 2 * a[1] + 2 * a[2] + a[3])
        u += h / 6 * (b[0] + 2 * b[1] + 2 * b[2] + b[3])
        xmax = max(xmax, x)
        if x <= 0.0:
            break
    return -u / v, xmax


@pytest.mark.parametrize("ri,rj,v,gn", [
    (0.05, 0.05, 50.0, 2000.0),
    (0.05, 0.10, 10.0, 2000.0),
    (0.08, 0.06, 100.0, 500.0),
    (0.05, 0.05, 1.0, 2000.0),
])
def test_restitution_against_1d_ode(ri, rj, v, gn):
    rho = 10.0
    mi, mj = rho * math.pi * ri**2, rho * math.pi * rj**2
    meff = mi * mj / (mi + mj)
    tscale = hertz_max_overlap(meff, v, Y) / v  # a collision lasts about 3 of these
    e2d, ov2d = _collide_2d(ri, mi, rj, mj, 0.7, v, Y, gn, 2000.0, 0.5, tscale / 2000)
    e1d, ov1d = _ode_1d(meff, v, Y, gn, tscale / 4000)
    assert 0.0 < e1d < 1.0
    assert e2d == pytest.approx(e1d, rel=1e-2)  # the required 1 %
    assert e2d == pytest.approx(e1d, rel=1e-4)  # what the integrators actually give
    assert ov2d == pytest.approx(ov1d, rel=1e-3)
    assert disk_restitution(meff, v, Y, gn) == pytest.approx(e1d, rel=1e-4)


def test_restitution_elastic_limit_and_hertz_formulas():
    ri = rj = 0.05
    m = 10.0 * math.pi * ri**2
    meff = m / 2
    v = 30.0
    tscale = hertz_max_overlap(meff, v, Y) / v
    e2d, ov2d = _collide_2d(ri, m, rj, m, -1.3, v, Y, 0.0, 2000.0, 0.5, tscale / 2000)
    assert abs(e2d - 1.0) < 1e-6
    assert abs(disk_restitution(meff, v, Y, 0.0) - 1.0) < 1e-6
    # energy balance 1/2 m v^2 = 2/5 Y xi_max^(5/2) fixes the largest overlap
    assert ov2d == pytest.approx(hertz_max_overlap(meff, v, Y), rel=1e-5)
    assert 0.5 * meff * v * v == pytest.approx(hertz_energy(ov2d, Y), rel=1e-5)
    xm = hertz_max_overlap(meff, v, Y)
    assert hertz_omega(meff, v, Y) == pytest.approx(math.sqrt(1.5 * Y * math.sqrt(xm) / meff), rel=1e-12)
    assert hertz_omega(meff, v, Y) == pytest.approx(HERTZ_OMEGA_FACTOR * Y**0.4 * meff**-0.4 * v**0.2, rel=1e-12)
    # damped-Hertz scaling: e depends on beta = gamma (m/Y)^(2/5) v^(-1/5) only, and falls
    # as the impact gets slower (1 - e grows like v^(-1/5) for small beta)
    e_a = disk_restitution(meff, v, Y, 2000.0)
    # m -> 32 m multiplies (m/Y)^(2/5) by 4; v -> 4^5 v divides v^(-1/5) by 4: same beta
    e_b = disk_restitution(meff * 32.0, v * 4.0**5, Y, 2000.0)
    assert e_b == pytest.approx(e_a, rel=1e-6)
    es = [disk_restitution(meff, vv, Y, 2000.0) for vv in (1.0, 10.0, 100.0)]
    assert es[0] < es[1] < es[2] < 1.0


# ---------------------------------------------------------------------------------------------
# a disk on a tilted plane: creep, Coulomb sliding, rolling
# ---------------------------------------------------------------------------------------------
#
# The plane is a fixed wall disk of radius RW = 1e4 cm centred at (0, -RW): its top is y = 0
# (slope change over the 0.3 cm travelled: 3e-5 rad). Gravity is tilted instead of the wall:
# g = G (sin a, -cos a), so "downhill" is +x. The disk (r = 0.05, rho = 10) starts at rest at the
# static overlap xi_eq = (m G cos a / Y)^(2/3).
#
# Rotation locked (a sliding block, J = infinity): tangential equation m dv/dt = m G sin a - F_S.
#   tan a < mu: the viscous branch balances gravity at v = G sin a / gamma_s, since
#   m gamma_s v = m G sin a < mu m G cos a = mu F_N. Approach rate gamma_s. (Creep, no sticking:
#   the history-free law has no static friction.)
#   tan a > mu: the cap wins once v > mu G cos a / gamma_s: dv/dt = G (sin a - mu cos a).
# Free disk (J = m r^2/2, lever a_l = r - xi_eq/2): slip s = v + w a_l obeys
#   ds/dt = G sin a - F_S/m (1 + m a_l^2 / J);
#   viscous branch: s -> G sin a / (gamma_s (1 + m a_l^2/J)) (about G sin a / (3 gamma_s)) and
#   the disk accelerates at G sin a - gamma_s s = G sin a q/(1+q), q = m a_l^2/J (about 2/3 g sin a);
#   this needs F_S = m G sin a/(1+q) < mu m G cos a, i.e. tan a < mu (1 + q) (about 3 mu).
#   beyond: F_S = mu m G cos a, dv/dt = G (sin a - mu cos a), dw/dt = -mu m G cos a a_l / J.

RW = 1.0e4


@njit(cache=False)
def _slope_run(alpha, r, m, J, gn, gs, mu, locked, h, nsteps, t1):
    gx, gy = G * math.sin(alpha), -G * math.cos(alpha)
    xeq = (m * G * math.cos(alpha) / Y) ** (2.0 / 3.0)
    s = np.zeros(6)  # x, y, phi, vx, vy, w
    s[1] = r - xeq
    k = np.zeros((4, 6))
    rec_t1 = np.zeros(6)
    for step in range(nsteps):
        for st in range(4):
            if st == 0:
                u = s.copy()
            elif st == 3:
                u = s + h * k[2]
            else:
                u = s + 0.5 * h * k[st - 1]
            fx, fy, ti, tw, ov = disk_wall_force(u[0], u[1], u[3], u[4], u[5], r, m,
                                                 0.0, -RW, 0.0, 0.0, 0.0, RW, Y, gn, gs, mu)
            k[st, 0], k[st, 1], k[st, 2] = u[3], u[4], u[5]
            k[st, 3], k[st, 4] = fx / m + gx, fy / m + gy
            k[st, 5] = 0.0 if locked else ti / J
        s = s + h / 6.0 * (k[0] + 2 * k[1] + 2 * k[2] + k[3])
        if step + 1 == t1:
            rec_t1[:] = s
    return rec_t1, s, xeq


def _slope(alpha_deg, locked, gs=500.0, mu=0.5, T=0.04, T1=0.02, h=1e-5):
    r, rho = 0.05, 10.0
    m = rho * math.pi * r * r
    J = 0.5 * m * r * r
    a = math.radians(alpha_deg)
    n = int(round(T / h))
    n1 = int(round(T1 / h))
    s1, s2, xeq = _slope_run(a, r, m, J, 2000.0, gs, mu, locked, h, n, n1)
    return s1, s2, xeq, m, J, r, a, T - T1


def test_slope_creep_when_tan_alpha_below_mu_locked_rotation():
    gs = 500.0
    s1, s2, xeq, m, J, r, a, dt = _slope(10.0, True, gs=gs)
    v_creep = G * math.sin(a) / gs  # 0.341 cm/s
    assert s2[3] == pytest.approx(v_creep, rel=1e-3)
    assert s1[3] == pytest.approx(v_creep, rel=1e-3)  # already steady: it creeps, no acceleration
    assert abs(s2[4]) < 1e-6 and abs(s2[5]) == 0.0
    # on the viscous branch, well below the cap
    assert m * gs * v_creep < 0.5 * m * G * math.cos(a)


def test_slope_coulomb_sliding_when_tan_alpha_above_mu_locked_rotation():
    s1, s2, xeq, m, J, r, a, dt = _slope(35.0, True)
    acc = (s2[3] - s1[3]) / dt
    assert acc == pytest.approx(G * (math.sin(a) - 0.5 * math.cos(a)), rel=1e-3)  # 160.9 cm/s^2
    # on the capped branch over the whole window: m gamma_s v > mu m g cos a, i.e. v > 0.80 cm/s
    assert s1[3] > 2 * 0.5 * G * math.cos(a) / 500.0


def test_slope_free_disk_rolls_with_constant_slip():
    gs = 500.0
    s1, s2, xeq, m, J, r, a, dt = _slope(20.0, False, gs=gs)
    al = r - xeq / 2
    q = m * al * al / J
    slip = s2[3] + s2[5] * al
    assert slip == pytest.approx(G * math.sin(a) / (gs * (1 + q)), rel=1e-3)
    acc = (s2[3] - s1[3]) / dt
    assert acc == pytest.approx(G * math.sin(a) * q / (1 + q), rel=1e-3)  # about 2/3 g sin a
    assert s2[5] < 0  # rolls clockwise going downhill (+x)
    # the regime condition used: viscous branch while tan a < mu (1 + q) (about 3 mu)
    assert math.tan(a) < 0.5 * (1 + q)


def test_slope_free_disk_slides_beyond_three_mu():
    s1, s2, xeq, m, J, r, a, dt = _slope(60.0, False)
    al = r - xeq / 2
    acc = (s2[3] - s1[3]) / dt
    assert acc == pytest.approx(G * (math.sin(a) - 0.5 * math.cos(a)), rel=1e-3)  # 604 cm/s^2
    wdot = (s2[5] - s1[5]) / dt
    assert wdot == pytest.approx(-0.5 * m * G * math.cos(a) * al / J, rel=1e-3)


# ---------------------------------------------------------------------------------------------
# springs and compound grains
# ---------------------------------------------------------------------------------------------


def test_spring_hand_and_balance():
    # i at (0,0), j at (3,4): L = 5, e = (0.6, 0.8); L0 = 4, k = 10, c = 2;
    # v_j - v_i = (1, 2) -> dL/dt = 0.6 + 1.6 = 2.2; f = 10*1 + 2*2.2 = 14.4 -> (8.64, 11.52)
    fx, fy = spring_force(0.0, 0.0, 0.0, 0.0, 3.0, 4.0, 1.0, 2.0, 4.0, 10.0, 2.0)
    assert (fx, fy) == (pytest.approx(8.64, rel=1e-12), pytest.approx(11.52, rel=1e-12))
    # compressed and closing: pushes i away from j
    fx, fy = spring_force(0.0, 0.0, 0.0, 0.0, 3.0, 4.0, -1.0, 0.0, 6.0, 10.0, 0.0)
    assert fx == pytest.approx(-6.0) and fy == pytest.approx(-8.0)
    rng = np.random.default_rng(5)
    for _ in range(1000):
        xi, yi, xj, yj = rng.uniform(-2, 2, 4)
        vxi, vyi, vxj, vyj = rng.normal(0, 10, 4)
        L0, k, c = rng.uniform(0.01, 1), rng.uniform(1e3, 1e6), rng.uniform(0, 20)
        fx, fy = spring_force(xi, yi, vxi, vyi, xj, yj, vxj, vyj, L0, k, c)
        # central: zero torque of the pair (+F at i, -F at j) about any origin
        ox, oy = rng.uniform(-10, 10, 2)
        tq = cross(xi - ox, yi - oy, fx, fy) - cross(xj - ox, yj - oy, fx, fy)
        assert abs(tq) <= 1e-12 * math.hypot(fx, fy) * (abs(ox) + abs(oy) + 5)
        # damping power is dissipative: power of the damping part = -c Ldot^2
        fx0, fy0 = spring_force(xi, yi, vxi, vyi, xj, yj, vxj, vyj, L0, k, 0.0)
        pd = (fx - fx0) * (vxi - vxj) + (fy - fy0) * (vyi - vyj)
        assert pd <= 1e-9 * (abs(fx) + abs(fy))
        # elastic part is -grad U
        hh = 1e-6
        dU = (spring_energy(xi + hh, yi, xj, yj, L0, k) - spring_energy(xi - hh, yi, xj, yj, L0, k)) / (2 * hh)
        assert fx0 == pytest.approx(-dU, rel=1e-5, abs=1e-6 * k)


def _assemble_spring_forces(pos, vel, layout, k, c):
    f = np.zeros_like(pos)
    for (a, b), L0 in zip(layout.springs, layout.rest_length):
        fx, fy = spring_force(pos[a, 0], pos[a, 1], vel[a, 0], vel[a, 1],
                              pos[b, 0], pos[b, 1], vel[b, 0], vel[b, 1], L0, k, c)
        f[a] += (fx, fy)
        f[b] -= (fx, fy)
    return f


def _numerical_stiffness(pos0, layout, k):
    n = pos0.shape[0]
    K = np.zeros((2 * n, 2 * n))
    h = 1e-7
    vel = np.zeros_like(pos0)
    for col in range(2 * n):
        p = pos0.copy()
        p.flat[col] += h
        fp = _assemble_spring_forces(p, vel, layout, k, 0.0)
        p.flat[col] -= 2 * h
        fm = _assemble_spring_forces(p, vel, layout, k, 0.0)
        K[:, col] = -(fp - fm).ravel() / (2 * h)
    return K


def test_compound_layout_geometry():
    P = 0.16
    lay = compound_layout(P, 10.0)
    # springs join touching disks: L0 = R_a + R_b = distance at rest
    for (a, b), L0 in zip(lay.springs, lay.rest_length):
        assert np.linalg.norm(lay.offsets[a] - lay.offsets[b]) == pytest.approx(L0, rel=1e-12)
        assert L0 == pytest.approx(lay.radius[a] + lay.radius[b], rel=1e-12)
    # the grain fills [-P/2, P/2]^2
    ext = np.abs(lay.offsets).max(axis=0) + lay.radius[1]
    assert ext == pytest.approx([P / 2, P / 2])
    assert lay.mass.sum() == pytest.approx(10.0 * math.pi * (4 * (P / 4) ** 2 + ((math.sqrt(2) - 1) * P / 4) ** 2))
    # 4 spokes from the centre and the 4 sides (no diagonals)
    pairs = {tuple(sorted(p)) for p in lay.springs.tolist()}
    assert pairs == {(0, 1), (0, 2), (0, 3), (0, 4), (1, 2), (2, 3), (3, 4), (1, 4)}


def test_compound_stiffness_has_exactly_three_zero_modes():
    lay = compound_layout(0.1, 10.0)
    k = 2.0e5
    # stiffness from the kernel itself, at a rotated and shifted rest shape
    th = 0.37
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    pos0 = lay.offsets @ R.T + np.array([1.2, -0.4])
    K = _numerical_stiffness(pos0, lay, k)
    assert np.allclose(K, K.T, atol=1e-6 * k)
    minv = 1 / np.sqrt(np.repeat(lay.mass, 2))
    ev = np.linalg.eigvalsh(minv[:, None] * K * minv[None, :])
    lam = ev[-1]
    assert np.sum(np.abs(ev) < 1e-6 * lam) == 3
    assert ev[3] > 0.2 * lam
    # same spectrum as the analytic matrix: omega^2 = k/m * {0,0,0, 1, 1.382, 1.382, 2, 3, 3.618, 3.618}
    ref = compound_stiffness_eigenvalues(lay, k)
    assert np.allclose(ev, ref, rtol=1e-5, atol=1e-6 * lam)
    assert ref[-1] * lay.mass[0] / k == pytest.approx((5 + math.sqrt(5)) / 2, rel=1e-9)
    # negative control: the four corners with only the four sides form a mechanism
    # (3 rigid modes + the shear of the square into a rhombus)
    sq = lay._replace(offsets=lay.offsets[1:], mass=lay.mass[1:],
                      springs=np.array([[0, 1], [1, 2], [2, 3], [3, 0]]), rest_length=lay.rest_length[4:])
    Ksq = _numerical_stiffness(sq.offsets.copy(), sq, k)
    evsq = np.linalg.eigvalsh(Ksq)
    assert np.sum(np.abs(evsq) < 1e-6 * evsq[-1]) == 4


@njit(cache=False)
def _relax(pos, vel, m, springs, L0, k, c, h, nsteps):
    n = pos.shape[0]
    s = np.zeros(4 * n)
    for a in range(n):
        s[2 * a], s[2 * a + 1] = pos[a, 0], pos[a, 1]
        s[2 * n + 2 * a], s[2 * n + 2 * a + 1] = vel[a, 0], vel[a, 1]
    kk = np.zeros((4, 4 * n))
    for step in range(nsteps):
        for st in range(4):
            if st == 0:
                u = s.copy()
            elif st == 3:
                u = s + h * kk[2]
            else:
                u = s + 0.5 * h * kk[st - 1]
            d = np.zeros(4 * n)
            d[: 2 * n] = u[2 * n:]
            for q in range(springs.shape[0]):
                a, b = springs[q, 0], springs[q, 1]
                fx, fy = spring_force(u[2 * a], u[2 * a + 1], u[2 * n + 2 * a], u[2 * n + 2 * a + 1],
                                      u[2 * b], u[2 * b + 1], u[2 * n + 2 * b], u[2 * n + 2 * b + 1], L0[q], k, c)
                d[2 * n + 2 * a] += fx / m[a]
                d[2 * n + 2 * a + 1] += fy / m[a]
                d[2 * n + 2 * b] -= fx / m[b]
                d[2 * n + 2 * b + 1] -= fy / m[b]
            kk[st] = d
        s = s + h / 6.0 * (kk[0] + 2 * kk[1] + 2 * kk[2] + kk[3])
    out_p = np.zeros((n, 2))
    out_v = np.zeros((n, 2))
    for a in range(n):
        out_p[a, 0], out_p[a, 1] = s[2 * a], s[2 * a + 1]
        out_v[a, 0], out_v[a, 1] = s[2 * n + 2 * a], s[2 * n + 2 * a + 1]
    return out_p, out_v


def _momenta(pos, vel, m):
    p = (m[:, None] * vel).sum(axis=0)
    L = np.sum(m * (pos[:, 0] * vel[:, 1] - pos[:, 1] * vel[:, 0]))
    return p, L


@pytest.mark.parametrize("equal_mass", [True, False])
def test_compound_grain_relaxes_to_square(equal_mass):
    P, rho, k, c = 0.1, 10.0, 2.0e5, 10.0
    lay = compound_layout(P, rho, equal_mass=equal_mass)
    rng = np.random.default_rng(2)
    pos = lay.offsets + rng.normal(0, 0.05 * P, (5, 2)) + np.array([0.5, 0.2])
    vel = rng.normal(0, 5.0, (5, 2))
    # remove the rigid rotation (centrifugal stretching would shift the rest shape by ~1e-6)
    xc = (lay.mass[:, None] * pos).sum(0) / lay.mass.sum()
    vc = (lay.mass[:, None] * vel).sum(0) / lay.mass.sum()
    rr = pos - xc
    om = np.sum(lay.mass * (rr[:, 0] * (vel[:, 1] - vc[1]) - rr[:, 1] * (vel[:, 0] - vc[0]))) / np.sum(lay.mass * (rr**2).sum(1))
    vel = vel - om * np.stack([-rr[:, 1], rr[:, 0]], axis=1)
    p0, L0 = _momenta(pos, vel, lay.mass)
    # the slowest internal mode decays at c * lambda_min / (2 m) >= 10/(2*0.0196) = 255 1/s
    h = 1e-5
    T = 0.08
    pos1, vel1 = _relax(pos, vel, lay.mass, lay.springs, lay.rest_length, k, c, h, int(T / h))
    p1, L1 = _momenta(pos1, vel1, lay.mass)
    assert np.allclose(p1, p0, rtol=0, atol=1e-12 * (np.abs(p0).max() + 1e-3))
    assert abs(L1 - L0) < 1e-9 * (abs(L0) + 1e-3)
    # all 10 distances, the two diagonals without a spring included, are back at the square's
    ref = lay.offsets
    for a in range(5):
        for b in range(a + 1, 5):
            d1 = np.linalg.norm(pos1[a] - pos1[b])
            d0 = np.linalg.norm(ref[a] - ref[b])
            assert d1 == pytest.approx(d0, rel=1e-6)
    assert np.linalg.norm(pos1[1] - pos1[3]) == pytest.approx(P / math.sqrt(2), rel=1e-6)
    # internal motion has died out; the grain drifts rigidly with its initial COM velocity
    assert np.allclose(vel1, p0 / lay.mass.sum(), atol=1e-5)


def test_compound_spin_and_torque_couple():
    rng = np.random.default_rng(9)
    for _ in range(200):
        n = 5
        x, y = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
        vx, vy = rng.normal(0, 3, n), rng.normal(0, 3, n)
        m = rng.uniform(0.01, 0.1, n)
        # embed in longer arrays to check the index range
        X = np.concatenate([[9.0, 9.0], x, [7.0]])
        Yy = np.concatenate([[9.0, 9.0], y, [7.0]])
        VX = np.concatenate([[5.0, 5.0], vx, [5.0]])
        VY = np.concatenate([[5.0, 5.0], vy, [5.0]])
        M = np.concatenate([[1.0, 1.0], m, [1.0]])
        xc, yc, vxc, vyc, om = compound_spin(X, Yy, VX, VY, M, 2, n)
        assert xc == pytest.approx(np.sum(m * x) / m.sum())
        rx, ry = x - xc, y - yc
        I = np.sum(m * (rx**2 + ry**2))
        assert om == pytest.approx(np.sum(m * (rx * (vy - vyc) - ry * (vx - vxc))) / I)
        # a rigid rotation is recovered exactly
        w = rng.normal(0, 10)
        xc2, yc2, _, _, om2 = compound_spin(X, Yy, VX * 0 + np.concatenate([[0, 0], -w * ry, [0]]),
                                             VY * 0 + np.concatenate([[0, 0], w * rx, [0]]), M, 2, n)
        assert om2 == pytest.approx(w, rel=1e-12)
        tau = rng.normal(0, 100)
        fx = np.zeros(n + 3)
        fy = np.zeros(n + 3)
        compound_torque_forces(X, Yy, M, 2, n, tau, fx, fy)
        assert fx[[0, 1, -1]].tolist() == [0, 0, 0] and fy[[0, 1, -1]].tolist() == [0, 0, 0]
        assert abs(fx.sum()) < 1e-12 * abs(tau) / I and abs(fy.sum()) < 1e-12 * abs(tau) / I
        ox, oy = rng.uniform(-5, 5, 2)
        torque = np.sum((X - ox) * fy - (Yy - oy) * fx)
        assert torque == pytest.approx(tau, rel=1e-10)
        power = np.sum(fx * VX + fy * VY)
        assert power == pytest.approx(tau * om, rel=1e-9, abs=1e-9 * abs(tau))


def test_locked_spin_contact_conserves_angular_momentum():
    # Disk 1 (a corner of grain A, bodies 0..4) touches a free disk B. With locked spin the
    # contact force acts at the disk centre and the torque tau_i goes to grain A as a couple; the
    # total angular momentum rate about any point is then still zero.
    lay = compound_layout(0.12, 10.0)
    pos = lay.offsets + np.array([0.3, 0.1])
    w = 3.0  # grain turning counter-clockwise at 3 rad/s while drifting
    vel = np.array([0.5, -0.2]) + w * np.stack([-lay.offsets[:, 1], lay.offsets[:, 0]], axis=1)
    x, y = pos[:, 0].copy(), pos[:, 1].copy()
    vx, vy = vel[:, 0].copy(), vel[:, 1].copy()
    _, _, _, _, om = compound_spin(x, y, vx, vy, lay.mass, 0, 5)
    assert om == pytest.approx(w, rel=1e-12)
    rB = 0.04
    dirn = np.array([1.0, 0.4]) / np.linalg.norm([1.0, 0.4])
    cB = pos[1] + dirn * (lay.radius[1] + rB - 0.002)
    mB = 10 * math.pi * rB**2
    fx, fy, ti, tj, ov = disk_pair_force(x[1], y[1], vx[1], vy[1], om, lay.radius[1], lay.mass[1],
                                         cB[0], cB[1], -3.0, 1.0, 40.0, rB, mB, Y, 2000.0, 500.0, 0.5)
    assert ov > 0 and abs(ti) > 0
    FX = np.zeros(5)
    FY = np.zeros(5)
    FX[1] += fx
    FY[1] += fy
    compound_torque_forces(x, y, lay.mass, 0, 5, ti, FX, FY)
    ox, oy = -1.0, 2.0
    Ldot = np.sum((x - ox) * FY - (y - oy) * FX) + cross(cB[0] - ox, cB[1] - oy, -fx, -fy) + tj
    assert abs(Ldot) < 1e-12 * (math.hypot(fx, fy) * 3 + abs(ti) + abs(tj))

"""Comparison grain models: disks (paper Eqs. 2-6) and compound grains (paper ref. 22).

Everything here is CGS and 2D (areal masses, g per cm of depth). All kernels are module-level
``@njit(cache=True, fastmath=False)`` functions over scalars; per-pair kernels return tuples and
allocate nothing. The derivations, parameter table and stability formulas are in
``docs/MODELS.md``; this docstring fixes the conventions the engine relies on.

Disk contact (``disk_pair_force``, ``disk_wall_force``)
------------------------------------------------------
Geometry, with body i at r_i and body j at r_j:

    d = |r_i - r_j|,   n = (r_i - r_j)/d  (unit, from j to i),   t = z x n = (-n_y, n_x)
    overlap xi = R_i + R_j - d            (> 0 when touching)

Normal force on i, along +n (Eq. 3 read with the overlap; see below):

    F_N = max(0, Y xi^{3/2} + m_eff gamma_N dxi/dt),   dxi/dt = -dd/dt = (v_j - v_i).n

The paper writes Eq. 3 as Y (|r_i - r_j| - R_i - R_j)^{3/2} - m_eff gamma_N v_rel^N with
v_rel = v_j - v_i. Read literally the base is negative during contact, so the 3/2 power is taken of
the overlap xi = R_i + R_j - |r_i - r_j| > 0 and the elastic term is repulsive (+n on i). The damping
term has the paper's minus sign when v_rel^N is the component of v_j - v_i along the unit vector
from i to j, (r_j - r_i)/d = -n, i.e. v_rel^N = dd/dt: then -m_eff gamma_N v_rel^N = +m_eff gamma_N
dxi/dt, which adds to the repulsion while the disks approach and subtracts while they separate (a
dashpot). The sum is clipped at 0: the contact never pulls (at the end of a damped collision the
dashpot would otherwise glue the disks together).

Relative surface velocity at the contact point. The contact point is taken on the line of centres,
in the middle of the overlap: c = r_i - a_i n = r_j + a_j n with levers

    a_i = R_i - xi/2,  a_j = R_j - xi/2      (a_i + a_j = d, so both expressions give the same c)

The velocity of the material of body k at c is v_k + omega_k z x (c - r_k), and z x n = t, so

    u_i = v_i + omega_i z x (-a_i n) = v_i - a_i omega_i t
    u_j = v_j + omega_j z x (+a_j n) = v_j + a_j omega_j t
    v_t = (u_j - u_i).t = (v_j - v_i).t + a_i omega_i + a_j omega_j

v_t is the velocity of j's surface relative to i's (Eq. 5). Shear force on i (Eq. 4, with the
direction the paper leaves implicit: against the slip of i's surface relative to j's, i.e. along
the sign of v_t):

    F_S = sign(v_t) min(m_eff gamma_S |v_t|, mu F_N),   force on i = F_N n + F_S t

The force on j is -(F_N n + F_S t), applied at the same point c. Torques about the disks' own
centres: tau_i = (-a_i n) x (F_S t) = -a_i F_S and tau_j = (a_j n) x (-F_S t) = -a_j F_S (the
normal force has no lever). Since both forces act at one point, the pair conserves linear and
angular momentum about any origin exactly (up to round-off in a_i + a_j = d), and the shear power
F.(v_i - v_j) - a_i F_S omega_i - a_j F_S omega_j = -|F_S||v_t| is never positive.

The law is history-free: there is no tangential spring, so there is no true static friction. A
block on a slope creeps at the velocity where m_eff gamma_S v_t balances the tangential load, and a
free disk rolls (docs/MODELS.md, tests/test_disks.py).

Masses: m_eff = m_i m_j/(m_i + m_j) (Eq. 6). A wall disk is kinematic (infinite mass): use
``disk_wall_force`` (m_eff = m_i), or pass m_j = inf to ``disk_pair_force``, which handles it
explicitly (m_eff = m_i; two infinite masses give zero force). Coincident centres (d = 0) have no
normal and give zero force.

Compound grains (``spring_force``, ``compound_layout``)
--------------------------------------------------------
Five disks: one at the centre, four at the corners of a square; 4 centre-corner springs and 4
corner-corner springs along the sides (no diagonals: the centre disk lies between diagonal
corners, so they are not neighbours, and 8 springs already make the 5 points rigid:
2*5 - 3 = 7 < 8, one redundant spring, stiffness matrix with exactly 3 zero modes). Springs are
central forces k (L - L0) + c dL/dt along the line, so they conserve angular momentum. Disks of
the same grain have no contact with each other.

A spring network has no rotational coupling to the disks' own spins, so a contact torque on a disk
of a compound grain would only spin that disk (a free-running wheel). ``compound_spin`` and
``compound_torque_forces`` offer the alternative in which the disks turn with the grain: the
torque is handed to the grain as a couple of forces on its disks (zero net force, the right net
torque, exact momentum balance). See docs/MODELS.md, "Spin of the disks of a compound grain".
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

__all__ = [
    "disk_contact",
    "disk_pair_force",
    "disk_wall_force",
    "spring_force",
    "spring_force_energy",
    "hertz_energy",
    "spring_energy",
    "hertz_max_overlap",
    "hertz_omega",
    "disk_restitution",
    "compound_spin",
    "compound_torque_forces",
    "CompoundLayout",
    "compound_layout",
    "compound_stiffness_eigenvalues",
    "HERTZ_OMEGA_FACTOR",
]


# ---------------------------------------------------------------------------------------------
# disk-disk and disk-wall contact (paper Eqs. 2-6)
# ---------------------------------------------------------------------------------------------


@njit(cache=True, fastmath=False)
def _disk_contact(xi, yi, vxi, vyi, wi, ri, xj, yj, vxj, vyj, wj, rj, meff, Y, gamma_n, gamma_s, mu):
    """Contact of disks i and j for a given effective mass; see the module docstring.

    Returns (fx, fy, ti, tj, overlap): force on i, torques on i and j about their own centres.
    """
    dx = xi - xj
    dy = yi - yj
    rsum = ri + rj
    d2 = dx * dx + dy * dy
    if d2 >= rsum * rsum:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    d = math.sqrt(d2)
    if d == 0.0:
        # coincident centres: no normal direction; nothing sensible to apply
        return 0.0, 0.0, 0.0, 0.0, rsum
    ov = rsum - d
    nx = dx / d  # unit vector from j to i
    ny = dy / d
    tx = -ny  # t = z x n
    ty = nx
    ai = ri - 0.5 * ov  # levers to the common contact point c = r_i - ai n = r_j + aj n
    aj = rj - 0.5 * ov
    dvx = vxj - vxi
    dvy = vyj - vyi
    # normal: Hertz + dashpot, repulsive on i along +n, never attractive
    ovdot = dvx * nx + dvy * ny  # d(overlap)/dt > 0 while approaching
    fn = Y * ov * math.sqrt(ov) + meff * gamma_n * ovdot
    if fn < 0.0:
        fn = 0.0
    # shear: velocity of j's surface relative to i's at c, along t
    vt = dvx * tx + dvy * ty + ai * wi + aj * wj
    fvisc = meff * gamma_s * abs(vt)
    fcap = mu * fn
    fs = fvisc if fvisc < fcap else fcap
    if vt < 0.0:
        fs = -fs
    fx = fn * nx + fs * tx
    fy = fn * ny + fs * ty
    ti = -ai * fs
    tj = -aj * fs
    return fx, fy, ti, tj, ov


# The engine knows m_eff = 1/(1/m_i + 1/m_j) from its inverse masses (0 for driven wall disks), so it
# calls the contact kernel with m_eff directly: same function, public name.
disk_contact = _disk_contact


@njit(cache=True, fastmath=False)
def disk_pair_force(xi, yi, vxi, vyi, wi, ri, mi, xj, yj, vxj, vyj, wj, rj, mj, Y, gamma_n, gamma_s, mu):
    """Force of disk j on disk i (paper Eqs. 2-6).

    Parameters: positions (cm), velocities (cm/s), angular velocities w (rad/s, counter-clockwise
    positive), radii (cm) and areal masses (g) of i and j; Y (Hertz constant, F = Y xi^1.5,
    g cm^-1/2 s^-2), gamma_n and gamma_s (1/s), mu (1).

    Returns ``(fx, fy, ti, tj, overlap)``: the force on i (the force on j is -(fx, fy), applied at
    the same contact point), the torques on i and on j about their own centres (dyn cm), and the
    overlap R_i + R_j - |r_i - r_j| (cm). All five are 0 when the disks do not touch.

    An infinite mass (a kinematic wall disk) is handled explicitly: m_eff is then the other mass;
    if both are infinite the force is zero (exclude such pairs).
    """
    if math.isinf(mj):
        if math.isinf(mi):
            return 0.0, 0.0, 0.0, 0.0, 0.0
        meff = mi
    elif math.isinf(mi):
        meff = mj
    else:
        meff = mi * mj / (mi + mj)
    return _disk_contact(xi, yi, vxi, vyi, wi, ri, xj, yj, vxj, vyj, wj, rj, meff, Y, gamma_n, gamma_s, mu)


@njit(cache=True, fastmath=False)
def disk_wall_force(xi, yi, vxi, vyi, wi, ri, mi, xw, yw, vxw, vyw, ww, rw, Y, gamma_n, gamma_s, mu):
    """Force of a kinematic wall disk w (fixed or driven, infinite mass) on a free disk i.

    The wall disk moves with the given velocity (vxw, vyw) and angular velocity ww (for a ring
    turning clockwise at Omega about the origin: v = Omega (y, -x), ww = -Omega). m_eff = m_i.

    Returns ``(fx, fy, ti, tw, overlap)``: force on i, torque on i, torque on the wall disk about
    its own centre (the reaction, for the ring-torque observable; the force on the wall disk is
    -(fx, fy)), overlap. Identical to ``disk_pair_force`` with mj = inf.
    """
    return _disk_contact(xi, yi, vxi, vyi, wi, ri, xw, yw, vxw, vyw, ww, rw, mi, Y, gamma_n, gamma_s, mu)


@njit(cache=True, fastmath=False)
def hertz_energy(overlap, Y):
    """Elastic energy of a Hertz contact, U = 2/5 Y xi^{5/2} (erg per cm depth); 0 if xi <= 0."""
    if overlap <= 0.0:
        return 0.0
    return 0.4 * Y * overlap * overlap * math.sqrt(overlap)


# ---------------------------------------------------------------------------------------------
# compound grains: damped central springs
# ---------------------------------------------------------------------------------------------


@njit(cache=True, fastmath=False)
def spring_force(xi, yi, vxi, vyi, xj, yj, vxj, vyj, L0, k, c):
    """Damped linear spring between disk centres i and j: force on i (the force on j is -(fx, fy)).

    F = [k (L - L0) + c dL/dt] e,  e = (r_j - r_i)/L,  dL/dt = (v_j - v_i).e

    A stretched or opening spring pulls i toward j. k in dyn/cm, c in g/s. Central, so the pair
    conserves angular momentum. Coincident centres give zero force.
    """
    dx = xj - xi
    dy = yj - yi
    L = math.sqrt(dx * dx + dy * dy)
    if L == 0.0:
        return 0.0, 0.0
    ex = dx / L
    ey = dy / L
    Ldot = (vxj - vxi) * ex + (vyj - vyi) * ey
    f = k * (L - L0) + c * Ldot
    return f * ex, f * ey


@njit(cache=True, fastmath=False)
def spring_force_energy(xi, yi, vxi, vyi, xj, yj, vxj, vyj, L0, k, c):
    """``spring_force`` and ``spring_energy`` with one square root: returns (fx, fy, energy).

    Force on i in dyn (on j it is the negative), elastic energy k/2 (L - L0)^2 in erg per cm depth.
    """
    dx = xj - xi
    dy = yj - yi
    L = math.sqrt(dx * dx + dy * dy)
    dl = L - L0
    if L == 0.0:
        return 0.0, 0.0, 0.5 * k * dl * dl
    ex = dx / L
    ey = dy / L
    Ldot = (vxj - vxi) * ex + (vyj - vyi) * ey
    f = k * dl + c * Ldot
    return f * ex, f * ey, 0.5 * k * dl * dl


@njit(cache=True, fastmath=False)
def spring_energy(xi, yi, xj, yj, L0, k):
    """Elastic energy k/2 (L - L0)^2 of a spring between centres i and j (erg per cm depth)."""
    dx = xj - xi
    dy = yj - yi
    dl = math.sqrt(dx * dx + dy * dy) - L0
    return 0.5 * k * dl * dl


@njit(cache=True, fastmath=False)
def compound_spin(x, y, vx, vy, m, first, count):
    """Centre of mass and mean angular velocity of the disks first..first+count-1 of one grain.

    Returns ``(xc, yc, vxc, vyc, omega)`` with omega = L/I, L = sum m (r - R) x (v - V) and
    I = sum m |r - R|^2 (the disks as point masses). Use omega as the angular velocity of every
    disk of the grain in the contact kernels when the disks turn with the grain (locked spin).
    """
    M = 0.0
    sx = 0.0
    sy = 0.0
    spx = 0.0
    spy = 0.0
    for a in range(first, first + count):
        M += m[a]
        sx += m[a] * x[a]
        sy += m[a] * y[a]
        spx += m[a] * vx[a]
        spy += m[a] * vy[a]
    xc = sx / M
    yc = sy / M
    vxc = spx / M
    vyc = spy / M
    L = 0.0
    inertia = 0.0
    for a in range(first, first + count):
        rx = x[a] - xc
        ry = y[a] - yc
        L += m[a] * (rx * (vy[a] - vyc) - ry * (vx[a] - vxc))
        inertia += m[a] * (rx * rx + ry * ry)
    omega = L / inertia if inertia > 0.0 else 0.0
    return xc, yc, vxc, vyc, omega


@njit(cache=True, fastmath=False)
def compound_torque_forces(x, y, m, first, count, tau, fx, fy):
    """Hand a torque tau (dyn cm) on a grain to its disks as a pure couple; adds into fx, fy.

    f_a = tau m_a z x (r_a - R) / I with R the centre of mass and I = sum m |r - R|^2: the forces
    sum to zero, their torque about any point is tau, and their power is tau * omega of
    ``compound_spin``. Together with the contact force applied at the disk centre this reproduces
    the contact force applied at the contact point (exact angular momentum balance).
    """
    M = 0.0
    sx = 0.0
    sy = 0.0
    for a in range(first, first + count):
        M += m[a]
        sx += m[a] * x[a]
        sy += m[a] * y[a]
    xc = sx / M
    yc = sy / M
    inertia = 0.0
    for a in range(first, first + count):
        rx = x[a] - xc
        ry = y[a] - yc
        inertia += m[a] * (rx * rx + ry * ry)
    if inertia <= 0.0:
        return
    s = tau / inertia
    for a in range(first, first + count):
        rx = x[a] - xc
        ry = y[a] - yc
        fx[a] += -s * m[a] * ry
        fy[a] += s * m[a] * rx


class CompoundLayout(NamedTuple):
    """Body-frame description of one compound grain (index 0 = centre disk, 1..4 = corners CCW)."""

    offsets: np.ndarray  # [5, 2] cm, disk centres about the grain centre (orientation 0)
    radius: np.ndarray  # [5] cm
    mass: np.ndarray  # [5] g (areal)
    inertia: np.ndarray  # [5] g cm^2, m r^2 / 2 of each disk about its own centre
    springs: np.ndarray  # [8, 2] int64, disk index pairs (4 spokes, then 4 sides)
    rest_length: np.ndarray  # [8] cm


def compound_layout(P, rho, equal_mass=True):
    """Layout of a compound grain of outer size P (cm) and areal density rho (g/cm^2).

    The four corner disks have radius P/4 and centres at (+-P/4, +-P/4), so the grain fills the
    square [-P/2, P/2]^2 and neighbouring corners touch; the centre disk has radius
    (sqrt(2) - 1) P/4 and touches all four corners. Every spring therefore joins two touching disks
    and has rest length R_a + R_b: P/2 along the sides, sqrt(2) P/4 for the spokes. The disks do
    not overlap, so the grain mass is M = rho * pi * sum R^2 = 0.8191 rho P^2. With
    ``equal_mass`` (default) every disk carries M/5, which keeps the light centre disk from setting
    the highest spring frequency (see docs/MODELS.md); otherwise each disk has rho * pi * R^2.
    """
    P = float(P)
    rc = 0.25 * P
    r0 = (math.sqrt(2.0) - 1.0) * rc
    offsets = np.array([[0.0, 0.0], [rc, rc], [-rc, rc], [-rc, -rc], [rc, -rc]])
    radius = np.array([r0, rc, rc, rc, rc])
    area = np.pi * radius**2
    if equal_mass:
        mass = np.full(5, rho * area.sum() / 5.0)
    else:
        mass = rho * area
    inertia = 0.5 * mass * radius**2
    springs = np.array([[0, 1], [0, 2], [0, 3], [0, 4], [1, 2], [2, 3], [3, 4], [4, 1]], dtype=np.int64)
    rest = np.array([radius[a] + radius[b] for a, b in springs])
    return CompoundLayout(offsets, radius, mass, inertia, springs, rest)


def compound_stiffness_eigenvalues(layout, k):
    """Eigenvalues of M^-1/2 K M^-1/2 (rad^2/s^2) of one compound grain at rest, ascending.

    K is the 10x10 stiffness matrix of the spring network at its rest shape (no prestress):
    K = sum_springs k (e e^T) on the blocks (a, a), (b, b) and -k e e^T on (a, b), (b, a). The
    largest value is omega_max^2 of the grain's internal vibrations (stability check); a rigid
    network has exactly three zeros (two translations, one rotation).
    """
    pos = np.asarray(layout.offsets, dtype=float)
    n = pos.shape[0]
    K = np.zeros((2 * n, 2 * n))
    for (a, b) in layout.springs:
        e = pos[b] - pos[a]
        e = e / np.linalg.norm(e)
        blk = k * np.outer(e, e)
        K[2 * a : 2 * a + 2, 2 * a : 2 * a + 2] += blk
        K[2 * b : 2 * b + 2, 2 * b : 2 * b + 2] += blk
        K[2 * a : 2 * a + 2, 2 * b : 2 * b + 2] -= blk
        K[2 * b : 2 * b + 2, 2 * a : 2 * a + 2] -= blk
    minv = 1.0 / np.sqrt(np.repeat(np.asarray(layout.mass, dtype=float), 2))
    return np.linalg.eigvalsh(minv[:, None] * K * minv[None, :])


# ---------------------------------------------------------------------------------------------
# Hertz collision: overlap, frequency, restitution (for stability checks and documentation)
# ---------------------------------------------------------------------------------------------

# omega_c = HERTZ_OMEGA_FACTOR * Y^(2/5) m_eff^(-2/5) v^(1/5), = sqrt(3/2) (5/4)^(1/10)
HERTZ_OMEGA_FACTOR = math.sqrt(1.5) * 1.25**0.1


@njit(cache=True, fastmath=False)
def hertz_max_overlap(meff, v, Y):
    """Largest overlap of an undamped Hertz collision at normal speed v: (5 m_eff v^2 / 4Y)^(2/5)."""
    return (1.25 * meff * v * v / Y) ** 0.4


@njit(cache=True, fastmath=False)
def hertz_omega(meff, v, Y):
    """Contact angular frequency at the largest overlap, sqrt(3/2 Y xi_max^(1/2) / m_eff) (rad/s).

    Equals HERTZ_OMEGA_FACTOR * Y^0.4 * m_eff^-0.4 * v^0.2: the stiffest moment of a collision
    at impact speed v, the quantity to hold against the time step.
    """
    xm = hertz_max_overlap(meff, v, Y)
    return math.sqrt(1.5 * Y * math.sqrt(xm) / meff)


@njit(cache=True, fastmath=False)
def _restitution_rhs(x, u, Y, g):
    # per unit m_eff: x'' = -max(0, (Y/m) x^1.5 + g x') ; Y here is Y/m_eff
    if x <= 0.0:
        return 0.0
    f = Y * x * math.sqrt(x) + g * u
    if f < 0.0:
        return 0.0
    return -f


@njit(cache=True, fastmath=False)
def disk_restitution(meff, v, Y, gamma_n, steps_per_time=4000):
    """Normal restitution coefficient of the clipped damped Hertz law at impact speed v > 0.

    Integrates m_eff xi'' = -max(0, Y xi^{3/2} + m_eff gamma_n xi'), xi(0) = 0, xi'(0) = v, with
    classical RK4 and step (xi_max / v) / steps_per_time until the contact has ended (xi < 0, or
    the force has clipped to zero while separating, after which the velocity no longer changes).
    Returns e = -xi'_end / v. It depends on the parameters only through
    beta = gamma_n (m_eff / Y)^(2/5) v^(-1/5).
    """
    Ym = Y / meff
    xm = hertz_max_overlap(meff, v, Y)
    h = (xm / v) / steps_per_time
    x = 0.0
    u = v
    for _ in range(200 * steps_per_time * 100):
        k1x = u
        k1u = _restitution_rhs(x, u, Ym, gamma_n)
        k2x = u + 0.5 * h * k1u
        k2u = _restitution_rhs(x + 0.5 * h * k1x, k2x, Ym, gamma_n)
        k3x = u + 0.5 * h * k2u
        k3u = _restitution_rhs(x + 0.5 * h * k2x, k3x, Ym, gamma_n)
        k4x = u + h * k3u
        k4u = _restitution_rhs(x + h * k3x, k4x, Ym, gamma_n)
        x += h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
        u += h / 6.0 * (k1u + 2.0 * k2u + 2.0 * k3u + k4u)
        if x <= 0.0:
            break
        if u < 0.0 and Ym * x * math.sqrt(x) + gamma_n * u <= 0.0:
            break
    return -u / v

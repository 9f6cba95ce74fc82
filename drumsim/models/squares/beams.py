"""Beam links between triangles (paper Eqs. 8–19, docs/MODEL.md §3).

A link joins the centroids C_A, C_B of two bodies with ``per_link`` identical beams (their forces add,
damping included). With d = (C_B − C_A)/L, n = ẑ × d and Θ_A, Θ_B the signed angles from d to the beam
directions fixed in A and B (zero at rest):

- elastic end moments  M_A = EI/L (4Θ_A + 2Θ_B),  M_B = EI/L (2Θ_A + 4Θ_B)   (Eqs. 8, 9)
- transverse forces    F_B = −F_A = (M_A + M_B)/L · n = 6EI/L² (Θ_A + Θ_B) n  (Eqs. 10, 11)
- axial forces         F_B = −F_A = −E (L − L0) d                             (Eqs. 13, 14)
- damping moments      D_A = γI/L Θ̇_A, D_B = γI/L Θ̇_B                        (Eqs. 16, 17)
  with their balancing transverse couple (D_A + D_B)/L · n
- axial damping        F_B = −F_A = −γ L̇ d                                   (Eqs. 18, 19)

The torque on A is −(M_A + D_A), on B −(M_B + D_B). Every term is a pair of opposite forces on the
chord plus moments balanced by the transverse couple, so the link's net force and net torque about any
point are zero (linear and angular momentum conserved exactly).

The paper's forces are not the gradient of U = E/2 (L − L0)² + 2EI/L (Θ_A² + Θ_AΘ_B + Θ_B²): the
energy-consistent form (``form = 1``) adds the axial term F_B = +2EI/L² (Θ_A² + Θ_AΘ_B + Θ_B²) d.

Units: E g/s² (axial force per cm of elongation, dyn/cm), I cm³, γ g/s, lengths cm, forces dyn,
torques dyn·cm, energies erg.

Link arrays (built by the scenario):
    link_ij   [L, 2] int64: bodies A, B
    link_par  [L, 9] float64: form (FORM_PAPER or FORM_CONSISTENT), uAx, uAy (beam direction in A's
              body frame), uBx, uBy (in B's frame), L0 (cm), E·per_link (g/s²), I (cm³),
              γ·per_link (g/s)
"""

import math

import numpy as np
from numba import njit

from ...simd_math import atan2
from ..common.constants import LINK_OUT_COLS
from .contact import SOA_CHUNK, SOA_STRIDE

FORM_PAPER = 0
FORM_CONSISTENT = 1


@njit(cache=True, inline="always", error_model="numpy")
def link_force(xa, ya, pa, vxa, vya, wa, xb, yb, pb, vxb, vyb, wb, uax, uay, ubx, uby, L0, E, I, gamma, form):
    """Force on A (fx, fy) (the force on B is its negative), torques on A and B, and the elastic energy.

    Positions cm, angles rad, velocities cm/s and rad/s. Returns (fax, fay, ta, tb, energy).
    """
    return link_force_cs(xa, ya, math.cos(pa), math.sin(pa), vxa, vya, wa, xb, yb, math.cos(pb), math.sin(pb),
                         vxb, vyb, wb, uax, uay, ubx, uby, L0, E, I, gamma, form)


@njit(cache=True, inline="always", error_model="numpy")
def link_force_cs(xa, ya, ca, sa, vxa, vya, wa, xb, yb, cb, sb, vxb, vyb, wb, uax, uay, ubx, uby, L0, E, I,
                  gamma, form):
    """``link_force`` with the bodies' angles given as (cos, sin): the engine computes them once per
    body and step for the world vertices. Branch-free (simd_math.atan2, the form a select), so a
    loop over links runs on SIMD lanes (link_forces_soa)."""
    dx = xb - xa
    dy = yb - ya
    L = math.sqrt(dx * dx + dy * dy)
    inv_L = 1.0 / L
    ux = dx * inv_L
    uy = dy * inv_L
    nx = -uy
    ny = ux
    # beam directions fixed in the bodies
    eax = ca * uax - sa * uay
    eay = sa * uax + ca * uay
    ebx = cb * ubx - sb * uby
    eby = sb * ubx + cb * uby
    tha = atan2(ux * eay - uy * eax, ux * eax + uy * eay)
    thb = atan2(ux * eby - uy * ebx, ux * ebx + uy * eby)
    # rates: Θ̇ = ω − ψ̇ with ψ the chord angle, ψ̇ = (v_B − v_A)·n / L; L̇ = (v_B − v_A)·d
    rvx = vxb - vxa
    rvy = vyb - vya
    psidot = (rvx * nx + rvy * ny) * inv_L
    ldot = rvx * ux + rvy * uy
    thadot = wa - psidot
    thbdot = wb - psidot
    eil = E * I * inv_L
    gil = gamma * I * inv_L
    ma = eil * (4.0 * tha + 2.0 * thb) + gil * thadot
    mb = eil * (2.0 * tha + 4.0 * thb) + gil * thbdot
    ft = (ma + mb) * inv_L
    quad = tha * tha + tha * thb + thb * thb
    fa_axial = E * (L - L0) + gamma * ldot - (2.0 * eil * inv_L * quad if form == FORM_CONSISTENT else 0.0)
    # force on B: ft·n − fa_axial·d ; on A the opposite
    fbx = ft * nx - fa_axial * ux
    fby = ft * ny - fa_axial * uy
    energy = 0.5 * E * (L - L0) * (L - L0) + 2.0 * eil * quad
    return -fbx, -fby, -ma, -mb, energy


# Structure-of-arrays link blocks (link_forces_soa), laid out like the contact blocks
# (contact.SOA_CHUNK columns, rows SOA_STRIDE apart): 14 rows of body state per block,
# the 9 link parameters in static blocks (link_param_blocks), 5 rows of results.
LINK_X_ROWS = 14
LINK_OUT_ROWS = LINK_OUT_COLS   # the block's result rows are the evaluator's link_out columns


def link_param_blocks(link_par):
    """Static parameter blocks [nblocks, 9·SOA_STRIDE] of link_par [L, 9]: block c holds links
    c·SOA_CHUNK … in its columns, parameter j in row j (kind, uAx, uAy, uBx, uBy, L0, E, I, γ)."""
    n = link_par.shape[0]
    nb = max(1, -(-n // SOA_CHUNK))
    out = np.zeros((nb, 9, SOA_STRIDE))
    for c in range(nb):
        blk = link_par[c * SOA_CHUNK:(c + 1) * SOA_CHUNK]
        out[c, :, :len(blk)] = blk.T
    return out.reshape(nb, 9 * SOA_STRIDE)


@njit(cache=True, error_model="numpy")
def link_forces_soa(n, X, P, out):
    """link_force_cs for the links in columns 0..n−1 (n ≤ SOA_CHUNK) of a block, on SIMD lanes.

    X [14·SOA_STRIDE]: rows xa, ya (cm), cos φa, sin φa, vxa, vya (cm/s), ωa (1/s), then the same
    for B. P [9·SOA_STRIDE]: the block's parameters (link_param_blocks). out [5·SOA_STRIDE]: rows
    fax, fay (dyn, on A), ta, tb (dyn·cm), energy (erg).
    """
    C = SOA_STRIDE
    for i in range(n):
        fax, fay, ta, tb, e = link_force_cs(
            X[i], X[C + i], X[2 * C + i], X[3 * C + i], X[4 * C + i], X[5 * C + i], X[6 * C + i],
            X[7 * C + i], X[8 * C + i], X[9 * C + i], X[10 * C + i], X[11 * C + i], X[12 * C + i],
            X[13 * C + i], P[C + i], P[2 * C + i], P[3 * C + i], P[4 * C + i], P[5 * C + i],
            P[6 * C + i], P[7 * C + i], P[8 * C + i], P[i])
        out[i] = fax
        out[C + i] = fay
        out[2 * C + i] = ta
        out[3 * C + i] = tb
        out[4 * C + i] = e

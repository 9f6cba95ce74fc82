"""The squares model's parts of the stability check (docs/STABILITY.md) and its self-weight estimate
(docs/FIDELITY.md). CGS units.

The check is exact for the linearised beams: the smallest grain (4 triangles and their beams, 12
degrees of freedom) and a wall element's free triangle on its driven partner (3 degrees of freedom)
are linearised about rest (stiffness K and damping C by central differences of the beam kernel), and
the Gear map of M q̈ = −K q − C q̇ (drumsim/numerics.py) decides. Damping matters: at low density the
damping rate, not ω, is what breaks the scheme. The paper's contacts carry no damping; for them the
undamped limit ω_c·δt ≤ ``time.stability_limit`` applies, ω_c = √(Y·P/m_eff) for a face contact of
two of the smallest triangles (the overlap area grows by P per cm of approach). Under the frictional
law (friction.py) the contact is a damped mode too: normal rate Γ_n = γ_n·P/m_eff (the front is P
long), and the tangential spring a mode of its own, ω_t = √(k_t/m_t), Γ_t = γ_t/m_t, with m_t the
pair's effective mass for a force at the contact point, which the spins lower:
1/m_t = 2·(1/m + r²/J) at the triangle's bounding radius r. Each such mode takes the smaller of the
undamped limit and the damped Gear map's (``numerics.gear_dt_max_1dof``), as the beams do.
"""

from __future__ import annotations

import math

import numpy as np

from ..common.constants import SPECIES_WALL_FREE
from .beams import link_force
from ...geometry import segment_depth, triangle_inertia
from ...numerics import gear_dt_max_1dof, largest_stable_dt, omega_max
from .build import beam_parameters, bed_radius, length, square_triangles

# parts of the check that a heavier grain relieves (the refusal message says so)
DENSITY_PARTS = frozenset({"grain beams", "contact", "contact tangential", "wall element"})


def link_jacobian(bodies_pos, mass, inertia, links, pars, free):
    """Stiffness K = −∂F/∂q and damping C = −∂F/∂q̇ [3F, 3F] of the links about the rest state, by
    central differences of the beam kernel, and the diagonal mass matrix [3F], for the bodies in
    ``free`` (others held fixed)."""
    idx = {b: k for k, b in enumerate(free)}
    nf = 3 * len(free)

    def generalized_force(q, v):
        f = np.zeros(nf)
        for (a, b), p in zip(links, pars):
            fa = link_force(q[a, 0], q[a, 1], q[a, 2], v[a, 0], v[a, 1], v[a, 2], q[b, 0], q[b, 1], q[b, 2],
                            v[b, 0], v[b, 1], v[b, 2], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], int(p[0]))
            for body, sgn, tq in ((a, 1.0, fa[2]), (b, -1.0, fa[3])):
                if body in idx:
                    k = 3 * idx[body]
                    f[k] += sgn * fa[0]
                    f[k + 1] += sgn * fa[1]
                    f[k + 2] += tq
        return f

    K = np.zeros((nf, nf))
    C = np.zeros((nf, nf))
    v0 = np.zeros_like(bodies_pos)
    for col in range(nf):
        body = free[col // 3]
        d = col % 3
        h = 1e-7 if d < 2 else 1e-6
        qp = bodies_pos.copy()
        qm = bodies_pos.copy()
        qp[body, d] += h
        qm[body, d] -= h
        K[:, col] = -(generalized_force(qp, v0) - generalized_force(qm, v0)) / (2.0 * h)
        vp = v0.copy()
        vm = v0.copy()
        vp[body, d] += 1e-3
        vm[body, d] -= 1e-3
        C[:, col] = -(generalized_force(bodies_pos, vp) - generalized_force(bodies_pos, vm)) / 2e-3
    M = np.zeros(nf)
    for k, b in enumerate(free):
        M[3 * k:3 * k + 2] = mass[b]
        M[3 * k + 2] = inertia[b]
    return K, C, M


def reference_grain(cfg, P):
    """The 4 triangles and 4 links of a square grain of side P at rest (build.py's conventions):
    positions [4, 3], masses [4], inertias [4], links [4, 2], link parameters [4, 9]."""
    verts, cents = square_triangles(P)
    pos = np.zeros((4, 3))
    pos[:, :2] = cents
    mass = np.full(4, cfg["grains.density"] * P * P / 4.0)
    inertia = triangle_inertia(mass, verts)
    kind, E, I, gam = beam_parameters(cfg)
    links, pars = [], []
    for k in range(4):
        kn = (k + 1) % 4
        d = cents[kn] - cents[k]
        L0 = length(d)
        links.append([k, kn])
        pars.append([kind, d[0] / L0, d[1] / L0, d[0] / L0, d[1] / L0, L0, E, I, gam])
    return pos, mass, inertia, np.array(links), np.array(pars)


def stability_parts(cfg, sc) -> dict:
    """name → (ω in 1/s, largest stable δt in s) of the grain beams, a face contact and a wall
    element. The bisection starts from ``time.dt``."""
    dt = cfg["time.dt"]
    c0 = cfg["time.gear_c0"]
    out = {}
    # a reference grain of exactly size_min: the stiffest grain the configuration allows, whatever
    # the seed draws
    P = cfg["grains.size_min"]
    pos, mass, inertia, links, pars = reference_grain(cfg, P)
    K, C, M = link_jacobian(pos, mass, inertia, links, pars, [0, 1, 2, 3])
    out["grain beams"] = (omega_max(K, M), largest_stable_dt(K, C, M, c0, dt))
    m_eff = 0.5 * mass[0]
    w_contact = math.sqrt(cfg["contact.Y"] * P / m_eff)
    limit = cfg["time.stability_limit"]
    out["contact"] = (w_contact, limit / w_contact)
    if cfg["contact.damping"] > 0:
        rate = cfg["contact.damping"] * P / m_eff
        out["contact"] = (w_contact, min(limit / w_contact, gear_dt_max_1dof(w_contact ** 2, rate, c0)))
    kt, gt = cfg["contact.tangential_stiffness"], cfg["contact.tangential_damping"]
    if kt > 0 or gt > 0:
        r = float(np.sqrt((square_triangles(P)[0][0] ** 2).sum(axis=1)).max())
        m_t = 0.5 / (1.0 / mass[0] + r * r / inertia[0])
        w_t = math.sqrt(kt / m_t)
        dt_t = gear_dt_max_1dof(w_t ** 2, gt / m_t, c0)
        out["contact tangential"] = (w_t, min(limit / w_t, dt_t) if w_t > 0 else dt_t)
    wall_free = np.nonzero(sc.species == SPECIES_WALL_FREE)[0]
    if len(wall_free):
        bodies = [int(wall_free[0])]
        sel = [k for k, (a, b) in enumerate(sc.link_ij) if a in bodies or b in bodies]
        K, C, M = link_jacobian(sc.position, sc.mass, sc.inertia, sc.link_ij[sel], sc.link_par[sel], bodies)
        out["wall element"] = (omega_max(K, M), largest_stable_dt(K, C, M, c0, dt))
    return out


def self_weight_strain(cfg, sc) -> dict:
    """Estimated compression (L0 − L)/L0 of the links of the deepest grains under the bed's weight.

    A grain at depth h under a bed of solid fraction φ carries the pressure p = φ·ρ·g·h (dyn/cm in
    2D; g = ``drum.gravity``); its top triangle, pushed in by p·P, hangs on two links at 45°, each
    compressed by p·P/√2; a link of n_b beams has axial stiffness n_b·E and rest length L0 = P·√2/3,
    so the strain is 3·φ·ρ·g·h/(2·n_b·E), independent of P. h is the depth of the settled bed (a
    circular segment of the bed's area in the space inside the wall)."""
    rb = bed_radius(cfg)
    phi = cfg["grains.packing"]
    solid = float(np.sum(sc.grain_sizes ** 2))
    h = segment_depth(solid / phi, rb)
    stiff = cfg["beams.per_link"] * cfg["beams.E"]
    strain = 3.0 * phi * cfg["grains.density"] * cfg["drum.gravity"] * h / (2.0 * stiff)
    msg = (f"the bed's own weight would compress its bottom grain links by about {100 * strain:.0f} % "
           f"(3·φ·ρ·g·h/(2·n_b·E) with grains.density = {cfg['grains.density']:g} g/cm², bed depth "
           f"h = {h:.2f} cm, n_b·E = {stiff:g} dyn/cm)")
    return {"strain": strain, "depth": h, "message": msg}

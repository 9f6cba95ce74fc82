"""Bodies and wall of the comparison models (paper §1, Eqs. 2–6 and ref. 22; docs/MODELS.md). CGS.

``grains.shape = "disks"``: grain g is one disk (body g) of diameter P, P uniform in
[size_min, size_max]; m = ρπP²/4, J = m r²/2, free spin.

``grains.shape = "compound"``: grain g is five disks, bodies 5g..5g+4 (centre, then the corners
counter-clockwise from (+, +)) laid out by ``forces.disks.compound_layout`` in a square of side P,
joined by 8 damped springs (4 spokes, 4 sides; link kind ``LINK_SPRING``). Every disk carries M/5.
The disks' spin is locked to the grain (docs/MODELS.md §2, "Spin of the disks"): their inertia is
stored as 0, meaning "no spin of their own"; the grain turns through the positions of its disks,
whose rotational inertia is that of point masses, Σ m |r − R|².

Wall (both): ``drum.wall_elements`` driven disks (species 3) of diameter d_w = ``drum.wall_size``
whose outer edges touch the drum circle (centres on the ring of radius R − d_w/2), moved with the
ring exactly like the outer triangles of the squares' wall. Neighbouring wall disks may overlap (wall
bodies have no contact with each other); a gap wider than half the smallest grain disk is refused.

``disk_stability`` is the disk part of ``stability.stability_report``.
"""

from __future__ import annotations

import math

import numpy as np

from .engine import LINK_SPRING, SPECIES_GRAIN_DISK, SPECIES_WALL_DRIVEN
from .errors import InputError
from .forces.disks import compound_layout, compound_stiffness_eigenvalues, hertz_omega
from .scenario import Scenario, n_grains_for_fill, shelf_positions

G = 981.0                     # cm/s²
COMPOUND_BODIES = 5           # disks per compound grain
N_CONTACTS_MAX = 6            # contacts per disk assumed by the damping-rate checks (MODELS §5)
STABILITY_MARGIN = 0.92       # fraction of the exact Gear bound used (MODELS §5: 0.3/0.327, 0.15/0.164)

# Solid area of a grain over P², for the fill → N rule: disks π/4; compound grains π·ΣR²/P² = 0.8191.
# A settled bed of compound grains holds about the same solid fraction as one of disks (their
# envelope squares interlock at the side notches), so the squares' packing applies to the solid area
# in both (docs/MODELS.md §7, "Bodies").
AREA_FACTOR = {"disks": math.pi / 4.0,
               "compound": math.pi * float(np.sum(compound_layout(1.0, 1.0).radius ** 2))}


def disk_wall_geometry(cfg):
    """(n, d_w, r_ring, R): count and diameter of the wall disks, radius of the ring of their centres,
    drum radius (cm). Raises InputError when the ring leaves gaps a grain disk could enter."""
    R = cfg["drum.diameter"] / 2.0
    dw = cfg["drum.wall_size"]
    nw = cfg["drum.wall_elements"]
    if dw >= 0.5 * R:
        raise InputError(f"config key 'drum.wall_size' = {dw}: too large for drum.diameter = {2 * R}")
    r_ring = R - 0.5 * dw
    gap = 2.0 * r_ring * math.sin(math.pi / nw) - dw
    # smallest disk of a grain: the whole disk, or a compound grain's corner disk (P/4 radius)
    d_min = cfg["grains.size_min"] * (0.5 if cfg["grains.shape"] == "compound" else 1.0)
    if gap > 0.5 * d_min:
        nmin = int(math.ceil(math.pi / math.asin(min(1.0, (dw + 0.5 * d_min) / (2.0 * r_ring)))))
        ntouch = int(math.pi / math.asin(dw / (2.0 * r_ring)))
        raise InputError(f"config key 'drum.wall_elements' = {nw}: for grains.shape = "
                         f"'{cfg['grains.shape']}' the wall is a ring of disks of diameter "
                         f"drum.wall_size = {dw:g} cm, and {nw} of them leave gaps of {gap:.3g} cm "
                         f"that grain disks enter; use at least {nmin} ({ntouch} touch)")
    return nw, dw, r_ring, R


def n_disk_grains(cfg, r_bed: float) -> int:
    """The squares' fill → N rule (``scenario.n_grains_for_fill``) with the grain area of the model:
    N ∝ r_bed²/area, so the rule is applied to the radius scaled by 1/√(area factor)."""
    return n_grains_for_fill(cfg, r_bed / math.sqrt(AREA_FACTOR[cfg["grains.shape"]]))


def _wall_disks(cfg, density):
    nw, dw, r_ring, R = disk_wall_geometry(cfg)
    beta = 2.0 * math.pi * np.arange(nw) / nw
    pos = np.zeros((nw, 3))
    pos[:, 0] = r_ring * np.cos(beta)
    pos[:, 1] = r_ring * np.sin(beta)
    rw = 0.5 * dw
    mass = np.full(nw, density * math.pi * rw * rw)
    # r_bed: the free space's mean radius; the dents between touching disks add ≈ 0.2·r_w (MODELS §7)
    return dict(pos=pos, radius=np.full(nw, rw), mass=mass, inertia=0.5 * mass * rw * rw,
                size=np.full(nw, dw), r_clear=R - dw, r_bed=R - dw + 0.215 * rw)


def build_disks(cfg, rng: np.random.Generator) -> Scenario:
    """Scenario for ``grains.shape`` "disks" or "compound" (module docstring)."""
    shape = cfg["grains.shape"]
    if shape not in AREA_FACTOR:
        raise InputError(f"config key 'grains.shape' = {shape!r}: not a disk model")
    rho = cfg["grains.density"]
    rho_w = cfg["drum.wall_density"] or rho
    wall = _wall_disks(cfg, rho_w)
    n = cfg["grains.n_grains"] or n_disk_grains(cfg, wall["r_bed"])
    if n < 1:
        raise InputError(f"config key 'grains.fill' = {cfg['grains.fill']}: gives no grain")
    sizes = rng.uniform(cfg["grains.size_min"], cfg["grains.size_max"], n)
    gap = 0.05 * cfg["grains.size_min"]
    # disks fit the squares' shelf cells as they are (no tilt); compound grains fill their square
    tilt = cfg["grains.tilt"] if shape == "compound" else 0.0
    key = "grains.n_grains" if cfg["grains.n_grains"] else "grains.fill"
    centres, angles = shelf_positions(sizes, wall["r_clear"] - gap, rng, gap, tilt, key)

    per = COMPOUND_BODIES if shape == "compound" else 1
    ng = per * n
    nb = ng + len(wall["mass"])
    pos = np.zeros((nb, 3))
    mass = np.zeros(nb)
    inertia = np.zeros(nb)
    radius = np.zeros(nb)
    size = np.zeros(nb)
    grain = np.full(nb, -1, dtype=np.int64)
    species = np.full(nb, SPECIES_WALL_DRIVEN, dtype=np.int64)
    species[:ng] = SPECIES_GRAIN_DISK
    links, pars = [], []
    if shape == "disks":
        r = 0.5 * sizes
        pos[:n, :2] = centres
        radius[:n] = r
        mass[:n] = rho * math.pi * r * r
        inertia[:n] = 0.5 * mass[:n] * r * r
        size[:n] = sizes
        grain[:n] = np.arange(n)
    else:
        k, c = cfg["disks.spring_k"], cfg["disks.spring_c"]
        for g in range(n):
            lay = compound_layout(sizes[g], rho)
            cs, sn = math.cos(angles[g]), math.sin(angles[g])
            rot = np.array([[cs, -sn], [sn, cs]])
            b = slice(per * g, per * g + per)
            pos[b, :2] = centres[g] + lay.offsets @ rot.T
            pos[b, 2] = angles[g]
            radius[b] = lay.radius
            mass[b] = lay.mass
            size[b] = sizes[g]
            grain[b] = g
            for (a, bb), L0 in zip(lay.springs, lay.rest_length):
                links.append([per * g + a, per * g + bb])
                pars.append([LINK_SPRING, L0, k, c, 0.0, 0.0, 0.0, 0.0, 0.0])
    pos[ng:] = wall["pos"]
    mass[ng:] = wall["mass"]
    inertia[ng:] = wall["inertia"]
    radius[ng:] = wall["radius"]
    size[ng:] = wall["size"]
    driven = np.arange(ng, nb, dtype=np.int64)
    return Scenario(mass=mass, inertia=inertia, grain=grain, species=species,
                    vertices=np.zeros((nb, 3, 2)), radius=radius, size=size, position=pos,
                    link_ij=np.array(links, dtype=np.int64).reshape(-1, 2),
                    link_par=np.array(pars, dtype=float).reshape(-1, 9), driven=driven,
                    drive_ref=pos[driven].copy(), n_grains=n, drum_radius=cfg["drum.diameter"] / 2.0,
                    grain_sizes=sizes)


# ------------------------------------------------------------------------------------------------
# stability (docs/MODELS.md §5)
# ------------------------------------------------------------------------------------------------


def _gear_matrix(c0):
    coef = np.array([c0, 251.0 / 360.0, 1.0, 11.0 / 18.0, 1.0 / 6.0, 1.0 / 60.0])
    pascal = np.array([[math.comb(j, i) if j >= i else 0 for j in range(6)] for i in range(6)], float)
    return coef, pascal


def gear_radius_1dof(w2, gam, dt, c0):
    """Spectral radius of one Gear step for ẍ = −w2·x − gam·ẋ (w2 in 1/s², gam in 1/s, dt in s).

    With w2 = 0 (a pure viscous mode) the position does not feed back, so its trivial eigenvalue 1
    (a Jordan block, numerically 1 + ε) is left out."""
    coef, pascal = _gear_matrix(c0)
    d = np.zeros(6)
    d[0] = -0.5 * dt * dt * w2
    d[1] = -0.5 * dt * gam
    d[2] = -1.0
    A = (np.eye(6) + np.outer(coef, d)) @ pascal
    if w2 == 0.0:
        A = A[1:, 1:]
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def gear_dt_max_1dof(w2, gam, c0):
    """Largest δt (s) for which the Gear map of ẍ = −w2·x − gam·ẋ is stable (bisection)."""
    rate = math.sqrt(w2) + gam
    if rate <= 0.0:
        return math.inf
    lo, hi = 0.0, 0.05 / rate
    while gear_radius_1dof(w2, gam, hi, c0) <= 1.0 + 1e-9:
        lo, hi = hi, 2.0 * hi
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if gear_radius_1dof(w2, gam, mid, c0) <= 1.0 + 1e-9:
            lo = mid
        else:
            hi = mid
    return lo


def impact_speed(cfg) -> float:
    """Largest normal impact speed assumed (cm/s): a fall across the drum, √(2gD), +10 %, plus the
    wall speed Ω_max·R. About 100 cm/s for D = 4 cm (MODELS §5)."""
    D = cfg["drum.diameter"]
    return 1.1 * math.sqrt(2.0 * G * D) + cfg["schedule.omega_max"] * 0.5 * D


def disk_stability(cfg, sc) -> dict:
    """Stability of ``time.dt`` for the disk models: name → (ω in 1/s, largest stable δt in s).

    Each part is a linear mode whose Gear map is checked exactly (``gear_dt_max_1dof``, times
    STABILITY_MARGIN); pure damping modes have no frequency and report ω = 0:

    * Hertz contact of the two lightest grain disks (and of one on a wall disk) at the largest
      overlap of an impact at ``impact_speed``: ω_c = ``hertz_omega``, damped at rate γ_N;
    * normal damping of a disk held by N_CONTACTS_MAX contacts: Γ_N = (N/2)·γ_N;
    * shear damping: a free disk's spin mode Γ_S = 2N·γ_S (m a²/J = 2); a compound grain's
      locked spin Γ_S = N·γ_S·(1 + m a²/I) with a its corner disk's outer reach;
    * compound springs: ω_s² the top eigenvalue of the smallest grain's stiffness matrix, damped at
      Γ_c = ω_s²·c/k (the damping matrix is c/k times the stiffness matrix).
    """
    c0 = cfg["time.gear_c0"]
    Y, gn, gs = cfg["disks.Y"], cfg["disks.gamma_n"], cfg["disks.gamma_s"]
    v = impact_speed(cfg)
    grain_disks = sc.grain >= 0
    m_min = float(sc.mass[grain_disks].min())
    out = {}

    def part(name, w2, gam):
        out[name] = (math.sqrt(w2), STABILITY_MARGIN * gear_dt_max_1dof(w2, gam, c0))

    if Y > 0.0:
        part("disk contact (disks.Y)", hertz_omega(0.5 * m_min, v, Y) ** 2, gn)
        part("wall contact (disks.Y)", hertz_omega(m_min, v, Y) ** 2, gn)
    part("normal damping (disks.gamma_n)", 0.0, 0.5 * N_CONTACTS_MAX * gn)
    if cfg["grains.shape"] == "compound":
        g = int(np.argmin(sc.grain_sizes))
        lay = compound_layout(float(sc.grain_sizes[g]), cfg["grains.density"])
        reach = math.hypot(*lay.offsets[1]) + lay.radius[1]
        I = float(np.sum(lay.mass * np.sum(lay.offsets ** 2, axis=1)))
        part("shear damping (disks.gamma_s)", 0.0, N_CONTACTS_MAX * gs * (1.0 + lay.mass[1] * reach ** 2 / I))
        k, c = cfg["disks.spring_k"], cfg["disks.spring_c"]
        w2 = float(compound_stiffness_eigenvalues(lay, k)[-1])
        part("compound springs (disks.spring_k, spring_c)", w2, w2 * c / k)
    else:
        part("shear damping (disks.gamma_s)", 0.0, 2.0 * N_CONTACTS_MAX * gs)
    return out

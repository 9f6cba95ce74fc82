"""Bodies and wall of the comparison models (paper §1, Eqs. 2–6 and ref. 22; docs/MODELS.md). CGS.

``grains.shape = "disks"``: grain g is one disk (body g) of diameter P, P uniform in
[size_min, size_max]; m = ρπP²/4, J = m r²/2, free spin.

``grains.shape = "compound"``: grain g is five disks, bodies 5g..5g+4 (centre, then the corners
counter-clockwise from (+, +)) laid out by ``forces.compound_layout`` in a square of side P,
joined by 8 damped springs (4 spokes, 4 sides; link kind ``LINK_SPRING``). Every disk carries M/5.
The disks' spin is locked to the grain (docs/MODELS.md §2, "Spin of the disks"): their inertia is
stored as 0, meaning "no spin of their own"; the grain turns through the positions of its disks,
whose rotational inertia is that of point masses, Σ m |r − R|².

Wall (both): ``drum.wall_elements`` driven disks (species 3) of diameter d_w = ``drum.wall_size``
whose outer edges touch the drum circle (centres on the ring of radius R − d_w/2), moved with the
ring exactly like the outer triangles of the squares' wall. Neighbouring wall disks may overlap (wall
bodies have no contact with each other); a gap wider than half the smallest grain disk is refused.

The disk models' parts of the stability check are in stability.py.
"""

from __future__ import annotations

import math

import numpy as np

from ..common.constants import LINK_SPRING, SPECIES_GRAIN_DISK, SPECIES_WALL_DRIVEN
from ...errors import InputError
from .forces import compound_layout
from ..base import Scenario, n_grains_for_fill, shelf_positions

COMPOUND_BODIES = 5           # disks per compound grain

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


def wall_elements(cfg) -> int:
    """``drum.wall_elements = "auto"`` for the disk models: as many wall disks as fit on the ring
    without overlapping, i.e. touching (80 of 0.15 cm in D = 4 cm): no gap for a grain disk."""
    R = cfg["drum.diameter"] / 2.0
    dw = cfg["drum.wall_size"]
    r_ring = R - 0.5 * dw
    if dw >= 0.5 * R:
        return 8   # disk_wall_geometry names drum.wall_size
    return max(8, int(math.pi / math.asin(dw / (2.0 * r_ring))))


def n_disk_grains(cfg, r_bed: float) -> int:
    """The squares' fill → N rule (``models.base.n_grains_for_fill``) with the grain area of the model:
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
            b = slice(per * g, per * g + per)
            # the layout turned by the grain's angle, in plain arithmetic: a matrix product goes
            # through BLAS, whose last bit depends on the CPU kernel it picks (OPENBLAS_CORETYPE)
            ox, oy = lay.offsets[:, 0], lay.offsets[:, 1]
            pos[b, 0] = centres[g][0] + (ox * cs - oy * sn)
            pos[b, 1] = centres[g][1] + (ox * sn + oy * cs)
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

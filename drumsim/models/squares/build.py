"""Bodies, links and wall from a ``Config`` and a seeded generator (no I/O). CGS units.

Squares model (paper §2–3, docs/MODEL.md §2, §5): a grain of side P is cut by its diagonals into 4 triangles,
bodies 4g..4g+3 counter-clockwise (bottom, right, top, left sides in the grain frame); neighbouring
triangles are joined centroid to centroid by a link of ``per_link`` beams of rest length P·√2/3.

Wall: ``wall_elements`` squares of side P_w on the ring, each cut along the diagonal tangent to the
ring. The outer triangle (apex on the circle of radius R) is driven by the ring, the inner one
(apex toward the centre) is free and joined to it by a link of beams. With h = P_w/√2 the diagonal
lies at radius R − h and the inner apexes at R − 2h.
"""

from __future__ import annotations

import math

import numpy as np

from ..common.constants import (LINK_BEAM_CONSISTENT, LINK_BEAM_PAPER, SPECIES_GRAIN_TRIANGLE,
                       SPECIES_WALL_DRIVEN, SPECIES_WALL_FREE)
from ...errors import InputError
from ...geometry import triangle_inertia
from ..base import Scenario, n_grains_for_fill, shelf_positions


# bodies of one grain: the paper's square is 4 triangles about its centre
TRIANGLES_PER_GRAIN = 4


def length(d) -> float:
    """|d| of a 2-vector (cm) in plain IEEE arithmetic: np.linalg.norm goes through BLAS, whose result
    can differ in the last bit between CPU kernels (OPENBLAS_CORETYPE), and a link's rest length
    must be the same on every machine for a resumed run to stay bit-identical."""
    return math.sqrt(float(d[0]) * float(d[0]) + float(d[1]) * float(d[1]))


def _ccw(v: np.ndarray) -> np.ndarray:
    """Vertices [3, 2] reordered counter-clockwise."""
    a = v[1] - v[0]
    b = v[2] - v[0]
    return v if a[0] * b[1] - a[1] * b[0] > 0 else v[[0, 2, 1]]


def square_triangles(P: float):
    """Body-frame vertices [4, 3, 2] (about each centroid) and centroids [4, 2] of the 4 triangles of a
    square of side P centred at the origin, counter-clockwise from the bottom side."""
    h = P / 2.0
    verts = np.zeros((4, 3, 2))
    cents = np.zeros((4, 2))
    for k in range(4):
        th = -0.5 * math.pi + k * 0.5 * math.pi
        c1 = h * math.sqrt(2.0) * np.array([math.cos(th - 0.25 * math.pi), math.sin(th - 0.25 * math.pi)])
        c2 = h * math.sqrt(2.0) * np.array([math.cos(th + 0.25 * math.pi), math.sin(th + 0.25 * math.pi)])
        tri = np.array([[0.0, 0.0], c1, c2])
        cent = tri.mean(axis=0)
        verts[k] = _ccw(tri - cent)
        cents[k] = cent
    return verts, cents


def bed_radius(cfg) -> float:
    """Radius of the space the bed fills: the drum radius less the wall's mean thickness (1.5·h)."""
    h = cfg["drum.wall_size"] / math.sqrt(2.0)
    return cfg["drum.diameter"] / 2.0 - 1.5 * h


def beam_parameters(cfg, per_link=None):
    """(link kind, E·n, I, γ·n) for a link of n identical beams (n = beams.per_link by default)."""
    kind = LINK_BEAM_PAPER if cfg["beams.form"] == "paper" else LINK_BEAM_CONSISTENT
    k = cfg["beams.per_link"] if per_link is None else per_link
    return kind, cfg["beams.E"] * k, cfg["beams.I"], cfg["beams.gamma"] * k


def wall_geometry(cfg):
    """(n_elements, P_w, h, R); checks that elements neither overlap nor leave gaps grains pass."""
    R = cfg["drum.diameter"] / 2.0
    Pw = cfg["drum.wall_size"]
    nw = cfg["drum.wall_elements"]
    h = Pw / math.sqrt(2.0)
    if 2.0 * h >= R:
        raise InputError(f"config key 'drum.wall_size' = {Pw}: too large for drum.diameter = {2 * R}")
    spacing = 2.0 * (R - h) * math.sin(math.pi / nw)   # chord between neighbouring element centres
    if spacing < 2.0 * h * (1.0 - 1e-9):
        nmax = int(math.pi / math.asin(h / (R - h)))
        raise InputError(f"config key 'drum.wall_elements' = {nw}: elements of size {Pw} cm overlap; "
                         f"at most {nmax} fit")
    if spacing - 2.0 * h > 0.5 * cfg["grains.size_min"]:
        nmin = int(math.ceil(math.pi / math.asin((h + 0.25 * cfg["grains.size_min"]) / (R - h))))
        raise InputError(f"config key 'drum.wall_elements' = {nw}: gaps between wall elements let grains "
                         f"through; use at least {nmin}")
    return nw, Pw, h, R


# The paper's wall: 56 elements of P_w = 0.15 cm in a drum of D = 4 cm, one element per
# π·4/56 = 0.224 cm of circumference, i.e. per WALL_PITCH·P_w (elements almost touching corner to
# corner). The same pitch in any drum keeps the wall's roughness: 112 in D = 8 cm, 158 in 11.3 cm.
WALL_PITCH = math.pi * 4.0 / 56.0 / 0.15


def wall_elements(cfg) -> int:
    """``drum.wall_elements = "auto"`` for squares: elements at the paper's pitch (WALL_PITCH), no
    more than fit without overlapping, and no fewer than keep the smallest grains out."""
    R = cfg["drum.diameter"] / 2.0
    Pw = cfg["drum.wall_size"]
    h = Pw / math.sqrt(2.0)
    if 2.0 * h >= R:
        return 8   # wall_geometry names drum.wall_size
    n_pitch = int(round(2.0 * math.pi * R / (WALL_PITCH * Pw)))
    n_fit = int(math.pi / math.asin(h / (R - h)))
    tight = (h + 0.25 * cfg["grains.size_min"]) / (R - h)
    n_tight = int(math.ceil(math.pi / math.asin(tight))) if tight < 1.0 else n_fit
    return max(8, min(max(n_pitch, n_tight), n_fit))


def _wall_triangles(cfg, first_body: int, density: float):
    """Wall bodies: per element an inner free triangle then an outer driven one, linked."""
    nw, Pw, h, R = wall_geometry(cfg)
    # The paper's inner wall triangles obey the grains' laws (Eqs. 8–20): drum.wall_per_link = 2, the
    # grains' own link, by default (docs/FIDELITY.md §4: stable over the whole schedule at 4 g/cm²).
    # A heavy bed (25 g/cm², docs/STABILITY.md) bent such links by 0.16 rad until a wall triangle went
    # unstable after 70 s; more beams per link keep the element near its rest shape there.
    kind, E, I, gam = beam_parameters(cfg, cfg["drum.wall_per_link"])
    verts, pos, species, links, pars = [], [], [], [], []
    for j in range(nw):
        beta = 2.0 * math.pi * j / nw
        er = np.array([math.cos(beta), math.sin(beta)])
        et = np.array([-math.sin(beta), math.cos(beta)])
        base1 = (R - h) * er + h * et
        base2 = (R - h) * er - h * et
        inner = np.array([(R - 2 * h) * er, base1, base2])
        outer = np.array([R * er, base1, base2])
        for tri, sp in ((inner, SPECIES_WALL_FREE), (outer, SPECIES_WALL_DRIVEN)):
            c = tri.mean(axis=0)
            verts.append(_ccw(tri - c))
            pos.append([c[0], c[1], 0.0])
            species.append(sp)
        a = first_body + 2 * j
        ca = np.array(pos[-2][:2])
        cb = np.array(pos[-1][:2])
        L0 = length(cb - ca)
        u = (cb - ca) / L0
        links.append([a, a + 1])
        pars.append([kind, u[0], u[1], u[0], u[1], L0, E, I, gam])
    verts = np.array(verts)
    mass = np.full(len(verts), density * Pw * Pw / 2.0)
    return dict(verts=verts, pos=np.array(pos), species=np.array(species, dtype=np.int64), mass=mass,
                links=np.array(links, dtype=np.int64), pars=np.array(pars), size=np.full(len(verts), Pw),
                r_clear=R - 2 * h)


def build(cfg, rng: np.random.Generator) -> Scenario:
    """Scenario of the squares model (module docstring): grains, then the wall."""
    rho = cfg["grains.density"]
    rho_w = cfg["drum.wall_density"] or rho
    R = cfg["drum.diameter"] / 2.0
    n = cfg["grains.n_grains"] or n_grains_for_fill(cfg, bed_radius(cfg))
    if n < 1:
        raise InputError(f"config key 'grains.fill' = {cfg['grains.fill']}: gives no grain")
    sizes = rng.uniform(cfg["grains.size_min"], cfg["grains.size_max"], n)
    wall = _wall_triangles(cfg, TRIANGLES_PER_GRAIN * n, rho_w)
    gap = 0.05 * cfg["grains.size_min"]
    key = "grains.n_grains" if cfg["grains.n_grains"] else "grains.fill"
    centres, tilts = shelf_positions(sizes, wall["r_clear"] - gap, rng, gap, cfg["grains.tilt"], key)
    kind, E, I, gam = beam_parameters(cfg)

    nb = TRIANGLES_PER_GRAIN * n + len(wall["mass"])
    verts = np.zeros((nb, 3, 2))
    pos = np.zeros((nb, 3))
    mass = np.zeros(nb)
    grain = np.full(nb, -1, dtype=np.int64)
    species = np.zeros(nb, dtype=np.int64)
    size = np.zeros(nb)
    links, pars = [], []
    for g in range(n):
        P = sizes[g]
        tv, tc = square_triangles(P)
        c, s = math.cos(tilts[g]), math.sin(tilts[g])
        rot = np.array([[c, -s], [s, c]])
        for k in range(4):
            b = TRIANGLES_PER_GRAIN * g + k
            verts[b] = tv[k]
            pos[b, :2] = centres[g] + rot @ tc[k]
            pos[b, 2] = tilts[g]
            mass[b] = rho * P * P / 4.0
            grain[b] = g
            species[b] = SPECIES_GRAIN_TRIANGLE
            size[b] = P
        for k in range(4):
            kn = (k + 1) % 4
            d = tc[kn] - tc[k]
            L0 = length(d)
            u = d / L0
            links.append([TRIANGLES_PER_GRAIN * g + k, TRIANGLES_PER_GRAIN * g + kn])
            pars.append([kind, u[0], u[1], u[0], u[1], L0, E, I, gam])
    w0 = TRIANGLES_PER_GRAIN * n
    verts[w0:] = wall["verts"]
    pos[w0:] = wall["pos"]
    mass[w0:] = wall["mass"]
    species[w0:] = wall["species"]
    size[w0:] = wall["size"]
    link_ij = np.vstack([np.array(links, dtype=np.int64).reshape(-1, 2), wall["links"]])
    link_par = np.vstack([np.array(pars).reshape(-1, 9), wall["pars"]])
    driven = np.nonzero(species == SPECIES_WALL_DRIVEN)[0].astype(np.int64)
    inertia = triangle_inertia(mass, verts)
    radius = np.sqrt(np.max(np.sum(verts ** 2, axis=2), axis=1))
    return Scenario(mass=mass, inertia=inertia, grain=grain, species=species, vertices=verts,
                    radius=radius, size=size, position=pos, link_ij=link_ij, link_par=link_par,
                    driven=driven, drive_ref=pos[driven].copy(), n_grains=n, drum_radius=R,
                    grain_sizes=sizes)

"""Shared helpers of the physics and contract tests: independent references (shapely geometry, the
beam energy of docs/MODEL.md §3 written out in numpy), random triangles, and small free-grain set-ups.

Nothing here calls the code under test to produce a reference value.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

# Numba's OpenMP layer spins while waiting by default; on a loaded 2-core machine that makes the
# parallel build some 20× slower. Passive waiting changes no result, only the wall time (set
# before Numba loads the layer; subprocesses inherit it).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
TINY = CONFIGS / "tiny.toml"
VENV_BIN = Path(sys.executable).parent
DRUMSIM = str(VENV_BIN / "drumsim") if (VENV_BIN / "drumsim").exists() else str(ROOT / ".venv" / "bin" / "drumsim")

if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


# ------------------------------------------------------------------------------------ geometry
def rot(phi):
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s], [s, c]])


def ccw(v):
    """Vertices [3, 2] in counter-clockwise order."""
    a = v[1] - v[0]
    b = v[2] - v[0]
    return v if a[0] * b[1] - a[1] * b[0] > 0 else v[[0, 2, 1]].copy()


def random_triangle(rng, scale=1.0, min_area_ratio=1e-2):
    """A random CCW triangle of size ~scale about the origin, not more degenerate than asked."""
    while True:
        v = rng.normal(size=(3, 2)) * scale
        a = v[1] - v[0]
        b = v[2] - v[0]
        cr = a[0] * b[1] - a[1] * b[0]
        per2 = max(np.sum(a * a), np.sum(b * b), np.sum((v[2] - v[1]) ** 2))
        if abs(cr) > min_area_ratio * per2:
            return ccw(v)


def shapely_reference(A, B):
    """Independent overlap of CCW triangles A, B [3, 2] with shapely.

    Returns (Q, centroid [2], ncross, chord [2]): area and centroid of A ∩ B; the number of points of
    ∂A ∩ ∂B; and the sum of the portions of B's boundary inside A, each along B's CCW edge direction
    (computed edge by edge, so no reliance on the orientation shapely gives its pieces)."""
    from shapely.geometry import LineString, Polygon

    pa = Polygon(A)
    pb = Polygon(B)
    inter = pa.intersection(pb)
    Q = inter.area
    cen = np.array(inter.centroid.coords[0]) if Q > 0 else np.zeros(2)
    x = pa.exterior.intersection(pb.exterior)
    if x.is_empty:
        ncross = 0
    elif x.geom_type == "Point":
        ncross = 1
    elif x.geom_type == "MultiPoint":
        ncross = len(x.geoms)
    else:  # collinear edges: not a generic configuration
        ncross = -1
    chord = np.zeros(2)
    for k in range(3):
        p, q = B[k], B[(k + 1) % 3]
        e = q - p
        inside = LineString([p, q]).intersection(pa)
        chord += inside.length * e / np.linalg.norm(e)
    return Q, cen, ncross, chord


def shapely_area(A, B):
    from shapely.geometry import Polygon

    return Polygon(A).intersection(Polygon(B)).area


# ------------------------------------------------------------------------------------ beams
def wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def beam_energy_ref(xa, ya, pa, xb, yb, pb, uax, uay, ubx, uby, L0, E, I):
    """U = E/2 (L − L0)² + 2EI/L (Θa² + ΘaΘb + Θb²) (docs/MODEL.md §3), Θ the signed angle from the chord
    C_A→C_B to the body-fixed beam direction, from angles (not from the kernel's formulas)."""
    dx, dy = xb - xa, yb - ya
    L = math.hypot(dx, dy)
    psi = math.atan2(dy, dx)
    ta = wrap(math.atan2(uay, uax) + pa - psi)
    tb = wrap(math.atan2(uby, ubx) + pb - psi)
    return 0.5 * E * (L - L0) ** 2 + 2.0 * E * I / L * (ta * ta + ta * tb + tb * tb)


def links_energy(position, angle, link_ij, link_par):
    """Total beam energy (erg) of all links, vectorised version of beam_energy_ref."""
    a = link_ij[:, 0]
    b = link_ij[:, 1]
    d = position[b] - position[a]
    L = np.hypot(d[:, 0], d[:, 1])
    psi = np.arctan2(d[:, 1], d[:, 0])
    ta = wrap(np.arctan2(link_par[:, 2], link_par[:, 1]) + angle[a] - psi)
    tb = wrap(np.arctan2(link_par[:, 4], link_par[:, 3]) + angle[b] - psi)
    E = link_par[:, 6]
    I = link_par[:, 7]
    L0 = link_par[:, 5]
    return float(np.sum(0.5 * E * (L - L0) ** 2 + 2.0 * E * I / L * (ta * ta + ta * tb + tb * tb)))


def kinetic_energy(sim, bodies=None):
    st = sim.state
    m = sim.bodies.mass
    J = sim.bodies.inertia
    sel = slice(None) if bodies is None else bodies
    return float(0.5 * np.sum(m[sel] * np.sum(st.velocity[sel] ** 2, axis=1))
                 + 0.5 * np.sum(J[sel] * st.angular_velocity[sel] ** 2))


# ------------------------------------------------------------------------------------ set-ups
# Grains far from the wall, no gravity, no ring motion and no settling drag: the whole run is one
# stage at Ω = 0 (stage 0, so the settling drag of the first segment is off).
# Material values are pinned so that retuning the shipped configs does not move these tests.
FREE = {
    "grains.density": 12.0, "beams.E": 1e5, "beams.I": 1e-4, "beams.gamma": 5.0, "beams.per_link": 2,
    "contact.Y": 2e7, "time.dt": 2e-5,
    "schedule.settle_time": 0.0, "schedule.relax_time": 0.0, "schedule.omega_min": 0.0,
    "schedule.omega_max": 0.0, "schedule.stage_time": 10.0,
}


# tiny.toml with its schedule and time step pinned (the tests count steps): settle 1000, relax 1000,
# stages at Ω = 0.5, 1.3, 0.5 of 1000 steps each, checkpoints every 1000 steps.
TINY_SCHEDULE = {
    "time.dt": 2e-5, "schedule.settle_time": 0.02, "schedule.relax_time": 0.02, "schedule.stage_time": 0.02,
    "schedule.omega_min": 0.5, "schedule.omega_max": 1.3, "schedule.omega_step": 0.8,
    "schedule.branches": "up-down", "output.checkpoint_interval": 0.02, "output.sample_interval": 0.001,
    "output.frame_interval": 0.005,
}


def set_args(overrides):
    """--set arguments for the CLI (TOML values)."""
    out = []
    for k, v in overrides.items():
        out += ["--set", f'{k}="{v}"' if isinstance(v, str) else f"{k}={v!r}"]
    return out


def free_sim(n_grains, size=(0.1, 0.1), threads=1, seed=5, **over):
    """A Simulation of ``n_grains`` grains in the tiny drum with gravity switched off (the caller
    places the grains with set_state)."""
    from drumsim.models.common import constants as K
    from drumsim.simulation import Simulation

    o = {"seed": seed, "grains.n_grains": n_grains, "grains.size_min": size[0], "grains.size_max": size[1],
         **FREE}
    o.update({k.replace("__", "."): v for k, v in over.items()})
    sim = Simulation.from_config(TINY, overrides=o, threads=threads)
    sim.prm[K.P_GY] = 0.0
    sim.prm[K.P_GX] = 0.0
    return sim


def grain_layout(size, centre, phi):
    """Rest positions [4, 2] and angles [4] of the triangles of a grain of side ``size`` with centre
    ``centre`` turned by ``phi`` (the triangles' centroids are at distance size/3 from the centre,
    on the axes of the square: an independent construction)."""
    pos = np.zeros((4, 2))
    for k in range(4):
        th = -0.5 * math.pi + 0.5 * math.pi * k + phi     # bottom, right, top, left
        pos[k] = np.asarray(centre) + size / 3.0 * np.array([math.cos(th), math.sin(th)])
    return pos, np.full(4, phi)


def run_cli(*args, timeout=300, cwd=None, env=None):
    e = dict(os.environ)
    e.setdefault("NUMBA_NUM_THREADS", "2")
    if env:
        e.update(env)
    return subprocess.run([DRUMSIM, *map(str, args)], capture_output=True, text=True, timeout=timeout,
                          cwd=cwd, env=e)


def resolved_config(path=None, overrides=None):
    """``load_config`` with the "auto" values made numbers, as the runner and Simulation do
    (config.py builds nothing; drumsim.stability.resolve does)."""
    from drumsim.config import load_config
    from drumsim.stability import resolve
    return resolve(load_config(path, overrides))


def resolved_text(text):
    """``config_from_text`` with the "auto" values made numbers."""
    from drumsim.config import config_from_text
    from drumsim.stability import resolve
    return resolve(config_from_text(text))

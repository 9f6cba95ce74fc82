"""``drumsim export RUN --format gsd``: the trajectory as a GSD file with polygon shapes, for OVITO.

OVITO reads GSD (HOOMD-blue's format) with per-type shapes and draws each body as its real triangle
(or disk). This writes ``RUN/export/trajectory.gsd`` from ``RUN/trajectory.h5`` through the reader,
one GSD frame per trajectory frame:

- ``configuration``: ``step`` (the step), ``dimensions`` = 2, ``box`` = [L, L, 0, 0, 0, 0] with
  L = 2 × (drum radius + the largest body's bounding radius), centred on the drum centre;
- ``particles``: one per body, in the trajectory's body order: ``position`` (x, y, 0) relative to
  the drum centre, ``orientation`` the quaternion (cos φ/2, 0, 0, sin φ/2), ``velocity`` (vx, vy, 0),
  ``mass``, ``moment_inertia`` (0, 0, I), ``diameter`` (twice the bounding radius);
- ``types`` and ``typeid``: one type per distinct body shape of a species (``tri0``, ``tri1``, … grain
  triangles; ``disk0`` … grain disks; ``wall0`` … free and ``drive0`` … driven wall bodies), and
  ``type_shapes``: ``{"type": "Polygon", "rounding_radius": 0, "vertices": [[x, y] × 3]}`` (the
  body-frame vertices about the centroid, counter-clockwise) or ``{"type": "Disk", "diameter": d}``;
- ``log/particles/grain`` and ``log/particles/species`` (OVITO imports them as particle
  properties), ``log/time`` (s) the frame's simulated time.

GSD carries no units: they are drumsim's CGS (cm, s, cm/s, g and g·cm² per cm of drum depth).
Needs the ``gsd`` package (``pip install gsd``; the test extra has it): without it, exit 2.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from drumsim.errors import InputError

from .atomic import atomic_path

GSD_NAME = "trajectory.gsd"
KIND = {0: "tri", 1: "disk", 2: "wall", 3: "drive"}
CHUNK = 64


def _types(bodies):
    """(types [K] names, typeid [N], type_shapes [K]): one type per distinct (species, shape)."""
    keys = {}
    typeid = np.zeros(bodies.n, dtype=np.uint32)
    names, shapes = [], []
    counters = {}
    for i in range(bodies.n):
        sp = int(bodies.species[i])
        if bodies.is_disk[i]:
            key = (sp, round(float(bodies.radius[i]), 12))
        else:
            key = (sp, tuple(np.round(bodies.vertices[i].ravel(), 12)))
        if key not in keys:
            kind = KIND.get(sp, f"s{sp}")
            k = counters.get(kind, 0)
            counters[kind] = k + 1
            keys[key] = len(names)
            names.append(f"{kind}{k}")
            if bodies.is_disk[i]:
                shapes.append({"type": "Disk", "diameter": float(2.0 * bodies.radius[i])})
            else:
                shapes.append({"type": "Polygon", "rounding_radius": 0.0,
                               "vertices": [[float(x), float(y)] for x, y in bodies.vertices[i]]})
        typeid[i] = keys[key]
    return names, typeid, shapes


def write_gsd(run_dir, out_dir=None) -> list[Path]:
    """Write ``trajectory.gsd`` of a run directory (module docstring); returns the files written."""
    try:
        import gsd.hoomd
    except ImportError:
        raise InputError("--format gsd needs the gsd package (pip install gsd); --format lammps needs "
                         "nothing") from None
    from drumsim.analysis import open_run

    run_dir = Path(run_dir)
    out = Path(out_dir) if out_dir is not None else run_dir / "export"
    out.mkdir(parents=True, exist_ok=True)
    path = out / GSD_NAME
    with open_run(run_dir) as run:
        b = run.bodies
        n = b.n
        names, typeid, shapes = _types(b)
        L = 2.0 * (float(run.radius) + (float(b.radius.max()) if n else 0.0))
        center = np.asarray(run.center, dtype=float)
        zeros = np.zeros(n)
        with atomic_path(path) as tmp:
            with gsd.hoomd.open(tmp, mode="w") as f:
                for start in range(0, run.n_frames, CHUNK):
                    stop = min(run.n_frames, start + CHUNK)
                    fr = run.read_frames(start, stop, names=("position", "angle", "velocity"))
                    for k in range(stop - start):
                        pos, ang, vel = fr["position"][k], fr["angle"][k], fr["velocity"][k]
                        frame = gsd.hoomd.Frame()
                        frame.configuration.step = int(run.frame_step[start + k])
                        frame.configuration.dimensions = 2
                        frame.configuration.box = [L, L, 0.0, 0.0, 0.0, 0.0]
                        p = frame.particles
                        p.N = n
                        p.types = names
                        p.typeid = typeid
                        p.type_shapes = shapes
                        p.position = np.column_stack([pos - center, zeros]).astype(np.float32)
                        p.orientation = np.column_stack([np.cos(0.5 * ang), zeros, zeros,
                                                         np.sin(0.5 * ang)]).astype(np.float32)
                        p.velocity = np.column_stack([vel, zeros]).astype(np.float32)
                        p.mass = b.mass.astype(np.float32)
                        p.moment_inertia = np.column_stack([zeros, zeros, b.inertia]).astype(np.float32)
                        p.diameter = (2.0 * b.radius).astype(np.float32)
                        frame.log["particles/grain"] = np.asarray(b.grain, dtype=np.int32)
                        frame.log["particles/species"] = np.asarray(b.species, dtype=np.int32)
                        frame.log["time"] = np.array([run.frame_time[start + k]], dtype=np.float64)
                        f.append(frame)
    return [path]

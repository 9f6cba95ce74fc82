"""``drumsim export RUN --format lammps``: the trajectory as LAMMPS dump files, for OVITO (docs/RUNDIR.md, "export/").

OVITO, which LAMMPS and LIGGGHTS users open first, does not read H5MD; it reads LAMMPS text dumps and
maps their column names by itself. This writes, from ``RUN/trajectory.h5`` through the reader:

- ``RUN/export/trajectory.lammpstrj``: a ``dump custom`` with one snapshot per frame and one atom per
  body (triangle, disk or wall element), columns ``id type mol x y z vx vy vz quatw quati quatj
  quatk radius mass angle``: id = body row + 1, type = species + 1 (1 grain triangle, 2 grain disk,
  3 free wall body, 4 driven wall body), mol = grain + 1 (0 for the wall), position and velocity of
  the centroid (z = 0), the orientation as a quaternion about z (OVITO's "Orientation"), the
  bounding radius (the disk radius for disks), the mass and the angle (rad). ``ITEM: TIMESTEP`` is
  the step. The box is ``pp pp pp`` around the drum, thin in z.
- ``RUN/export/contacts.lammpstrj`` (runs with ``output.contacts = true``): a ``dump local`` per
  frame, entries ``index batom1 batom2 fx fy px py``: the two bodies' ids (as in the dump), the
  force on ``batom2`` by ``batom1`` and the point where it acts (OVITO's "Load trajectory" or its
  "LAMMPS dump local" reader maps them to bonds).

Units are LAMMPS ``units cgs``: cm, s, g, cm/s, dyn; the model is 2D, so masses and forces are per
cm of drum depth (areal density × area). Written atomically (``NAME.tmp`` then renamed).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .atomic import atomic_path

EXPORT_DIR = "export"
DUMP_NAME = "trajectory.lammpstrj"
CONTACTS_NAME = "contacts.lammpstrj"
DUMP_COLUMNS = ("id", "type", "mol", "x", "y", "z", "vx", "vy", "vz", "quatw", "quati", "quatj", "quatk",
                "radius", "mass", "angle")
LOCAL_COLUMNS = ("index", "batom1", "batom2", "fx", "fy", "px", "py")
CHUNK = 64     # frames read at a time


def _box(run) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
    """The dump's box: the drum's bounding square with a margin of the largest body, thin in z."""
    r_body = float(run.bodies.radius.max()) if run.bodies.n else 0.0
    half = float(run.radius) + r_body
    cx, cy = (float(c) for c in run.center)
    dz = max(r_body, 1e-3)
    return (cx - half, cx + half), (cy - half, cy + half), (-dz, dz)


def _header(step: int, n: int, box, what: str) -> str:
    (x0, x1), (y0, y1), (z0, z1) = box
    count = "NUMBER OF ATOMS" if what == "atoms" else "NUMBER OF ENTRIES"
    return (f"ITEM: TIMESTEP\n{int(step)}\nITEM: {count}\n{int(n)}\nITEM: BOX BOUNDS pp pp pp\n"
            f"{x0:.9g} {x1:.9g}\n{y0:.9g} {y1:.9g}\n{z0:.9g} {z1:.9g}\n")


def write_lammps(run_dir, out_dir=None) -> list[Path]:
    """Write the LAMMPS dumps of a run directory (module docstring); returns the files written.
    Raises InputError (through the reader) for a directory that is not a readable run."""
    from drumsim.analysis import open_run

    run_dir = Path(run_dir)
    out = Path(out_dir) if out_dir is not None else run_dir / EXPORT_DIR
    out.mkdir(parents=True, exist_ok=True)
    written = []
    with open_run(run_dir) as run:
        b = run.bodies
        n = b.n
        box = _box(run)
        ids = np.arange(1, n + 1)
        typ = np.asarray(b.species, dtype=np.int64) + 1
        mol = np.asarray(b.grain, dtype=np.int64) + 1
        static = np.column_stack([ids, typ, mol]).astype(np.int64)
        path = out / DUMP_NAME
        with atomic_path(path) as tmp, open(tmp, "w", encoding="ascii") as fh:
            for start in range(0, run.n_frames, CHUNK):
                stop = min(run.n_frames, start + CHUNK)
                fr = run.read_frames(start, stop, names=("position", "angle", "velocity"))
                for k in range(stop - start):
                    pos, ang, vel = fr["position"][k], fr["angle"][k], fr["velocity"][k]
                    half = 0.5 * ang
                    cols = np.column_stack([pos[:, 0], pos[:, 1], np.zeros(n), vel[:, 0], vel[:, 1], np.zeros(n),
                                            np.cos(half), np.zeros(n), np.zeros(n), np.sin(half),
                                            b.radius, b.mass, ang])
                    fh.write(_header(run.frame_step[start + k], n, box, "atoms"))
                    fh.write("ITEM: ATOMS " + " ".join(DUMP_COLUMNS) + "\n")
                    lines = [f"{i} {t} {m} " + " ".join(f"{v:.9g}" for v in row)
                             for (i, t, m), row in zip(static.tolist(), cols.tolist())]
                    fh.write("\n".join(lines) + "\n")
        written.append(path)
        if run.has_contacts:
            path = out / CONTACTS_NAME
            with atomic_path(path) as tmp, open(tmp, "w", encoding="ascii") as fh:
                for k in range(run.n_frames):
                    c = run.read_contacts(k)
                    m = len(c["bodies"])
                    fh.write(_header(run.frame_step[k], m, box, "entries"))
                    fh.write("ITEM: ENTRIES " + " ".join(LOCAL_COLUMNS) + "\n")
                    for j in range(m):
                        a, bb = (int(v) + 1 for v in c["bodies"][j])
                        fx, fy = c["force"][j]
                        px, py = c["point"][j]
                        fh.write(f"{j + 1} {a} {bb} {fx:.9g} {fy:.9g} {px:.9g} {py:.9g}\n")
            written.append(path)
    return written


def read_dump(path) -> list[dict]:
    """A LAMMPS text dump (``dump custom`` or ``dump local``) as a list of snapshots: ``{"step",
    "box" [3, 2], "columns", "data" [n, ncol] float}``; a small reader for the tests and for scripts
    without OVITO or LAMMPS."""
    snaps = []
    with open(path, encoding="ascii") as fh:
        lines = iter(fh.read().splitlines())
    for line in lines:
        if line != "ITEM: TIMESTEP":
            raise ValueError(f"{path}: expected 'ITEM: TIMESTEP', got {line!r}")
        step = int(next(lines))
        next(lines)
        n = int(next(lines))
        bounds = next(lines)
        if not bounds.startswith("ITEM: BOX BOUNDS"):
            raise ValueError(f"{path}: expected 'ITEM: BOX BOUNDS', got {bounds!r}")
        box = np.array([[float(v) for v in next(lines).split()] for _ in range(3)])
        head = next(lines).split()
        cols = head[2:]
        data = np.array([[float(v) for v in next(lines).split()] for _ in range(n)]).reshape(n, len(cols))
        snaps.append({"step": step, "box": box, "columns": cols, "data": data})
    return snaps

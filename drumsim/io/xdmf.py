"""ParaView sidecar: the trajectory as world-frame polygons over time (XDMF 3 + HDF5).

``write_xdmf(RUN)`` reads ``RUN/trajectory.h5`` and writes (docs/RUNDIR.md, "XDMF"):

* ``RUN/trajectory-polygons.h5``:

  - ``/time [T]`` s, ``/step [T]``
  - ``/triangles/connectivity [Nt, 3]`` (triangle k owns points 3k..3k+2), ``/triangles/species``,
    ``/triangles/grain``, ``/triangles/body [Nt]`` (index into the trajectory's bodies);
    per frame k ``/triangles/frames/<k:06d>/points [3·Nt, 3]`` float32 cm (world-frame vertices, z = 0)
    and ``/triangles/frames/<k:06d>/speed [Nt]`` float32 cm/s (|v| of the body's centroid)
  - ``/disks/connectivity [Nd, 1]``, ``/disks/radius [Nd]`` cm, ``/disks/species``, ``/disks/grain``,
    ``/disks/body``; per frame ``/disks/frames/<k:06d>/points [Nd, 3]`` (centres) and ``speed [Nd]``
    (only if the run has disk bodies)

* ``RUN/trajectory.xdmf``: per body kind (disks first, then triangles) a temporal collection of
  uniform grids, one per frame, each with its ``Time``, a ``Triangle`` (or ``Polyvertex``) topology
  and an ``XYZ`` geometry, both plain HDF DataItems (no HyperSlab, no nested collection), cell
  attributes ``speed``, ``species``, ``grain``, ``body`` (disks: node attributes, plus ``radius``),
  and the node attribute ``position``, the same dataset as the geometry.

ParaView and VTK read the moving geometry frame by frame. meshio's ``xdmf.TimeSeriesReader`` reads
the last collection (the triangles when there are any); it takes the points of the first frame
only, so each frame's points are also its point data ``position``. (``meshio.read`` reads files of
one grid, not time series: ``RUN/trajectory-last.xdmf`` is the last frame alone, one uniform grid,
for it and for a quick look.)

World vertices are position + R(angle)·vertices, R the counter-clockwise rotation (angles in rad,
counter-clockwise positive, ARCHITECTURE.md). Coordinates are float32 (≈ 0.2 µm at 2 cm), enough
for viewing and half the size. Both files are written atomically (drumsim.io.atomic).
"""

from __future__ import annotations

from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

from drumsim.errors import InputError
from drumsim.io.atomic import atomic_h5_file, atomic_write_text
from drumsim.io.h5md import set_unit

__all__ = ["world_vertices", "write_xdmf", "POLYGONS_NAME", "XDMF_NAME", "LAST_FRAME_NAME"]

POLYGONS_NAME = "trajectory-polygons.h5"
XDMF_NAME = "trajectory.xdmf"
# the last frame alone, one grid: for readers of one mesh (meshio.read, a quick look)
LAST_FRAME_NAME = "trajectory-last.xdmf"


def world_vertices(position, angle, vertices):
    """World-frame vertices of triangle bodies.

    ``position [..., N, 2]`` cm, ``angle [..., N]`` rad, ``vertices [N, 3, 2]`` cm body frame about
    the centroid. Returns ``[..., N, 3, 2]``: position + R(angle)·vertex.
    """
    p = np.asarray(position, dtype=float)
    a = np.asarray(angle, dtype=float)
    v = np.asarray(vertices, dtype=float)
    c, s = np.cos(a)[..., None], np.sin(a)[..., None]
    x = p[..., None, 0] + c * v[..., 0] - s * v[..., 1]
    y = p[..., None, 1] + s * v[..., 0] + c * v[..., 1]
    return np.stack([x, y], axis=-1)


def _item(shape, dataset, number_type, precision, fname=POLYGONS_NAME):
    """A plain HDF DataItem (the whole dataset)."""
    dims = " ".join(map(str, shape))
    return (f'<DataItem Dimensions="{dims}" NumberType="{number_type}" Precision="{precision}" '
            f'Format="HDF">{escape(fname)}:{dataset}</DataItem>')


def _frame_name(k):
    return f"{k:06d}"


def _write_polygons(out, run, tri, disk, chunk):
    """Fill the open polygons file ``out`` (layout in the module docstring)."""
    b = run.bodies
    T = run.n_frames
    out.attrs["source"] = "trajectory.h5"
    set_unit(out.create_dataset("time", data=run.frame_time), "s")
    if run.frame_step is not None:
        out.create_dataset("step", data=run.frame_step)
    groups = []
    for name, sel, conn in (("triangles", tri, np.arange(3 * tri.size, dtype=np.int64).reshape(-1, 3)),
                            ("disks", disk, np.arange(disk.size, dtype=np.int64).reshape(-1, 1))):
        if not sel.size:
            continue
        g = out.create_group(name)
        g.create_dataset("connectivity", data=conn)
        g.create_dataset("species", data=b.species[sel].astype(np.int32))
        g.create_dataset("grain", data=b.grain[sel].astype(np.int32))
        g.create_dataset("body", data=sel.astype(np.int32))
        if name == "disks":
            set_unit(g.create_dataset("radius", data=b.radius[sel].astype(np.float32)), "cm")
        groups.append((name, sel, g.create_group("frames")))
    for t0 in range(0, T, chunk):
        t1 = min(T, t0 + chunk)
        fr = run.read_frames(t0, t1, names=("position", "angle", "velocity"))
        speed = np.hypot(fr["velocity"][..., 0], fr["velocity"][..., 1]).astype(np.float32)
        for name, sel, frames in groups:
            if name == "triangles":
                xy = world_vertices(fr["position"][:, sel], fr["angle"][:, sel], b.vertices[sel])
                xy = xy.reshape(t1 - t0, 3 * sel.size, 2)
            else:
                xy = fr["position"][:, sel]
            xyz = np.zeros((*xy.shape[:2], 3), dtype=np.float32)
            xyz[..., :2] = xy
            for k in range(t0, t1):
                fg = frames.create_group(_frame_name(k))
                set_unit(fg.create_dataset("points", data=xyz[k - t0]), "cm")
                set_unit(fg.create_dataset("speed", data=speed[k - t0, sel]), "cm s-1")


def _frame_grid_xml(name, n, k, t, disks, with_time=True):
    """The uniform grid of frame k (time t, s) of one body kind. Without ``with_time`` (a file of one
    grid, for meshio.read, which knows no Time element) the time is in the grid's name."""
    n_points = n if disks else 3 * n
    center = "Node" if disks else "Cell"
    frame = f"/{name}/frames/{_frame_name(k)}"
    parts = [f'<Grid Name="{name}_{k}" GridType="Uniform">', f'<Time Value="{t:.17g}"/>'] if with_time else \
        [f'<Grid Name="{name} frame {k}, t = {t:.6g} s" GridType="Uniform">']
    if disks:
        parts.append(f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}" NodesPerElement="1">'
                     + _item((n, 1), f"/{name}/connectivity", "Int", 8) + "</Topology>")
    else:
        parts.append(f'<Topology TopologyType="Triangle" NumberOfElements="{n}">'
                     + _item((n, 3), f"/{name}/connectivity", "Int", 8) + "</Topology>")
    parts.append('<Geometry GeometryType="XYZ">' + _item((n_points, 3), f"{frame}/points", "Float", 4)
                 + "</Geometry>")
    parts.append('<Attribute Name="position" AttributeType="Vector" Center="Node">'
                 + _item((n_points, 3), f"{frame}/points", "Float", 4) + "</Attribute>")
    parts.append(f'<Attribute Name="speed" AttributeType="Scalar" Center="{center}">'
                 + _item((n,), f"{frame}/speed", "Float", 4) + "</Attribute>")
    for attr in ("species", "grain", "body"):
        parts.append(f'<Attribute Name="{attr}" AttributeType="Scalar" Center="{center}">'
                     + _item((n,), f"/{name}/{attr}", "Int", 4) + "</Attribute>")
    if disks:
        parts.append('<Attribute Name="radius" AttributeType="Scalar" Center="Node">'
                     + _item((n,), f"/{name}/radius", "Float", 4) + "</Attribute>")
    parts.append("</Grid>")
    return parts


def _collection_xml(name, n, times, disks):
    """The temporal collection of one body kind: one uniform grid per frame."""
    parts = [f'<Grid Name="{name}" GridType="Collection" CollectionType="Temporal">']
    for k, t in enumerate(times):
        parts += _frame_grid_xml(name, n, k, t, disks)
    parts.append("</Grid>")
    return parts


def write_xdmf(run_dir, chunk: int = 128) -> Path:
    """Write ``RUN/trajectory-polygons.h5``, ``RUN/trajectory.xdmf`` and ``RUN/trajectory-last.xdmf``
    (the last frame alone); returns the path of trajectory.xdmf.

    Raises InputError if the run directory or its trajectory is not readable (same checks as
    :func:`drumsim.io.reader.open_run`) or a file cannot be written.
    """
    from drumsim.io.reader import RunData  # the one reader of the run-directory contract

    run_dir = Path(run_dir)
    poly_path = run_dir / POLYGONS_NAME
    xdmf_path = run_dir / XDMF_NAME
    with RunData(run_dir) as run:
        tri = np.flatnonzero(run.bodies.is_triangle)
        disk = np.flatnonzero(run.bodies.is_disk)
        try:
            with atomic_h5_file(poly_path) as out:
                _write_polygons(out, run, tri, disk, chunk)
        except OSError as exc:
            raise InputError(f"{poly_path}: cannot write ({' '.join(str(exc).split())})") from None
        parts = ['<?xml version="1.0" ?>', '<Xdmf Version="3.0">', "<Domain>"]
        # meshio's TimeSeriesReader reads the last collection: the triangles, when there are any
        if disk.size:
            parts += _collection_xml("disks", disk.size, run.frame_time, disks=True)
        if tri.size:
            parts += _collection_xml("triangles", tri.size, run.frame_time, disks=False)
        parts += ["</Domain>", "</Xdmf>", ""]
        last = None
        if run.frame_time.size:   # the last frame of the triangles (or of the disks, with none)
            name, n, disks = ("triangles", tri.size, False) if tri.size else ("disks", disk.size, True)
            last = ['<?xml version="1.0" ?>', '<Xdmf Version="3.0">', "<Domain>",
                    *_frame_grid_xml(name, n, run.frame_time.size - 1, run.frame_time[-1], disks, with_time=False),
                    "</Domain>", "</Xdmf>", ""]
    for path, text in ((xdmf_path, parts), (run_dir / LAST_FRAME_NAME, last)):
        if text is None:
            continue
        try:
            atomic_write_text(path, "\n".join(text))
        except OSError as exc:
            raise InputError(f"{path}: cannot write ({' '.join(str(exc).split())})") from None
    return xdmf_path

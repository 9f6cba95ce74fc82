"""ParaView sidecar: the trajectory as world-frame polygons over time (XDMF 3 + HDF5).

``write_xdmf(RUN)`` reads ``RUN/trajectory.h5`` and writes

* ``RUN/trajectory-polygons.h5``:

  - ``/time [T]`` s, ``/step [T]``
  - ``/triangles/vertices [T, 3·Nt, 3]`` float32 cm: world-frame vertices of every triangle body
    (x, y, z = 0), triangle k owning rows 3k..3k+2; ``/triangles/connectivity [Nt, 3]``;
    ``/triangles/speed [T, Nt]`` cm/s (|v| of the body's centroid); ``/triangles/species [Nt]``,
    ``/triangles/grain [Nt]``, ``/triangles/body [Nt]`` (index into the trajectory's bodies)
  - ``/disks/position [T, Nd, 3]`` float32 cm, ``/disks/radius [Nd]`` cm, ``/disks/speed [T, Nd]``,
    ``/disks/species``, ``/disks/grain``, ``/disks/body`` (only if the run has disk bodies)

* ``RUN/trajectory.xdmf``: a temporal collection with, per frame, a spatial collection of a
  ``Triangle`` grid (cell attributes speed, species, grain) and a ``Polyvertex`` grid of disk centres
  (node attributes radius, speed, species, grain), the heavy data referenced as HyperSlabs of the
  datasets above.

World vertices are position + R(angle)·vertices, R the counter-clockwise rotation (angles in rad,
counter-clockwise positive, ARCHITECTURE.md). Coordinates are float32 (≈ 0.2 µm at 2 cm), enough
for viewing and half the size. Both files are written to temporary names and renamed into place.
"""

from __future__ import annotations

import os
from pathlib import Path
from xml.sax.saxutils import escape

import h5py
import numpy as np

from drumsim.errors import InputError

__all__ = ["world_vertices", "write_xdmf", "POLYGONS_NAME", "XDMF_NAME"]

POLYGONS_NAME = "trajectory-polygons.h5"
XDMF_NAME = "trajectory.xdmf"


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


def _tmp(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def _hyperslab(k, shape, dataset, number_type="Float", precision=4, fname=POLYGONS_NAME):
    """XML of a HyperSlab selecting frame ``k`` of a dataset of ``shape`` (T, ...)."""
    rank = len(shape)
    start = [k] + [0] * (rank - 1)
    stride = [1] * rank
    count = [1] + list(shape[1:])
    dims = " ".join(map(str, count))
    full = " ".join(map(str, shape))
    sel = " ".join(map(str, start + stride + count))
    return (f'<DataItem ItemType="HyperSlab" Dimensions="{dims}" Type="HyperSlab">'
            f'<DataItem Dimensions="3 {rank}" Format="XML">{sel}</DataItem>'
            f'<DataItem Dimensions="{full}" NumberType="{number_type}" Precision="{precision}" '
            f'Format="HDF">{escape(fname)}:{dataset}</DataItem></DataItem>')


def _item(shape, dataset, number_type, precision, fname=POLYGONS_NAME):
    dims = " ".join(map(str, shape))
    return (f'<DataItem Dimensions="{dims}" NumberType="{number_type}" Precision="{precision}" '
            f'Format="HDF">{escape(fname)}:{dataset}</DataItem>')


def write_xdmf(run_dir, chunk: int = 128) -> Path:
    """Write ``RUN/trajectory-polygons.h5`` and ``RUN/trajectory.xdmf``; returns the .xdmf path.

    Raises InputError if the run directory or its trajectory is not readable (same checks as
    :func:`drumsim.io.reader.open_run`).
    """
    from drumsim.io.reader import RunData  # the one reader of the run-directory contract

    run_dir = Path(run_dir)
    poly_path = run_dir / POLYGONS_NAME
    xdmf_path = run_dir / XDMF_NAME
    with RunData(run_dir) as run:
        b = run.bodies
        tri = np.flatnonzero(b.is_triangle)
        disk = np.flatnonzero(b.is_disk)
        T, Nt, Nd = run.n_frames, tri.size, disk.size
        tmp = _tmp(poly_path)
        try:
            with h5py.File(tmp, "w") as out:
                out.attrs["source"] = "trajectory.h5"
                out.create_dataset("time", data=run.frame_time)
                if run.frame_step is not None:
                    out.create_dataset("step", data=run.frame_step)
                if Nt:
                    g = out.create_group("triangles")
                    vt = g.create_dataset("vertices", shape=(T, 3 * Nt, 3), dtype="f4",
                                          chunks=(1, 3 * Nt, 3) if T else None)
                    sp = g.create_dataset("speed", shape=(T, Nt), dtype="f4")
                    g.create_dataset("connectivity", data=np.arange(3 * Nt, dtype=np.int64).reshape(Nt, 3))
                    g.create_dataset("species", data=b.species[tri].astype(np.int32))
                    g.create_dataset("grain", data=b.grain[tri].astype(np.int32))
                    g.create_dataset("body", data=tri.astype(np.int32))
                    vt.attrs["unit"] = "cm"
                    sp.attrs["unit"] = "cm/s"
                if Nd:
                    g = out.create_group("disks")
                    dp = g.create_dataset("position", shape=(T, Nd, 3), dtype="f4")
                    ds = g.create_dataset("speed", shape=(T, Nd), dtype="f4")
                    g.create_dataset("radius", data=b.radius[disk].astype(np.float32))
                    g.create_dataset("species", data=b.species[disk].astype(np.int32))
                    g.create_dataset("grain", data=b.grain[disk].astype(np.int32))
                    g.create_dataset("body", data=disk.astype(np.int32))
                for t0 in range(0, T, chunk):
                    t1 = min(T, t0 + chunk)
                    fr = run.read_frames(t0, t1, names=("position", "angle", "velocity"))
                    speed = np.hypot(fr["velocity"][..., 0], fr["velocity"][..., 1])
                    if Nt:
                        w = world_vertices(fr["position"][:, tri], fr["angle"][:, tri], b.vertices[tri])
                        xyz = np.zeros((t1 - t0, 3 * Nt, 3), dtype=np.float32)
                        xyz[..., :2] = w.reshape(t1 - t0, 3 * Nt, 2)
                        vt[t0:t1] = xyz
                        sp[t0:t1] = speed[:, tri]
                    if Nd:
                        xyz = np.zeros((t1 - t0, Nd, 3), dtype=np.float32)
                        xyz[..., :2] = fr["position"][:, disk]
                        dp[t0:t1] = xyz
                        ds[t0:t1] = speed[:, disk]
            os.replace(tmp, poly_path)
        except OSError as exc:
            raise InputError(f"{poly_path}: cannot write ({' '.join(str(exc).split())})") from None
        finally:
            if tmp.exists():
                tmp.unlink()

        parts = ['<?xml version="1.0" ?>', '<Xdmf Version="3.0">', "<Domain>",
                 '<Grid Name="trajectory" GridType="Collection" CollectionType="Temporal">']
        for k in range(T):
            parts.append(f'<Grid Name="frame_{k}" GridType="Collection" CollectionType="Spatial">')
            parts.append(f'<Time Value="{run.frame_time[k]:.17g}"/>')
            if Nt:
                parts.append('<Grid Name="triangles" GridType="Uniform">')
                parts.append(f'<Topology TopologyType="Triangle" NumberOfElements="{Nt}">'
                             + _item((Nt, 3), "/triangles/connectivity", "Int", 8) + "</Topology>")
                parts.append('<Geometry GeometryType="XYZ">'
                             + _hyperslab(k, (T, 3 * Nt, 3), "/triangles/vertices") + "</Geometry>")
                parts.append('<Attribute Name="speed" AttributeType="Scalar" Center="Cell">'
                             + _hyperslab(k, (T, Nt), "/triangles/speed") + "</Attribute>")
                for name in ("species", "grain"):
                    parts.append(f'<Attribute Name="{name}" AttributeType="Scalar" Center="Cell">'
                                 + _item((Nt,), f"/triangles/{name}", "Int", 4) + "</Attribute>")
                parts.append("</Grid>")
            if Nd:
                parts.append('<Grid Name="disks" GridType="Uniform">')
                parts.append(f'<Topology TopologyType="Polyvertex" NumberOfElements="{Nd}" '
                             f'NodesPerElement="1"/>')
                parts.append('<Geometry GeometryType="XYZ">'
                             + _hyperslab(k, (T, Nd, 3), "/disks/position") + "</Geometry>")
                parts.append('<Attribute Name="speed" AttributeType="Scalar" Center="Node">'
                             + _hyperslab(k, (T, Nd), "/disks/speed") + "</Attribute>")
                parts.append('<Attribute Name="radius" AttributeType="Scalar" Center="Node">'
                             + _item((Nd,), "/disks/radius", "Float", 4) + "</Attribute>")
                for name in ("species", "grain"):
                    parts.append(f'<Attribute Name="{name}" AttributeType="Scalar" Center="Node">'
                                 + _item((Nd,), f"/disks/{name}", "Int", 4) + "</Attribute>")
                parts.append("</Grid>")
            parts.append("</Grid>")
        parts += ["</Grid>", "</Domain>", "</Xdmf>", ""]
    tmp = _tmp(xdmf_path)
    try:
        tmp.write_text("\n".join(parts))
        os.replace(tmp, xdmf_path)
    except OSError as exc:
        raise InputError(f"{xdmf_path}: cannot write ({' '.join(str(exc).split())})") from None
    finally:
        if tmp.exists():
            tmp.unlink()
    return xdmf_path

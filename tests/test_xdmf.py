"""Tests of the ParaView sidecar drumsim.io.xdmf."""

from __future__ import annotations

import math
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from drumsim.errors import InputError  # noqa: E402
from drumsim.io.xdmf import world_vertices, write_xdmf  # noqa: E402
from synthetic_run import write_synthetic_run  # noqa: E402

TRI = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, -1.0]])


def _tiny_run(run_dir: Path):
    """Two grain triangles, one driven wall triangle and one disk, two frames, in the H5MD layout."""
    run_dir.mkdir()
    N = 4
    vertices = np.zeros((N, 3, 2))
    vertices[0] = TRI
    vertices[1] = 0.5 * TRI
    vertices[2] = [[0.1, 0.0], [0.0, 0.1], [-0.1, -0.1]]
    radius = np.array([1.5, 0.8, 0.2, 0.25])
    position = np.array([
        [[1.0, 2.0], [0.0, 0.0], [0.0, -1.9], [0.5, -0.5]],
        [[1.5, 2.5], [-0.3, 0.2], [0.1, -1.8], [0.6, -0.4]],
    ])
    angle = np.array([[math.pi / 2, 0.0, 0.3, 0.0], [math.pi, -math.pi / 6, 0.4, 1.0]])
    velocity = np.array([
        [[3.0, 4.0], [0.0, 0.0], [1.0, 0.0], [0.0, -2.0]],
        [[0.0, 1.0], [6.0, 8.0], [1.0, 1.0], [0.5, 0.0]],
    ])
    with h5py.File(run_dir / "trajectory.h5", "w") as h:
        pb = h.create_group("particles/bodies")
        pb["mass"] = np.ones(N)
        pb["inertia"] = np.ones(N)
        pb["grain"] = np.array([0, 0, -1, 1])
        pb["species"] = np.array([0, 0, 3, 1])
        pb["shape/vertices"] = vertices
        pb["shape/radius"] = radius
        for name, val in (("position", position), ("angle", angle), ("velocity", velocity),
                          ("angular_velocity", np.zeros((2, N)))):
            pb[f"{name}/value"] = val
            pb[f"{name}/time"] = np.array([0.0, 0.01])
            pb[f"{name}/step"] = np.array([0, 500])
        for name in ("omega", "stage", "flow_pos", "flow_neg"):
            h[f"observables/{name}/value"] = np.zeros(3)
            h[f"observables/{name}/time"] = np.array([0.0, 0.005, 0.01])
            h[f"observables/{name}/step"] = np.array([0, 250, 500])
        d = h.create_group("parameters/drum")
        d.attrs["center"] = np.zeros(2)
        d.attrs["radius"] = 2.0
    return position, angle, velocity, vertices


def test_world_vertices_hand_made():
    # rotation by +90° (counter-clockwise): (1,0)→(0,1), (0,1)→(−1,0), (−1,−1)→(1,−1)
    w = world_vertices(np.array([[1.0, 2.0]]), np.array([math.pi / 2]), TRI[None])
    assert np.allclose(w[0], [[1.0, 3.0], [0.0, 2.0], [2.0, 1.0]])
    # broadcasting over frames [T, N]
    p = np.zeros((3, 1, 2))
    a = np.array([[0.0], [math.pi], [-math.pi / 2]])
    w = world_vertices(p, a, TRI[None])
    assert w.shape == (3, 1, 3, 2)
    assert np.allclose(w[1, 0], -TRI)
    assert np.allclose(w[2, 0], [[0.0, -1.0], [1.0, 0.0], [-1.0, 1.0]])


def _hdf_items(root):
    """All HDF DataItems as (element, file, dataset path, dims)."""
    for el in root.iter("DataItem"):
        if el.get("Format") == "HDF":
            fname, dset = el.text.strip().split(":", 1)
            dims = tuple(int(x) for x in el.get("Dimensions").split())
            yield el, fname, dset, dims


def _check_xdmf(run_dir: Path, n_frames: int, times):
    """The layout every reader takes: temporal collections of uniform grids straight under the
    Domain, plain HDF DataItems only (no HyperSlab), every dataset present with its dimensions."""
    root = ET.parse(run_dir / "trajectory.xdmf").getroot()
    assert root.tag == "Xdmf" and root.get("Version") == "3.0"
    collections = root.findall("Domain/Grid")
    assert collections
    for coll in collections:
        assert coll.get("GridType") == "Collection" and coll.get("CollectionType") == "Temporal"
        frames = coll.findall("Grid")
        assert len(frames) == n_frames
        assert all(f.get("GridType") == "Uniform" for f in frames)  # no nested collection
        assert [float(f.find("Time").get("Value")) for f in frames] == pytest.approx(list(times))
        for f in frames:
            assert len(f.find("Topology").findall("DataItem")) == 1
            assert len(f.find("Geometry").findall("DataItem")) == 1
    assert not [el for el in root.iter("DataItem") if el.get("ItemType") == "HyperSlab"]
    n_items = 0
    for el, fname, dset, dims in _hdf_items(root):
        with h5py.File(run_dir / fname, "r") as h:
            assert dset in h, dset
            assert h[dset].shape == dims, (dset, h[dset].shape, dims)
        n_items += 1
    assert n_items > 0
    return root


def _frame(h, kind, k, name):
    return h[f"{kind}/frames/{k:06d}/{name}"][...]


def test_write_xdmf_hand_made(tmp_path):
    run = tmp_path / "run"
    position, angle, velocity, vertices = _tiny_run(run)
    xdmf = write_xdmf(run)
    assert xdmf == run / "trajectory.xdmf"
    root = _check_xdmf(run, 2, [0.0, 0.01])
    with h5py.File(run / "trajectory-polygons.h5", "r") as h:
        v = np.stack([_frame(h, "triangles", k, "points") for k in range(2)])
        assert v.shape == (2, 9, 3)  # 3 triangles (2 grain + 1 wall), 3 vertices each, xyz
        assert np.all(v[..., 2] == 0)
        assert list(h["triangles/body"][...]) == [0, 1, 2]
        assert list(h["triangles/species"][...]) == [0, 0, 3]
        # hand-computed: body 0 at (1, 2) turned by 90°
        assert np.allclose(v[0, 0:3, :2], [[1.0, 3.0], [0.0, 2.0], [2.0, 1.0]], atol=1e-6)
        # body 0 at (1.5, 2.5) turned by 180°
        assert np.allclose(v[1, 0:3, :2], [[0.5, 2.5], [1.5, 1.5], [2.5, 3.5]], atol=1e-6)
        # everything against position + R(angle)·vertices
        for k in range(2):
            for j, b in enumerate([0, 1, 2]):
                c, s = math.cos(angle[k, b]), math.sin(angle[k, b])
                Rm = np.array([[c, -s], [s, c]])
                want = position[k, b] + vertices[b] @ Rm.T
                assert np.allclose(v[k, 3 * j:3 * j + 3, :2], want, atol=1e-6)
        speed = np.stack([_frame(h, "triangles", k, "speed") for k in range(2)])
        assert np.allclose(speed, [[5.0, 0.0, 1.0], [1.0, 10.0, math.sqrt(2)]])
        assert np.array_equal(h["triangles/connectivity"][...], np.arange(9).reshape(3, 3))
        assert np.allclose([_frame(h, "disks", k, "points")[0, :2] for k in range(2)], position[:, 3])
        assert np.allclose(h["disks/radius"][...], [0.25])
        assert np.allclose([_frame(h, "disks", k, "speed") for k in range(2)], [[2.0], [0.5]])
    # disks first, the triangles last (the collection meshio reads)
    assert [g.get("Name") for g in root.findall("Domain/Grid")] == ["disks", "triangles"]
    frame = root.findall("Domain/Grid")[1].findall("Grid")[1]
    assert frame.find("Topology").get("NumberOfElements") == "3"
    assert not list(run.glob("*tmp*"))


def test_meshio_time_series_reads_moving_triangles(tmp_path):
    meshio = pytest.importorskip("meshio")
    run = tmp_path / "run"
    truth = write_synthetic_run(run, frame_interval=0.5)
    write_xdmf(run)
    with h5py.File(run / "trajectory.h5", "r") as h:
        times = h["particles/bodies/position/time"][...]
        pos = h["particles/bodies/position/value"][...]
        ang = h["particles/bodies/angle/value"][...]
        vel = h["particles/bodies/velocity/value"][...]
        verts = h["particles/bodies/shape/vertices"][...]
    _check_xdmf(run, truth["n_frames"], times)
    world = world_vertices(pos, ang, verts).reshape(len(times), -1, 2)
    with meshio.xdmf.TimeSeriesReader(str(run / "trajectory.xdmf")) as reader:
        points, cells = reader.read_points_cells()
        assert reader.num_steps == truth["n_frames"]
        assert [c.type for c in cells] == ["triangle"]
        assert cells[0].data.shape == (truth["n_bodies"], 3)
        assert np.allclose(points[:, :2], world[0], atol=2e-6)
        for k in (0, len(times) // 2, len(times) - 1):
            t, point_data, cell_data = reader.read_data(k)
            assert t == pytest.approx(times[k])
            # the moving geometry: each frame's points as point data
            assert np.allclose(point_data["position"][:, :2], world[k], atol=2e-6)
            assert np.allclose(cell_data["speed"][0], np.hypot(vel[k, :, 0], vel[k, :, 1]), rtol=1e-6)
            assert np.array_equal(cell_data["body"][0], np.arange(truth["n_bodies"]))
        # a frame's triangle k is made of points 3k..3k+2: the cells rebuild every body
        assert np.array_equal(cells[0].data, np.arange(3 * truth["n_bodies"]).reshape(-1, 3))
    # meshio.read reads one mesh: the last frame alone, RUN/trajectory-last.xdmf
    with pytest.raises(BaseException):                    # (meshio exits: SystemExit)
        meshio.read(str(run / "trajectory.xdmf"))         # a time series: not for meshio.read
    mesh = meshio.read(str(run / "trajectory-last.xdmf"))
    assert [c.type for c in mesh.cells] == ["triangle"]
    assert np.allclose(mesh.points[:, :2], world[-1], atol=2e-6)
    assert np.allclose(mesh.cell_data["speed"][0], np.hypot(vel[-1, :, 0], vel[-1, :, 1]), rtol=1e-6)


def test_meshio_time_series_reads_disks(tmp_path):
    meshio = pytest.importorskip("meshio")
    run = tmp_path / "run"
    position, _, velocity, _ = _tiny_run(run)
    with h5py.File(run / "trajectory.h5", "a") as h:  # make it a disk-only run
        h["particles/bodies/shape/vertices"][...] = 0.0
    write_xdmf(run)
    root = _check_xdmf(run, 2, [0.0, 0.01])
    assert [g.get("Name") for g in root.findall("Domain/Grid")] == ["disks"]
    with meshio.xdmf.TimeSeriesReader(str(run / "trajectory.xdmf")) as reader:
        points, cells = reader.read_points_cells()
        assert [c.type for c in cells] == ["vertex"] and cells[0].data.shape == (4, 1)
        assert np.allclose(points[:, :2], position[0])
        t, point_data, _ = reader.read_data(1)
        assert t == pytest.approx(0.01)
        assert np.allclose(point_data["position"][:, :2], position[1])
        assert np.allclose(point_data["speed"], np.hypot(velocity[1, :, 0], velocity[1, :, 1]))
        assert np.allclose(point_data["radius"], [1.5, 0.8, 0.2, 0.25])


def test_write_xdmf_bad_input(tmp_path):
    with pytest.raises(InputError):
        write_xdmf(tmp_path / "missing")

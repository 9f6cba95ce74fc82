"""Trajectory (H5MD, segmented) and checkpoint I/O: contents, resume, and safety against kill -9."""

import os
import random
import shutil
import signal
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

import drumsim.io
from drumsim.errors import InputError
from drumsim.io import TrajectoryWriter, read_checkpoint, write_checkpoint
from drumsim.io.checkpoint import atomic_h5_file

N = 7
OBSERVABLES = {"omega": ("s-1", ()), "stage": (None, ()), "com": ("cm", (2,)), "n_contacts": (None, ())}
CONFIG_TEXT = 'seed = 1\n[drum]\ndiameter = 4.0\n'
FRAME_FIELDS = {"position": ("cm", (N, 2)), "angle": ("rad", (N,)), "velocity": ("cm s-1", (N, 2)),
                "angular_velocity": ("rad s-1", (N,))}


def make_meta(n=N):
    rng = np.random.default_rng(0)
    return {
        "mass": rng.uniform(0.1, 1.0, n), "inertia": rng.uniform(1e-4, 1e-3, n),
        "grain": np.where(np.arange(n) < 4, 0, -1), "species": np.where(np.arange(n) < 4, 0, 2 + np.arange(n) % 2),
        "vertices": rng.normal(size=(n, 3, 2)), "radius": rng.uniform(0.05, 0.1, n),
        "config_text": CONFIG_TEXT, "drum_center": np.array([0.0, 0.0]), "drum_radius": 2.0,
        "dt": 2e-5, "creator_version": "0.1.0",
    }


class Recorder:
    """Feeds random frames and samples to a writer and remembers what it fed, in order."""

    def __init__(self, writer, seed=1):
        self.writer = writer
        self.rng = np.random.default_rng(seed)
        self.frames = {name: [] for name in ["step", "time", *FRAME_FIELDS]}
        self.samples = {name: [] for name in ["step", "time", *OBSERVABLES]}
        self.step = 0

    def add(self, n_frames, n_samples):
        # One reused array per field, overwritten after each call: the writer must copy.
        scratch = {name: np.empty(shape) for name, (_, shape) in FRAME_FIELDS.items()}
        for _ in range(n_frames):
            self.step += 10
            for name, a in scratch.items():
                a[...] = self.rng.normal(size=a.shape)
                self.frames[name].append(a.copy())
            self.frames["step"].append(self.step)
            self.frames["time"].append(self.step * 2e-5)
            self.writer.add_frame(self.step, self.step * 2e-5, **scratch)
            for a in scratch.values():
                a.fill(np.nan)
        for _ in range(n_samples):
            self.step += 1
            values = {"omega": self.rng.normal(), "stage": int(self.rng.integers(-1, 5)),
                      "com": self.rng.normal(size=2), "n_contacts": int(self.rng.integers(0, 100))}
            for name, v in values.items():
                self.samples[name].append(v)
            self.samples["step"].append(self.step)
            self.samples["time"].append(self.step * 2e-5)
            self.writer.add_sample(self.step, self.step * 2e-5, values)


def read_series(path):
    """All time-dependent data of a trajectory file as numpy arrays, keyed like Recorder."""
    with h5py.File(path, "r") as f:
        frames = {name: f[f"particles/bodies/{name}/value"][...] for name in FRAME_FIELDS}
        frames["step"] = f["particles/bodies/position/step"][...]
        frames["time"] = f["particles/bodies/position/time"][...]
        samples = {name: f[f"observables/{name}/value"][...] for name in OBSERVABLES}
        samples["step"] = f["observables/omega/step"][...]
        samples["time"] = f["observables/omega/time"][...]
        for name in FRAME_FIELDS:  # every element shares the same clock
            np.testing.assert_array_equal(f[f"particles/bodies/{name}/step"][...], frames["step"])
            np.testing.assert_array_equal(f[f"particles/bodies/{name}/time"][...], frames["time"])
        for name in OBSERVABLES:
            np.testing.assert_array_equal(f[f"observables/{name}/step"][...], samples["step"])
    return frames, samples


def assert_series_equal(path, recorder):
    frames, samples = read_series(path)
    for expected, got in ((recorder.frames, frames), (recorder.samples, samples)):
        for name, rows in expected.items():
            want = np.array(rows).reshape(len(rows), *got[name].shape[1:])
            assert got[name].shape == want.shape, name
            np.testing.assert_array_equal(got[name], want, err_msg=name)
    assert frames["step"].dtype == np.int64 and frames["time"].dtype == np.float64
    assert samples["stage"].dtype == np.int64 and samples["n_contacts"].dtype == np.int64
    assert samples["omega"].dtype == np.float64 and samples["com"].dtype == np.float64


def test_round_trip_over_segments_read_from_another_cwd(tmp_path, monkeypatch):
    run = tmp_path / "run"
    run.mkdir()
    writer = TrajectoryWriter(run, make_meta(), OBSERVABLES)
    rec = Recorder(writer)
    rec.add(3, 5)
    assert writer.commit() == 1
    rec.add(0, 4)  # a segment without frames
    assert writer.commit() == 2
    rec.add(2, 0)  # and one without samples
    assert writer.commit() == 3
    assert writer.n_segments == 3
    assert sorted(os.listdir(run / "segments")) == [f"seg-00000{i}.h5" for i in range(3)]

    # A reader elsewhere, with the file named relative to its own cwd, sees all committed data.
    elsewhere = tmp_path / "elsewhere" / "deeper"
    elsewhere.mkdir(parents=True)
    monkeypatch.chdir(elsewhere)
    path = os.path.relpath(run / "trajectory.h5", elsewhere)
    assert_series_equal(path, rec)

    meta = make_meta()
    with h5py.File(path, "r") as f:
        assert f["particles/bodies/position/value"].is_virtual
        assert f["particles/bodies/position/value"].shape == (5, N, 2)
        assert f["particles/bodies/angle/value"].shape == (5, N)
        assert f["observables/com/value"].shape == (9, 2)
        assert list(f["h5md"].attrs["version"]) == [1, 1]
        assert f["h5md/author"].attrs["name"]
        assert f["h5md/creator"].attrs["name"] == "drumsim"
        assert f["h5md/creator"].attrs["version"] == "0.1.0"
        box = f["particles/bodies/box"]
        assert box.attrs["dimension"] == 2 and list(box.attrs["boundary"]) == ["none", "none"]
        for name, (unit, _) in FRAME_FIELDS.items():
            assert f[f"particles/bodies/{name}/value"].attrs["unit"].decode() == unit
            assert f[f"particles/bodies/{name}/time"].attrs["unit"].decode() == "s"
        for name, (unit, _) in OBSERVABLES.items():
            # dimensionless: no unit attribute (H5MD units module)
            got = f[f"observables/{name}/value"].attrs.get("unit")
            assert (got.decode() if got is not None else None) == unit
            assert f[f"observables/{name}/time"].attrs["unit"].decode() == "s"
        for name, unit in {"mass": "g", "inertia": "g cm+2", "shape/vertices": "cm", "shape/radius": "cm"}.items():
            assert f[f"particles/bodies/{name}"].attrs["unit"].decode() == unit
        assert "depth" in f["particles/bodies/mass"].attrs["description"]
        for name in ("mass", "inertia", "grain", "species"):
            np.testing.assert_array_equal(f[f"particles/bodies/{name}"][...], meta[name])
        assert f["particles/bodies/grain"].dtype == np.int64
        np.testing.assert_array_equal(f["particles/bodies/shape/vertices"][...], meta["vertices"])
        np.testing.assert_array_equal(f["particles/bodies/shape/radius"][...], meta["radius"])
        assert f["parameters/config"].shape == ()
        assert f["parameters/config"].asstr()[()] == CONFIG_TEXT
        drum = f["parameters/drum"].attrs
        assert list(drum["center"]) == [0.0, 0.0] and drum["radius"] == 2.0 and drum["dt"] == 2e-5


def test_bad_calls_leave_buffers_consistent(tmp_path):
    writer = TrajectoryWriter(tmp_path, make_meta(), OBSERVABLES)
    rec = Recorder(writer)
    rec.add(1, 1)
    z = np.zeros(N)
    with pytest.raises(ValueError):
        writer.add_frame(0, 0.0, np.zeros((N, 3)), z, np.zeros((N, 2)), z)
    with pytest.raises(ValueError):
        writer.add_sample(0, 0.0, {"omega": 1.0})
    with pytest.raises(ValueError):
        writer.add_sample(0, 0.0, {"omega": 1.0, "stage": 0, "com": 0.0, "n_contacts": 0})
    writer.commit()
    assert_series_equal(tmp_path / "trajectory.h5", rec)


def test_finalize_is_self_contained(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    writer = TrajectoryWriter(run, make_meta(), OBSERVABLES)
    rec = Recorder(writer)
    for n_frames, n_samples in ((4, 3), (0, 2), (3, 0)):
        rec.add(n_frames, n_samples)
        writer.commit()
    before = read_series(run / "trajectory.h5")
    rec.add(2, 2)  # finalize commits what is still buffered
    writer.finalize()

    assert not (run / "segments").exists()
    assert sorted(os.listdir(run)) == ["trajectory.h5"]
    # Moved away from the run directory, the file still holds everything.
    alone = tmp_path / "alone.h5"
    shutil.move(run / "trajectory.h5", alone)
    datasets = []
    with h5py.File(alone, "r") as f:
        f.visititems(lambda name, obj: datasets.append(obj) if isinstance(obj, h5py.Dataset) else None)
        assert datasets and not any(d.is_virtual for d in datasets)
        assert f["particles/bodies/position/value"].chunks[1:] == (N, 2)
        assert f["particles/bodies/position/value"].compression is None
    assert_series_equal(alone, rec)
    after = read_series(alone)
    for b, a in zip(before, after):
        for name in b:
            np.testing.assert_array_equal(a[name][: len(b[name])], b[name])

    with pytest.raises(RuntimeError):
        writer.commit()
    with pytest.raises(RuntimeError):
        writer.add_frame(0, 0.0, np.zeros((N, 2)), np.zeros(N), np.zeros((N, 2)), np.zeros(N))


def test_finalize_without_any_data(tmp_path):
    writer = TrajectoryWriter(tmp_path, make_meta(), OBSERVABLES)
    writer.finalize()
    with h5py.File(tmp_path / "trajectory.h5", "r") as f:
        assert f["particles/bodies/position/value"].shape == (0, N, 2)
        assert f["observables/com/value"].shape == (0, 2)


def test_resume_drops_later_segments_and_continues(tmp_path):
    writer = TrajectoryWriter(tmp_path, make_meta(), OBSERVABLES)
    rec = Recorder(writer)
    snapshots = []
    for n_frames, n_samples in ((3, 2), (2, 3), (4, 4)):
        rec.add(n_frames, n_samples)
        writer.commit()
        snapshots.append({k: {n: list(v) for n, v in d.items()} for k, d in
                          (("frames", rec.frames), ("samples", rec.samples))})
    (tmp_path / "segments" / "seg-000003.h5.tmp").write_bytes(b"partial")  # a killed commit

    resumed = TrajectoryWriter(tmp_path, make_meta(), OBSERVABLES, resume_segments=2)
    assert resumed.n_segments == 2
    assert sorted(os.listdir(tmp_path / "segments")) == ["seg-000000.h5", "seg-000001.h5"]
    rec.writer = resumed
    rec.frames, rec.samples = snapshots[1]["frames"], snapshots[1]["samples"]
    assert_series_equal(tmp_path / "trajectory.h5", rec)

    rec.add(2, 5)
    assert resumed.commit() == 3
    assert_series_equal(tmp_path / "trajectory.h5", rec)
    resumed.finalize()
    assert_series_equal(tmp_path / "trajectory.h5", rec)

    with pytest.raises(InputError, match="finalized"):
        TrajectoryWriter(tmp_path, make_meta(), OBSERVABLES, resume_segments=3)


def test_resume_with_missing_segment_is_input_error(tmp_path):
    writer = TrajectoryWriter(tmp_path, make_meta(), OBSERVABLES)
    writer.commit()
    with pytest.raises(InputError, match="seg-000001"):
        TrajectoryWriter(tmp_path, make_meta(), OBSERVABLES, resume_segments=2)


def test_fresh_writer_removes_old_segments(tmp_path):
    writer = TrajectoryWriter(tmp_path, make_meta(), OBSERVABLES)
    Recorder(writer).add(2, 2)
    writer.commit()
    writer.commit()
    fresh = TrajectoryWriter(tmp_path, make_meta(), OBSERVABLES)
    assert fresh.n_segments == 0
    assert os.listdir(tmp_path / "segments") == []
    rec = Recorder(fresh, seed=5)
    rec.add(1, 1)
    fresh.commit()
    assert_series_equal(tmp_path / "trajectory.h5", rec)


# -- checkpoint --------------------------------------------------------------------------------

def special_floats():
    bits = np.array([
        0x7FF8000000000001,  # quiet NaN with a payload
        0x7FF0000000000001,  # signalling NaN
        0xFFF8DEADBEEF0000,  # negative NaN with a payload
        0x0000000000000001,  # smallest denormal
        0x800FFFFFFFFFFFFF,  # negative denormal
        0x8000000000000000,  # -0.0
        0x7FF0000000000000,  # inf
        0x3FF0000000000001,  # 1 + ulp
    ], dtype=np.uint64)
    return bits.view(np.float64)


def test_checkpoint_bitwise_round_trip(tmp_path):
    path = tmp_path / "checkpoint.h5"
    rng = np.random.default_rng(3)
    gear = rng.normal(size=(6, 5, 3))
    gear[0, 0, :3] = special_floats()[:3]
    gear_f = np.asfortranarray(gear)
    arrays = {
        "special": special_floats(), "gear": gear_f, "step": np.array(123456789012, dtype=np.int64),
        "ints": np.array([np.iinfo(np.int64).min, -1, np.iinfo(np.int64).max]),
        "rng/state": np.array([np.iinfo(np.uint64).max, 0, 2**63], dtype=np.uint64),
        "flags": np.array([True, False]), "empty": np.zeros((0, 3)),
        "small": np.array([1, 2], dtype=np.int32),
    }
    attrs = {"time": 0.1 + 0.2, "neg_zero": -0.0, "n_segments": 3, "big": 2**62, "name": "paper",
             "done": False, "ok": True}
    (tmp_path / "checkpoint.h5.tmp").write_bytes(b"stale partial file")
    write_checkpoint(path, arrays, attrs, units={"gear": "cm", "special": "cm/s"})
    assert sorted(os.listdir(tmp_path)) == ["checkpoint.h5"]

    got, got_attrs = read_checkpoint(path)
    assert got.keys() == arrays.keys()
    for name, a in arrays.items():
        assert got[name].dtype == a.dtype and got[name].shape == a.shape, name
        if a.dtype == np.float64:
            np.testing.assert_array_equal(got[name].view(np.uint64), np.ascontiguousarray(a).view(np.uint64))
        else:
            np.testing.assert_array_equal(got[name], a)
    assert got_attrs == attrs
    assert all(type(got_attrs[k]) is type(v) for k, v in attrs.items())
    assert np.signbit(got_attrs["neg_zero"])
    with h5py.File(path, "r") as f:
        assert f["gear"].attrs["unit"].decode() == "cm" and f["special"].attrs["unit"].decode() == "cm/s"
        assert f["gear"].compression is None and f["gear"].chunks is None
        assert f.attrs["format"] == "drumsim-checkpoint" and f.attrs["version"] == 1


def test_checkpoint_rejects_reserved_and_bad_values(tmp_path):
    path = tmp_path / "c.h5"
    with pytest.raises(ValueError):
        write_checkpoint(path, {}, {"format": "x"})
    with pytest.raises(TypeError):
        write_checkpoint(path, {}, {"x": [1, 2]})
    with pytest.raises(TypeError):
        write_checkpoint(path, {"x": np.array(["a"], dtype=object)}, {})
    assert not os.listdir(tmp_path)


def test_failed_write_keeps_old_file(tmp_path):
    path = tmp_path / "checkpoint.h5"
    write_checkpoint(path, {"x": np.arange(3.0)}, {"n": 1})
    with pytest.raises(ZeroDivisionError):
        with atomic_h5_file(str(path)) as f:
            f["x"] = np.arange(5.0)
            1 / 0
    assert sorted(os.listdir(tmp_path)) == ["checkpoint.h5"]
    arrays, attrs = read_checkpoint(path)
    assert attrs == {"n": 1} and list(arrays["x"]) == [0.0, 1.0, 2.0]


@pytest.mark.parametrize("kind", ["missing", "text", "foreign", "directory", "truncated"])
def test_read_checkpoint_input_errors(tmp_path, kind):
    path = tmp_path / "checkpoint.h5"
    if kind == "text":
        path.write_text("seed = 1\n")
    elif kind == "foreign":
        with h5py.File(path, "w") as f:
            f["x"] = np.arange(3)
            f.attrs["format"] = "something-else"
    elif kind == "directory":
        path.mkdir()
    elif kind == "truncated":
        write_checkpoint(path, {"x": np.arange(100_000.0)}, {"n": 1})
        path.write_bytes(path.read_bytes()[:4096])
    with pytest.raises(InputError) as info:
        read_checkpoint(path)
    message = str(info.value)
    assert "\n" not in message and str(path) in message


# -- kill -9 at random moments -----------------------------------------------------------------

KILL_SCRIPT = textwrap.dedent('''
    import os, sys
    import numpy as np
    from drumsim.io import TrajectoryWriter, read_checkpoint, write_checkpoint

    run, n = sys.argv[1], 40
    meta = {"mass": np.ones(n), "inertia": np.ones(n), "grain": np.zeros(n, int), "species": np.zeros(n, int),
            "vertices": np.zeros((n, 3, 2)), "radius": np.ones(n), "config_text": "seed = 1",
            "drum_center": np.zeros(2), "drum_radius": 2.0, "dt": 2e-5, "creator_version": "test"}
    observables = {"omega": ("1/s", ()), "stage": ("1", ())}
    ckpt = os.path.join(run, "checkpoint.h5")
    if os.path.exists(ckpt):
        _, attrs = read_checkpoint(ckpt)
        version, step = attrs["n"], attrs["next_step"]
        writer = TrajectoryWriter(run, meta, observables, resume_segments=attrs["n_segments"])
    else:
        version, step = 0, 0
        writer = TrajectoryWriter(run, meta, observables)
    print("ready", version, flush=True)
    big = np.empty(500_000)  # 4 MB
    while True:
        for _ in range(3):
            full = np.full((n, 2), float(step))
            writer.add_frame(step, step * 1e-3, full, full[:, 0], full, full[:, 0])
            writer.add_sample(step, step * 1e-3, {"omega": float(step), "stage": step})
            step += 1
        segments = writer.commit()
        version += 1
        big.fill(version)
        write_checkpoint(ckpt, {"data": big}, {"n": version, "n_segments": segments, "next_step": step})
        print("wrote", version, flush=True)
''')


def check_after_kill(run, last_version):
    """The files in `run` are complete and consistent with a writer killed after `last_version`."""
    version = 0
    ckpt = run / "checkpoint.h5"
    if ckpt.exists():
        arrays, attrs = read_checkpoint(ckpt)
        version = attrs["n"]
        assert version in (last_version, last_version + 1)
        assert arrays["data"].shape == (500_000,) and np.all(arrays["data"] == version)
        assert attrs["n_segments"] == version and attrs["next_step"] == 3 * version
    traj = run / "trajectory.h5"
    if traj.exists():
        with h5py.File(traj, "r") as f:
            step = f["particles/bodies/position/step"][...]
            # The trajectory may hold one commit more than the checkpoint, never less.
            assert len(step) in (3 * version, 3 * version + 3)
            np.testing.assert_array_equal(step, np.arange(len(step)))
            for name in ("position", "angle", "velocity", "angular_velocity"):
                value = f[f"particles/bodies/{name}/value"][...]
                assert np.all(value == step.reshape(-1, *[1] * (value.ndim - 1))), name
            np.testing.assert_array_equal(f["observables/omega/value"][...], step)
            np.testing.assert_array_equal(f["observables/stage/value"][...], step)
    else:
        assert version == 0
    return version


def test_kill_at_random_moments_leaves_readable_files(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    repo = os.path.dirname(os.path.dirname(os.path.dirname(drumsim.io.__file__)))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([repo, os.environ.get("PYTHONPATH", "")]))
    rnd = random.Random(7)
    version = 0
    for _ in range(5):
        proc = subprocess.Popen([sys.executable, "-c", KILL_SCRIPT, str(run)], env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        ready = proc.stdout.readline().split()
        assert ready == ["ready", str(version)], proc.stderr.read()
        try:
            proc.wait(timeout=rnd.uniform(0.05, 0.5))
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGKILL)
        out, err = proc.communicate()
        assert proc.returncode == -signal.SIGKILL, err
        written = [int(line.split()[1]) for line in out.splitlines() if line.startswith("wrote")]
        last = written[-1] if written else version
        version = check_after_kill(run, last)
    assert version > 0

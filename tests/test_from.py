"""``drumsim run CONFIG --from RUN[:TIME]`` (docs/RUNS.md) and ``output.keep_checkpoints``.

The new run's state at t₀ = 0 is read back from its own files (its first trajectory frame and its
step-0 kept checkpoint) and compared with the source's arrays with ``np.array_equal``.
"""

import json

import h5py
import numpy as np
import pytest

from conftest import TINY, TINY_SCHEDULE, run_cli, set_args
from drumsim.io.checkpoint import kept_checkpoints, read_checkpoint
from drumsim.runner import execute_run

# the source: tiny's schedule (ends at Ω = 0.5 1/s), a checkpoint every 500 steps, the last 3 kept
SOURCE = {**TINY_SCHEDULE, "output.checkpoint_interval": 0.01, "output.keep_checkpoints": 3}
# the new runs: short, relaxing at the source's last Ω (so that even the driven wall rows agree),
# every checkpoint kept so that the one of step 0 can be read back
NEW = {**TINY_SCHEDULE, "schedule.relax_time": 0.002, "schedule.stage_time": 0.002,
       "schedule.omega_max": 0.5, "output.keep_checkpoints": 1000, "output.checkpoint_interval": 0.001}


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    run = tmp_path_factory.mktemp("from") / "source"
    assert execute_run(TINY, run, dict(SOURCE), quiet=True, threads=1) == 0
    return run


def first_frame(run):
    with h5py.File(run / "trajectory.h5", "r") as f:
        b = f["particles/bodies"]
        return {k: b[k]["value"][0] for k in ("position", "angle", "velocity", "angular_velocity")}, \
            int(b["position/step"][0])


def new_run(tmp_path, spec, name="new", **over):
    run = tmp_path / name
    code = execute_run(TINY, run, {**NEW, **over}, quiet=True, threads=1, source_spec=spec)
    return run, code


def test_keep_checkpoints_keeps_the_last_k(source):
    kept = kept_checkpoints(source)
    assert [s for s, _ in kept] == [4000, 4500, 5000]       # 10 written, the oldest pruned
    assert not list((source / "checkpoints").glob("*.tmp"))
    newest, attrs = read_checkpoint(kept[-1][1])
    last, last_attrs = read_checkpoint(source / "checkpoint.h5")
    assert attrs == last_attrs and attrs["done"]
    for k in last:
        assert np.array_equal(newest[k], last[k])
    older, older_attrs = read_checkpoint(kept[0][1])
    assert older_attrs["step"] == 4000 and not np.array_equal(older["gear"], last["gear"])


def test_from_a_run_starts_from_its_last_checkpoint_bit_for_bit(source, tmp_path):
    run, code = new_run(tmp_path, str(source))
    assert code == 0
    # the run's config.toml says where it started (run.from), so that it can be run again
    from drumsim.io.rundir import read_run_config
    assert read_run_config(run)["run.from"] == str(source)
    src, src_attrs = read_checkpoint(source / "checkpoint.h5")
    (step0, path0), *_ = kept_checkpoints(run)
    assert step0 == 0
    mine, attrs = read_checkpoint(path0)
    assert attrs["settle_steps"] == 0                       # settling skipped
    assert np.array_equal(mine["gear"], src["gear"])        # every Gear derivative
    assert np.array_equal(mine["clock"], src["clock"])      # the wall where it stood
    frame, step = first_frame(run)
    assert step == 0
    g = src["gear"]
    inv = 1.0 / 2e-5
    assert np.array_equal(frame["position"], g[0, :, :2])
    assert np.array_equal(frame["angle"], g[0, :, 2])
    assert np.array_equal(frame["velocity"], g[1, :, :2] * inv)
    assert np.array_equal(frame["angular_velocity"], g[1, :, 2] * inv)
    rec = json.loads((run / "run.json").read_text())
    src_rec = json.loads((source / "run.json").read_text())
    assert rec["source"]["kind"] == "checkpoint"
    assert rec["source"]["run"] == str(source.resolve())
    assert rec["source"]["step"] == src_attrs["step"] == 5000
    assert rec["source"]["time"] == pytest.approx(0.1)
    assert rec["source"]["config_hash"] == src_rec["segments"][0]["config_hash"] == src_attrs["config_hash"]
    # and the run goes on from there: its schedule has no settling segment
    with h5py.File(run / "trajectory.h5", "r") as f:
        stage = f["observables/stage/value"][...]
        omega = f["observables/omega/value"][...]
    assert np.all(omega[1:] == 0.5) and stage.max() >= 0


def test_from_a_kept_checkpoint_at_time(source, tmp_path):
    run, code = new_run(tmp_path, f"{source}:0.09")
    assert code == 0
    rec = json.loads((run / "run.json").read_text())["source"]
    assert rec["kind"] == "checkpoint" and rec["step"] == 4500 and rec["file"].endswith("checkpoint-000000004500.h5")
    kept = dict(kept_checkpoints(source))
    src, _ = read_checkpoint(kept[4500])
    mine, _ = read_checkpoint(kept_checkpoints(run)[0][1])
    assert np.array_equal(mine["gear"], src["gear"]) and np.array_equal(mine["clock"], src["clock"])


def test_from_a_frame_at_time(source, tmp_path):
    run, code = new_run(tmp_path, f"{source}:0.0512")        # nearest frame: t = 0.05 s
    assert code == 0
    rec = json.loads((run / "run.json").read_text())["source"]
    assert rec["kind"] == "frame" and rec["step"] == 2500 and rec["time"] == pytest.approx(0.05)
    with h5py.File(source / "trajectory.h5", "r") as f:
        b = f["particles/bodies"]
        k = int(np.flatnonzero(b["position/step"][...] == 2500)[0])
        src = {n: b[n]["value"][k] for n in ("position", "angle", "velocity", "angular_velocity")}
        drum = f["observables/drum_angle/value"][int(np.flatnonzero(f["observables/drum_angle/step"][...] == 2500)[0])]
    frame, _ = first_frame(run)
    assert np.array_equal(frame["position"], src["position"])
    assert np.array_equal(frame["angle"], src["angle"])
    # velocities pass through the Gear scaling (× δt, then ÷ δt): equal to round-off
    np.testing.assert_allclose(frame["velocity"], src["velocity"], rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(frame["angular_velocity"], src["angular_velocity"], rtol=1e-14, atol=1e-12)
    mine, _ = read_checkpoint(kept_checkpoints(run)[0][1])
    assert mine["clock"][0] == drum


@pytest.mark.parametrize("over, words", [
    ({"grains.fill": 0.4}, ["144 bodies", "this config"]),
    ({"seed": 4}, ["shapes and sizes", "seed"]),
    ({"grains.shape": "disks"}, ["grains.shape", "disks"]),
], ids=["fill", "seed", "shape"])
def test_from_refuses_other_bodies_with_one_line(source, tmp_path, capsys, over, words):
    run, code = new_run(tmp_path, str(source), **over)
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert all(w in err for w in words), err
    assert not run.exists()                                  # nothing written


def test_from_a_time_outside_the_trajectory_is_exit_2(source, tmp_path):
    r = run_cli("run", TINY, "-o", tmp_path / "new", "--from", f"{source}:0.5", *set_args(NEW))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "outside the trajectory" in r.stderr and "0.1 s" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize("spec, words", [
    ("{tmp}/nothing", ["not a run directory"]),
    ("{tmp}/empty", ["not a run directory", "config.toml"]),
    ("{src}:soon", ["TIME", "'soon'"]),
    ("{src}:-1", ["TIME", ">= 0"]),
], ids=["missing", "not-a-run", "not-a-number", "negative"])
def test_from_bad_specs_are_one_line(source, tmp_path, capsys, spec, words):
    (tmp_path / "empty").mkdir()
    _, code = new_run(tmp_path, spec.format(tmp=tmp_path, src=source))
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and all(w in err for w in words), err


def test_from_and_resume_exclude_each_other(source, tmp_path, capsys):
    code = execute_run(None, source, {}, resume=True, quiet=True, source_spec=str(source))
    assert code == 2 and "--from and --resume" in capsys.readouterr().err


def test_the_config_key_run_from_is_the_same_as_the_option(source, tmp_path, capsys):
    run, code = new_run(tmp_path, None, **{"run.from": f"{source}:0.09"})
    assert code == 0
    rec = json.loads((run / "run.json").read_text())["source"]
    assert rec["kind"] == "checkpoint" and rec["step"] == 4500
    _, code = new_run(tmp_path, str(source), name="both", **{"run.from": f"{source}:0.09"})
    assert code == 2 and "disagree" in capsys.readouterr().err


def test_from_with_another_time_step_rescales_the_gear_derivatives(source, tmp_path):
    """Gear row k holds dt^k/k! d^k/dt^k: half the step scales it by 2^-k (exact in binary)."""
    run, code = new_run(tmp_path, str(source), **{"time.dt": 1e-5})
    assert code == 0
    src, _ = read_checkpoint(source / "checkpoint.h5")
    mine, attrs = read_checkpoint(kept_checkpoints(run)[0][1])
    assert attrs["step"] == 0
    with h5py.File(source / "trajectory.h5", "r") as f:
        grains = np.flatnonzero(f["particles/bodies/grain"][...] >= 0)
    for k in range(6):
        assert np.array_equal(mine["gear"][k, grains], src["gear"][k, grains] * 0.5 ** k), k

"""Issue 19: the lock taken before anything is read or removed, write errors without crashes,
interrupted starts that a rerun recovers, sweeps that stop and validate point by point, bounded
reads of crafted files, the API's arguments and an upgrade-safe config hash (docs/RELIABILITY.md
§2, §3, §6, §7, §8, §10, §11). Tiny N, a few thousand steps; fault injection where a race or a
crash is involved."""

from __future__ import annotations

import json
import math
import os
import resource
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from conftest import DRUMSIM, ROOT, TINY, TINY_SCHEDULE, run_cli, set_args
from test_reliability import SHORT, TOTAL, long_run, one_line_error, straight_run, wait_for_checkpoint, write_sweep
from test_restart import compare_runs, read_checkpoint


def stopped_run(tmp_path, name="stopped", *extra, step=2000):
    run = tmp_path / name
    p = long_run(run, *extra)
    wait_for_checkpoint(run, p, step)
    p.send_signal(signal.SIGTERM)
    p.communicate(timeout=120)
    assert p.returncode == 75
    return run


def hold_lock(run_dir):
    """Another process that holds the run directory's lock until it is killed."""
    code = (f"import sys, time; sys.path.insert(0, {str(ROOT)!r})\n"
            "from drumsim.io.rundir import RunLock\n"
            f"RunLock({str(run_dir)!r}).acquire(); print('locked', flush=True); time.sleep(600)\n")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "locked"
    return p


# ------------------------------------------------------------------ §2 the lock comes first

def test_a_resume_that_waited_for_the_owner_reads_the_state_it_left(tmp_path, monkeypatch, capsys):
    """Finding 1: a resume whose lock comes free only when the owner has finished the run. The
    owner's end is injected at the moment of the lock (the real acquire follows it): the resume
    must read the checkpoint after the lock and find the run complete, not continue from the state
    it would have read before and delete the kept checkpoints."""
    from drumsim import runner

    keep = ("--set", "output.keep_checkpoints=3")
    run = stopped_run(tmp_path, "stopped", *keep)
    real = runner.RunLock
    after = {}

    class OwnerFinishesFirst(real):
        def acquire(self):
            if not after:
                r = run_cli("run", "-o", run, "--resume", "--quiet")
                assert r.returncode == 0, r.stderr
                after["kept"] = sorted(p.name for p in (run / "checkpoints").iterdir())
                after["record"] = (run / "run.json").read_text()
            return super().acquire()

    monkeypatch.setattr(runner, "RunLock", OwnerFinishesFirst)
    code = runner.execute_run(None, run, resume=True, quiet=True, threads=1)
    out = capsys.readouterr()
    assert code == 0, out.err
    assert "already complete" in (run / "log.txt").read_text()
    assert len(after["kept"]) == 3
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == after["kept"]
    assert json.loads((run / "run.json").read_text()) == json.loads(after["record"])   # no bogus segment
    _, attrs = read_checkpoint(run)
    assert attrs["done"]


def test_a_lock_file_removed_during_a_run_lets_no_second_writer_in(tmp_path):
    run = tmp_path / "run"
    p = long_run(run)
    try:
        wait_for_checkpoint(run, p)
        (run / ".drumsim.lock").unlink()          # by hand, during the run
        r = run_cli("run", "-o", run, "--resume", "--quiet")
        one_line_error(r, 2, "in use", "one writer")
        r = run_cli("run", TINY, "-o", run, "--quiet", "--overwrite")
        one_line_error(r, 2, "in use")
        assert p.poll() is None                   # the owner was not disturbed
    finally:
        p.send_signal(signal.SIGTERM)
        p.communicate(timeout=120)
    assert p.returncode == 75


@pytest.mark.parametrize("kind", ["symlink", "hardlink", "fifo"])
def test_a_lock_file_that_is_not_a_regular_file_of_its_own_is_refused_untouched(tmp_path, kind):
    run = tmp_path / "run"
    run.mkdir()
    precious = tmp_path / "precious.txt"
    precious.write_text("the user's data\n")
    lock = run / ".drumsim.lock"
    if kind == "symlink":
        lock.symlink_to(precious)
    elif kind == "hardlink":
        os.link(precious, lock)
    else:
        os.mkfifo(lock)
    r = run_cli("run", TINY, "-o", run, *SHORT, "--quiet", timeout=120)
    line = one_line_error(r, 2, ".drumsim.lock")
    assert "the user's data" not in line
    assert precious.read_text() == "the user's data\n"
    assert sorted(p.name for p in run.iterdir()) == [".drumsim.lock"]


def test_a_second_sweep_does_not_clear_a_point_that_another_process_owns(tmp_path):
    """Finding 2: a failed point is cleared for its retry only under its lock; a sweep that cannot
    take it leaves the directory as it is."""
    from drumsim.sweep.files import STATUS_FILE
    from drumsim.sweep.point import _execute_point

    d = tmp_path / "points" / "p1"
    d.mkdir(parents=True)
    (d / STATUS_FILE).write_text(json.dumps({"status": "failed"}))
    (d / "checkpoint.h5").write_bytes(b"the owner's")
    owner = hold_lock(d)
    calls = []
    try:
        res = _execute_point(lambda *a, **k: calls.append(a), {"id": "p1", "run_dir": str(d), "base": str(TINY),
                                                               "overrides": {}, "threads": 1})
        assert res["status"] == "failed" and "in use" in res["error"], res
        assert not calls
        assert (d / "checkpoint.h5").read_bytes() == b"the owner's"
        assert json.loads((d / STATUS_FILE).read_text()) == {"status": "failed"}
        assert (d / ".drumsim.lock").read_text().startswith(f"pid {owner.pid}")
    finally:
        owner.kill()
        owner.wait()
    # the owner gone, the retry clears the point under its own lock and runs it
    res = _execute_point(lambda *a, **k: calls.append(a) or {}, {"id": "p1", "run_dir": str(d), "base": str(TINY),
                                                                  "overrides": {}, "threads": 1})
    assert res["status"] == "done" and len(calls) == 1
    assert not (d / "checkpoint.h5").exists()


# ------------------------------------------------------------------ §6 write errors

def _limit_file_size(nbytes):
    def pre():
        resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))
    return pre


@pytest.mark.parametrize("fault", ["ulimit", "EIO:segment:2", "EDQUOT:checkpoint:2", "ENOSPC:trajectory:3"])
def test_a_write_error_is_exit_1_one_line_and_keeps_the_checkpoint(tmp_path, fault):
    run = tmp_path / "run"
    args = [DRUMSIM, "run", str(TINY), "-o", str(run), "--quiet",
            *set_args({**TINY_SCHEDULE, "output.frame_interval": 1e-4})]
    env = dict(os.environ, NUMBA_NUM_THREADS="2")
    pre = None
    if fault == "ulimit":
        pre = _limit_file_size(400 * 1024)         # ulimit -f 400
    else:
        env["DRUMSIM_FAULT"] = fault
    r = subprocess.run(args, capture_output=True, text=True, env=env, preexec_fn=pre, timeout=300)
    line = one_line_error(r, 1)
    assert "file size limit" in line if fault == "ulimit" else "writing the run failed" in line
    if fault.startswith("E"):
        err = fault.split(":")[0]
        assert os.strerror(getattr(__import__("errno"), err)) in line
    arrays, attrs = read_checkpoint(run)          # the last good checkpoint is readable
    assert np.all(np.isfinite(arrays["gear"])) and not attrs["done"]
    assert not list(run.rglob("*.tmp"))
    r = run_cli("run", "-o", run, "--resume", "--quiet")
    assert r.returncode == 0, r.stderr
    _, attrs = read_checkpoint(run)
    assert attrs["done"]


def test_a_failed_hdf5_write_raises_the_first_error_and_keeps_the_old_file(tmp_path):
    """The crash path of finding 3 itself: a write past RLIMIT_FSIZE inside h5py, whose close then
    fails again; the caller gets one OSError (EFBIG), the old file stays, no .tmp is left."""
    import errno

    from drumsim.io.atomic import atomic_h5_file

    path = tmp_path / "x.h5"
    with atomic_h5_file(path) as f:
        f.create_dataset("a", data=np.arange(10.0))
    old = path.read_bytes()
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (200 * 1024, hard))
    try:
        with pytest.raises(OSError) as info:
            with atomic_h5_file(path) as f:
                f.create_dataset("a", data=np.zeros(10 ** 6))
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    assert info.value.errno == errno.EFBIG or "File too large" in str(info.value)
    assert path.read_bytes() == old
    assert not list(tmp_path.glob("*.tmp"))


def test_an_unreadable_checkpoint_is_exit_2(tmp_path, monkeypatch, capsys):
    """Reading is input (exit 2), not a write failure (exit 1). Root reads mode 000 files, so the
    permission error is injected where the checkpoint is opened."""
    import builtins

    from drumsim import runner
    from drumsim.io import checkpoint

    run = straight_run(tmp_path)
    real_open = builtins.open

    def deny(path, *a, **k):
        if os.fspath(path).endswith("checkpoint.h5"):
            raise PermissionError(13, "Permission denied", os.fspath(path))
        return real_open(path, *a, **k)

    monkeypatch.setattr(checkpoint, "open", deny, raising=False)
    code = runner.execute_run(None, run, resume=True, quiet=True, threads=1)
    err = capsys.readouterr().err
    lines = [x for x in err.strip().splitlines() if not x.startswith("warning:")]
    assert code == 2 and len(lines) == 1, err
    assert "checkpoint.h5" in lines[0] and "unreadable" in lines[0] and "Permission denied" in lines[0]


# ------------------------------------------------------------------ §1 a kill before the first checkpoint

@pytest.mark.parametrize("how", ["fresh", "resume"])
def test_a_kill_before_the_first_checkpoint_is_recovered_without_overwrite(tmp_path, how):
    a = straight_run(tmp_path)
    b = tmp_path / "killed"
    r = run_cli("run", TINY, "-o", b, *SHORT, "--quiet", env={"DRUMSIM_FAULT": "start:config"})
    assert r.returncode == -signal.SIGKILL
    assert (b / "config.toml").exists() and not (b / "checkpoint.h5").exists()
    if how == "fresh":
        r = run_cli("run", TINY, "-o", b, *SHORT)     # what `make paper` retries
    else:
        r = run_cli("run", "-o", b, "--resume")
    assert r.returncode == 0, r.stderr
    assert "stopped before its first checkpoint" in " ".join(r.stdout.split())
    compare_runs(a, b, TOTAL)


def test_a_users_config_alone_is_still_not_an_interrupted_start(tmp_path):
    from drumsim.io.rundir import interrupted_start

    (tmp_path / "config.toml").write_text(TINY.read_text())
    assert not interrupted_start(tmp_path)
    (tmp_path / "run.json").write_text(json.dumps({"format": "drumsim-run", "segments": [
        {"kind": "start", "exit": 75}, {"kind": "resume"}]}))
    assert not interrupted_start(tmp_path)          # a run that was resumed had a checkpoint
    (tmp_path / "run.json").write_text(json.dumps({"format": "drumsim-run", "segments": [{"kind": "start"}]}))
    assert interrupted_start(tmp_path)
    (tmp_path / "trajectory.h5").write_bytes(b"")
    (tmp_path / "checkpoint.h5").write_bytes(b"")
    assert not interrupted_start(tmp_path)          # a checkpoint: something to resume


# ------------------------------------------------------------------ §7 sweeps

def test_a_sweep_stop_while_its_workers_start_is_not_lost(tmp_path):
    """Finding 5: SIGTERM to the sweep while its points are still starting (each pauses 3 s before
    building its simulation, as a compile does, with no handler of its own yet): every point
    stops with a checkpoint, none runs to its end."""
    body = ('seeds = [1, 2]\n[set]\n' + "".join(f'"{k}" = {v!r}\n' for k, v in
            {**TINY_SCHEDULE, "schedule.stage_time": 0.5}.items()).replace("'", '"'))
    f = write_sweep(tmp_path, body)
    out = tmp_path / "out"
    env = dict(os.environ, NUMBA_NUM_THREADS="2", DRUMSIM_FAULT="pause:start")
    p = subprocess.Popen([DRUMSIM, "sweep", str(f), "-o", str(out), "-j", "2"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    try:
        t0 = time.time()
        while len(list(out.glob("points/*/.sweep-status.json"))) < 2:
            assert p.poll() is None, p.communicate()
            assert time.time() - t0 < 180
            time.sleep(0.02)
        os.kill(p.pid, signal.SIGTERM)            # the parent alone, while the points start
        stdout, stderr = p.communicate(timeout=180)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 75, stdout + stderr
    assert "2 of 2 points not done" in " ".join(stdout.split()), stdout
    for d in (out / "points").glob("*"):
        assert not (d / ".sweep-done").exists()
        _, attrs = read_checkpoint(d)
        assert not attrs["done"]


@pytest.mark.parametrize("body, words", [
    ("self", ["base", "sweep file itself"]),
    ('[grid]\n"grains.shape" = ["squares", "disks"]\n[set]\n"output.contacts" = true\n',
     ["output.contacts", "disks"]),
    ('[grid]\n"grains.fill" = [0.2, 0.3]\n[set]\n"grains.n_grains" = 5\n', ["grains.fill", "grains.n_grains"]),
    ('seeds = [1, 2]\n[set]\n"run.from" = "no/such/run"\n', ["run.from", "not a run directory"]),
], ids=["base-is-itself", "contacts-disks", "fill-and-n", "missing-from"])
def test_every_point_is_validated_before_anything_is_written(tmp_path, body, words):
    if body == "self":
        f = tmp_path / "s.toml"
        f.write_text('base = "s.toml"\n[grid]\n"grains.fill" = [0.2, 0.3]\n')
    else:
        f = write_sweep(tmp_path, body)
    out = tmp_path / "out"
    r = run_cli("sweep", f, "-o", out, timeout=120)
    one_line_error(r, 2, "point" if body != "self" else "base", *words)
    assert not out.exists()


# ------------------------------------------------------------------ §3 --overwrite

def test_overwrite_removes_only_what_drumsim_wrote(tmp_path):
    run = straight_run(tmp_path)
    (run / "analysis" / "figures").mkdir(parents=True)
    (run / "analysis" / "summary.json").write_text("{}")
    (run / "analysis" / "figures" / "fig4_snapshot.png").write_bytes(b"png")
    (run / "analysis" / "notes.txt").write_text("my notes")
    (run / "analysis" / "figures" / "mine.png").write_bytes(b"my figure")
    (run / "checkpoints").mkdir()
    (run / "checkpoints" / "checkpoint-000000003000.h5").write_bytes(b"old")
    (run / "checkpoints" / "README").write_text("mine")
    (run / "my-script.py").write_text("print(1)")
    r = run_cli("run", TINY, "-o", run, *SHORT, "--quiet", "--overwrite")
    assert r.returncode == 0, r.stderr
    assert (run / "analysis" / "notes.txt").read_text() == "my notes"
    assert (run / "analysis" / "figures" / "mine.png").read_bytes() == b"my figure"
    assert (run / "checkpoints" / "README").read_text() == "mine"
    assert (run / "my-script.py").exists()
    assert not (run / "analysis" / "summary.json").exists()
    assert not (run / "analysis" / "figures" / "fig4_snapshot.png").exists()
    assert not (run / "checkpoints" / "checkpoint-000000003000.h5").exists()


# ------------------------------------------------------------------ §8 values and nesting

def deep(n):
    return "x = " + "[" * n + "1" + "]" * n + "\n"


@pytest.mark.parametrize("case", ["seed", "seed-file", "float-int", "deep-file", "deep-set", "deep-sweep"])
def test_huge_numbers_and_deep_nesting_are_one_line(tmp_path, case):
    run = tmp_path / "run"
    if case == "seed":
        r = run_cli("run", TINY, "-o", run, "--set", "seed=1180591620717411303424")
        one_line_error(r, 2, "seed", "<= 9223372036854775807")
    elif case == "seed-file":
        f = tmp_path / "c.toml"
        f.write_text(TINY.read_text().replace("seed = 3", "seed = 1180591620717411303424"))
        r = run_cli("run", f, "-o", run)
        one_line_error(r, 2, "seed")
    elif case == "float-int":
        r = run_cli("run", TINY, "-o", run, "--set", "drum.diameter=" + "9" * 400)
        one_line_error(r, 2, "drum.diameter", "400 digits")
    elif case == "deep-file":
        f = tmp_path / "c.toml"
        f.write_text(deep(5000))
        r = run_cli("run", f, "-o", run)
        one_line_error(r, 2, "c.toml", "deep")
    elif case == "deep-set":
        r = run_cli("run", TINY, "-o", run, "--set", "seed=" + "[" * 5000 + "]" * 5000)
        one_line_error(r, 2, "seed")
    else:
        f = tmp_path / "s.toml"
        f.write_text(f'base = "{TINY}"\n' + deep(5000))
        r = run_cli("sweep", f, "-o", tmp_path / "out")
        one_line_error(r, 2, "s.toml", "deep")
        assert not (tmp_path / "out").exists()
    assert not run.exists()


def test_a_deep_config_toml_on_resume_is_one_line(tmp_path):
    run = straight_run(tmp_path)
    (run / "config.toml").write_text(deep(5000))
    r = run_cli("run", "-o", run, "--resume", "--quiet")
    one_line_error(r, 2, "config.toml", "deep")


# ------------------------------------------------------------------ §4 crafted HDF5

def test_a_checkpoint_array_declared_huge_is_refused_before_allocation(tmp_path):
    from drumsim.errors import InputError
    from drumsim.io.checkpoint import read_checkpoint as read

    run = straight_run(tmp_path)
    with h5py.File(run / "checkpoint.h5", "r+") as f:
        del f["gear"]
        f.create_dataset("gear", shape=(10 ** 12,), dtype="f8", chunks=(1024,))   # 7.28 TiB declared
        f.create_dataset("extra", shape=(10 ** 12,), dtype="f8", chunks=(1024,))
    r = run_cli("run", "-o", run, "--resume", "--quiet")
    one_line_error(r, 2, "checkpoint.h5", "'gear'", "shape")
    with pytest.raises(InputError, match="GB"):
        read(run / "checkpoint.h5")            # the API's reader without shapes: bounded too


def test_absurd_checkpoint_positions_are_a_bad_checkpoint(tmp_path):
    run = straight_run(tmp_path)
    with h5py.File(run / "checkpoint.h5", "r+") as f:
        g = f["gear"][...]
        g[0, :, :2] *= 1e6
        f["gear"][...] = g
    r = run_cli("run", "-o", run, "--resume", "--quiet")
    one_line_error(r, 2, "checkpoint.h5", "bad checkpoint")


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    return straight_run(tmp_path_factory.mktemp("finished"))


def copy_run(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


def test_too_many_observable_rows_are_refused_before_allocation(tmp_path, finished):
    run = copy_run(finished, tmp_path / "run")
    with h5py.File(run / "trajectory.h5", "r+") as f:
        g = f["observables/omega"]
        del g["value"]
        g.create_dataset("value", shape=(10 ** 11,), dtype="f8", chunks=(4096,))
    r = run_cli("analyze", run, "--no-figures")
    one_line_error(r, 2, "omega", "rows")


def test_more_rows_than_the_schedule_can_write_are_refused(tmp_path, finished):
    """The bound follows the run's own config.toml: 4 × the samples its schedule writes, plus 10⁴."""
    run = copy_run(finished, tmp_path / "run")
    n = 200_000                                    # tiny writes about 100 samples
    with h5py.File(run / "trajectory.h5", "r+") as f:
        g = f["observables/omega"]
        for sub in ("value", "time", "step"):
            dtype = g[sub].dtype
            del g[sub]
            g.create_dataset(sub, shape=(n,), dtype=dtype)
    r = run_cli("analyze", run, "--no-figures")
    one_line_error(r, 2, "omega", "200000 rows", "schedule")


def test_a_series_shorter_than_its_clock_is_refused(tmp_path, finished):
    run = copy_run(finished, tmp_path / "run")
    with h5py.File(run / "trajectory.h5", "r+") as f:
        g = f["observables/stage"]
        v = g["value"][...]
        del g["value"]
        g.create_dataset("value", data=v[:-7])
    r = run_cli("analyze", run, "--no-figures")
    one_line_error(r, 2, "observables/stage", "one length")


@pytest.mark.parametrize("where", ["absolute", "relative"])
def test_a_virtual_dataset_over_another_file_is_refused(tmp_path, finished, where):
    run = copy_run(finished, tmp_path / "run")
    secret = tmp_path / "secret.h5"
    with h5py.File(secret, "w") as f:
        f.create_dataset("data", data=np.arange(10 ** 4, dtype="f8"))
    with h5py.File(run / "trajectory.h5", "r+") as f:
        g = f["observables/omega"]
        n = g["time"].shape[0]
        layout = h5py.VirtualLayout(shape=(n,), dtype="f8")
        layout[:] = h5py.VirtualSource(str(secret) if where == "absolute" else "../secret.h5", "data", shape=(10 ** 4,))[:n]
        del g["value"]
        g.create_virtual_dataset("value", layout)
    r = run_cli("analyze", run, "--no-figures")
    one_line_error(r, 2, "secret.h5", "outside the run directory")


@pytest.mark.parametrize("what", ["frame", "grain"])
def test_a_from_source_with_the_wrong_body_count_is_exit_2(tmp_path, finished, what):
    src = copy_run(finished, tmp_path / "src")
    with h5py.File(src / "trajectory.h5", "r+") as f:
        b = f["particles/bodies"]
        name = "position/value" if what == "frame" else "grain"
        a = b[name][...]
        del b[name]
        b.create_dataset(name, data=a[:, :-3] if what == "frame" else a[:-3])
    r = run_cli("run", TINY, "-o", tmp_path / "new", *SHORT, "--from", f"{src}:0.01", "--quiet")
    one_line_error(r, 2, "--from", "shape")
    assert not (tmp_path / "new").exists()


# ------------------------------------------------------------------ §8 the Python API

@pytest.fixture(scope="module")
def sim():
    from drumsim.simulation import Simulation

    return Simulation.from_config(TINY, overrides=dict(TINY_SCHEDULE), threads=1)


@pytest.mark.parametrize("threads, exc", [(-1, ValueError), (0, ValueError), (2000, ValueError),
                                          ("2", TypeError), (1.5, TypeError), (True, TypeError)])
def test_the_api_checks_threads(threads, exc):
    from drumsim.config import load_config
    from drumsim.simulation import Simulation

    with pytest.raises(exc, match="threads"):
        Simulation(load_config(TINY), threads=threads)


@pytest.mark.parametrize("kwargs, exc", [({"steps": 1.5}, TypeError), ({"steps": "10"}, TypeError),
                                         ({"steps": True}, TypeError), ({"steps": -1}, ValueError),
                                         ({"until": math.inf}, ValueError), ({"until": math.nan}, ValueError),
                                         ({"until": "1"}, TypeError)])
def test_the_api_checks_run_arguments(sim, kwargs, exc):
    step = sim.step
    with pytest.raises(exc):
        sim.run(**kwargs)
    assert sim.step == step


def test_set_state_takes_whole_finite_arrays_only(sim):
    before = sim.state.position
    with pytest.raises(ValueError, match="shape"):
        sim.set_state(position=[0.1, 0.2])                # one body for all: not broadcast
    with pytest.raises(ValueError, match="NaN"):
        sim.set_state(position=np.full((sim.n, 2), np.nan))
    with pytest.raises(ValueError, match="shape"):
        sim.set_state(angle=np.zeros(sim.n + 1))
    assert np.array_equal(sim.state.position, before)      # nothing changed
    sim.set_state(position=before)                         # the right shape is fine


def test_with_overrides_applies_the_fill_and_n_grains_rule():
    from drumsim.config import load_config
    from drumsim.errors import InputError

    cfg = load_config(TINY)
    with pytest.raises(InputError, match="give one of them"):
        cfg.with_overrides({"grains.fill": 0.2, "grains.n_grains": 5})
    by_n = cfg.with_overrides({"grains.n_grains": 5})
    assert by_n.to_toml() == load_config(TINY, {"grains.n_grains": 5}).to_toml()
    back = by_n.with_overrides({"grains.fill": 0.2})      # a fill replaces the n_grains
    assert back["grains.n_grains"] == 0 and back["grains.fill"] == 0.2
    assert back.to_toml() == load_config(TINY, {"grains.fill": 0.2}).to_toml()


# ------------------------------------------------------------------ §10 an upgrade keeps resume

def test_the_config_hash_of_existing_runs_is_unchanged():
    """The hash rule leaves the hashes written so far as they were: the resolved tiny and paper
    configs hash to what drumsim at c7c696a (2026-12-20, before the frictional law's keys, which
    are neutral at their defaults) wrote into its checkpoints; and without keys at a neutral value
    run_toml is the plain dump of every key but [analysis]."""
    import tomli_w

    from drumsim.config import ANALYSIS_SECTIONS, FRICTIONAL_KEYS, KEYS, load_config
    from drumsim.io.rundir import config_hash
    from drumsim.stability import resolve

    written = {"tiny.toml": "9b1fe5eda2746433", "paper.toml": "b86a878bde38f3ff"}
    # a run's config.toml holds every key's value, so a default changed since (time.dt_safety
    # 0.6 → 0.8, issue 22) does not change an existing run's hash: its file still says 0.6
    then = {"time.dt_safety": 0.6}
    for name, h in written.items():
        assert config_hash(resolve(load_config(TINY.parent / name, then)).run_toml()) == h, name
    neutral = {k for k, key in KEYS.items() if key.has_neutral}
    assert neutral == set(FRICTIONAL_KEYS) | {"contact.law"}
    cfg = load_config(TINY)
    flat = {k: v for k, v in cfg.flat().items() if k not in neutral and k.split(".")[0] not in ANALYSIS_SECTIONS}
    nested: dict = {}
    for dotted, v in flat.items():
        d = nested
        *head, last = dotted.split(".")
        for part in head:
            d = d.setdefault(part, {})
        d[last] = v
    assert cfg.run_toml() == tomli_w.dumps(nested)


def test_a_new_key_at_its_neutral_value_keeps_resume_working(tmp_path, monkeypatch, capsys):
    """A later drumsim adds a key whose default reproduces the old behaviour: a run stopped by this
    one resumes under it; the key at another value is another configuration."""
    from drumsim import config, runner
    from drumsim.config import Key, load_config

    run = stopped_run(tmp_path)
    before = load_config(TINY).run_toml()
    monkeypatch.setitem(config.KEYS, "run.new_knob", Key(0, "int", lo=0, hi=3, neutral=0, has_neutral=True))
    assert load_config(TINY).run_toml() == before
    assert load_config(TINY, {"run.new_knob": 2}).run_toml() != before
    code = runner.execute_run(None, run, resume=True, quiet=True, threads=1)
    err = capsys.readouterr().err
    assert code == 0, err
    _, attrs = read_checkpoint(run)
    assert attrs["done"]


def test_without_a_directory_lock_a_removed_lock_file_stops_the_run(tmp_path, monkeypatch):
    """Where the file system has no flock for directories (some NFS setups), the lock file alone
    guards the directory: the owner checks before every checkpoint that it is still the file it
    locked, and stops (RunFailed: exit 1, the last checkpoint kept) when it is not."""
    import errno
    import fcntl

    from drumsim.errors import RunFailed
    from drumsim.io import rundir

    real = fcntl.flock

    def no_dir_locks(fd, op):
        if os.path.isdir(f"/proc/self/fd/{fd}"):
            raise OSError(errno.ENOLCK, "No locks available")
        return real(fd, op)

    monkeypatch.setattr(rundir.fcntl, "flock", no_dir_locks)
    lock = rundir.RunLock(tmp_path).acquire()
    try:
        assert not lock.dir_locked
        lock.verify()                                   # the file is there: nothing to say
        (tmp_path / rundir.LOCK_NAME).unlink()
        with pytest.raises(RunFailed, match="removed or replaced"):
            lock.verify()
    finally:
        lock.release()


def test_the_lock_is_reentrant_for_its_thread_only(tmp_path):
    import threading

    from drumsim.errors import InputError
    from drumsim.io.rundir import RunLock

    outer = RunLock(tmp_path).acquire()
    inner = RunLock(tmp_path).acquire()                 # a sweep point's run inside the point's lock
    inner.release()
    assert (tmp_path / ".drumsim.lock").read_text().startswith(f"pid {os.getpid()}")   # still held
    seen = []

    def other():
        try:
            RunLock(tmp_path).acquire()
            seen.append("acquired")
        except InputError as exc:
            seen.append(str(exc))

    t = threading.Thread(target=other)
    t.start()
    t.join()
    assert "in use" in seen[0] and "another thread" in seen[0]
    outer.release()
    assert (tmp_path / ".drumsim.lock").read_text() == ""
    RunLock(tmp_path).acquire().release()               # free again

"""Restart equivalence, bit for bit (issue 2, item 8.9).

API: 2n steps straight = n steps + checkpoint_arrays() → restore() into a fresh Simulation + n
steps. CLI: `drumsim run` straight through against a run stopped by SIGTERM (exit 75) or kill -9
and continued with --resume: the final checkpoint arrays and every frame and observable of the
trajectories are identical, compared as raw bytes. For threads = 1 and threads = 2.
"""

import os
import signal
import subprocess
import time

import h5py
import numpy as np
import pytest

from conftest import DRUMSIM, TINY, TINY_SCHEDULE, run_cli, set_args
from drumsim.simulation import Simulation


def bits(a):
    a = np.ascontiguousarray(a)
    return a.dtype.str, a.shape, a.tobytes()


def assert_bitwise(a, b, what=""):
    a = np.asarray(a)
    b = np.asarray(b)
    assert a.dtype == b.dtype and a.shape == b.shape, what
    if a.dtype == np.float64:
        diff = a.view(np.uint64) != b.view(np.uint64)
        assert not diff.any(), f"{what}: {diff.sum()} values differ (max |Δ| {np.nanmax(np.abs(a - b))})"
    elif a.dtype.kind == "O":
        assert a.tolist() == b.tolist(), what
    else:
        assert bits(a) == bits(b), what


@pytest.mark.parametrize("threads, n, over", [
    # across settle → relax (1000) and relax → stage 0 (2000)
    (1, 1234, TINY_SCHEDULE),
    (2, 1234, TINY_SCHEDULE),
])
def test_api_checkpoint_restore_is_bitwise(threads, n, over):
    """2n steps straight = n steps, checkpoint_arrays() copied, restore() into a fresh Simulation,
    n steps; across a schedule boundary, the first contacts and several pair-list rebuilds."""
    a = Simulation.from_config(TINY, overrides=over, threads=threads)
    a.run(2 * n)
    b = Simulation.from_config(TINY, overrides=over, threads=threads)
    b.run(n)
    saved = {k: np.array(v, copy=True) for k, v in b.checkpoint_arrays().items()}
    b.run(7)                                   # the saved copy must not alias the live state
    c = Simulation.from_config(TINY, overrides=over, threads=threads)
    c.restore(saved, n)
    assert c.step == n and c.time == pytest.approx(n * c.dt)
    c.run(n)
    assert a.step == c.step == 2 * n
    assert a.nb.nl_int[2] > 3                  # the list was rebuilt on the way
    for k, v in a.checkpoint_arrays().items():
        assert_bitwise(v, c.checkpoint_arrays()[k], k)
    va, ra = a.measure()
    vc, rc = c.measure()
    assert ra == rc
    for k in va:
        assert_bitwise(va[k], vc[k], k)
    assert va["n_contacts"] > 0


def test_api_restore_rejects_a_foreign_checkpoint():
    from drumsim.errors import InputError

    a = Simulation.from_config(TINY, threads=1)
    other = Simulation.from_config(TINY, overrides={"grains.fill": 0.2}, threads=1)
    with pytest.raises(InputError):
        other.restore({k: np.array(v) for k, v in a.checkpoint_arrays().items()}, 0)


# ------------------------------------------------------------------------------------------ CLI
# tiny: settle 1000 + relax 1000 + 3 stages; checkpoints every 1000 steps. The parallel build is
# slower per step for so few bodies, so it runs a shorter schedule.
# The one-thread runs also keep their last 3 checkpoints (output.keep_checkpoints): those must match too.
SCHEDULE = {1: (set_args({**TINY_SCHEDULE, "schedule.stage_time": 0.16, "output.keep_checkpoints": 3}), 26000, 4000),
            2: (set_args({**TINY_SCHEDULE, "schedule.stage_time": 0.04}), 8000, 3000)}


def read_checkpoint(run):
    with h5py.File(run / "checkpoint.h5", "r") as f:
        return {k: f[k][...] for k in f.keys()}, dict(f.attrs)


def checkpoint_step(run):
    try:
        with h5py.File(run / "checkpoint.h5", "r") as f:
            return int(f.attrs["step"])
    except (OSError, KeyError):
        return -1


def datasets(path):
    """Every dataset by every path (hard links shared between groups, such as the step and time
    of the frame fields, are visited under each name), /h5md excepted."""
    out = {}

    def walk(g, prefix):
        for k in g.keys():
            obj = g[k]
            name = f"{prefix}{k}"
            if isinstance(obj, h5py.Group):
                walk(obj, name + "/")
            elif not name.startswith("h5md"):
                out[name] = obj[...]

    with h5py.File(path, "r") as f:
        walk(f, "")
    return out


def straight(tmp_path, threads):
    run = tmp_path / f"straight{threads}"
    r = run_cli("run", TINY, "-o", run, *SCHEDULE[threads][0], "--quiet", "--threads", threads)
    assert r.returncode == 0, r.stderr
    return run


def interrupted(tmp_path, threads, sig, min_step=None):
    run = tmp_path / f"stopped{threads}-{sig}"
    setting, total, first = SCHEDULE[threads]
    min_step = min_step or first
    env = dict(os.environ, NUMBA_NUM_THREADS="2")
    p = subprocess.Popen([DRUMSIM, "run", str(TINY), "-o", str(run), *setting, "--quiet",
                          "--threads", str(threads)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    t0 = time.time()
    while checkpoint_step(run) < min_step:
        assert p.poll() is None, f"run ended before it could be interrupted: {p.communicate()}"
        assert time.time() - t0 < 120
        time.sleep(0.01)
    p.send_signal(sig)
    out, err = p.communicate(timeout=120)
    stopped_at = checkpoint_step(run)
    if sig == signal.SIGKILL:
        assert p.returncode == -signal.SIGKILL
    else:
        assert p.returncode == 75, err
        assert len(err.strip().splitlines()) == 1 and "resume" in err
    _, attrs = read_checkpoint(run)
    assert not attrs["done"] and 0 < stopped_at < total
    r = run_cli("run", "-o", run, "--resume", "--quiet", "--threads", threads)
    assert r.returncode == 0, r.stderr
    return run, stopped_at


def compare_runs(a, b, total):
    ca, aa = read_checkpoint(a)
    cb, ab = read_checkpoint(b)
    assert aa["done"] and ab["done"] and aa["step"] == ab["step"] == total
    assert aa["parallel"] == ab["parallel"]
    assert set(ca) == set(cb) >= {"gear", "clock", "nl_ref", "nl_int"}
    for k in ca:
        assert_bitwise(ca[k], cb[k], f"checkpoint {k}")
    da = datasets(a / "trajectory.h5")
    db = datasets(b / "trajectory.h5")
    assert set(da) == set(db)
    assert any(k.startswith("particles/bodies/position") for k in da)
    assert any(k.startswith("observables/kinetic_energy") for k in da)
    for k in da:
        assert_bitwise(da[k], db[k], k)
    n_frames = da["particles/bodies/position/value"].shape[0]
    steps = da["particles/bodies/position/step"]
    assert np.all(np.diff(steps) > 0) and steps[-1] == total and n_frames == len(steps)
    assert (a / "config.toml").read_bytes() == (b / "config.toml").read_bytes()
    from drumsim.io.checkpoint import kept_checkpoints

    ka, kb = kept_checkpoints(a), kept_checkpoints(b)
    assert [s for s, _ in ka] == [s for s, _ in kb]
    for (_, pa), (_, pb) in zip(ka, kb):
        with h5py.File(pa, "r") as fa, h5py.File(pb, "r") as fb:
            for k in fa.keys():
                assert_bitwise(fa[k][...], fb[k][...], f"kept {os.path.basename(pa)} {k}")


def assert_resume_recorded(run, stopped, killed):
    """run.json keeps the provenance of both invocations, log.txt both logs with a resume marker,
    and the trajectory's /h5md/provenance carries the same record."""
    import json

    rec = json.loads((run / "run.json").read_text())
    assert [s["kind"] for s in rec["segments"]] == ["start", "resume"]
    first, second = rec["segments"]
    assert second["start_step"] == stopped and second["exit"] == 0 and second["end_step"] > stopped
    assert ("exit" not in first) if killed else (first["exit"] == 75 and first["end_step"] == stopped)
    assert first["pid"] != second["pid"]
    log = (run / "log.txt").read_text()
    assert log.count(" started ====") == 1 and log.count(" resumed ") == 1
    assert log.index(" started ====") < log.index(" resumed ")
    assert ("interrupted: SIGTERM" in log) != killed
    with h5py.File(run / "trajectory.h5", "r") as f:
        assert json.loads(f["h5md/provenance"].attrs["json"]) == {**rec, "segments": [
            first, {k: v for k, v in second.items() if k not in ("end_utc", "end_step", "end_time", "exit")}]}


@pytest.mark.parametrize("threads", [1, 2])
def test_cli_sigterm_and_resume_is_bitwise(tmp_path, threads):
    a = straight(tmp_path, threads)
    b, stopped = interrupted(tmp_path, threads, signal.SIGTERM)
    compare_runs(a, b, SCHEDULE[threads][1])
    assert_resume_recorded(b, stopped, killed=False)


def test_cli_kill9_and_resume_is_bitwise(tmp_path):
    """kill -9 gives no chance to write anything: the run continues from the last periodic
    checkpoint, and segments written after it are dropped."""
    a = straight(tmp_path, 1)
    b, stopped = interrupted(tmp_path, 1, signal.SIGKILL, min_step=6000)
    assert stopped % 1000 == 0
    compare_runs(a, b, SCHEDULE[1][1])
    assert_resume_recorded(b, stopped, killed=True)


# ------------------------------------------------------------------------------------------ API
def test_from_run_inspects_and_continues_a_run(tmp_path):
    """Simulation.from_run(RUN) holds the run's last state bit for bit and continues as the same
    simulation run straight through would; past the end of the schedule Ω holds the last stage's
    value and the drum keeps turning at it."""
    import math

    from drumsim.runner import execute_run

    run = tmp_path / "run"
    assert execute_run(TINY, run, dict(TINY_SCHEDULE), quiet=True, threads=1) == 0
    sim = Simulation.from_run(run)
    total = sim.total_steps
    assert sim.step == total == 5000 and sim.threads == 1 and not sim.parallel
    with h5py.File(run / "trajectory.h5", "r") as f:
        last = f["particles/bodies/position/value"][-1]
        assert int(f["particles/bodies/position/step"][-1]) == total
    assert_bitwise(sim.state.position, last, "position")
    straight = Simulation.from_config(TINY, overrides=TINY_SCHEDULE, threads=1)
    straight.run(until=total * straight.dt)
    assert straight.step == total
    for k, v in straight.checkpoint_arrays().items():
        assert_bitwise(sim.checkpoint_arrays()[k], v, k)
    last_omega = sim.schedule[-1].omega
    angle = sim.drum_angle
    sim.run(steps=500)
    straight.run(steps=500)
    assert sim.step == total + 500
    assert_bitwise(sim.gear, straight.gear, "gear past the end")
    assert sim.omega == last_omega == 0.5
    assert math.isclose(sim.drum_angle - angle, last_omega * 500 * sim.dt, rel_tol=1e-9)
    assert sim.measure()[0]["stage"] == sim.schedule[-1].stage


def test_run_refuses_what_it_cannot_do():
    sim = Simulation.from_config(TINY, overrides=TINY_SCHEDULE, threads=1)
    sim.run(steps=10)
    for kwargs, words in (({}, "exactly one"), ({"steps": 1, "until": 1.0}, "exactly one"),
                          ({"steps": -1}, ">= 0"), ({"until": 0.0}, "already at t")):
        with pytest.raises(ValueError, match=words):
            sim.run(**kwargs)
    assert sim.step == 10
    sim.run(until=sim.time)      # now is allowed: nothing to do
    assert sim.step == 10


def test_the_api_is_documented_with_units():
    import inspect
    import pydoc

    import drumsim

    assert "Simulation" in dir(drumsim)
    cls = drumsim.Simulation
    public = [n for n in vars(cls) if not n.startswith("_")]
    assert {"from_config", "from_run", "run", "state", "bodies", "forces", "start_from"} <= set(public)
    missing = [n for n in public if not inspect.getdoc(getattr(cls, n))]
    assert missing == []
    units = {"time": " s", "drum_angle": "rad", "omega": "1/s", "state": "cm/s", "bodies": "g·cm²",
             "forces": "dyn", "run": "(s", "set_state": "rad/s", "speed_limit": "cm/s", "start_from": "cm"}
    for name, unit in units.items():
        assert unit in inspect.getdoc(getattr(cls, name)), name
    text = pydoc.render_doc(cls, renderer=pydoc.plaintext)
    assert "holds the last stage" in text and "from_run" in text and "until" in text

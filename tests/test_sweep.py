"""Sweeps: expansion and ids, validation, execution logic (skip, resume, failures), the local process
pool, a real Dask cluster on loopback, aggregation and figures, the Make fragment, and (once the engine
lands) the smoke sweep on the real engine."""

from __future__ import annotations

import csv
import hashlib
import importlib.util
import io
import json
import math
import os
import re
import shutil
import subprocess
import sys
import textwrap
import time
import types
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if importlib.util.find_spec("drumsim.sweep") is None:  # not installed: use the checkout
    sys.path.insert(0, str(ROOT))

from rich.console import Console  # noqa: E402

from drumsim import sweep as sw  # noqa: E402
from drumsim.errors import InputError  # noqa: E402


def engine_available() -> bool:
    try:
        return importlib.util.find_spec("drumsim.runner") is not None
    except (ImportError, ValueError):
        return False


def write_sweep(tmp_path: Path, body: str, name: str = "sw.toml") -> Path:
    base = tmp_path / "base.toml"
    if not base.exists():
        base.write_text("seed = 1\n")
    p = tmp_path / name
    p.write_text(textwrap.dedent(body))
    return p


def quiet_console() -> tuple[Console, io.StringIO]:
    buf = io.StringIO()
    return Console(file=buf, width=200, force_terminal=False, color_system=None), buf


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


# --------------------------------------------------------------------------------------------------
# Module-level point functions (picklable: process pool and Dask)
# --------------------------------------------------------------------------------------------------


def fake_summary(overrides: dict) -> dict:
    fill = float(overrides.get("grains.fill", 0.5))
    seed = int(overrides.get("seed", 0))
    return {"theta_c_deg": 20.0 + 10 * fill + seed, "theta_c_err_deg": 0.5, "omega_cr_up": 0.6 + 0.01 * seed,
            "omega_cr_down": 0.4, "stages": [{"branch": "up", "omega": 0.1}]}


def file_point_fn(base_config, run_dir, overrides, threads, resume=False, quiet=True):
    """Writes what it was given, sleeps a little, returns a summary derived from the overrides."""
    import numba  # noqa: F401  imported here, in the worker, after the initializer set the env

    d = Path(run_dir)
    t0 = time.time()
    time.sleep(0.8)
    (d / "ran.json").write_text(json.dumps({
        "pid": os.getpid(), "threads": threads, "resume": resume, "quiet": quiet,
        "env": os.environ.get("NUMBA_NUM_THREADS"),
        "numba_threads": numba.config.NUMBA_NUM_THREADS,
        "t0": t0, "t1": time.time(), "overrides": overrides, "base": base_config,
    }))
    return fake_summary(overrides)


def dask_point_fn(base_config, run_dir, overrides, threads, resume=False, quiet=True):
    d = Path(run_dir)
    (d / "ran.json").write_text(json.dumps({"pid": os.getpid(), "threads": threads, "overrides": overrides}))
    if overrides.get("grains.fill") == 0.4 and overrides.get("seed") == 2:
        raise RuntimeError("boom on the worker")
    return fake_summary(overrides)


class Recorder:
    """An in-process point function (jobs=1) that counts calls and can fail chosen points."""

    def __init__(self, fail=(), code=None, interrupt=()):
        self.calls: list[dict] = []
        self.fail = set(fail)
        self.code = code
        self.interrupt = set(interrupt)

    def __call__(self, base_config, run_dir, overrides, threads, resume=False, quiet=True):
        key = (overrides.get("grains.fill"), overrides.get("seed"))
        self.calls.append({"key": key, "resume": resume, "run_dir": run_dir, "threads": threads,
                           "quiet": quiet, "base": base_config})
        if key in self.interrupt:
            raise sw.PointFailed(75)
        if key in self.fail:
            if self.code is not None:
                raise sw.PointFailed(self.code)
            raise ValueError(f"bad point {key}")
        return fake_summary(overrides)


GRID_SWEEP = """\
    base = "base.toml"
    seeds = [1, 2]
    [grid]
    "grains.fill" = [0.3, 0.4]
    [set]
    "schedule.stage_rotations" = 0.25
    [plot]
    key = ["theta_c_deg", "omega_cr_up"]
    x = "grains.fill"
"""


# --------------------------------------------------------------------------------------------------
# Expansion and ids
# --------------------------------------------------------------------------------------------------


def test_expand_counts_and_overrides(tmp_path):
    p = write_sweep(tmp_path, """\
        base = "base.toml"
        seeds = [1, 2, 3]
        [grid]
        "grains.fill" = [0.3, 0.4]
        "grains.size_max" = [0.15, 0.2, 0.25]
        [zip]
        "schedule.omega_min" = [0.1, 0.2]
        "schedule.omega_max" = [1.3, 1.0]
        [set]
        "time.dt" = 1e-5
    """)
    s = sw.load_sweep(p)
    assert s.base == str((tmp_path / "base.toml").resolve())
    assert s.name == "sw"
    pts = sw.expand(s)
    assert len(pts) == 2 * 3 * 2 * 3
    assert len({q.id for q in pts}) == len(pts)
    q = pts[0]
    assert q.overrides == {"time.dt": 1e-5, "grains.fill": 0.3, "grains.size_max": 0.15,
                           "schedule.omega_min": 0.1, "schedule.omega_max": 1.3, "seed": 1}
    assert q.params == {"grains.fill": 0.3, "grains.size_max": 0.15, "schedule.omega_min": 0.1,
                        "schedule.omega_max": 1.3}
    assert q.seed == 1
    # zip advances together: never omega_min=0.1 with omega_max=1.0
    pairs = {(x.overrides["schedule.omega_min"], x.overrides["schedule.omega_max"]) for x in pts}
    assert pairs == {(0.1, 1.3), (0.2, 1.0)}
    # every combination exactly once
    combos = {tuple(sorted(x.overrides.items())) for x in pts}
    assert len(combos) == len(pts)
    assert {x.seed for x in pts} == {1, 2, 3}


def test_expand_without_seeds_and_without_grid(tmp_path):
    s = sw.load_sweep(write_sweep(tmp_path, 'base = "base.toml"\nseeds = [4, 5]\n'))
    pts = sw.expand(s)
    assert [q.overrides for q in pts] == [{"seed": 4}, {"seed": 5}]
    assert pts[0].id.startswith("seed=4-")
    assert s.plot.x == "seed"
    s2 = sw.load_sweep(write_sweep(tmp_path, 'base = "base.toml"\n[grid]\n"grains.fill" = [0.3]\n', "b.toml"))
    pts2 = sw.expand(s2)
    assert len(pts2) == 1 and "seed" not in pts2[0].overrides and pts2[0].seed is None


def test_id_format_and_hash(tmp_path):
    s = sw.load_sweep(write_sweep(tmp_path, GRID_SWEEP))
    pts = sw.expand(s)
    q = next(x for x in pts if x.overrides["grains.fill"] == 0.3 and x.seed == 1)
    canon = json.dumps(q.overrides, sort_keys=True, separators=(",", ":"))
    digest = hashlib.sha256(canon.encode()).hexdigest()[:6]
    assert q.id == f"fill=0.3_seed=1-{digest}"
    for x in pts:  # safe as a path component and a Make target
        assert re.fullmatch(r"[A-Za-z0-9._+=-]+", x.id), x.id


def test_ids_stable_under_key_reordering(tmp_path):
    a = write_sweep(tmp_path, """\
        base = "base.toml"
        seeds = [1, 2]
        [grid]
        "grains.fill" = [0.3, 0.4]
        "drum.wall_elements" = [40, 56]
        [set]
        "schedule.stage_rotations" = 0.25
        "time.dt" = 2e-5
    """, "a.toml")
    b = write_sweep(tmp_path, """\
        [set]
        "time.dt" = 2e-5
        "schedule.stage_rotations" = 0.25
        [grid]
        drum.wall_elements = [56, 40]
        grains.fill = [0.4, 0.3]
    """, "b.toml")
    b.write_text('seeds = [2, 1]\nbase = "base.toml"\n' + b.read_text())
    pa = {json.dumps(q.overrides, sort_keys=True): q.id for q in sw.expand(sw.load_sweep(a))}
    pb = {json.dumps(q.overrides, sort_keys=True): q.id for q in sw.expand(sw.load_sweep(b))}
    assert pa == pb
    assert len(set(pa.values())) == 8
    # a different fixed override is a different point: every id changes
    c = write_sweep(tmp_path, a.read_text().replace("0.25", "0.5"), "c.toml")
    ids_c = {q.id for q in sw.expand(sw.load_sweep(c))}
    assert not ids_c & set(pa.values())
    # the readable part is the same, only the hash differs
    assert {i.rsplit("-", 1)[0] for i in ids_c} == {i.rsplit("-", 1)[0] for i in pa.values()}


def test_ambiguous_short_names_use_full_key(tmp_path):
    s = sw.load_sweep(write_sweep(tmp_path, """\
        base = "base.toml"
        [grid]
        "contact.Y" = [1e7]
        "disks.Y" = [2e7]
        "grains.fill" = [0.5]
    """))
    (q,) = sw.expand(s)
    assert q.id.startswith("contact.Y=1e+07_disks.Y=2e+07_fill=0.5-"), q.id


BAD_SWEEPS = [
    ('base = "base.toml"\nbogus = 1\n', "bogus"),
    ('seeds = [1]\n', "base"),
    ('base = "missing.toml"\n', "base"),
    ('base = "base.toml"\n[grid]\n"grains.fill" = 0.3\n', "grid.grains.fill"),
    ('base = "base.toml"\n[grid]\n"grains.fill" = []\n', "grid.grains.fill"),
    ('base = "base.toml"\n[grid]\n"grains.fill" = [0.3, 0.3]\n', "grid.grains.fill"),
    ('base = "base.toml"\n[zip]\n"grains.fill" = [0.1, 0.2]\n"beams.gamma" = [1.0]\n', "zip.beams.gamma"),
    ('base = "base.toml"\n[grid]\n"grains.fill" = [0.1]\n[zip]\n"grains.fill" = [0.1]\n', "grid.grains.fill"),
    ('base = "base.toml"\n[grid]\n"grains.fill" = [0.1]\n[set]\n"grains.fill" = 0.2\n', "set.grains.fill"),
    ('base = "base.toml"\nseeds = [1, 2.5]\n', "seeds"),
    ('base = "base.toml"\nseeds = [1, true]\n', "seeds"),
    ('base = "base.toml"\nseeds = "1"\n', "seeds"),
    ('base = "base.toml"\nseeds = []\n', "seeds"),
    ('base = "base.toml"\nseeds = [1, 1]\n', "seeds"),
    ('base = "base.toml"\n[grid]\nseed = [1, 2]\n', "grid.seed"),
    ('base = "base.toml"\n[grid]\n"bad key" = [1]\n', "grid.bad key"),
    ('base = "base.toml"\n[set]\n"a.t" = 1979-05-27\n', "set.a.t"),
    ('base = "base.toml"\n[plot]\nkey = 3\n', "plot.key"),
    ('base = "base.toml"\n[plot]\ny = "a"\n', "plot.y"),
    ('base = "base.toml"\n[grid]\n"grains.fill" = [0.1]\n[plot]\nx = "beams.E"\n', "plot.x"),
    ('base = "base.toml"\nname = "a/b"\n', "name"),
    ('base = "base.toml"\n[grid\n', "invalid TOML"),
]


@pytest.mark.parametrize("body,key", BAD_SWEEPS)
def test_validation_errors_are_one_line_input_errors(tmp_path, body, key):
    p = write_sweep(tmp_path, body)
    with pytest.raises(InputError) as ei:
        sw.expand(sw.load_sweep(p))
    msg = str(ei.value)
    assert "\n" not in msg
    assert key in msg, msg
    assert msg.startswith("sw.toml: ") or "sweep file" in msg


def test_missing_sweep_file_is_input_error(tmp_path):
    with pytest.raises(InputError, match="not found"):
        sw.load_sweep(tmp_path / "nope.toml")


# --------------------------------------------------------------------------------------------------
# Execution logic (in-process, injected point function)
# --------------------------------------------------------------------------------------------------


def test_failing_point_is_reported_and_others_complete(tmp_path):
    p = write_sweep(tmp_path, GRID_SWEEP)
    out = tmp_path / "out"
    rec = Recorder(fail={(0.4, 1)})
    con, buf = quiet_console()
    rc = sw.run_sweep(p, out, console=con, point_fn=rec)
    assert rc == 1
    assert len(rec.calls) == 4
    assert all(c["resume"] is False for c in rec.calls)
    assert all(c["base"] == str((tmp_path / "base.toml").resolve()) for c in rec.calls)
    text = buf.getvalue()
    assert "failed" in text and "bad point (0.4, 1)" in text
    rows = {(r["grains.fill"], r["seed"]): r for r in read_csv(out / "summary.csv")}
    assert rows[("0.4", "1")]["status"] == "failed"
    assert "ValueError" in rows[("0.4", "1")]["error"]
    assert [rows[k]["status"] for k in [("0.3", "1"), ("0.3", "2"), ("0.4", "2")]] == ["done"] * 3
    pts = {(q.overrides["grains.fill"], q.seed): q for q in sw.expand(sw.load_sweep(p))}
    bad = out / "points" / pts[(0.4, 1)].id
    assert not (bad / sw.DONE_MARKER).exists()
    assert "ValueError" in (bad / sw.ERROR_LOG).read_text()
    assert json.loads((bad / sw.STATUS_FILE).read_text())["status"] == "failed"
    good = out / "points" / pts[(0.3, 1)].id
    done = json.loads((good / sw.DONE_MARKER).read_text())
    assert done["summary"]["theta_c_deg"] == pytest.approx(20 + 3 + 1)
    sj = json.loads((out / "sweep.json").read_text())
    assert [q["id"] for q in sj["points"]] == [q.id for q in sw.expand(sw.load_sweep(p))]


def test_rerun_skips_done_points_and_retries_failed_afresh(tmp_path):
    p = write_sweep(tmp_path, GRID_SWEEP)
    out = tmp_path / "out"
    con, _ = quiet_console()
    first = Recorder(fail={(0.4, 1)}, code=1)
    assert sw.run_sweep(p, out, console=con, point_fn=first) == 1
    pts = {(q.overrides["grains.fill"], q.seed): q for q in sw.expand(sw.load_sweep(p))}
    bad = out / "points" / pts[(0.4, 1)].id
    (bad / "checkpoint.h5").write_text("a checkpoint written by the failed run")
    assert sw.point_state(bad) == "failed"

    second = Recorder()
    con, buf = quiet_console()
    assert sw.run_sweep(p, out, console=con, point_fn=second) == 0
    assert [c["key"] for c in second.calls] == [(0.4, 1)]
    assert second.calls[0]["resume"] is False  # a failed run is restarted, not resumed
    assert not (bad / "checkpoint.h5").exists()
    assert "3 done (skipped)" in buf.getvalue()

    third = Recorder()
    assert sw.run_sweep(p, out, console=quiet_console()[0], point_fn=third) == 0
    assert third.calls == []
    assert {r["status"] for r in read_csv(out / "summary.csv")} == {"done"}


def test_interrupted_point_is_resumed(tmp_path):
    p = write_sweep(tmp_path, GRID_SWEEP)
    out = tmp_path / "out"
    pts = {(q.overrides["grains.fill"], q.seed): q for q in sw.expand(sw.load_sweep(p))}
    d = out / "points" / pts[(0.3, 2)].id
    d.mkdir(parents=True)
    (d / "checkpoint.h5").write_text("x")
    (d / "trajectory.h5").write_text("x")
    # a killed worker leaves "running"; that is an interruption too
    (d / sw.STATUS_FILE).write_text(json.dumps({"status": "running"}))
    assert sw.point_state(d) == "interrupted"
    rec = Recorder()
    assert sw.run_sweep(p, out, console=quiet_console()[0], point_fn=rec) == 0
    resumed = {c["key"]: c["resume"] for c in rec.calls}
    assert resumed == {(0.3, 1): False, (0.3, 2): True, (0.4, 1): False, (0.4, 2): False}
    assert (d / "trajectory.h5").exists()  # resumed in place, nothing cleared


def test_stale_point_dir_is_cleared(tmp_path):
    p = write_sweep(tmp_path, GRID_SWEEP)
    out = tmp_path / "out"
    q = sw.expand(sw.load_sweep(p))[0]
    d = out / "points" / q.id
    d.mkdir(parents=True)
    (d / "trajectory.h5").write_text("half a run, no checkpoint")
    assert sw.point_state(d) == "stale"
    rec = Recorder()
    assert sw.run_sweep(p, out, point=q.id, console=quiet_console()[0], point_fn=rec) == 0
    assert rec.calls[0]["resume"] is False
    assert not (d / "trajectory.h5").exists()


def test_interrupted_point_stops_the_sweep(tmp_path):
    p = write_sweep(tmp_path, GRID_SWEEP)
    out = tmp_path / "out"
    rec = Recorder(interrupt={(0.3, 2)})
    assert sw.run_sweep(p, out, console=quiet_console()[0], point_fn=rec) == 75
    assert [c["key"] for c in rec.calls] == [(0.3, 1), (0.3, 2)]  # nothing new started after it
    statuses = [r["status"] for r in read_csv(out / "summary.csv")]
    assert statuses == ["done", "interrupted", "pending", "pending"]


def test_exit_code_of_a_point_in_point_mode(tmp_path):
    p = write_sweep(tmp_path, GRID_SWEEP)
    out = tmp_path / "out"
    pts = sw.expand(sw.load_sweep(p))
    q = next(x for x in pts if x.overrides["grains.fill"] == 0.4 and x.seed == 1)
    rec = Recorder(fail={(0.4, 1)}, code=2)
    assert sw.run_sweep(p, out, point=q.id, console=quiet_console()[0], point_fn=rec) == 2
    assert len(rec.calls) == 1
    assert rec.calls[0]["threads"] is None  # point mode: the engine's default (NUMBA_NUM_THREADS)
    assert not (out / "summary.csv").exists()  # no aggregation in point mode
    ok = Recorder()
    assert sw.run_sweep(p, out, point="0", console=quiet_console()[0], point_fn=ok) == 0
    assert ok.calls[0]["key"] == (0.3, 1)
    assert sw.run_sweep(p, out, point="0", console=quiet_console()[0], point_fn=ok) == 0
    assert len(ok.calls) == 1  # done: skipped
    with pytest.raises(InputError, match="--point"):
        sw.run_sweep(p, out, point="nope-123456", console=quiet_console()[0], point_fn=ok)


def test_list_only_prints_ids_and_writes_nothing(tmp_path, capsys):
    p = write_sweep(tmp_path, GRID_SWEEP)
    out = tmp_path / "out"
    assert sw.run_sweep(p, out, list_only=True, point_fn=Recorder()) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines == [q.id for q in sw.expand(sw.load_sweep(p))]
    assert not out.exists()


def test_bad_options(tmp_path, monkeypatch):
    p = write_sweep(tmp_path, GRID_SWEEP)
    with pytest.raises(InputError, match="-j"):
        sw.run_sweep(p, tmp_path / "o", jobs=0, point_fn=Recorder())
    monkeypatch.setitem(sys.modules, "distributed", None)  # Dask not installed
    with pytest.raises(InputError, match="dask"):
        sw.run_sweep(p, tmp_path / "o", scheduler="tcp://127.0.0.1:1", console=quiet_console()[0],
                     point_fn=Recorder())


def test_aggregate_only_runs_nothing(tmp_path):
    p = write_sweep(tmp_path, GRID_SWEEP)
    out = tmp_path / "out"
    q = sw.expand(sw.load_sweep(p))[0]
    assert sw.run_sweep(p, out, point=q.id, console=quiet_console()[0], point_fn=Recorder()) == 0
    rec = Recorder()
    assert sw.run_sweep(p, out, aggregate_only=True, console=quiet_console()[0], point_fn=rec) == 75
    assert rec.calls == []
    assert [r["status"] for r in read_csv(out / "summary.csv")] == ["done", "pending", "pending", "pending"]


def test_default_out_dir_uses_the_sweep_name(tmp_path, monkeypatch):
    p = write_sweep(tmp_path, 'name = "mine"\n' + textwrap.dedent(GRID_SWEEP))
    monkeypatch.chdir(tmp_path)
    assert sw.run_sweep(p, console=quiet_console()[0], point_fn=Recorder()) == 0
    assert (tmp_path / "results" / "sweeps" / "mine" / "summary.csv").exists()


# --------------------------------------------------------------------------------------------------
# The real point function, with stand-ins for the engine and the analysis
# --------------------------------------------------------------------------------------------------


def test_run_point_calls_execute_run_and_analyze_run(tmp_path, monkeypatch):
    calls = {"run": [], "analyze": 0}
    codes = [75, 0, 0]
    fail_analysis = [True]

    def execute_run(config_path, run_dir, overrides, resume=False, quiet=False, threads=None):
        calls["run"].append({"config": config_path, "resume": resume, "threads": threads, "quiet": quiet,
                             "overrides": overrides})
        code = codes.pop(0)
        Path(run_dir, "checkpoint.h5").write_text("ck")
        return code

    def analyze_run(run_dir, figures=True, movie=None, console=None):
        calls["analyze"] += 1
        if fail_analysis[0]:
            raise RuntimeError("analysis broke")
        s = {"theta_c_deg": 22.3, "omega_cr_up": 0.6, "omega_cr_down": 0.5, "stages": []}
        Path(run_dir, "analysis").mkdir(exist_ok=True)
        Path(run_dir, "analysis", "summary.json").write_text(json.dumps(s))
        return s

    monkeypatch.delenv("NUMBA_NUM_THREADS", raising=False)
    monkeypatch.setitem(sys.modules, "drumsim.runner", types.SimpleNamespace(execute_run=execute_run))
    monkeypatch.setitem(sys.modules, "drumsim.analysis", types.SimpleNamespace(analyze_run=analyze_run))
    p = write_sweep(tmp_path, 'base = "base.toml"\nseeds = [7]\n[grid]\n"grains.fill" = [0.3]\n')
    out = tmp_path / "out"
    con = quiet_console()[0]
    assert sw.run_sweep(p, out, jobs=1, console=con) == 75  # the engine was interrupted
    assert calls["run"][0]["resume"] is False
    assert calls["run"][0]["threads"] == sw._cpu_count()
    assert calls["run"][0]["overrides"] == {"grains.fill": 0.3, "seed": 7}
    assert calls["run"][0]["config"] == str((tmp_path / "base.toml").resolve())
    monkeypatch.setenv("NUMBA_NUM_THREADS", "1")  # in this process: never more than numba allows
    assert sw.run_sweep(p, out, console=con) == 1  # resumed, run done, analysis failed
    assert calls["run"][1]["threads"] == 1
    assert calls["run"][1]["resume"] is True
    assert calls["analyze"] == 1
    fail_analysis[0] = False
    assert sw.run_sweep(p, out, console=con) == 0  # only the analysis is redone
    assert len(calls["run"]) == 2 and calls["analyze"] == 2
    (row,) = read_csv(out / "summary.csv")
    assert row["status"] == "done" and float(row["theta_c_deg"]) == 22.3
    assert float(row["hysteresis"]) == pytest.approx(0.1)  # derived when the summary lacks it


# --------------------------------------------------------------------------------------------------
# Local process pool
# --------------------------------------------------------------------------------------------------


def test_process_pool_sets_numba_threads_before_import(tmp_path):
    p = write_sweep(tmp_path, 'base = "base.toml"\nseeds = [1, 2]\n[grid]\n"grains.fill" = [0.3, 0.4]\n')
    out = tmp_path / "out"
    env_before = os.environ.get("NUMBA_NUM_THREADS")
    rc = sw.run_sweep(p, out, jobs=2, console=quiet_console()[0], point_fn=file_point_fn)
    assert os.environ.get("NUMBA_NUM_THREADS") == env_before  # the parent's environment is restored
    assert rc == 0
    want = max(1, sw._cpu_count() // 2)
    ran = [json.loads(f.read_text()) for f in sorted(out.glob("points/*/ran.json"))]
    assert len(ran) == 4
    for r in ran:
        assert r["threads"] == want
        assert r["env"] == str(want)
        assert r["numba_threads"] == want  # numba saw the env var at its import
        assert r["quiet"] is True
    assert len({r["pid"] for r in ran}) == 2 and os.getpid() not in {r["pid"] for r in ran}
    # two at a time: the second point started before the first one finished
    a, b = sorted(ran, key=lambda r: r["t0"])[:2]
    assert b["t0"] < a["t1"]
    assert {r["status"] for r in read_csv(out / "summary.csv")} == {"done"}


# --------------------------------------------------------------------------------------------------
# A real Dask cluster on loopback
# --------------------------------------------------------------------------------------------------


def test_dask_cluster_on_loopback(tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    monkeypatch.delenv("NUMBA_NUM_THREADS", raising=False)  # the workers inherit this environment
    p = write_sweep(tmp_path, 'base = "base.toml"\nseeds = [1, 2]\n[grid]\n"grains.fill" = [0.3, 0.4]\n')
    out = tmp_path / "out"
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        addr = cluster.scheduler_address
        assert addr.startswith("tcp://127.0.0.1:")
        con, buf = quiet_console()
        rc = sw.run_sweep(p, out, scheduler=addr, console=con, point_fn=dask_point_fn)
    assert rc == 1
    assert "boom on the worker" in buf.getvalue()
    ran = [json.loads(f.read_text()) for f in out.glob("points/*/ran.json")]
    assert len(ran) == 4
    assert os.getpid() not in {r["pid"] for r in ran}
    assert {r["threads"] for r in ran} == {max(1, sw._cpu_count() // 2)}  # cores per task slot
    rows = {(r["grains.fill"], r["seed"]): r for r in read_csv(out / "summary.csv")}
    assert rows[("0.4", "2")]["status"] == "failed" and "boom" in rows[("0.4", "2")]["error"]
    for k in [("0.3", "1"), ("0.3", "2"), ("0.4", "1")]:
        assert rows[k]["status"] == "done"
        fill, seed = float(k[0]), int(k[1])
        assert float(rows[k]["theta_c_deg"]) == pytest.approx(20 + 10 * fill + seed)
    assert len(list(out.glob("points/*/.sweep-done"))) == 3


# --------------------------------------------------------------------------------------------------
# Aggregation and figures
# --------------------------------------------------------------------------------------------------


def test_mean_std():
    m, s, n = sw.mean_std([1.0, 2.0, 3.0, None, float("nan"), "x", True, float("inf")])
    assert (m, n) == (2.0, 3) and s == pytest.approx(1.0)
    m, s, n = sw.mean_std([0.6, 0.62, 0.58, 0.61])
    assert m == pytest.approx(0.6025)
    assert s == pytest.approx(math.sqrt(sum((x - 0.6025) ** 2 for x in [0.6, 0.62, 0.58, 0.61]) / 3))
    m, s, n = sw.mean_std([5])
    assert (m, n) == (5.0, 1) and math.isnan(s)
    m, s, n = sw.mean_std([])
    assert n == 0 and math.isnan(m) and math.isnan(s)


def test_aggregation_csv_stats_and_figures(tmp_path):
    p = write_sweep(tmp_path, """\
        base = "base.toml"
        seeds = [1, 2, 3]
        [grid]
        "grains.fill" = [0.3, 0.5]
        [set]
        "schedule.stage_rotations" = 0.25
        [plot]
        key = ["theta_c_deg", "omega_cr_up"]
    """)
    out = tmp_path / "out"
    con, buf = quiet_console()
    assert sw.run_sweep(p, out, console=con, point_fn=Recorder()) == 0
    rows = read_csv(out / "summary.csv")
    assert len(rows) == 6
    head = list(rows[0])
    assert head[:4] == ["id", "status", "seed", "grains.fill"]
    assert "schedule.stage_rotations" in head and "theta_c_deg" in head and "stages" not in head
    for r in rows:
        assert float(r["theta_c_deg"]) == pytest.approx(20 + 10 * float(r["grains.fill"]) + int(r["seed"]))
        assert float(r["hysteresis"]) == pytest.approx(0.6 + 0.01 * int(r["seed"]) - 0.4)
        assert r["schedule.stage_rotations"] == "0.25"
    stats = {r["grains.fill"]: r for r in read_csv(out / "stats.csv")}
    for fill in ("0.3", "0.5"):
        vals = [20 + 10 * float(fill) + s for s in (1, 2, 3)]
        assert float(stats[fill]["theta_c_deg_mean"]) == pytest.approx(sum(vals) / 3)
        assert float(stats[fill]["theta_c_deg_std"]) == pytest.approx(1.0)
        assert stats[fill]["theta_c_deg_n"] == "3" and stats[fill]["n_done"] == "3"
    for key in ("theta_c_deg", "omega_cr_up"):
        f = out / "figures" / f"{key}_vs_grains.fill.png"
        assert f.exists() and f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = buf.getvalue()
    assert "mean ± std over seeds" in text
    assert "25 ± 1" in text and "27 ± 1" in text  # theta_c_deg over seeds 1..3 at fill 0.3 and 0.5


def test_seed_only_figure(tmp_path):
    p = write_sweep(tmp_path, 'base = "base.toml"\nseeds = [1, 2, 3]\n[plot]\nkey = ["omega_cr_up", "hysteresis"]\n')
    out = tmp_path / "out"
    assert sw.run_sweep(p, out, console=quiet_console()[0], point_fn=Recorder(fail={(None, 2)})) == 1
    assert (out / "figures" / "omega_cr_up_vs_seed.png").exists()
    assert (out / "figures" / "hysteresis_vs_seed.png").exists()
    (st,) = read_csv(out / "stats.csv")
    assert st["n_points"] == "3" and st["n_done"] == "2"
    assert float(st["omega_cr_up_mean"]) == pytest.approx(0.62)  # seeds 1 and 3; 2 failed
    assert float(st["omega_cr_up_std"]) == pytest.approx(math.sqrt(2) * 0.01)


# --------------------------------------------------------------------------------------------------
# The Make fragment: points are file targets, run in parallel by make -j2
# --------------------------------------------------------------------------------------------------

FAKE_CLI = """\
import json, os, sys, time
from pathlib import Path
sys.path.insert(0, {root!r})
from drumsim.sweep import run_sweep

def point_fn(base_config, run_dir, overrides, threads, resume=False, quiet=True):
    t0 = time.time()
    time.sleep(1.0)
    Path(run_dir, "ran.json").write_text(json.dumps({{"t0": t0, "t1": time.time(),
        "env": os.environ.get("NUMBA_NUM_THREADS")}}))
    return {{"theta_c_deg": 20.0 + float(overrides["grains.fill"])}}

args = sys.argv[1:]
assert args[0] == "sweep"
kw = {{"out_dir": args[args.index("-o") + 1]}}
if "--list" in args:
    kw["list_only"] = True
if "--point" in args:
    kw["point"] = args[args.index("--point") + 1]
sys.exit(run_sweep(args[1], point_fn=point_fn, **kw))
"""


@pytest.mark.skipif(shutil.which("make") is None, reason="needs GNU make")
def test_make_runs_points_in_parallel(tmp_path):
    cli = tmp_path / "fake_drumsim.py"
    cli.write_text(FAKE_CLI.format(root=str(ROOT)))
    p = write_sweep(tmp_path, 'base = "base.toml"\nseeds = [1]\n[grid]\n"grains.fill" = [0.3, 0.4]\n')
    out = tmp_path / "res"
    cmd = ["make", "-f", str(ROOT / "mk" / "sweep.mk"), "-j2", "sweep", f"SWEEP={p}", f"SWEEP_OUT={out}",
           f"DRUMSIM={sys.executable} {cli}"]
    r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    ran = [json.loads(f.read_text()) for f in out.glob("points/*/ran.json")]
    assert len(ran) == 2
    a, b = sorted(ran, key=lambda x: x["t0"])
    assert b["t0"] < a["t1"], "make -j2 should run the two points at the same time"
    ncpu = int(subprocess.run(["nproc"], capture_output=True, text=True).stdout.strip() or 1)
    assert {x["env"] for x in ran} == {str(max(1, ncpu // 2))}
    assert len(read_csv(out / "summary.csv")) == 2
    assert len(list(out.glob("points/*/.sweep-done"))) == 2
    # up to date: no point runs again
    for f in out.glob("points/*/ran.json"):
        f.unlink()
    r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    assert not list(out.glob("points/*/ran.json"))


# --------------------------------------------------------------------------------------------------
# The real engine (enabled once drumsim.runner exists)
# --------------------------------------------------------------------------------------------------


@pytest.mark.skipif(not engine_available(), reason="the engine (drumsim.runner) has not landed yet")
def test_smoke_sweep_on_the_real_engine(tmp_path):
    smoke = ROOT / "configs" / "sweeps" / "smoke.toml"
    out = tmp_path / "smoke"
    con, buf = quiet_console()
    rc = sw.run_sweep(smoke, out, jobs=2, console=con)
    assert rc == 0, buf.getvalue()
    rows = read_csv(out / "summary.csv")
    assert len(rows) == 2 and {r["status"] for r in rows} == {"done"}
    for q in sw.expand(sw.load_sweep(smoke)):
        d = out / "points" / q.id
        assert (d / "config.toml").exists() and (d / "trajectory.h5").exists()
        assert (d / "analysis" / "summary.json").exists()
    s = sw.load_sweep(smoke)
    for key in s.plot.keys:
        assert (out / "figures" / f"{key}_vs_{s.plot.x}.png").exists()
    # a rerun has nothing to do
    assert sw.run_sweep(smoke, out, console=quiet_console()[0]) == 0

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


# Every place a config key can appear in a sweep file: checked against the schema when the file
# loads, so that a typo is one line and exit 2 before any point starts (not a failure of every point).
SCHEMA_ERRORS = [
    ('[grid]\n"grains.fil" = [0.3, 0.4]\n', "grid", "grains.fil"),
    ('[grid.grains]\nfil = [0.3, 0.4]\n', "grid", "grains.fil"),               # a TOML table
    ('[grid]\n"grains.fill" = [0.3, 1.5]\n', "grid", "grains.fill"),           # out of range
    ('[zip]\n"grains.fil" = [0.3, 0.4]\n"beams.gamma" = [5.0, 6.0]\n', "zip", "grains.fil"),
    ('[zip]\n"grains.fill" = [0.3, 0.4]\n"grains.shape" = ["squares", "circles"]\n', "zip", "grains.shape"),
    ('[set]\n"grains.fil" = 0.3\n', "set", "grains.fil"),
    ('[set]\ngrains.fil = 0.3\n', "set", "grains.fil"),                         # a TOML dotted key
    ('[set]\n"grain.fill" = 0.3\n', "set", "grain.fill"),                       # an unknown section
    ('[set]\n"time.dt" = "soon"\n', "set", "time.dt"),
    ('seeds = [1, -1]\n', "seeds", "seed"),
]


@pytest.mark.parametrize("body,label,key", SCHEMA_ERRORS)
def test_a_key_the_schema_does_not_allow_fails_before_any_point(tmp_path, body, label, key):
    p = write_sweep(tmp_path, 'base = "base.toml"\n' + body)
    rec = Recorder()
    with pytest.raises(InputError) as ei:
        sw.run_sweep(p, tmp_path / "out", console=quiet_console()[0], point_fn=rec)
    msg = str(ei.value)
    assert "\n" not in msg and msg.startswith(f"sw.toml: {label}: ") and key in msg, msg
    assert rec.calls == [] and not (tmp_path / "out").exists()


@pytest.mark.parametrize("body,label,key", [SCHEMA_ERRORS[0], SCHEMA_ERRORS[3], SCHEMA_ERRORS[5],
                                            SCHEMA_ERRORS[-1]], ids=["grid", "zip", "set", "seeds"])
def test_a_schema_error_is_one_line_and_exit_2_on_the_command_line(tmp_path, body, label, key):
    drumsim = Path(sys.executable).parent / "drumsim"
    if not drumsim.exists():
        pytest.skip("no drumsim script next to this Python")
    p = write_sweep(tmp_path, 'base = "base.toml"\n' + body)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([str(drumsim), "sweep", str(p), "-o", str(tmp_path / "out")], capture_output=True,
                       text=True, env=env, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert f"{label}: " in lines[0] and key in lines[0]
    assert not (tmp_path / "out").exists()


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
    assert calls["run"][0]["threads"] is None     # the point's own run.threads (issue 22)
    assert calls["run"][0]["overrides"] == {"grains.fill": 0.3, "seed": 7}
    assert calls["run"][0]["config"] == str((tmp_path / "base.toml").resolve())
    monkeypatch.setenv("NUMBA_NUM_THREADS", "1")  # in this process: never more than numba allows
    assert sw.run_sweep(p, out, console=con) == 1  # resumed, run done, analysis failed
    assert calls["run"][1]["threads"] is None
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
    want = sw._cpu_count()
    ran = [json.loads(f.read_text()) for f in sorted(out.glob("points/*/ran.json"))]
    assert len(ran) == 4
    for r in ran:
        assert r["threads"] is None           # every point on its own run.threads, whatever -j
        assert r["env"] == str(want)
        assert r["numba_threads"] == want  # numba saw the env var at its import: every core a point may ask for
        assert r["quiet"] is True
    assert len({r["pid"] for r in ran}) == 2 and os.getpid() not in {r["pid"] for r in ran}
    # two at a time: the second point started before the first one finished
    a, b = sorted(ran, key=lambda r: r["t0"])[:2]
    assert b["t0"] < a["t1"]
    assert {r["status"] for r in read_csv(out / "summary.csv")} == {"done"}

def test_pool_workers_report_their_pids_and_dead_ones_are_not_listed():
    from drumsim.sweep.pool import new_pool

    pool, workers = new_pool(2, 1)
    try:
        pids = {f.result(timeout=120) for f in [pool.submit(os.getpid) for _ in range(4)]}
        assert pids and os.getpid() not in pids
        assert pids <= set(workers.live_pids())
    finally:
        pool.shutdown(wait=True)
    assert workers.live_pids() == []  # never signal a pid that is no longer our worker
    workers.close()


WAIT_FOR_STOP = """\
import json, os, signal, time
from pathlib import Path
from drumsim.sweep import PointFailed

def point_fn(base_config, run_dir, overrides, threads, resume=False, quiet=True):
    got = []
    signal.signal(signal.SIGINT, lambda signum, frame: got.append(signum))  # as the engine does
    Path(run_dir, "started").write_text(str(os.getpid()))
    t0 = time.time()
    while not got and time.time() - t0 < 30:
        time.sleep(0.02)
    Path(run_dir, "stopped.json").write_text(json.dumps({"signal": bool(got)}))
    if got:
        raise PointFailed(75)
    return {"theta_c_deg": 1.0}
"""


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT"])
def test_a_signal_to_the_sweep_alone_reaches_the_pool_workers(tmp_path, sig):
    import signal

    (tmp_path / "waitforstop.py").write_text(WAIT_FOR_STOP)
    p = write_sweep(tmp_path, 'base = "base.toml"\nseeds = [1, 2]\n')
    out = tmp_path / "out"
    code = (f"import sys; sys.path[:0] = [{str(ROOT)!r}, {str(tmp_path)!r}]\n"
            "import waitforstop\nfrom drumsim.sweep import run_sweep\n"
            f"sys.exit(run_sweep({str(p)!r}, {str(out)!r}, jobs=2, point_fn=waitforstop.point_fn))\n")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        t0 = time.time()
        while len(list(out.glob("points/*/started"))) < 2:
            assert proc.poll() is None, proc.communicate()
            assert time.time() - t0 < 120
            time.sleep(0.05)
        os.kill(proc.pid, getattr(signal, sig))  # the sweep process alone, not its process group
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 75, stdout + stderr
    stops = [json.loads(f.read_text()) for f in out.glob("points/*/stopped.json")]
    assert stops == [{"signal": True}] * 2
    assert {r["status"] for r in read_csv(out / "summary.csv")} == {"interrupted"}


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
    assert {r["threads"] for r in ran} == {None}  # the points' own run.threads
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
    assert "theta_c_deg" in head and "stages" not in head
    assert "schedule.stage_rotations" not in head  # the same in every row: in the sidecar
    for r in rows:
        assert float(r["theta_c_deg"]) == pytest.approx(20 + 10 * float(r["grains.fill"]) + int(r["seed"]))
        assert float(r["hysteresis"]) == pytest.approx(0.6 + 0.01 * int(r["seed"]) - 0.4)
    meta = json.loads((out / "summary.meta.json").read_text())
    assert meta["constants"]["schedule.stage_rotations"]["value"] == 0.25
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


def sidecar_point_fn(base_config, run_dir, overrides, threads, resume=False, quiet=True):
    seed = int(overrides["seed"])
    s = {"theta_c_deg": 20.0 + seed, "omega_cr_up": 0.6, "n_grains": 187, "sigma_threshold": 0.1,
         "theta_com_source": "com observable", "note": f"seed {seed}", "stages": [],
         "definitions": {"theta": "degrees, positive when the surface rises to the left"},
         "units": {"theta_c_deg": "deg", "omega_cr_up": "s-1", "n_grains": "1", "note": None}}
    if seed == 1:
        s["extra"] = "only in one point"
    return s


def test_summary_csv_has_one_row_per_point_and_the_constants_in_a_sidecar(tmp_path):
    p = write_sweep(tmp_path, """\
        base = "base.toml"
        seeds = [1, 2]
        [grid]
        "grains.fill" = [0.3, 0.4]
        [set]
        "schedule.stage_rotations" = 0.25
        "drum.wall_size" = 0.15
    """)
    out = tmp_path / "out"
    assert sw.run_sweep(p, out, console=quiet_console()[0], point_fn=sidecar_point_fn) == 0
    with open(out / "summary.csv", newline="") as fh:
        head = next(csv.reader(fh))
    rows = read_csv(out / "summary.csv")
    meta = json.loads((out / "summary.meta.json").read_text())
    # nothing that is the same by construction or by definition is repeated in the rows
    for gone in ("schedule.stage_rotations", "drum.wall_size", "sigma_threshold", "theta_com_source"):
        assert gone not in head
    assert not [c for c in head if c.startswith(("definitions.", "units."))]
    # results stay, also one that happens to be equal everywhere, and text that differs or is missing
    for kept in ("grains.fill", "seed", "theta_c_deg", "omega_cr_up", "n_grains", "note", "extra"):
        assert kept in head
    # the sidecar: every column in order with a unit, the constants with value and unit, definitions
    assert [c["name"] for c in meta["columns"]] == head
    unit = {c["name"]: c["unit"] for c in meta["columns"]}
    assert unit["grains.fill"] == "1" and unit["elapsed_s"] == "s" and unit["theta_c_deg"] == "deg"
    assert unit["omega_cr_up"] == "s-1" and unit["id"] is None and unit["note"] is None
    c = meta["constants"]
    assert c["schedule.stage_rotations"] == {"value": 0.25, "unit": "1", "doc": c["schedule.stage_rotations"]["doc"]}
    assert (c["drum.wall_size"]["value"], c["drum.wall_size"]["unit"]) == (0.15, "cm")
    assert (c["sigma_threshold"]["value"], c["theta_com_source"]["value"]) == (0.1, "com observable")
    assert meta["definitions"] == {"theta": "degrees, positive when the surface rises to the left"}
    # nothing is lost: a row and the constants together give the point's summary and overrides
    pts = {q.id: q for q in sw.expand(sw.load_sweep(p))}
    for r in rows:
        q = pts[r["id"]]
        got = {k: v for k, v in r.items() if v != "" and k not in ("id", "status", "exit_code", "elapsed_s")}
        got.update({k: str(v["value"]) for k, v in c.items()})
        want = {k: str(v) for k, v in sidecar_point_fn("", "", q.overrides, 1).items()
                if k not in ("stages", "definitions", "units")}
        want.update({k: str(v) for k, v in q.overrides.items()})
        assert got == want
    # stats.csv skips the constants too
    with open(out / "stats.csv", newline="") as fh:
        stats_head = next(csv.reader(fh))
    assert "theta_c_deg_mean" in stats_head and not [h for h in stats_head if h.startswith("sigma_threshold")]
    # and the numeric results equal at every point (omega_cr_up, n_grains) are written once, aside
    assert not [h for h in stats_head if h.startswith(("omega_cr_up", "n_grains"))]
    consts = {r["column"]: r["value"] for r in read_csv(out / "stats.constants.csv")}
    assert float(consts["omega_cr_up"]) == 0.6 and float(consts["n_grains"]) == 187
    assert "theta_c_deg" not in consts


def test_a_text_entry_that_differs_between_points_stays_a_column(tmp_path):
    def fn(base_config, run_dir, overrides, threads, resume=False, quiet=True):
        return {"theta_c_deg": 1.0, "theta_com_source": f"source {overrides['seed']}", "sigma_threshold": 0.1}

    p = write_sweep(tmp_path, 'base = "base.toml"\nseeds = [1, 2]\n')
    out = tmp_path / "out"
    assert sw.run_sweep(p, out, console=quiet_console()[0], point_fn=fn) == 0
    rows = read_csv(out / "summary.csv")
    assert sorted(r["theta_com_source"] for r in rows) == ["source 1", "source 2"]
    meta = json.loads((out / "summary.meta.json").read_text())
    assert set(meta["constants"]) == {"sigma_threshold"}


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
# The real engine
# --------------------------------------------------------------------------------------------------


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


def test_a_points_result_does_not_depend_on_jobs(tmp_path):
    """The same real sweep (two tiny points) with -j 1 and -j 2: every point runs on its own
    run.threads, so the final states are the same bits (before, -j 1 gave each point every core and
    the parallel kernels, -j 2 half of them)."""
    import h5py
    import numpy as np

    tiny = Path(__file__).resolve().parents[1] / "configs" / "tiny.toml"
    body = (f'base = "{tiny}"\nseeds = [1, 2]\n[set]\n"schedule.stage_time" = 0.01\n'
            '"schedule.settle_time" = 0.01\n"schedule.relax_time" = 0.005\n')
    states = {}
    for jobs in (1, 2):
        p = write_sweep(tmp_path, body, name=f"j{jobs}.toml")
        out = tmp_path / f"out{jobs}"
        assert sw.run_sweep(p, out, jobs=jobs, console=quiet_console()[0]) == 0
        for ck in sorted(out.glob("points/*/checkpoint.h5")):
            with h5py.File(ck, "r") as f:
                states[(jobs, ck.parent.name)] = (f["gear"][...], bool(f.attrs["parallel"]))
    names = sorted({n for _, n in states})
    assert len(names) == 2
    for n in names:
        (g1, p1), (g2, p2) = states[(1, n)], states[(2, n)]
        assert p1 is False and p2 is False        # run.threads = 1: the serial path under both
        assert np.array_equal(g1.view(np.uint64), g2.view(np.uint64)), n

"""Provenance and the run log (docs/RUNS.md): drumsim/provenance.py, RUN/run.json, RUN/log.txt,
/h5md/author and /h5md/provenance in the trajectory, the provenance block of analysis/summary.json
and the run id in the figures' corner."""

import datetime
import json
import re
import subprocess
import sys

import h5py
import numpy as np
import pytest

from conftest import ROOT, TINY, TINY_SCHEDULE, run_cli, set_args
from drumsim.provenance import build_provenance, git_state

STAMP = re.compile(r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ ")
ARGS = ["run", str(TINY), "--quiet"]   # -o added per test


def parse_utc(s):
    return datetime.datetime.strptime(s, "%Y-%m-%dT%H:%M:%SZ")


def test_build_provenance_has_every_field():
    import h5py as h
    import numba
    import numpy

    p = build_provenance(seed=7, threads=2, parallel=True, config_hash="abc", argv=["/x/bin/drumsim", "run", "c.toml"])
    assert p["command"] == ["drumsim", "run", "c.toml"]
    assert (p["seed"], p["threads"], p["parallel"], p["config_hash"]) == (7, 2, True, "abc")
    assert p["versions"]["numba"] == numba.__version__ and p["versions"]["numpy"] == numpy.__version__
    assert p["versions"]["h5py"] == h.__version__
    assert p["versions"]["python"] == ".".join(map(str, sys.version_info[:3]))
    parse_utc(p["start_utc"])
    assert p["host"] and p["user"] and p["drumsim_version"]
    json.dumps(p)                                            # JSON-ready as it is


@pytest.mark.skipif(not (ROOT / ".git").exists(), reason="not run from a git checkout")
def test_git_state_is_the_checkouts_commit_and_dirty_flag():
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True,
                          check=True).stdout.strip()
    status = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                            capture_output=True, text=True, check=True).stdout
    assert git_state() == {"commit": head, "dirty": bool(status.strip())}


def test_git_state_outside_a_checkout_is_none(tmp_path):
    assert git_state(tmp_path) is None


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """A tiny CLI run with DRUMSIM_AUTHOR set and a stale lock file left by a dead owner (its
    takeover is a warning), then its analysis."""
    run = tmp_path_factory.mktemp("prov") / "run"
    run.mkdir()
    (run / ".drumsim.lock").write_text("pid 999999 on host elsewhere (since yesterday)")
    args = [*ARGS, "-o", str(run), *set_args({**TINY_SCHEDULE, "output.author_email": "ada@example.org"})]
    r = run_cli(*args, env={"DRUMSIM_AUTHOR": "Ada Lovelace"})
    assert r.returncode == 0, r.stderr
    a = run_cli("analyze", run)
    assert a.returncode == 0, a.stderr
    return run, args, r


def test_run_json_records_the_invocation(made):
    run, args, _ = made
    rec = json.loads((run / "run.json").read_text())
    assert rec["format"] == "drumsim-run" and rec["source"] is None
    assert rec["run_id"].startswith("run-")
    (seg,) = rec["segments"]
    assert seg["kind"] == "start" and seg["command"] == ["drumsim", *args]
    assert seg["seed"] == 3 and seg["threads"] == 1 and seg["parallel"] is False
    assert parse_utc(seg["start_utc"]) <= parse_utc(seg["end_utc"])
    assert (seg["start_step"], seg["end_step"], seg["exit"]) == (0, 5000, 0)
    assert seg["git"] == git_state()
    with h5py.File(run / "checkpoint.h5", "r") as f:
        assert seg["config_hash"] == f.attrs["config_hash"]


def test_the_trajectory_carries_author_and_provenance(made):
    run, _, _ = made
    rec = json.loads((run / "run.json").read_text())
    with h5py.File(run / "trajectory.h5", "r") as f:
        assert f["h5md/author"].attrs["name"] == "Ada Lovelace"
        assert f["h5md/author"].attrs["email"] == "ada@example.org"
        p = f["h5md/provenance"].attrs
        stored = json.loads(p["json"])
        assert p["run_id"] == rec["run_id"] and p["seed"] == 3 and p["numba_version"] == rec["segments"][0]["versions"]["numba"]
        if rec["segments"][0]["git"]:
            assert p["git_commit"] == rec["segments"][0]["git"]["commit"]
    ends = ("end_utc", "end_step", "end_time", "exit")    # written after the trajectory was final
    assert stored == {**rec, "segments": [{k: v for k, v in rec["segments"][0].items() if k not in ends}]}


def test_the_config_author_wins_over_the_environment(tmp_path, monkeypatch):
    from drumsim.runner import execute_run

    monkeypatch.setenv("DRUMSIM_AUTHOR", "From The Environment")
    over = {**TINY_SCHEDULE, "schedule.stage_time": 0.002, "output.author": "From The Config"}
    assert execute_run(TINY, tmp_path / "r", over, quiet=True, threads=1) == 0
    with h5py.File(tmp_path / "r" / "trajectory.h5", "r") as f:
        assert f["h5md/author"].attrs["name"] == "From The Config"
        assert "email" not in f["h5md/author"].attrs


def test_log_has_what_the_console_showed_and_the_warnings(made, tmp_path):
    run, args, _ = made
    log = (run / "log.txt").read_text().splitlines()
    assert log and all(STAMP.match(line) for line in log)
    body = [line[21:] for line in log]
    assert body[0].startswith("==== run ") and "started" in body[0]
    assert any(b.startswith("drumsim: 23 grains (squares), 144 bodies") for b in body)
    assert any(b.startswith("t = 0.100 s (100.0 %)") for b in body)
    assert any("simulated time" in b for b in body)           # the summary table
    assert any(b.startswith("warning: ") and "took over the lock" in b for b in body)
    assert body[-1] == "exit 0"
    # without --quiet the console shows the same lines, each of them is in the log
    loud = tmp_path / "loud"
    r = run_cli("run", TINY, "-o", loud, *set_args({**TINY_SCHEDULE, "schedule.stage_time": 0.002}))
    assert r.returncode == 0, r.stderr
    logged = [line[21:] for line in (loud / "log.txt").read_text().splitlines()]
    shown = [line.rstrip() for line in r.stdout.splitlines() if line.strip()]
    assert len(shown) > 5
    assert [s for s in shown if s not in logged] == []


def test_summary_json_carries_the_provenance(made):
    run, _, _ = made
    summary = json.loads((run / "analysis" / "summary.json").read_text())
    rec = json.loads((run / "run.json").read_text())
    p = summary["provenance"]
    assert p["run"] == rec and p["run_id"] == rec["run_id"]
    assert p["analysis"]["command"][:2] == ["drumsim", "analyze"]
    assert p["analysis"]["drumsim_version"] == rec["segments"][0]["drumsim_version"]


def test_figures_carry_the_run_id(made):
    from PIL import Image

    run, _, _ = made
    rid = json.loads((run / "run.json").read_text())["run_id"]
    figs = sorted((run / "analysis" / "figures").glob("*.png"))
    assert len(figs) == 6
    for png in figs:
        assert Image.open(png).info.get("Source") == f"drumsim run {rid}", png.name


def test_the_run_id_is_drawn_in_the_corner(tmp_path):
    from PIL import Image

    from drumsim.analysis import plots

    def render(run_id):
        path = tmp_path / f"fig-{run_id}.png"
        fig = plots._figure(4.0, 3.0)
        fig.add_subplot().plot([0, 1], [0, 1])
        plots._save(fig, path, run_id)
        return np.asarray(Image.open(path).convert("L"), dtype=int)

    bare, marked = render(None), render("run-20261215T000000Z")
    h, w = bare.shape
    corner = (slice(int(0.93 * h), h), slice(int(0.6 * w), w))
    assert (bare[corner] != marked[corner]).sum() > 20        # ink in the bottom-right corner
    rest = (slice(0, int(0.85 * h)), slice(None))
    assert np.array_equal(bare[rest], marked[rest])          # and nowhere else


def test_python_warnings_during_a_run_go_to_the_log(tmp_path, monkeypatch):
    import warnings

    from drumsim import runner

    real = runner.Run._flush_warnings

    def flush(self):            # a library warning in the middle of the run loop
        warnings.warn("a library complains", RuntimeWarning, stacklevel=1)
        real(self)

    monkeypatch.setattr(runner.Run, "_flush_warnings", flush)
    over = {**TINY_SCHEDULE, "schedule.stage_time": 0.002}
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        assert runner.execute_run(TINY, tmp_path / "r", over, quiet=True, threads=1) == 0
    log = (tmp_path / "r" / "log.txt").read_text()
    assert "warning: RuntimeWarning: a library complains" in log

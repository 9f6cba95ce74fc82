"""The command line's error contract (issue 2, item 8.10; docs/CLI.md): bad input exits 2 with exactly
one line on stderr, no traceback, and leaves no run directory behind; SIGINT/SIGTERM during a run
exit 75 after a checkpoint that --resume continues to completion."""

import re
import signal
import subprocess
import time

import h5py
import pytest

from conftest import DRUMSIM, TINY, TINY_SCHEDULE, resolved_config, resolved_text, run_cli, set_args


def assert_input_error(r, *words):
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: ")
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


BAD_SETS = [
    (["grains.foo=1"], ["grains.foo", "unknown"]),
    (['grains.fill="abc"'], ["grains.fill", "abc"]),
    (["grains.size_min=-0.1"], ["grains.size_min", "-0.1"]),
    (["grains.fill=0.99"], ["grains.fill", "cannot be placed"]),
    (["grains.n_grains=100000"], ["grains.n_grains", "cannot be placed"]),
    (["grains.size_max=0.05"], ["grains.size_max"]),            # below size_min
    (["seed=1.5"], ["seed"]),
    (["nosuch.section=1"], ["nosuch.section"]),
    (["grains.shape=triangles"], ["grains.shape", "triangles"]),
    (["grains.fill"], ["--set", "KEY=VALUE"]),
]


@pytest.mark.parametrize("sets, words", BAD_SETS, ids=[s[0][0] for s in BAD_SETS])
def test_bad_override(tmp_path, sets, words):
    run = tmp_path / "run"
    args = [a for s in sets for a in ("--set", s)]
    r = run_cli("run", TINY, "-o", run, *args)
    assert_input_error(r, *words)
    assert not run.exists()


def test_impossible_n_grains_names_the_key_that_was_set(tmp_path):
    """Messages name the key, the value and what is allowed (config.py): a grain count that cannot
    be placed is an error of grains.n_grains, not of grains.fill (which was not set)."""
    r = run_cli("run", TINY, "-o", tmp_path / "run", "--set", "grains.n_grains=100000")
    line = assert_input_error(r, "100000")
    assert line.startswith("error: config key 'grains.n_grains'"), line
    assert not (tmp_path / "run").exists()


def test_unstable_dt_names_dt_density_and_the_largest_stable_dt(tmp_path):
    run = tmp_path / "run"
    r = run_cli("run", TINY, "-o", run, "--set", "time.dt=1e-4")
    line = assert_input_error(r, "time.dt", "grains.density", "largest stable")
    assert not run.exists()
    m = re.search(r"largest stable δt is ([0-9.eE+-]+) s", line)
    assert m, line
    dt_max = float(m.group(1))
    assert 1e-6 < dt_max < 1e-4

    assert f"grains.density = {resolved_config(TINY)['grains.density']:g} g/cm²" in line
    # the number is the boundary the guard applies (to its 3 printed digits)
    from drumsim.errors import InputError
    from drumsim.simulation import Simulation

    Simulation.from_config(TINY, overrides={"time.dt": 0.99 * dt_max}, threads=1)
    with pytest.raises(InputError):
        Simulation.from_config(TINY, overrides={"time.dt": 1.01 * dt_max}, threads=1)


def test_missing_config_file(tmp_path):
    run = tmp_path / "run"
    r = run_cli("run", tmp_path / "nope.toml", "-o", run)
    assert_input_error(r, "nope.toml")
    assert not run.exists()


@pytest.mark.parametrize("content", [b"\x00\x01\xff binary [[[", b"this is = = not toml\n", b"[grains\nfill = 0.3\n"])
def test_non_toml_file(tmp_path, content):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(content)
    run = tmp_path / "run"
    r = run_cli("run", bad, "-o", run)
    assert_input_error(r, "bad.toml")
    assert not run.exists()


def test_a_sweep_file_is_not_a_config(tmp_path):
    run = tmp_path / "run"
    r = run_cli("run", TINY.parent / "sweeps" / "smoke.toml", "-o", run)
    assert_input_error(r)
    assert not run.exists()


def test_resume_on_an_empty_directory(tmp_path):
    run = tmp_path / "empty"
    run.mkdir()
    r = run_cli("run", "-o", run, "--resume")
    assert_input_error(r, "--resume")
    assert list(run.iterdir()) == []
    r = run_cli("run", "-o", tmp_path / "missing", "--resume")
    assert_input_error(r, "--resume")
    assert not (tmp_path / "missing").exists()


def test_analyze_a_missing_directory(tmp_path):
    r = run_cli("analyze", tmp_path / "nothing")
    assert_input_error(r, "nothing")
    assert not (tmp_path / "nothing").exists()
    (tmp_path / "empty").mkdir()
    r = run_cli("analyze", tmp_path / "empty")
    assert_input_error(r)
    assert list((tmp_path / "empty").iterdir()) == []


def test_unknown_option_is_one_line(tmp_path):
    r = run_cli("run", TINY, "-o", tmp_path / "run", "--bogus")
    assert_input_error(r, "--bogus")
    assert not (tmp_path / "run").exists()


def start_long_run(run, threads=1):
    # settle 1000 + relax 1000 + 3 × 10000 steps: long enough to be stopped mid-run
    over = set_args({**TINY_SCHEDULE, "schedule.stage_time": 0.2})
    return subprocess.Popen([DRUMSIM, "run", str(TINY), "-o", str(run), *over, "--quiet", "--threads", str(threads)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for_checkpoint(run, p, min_step):
    t0 = time.time()
    while True:
        assert p.poll() is None, p.communicate()
        assert time.time() - t0 < 120
        try:
            with h5py.File(run / "checkpoint.h5", "r") as f:
                if int(f.attrs["step"]) >= min_step:
                    return
        except (OSError, KeyError):
            pass
        time.sleep(0.01)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_exits_75_and_resume_completes(tmp_path, sig):
    run = tmp_path / "run"
    p = start_long_run(run)
    wait_for_checkpoint(run, p, 2000)
    p.send_signal(sig)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 75, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err and sig.name in lines[0] and "--resume" in lines[0]
    with h5py.File(run / "checkpoint.h5", "r") as f:
        step = int(f.attrs["step"])
        assert not f.attrs["done"] and 2000 <= step < 32000
    # a fresh run into the same directory is refused: it holds a run
    r = run_cli("run", TINY, "-o", run)
    assert_input_error(r, "--resume")
    # resuming with a different configuration is refused
    r = run_cli("run", "-o", run, "--resume", "--set", "grains.fill=0.2")
    assert_input_error(r, "--resume")
    # and --resume completes it
    r = run_cli("run", "-o", run, "--resume", "--quiet", "--threads", "1")
    assert r.returncode == 0, r.stderr
    with h5py.File(run / "checkpoint.h5", "r") as f:
        assert f.attrs["done"] and int(f.attrs["step"]) == 32000
    with h5py.File(run / "trajectory.h5", "r") as f:
        steps = f["particles/bodies/position/step"][...]
        assert steps[0] == 0 and steps[-1] == 32000 and (steps[1:] > steps[:-1]).all()
    # resuming a finished run is a no-op that succeeds
    r = run_cli("run", "-o", run, "--resume", "--quiet")
    assert r.returncode == 0, r.stderr


def test_no_arguments_prints_the_commands():
    r = run_cli()
    assert r.returncode == 0, r.stderr
    for cmd in ("run", "analyze", "sweep"):
        assert cmd in r.stdout


def test_python_dash_m_drumsim():
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "drumsim", "--help"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "sweep" in r.stdout, r.stderr


def test_output_that_is_not_a_terminal_is_full_width(tmp_path):
    """Under Make, Slurm or | tee rich must not cut the tables at 80 columns."""
    run = tmp_path / "run"
    r = run_cli("run", TINY, "-o", run, "--set", "schedule.stage_time=0.004")
    assert r.returncode == 0, r.stderr
    assert any(len(line) > 80 for line in r.stdout.splitlines())     # the start line, unwrapped
    r = run_cli("analyze", run, "--no-figures")
    assert r.returncode == 0, r.stderr
    assert "avalanches" in r.stdout and "aval…" not in r.stdout


# the compile announcement (Numba's compile event, any install): tests/test_newcomer.py


# ------------------------------------------------------- shipped configs and `drumsim config` (issue 12)
def test_configs_lists_every_shipped_config_with_its_description():
    from drumsim.config import shipped_configs
    r = run_cli("configs")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    for name, _, desc in shipped_configs():
        assert any(line.split()[0] == name and line.endswith(desc) for line in lines if line.strip()), name


def test_run_by_shipped_name(tmp_path):
    """`drumsim run tiny` (not a file here) runs configs/tiny.toml; the run records that file's config."""
    run = tmp_path / "run"
    r = run_cli("run", "tiny", "-o", run, *set_args(TINY_SCHEDULE), "--quiet", "--threads", "1", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert resolved_config(run / "config.toml").flat() == resolved_config(TINY, TINY_SCHEDULE).flat()


def test_run_and_config_refuse_an_unknown_name(tmp_path):
    for cmd in (["run", "tinyy", "-o", tmp_path / "run"], ["config", "tinyy"], ["sweep", "tinyy"]):
        assert_input_error(run_cli(*cmd, cwd=tmp_path), "'tinyy'", "tiny", "drumsim configs")
    assert not (tmp_path / "run").exists()


def test_sweep_by_shipped_name(tmp_path):
    r = run_cli("sweep", "smoke", "--list", cwd=tmp_path)
    r2 = run_cli("sweep", TINY.parent / "sweeps" / "smoke.toml", "--list", cwd=tmp_path)
    assert r.returncode == 0 and r.stdout == r2.stdout and len(r.stdout.split()) == 2, r.stderr


def test_config_prints_every_key_full_width_when_piped():
    from drumsim.config import KEYS
    r = run_cli("config")
    assert r.returncode == 0, r.stderr
    lines = [line for line in r.stdout.splitlines() if line.strip()]
    for dotted, key in KEYS.items():
        line = next(x for x in lines if x.split()[0] == dotted)
        row = line.split()
        assert f" {key.unit} " in line and key.doc.endswith(" ".join(row[-len(key.doc.split()):])), dotted
    assert any(len(line) > 120 for line in r.stdout.splitlines())         # not cut at 80 columns


def test_config_of_a_file_prints_the_resolved_config_without_running(tmp_path):
    r = run_cli("config", "tiny", "--set", "grains.fill=0.3", "--set", 'time.dt="auto"', cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    cfg = resolved_text(r.stdout)
    want = resolved_config(TINY, {"grains.fill": 0.3, "time.dt": "auto"})
    assert cfg.flat() == want.flat() and isinstance(cfg["time.dt"], float)   # "auto" resolved
    assert list(tmp_path.iterdir()) == []                                   # nothing written
    r = run_cli("config", "--set", "grains.fill=0.3", "--format", "json")   # the built-in demo
    import json
    assert r.returncode == 0 and json.loads(r.stdout)["grains"]["fill"] == 0.3, r.stderr


@pytest.mark.parametrize("args,words", [
    (["config", "tiny", "--set", "grains.fil=1"], ["grains.fil"]),
    (["config", "tiny", "--set", "grains.fill=2"], ["grains.fill", "<= 1"]),
    (["config", "tiny", "--format", "md"], ["--format", "toml"]),
    (["config", "--format", "xml"], ["--format"]),
], ids=["unknown-key", "out-of-range", "format-with-config", "bad-format"])
def test_config_errors_are_one_line(args, words):
    assert_input_error(run_cli(*args), *words)


def test_run_from_is_an_option_and_excludes_resume(tmp_path):
    r = run_cli("run", "--help")
    assert r.returncode == 0 and "--from RUN[:TIME]" in r.stdout
    r = run_cli("run", "-o", tmp_path / "x", "--resume", "--from", tmp_path)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "--from and --resume exclude each other" in r.stderr and not (tmp_path / "x").exists()


# a cold cache announced before the build: tests/test_newcomer.py, test_the_run_announces_through_the_reporter_*

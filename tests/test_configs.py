"""Every shipped configuration runs (issue 2, item 8.11), and the resolved configuration
round-trips."""

import numpy as np
import pytest

from conftest import CONFIGS, ROOT, TINY, resolved_config, resolved_text, run_cli
from drumsim.config import (KEYS, configs_dir, demo_path, describe_keys, find_config,
                            shipped_configs)
from drumsim.errors import InputError

SHIPPED = sorted(CONFIGS.glob("*.toml"))


def test_there_are_configs_to_check():
    names = {p.name for p in SHIPPED}
    assert {"demo.toml", "paper.toml", "tiny.toml"} <= names


def test_a_checkout_reads_the_shipped_configs_from_configs():
    """One source of truth: in a checkout the package reads configs/ itself (no copy to keep equal;
    a wheel gets its copy at build time, tests/test_packaging.py)."""
    assert configs_dir() == CONFIGS
    assert demo_path() == CONFIGS / "demo.toml"
    assert not (ROOT / "drumsim" / "data" / "configs").exists()


def test_shipped_configs_are_every_file_under_configs_with_the_first_sentence_of_its_comment():
    listed = {name: (path, desc) for name, path, desc in shipped_configs()}
    files = {p.relative_to(CONFIGS).with_suffix("").as_posix() for p in CONFIGS.rglob("*.toml")}
    assert set(listed) == files and {"paper", "compare/disks", "sweeps/smoke"} <= files
    for name, (path, desc) in listed.items():
        lines = []
        for line in path.read_text(encoding="utf-8").splitlines():
            if not line.startswith("#"):
                break
            lines.append(line.lstrip("#").strip())
        comment = " ".join(x for x in lines if x)
        assert desc and comment.startswith(desc), name          # a prefix of the leading comment
        assert desc == comment or desc[-1] in ".?", name          # cut at a sentence's end only
    # a sentence running over two comment lines is not cut at the line's end, nor at "Eqs."
    assert listed["compare/disks"][1] == "Comparison run: disks (paper §1, Eqs. 2–6; θ_c ≈ 8° in the paper's ref. 19)."


def test_find_config_resolves_names_and_leaves_files_alone(tmp_path, monkeypatch):
    assert find_config("paper") == str(CONFIGS / "paper.toml")
    assert find_config("compare/disks") == str(CONFIGS / "compare" / "disks.toml")
    assert find_config("smoke", sweep=True) == str(CONFIGS / "sweeps" / "smoke.toml")
    with pytest.raises(InputError, match="'smoke'.*shipped: .*paper"):
        find_config("smoke")                       # a sweep is not a scenario
    # an existing file wins over a shipped name, and a .toml argument is always a path
    monkeypatch.chdir(tmp_path)
    (tmp_path / "paper").write_text("seed = 5\n")
    assert find_config("paper") == "paper"
    assert find_config("tiny.toml") == "tiny.toml"


def test_every_key_has_a_unit_and_a_doc():
    for dotted, key in KEYS.items():
        assert key.unit and key.doc, dotted
        assert key.unit != "-" or key.kind in ("str", "int", "bool"), dotted      # every number has a unit
        if key.kind in ("float", "float_auto") and key.unit not in ("1", "rad"):
            assert any(u in key.unit for u in ("cm", "s", "g")), (dotted, key.unit)   # CGS


def test_config_reference_is_up_to_date():
    """docs/CONFIG.md is generated from the schema (`make config-docs`); it cannot drift."""
    assert (ROOT / "docs" / "CONFIG.md").read_text(encoding="utf-8") == describe_keys("md"), \
        "docs/CONFIG.md is out of date: run `make config-docs`"


def test_describe_keys_lists_every_key_with_default_and_range():
    import json
    rows = json.loads(describe_keys("json"))
    assert [r["key"] for r in rows] == list(KEYS)
    by = {r["key"]: r for r in rows}
    assert by["grains.fill"]["range"] == "[0, 1]" and by["grains.fill"]["default"] == 0.5   # a JSON number
    assert by["seed"]["default"] == 1 and by["time.dt"]["default"] == "auto" and by["output.contacts"]["default"] is False
    from drumsim import models
    assert by["grains.shape"]["range"] == " | ".join(f'"{n}"' for n in models.names())
    assert by["time.dt"]["range"] == '(0, 0.01] or "auto"' and by["time.dt"]["unit"] == "s"
    assert by["drum.diameter"]["range"] == "> 0" and by["drum.diameter"]["unit"] == "cm"
    plain = describe_keys("plain").splitlines()
    for k in KEYS:
        assert sum(line.split()[0] == k for line in plain if line.strip()) == 1, k
    # the toml form is a config: read back, it gives every default
    cfg = resolved_text(describe_keys("toml").replace('dt = "auto"', "dt = 1e-5"))
    # ("auto" keys come back resolved: the wall by the grain model, 56 elements in the paper's drum)
    assert cfg.flat() == {**{k: key.default for k, key in KEYS.items()}, "time.dt": 1e-5, "drum.wall_elements": 56}


@pytest.mark.parametrize("path", SHIPPED, ids=[p.name for p in SHIPPED])
def test_shipped_config_builds_and_advances(path):
    """Loads, validates (every key resolved), builds a Simulation that passes the stability check,
    and advances a few hundred steps from its placement with finite, bounded state."""
    from drumsim.simulation import Simulation

    cfg = resolved_config(path)
    assert set(cfg.flat()) == set(KEYS)
    sim = Simulation(cfg, threads=1)
    assert sim.stability["stable"] and sim.dt <= sim.stability["dt_max"]
    n_grain_bodies = int(np.sum(sim.bodies.grain >= 0))
    if cfg["grains.shape"] == "squares":
        assert n_grain_bodies == 4 * sim.scenario.n_grains
    assert sim.total_steps > 300
    x0 = sim.state.position.copy()
    sim.run(300)
    st = sim.state
    assert sim.step == 300 and sim.time == pytest.approx(300 * cfg["time.dt"])
    for a in (st.position, st.angle, st.velocity, st.angular_velocity):
        assert np.all(np.isfinite(a))
    R = sim.scenario.drum_radius
    assert np.linalg.norm(st.position, axis=1).max() < R
    assert np.abs(st.position - x0).max() < 0.1 * cfg["grains.size_min"] + 300 * cfg["time.dt"] * 10
    vals, rmax = sim.measure()
    assert rmax < R and vals["max_overlap"] < cfg["run.max_overlap"]
    assert all(np.all(np.isfinite(np.asarray(v, dtype=float))) for v in vals.values())


@pytest.mark.parametrize("path", SHIPPED, ids=[p.name for p in SHIPPED])
def test_resolved_config_round_trips(path):
    cfg = resolved_config(path)
    text = cfg.to_toml()
    again = resolved_text(text)
    assert again.flat() == cfg.flat()
    assert again.to_toml() == text
    assert again["seed"] == cfg["seed"]


def test_overrides_round_trip_with_types():
    cfg = resolved_config(TINY, {"grains.fill": 0.25, "beams.form": "consistent", "seed": 11, "grains.n_grains": 0})
    again = resolved_text(cfg.to_toml())
    assert again.flat() == cfg.flat()
    assert isinstance(again["grains.fill"], float) and isinstance(again["seed"], int)
    assert again["beams.form"] == "consistent" and again["seed"] == 11


def test_run_directory_config_reloads_to_the_same_config(tmp_path):
    """The config.toml a run writes is the resolved configuration: it reloads (as a config file)
    to the same Config as the one the run was given, seed and overrides included."""
    run = tmp_path / "run"
    over = {"schedule.settle_time": 0.002, "schedule.relax_time": 0.002, "schedule.stage_time": 0.002,
            "grains.fill": 0.25, "seed": 7}
    args = [a for k, v in over.items() for a in ("--set", f"{k}={v}")]
    r = run_cli("run", TINY, "-o", run, *args, "--quiet", "--threads", "1")
    assert r.returncode == 0, r.stderr
    written = resolved_config(run / "config.toml")
    assert written.flat() == resolved_config(TINY, over).flat()
    assert written["seed"] == 7
    import h5py

    with h5py.File(run / "trajectory.h5", "r") as f:
        text = f["parameters/config"][()]
        text = text.decode() if isinstance(text, bytes) else str(text)
    assert resolved_text(text).flat() == written.flat()


def test_analysis_keys_are_outside_the_config_hash():
    """[analysis] says what `drumsim analyze` measures, not what runs: a run resumes whatever its
    analysis keys say, and a config.toml written before the table existed hashes as it did."""
    from drumsim.config import validate
    from drumsim.io.rundir import config_hash

    a = validate({})
    b = validate({"analysis.flow_windows": [0.0, 0.5, 2.0], "analysis.criterion_window": 2.0})
    assert a.to_toml() != b.to_toml()
    assert config_hash(a.run_toml()) == config_hash(b.run_toml())
    assert "[analysis]" in a.to_toml() and "[analysis]" not in a.run_toml()
    # a physics key still changes the hash
    assert config_hash(validate({"grains.fill": 0.4}).run_toml()) != config_hash(a.run_toml())

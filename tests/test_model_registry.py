"""Adding a grain model is one registration (docs/ARCHITECTURE.md, "Adding a grain model"): a throwaway
model from the squares' parts (tests/toy_model.py) is registered, and the config's choices, the key
table of docs/CONFIG.md, the capability checks and ``drumsim run`` through the CLI all take it with
no other file edited."""

import json

import h5py
import numpy as np
import pytest

from conftest import TINY
from drumsim import models
from drumsim.cli import main
from drumsim.config import KEYS, describe_keys, load_config
from drumsim.errors import InputError
from drumsim.stability import resolve


@pytest.fixture
def turned():
    models.register("turned", "toy_model", "TURNED")
    yield models.get("turned")
    models.unregister("turned")


def _cli(*args):
    try:
        main([str(a) for a in args])
    except SystemExit as exc:
        return exc.code
    return 0


def test_a_registered_model_is_a_choice_of_the_config_and_the_key_table(turned):
    assert "turned" in models.names() and "turned" in KEYS["grains.shape"].allowed()
    rows = {r["key"]: r for r in json.loads(describe_keys("json"))}
    assert '"turned"' in rows["grains.shape"]["range"]
    assert '"turned"' in describe_keys("md")
    assert load_config(TINY, {"grains.shape": "turned"})["grains.shape"] == "turned"


def test_the_registry_refuses_a_taken_name_and_forgets_an_unregistered_one(turned):
    with pytest.raises(ValueError, match="registered already"):
        models.register("squares", "toy_model", "TURNED")
    models.unregister("turned")
    with pytest.raises(InputError, match="grains.shape.*'turned'"):
        load_config(TINY, {"grains.shape": "turned"})
    models.register("turned", "toy_model", "TURNED")


def test_capabilities_come_from_the_model_not_its_name(turned):
    """output.contacts is refused for the new model because it declares no contact output; the
    squares, which declare it, keep it."""
    with pytest.raises(InputError, match="output.contacts.*'turned'"):
        load_config(TINY, {"grains.shape": "turned", "output.contacts": True})
    assert load_config(TINY, {"output.contacts": True})["output.contacts"] is True
    assert "squares" in models.with_contacts() and "turned" not in models.with_contacts()


def test_drumsim_run_runs_a_registered_model_through_the_cli(turned, tmp_path):
    out = tmp_path / "run"
    code = _cli("run", TINY, "-o", out, "--quiet", "--set", 'grains.shape="turned"',
                "--set", "schedule.stage_time=0.01", "--set", "schedule.relax_time=0.005",
                "--set", "schedule.settle_time=0.005")
    assert code == 0
    assert 'shape = "turned"' in (out / "config.toml").read_text()
    with h5py.File(out / "trajectory.h5", "r") as f:
        grain = f["particles/bodies/grain"][()]
        pos = f["particles/bodies/position/value"][0]
    n = int(np.sum(grain >= 0))
    assert n == turned.bodies_per_grain * (grain.max() + 1)
    # the model's own builder placed the bodies: grain 0's first triangle sits where the squares'
    # second does, a quarter turn on
    cfg = resolve(load_config(TINY))
    sq = models.get("squares").build(cfg, np.random.default_rng(cfg["seed"]))
    tw = turned.build(resolve(load_config(TINY, {"grains.shape": "turned"})), np.random.default_rng(cfg["seed"]))
    np.testing.assert_allclose(tw.position[0, :2], sq.position[1, :2], atol=1e-12)
    assert np.all(np.isfinite(pos))

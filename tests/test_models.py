"""The grain models behind the registry (drumsim/models/): the registry and the config's choices, each
model's Stepper (the interface Simulation calls), the per-model wall defaults on every shipped config,
and gravity (``drum.gravity``) reaching every model's forces and checks."""

import numpy as np
import pytest

from conftest import CONFIGS, TINY, resolved_config
from drumsim import models
from drumsim.config import KEYS
from drumsim.errors import InputError
from drumsim.simulation import Simulation

SHAPES = models.names()
SHIPPED = sorted(CONFIGS.glob("*.toml")) + sorted((CONFIGS / "compare").glob("*.toml"))
SMALL = {"grains.n_grains": 12, "time.dt": 1e-5, "schedule.settle_speed": 0.0}


def small_sim(shape, **over):
    return Simulation.from_config(TINY, overrides={**SMALL, "grains.shape": shape, **over}, threads=1)


# ------------------------------------------------------------------------------------------ registry
def test_the_registry_names_the_models_and_the_config_offers_them():
    assert {"squares", "disks", "compound"} <= set(SHAPES)   # the paper's model and its comparisons
    assert KEYS["grains.shape"].allowed() == SHAPES
    for shape in SHAPES:
        assert models.get(shape).name == shape
    with pytest.raises(InputError, match="grains.shape.*'hexagons'"):
        models.get("hexagons")
    with pytest.raises(InputError, match="grains.shape"):
        resolved_config(TINY, {"grains.shape": "hexagons"})


@pytest.mark.parametrize("shape", SHAPES)
def test_simulation_runs_the_models_stepper(shape):
    sim = small_sim(shape)
    model = models.get(shape)
    assert sim.model is model and type(sim.stepper) is model.stepper
    assert sim.gear is sim.stepper.gear and sim.prm is sim.stepper.prm   # the white-box handle
    per = model.bodies_per_grain   # the model's declared capability, held against what it built
    assert int(np.sum(sim.bodies.grain >= 0)) == per * sim.scenario.n_grains
    assert {"squares": 4, "disks": 1, "compound": 5}.get(shape, per) == per


# ------------------------------------------------------------------------------------------ Stepper
@pytest.mark.parametrize("shape", SHAPES)
def test_stepper_checkpoint_restores_bit_for_bit_and_evaluation_does_not_perturb(shape):
    """Advance a stepper, evaluate its forces on the way (the API's own buffers), checkpoint it into a
    fresh stepper and go on: both end bit-identical to one that ran straight through."""
    a = small_sim(shape)
    b = small_sim(shape)
    a.stepper.advance(300, 0.0, 0.0)
    b.stepper.advance(150, 0.0, 0.0)
    ev = b.stepper.evaluate(force_build=True)
    assert ev.force.shape == (b.n, 3) and ev.n_pairs >= 0
    c = small_sim(shape)
    arrays = {k: v.copy() for k, v in b.stepper.checkpoint_arrays().items()}
    c.stepper.validate_checkpoint_arrays(arrays, "ck")
    c.stepper.restore(arrays)
    b.stepper.advance(150, 0.0, 0.0)
    c.stepper.advance(150, 0.0, 0.0)
    assert np.array_equal(a.gear, b.gear) and np.array_equal(a.gear, c.gear)
    assert np.array_equal(a.clock, c.clock)
    assert np.array_equal(a.stepper.nb.nl_int, c.stepper.nb.nl_int)
    assert a.stepper.max_grain_speed() == c.stepper.max_grain_speed() > 0   # falling under gravity


@pytest.mark.parametrize("shape", SHAPES)
def test_stepper_refuses_a_checkpoint_of_another_size(shape):
    sim = small_sim(shape)
    arrays = {k: v.copy() for k, v in sim.stepper.checkpoint_arrays().items()}
    arrays["gear"] = arrays["gear"][:, :-1]
    with pytest.raises(InputError, match="ck: array 'gear' has shape"):
        sim.stepper.validate_checkpoint_arrays(arrays, "ck")


@pytest.mark.parametrize("shape", SHAPES)
def test_stepper_advance_drives_the_ring(shape):
    sim = small_sim(shape)
    st = sim.stepper
    st.advance(100, 1.3, 0.0)
    assert st.clock[0] == pytest.approx(1.3 * 100 * sim.dt, rel=1e-12)
    d = st.driven[0]
    ang = np.arctan2(st.gear[0, d, 1], st.gear[0, d, 0]) - np.arctan2(st.drive_ref[0, 1], st.drive_ref[0, 0])
    assert ang == pytest.approx(-st.clock[0], abs=1e-9)    # clockwise


# ------------------------------------------------------------------------------------------ walls
@pytest.mark.parametrize("path", SHIPPED, ids=[p.relative_to(CONFIGS).as_posix() for p in SHIPPED])
@pytest.mark.parametrize("shape", SHAPES)
def test_every_shipped_config_builds_with_every_shape(path, shape):
    """One switch changes the model: the wall comes from the model, passes its own gap and overlap
    check, and is written resolved into the config."""
    cfg = resolved_config(path, {"grains.shape": shape, "time.dt": 1e-5})
    model = models.get(shape)
    nw = cfg["drum.wall_elements"]
    assert isinstance(nw, int) and nw == model.wall_elements(cfg)
    assert model.wall_geometry(cfg)[0] == nw
    sc = model.build(cfg, np.random.default_rng(cfg["seed"]))
    assert len(sc.driven) == nw
    assert f"wall_elements = {nw}\n" in cfg.to_toml()


def test_paper_config_resolves_its_step_for_disks():
    cfg = resolved_config(CONFIGS / "paper.toml", {"grains.shape": "disks"})
    assert cfg["drum.wall_elements"] == 80 and isinstance(cfg["time.dt"], float)


def test_squares_auto_wall_keeps_the_counts_the_shipped_configs_had():
    """The paper's pitch (56 in D = 4 cm) scaled with the drum, capped by what fits in D = 2 cm:
    the values configs/ set explicitly before "auto", so their squares runs are unchanged."""
    model = models.get("squares")
    for diameter, n in ((4.0, 56), (8.0, 112), (11.3, 158), (2.0, 26)):
        cfg = resolved_config(TINY, {"drum.diameter": diameter, "time.dt": 1e-5})
        assert model.wall_elements(cfg) == n
    disks = models.get("disks")
    assert disks.wall_elements(resolved_config(TINY, {"drum.diameter": 4.0, "time.dt": 1e-5})) == 80


def test_an_explicit_wall_is_kept():
    cfg = resolved_config(TINY, {"drum.diameter": 4.0, "drum.wall_elements": 50, "time.dt": 1e-5})
    assert cfg["drum.wall_elements"] == 50
    with pytest.raises(InputError, match="drum.wall_elements' = 56.*grains.shape = 'disks'"):
        small_sim("disks", **{"drum.wall_elements": 56, "drum.diameter": 4.0})
    with pytest.raises(InputError, match="drum.wall_elements' = 'many': expected an integer or \"auto\""):
        resolved_config(TINY, {"drum.wall_elements": "many"})


# ------------------------------------------------------------------------------------------ gravity
@pytest.mark.parametrize("shape", SHAPES)
def test_gravity_key_sets_the_weight_of_every_model(shape):
    """At placement nothing touches and the links are at rest: the net force on the grains is their
    weight, −g·Σm along y, with g = drum.gravity."""
    for g in (981.0, 400.0):
        sim = small_sim(shape, **{"drum.gravity": g})
        f, _ = sim.forces()
        grains = sim.bodies.grain >= 0
        m = sim.bodies.mass[grains].sum()
        assert f[grains, 1].sum() == pytest.approx(-g * m, rel=1e-9)
        assert abs(f[grains, 0].sum()) < 1e-9 * g * m
        assert sim.speed_limit == pytest.approx(10.0 * (np.sqrt(4.0 * g * sim.scenario.drum_radius)
                                                        + sim.cfg["schedule.omega_max"] * sim.scenario.drum_radius))


def test_gravity_key_reaches_the_models_checks():
    sq = [small_sim("squares", **{"drum.gravity": g}).bed_strain["strain"] for g in (981.0, 490.5)]
    assert sq[1] == pytest.approx(0.5 * sq[0], rel=1e-12)
    # the disks' Hertz part is taken at the impact speed of a fall across the drum, √(2gD)
    parts = [small_sim("disks", **{"drum.gravity": g}).stability["dt_max_parts"]["disk contact (disks.Y)"]
             for g in (981.0, 100.0)]
    assert parts[1] > parts[0]


def test_the_scenario_is_the_same_bits_whatever_blas_kernel_numpy_picks():
    """A scenario built under two OpenBLAS CPU kernels (OPENBLAS_CORETYPE) is the same, bit for
    bit: a link's rest length once went through BLAS (np.linalg.norm) and differed in the last
    bit, so that one demo gave θ_c = 18.8° and 22.5° on one machine. Every model."""
    import hashlib
    import os
    import subprocess
    import sys

    code = ("import hashlib, numpy as np\n"
            "from drumsim import models\n"
            "from drumsim.config import load_config\n"
            "from drumsim.stability import resolve\n"
            "h = hashlib.sha256()\n"
            f"for shape in {tuple(SHAPES)!r}:\n"
            f"    cfg = resolve(load_config({str(TINY)!r}, {{'grains.shape': shape, 'time.dt': 1e-5}}))\n"
            "    sc = models.get(shape).build(cfg, np.random.default_rng(cfg['seed']))\n"
            "    for a in (sc.position, sc.link_par, sc.vertices, sc.mass, sc.inertia, sc.drive_ref, sc.radius):\n"
            "        h.update(np.ascontiguousarray(a).tobytes())\n"
            "print(h.hexdigest())\n")
    out = set()
    for core in ("Haswell", "SkylakeX", "Sandybridge"):
        env = dict(os.environ, OPENBLAS_CORETYPE=core)
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
        assert r.returncode == 0, r.stderr
        out.add(r.stdout.strip())
    assert len(out) == 1
    assert hashlib.sha256(b"").hexdigest() not in out

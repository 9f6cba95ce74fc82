"""What the fidelity study (docs/FIDELITY.md) added: ``time.dt = "auto"``, the self-weight strain
estimate and its refusal, the bed-strain measurement, settling that ends when the bed is at rest,
``Simulation.run()`` stopping a blow-up, and the midline flux and windowed σ_flow of the analysis."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import TINY, grain_layout, resolved_config, run_cli, set_args
from drumsim import BlowUp, InputError
from drumsim.analysis.measures import midline_flux, sigma_flow, sigma_flow_windowed
from drumsim.analysis.strain import BedStrain, link_strain
from drumsim.simulation import Simulation
from drumsim.stability import floor_sig, segment_depth

PAPER = TINY.parent / "paper.toml"


# ------------------------------------------------------------------------------ dt = "auto"

def test_floor_sig_rounds_down_to_two_digits():
    assert floor_sig(6.44e-6) == 6.4e-6
    assert floor_sig(4.999e-6) == 4.9e-6
    assert floor_sig(5.0e-6) == 5.0e-6
    assert floor_sig(1.0e-5) == 1.0e-5
    assert floor_sig(9.99e-3) == 9.9e-3


@pytest.mark.parametrize("rho", [2.0, 4.0, 25.0])
def test_auto_dt_is_the_safety_fraction_of_the_largest_stable_step(rho):
    cfg = resolved_config(PAPER, {"grains.density": rho, "time.dt": "auto", "run.max_bed_strain": 1.0})
    dt = cfg["time.dt"]
    assert isinstance(dt, float)
    # the same scenario at that step: its own stability report gives the largest stable step
    sim = Simulation(cfg, threads=1)
    dt_max = sim.stability["dt_max"]
    assert dt <= cfg["time.dt_safety"] * dt_max < dt * 1.11   # rounded down to 2 digits
    assert sim.stability["stable"]


def test_auto_dt_follows_the_safety_key_and_the_density():
    from drumsim.config import DT_SAFETY

    a = resolved_config(PAPER, {"grains.density": 4.0})["time.dt"]
    b = resolved_config(PAPER, {"grains.density": 4.0, "time.dt_safety": DT_SAFETY / 2})["time.dt"]
    c = resolved_config(PAPER, {"grains.density": 16.0})["time.dt"]
    assert b == pytest.approx(a / 2, rel=0.1)
    assert c > 1.7 * a            # the beams' frequencies fall as ρ^(−1/2): δt_max grows faster than √ρ


def test_auto_dt_is_recorded_as_a_number_in_config_toml(tmp_path):
    run = tmp_path / "run"
    r = run_cli("run", TINY, "-o", run, "--quiet", *set_args({"time.dt": "auto"}),
                "--set", "schedule.stage_time=0.002", "--set", "schedule.relax_time=0.002",
                "--set", "schedule.settle_time=0.002")
    assert r.returncode == 0, r.stderr
    text = (run / "config.toml").read_text()
    line = next(x for x in text.splitlines() if x.startswith("dt ="))
    value = float(line.split("=")[1])
    assert value == resolved_config(TINY, {"time.dt": "auto"})["time.dt"]
    assert '"auto"' not in line


@pytest.mark.parametrize("value", ['"fast"', "-1e-5", "0"])
def test_bad_dt_is_one_line_and_exit_2(tmp_path, value):
    r = run_cli("run", TINY, "-o", tmp_path / "run", "--set", f"time.dt={value}")
    assert r.returncode == 2
    assert "time.dt" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


# ------------------------------------------------------------------------ self-weight strain

def test_segment_depth_inverts_the_segment_area():
    R = 1.7
    for h in (0.1, 0.9, R, 2.5, 3.3):
        d = R - h
        area = R * R * math.acos(d / R) - d * math.sqrt(2 * R * h - h * h)
        assert segment_depth(area, R) == pytest.approx(h, rel=1e-9)
    assert segment_depth(math.pi * R * R / 2, R) == pytest.approx(R)


def test_self_weight_estimate_by_hand():
    sim = Simulation.from_config(PAPER, overrides={"grains.density": 4.0})
    est = sim.bed_strain
    # a half-filled bed: depth = the bed radius (drum radius less 1.5 wall heights) for this seed's solid
    phi, g, nbE = 0.82, 981.0, 2 * 1e5
    assert est["strain"] == pytest.approx(3 * phi * 4.0 * g * est["depth"] / (2 * nbE), rel=1e-12)
    assert 1.7 < est["depth"] < 2.0
    assert sim.warnings == []


def test_a_crushing_bed_is_refused_naming_the_keys(tmp_path):
    r = run_cli("run", PAPER, "-o", tmp_path / "run", "--set", "grains.density=25.0", "--set", "time.dt=2e-5")
    assert r.returncode == 2, r.stderr
    msg = r.stderr.strip()
    assert len(msg.splitlines()) == 1
    for word in ("run.max_bed_strain", "grains.density", "beams.E", "28 %"):
        assert word in msg
    assert not (tmp_path / "run").exists()


def test_a_squashing_bed_warns_and_runs():
    sim = Simulation.from_config(PAPER, overrides={"grains.density": 8.0})
    assert sim.bed_strain["strain"] > 0.05
    assert any("squashed" in w for w in sim.warnings)


# ----------------------------------------------------------------------- bed strain measure

def test_bed_strain_of_a_grain_by_hand():
    P = 0.15
    pos, _ = grain_layout(P, (0.0, 0.0), 0.0)
    L0 = P * math.sqrt(2) / 3
    ij = np.array([[0, 1], [1, 2], [2, 3], [3, 0]])
    grain = np.zeros(4, dtype=np.int64)
    b = BedStrain().compute(pos, ij, np.full(4, L0), grain)
    assert np.allclose(b.strain, 0.0, atol=1e-12)
    # squeeze the grain vertically: the top triangle moves down by d
    d = 0.01
    pos2 = pos.copy()
    pos2[2, 1] -= d
    b = BedStrain().compute(pos2, ij, np.full(4, L0), grain)
    c = P / 3.0
    L = math.hypot(c, c - d)
    assert b.strain[1] == pytest.approx((L - L0) / L0, rel=1e-12)     # right–top
    assert b.strain[2] == pytest.approx((L - L0) / L0, rel=1e-12)     # top–left
    assert b.strain[0] == pytest.approx(0.0, abs=1e-12)
    assert b.max_compression == pytest.approx((L0 - L) / L0)
    assert b.mean_compression == pytest.approx(2 * (L0 - L) / L0 / 4)
    # a wall link is left out
    b = BedStrain().compute(pos2, ij, np.full(4, L0), np.array([0, 0, -1, 0]))
    assert b.n_links == 2


def test_bed_strain_before_compute_is_an_error():
    with pytest.raises(AttributeError, match="compute"):
        BedStrain().mean_compression


def test_link_strain_signs():
    pos = np.array([[0.0, 0.0], [1.1, 0.0], [0.0, 0.9]])
    s = link_strain(pos, np.array([[0, 1], [0, 2]]), np.array([1.0, 1.0]))
    assert s == pytest.approx([0.1, -0.1])


def _settled_tiny(rho, t=0.3):
    sim = Simulation.from_config(TINY, overrides={
        "grains.density": rho, "time.dt": 2e-5, "schedule.settle_time": 2.0, "schedule.settle_speed": 0.5,
        "run.max_bed_strain": 1.0}, threads=1)
    sim.run(until=t)
    return sim


def test_a_tiny_bed_compresses_as_its_weight_says():
    """The measured compression of a settled tiny bed grows with the density like the estimate
    (linear in ρ: the beams are linear springs), and the deepest links sit near the estimate."""
    a = _settled_tiny(12.0)
    b = _settled_tiny(24.0)
    sa, sb = a.link_strain(), b.link_strain()
    assert sa.mean_compression > 0.0
    ratio = sb.mean_compression / sa.mean_compression
    assert 1.6 < ratio < 2.5
    est = a.bed_strain["strain"]
    assert 0.5 * est < sa.p99_compression < 3.0 * est


# --------------------------------------------------------------------------- settling at rest

def test_settling_ends_when_the_bed_is_at_rest_and_shifts_the_schedule():
    over = {"time.dt": 2e-5, "schedule.settle_time": 2.0, "schedule.settle_speed": 0.5,
            "schedule.relax_time": 0.02, "schedule.stage_time": 0.02}
    sim = Simulation.from_config(TINY, overrides=over, threads=1)
    cap = sim.schedule[0].end
    total0 = sim.total_steps
    sim.run(until=1.0)
    assert sim.settle_steps is not None and sim.settle_steps < cap
    assert sim.schedule[0].end == sim.settle_steps
    assert sim.total_steps == total0 - (cap - sim.settle_steps)
    assert sim.settle_steps % round(0.01 / sim.dt) == 0      # decided at the fixed check steps
    # at the check that ended it, no grain moved faster than settle_speed: rerun to that step
    again = Simulation.from_config(TINY, overrides=over, threads=1)
    again.run(steps=sim.settle_steps)
    assert again.settle_steps == sim.settle_steps
    assert again.max_grain_speed() < 0.5
    # one check earlier it was still moving
    third = Simulation.from_config(TINY, overrides=over, threads=1)
    third.run(steps=sim.settle_steps - round(0.01 / sim.dt))
    assert third.settle_steps is None
    assert third.max_grain_speed() >= 0.5 or third.step < round(0.05 / third.dt)


def test_settling_at_the_cap_warns():
    sim = Simulation.from_config(TINY, overrides={"time.dt": 2e-5, "schedule.settle_time": 0.02,
                                                  "schedule.settle_speed": 1e-6}, threads=1)
    sim.run(steps=sim.schedule[0].end + 10)
    assert sim.settle_steps == round(0.02 / 2e-5)
    assert any("settle_time" in w for w in sim.warnings)


def test_settle_speed_zero_is_a_fixed_settle():
    sim = Simulation.from_config(TINY, overrides={"time.dt": 2e-5, "schedule.settle_time": 0.1,
                                                  "schedule.settle_speed": 0.0}, threads=1)
    sim.run(steps=sim.schedule[0].end + 10)
    assert sim.settle_steps is None and sim.schedule[0].end == 5000


def test_restore_across_the_end_of_settling_is_bitwise():
    over = {"time.dt": 2e-5, "schedule.settle_time": 2.0, "schedule.settle_speed": 50.0,
            "schedule.relax_time": 0.02, "schedule.stage_time": 0.02}
    a = Simulation.from_config(TINY, overrides=over, threads=1)
    a.run(steps=6000)
    assert a.settle_steps == 2500           # 50 cm/s: at rest at the first check after SETTLE_MIN
    b = Simulation.from_config(TINY, overrides=over, threads=1)
    b.run(steps=3000)
    saved = {k: np.array(v, copy=True) for k, v in b.checkpoint_arrays().items()}
    c = Simulation.from_config(TINY, overrides=over, threads=1)
    c.restore(saved, 3000, settle_steps=b.settle_steps)
    c.run(steps=3000)
    assert c.schedule == a.schedule
    assert a.gear.tobytes() == c.gear.tobytes()


# ------------------------------------------------------------------------------ blow-ups

def test_run_stops_a_blow_up_and_keeps_the_state():
    sim = Simulation.from_config(TINY, overrides={"time.dt": 2e-5}, threads=1)
    sim.run(steps=100)
    st = sim.state
    v = st.velocity
    v[0:4] = (3e4, 0.0)                # one grain far faster than anything the drum can drive
    sim.set_state(velocity=v)
    assert "cm/s" in sim.health()      # seen at once by the speed check
    with pytest.raises(BlowUp, match="at t = 0.01000 s"):
        sim.run(steps=2000)            # stopped at the next check, 0.01 s on
    assert sim.step == 500 and sim.health() is not None       # the failing state is kept


def test_run_until_a_time():
    sim = Simulation.from_config(TINY, overrides={"time.dt": 2e-5}, threads=1)
    sim.run(until=0.01)
    assert sim.step == 500
    with pytest.raises(ValueError):
        sim.run(steps=1, until=1.0)


def test_the_cli_refuses_nothing_it_ran_before(tmp_path):
    """The shipped tiny config still runs: exit 0 (a blow-up check that fired on a healthy bed
    would fail it)."""
    r = run_cli("run", TINY, "-o", tmp_path / "run", "--quiet", "--set", "schedule.stage_time=0.01")
    assert r.returncode == 0, r.stderr


def test_the_packages_exceptions_are_the_ones_the_code_raises():
    """docs/API.md: ``drumsim.InputError``, ``RunFailed``, ``BlowUp`` and ``Interrupted`` are
    drumsim/errors.py's classes (a copy defined elsewhere would not catch what the code raises),
    BlowUp is a RunFailed, and a bad config value through the public API is caught as
    ``drumsim.InputError`` with its one-line message."""
    import drumsim
    from drumsim import errors

    for name in ("InputError", "RunFailed", "BlowUp", "Interrupted"):
        assert getattr(drumsim, name) is getattr(errors, name), name
    assert issubclass(BlowUp, drumsim.RunFailed) and not issubclass(InputError, drumsim.RunFailed)
    with pytest.raises(drumsim.InputError) as ei:
        drumsim.load_config(TINY, {"grains.density": -1.0})
    assert "grains.density" in str(ei.value) and "\n" not in str(ei.value)


# ------------------------------------------------------------------ midline flux, windowed σ

def test_midline_flux_on_a_synthetic_state():
    # 5 grains: two in the strip moving +x, one in it moving −x, two outside it
    pos = np.array([[[0.05, 1.0], [-0.04, 0.5], [0.0, -1.0], [0.5, 0.0], [-0.3, 0.2]]])
    vel = np.array([[[2.0, 0.0], [1.0, 5.0], [-3.0, 0.0], [10.0, 0.0], [-10.0, 0.0]]])
    m = np.array([1.0, 2.0, 4.0, 8.0, 16.0])
    jp, jn = midline_flux(pos, vel, m, width=0.2)
    assert jp[0] == pytest.approx((1.0 * 2.0 + 2.0 * 1.0) / 0.2)
    assert jn[0] == pytest.approx(4.0 * 3.0 / 0.2)
    # a uniform bed translating through the strip: J = areal density × speed
    rng = np.random.default_rng(3)
    x = rng.uniform(-1, 1, 20000)
    p = np.stack([x, np.zeros_like(x)], -1)[None]
    v = np.zeros_like(p)
    v[..., 0] = 2.5
    jp, jn = midline_flux(p, v, np.full(x.size, 1e-3), width=0.1)
    lam = x.size * 1e-3 / 2.0          # mass per cm of x
    assert jp[0] == pytest.approx(lam * 2.5, rel=0.05) and jn[0] == 0.0
    with pytest.raises(ValueError):
        midline_flux(p, v, np.ones(x.size), width=0.0)


def test_sigma_flow_windowed():
    t = np.arange(0, 10.0, 0.001)
    fast = 1.0 + 0.5 * np.sign(np.sin(2 * math.pi * 50 * t))       # fluctuates every 10 ms
    slow = 1.0 + 0.5 * np.sign(np.sin(2 * math.pi * 0.5 * t))      # every second
    assert sigma_flow_windowed(t, fast, 0.0) == pytest.approx(sigma_flow(fast))
    assert sigma_flow_windowed(t, fast, 0.1) < 0.02                # averaged away
    assert sigma_flow_windowed(t, slow, 0.1) == pytest.approx(0.5, rel=0.05)   # kept
    assert math.isnan(sigma_flow_windowed(t[:50], fast[:50], 0.1))  # less than two windows


# ------------------------------------------------------------------ the API in a notebook

def test_from_run_continues_a_stopped_run_bit_for_bit(tmp_path):
    """Simulation.from_run(RUN) at its checkpoint, then n steps, equals the run itself n steps on."""
    run = tmp_path / "run"
    r = run_cli("run", TINY, "-o", run, "--quiet", "--set", "output.checkpoint_interval=0.04",
                "--set", "schedule.stage_time=0.02")
    assert r.returncode == 0, r.stderr
    sim = Simulation.from_run(run)
    assert sim.step == sim.total_steps            # the finished run's last checkpoint
    straight = Simulation.from_config(TINY, overrides={"output.checkpoint_interval": 0.04,
                                                       "schedule.stage_time": 0.02}, threads=1)
    straight.run(steps=sim.step)
    assert straight.gear.tobytes() == sim.gear.tobytes()
    assert "grains" in repr(sim) and "δt" in repr(sim)


def test_simulation_is_listed_by_dir():
    import drumsim
    assert "Simulation" in dir(drumsim) and drumsim.Simulation is Simulation

"""The frictional contact law of the triangles (contact.law = "frictional"; drumsim/models/squares/
friction.py, docs/MODEL.md §4b): the kernel's balance, limits and signs on random pairs, the paper's
law bit for bit at zero parameters, history across rebuilds and restarts, energy, and a grain that
sticks below tan⁻¹μ and slides above. CGS units."""

import math

import numpy as np
import pytest

from conftest import TINY, free_sim, grain_layout, kinetic_energy
from drumsim.config import load_config
from drumsim.errors import InputError
from drumsim.models.common import constants as K
from drumsim.models.squares.contact import contact_force_xy
from drumsim.models.squares.friction import frictional_force_xy
from drumsim.simulation import Simulation
from test_contacts import random_pairs as overlapping_pairs

Y = 2.0e7
FRIC = {"contact.law": "frictional", "contact.friction": 0.3, "contact.tangential_stiffness": 5e5,
        "contact.tangential_damping": 2.0, "contact.damping": 1000.0}


def fric(A, B, dv=(0.0, 0.0), wa=0.0, wb=0.0, h=(0.0, 0.0), gn=0.0, mu=0.0, kt=0.0, gt=0.0, dt=1e-5, size=0.1):
    ra, rb = A.mean(axis=0), B.mean(axis=0)
    return frictional_force_xy(*A.ravel(), *B.ravel(), ra[0], ra[1], rb[0], rb[1], dv[0], dv[1], wa, wb,
                               h[0], h[1], Y, gn, mu, kt, gt, dt, size)


def paper(A, B, size=0.1):
    ra, rb = A.mean(axis=0), B.mean(axis=0)
    return contact_force_xy(*A.ravel(), *B.ravel(), ra[0], ra[1], rb[0], rb[1], Y, size)


def random_motion(rng):
    return dict(dv=rng.normal(size=2) * 5.0, wa=rng.normal() * 50.0, wb=rng.normal() * 50.0,
                h=rng.normal(size=2) * 1e-4)


# ------------------------------------------------------------------------------------- the kernel
def test_zero_parameters_give_the_papers_force_bit_for_bit():
    rng = np.random.default_rng(3)
    for A, B in overlapping_pairs(rng, 200):
        got = fric(A, B, **random_motion(rng))
        want = paper(A, B)
        assert np.array_equal(np.array(got[:7]), np.array(want)), (got, want)
        assert got[7] == 0.0 and got[8] == 0.0   # no spring, no history


@pytest.mark.parametrize("seed", [1, 2])
def test_newtons_third_law_and_the_torque_balance_about_any_point(seed):
    """F_a = −F_b at the contact point, so the pair's total torque vanishes about every point O:
    (x_a − O)×F_a + τ_a + (x_b − O)×F_b + τ_b = 0."""
    rng = np.random.default_rng(seed)
    for A, B in overlapping_pairs(rng, 200):
        fbx, fby, ta, tb, q, *_ = fric(A, B, gn=2000.0, mu=0.4, kt=5e5, gt=3.0, **random_motion(rng))
        assert q > 0 and math.hypot(fbx, fby) > 0
        xa, xb = A.mean(axis=0), B.mean(axis=0)
        scale = math.hypot(fbx, fby) * 0.1
        for O in rng.normal(size=(3, 2)) * 3.0:
            cross_a = (xa[0] - O[0]) * (-fby) - (xa[1] - O[1]) * (-fbx)
            cross_b = (xb[0] - O[0]) * fby - (xb[1] - O[1]) * fbx
            assert abs(cross_a + ta + cross_b + tb) <= 1e-9 * scale * (1 + np.abs(O).max())


def normal_and_tangent(A, B):
    fbx, fby, *_ = paper(A, B)
    n = np.array([fbx, fby]) / math.hypot(fbx, fby)
    return n, np.array([-n[1], n[0]])


def test_the_tangential_force_stays_within_the_coulomb_limit_and_the_normal_never_attracts():
    rng = np.random.default_rng(7)
    hit = 0
    for A, B in overlapping_pairs(rng, 300):
        mu = rng.uniform(0.0, 1.0)
        motion = random_motion(rng)
        motion["dv"] = rng.normal(size=2) * 50.0   # fast: the damping may cancel the repulsion
        fbx, fby, *_ = fric(A, B, gn=5000.0, mu=mu, kt=5e5, gt=3.0, **motion)
        n, t = normal_and_tangent(A, B)
        fn, ft = fbx * n[0] + fby * n[1], fbx * t[0] + fby * t[1]
        assert fn >= -1e-9 * abs(ft) - 1e-300
        assert abs(ft) <= mu * fn * (1 + 1e-12) + 1e-12 * math.hypot(fbx, fby)
        hit += fn == 0.0
    assert hit > 0   # some pairs separate fast enough for the clip to act


def test_damping_adds_to_the_repulsion_on_approach_and_takes_from_it_on_separation():
    rng = np.random.default_rng(11)
    for A, B in overlapping_pairs(rng, 50):
        n, _ = normal_and_tangent(A, B)
        q = paper(A, B)[4]
        for sign in (-1.0, 1.0):                                  # approach (−), separation (+)
            fbx, fby, *_ = fric(A, B, dv=sign * 0.01 * n, gn=100.0)
            fn = fbx * n[0] + fby * n[1]
            assert (fn - Y * q) * sign < 0


def test_the_tangential_force_opposes_sliding_and_the_spring_stores_the_slip():
    rng = np.random.default_rng(13)
    dt = 1e-5
    for A, B in overlapping_pairs(rng, 50):
        _, t = normal_and_tangent(A, B)
        # viscous only: F_t = −γ_t·u_t, against the sliding velocity of b
        fbx, fby, *_ = fric(A, B, dv=0.02 * t, mu=10.0, gt=3.0, dt=dt)
        assert fbx * t[0] + fby * t[1] < 0
        # spring only, below the limit: ξ = u_t·δt along t, F_t = −k_t·ξ
        out = fric(A, B, dv=0.02 * t, mu=10.0, kt=5e5, dt=dt)
        xi = np.array(out[7:9])
        # u_t at the contact point is 0.02 (no spin), whatever the point
        np.testing.assert_allclose(xi, 0.02 * dt * t, rtol=1e-9, atol=1e-18)
        np.testing.assert_allclose(out[0] * t[0] + out[1] * t[1], -5e5 * 0.02 * dt, rtol=1e-9)


def test_the_damping_is_gamma_times_the_front_length_times_the_approach_speed():
    """Hand-computed against shapely: F_n − Y·Q = γ_n·L·w for b approaching a at speed w along −n,
    with L = |chord| the overlap front (the gradient of Q). A factor or the front's length wrong
    fails here, which the sign test alone would not catch."""
    from conftest import shapely_reference
    rng = np.random.default_rng(19)
    checked = 0
    for A, B in overlapping_pairs(rng, 60):
        q, _, ncross, chord = shapely_reference(A, B)
        if ncross != 2:
            continue
        n, _ = normal_and_tangent(A, B)
        w = 0.01
        fbx, fby, *_ = fric(A, B, dv=-w * n, gn=100.0)
        fn = fbx * n[0] + fby * n[1]
        np.testing.assert_allclose(fn - Y * paper(A, B)[4], 100.0 * np.linalg.norm(chord) * w, rtol=1e-6)
        checked += 1
    assert checked > 10


@pytest.mark.parametrize("which", ["a", "b"])
def test_a_spin_enters_the_sliding_velocity_at_the_overlap_centroid(which):
    """Only one triangle spins, at ω: the velocity of b relative to a at the overlap centroid c is
    +ω ẑ×(c − x_b) (b spins) or −ω ẑ×(c − x_a) (a spins), and a purely viscous tangential force is
    −γ_t times its tangential part (c from shapely). A wrong sign or lever arm of a spin fails."""
    from conftest import shapely_reference
    rng = np.random.default_rng(23)
    omega, gt = 7.0, 3.0
    for A, B in overlapping_pairs(rng, 40):
        _, c, _, _ = shapely_reference(A, B)
        n, t = normal_and_tangent(A, B)
        x = (B if which == "b" else A).mean(axis=0)
        r = c - x
        u = omega * np.array([-r[1], r[0]]) * (1.0 if which == "b" else -1.0)
        spins = {"wb": omega} if which == "b" else {"wa": omega}
        fbx, fby, *_ = fric(A, B, mu=100.0, gt=gt, **spins)
        ft = fbx * t[0] + fby * t[1]
        np.testing.assert_allclose(ft, -gt * float(u @ t), rtol=1e-6, atol=1e-9 * gt * omega * 0.1)


def test_the_history_is_turned_onto_the_tangent_and_truncated_at_the_limit():
    rng = np.random.default_rng(17)
    for A, B in overlapping_pairs(rng, 50):
        n, t = normal_and_tangent(A, B)
        q = paper(A, B)[4]
        # a stored displacement along a tilted direction comes back along t, its length kept
        h = 1e-6 * (0.8 * t + 0.6 * n)
        out = fric(A, B, h=h, mu=10.0, kt=5e5)
        np.testing.assert_allclose(np.array(out[7:9]), 1e-6 * t, rtol=1e-9, atol=1e-18)
        # beyond μ·F_n the spring holds only what the limit leaves: k_t·|ξ| = μ·F_n
        big = 1.0 * t
        out = fric(A, B, h=big, mu=0.3, kt=5e5)
        xi = math.hypot(out[7], out[8])
        np.testing.assert_allclose(5e5 * xi, 0.3 * Y * q, rtol=1e-9)
        ft = out[0] * t[0] + out[1] * t[1]
        np.testing.assert_allclose(ft, -0.3 * Y * q, rtol=1e-9)


def test_no_overlap_no_force_and_no_history():
    A = np.array([[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]])
    out = fric(A, A + 1.0, dv=(3.0, 1.0), h=(1e-5, 0.0), gn=100.0, mu=0.5, kt=5e5, gt=3.0)
    assert all(v == 0.0 for v in out)


# ------------------------------------------------------------------------------------- the engine
def frictional_sim(threads=1, **over):
    return Simulation.from_config(TINY, overrides={**FRIC, **over}, threads=threads, parallel=threads > 1)


@pytest.mark.parametrize("threads", [1, 2])
def test_zero_parameters_run_the_papers_trajectory_bit_for_bit(threads):
    a = Simulation.from_config(TINY, overrides={"contact.law": "frictional"}, threads=threads, parallel=threads > 1)
    b = Simulation.from_config(TINY, threads=threads, parallel=threads > 1)
    a.run(2500)
    b.run(2500)
    assert np.array_equal(a.gear, b.gear)
    assert a.measure()[0]["n_contacts"] > 0


def test_serial_and_parallel_agree_and_the_history_is_used():
    a, b = frictional_sim(1), frictional_sim(2)
    a.run(2500)
    b.run(2500)
    np.testing.assert_allclose(a.gear[0], b.gear[0], rtol=0, atol=1e-9)
    assert np.abs(a.stepper.nb.hist).max() > 0
    p = Simulation.from_config(TINY, threads=1)
    p.run(2500)
    assert np.abs(p.gear[0] - a.gear[0]).max() > 1e-6   # friction changes the trajectory


def test_the_history_survives_pair_list_rebuilds():
    """A list with a larger skin is rebuilt at other steps and lists more pairs, none of which
    touches: with the history carried across rebuilds the trajectory is the same, bit for bit."""
    a = frictional_sim(1, **{"run.skin": 0.3})
    b = frictional_sim(1, **{"run.skin": 1.5})
    a.run(3000)
    b.run(3000)
    assert a.nb.nl_int[2] != b.nb.nl_int[2] and a.nb.nl_int[2] > 3
    assert np.array_equal(a.gear, b.gear)
    assert np.abs(a.stepper.nb.hist).max() > 0


def test_a_checkpoint_carries_the_history_and_restores_bit_for_bit():
    n = 1500
    a = frictional_sim(1)
    a.run(2 * n)
    b = frictional_sim(1)
    b.run(n)
    saved = {k: np.array(v, copy=True) for k, v in b.checkpoint_arrays().items()}
    assert "contact_history" in saved and np.abs(saved["contact_history"]).max() > 0
    assert b.checkpoint_units()["contact_history"] == "cm"
    c = frictional_sim(1)
    c.restore(saved, n)
    c.run(n)
    for k, v in a.checkpoint_arrays().items():
        assert np.array_equal(v, c.checkpoint_arrays()[k]), k
    # without its history the same state goes on differently: the history is what the restore needs
    d = frictional_sim(1)
    d.restore({**saved, "contact_history": np.zeros_like(saved["contact_history"])}, n)
    d.run(n)
    assert not np.array_equal(a.gear, d.gear)


def test_a_checkpoint_history_is_validated():
    a = frictional_sim(1)
    a.run(500)
    saved = {k: np.array(v, copy=True) for k, v in a.checkpoint_arrays().items()}
    h = saved["contact_history"]
    bad = {"missing": {k: v for k, v in saved.items() if k != "contact_history"},
           "shape": {**saved, "contact_history": np.zeros((len(h) + 1, 2))},
           "nan": {**saved, "contact_history": np.full_like(h, np.nan)},
           "huge": {**saved, "contact_history": np.full_like(h, 1e3)}}
    for what, arrays in bad.items():
        with pytest.raises(InputError, match="contact_history"):
            a.validate_checkpoint_arrays(arrays, "checkpoint.h5")
    p = Simulation.from_config(TINY, threads=1)
    with pytest.raises(InputError, match="contact_history"):
        p.validate_checkpoint_arrays(saved, "checkpoint.h5")


def test_the_observables_and_the_api_see_the_frictional_forces():
    """Simulation.forces() (the API's own pair list, the run's history mapped onto it) equals the
    force of the step's own list at the same state: evaluate twice, the second on a fresh list."""
    a = frictional_sim(1)
    a.run(2000)
    f1, t1 = a.forces()
    a.stepper.nb_api.nl_ref[:] = np.inf
    f2, t2 = a.forces()
    np.testing.assert_array_equal(f1, f2)
    p = Simulation.from_config(TINY, threads=1)
    p.restore({k: np.array(v) for k, v in a.checkpoint_arrays().items() if k != "contact_history"}, a.step)
    fp, _ = p.forces()
    assert np.abs(fp - f1).max() > 0   # friction and damping change the forces at the same state


def two_grain_collision(over, speed=3.0, slide=0.0, steps=3000):
    """Two grains in free space meeting face to face at ±speed/2 (cm/s), the second one sliding
    along the face at ``slide`` (cm/s); beams undamped and energy-consistent (docs/MODEL.md §3).
    Returns the kinetic + beam energy (erg) before and after the collision."""
    sim = free_sim(2, size=(0.1, 0.14), seed=2, **{k.replace(".", "__"): v for k, v in
                                                   {"beams.gamma": 0.0, "beams.form": "consistent",
                                                    "time.dt": 4e-6, **over}.items()})
    P1, P2 = sim.scenario.grain_sizes
    pos, ang = sim.state.position.copy(), sim.state.angle.copy()
    vel = np.zeros_like(pos)
    pos[:4], ang[:4] = grain_layout(P1, (-0.5 * (P1 + 0.004), 0.0), 0.0)
    pos[4:8], ang[4:8] = grain_layout(P2, (0.5 * (P2 + 0.004), 0.0), 0.0)
    vel[:4] = (speed / 2, 0.0)
    vel[4:8] = (-speed / 2, slide)
    sim.set_state(position=pos, angle=ang, velocity=vel, angular_velocity=np.zeros(sim.n))
    e0 = kinetic_energy(sim) + sim.measure()[0]["beam_energy"]
    sim.run(steps)
    v, _ = sim.measure()
    assert v["n_contacts"] == 0          # apart again
    return e0, kinetic_energy(sim) + v["beam_energy"]


def test_energy_is_kept_without_dissipation_and_lost_with_damping_or_friction():
    """Kinetic + beam energy after the collision against before: kept to the model's residual
    without damping or friction (tests/test_integrator.py: < 5·10⁻⁴), lost with either, more with
    more damping."""
    e0, e1 = two_grain_collision({"contact.law": "frictional"})
    assert abs(e1 - e0) < 5e-4 * e0
    _, e_soft = two_grain_collision({"contact.law": "frictional", "contact.damping": 200.0})
    _, e_hard = two_grain_collision({"contact.law": "frictional", "contact.damping": 1000.0})
    assert e_hard < e_soft < 0.98 * e0
    s0, s1 = two_grain_collision({"contact.law": "frictional"}, slide=1.0)
    _, s_fric = two_grain_collision({"contact.law": "frictional", "contact.friction": 0.5,
                                     "contact.tangential_damping": 20.0}, slide=1.0)
    assert abs(s1 - s0) < 2e-3 * s0      # sliding: the corners' 2-D contacts, a larger residual
    assert s_fric < 0.99 * s0


def grain_on_a_tilted_floor(mu, tilt_deg, steps=1500):
    """A small grain resting on the flat top face of a large one held fixed (inverse mass 0), in
    free space; after it has settled under gravity normal to the face, gravity is turned by
    ``tilt_deg``. Returns how far (cm) the small grain's centre moves along the face in ``steps``
    steps of 2e-5 s."""
    sim = free_sim(2, size=(0.1, 0.4), seed=34, **{"contact__law": "frictional", "contact__friction": mu,
                                                   "contact__tangential_stiffness": 5e5,
                                                   "contact__tangential_damping": 2.0, "contact__damping": 500.0})
    sizes = sim.scenario.grain_sizes
    floor, top = (0, 1) if sizes[0] > sizes[1] else (1, 0)
    Pf, Ps = sizes[floor], sizes[top]
    assert Pf > 2.5 * Ps
    pos, ang = sim.state.position.copy(), sim.state.angle.copy()
    for g, centre in ((floor, (0.0, -0.5 * Pf)), (top, (-0.25 * Pf, 0.5 * Ps - 1e-4))):
        p, a = grain_layout(sizes[g], centre, 0.0)
        pos[4 * g:4 * g + 4], ang[4 * g:4 * g + 4] = p, a
    held = slice(4 * floor, 4 * floor + 4)
    sim.stepper.inv_mass[held] = 0.0
    sim.stepper.inv_inertia[held] = 0.0
    sim.set_state(position=pos, angle=ang, velocity=np.zeros_like(pos), angular_velocity=np.zeros(sim.n))
    g = 981.0
    sim.prm[K.P_GY] = -g
    sim.run(1500)                                   # settled on the face
    sim.prm[K.P_GX] = g * math.sin(math.radians(tilt_deg))
    sim.prm[K.P_GY] = -g * math.cos(math.radians(tilt_deg))
    sel = slice(4 * top, 4 * top + 4)
    x0 = sim.state.position[sel].mean(axis=0)
    sim.run(steps)
    assert np.all(sim.state.position[held] == pos[held])   # the floor held
    return float(sim.state.position[sel].mean(axis=0)[0] - x0[0])


def test_a_grain_sticks_below_the_friction_angle_and_slides_above():
    """tan⁻¹ 0.3 = 16.7°: at 8° the grain holds (the spring's creep only, |ξ| = m·g·sin α/k_t), at 30°
    it slides, as it does at 8° without friction: x = g(sin α − μ cos α)t²/2 along the face."""
    stick = grain_on_a_tilted_floor(0.3, 8.0)
    slide = grain_on_a_tilted_floor(0.3, 30.0)
    free = grain_on_a_tilted_floor(0.0, 8.0)
    t = 1500 * 2e-5
    assert abs(stick) < 1e-3
    assert slide > 0.5 * 0.5 * 981 * (math.sin(math.radians(30)) - 0.3 * math.cos(math.radians(30))) * t * t
    assert free > 0.5 * 0.5 * 981 * math.sin(math.radians(8)) * t * t


# ------------------------------------------------------------------------------------- config, δt
def test_the_keys_are_checked_against_the_law_and_the_model():
    with pytest.raises(InputError, match="contact.damping.*contact.law"):
        load_config(TINY, {"contact.damping": 10.0})
    with pytest.raises(InputError, match="contact.friction.*tangential"):
        load_config(TINY, {"contact.law": "frictional", "contact.friction": 0.3})
    with pytest.raises(InputError, match="contact.law.*'disks'"):
        load_config(TINY, {"contact.law": "frictional", "grains.shape": "disks"})
    with pytest.raises(InputError, match="contact.law"):
        load_config(TINY, {"contact.law": "sticky"})
    assert load_config(TINY, FRIC)["contact.law"] == "frictional"


def test_the_stability_check_knows_the_damping_and_the_tangential_spring():
    from drumsim.stability import resolve
    base = Simulation.from_config(TINY, threads=1).stability
    fr = frictional_sim(1).stability
    assert "contact tangential" in fr["dt_max_parts"] and "contact tangential" not in base["dt_max_parts"]
    assert fr["dt_max_parts"]["contact"] <= base["dt_max_parts"]["contact"]
    # a heavy damping bounds δt below the undamped contact limit, and "auto" follows it
    heavy = {**FRIC, "contact.damping": 2e5}
    hv = Simulation.from_config(TINY, overrides=heavy, threads=1, check_stability=False).stability
    assert hv["dt_max_parts"]["contact"] < 0.5 * base["dt_max_parts"]["contact"]
    auto = resolve(load_config(TINY, {**heavy, "time.dt": "auto"}))["time.dt"]
    plain = resolve(load_config(TINY, {"time.dt": "auto"}))["time.dt"]
    assert auto < plain and auto <= hv["dt_max"]
    with pytest.raises(InputError, match="time.dt"):
        Simulation.from_config(TINY, overrides={**heavy, "time.dt": 2e-5}, threads=1)


def test_cli_kill9_and_resume_is_bitwise_with_friction(tmp_path, monkeypatch):
    """The restart test of tests/test_restart.py (2n steps = n steps, kill -9, --resume, n steps)
    with the frictional law on: the contacts' history goes through the checkpoint."""
    import test_restart as R
    from conftest import TINY_SCHEDULE, set_args

    setting = set_args({**TINY_SCHEDULE, "schedule.stage_time": 0.06, **FRIC})
    monkeypatch.setitem(R.SCHEDULE, 1, (setting, 11000, 3000))
    a = R.straight(tmp_path, 1)
    b, stopped = R.interrupted(tmp_path, 1, R.signal.SIGKILL, min_step=4000)
    R.compare_runs(a, b, 11000)
    ck, _ = R.read_checkpoint(b)
    assert "contact_history" in ck and np.abs(ck["contact_history"]).max() > 0

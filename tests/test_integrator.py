"""The Gear integrator and the driven ring (issue 2, items 8.4 and 8.6).

Order of the scheme. One step of the 6-value Gear predictor–corrector on x'' = −ω²x is a linear map
of the stack; its principal eigenvalue differs from e^{iωδt} by O(h⁶) per step for c0 = 3/16 (and
O(h⁷) for 3/20), so a run from the exact stack has a global error O(h⁵) (O(h⁶)) at fixed T.
The drumsim start sets r3 = r4 = r5 = 0 (docs/MODEL.md §6). For x(0) = 1, v(0) = 0 the exact r3 and r5 are
0 anyway and r4 = h⁴/24 is wrong by O(h⁴): that start error dominates, and the global error is
O(h⁴). These are the bands asserted below; a wrong Pascal coefficient or corrector constant
drops the order to 2 or less. With nonzero initial velocities r3 = h³/6·x''' is wrong by O(h³),
which shows as an O(δt²) velocity (energy) offset made in the first steps: the energy tests
separate that start transient from the drift that follows.

Energy. A free grain with the energy-consistent beams and γ = 0 conserves kinetic + beam energy
(computed here from the state and the formula of docs/MODEL.md §6, not from the code's observables);
two grains colliding head-on along a line of symmetry conserve it too (a 1-D motion: the contact
force Y·Q of the approach distance alone is conservative).
"""

import math
from math import factorial

import numpy as np
import pytest

from conftest import free_sim, grain_layout, kinetic_energy, links_energy
from drumsim.models.common.drive import drive_body
from drumsim.integrate import C0_POSITION, C0_VELOCITY, corrector_coefficients, gear_oscillator


def fitted_order(dts, errs):
    return float(np.polyfit(np.log(dts), np.log(errs), 1)[0])


PASCAL = np.array([[math.comb(j, i) if j >= i else 0 for j in range(6)] for i in range(6)], float)
COEF = {c0: np.array([c0, 251 / 360, 1.0, 11 / 18, 1 / 6, 1 / 60]) for c0 in (C0_VELOCITY, C0_POSITION)}


def reference_oscillator(w, dt, nsteps, c0, exact_start):
    """The Gear scheme of docs/MODEL.md §6 written out independently (Pascal-matrix predictor, corrector
    from the acceleration at the predicted state) for x'' = −ω²x, x(0) = 1, v(0) = 0. Start: the
    exact stack r_k = h^k/k!·d^k cos/dt^k, or drumsim's (r2 from the force, r3..r5 = 0)."""
    r = np.zeros(6)
    for k in range(6 if exact_start else 3):
        r[k] = (w * dt) ** k / factorial(k) * math.cos(k * math.pi / 2)
    out = [r[0]]
    for _ in range(nsteps):
        r = PASCAL @ r
        delta = 0.5 * dt * dt * (-w * w * r[0]) - r[2]
        r = r + COEF[c0] * delta
        out.append(r[0])
    return np.array(out)


def test_corrector_coefficients():
    assert np.array_equal(corrector_coefficients(3 / 16), [3 / 16, 251 / 360, 1.0, 11 / 18, 1 / 6, 1 / 60])
    assert C0_VELOCITY == 3 / 16 and C0_POSITION == 3 / 20


@pytest.mark.parametrize("c0", [C0_VELOCITY, C0_POSITION])
def test_gear_oscillator_global_order(c0):
    """gear_oscillator (drumsim's start): error at T = 10/ω against cos(ωT) is O(δt⁴)."""
    w, T = 1.0, 10.0            # ωT = 10 rad: neither the phase nor the amplitude error is hidden
    ns = np.array([200, 400, 800, 1600])
    dts = T / ns
    errs = np.array([abs(gear_oscillator(w, dt, n, c0)[-1] - math.cos(w * T)) for dt, n in zip(dts, ns)])
    x = gear_oscillator(w, dts[-1], ns[-1], c0)
    assert len(x) == ns[-1] + 1 and x[0] == 1.0
    assert np.allclose(x, np.cos(w * dts[-1] * np.arange(ns[-1] + 1)), atol=1e-9)
    p = fitted_order(dts, errs)
    assert 3.7 < p < 4.7, (p, errs)
    assert errs[-1] < 1e-9


@pytest.mark.parametrize("c0, lo, hi", [(C0_VELOCITY, 4.7, 5.4), (C0_POSITION, 5.5, 6.5)])
def test_gear_order_from_exact_start(c0, lo, hi):
    """From the exact stack the scheme's own order shows: 5 for c0 = 3/16, 6 for c0 = 3/20. (So the
    order 4 above is the start's, as the module docstring explains; together with the step-for-step
    equality to the reference this pins down the band asserted for gear_oscillator.)"""
    w, T = 1.0, 10.0
    ns = np.array([100, 200, 400, 800])
    dts = T / ns
    errs = np.array([abs(reference_oscillator(w, dt, n, c0, True)[-1] - math.cos(w * T)) for dt, n in zip(dts, ns)])
    p = fitted_order(dts, errs)
    assert lo < p < hi, (p, errs)


@pytest.mark.parametrize("c0", [C0_VELOCITY, C0_POSITION])
def test_gear_oscillator_is_the_designed_scheme(c0):
    """integrate.gear_oscillator follows the reference scheme step for step (round-off only): a
    wrong Pascal entry, corrector constant or start value shows here at once."""
    for dt in (0.05, 0.2):
        x = gear_oscillator(1.3, dt, 300, c0)
        ref = reference_oscillator(1.3, dt, 300, c0, exact_start=False)
        assert np.allclose(x, ref, rtol=0, atol=1e-13)


def test_drive_body_is_the_clockwise_circle():
    """_drive_body: rotation by −phase about the centre: r = R(−φ) r0, every derivative of the
    Gear stack as for z(t) = z0 e^{−iΩt} (z^{(k)} = (−iΩ)^k z), angle φ0 − phase, spin −Ω."""
    rng = np.random.default_rng(1)
    dt = 2e-5
    for _ in range(20):
        ref = np.array([*rng.uniform(-2, 2, 2), rng.uniform(-3, 3)])
        phase = rng.uniform(0, 20)
        omega = rng.uniform(0.1, 2.0)
        g = np.zeros((6, 1, 3))
        drive_body(g, 0, ref, phase, omega, dt)
        z = (ref[0] + 1j * ref[1]) * np.exp(-1j * phase)
        for k in range(6):
            zk = (-1j * omega) ** k * z * dt ** k / factorial(k)
            assert g[k, 0, 0] == pytest.approx(zk.real, abs=1e-15 * max(1.0, abs(zk)) + 1e-300)
            assert g[k, 0, 1] == pytest.approx(zk.imag, abs=1e-15 * max(1.0, abs(zk)) + 1e-300)
        assert g[0, 0, 2] == pytest.approx(ref[2] - phase, abs=1e-14)
        assert g[1, 0, 2] == pytest.approx(-omega * dt, rel=1e-15)
        assert np.all(g[2:, 0, 2] == 0.0)
        # the velocity is Ω·(y, −x): clockwise
        v = g[1, 0, :2] / dt
        assert np.allclose(v, omega * np.array([g[0, 0, 1], -g[0, 0, 0]]), rtol=1e-13, atol=1e-15)


def test_ring_motion_in_a_run():
    """In a run, driven wall bodies follow the circle with the phase ∫Ω dt of the schedule (tiny:
    settle at Ω = 0, relax and stage 0 at 0.5, stage 1 at 1.3 1/s), velocity Ω·(y, −x)."""
    from conftest import TINY, TINY_SCHEDULE
    from drumsim.simulation import Simulation

    sim = Simulation.from_config(TINY, overrides=TINY_SCHEDULE, threads=1)
    sp = sim.bodies.species
    drv = np.nonzero(sp == 3)[0]
    ref = sim.state.position[drv]
    a0 = sim.state.angle[drv]
    dt = sim.dt
    sim.run(3500)
    phase = (0.0 * 1000 + 0.5 * 2000 + 1.3 * 500) * dt
    assert sim.drum_angle == pytest.approx(phase, rel=1e-12)
    st = sim.state
    z = (ref[:, 0] + 1j * ref[:, 1]) * np.exp(-1j * phase)
    assert np.allclose(st.position[drv, 0], z.real, atol=1e-13)
    assert np.allclose(st.position[drv, 1], z.imag, atol=1e-13)
    assert np.allclose(st.angle[drv], a0 - phase, atol=1e-13)
    assert np.allclose(st.velocity[drv], 1.3 * np.c_[z.imag, -z.real], rtol=1e-12, atol=1e-13)
    assert np.allclose(st.angular_velocity[drv], -1.3, rtol=1e-13)
    assert sim.omega == 1.3


# ----------------------------------------------------------------------------------- energy
CONSERVATIVE = {"beams__form": "consistent", "beams__gamma": 0.0}


def deformed_grain(sim, rng, vel_scale):
    P = sim.scenario.grain_sizes[0]
    pos = sim.state.position
    ang = sim.state.angle
    vel = np.zeros_like(pos)
    om = np.zeros(sim.n)
    p4, a4 = grain_layout(P, (0.1, -0.05), 0.3)
    pos[:4] = p4 + rng.uniform(-0.01, 0.01, (4, 2)) * P
    ang[:4] = a4 + rng.uniform(-0.03, 0.03, 4)
    vel[:4] = vel_scale * rng.uniform(-5, 5, (4, 2))
    om[:4] = vel_scale * rng.uniform(-50, 50, 4)
    sim.set_state(position=pos, angle=ang, velocity=vel, angular_velocity=om)


def energy_history(dt, vel_scale, T, seed=1):
    sim = free_sim(1, time__dt=dt, **CONSERVATIVE)
    deformed_grain(sim, np.random.default_rng(seed), vel_scale)
    def tot():
        st = sim.state
        return kinetic_energy(sim) + links_energy(st.position, st.angle, sim.link_ij, sim.link_par)
    e = [tot()]
    n = int(round(T / dt))
    for _ in range(n):
        sim.run(1)
        e.append(tot())
    e = np.array(e)
    assert np.all(np.isfinite(e))
    # the free grain keeps its momentum and stays away from everything else
    assert np.abs(sim.state.velocity[4:]).max() < 1e-9
    return e


def test_free_grain_from_rest_conserves_energy():
    """Deformed grain released at rest: max |E(t) − E0| is small and shrinks by ≥ 10 when δt halves
    (≈ 2⁴: fourth-order start, fifth-order propagation)."""
    T = 0.004
    e1 = energy_history(4e-6, 0.0, T)
    e2 = energy_history(2e-6, 0.0, T)
    d1 = np.abs(e1 - e1[0]).max()
    d2 = np.abs(e2 - e2[0]).max()
    assert e1[0] > 1.0 and e1[0] == pytest.approx(e2[0], rel=1e-14)
    assert d2 < 1e-6 * e2[0]
    assert d1 / d2 > 10.0, (d1, d2)


def test_free_grain_with_velocities_conserves_energy():
    """Random deformation and velocities (translation, spin, vibration): the start leaves an O(δt²)
    offset (ratio ≈ 4 when δt halves), after which the drift over the rest of the run shrinks by
    ≥ 16 (order ≥ 4)."""
    T = 0.004
    e1 = energy_history(4e-6, 1.0, T)
    e2 = energy_history(2e-6, 1.0, T)
    d1 = np.abs(e1 - e1[0]).max()
    d2 = np.abs(e2 - e2[0]).max()
    assert d2 < 1e-4 * e2[0]
    assert 3.0 < d1 / d2 < 6.0, (d1, d2)
    # drift after the first tenth of the run
    k1, k2 = len(e1) // 10, len(e2) // 10
    r1 = np.abs(e1[k1:] - e1[k1]).max()
    r2 = np.abs(e2[k2:] - e2[k2]).max()
    assert r2 < 1e-6 * e2[0]
    assert r1 / r2 > 16.0, (r1, r2)


def head_on(dt, T=0.004, v=3.0, sep=0.004):
    """Two aligned grains of different sizes on y = 0 approaching at ±v, gap ``sep`` (cm)."""
    sim = free_sim(2, size=(0.1, 0.14), seed=2, time__dt=dt, **CONSERVATIVE)
    P1, P2 = sim.scenario.grain_sizes
    pos = sim.state.position
    ang = sim.state.angle
    vel = np.zeros_like(pos)
    pos[:4], ang[:4] = grain_layout(P1, (-0.5 * (P1 + sep), 0.0), 0.0)
    pos[4:8], ang[4:8] = grain_layout(P2, (0.5 * (P2 + sep), 0.0), 0.0)
    vel[:4] = (v, 0.0)
    vel[4:8] = (-v, 0.0)
    sim.set_state(position=pos, angle=ang, velocity=vel, angular_velocity=np.zeros(sim.n))
    m = sim.bodies.mass
    f_start = np.sum(sim.forces()[0][4:8], axis=0)
    n = int(round(T / dt))
    e, p, nc = [], [], []
    for _ in range(n + 1):
        st = sim.state
        e.append(kinetic_energy(sim) + links_energy(st.position, st.angle, sim.link_ij, sim.link_par))
        p.append(np.sum(m[:8, None] * st.velocity[:8], axis=0))
        sim.run(1)
        nc.append(sim.measure()[0]["n_contacts"])
    f_end = np.sum(sim.forces()[0][4:8], axis=0)     # contact force on grain 2 (its beams cancel)
    return np.array(e), np.array(p), np.array(nc), f_start, f_end, sim


def test_head_on_collision_conserves_energy_and_momentum():
    """Before and after the collision (no contact energy then) kinetic + beam energy agree to
    ~2·10⁻⁴; momentum is exact. The small residual does not shrink with δt: it is the model's, not
    the integrator's. Only the face triangles' contact is one-dimensional; the corners of the
    smaller grain (on its top and bottom triangles) also overlap the larger grain's face triangle
    and those triangles move and turn in 2-D, where F = −Y·Q·∇Q/|∇Q| is not a gradient field."""
    runs = {dt: head_on(dt) for dt in (4e-6, 2e-6, 1e-6)}
    rel = {}
    for dt, (e, p, nc, f0, f1, sim) in runs.items():
        assert np.abs(f0).max() < 1e-9 and np.abs(f1).max() < 1e-9   # apart at both ends (beams: round-off)
        assert nc.max() >= 1 and nc[-1] == 0                         # and in contact between
        v_end = sim.state.velocity
        assert np.mean(v_end[:4, 0]) < -2.0 and np.mean(v_end[4:8, 0]) > 2.0     # bounced back
        pscale = 0.12 * 3.0
        assert np.abs(p - p[0]).max() < 1e-12 * pscale
        rel[dt] = (e[-1] - e[0]) / e[0]
        # motion stays on the symmetry line
        assert np.abs(sim.state.position[:8, 1].reshape(2, 4).mean(axis=1)).max() < 1e-12
    assert max(abs(r) for r in rel.values()) < 5e-4, rel
    # converged in δt (the δt-dependent part shrinks ≥ 3× per halving) to a residual ≠ 0
    d1 = abs(rel[4e-6] - rel[2e-6])
    d2 = abs(rel[2e-6] - rel[1e-6])
    assert d2 < d1 / 3 + 1e-9 and d2 < 0.1 * abs(rel[1e-6]), rel


# ----------------------------------------------------------------------------------- the engine's corrector
# Gear's 6-value corrector for second-order equations r'' = f(r, r') (Gear 1966, ANL 7126; Allen &
# Tildesley, Computer Simulation of Liquids, Table E.2): c = (3/16, 251/360, 1, 11/18, 1/6, 1/60).
# 3/20 replaces 3/16 only when f does not depend on r' (the paper's beams and the disks' dashpots do).
GEAR_TABLE_VELOCITY_FORCES = (3 / 16, 251 / 360, 1.0, 11 / 18, 1 / 6, 1 / 60)


def engine_oscillator_exact_start(coef, w, dt, nsteps):
    """x'' = −ω²x from the exact stack of cos ωt with the engine's own predict/correct kernels and
    the corrector coefficients ``coef``; returns x(nsteps·dt)."""
    from drumsim.integrate import correct, predict

    gear = np.zeros((6, 1, 3))
    for k in range(6):
        gear[k, 0, 0] = (w * dt) ** k / factorial(k) * math.cos(k * math.pi / 2)
    force = np.zeros((1, 3))
    one = np.ones(1)
    for _ in range(nsteps):
        predict(gear)
        force[0, 0] = -w * w * gear[0, 0, 0]
        correct(gear, force, one, one, 0.5 * dt * dt, coef)
    return gear[0, 0, 0]


@pytest.mark.parametrize("config", ["tiny.toml", "paper.toml", "compare/disks.toml", "compare/compound.toml"])
def test_the_engine_corrects_with_gears_coefficients_for_velocity_dependent_forces(config):
    """The corrector a run uses (the Stepper's coef, from time.gear_c0 by default) is Gear's table for
    forces that depend on velocities, and shows that scheme's order: 5 from an exact start on a
    harmonic oscillator (3/20 would give 6, test_gear_order_from_exact_start). Switching the default
    of time.gear_c0 to 3/20 fails here."""
    from drumsim.config import load_config
    from conftest import CONFIGS

    cfg = load_config(CONFIGS / config)
    assert cfg["time.gear_c0"] == 3 / 16
    if config == "tiny.toml":       # the stepper of a built run (the others build the same way)
        from drumsim.simulation import Simulation
        coef = Simulation.from_config(CONFIGS / config, threads=1).stepper.coef
    else:                           # what models/base.py's Stepper takes
        coef = corrector_coefficients(cfg["time.gear_c0"])
    assert np.array_equal(coef, GEAR_TABLE_VELOCITY_FORCES)
    w, T = 1.0, 10.0
    ns = np.array([100, 200, 400, 800])
    errs = np.array([abs(engine_oscillator_exact_start(coef, w, T / n, n) - math.cos(w * T)) for n in ns])
    p = fitted_order(T / ns, errs)
    assert 4.7 < p < 5.4, (p, errs)

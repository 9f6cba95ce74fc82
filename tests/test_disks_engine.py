"""The disk models inside the engine (engine_disks.py, scenario_disks.py, through ``Simulation``).

The force kernels themselves are tested in test_disks.py; here the question is whether the drivers
assemble them right: m_eff of pairs and of wall disks, signs of the scattered and gathered rows,
the Coulomb cap, the compound grains' springs, locked spin and torque couple, the ring drive,
restarts. References are written out here or come from forces/disks.py's scalar kernels (tested
against independent ODEs there), never from the engine.

Small hand-made scenarios go through the real ``Simulation`` by replacing ``simulation.build``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from drumsim.models.common import constants as K
from drumsim import simulation as S
from drumsim.errors import InputError
from drumsim.models.disks.forces import (compound_layout, compound_spin, compound_torque_forces,
                                  disk_pair_force, disk_restitution, spring_force)
from drumsim import models
from drumsim.models.base import Scenario

from conftest import CONFIGS, resolved_config

DISKS = CONFIGS / "compare" / "disks.toml"
COMPOUND = CONFIGS / "compare" / "compound.toml"
Y, GN, GS, MU = 2e7, 2000.0, 500.0, 0.5
RHO = 12.0
G = 981.0

# Ω = 0 throughout, no settling drag: a still ring for hand-made scenarios
# (material and step pinned: retuning the shipped configs must not move these tests)
STILL = {"schedule.omega_min": 0.0, "schedule.omega_max": 0.0, "schedule.branches": "up",
         "schedule.settle_time": 0.0, "schedule.relax_time": 0.0, "schedule.stage_time": 100.0,
         "time.dt": 2e-5}


# ------------------------------------------------------------------------------------------ helpers
def disk_bodies(free_pos, free_r, wall_pos=(), wall_r=0.075, compound=None):
    """A Scenario of free disks (grain k = body k), optional compound grains appended as
    ``compound = [(centre, P, angle), …]`` (5 bodies each), then driven wall disks."""
    pos, rad, mass, inertia, grain, size = [], [], [], [], [], []
    links, pars, sizes = [], [], []
    for k, (p, r) in enumerate(zip(free_pos, free_r)):
        m = RHO * math.pi * r * r
        pos.append([p[0], p[1], 0.0]), rad.append(r), mass.append(m), inertia.append(0.5 * m * r * r)
        grain.append(k), size.append(2 * r), sizes.append(2 * r)
    g0 = len(free_pos)
    for j, (c, P, ang) in enumerate(compound or []):
        lay = compound_layout(P, RHO)
        R = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
        first = len(pos)
        for a in range(5):
            q = np.asarray(c) + R @ lay.offsets[a]
            pos.append([q[0], q[1], ang]), rad.append(lay.radius[a]), mass.append(lay.mass[a])
            inertia.append(0.0), grain.append(g0 + j), size.append(P)
        for (a, b), L0 in zip(lay.springs, lay.rest_length):
            links.append([first + a, first + b])
            pars.append([K.LINK_SPRING, L0, 2e5, 10.0, 0, 0, 0, 0, 0])
        sizes.append(P)
    nfree = len(pos)
    for p in wall_pos:
        m = RHO * math.pi * wall_r ** 2
        pos.append([p[0], p[1], 0.0]), rad.append(wall_r), mass.append(m), inertia.append(0.5 * m * wall_r ** 2)
        grain.append(-1), size.append(2 * wall_r)
    n = len(pos)
    species = np.full(n, K.SPECIES_GRAIN_DISK, dtype=np.int64)
    species[nfree:] = K.SPECIES_WALL_DRIVEN
    pos = np.array(pos, dtype=float)
    driven = np.arange(nfree, n, dtype=np.int64)
    return Scenario(mass=np.array(mass), inertia=np.array(inertia), grain=np.array(grain, dtype=np.int64),
                    species=species, vertices=np.zeros((n, 3, 2)), radius=np.array(rad),
                    size=np.array(size), position=pos,
                    link_ij=np.array(links, dtype=np.int64).reshape(-1, 2),
                    link_par=np.array(pars, dtype=float).reshape(-1, 9), driven=driven,
                    drive_ref=pos[driven].copy(), n_grains=g0 + len(compound or []), drum_radius=2.0,
                    grain_sizes=np.array(sizes))


def custom_sim(monkeypatch, sc, shape="disks", threads=1, parallel=None, gravity=True, **over):
    real_get = models.get
    monkeypatch.setattr(models, "get", lambda name: dataclasses.replace(real_get(name), build=lambda cfg, rng: sc))
    cfg = DISKS if shape == "disks" else COMPOUND
    sim = S.Simulation.from_config(cfg, overrides={**STILL, **over}, threads=threads, parallel=parallel)
    if not gravity:
        sim.prm[K.P_GY] = 0.0
        sim.set_state()  # restart the Gear stack from the forces without gravity
    return sim


def ring(n=80, dw=0.15, R=2.0):
    beta = 2 * math.pi * np.arange(n) / n
    return np.stack([(R - dw / 2) * np.cos(beta), (R - dw / 2) * np.sin(beta)], axis=1)


def cross(ax, ay, bx, by):
    return ax * by - ay * bx


def balance(sim):
    """Net force (dyn) and net torque about the origin (dyn·cm) of Simulation.forces(), and their
    scales (sums of magnitudes)."""
    f, t = sim.forces()
    p = sim.state.position
    F = f.sum(axis=0)
    L = np.sum(cross(p[:, 0], p[:, 1], f[:, 0], f[:, 1])) + t.sum()
    scale_f = np.abs(f).sum()
    scale_t = np.sum(np.abs(cross(p[:, 0], p[:, 1], f[:, 0], f[:, 1]))) + np.abs(t).sum()
    return F, L, scale_f, scale_t


# ------------------------------------------------------------------------------------------ restitution
@pytest.mark.parametrize("r1, r2, v", [(0.05, 0.05, 20.0), (0.05, 0.09, 60.0)])
def test_restitution_of_two_disks_in_the_engine(monkeypatch, r1, r2, v):
    gap = 0.004
    sc = disk_bodies([(-r1 - gap, 0.3), (r2 + gap, 0.3)], [r1, r2])
    sim = custom_sim(monkeypatch, sc, gravity=False, **{"time.dt": 2e-6})
    m1, m2 = sim.bodies.mass[:2]
    vel = np.zeros((2, 2))
    vel[0, 0] = v * m2 / (m1 + m2)
    vel[1, 0] = -v * m1 / (m1 + m2)
    sim.set_state(velocity=vel)
    sim.run(int(round(3 * gap / v / 2e-6)) + 2000)
    f, _ = sim.forces()
    assert np.all(f == 0.0)                       # apart again
    u = sim.state.velocity
    e = -(u[1, 0] - u[0, 0]) / (vel[1, 0] - vel[0, 0])
    e_ref = disk_restitution(m1 * m2 / (m1 + m2), v, Y, GN)
    assert e == pytest.approx(e_ref, abs=2e-3)
    assert np.abs(u[:, 1]).max() < 1e-9 and np.abs(sim.state.angular_velocity[:2]).max() < 1e-9
    # the momentum of the pair is conserved
    assert abs(m1 * u[0, 0] + m2 * u[1, 0]) < 1e-10 * m1 * v


@pytest.mark.parametrize("dt, tol", [(2e-6, 4e-3), (2e-5, 0.04)])
def test_restitution_on_a_wall_disk_uses_the_grain_mass(monkeypatch, dt, tol):
    # m_eff = m for a driven wall disk (inverse mass 0); at the production δt, Gear resolves the
    # contact (ω_c·δt ≈ 0.12) to 2 % of e; the error is first order in δt (the dashpot force jumps
    # at the onset of contact)
    r, v, gap = 0.05, 40.0, 0.004
    sc = disk_bodies([(0.0, 0.0)], [r], wall_pos=[(r + 0.075 + gap, 0.0)])
    sim = custom_sim(monkeypatch, sc, gravity=False, **{"time.dt": dt})
    sim.set_state(velocity=np.array([[v, 0.0], [0.0, 0.0]]))
    sim.run(int(round(8e-3 / dt)))
    m = sim.bodies.mass[0]
    e = -sim.state.velocity[0, 0] / v
    e_ref = disk_restitution(m, v, Y, GN)
    assert abs(e - e_ref) < tol * e_ref
    assert abs(e - disk_restitution(0.5 * m, v, Y, GN)) > 0.1 * e_ref
    assert np.all(sim.state.position[1] == sc.position[1, :2])   # the wall disk did not move


# ------------------------------------------------------------------------------------------ Coulomb cap
@pytest.mark.parametrize("vt", [0.05, 0.3, 30.0])
def test_coulomb_cap_and_viscous_shear_in_the_engine(monkeypatch, vt):
    r1, r2, xi = 0.06, 0.08, 1e-4
    d = r1 + r2 - xi
    sc = disk_bodies([(0.0, 0.0), (d, 0.0)], [r1, r2])
    sim = custom_sim(monkeypatch, sc, gravity=False)
    w1 = 3.0
    sim.set_state(velocity=np.array([[0.0, 0.0], [0.0, vt]]), angular_velocity=np.array([w1, 0.0]))
    f, t = sim.forces()
    m1, m2 = sim.bodies.mass
    meff = m1 * m2 / (m1 + m2)
    fn = Y * xi ** 1.5                     # no normal velocity
    a1, a2 = r1 - xi / 2, r2 - xi / 2
    # disk 1 is i with n = (r_i - r_j)/d = (-1, 0), t = z x n = (0, -1)
    vrel_t = (vt - 0.0) * (-1.0) + a1 * w1     # (v_j - v_i).t + a_i w_i + a_j w_j
    fs = math.copysign(min(meff * GS * abs(vrel_t), MU * fn), vrel_t)
    assert f[0, 0] == pytest.approx(-fn, rel=1e-12)
    assert f[0, 1] == pytest.approx(-fs, rel=1e-12)
    assert f[1] == pytest.approx(-f[0], rel=1e-12)
    assert t[0] == pytest.approx(-a1 * fs, rel=1e-12)
    assert t[1] == pytest.approx(-a2 * fs, rel=1e-12)
    capped = meff * GS * abs(vrel_t) > MU * fn
    assert capped == (vt > 1.0)             # the cases cover both branches
    if capped:
        assert abs(f[0, 1]) == pytest.approx(MU * abs(f[0, 0]), rel=1e-12)


@pytest.mark.parametrize("omega", [1e-3, 1.0])
def test_wall_friction_under_the_moving_ring_follows_the_law(monkeypatch, omega):
    """A disk resting on the bottom wall disk (gravity on) while the ring turns at Ω: after a step
    the wall disk moves at Ω·(y, −x) and spins at −Ω, and forces() on the grain disk is the contact
    law written out here (docs: forces/disks.py): F_N = Y ξ^3/2 + m γ_N ξ̇ along n, F_S =
    sign(v_t)·min(m γ_S |v_t|, μ F_N) along t, v_t = (v_w − v)·t + a ω + a_w ω_w with the wall
    disk's own velocity and spin, plus m·g. Ω = 1e-3 1/s is the viscous branch, Ω = 1 the Coulomb
    cap (a sign of the wall torque, the earlier check, passes with the wall's motion left out)."""
    r, rw, xi = 0.05, 0.075, 1e-4
    wall = ring()                                  # the bottom wall disk is number 60, at (0, −1.925)
    bottom = int(np.argmin(wall[:, 1]))
    sc = disk_bodies([(wall[bottom, 0], wall[bottom, 1] + r + rw - xi)], [r], wall_pos=wall)
    sim = custom_sim(monkeypatch, sc, **{"schedule.omega_min": omega, "schedule.omega_max": omega})
    sim.run(1)
    st = sim.state
    w = 1 + bottom
    p, v, om = st.position, st.velocity, st.angular_velocity
    assert sim.omega == omega
    assert np.allclose(v[w], omega * np.array([p[w, 1], -p[w, 0]]), rtol=1e-12) and om[w] == pytest.approx(-omega, rel=1e-12)
    m = sim.bodies.mass[0]
    d = p[0] - p[w]
    dist = math.hypot(*d)
    n = d / dist                                   # from the wall disk to the grain disk
    t = np.array([-n[1], n[0]])
    ov = r + rw - dist
    a, aw = r - ov / 2, rw - ov / 2
    dv = v[w] - v[0]
    fn = max(0.0, Y * ov ** 1.5 + m * GN * (dv @ n))
    vt = dv @ t + a * om[0] + aw * om[w]
    fs = math.copysign(min(m * GS * abs(vt), MU * fn), vt)
    capped = m * GS * abs(vt) > MU * fn
    assert capped == (omega > 0.1)                 # the two cases cover both branches
    assert abs(vt) > 0.5 * omega * rw              # the wall's motion is what slips
    f, tq = sim.forces()
    expect = fn * n + fs * t + np.array([0.0, -G * m])
    assert np.allclose(f[0], expect, rtol=0, atol=1e-12 * fn)
    assert tq[0] == pytest.approx(-a * fs, rel=1e-12)
    assert tq[w] == pytest.approx(-aw * fs, rel=1e-12)


# ------------------------------------------------------------------------------------------ balance
def _random_disk_pile(rng, n=40):
    pos, rad = [], []
    while len(pos) < n:
        p = rng.uniform(-0.9, 0.9, 2)
        r = rng.uniform(0.05, 0.1)
        # overlaps of up to 5 % of the radii, never deeper
        if all(np.hypot(*(p - q)) > 0.95 * (r + s) for q, s in zip(pos, rad)):
            pos.append(p)
            rad.append(r)
    return pos, rad


def test_disk_forces_balance_momentum_and_match_the_kernels(monkeypatch):
    rng = np.random.default_rng(5)
    pos, rad = _random_disk_pile(rng)
    wall = ring(40, 0.15, 1.05)  # a ring that the pile presses on
    sc = disk_bodies(pos, rad, wall_pos=wall)
    sim = custom_sim(monkeypatch, sc, gravity=False)
    n = sc.n_bodies
    vel = rng.normal(0, 20, (n, 2))
    w = rng.normal(0, 50, n)
    vel[len(pos):] = 0.0
    w[len(pos):] = 0.0
    sim.set_state(velocity=vel, angular_velocity=w)
    F, L, sf, st = balance(sim)
    assert np.abs(F).max() < 1e-13 * sf and abs(L) < 1e-13 * st
    # reference: the scalar kernel over all pairs (walls as infinite masses)
    f, t = sim.forces()
    ref_f = np.zeros((n, 2))
    ref_t = np.zeros(n)
    m = np.where(sc.species == K.SPECIES_WALL_DRIVEN, np.inf, sc.mass)
    ncontacts = 0
    for i in range(n):
        for j in range(i + 1, n):
            if sc.grain[i] == sc.grain[j]:
                continue
            fx, fy, ti, tj, ov = disk_pair_force(*sc.position[i, :2], *vel[i], w[i], rad_of(sc, i), m[i],
                                                 *sc.position[j, :2], *vel[j], w[j], rad_of(sc, j), m[j],
                                                 Y, GN, GS, MU)
            ncontacts += ov > 0
            ref_f[i] += (fx, fy)
            ref_f[j] -= (fx, fy)
            ref_t[i] += ti
            ref_t[j] += tj
    assert ncontacts > 20
    assert np.allclose(f, ref_f, rtol=0, atol=1e-10 * np.abs(ref_f).max())
    assert np.allclose(t, ref_t, rtol=0, atol=1e-10 * np.abs(ref_t).max())


def rad_of(sc, i):
    return float(sc.radius[i])


def _compound_pile(rng, n=12):
    """n compound grains of side ≈ 0.15 cm on a grid slightly tighter than their size: they press
    on their neighbours corner to corner."""
    grains = []
    for k in range(n):
        c = np.array([(k % 4) - 1.5, (k // 4) - 1.0]) * 0.146 + rng.normal(0, 0.002, 2)
        grains.append((c, rng.uniform(0.145, 0.155), rng.uniform(-0.1, 0.1)))
    return grains


def test_compound_forces_balance_and_match_the_kernels(monkeypatch):
    rng = np.random.default_rng(11)
    grains = _compound_pile(rng)
    sc = disk_bodies([], [], wall_pos=ring(30, 0.15, 0.45), compound=grains)
    sim = custom_sim(monkeypatch, sc, shape="compound", gravity=False)
    n = sc.n_bodies
    nd = 5 * len(grains)
    pos = sc.position[:, :2] + np.r_[rng.normal(0, 0.003, (nd, 2)), np.zeros((n - nd, 2))]  # strained
    vel = np.r_[rng.normal(0, 10, (nd, 2)), np.zeros((n - nd, 2))]
    sim.set_state(position=pos, velocity=vel)
    F, L, sf, st = balance(sim)
    assert np.abs(F).max() < 1e-13 * sf and abs(L) < 1e-13 * st
    f, t = sim.forces()
    assert np.all(t[:nd] == 0.0)          # the contact torques went to the grains as couples
    # reference from the kernels: springs, contacts with the grain's ω, the torque as a couple
    x, y = pos[:, 0].copy(), pos[:, 1].copy()
    vx, vy = vel[:, 0].copy(), vel[:, 1].copy()
    m = sc.mass
    spin = np.zeros(n)
    for g in range(len(grains)):
        spin[5 * g:5 * g + 5] = compound_spin(x, y, vx, vy, m, 5 * g, 5)[4]
    minf = np.where(sc.species == K.SPECIES_WALL_DRIVEN, np.inf, m)
    ref = np.zeros((n, 2))
    tau = np.zeros(n)
    ncontacts = 0
    for i in range(n):
        for j in range(i + 1, n):
            if sc.grain[i] == sc.grain[j]:
                continue
            fx, fy, ti, tj, ov = disk_pair_force(x[i], y[i], vx[i], vy[i], spin[i], sc.radius[i], minf[i],
                                                 x[j], y[j], vx[j], vy[j], spin[j], sc.radius[j], minf[j],
                                                 Y, GN, GS, MU)
            ncontacts += (ov > 0) and i < nd and j < nd
            ref[i] += (fx, fy)
            ref[j] -= (fx, fy)
            tau[i] += ti
            tau[j] += tj
    for (a, b), p in zip(sc.link_ij, sc.link_par):
        fx, fy = spring_force(x[a], y[a], vx[a], vy[a], x[b], y[b], vx[b], vy[b], p[1], p[2], p[3])
        ref[a] += (fx, fy)
        ref[b] -= (fx, fy)
    fxs, fys = np.zeros(n), np.zeros(n)
    for g in range(len(grains)):
        compound_torque_forces(x, y, m, 5 * g, 5, tau[5 * g:5 * g + 5].sum(), fxs, fys)
    ref[:, 0] += fxs
    ref[:, 1] += fys
    assert ncontacts >= 10
    assert np.allclose(f, ref, rtol=0, atol=1e-10 * np.abs(ref).max())
    assert np.allclose(t[nd:], tau[nd:], rtol=0, atol=1e-10 * np.abs(tau).max())


def test_serial_and_parallel_drivers_agree(monkeypatch):
    # compound grains inside a ring: grain–grain and grain–wall pairs and springs. (The compound
    # stepper takes grain g to be bodies 5g … 5g + 4: free disks do not belong in its scenario, and
    # the parallel step refuses a ring disk inside a grain's range; test_disks_parallel.py holds
    # the disks model's parallel step too.)
    rng = np.random.default_rng(3)
    grains = [(c + np.array([0.0, -0.3]), P, a) for c, P, a in _compound_pile(rng, 12)]
    sc = disk_bodies([], [], wall_pos=ring(40, 0.15, 1.1), compound=grains)
    nfree = sc.n_bodies - 40
    vel = np.r_[np.random.default_rng(1).normal(0, 10, (nfree, 2)), np.zeros((40, 2))]
    sims = [custom_sim(monkeypatch, sc, shape="compound", threads=2, parallel=par) for par in (False, True)]
    for sim in sims:
        sim.set_state(velocity=vel)   # evaluates the forces on the API pair list
        b = sim.nb_api
        assert np.count_nonzero(b.pair_out[:b.nl_int[0], 4]) >= 15
        sim.run(20)
    a, b = sims[0].gear, sims[1].gear
    assert sims[1].parallel and not sims[0].parallel
    assert np.allclose(a, b, rtol=1e-9, atol=1e-12 * np.abs(a).max())
    assert np.allclose(sims[0].force_buf, sims[1].force_buf, rtol=1e-9, atol=1e-9 * np.abs(a).max())


# ------------------------------------------------------------------------------------------ slopes
def _row(alpha, length=2.0, rw=1.0, spacing=0.02):
    """Centres of fixed disks of radius rw whose tops form a line through the origin descending at
    alpha toward +x; and the unit vectors (along the slope downhill, outward normal)."""
    t = np.array([math.cos(alpha), -math.sin(alpha)])
    nrm = np.array([math.sin(alpha), math.cos(alpha)])
    s = np.arange(-0.5, length, spacing)
    return [tuple(si * t - rw * nrm) for si in s], t, nrm


def _slide(monkeypatch, alpha_deg, mu, compound=False, T0=0.02, T1=0.05):
    a = math.radians(alpha_deg)
    rows, t, nrm = _row(a)
    if compound:
        P = 0.16
        c = (P / 2 + 1e-4) * nrm
        sc = disk_bodies([], [], wall_pos=rows, wall_r=1.0, compound=[(c, P, -a)])
        shape = "compound"
    else:
        r = 0.05
        sc = disk_bodies([tuple((r + 1e-4) * nrm)], [r], wall_pos=rows, wall_r=1.0)
        shape = "disks"
    sim = custom_sim(monkeypatch, sc, shape=shape, **{"disks.mu": mu})
    nb = 5 if compound else 1
    m = sim.bodies.mass[:nb]

    def com_velocity():
        return (m[:, None] * sim.state.velocity[:nb]).sum(0) / m.sum() @ t

    sim.run(int(T0 / sim.dt))
    v0, w0 = com_velocity(), sim.state.angular_velocity[0]
    sim.run(int((T1 - T0) / sim.dt))
    v1, w1 = com_velocity(), sim.state.angular_velocity[0]
    return (v1 - v0) / (T1 - T0), v1, (w1 - w0) / (T1 - T0), w1, a


@pytest.mark.parametrize("mu", [0.3, 0.5])
def test_disk_slides_on_a_steep_row_at_the_coulomb_rate(monkeypatch, mu):
    # tan α > μ(1 + q) ≈ 3μ: the disk slides, dv/dt = g (sin α − μ cos α) (MODELS §1)
    acc, v, wdot, w, a = _slide(monkeypatch, 65.0, mu)
    assert acc == pytest.approx(G * (math.sin(a) - mu * math.cos(a)), rel=0.02)
    r = 0.05
    assert wdot == pytest.approx(-mu * G * math.cos(a) * r / (0.5 * r * r), rel=0.03)  # τ = −μ N a


def test_disk_rolls_on_a_gentle_row(monkeypatch):
    # tan α < 3μ: viscous branch; the disk rolls, accelerating at g sin α·q/(1+q), q = m a²/J ≈ 2
    acc, v, wdot, w, a = _slide(monkeypatch, 20.0, 0.5)
    assert acc == pytest.approx(G * math.sin(a) * 2.0 / 3.0, rel=0.02)
    assert abs(v + w * 0.05) < 0.02 * v    # rolling: the slip is small


@pytest.mark.parametrize("alpha_deg, mu, slides", [(15.0, 0.5, False), (25.0, 0.5, False),
                                                    (25.0, 0.3, True), (40.0, 0.3, True)])
def test_compound_grain_creeps_below_and_slides_above_atan_mu(monkeypatch, alpha_deg, mu, slides):
    # locked spin: a compound grain on its two corners is a block. tan α < μ: viscous creep at a
    # constant speed of order M g sin α / (Σ m_eff γ_S) ~ 1 cm/s; tan α > μ: Coulomb sliding.
    # (Sliding at μ ≥ 0.5 it tips over instead: its feet are at ±P/4, P/2 below the centre.)
    acc, v, wdot, w, a = _slide(monkeypatch, alpha_deg, mu, compound=True)
    assert slides == (math.tan(a) > mu)
    if slides:
        assert acc == pytest.approx(G * (math.sin(a) - mu * math.cos(a)), rel=0.03)
    else:
        assert abs(acc) < 0.02 * G * math.sin(a)
        assert 0.1 < v < 3.0
    assert abs(w) < 0.5       # it neither rolls nor tips


# ------------------------------------------------------------------------------------------ rigidity
def test_compound_grain_stays_rigid_in_flight_and_on_impact(monkeypatch):
    # a spinning grain falls 0.8 cm onto the wall disks (≈ 40 cm/s), bounces, settles
    P, w0 = 0.16, 25.0
    lay = compound_layout(P, RHO)
    sc = disk_bodies([], [], wall_pos=ring(), compound=[((0.0, -0.9), P, 0.3)])
    sim = custom_sim(monkeypatch, sc, shape="compound")
    off = sc.position[:5, :2] - sc.position[0, :2]
    vel = np.zeros((sc.n_bodies, 2))
    vel[:5] = w0 * np.stack([-off[:, 1], off[:, 0]], axis=1)
    sim.set_state(velocity=vel)
    rest = np.hypot(*(lay.offsets[:, None, :] - lay.offsets[None, :, :]).transpose(2, 0, 1))
    iu = np.triu_indices(5, 1)   # all 10 distances: the 2 diagonals have no spring
    strain = []
    for k in range(40):
        sim.run(250)
        p = sim.state.position[:5]
        d = np.hypot(*(p[:, None, :] - p[None, :, :]).transpose(2, 0, 1))
        strain.append(np.abs(d[iu] / rest[iu] - 1).max())
        if k == 0:   # free flight: rigid, and the orientation and ω written for output follow ω
            assert strain[0] < 1e-3
            assert sim.state.angle[0] == pytest.approx(0.3 + w0 * 250 * sim.dt, abs=1e-3)
            assert np.allclose(sim.state.angular_velocity[:5], w0, rtol=1e-3)
    vals, _ = sim.measure()
    assert sim.state.position[0, 1] < -1.7 and vals["kinetic_energy"] < 0.01   # landed and at rest
    assert max(strain) < 0.2        # squashed on impact (k = 2E, MODELS §3), no mechanism
    assert strain[-1] < 0.01        # back to its square under its own weight


# ------------------------------------------------------------------------------------------ piles
SMALL = {"drum.diameter": 2.0, "drum.wall_elements": 40, "grains.fill": 0.35,
         "schedule.omega_min": 1.3, "schedule.omega_max": 1.3, "schedule.branches": "up",
         "schedule.settle_time": 0.15, "schedule.settle_speed": 0.0, "schedule.relax_time": 0.0,
         "schedule.stage_time": 1.0, "grains.density": 25.0, "time.dt": 2e-5}


@pytest.mark.parametrize("shape", ["disks", "compound"])
def test_settled_pile_stays_in_the_drum(shape):
    sim = S.Simulation.from_config(DISKS if shape == "disks" else COMPOUND, overrides=SMALL, threads=1)
    R = sim.scenario.drum_radius
    sim.run(int(round(0.15 / sim.dt)))             # settle
    vals, rmax = sim.measure()
    M = sim.bodies.mass[sim.bodies.grain >= 0].sum()
    assert vals["kinetic_energy"] < 1e-3 * M * G * R   # at rest, against the bed's potential energy
    sim.run(int(round(0.15 / sim.dt)))             # turn at Ω = 1.3
    vals, rmax = sim.measure()
    assert np.all(np.isfinite(sim.gear))
    assert rmax < R - 0.15                         # inside the wall disks
    assert 0 < vals["max_overlap"] < 0.1
    assert vals["n_contacts"] > sim.scenario.n_grains
    assert vals["drum_angle"] == pytest.approx(1.3 * 0.15, rel=1e-9)
    assert vals["wall_torque"] > 0                 # the ring drags the bed clockwise
    if shape == "compound":
        assert vals["beam_energy"] > 0


# ------------------------------------------------------------------------------------------ restart
@pytest.mark.parametrize("shape, threads", [("disks", 1), ("compound", 1), ("compound", 2)])
def test_restart_is_bitwise(tmp_path, shape, threads):
    from drumsim.io.checkpoint import read_checkpoint, write_checkpoint
    cfg = DISKS if shape == "disks" else COMPOUND
    over = {**SMALL, "schedule.settle_time": 0.02}
    n = 1500   # crosses the settle → turning boundary
    a = S.Simulation.from_config(cfg, overrides=over, threads=threads)
    a.run(2 * n)
    b = S.Simulation.from_config(cfg, overrides=over, threads=threads)
    b.run(n)
    write_checkpoint(tmp_path / "ck.h5", b.checkpoint_arrays(), {"step": b.step})
    arrays, attrs = read_checkpoint(tmp_path / "ck.h5")
    c = S.Simulation.from_config(cfg, overrides=over, threads=threads)
    c.restore(arrays, int(attrs["step"]))
    c.run(n)
    assert a.parallel == (threads > 1)
    assert np.array_equal(a.gear, c.gear) and np.array_equal(a.clock, c.clock)
    assert a.step == c.step == 2 * n


# ------------------------------------------------------------------------------------------ set-up
def test_scenarios_place_without_overlap_and_follow_the_fill_rule():
    from drumsim.models.base import n_grains_for_fill
    from drumsim.models.disks.build import AREA_FACTOR, build_disks
    for cfg_path, shape in ((DISKS, "disks"), (COMPOUND, "compound")):
        cfg = resolved_config(cfg_path)
        sc = build_disks(cfg, np.random.default_rng(cfg["seed"]))
        per = 5 if shape == "compound" else 1
        n = sc.n_grains
        assert len(sc.mass) == per * n + cfg["drum.wall_elements"]
        r_bed = 2.0 - 0.15 + 0.215 * 0.075
        assert n == round(n_grains_for_fill(cfg, r_bed) / AREA_FACTOR[shape]) or \
            abs(n - n_grains_for_fill(cfg, r_bed) / AREA_FACTOR[shape]) <= 1
        p = sc.position[:, :2]
        d = np.hypot(*(p[:, None, :] - p[None, :, :]).transpose(2, 0, 1))
        touch = sc.radius[:, None] + sc.radius[None, :]
        other = sc.grain[:, None] != sc.grain[None, :]
        assert np.all(d[other] >= touch[other] - 1e-12)
        assert np.all(sc.species[:per * n] == K.SPECIES_GRAIN_DISK)
        assert np.all(sc.species[per * n:] == K.SPECIES_WALL_DRIVEN)
        assert np.all(sc.vertices == 0) and np.all(sc.size[:per * n] > 0)
        if shape == "compound":
            assert sc.link_ij.shape == (8 * n, 2) and np.all(sc.inertia[:5 * n] == 0)
            L = np.hypot(*(p[sc.link_ij[:, 1]] - p[sc.link_ij[:, 0]]).T)
            assert np.allclose(L, sc.link_par[:, 1], rtol=1e-12)


def test_stability_report_refuses_the_peers_shear_damping():
    with pytest.raises(InputError, match="disks.gamma_s"):
        S.Simulation.from_config(DISKS, overrides={"disks.gamma_s": 2000.0})
    sim = S.Simulation.from_config(COMPOUND, overrides={"grains.n_grains": 5})
    rep = sim.stability
    assert rep["stable"] and set(rep["dt_max_parts"]) >= {
        "disk contact (disks.Y)", "shear damping (disks.gamma_s)",
        "compound springs (disks.spring_k, spring_c)"}
    # exact Gear bounds of MODELS §5: damped ωδt < 0.69 at Γδt = 0.04, viscous Γδt < 0.164 (the
    # documented numbers; that the engine's runs switch from decay to growth there is checked by
    # test_compound_spring_bound_… and test_viscous_shear_bound_… below)
    from drumsim.numerics import gear_dt_max_1dof
    assert gear_dt_max_1dof(1.0, 0.04 / 0.694, 3 / 16) == pytest.approx(0.694, rel=0.01)
    assert gear_dt_max_1dof(0.0, 1.0, 3 / 16) == pytest.approx(0.1633, rel=1e-3)


def test_a_ring_with_gaps_is_refused():
    with pytest.raises(InputError, match="drum.wall_elements"):
        S.Simulation.from_config(DISKS, overrides={"drum.wall_elements": 56})


# ------------------------------------------------------------------------------------------ Gear bounds by runs
def _energy_ratio_after(sim, nsteps, energy):
    """energy(sim) after ``nsteps`` steps over its value now; inf when the run blew up."""
    from drumsim.errors import BlowUp

    e0 = energy(sim)
    try:
        sim.run(nsteps)
    except BlowUp:
        return math.inf
    return energy(sim) / e0


def test_compound_spring_bound_separates_decaying_from_growing_runs():
    """The compound springs' part of the check (models/disks/stability.py: the top eigenvalue of
    the smallest grain's stiffness matrix, damped at ω²·c/k, through numerics.gear_dt_max_1dof)
    predicts the largest stable δt; a strained free compound grain (gravity off, no contact) decays
    at 0.95× that δt and blows up at 1.1× (as tests/test_engine.py does for the squares' beams).
    This is the damped bound of MODELS §5 (ω·δt < 0.69 at small Γ·δt) checked by the engine."""
    from drumsim.models.disks.stability import STABILITY_MARGIN

    part = "compound springs (disks.spring_k, spring_c)"
    o = {**STILL, "grains.n_grains": 1, "grains.size_min": 0.1, "grains.size_max": 0.1, "grains.density": 4.0}
    ref = S.Simulation.from_config(COMPOUND, overrides={**o, "time.dt": 1e-6}, threads=1)
    dtm = ref.stability["dt_max_parts"][part] / STABILITY_MARGIN      # the exact Gear bound
    w = ref.stability["omegas"][part]
    assert 0.2 < w * dtm < 0.7
    out = {}
    for f in (0.95, 1.1):
        sim = S.Simulation.from_config(COMPOUND, overrides={**o, "time.dt": f * dtm}, threads=1,
                                       check_stability=False)
        sim.prm[K.P_GY] = 0.0
        pos = sim.state.position.copy()
        pos[:5] += np.random.default_rng(0).uniform(-1e-4, 1e-4, (5, 2))
        sim.set_state(position=pos)
        assert sim.measure()[0]["n_contacts"] == 0

        def energy(s):
            v = s.measure()[0]
            return v["beam_energy"] + v["kinetic_energy"]
        out[f] = _energy_ratio_after(sim, 400, energy)
    assert out[0.95] < 1e-6 and out[1.1] > 1e3, out


def test_viscous_shear_bound_separates_decaying_from_growing_runs(monkeypatch):
    """The pure damping bound Γ·δt < 0.1633 (numerics.gear_dt_max_1dof(0, Γ), the shear-damping
    parts of models/disks/stability.py) checked by runs: a disk pressed between two still wall
    disks above and below it (gravity off), spinning at 1e-5 rad/s. The spin is a viscous mode of
    its own (the two contacts' shear forces cancel, their torques add): J ω̇ = −2·a·m·γ_S·a·ω, rate
    Γ = 2N·γ_S·a²/r² with N = 2 contacts and m r²/J = 2, the form of the model's shear part (a =
    r − ξ/2 the lever). At 0.95× the predicted δt the spin decays, at 1.1× it grows (the Coulomb
    cap μ·F_N is 10⁶ times the initial shear force, out of reach)."""
    from drumsim.numerics import gear_dt_max_1dof

    r, rw, xi, Yd, gs = 0.05, 0.075, 1e-3, 2e6, 500.0
    a = r - 0.5 * xi
    gam = 2 * 2 * gs * a * a / (r * r)
    dtm = gear_dt_max_1dof(0.0, gam, 3.0 / 16.0)
    d = r + rw - xi
    sc = disk_bodies([(0.0, 0.0)], [r], wall_pos=[(0.0, -d), (0.0, d)], wall_r=rw)
    real_get = models.get
    monkeypatch.setattr(models, "get", lambda name: dataclasses.replace(real_get(name), build=lambda cfg, rng: sc))
    out = {}
    for f in (0.95, 1.1):
        o = {**STILL, "time.dt": f * dtm, "disks.Y": Yd, "disks.gamma_n": 100.0, "disks.gamma_s": gs}
        sim = S.Simulation.from_config(DISKS, overrides=o, threads=1, check_stability=False)
        assert sim.cfg["time.gear_c0"] == 3.0 / 16.0
        sim.prm[K.P_GY] = 0.0
        sim.set_state(angular_velocity=np.array([1e-5, 0.0, 0.0]))
        f0, t0 = sim.forces()
        assert np.abs(f0[0]).max() < 1e-9 and t0[0] < 0           # balanced; the shear brakes the spin
        out[f] = _energy_ratio_after(sim, 350, lambda s: abs(s.state.angular_velocity[0]))
    assert out[0.95] < 2e-2 and out[1.1] > 1e3, out

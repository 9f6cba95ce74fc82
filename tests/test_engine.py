"""The assembled engine (issue 2, items 8.5 and 8.8): forces against an independent assembly,
momentum balance, conservation in free runs, the parallel path against the serial one, the
stability guard against actual runs, and the settled tiny pile."""

import math

import numpy as np
import pytest

from conftest import FREE, TINY, free_sim, grain_layout, kinetic_energy, links_energy, rot
from drumsim.models.squares import engine as E
from drumsim.models.common import constants as K
from drumsim.models.squares.beams import link_force
from drumsim.models.squares.contact import contact_force
from drumsim.errors import BlowUp
from drumsim.simulation import Simulation

G = -981.0


def world(sim):
    st = sim.state
    wv = np.einsum("nij,nkj->nki", np.array([rot(a) for a in st.angle]), sim.bodies.vertices)
    return wv + st.position[:, None, :]


def independent_forces(sim, gy):
    """Per-body force and torque from the kernels summed over every link and over every pair of
    bodies that may touch (all pairs of different grains, not two wall bodies: no pair list),
    plus gravity m·g."""
    st = sim.state
    pos, ang, vel, om = st.position, st.angle, st.velocity, st.angular_velocity
    n = sim.n
    F = np.zeros((n, 2))
    T = np.zeros(n)
    F[:, 1] += sim.bodies.mass * gy
    for (a, b), p in zip(sim.link_ij, sim.link_par):
        fax, fay, ta, tb, _ = link_force(pos[a, 0], pos[a, 1], ang[a], vel[a, 0], vel[a, 1], om[a],
                                         pos[b, 0], pos[b, 1], ang[b], vel[b, 0], vel[b, 1], om[b],
                                         p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], int(p[0]))
        F[a] += (fax, fay)
        F[b] -= (fax, fay)
        T[a] += ta
        T[b] += tb
    wv = world(sim)
    grain = sim.bodies.grain
    size = sim.bodies.size
    Y = sim.cfg["contact.Y"]
    npairs = 0
    for i in range(n):
        for j in range(i + 1, n):
            if grain[i] == grain[j]:
                continue
            fbx, fby, ta, tb, q, _, _ = contact_force(wv, pos, i, j, Y, min(size[i], size[j]))
            if q > 0:
                npairs += 1
                F[i] -= (fbx, fby)
                F[j] += (fbx, fby)
                T[i] += ta
                T[j] += tb
    return F, T, npairs


def jammed_cluster(sim, rng, squeeze=0.08):
    """Grains packed in a 2×2 (or 3-in-a-row) cluster at the drum centre with overlaps of
    ``squeeze``·P, random tilts, deformations and velocities."""
    P = sim.scenario.grain_sizes
    ng = sim.scenario.n_grains
    pos = sim.state.position
    ang = sim.state.angle
    vel = np.zeros_like(pos)
    om = np.zeros(sim.n)
    s = P.mean() * (1 - squeeze)
    centres = [(-s / 2, -s / 2), (s / 2, -s / 2), (-s / 2, s / 2), (s / 2, s / 2)][:ng]
    for g in range(ng):
        p4, a4 = grain_layout(P[g], centres[g], rng.uniform(-0.05, 0.05))
        pos[4 * g:4 * g + 4] = p4 + rng.uniform(-0.01, 0.01, (4, 2)) * P[g]
        ang[4 * g:4 * g + 4] = a4 + rng.uniform(-0.02, 0.02, 4)
        vel[4 * g:4 * g + 4] = rng.normal(size=2) * 2 + rng.normal(size=(4, 2)) * 0.5
        om[4 * g:4 * g + 4] = rng.normal(size=4) * 20
    sim.set_state(position=pos, angle=ang, velocity=vel, angular_velocity=om)


def momentum(sim, bodies):
    st = sim.state
    m = sim.bodies.mass[bodies]
    J = sim.bodies.inertia[bodies]
    r = st.position[bodies]
    v = st.velocity[bodies]
    P = np.sum(m[:, None] * v, axis=0)
    L = np.sum(m * (r[:, 0] * v[:, 1] - r[:, 1] * v[:, 0]) + J * st.angular_velocity[bodies])
    return P, L


@pytest.mark.parametrize("form", ["paper", "consistent"])
def test_forces_of_a_jammed_cluster_balance(form):
    """Σ F = 0 and Σ (τ + r × F) = 0 about two points, to round-off, for 4 grains pressed together
    (damping on, random velocities, gravity off); the untouched wall feels nothing; and the
    per-body values equal an independent assembly from the kernels."""
    sim = free_sim(4, size=(0.12, 0.13), seed=3, beams__form=form)
    jammed_cluster(sim, np.random.default_rng(1))
    F, T = sim.forces()
    Fi, Ti, npairs = independent_forces(sim, 0.0)
    assert npairs >= 4                              # the cluster is in contact
    scale = np.abs(F).max()
    assert scale > 1e3
    assert np.allclose(F, Fi, rtol=0, atol=1e-10 * scale)
    assert np.allclose(T, Ti, rtol=0, atol=1e-10 * scale * 0.1)
    grains = np.arange(16)
    assert np.abs(F[16:]).max() < 1e-6 and np.abs(T[16:]).max() < 1e-8    # wall at rest, untouched
    r = sim.state.position
    assert np.abs(F[grains].sum(axis=0)).max() < 1e-12 * np.abs(F).sum()
    for p in (np.zeros(2), np.array([0.7, -1.3])):
        d = r[grains] - p
        tot = np.sum(T[grains] + d[:, 0] * F[grains, 1] - d[:, 1] * F[grains, 0])
        assert abs(tot) < 1e-12 * np.sum(np.abs(F) * (np.abs(r) + 1.5)), tot


def test_forces_of_the_tiny_pile_with_gravity_and_wall():
    """The tiny drum after its rows landed, gravity on, ring turning: forces() equals the
    independent assembly; all bodies together (driven wall bodies report their force too) feel
    Σ m·g and Σ r × m·g."""
    sim = Simulation.from_config(TINY, overrides={"grains.density": 25.0}, threads=1)   # pinned
    while sim.measure()[0]["n_contacts"] < 5:
        sim.run(50)
        assert sim.step < 20000
    sim.run(100)
    F, T = sim.forces()
    Fi, Ti, npairs = independent_forces(sim, G)
    assert npairs >= 3
    scale = np.abs(F).max()
    assert np.allclose(F, Fi, rtol=0, atol=1e-10 * scale)
    assert np.allclose(T, Ti, rtol=0, atol=1e-11 * scale)
    m = sim.bodies.mass
    r = sim.state.position
    assert np.allclose(F.sum(axis=0), [0.0, m.sum() * G], rtol=0, atol=1e-11 * np.abs(F).sum())
    tq = np.sum(T + r[:, 0] * F[:, 1] - r[:, 1] * F[:, 0])
    assert tq == pytest.approx(np.sum(r[:, 0] * m * G), abs=1e-11 * np.sum(np.abs(F)) * 2)
    # and gravity alone, without contacts, at the placement: F = m·g on every body
    sim2 = Simulation.from_config(TINY, overrides={"grains.density": 25.0}, threads=1)
    F2, T2 = sim2.forces()
    assert np.allclose(F2[:, 1], m * G, rtol=1e-9, atol=1e-6) and np.abs(F2[:, 0]).max() < 1e-6


def free_cluster_run(dt, T=0.012):
    sim = free_sim(4, size=(0.12, 0.13), seed=3, time__dt=dt)
    jammed_cluster(sim, np.random.default_rng(2))
    grains = np.arange(16)
    n = int(round(T / dt))
    hist = [momentum(sim, grains)]
    contacts = 0
    for _ in range(30):
        sim.run(n // 30)
        hist.append(momentum(sim, grains))
        contacts += sim.measure()[0]["n_contacts"]
        assert np.all(np.linalg.norm(sim.state.position[grains], axis=1) < 0.5)   # far from the wall
    P = np.array([h[0] for h in hist])
    L = np.array([h[1] for h in hist])
    return sim, P, L, contacts


def test_free_run_conserves_momentum():
    """The jammed cluster flies apart (no gravity, no wall contact). Linear momentum is conserved
    to round-off (the Gear scheme is linear in the forces, which cancel). Angular momentum is not
    exactly invariant under the scheme: the start (r3 = 0 while the jerk is not) leaves an O(δt²)
    offset in the first steps, after which the drift is O(δt⁵) — an unbalanced torque would give a
    drift ∝ T independent of δt instead."""
    runs = {dt: free_cluster_run(dt) for dt in (1e-5, 5e-6)}
    off, drift = {}, {}
    for dt, (sim, P, L, contacts) in runs.items():
        m = sim.bodies.mass[:16]
        pscale = np.sum(m * np.linalg.norm(sim.state.velocity[:16], axis=1))
        assert np.abs(P - P[0]).max() < 1e-12 * pscale
        assert contacts > 0
        off[dt] = abs(L[3] - L[0])
        drift[dt] = np.abs(L[3:] - L[3]).max()
        assert drift[dt] < 1e-7 * abs(L[0])
    assert 3.0 < off[1e-5] / off[5e-6] < 6.0, off
    assert drift[1e-5] / drift[5e-6] > 12.0, drift


def test_parallel_path_matches_serial(settled):
    """threads = 2 (per-row kernels and gather) against threads = 1 (scatter), from the same
    settled pile with the ring turning: the same trajectory to round-off over 300 steps with
    some 70 contacts, and the same observables."""
    base = settled[0]
    saved = {k: np.array(v, copy=True) for k, v in base.checkpoint_arrays().items()}
    sims = {}
    for t in (1, 2):
        s = Simulation.from_config(TINY, overrides={"schedule.settle_time": 0.3}, threads=t)
        s.restore(saved, base.step)
        s.run(300)
        sims[t] = s
    assert sims[1].parallel is False and sims[2].parallel is True
    a, b = sims[1].gear, sims[2].gear
    assert np.abs(a[0] - b[0]).max() < 1e-11
    assert np.abs(a[1] - b[1]).max() < 1e-11 * sims[1].dt * 1e3
    m1, m2 = sims[1].measure()[0], sims[2].measure()[0]
    assert m1["n_contacts"] == m2["n_contacts"] > 20
    for k in ("kinetic_energy", "beam_energy", "max_overlap", "flow_pos", "wall_torque"):
        assert m1[k] == pytest.approx(m2[k], rel=1e-7, abs=1e-12)


def test_stability_guard_matches_actual_runs():
    """The largest stable δt that the guard reports for the grain's beams separates decaying from
    growing runs of a deformed free grain (paper form, damped): 0.95× decays, 1.1× blows up."""
    ref = free_sim(1)
    dtm = ref.stability["dt_max_parts"]["grain beams"]
    assert ref.stability["dt_max"] <= dtm
    out = {}
    for f in (0.95, 1.1):
        o = {**FREE, "seed": 5, "grains.n_grains": 1, "grains.size_min": 0.1, "grains.size_max": 0.1,
             "time.dt": f * dtm}
        sim = Simulation.from_config(TINY, overrides=o, threads=1, check_stability=False)
        assert sim.stability["stable"] is (f < 1)
        sim.prm[K.P_GY] = 0.0
        rng = np.random.default_rng(0)
        pos, ang = sim.state.position, sim.state.angle
        p4, a4 = grain_layout(0.1, (0.0, 0.0), 0.2)
        pos[:4] = p4 + rng.uniform(-1e-3, 1e-3, (4, 2))
        ang[:4] = a4 + rng.uniform(-0.01, 0.01, 4)
        sim.set_state(position=pos, angle=ang)
        e0 = links_energy(sim.state.position, sim.state.angle, sim.link_ij, sim.link_par)
        try:
            sim.run(2000)
        except BlowUp:          # run() stopped the growing run: as good as any energy above 1e3
            out[f] = math.inf
            continue
        st = sim.state
        out[f] = (kinetic_energy(sim) + links_energy(st.position, st.angle, sim.link_ij, sim.link_par)) / e0
    assert out[0.95] < 1e-3 and out[1.1] > 1e3, out
    # and the guard refuses the unstable δt with the number it computed
    from drumsim.errors import InputError
    o = {**FREE, "seed": 5, "grains.n_grains": 1, "grains.size_min": 0.1, "grains.size_max": 0.1}
    Simulation.from_config(TINY, overrides={**o, "time.dt": 0.99 * ref.stability["dt_max"]}, threads=1)
    with pytest.raises(InputError, match="largest stable"):
        Simulation.from_config(TINY, overrides={**o, "time.dt": 1.01 * ref.stability["dt_max"]}, threads=1)


@pytest.fixture(scope="module")
def settled():
    """tiny.toml with a settling period long enough for the rows to land and come to rest (0.6 s;
    tiny's own 0.02 s ends while the rows are still falling, and on the grain-like 2-beam wall,
    the default since docs/FIDELITY.md §4, the bed still moves at 0.26 cm/s after 0.3 s and is at rest,
    below 5e-5 cm/s, after 0.6 s), then its whole schedule (relax and three stages with the ring
    turning); samples along the way."""
    sim = Simulation.from_config(TINY, overrides={"schedule.settle_time": 0.6}, threads=1)
    samples = []
    while sim.step < sim.total_steps:
        sim.run(250)
        samples.append((sim.step, sim.measure(), sim.state))
    return sim, samples


def own_depth_ratios(sim):
    """Overlap depth Q/|chord| over the smaller grain size for every overlapping pair, with shapely
    (the chord from conftest.shapely_reference)."""
    from conftest import shapely_reference

    wv = world(sim)
    pos = sim.state.position
    grain = sim.bodies.grain
    size = sim.bodies.size
    rb = sim.bodies.radius
    out = []
    for i in range(sim.n):
        for j in range(i + 1, sim.n):
            if grain[i] == grain[j] or np.sum((pos[i] - pos[j]) ** 2) >= (rb[i] + rb[j]) ** 2:
                continue
            Q, C, nc, ch = shapely_reference(wv[i], wv[j])
            if Q > 0:
                L = np.linalg.norm(ch)
                P = min(size[i], size[j])
                out.append((Q / L if L > 1e-9 * P else math.sqrt(Q)) / P)
    return np.array(out)


def test_settled_pile(settled):
    sim, samples = settled
    R = sim.scenario.drum_radius
    gb = np.nonzero(sim.bodies.grain >= 0)[0]
    h = sim.cfg["drum.wall_size"] / math.sqrt(2)
    for step, (vals, rmax), st in samples:
        assert np.all(np.isfinite(st.position)) and np.all(np.isfinite(st.velocity))
        wv = st.position[gb, None, :] + np.einsum("nij,nkj->nki", np.array([rot(a) for a in st.angle[gb]]),
                                                  sim.bodies.vertices[gb])
        assert np.linalg.norm(wv, axis=2).max() < R                   # every grain vertex in the drum
        assert np.linalg.norm(st.position[gb], axis=1).max() < R - h  # centroids inside the ring
        assert rmax == pytest.approx(np.linalg.norm(st.position[gb], axis=1).max(), rel=1e-12)
        assert vals["max_overlap"] < 0.2
    # settled before the ring starts: slow grains, a compact bed at the bottom
    step_settle = sim.schedule[0].end
    vals, _ = next(m for s, m, _ in samples if s == step_settle)
    st = next(x for s, _, x in samples if s == step_settle)
    assert np.abs(st.velocity[gb]).max() < 0.05
    assert vals["kinetic_energy"] < 0.01
    assert vals["com"][1] < -0.3 * R
    # at the end: own overlap measurement agrees with the observable and is small
    d = own_depth_ratios(sim)
    assert len(d) >= sim.scenario.n_grains
    assert d.max() < 0.2
    # (the kernel is exact to round-off: the same contacts, the depths to 1e-11 of shapely's)
    assert samples[-1][1][0]["n_contacts"] == len(d)
    assert samples[-1][1][0]["max_overlap"] == pytest.approx(d.max(), rel=1e-11)


def own_observables(sim):
    """docs/RUNDIR.md observables of the current state, from the state alone."""
    st = sim.state
    m = sim.bodies.mass
    J = sim.bodies.inertia
    grain = sim.bodies.grain
    sp = sim.bodies.species
    gb = grain >= 0
    px = np.bincount(grain[gb], weights=m[gb] * st.velocity[gb, 0])
    com = np.sum(m[gb, None] * st.position[gb], axis=0) / m[gb].sum()
    moving = sp != 3
    ke = 0.5 * np.sum(m[moving] * np.sum(st.velocity[moving] ** 2, axis=1)) + 0.5 * np.sum(
        J[moving] * st.angular_velocity[moving] ** 2)
    return {"flow_pos": px[px > 0].sum(), "flow_neg": -px[px < 0].sum(), "com": com,
            "theta_com": math.atan2(-com[0], -com[1]), "kinetic_energy": ke}


def test_observables_of_the_sampled_state(settled):
    """Flows (per grain, COM velocity), centre of mass, θ_com (positive when the bed rises on the
    left), kinetic energy (grains and free wall bodies), contacts and overlaps of the sample."""
    sim = settled[0]
    vals, _ = sim.measure()
    own = own_observables(sim)
    for k in ("flow_pos", "flow_neg", "theta_com", "kinetic_energy"):
        assert vals[k] == pytest.approx(own[k], rel=1e-11, abs=1e-300), k
    assert np.allclose(vals["com"], own["com"], rtol=1e-12)
    assert vals["flow_pos"] > 0 and vals["flow_neg"] > 0          # the turning ring drags the bed
    assert vals["omega"] == sim.omega and vals["drum_angle"] == sim.drum_angle
    # contacts and overlap depths against shapely (conftest.shapely_reference), to round-off: the
    # same overlapping pairs, the depth ratios Q/|chord|/P within 1e-11 (a 5 % error in the depth or in
    # the size it is divided by, or a missed contact, fails here)
    d = own_depth_ratios(sim)
    assert vals["n_contacts"] == len(d) > 20
    assert vals["max_overlap"] == pytest.approx(d.max(), rel=1e-11)
    assert vals["mean_overlap"] == pytest.approx(d.mean(), rel=1e-11)


def test_energy_and_torque_observables_are_those_of_the_sampled_state():
    """beam_energy and wall_torque belong to the same state as the positions and velocities the
    sample is recorded with (docs/RUNDIR.md: elastic energy stored in all links; torque the ring
    applies, clockwise positive), to round-off: here while the tiny pile lands, grains vibrating."""
    sim = Simulation.from_config(TINY, threads=1)
    while sim.measure()[0]["n_contacts"] < 5:
        sim.run(50)
        assert sim.step < 20000
    sim.run(100)
    vals, _ = sim.measure()
    st = sim.state
    assert vals["beam_energy"] == pytest.approx(
        links_energy(st.position, st.angle, sim.link_ij, sim.link_par), rel=1e-9)
    F, T, _ = independent_forces(sim, G)
    drv = sim.bodies.species == 3
    r = st.position
    wall_torque = np.sum(r[drv, 0] * F[drv, 1] - r[drv, 1] * F[drv, 0] + T[drv])
    assert vals["wall_torque"] == pytest.approx(wall_torque, rel=1e-9)


def test_forces_does_not_perturb_the_run():
    """Simulation.forces() "uses its own pair list, so it adds no work to, and does not perturb,
    the run": the trajectory and the next sample are the same with or without calling it."""
    a = Simulation.from_config(TINY, threads=1)
    b = Simulation.from_config(TINY, threads=1)
    while a.measure()[0]["n_contacts"] < 3:
        a.run(100)
        b.run(100)
    before = a.measure()[0]
    a.forces()
    after = a.measure()[0]
    a.run(300)
    b.run(300)
    assert np.array_equal(a.gear.view(np.uint64), b.gear.view(np.uint64))
    for k in before:
        assert np.array_equal(np.asarray(before[k]), np.asarray(after[k])), (k, before[k], after[k])


def test_settling_drag_is_minus_m_c_v_and_only_while_settling():
    """The placed rows settle under gravity plus a drag −m·c·v (c = SETTLE_DRAG); afterwards only
    gravity acts. Hand values: m = 2 g, v = (3, −4) cm/s, c = 200 1/s, g = 981 cm/s²."""
    import numpy as np
    from drumsim.models.squares import engine as E
    from drumsim.models.common import constants as K
    from drumsim.simulation import SETTLE_DRAG, Simulation

    dt = 2e-5
    gear = np.zeros((6, 1, 3))
    gear[1, 0, 0] = 3.0 * dt
    gear[1, 0, 1] = -4.0 * dt
    prm = K.empty_prm()
    prm[K.P_DT] = dt
    prm[K.P_GY] = -981.0
    prm[K.P_DRAG] = 200.0
    force = np.zeros((1, 3))
    E.frames(gear, np.zeros((1, 3, 2)), np.zeros((1, 3, 2)), np.zeros((1, E.BOX_COLS)), np.array([2.0]), prm, force,
             np.zeros((2, 1)))
    assert force[0] == pytest.approx([-2.0 * 200.0 * 3.0, 2.0 * (-981.0) + 2.0 * 200.0 * 4.0, 0.0], rel=1e-12)

    sim = Simulation.from_config("configs/tiny.toml", threads=1)
    first = sim.schedule[0]
    assert first.omega == 0.0 and first.stage == -1
    sim.advance(1)
    assert sim.prm[K.P_DRAG] == SETTLE_DRAG
    sim.run(first.end - sim.step + 1)
    assert sim.prm[K.P_DRAG] == 0.0


def test_blocks_do_not_depend_on_scratch_slots(settled):
    """The per-pair and per-link rows of the block kernels are the same, bit for bit, whatever the
    number of scratch slots (threads) the blocks are spread over; the tiny pile's pair list spans
    two blocks. And the serial scatter adds up to the gathered rows."""
    from drumsim.models.squares.beams import LINK_OUT_ROWS, LINK_X_ROWS
    from drumsim.models.squares.contact import OUT_ROWS, SOA_CHUNK, SOA_STRIDE, X_ROWS

    sim = settled[0]
    b = sim.nb
    npairs = int(b.nl_int[0])
    assert npairs > SOA_CHUNK
    n, nl = sim.n, len(sim.link_ij)
    wv, box, trig, force0 = np.zeros((n, 3, 2)), np.zeros((n, E.BOX_COLS)), np.zeros((2, n)), np.zeros((n, 3))
    E.frames(sim.gear, sim.verts, wv, box, sim.mass, sim.prm, force0, trig)
    inv_dt = 1.0 / sim.dt
    rows = {}
    for slots in (1, 3):
        cand = np.zeros((slots, SOA_CHUNK), dtype=np.int64)
        pX, pR = np.zeros((slots, X_ROWS * SOA_STRIDE)), np.zeros((slots, OUT_ROWS * SOA_STRIDE))
        lX, lR = np.zeros((slots, LINK_X_ROWS * SOA_STRIDE)), np.zeros((slots, LINK_OUT_ROWS * SOA_STRIDE))
        pair_out = np.full((npairs, OUT_ROWS), np.nan)
        link_out = np.full((nl, LINK_OUT_ROWS), np.nan)
        E.pairs_rows_parallel(b.pairs, npairs, sim.gear, wv, box, sim.size, sim.prm[K.P_Y], cand, pX, pR,
                              pair_out)
        E.links_rows_parallel(sim.link_ij, sim.link_blk, sim.gear, trig, inv_dt, lX, lR, link_out)
        rows[slots] = (pair_out, link_out)
    assert np.array_equal(rows[1][0], rows[3][0]) and np.array_equal(rows[1][1], rows[3][1])
    pair_out, link_out = rows[1]
    assert np.all(np.isfinite(pair_out)) and (pair_out[:, 4] > 0).sum() > 20
    # serial scatter = the rows summed per body
    f_serial = force0.copy()
    E.pairs_scatter(b.pairs, npairs, sim.gear, wv, box, sim.size, sim.prm[K.P_Y], sim.nb.cand, sim.nb.pX,
                    sim.nb.pR, f_serial)
    E.links_scatter(sim.link_ij, sim.link_blk, sim.gear, trig, inv_dt, sim.lX, sim.lR, f_serial)
    f_rows = force0.copy()
    P = b.pairs[:npairs]
    for c, sgn in ((0, -1.0), (1, 1.0)):
        np.add.at(f_rows[:, 0], P[:, c], sgn * pair_out[:, 0])
        np.add.at(f_rows[:, 1], P[:, c], sgn * pair_out[:, 1])
        np.add.at(f_rows[:, 2], P[:, c], pair_out[:, 2 + c])
    Lk = sim.link_ij
    for c, sgn in ((0, 1.0), (1, -1.0)):
        np.add.at(f_rows[:, 0], Lk[:, c], sgn * link_out[:, 0])
        np.add.at(f_rows[:, 1], Lk[:, c], sgn * link_out[:, 1])
        np.add.at(f_rows[:, 2], Lk[:, c], link_out[:, 2 + c])
    scale = np.abs(f_serial).max()
    assert np.allclose(f_serial, f_rows, rtol=0, atol=1e-11 * scale)


def test_numba_cache_is_keyed_on_all_sources(tmp_path):
    """Kernels inline functions from other files, so the disk cache directory is named after a hash
    of every source file: editing geometry.py alone (not contacts.py, whose kernel inlines it)
    moves the cache; NUMBA_CACHE_DIR set by the user is left alone."""
    import os
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    import drumsim
    pkg = tmp_path / "src" / "drumsim"
    shutil.copytree(Path(drumsim.__file__).parent, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    code = "import os, drumsim; print(os.environ['NUMBA_CACHE_DIR'])"

    def cache_dir(**env):
        e = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
        e.update(XDG_CACHE_HOME=str(tmp_path / "cache"), PYTHONPATH=str(pkg.parent), **env)
        out = subprocess.run([sys.executable, "-c", code], env=e, capture_output=True, text=True,
                             cwd=tmp_path, check=True)
        return out.stdout.strip()

    first = cache_dir()
    assert first.startswith(str(tmp_path / "cache" / "drumsim" / "numba"))
    assert cache_dir() == first
    with open(pkg / "geometry.py", "a") as f:
        f.write("\n# edited\n")
    second = cache_dir()
    assert second != first and Path(second).is_dir()
    assert cache_dir(NUMBA_CACHE_DIR=str(tmp_path / "mine")) == str(tmp_path / "mine")


def test_evaluation_runs_on_the_runs_threads_and_restores_the_callers(monkeypatch):
    """forces() and measure() evaluate with the run's thread count (a one-thread run must not wake
    Numba's other threads, which then spin on the second core) and hand the caller's back."""
    import numba

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs 2 Numba threads")
    seen = []
    original = E.evaluate_forces

    def recording(*args):
        seen.append(numba.get_num_threads())
        return original(*args)

    monkeypatch.setattr(E, "evaluate_forces", recording)
    sim = Simulation.from_config(TINY, threads=1)
    seen.clear()
    numba.set_num_threads(2)
    sim.forces()
    sim.measure()
    assert seen == [1, 1] and numba.get_num_threads() == 2

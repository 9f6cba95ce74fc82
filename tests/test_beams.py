"""Beam links, Eqs. 8–19 (issue 2, item 8.3).

``link_force`` returns the force on A (on B it is the negative), the torques on A and B and the
elastic energy. The references are the energy U = E/2 (L − L0)² + 2EI/L (Θa² + ΘaΘb + Θb²) of
docs/MODEL.md §3 written out from angles (conftest.beam_energy_ref), its numerical gradient, and cases
worked out by hand.
"""

import math

import numpy as np
import pytest

from conftest import TINY, beam_energy_ref, rot, wrap
from drumsim.models.squares.beams import FORM_CONSISTENT, FORM_PAPER, link_force

E0 = 2e5      # g/s² (E = 1e5 times 2 beams)
I0 = 1e-4     # cm³
G0 = 10.0     # g/s (γ = 5 times 2)


def cross(a, b):
    return a[0] * b[1] - a[1] * b[0]


def random_link(rng, deform=0.05):
    """A link of rest length ~0.05 cm at a random place and orientation, deformed by up to
    ``deform`` (relative length, rad)."""
    L0 = rng.uniform(0.03, 0.1)
    psi0 = rng.uniform(-math.pi, math.pi)
    d0 = np.array([math.cos(psi0), math.sin(psi0)])
    ra = rng.uniform(-2, 2, 2)
    pa0, pb0 = rng.uniform(-math.pi, math.pi, 2)
    # beam directions fixed in the bodies so that Θ = 0 at rest
    ua = rot(-pa0) @ d0
    ub = rot(-pb0) @ d0
    rb = ra + L0 * (1 + rng.uniform(-deform, deform)) * (rot(rng.uniform(-deform, deform)) @ d0)
    pa = pa0 + rng.uniform(-deform, deform)
    pb = pb0 + rng.uniform(-deform, deform)
    return dict(ra=ra, pa=pa, rb=rb, pb=pb, ua=ua, ub=ub, L0=L0)


def call(k, va=(0.0, 0.0), wa=0.0, vb=(0.0, 0.0), wb=0.0, E=E0, I=I0, gamma=G0, form=FORM_PAPER, **over):
    k = {**k, **over}
    return link_force(k["ra"][0], k["ra"][1], k["pa"], va[0], va[1], wa,
                      k["rb"][0], k["rb"][1], k["pb"], vb[0], vb[1], wb,
                      k["ua"][0], k["ua"][1], k["ub"][0], k["ub"][1], k["L0"], E, I, gamma, form)


def thetas(k):
    d = k["rb"] - k["ra"]
    psi = math.atan2(d[1], d[0])
    ta = wrap(math.atan2(k["ua"][1], k["ua"][0]) + k["pa"] - psi)
    tb = wrap(math.atan2(k["ub"][1], k["ub"][0]) + k["pb"] - psi)
    return ta, tb, np.linalg.norm(d), d / np.linalg.norm(d)


@pytest.mark.parametrize("form", [FORM_PAPER, FORM_CONSISTENT])
def test_momentum_balance_with_damping(form):
    """Net force zero (B gets −F_A) and net torque about an arbitrary point zero, with random
    deformations and random velocities (damping on)."""
    rng = np.random.default_rng(1)
    for _ in range(500):
        k = random_link(rng, 0.1)
        va, vb = rng.normal(size=2) * 10, rng.normal(size=2) * 10
        wa, wb = rng.normal(size=2) * 100
        fax, fay, ta, tb, e = call(k, va, wa, vb, wb, form=form)
        Fa = np.array([fax, fay])
        Fb = -Fa
        for p in (np.zeros(2), rng.normal(size=2) * 5):
            total = ta + tb + cross(k["ra"] - p, Fa) + cross(k["rb"] - p, Fb)
            scale = abs(ta) + abs(tb) + np.linalg.norm(Fa) * (np.abs(k["ra"] - p).max() + 1)
            assert abs(total) < 1e-13 * scale
        assert e == pytest.approx(beam_energy_ref(*k["ra"], k["pa"], *k["rb"], k["pb"], *k["ua"], *k["ub"],
                                                  k["L0"], E0, I0), rel=1e-10, abs=1e-18)


def test_consistent_form_is_minus_gradient_of_energy():
    """form = consistent: (F_A, τ_A, F_B, τ_B) = −∂U/∂(x_A, y_A, φ_A, x_B, y_B, φ_B), U the returned
    energy, by central differences."""
    rng = np.random.default_rng(2)
    for _ in range(100):
        k = random_link(rng, 0.15)
        fax, fay, ta, tb, e = call(k, gamma=0.0, form=FORM_CONSISTENT)
        gen = np.array([fax, fay, ta, -fax, -fay, tb])
        grad = np.zeros(6)
        for j in range(6):
            h = 1e-7 if j % 3 < 2 else 1e-6
            kp = {kk: np.array(v, dtype=float) if isinstance(v, np.ndarray) else v for kk, v in k.items()}
            km = {kk: np.array(v, dtype=float) if isinstance(v, np.ndarray) else v for kk, v in k.items()}
            key = ("ra", "ra", "pa", "rb", "rb", "pb")[j]
            if j % 3 < 2:
                kp[key][j % 3] += h
                km[key][j % 3] -= h
            else:
                kp[key] += h
                km[key] -= h
            grad[j] = (call(kp, gamma=0.0, form=FORM_CONSISTENT)[4] - call(km, gamma=0.0, form=FORM_CONSISTENT)[4]) / (2 * h)
        scale = np.abs(gen).max()
        assert np.allclose(gen, -grad, atol=1e-6 * scale, rtol=1e-6), (gen, -grad)


def test_paper_form_misses_the_axial_term():
    """paper − consistent = exactly the missing axial force 2EI/L² (Θa² + ΘaΘb + Θb²) along the
    chord (on B: F_B,consistent − F_B,paper = +2EI/L²·(…)·d); torques and energy identical."""
    rng = np.random.default_rng(3)
    for _ in range(300):
        k = random_link(rng, 0.2)
        va, vb = rng.normal(size=2), rng.normal(size=2)
        wa, wb = rng.normal(size=2) * 10
        p = call(k, va, wa, vb, wb, form=FORM_PAPER)
        c = call(k, va, wa, vb, wb, form=FORM_CONSISTENT)
        ta_, tb_, L, d = thetas(k)
        quad = ta_ * ta_ + ta_ * tb_ + tb_ * tb_
        extra_on_b = 2.0 * E0 * I0 / L ** 2 * quad * d
        dFa = np.array(c[:2]) - np.array(p[:2])
        assert np.allclose(dFa, -extra_on_b, rtol=1e-8, atol=1e-12 * (abs(np.array(p[:2])).max() + 1))
        assert c[2] == p[2] and c[3] == p[3] and c[4] == p[4]
        assert np.linalg.norm(extra_on_b) > 0


@pytest.mark.parametrize("form", [FORM_PAPER, FORM_CONSISTENT])
def test_pure_axial_stretch(form):
    """Θ = 0, L = L0 + ΔL: force E·ΔL on A towards B (restoring), no torque, U = E ΔL²/2."""
    rng = np.random.default_rng(4)
    for _ in range(50):
        L0 = rng.uniform(0.03, 0.1)
        dL = rng.uniform(-0.2, 0.2) * L0
        psi = rng.uniform(-math.pi, math.pi)
        d = np.array([math.cos(psi), math.sin(psi)])
        pa, pb = rng.uniform(-3, 3, 2)
        ra = rng.normal(size=2)
        k = dict(ra=ra, rb=ra + (L0 + dL) * d, pa=pa, pb=pb, ua=rot(-pa) @ d, ub=rot(-pb) @ d, L0=L0)
        fax, fay, ta, tb, e = call(k, form=form)
        assert np.allclose([fax, fay], E0 * dL * d, rtol=1e-10, atol=1e-9)
        assert abs(ta) < 1e-9 and abs(tb) < 1e-9
        assert e == pytest.approx(0.5 * E0 * dL * dL, rel=1e-9)


def test_pure_rotation_of_A():
    """A turned by a small θ at fixed positions, B not: Θa = θ, Θb = 0. Moments M_A = 4EIθ/L,
    M_B = 2EIθ/L; the torque on A is −M_A (it restores: opposite to θ), on B −M_B (the energy
    prefers Θb = −Θa/2). Transverse forces: F_B = +6EIθ/L²·n (n = ẑ × d), F_A = −F_B, whose couple
    L·6EIθ/L² balances the moments. Consistent form: plus the axial 2EIθ²/L² on B along +d."""
    L0 = 0.05
    for theta in (1e-3, -2e-3, 0.01):
        for psi in (0.0, 0.7, -2.5):
            d = np.array([math.cos(psi), math.sin(psi)])
            n = np.array([-d[1], d[0]])
            k = dict(ra=np.array([0.3, -0.2]), rb=np.array([0.3, -0.2]) + L0 * d, pa=theta, pb=0.0,
                     ua=d.copy(), ub=d.copy(), L0=L0)
            fax, fay, ta, tb, e = call(k)
            eil = E0 * I0 / L0
            assert ta == pytest.approx(-4 * eil * theta, rel=1e-9)
            assert tb == pytest.approx(-2 * eil * theta, rel=1e-9)
            assert ta * theta < 0
            assert np.allclose([fax, fay], -6 * eil / L0 * theta * n, rtol=1e-9, atol=1e-9)
            assert e == pytest.approx(2 * eil * theta * theta, rel=1e-9)
            c = call(k, form=FORM_CONSISTENT)
            fb_c = -np.array(c[:2])
            assert np.allclose(fb_c, 6 * eil / L0 * theta * n + 2 * eil / L0 * theta ** 2 * d, rtol=1e-9, atol=1e-9)


def test_transverse_offset_of_B():
    """B moved sideways by δ ⟂ d (Θa = Θb = −δ/L to first order): the beam pulls B back
    (F_B·n < 0) and turns both bodies the same way, towards the new chord."""
    L0 = 0.05
    delta = 1e-4
    k = dict(ra=np.zeros(2), rb=np.array([L0, delta]), pa=0.0, pb=0.0,
             ua=np.array([1.0, 0.0]), ub=np.array([1.0, 0.0]), L0=L0)
    fax, fay, ta, tb, e = call(k)
    th = -math.atan2(delta, L0)
    L = math.hypot(L0, delta)
    d = np.array([L0, delta]) / L
    n = np.array([-d[1], d[0]])
    eil = E0 * I0 / L
    fb = -np.array([fax, fay])
    assert fb @ n == pytest.approx(6 * eil / L * 2 * th, rel=1e-9)
    assert fb @ n < 0
    assert ta == pytest.approx(-6 * eil * th, rel=1e-9) and ta > 0 and tb == pytest.approx(ta, rel=1e-12)


def test_rigid_motions_leave_the_link_unstressed_and_forces_covariant():
    """Moving and turning the whole link (bodies and chord together) rotates the forces with it
    and leaves torques and energy unchanged."""
    rng = np.random.default_rng(5)
    for _ in range(100):
        k = random_link(rng, 0.1)
        va, vb = rng.normal(size=2), rng.normal(size=2)
        wa, wb = rng.normal(size=2) * 10
        f0 = call(k, va, wa, vb, wb)
        alpha = rng.uniform(-math.pi, math.pi)
        R = rot(alpha)
        t = rng.normal(size=2)
        k2 = dict(ra=R @ k["ra"] + t, rb=R @ k["rb"] + t, pa=k["pa"] + alpha, pb=k["pb"] + alpha,
                  ua=k["ua"], ub=k["ub"], L0=k["L0"])
        f1 = call(k2, R @ va, wa, R @ vb, wb)
        assert np.allclose(f1[:2], R @ np.array(f0[:2]), rtol=1e-8, atol=1e-9 * (1 + np.abs(f0[:2]).max()))
        assert f1[2] == pytest.approx(f0[2], rel=1e-7, abs=1e-10)
        assert f1[3] == pytest.approx(f0[3], rel=1e-7, abs=1e-10)
        assert f1[4] == pytest.approx(f0[4], rel=1e-7, abs=1e-18)
    # at rest, in any placement, nothing
    for _ in range(20):
        k = random_link(rng, 0.0)
        assert np.allclose(call(k), 0.0, atol=1e-9)


def rest_link(psi=0.4, L0=0.05):
    d = np.array([math.cos(psi), math.sin(psi)])
    return dict(ra=np.array([0.1, 0.2]), rb=np.array([0.1, 0.2]) + L0 * d, pa=0.0, pb=0.0,
                ua=d.copy(), ub=d.copy(), L0=L0), d, np.array([-d[1], d[0]])


def test_damping_axial_velocity():
    """B moving away along the chord at v (L̇ = v): force γ·v on A towards B, on B −γ·v·d (resists the
    stretching rate); no moment (ψ̇ = 0)."""
    k, d, n = rest_link()
    for v in (3.0, -1.5):
        fax, fay, ta, tb, e = call(k, vb=v * d)
        assert np.allclose([fax, fay], G0 * v * d, rtol=1e-12, atol=1e-12)
        assert abs(ta) < 1e-15 and abs(tb) < 1e-15
        # the same rate from A moving the other way
        fax2, fay2, ta2, tb2, _ = call(k, va=-v * d)
        assert np.allclose([fax2, fay2], [fax, fay], rtol=1e-12)


def test_damping_spin():
    """A spinning at ω at rest geometry: Θ̇a = ω, damping moment γI/L·ω, torque on A −γIω/L (brakes
    it), none on B, and the balancing transverse couple: F_B = (γIω/L)/L·n, F_A = −F_B."""
    k, d, n = rest_link()
    L = k["L0"]
    for w in (50.0, -20.0):
        fax, fay, ta, tb, e = call(k, wa=w)
        D = G0 * I0 / L * w
        assert ta == pytest.approx(-D, rel=1e-12) and ta * w < 0
        assert tb == pytest.approx(0.0, abs=1e-15)
        assert np.allclose(-np.array([fax, fay]), D / L * n, rtol=1e-12, atol=1e-15)
        fax, fay, ta, tb, e = call(k, wb=w)
        assert tb == pytest.approx(-D, rel=1e-12) and ta == pytest.approx(0.0, abs=1e-15)
        assert np.allclose(-np.array([fax, fay]), D / L * n, rtol=1e-12, atol=1e-15)


def test_damping_transverse_velocity():
    """B moving across the chord at v: ψ̇ = v/L, Θ̇a = Θ̇b = −v/L, so both torques are +γIv/L² and the
    transverse force on B is −2γIv/L³·n: it opposes the sideways motion."""
    k, d, n = rest_link()
    L = k["L0"]
    v = 2.0
    fax, fay, ta, tb, e = call(k, vb=v * n)
    assert ta == pytest.approx(G0 * I0 * v / L ** 2, rel=1e-12)
    assert tb == pytest.approx(G0 * I0 * v / L ** 2, rel=1e-12)
    fb = -np.array([fax, fay])
    assert np.allclose(fb, -2 * G0 * I0 * v / L ** 3 * n, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("form", [FORM_PAPER, FORM_CONSISTENT])
def test_damping_power_is_minus_the_dissipation(form):
    """The damping part (forces at velocity v minus forces at rest velocities) delivers the power
    −γL̇² − γI/L (Θ̇a² + Θ̇b²) ≤ 0, exactly."""
    rng = np.random.default_rng(6)
    for _ in range(300):
        k = random_link(rng, 0.1)
        va, vb = rng.normal(size=2) * 5, rng.normal(size=2) * 5
        wa, wb = rng.normal(size=2) * 100
        f = np.array(call(k, va, wa, vb, wb, form=form)[:4])
        f0 = np.array(call(k, form=form)[:4])
        fd = f - f0
        power = fd[:2] @ np.asarray(va) - fd[:2] @ np.asarray(vb) + fd[2] * wa + fd[3] * wb
        ta_, tb_, L, d = thetas(k)
        n = np.array([-d[1], d[0]])
        rv = np.asarray(vb) - np.asarray(va)
        ldot = rv @ d
        psidot = rv @ n / L
        diss = G0 * ldot ** 2 + G0 * I0 / L * ((wa - psidot) ** 2 + (wb - psidot) ** 2)
        assert power <= 1e-12 * diss
        assert power == pytest.approx(-diss, rel=1e-9)
        # the velocity-dependent part is linear in γ, and zero at γ = 0
        f_nodamp = np.array(call(k, va, wa, vb, wb, gamma=0.0, form=form)[:4])
        assert np.allclose(f_nodamp, f0, rtol=1e-12, atol=1e-15)


def test_scenario_links():
    """The scenario's links: per_link identical beams (E and γ multiplied, I not) in a grain,
    drum.wall_per_link in a wall element, rest length P√2/3 between neighbouring triangles'
    centroids, beam directions along the rest chords, and the placed bodies are unstressed (zero
    force and energy)."""
    from drumsim.simulation import Simulation

    sim = Simulation.from_config(TINY, overrides={"beams.per_link": 3, "beams.E": 7e4, "beams.gamma": 2.0},
                                 threads=1, check_stability=False)
    ng = sim.scenario.n_grains
    lp = sim.link_par
    lij = sim.link_ij
    n_wall = int(np.sum(sim.species == 2))
    assert len(lij) == 4 * ng + n_wall
    grain_links = lij[:, 0] < 4 * ng
    assert grain_links.sum() == 4 * ng
    assert np.all(lp[grain_links, 6] == pytest.approx(3 * 7e4)) and np.all(lp[grain_links, 8] == pytest.approx(6.0))
    kw = sim.cfg["drum.wall_per_link"] if "drum.wall_per_link" in sim.cfg.flat() else 3
    assert np.all(lp[~grain_links, 6] == pytest.approx(kw * 7e4))
    assert np.all(lp[~grain_links, 8] == pytest.approx(kw * 2.0))
    assert np.all(lp[:, 7] == pytest.approx(1e-4))
    # each wall link joins a free inner triangle to its driven outer one
    assert np.all(sim.species[lij[~grain_links, 0]] == 2) and np.all(sim.species[lij[~grain_links, 1]] == 3)
    pos = sim.state.position
    ang = sim.state.angle
    for g in range(ng):
        P = sim.scenario.grain_sizes[g]
        rows = [l for l in range(len(lij)) if lij[l, 0] // 4 == g and lij[l, 0] < 4 * ng]
        assert len(rows) == 4
        pairs = {tuple(sorted(lij[l])) for l in rows}
        assert pairs == {(4 * g, 4 * g + 1), (4 * g + 1, 4 * g + 2), (4 * g + 2, 4 * g + 3), (4 * g, 4 * g + 3)}
        for l in rows:
            a, b = lij[l]
            assert lp[l, 5] == pytest.approx(P * math.sqrt(2) / 3, rel=1e-12)
            assert np.linalg.norm(pos[b] - pos[a]) == pytest.approx(lp[l, 5], rel=1e-12)
            chord = (pos[b] - pos[a]) / lp[l, 5]
            assert np.allclose(rot(ang[a]) @ lp[l, 1:3], chord, atol=1e-12)
            assert np.allclose(rot(ang[b]) @ lp[l, 3:5], chord, atol=1e-12)
    fa = np.array([link_force(pos[a, 0], pos[a, 1], ang[a], 0, 0, 0, pos[b, 0], pos[b, 1], ang[b], 0, 0, 0,
                              *lp[l, 1:5], lp[l, 5], lp[l, 6], lp[l, 7], lp[l, 8], int(lp[l, 0]))
                   for l, (a, b) in enumerate(lij)])
    assert np.abs(fa[:, :4]).max() < 1e-6 and np.abs(fa[:, 4]).max() < 1e-15


def test_soa_links_equal_scalar_and_param_blocks():
    """link_forces_soa over a block equals link_force_cs column by column, in both forms, for
    bent, stretched and moving links; link_param_blocks puts link c·SOA_CHUNK + i in column i of
    block c."""
    import math as _m

    from drumsim.models.squares.beams import (LINK_OUT_ROWS, LINK_X_ROWS, link_force_cs, link_forces_soa,
                                      link_param_blocks)
    from drumsim.models.squares.contact import SOA_CHUNK, SOA_STRIDE

    rng = np.random.default_rng(21)
    n = SOA_CHUNK + 77                          # two blocks, the second partly filled
    par = np.column_stack([rng.integers(0, 2, n).astype(float), np.cos(rng.uniform(0, 6, n)),
                           np.sin(rng.uniform(0, 6, n)), np.cos(rng.uniform(0, 6, n)),
                           np.sin(rng.uniform(0, 6, n)), rng.uniform(0.03, 0.1, n),
                           rng.uniform(1e4, 1e6, n), rng.uniform(1e-5, 1e-4, n), rng.uniform(0, 10, n)])
    blocks = link_param_blocks(par)
    assert blocks.shape == (2, 9 * SOA_STRIDE)
    assert np.array_equal(blocks[1].reshape(9, SOA_STRIDE)[:, 76], par[SOA_CHUNK + 76])
    assert np.all(blocks[1].reshape(9, SOA_STRIDE)[:, 77:] == 0.0)
    state = rng.normal(size=(n, LINK_X_ROWS))
    phi = rng.uniform(-20, 20, (n, 2))
    state[:, 2], state[:, 3] = np.cos(phi[:, 0]), np.sin(phi[:, 0])
    state[:, 9], state[:, 10] = np.cos(phi[:, 1]), np.sin(phi[:, 1])
    state[:, 4:7] *= 10.0
    state[:, 11:14] *= 10.0
    for c in range(2):
        lo = c * SOA_CHUNK
        cnt = min(SOA_CHUNK, n - lo)
        X = np.zeros(LINK_X_ROWS * SOA_STRIDE)
        for r in range(LINK_X_ROWS):
            X[r * SOA_STRIDE:r * SOA_STRIDE + cnt] = state[lo:lo + cnt, r]
        out = np.zeros(LINK_OUT_ROWS * SOA_STRIDE)
        link_forces_soa(cnt, X, blocks[c], out)
        out = out.reshape(LINK_OUT_ROWS, SOA_STRIDE)
        for i in range(0, cnt, 7):
            l = lo + i
            p = par[l]
            ref = link_force_cs(*state[l, :14], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[0])
            assert tuple(out[:, i]) == ref
            assert all(_m.isfinite(v) for v in ref)

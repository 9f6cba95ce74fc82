#!/usr/bin/env python3
"""Time-step / density stability study behind grains.density = 12 g/cm² (docs/STABILITY.md).

The paper (Buchholtz, Pöschel & Tillemans 1995, §3) gives δt = 2e-5 s, Y, E, I, γ and 2 beams per
link but no density. This script measures, with the project's own kernels:

1. the Gear scheme's own limit: spectral radius of one step on x'' = −ω²x against ω·δt for
   c0 = 3/16 and 3/20 (float64 eigenvalues, and 60-digit roots of the exact characteristic
   polynomial where |λ| − 1 is below round-off), confirmed with ``integrate.gear_oscillator``;
2. per density ρ: ω·δt of the smallest grain's beam modes (P = size_min exactly), of a wall element
   and of a face contact (``stability.stability_report``), the damped spectral radius at δt and
   1.25·δt, the largest stable δt;
3. a free grain (no gravity, no contact) deformed at random and run for 50,000 steps: does its
   internal energy decay or grow, at the predicted rate?
4. at ρ = 12: restitution and peak overlap of grain–grain and grain–wall collisions;
5. overlaps and beam strain of a settled bed (configs/paper.toml, drum at rest).

    NUMBA_NUM_THREADS=1 .venv/bin/python scripts/stability_study.py [--quick] [--out FILE]

Output: a markdown report (stdout, or FILE with --out); progress on stderr. One thread, CGS units.
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")   # before Numba starts

import argparse
import datetime
import math
import platform
import sys
import time
from decimal import Decimal, getcontext
from fractions import Fraction
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "paper.toml"

from drumsim.models.common import constants as K                                    # noqa: E402
from drumsim import numerics as N                                  # noqa: E402
from drumsim import stability as S                                 # noqa: E402
from drumsim.config import load_config                             # noqa: E402
from drumsim.stability import resolve                             # noqa: E402
from drumsim.integrate import gear_oscillator                      # noqa: E402
from drumsim.models.squares.build import build, square_triangles   # noqa: E402
from drumsim.models.squares.stability import link_jacobian         # noqa: E402
from drumsim.simulation import Simulation                          # noqa: E402

C0S = {"3/16": 3.0 / 16.0, "3/20": 3.0 / 20.0}
DT = 2e-5
# no settling drag, drum at rest: the first schedule segment is a measured stage at Ω = 0
FREE = {"schedule.settle_time": 0.0, "schedule.relax_time": 0.0, "schedule.omega_min": 0.0,
        "schedule.omega_max": 0.0, "schedule.stage_time": 100.0, "schedule.branches": "up"}


def log(msg):
    print(msg, file=sys.stderr, flush=True)


def fmt_dev(r):
    """Spectral radius r as r − 1 in scientific notation."""
    return f"{r - 1.0:+.2e}"


# ------------------------------------------------------------------------------------------------
# 1. the Gear scheme on x'' = −ω²x
# ------------------------------------------------------------------------------------------------

def gear_matrix(h, c0, g=0.0):
    """One Gear step on x'' = −ω²x − Γx' as a 6×6 map of the scaled stack, h = ω·δt, g = Γ·δt."""
    return N.gear_map_1dof(h * h, g, 1.0, c0)


def osc_radius(h, c0):
    """Spectral radius through the project's own routine (numerics.gear_spectral_radius)."""
    return N.gear_spectral_radius(np.array([[h * h]]), np.zeros((1, 1)), np.ones(1), 1.0, c0)


def gear_limit(c0):
    """Largest ω·δt with spectral radius ≤ 1 on x'' = −ω²x (0 if unstable already at 0.05)."""
    if osc_radius(0.05, c0) > 1.0:
        return 0.0
    return N.bisect_largest(lambda h: osc_radius(h, c0) <= 1.0, 0.05, 1.0, 50)


def osc_roots(h, c0):
    ev = np.linalg.eigvals(gear_matrix(h, c0))
    principal = ev[np.argmin(np.abs(ev - np.exp(1j * h)))]
    parasitic = max(abs(e) for e in ev if abs(e - principal) > 1e-12 and abs(e - np.conj(principal)) > 1e-12)
    return principal, parasitic


def exact_principal_dev(h: Fraction, c0: Fraction, digits=60):
    """|λ| − 1 of the principal root for rational h, c0: the characteristic polynomial is exact
    (Faddeev–LeVerrier in fractions), the root is polished by Newton in 60-digit decimals."""
    coef = [c0, Fraction(251, 360), Fraction(1), Fraction(11, 18), Fraction(1, 6), Fraction(1, 60)]
    d = [-h * h / 2, Fraction(0), Fraction(-1), Fraction(0), Fraction(0), Fraction(0)]
    pas = [[Fraction(math.comb(j, i)) if j >= i else Fraction(0) for j in range(6)] for i in range(6)]
    B = [[(1 if i == k else 0) + coef[i] * d[k] for k in range(6)] for i in range(6)]
    A = [[sum(B[i][k] * pas[k][j] for k in range(6)) for j in range(6)] for i in range(6)]
    n = 6
    c = [Fraction(0)] * (n + 1)
    c[n] = Fraction(1)
    Mk = [[Fraction(0)] * n for _ in range(n)]
    for k in range(1, n + 1):
        AM = [[sum(A[i][m] * Mk[m][j] for m in range(n)) for j in range(n)] for i in range(n)]
        Mk = [[AM[i][j] + (c[n - k + 1] if i == j else 0) for j in range(n)] for i in range(n)]
        AMk = [[sum(A[i][m] * Mk[m][j] for m in range(n)) for j in range(n)] for i in range(n)]
        c[n - k] = -sum(AMk[i][i] for i in range(n)) / k
    getcontext().prec = digits
    cd = [Decimal(x.numerator) / Decimal(x.denominator) for x in c]
    z0 = osc_roots(float(h), float(c0))[0]
    zr, zi = Decimal(repr(float(z0.real))), Decimal(repr(float(z0.imag)))
    for _ in range(60):
        pr, pi_, dr, di = Decimal(0), Decimal(0), Decimal(0), Decimal(0)
        for a in reversed(cd):                       # Horner for p and p'
            dr, di = dr * zr - di * zi + pr, dr * zi + di * zr + pi_
            pr, pi_ = pr * zr - pi_ * zi + a, pr * zi + pi_ * zr
        den = dr * dr + di * di
        zr, zi = zr - (pr * dr + pi_ * di) / den, zi - (pi_ * dr - pr * di) / den
    return float((zr * zr + zi * zi).sqrt() - 1)


def osc_amplitude(x, theta, n):
    """Amplitude at sample n of a sampled sinusoid of known phase step θ: A² = (x_n² − x_{n−1}x_{n+1})/sin²θ."""
    return math.sqrt(max(x[n] ** 2 - x[n - 1] * x[n + 1], 0.0)) / abs(math.sin(theta))


def section_gear(quick):
    out = ["## 1. The Gear scheme on an undamped oscillator", ""]
    hs = [0.05, 0.1, 0.2, 0.3, 0.31, 0.32, 0.33, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]
    star = {}
    for name, c0 in C0S.items():
        star[name] = gear_limit(c0)
        # the period-2 (λ ≈ −1) parasitic root reaching 1: strong instability
        lo2, hi2 = 0.3, 2.0
        for _ in range(50):
            mid = 0.5 * (lo2 + hi2)
            lo2, hi2 = (mid, hi2) if osc_roots(mid, c0)[1] <= 1.0 else (lo2, mid)
        star[name + "p"] = lo2
    out += ["Spectral radius r of one Gear step (6 values, c = (c0, 251/360, 1, 11/18, 1/6, 1/60)) on "
            "x'' = −ω²x, as r − 1, against h = ω·δt (float64 eigenvalues of the 6×6 map, "
            "`stability.gear_spectral_radius`); `parasitic` is the largest |λ| of the four spurious roots.", "",
            "| ω·δt | r − 1, c0 = 3/16 | parasitic, 3/16 | r − 1, c0 = 3/20 | parasitic, 3/20 |",
            "|---:|---:|---:|---:|---:|"]
    for h in hs:
        row = [f"{h:.2f}"]
        for c0 in C0S.values():
            row += [fmt_dev(osc_radius(h, c0)), f"{osc_roots(h, c0)[1]:.4f}"]
        out.append("| " + " | ".join(row) + " |")
    out += ["", f"* c0 = 3/16: r ≤ 1 up to **ω·δt = {star['3/16']:.4f}** (the principal pair leaves the "
            f"unit circle, weakly: r − 1 = {osc_radius(0.4, 3/16) - 1:.1e} at 0.4, "
            f"{osc_radius(0.5, 3/16) - 1:.1e} at 0.5); the parasitic root at λ ≈ −1 leaves it at "
            f"ω·δt = {star['3/16p']:.3f} (strong, period-2 blow-up).",
            "* c0 = 3/20: no interval of stability"
            + (f" (bisection found r ≤ 1 below {star['3/20']:.4f})" if star["3/20"] > 0 else "")
            + f"; the parasitic root leaves the unit circle at ω·δt = {star['3/20p']:.3f}.", ""]
    # exact check at small h
    out += ["Principal root |λ| − 1 from the exact characteristic polynomial (rational h, 60 digits), "
            "where float64 cannot resolve it:", "",
            "| ω·δt | c0 = 3/16 | c0 = 3/20 |", "|---:|---:|---:|"]
    exact = {}
    for h in (Fraction(1, 1000), Fraction(1, 100), Fraction(1, 20), Fraction(1, 10), Fraction(3, 10)):
        a = exact_principal_dev(h, Fraction(3, 16))
        b = exact_principal_dev(h, Fraction(3, 20))
        exact[float(h)] = (a, b)
        out.append(f"| {float(h):g} | {a:+.3e} | {b:+.3e} |")
    p16 = math.log(exact[0.01][0] / exact[0.001][0]) / math.log(10)
    p20 = math.log(exact[0.01][1] / exact[0.001][1]) / math.log(10)
    out += ["", f"Small-h behaviour: |λ| − 1 ≈ {exact[0.01][0] / 0.01 ** round(p16):+.3g}·h^{round(p16)} for 3/16 "
            f"(numerical damping, fitted exponent {p16:.2f}) and ≈ {exact[0.01][1] / 0.01 ** round(p20):+.3g}·h^{round(p20)} "
            f"for 3/20 (fitted exponent {p20:.2f}): **c0 = 3/20 amplifies an undamped oscillator at every ω·δt > 0**, "
            "far too weakly to matter below ω·δt ≈ 0.1 (|λ|^(10⁶ steps) − 1 < 10⁻³ there).", ""]
    # empirical
    nst = 100_000
    out += [f"Empirical: `integrate.gear_oscillator(ω = 1, δt = h, {nst:,} steps)` from x = 1, v = 0. Amplitude "
            "A_n = √(x_n² − x_{n−1}x_{n+1})/|sin θ| (θ the principal root's phase, exact for a pure "
            "sinusoid once the parasitic roots have died), ratio A(end)/A(step 50) against r^(N − 50):", "",
            "| c0 | ω·δt | A(end)/A(50) measured | r^(N−50) predicted |", "|---|---:|---:|---:|"]
    cases = [("3/16", star["3/16"] - 0.01), ("3/16", star["3/16"] + 0.01), ("3/16", 0.5),
             ("3/20", 0.1), ("3/20", 0.2), ("3/20", 0.3)]
    for name, h in cases:
        c0 = C0S[name]
        x = gear_oscillator(1.0, h, nst, c0)
        lam, _ = osc_roots(h, c0)
        theta = abs(np.angle(lam))
        ratio = osc_amplitude(x, theta, nst - 1) / osc_amplitude(x, theta, 50)
        pred = abs(lam) ** (nst - 50)
        out.append(f"| {name} | {h:.4f} | {ratio:.7g} | {pred:.7g} |")
    out.append("")
    return out, star


# ------------------------------------------------------------------------------------------------
# 2. spectral analysis per density
# ------------------------------------------------------------------------------------------------

def analysis_config(rho, extra=None):
    over = {"grains.density": float(rho), "grains.size_min": 0.1, "grains.size_max": 0.1, "grains.n_grains": 1}
    over.update(extra or {})
    return resolve(load_config(PAPER, over))


def part_matrices(cfg, sc):
    """Linearised K, C, M of the smallest grain's 4 triangles and of one wall element's free triangle
    (the same construction as stability.stability_report)."""
    g = int(np.argmin(sc.grain_sizes))
    parts = {"grain beams": list(range(4 * g, 4 * g + 4)),
             "wall element": [int(np.nonzero(sc.species == K.SPECIES_WALL_FREE)[0][0])]}
    out = {}
    for name, bodies in parts.items():
        sel = [k for k, (a, b) in enumerate(sc.link_ij) if a in bodies or b in bodies]
        out[name] = link_jacobian(sc.position, sc.mass, sc.inertia, sc.link_ij[sel], sc.link_par[sel], bodies)
    return out


def analyse_density(rho):
    cfg = analysis_config(rho)
    sc = build(cfg, np.random.default_rng(cfg["seed"]))
    rep = S.stability_report(cfg, sc)
    mats = part_matrices(cfg, sc)
    K, C, M = mats["grain beams"]
    Kr, Cr, _ = N.deformation_modes(K, C, M)
    gam_max = float(np.linalg.eigvalsh(0.5 * (Cr + Cr.T)).max())
    res = {"rho": rho, "rep": rep, "gamma_max": gam_max,
           "r_beam": [N.gear_spectral_radius(K, C, M, f * DT, cfg["time.gear_c0"]) for f in (1.0, 1.25)],
           "r_wall": [N.gear_spectral_radius(*mats["wall element"], f * DT, cfg["time.gear_c0"]) for f in (1.0, 1.25)],
           "r_contact": [osc_radius(rep["omegas"]["contact"] * f * DT, cfg["time.gear_c0"]) for f in (1.0, 1.25)]}
    return res


def section_density(densities, star):
    out = ["## 2. Spectral analysis against density (P = size_min = 0.1 cm exactly)", "",
           "One grain of side exactly 0.1 cm (overrides `grains.size_min = grains.size_max = 0.1`, "
           "`grains.n_grains = 1`), paper parameters, δt = 2e-5 s, c0 = 3/16. ω: highest undamped "
           "frequency of the linearised beams of the grain (12 dof), of a wall element's free triangle "
           "on its driven partner, and of a face contact of two of the smallest triangles, "
           "ω_c = √(Y·P/m_eff), m_eff = m_tri/2 (`stability_report`). Γ_max: largest eigenvalue of "
           "M^(−1/2) C M^(−1/2) on the grain's deformation modes. r: spectral radius of the damped Gear "
           "map of the grain (beams), wall element, and undamped contact, at δt and 1.25·δt. "
           "δt_max: beams and wall by bisection on r ≤ 1; contact = 0.32/ω_c (`time.stability_limit`).", "",
           "| ρ (g/cm²) | ω_beam (1/s) | ω_beam·δt | Γ_max·δt | ω_c·δt | ω_wall·δt | r_beam − 1 @δt | "
           "r_beam − 1 @1.25δt | r_contact − 1 @δt | r_contact − 1 @1.25δt | δt_max beams (s) | "
           "δt_max contact (s) | δt_max wall (s) | δt_max/δt |",
           "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    rows = {}
    for rho in densities:
        r = analyse_density(rho)
        rows[rho] = r
        rep = r["rep"]
        om, dm = rep["omegas"], rep["dt_max_parts"]
        out.append(f"| {rho:g} | {om['grain beams']:.4g} | {om['grain beams'] * DT:.3f} | {r['gamma_max'] * DT:.3f} | "
                   f"{om['contact'] * DT:.3f} | {om['wall element'] * DT:.3f} | {fmt_dev(r['r_beam'][0])} | "
                   f"{fmt_dev(r['r_beam'][1])} | {fmt_dev(r['r_contact'][0])} | {fmt_dev(r['r_contact'][1])} | "
                   f"{dm['grain beams']:.3e} | {dm['contact']:.3e} | {dm['wall element']:.3e} | "
                   f"{rep['dt_max'] / DT:.3f} |")
    out.append("")
    need = []
    for f in (1.0, 1.25):
        lo, hi = 1.0, 50.0
        for _ in range(30):
            mid = math.sqrt(lo * hi)
            cfg = analysis_config(mid)
            ok = S.stability_report(cfg, build(cfg, np.random.default_rng(cfg["seed"])))["dt_max"] >= f * DT
            lo, hi = (lo, mid) if ok else (mid, hi)
        need.append(hi)
    out += [f"Smallest density for which δt = 2e-5 s is stable (P = 0.1 cm): **ρ = {need[0]:.2f} g/cm²**; "
            f"for which 1.25·δt = 2.5e-5 s is stable: **ρ = {need[1]:.2f} g/cm²** (bisection on ρ of the "
            "overall δt_max).", ""]
    # the seed-1 bed of configs/paper.toml
    cfg = resolve(load_config(PAPER))
    sc = build(cfg, np.random.default_rng(cfg["seed"]))
    rep = S.stability_report(cfg, sc)
    out += [f"For reference, `configs/paper.toml` as run (seed {cfg['seed']}, {sc.n_grains} grains, smallest "
            f"P = {sc.grain_sizes.min():.5f} cm): δt_max = {rep['dt_max']:.4e} s "
            f"(= {rep['dt_max'] / DT:.3f}·δt, limited by the {rep['limited_by']}), ω_max·δt = {rep['omega_dt']:.3f}.",
            f"Exact undamped contact limit (section 1): ω_c·δt ≤ {star['3/16']:.4f}; "
            f"the configured 0.32 is just beyond it, where |λ| − 1 = {osc_radius(0.32, 3 / 16) - 1:.1e} per step "
            "(an e-fold in millions of steps).", ""]
    return out, rows


# ------------------------------------------------------------------------------------------------
# 3. a free grain
# ------------------------------------------------------------------------------------------------

def free_grain_sim(rho, dt, n_grains=1, size=0.1, extra=None):
    over = {"grains.n_grains": n_grains, "grains.density": float(rho), "grains.size_min": size,
            "grains.size_max": size, "time.dt": dt, **FREE}
    over.update(extra or {})
    sim = Simulation.from_config(PAPER, overrides=over, threads=1, check_stability=False)
    sim.stepper.prm[K.P_GY] = 0.0  # drum.gravity must be > 0: switch it off in the kernels' parameters
    return sim


def internal_energy(sim, idx):
    """Beam energy plus the kinetic energy of the grain's bodies ``idx`` less that of its rigid motion
    (translation of the centre of mass and rotation with the grain's angular momentum), erg."""
    m, _ = sim.measure()
    st = sim.state
    ms, J = sim.bodies.mass[idx], sim.bodies.inertia[idx]
    x, v, w = st.position[idx], st.velocity[idx], st.angular_velocity[idx]
    M = ms.sum()
    xc, vc = (ms[:, None] * x).sum(0) / M, (ms[:, None] * v).sum(0) / M
    r, u = x - xc, v - vc
    L = (ms * (r[:, 0] * u[:, 1] - r[:, 1] * u[:, 0])).sum() + (J * w).sum()
    Itot = (ms * (r ** 2).sum(1)).sum() + J.sum()
    ke = 0.5 * (ms * (u ** 2).sum(1)).sum() + 0.5 * (J * w * w).sum() - 0.5 * L * L / Itot
    return float(m["beam_energy"] + ke), float(w.mean())


def fit_rate(steps, es, lo=1e-17, hi=1e6, skip=20, span=2000):
    """Slope of ln(E/E0) per step over the last half (at most ``span`` steps) of the first contiguous
    stretch after ``skip`` steps where lo < E/E0 < hi: the least stable mode, once the others have
    died and before round-off or nonlinearity."""
    band = np.isfinite(es) & (es > lo) & (es < hi)
    k = int(np.searchsorted(steps, skip))
    while k < len(steps) and not band[k]:
        k += 1
    j = k
    while j + 1 < len(steps) and band[j + 1]:
        j += 1
    i = j
    half = min(span, 0.5 * (steps[j] - steps[k]))
    while i > k and steps[j] - steps[i - 1] <= half:
        i -= 1
    if j - i < 3:
        # growth so fast that the band is left within ~20 steps: start earlier
        return fit_rate(steps, es, lo, hi, 5, span) if skip > 5 else float("nan")
    return float(np.polyfit(steps[i:j + 1], np.log(es[i:j + 1]), 1)[0])


def free_grain_run(rho, dt, nsteps, seed=7, scale=1.0, stop_above=math.inf):
    sim = free_grain_sim(rho, dt)
    rng = np.random.default_rng(seed)
    idx = np.nonzero(sim.bodies.grain == 0)[0]
    P = float(sim.scenario.grain_sizes[0])
    w_beam = sim.stability["omegas"]["grain beams"]
    st = sim.state
    pos, ang, vel, angv = st.position, st.angle, st.velocity, st.angular_velocity
    pos[idx] -= pos[idx].mean(axis=0)                       # grain at the drum centre
    pos[idx] += rng.normal(0.0, 0.01 * scale * P, (4, 2))
    ang[idx] += rng.normal(0.0, 0.01 * scale, 4)
    vel[idx] = rng.normal(0.0, 0.01 * scale * P * w_beam, (4, 2))
    angv[idx] = rng.normal(0.0, 0.01 * scale * w_beam, 4)
    m = sim.bodies.mass[idx]
    J = sim.bodies.inertia[idx]
    vel[idx] -= (m[:, None] * vel[idx]).sum(0) / m.sum()   # no drift
    r = pos[idx] - (m[:, None] * pos[idx]).sum(0) / m.sum()
    Ltot = (m * (r[:, 0] * vel[idx, 1] - r[:, 1] * vel[idx, 0])).sum() + (J * angv[idx]).sum()
    Om = Ltot / ((m * (r ** 2).sum(1)).sum() + J.sum())   # no rigid spin
    vel[idx, 0] += Om * r[:, 1]
    vel[idx, 1] -= Om * r[:, 0]
    angv[idx] -= Om
    sim.set_state(position=pos, angle=ang, velocity=vel, angular_velocity=angv)
    e0, _ = internal_energy(sim, idx)
    steps, es = [0], [1.0]
    status = "ran"
    while sim.step < nsteps:
        chunk = 1 if sim.step < 1000 else 100             # every step early: fast growth is resolved
        try:
            sim.advance(min(chunk, nsteps - sim.step))
        except (FloatingPointError, RuntimeError):
            status = "blew up"
            break
        e, _ = internal_energy(sim, idx)
        steps.append(sim.step)
        es.append(e / e0)
        if not math.isfinite(e):
            status = "blew up"
            break
        if e > stop_above * e0 or (e < 1e-18 * e0 and stop_above < math.inf):
            break
    steps, es = np.array(steps), np.array(es)
    _, spin = internal_energy(sim, idx) if status == "ran" else (0.0, float("nan"))
    pos = sim.state.position[idx]
    L0 = sim.scenario.link_par[0, 5]
    strain = float(np.abs(np.linalg.norm(pos[[1, 2, 3, 0]] - pos, axis=1) / L0 - 1).max())
    return {"rho": rho, "dt": dt, "steps": int(sim.step), "status": status, "e_end": float(es[-1]),
            "e_max": float(np.nanmax(es[1:])), "rate": fit_rate(steps, es), "stab": sim.stability, "P": P,
            "spin": spin, "strain_end": strain}


def section_free_grain(cases, nsteps):
    out = ["## 3. A free grain: does its deformation decay?", "",
           f"One grain of P = 0.1 cm (`grains.n_grains = 1`, `grains.size_min = grains.size_max = 0.1`), "
           "gravity off (`sim.stepper.prm[engine.P_GY] = 0`), no settling drag (settle and relax times 0, Ω = 0), "
           "moved to the drum centre, far from the wall. Each triangle displaced by N(0, 0.01·P) per "
           "coordinate and turned by N(0, 0.01 rad); velocities N(0, 0.01·P·ω_beam), angular velocities "
           "N(0, 0.01·ω_beam); the grain's net momentum and rigid spin removed. E = beam energy + kinetic "
           "energy less that of the grain's rigid motion (translation, and rotation at L/I), sampled every "
           "step for 1000 steps, then every 100. Predicted rate: 2·ln r_beam per step (the energy of the "
           "least stable mode); measured: in a second run with the same perturbation scaled by 10⁻⁴ "
           "(linear regime), slope of ln E over the last half (at most 2000 steps) of the first stretch "
           "after step 20 where 10⁻¹⁷ < E/E₀ < 10⁶. The other columns are from the 1 % run, "
           f"{nsteps:,} steps; 'spin' is the grain's rigid angular velocity at the end.", "",
           "| ρ (g/cm²) | δt (s) | predicted δt_max (s) | predicted | r_beam − 1 | predicted 2 ln r /step | "
           "measured d ln E/dstep (linear run) | max E/E₀ (after step 0) | E/E₀ at end | steps run | observed |",
           "|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---|"]
    res = []
    for rho, dt in cases:
        r = free_grain_run(rho, dt, nsteps)
        r["rate"] = free_grain_run(rho, dt, 20_000, scale=1e-4, stop_above=1e7)["rate"]   # linear regime
        cfg = analysis_config(rho, {"time.dt": dt})
        sc = build(cfg, np.random.default_rng(cfg["seed"]))
        K, C, M = part_matrices(cfg, sc)["grain beams"]
        rb = N.gear_spectral_radius(K, C, M, dt, cfg["time.gear_c0"])
        dtmax = r["stab"]["dt_max_parts"]["grain beams"]
        pred = "stable" if dt <= dtmax else "unstable"
        grew = r["status"] == "blew up" or r["e_max"] > 1.0
        obs = ("grows" if grew else "decays") + (" (blew up)" if r["status"] == "blew up" else "")
        if grew and r["status"] == "ran":
            obs += f"; at the end: spin {r['spin']:.0f} rad/s, link strain {r['strain_end']:.2g}"
        r.update(pred=pred, obs=obs, r_beam=rb)
        res.append(r)
        out.append(f"| {rho:g} | {dt:.1e} | {dtmax:.3e} | {pred} | {fmt_dev(rb)} | {2 * math.log(rb):+.2e} | "
                   f"{r['rate']:+.2e} | {r['e_max']:.3g} | {r['e_end']:.2e} | {r['steps']:,} | {obs} |")
        log(f"  free grain ρ={rho} δt={dt}: {obs}, rate {r['rate']:.3e} vs {2 * math.log(rb):.3e}")
    agree = all((x["pred"] == "stable") == x["obs"].startswith("decays") for x in res)
    out += ["", f"Prediction and observation agree in {'every case' if agree else 'NOT every case'}.", ""]
    return out, res


# ------------------------------------------------------------------------------------------------
# 4. collisions
# ------------------------------------------------------------------------------------------------

def grain_com(sim, g):
    idx = np.nonzero(sim.bodies.grain == g)[0]
    m = sim.bodies.mass[idx]
    st = sim.state
    return (m[:, None] * st.position[idx]).sum(0) / m.sum(), (m[:, None] * st.velocity[idx]).sum(0) / m.sum()


def place_grain(pos, ang, vel, angv, first, P, centre, phi, v):
    _, tc = square_triangles(P)
    c, s = math.cos(phi), math.sin(phi)
    rot = np.array([[c, -s], [s, c]])
    for k in range(4):
        pos[first + k] = centre + rot @ tc[k]
        ang[first + k] = phi
        vel[first + k] = v
        angv[first + k] = 0.0


def run_collision(sim, max_steps=100000):
    """Advance step by step until the bodies have touched and no longer touch; peak depth/size."""
    peak, touched, nstep_contact = 0.0, False, 0
    for _ in range(max_steps):
        sim.advance(1)
        m, _ = sim.measure()
        if m["n_contacts"] > 0:
            touched = True
            nstep_contact += 1
            peak = max(peak, float(m["max_overlap"]))
        elif touched:
            return peak, nstep_contact, True
    return peak, nstep_contact, False


def grain_grain(rho, P, v, offset=0.0, dt=DT):
    sim = free_grain_sim(rho, dt, n_grains=2, size=P)
    st = sim.state
    pos, ang, vel, angv = st.position, st.angle, st.velocity, st.angular_velocity
    gap = 0.05 * P
    place_grain(pos, ang, vel, angv, 0, P, np.array([-(P + gap) / 2, -offset * P / 2]), 0.0, np.array([v / 2, 0.0]))
    place_grain(pos, ang, vel, angv, 4, P, np.array([(P + gap) / 2, offset * P / 2]), 0.0, np.array([-v / 2, 0.0]))
    sim.set_state(position=pos, angle=ang, velocity=vel, angular_velocity=angv)
    peak, nc, done = run_collision(sim)
    (_, v0), (_, v1) = grain_com(sim, 0), grain_com(sim, 1)
    rel = v1 - v0
    return {"e": float(np.hypot(*rel)) / v, "e_x": float(rel[0]) / v, "peak": peak, "steps": nc, "done": done}


def grain_wall(rho, P, v, aim, dt=DT, extra=None):
    """Grain shot radially at the wall, face on, at an element's inner apex ('apex') or midway
    between two elements ('gap'), drum at rest. ``extra``: config overrides (e.g. the wall's beams)."""
    sim = free_grain_sim(rho, dt, n_grains=1, size=P, extra=extra)
    nw = sim.cfg["drum.wall_elements"]
    h = sim.cfg["drum.wall_size"] / math.sqrt(2.0)
    R = sim.cfg["drum.diameter"] / 2.0
    beta = 1.5 * math.pi + (math.pi / nw if aim == "gap" else 0.0)   # element 42 of 56 is at 3π/2
    er = np.array([math.cos(beta), math.sin(beta)])
    r_apex = R - 2 * h
    st = sim.state
    pos, ang, vel, angv = st.position, st.angle, st.velocity, st.angular_velocity
    place_grain(pos, ang, vel, angv, 0, P, (r_apex - P / 2 - 0.05 * P) * er, beta - 1.5 * math.pi, v * er)
    sim.set_state(position=pos, angle=ang, velocity=vel, angular_velocity=angv)
    peak, nc, done = run_collision(sim)
    _, vg = grain_com(sim, 0)
    vr = float(vg @ er)
    return {"e": float(np.hypot(*vg)) / v, "e_n": -vr / v, "peak": peak, "steps": nc, "done": done}


def auto_dt(rho):
    """The step that ``time.dt = "auto"`` gives configs/paper.toml at density ρ (s)."""
    return resolve(load_config(PAPER, {"grains.density": float(rho), "time.dt": "auto"}))["time.dt"]


def section_restitution(densities):
    """Effective restitution against the density, each at its own "auto" step: grain–grain head on
    (P = 0.15 cm, 10 cm/s) and grain–wall (10 cm/s, at an element's apex and at a joint)."""
    out = ["## 4b. Restitution against the density", "",
           "Each density at its own `time.dt = \"auto\"` step; collisions as in section 4 (gravity off, drum "
           "at rest). Grain–grain: two grains of P = 0.15 cm head on at 10 cm/s (e = relative speed after / "
           "before); grain–wall: one grain of P = 0.15 cm shot radially at 10 cm/s (e_n = radial rebound / "
           "approach), at an element's apex and at a joint.", "",
           "δt_max: the largest stable step of configs/paper.toml at that density (`stability_report`, the "
           "part named limits it); the auto step is 0.6 of it rounded down to 2 digits; the self-weight "
           "estimate 3φρgh/(2n_bE) is for the half-filled 4 cm drum (`stability.self_weight_strain`).", "",
           "| ρ (g/cm²) | δt_max (s) | limited by | auto δt (s) | self-weight estimate | e grain–grain | "
           "e_x grain–grain | peak overlap/size | e_n wall, apex | e_n wall, joint | contact steps (grain–grain) |",
           "|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for rho in densities:
        dt = auto_dt(rho)
        cfg = resolve(load_config(PAPER, {"grains.density": float(rho), "time.dt": dt}))
        sc = build(cfg, np.random.default_rng(cfg["seed"]))
        rep = S.stability_report(cfg, sc)
        est = S.self_weight_strain(cfg, sc)["strain"]
        gg = grain_grain(rho, 0.15, 10.0, dt=dt)
        wa = grain_wall(rho, 0.15, 10.0, "apex", dt=dt)
        wj = grain_wall(rho, 0.15, 10.0, "gap", dt=dt)
        out.append(f"| {rho:g} | {rep['dt_max']:.3e} | {rep['limited_by']} | {dt:g} | {100 * est:.1f} % | "
                   f"{gg['e']:.3f} | {gg['e_x']:.3f} | {gg['peak']:.4f} | {wa['e_n']:.3f} | "
                   f"{wj['e_n']:.3f} | {gg['steps']}{'' if gg['done'] else ' (no separation)'} |")
        log(f"  restitution ρ={rho}: gg {gg['e']:.3f}, wall {wa['e_n']:.3f}/{wj['e_n']:.3f}")
    out.append("")
    return out


def section_wall_restitution(per_links, rho=4.0, speeds=(5.0, 10.0, 20.0)):
    """Grain–wall restitution against the wall's beams per link (drum.wall_per_link) at density ρ and
    its auto step: one grain of P = 0.15 cm shot radially at an element's apex and at a joint."""
    dt = auto_dt(rho)
    out = ["## 4c. Grain–wall restitution against the wall's beams", "",
           f"ρ = {rho:g} g/cm², δt = {dt:g} s (auto); gravity off, drum at rest; one grain of P = 0.15 cm shot "
           "radially (e_n = radial rebound / approach) at an element's inner apex and at the joint between two "
           "elements. `drum.wall_per_link` = 2 is the grains' own link (the paper's wall: inner triangles that obey "
           "Eqs. 8–20); 40 was drumsim's default before docs/FIDELITY.md §4.", "",
           "| wall beams per link | speed (cm/s) | e_n apex | e_n joint | peak overlap/size apex | peak overlap/size joint |",
           "|---:|---:|---:|---:|---:|---:|"]
    for npl in per_links:
        for v in speeds:
            extra = {"drum.wall_per_link": int(npl)}
            a = grain_wall(rho, 0.15, v, "apex", dt=dt, extra=extra)
            j = grain_wall(rho, 0.15, v, "gap", dt=dt, extra=extra)
            out.append(f"| {int(npl)} | {v:g} | {a['e_n']:.3f} | {j['e_n']:.3f} | {a['peak']:.4f} | {j['peak']:.4f} |")
            log(f"  wall restitution per_link={npl} v={v}: {a['e_n']:.3f}/{j['e_n']:.3f}")
    out.append("")
    return out


def section_collisions(rho, quick):
    sizes = [0.1] if quick else [0.1, 0.15, 0.2]
    speeds = [10.0] if quick else [5.0, 10.0, 30.0]
    out = [f"## 4. Collisions at ρ = {rho:g} g/cm²", "",
           "Gravity off, drum at rest, no drag, grains of equal side P placed at rest shape, face on, "
           "5 % of P apart, centres on a line (offset 0) or offset sideways by 5 % of P (a check on the "
           "degenerate exactly-aligned faces). `sim.measure()` every step; the collision ends at the first step with no "
           "contact after contact. Grain–grain: e = |V₁ − V₀|/v (relative velocity of the centres of mass "
           "after / before); e_x its component along the line of approach. Peak overlap: largest "
           "`max_overlap` (depth = Q/|chord| over the smaller grain size) during the collision.", "",
           "| P (cm) | approach speed (cm/s) | lateral offset / P | e | e_x | peak overlap depth / size | contact steps |",
           "|---:|---:|---:|---:|---:|---:|---:|"]
    res = {"gg": [], "gw": []}
    for P in sizes:
        for v, off in [(v, 0.0) for v in speeds] + [(10.0, 0.05)]:
            r = grain_grain(rho, P, v, offset=off)
            res["gg"].append((P, v, off, r))
            out.append(f"| {P:g} | {v:g} | {off:g} | {r['e']:.3f} | {r['e_x']:.3f} | {r['peak']:.4f} | {r['steps']}"
                       f"{'' if r['done'] else ' (no separation)'} |")
    out += ["", "Grain–wall: one grain shot radially outward at the wall at 10 cm/s, face on, aimed at the "
            "inner apex of a wall element or at the joint between two elements. e = |v'|/v (speed ratio), "
            "e_n = −v'_r/v (radial rebound).", "",
            "| P (cm) | aim | e = speed ratio | e_n radial | peak overlap depth / size | contact steps |",
            "|---:|---|---:|---:|---:|---:|"]
    for P in sizes:
        for aim in ("apex", "gap"):
            r = grain_wall(rho, P, 10.0, aim)
            res["gw"].append((P, aim, r))
            out.append(f"| {P:g} | {aim} | {r['e']:.3f} | {r['e_n']:.3f} | {r['peak']:.4f} | {r['steps']}"
                       f"{'' if r['done'] else ' (no separation)'} |")
    out.append("")
    return out, res


# ------------------------------------------------------------------------------------------------
# 5. a settled bed
# ------------------------------------------------------------------------------------------------

def link_strain(sim):
    pos = sim.state.position
    a, b = sim.scenario.link_ij[:, 0], sim.scenario.link_ij[:, 1]
    L = np.linalg.norm(pos[b] - pos[a], axis=1)
    L0 = sim.scenario.link_par[:, 5]
    grain_links = (sim.bodies.grain[a] >= 0) & (sim.bodies.grain[b] >= 0)
    return ((L - L0) / L0)[grain_links], sim.bodies.grain[a][grain_links]


def settled_bed(rho, settle_steps, relax_steps):
    over = {"grains.density": float(rho), "schedule.omega_min": 0.0, "schedule.omega_max": 0.0,
            "schedule.stage_time": 1.0, "schedule.branches": "up", "schedule.relax_time": 0.5}
    sim = Simulation.from_config(PAPER, overrides=over, threads=1, check_stability=False)
    t0 = time.perf_counter()
    sim.run(settle_steps)
    samples = []
    done = 0
    while done < relax_steps:
        n = min(1000, relax_steps - done)
        sim.run(n)
        done += n
        if relax_steps - done < 5000:
            m, _ = sim.measure()
            s, _ = link_strain(sim)
            samples.append((m["mean_overlap"], m["max_overlap"], float(np.abs(s).max()), m["kinetic_energy"],
                            float(np.degrees(m["theta_com"]))))
    wall = time.perf_counter() - t0
    m, _ = sim.measure()
    s, g = link_strain(sim)
    n = sim.scenario.n_grains
    sizes = sim.scenario.grain_sizes
    com = np.array([grain_com(sim, k)[0] for k in range(n)])
    y_top = float(np.max(com[:, 1] + sizes / 2))
    depth = y_top - com[:, 1]
    per_grain = np.array([s[g == k].mean() for k in range(n)])
    deep = depth > 2 * sizes.max()
    slope = float(np.polyfit(depth[deep], per_grain[deep], 1)[0]) if deep.sum() > 3 else float("nan")
    bottom = int(np.argmax(depth))
    vcom = np.array([grain_com(sim, k)[1] for k in range(n)])
    # grains linearised about their bed configuration (beams only, contacts left out) against rest
    c0 = sim.cfg["time.gear_c0"]
    st = sim.state
    q_bed, q_rest = np.column_stack([st.position, st.angle]), sim.scenario.position.copy()

    def lin(gk, q):
        bodies = [int(b) for b in np.nonzero(sim.bodies.grain == gk)[0]]
        sel = [k for k, (a, b) in enumerate(sim.scenario.link_ij) if a in bodies or b in bodies]
        sc = sim.scenario
        return link_jacobian(q, sc.mass, sc.inertia, sc.link_ij[sel], sc.link_par[sel], bodies)

    omega_bed = np.array([N.omega_max(*lin(k, q_bed)[::2]) for k in range(n)])
    squashed = []
    for label, gk in (("most compressed link", int(g[np.argmin(s)])), ("highest ω_max in the bed", int(np.argmax(omega_bed)))):
        K, C, M = lin(gk, q_bed)
        K0, C0, M0 = lin(gk, q_rest)
        squashed.append({"label": label, "grain": gk, "P": float(sizes[gk]), "strain": float(s[g == gk].min()),
                         "omega": N.omega_max(K, M), "r": N.gear_spectral_radius(K, C, M, sim.dt, c0),
                         "dt_max": N.largest_stable_dt(K, C, M, c0, sim.dt), "omega_rest": N.omega_max(K0, M0),
                         "dt_max_rest": N.largest_stable_dt(K0, C0, M0, c0, sim.dt)})
    return {"rho": rho, "n": n, "steps": sim.step, "wall": wall, "mean_overlap": float(m["mean_overlap"]),
            "max_overlap": float(m["max_overlap"]), "n_contacts": int(m["n_contacts"]),
            "ke": float(m["kinetic_energy"]), "strain_max": float(np.abs(s).max()),
            "strain_p99": float(np.percentile(np.abs(s), 99)), "strain_mean": float(s.mean()),
            "strain_min": float(s.min()), "strain_top": float(s.max()),
            "v_rms": float(np.sqrt((vcom ** 2).sum(1).mean())), "squashed": squashed,
            "slope": slope, "depth_max": float(depth.max()), "bottom_strain": float(per_grain[bottom]),
            "samples": np.array(samples), "E": sim.cfg["beams.E"], "nb": sim.cfg["beams.per_link"],
            "Y": sim.cfg["contact.Y"], "phi": sim.cfg["grains.packing"], "g": sim.cfg["drum.gravity"]}


def section_bed(densities, settle_steps, relax_steps):
    out = ["## 5. A settled bed", "",
           f"`configs/paper.toml` (fill 0.5, seed 1) with the drum at rest: overrides `schedule.omega_min = 0`, "
           "`schedule.omega_max = 0`, `schedule.stage_time = 1`, `schedule.branches = \"up\"`, "
           f"`schedule.relax_time = 0.5`; {settle_steps:,} steps of settling (0.3 s, with the settling drag) "
           f"then {relax_steps:,} steps without drag. Overlaps from `sim.measure()` at the last step "
           "(depth/size over the contacts); strain (L − L0)/L0 of grain links from the triangles' positions "
           "(`sim.scenario.link_ij`, L0 = `sim.scenario.link_par[:, 5]`). Ranges: min–max over the samples of the last 0.1 s "
           "(every 1000 steps), θ_COM likewise. Depth h = y_top − y_COM of a grain, y_top the highest grain "
           "top. Without the drag the bed is not quite still: it rocks by about a degree (θ_COM) and its grains "
           "keep a speed of order 1 cm/s, see the rms column.", "",
           "| ρ (g/cm²) | grains | contacts | KE (erg) | rms grain speed (cm/s) | θ_COM (°) | mean overlap/size | "
           "max overlap/size | max abs strain | most compressed / most stretched | 99th pct abs strain | mean strain | wall s |",
           "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    res = []
    for rho in densities:
        r = settled_bed(rho, settle_steps, relax_steps)
        res.append(r)
        sm = r["samples"]
        rng_ = (lambda j: f"{sm[:, j].min():.4f}–{sm[:, j].max():.4f}") if len(sm) else (lambda j: "")
        th = f"{sm[:, 4].min():+.1f}…{sm[:, 4].max():+.1f}" if len(sm) else ""
        out.append(f"| {rho:g} | {r['n']} | {r['n_contacts']} | {r['ke']:.3g} | {r['v_rms']:.2f} | {th} | "
                   f"{r['mean_overlap']:.4f} ({rng_(0)}) | {r['max_overlap']:.4f} ({rng_(1)}) | "
                   f"{r['strain_max']:.4f} ({rng_(2)}) | {r['strain_min']:+.3f} / {r['strain_top']:+.3f} | "
                   f"{r['strain_p99']:.4f} | {r['strain_mean']:+.4f} | {r['wall']:.1f} |")
        log(f"  bed ρ={rho}: max overlap {r['max_overlap']:.4f}, max strain {r['strain_max']:.4f}")
    out += ["", "Estimate: a grain at depth h under a bed of solid fraction φ carries the pressure "
            "p = φ·ρ·g·h (dyn/cm, 2D). Under isotropic pressure each triangle is pushed in by p·P and held by "
            "two links at 45°, each compressed by N = p·P/√2; a link of n_b beams has axial stiffness "
            "n_b·E, and L0 = P√2/3, so the link strain is N/(n_b·E·L0) = 3p/(2·n_b·E) = 3φρgh/(2·n_b·E), "
            "independent of P. The contact depth is Q/P = p/Y, i.e. depth/size = φρgh/(Y·P).", "",
            "| ρ | bed depth h (cm) | strain estimate at h, −3φρgh/(2n_bE) | measured mean strain of the deepest grain | "
            "d(mean grain strain)/dh measured (1/cm) | estimate −3φρg/(2n_bE) (1/cm) | overlap estimate p/(Y·0.1 cm) |",
            "|---:|---:|---:|---:|---:|---:|---:|"]
    for r in res:
        k = 3 * r["phi"] * r["rho"] * r["g"] / (2 * r["nb"] * r["E"])
        p = r["phi"] * r["rho"] * r["g"] * r["depth_max"]
        out.append(f"| {r['rho']:g} | {r['depth_max']:.2f} | {-k * r['depth_max']:+.3f} | {r['bottom_strain']:+.4f} | "
                   f"{r['slope']:+.4f} | {-k:+.4f} | {p / (r['Y'] * 0.1):.4f} |")
    out += ["", "Stability of squashed grains: beams of a grain linearised about its configuration in the bed "
            "(tangent stiffness, contacts left out) against the same grain at rest; the grain with the most "
            "compressed link, and the grain with the highest ω_max in the bed:", "",
            "| ρ | grain | P (cm) | its most compressed link | ω_max at rest (1/s) | δt_max at rest (s) | "
            "ω_max in the bed (1/s) | r − 1 at δt in the bed | δt_max in the bed (s) |",
            "|---:|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in res:
        for q in r["squashed"]:
            out.append(f"| {r['rho']:g} | {q['label']} | {q['P']:.4f} | {q['strain']:+.3f} | {q['omega_rest']:.0f} | "
                       f"{q['dt_max_rest']:.3e} | {q['omega']:.0f} | {fmt_dev(q['r'])} | {q['dt_max']:.3e} |")
    out.append("")
    return out, res


# ------------------------------------------------------------------------------------------------

def machine():
    cpu = platform.processor() or "?"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    deb = ""
    try:
        deb = " Debian " + open("/etc/debian_version").read().strip()
    except OSError:
        pass
    import numba
    return (f"{os.cpu_count()}-core {cpu}, {platform.system()}{deb}, Python {platform.python_version()}, "
            f"NumPy {np.__version__}, Numba {numba.__version__}, NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS')}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer densities, shorter runs (about 15 s)")
    ap.add_argument("--out", type=Path, help="write the markdown report here instead of stdout")
    ap.add_argument("--bed-densities", type=float, nargs="*", default=None,
                    help="densities of the settled bed (default 12 25; --quick: 12)")
    ap.add_argument("--skip", nargs="*", default=[], choices=["gear", "density", "free", "collisions", "bed"])
    ap.add_argument("--restitution", type=float, nargs="*", default=None,
                    help="densities for the restitution table (each at its own auto δt); default none")
    ap.add_argument("--wall-per-link", type=int, nargs="*", default=None,
                    help="wall beams per link for the grain–wall restitution table at 4 g/cm²; default none")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    q = args.quick
    densities = [1, 4, 12, 25] if q else [1, 2, 4, 6, 8, 10, 12, 15, 20, 25]
    free_cases = ([(8, DT), (12, DT), (12, 2.5e-5)] if q else
                  [(4, DT), (6, DT), (8, DT), (10, DT), (12, DT), (12, 2.5e-5), (12, 3e-5)])
    free_steps = 10_000 if q else 50_000
    bed = args.bed_densities if args.bed_densities is not None else ([12.0] if q else [12.0, 25.0])
    settle, relax = (15_000, 5_000) if q else (15_000, 25_000)

    cmd = "NUMBA_NUM_THREADS=1 .venv/bin/python scripts/stability_study.py " + " ".join(sys.argv[1:] if argv is None else argv)
    lines = ["# Stability study: generated tables", "",
             f"Command: `{cmd.strip()}` (in /work/main)  ",
             f"Date: {datetime.datetime.now().astimezone().strftime('%Y-%m-%d %H:%M %Z')}  ",
             f"Machine: {machine()}", ""]
    star = {"3/16": gear_limit(C0S["3/16"])}
    sections = []
    if "gear" not in args.skip:
        log("1. Gear oscillator ...")
        t = time.perf_counter()
        o, star = section_gear(q)
        sections.append((o, time.perf_counter() - t))
    if "density" not in args.skip:
        log("2. densities ...")
        t = time.perf_counter()
        o, _ = section_density(densities, star)
        sections.append((o, time.perf_counter() - t))
    if "free" not in args.skip:
        log("3. free grain ...")
        t = time.perf_counter()
        o, _ = section_free_grain(free_cases, free_steps)
        sections.append((o, time.perf_counter() - t))
    if "collisions" not in args.skip:
        log("4. collisions ...")
        t = time.perf_counter()
        o, _ = section_collisions(12.0, q)
        sections.append((o, time.perf_counter() - t))
    if args.restitution:
        log("4b. restitution against the density ...")
        t = time.perf_counter()
        sections.append((section_restitution(args.restitution), time.perf_counter() - t))
    if args.wall_per_link:
        log("4c. grain–wall restitution against the wall's beams ...")
        t = time.perf_counter()
        sections.append((section_wall_restitution(args.wall_per_link), time.perf_counter() - t))
    if "bed" not in args.skip and bed:
        log("5. settled bed ...")
        t = time.perf_counter()
        o, _ = section_bed(bed, settle, relax)
        sections.append((o, time.perf_counter() - t))
    for o, dt_wall in sections:
        lines += o
        lines += [f"*(section wall time {dt_wall:.1f} s)*", ""]
    lines += [f"Total wall time: {time.perf_counter() - t_start:.1f} s.", ""]
    text = "\n".join(lines)
    if args.out:
        args.out.write_text(text)
        log(f"wrote {args.out}")
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

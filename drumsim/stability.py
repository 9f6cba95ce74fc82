"""Stability check before the first step (DESIGN §1 "Time step and density"; docs/STABILITY.md).

The check is exact for the linearised beams: the smallest grain (4 triangles and their beams, 12
degrees of freedom) and a wall element's free triangle on its driven partner (3 degrees of freedom)
are linearised about rest (stiffness K and damping C by central differences of the beam kernel), and
the Gear predictor–corrector applied to M q̈ = −K q − C q̇ is a linear map of the 6-value stack. δt is
stable when that map's spectral radius is at most 1. Damping matters: at low density the damping
rate, not ω, is what breaks the scheme. The contacts carry no damping; for them the undamped limit
ω_c·δt ≤ ``time.stability_limit`` applies, ω_c = √(Y·P/m_eff) for a face contact of two of the
smallest triangles (the overlap area grows by P per cm of approach).

ω_max (1/s) reported is the highest undamped natural frequency of these parts.
"""

from __future__ import annotations

import math
from math import comb

import numpy as np

from .errors import InputError
from .forces.beams import link_force

GRAVITY = 981.0   # cm/s²


def _link_jacobian(bodies_pos, mass, inertia, links, pars, free):
    """Stiffness K = −∂F/∂q and damping C = −∂F/∂q̇ [3F, 3F] of the links about the rest state, by
    central differences of the beam kernel, and the diagonal mass matrix [3F], for the bodies in
    ``free`` (others held fixed)."""
    idx = {b: k for k, b in enumerate(free)}
    nf = 3 * len(free)

    def generalized_force(q, v):
        f = np.zeros(nf)
        for (a, b), p in zip(links, pars):
            fa = link_force(q[a, 0], q[a, 1], q[a, 2], v[a, 0], v[a, 1], v[a, 2], q[b, 0], q[b, 1], q[b, 2],
                            v[b, 0], v[b, 1], v[b, 2], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], int(p[0]))
            for body, sgn, tq in ((a, 1.0, fa[2]), (b, -1.0, fa[3])):
                if body in idx:
                    k = 3 * idx[body]
                    f[k] += sgn * fa[0]
                    f[k + 1] += sgn * fa[1]
                    f[k + 2] += tq
        return f

    K = np.zeros((nf, nf))
    C = np.zeros((nf, nf))
    v0 = np.zeros_like(bodies_pos)
    for col in range(nf):
        body = free[col // 3]
        d = col % 3
        h = 1e-7 if d < 2 else 1e-6
        qp = bodies_pos.copy()
        qm = bodies_pos.copy()
        qp[body, d] += h
        qm[body, d] -= h
        K[:, col] = -(generalized_force(qp, v0) - generalized_force(qm, v0)) / (2.0 * h)
        vp = v0.copy()
        vm = v0.copy()
        vp[body, d] += 1e-3
        vm[body, d] -= 1e-3
        C[:, col] = -(generalized_force(bodies_pos, vp) - generalized_force(bodies_pos, vm)) / 2e-3
    M = np.zeros(nf)
    for k, b in enumerate(free):
        M[3 * k:3 * k + 2] = mass[b]
        M[3 * k + 2] = inertia[b]
    return K, C, M


def _deformation_modes(K, C, M):
    """Reduce M q̈ = −K q − C q̇ to its deformation modes (mass-normalised): rigid-body motions are
    free (λ = 1 in Jordan blocks whose numerical eigenvalues would scatter by ε^(1/6)) and neither K
    nor C acts on them. Returns (K_r, C_r, ones)."""
    s = 1.0 / np.sqrt(M)
    Kt = s[:, None] * K * s[None, :]
    Ct = s[:, None] * C * s[None, :]
    ev, vec = np.linalg.eigh(0.5 * (Kt + Kt.T))
    keep = ev > 1e-9 * ev.max()
    phi = vec[:, keep]
    return phi.T @ Kt @ phi, phi.T @ Ct @ phi, np.ones(int(keep.sum()))


def gear_spectral_radius(K, C, M, dt, c0):
    """Spectral radius of one Gear step applied to M q̈ = −K q − C q̇ (K, C [n, n], M [n]) on its
    deformation modes."""
    K, C, M = _deformation_modes(K, C, M)
    n = len(M)
    coef = np.array([c0, 251.0 / 360.0, 1.0, 11.0 / 18.0, 1.0 / 6.0, 1.0 / 60.0])
    pascal = np.array([[comb(j, i) if j >= i else 0 for j in range(6)] for i in range(6)], float)
    minv = 1.0 / M
    # Δ = dt²/2·M⁻¹(−K r0 − C r1/dt) − r2 at the predicted values
    D = np.zeros((n, 6 * n))
    D[:, :n] = -(0.5 * dt * dt) * (minv[:, None] * K)
    D[:, n:2 * n] = -(0.5 * dt) * (minv[:, None] * C)
    D[:, 2 * n:3 * n] -= np.eye(n)
    A = (np.eye(6 * n) + np.kron(coef.reshape(6, 1), np.eye(n)) @ D) @ np.kron(pascal, np.eye(n))
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def _largest_stable_dt(K, C, M, c0, dt_hi):
    """Bisection on δt for spectral radius ≤ 1 (+ round-off); returns the largest stable δt."""
    lo, hi = 0.0, dt_hi
    while gear_spectral_radius(K, C, M, hi, c0) <= 1.0 + 1e-9:
        lo, hi = hi, 2.0 * hi
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if gear_spectral_radius(K, C, M, mid, c0) <= 1.0 + 1e-9:
            lo = mid
        else:
            hi = mid
    return lo


def _omega_max(K, M):
    s = 1.0 / np.sqrt(M)
    A = s[:, None] * K * s[None, :]
    ev = np.linalg.eigvalsh(0.5 * (A + A.T))
    return float(math.sqrt(max(ev.max(), 0.0)))


def _reference_grain(cfg, P):
    """The 4 triangles and 4 links of a square grain of side P at rest (scenario conventions)."""
    from .geometry import triangle_inertia
    from .scenario import _beam_par, square_triangles

    verts, cents = square_triangles(P)
    pos = np.zeros((4, 3))
    pos[:, :2] = cents
    mass = np.full(4, cfg["grains.density"] * P * P / 4.0)
    inertia = triangle_inertia(mass, verts)
    kind, E, I, gam = _beam_par(cfg)
    links, pars = [], []
    for k in range(4):
        kn = (k + 1) % 4
        d = cents[kn] - cents[k]
        L0 = float(np.linalg.norm(d))
        links.append([k, kn])
        pars.append([kind, d[0] / L0, d[1] / L0, d[0] / L0, d[1] / L0, L0, E, I, gam])
    return pos, mass, inertia, np.array(links), np.array(pars)


def checked_stability_report(cfg, sc) -> dict:
    """``stability_report``, with parameters so extreme that the analysis itself breaks (overflow,
    no convergence) turned into one line that names the keys involved."""
    try:
        with np.errstate(over="raise", invalid="raise"):
            rep = stability_report(cfg, sc)
    except (np.linalg.LinAlgError, FloatingPointError, OverflowError, ZeroDivisionError, ValueError) as exc:
        raise InputError(f"the stability analysis fails for these parameters ({str(exc).splitlines()[0]}): "
                         f"check beams.E = {cfg['beams.E']:g}, beams.I = {cfg['beams.I']:g}, beams.gamma = "
                         f"{cfg['beams.gamma']:g}, contact.Y = {cfg['contact.Y']:g}, grains.density = "
                         f"{cfg['grains.density']:g} and time.dt = {cfg['time.dt']:g}") from None
    if not (math.isfinite(rep["dt_max"]) and rep["dt_max"] > 0):
        raise InputError("the stability analysis finds no stable step for these parameters (beams.E, beams.I, "
                         "beams.gamma, contact.Y, grains.density)")
    return rep


def floor_sig(x: float, digits: int = 2) -> float:
    """x rounded down to ``digits`` significant digits (a resolved δt that reads well and never
    exceeds what was asked)."""
    if not x > 0:
        return x
    e = math.floor(math.log10(x)) - digits + 1
    return float(f"{math.floor(x / 10.0 ** e + 1e-9)}e{e}")


def auto_dt(cfg) -> float:
    """``time.dt = "auto"``: ``time.dt_safety`` × the largest stable δt of this scenario (s), rounded
    down to 2 significant digits. The same analysis as the check before the first step
    (``stability_report``), on the scenario the run will build."""
    from .config import Config
    from .scenario import build

    flat = cfg.flat()
    flat["time.dt"] = 1e-6   # a placeholder: the bisection starts from it and doubles
    probe = Config(flat, cfg.source)
    sc = build(probe, np.random.default_rng(cfg["seed"]))
    rep = checked_stability_report(probe, sc)
    return floor_sig(cfg["time.dt_safety"] * rep["dt_max"], 2)


def stability_report(cfg, sc) -> dict:
    """Stability of δt for this scenario: ω_max (1/s), ω_max·δt, the largest stable δt (s), whether
    δt is stable, and the refusal message."""
    dt = cfg["time.dt"]
    c0 = cfg["time.gear_c0"]
    limit = cfg["time.stability_limit"]
    omegas = {}
    dt_max = {}
    parts = []
    if cfg["grains.shape"] == "squares":
        # a reference grain of exactly size_min: the stiffest grain the configuration allows,
        # whatever the seed draws
        P = cfg["grains.size_min"]
        pos, mass, inertia, links, pars = _reference_grain(cfg, P)
        K, C, M = _link_jacobian(pos, mass, inertia, links, pars, [0, 1, 2, 3])
        omegas["grain beams"] = _omega_max(K, M)
        dt_max["grain beams"] = _largest_stable_dt(K, C, M, c0, dt)
        omegas["contact"] = math.sqrt(cfg["contact.Y"] * P / (0.5 * mass[0]))
        dt_max["contact"] = limit / omegas["contact"]
    wall_free = np.nonzero(sc.species == 2)[0]
    if len(wall_free):
        parts.append(("wall element", [int(wall_free[0])]))
    for name, bodies in parts:  # wall element
        sel = [k for k, (a, b) in enumerate(sc.link_ij) if a in bodies or b in bodies]
        K, C, M = _link_jacobian(sc.position, sc.mass, sc.inertia, sc.link_ij[sel], sc.link_par[sel], bodies)
        omegas[name] = _omega_max(K, M)
        dt_max[name] = _largest_stable_dt(K, C, M, c0, dt)
    if cfg["grains.shape"] != "squares":
        from .scenario_disks import disk_stability
        for name, (w, d) in disk_stability(cfg, sc).items():
            omegas[name] = w
            dt_max[name] = d
    which = min(dt_max, key=dt_max.get)
    wmax = max(omegas.values())
    stable = dt <= dt_max[which]
    msg = (f"time.dt = {dt:g} s is unstable for grains.density = {cfg['grains.density']:g} g/cm²: "
           f"ω_max·δt = {wmax * dt:.3g} (ω_max = {wmax:.4g} 1/s); the largest stable δt is "
           f"{dt_max[which]:.3g} s (limited by the {which}); lower time.dt"
           + (" or raise grains.density" if which in ("grain beams", "contact", "wall element") else ""))
    return {"omega_max": wmax, "omega_dt": wmax * dt, "dt_max": dt_max[which], "stable": stable,
            "message": msg, "omegas": omegas, "dt_max_parts": dt_max, "limited_by": which}


# --------------------------------------------------------------------------------------------
# self-weight compression of the bed (docs/FIDELITY.md)

BED_STRAIN_WARN = 0.05
BED_STRAIN_KEYS = ("lower grains.density, or grains.fill or drum.diameter (the bed's depth), or raise "
                   "beams.E or beams.per_link (the links' stiffness)")


def segment_depth(area: float, radius: float) -> float:
    """Depth h (cm) of the circular segment of area ``area`` (cm²) in a circle of ``radius`` (cm)."""
    full = math.pi * radius * radius
    if area >= full:
        return 2.0 * radius
    lo, hi = 0.0, 2.0 * radius
    for _ in range(80):
        h = 0.5 * (lo + hi)
        d = radius - h
        a = radius * radius * math.acos(max(-1.0, min(1.0, d / radius))) - d * math.sqrt(max(0.0, 2 * radius * h - h * h))
        lo, hi = (h, hi) if a < area else (lo, h)
    return 0.5 * (lo + hi)


def self_weight_strain(cfg, sc) -> dict | None:
    """Estimated compression (L0 − L)/L0 of the links of the deepest grains under the bed's weight,
    for the squares model (None for the others).

    A grain at depth h under a bed of solid fraction φ carries the pressure p = φ·ρ·g·h (dyn/cm in
    2D); its top triangle, pushed in by p·P, hangs on two links at 45°, each compressed by p·P/√2;
    a link of n_b beams has axial stiffness n_b·E and rest length L0 = P·√2/3, so the strain is
    3·φ·ρ·g·h/(2·n_b·E), independent of P. h is the depth of the settled bed (a circular segment of
    the bed's area in the space inside the wall)."""
    if cfg["grains.shape"] != "squares":
        return None
    from .scenario import bed_radius

    rb = bed_radius(cfg)
    phi = cfg["grains.packing"]
    solid = float(np.sum(sc.grain_sizes ** 2))
    h = segment_depth(solid / phi, rb)
    stiff = cfg["beams.per_link"] * cfg["beams.E"]
    strain = 3.0 * phi * cfg["grains.density"] * GRAVITY * h / (2.0 * stiff)
    msg = (f"the bed's own weight would compress its bottom grain links by about {100 * strain:.0f} % "
           f"(3·φ·ρ·g·h/(2·n_b·E) with grains.density = {cfg['grains.density']:g} g/cm², bed depth "
           f"h = {h:.2f} cm, n_b·E = {stiff:g} dyn/cm)")
    return {"strain": strain, "depth": h, "message": msg}

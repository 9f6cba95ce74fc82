"""The Gear predictor–corrector as a linear map, its spectral radius, and the bisection for the
largest stable step (docs/STABILITY.md, docs/MODELS.md §5). One home for what the stability check
of every model and scripts/stability_study.py use. Plain numpy (no kernels of its own); the
corrector coefficients are integrate.py's. Units: δt in s, K in
dyn/cm (or dyn·cm/rad), C in g/s, M in g (or g·cm²), ω in 1/s.

One Gear step (integrate.py) applied to M q̈ = −K q − C q̇ is linear in the 6-value stack of scaled
derivatives r_k = δt^k/k!·q^(k): predict with the Pascal matrix, then correct every r_k by
coef_k·Δ with Δ = δt²/2·M⁻¹(−K r0 − C r1/δt) − r2 at the predicted values. δt is stable when that
map's spectral radius is at most 1 (+ round-off).
"""

from __future__ import annotations

import math

import numpy as np

from .integrate import corrector_coefficients

# a spectral radius this close above 1 is round-off of a neutral mode, not growth
RADIUS_TOLERANCE = 1e-9


def gear_matrices(c0: float):
    """(corrector coefficients [6], Pascal predictor [6, 6]) of the 6-value Gear scheme with
    position coefficient ``c0`` (3/16 or 3/20)."""
    coef = corrector_coefficients(c0)
    pascal = np.array([[math.comb(j, i) if j >= i else 0 for j in range(6)] for i in range(6)], float)
    return coef, pascal


def gear_map_1dof(w2: float, gam: float, dt: float, c0: float) -> np.ndarray:
    """The 6×6 map of one Gear step on ẍ = −w2·x − gam·ẋ (w2 in 1/s², gam in 1/s, dt in s).
    With dt = 1 it is the map in the reduced variables h² = (ω·δt)², g = Γ·δt."""
    coef, pascal = gear_matrices(c0)
    d = np.zeros(6)
    d[0] = -0.5 * dt * dt * w2
    d[1] = -0.5 * dt * gam
    d[2] = -1.0
    return (np.eye(6) + np.outer(coef, d)) @ pascal


def gear_radius_1dof(w2: float, gam: float, dt: float, c0: float) -> float:
    """Spectral radius of one Gear step for ẍ = −w2·x − gam·ẋ.

    With w2 = 0 (a pure viscous mode) the position does not feed back, so its trivial eigenvalue 1
    (a Jordan block, numerically 1 + ε) is left out."""
    A = gear_map_1dof(w2, gam, dt, c0)
    if w2 == 0.0:
        A = A[1:, 1:]
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def deformation_modes(K, C, M):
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


def gear_map(K, C, M, dt: float, c0: float) -> np.ndarray:
    """The [6n, 6n] map of one Gear step on M q̈ = −K q − C q̇ (K, C [n, n], M [n] diagonal)."""
    n = len(M)
    coef, pascal = gear_matrices(c0)
    minv = 1.0 / M
    # Δ = dt²/2·M⁻¹(−K r0 − C r1/dt) − r2 at the predicted values
    D = np.zeros((n, 6 * n))
    D[:, :n] = -(0.5 * dt * dt) * (minv[:, None] * K)
    D[:, n:2 * n] = -(0.5 * dt) * (minv[:, None] * C)
    D[:, 2 * n:3 * n] -= np.eye(n)
    return (np.eye(6 * n) + np.kron(coef.reshape(6, 1), np.eye(n)) @ D) @ np.kron(pascal, np.eye(n))


def gear_spectral_radius(K, C, M, dt: float, c0: float) -> float:
    """Spectral radius of one Gear step applied to M q̈ = −K q − C q̇ on its deformation modes."""
    return float(np.max(np.abs(np.linalg.eigvals(gear_map(*deformation_modes(K, C, M), dt, c0)))))


def omega_max(K, M) -> float:
    """Highest undamped natural frequency (1/s) of M q̈ = −K q."""
    s = 1.0 / np.sqrt(M)
    A = s[:, None] * K * s[None, :]
    ev = np.linalg.eigvalsh(0.5 * (A + A.T))
    return float(math.sqrt(max(ev.max(), 0.0)))


def bisect_largest(stable, lo: float, hi: float, iterations: int) -> float:
    """Largest x in [lo, hi] with ``stable(x)``, by bisection (``stable(lo)`` holds, ``stable(hi)``
    does not)."""
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if stable(mid):
            lo = mid
        else:
            hi = mid
    return lo


def largest_stable(radius, hi: float, iterations: int) -> float:
    """Largest δt with ``radius(δt)`` ≤ 1 (+ RADIUS_TOLERANCE): double ``hi`` until unstable, then
    bisect ``iterations`` times from 0."""
    lo = 0.0
    while radius(hi) <= 1.0 + RADIUS_TOLERANCE:
        lo, hi = hi, 2.0 * hi
    return bisect_largest(lambda dt: radius(dt) <= 1.0 + RADIUS_TOLERANCE, lo, hi, iterations)


def largest_stable_dt(K, C, M, c0: float, dt_hi: float) -> float:
    """Largest stable δt (s) of the Gear map of M q̈ = −K q − C q̇, bisection from ``dt_hi``."""
    return largest_stable(lambda dt: gear_spectral_radius(K, C, M, dt, c0), dt_hi, 40)


def gear_dt_max_1dof(w2: float, gam: float, c0: float) -> float:
    """Largest δt (s) for which the Gear map of ẍ = −w2·x − gam·ẋ is stable (bisection)."""
    rate = math.sqrt(w2) + gam
    if rate <= 0.0:
        return math.inf
    return largest_stable(lambda dt: gear_radius_1dof(w2, gam, dt, c0), 0.05 / rate, 50)

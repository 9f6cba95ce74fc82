"""Gear 6-value predictor–corrector for second-order equations (Gear 1966; Allen & Tildesley §3.2).

The stack ``gear [6, N, 3]`` holds r_k = dt^k/k! · d^k r/dt^k, k = 0..5, for (x, y, φ) of every body
(cm, rad). Predictor: Taylor (Pascal triangle). Corrector: with the accelerations a at the predicted
state, Δ = dt²/2·a − r2_pred and r_k += c_k·Δ, c = (c0, 251/360, 1, 11/18, 1/6, 1/60); c0 = 3/16
because the forces depend on velocities (3/20 for position-only forces).

Kernels work on all bodies per call (serial and ``prange`` builds): a call per body would pass
arrays into a function per item, and Numba's reference counting of array arguments then costs more
than the arithmetic.
"""

import numpy as np
from numba import njit, prange, uint64

C0_VELOCITY = 3.0 / 16.0
C0_POSITION = 3.0 / 20.0


def corrector_coefficients(c0):
    """(c0, 251/360, 1, 11/18, 1/6, 1/60) as a float64 array."""
    return np.array([c0, 251.0 / 360.0, 1.0, 11.0 / 18.0, 1.0 / 6.0, 1.0 / 60.0])


@njit(cache=True, inline="always")
def _pascal(r0, r1, r2, r3, r4, r5):
    """The Taylor prediction of one coordinate's stack r0..r5 (the Pascal triangle): the new r0..r4
    (r5 is unchanged). The one place the predictor's arithmetic is written."""
    return (r0 + r1 + r2 + r3 + r4 + r5, r1 + 2.0 * r2 + 3.0 * r3 + 4.0 * r4 + 5.0 * r5,
            r2 + 3.0 * r3 + 6.0 * r4 + 10.0 * r5, r3 + 4.0 * r4 + 10.0 * r5, r4 + 5.0 * r5)


@njit(cache=True, inline="always")
def predict_body(gear, i):
    """``predict`` for body i alone, the same arithmetic (the parallel steps predict per body, or
    per compound grain, in their last region, after the corrector)."""
    for d in range(3):
        p0, p1, p2, p3, p4 = _pascal(gear[0, i, d], gear[1, i, d], gear[2, i, d], gear[3, i, d], gear[4, i, d],
                                     gear[5, i, d])
        gear[0, i, d] = p0
        gear[1, i, d] = p1
        gear[2, i, d] = p2
        gear[3, i, d] = p3
        gear[4, i, d] = p4


@njit(cache=True)
def predict(gear):
    """Taylor-predict the 6-value stacks of all bodies in place."""
    for i in range(gear.shape[1]):
        predict_body(gear, i)


@njit(cache=True, parallel=True)
def predict_parallel(gear):
    """``predict`` over Numba's threads."""
    for i in prange(gear.shape[1]):
        predict_body(gear, i)


@njit(cache=True, inline="always")
def correct_body(gear, force, inv_mass, inv_inertia, half_dt2, coef, i):
    """``correct`` for body i alone (the parallel step calls it after summing the force lanes)."""
    if inv_mass[i] != 0.0:
        for d in range(3):
            inv = inv_inertia[i] if d == 2 else inv_mass[i]
            delta = half_dt2 * force[i, d] * inv - gear[2, i, d]
            for k in range(6):
                gear[k, i, d] += coef[k] * delta


@njit(cache=True)
def correct(gear, force, inv_mass, inv_inertia, half_dt2, coef):
    """Correct every body with inverse mass ≠ 0 from force [N, 3] (dyn, dyn·cm) at the predicted state."""
    for i in range(gear.shape[1]):
        correct_body(gear, force, inv_mass, inv_inertia, half_dt2, coef, i)


@njit(cache=True, parallel=True)
def correct_parallel(gear, force, inv_mass, inv_inertia, half_dt2, coef):
    """``correct`` over Numba's threads."""
    for i in prange(gear.shape[1]):
        correct_body(gear, force, inv_mass, inv_inertia, half_dt2, coef, i)


@njit(cache=True)
def fill_inverse_masses(inv_mass, inv_inertia, im3):
    """im3 [2, N, 3] for the flat kernels below: row 0 the inverse mass of each coordinate (1/m, 1/m,
    1/J; 1/g and 1/(g·cm²)), row 1 1.0 where the body is corrected (inverse mass ≠ 0; a driven body
    is not), else 0.0. The same choice as ``correct_body`` makes per body, written once per call so
    that the per-step loops run over contiguous coordinates."""
    for i in range(inv_mass.shape[0]):
        on = 1.0 if inv_mass[i] != 0.0 else 0.0
        for d in range(3):
            im3[0, i, d] = inv_inertia[i] if d == 2 else inv_mass[i]
            im3[1, i, d] = on


@njit(cache=True, inline="always")
def _correct_coord(g, f, inv, on, j, half_dt2, c0, c1, c2, c3, c4, c5):
    """The corrected stack of coordinate j of g [6, 3N] (as ``correct_body``: r_k + c_k·Δ, bit for
    bit), or the stack unchanged where on[j] == 0; a select, not a branch, so the loop vectorises."""
    r0 = g[0, j]
    r1 = g[1, j]
    r2 = g[2, j]
    r3 = g[3, j]
    r4 = g[4, j]
    r5 = g[5, j]
    delta = half_dt2 * f[j] * inv[j] - r2
    sel = on[j] != 0.0
    return (r0 + c0 * delta if sel else r0, r1 + c1 * delta if sel else r1, r2 + c2 * delta if sel else r2,
            r3 + c3 * delta if sel else r3, r4 + c4 * delta if sel else r4, r5 + c5 * delta if sel else r5)


@njit(cache=True, inline="always")
def _predict_store(g, j, r0, r1, r2, r3, r4, r5):
    """The Taylor prediction of one coordinate's stack (as ``predict``, bit for bit) into g [6, 3N]."""
    g[0, j], g[1, j], g[2, j], g[3, j], g[4, j] = _pascal(r0, r1, r2, r3, r4, r5)
    g[5, j] = r5


@njit(cache=True)
def predict_flat(gear):
    """``predict``, bit for bit, as one loop over the 3N coordinates (vectorises)."""
    n3 = gear.shape[1] * 3
    g = gear.reshape((6, n3))
    for j in range(n3):
        _predict_store(g, j, g[0, j], g[1, j], g[2, j], g[3, j], g[4, j], g[5, j])


@njit(cache=True, inline="always")
def gear_range(g, f, inv, on, half_dt2, coef, lo, hi, do_correct, do_predict):
    """The flat passes over bodies lo..hi−1 alone, on the flat views g [6, 3N], f [3N], inv and on
    [3N] of gear, force and im3: with do_correct their corrector (correct_flat), with do_predict
    their predictor (predict_flat), both in one pass (correct_predict); bit for bit those kernels
    over these bodies. For parallel regions that take the bodies in blocks."""
    c0, c1, c2, c3, c4, c5 = coef[0], coef[1], coef[2], coef[3], coef[4], coef[5]
    # unsigned indices from a runtime offset: with signed ones Numba checks each for wraparound,
    # and the loop stays scalar (docs/ARCHITECTURE.md, "Pitfalls")
    j0 = uint64(3 * lo)
    n = 3 * (hi - lo)
    if do_correct and do_predict:
        for t in range(n):
            j = j0 + uint64(t)
            r0, r1, r2, r3, r4, r5 = _correct_coord(g, f, inv, on, j, half_dt2, c0, c1, c2, c3, c4, c5)
            _predict_store(g, j, r0, r1, r2, r3, r4, r5)
    elif do_correct:
        for t in range(n):
            j = j0 + uint64(t)
            r0, r1, r2, r3, r4, r5 = _correct_coord(g, f, inv, on, j, half_dt2, c0, c1, c2, c3, c4, c5)
            g[0, j] = r0
            g[1, j] = r1
            g[2, j] = r2
            g[3, j] = r3
            g[4, j] = r4
            g[5, j] = r5
    elif do_predict:
        for t in range(n):
            j = j0 + uint64(t)
            _predict_store(g, j, g[0, j], g[1, j], g[2, j], g[3, j], g[4, j], g[5, j])


@njit(cache=True)
def correct_flat(gear, force, im3, half_dt2, coef):
    """``correct``, bit for bit, as one loop over the 3N coordinates; im3 from fill_inverse_masses."""
    n3 = gear.shape[1] * 3
    gear_range(gear.reshape((6, n3)), force.reshape(n3), im3[0].reshape(n3), im3[1].reshape(n3), half_dt2, coef,
               0, gear.shape[1], True, False)


@njit(cache=True)
def correct_predict(gear, force, im3, half_dt2, coef):
    """``correct`` of this step and ``predict`` of the next in one pass over the stack (each value
    read and written once instead of twice), bit for bit the two calls in a row."""
    n3 = gear.shape[1] * 3
    gear_range(gear.reshape((6, n3)), force.reshape(n3), im3[0].reshape(n3), im3[1].reshape(n3), half_dt2, coef,
               0, gear.shape[1], True, True)


@njit(cache=True)
def gear_oscillator(omega, dt, nsteps, c0):
    """Integrate x'' = −ω² x from x = 1, v = 0 with the Gear scheme; returns x [nsteps + 1].

    Used by the order test and the stability study: no other physics involved.
    """
    gear = np.zeros((6, 1, 3))
    coef = np.array([c0, 251.0 / 360.0, 1.0, 11.0 / 18.0, 1.0 / 6.0, 1.0 / 60.0])
    half_dt2 = 0.5 * dt * dt
    force = np.zeros((1, 3))
    one = np.ones(1)
    gear[0, 0, 0] = 1.0
    gear[2, 0, 0] = half_dt2 * (-omega * omega)
    out = np.empty(nsteps + 1)
    out[0] = 1.0
    for s in range(nsteps):
        predict(gear)
        force[0, 0] = -omega * omega * gear[0, 0, 0]
        correct(gear, force, one, one, half_dt2, coef)
        out[s + 1] = gear[0, 0, 0]
    return out

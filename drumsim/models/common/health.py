"""The state's health checks (Simulation.health, Stepper.max_grain_speed) in one Numba pass over
the bodies. Units CGS: cm, g, and speeds in cm per δt (× 1/δt is cm/s)."""

import math

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def grain_scan(gear, grain, mass):
    """One pass over the bodies for Simulation.health and max_grain_speed: (every value of
    gear[0:2] finite, the largest distance of a grain body (grain [N] ≥ 0) from the drum's centre
    (cm, 0 without grains), the largest speed of a grain's centre of mass in cm per δt (the
    mass-weighted mean of gear[1] over its bodies, mass [N] in g; × 1/δt is cm/s)). The sums run
    in body order, as numpy.bincount's do; a NaN distance or speed is the maximum, as in numpy."""
    n = gear.shape[1]
    finite = True
    ng = 0
    for i in range(n):
        for d in range(2):
            for c in range(3):
                v = gear[d, i, c]
                finite &= (v - v) == 0.0          # False for NaN and ±inf
        ng = max(ng, grain[i] + 1)
    gm = np.zeros(ng)
    px = np.zeros(ng)
    py = np.zeros(ng)
    rmax = 0.0
    for i in range(n):
        g = grain[i]
        if g < 0:
            continue
        r = math.hypot(gear[0, i, 0], gear[0, i, 1])
        rmax = r if (r > rmax) | (r != r) else rmax    # a NaN stays the maximum, as numpy's max
        gm[g] += mass[i]
        px[g] += mass[i] * gear[1, i, 0]
        py[g] += mass[i] * gear[1, i, 1]
    vmax = 0.0
    for g in range(ng):
        vx = px[g] / gm[g]
        vy = py[g] / gm[g]
        v = math.sqrt(vx * vx + vy * vy)
        vmax = v if (v > vmax) | (v != v) else vmax
    return finite, rmax, vmax

"""The ring drive every model shares: the driven wall bodies follow the ring exactly (docs/MODEL.md)."""

import math

from numba import njit


@njit(cache=True)
def drive_body(gear, i, ref, phase, omega, dt):
    """Exact ring motion of driven body i: its reference ``ref`` (x, y, φ at phase 0; cm, rad) rotated
    by −``phase`` (rad) about the drum centre, turning at ``omega`` (1/s, clockwise), written into the
    Gear stack ``gear [6, N, 3]`` with step ``dt`` (s).

    Position derivatives of a clockwise rotation: each d/dt applies (x, y) → Ω·(y, −x).
    """
    c = math.cos(phase)
    s = math.sin(phase)
    x = ref[0] * c + ref[1] * s
    y = -ref[0] * s + ref[1] * c
    scale = 1.0
    fact = 1.0
    for k in range(6):
        if k > 0:
            scale *= omega * dt
            fact *= k
            x, y = y, -x
        gear[k, i, 0] = x * scale / fact
        gear[k, i, 1] = y * scale / fact
        gear[k, i, 2] = 0.0
    gear[0, i, 2] = ref[2] - phase
    gear[1, i, 2] = -omega * dt


@njit(cache=True)
def drive_all(gear, driven, drive_ref, phase, omega, dt):
    """``drive_body`` for every driven body (indices ``driven [D]``, references ``drive_ref [D, 3]``)."""
    for d in range(driven.shape[0]):
        drive_body(gear, driven[d], drive_ref[d], phase, omega, dt)

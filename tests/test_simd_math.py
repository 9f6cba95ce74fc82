"""The branch-free elementary functions (drumsim/simd_math.py) against numpy's libm, in the SIMD
loops they are written for and as scalar calls: errors of at most a few ulp over the ranges the
kernels see (beam angles, body angles of many turns) and at the reduction boundaries, and the
quadrant and sign logic (a wrong octant or sign gives an O(1) error)."""

import math

import numpy as np
import pytest
from numba import njit

from drumsim import simd_math as S


@njit(error_model="numpy")
def _atan_loop(x, out):
    for i in range(x.shape[0]):
        out[i] = S.atan(x[i])


@njit(error_model="numpy")
def _atan2_loop(y, x, out):
    for i in range(x.shape[0]):
        out[i] = S.atan2(y[i], x[i])


@njit(error_model="numpy")
def _sincos_loop(x, s, c):
    for i in range(x.shape[0]):
        s[i], c[i] = S.sincos(x[i])


@njit(error_model="numpy")
def _sincos_one(x):
    return S.sincos(x)


def ulps(got, ref):
    return np.abs(got - ref) / np.spacing(np.maximum(np.abs(ref), 1e-300))


def test_atan_within_two_ulp():
    rng = np.random.default_rng(0)
    edges = np.array([0.66, 2.41421356237309504880])
    x = np.concatenate([rng.normal(size=50000), rng.normal(size=20000) * 1e3,
                        np.tan(rng.uniform(-1.5707, 1.5707, 20000)),
                        np.nextafter(edges, 0), edges, np.nextafter(edges, 10), [1e-300, 1e300]])
    x = np.concatenate([x, -x])
    out = np.empty_like(x)
    _atan_loop(x, out)
    assert ulps(out, np.arctan(x)).max() <= 2.0
    assert np.all(out[x > 0] > 0) and np.all(out[x < 0] < 0)


def test_atan_special_values():
    x = np.array([0.0, -0.0, np.inf, -np.inf])
    out = np.empty_like(x)
    _atan_loop(x, out)
    assert out[0] == 0.0 and out[1] == 0.0
    assert out[2] == pytest.approx(math.pi / 2, abs=1e-16) and out[3] == pytest.approx(-math.pi / 2, abs=1e-16)


def test_atan2_all_quadrants():
    """Beam angles come as (sin, cos) of unit vectors: every quadrant, the negative x axis
    (+π for y ≥ 0) and the axes."""
    rng = np.random.default_rng(1)
    phi = rng.uniform(-math.pi, math.pi, 100000)
    r = 10 ** rng.uniform(-3, 3, phi.size)
    y, x = r * np.sin(phi), r * np.cos(phi)
    out = np.empty_like(x)
    _atan2_loop(y, x, out)
    assert np.abs(out - np.arctan2(y, x)).max() <= 4 * np.spacing(math.pi)
    axes_y = np.array([0.0, 1.0, 0.0, -1.0, 0.0])
    axes_x = np.array([1.0, 0.0, -1.0, 0.0, -2.0])
    out = np.empty(5)
    _atan2_loop(axes_y, axes_x, out)
    assert np.allclose(out, [0.0, math.pi / 2, math.pi, -math.pi / 2, math.pi], rtol=0, atol=1e-15)


@pytest.mark.parametrize("scale", [1.0, 10.0, 1e4])
def test_sincos_within_one_ulp_of_one(scale):
    rng = np.random.default_rng(2)
    x = rng.uniform(-scale, scale, 100000)
    # octant boundaries, where the reduction switches polynomial and sign
    k = np.arange(-40, 41)
    x = np.concatenate([x, k * math.pi / 4, np.nextafter(k * math.pi / 4, np.inf),
                        np.nextafter(k * math.pi / 4, -np.inf)])
    s = np.empty_like(x)
    c = np.empty_like(x)
    _sincos_loop(x, s, c)
    assert np.abs(s - np.sin(x)).max() <= 2 * np.spacing(1.0)
    assert np.abs(c - np.cos(x)).max() <= 2 * np.spacing(1.0)


def test_sincos_scalar_call_equals_the_simd_loop():
    rng = np.random.default_rng(3)
    x = rng.uniform(-50, 50, 37)
    s = np.empty_like(x)
    c = np.empty_like(x)
    _sincos_loop(x, s, c)
    for i in range(x.size):
        assert _sincos_one(x[i]) == (s[i], c[i])

"""Branch-free elementary functions for loops that should compile to SIMD code.

LLVM vectorises a loop only if every call in it has a vector form; libm's atan, sin and cos have
none here (no SVML), so one such call keeps the whole beam or frame loop scalar. These are the
Cephes double-precision algorithms (S. L. Moshier) written with selects instead of branches:
the same rational or polynomial approximations and reductions, accurate to about 1 ulp
(tests/test_simd_math.py measures them against ``math``).
"""

import math

import numpy as np
from numba import njit

# Cephes atan.c
_AP0 = -8.750608600031904122785e-1
_AP1 = -1.615753718733365076637e1
_AP2 = -7.500855792314704667340e1
_AP3 = -1.228866684490136173410e2
_AP4 = -6.485021904942025371773e1
_AQ0 = 2.485846490142306297962e1
_AQ1 = 1.650270098316988542046e2
_AQ2 = 4.328810604912902668951e2
_AQ3 = 4.853903996359136964868e2
_AQ4 = 1.945506571482613964425e2
_T3P8 = 2.41421356237309504880      # tan(3π/8)
_MOREBITS = 6.123233995736765886130e-17


@njit(cache=True, inline="always", error_model="numpy")
def atan(x):
    """arctan(x), rad, for any finite or infinite x; branch-free."""
    ax = abs(x)
    big = ax > _T3P8
    mid = ax > 0.66
    # reduce to |x| ≤ 0.66: atan x = π/2 + atan(−1/x) or π/4 + atan((x − 1)/(x + 1))
    num = -1.0 if big else (ax - 1.0 if mid else ax)
    den = ax if big else (ax + 1.0 if mid else 1.0)
    base = math.pi / 2 if big else (math.pi / 4 if mid else 0.0)
    extra = _MOREBITS if big else (0.5 * _MOREBITS if mid else 0.0)
    r = num / den
    z = r * r
    p = (((_AP0 * z + _AP1) * z + _AP2) * z + _AP3) * z + _AP4
    q = ((((z + _AQ0) * z + _AQ1) * z + _AQ2) * z + _AQ3) * z + _AQ4
    y = base + (r * (z * p / q) + r + extra)
    return -y if x < 0.0 else y


@njit(cache=True, inline="always", error_model="numpy")
def atan2(y, x):
    """atan2(y, x), rad, in (−π, π]; branch-free (x = y = 0 gives NaN, unlike math.atan2)."""
    a = atan(y / x)
    # left half-plane: shift by ±π (y = +0 or −0 on the negative axis both give +π)
    shift = (math.pi if y >= 0.0 else -math.pi) if x < 0.0 else 0.0
    return a + shift


# Cephes sin.c
_S0 = 1.58962301576546568060e-10
_S1 = -2.50507477628578072866e-8
_S2 = 2.75573136213857245213e-6
_S3 = -1.98412698295895385996e-4
_S4 = 8.33333333332211858878e-3
_S5 = -1.66666666666666307295e-1
_C0 = -1.13585365213876817300e-11
_C1 = 2.08757008419747316778e-9
_C2 = -2.75573141792967388112e-7
_C3 = 2.48015872888517045348e-5
_C4 = -1.38888888888730564116e-3
_C5 = 4.16666666666665929218e-2
# π/4 in three parts, for the Cody–Waite reduction
_DP1 = 7.85398125648498535156e-1
_DP2 = 3.77489470793079817668e-8
_DP3 = 2.69515142907905952645e-15
_FOPI = 4.0 / math.pi


@njit(cache=True, inline="always", error_model="numpy")
def sincos(x):
    """(sin x, cos x) for |x| ≲ 1e8 rad (beyond that the reduction loses bits); branch-free."""
    ax = abs(x)
    # octant j (made even) and the reduced argument ax − j·π/4 in [−π/4, π/4]
    j = np.floor(ax * _FOPI)
    j = j + 1.0 if j - 2.0 * np.floor(0.5 * j) != 0.0 else j
    r = ((ax - j * _DP1) - j * _DP2) - j * _DP3
    z = r * r
    ps = r + r * z * (((((_S0 * z + _S1) * z + _S2) * z + _S3) * z + _S4) * z + _S5)
    pc = 1.0 - 0.5 * z + z * z * (((((_C0 * z + _C1) * z + _C2) * z + _C3) * z + _C4) * z + _C5)
    # quadrant (j/2 mod 4) picks which polynomial and which sign
    quad = j * 0.5 - 4.0 * np.floor(j * 0.125)
    swap = (quad == 1.0) | (quad == 3.0)
    s = pc if swap else ps
    c = ps if swap else pc
    s = -s if quad >= 2.0 else s
    c = -c if (quad == 1.0) | (quad == 2.0) else c
    s = -s if x < 0.0 else s
    return s, c

"""The octagon pair test of two triangles from their world vertices (cm): the test the squares'
step applies to the bodies' bounding octagons (engine.frames writes them into ``box``;
engine.boxes_apart and engine.diagonals_apart read them), written here on the vertices so that a
SIMD loop over a gathered pair block can apply it with the same operations, hence the same
outcome, pair for pair (tests/test_speed_paths.py)."""

from numba import njit


@njit(cache=True, inline="always")
def octagons_apart_xy(a0x, a0y, a1x, a1y, a2x, a2y, b0x, b0y, b1x, b1y, b2x, b2y, h):
    """True when the bounding octagons of triangles a and b do not meet: their extents along x or
    y are apart, or along x + y or x − y with each widened by h = prm[P_DOP] (cm). The extents are
    the min and max over the vertices of x, y, x + y and x − y, as engine.frames computes them
    (min and max are exact, so their order does not change the outcome); written with | (no short
    cut) so that it compiles to selects."""
    return ((min(min(a0x, a1x), a2x) > max(max(b0x, b1x), b2x))
            | (min(min(b0x, b1x), b2x) > max(max(a0x, a1x), a2x))
            | (min(min(a0y, a1y), a2y) > max(max(b0y, b1y), b2y))
            | (min(min(b0y, b1y), b2y) > max(max(a0y, a1y), a2y))
            | (min(min(a0x + a0y, a1x + a1y), a2x + a2y) - h > max(max(b0x + b0y, b1x + b1y), b2x + b2y) + h)
            | (min(min(b0x + b0y, b1x + b1y), b2x + b2y) - h > max(max(a0x + a0y, a1x + a1y), a2x + a2y) + h)
            | (min(min(a0x - a0y, a1x - a1y), a2x - a2y) - h > max(max(b0x - b0y, b1x - b1y), b2x - b2y) + h)
            | (min(min(b0x - b0y, b1x - b1y), b2x - b2y) - h > max(max(a0x - a0y, a1x - a1y), a2x - a2y) + h))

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
    the min and max over the vertices of x, y, x + y and x − y, taken as engine._frame takes them
    (from ±1e300, vertex 0 first), so the outcome is the same for every input, NaN included;
    written with | (no short cut) so that it compiles to selects."""
    return ((_lo(a0x, a1x, a2x) > _hi(b0x, b1x, b2x))
            | (_lo(b0x, b1x, b2x) > _hi(a0x, a1x, a2x))
            | (_lo(a0y, a1y, a2y) > _hi(b0y, b1y, b2y))
            | (_lo(b0y, b1y, b2y) > _hi(a0y, a1y, a2y))
            | (_lo(a0x + a0y, a1x + a1y, a2x + a2y) - h > _hi(b0x + b0y, b1x + b1y, b2x + b2y) + h)
            | (_lo(b0x + b0y, b1x + b1y, b2x + b2y) - h > _hi(a0x + a0y, a1x + a1y, a2x + a2y) + h)
            | (_lo(a0x - a0y, a1x - a1y, a2x - a2y) - h > _hi(b0x - b0y, b1x - b1y, b2x - b2y) + h)
            | (_lo(b0x - b0y, b1x - b1y, b2x - b2y) - h > _hi(a0x - a0y, a1x - a1y, a2x - a2y) + h))


@njit(cache=True, inline="always")
def _lo(p0, p1, p2):
    """min over three vertices, as engine._frame folds it."""
    return min(min(min(1e300, p0), p1), p2)


@njit(cache=True, inline="always")
def _hi(p0, p1, p2):
    """max over three vertices, as engine._frame folds it."""
    return max(max(max(-1e300, p0), p1), p2)

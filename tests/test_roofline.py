"""scripts/roofline.py's flop and byte counter, on functions whose operations are counted by hand."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from numba import njit

_spec = importlib.util.spec_from_file_location("roofline", Path(__file__).parents[1] / "scripts" / "roofline.py")
R = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(R)


@njit(inline="always")
def _helper(x, y):
    return x * y - 1.0          # mul 1, sub 1


@njit
def _tiny(x, y, a):
    s = _helper(x, y) + 2.0 * x - y / 3.0     # helper (mul, sub) + add, mul, sub, div
    t = math.sqrt(s if s > 0.0 else -s)         # cmp, select, neg (both arms), sqrt
    a[0] = min(s, t)                            # min/max; one store
    return a[1] + abs(t)                        # one load, add, abs


HAND = {"add": 2, "sub": 2, "mul": 2, "div": 1, "sqrt": 1, "cmp": 1, "sel": 1, "neg": 1, "minmax": 1, "abs": 1}


def _counted(x, y):
    a = np.array([0.0, 5.0])
    out, t = R.count(_tiny, R.CF(x), R.CF(y), R.CA(a, "a"))
    return out, t, a


@pytest.mark.parametrize("x, y", [(1.5, 2.0), (0.1, 9.0)])   # s > 0 and s < 0: the same counts
def test_counts_of_a_function_counted_by_hand(x, y):
    out, t, a = _counted(x, y)
    assert dict(t.ops) == HAND
    assert t.flops() == sum(HAND[c] for c in R.FLOP_CATS if c in HAND)
    assert dict(t.loads) == {"a": 8} and dict(t.stores) == {"a": 8}
    assert t.footprint() == 64
    # and the counted run computes what the compiled one does
    b = np.array([0.0, 5.0])
    assert float(out) == pytest.approx(_tiny(x, y, b)) and a[0] == pytest.approx(b[0])


def test_a_mutated_expectation_fails():
    _, t, _ = _counted(1.5, 2.0)
    for cat in HAND:
        wrong = dict(HAND)
        wrong[cat] += 1
        assert dict(t.ops) != wrong
    assert dict(t.ops) != {**HAND, "div": 0}


def test_lazy_selects_count_one_arm():
    """Without eager selects Python evaluates one arm: the counter would miss the other arm's negation."""
    a = np.array([0.0, 5.0])
    _, t = R.count(_tiny, R.CF(1.5), R.CF(2.0), R.CA(a, "a"), eager=False)
    assert t.ops["neg"] == 0 and t.ops["sqrt"] == 1


def test_mix_kernel_compiles_the_requested_mix():
    """The generated mix loop does the operations it is asked for (counted in its source)."""
    fn, flops = R.mix_kernel({"add": 3, "mul": 2, "div": 1, "cmp": 1, "sel": 2, "minmax": 1}, chains=2)
    assert flops == 3 + 2 + 1 + 1 + 2 + 1
    a = np.ones(2 * 8)
    fn(a, 2)
    assert np.all(np.isfinite(a))

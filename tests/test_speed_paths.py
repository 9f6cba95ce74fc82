"""Issue #10: every speed change keeps the physics. Each optimised kernel is held to its frozen
pre-change copy (tests/reference_kernels.py) on random and on settled states."""

import numpy as np
import pytest

from drumsim import engine as E
from drumsim.forces.contacts import SOA_CHUNK, SOA_STRIDE, X_ROWS
from drumsim.simulation import Simulation

from conftest import TINY
from reference_kernels import gather_pair_block_branchy


@pytest.fixture(scope="module")
def settled_sim():
    """tiny.toml settled and turning: a pair list longer than one block, boxes that overlap and
    boxes that do not."""
    sim = Simulation.from_config(TINY, overrides={"schedule.settle_time": 0.2}, threads=1)
    sim.run(until=0.3)
    return sim


def _random_state(rng, n=300, npairs=2000):
    """Bodies with random world vertices (bounding boxes from them) and a random pair list with
    repeats and both orders, about half the boxes overlapping."""
    wv = rng.uniform(0.0, 1.0, (n, 3, 2)) * 0.3 + rng.uniform(0.0, 0.4, (n, 1, 2))
    box = np.zeros((n, 6))
    box[:, 2] = wv[:, :, 0].min(1)
    box[:, 3] = wv[:, :, 0].max(1)
    box[:, 4] = wv[:, :, 1].min(1)
    box[:, 5] = wv[:, :, 1].max(1)
    gear = rng.normal(size=(6, n, 3))
    size = rng.uniform(0.1, 0.2, n)
    pairs = rng.integers(0, n, (npairs, 2)).astype(np.int64)
    return pairs, gear, wv, box, size


def _blocks(kernel, pairs, npairs, gear, wv, box, size):
    out = []
    for lo in range(0, npairs, SOA_CHUNK):
        hi = min(lo + SOA_CHUNK, npairs)
        cand = np.full(SOA_CHUNK, -1, dtype=np.int64)
        X = np.full(X_ROWS * SOA_STRIDE, np.nan)
        m = kernel(pairs, lo, hi, gear, wv, box, size, cand, X)
        rows = X.reshape(X_ROWS, SOA_STRIDE)[:, :m]
        out.append((m, cand[:m].copy(), rows.copy()))
    return out


def _assert_same_blocks(new, old):
    assert len(new) == len(old)
    for (m1, c1, x1), (m2, c2, x2) in zip(new, old):
        assert m1 == m2
        assert np.array_equal(c1, c2)
        assert np.array_equal(x1, x2)


@pytest.mark.parametrize("seed", range(4))
def test_gather_equals_branchy_gather_random(seed):
    pairs, gear, wv, box, size = _random_state(np.random.default_rng(seed))
    new = _blocks(E.gather_pair_block, pairs, len(pairs), gear, wv, box, size)
    old = _blocks(gather_pair_block_branchy, pairs, len(pairs), gear, wv, box, size)
    passing = sum(b[0] for b in old)
    assert 0.1 * len(pairs) < passing < 0.9 * len(pairs)   # both outcomes of the box test occur
    _assert_same_blocks(new, old)


def test_gather_equals_branchy_gather_settled(settled_sim):
    sim = settled_sim
    npairs = int(sim.nb.nl_int[0])
    assert npairs > SOA_CHUNK
    new = _blocks(E.gather_pair_block, sim.nb.pairs, npairs, sim.gear, sim.wv, sim.box, sim.size)
    old = _blocks(gather_pair_block_branchy, sim.nb.pairs, npairs, sim.gear, sim.wv, sim.box, sim.size)
    assert 0 < sum(b[0] for b in old) < npairs
    _assert_same_blocks(new, old)

"""Verlet pair list (issue 2, item 8.7): the cell-list build equals the O(N²) definition, the CSR
index lists each pair of each body once, and in a run no overlapping pair is ever missing."""

import math

import numpy as np
import pytest

from conftest import TINY
from drumsim.geometry import tri_overlap
from drumsim.neighbors import brute_force_pairs, build_body_index, build_pairs


def own_reference(pos, rb, grain, skin):
    """All (i < j) of different grains (wall bodies, grain −1, never among themselves) whose circles
    come within skin: numpy distance matrix, independent of neighbors.py."""
    d2 = np.sum((pos[:, None, :] - pos[None, :, :]) ** 2, axis=2)
    r = rb[:, None] + rb[None, :] + skin
    ok = (d2 < r * r) & (grain[:, None] != grain[None, :])
    i, j = np.nonzero(np.triu(ok, 1))
    return np.c_[i, j].astype(np.int64)


def build(pos, rb, grain, skin, R, cap=None):
    n = len(pos)
    cell = 2.0 * rb.max() + skin
    lo = -R - cell
    ncell = int(math.ceil(2.0 * (R + cell) / cell)) + 1
    cap = cap if cap is not None else n * (n - 1) // 2 + 1
    pairs = np.zeros((cap, 2), dtype=np.int64)
    count = build_pairs(pos, rb, grain, skin, lo, cell, ncell, np.zeros(ncell * ncell + 1, dtype=np.int64),
                        np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64), pairs)
    return count, pairs


def random_system(rng, n, R):
    """Bodies in and around a disk of radius R (some well outside the grid), grains of 1–4 bodies,
    about a fifth of them wall bodies (grain −1)."""
    pos = rng.uniform(-1.6 * R, 1.6 * R, (n, 2))
    rb = rng.uniform(0.02, 0.08, n)
    grain = np.repeat(np.arange(n), rng.integers(1, 5, n))[:n].astype(np.int64)
    grain[rng.random(n) < 0.2] = -1
    return pos, rb, grain


@pytest.mark.parametrize("seed", range(6))
def test_build_pairs_equals_brute_force(seed):
    rng = np.random.default_rng(seed)
    R = 1.0
    n = int(rng.integers(50, 400))
    pos, rb, grain = random_system(rng, n, R)
    if seed == 0:
        pos *= 0.3            # dense
    if seed == 1:
        pos[:20] += 5.0       # far outside the grid: clamped into the border cells
    skin = rng.uniform(0.0, 0.03)
    count, pairs = build(pos, rb, grain, skin, R)
    got = pairs[:count]
    ref = brute_force_pairs(pos, rb, grain, skin)
    own = own_reference(pos, rb, grain, skin)
    assert count > 0
    assert np.array_equal(got, ref)
    assert np.array_equal(got, own)
    # canonical order, no duplicates, exclusions
    key = got[:, 0] * n + got[:, 1]
    assert np.all(np.diff(key) > 0) and np.all(got[:, 0] < got[:, 1])
    assert not np.any(grain[got[:, 0]] == grain[got[:, 1]])
    assert not np.any((grain[got[:, 0]] == -1) & (grain[got[:, 1]] == -1))


def test_outside_bodies_still_found():
    """Two bodies far outside the grid on the same side and touching: clamped into the same
    border cell, still paired; far apart along the border: not paired."""
    pos = np.array([[5.0, 0.0], [5.05, 0.0], [0.0, 0.0], [5.0, 3.0]])
    rb = np.full(4, 0.03)
    grain = np.array([0, 1, 2, 3], dtype=np.int64)
    count, pairs = build(pos, rb, grain, 0.0, 1.0)
    assert np.array_equal(pairs[:count], [[0, 1]])


def test_overflow_reports_the_full_count():
    rng = np.random.default_rng(7)
    pos, rb, grain = random_system(rng, 200, 1.0)
    pos *= 0.2
    full, _ = build(pos, rb, grain, 0.01, 1.0)
    count, pairs = build(pos, rb, grain, 0.01, 1.0, cap=full // 2)
    assert count == full > full // 2      # the caller sees the overflow and the size it needs


def test_body_index_lists_every_pair_once():
    rng = np.random.default_rng(8)
    pos, rb, grain = random_system(rng, 300, 1.0)
    pos *= 0.4
    count, pairs = build(pos, rb, grain, 0.01, 1.0)
    n = len(pos)
    start = np.zeros(n + 1, dtype=np.int64)
    entries = np.full(2 * count + 5, -7, dtype=np.int64)
    build_body_index(pairs, count, n, start, entries)
    assert start[0] == 0 and start[-1] == 2 * count
    assert np.all(entries[2 * count:] == -7)            # nothing written past the end
    seen = np.zeros((count, 2), dtype=int)
    for b in range(n):
        codes = entries[start[b]:start[b + 1]]
        ks = codes >> 1
        assert np.all(np.diff(ks) > 0)                   # by pair index, each pair once
        for code in codes:
            k, second = code >> 1, code & 1
            assert pairs[k, second] == b
            seen[k, second] += 1
        # and every pair of b is there
        mine = set(np.nonzero((pairs[:count, 0] == b) | (pairs[:count, 1] == b))[0])
        assert mine == set(ks)
    assert np.all(seen == 1)


def overlapping_pairs(wv, pos, rb, grain):
    """Brute force over all body pairs: those of different grains (not two wall bodies) with Q > 0.
    Bounding circles (from the world vertices) only prune pairs that cannot overlap."""
    r = np.sqrt(np.max(np.sum((wv - pos[:, None, :]) ** 2, axis=2), axis=1))
    d2 = np.sum((pos[:, None, :] - pos[None, :, :]) ** 2, axis=2)
    cand = np.triu((d2 <= (r[:, None] + r[None, :]) ** 2) & (grain[:, None] != grain[None, :]), 1)
    buf = np.zeros((2, 8, 2))
    out = set()
    for i, j in zip(*np.nonzero(cand)):
        if tri_overlap(wv, i, j, buf)[0] > 0.0:
            out.add((int(i), int(j)))
    assert np.all(r <= rb * (1 + 1e-12))                # the list's radius bounds the triangles
    return out


@pytest.mark.parametrize("skin", [0.1, 0.02])
def test_no_overlapping_pair_is_ever_missing_in_a_run(skin):
    """Step through the tiny pile as it lands (the rows fall freely once the settling drag ends,
    and the ring turns) from its first contacts on, and check after every step that each
    overlapping pair of the state is in the run's own pair list."""
    from drumsim.geometry import world_vertices
    from drumsim.simulation import Simulation

    sim = Simulation.from_config(TINY, overrides={"run.skin": skin}, threads=1)
    rebuilds0 = None
    n_checked_contacts = 0
    while sim.measure()[0]["n_contacts"] == 0:        # up to the first contacts
        sim.run(25)
        assert sim.step < 20000
    for step in range(400):
        sim.run(1)
        if step == 0:
            rebuilds0 = int(sim.nb.nl_int[2])
        st = sim.state
        wv = np.zeros((sim.n, 3, 2))
        world_vertices(st.position, st.angle, sim.bodies.vertices, wv)
        ov = overlapping_pairs(wv, st.position, sim.bodies.radius, sim.bodies.grain)
        listed = set(map(tuple, sim.nb.pairs[: sim.nb.nl_int[0]].tolist()))
        assert ov <= listed, (step, sorted(ov - listed))
        n_checked_contacts += len(ov)
    assert n_checked_contacts > 400                      # there were contacts to miss
    assert int(sim.nb.nl_int[2]) - rebuilds0 >= 2        # and the list was rebuilt meanwhile

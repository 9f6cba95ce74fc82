"""Frozen copies of kernels as they were before a speed change (issue #10), for the tests that hold
the new paths to the old ones: equal bit for bit where the change is a pure reordering of work,
within 1e-12 relative where the summation order changed. Not imported by drumsim."""

from numba import njit

from drumsim.forces.contacts import SOA_STRIDE


@njit(cache=True)
def gather_pair_block_branchy(pairs, lo, hi, gear, wv, box, size, cand, X):
    """engine.gather_pair_block before 2026-12-15: the box test as a branch."""
    C = SOA_STRIDE
    m = 0
    for k in range(lo, hi):
        a = pairs[k, 0]
        b = pairs[k, 1]
        if (box[a, 2] > box[b, 3] or box[b, 2] > box[a, 3] or box[a, 4] > box[b, 5]
                or box[b, 4] > box[a, 5]):
            continue
        cand[m] = k
        X[m] = wv[a, 0, 0]
        X[C + m] = wv[a, 0, 1]
        X[2 * C + m] = wv[a, 1, 0]
        X[3 * C + m] = wv[a, 1, 1]
        X[4 * C + m] = wv[a, 2, 0]
        X[5 * C + m] = wv[a, 2, 1]
        X[6 * C + m] = wv[b, 0, 0]
        X[7 * C + m] = wv[b, 0, 1]
        X[8 * C + m] = wv[b, 1, 0]
        X[9 * C + m] = wv[b, 1, 1]
        X[10 * C + m] = wv[b, 2, 0]
        X[11 * C + m] = wv[b, 2, 1]
        X[12 * C + m] = gear[0, a, 0]
        X[13 * C + m] = gear[0, a, 1]
        X[14 * C + m] = gear[0, b, 0]
        X[15 * C + m] = gear[0, b, 1]
        X[16 * C + m] = min(size[a], size[b])
        m += 1
    return m

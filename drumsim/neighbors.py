"""Verlet pair list over bodies with a skin, built in O(N) from a cell list.

A pair (i, j), i < j, is listed when the bounding circles (radius ``rb`` about the centroids, cm)
come within ``skin`` cm of each other, the bodies belong to different grains, and they are not both
wall bodies (grain −1). The list is rebuilt when some body has moved more than skin/2 since the
build, so every pair that can touch before the next rebuild is in it.

Pairs come out sorted by (i, j). The order is a function of the build positions alone, so a run
resumed from a checkpoint (which stores those positions) rebuilds exactly the same list: this is
what makes resumed runs bit-identical.
"""

import numpy as np
from numba import njit


@njit(cache=True)
def _excluded(gi, gj):
    # same grain (no self-contact) or two wall bodies (wall triangles do not touch each other)
    return gi == gj


@njit(cache=True)
def build_pairs(pos, rb, grain, skin, lo, cell, ncell, cell_start, cell_next, tmp, pairs):
    """Fill ``pairs`` [cap, 2] with the Verlet pairs; returns their count (> cap means overflow).

    pos [N, 2] cm; rb [N] cm; grain [N] int64; skin cm; lo the lower-left corner of the grid (cm),
    cell the cell side (cm, ≥ 2·max(rb) + skin), ncell cells per side. Scratch: cell_start
    [ncell² + 1], cell_next [N] (bodies sorted by cell) and tmp [N]. Bodies outside the grid are
    clamped into the border cells (still correct, only slower).

    A counting sort puts the bodies of each cell next to each other (in increasing index order), so
    the three cells of a neighbouring row are one contiguous run of the sorted array.

    The pairs come out sorted by (i, j), i < j: the order depends on the set of pairs alone, not
    on the grid or on when the list was built.
    """
    n = pos.shape[0]
    cap = pairs.shape[0]
    nc = ncell * ncell
    for c in range(nc + 1):
        cell_start[c] = 0
    for i in range(n):
        cx = min(max(int((pos[i, 0] - lo) / cell), 0), ncell - 1)
        cy = min(max(int((pos[i, 1] - lo) / cell), 0), ncell - 1)
        tmp[i] = cy * ncell + cx
        cell_start[tmp[i] + 1] += 1
    for c in range(nc):
        cell_start[c + 1] += cell_start[c]
    # stable fill: cell_next[cell_start[c] ...] = bodies of cell c in increasing index
    for i in range(n):
        c = tmp[i]
        cell_next[cell_start[c]] = i
        cell_start[c] += 1
    for c in range(nc, 0, -1):
        cell_start[c] = cell_start[c - 1]
    cell_start[0] = 0
    # the half shell finds the pairs in an order that depends on the cells (which of the two bodies
    # finds a pair); they go into ``found`` first and are then put in the canonical order: sorted
    # by (i, j), i < j, whatever the grid and the time of the build. The observables' own pair
    # list is built at other steps than the run's, and a sum over the same overlapping pairs must
    # not depend on which list holds them (resumed runs are bit-identical, observables included).
    found = np.empty((cap, 2), dtype=np.int64)
    first = np.zeros(n + 1, dtype=np.int64)
    count = 0
    for i in range(n):
        c = tmp[i]
        cx = c % ncell
        cy = c // ncell
        xi = pos[i, 0]
        yi = pos[i, 1]
        ri = rb[i] + skin
        gi = grain[i]
        # half shell: i's own cell (partners j > i), the cell to its right and the three cells of
        # the row above (every body): each pair of bodies is met once, from the one whose half
        # shell holds the other, and half the cells of a full 3 × 3 search are left out
        x1 = min(cx + 1, ncell - 1)
        for part in range(3):
            if part == 0:
                s0 = cell_start[c]
                s1 = cell_start[c + 1]
            elif part == 1:
                s0 = cell_start[c + 1] if cx + 1 < ncell else 0
                s1 = cell_start[c + 2] if cx + 1 < ncell else 0
            else:
                if cy + 1 >= ncell:
                    break
                row = (cy + 1) * ncell
                s0 = cell_start[row + max(cx - 1, 0)]
                s1 = cell_start[row + x1 + 1]
            for s in range(s0, s1):
                j = cell_next[s]
                if (part != 0 or j > i) and not _excluded(gi, grain[j]):
                    dx = pos[j, 0] - xi
                    dy = pos[j, 1] - yi
                    r = ri + rb[j]
                    if dx * dx + dy * dy < r * r:
                        if count < cap:
                            found[count, 0] = min(i, j)
                            found[count, 1] = max(i, j)
                            first[min(i, j) + 1] += 1
                        count += 1
    if count > cap:
        return count
    # counting sort by the first body, then each body's partners by insertion sort (a handful)
    for i in range(n):
        first[i + 1] += first[i]
    fill = first[:n].copy()
    for k in range(count):
        a = found[k, 0]
        pairs[fill[a], 0] = a
        pairs[fill[a], 1] = found[k, 1]
        fill[a] += 1
    for i in range(n):
        for a in range(first[i] + 1, first[i + 1]):
            v = pairs[a, 1]
            b = a - 1
            while b >= first[i] and pairs[b, 1] > v:
                pairs[b + 1, 1] = pairs[b, 1]
                b -= 1
            pairs[b + 1, 1] = v
    return count


@njit(cache=True)
def build_body_index(pairs, npairs, nbodies, start, entries):
    """CSR from bodies to their pairs: entries[start[b]:start[b+1]] lists the pairs of body b,
    encoded as 2·k for "b is the first body of pair k" and 2·k + 1 for the second. start [N+1],
    entries [≥ 2·npairs]. The order is by pair index, hence canonical."""
    for b in range(nbodies + 1):
        start[b] = 0
    for k in range(npairs):
        start[pairs[k, 0] + 1] += 1
        start[pairs[k, 1] + 1] += 1
    for b in range(nbodies):
        start[b + 1] += start[b]
    fill = start[:nbodies].copy()
    for k in range(npairs):
        i = pairs[k, 0]
        j = pairs[k, 1]
        entries[fill[i]] = 2 * k
        fill[i] += 1
        entries[fill[j]] = 2 * k + 1
        fill[j] += 1


def brute_force_pairs(pos, rb, grain, skin):
    """Reference: all pairs by the O(N²) definition, sorted. For tests."""
    n = len(pos)
    out = []
    for i in range(n):
        for j in range(i + 1, n):
            if grain[i] == grain[j]:
                continue
            r = rb[i] + rb[j] + skin
            if np.sum((pos[j] - pos[i]) ** 2) < r * r:
                out.append((i, j))
    return np.array(out, dtype=np.int64).reshape(-1, 2)

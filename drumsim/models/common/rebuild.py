"""The pair-list rebuild check every model's driver calls once per step (Verlet list with a skin)."""

from numba import njit

from ...neighbors import build_body_index, build_pairs
from .constants import P_CELL, P_LO, P_SKIN, STATUS_OK, STATUS_OVERFLOW


@njit(cache=True, inline="always")
def _moved(gear, nl_ref, prm):
    """True when a body has moved more than skin/2 since the list's last build. The largest
    displacement over all bodies, without an early exit: a loop that can leave early does not
    vectorise, and the answer is "no" at all but one step in hundreds."""
    half = 0.5 * prm[P_SKIN]
    d2max = 0.0
    for i in range(gear.shape[1]):
        dx = gear[0, i, 0] - nl_ref[i, 0]
        dy = gear[0, i, 1] - nl_ref[i, 1]
        d2 = dx * dx + dy * dy
        d2max = d2 if d2 > d2max else d2max     # a NaN is passed over, as the early-exit test did
    return d2max > half * half


@njit(cache=True, inline="always")
def _rebuild(gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int,
             cell_start, cell_next, cell_tmp, with_index):
    n = gear.shape[1]
    for i in range(n):
        nl_ref[i, 0] = gear[0, i, 0]
        nl_ref[i, 1] = gear[0, i, 1]
    count = build_pairs(nl_ref, rb, grain, prm[P_SKIN], prm[P_LO], prm[P_CELL], nl_int[1],
                        cell_start, cell_next, cell_tmp, pairs)
    nl_int[2] += 1
    if count > pairs.shape[0]:
        nl_int[3] = count
        nl_int[0] = 0
        return STATUS_OVERFLOW
    nl_int[0] = count
    if with_index:
        build_body_index(pairs, count, n, body_start, body_entries)
    return STATUS_OK


@njit(cache=True)
def maybe_rebuild(gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int,
                  cell_start, cell_next, cell_tmp, force_build, with_index):
    """Rebuild the pair list from the current positions when a body has moved more than skin/2
    since the last build (or when ``force_build``); the CSR body index only ``with_index``.

    gear [6, N, 3]; rb [N] bounding radius (cm); grain [N]; prm [NPRM] (P_SKIN, P_LO, P_CELL);
    pairs [K, 2], body_start [N+1], body_entries [2K]; nl_ref [N, 2] positions at the last build
    (cm); nl_int [4] = npairs, cells per side, rebuilds, overflow count; cell_* scratch.
    Returns STATUS_OK, or STATUS_OVERFLOW when more than K pairs were found (nl_int[3] says how many).
    """
    if not (force_build or _moved(gear, nl_ref, prm)):
        return STATUS_OK
    return _rebuild(gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int,
                    cell_start, cell_next, cell_tmp, with_index)


@njit(cache=True)
def carry_history(old_pairs, n_old, old_hist, pairs, n, hist):
    """Per-pair history [K, H] from one pair list to another, both sorted by (i, j): a pair in both
    keeps its rows, a new pair starts at 0 (a pair that left the list is not in contact: its
    triangles are more than the skin apart). One merge pass, O(n_old + n)."""
    k = 0
    for j in range(n):
        a = pairs[j, 0]
        b = pairs[j, 1]
        while k < n_old and (old_pairs[k, 0] < a or (old_pairs[k, 0] == a and old_pairs[k, 1] < b)):
            k += 1
        found = k < n_old and old_pairs[k, 0] == a and old_pairs[k, 1] == b
        for c in range(hist.shape[1]):
            hist[j, c] = old_hist[k, c] if found else 0.0


@njit(cache=True)
def maybe_rebuild_history(gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int,
                          cell_start, cell_next, cell_tmp, force_build, with_index, hist, pairs_old, hist_old):
    """``maybe_rebuild`` for a list that carries per-pair history hist [K, H] (a tangential spring's
    displacement): on a rebuild the old list and its history go to pairs_old, hist_old [K, …]
    scratch and come back through ``carry_history``."""
    if not (force_build or _moved(gear, nl_ref, prm)):
        return STATUS_OK
    n_old = nl_int[0]
    for k in range(n_old):
        pairs_old[k, 0] = pairs[k, 0]
        pairs_old[k, 1] = pairs[k, 1]
        for c in range(hist.shape[1]):
            hist_old[k, c] = hist[k, c]
    st = _rebuild(gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int,
                  cell_start, cell_next, cell_tmp, with_index)
    if st == STATUS_OK:
        carry_history(pairs_old, n_old, hist_old, pairs, nl_int[0], hist)
    return st

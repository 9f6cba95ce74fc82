"""The pair-list rebuild check every model's driver calls once per step (Verlet list with a skin)."""

from numba import njit

from ...neighbors import build_body_index, build_pairs
from .constants import P_CELL, P_LO, P_SKIN, STATUS_OK, STATUS_OVERFLOW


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
    n = gear.shape[1]
    half = 0.5 * prm[P_SKIN]
    need = force_build
    if not need:
        for i in range(n):
            dx = gear[0, i, 0] - nl_ref[i, 0]
            dy = gear[0, i, 1] - nl_ref[i, 1]
            if dx * dx + dy * dy > half * half:
                need = True
                break
    if not need:
        return STATUS_OK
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

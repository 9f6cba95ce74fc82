"""The per-body force gather every model's parallel path shares: per-pair and per-link rows,
computed on Numba's threads without scattering, are summed per body in a fixed CSR order, so the
sums do not depend on the number of threads."""

from numba import njit, prange


@njit(cache=True, parallel=True)
def gather_parallel(link_start, link_entries, link_out, body_start, body_entries, pair_out, force):
    """Add each body's link and pair rows into force [N, 3] (dyn, dyn·cm; already holding the
    external forces), in the fixed CSR order: entry 2·k for "first body of row k", 2·k + 1 for the
    second.

    link_out [L, ≥4]: force on the link's first body (x, y), torque on the first, torque on the
    second; pair_out [K, ≥4]: force on the pair's second body (x, y), torque on the first, on the
    second. link_start [N+1], link_entries [2L]; body_start [N+1], body_entries [2K].
    """
    for i in prange(force.shape[0]):
        fx = force[i, 0]
        fy = force[i, 1]
        tq = force[i, 2]
        for e in range(link_start[i], link_start[i + 1]):
            code = link_entries[e]
            l = code >> 1
            if code & 1:
                fx -= link_out[l, 0]
                fy -= link_out[l, 1]
                tq += link_out[l, 3]
            else:
                fx += link_out[l, 0]
                fy += link_out[l, 1]
                tq += link_out[l, 2]
        for e in range(body_start[i], body_start[i + 1]):
            code = body_entries[e]
            k = code >> 1
            if code & 1:
                fx += pair_out[k, 0]
                fy += pair_out[k, 1]
                tq += pair_out[k, 3]
            else:
                fx -= pair_out[k, 0]
                fy -= pair_out[k, 1]
                tq += pair_out[k, 2]
        force[i, 0] = fx
        force[i, 1] = fy
        force[i, 2] = tq

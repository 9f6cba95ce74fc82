"""Frozen copies of kernels as they were before a speed change (issues #10 and #22), for the tests
that hold the new paths to the old ones: equal bit for bit where the change is a pure reordering of
work or leaves out work whose result is exactly zero, within 1e-12 relative where the summation
order changed. Not imported by drumsim."""

from numba import njit, prange

from drumsim.models.squares import engine as E
from drumsim.models.common import constants as K
from drumsim.models.squares.beams import link_forces_soa
from drumsim.models.squares.contact import SOA_CHUNK, SOA_STRIDE, contact_forces_soa
from drumsim.models.squares.friction import frictional_forces_soa
from drumsim.integrate import correct, correct_body, correct_parallel, predict, predict_parallel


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


@njit(cache=True)
def pairs_scatter_old(pairs, npairs, gear, wv, box, size, Y, cand, X, R, force):
    """engine.pairs_scatter before 2026-12-15 (branchy gather, the chunk loop written out)."""
    C = SOA_STRIDE
    for lo in range(0, npairs, SOA_CHUNK):
        hi = min(lo + SOA_CHUNK, npairs)
        m = gather_pair_block_branchy(pairs, lo, hi, gear, wv, box, size, cand[0], X[0])
        contact_forces_soa(m, X[0], Y, R[0])
        for i in range(m):
            k = cand[0, i]
            a = pairs[k, 0]
            b = pairs[k, 1]
            fbx = R[0, i]
            fby = R[0, C + i]
            force[a, 0] -= fbx
            force[a, 1] -= fby
            force[a, 2] += R[0, 2 * C + i]
            force[b, 0] += fbx
            force[b, 1] += fby
            force[b, 2] += R[0, 3 * C + i]


@njit(cache=True)
def links_scatter_old(link_ij, link_blk, gear, trig, inv_dt, lX, lR, force):
    """engine.links_scatter before 2026-12-15 (cos φ, sin φ from trig [2, N], as the gather reads them
    since 2026-12-25; frames writes the same values into box's first columns)."""
    C = SOA_STRIDE
    nl = link_ij.shape[0]
    for c in range((nl + SOA_CHUNK - 1) // SOA_CHUNK):
        lo = c * SOA_CHUNK
        n = min(SOA_CHUNK, nl - lo)
        E.gather_link_block(link_ij, lo, n, gear, trig, inv_dt, lX[0])
        link_forces_soa(n, lX[0], link_blk[c], lR[0])
        for i in range(n):
            a = link_ij[lo + i, 0]
            b = link_ij[lo + i, 1]
            fax = lR[0, i]
            fay = lR[0, C + i]
            force[a, 0] += fax
            force[a, 1] += fay
            force[a, 2] += lR[0, 2 * C + i]
            force[b, 0] -= fax
            force[b, 1] -= fay
            force[b, 2] += lR[0, 3 * C + i]


@njit(cache=True)
def advance_parallel_old(nsteps, gear, inv_mass, inv_inertia, mass, verts, rb, size, grain, driven, drive_ref,
                         link_ij, link_blk, link_start, link_entries, pairs, body_start, body_entries, nl_ref,
                         nl_int, cell_start, cell_next, cell_tmp, wv, box, trig, cand, pX, pR, lX, lR, pair_out,
                         link_out, force, prm, clock, coef):
    """engine.advance_parallel before 2026-12-15: six parallel regions per step, per-pair and
    per-link rows gathered per body through the CSR indices."""
    dt = prm[K.P_DT]
    inv_dt = 1.0 / dt
    half_dt2 = 0.5 * dt * dt
    omega = prm[K.P_OMEGA]
    for _ in range(nsteps):
        predict_parallel(gear)
        clock[0] += omega * dt
        E.drive_all(gear, driven, drive_ref, clock[0], omega, dt)
        st = E.maybe_rebuild(gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int,
                             cell_start, cell_next, cell_tmp, False, True)
        if st != K.STATUS_OK:
            return st
        E.frames_parallel(gear, verts, wv, box, mass, prm, force, trig)
        E.pairs_rows_parallel(pairs, nl_int[0], gear, wv, box, size, prm[K.P_Y], cand, pX, pR, pair_out)
        E.links_rows_parallel(link_ij, link_blk, gear, trig, inv_dt, lX, lR, link_out)
        E.gather_parallel(link_start, link_entries, link_out, body_start, body_entries, pair_out, force)
        correct_parallel(gear, force, inv_mass, inv_inertia, half_dt2, coef)
    return K.STATUS_OK


@njit(cache=True)
def pairs_scatter_frictional_old(pairs, npairs, gear, wv, box, size, prm, cand, X, R, force, hist):
    """engine.pairs_scatter_frictional before issue #22 (the box test alone, branchy gather)."""
    C = SOA_STRIDE
    inv_dt = 1.0 / prm[K.P_DT]
    for lo in range(0, npairs, SOA_CHUNK):
        hi = min(lo + SOA_CHUNK, npairs)
        m = gather_pair_block_branchy(pairs, lo, hi, gear, wv, box, size, cand[0], X[0])
        E._gather_motion(X[0], m, pairs, cand[0], gear, inv_dt, hist)
        for k in range(lo, hi):
            hist[k, 0] = 0.0
            hist[k, 1] = 0.0
        frictional_forces_soa(m, X[0], prm[K.P_Y], prm[K.P_CDAMP], prm[K.P_MU], prm[K.P_KT], prm[K.P_GT],
                              prm[K.P_DT], R[0])
        for i in range(m):
            k = cand[0, i]
            a = pairs[k, 0]
            b = pairs[k, 1]
            fbx = R[0, i]
            fby = R[0, C + i]
            force[a, 0] -= fbx
            force[a, 1] -= fby
            force[a, 2] += R[0, 2 * C + i]
            force[b, 0] += fbx
            force[b, 1] += fby
            force[b, 2] += R[0, 3 * C + i]
            hist[k, 0] = R[0, 7 * C + i]
            hist[k, 1] = R[0, 8 * C + i]


@njit(cache=True)
def advance_serial_old(nsteps, gear, inv_mass, inv_inertia, mass, verts, rb, size, grain, driven, drive_ref,
                       link_ij, link_blk, pairs, body_start, body_entries, nl_ref, nl_int, cell_start, cell_next,
                       cell_tmp, wv, box, trig, cand, pX, pR, lX, lR, force, prm, clock, coef, hist, pairs_old,
                       hist_old):
    """engine.advance_serial before issue #22: predict and correct as two passes, the pairs' box
    test alone (no diagonals)."""
    dt = prm[K.P_DT]
    inv_dt = 1.0 / dt
    half_dt2 = 0.5 * dt * dt
    omega = prm[K.P_OMEGA]
    paper = prm[K.P_LAW] == K.CONTACT_PAPER
    for _ in range(nsteps):
        predict(gear)
        clock[0] += omega * dt
        E.drive_all(gear, driven, drive_ref, clock[0], omega, dt)
        if paper:
            st = E.maybe_rebuild(gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int,
                                 cell_start, cell_next, cell_tmp, False, False)
        else:
            st = E.maybe_rebuild_history(gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int,
                                         cell_start, cell_next, cell_tmp, False, False, hist, pairs_old, hist_old)
        if st != K.STATUS_OK:
            return st
        E.frames(gear, verts, wv, box, mass, prm, force, trig)
        if paper:
            pairs_scatter_old(pairs, nl_int[0], gear, wv, box, size, prm[K.P_Y], cand, pX, pR, force)
        else:
            pairs_scatter_frictional_old(pairs, nl_int[0], gear, wv, box, size, prm, cand, pX, pR, force, hist)
        links_scatter_old(link_ij, link_blk, gear, trig, inv_dt, lX, lR, force)
        correct(gear, force, inv_mass, inv_inertia, half_dt2, coef)
    return K.STATUS_OK


@njit(cache=True, parallel=True)
def forces_lanes_parallel_old(pairs, npairs, gear, wv, box, trig, size, Y, cand, pX, pR, link_ij, link_blk, inv_dt,
                              lX, lR, lane_force):
    """engine.forces_lanes_parallel before issue #22, the paper's law: chunk c to lane c mod LANES,
    the box test alone (branchy gather), each lane adding into its own buffer."""
    C = SOA_STRIDE
    nchunks = (npairs + SOA_CHUNK - 1) // SOA_CHUNK
    nblocks = (link_ij.shape[0] + SOA_CHUNK - 1) // SOA_CHUNK
    for lane in prange(E.LANES):
        f = lane_force[lane]
        for i in range(f.shape[0]):
            f[i, 0] = 0.0
            f[i, 1] = 0.0
            f[i, 2] = 0.0
        for c in range(lane, nchunks, E.LANES):
            lo = c * SOA_CHUNK
            m = gather_pair_block_branchy(pairs, lo, min(lo + SOA_CHUNK, npairs), gear, wv, box, size, cand[lane],
                                          pX[lane])
            contact_forces_soa(m, pX[lane], Y, pR[lane])
            for i in range(m):
                k = cand[lane, i]
                a = pairs[k, 0]
                b = pairs[k, 1]
                fbx = pR[lane, i]
                fby = pR[lane, C + i]
                f[a, 0] -= fbx
                f[a, 1] -= fby
                f[a, 2] += pR[lane, 2 * C + i]
                f[b, 0] += fbx
                f[b, 1] += fby
                f[b, 2] += pR[lane, 3 * C + i]
        for c in range(lane, nblocks, E.LANES):
            E._link_block(link_ij, c, link_blk, gear, trig, inv_dt, lX[lane], lR[lane], f)


@njit(cache=True, parallel=True)
def reduce_correct_parallel_old(force, lane_force, gear, inv_mass, inv_inertia, half_dt2, coef):
    """engine.reduce_correct_parallel before issue #22 (no predictor)."""
    for i in prange(force.shape[0]):
        for d in range(3):
            s = force[i, d]
            for lane in range(E.LANES):
                s += lane_force[lane, i, d]
            force[i, d] = s
        correct_body(gear, force, inv_mass, inv_inertia, half_dt2, coef, i)


@njit(cache=True)
def advance_parallel_before_22(nsteps, gear, inv_mass, inv_inertia, mass, verts, rb, size, grain, driven, drive_ref,
                               link_ij, link_blk, pairs, body_start, body_entries, nl_ref, nl_int, cell_start,
                               cell_next, cell_tmp, wv, box, trig, cand, pX, pR, lX, lR, lane_force, force, prm,
                               clock, coef):
    """engine.advance_parallel before issue #22, the paper's law: a predictor region at the start of
    every step, the box test alone, the lanes' sum and the corrector."""
    dt = prm[K.P_DT]
    inv_dt = 1.0 / dt
    half_dt2 = 0.5 * dt * dt
    omega = prm[K.P_OMEGA]
    for _ in range(nsteps):
        predict_parallel(gear)
        clock[0] += omega * dt
        E.drive_all(gear, driven, drive_ref, clock[0], omega, dt)
        st = E.maybe_rebuild(gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int,
                             cell_start, cell_next, cell_tmp, False, False)
        if st != K.STATUS_OK:
            return st
        E.frames_parallel(gear, verts, wv, box, mass, prm, force, trig)
        forces_lanes_parallel_old(pairs, nl_int[0], gear, wv, box, trig, size, prm[K.P_Y], cand, pX, pR, link_ij,
                                  link_blk, inv_dt, lX, lR, lane_force)
        reduce_correct_parallel_old(force, lane_force, gear, inv_mass, inv_inertia, half_dt2, coef)
    return K.STATUS_OK

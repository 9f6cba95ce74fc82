"""The disk models' step drivers (disks, compound grains): neighbours → forces → Gear.

Same structure and conventions as the squares' ``models/squares/engine.py``. One call of ``advance_disks_*`` runs ``nsteps``
steps in Numba. Each step calls a handful of module-level ``@njit(cache=True)`` per-step kernels
that loop over all bodies, pairs, springs or grains; inside those loops only scalar functions are
called (``forces.disk_contact``, ``spring_force_energy``), because passing arrays into a
function per item makes Numba reference-count them. ``advance_disks_serial`` adds each pair's and
spring's force straight into ``force`` in the canonical pair order; ``advance_disks_parallel``
runs two parallel regions per step, as the squares' step: the listed pairs cut into ``LANES``
ranges, each lane scatter-adding into its own force buffer, then one region per body (per compound
grain) that sums the lanes in lane order, adds the grain's springs and couple, corrects, and
predicts the next step (with the grain's spin and the pair-list check). Which lane adds what
depends on LANES alone, so the sums do not depend on the thread count. The two drivers agree to
round-off. ``evaluate_forces_disks`` (the API's and the observables' forces) still writes per-pair
and per-spring rows and gathers them through the CSR indices: it needs the rows. The parallel
kernels are distinct functions (docs/ARCHITECTURE.md, "Pitfalls").

Contact law: paper Eqs. 2–6 with m_eff = 1/(1/m_a + 1/m_b), so a driven wall disk (inverse mass 0)
gives m_eff = m of the grain disk (``forces.disk_wall_force``). Wall disks move with the ring
(``models.common.drive``). Compound grains (grain g owns bodies ``cg_start[g]..cg_start[g+1]``) have
damped springs (``link_ij``/``link_par``, kind LINK_SPRING) and locked spin (docs/MODELS.md §2):
every disk of a grain turns with the grain's ω = L/I about its centre of mass (disks as point
masses, as ``forces.compound_spin``), which is the ω its contacts see; the contact torques on
its disks are summed and handed to the grain as a pure couple f_a = τ·m_a·ẑ×(r_a − R)/I (as
``forces.compound_torque_forces``), after which the disks' torque entries are 0. Their angle
column is not integrated (inverse inertia 0); at the end of each call it is set to the grain's
orientation in (−π, π] and its angular velocity, for output only.

Arrays (N bodies, L springs, K pair capacity, Gc compound grains; see models/squares/engine.py for the rest), CGS:

    gear [6, N, 3]; inv_mass, inv_inertia, mass, rb (disk radius, cm), size (grain size, cm), grain [N]
    driven [D], drive_ref [D, 3]
    link_ij [L, 2], link_par [L, 9] (kind, L0 cm, k dyn/cm, c g/s, 0…), link_start [N+1], link_entries [2L]
    pairs, body_start, body_entries, nl_ref, nl_int, cell_start, cell_next, cell_tmp   (neighbours)
    lane_force [LANES, N, 3]   the parallel step's force lanes (zeros between steps)
    cg_link_start [Gc+1]   first spring of each compound grain (its springs join its own bodies)
    pair_out [K, 7]   per pair: force on b (x, y) dyn, torques on a and on b dyn·cm, overlap ξ cm,
                      ξ / smaller size, 0 (disks have no containment fallback)
    link_out [L, 5]   per spring: force on A (x, y) dyn, 0, 0, elastic energy erg
    force [N, 3]      total force (dyn) and torque (dyn·cm) per body at the last evaluation
    cg_start [Gc+1]   first body of each compound grain; cg_state [Gc, 4] scratch (x_c, y_c, ω, 1/I)
    prm [NPRM] (models/common/constants.py), clock [2], coef [6]
"""

import math

from numba import njit, prange

from ...integrate import (correct_body, correct_flat, correct_predict, fill_inverse_masses, gear_range, predict_body,
                          predict_flat)
from ..common.constants import (P_DISK_GN, P_DISK_GS, P_DISK_MU, P_DISK_Y, P_DRAG, P_DT, P_GX, P_GY, P_OMEGA,
                                P_SKIN, STATUS_OK)
from ..common.drive import drive_all as drive_walls
from ..common.gather import gather_parallel
from ..common.rebuild import maybe_rebuild as rebuild
from .forces import disk_contact, spring_force_energy

SQRT_HALF = math.sqrt(0.5)
# the parallel step's force lanes (advance_disks_parallel), each with its own force buffer: the
# sums depend on this number, not on the thread count (as the squares' engine.LANES)
LANES = 4
# the parallel per-body region takes the bodies that are not in a compound grain in blocks of this
# many, each corrected and predicted by the flat passes (integrate.gear_range, which vectorise)
BODY_BLOCK = 64


# ------------------------------------------------------------------------------------------------
# per-step kernels shared by both drivers
# ------------------------------------------------------------------------------------------------


@njit(cache=True)
def external(gear, mass, prm, force):
    """force [N, 3] = gravity, and the settling drag −m·c·v (only while the placed rows settle)."""
    drag = prm[P_DRAG] / prm[P_DT]
    for i in range(gear.shape[1]):
        force[i, 0] = mass[i] * (prm[P_GX] - drag * gear[1, i, 0])
        force[i, 1] = mass[i] * (prm[P_GY] - drag * gear[1, i, 1])
        force[i, 2] = 0.0


@njit(cache=True)
def grain_spins(cg_start, gear, mass, inv_dt, cg_state):
    """Per compound grain: centre of mass, ω = L/I and 1/I, disks as point masses, into cg_state."""
    for g in range(cg_start.shape[0] - 1):
        m_tot = 0.0
        sx = 0.0
        sy = 0.0
        spx = 0.0
        spy = 0.0
        for a in range(cg_start[g], cg_start[g + 1]):
            m = mass[a]
            m_tot += m
            sx += m * gear[0, a, 0]
            sy += m * gear[0, a, 1]
            spx += m * gear[1, a, 0]
            spy += m * gear[1, a, 1]
        xc = sx / m_tot
        yc = sy / m_tot
        vxc = spx / m_tot
        vyc = spy / m_tot
        ang = 0.0
        inertia = 0.0
        for a in range(cg_start[g], cg_start[g + 1]):
            m = mass[a]
            rx = gear[0, a, 0] - xc
            ry = gear[0, a, 1] - yc
            ang += m * (rx * (gear[1, a, 1] - vyc) - ry * (gear[1, a, 0] - vxc))
            inertia += m * (rx * rx + ry * ry)
        cg_state[g, 0] = xc
        cg_state[g, 1] = yc
        cg_state[g, 2] = ang * inv_dt / inertia
        cg_state[g, 3] = 1.0 / inertia


@njit(cache=True)
def grain_couples(cg_start, gear, mass, cg_state, force):
    """Hand the summed contact torque on each compound grain's disks to the grain as a pure couple
    of forces on its disks; their torque entries become 0."""
    for g in range(cg_start.shape[0] - 1):
        tau = 0.0
        for a in range(cg_start[g], cg_start[g + 1]):
            tau += force[a, 2]
            force[a, 2] = 0.0
        s = tau * cg_state[g, 3]
        xc = cg_state[g, 0]
        yc = cg_state[g, 1]
        for a in range(cg_start[g], cg_start[g + 1]):
            force[a, 0] -= s * mass[a] * (gear[0, a, 1] - yc)
            force[a, 1] += s * mass[a] * (gear[0, a, 0] - xc)


@njit(cache=True)
def grain_orientations(cg_start, gear, mass, inv_dt, cg_state):
    """Write each compound grain's orientation φ and ω into its disks' angle column (output only).

    Corner k (body first + 1 + k) sits at π/4 + k·π/2 in the grain frame: rotating each corner's
    offset back by that angle and summing gives |…|·(cos φ, sin φ). φ is in (−π, π]: a function
    of the positions alone, so it does not depend on how the run was split into calls (an unwrapped
    angle would, through its branch, and break bitwise restarts).
    """
    grain_spins(cg_start, gear, mass, inv_dt, cg_state)
    dt = 1.0 / inv_dt
    for g in range(cg_start.shape[0] - 1):
        first = cg_start[g]
        cx = 0.0
        cy = 0.0
        ca = SQRT_HALF
        sa = SQRT_HALF
        for k in range(4):
            a = first + 1 + k
            ux = gear[0, a, 0] - cg_state[g, 0]
            uy = gear[0, a, 1] - cg_state[g, 1]
            cx += ux * ca + uy * sa
            cy += uy * ca - ux * sa
            ca, sa = -sa, ca   # next corner: +π/2
        phi = math.atan2(cy, cx)
        for a in range(first, cg_start[g + 1]):
            gear[0, a, 2] = phi
            gear[1, a, 2] = cg_state[g, 2] * dt
            for j in range(2, 6):
                gear[j, a, 2] = 0.0


# ------------------------------------------------------------------------------------------------
# serial per-step kernels: scatter-add
# ------------------------------------------------------------------------------------------------


@njit(cache=True)
def pairs_scatter(pairs, npairs, gear, rb, size, inv_mass, grain, cg_state, prm, pair_out, force):
    """Every listed pair's contact straight into ``force``; pair_out keeps columns 4–6."""
    ncg = cg_state.shape[0]
    inv_dt = 1.0 / prm[P_DT]
    Y = prm[P_DISK_Y]
    gn = prm[P_DISK_GN]
    gs = prm[P_DISK_GS]
    mu = prm[P_DISK_MU]
    for k in range(npairs):
        a = pairs[k, 0]
        b = pairs[k, 1]
        xa = gear[0, a, 0]
        ya = gear[0, a, 1]
        xb = gear[0, b, 0]
        yb = gear[0, b, 1]
        dx = xa - xb
        dy = ya - yb
        r = rb[a] + rb[b]
        if dx * dx + dy * dy >= r * r:
            pair_out[k, 4] = 0.0
            continue
        ga = grain[a]
        gb = grain[b]
        wa = cg_state[ga, 2] if (ga >= 0 and ga < ncg) else gear[1, a, 2] * inv_dt
        wb = cg_state[gb, 2] if (gb >= 0 and gb < ncg) else gear[1, b, 2] * inv_dt
        fx, fy, ta, tb, ov = disk_contact(
            xa, ya, gear[1, a, 0] * inv_dt, gear[1, a, 1] * inv_dt, wa, rb[a],
            xb, yb, gear[1, b, 0] * inv_dt, gear[1, b, 1] * inv_dt, wb, rb[b],
            1.0 / (inv_mass[a] + inv_mass[b]), Y, gn, gs, mu)
        force[a, 0] += fx
        force[a, 1] += fy
        force[a, 2] += ta
        force[b, 0] -= fx
        force[b, 1] -= fy
        force[b, 2] += tb
        pair_out[k, 4] = ov
        pair_out[k, 5] = ov / min(size[a], size[b])
        pair_out[k, 6] = 0.0


@njit(cache=True)
def springs_scatter(link_ij, link_par, gear, inv_dt, link_out, force):
    """Every spring's force straight into ``force``; link_out keeps the energies (column 4)."""
    for l in range(link_ij.shape[0]):
        a = link_ij[l, 0]
        b = link_ij[l, 1]
        fx, fy, e = spring_force_energy(
            gear[0, a, 0], gear[0, a, 1], gear[1, a, 0] * inv_dt, gear[1, a, 1] * inv_dt,
            gear[0, b, 0], gear[0, b, 1], gear[1, b, 0] * inv_dt, gear[1, b, 1] * inv_dt,
            link_par[l, 1], link_par[l, 2], link_par[l, 3])
        force[a, 0] += fx
        force[a, 1] += fy
        force[b, 0] -= fx
        force[b, 1] -= fy
        link_out[l, 4] = e


# ------------------------------------------------------------------------------------------------
# the evaluator's parallel kernels: rows, then gather (evaluate_forces_disks)
# ------------------------------------------------------------------------------------------------


@njit(cache=True, parallel=True)
def pairs_rows_parallel(pairs, npairs, gear, rb, size, inv_mass, grain, cg_state, prm, pair_out):
    """Every listed pair's contact into its own row of pair_out (all columns)."""
    ncg = cg_state.shape[0]
    inv_dt = 1.0 / prm[P_DT]
    Y = prm[P_DISK_Y]
    gn = prm[P_DISK_GN]
    gs = prm[P_DISK_GS]
    mu = prm[P_DISK_MU]
    for k in prange(npairs):
        a = pairs[k, 0]
        b = pairs[k, 1]
        xa = gear[0, a, 0]
        ya = gear[0, a, 1]
        xb = gear[0, b, 0]
        yb = gear[0, b, 1]
        dx = xa - xb
        dy = ya - yb
        r = rb[a] + rb[b]
        if dx * dx + dy * dy >= r * r:
            for c in range(5):
                pair_out[k, c] = 0.0
            continue
        ga = grain[a]
        gb = grain[b]
        wa = cg_state[ga, 2] if (ga >= 0 and ga < ncg) else gear[1, a, 2] * inv_dt
        wb = cg_state[gb, 2] if (gb >= 0 and gb < ncg) else gear[1, b, 2] * inv_dt
        fx, fy, ta, tb, ov = disk_contact(
            xa, ya, gear[1, a, 0] * inv_dt, gear[1, a, 1] * inv_dt, wa, rb[a],
            xb, yb, gear[1, b, 0] * inv_dt, gear[1, b, 1] * inv_dt, wb, rb[b],
            1.0 / (inv_mass[a] + inv_mass[b]), Y, gn, gs, mu)
        pair_out[k, 0] = -fx
        pair_out[k, 1] = -fy
        pair_out[k, 2] = ta
        pair_out[k, 3] = tb
        pair_out[k, 4] = ov
        pair_out[k, 5] = ov / min(size[a], size[b])
        pair_out[k, 6] = 0.0


@njit(cache=True, parallel=True)
def springs_rows_parallel(link_ij, link_par, gear, inv_dt, link_out):
    """Every spring's force on its body A and its energy into its own row of link_out."""
    for l in prange(link_ij.shape[0]):
        a = link_ij[l, 0]
        b = link_ij[l, 1]
        fx, fy, e = spring_force_energy(
            gear[0, a, 0], gear[0, a, 1], gear[1, a, 0] * inv_dt, gear[1, a, 1] * inv_dt,
            gear[0, b, 0], gear[0, b, 1], gear[1, b, 0] * inv_dt, gear[1, b, 1] * inv_dt,
            link_par[l, 1], link_par[l, 2], link_par[l, 3])
        link_out[l, 0] = fx
        link_out[l, 1] = fy
        link_out[l, 2] = 0.0
        link_out[l, 3] = 0.0
        link_out[l, 4] = e


# ------------------------------------------------------------------------------------------------
# parallel step: force lanes, then one region per body (or grain) that sums, corrects and predicts
# ------------------------------------------------------------------------------------------------


@njit(cache=True)
def _pairs_range(pairs, lo, hi, gear, rb, inv_mass, grain, cg_state, prm, f):
    """Pairs lo..hi−1 of the list scatter-added into the lane buffer f [N, 3], each pair's force the
    same arithmetic as pairs_scatter's."""
    ncg = cg_state.shape[0]
    inv_dt = 1.0 / prm[P_DT]
    Y = prm[P_DISK_Y]
    gn = prm[P_DISK_GN]
    gs = prm[P_DISK_GS]
    mu = prm[P_DISK_MU]
    for k in range(lo, hi):
        a = pairs[k, 0]
        b = pairs[k, 1]
        xa = gear[0, a, 0]
        ya = gear[0, a, 1]
        xb = gear[0, b, 0]
        yb = gear[0, b, 1]
        dx = xa - xb
        dy = ya - yb
        r = rb[a] + rb[b]
        if dx * dx + dy * dy >= r * r:
            continue
        ga = grain[a]
        gb = grain[b]
        wa = cg_state[ga, 2] if (ga >= 0 and ga < ncg) else gear[1, a, 2] * inv_dt
        wb = cg_state[gb, 2] if (gb >= 0 and gb < ncg) else gear[1, b, 2] * inv_dt
        fx, fy, ta, tb, ov = disk_contact(
            xa, ya, gear[1, a, 0] * inv_dt, gear[1, a, 1] * inv_dt, wa, rb[a],
            xb, yb, gear[1, b, 0] * inv_dt, gear[1, b, 1] * inv_dt, wb, rb[b],
            1.0 / (inv_mass[a] + inv_mass[b]), Y, gn, gs, mu)
        f[a, 0] += fx
        f[a, 1] += fy
        f[a, 2] += ta
        f[b, 0] -= fx
        f[b, 1] -= fy
        f[b, 2] += tb


@njit(cache=True, parallel=True)
def forces_lanes_disks_parallel(pairs, npairs, gear, rb, inv_mass, grain, cg_state, prm, lane_force):
    """The parallel step's force region: the listed pairs cut into LANES contiguous ranges of equal
    count (lane l takes pairs l·K/LANES … (l+1)·K/LANES − 1), each lane scatter-adding into its own
    buffer lane_force [LANES, N, 3], which must hold zeros (bodies_disks_parallel leaves them so).
    Which lane adds what depends on LANES and the list alone, not on the number of threads. (The
    springs join bodies of one grain and are added per grain in bodies_disks_parallel.)"""
    for lane in prange(LANES):
        _pairs_range(pairs, lane * npairs // LANES, (lane + 1) * npairs // LANES, gear, rb, inv_mass, grain,
                     cg_state, prm, lane_force[lane])


@njit(cache=True, parallel=True)
def bodies_disks_parallel(do_correct, do_predict, force, lane_force, gear, mass, inv_mass, inv_inertia, im3, prm,
                          cg_start, cg_state, cg_link_start, link_ij, link_par, nl_ref, half_dt2, coef):
    """The parallel step's per-body region, over units: each compound grain (its bodies
    cg_start[g] … cg_start[g+1] − 1) is one unit, the other bodies units of BODY_BLOCK bodies.

    ``do_correct``: force = gravity and drag (``external``'s arithmetic, at the predicted state) +
    the lanes in lane order (each lane entry set back to 0 once read), + the grain's springs
    (links cg_link_start[g] … cg_link_start[g+1] − 1, which join bodies of grain g alone;
    ``springs_scatter``'s arithmetic); a grain's contact torques handed to it as a couple
    (``grain_couples``); then the corrector (for a block, the flat pass over its bodies,
    integrate.gear_range, with im3 [2, N, 3] from fill_inverse_masses; for a grain, per body). Without do_correct the
    lanes are zeroed. ``do_predict``:
    then the next step's predictor, each grain's spin
    (``grain_spins``, into cg_state) from its predicted bodies, and the pair-list check of the bodies
    that are not driven (inverse mass ≠ 0; the driver checks the driven ones after the ring drive).
    Returns how many of those moved more than skin/2 since the list's build (0 without do_predict).
    The drive touches no grain body, so the spins here are the ones the serial step computes after it.
    """
    ncg = cg_start.shape[0] - 1
    first = cg_start[ncg]
    n = gear.shape[1]
    drag = prm[P_DRAG] / prm[P_DT]
    gx = prm[P_GX]
    gy = prm[P_GY]
    inv_dt = 1.0 / prm[P_DT]
    half = 0.5 * prm[P_SKIN]
    moved = 0
    n3 = 3 * n
    g = gear.reshape((6, n3))
    f = force.reshape(n3)
    inv = im3[0].reshape(n3)
    on = im3[1].reshape(n3)
    nblk = (n - first + BODY_BLOCK - 1) // BODY_BLOCK
    for u in prange(ncg + nblk):
        if u < ncg:
            lo = cg_start[u]
            hi = cg_start[u + 1]
        else:
            lo = first + (u - ncg) * BODY_BLOCK
            hi = min(lo + BODY_BLOCK, n)
        m_u = 0
        if do_correct:
            for a in range(lo, hi):
                s0 = mass[a] * (gx - drag * gear[1, a, 0])
                s1 = mass[a] * (gy - drag * gear[1, a, 1])
                s2 = 0.0
                for lane in range(LANES):
                    s0 += lane_force[lane, a, 0]
                    s1 += lane_force[lane, a, 1]
                    s2 += lane_force[lane, a, 2]
                    lane_force[lane, a, 0] = 0.0
                    lane_force[lane, a, 1] = 0.0
                    lane_force[lane, a, 2] = 0.0
                force[a, 0] = s0
                force[a, 1] = s1
                force[a, 2] = s2
            if u < ncg:   # springs_scatter, this grain's springs
                for l in range(cg_link_start[u], cg_link_start[u + 1]):
                    a = link_ij[l, 0]
                    b = link_ij[l, 1]
                    fx, fy, _ = spring_force_energy(
                        gear[0, a, 0], gear[0, a, 1], gear[1, a, 0] * inv_dt, gear[1, a, 1] * inv_dt,
                        gear[0, b, 0], gear[0, b, 1], gear[1, b, 0] * inv_dt, gear[1, b, 1] * inv_dt,
                        link_par[l, 1], link_par[l, 2], link_par[l, 3])
                    force[a, 0] += fx
                    force[a, 1] += fy
                    force[b, 0] -= fx
                    force[b, 1] -= fy
            if u < ncg:   # grain_couples
                tau = 0.0
                for a in range(lo, hi):
                    tau += force[a, 2]
                    force[a, 2] = 0.0
                s = tau * cg_state[u, 3]
                xc = cg_state[u, 0]
                yc = cg_state[u, 1]
                for a in range(lo, hi):
                    force[a, 0] -= s * mass[a] * (gear[0, a, 1] - yc)
                    force[a, 1] += s * mass[a] * (gear[0, a, 0] - xc)
        else:
            for a in range(lo, hi):
                for lane in range(LANES):
                    lane_force[lane, a, 0] = 0.0
                    lane_force[lane, a, 1] = 0.0
                    lane_force[lane, a, 2] = 0.0
        if u < ncg:   # a compound grain's few bodies: the per-body passes (a flat loop of 15 is all set-up)
            for a in range(lo, hi):
                if do_correct:
                    correct_body(gear, force, inv_mass, inv_inertia, half_dt2, coef, a)
                if do_predict:
                    predict_body(gear, a)
        else:
            gear_range(g, f, inv, on, half_dt2, coef, lo, hi, do_correct, do_predict)
        if do_predict:
            for a in range(lo, hi):
                if inv_mass[a] != 0.0:
                    dx = gear[0, a, 0] - nl_ref[a, 0]
                    dy = gear[0, a, 1] - nl_ref[a, 1]
                    if dx * dx + dy * dy > half * half:
                        m_u += 1
            if u < ncg:   # grain_spins
                m_tot = 0.0
                sx = 0.0
                sy = 0.0
                spx = 0.0
                spy = 0.0
                for a in range(lo, hi):
                    m = mass[a]
                    m_tot += m
                    sx += m * gear[0, a, 0]
                    sy += m * gear[0, a, 1]
                    spx += m * gear[1, a, 0]
                    spy += m * gear[1, a, 1]
                xc = sx / m_tot
                yc = sy / m_tot
                vxc = spx / m_tot
                vyc = spy / m_tot
                ang = 0.0
                inertia = 0.0
                for a in range(lo, hi):
                    m = mass[a]
                    rx = gear[0, a, 0] - xc
                    ry = gear[0, a, 1] - yc
                    ang += m * (rx * (gear[1, a, 1] - vyc) - ry * (gear[1, a, 0] - vxc))
                    inertia += m * (rx * rx + ry * ry)
                cg_state[u, 0] = xc
                cg_state[u, 1] = yc
                cg_state[u, 2] = ang * inv_dt / inertia
                cg_state[u, 3] = 1.0 / inertia
        moved += m_u
    return moved


@njit(cache=True)
def driven_moved(gear, driven, nl_ref, prm):
    """True when a driven body has moved more than skin/2 since the pair list's build."""
    half = 0.5 * prm[P_SKIN]
    for d in range(driven.shape[0]):
        i = driven[d]
        dx = gear[0, i, 0] - nl_ref[i, 0]
        dy = gear[0, i, 1] - nl_ref[i, 1]
        if dx * dx + dy * dy > half * half:
            return True
    return False


# ------------------------------------------------------------------------------------------------
# drivers
# ------------------------------------------------------------------------------------------------


@njit(cache=True)
def advance_disks_serial(nsteps, gear, inv_mass, inv_inertia, mass, rb, size, grain, driven, drive_ref,
                         link_ij, link_par, link_start, link_entries, pairs, body_start, body_entries,
                         nl_ref, nl_int, cell_start, cell_next, cell_tmp, pair_out, link_out, force,
                         cg_start, cg_state, prm, clock, coef, im3):
    """Run nsteps steps on one thread. Returns STATUS_OK or STATUS_OVERFLOW (pair list too small).
    im3 [2, N, 3] scratch (integrate.fill_inverse_masses): each step's corrector and the next
    step's predictor run as one pass (integrate.correct_predict), the same bits as the two apart."""
    dt = prm[P_DT]
    inv_dt = 1.0 / dt
    half_dt2 = 0.5 * dt * dt
    omega = prm[P_OMEGA]
    fill_inverse_masses(inv_mass, inv_inertia, im3)
    if nsteps > 0:
        predict_flat(gear)
    for step in range(nsteps):
        clock[0] += omega * dt
        drive_walls(gear, driven, drive_ref, clock[0], omega, dt)
        st = rebuild(gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int,
                     cell_start, cell_next, cell_tmp, False, False)
        if st != STATUS_OK:
            return st
        external(gear, mass, prm, force)
        grain_spins(cg_start, gear, mass, inv_dt, cg_state)
        pairs_scatter(pairs, nl_int[0], gear, rb, size, inv_mass, grain, cg_state, prm, pair_out, force)
        springs_scatter(link_ij, link_par, gear, inv_dt, link_out, force)
        grain_couples(cg_start, gear, mass, cg_state, force)
        if step == nsteps - 1:
            correct_flat(gear, force, im3, half_dt2, coef)
        else:
            correct_predict(gear, force, im3, half_dt2, coef)
    grain_orientations(cg_start, gear, mass, inv_dt, cg_state)
    return STATUS_OK


@njit(cache=True)
def advance_disks_parallel(nsteps, gear, inv_mass, inv_inertia, mass, rb, size, grain, driven, drive_ref,
                           link_ij, link_par, pairs, body_start, body_entries, nl_ref, nl_int, cell_start,
                           cell_next, cell_tmp, lane_force, force, cg_start, cg_state, cg_link_start, prm, clock,
                           coef, im3):
    """Same as advance_disks_serial over Numba's threads, in two parallel regions per step: the
    pairs' force lanes (forces_lanes_disks_parallel) and the per-body region (bodies_disks_parallel:
    the sum of the lanes, the grains' springs and couples, the corrector, and the next step's
    predictor, grain spins and pair-list check). The ring drive, the driven bodies' list check and
    the rebuild run on one thread between them. lane_force [LANES, N, 3] scratch (zeroed here
    first); cg_link_start [Gc+1] the first spring of each compound grain (the springs of grain g
    join its own bodies). Equal to advance_disks_serial to round-off (the lanes' partial sums), and
    the same on any thread count. The driven bodies must be exactly those of inverse mass 0 (the
    list check of the others is in the per-body region), none of them in a compound grain. im3
    [2, N, 3] scratch (integrate.fill_inverse_masses)."""
    dt = prm[P_DT]
    inv_dt = 1.0 / dt
    half_dt2 = 0.5 * dt * dt
    omega = prm[P_OMEGA]
    moved = 0
    fill_inverse_masses(inv_mass, inv_inertia, im3)
    if nsteps > 0:
        moved = bodies_disks_parallel(False, True, force, lane_force, gear, mass, inv_mass, inv_inertia, im3, prm,
                                      cg_start, cg_state, cg_link_start, link_ij, link_par, nl_ref, half_dt2, coef)
    for step in range(nsteps):
        clock[0] += omega * dt
        drive_walls(gear, driven, drive_ref, clock[0], omega, dt)
        if moved > 0 or driven_moved(gear, driven, nl_ref, prm):
            st = rebuild(gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int,
                         cell_start, cell_next, cell_tmp, True, False)
            if st != STATUS_OK:
                return st
        forces_lanes_disks_parallel(pairs, nl_int[0], gear, rb, inv_mass, grain, cg_state, prm, lane_force)
        moved = bodies_disks_parallel(True, step + 1 < nsteps, force, lane_force, gear, mass, inv_mass,
                                      inv_inertia, im3, prm, cg_start, cg_state, cg_link_start, link_ij, link_par,
                                      nl_ref, half_dt2, coef)
    grain_orientations(cg_start, gear, mass, inv_dt, cg_state)
    return STATUS_OK


@njit(cache=True)
def evaluate_forces_disks(gear, mass, rb, size, grain, inv_mass, link_ij, link_par, link_start,
                          link_entries, pairs, body_start, body_entries, nl_ref, nl_int, cell_start,
                          cell_next, cell_tmp, pair_out, link_out, force, cg_start, cg_state, prm):
    """Forces and torques on every body at the current state (a fresh pair list); fills ``force``
    [N, 3] and ``pair_out`` [K, 7]. Compound disks carry their grain's couple and torque 0."""
    st = rebuild(gear, rb, grain, prm, pairs, body_start, body_entries, nl_ref, nl_int, cell_start,
                 cell_next, cell_tmp, True, True)
    if st != STATUS_OK:
        return st
    inv_dt = 1.0 / prm[P_DT]
    grain_spins(cg_start, gear, mass, inv_dt, cg_state)
    pairs_rows_parallel(pairs, nl_int[0], gear, rb, size, inv_mass, grain, cg_state, prm, pair_out)
    springs_rows_parallel(link_ij, link_par, gear, inv_dt, link_out)
    external(gear, mass, prm, force)
    gather_parallel(link_start, link_entries, link_out, body_start, body_entries, pair_out, force)
    grain_couples(cg_start, gear, mass, cg_state, force)
    return STATUS_OK

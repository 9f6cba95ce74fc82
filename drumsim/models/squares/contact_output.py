"""The squares model's per-contact output (``output.contacts = true``; docs/RUNDIR.md, "Contacts"):
the force chains, computed with the model's own force kernel.

Every overlapping pair of triangle bodies of different grains (or a grain and a wall triangle) is
one contact: the body ids ``(a, b)``, ``a < b``, the force on ``b`` by ``a`` (dyn per cm of depth; on
``a`` it is the negative; paper Eq. 20: |F| = Y·Q along the normal of the crossing chord) from
:func:`contact.contact_force_xy`, the function the step's block kernel runs per pair, and the point
where it acts, the centroid of the overlap (cm, :func:`drumsim.geometry.tri_overlap_xy`). Summed over
the contacts of a body, with the torques (point − centroid) × force, they are the contact part of
the step's forces on that state.

Over the pairs whose bounding circles meet (the engine's cell-list builder, O(N)): it reads the state
and writes nothing of the simulation's, so a run with contacts on is the same run, bit for bit, as
one without.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ...geometry import tri_overlap_xy, world_vertices
from ...neighbors import build_pairs
from .contact import contact_force_xy


@njit(cache=True)
def _contacts(wv, pos, size, Y, pairs, npairs, bodies, force, point):
    """Fill bodies [cap, 2], force [cap, 2] (dyn, on b) and point [cap, 2] (cm) with the overlapping
    pairs among the ``npairs`` candidate pairs [K, 2] (a < b, in increasing order); returns their
    count (> cap: call again with more room)."""
    cap = bodies.shape[0]
    m = 0
    for k in range(npairs):
        a = pairs[k, 0]
        b = pairs[k, 1]
        fbx, fby, _, _, q, _, _ = contact_force_xy(
            wv[a, 0, 0], wv[a, 0, 1], wv[a, 1, 0], wv[a, 1, 1], wv[a, 2, 0], wv[a, 2, 1],
            wv[b, 0, 0], wv[b, 0, 1], wv[b, 1, 0], wv[b, 1, 1], wv[b, 2, 0], wv[b, 2, 1],
            pos[a, 0], pos[a, 1], pos[b, 0], pos[b, 1], Y, min(size[a], size[b]))
        if q <= 0.0:
            continue
        if m < cap:
            _, cx, cy, _, _, _ = tri_overlap_xy(
                wv[a, 0, 0], wv[a, 0, 1], wv[a, 1, 0], wv[a, 1, 1], wv[a, 2, 0], wv[a, 2, 1],
                wv[b, 0, 0], wv[b, 0, 1], wv[b, 1, 0], wv[b, 1, 1], wv[b, 2, 0], wv[b, 2, 1])
            bodies[m, 0] = a
            bodies[m, 1] = b
            force[m, 0] = fbx
            force[m, 1] = fby
            point[m, 0] = cx
            point[m, 1] = cy
        m += 1
    return m


def _candidate_pairs(pos, rb, grain):
    """The body pairs whose bounding circles meet (different grains, not two wall bodies), sorted,
    from the engine's own cell-list builder (drumsim.neighbors.build_pairs, no skin)."""
    n = len(pos)
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64), 0
    cell = 2.0 * float(rb.max()) if rb.max() > 0 else 1.0
    lo = float(pos.min()) - cell
    ncell = int(np.ceil((float(pos.max()) - lo) / cell)) + 2
    cell_start = np.zeros(ncell * ncell + 1, dtype=np.int64)
    scratch = (np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64))
    cap = max(16, 8 * n)
    while True:
        pairs = np.zeros((cap, 2), dtype=np.int64)
        count = build_pairs(pos, rb, grain, 0.0, lo, cell, ncell, cell_start, *scratch, pairs)
        if count <= cap:
            return pairs, count
        cap = count


def contacts_of_state(position, angle, vertices, radius, grain, size, Y) -> dict:
    """The contacts of a state of triangle bodies: position [N, 2] cm, angle [N] rad, vertices
    [N, 3, 2] cm (body frame), radius [N] cm (bounding), grain [N] (−1 wall), size [N] cm (of the
    body's grain or wall element), Y g/(cm·s²). Returns {"bodies" [m, 2] int64, "force" [m, 2]
    dyn, "point" [m, 2] cm}."""
    pos = np.ascontiguousarray(position, dtype=np.float64)
    ang = np.ascontiguousarray(angle, dtype=np.float64)
    verts = np.ascontiguousarray(vertices, dtype=np.float64)
    rb = np.ascontiguousarray(radius, dtype=np.float64)
    grain = np.ascontiguousarray(grain, dtype=np.int64)
    wv = np.empty((len(pos), 3, 2))
    world_vertices(pos, ang, verts, wv)
    pairs, npairs = _candidate_pairs(pos, rb, grain)
    args = (wv, pos, np.ascontiguousarray(size, dtype=np.float64), float(Y), pairs, npairs)
    cap = max(16, 4 * len(pos))
    while True:
        bodies = np.empty((cap, 2), dtype=np.int64)
        force = np.empty((cap, 2))
        point = np.empty((cap, 2))
        m = _contacts(*args, bodies, force, point)
        if m <= cap:
            return {"bodies": bodies[:m].copy(), "force": force[:m].copy(), "point": point[:m].copy()}
        cap = m


def state_contacts(sim) -> dict:
    """The contacts of a :class:`drumsim.Simulation`'s current state (its public ``state``,
    ``bodies`` and ``cfg``); see :func:`contacts_of_state`. The model's ``contacts`` capability."""
    st, b = sim.state, sim.bodies
    return contacts_of_state(st.position, st.angle, b.vertices, b.radius, b.grain, b.size,
                             sim.cfg["contact.Y"])

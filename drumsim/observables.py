"""Per-sample scalars of the state (docs/RUNDIR.md observables), one Numba pass over bodies and pairs.

Units: flows g·cm/s (areal masses, per cm of depth), energies erg, angles rad, torques dyn·cm.
The table of every quantity written to a run directory (name, H5MD unit, shape, dtype, slot) is
here: the trajectory writer and the reader use it (docs/RUNDIR.md).
"""

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .models.common.constants import SPECIES_WALL_DRIVEN


@dataclass(frozen=True)
class Field:
    """One quantity of the run directory (docs/RUNDIR.md).

    ``unit``: the H5MD unit string (H5MD 1.1 units module: space-separated symbols with signed
    integer powers, e.g. ``"cm s-1"``), None for a dimensionless count, index or ratio (H5MD:
    no ``unit`` attribute). ``shape``: per row (per sample; per body for frame fields). ``slot``:
    for observables, the first index of the value in the ``out`` array of :func:`measure` (None:
    set from the schedule, not by the kernel).
    """

    name: str
    unit: str | None
    shape: tuple
    dtype: type
    slot: int | None
    doc: str


# measured by the kernel: the slot is set from the table (None: set from the schedule)
MEASURED = -1


def _with_slots(fields):
    """The table with each MEASURED field's slot set: consecutive, in table order, a vector field
    taking one slot per component. Returns (fields, the length of measure()'s out array)."""
    out, nxt = [], 0
    for f in fields:
        if f.slot == MEASURED:
            f = Field(f.name, f.unit, f.shape, f.dtype, nxt, f.doc)
            nxt += f.shape[0] if f.shape else 1
        out.append(f)
    return tuple(out), nxt


# Per-sample observables, in the order of /observables/<name> (docs/RUNDIR.md). measure() puts them
# at their slots; values_from_out() reads them back with this table.
OBSERVABLES, OUT_SIZE = _with_slots((
    Field("omega", "s-1", (), np.float64, None, "Ω of the drum, clockwise positive"),
    Field("drum_angle", "rad", (), np.float64, None, "angle the ring has turned, clockwise positive"),
    Field("stage", None, (), np.int64, None, "-1 while settling/relaxing, 0, 1, ... measured stages"),
    Field("branch", None, (), np.int64, None, "+1 up, -1 down, 0 before the first stage"),
    Field("flow_pos", "g cm s-1", (), np.float64, MEASURED, "sum over grains of max(0, M v_x)"),
    Field("flow_neg", "g cm s-1", (), np.float64, MEASURED, "sum over grains of max(0, -M v_x)"),
    Field("theta_com", "rad", (), np.float64, MEASURED,
          "atan2(-x_com, -y_com) of the grains' centre of mass about the drum centre: positive "
          "when the bed rises on the left (a clockwise drum)"),
    Field("com", "cm", (2,), np.float64, MEASURED, "the grains' centre of mass"),
    Field("kinetic_energy", "g cm+2 s-2", (), np.float64, MEASURED, "translational + rotational, bodies not driven"),
    Field("beam_energy", "g cm+2 s-2", (), np.float64, MEASURED, "elastic energy of the beams"),
    Field("n_contacts", None, (), np.int64, MEASURED, "overlapping body pairs"),
    Field("max_overlap", None, (), np.float64, MEASURED, "largest overlap depth over the smaller grain size"),
    Field("mean_overlap", None, (), np.float64, MEASURED, "mean overlap depth over the smaller grain size"),
    Field("n_fallback", None, (), np.int64, MEASURED, "contacts that used the containment fallback"),
    Field("wall_torque", "g cm+2 s-2", (), np.float64, MEASURED,
          "torque the ring exerts on the rest about the centre, clockwise positive"),
))
SLOT = {f.name: f.slot for f in OBSERVABLES if f.slot is not None}
# measure()'s slots as module globals (Numba freezes them into the kernel)
_FLOW_POS, _FLOW_NEG, _THETA, _COM = SLOT["flow_pos"], SLOT["flow_neg"], SLOT["theta_com"], SLOT["com"]
_KE, _BEAM, _NC, _DMAX = SLOT["kinetic_energy"], SLOT["beam_energy"], SLOT["n_contacts"], SLOT["max_overlap"]
_DMEAN, _NFB, _TORQUE = SLOT["mean_overlap"], SLOT["n_fallback"], SLOT["wall_torque"]

# Per-frame, per-body fields /particles/bodies/<name>/value [T, N, *shape].
FRAME_FIELDS = (
    Field("position", "cm", (2,), np.float64, None, "centroid of the body"),
    Field("angle", "rad", (), np.float64, None, "orientation, counter-clockwise positive"),
    Field("velocity", "cm s-1", (2,), np.float64, None, "velocity of the centroid"),
    Field("angular_velocity", "rad s-1", (), np.float64, None, "counter-clockwise positive"),
)

# Static per-body fields /particles/bodies/<name> [N, *shape] (2D model: per cm of drum depth).
BODY_FIELDS = (
    Field("mass", "g", (), np.float64, None, "areal mass: g per cm of drum depth (2D model)"),
    Field("inertia", "g cm+2", (), np.float64, None,
          "areal moment of inertia about the body's centroid, per cm of depth"),
    Field("grain", None, (), np.int64, None, "grain index of the body, -1 for wall bodies"),
    Field("species", None, (), np.int64, None,
          "0 grain triangle, 1 grain disk, 2 free wall body, 3 driven wall body (models/common/constants.py, SPECIES_*)"),
    Field("shape/vertices", "cm", (3, 2), np.float64, None,
          "body-frame triangle vertices about the centroid (zeros for disks)"),
    Field("shape/radius", "cm", (), np.float64, None,
          "disk radius; for triangles the bounding radius about the centroid"),
)

BY_NAME = {f.name: f for f in OBSERVABLES + FRAME_FIELDS + BODY_FIELDS}

# the unit spellings drumsim wrote before it used the H5MD grammar: readers accept them
LEGACY_UNITS = {"1/s": "s-1", "cm/s": "cm s-1", "rad/s": "rad s-1", "g*cm/s": "g cm s-1",
                "dyn*cm": "g cm+2 s-2", "dyn cm": "g cm+2 s-2", "erg": "g cm+2 s-2", "g*cm^2": "g cm+2",
                "g cm2": "g cm+2", "1": None}

NAMES = tuple(f.name for f in OBSERVABLES)
UNITS = {f.name: f.unit for f in OBSERVABLES}
SHAPES = {f.name: f.shape for f in OBSERVABLES}
DTYPES = {f.name: f.dtype for f in OBSERVABLES}


def values_from_out(out, omega, drum_angle, stage, branch) -> dict:
    """The observables dict (name -> value, CGS as in :data:`OBSERVABLES`) from :func:`measure`'s
    ``out`` [OUT_SIZE] and the schedule's Ω (1/s), ring angle (rad), stage and branch."""
    vals = {"omega": float(omega), "drum_angle": float(drum_angle), "stage": int(stage),
            "branch": int(branch)}
    for f in OBSERVABLES:
        if f.slot is None:
            continue
        if f.shape:
            vals[f.name] = np.array(out[f.slot:f.slot + f.shape[0]], dtype=f.dtype)
        elif f.dtype is np.int64:
            vals[f.name] = int(out[f.slot])
        else:
            vals[f.name] = float(out[f.slot])
    return vals


@njit(cache=True)
def measure(gear, mass, inertia, grain, species, n_grains, force, pair_out, npairs, link_out, dt, out):
    """Fill ``out`` [OUT_SIZE] with the measured observables at their slots (the OBSERVABLES table:
    flow_pos, flow_neg, theta_com, com, kinetic_energy, beam_energy, n_contacts, max_overlap,
    mean_overlap, n_fallback, wall_torque), and return the
    largest distance of a grain body from the drum centre (cm; for the escape check).

    The ring's torque is the negative of the torque that the rest exerts on the driven bodies about
    the centre, reported clockwise positive like Ω.
    """
    inv_dt = 1.0 / dt
    gm = np.zeros(n_grains)
    gp = np.zeros(n_grains)
    mx = 0.0
    my = 0.0
    mt = 0.0
    ke = 0.0
    tq = 0.0
    rmax = 0.0
    for i in range(gear.shape[1]):
        vx = gear[1, i, 0] * inv_dt
        vy = gear[1, i, 1] * inv_dt
        w = gear[1, i, 2] * inv_dt
        if species[i] == SPECIES_WALL_DRIVEN:
            x = gear[0, i, 0]
            y = gear[0, i, 1]
            tq += x * force[i, 1] - y * force[i, 0] + force[i, 2]
            continue
        ke += 0.5 * mass[i] * (vx * vx + vy * vy) + 0.5 * inertia[i] * w * w
        g = grain[i]
        if g >= 0:
            gm[g] += mass[i]
            gp[g] += mass[i] * vx
            mx += mass[i] * gear[0, i, 0]
            my += mass[i] * gear[0, i, 1]
            mt += mass[i]
            r = math.sqrt(gear[0, i, 0] ** 2 + gear[0, i, 1] ** 2)
            if r > rmax:
                rmax = r
    fpos = 0.0
    fneg = 0.0
    for g in range(n_grains):
        if gp[g] > 0.0:
            fpos += gp[g]
        else:
            fneg -= gp[g]
    cx = mx / mt
    cy = my / mt
    beam = 0.0
    for l in range(link_out.shape[0]):  # link_out columns: fax, fay, ta, tb, energy (common/constants.py)
        beam += link_out[l, 4]
    nc = 0
    dmax = 0.0
    dsum = 0.0
    nfb = 0.0
    # pair_out columns: fbx, fby, ta, tb, Q, depth ratio, fallback (common/constants.py)
    for k in range(npairs):
        if pair_out[k, 4] > 0.0:
            nc += 1
            d = pair_out[k, 5]
            dsum += d
            if d > dmax:
                dmax = d
            nfb += pair_out[k, 6]
    out[_FLOW_POS] = fpos
    out[_FLOW_NEG] = fneg
    out[_THETA] = math.atan2(-cx, -cy)   # positive for a clockwise drum: the bed rises on the left
    out[_COM] = cx
    out[_COM + 1] = cy
    out[_KE] = ke
    out[_BEAM] = beam
    out[_NC] = nc
    out[_DMAX] = dmax
    out[_DMEAN] = dsum / nc if nc > 0 else 0.0
    out[_NFB] = nfb
    out[_TORQUE] = tq
    return rmax

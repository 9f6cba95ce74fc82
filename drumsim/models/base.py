"""What the grain models share: the ``Model`` record, the ``Scenario``, the fill rule and the
shelves of the placement, and the ``Stepper`` base (the Gear state, the neighbour and force buffers,
the ring drive, checkpoints). CGS units: cm, s, g (areal), dyn, dyn·cm, erg.

A model's ``step.Stepper`` subclasses ``Stepper`` and supplies two methods, ``_advance_kernel`` and
``_evaluate_kernel``, that call its Numba drivers; everything else here is model-independent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, NamedTuple

import numba
import numpy as np

from ..errors import InputError
from ..integrate import corrector_coefficients
from ..neighbors import build_body_index, build_pairs
from . import MAX_GRAINS
from .common import constants as K
from .common.drive import drive_body
from .common.health import grain_scan

PAIRS_PER_BODY = 48
MAX_CELLS = 10 ** 8   # cells of the neighbour grid (0.8 GB of int64 at most)


@dataclass(frozen=True)
class Model:
    """One grain model, as the registry (drumsim/models/__init__.py) hands it out: how to build and
    advance it, and what it declares it has (the capabilities every layer above reads, so that no
    module outside models/ tests a model's name).

    build(cfg, rng) -> Scenario; stepper: the Stepper subclass, ``stepper(cfg, sc, threads, parallel)``;
    stability_parts(cfg, sc) -> {part: (ω 1/s, largest stable δt s)}; wall_elements(cfg) -> int, the
    model's ``drum.wall_elements`` for "auto"; wall_geometry(cfg) checks the wall (overlaps, gaps
    that let grains through) and raises InputError naming ``drum.wall_elements``;
    self_weight_strain(cfg, sc) -> dict or None (the bed's estimated link compression, where the
    model has links that carry it); density_parts: stability parts that a heavier grain relieves.

    Capabilities: ``bodies_per_grain`` (bodies of one grain: 4 triangles, 1 disk, 5 disks);
    ``wall`` (what the ring is made of, in words); ``contacts``: the per-contact output
    ``contacts(sim) -> {"bodies", "force", "point"}`` computed with the model's own force kernel
    (drumsim/io/contacts.py writes it), None where the model has none (``output.contacts`` is
    then refused); ``contact_laws``: the values of ``contact.law`` it has (its own law, the
    paper's, is "paper"); ``description``: one line for people; ``compile_seconds``: about how
    long a cold compile of its kernels takes (the compile announcement's estimate, drumsim/jitwatch.py).
    """

    name: str
    build: Callable
    stepper: type
    stability_parts: Callable
    wall_elements: Callable
    wall_geometry: Callable
    self_weight_strain: Callable = lambda cfg, sc: None
    density_parts: frozenset = frozenset()
    bodies_per_grain: int = 1
    wall: str = ""
    contacts: Callable | None = None
    contact_laws: tuple = ("paper",)
    description: str = ""
    compile_seconds: int = 60


@dataclass
class Scenario:
    """Static description of the system. Arrays are contiguous float64/int64."""

    mass: np.ndarray          # [N] g
    inertia: np.ndarray       # [N] g·cm²
    grain: np.ndarray         # [N] int64, −1 for wall bodies
    species: np.ndarray       # [N] int64 (common.constants.SPECIES_*)
    vertices: np.ndarray      # [N, 3, 2] cm, body frame about the centroid
    radius: np.ndarray        # [N] cm: disk radius, or bounding radius of a triangle
    size: np.ndarray          # [N] cm: size of the grain (or wall element) the body belongs to
    position: np.ndarray      # [N, 3] initial (x, y, φ), cm and rad
    link_ij: np.ndarray       # [L, 2] int64
    link_par: np.ndarray      # [L, 9]
    driven: np.ndarray        # [D] int64
    drive_ref: np.ndarray     # [D, 3] (x, y, φ) of driven bodies at ring phase 0
    n_grains: int
    drum_radius: float
    grain_sizes: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def n_bodies(self) -> int:
        return len(self.mass)


# ------------------------------------------------------------------------------------------------
# placement: the fill rule and the shelves
# ------------------------------------------------------------------------------------------------


def n_grains_for_fill(cfg, r_bed: float) -> int:
    """Grains whose settled bed covers ``fill`` of the drum area: fill·πR²·packing / E[P²]."""
    a, b = cfg["grains.size_min"], cfg["grains.size_max"]
    mean_area = (b ** 3 - a ** 3) / (3.0 * (b - a)) if b > a else a * a
    n = int(round(cfg["grains.fill"] * math.pi * r_bed ** 2 * cfg["grains.packing"] / mean_area))
    if n > MAX_GRAINS:
        raise InputError(f"config key 'grains.fill' = {cfg['grains.fill']:g} in drum.diameter = "
                         f"{cfg['drum.diameter']:g} cm gives {n:.3g} grains; at most {MAX_GRAINS:,}")
    return n


def shelf_positions(sizes, r_clear, rng, gap, tilt, key="grains.fill"):
    """Grain centres [n, 2] and angles [n] in rows from the bottom of a circle of radius r_clear.

    Rows are size_max + gap high; grains go left to right in the given order, each kept inside the
    chord of its row with room for its tilt. Raises InputError when they do not fit.
    """
    n = len(sizes)
    pos = np.zeros((n, 2))
    ang = rng.uniform(-tilt, tilt, n)
    row_h = sizes.max() * (1.0 + tilt) + gap
    k = 0
    y0 = -r_clear + gap
    while k < n:
        if y0 + row_h > r_clear:
            raise InputError(f"config key '{key}': {n} grains cannot be placed in the drum "
                             f"(placed {k}); lower {key}")
        yext = max(abs(y0), abs(y0 + row_h))
        if yext >= r_clear:
            y0 += row_h
            continue
        xmax = math.sqrt(r_clear ** 2 - yext ** 2)
        x = -xmax + gap
        placed_in_row = 0
        while k < n:
            p = sizes[k] * (1.0 + tilt)
            if x + p + gap > xmax:
                break
            pos[k] = (x + p / 2.0, y0 + row_h / 2.0)
            x += p + gap
            k += 1
            placed_in_row += 1
        y0 += row_h
    return pos, ang


# ------------------------------------------------------------------------------------------------
# the Stepper
# ------------------------------------------------------------------------------------------------


class NeighbourBuffers:
    """Pair list, CSR index and scratch for one force evaluator."""

    def __init__(self, n, cap):
        self.pairs = np.zeros((cap, 2), dtype=np.int64)
        self.body_start = np.zeros(n + 1, dtype=np.int64)
        self.body_entries = np.zeros(2 * cap, dtype=np.int64)
        self.nl_ref = np.full((n, 2), np.inf)
        self.nl_int = np.zeros(4, dtype=np.int64)
        self.cell_next = np.zeros(n, dtype=np.int64)
        self.cell_tmp = np.zeros(n, dtype=np.int64)
        self.pair_out = np.zeros((cap, K.PAIR_OUT_COLS))


class Evaluation(NamedTuple):
    """The forces at one state, in the evaluator's own buffers (valid until the next evaluation)."""

    force: np.ndarray      # [N, 3] force (dyn) and torque (dyn·cm) per body, gravity included
    pair_out: np.ndarray   # [K, 7] per listed pair (common/constants.py, PAIR_OUT_COLS)
    n_pairs: int           # listed pairs
    link_out: np.ndarray   # [L, 5] per link: force on A, torques, elastic energy (erg)


class Stepper:
    """The Gear state of one scenario and the kernels that advance it: the only part of a model that
    ``Simulation`` calls (``advance``, ``evaluate``, ``start``, ``max_grain_speed``, and the
    checkpoint's ``checkpoint_arrays``, ``validate_checkpoint_arrays``, ``restore``).

    Two evaluators, each with its own pair list and force buffers: the run's (``nb``, ``force_buf``,
    ``link_out``) and the API's (``nb_api`` and ``api``), so that ``evaluate`` never perturbs the run.
    ``min_slots``: scratch slots the model's parallel step needs whatever the thread count.
    The attributes are the kernels' arrays (the model's engine.py lists them); tests read them white-box.
    """

    min_slots = 1

    def __init__(self, cfg, sc, threads: int = 1, parallel: bool = False):
        n = sc.n_bodies
        self.n = n
        self.dt = cfg["time.dt"]
        self.threads = int(threads)
        self.parallel = bool(parallel)
        self.mass = np.ascontiguousarray(sc.mass)
        free = sc.species != K.SPECIES_WALL_DRIVEN
        self.inv_mass = np.where(free, 1.0 / sc.mass, 0.0)
        # inertia 0: no spin of its own (the disks of a compound grain turn with the grain)
        self.inv_inertia = np.divide(1.0, sc.inertia, out=np.zeros(n), where=free & (sc.inertia > 0))
        self.verts = np.ascontiguousarray(sc.vertices)
        self.rb = np.ascontiguousarray(sc.radius)
        self.size = np.ascontiguousarray(sc.size)
        self.grain = np.ascontiguousarray(sc.grain)
        self.species = np.ascontiguousarray(sc.species)
        self.link_ij = np.ascontiguousarray(sc.link_ij)
        self.link_par = np.ascontiguousarray(sc.link_par)
        self.link_start, self.link_entries = _link_index(self.link_ij, n)
        self.driven = sc.driven
        self.drive_ref = sc.drive_ref

        R = sc.drum_radius
        skin = cfg["run.skin"] * cfg["grains.size_min"]
        cell = 2.0 * float(self.rb.max()) + skin
        lo = -R - cell
        ncell = int(math.ceil(2.0 * (R + cell) / cell)) + 1
        if ncell * ncell > MAX_CELLS:
            raise InputError(f"config key 'drum.diameter' = {cfg['drum.diameter']:g} cm: the cell list would "
                             f"have {ncell * ncell:.3g} cells of {cell:.3g} cm; at most {MAX_CELLS:.0e} "
                             f"(a drum of at most ~{math.sqrt(MAX_CELLS) * cell:.0f} cm for these grains)")
        self.prm = K.empty_prm()
        self.prm[K.P_DT] = self.dt
        self.prm[K.P_Y] = cfg["contact.Y"]
        self.prm[K.P_GX] = 0.0
        self.prm[K.P_GY] = -cfg["drum.gravity"]
        self.prm[K.P_SKIN] = skin
        self.prm[K.P_LO] = lo
        self.prm[K.P_CELL] = cell
        self.prm[K.P_C0] = cfg["time.gear_c0"]
        self.prm[K.P_DISK_Y] = cfg["disks.Y"]
        self.prm[K.P_DISK_GN] = cfg["disks.gamma_n"]
        self.prm[K.P_DISK_GS] = cfg["disks.gamma_s"]
        self.prm[K.P_DISK_MU] = cfg["disks.mu"]
        self.coef = corrector_coefficients(cfg["time.gear_c0"])
        # per-coordinate inverse masses for the serial steps' flat corrector (integrate.fill_inverse_masses)
        self.im3 = np.zeros((2, self.n, 3))
        cap = PAIRS_PER_BODY * n
        # scratch slots: one per possible thread, and at least the model's min_slots
        self.slots = max(numba.config.NUMBA_NUM_THREADS, self.min_slots)
        self.nb = NeighbourBuffers(n, cap)
        self.nb_api = NeighbourBuffers(n, cap)
        for b in (self.nb, self.nb_api):
            b.nl_int[1] = ncell
        self.cell_start = np.zeros(ncell * ncell + 1, dtype=np.int64)
        self.link_out = np.zeros((len(self.link_ij), K.LINK_OUT_COLS))
        self.force_buf = np.zeros((n, 3))
        # the API's and the observables' own force buffers: evaluating them never touches the run's
        self.api_force = np.zeros((n, 3))
        self.api_link_out = np.zeros((len(self.link_ij), K.LINK_OUT_COLS))
        self.clock = np.zeros(2)
        self.gear = np.zeros((6, n, 3))
        self.gear[0] = sc.position

    # ---------------------------------------------------------------- what a model supplies
    def _advance_kernel(self, nsteps: int) -> int:
        """Run nsteps steps with the model's serial or parallel driver on the run's buffers;
        returns the driver's status (common.constants.STATUS_*)."""
        raise NotImplementedError

    def _evaluate_kernel(self, force_build: bool) -> int:
        """All forces at the current state into the API's buffers (nb_api, api_force, api_link_out);
        returns the kernel's status."""
        raise NotImplementedError

    # ---------------------------------------------------------------- the interface
    def advance(self, nsteps: int, omega: float, drag: float) -> None:
        """nsteps steps at ring speed ``omega`` (1/s, clockwise) with settling drag ``drag``
        (× m·v/δt, 0 when off). Raises FloatingPointError when the pair list overflows."""
        self.prm[K.P_OMEGA] = omega
        self.prm[K.P_DRAG] = drag
        if self.parallel:
            numba.set_num_threads(self.threads)
        if self._advance_kernel(nsteps) != K.STATUS_OK:
            b = self.nb
            raise FloatingPointError(f"pair list overflow ({b.nl_int[3]} pairs for capacity "
                                     f"{len(b.pairs)}): overlaps have blown up")

    def evaluate(self, force_build: bool) -> Evaluation:
        """The forces at the current state in the API's buffers, with a fresh pair list when
        ``force_build`` (else the API's list is reused while it is valid)."""
        b = self.nb_api
        if force_build:
            b.nl_ref[:] = np.inf
        # the evaluation's row kernels are parallel builds: on a one-thread run they must not wake
        # Numba's other threads, which would then spin on the second core after every sample
        caller_threads = numba.get_num_threads()
        numba.set_num_threads(self.threads)
        try:
            st = self._evaluate_kernel(force_build)
        finally:
            numba.set_num_threads(caller_threads)
        if st != K.STATUS_OK:
            raise FloatingPointError("pair list overflow: overlaps have blown up")
        return Evaluation(self.api_force, b.pair_out, int(b.nl_int[0]), self.api_link_out)

    def start(self, omega: float) -> None:
        """Start the Gear history at the current positions and velocities: r2 from the forces,
        r3..r5 = 0 (docs/MODEL.md §6); driven wall bodies on the ring at its phase and ``omega``."""
        f = self.evaluate(force_build=True).force.copy()
        half = 0.5 * self.dt * self.dt
        self.gear[2:] = 0.0
        self.gear[2, :, 0] = half * f[:, 0] * self.inv_mass
        self.gear[2, :, 1] = half * f[:, 1] * self.inv_mass
        self.gear[2, :, 2] = half * f[:, 2] * self.inv_inertia
        drive_ring(self.gear, self.driven, self.drive_ref, self.clock[0], omega, self.dt)
        self.nb.nl_ref[:] = np.inf   # force a fresh list at the first step

    def max_grain_speed(self) -> float:
        """Largest speed of a grain's centre of mass (cm/s) at the current state."""
        return grain_scan(self.gear, self.grain, self.mass)[2] / self.dt

    # ---------------------------------------------------------------- checkpoints
    def checkpoint_expect(self) -> dict:
        """The shapes of ``checkpoint_arrays`` (entries may be ``range``s of allowed lengths)."""
        return {k: np.shape(v) for k, v in self.checkpoint_arrays().items()}

    def checkpoint_units(self) -> dict:
        """The unit (CGS) of each array of ``checkpoint_arrays``."""
        return {"gear": "cm, rad (scaled derivatives dt^k/k! d^k/dt^k)", "clock": "rad", "nl_ref": "cm",
                "nl_int": "1"}

    def checkpoint_arrays(self) -> dict:
        """The arrays a checkpoint stores: Gear stack, ring clock, the pair list's build positions
        and counters (the list itself is rebuilt from them on restore)."""
        return {"gear": self.gear, "clock": self.clock, "nl_ref": self.nb.nl_ref, "nl_int": self.nb.nl_int}

    def validate_checkpoint_arrays(self, arrays: dict, where: str) -> None:
        """Check a checkpoint's arrays against this stepper before any kernel sees them: raises
        InputError naming the array, its value and what is allowed."""
        n = self.n
        expect = {"gear": ((6, n, 3), np.float64), "clock": ((2,), np.float64),
                  "nl_ref": ((n, 2), np.float64), "nl_int": ((4,), np.int64)}
        for name, (shape, dtype) in expect.items():
            if name not in arrays:
                raise InputError(f"{where}: array '{name}' is missing")
            a = arrays[name]
            if a.shape != shape or a.dtype != dtype:
                raise InputError(f"{where}: array '{name}' has shape {a.shape} and dtype {a.dtype}; "
                                 f"this run needs {shape} {np.dtype(dtype)}")
        for name in ("gear", "clock"):
            if not np.all(np.isfinite(arrays[name])):
                raise InputError(f"{where}: array '{name}' holds NaN or infinity")
        ref = arrays["nl_ref"]
        if not (np.all(np.isfinite(ref)) or np.all(np.isposinf(ref))):
            raise InputError(f"{where}: array 'nl_ref' must be all finite (cm) or all +inf (no list yet)")
        count, ncell, builds, over = (int(v) for v in arrays["nl_int"])
        if ncell != int(self.nb.nl_int[1]):
            raise InputError(f"{where}: nl_int[1] (cells per side) = {ncell}; this run has {int(self.nb.nl_int[1])}")
        if not 0 <= count <= len(self.nb.pairs):
            raise InputError(f"{where}: nl_int[0] (listed pairs) = {count}; allowed 0 … {len(self.nb.pairs)}")
        if builds < 0 or over < 0:
            raise InputError(f"{where}: nl_int[2:4] = {builds}, {over}; must be >= 0")

    def restore(self, arrays: dict) -> None:
        """Restore the arrays of ``checkpoint_arrays``: the pair list is rebuilt from the stored build
        positions, hence identical to the one the stopped run had."""
        if arrays["gear"].shape != self.gear.shape:
            raise InputError("checkpoint does not match the configuration (body count differs)")
        self.gear[:] = arrays["gear"]
        self.clock[:] = arrays["clock"]
        b = self.nb
        b.nl_ref[:] = arrays["nl_ref"]
        b.nl_int[:] = arrays["nl_int"]
        if np.all(np.isfinite(b.nl_ref)):
            count = build_pairs(b.nl_ref, self.rb, self.grain, self.prm[K.P_SKIN], self.prm[K.P_LO],
                                self.prm[K.P_CELL], b.nl_int[1], self.cell_start, b.cell_next,
                                b.cell_tmp, b.pairs)
            if count != b.nl_int[0]:
                raise InputError("checkpoint pair list does not rebuild identically")
            build_body_index(b.pairs, count, self.n, b.body_start, b.body_entries)


def drive_ring(gear, driven, drive_ref, phase, omega, dt) -> None:
    """Put the driven wall bodies on the ring at phase ``phase`` (rad, clockwise) turning at
    ``omega`` (1/s): the ring drive of every model (common.drive.drive_body, also called per step)."""
    for d in range(len(driven)):
        drive_body(gear, driven[d], drive_ref[d], phase, omega, dt)


def _link_index(link_ij, n):
    """CSR from bodies to links: 2·l for "body is A of link l", 2·l + 1 for B."""
    start = np.zeros(n + 1, dtype=np.int64)
    for a, b in link_ij:
        start[a + 1] += 1
        start[b + 1] += 1
    start = np.cumsum(start)
    fill = start[:-1].copy()
    entries = np.zeros(2 * len(link_ij), dtype=np.int64)
    for l, (a, b) in enumerate(link_ij):
        entries[fill[a]] = 2 * l
        fill[a] += 1
        entries[fill[b]] = 2 * l + 1
        fill[b] += 1
    return start.astype(np.int64), entries

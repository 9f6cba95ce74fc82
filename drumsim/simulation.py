"""``Simulation``: the engine behind the CLI, for notebooks, tests and benchmarks (DESIGN §6).

    sim = drumsim.Simulation.from_config("configs/paper.toml", overrides={"grains.fill": 0.3})
    sim.bodies.mass, sim.state.position, sim.forces(), sim.run(steps=1000), sim.time, sim.step

It owns the state and the kernels' buffers and advances in whole steps along the Ω schedule. It writes
no file: run directories are the runner's job (runner.py). CGS units.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numba
import numpy as np

from . import engine as E
from .config import Config, load_config
from .errors import BlowUp, InputError
from .forces.beams import LINK_OUT_ROWS, LINK_X_ROWS, link_param_blocks
from .forces.contacts import OUT_ROWS, SOA_CHUNK, SOA_STRIDE, X_ROWS
from .integrate import corrector_coefficients
from .observables import measure
from .scenario import build
from .schedule import build_schedule, segment_at, total_steps
from .stability import BED_STRAIN_KEYS, BED_STRAIN_WARN, GRAVITY, checked_stability_report, self_weight_strain

PAIRS_PER_BODY = 48
SETTLE_DRAG = 200.0   # 1/s: terminal speed g/c = 5 cm/s while the placed rows settle
SETTLE_CHECK = 0.01   # s: how often settling asks whether the bed is at rest
SETTLE_MIN = 0.05     # s: the shortest settling (the placed rows start at rest, in the air)
MAX_CELLS = 10 ** 8   # cells of the neighbour grid (0.8 GB of int64 at most)
HEALTH_EVERY = 0.01   # s: how often Simulation.run() checks the state for a blow-up
SPEED_LIMIT_FACTOR = 10.0   # × the fastest flow the drum can drive: faster is a blow-up


class _NeighbourBuffers:
    """Pair list, CSR index and scratch for one force evaluator."""

    def __init__(self, n, cap, slots):
        self.pairs = np.zeros((cap, 2), dtype=np.int64)
        self.body_start = np.zeros(n + 1, dtype=np.int64)
        self.body_entries = np.zeros(2 * cap, dtype=np.int64)
        self.nl_ref = np.full((n, 2), np.inf)
        self.nl_int = np.zeros(4, dtype=np.int64)
        self.cell_next = np.zeros(n, dtype=np.int64)
        self.cell_tmp = np.zeros(n, dtype=np.int64)
        self.pair_out = np.zeros((cap, 7))
        # structure-of-arrays pair blocks, one slot per possible thread (engine.pairs_*)
        self.cand = np.zeros((slots, SOA_CHUNK), dtype=np.int64)
        self.pX = np.zeros((slots, X_ROWS * SOA_STRIDE))
        self.pR = np.zeros((slots, OUT_ROWS * SOA_STRIDE))


class Simulation:
    """A drum, its grains and wall, and their Gear state; the engine of ``drumsim run`` without
    files (CGS units: cm, s, g per cm of depth, dyn, erg).

    Make one with :meth:`from_config` (a TOML scenario and ``--set``-style overrides) or
    :meth:`from_run` (the last checkpoint of a run directory), then::

        sim.run(steps=1000)          # or sim.run(until=2.5): to the simulated time 2.5 s
        sim.time, sim.step, sim.omega, sim.drum_angle
        sim.state.position           # [N, 2] cm (a copy)
        force, torque = sim.forces() # [N, 2] dyn, [N] dyn·cm
        values, rmax = sim.measure() # the observables of the trajectory (docs/ARCHITECTURE.md)

    Bodies (``sim.bodies``): mass [N] g, inertia [N] g·cm², grain [N] (−1 wall), species [N],
    vertices [N, 3, 2] cm, radius [N] cm. State (``sim.state``): position [N, 2] cm, angle [N] rad,
    velocity [N, 2] cm/s, angular_velocity [N] rad/s (copies).

    The Ω schedule (``sim.schedule``: settle, relax, then the stages) ends after
    ``sim.total_steps`` steps. ``run`` may go past that end: Ω then holds the last stage's value
    (the drum keeps turning, samples say the last stage), as a longer last stage would. The
    runner (``drumsim run``) stops at the end.
    """

    def __init__(self, cfg: Config, threads: int | None = None, check_stability: bool = True,
                 parallel: bool | None = None):
        """Build the scenario of a validated ``cfg`` (placed grains at rest, step 0). ``threads``:
        Numba threads (None: ``run.threads``); ``parallel``: force the parallel (True) or the
        one-thread (False) kernels, whose force sums differ in round-off; ``check_stability``:
        refuse (InputError) a time step beyond the stability limit or a bed that would be
        squashed (``run.max_bed_strain``)."""
        self.cfg = cfg
        self.rng = np.random.default_rng(cfg["seed"])
        self.scenario = sc = build(cfg, self.rng)
        self.dt = cfg["time.dt"]
        # settling ends when the bed is at rest: the step it ended at (None: not yet, or fixed)
        self.settle_steps = None
        self.schedule = build_schedule(cfg)
        self.stability = checked_stability_report(cfg, sc)
        if check_stability and not self.stability["stable"]:
            raise InputError(self.stability["message"])
        self.bed_strain = self_weight_strain(cfg, sc)
        self.warnings = []
        if check_stability and self.bed_strain is not None:
            est = self.bed_strain["strain"]
            if est > cfg["run.max_bed_strain"]:
                raise InputError(self.bed_strain["message"] + f", more than run.max_bed_strain = "
                                 f"{cfg['run.max_bed_strain']:g}: " + BED_STRAIN_KEYS)
            if est > BED_STRAIN_WARN:
                self.warnings.append(self.bed_strain["message"] + f", more than {BED_STRAIN_WARN:g}: the "
                                     f"grains will be visibly squashed; " + BED_STRAIN_KEYS)
        n = sc.n_bodies
        self.n = n
        nthreads = threads if threads else (cfg["run.threads"] or numba.config.NUMBA_NUM_THREADS)
        nthreads = max(1, min(int(nthreads), numba.config.NUMBA_NUM_THREADS))
        self.threads = nthreads
        # one thread: scatter-add kernels; several: per-item rows + gather (equal to round-off)
        self.parallel = (nthreads > 1) if parallel is None else bool(parallel)

        self.mass = np.ascontiguousarray(sc.mass)
        free = sc.species != E.SPECIES_WALL_DRIVEN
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
        # the links' parameters as static structure-of-arrays blocks, and the blocks' scratch
        # (one slot per possible thread, like the pair blocks)
        self.link_blk = link_param_blocks(self.link_par)
        slots = numba.config.NUMBA_NUM_THREADS
        self.lX = np.zeros((slots, LINK_X_ROWS * SOA_STRIDE))
        self.lR = np.zeros((slots, LINK_OUT_ROWS * SOA_STRIDE))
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
        self.prm = E.empty_prm()
        self.prm[E.P_DT] = self.dt
        self.prm[E.P_Y] = cfg["contact.Y"]
        self.prm[E.P_GX] = 0.0
        self.prm[E.P_GY] = -GRAVITY
        self.prm[E.P_SKIN] = skin
        self.prm[E.P_LO] = lo
        self.prm[E.P_CELL] = cell
        self.prm[E.P_C0] = cfg["time.gear_c0"]
        self.prm[E.P_DISK_Y] = cfg["disks.Y"]
        self.prm[E.P_DISK_GN] = cfg["disks.gamma_n"]
        self.prm[E.P_DISK_GS] = cfg["disks.gamma_s"]
        self.prm[E.P_DISK_MU] = cfg["disks.mu"]
        self.coef = corrector_coefficients(cfg["time.gear_c0"])
        cap = PAIRS_PER_BODY * n
        self.nb = _NeighbourBuffers(n, cap, slots)
        self.nb_api = _NeighbourBuffers(n, cap, slots)
        for b in (self.nb, self.nb_api):
            b.nl_int[1] = ncell
        self.cell_start = np.zeros(ncell * ncell + 1, dtype=np.int64)
        self.wv = np.zeros((n, 3, 2))
        self.link_out = np.zeros((len(self.link_ij), 5))
        self.force_buf = np.zeros((n, 3))
        self.box = np.zeros((n, 6))
        self.trig = np.zeros((2, n))
        # the API's and the observables' own force buffers: evaluating them never touches the run's
        self._api = (np.zeros((n, 3)), np.zeros((len(self.link_ij), 5)), np.zeros((n, 3, 2)),
                     np.zeros((n, 6)))
        self.clock = np.zeros(2)
        self.step = 0
        self.gear = np.zeros((6, n, 3))
        self.gear[0] = sc.position
        # comparison models (grains.shape disks | compound) step with engine_disks' drivers
        self.disk_arrays = None
        if cfg["grains.shape"] != "squares":
            from . import engine_disks
            self.disk_arrays = engine_disks.DiskArrays(cfg, sc)
        self._start_gear()

    # ---------------------------------------------------------------- construction helpers
    @classmethod
    def from_config(cls, path=None, overrides: dict | None = None, threads: int | None = None,
                    check_stability: bool = True, parallel: bool | None = None) -> "Simulation":
        """A Simulation of a TOML scenario (None: the built-in demo) with ``--set``-style overrides
        {dotted key: value}; ``time.dt = "auto"`` is resolved to a number."""
        return cls(load_config(path, overrides), threads=threads, check_stability=check_stability,
                   parallel=parallel)

    @classmethod
    def from_run(cls, run_dir, threads: int | None = None) -> "Simulation":
        """The state of a run directory's last checkpoint (``RUN/checkpoint.h5``, with its
        config.toml), to inspect it or to go on in a notebook: ``sim.run(...)`` continues exactly as
        ``drumsim run --resume`` would, and writes nothing into the run. The checkpoint is validated
        first, as a ``--resume`` validates it (InputError, one line); the thread path the run used
        is kept. A finished run's checkpoint is at the end of its schedule: running on holds Ω at
        the last stage's value (see :meth:`run`)."""
        from pathlib import Path

        from .io.checkpoint import read_checkpoint
        from .runner import CHECKPOINT, read_run_config

        run_dir = Path(run_dir)
        cfg = read_run_config(run_dir)
        arrays, attrs = read_checkpoint(run_dir / CHECKPOINT)
        parallel = attrs.get("parallel")
        if not isinstance(parallel, bool):
            raise InputError(f"{run_dir / CHECKPOINT}: attribute 'parallel' = {parallel!r}; allowed true or false")
        sim = cls(cfg, threads=threads, parallel=parallel)
        sim.validate_checkpoint(arrays, attrs, where=str(run_dir / CHECKPOINT))
        sim.restore(arrays, int(attrs["step"]), int(attrs.get("settle_steps", -1)))
        return sim

    def start_from(self, gear, clock, full_gear: bool, dt_source: float) -> None:
        """Start this fresh simulation (step 0) from another run's state of the same bodies
        (``drumsim run CONFIG --from RUN[:TIME]``, docs/RUNS.md), skipping settling: the schedule
        begins with relaxing at the first stage's Ω (``schedule.relax_time``; 0 starts at the
        first stage). Everything but the bodies' state comes from this simulation's config.

        ``gear`` [6, N, 3]: the source's Gear stack (cm, rad; scaled derivatives dt^k/k! d^k/dt^k
        at ``dt_source`` s). ``full_gear``: take every row (rescaled by (dt/dt_source)^k when the
        steps differ, bit for bit when they do not); else only rows 0 and 1 (positions, velocities,
        e.g. from a trajectory frame) and the higher rows start from the forces. ``clock`` [2]: the
        ring's phase (rad), so that the wall stands where it stood; the driven wall bodies then turn
        at this schedule's first Ω. The caller checks that the bodies are the same ones
        (drumsim.source.check_bodies)."""
        gear = np.asarray(gear, dtype=np.float64)
        if self.step != 0:
            raise RuntimeError("start_from() needs a fresh simulation (step 0)")
        if gear.shape != self.gear.shape or np.shape(clock) != self.clock.shape:
            raise InputError(f"the source state has gear {gear.shape} and clock {np.shape(clock)}; this "
                             f"configuration needs {self.gear.shape} and {self.clock.shape}")
        self.end_settling(0)
        self.clock[:] = clock
        rows = 6 if full_gear else 2
        self.gear[:rows] = gear[:rows]
        if dt_source != self.dt:
            ratio = self.dt / dt_source
            for k in range(1, rows):
                self.gear[k] *= ratio ** k
        if not full_gear:
            self._start_gear()
            return
        seg = segment_at(self.schedule, self.step)
        for d in range(len(self.driven)):
            E._drive_body(self.gear, self.driven[d], self.drive_ref[d], self.clock[0], seg.omega, self.dt)
        self.nb.nl_ref[:] = np.inf   # a fresh pair list for this config's skin and cells

    def __repr__(self) -> str:
        """One line: grains, bodies, drum diameter (cm), time of the schedule (s), Ω (1/s), δt (s)."""
        sc = self.scenario
        return (f"<drumsim.Simulation: {sc.n_grains} {self.cfg['grains.shape']} grains, {self.n} bodies, "
                f"D = {2 * sc.drum_radius:g} cm, t = {self.time:.4g} of {self.total_steps * self.dt:.4g} s, "
                f"Ω = {self.omega:g} 1/s, δt = {self.dt:g} s>")

    def _start_gear(self):
        """r2 from the forces at the current positions and velocities; r3..r5 = 0 (DESIGN §1)."""
        f, t = self.forces()
        half = 0.5 * self.dt * self.dt
        self.gear[2:] = 0.0
        self.gear[2, :, 0] = half * f[:, 0] * self.inv_mass
        self.gear[2, :, 1] = half * f[:, 1] * self.inv_mass
        self.gear[2, :, 2] = half * t * self.inv_inertia
        seg = segment_at(self.schedule, self.step)
        for d in range(len(self.driven)):
            E._drive_body(self.gear, self.driven[d], self.drive_ref[d], self.clock[0], seg.omega, self.dt)
        self.nb.nl_ref[:] = np.inf   # force a fresh list at the first step

    # ---------------------------------------------------------------- API
    @property
    def bodies(self):
        """The bodies' constants: mass [N] g and inertia [N] g·cm² (areal: per cm of depth), grain
        [N] (grain index, −1 wall), species [N] (0 triangle, 1 disk, 2 free wall, 3 driven wall),
        vertices [N, 3, 2] cm (body frame, about the centroid), radius [N] cm, size [N] cm."""
        sc = self.scenario
        return SimpleNamespace(mass=sc.mass, inertia=sc.inertia, grain=sc.grain, species=sc.species,
                               vertices=sc.vertices, radius=sc.radius, size=sc.size)

    @property
    def state(self):
        """The bodies' state now (copies): position [N, 2] cm, angle [N] rad, velocity [N, 2] cm/s,
        angular_velocity [N] rad/s. Change it with :meth:`set_state`."""
        inv = 1.0 / self.dt
        return SimpleNamespace(position=self.gear[0, :, :2].copy(), angle=self.gear[0, :, 2].copy(),
                               velocity=self.gear[1, :, :2] * inv, angular_velocity=self.gear[1, :, 2] * inv)

    @property
    def time(self) -> float:
        """Simulated time, s (``step × dt``)."""
        return self.step * self.dt

    @property
    def drum_angle(self) -> float:
        """Angle the drum has turned so far, rad (∫Ω dt; clockwise positive)."""
        return float(self.clock[0])

    @property
    def omega(self) -> float:
        """Ω of the next step, 1/s (clockwise positive): the current schedule segment's, the last
        stage's past the end of the schedule."""
        return segment_at(self.schedule, self.step).omega

    @property
    def total_steps(self) -> int:
        """Steps of the whole schedule (the end of the last stage; ``× dt`` for seconds). Settling
        that ends early, when the bed is at rest, shortens it."""
        return total_steps(self.schedule)

    def set_state(self, position=None, angle=None, velocity=None, angular_velocity=None):
        """Replace parts of the state (cm, rad, cm/s, rad/s); restarts the Gear history."""
        if position is not None:
            self.gear[0, :, :2] = position
        if angle is not None:
            self.gear[0, :, 2] = angle
        if velocity is not None:
            self.gear[1, :, :2] = np.asarray(velocity) * self.dt
        if angular_velocity is not None:
            self.gear[1, :, 2] = np.asarray(angular_velocity) * self.dt
        self._start_gear()

    def forces(self):
        """Force [N, 2] (dyn) and torque [N] (dyn·cm) on every body at the current state, gravity
        included; driven wall bodies report the force on them too. Uses its own pair list and
        buffers, so it adds no work to, and does not perturb, the run or its observables."""
        self._evaluate(force_build=True)
        f = self._api[0].copy()
        return f[:, :2], f[:, 2]

    def _evaluate(self, force_build):
        """All forces at the current state into the API buffers (self._api, self.nb_api)."""
        b = self.nb_api
        if force_build:
            b.nl_ref[:] = np.inf
        run_buffers = (self.force_buf, self.link_out, self.wv, self.box)
        self.force_buf, self.link_out, self.wv, self.box = self._api
        # the evaluation's row kernels are parallel builds: on a one-thread run they must not wake
        # Numba's other threads, which would then spin on the second core after every sample
        caller_threads = numba.get_num_threads()
        numba.set_num_threads(self.threads)
        try:
            if self.disk_arrays is not None:
                from .engine_disks import forces_sim
                st = forces_sim(self, b)
            else:
                st = E.evaluate_forces(self.gear, self.mass, self.verts, self.rb, self.size, self.grain,
                                       self.species, self.link_ij, self.link_blk, self.link_start,
                                       self.link_entries, b.pairs, b.body_start, b.body_entries, b.nl_ref,
                                       b.nl_int, self.cell_start, b.cell_next, b.cell_tmp, self.wv, self.box,
                                       self.trig, b.cand, b.pX, b.pR, self.lX, self.lR, b.pair_out, self.link_out,
                                       self.force_buf, self.prm, force_build)
        finally:
            self.force_buf, self.link_out, self.wv, self.box = run_buffers
            numba.set_num_threads(caller_threads)
        if st != E.STATUS_OK:
            raise FloatingPointError("pair list overflow: overlaps have blown up")

    def _settling(self) -> bool:
        """True while the first segment is a settle segment that ends when the bed is at rest."""
        s0 = self.schedule[0]
        return (self.settle_steps is None and self.cfg["schedule.settle_speed"] > 0.0 and s0.stage < 0
                and s0.omega == 0.0 and self.step < s0.end)

    def max_grain_speed(self) -> float:
        """Largest speed of a grain's centre of mass (cm/s) at the current state."""
        g = self.grain
        sel = g >= 0
        m = self.mass[sel]
        gm = np.bincount(g[sel], weights=m)
        vx = np.bincount(g[sel], weights=m * self.gear[1, sel, 0]) / gm
        vy = np.bincount(g[sel], weights=m * self.gear[1, sel, 1]) / gm
        return float(np.sqrt(vx * vx + vy * vy).max()) / self.dt if gm.size else 0.0

    def end_settling(self, step: int) -> None:
        """Settling ended at ``step``: the later segments start there (a checkpoint records it)."""
        self.settle_steps = int(step)
        self.schedule = build_schedule(self.cfg, settle_steps=self.settle_steps)

    def advance(self, nsteps: int) -> int:
        """Advance up to nsteps steps at the Ω of the current segment (the caller keeps within it);
        returns the steps advanced. Fewer only when settling ends because the bed came to rest:
        that is checked every SETTLE_CHECK s of simulated time, at the same steps whatever the
        chunking, so that a resumed run decides identically."""
        if nsteps <= 0:
            return 0
        if self._settling():
            every = max(1, int(round(SETTLE_CHECK / self.dt)))
            first = max(every, int(round(SETTLE_MIN / self.dt)))
            done = 0
            while done < nsteps and self._settling():
                nxt = min(self.step + nsteps - done, (self.step // every + 1) * every)
                k = nxt - self.step
                self._advance(k)
                done += k
                if (self.step % every == 0 and self.step >= first
                        and self.max_grain_speed() < self.cfg["schedule.settle_speed"]):
                    self.end_settling(self.step)
                    return done
            if self.settle_steps is None and self.step >= self.schedule[0].end:
                # the cap: go on, but say so (a bed still moving may blow up once the drag is off)
                self.settle_steps = self.schedule[0].end
                self.warnings.append(
                    f"settling reached schedule.settle_time = {self.cfg['schedule.settle_time']:g} s before the "
                    f"bed came to rest (fastest grain {self.max_grain_speed():.3g} cm/s > schedule.settle_speed "
                    f"= {self.cfg['schedule.settle_speed']:g} cm/s); raise schedule.settle_time")
            if done < nsteps:
                self._advance(nsteps - done)
            return nsteps
        self._advance(nsteps)
        return nsteps

    def _advance(self, nsteps: int) -> None:
        seg = segment_at(self.schedule, self.step)
        self.prm[E.P_OMEGA] = seg.omega
        self.prm[E.P_DRAG] = SETTLE_DRAG if (seg.stage < 0 and seg.omega == 0.0 and self.step < seg.end
                                             and seg is self.schedule[0]) else 0.0
        fn = E.advance_parallel if self.parallel else E.advance_serial
        if self.parallel:
            numba.set_num_threads(self.threads)
        b = self.nb
        if self.disk_arrays is not None:
            from .engine_disks import advance_sim
            st = advance_sim(self, nsteps, b)
        else:
            st = fn(nsteps, self.gear, self.inv_mass, self.inv_inertia, self.mass, self.verts, self.rb,
                    self.size, self.grain, self.species, self.driven, self.drive_ref, self.link_ij,
                    self.link_blk, self.link_start, self.link_entries, b.pairs, b.body_start,
                    b.body_entries, b.nl_ref, b.nl_int, self.cell_start, b.cell_next, b.cell_tmp, self.wv,
                    self.box, self.trig, b.cand, b.pX, b.pR, self.lX, self.lR, b.pair_out, self.link_out,
                    self.force_buf, self.prm, self.clock, self.coef)
        if st != E.STATUS_OK:
            raise FloatingPointError(f"pair list overflow ({b.nl_int[3]} pairs for capacity "
                                     f"{len(b.pairs)}): overlaps have blown up")
        self.step += nsteps

    def run(self, steps: int | None = None, until: float | None = None) -> None:
        """Advance ``steps`` steps (>= 0), or to the simulated time ``until`` (s, rounded to a
        whole step; not before :attr:`time`), along the schedule (Ω changes at stage boundaries);
        writes no file. Past the schedule's end (:attr:`total_steps`) Ω holds the last stage's
        value: the drum goes on turning at it.

        Every HEALTH_EVERY s of simulated time (and at the end) the state is checked as a run's
        is: NaN, a grain outside the drum or faster than any flow in it can make it raise
        ``drumsim.BlowUp``, and the simulation keeps the failing state for inspection. ``steps``
        and ``until`` together, neither, a negative ``steps`` or an ``until`` in the past raise
        ValueError."""
        if (steps is None) == (until is None):
            raise ValueError("run() takes steps or until (s), exactly one of them")
        if steps is not None and int(steps) < 0:
            raise ValueError(f"run(steps={steps}): steps must be >= 0")
        end = self.step + int(steps) if steps is not None else int(round(until / self.dt))
        if end < self.step:
            raise ValueError(f"run(until={until}): the simulation is already at t = {self.time:.6g} s "
                             f"(step {self.step}); until must not be earlier")
        every = max(1, int(round(HEALTH_EVERY / self.dt)))
        while self.step < end:
            seg = segment_at(self.schedule, self.step)
            stop = end if seg is self.schedule[-1] and self.step >= seg.start else min(end, seg.end)
            stop = min(stop, (self.step // every + 1) * every)
            try:
                self.advance(stop - self.step)
            except FloatingPointError as exc:
                raise BlowUp(f"at t = {self.time:.5f} s (step {self.step}): {exc}") from None
            if self.step % every == 0 or self.step >= end:
                why = self.health()
                if why:
                    raise BlowUp(f"at t = {self.time:.5f} s (step {self.step}): {why}")

    def health(self) -> str | None:
        """Why the current state is not a physical one (NaN, a grain outside the drum, a grain
        faster than SPEED_LIMIT_FACTOR × the fastest flow the drum can drive), or None."""
        if not np.all(np.isfinite(self.gear[:2])):
            return "NaN or infinity in the state"
        sel = self.grain >= 0
        r = np.hypot(self.gear[0, sel, 0], self.gear[0, sel, 1])
        R = self.scenario.drum_radius
        if r.size and r.max() > R:
            return f"a grain left the drum (distance {r.max():.3f} cm > radius {R:g} cm)"
        v = self.max_grain_speed()
        if v > self.speed_limit:
            return f"a grain moves at {v:.3g} cm/s (> {self.speed_limit:.3g} cm/s: the state has blown up)"
        return None

    @property
    def speed_limit(self) -> float:
        """cm/s: SPEED_LIMIT_FACTOR × (free fall across the drum + the ring's speed at Ω_max)."""
        R = self.scenario.drum_radius
        return SPEED_LIMIT_FACTOR * (math.sqrt(2.0 * GRAVITY * 2.0 * R) + self.cfg["schedule.omega_max"] * R)

    def measure(self):
        """Observables of the current state: dict name → value (DESIGN §4), and the largest distance
        of a grain body from the centre (cm)."""
        out = np.zeros(12)
        # contacts, beam energies and the ring's torque at this (corrected) state, in the API's
        # buffers: the step loop's buffers hold the last step's predicted state
        self._evaluate(force_build=False)
        b = self.nb_api
        rmax = measure(self.gear, self.mass, self.scenario.inertia, self.grain, self.species,
                       self.scenario.n_grains, self._api[0], b.pair_out, int(b.nl_int[0]),
                       self._api[1], self.dt, out)
        seg = segment_at(self.schedule, max(self.step - 1, 0))
        vals = {
            "omega": seg.omega, "drum_angle": float(self.clock[0]), "stage": seg.stage,
            "branch": seg.branch, "flow_pos": out[0], "flow_neg": out[1], "theta_com": out[2],
            "com": out[3:5].copy(), "kinetic_energy": out[5], "beam_energy": out[6],
            "n_contacts": int(out[7]), "max_overlap": out[8], "mean_overlap": out[9],
            "n_fallback": int(out[10]), "wall_torque": out[11],
        }
        return vals, rmax

    def link_strain(self):
        """The grains' link strain at the current state (:class:`drumsim.analysis.strain.BedStrain`)."""
        from .analysis.strain import BedStrain
        return BedStrain().compute(self.gear[0, :, :2], self.link_ij, self.link_par[:, 5], self.grain)

    # ---------------------------------------------------------------- checkpoint support
    def checkpoint_arrays(self) -> dict:
        """The arrays a checkpoint stores (live views, not copies): gear [6, N, 3] (cm, rad; the
        Gear stack of scaled derivatives dt^k/k! d^k/dt^k), clock [2] (rad), nl_ref [N, 2] cm and
        nl_int [4] (the pair list's build positions and counters). See :meth:`restore`."""
        return {"gear": self.gear, "clock": self.clock, "nl_ref": self.nb.nl_ref,
                "nl_int": self.nb.nl_int}

    def validate_checkpoint(self, arrays: dict, attrs: dict, where: str = "checkpoint") -> None:
        """Check a checkpoint's arrays and attributes against this simulation before any kernel
        sees them (a file from disk is untrusted input): raises InputError naming the field, its
        value and what is allowed."""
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
        ints = {"step": (0, None), "n_segments": (0, 10 ** 9), "threads": (1, 1024), "seed": (0, None),
                "settle_steps": (-1, self.schedule[0].end if self.schedule[0].stage < 0 else 0)}
        for name, (lo, hi) in ints.items():
            v = attrs.get(name, -1 if name == "settle_steps" else None)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo or (hi is not None and v > hi):
                allowed = f"an integer {lo} … {hi}" if hi is not None else f"an integer >= {lo}"
                raise InputError(f"{where}: attribute '{name}' = {v!r}; allowed {allowed}")
        for name in ("done", "parallel"):
            if not isinstance(attrs.get(name), bool):
                raise InputError(f"{where}: attribute '{name}' = {attrs.get(name)!r}; allowed true or false")
        if attrs["seed"] != self.cfg["seed"]:
            raise InputError(f"{where}: attribute 'seed' = {attrs['seed']}; config.toml has seed {self.cfg['seed']}")
        settle = attrs.get("settle_steps", -1)
        sched = build_schedule(self.cfg, settle_steps=settle if settle >= 0 else None)
        if attrs["step"] > total_steps(sched):
            raise InputError(f"{where}: attribute 'step' = {attrs['step']}; the schedule has {total_steps(sched)} steps")
        t = attrs.get("time")
        if not isinstance(t, float) or abs(t - attrs["step"] * self.dt) > 1e-9 * max(1.0, abs(t)):
            raise InputError(f"{where}: attribute 'time' = {t!r}; step × dt = {attrs['step'] * self.dt!r} s")

    def restore(self, arrays: dict, step: int, settle_steps: int | None = None):
        """Restore the state written by ``checkpoint_arrays`` at ``step`` (and the step settling
        ended at, if it has): the pair list is rebuilt from the stored build positions, hence
        identical to the one the stopped run had."""
        if arrays["gear"].shape != self.gear.shape:
            raise InputError("checkpoint does not match the configuration (body count differs)")
        self.gear[:] = arrays["gear"]
        self.clock[:] = arrays["clock"]
        self.step = int(step)
        if settle_steps is not None and settle_steps >= 0:
            self.end_settling(settle_steps)
        b = self.nb
        b.nl_ref[:] = arrays["nl_ref"]
        b.nl_int[:] = arrays["nl_int"]
        if np.all(np.isfinite(b.nl_ref)):
            from .neighbors import build_body_index, build_pairs
            count = build_pairs(b.nl_ref, self.rb, self.grain, self.prm[E.P_SKIN], self.prm[E.P_LO],
                                self.prm[E.P_CELL], b.nl_int[1], self.cell_start, b.cell_next,
                                b.cell_tmp, b.pairs)
            if count != b.nl_int[0]:
                raise InputError("checkpoint pair list does not rebuild identically")
            build_body_index(b.pairs, count, self.n, b.body_start, b.body_entries)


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

"""``Simulation``: the engine behind the CLI, for notebooks, tests and benchmarks (docs/API.md).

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

from . import models
from .models.base import drive_ring
from .config import Config, load_config
from .errors import BlowUp, InputError
from .models.common.health import grain_scan
from .observables import OUT_SIZE, measure, values_from_out
from .schedule import build_schedule, segment_at, total_steps
from .stability import BED_STRAIN_KEYS, BED_STRAIN_WARN, checked_stability_report, resolve

SETTLE_DRAG = 200.0   # 1/s: terminal speed g/c = 5 cm/s while the placed rows settle
SETTLE_CHECK = 0.01   # s: how often settling asks whether the bed is at rest
SETTLE_MIN = 0.05     # s: the shortest settling (the placed rows start at rest, in the air)
HEALTH_EVERY = 0.01   # s: how often Simulation.run() checks the state for a blow-up
SPEED_LIMIT_FACTOR = 10.0   # × the fastest flow the drum can drive: faster is a blow-up


def _check_threads(threads) -> None:
    """``threads``: None (the config's run.threads) or an integer 1 … 1024, as ``--threads``."""
    if threads is None:
        return
    if isinstance(threads, (bool, np.bool_)) or not isinstance(threads, (int, np.integer)):
        raise TypeError(f"threads = {threads!r}: expected an integer 1 … 1024 or None")
    if not 1 <= threads <= 1024:
        raise ValueError(f"threads = {threads}: allowed 1 … 1024 (or None: run.threads)")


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

    The grain model (``sim.model``, drumsim/models/) builds the scenario, and its ``Stepper``
    (``sim.stepper``) holds the kernels' arrays and is all that advances or evaluates the state.
    White-box access for tests and profiling: an attribute the Simulation does not have is read
    from its stepper (``sim.prm``, ``sim.nb``, ``sim.link_ij``, …).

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
        squashed (``run.max_bed_strain``). "auto" values are resolved first (``stability.resolve``)."""
        if not isinstance(cfg, Config):
            raise TypeError(f"Simulation(cfg): a drumsim.Config (drumsim.load_config), not {type(cfg).__name__}")
        _check_threads(threads)
        if parallel is not None and not isinstance(parallel, (bool, np.bool_)):
            raise TypeError(f"parallel = {parallel!r}: expected True, False or None")
        self.cfg = cfg = resolve(cfg)
        self.model = models.get(cfg["grains.shape"])
        self.rng = np.random.default_rng(cfg["seed"])
        self.scenario = sc = self.model.build(cfg, self.rng)
        self.dt = cfg["time.dt"]
        # settling ends when the bed is at rest: the step it ended at (None: not yet, or fixed)
        self.settle_steps = None
        self.schedule = build_schedule(cfg)
        self.stability = checked_stability_report(cfg, sc)
        if check_stability and not self.stability["stable"]:
            raise InputError(self.stability["message"])
        self.bed_strain = self.model.self_weight_strain(cfg, sc)
        self.warnings = []
        if check_stability and self.bed_strain is not None:
            est = self.bed_strain["strain"]
            if est > cfg["run.max_bed_strain"]:
                raise InputError(self.bed_strain["message"] + f", more than run.max_bed_strain = "
                                 f"{cfg['run.max_bed_strain']:g}: " + BED_STRAIN_KEYS)
            if est > BED_STRAIN_WARN:
                self.warnings.append(self.bed_strain["message"] + f", more than {BED_STRAIN_WARN:g}: the "
                                     f"grains will be visibly squashed; " + BED_STRAIN_KEYS)
        self.n = sc.n_bodies
        nthreads = threads if threads else (cfg["run.threads"] or numba.config.NUMBA_NUM_THREADS)
        nthreads = max(1, min(int(nthreads), numba.config.NUMBA_NUM_THREADS))
        self.threads = nthreads
        # one thread: scatter-add kernels; several: per-item rows + gather (equal to round-off)
        self.parallel = (nthreads > 1) if parallel is None else bool(parallel)

        self.stepper = self.model.stepper(cfg, sc, threads=self.threads, parallel=self.parallel)
        # the state's arrays (the stepper changes them in place, never rebinds them)
        self.gear = self.stepper.gear
        self.clock = self.stepper.clock
        self.step = 0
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

        from .io.checkpoint import read_checkpoint, read_checkpoint_attrs
        from .io.rundir import CHECKPOINT, read_run_config

        run_dir = Path(run_dir)
        _check_threads(threads)
        cfg = read_run_config(run_dir)
        attrs = read_checkpoint_attrs(run_dir / CHECKPOINT)
        parallel = attrs.get("parallel")
        if not isinstance(parallel, bool):
            raise InputError(f"{run_dir / CHECKPOINT}: attribute 'parallel' = {parallel!r}; allowed true or false")
        sim = cls(cfg, threads=threads, parallel=parallel)
        expect = sim.checkpoint_expect()
        arrays, attrs = read_checkpoint(run_dir / CHECKPOINT, expect=expect)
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
        st = self.stepper
        drive_ring(st.gear, st.driven, st.drive_ref, st.clock[0], seg.omega, st.dt)
        st.nb.nl_ref[:] = np.inf   # a fresh pair list for this config's skin and cells

    def __repr__(self) -> str:
        """One line: grains, bodies, drum diameter (cm), time of the schedule (s), Ω (1/s), δt (s)."""
        sc = self.scenario
        return (f"<drumsim.Simulation: {sc.n_grains} {self.cfg['grains.shape']} grains, {self.n} bodies, "
                f"D = {2 * sc.drum_radius:g} cm, t = {self.time:.4g} of {self.total_steps * self.dt:.4g} s, "
                f"Ω = {self.omega:g} 1/s, δt = {self.dt:g} s>")

    def __getattr__(self, name):
        # white-box access to the kernels' arrays (class docstring); only reached for names the
        # Simulation itself does not have
        if name == "stepper":
            raise AttributeError(name)
        return getattr(self.stepper, name)

    def _start_gear(self):
        """r2 from the forces at the current positions and velocities; r3..r5 = 0 (docs/MODEL.md §6)."""
        self.stepper.start(segment_at(self.schedule, self.step).omega)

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
        """Replace parts of the state (cm, rad, cm/s, rad/s); restarts the Gear history. Each array
        has the state's own shape (position, velocity [N, 2]; angle, angular_velocity [N]) and finite
        values, else ValueError (nothing is changed): no broadcasting of one body to all."""
        given = {}
        for name, value, shape in (("position", position, (self.n, 2)), ("angle", angle, (self.n,)),
                                   ("velocity", velocity, (self.n, 2)),
                                   ("angular_velocity", angular_velocity, (self.n,))):
            if value is None:
                continue
            try:
                a = np.asarray(value, dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(f"set_state({name}=…): not an array of numbers") from None
            if a.shape != shape:
                raise ValueError(f"set_state({name}=…): shape {list(a.shape)}; this simulation's is {list(shape)}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"set_state({name}=…): NaN or infinity in {int(np.sum(~np.isfinite(a)))} values")
            given[name] = a
        if "position" in given:
            self.gear[0, :, :2] = given["position"]
        if "angle" in given:
            self.gear[0, :, 2] = given["angle"]
        if "velocity" in given:
            self.gear[1, :, :2] = given["velocity"] * self.dt
        if "angular_velocity" in given:
            self.gear[1, :, 2] = given["angular_velocity"] * self.dt
        self._start_gear()

    def forces(self):
        """Force [N, 2] (dyn) and torque [N] (dyn·cm) on every body at the current state, gravity
        included; driven wall bodies report the force on them too. Uses its own pair list and
        buffers, so it adds no work to, and does not perturb, the run or its observables."""
        f = self.stepper.evaluate(force_build=True).force.copy()
        return f[:, :2], f[:, 2]

    def _settling(self) -> bool:
        """True while the first segment is a settle segment that ends when the bed is at rest."""
        s0 = self.schedule[0]
        return (self.settle_steps is None and self.cfg["schedule.settle_speed"] > 0.0 and s0.stage < 0
                and s0.omega == 0.0 and self.step < s0.end)

    def max_grain_speed(self) -> float:
        """Largest speed of a grain's centre of mass (cm/s) at the current state."""
        return self.stepper.max_grain_speed()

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
        drag = SETTLE_DRAG if (seg.stage < 0 and seg.omega == 0.0 and self.step < seg.end
                               and seg is self.schedule[0]) else 0.0
        self.stepper.advance(nsteps, seg.omega, drag)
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
        if steps is not None:
            if isinstance(steps, (bool, np.bool_)) or not isinstance(steps, (int, np.integer)):
                raise TypeError(f"run(steps={steps!r}): steps must be an integer")
            if steps < 0:
                raise ValueError(f"run(steps={steps}): steps must be >= 0")
        else:
            if isinstance(until, (bool, np.bool_)) or not isinstance(until, (int, float, np.integer, np.floating)):
                raise TypeError(f"run(until={until!r}): until must be a number of seconds")
            if not math.isfinite(until):
                raise ValueError(f"run(until={until}): until must be a finite time (s)")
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
        finite, rmax, speed = grain_scan(self.gear, self.grain, self.stepper.mass)
        if not finite:
            return "NaN or infinity in the state"
        R = self.scenario.drum_radius
        if rmax > R:
            return f"a grain left the drum (distance {rmax:.3f} cm > radius {R:g} cm)"
        v = speed / self.dt
        if v > self.speed_limit:
            return f"a grain moves at {v:.3g} cm/s (> {self.speed_limit:.3g} cm/s: the state has blown up)"
        return None

    @property
    def speed_limit(self) -> float:
        """cm/s: SPEED_LIMIT_FACTOR × (free fall across the drum + the ring's speed at Ω_max)."""
        R = self.scenario.drum_radius
        return SPEED_LIMIT_FACTOR * (math.sqrt(2.0 * self.cfg["drum.gravity"] * 2.0 * R)
                                     + self.cfg["schedule.omega_max"] * R)

    def measure(self):
        """Observables of the current state: dict name → value (docs/RUNDIR.md), and the largest distance
        of a grain body from the centre (cm)."""
        out = np.zeros(OUT_SIZE)
        # contacts, beam energies and the ring's torque at this (corrected) state, in the API's
        # buffers: the step loop's buffers hold the last step's predicted state
        ev = self.stepper.evaluate(force_build=False)
        sc = self.scenario
        rmax = measure(self.gear, self.stepper.mass, sc.inertia, sc.grain, sc.species, sc.n_grains,
                       ev.force, ev.pair_out, ev.n_pairs, ev.link_out, self.dt, out)
        seg = segment_at(self.schedule, max(self.step - 1, 0))
        # the names, slots and types of the observables table (drumsim/observables.py)
        vals = values_from_out(out, seg.omega, self.clock[0], seg.stage, seg.branch)
        return vals, rmax

    def link_strain(self):
        """The grains' link strain at the current state (:class:`drumsim.analysis.strain.BedStrain`)."""
        from .analysis.strain import BedStrain
        sc = self.scenario
        return BedStrain().compute(self.gear[0, :, :2], sc.link_ij, sc.link_par[:, 5], sc.grain)

    # ---------------------------------------------------------------- checkpoint support
    def checkpoint_expect(self) -> dict:
        """The shape of each array of ``checkpoint_arrays`` (an entry may be a ``range`` of allowed
        lengths): what a checkpoint of this simulation may hold, read before anything is allocated."""
        return self.stepper.checkpoint_expect()

    def checkpoint_units(self) -> dict:
        """The unit (CGS) of each array of ``checkpoint_arrays``, for the file's attributes."""
        return self.stepper.checkpoint_units()

    def checkpoint_arrays(self) -> dict:
        """The arrays a checkpoint stores (live views, not copies): gear [6, N, 3] (cm, rad; the
        Gear stack of scaled derivatives dt^k/k! d^k/dt^k), clock [2] (rad), nl_ref [N, 2] cm and
        nl_int [4] (the pair list's build positions and counters). See :meth:`restore`."""
        return self.stepper.checkpoint_arrays()

    def validate_checkpoint(self, arrays: dict, attrs: dict, where: str = "checkpoint") -> None:
        """Check a checkpoint's arrays and attributes against this simulation before any kernel
        sees them (a file from disk is untrusted input): raises InputError naming the field, its
        value and what is allowed."""
        self.stepper.validate_checkpoint_arrays(arrays, where)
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
        self._check_checkpoint_state(arrays["gear"], where)

    def _check_checkpoint_state(self, gear, where: str) -> None:
        """A checkpoint's state must be one a run can have written: the health check guards every
        checkpoint write, so every grain is inside the drum and no faster than the speed limit, and
        every wall body by the ring. Anything else is a damaged or crafted file (exit 2), not a run
        that went bad."""
        R = self.scenario.drum_radius
        sel = self.grain >= 0
        r = np.hypot(gear[0, :, 0], gear[0, :, 1])
        if sel.any() and r[sel].max() > R:
            k = int(np.flatnonzero(sel)[np.argmax(r[sel])])
            raise InputError(f"{where}: array 'gear': body {k} (a grain) is {r[k]:.6g} cm from the centre, outside "
                             f"the drum of radius {R:g} cm: a bad checkpoint")
        reach = R + 4.0 * self.cfg["drum.wall_size"]
        if r.max() > reach:
            k = int(np.argmax(r))
            raise InputError(f"{where}: array 'gear': body {k} is {r[k]:.6g} cm from the centre, beyond the "
                             f"wall ({reach:g} cm): a bad checkpoint")
        # body speeds (a grain's spin adds to its centre's speed): twice the health check's limit
        v = np.hypot(gear[1, sel, 0], gear[1, sel, 1]) / self.dt
        if v.size and v.max() > 2.0 * self.speed_limit:
            raise InputError(f"{where}: array 'gear': a grain body moves at {v.max():.6g} cm/s, beyond "
                             f"{2.0 * self.speed_limit:.6g} cm/s: a bad checkpoint")

    def restore(self, arrays: dict, step: int, settle_steps: int | None = None):
        """Restore the state written by ``checkpoint_arrays`` at ``step`` (and the step settling
        ended at, if it has): the pair list is rebuilt from the stored build positions, hence
        identical to the one the stopped run had."""
        self.stepper.restore(arrays)
        self.step = int(step)
        if settle_steps is not None and settle_steps >= 0:
            self.end_settling(settle_steps)

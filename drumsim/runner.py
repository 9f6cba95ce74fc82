"""A run from a configuration to a run directory (docs/RUNDIR.md, docs/CLI.md): the loop around ``Simulation``
that takes samples and frames, writes checkpoints, watches for blow-ups and for SIGINT/SIGTERM.

The loop advances in chunks that end exactly on the next event (sample, frame, checkpoint, stage
boundary), so the physics never depends on when files are written: a run resumed from any
checkpoint ends bit-identical to one that never stopped.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import sys
import threading
import time as wallclock
import warnings
from pathlib import Path

import numpy as np

from . import __version__
from .config import Config, load_config
from .errors import EXIT_FAILED, EXIT_INPUT, EXIT_INTERRUPTED, EXIT_OK, InputError, Interrupted, RunFailed
from .io.rundir import (CHECKPOINT, RunLock, config_hash, ensure_space, existing_outputs, fault, interrupted_start,
                         read_run_config, remove_leftovers, remove_outputs)
from .observables import NAMES, SHAPES, UNITS
from .io.atomic import atomic_write_text
from .stability import resolve
from .provenance import RUN_JSON, author, build_provenance, describe, new_record, run_record, utc_now

FAILED_STATE = "failed-state.h5"


# a stop asked from outside the run's own signal handlers (a thread of the caller may set it)
EXTERNAL_STOP = threading.Event()


def stop_requested() -> bool:
    """A stop from outside: EXTERNAL_STOP, or the stop event of the sweep's pool this process works
    for (drumsim.sweep.pool), set also while the run was still starting (compiling), when a SIGINT
    found no handler yet and was ignored."""
    if EXTERNAL_STOP.is_set():
        return True
    pool = sys.modules.get("drumsim.sweep.pool")
    return bool(pool is not None and pool.worker_stop_requested())


class _Signals:
    """SIGINT/SIGTERM set a flag that the loop checks between chunks (main thread only: worker
    threads, e.g. under Dask, cannot install handlers); ``EXTERNAL_STOP`` counts as a SIGINT."""

    def __init__(self):
        self._caught = None
        self._old = {}

    @property
    def caught(self):
        if self._caught is None and stop_requested():
            self._caught = "SIGINT"
        return self._caught

    @caught.setter
    def caught(self, value):
        self._caught = value

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        self.caught = signal.Signals(signum).name

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False


class Run:
    """One run directory: a Simulation plus its writers. ``execute()`` returns normally when done,
    raises RunFailed (after writing the failing state) or Interrupted (after a checkpoint)."""

    def __init__(self, cfg: Config, run_dir: Path, resume: bool, threads: int | None, progress,
                 source=None, source_spec: str | None = None):
        from .io.checkpoint import read_checkpoint, read_checkpoint_attrs
        from .simulation import Simulation

        self.cfg = cfg
        self.dir = run_dir
        self.progress = progress
        self.log = None        # progress.RunLog, once the run directory is ours
        self.record = None     # the run.json record (provenance.new_record)
        self.lock = None       # io/rundir.RunLock, checked before every checkpoint
        attrs = None
        parallel = None
        if resume:
            attrs = read_checkpoint_attrs(run_dir / CHECKPOINT)
            if attrs.get("config_hash") != config_hash(cfg.run_toml()):
                raise InputError(f"{run_dir / CHECKPOINT} belongs to a different configuration than "
                                 f"{run_dir / 'config.toml'}")
            # the one-thread and the parallel kernels sum forces in different orders: keep the one
            # the run started with, so that the resumed run stays bit-identical
            if not isinstance(attrs.get("parallel"), bool):
                raise InputError(f"{run_dir / CHECKPOINT}: attribute 'parallel' = {attrs.get('parallel')!r}; "
                                 f"allowed true or false")
            parallel = attrs["parallel"]
        self.sim = Simulation(cfg, threads=threads, parallel=parallel)
        if source is not None:      # --from: the bodies' state of another run, settling skipped
            from .source import check_bodies

            check_bodies(source, self.sim, source_spec)
            self.sim.start_from(source.gear, source.clock, source.full_gear, source.dt)
        self.n_segments = 0
        self.done_already = False
        if attrs is not None:
            # the arrays of this run's shapes only: a crafted file cannot make us allocate more
            expect = self.sim.checkpoint_expect()
            arrays, attrs = read_checkpoint(run_dir / CHECKPOINT, expect=expect)
            self.sim.validate_checkpoint(arrays, attrs, where=str(run_dir / CHECKPOINT))
            self.sim.restore(arrays, int(attrs["step"]), int(attrs.get("settle_steps", -1)))
            self.n_segments = int(attrs["n_segments"])
            self.done_already = bool(attrs["done"])
        dt = cfg["time.dt"]
        self.every_sample = max(1, int(round(cfg["output.sample_interval"] / dt)))
        self.every_frame = max(1, int(round(cfg["output.frame_interval"] / dt)))
        self.every_checkpoint = max(1, int(round(cfg["output.checkpoint_interval"] / dt)))
        self.writer = None
        self.resumed = attrs is not None

    # ------------------------------------------------------------------ writers
    def open_writer(self):
        from .io.h5md import TrajectoryWriter

        sc = self.sim.scenario
        meta = {"mass": sc.mass, "inertia": sc.inertia, "grain": sc.grain, "species": sc.species,
                "vertices": sc.vertices, "radius": sc.radius, "config_text": self.cfg.to_toml(),
                "drum_center": np.zeros(2), "drum_radius": sc.drum_radius, "dt": self.cfg["time.dt"],
                "creator_version": __version__, "links": sc.link_ij,
                # a copy: the record goes on changing (the end of this invocation) after the writer has it
                "provenance": json.loads(json.dumps(self.record)) if self.record is not None
                else run_record(self.dir)}
        meta["author"], meta["author_email"] = author(self.cfg)
        obs = {name: (UNITS[name], SHAPES[name]) for name in NAMES}
        self.writer = TrajectoryWriter(self.dir, meta, obs,
                                       resume_segments=self.n_segments if self.resumed else None,
                                       contacts=self.cfg["output.contacts"])

    def _sample(self):
        vals, _ = self.sim.measure()
        self.writer.add_sample(self.sim.step, self.sim.time, vals)
        self.last = vals
        self._check_health(vals)

    def _frame(self):
        st = self.sim.state
        contacts = None
        if self.cfg["output.contacts"]:   # read-only pass over the state (drumsim.io.contacts)
            from .io.contacts import frame_contacts
            contacts = frame_contacts(self.sim)
        self.writer.add_frame(self.sim.step, self.sim.time, st.position, st.angle, st.velocity,
                              st.angular_velocity, contacts=contacts)

    def checkpoint(self, done=False):
        if self.lock is not None:
            self.lock.verify()   # still the one writer
        self._check_health()   # a bad state never replaces the last good checkpoint
        ensure_space(self.dir, self.writer.pending_bytes() + self.sim.gear.nbytes * 2, "a checkpoint")
        self.n_segments = self.writer.commit()
        self._write_state(self.dir / CHECKPOINT, done=done)
        if self.cfg["output.keep_checkpoints"] > 1:
            from .io.checkpoint import keep_checkpoint

            keep_checkpoint(self.dir / CHECKPOINT, self.dir, self.sim.step, self.cfg["output.keep_checkpoints"])

    def _write_state(self, path, done=False, reason=""):
        from .io.checkpoint import write_checkpoint

        sim = self.sim
        attrs = {"step": int(sim.step), "time": float(sim.time), "n_segments": int(self.n_segments),
                 "config_hash": config_hash(self.cfg.run_toml()), "threads": int(sim.threads),
                 "parallel": bool(sim.parallel),
                 "seed": int(self.cfg["seed"]), "done": bool(done), "drumsim_version": __version__,
                 "settle_steps": -1 if sim.settle_steps is None else int(sim.settle_steps),
                 "rng_state": json.dumps(sim.rng.bit_generator.state), "reason": reason}
        write_checkpoint(path, sim.checkpoint_arrays(), attrs, units=sim.checkpoint_units())

    def _flush_warnings(self):
        while self.sim.warnings:
            self.warn(self.sim.warnings.pop(0))

    def warn(self, msg):
        """A warning: on stderr and in the log."""
        print(f"warning: {msg}", file=sys.stderr)
        if self.log is not None:
            self.log.write(f"warning: {msg}")

    # ------------------------------------------------------------------ health
    def _check_health(self, vals=None):
        """Fail unless the state is physical (Simulation.health, and the overlaps of a sample)."""
        why = self.sim.health()
        if why is None and vals is not None and vals["max_overlap"] > self.cfg["run.max_overlap"]:
            why = (f"overlaps blew up (depth/size {vals['max_overlap']:.3g} > run.max_overlap = "
                   f"{self.cfg['run.max_overlap']:g})")
        if why:
            self.fail(why)

    def fail(self, why):
        self.writer.commit()   # keep what was recorded up to the failure; resume drops it
        self._write_state(self.dir / FAILED_STATE, reason=why)
        raise RunFailed(f"run failed at t = {self.sim.time:.5f} s (step {self.sim.step}): {why}; "
                        f"last good checkpoint {self.dir / CHECKPOINT}, failing state {self.dir / FAILED_STATE}")

    # ------------------------------------------------------------------ loop
    def execute(self, signals: _Signals):
        sim = self.sim
        if not self.resumed:
            self._sample()
            self._frame()
            self.checkpoint()
        t_start = wallclock.perf_counter()
        step_start = sim.step
        first_chunk = True
        t_begin, step_begin = t_start, step_start
        while sim.step < sim.total_steps:   # settling may end early and shorten the schedule
            total = sim.total_steps
            seg_end = next(s.end for s in sim.schedule if sim.step < s.end)
            nxt = min(seg_end, total)
            for every in (self.every_sample, self.every_frame, self.every_checkpoint):
                nxt = min(nxt, (sim.step // every + 1) * every)
            try:
                sim.advance(nxt - sim.step)
            except FloatingPointError as exc:
                self.fail(str(exc))
            if first_chunk:   # the rate (and the ETA) counts from here: the first chunk compiles
                first_chunk = False
                t_start, step_start = wallclock.perf_counter(), sim.step
            if sim.step % self.every_sample == 0 or sim.step == total:
                self._sample()
            if sim.step % self.every_frame == 0 or sim.step == total:
                self._frame()
            if sim.step % self.every_checkpoint == 0 and sim.step < total:
                self.checkpoint()
            self._flush_warnings()
            if self.progress:
                el = wallclock.perf_counter() - t_start
                self.progress(sim, (sim.step - step_start) / el if el > 0 else 0.0)
            if signals.caught:
                self.checkpoint()
                raise Interrupted(f"{signals.caught}: checkpoint written at t = {sim.time:.4f} s "
                                  f"(step {sim.step}); continue with --resume")
        # "done" is recorded with every segment committed; a kill during the consolidation that
        # follows leaves a run that --resume finishes (finish_consolidation)
        self.checkpoint(done=True)
        fault("final:checkpoint")
        self.writer.finalize()
        self.wall_seconds = wallclock.perf_counter() - t_begin
        self.steps_run = sim.step - step_begin


def _check_run_dir(run_dir: Path):
    """-o must be a directory or creatable as one (no regular file on the way, not /proc or /sys)."""
    if run_dir.exists() and not run_dir.is_dir():
        raise InputError(f"-o {run_dir}: exists and is not a directory")
    resolved = run_dir.resolve()
    if resolved.parts[1:2] in (("proc",), ("sys",), ("dev",)):
        raise InputError(f"-o {run_dir}: a run directory cannot live under /{resolved.parts[1]}")
    for parent in [resolved, *resolved.parents]:
        if parent.exists():
            if not parent.is_dir():
                raise InputError(f"-o {run_dir}: {parent} is a file, not a directory")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise InputError(f"-o {run_dir}: {parent} is not writable")
            break


def prepare(config_path, run_dir, overrides: dict, resume: bool, overwrite: bool = False) -> tuple[Config | None, Path]:
    """Validate everything that can be validated before the run directory is locked; nothing in the
    run directory is read here (that waits for the lock: ``resume_config``, ``execute_run``). Returns the
    config asked for (for ``--resume``: the CONFIG and ``--set`` to compare, or None) and the path."""
    run_dir = Path(run_dir)
    _check_run_dir(run_dir)
    if resume:
        if overwrite:
            raise InputError("--resume and --overwrite exclude each other")
        if not run_dir.is_dir():
            raise InputError(f"--resume: {run_dir} holds no run to resume (no such directory)")
        asked = resolve(load_config(config_path, overrides)) if config_path is not None else None
        return asked, run_dir
    return resolve(load_config(config_path, overrides)), run_dir


def resume_config(run_dir: Path, config_path, overrides: dict, asked: Config | None) -> Config:
    """Under the lock: the run's own config.toml, refused when CONFIG or ``--set`` change it."""
    cfg = read_run_config(run_dir)
    if asked is not None:
        if asked.to_toml() != cfg.to_toml():
            diff = sorted(k for k, v in asked.flat().items() if cfg.flat().get(k) != v)
            raise InputError(f"--resume: {config_path} differs from the config.toml of {run_dir} "
                             f"({', '.join(diff[:4])}{', …' if len(diff) > 4 else ''}); a resumed run keeps "
                             f"its config.toml")
    elif overrides:
        if cfg.with_overrides(overrides).to_toml() != cfg.to_toml():
            raise InputError(f"--resume: --set changes the configuration of {run_dir}; a resumed run "
                             f"keeps its config.toml")
    return cfg


def _os_error_line(exc: OSError) -> str:
    """One line for a write error: the file, and the system's words for the errno."""
    where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
    what = os.strerror(exc.errno) if isinstance(exc.errno, int) else " ".join(str(exc.strerror or exc).split())
    return f"error: writing the run failed{where}: {what}; the last checkpoint is kept"


def finish_consolidation(run: "Run") -> str | None:
    """A run whose checkpoint says done but whose trajectory.h5 still points into segments/ (a kill
    or a crash during the last write): consolidate it now. Returns what was done, or None."""
    import h5py

    from .io.h5md import LAYOUT_ATTR, SEGMENTS, TRAJECTORY

    traj = run.dir / TRAJECTORY
    try:
        with h5py.File(traj, "r") as f:
            final = f.attrs.get(LAYOUT_ATTR) == "final"
    except OSError:      # missing or unreadable: rebuilt from the segments
        final = False
    if not final:
        run.open_writer()
        run.writer.finalize()
        return f"finished the consolidation of {traj}"
    if (run.dir / SEGMENTS).is_dir():
        shutil.rmtree(run.dir / SEGMENTS)
        return f"removed the segments left beside the consolidated {traj}"
    return None


def _write_record(run_dir: Path, record: dict) -> None:
    """RUN/run.json, atomically (tmp + fsync + rename + directory fsync)."""
    atomic_write_text(run_dir / RUN_JSON, json.dumps(record, indent=2) + "\n")
    fd = os.open(run_dir, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _start_record(run: Run, resume: bool, source) -> dict:
    """The run.json record of this invocation: a new one for a fresh run; for ``--resume`` the
    existing one with a ``resume`` entry appended (every invocation's provenance is kept)."""
    sim = run.sim
    prov = build_provenance(seed=int(run.cfg["seed"]), threads=int(sim.threads), parallel=bool(sim.parallel),
                            config_hash=config_hash(run.cfg.run_toml()))
    prov.update(start_step=int(sim.step), start_time=float(sim.time))
    if not resume:
        rec = new_record(run.dir, prov, source=source.record if source is not None else None)
        return rec
    rec = run_record(run.dir)
    if rec is None:     # a run made before run.json existed, or a damaged one: start the list here
        rec = new_record(run.dir, {**prov, "note": "run.json was missing or unreadable at this resume"})
        rec["segments"][0]["kind"] = "resume"
        return rec
    rec.setdefault("segments", []).append({"kind": "resume", **prov})
    return rec


def execute_run(config_path, run_dir, overrides=None, resume=False, quiet=False, threads=None,
                console=None, overwrite=False, source_spec: str | None = None) -> int:
    """Run a scenario into ``run_dir``; returns the exit code (0 done, 1 failed, 2 bad input,
    75 interrupted). Messages go to stderr (errors) and to the console (progress, summary), and
    all of them to ``RUN/log.txt``; ``RUN/run.json`` records the provenance of every invocation.

    The run directory is locked for the whole run (one writer, io/rundir.RunLock); ``overwrite``
    removes a previous run's outputs first (after the lock is taken). ``source_spec``: ``RUN`` or
    ``RUN:TIME`` to start from another run's state (``--from``, drumsim.source)."""
    from .progress import LOG_NAME, Reporter, RunLog

    overrides = overrides or {}
    reporter = None
    lock = None
    run = None
    code = None
    try:
        if source_spec is not None and resume:
            raise InputError("--from and --resume exclude each other: a resumed run continues from its "
                             "own checkpoint")
        if threads is not None and (isinstance(threads, (bool, np.bool_)) or not isinstance(threads, (int, np.integer))
                                    or not 1 <= threads <= 1024):
            raise InputError(f"--threads {threads!r}: allowed an integer 1 … 1024")
        asked, run_dir = prepare(config_path, run_dir, overrides, resume, overwrite)
        restart = False
        if resume:
            # the lock first: nothing of the run directory is read before it (a resume that read the
            # checkpoint and then waited for the owner would continue from a stale state)
            lock = RunLock(run_dir).acquire()
            cfile = run_dir / "config.toml"
            if not (run_dir / CHECKPOINT).is_file() and interrupted_start(run_dir) and cfile.is_file():
                restart = True       # killed before its first checkpoint: start it again, same config
            elif not (run_dir / CHECKPOINT).is_file() or not cfile.is_file():
                raise InputError(f"--resume: {run_dir} holds no run to resume (needs config.toml and {CHECKPOINT})")
            cfg = resume_config(run_dir, config_path, overrides, asked)
        else:
            cfg = asked
        if not resume and cfg["run.from"]:      # the config's equivalent of --from
            if source_spec is not None and source_spec != cfg["run.from"]:
                raise InputError(f"--from {source_spec} and config key 'run.from' = {cfg['run.from']!r} "
                                 f"disagree; give one of them")
            source_spec = cfg["run.from"]
        if restart and cfg["run.from"]:
            source_spec = cfg["run.from"]
        source = None
        if source_spec is not None:
            from .source import read_source

            if cfg["run.from"] != source_spec:   # the run's config.toml says where it started
                cfg = cfg.with_overrides({"run.from": source_spec})

            source = read_source(source_spec)
            if Path(source.record["run"]) == run_dir.resolve():
                raise InputError(f"--from {source_spec}: the source is the run directory itself; use --resume")
        reporter = Reporter(quiet=quiet, console=console)
        reporter.watch_compiles(cfg["grains.shape"])   # building the Simulation is what compiles them
        fault("start")
        run = Run(cfg, run_dir, resume and not restart, threads, reporter.update, source=source,
                  source_spec=source_spec)   # a fresh run reads nothing of the run directory
        if not resume:
            created = not run_dir.exists()
            try:
                run_dir.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise InputError(f"-o {run_dir}: cannot create the run directory ({exc.strerror})") from None
            try:
                lock = RunLock(run_dir).acquire()
            except InputError:
                if created:
                    shutil.rmtree(run_dir, ignore_errors=True)
                raise
            # under the lock: what is in the directory now
            if overwrite:
                remove_outputs(run_dir)
            elif existing_outputs(run_dir):
                if not interrupted_start(run_dir):
                    present = existing_outputs(run_dir)
                    raise InputError(f"run directory {run_dir} already holds drumsim output "
                                     f"({', '.join(present[:4])}); use --resume to continue it, --overwrite to "
                                     f"replace it, or another -o")
                restart = True
        if restart:      # nothing in it can be resumed or lost: drumsim's own files go
            remove_outputs(run_dir)
            resume = False
        elif resume:
            remove_leftovers(run_dir)
        run.lock = lock
        if not resume:
            # run.json is a fresh run's first file: a directory without it (a config.toml or a
            # log.txt alone, perhaps the user's own, -o .) is never taken for an interrupted start
            run.record = _start_record(run, resume, source)
            _write_record(run_dir, run.record)
        run.log = reporter.log = RunLog(run_dir / LOG_NAME)
        took_over = (f"{run_dir}: took over the lock left by {lock.took_over}, which is no longer running"
                     if lock.took_over else None)
        if run.done_already:
            if took_over:
                run.warn(took_over)
            did = finish_consolidation(run)
            reporter.message(f"{run_dir} is already complete" + (f"; {did}" if did else ""))
            code = EXIT_OK
            return code
        if resume:
            run.record = _start_record(run, resume, source)
        seg = run.record["segments"][-1]
        if resume:
            reporter.log.write(f"==== resumed ({len(run.record['segments']) - 1}. resume) at t = {run.sim.time:.6g} s, "
                               f"step {run.sim.step} ====")
        else:
            reporter.log.write(f"==== run {run.record['run_id']} started ====")
        reporter.log.write(f"{describe(seg)}; command: {' '.join(seg['command'])}; seed {seg['seed']}, "
                           f"{seg['threads']} thread(s)")
        if took_over:
            run.warn(took_over)
        if source is not None:
            r = source.record
            what = (f"checkpoint {r['file']} (every Gear derivative)" if r["kind"] == "checkpoint" else
                    f"trajectory frame {r['frame']} of {r['file']} (positions and velocities)")
            reporter.message(f"from {r['run']} at t = {r['time']:.6g} s (step {r['step']}): {what}; "
                             f"settling skipped")
        if not resume:
            if restart:
                reporter.message(f"{run_dir}: restarting a run that was stopped before its first checkpoint")
            atomic_write_text(run_dir / "config.toml", cfg.to_toml())
            fault("start:config")
        else:
            from .io.checkpoint import kept_checkpoints

            for step, path in kept_checkpoints(run_dir):   # later than the resumed state: not this run's
                if step > run.sim.step:
                    os.unlink(path)
            _write_record(run_dir, run.record)
        run.open_writer()
        run._flush_warnings()
        reporter.start(run)
        # Python warnings into the log too; the warnings module is process-wide, so only the main
        # thread hooks it (sweep workers running points in threads would restore each other's hooks)
        main = threading.current_thread() is threading.main_thread()
        with _Signals() as sig, (warnings.catch_warnings() if main else contextlib.nullcontext()):
            shown = warnings.showwarning

            def _show(message, category, filename, lineno, file=None, line=None):
                if run.log is not None:
                    run.log.write(f"warning: {category.__name__}: {message}")
                shown(message, category, filename, lineno, file, line)

            if main:
                warnings.showwarning = _show
            try:
                run.execute(sig)
            finally:
                reporter.stop()
        reporter.summary(run)
        code = EXIT_OK
        return code
    except OSError as exc:
        code = EXIT_FAILED
        _report(run, _os_error_line(exc))
        return code
    except RecursionError:
        code = EXIT_INPUT
        _report(run, "error: the input is nested too deeply to read")
        return code
    except InputError as exc:
        code = EXIT_INPUT
        _report(run, f"error: {exc}")
        return code
    except RunFailed as exc:
        code = EXIT_FAILED
        _report(run, f"error: {exc}")
        return code
    except Interrupted as exc:
        code = EXIT_INTERRUPTED
        _report(run, f"interrupted: {exc}")
        return code
    finally:
        if run is not None and run.record is not None and code is not None:
            _end_record(run, code)
        if run is not None and run.log is not None:
            run.log.write(f"exit {code}")
            run.log.close()
        if lock is not None:
            # a command refused before it wrote anything (a --resume of a directory that holds no
            # run) leaves no lock file behind in it
            lock.release(discard=code == EXIT_INPUT and not existing_outputs(lock.path.parent))
        if reporter is not None:
            reporter.unwatch()


def _report(run, line: str) -> None:
    """An error line: on stderr, and in the log when the run directory is ours."""
    print(line, file=sys.stderr)
    if run is not None and run.log is not None:
        run.log.write(line)


def _end_record(run: Run, code: int) -> None:
    """Close this invocation's run.json entry: end time (UTC), step, time (s) and exit code."""
    seg = run.record["segments"][-1]
    seg.update(end_utc=utc_now(), end_step=int(run.sim.step), end_time=float(run.sim.time), exit=int(code))
    try:
        _write_record(run.dir, run.record)
    except OSError as exc:   # a record: report it, keep the exit code of the run
        print(f"warning: {run.dir / RUN_JSON}: not updated ({exc.strerror or exc})", file=sys.stderr)

"""Progress and the end-of-run summary (docs/CLI.md): a rich bar on a terminal, plain lines when not
a terminal, nothing with ``--quiet``; and ``RUN/log.txt`` (``RunLog``), which gets every line the
console shows (the plain progress lines even under a bar or ``--quiet``), every warning and the
final lines, each with its UTC time. Reporting never touches the simulation state."""

from __future__ import annotations

import io
import sys
import time

from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from .console import BATCH_WIDTH, make_console
from .jitwatch import CompileWatch
from .provenance import utc_now

COMPILING = "compiling the Numba kernels of"   # how every compile announcement begins (drumsim.jitwatch)

PLAIN_EVERY = 30.0   # s of wall time between plain progress lines (and lines of the log)
LOG_NAME = "log.txt"
THERMO_NAME = "thermo.csv"
THERMO_UNITS_NAME = "thermo.units.csv"
# RUN/thermo.csv, one row per frame (output.frame_interval of simulated time): column, unit, description
THERMO_COLUMNS = (
    ("step", "1", "time step"),
    ("time", "s", "simulated time"),
    ("phase", "", "settle, relax, up or down"),
    ("stage", "1", "measured stage 0, 1, ... in schedule order; -1 while settling and relaxing"),
    ("omega", "s-1", "drum rotation rate, clockwise positive"),
    ("kinetic_energy", "g cm+2 s-2", "kinetic energy of the grains (erg per cm of depth)"),
    ("beam_energy", "g cm+2 s-2", "elastic energy of the beams (erg per cm of depth)"),
    ("n_contacts", "1", "overlapping pairs"),
    ("max_overlap", "1", "largest overlap depth over the smaller grain size"),
    ("theta_com", "degree", "inclination of the grains' centre of mass, positive when the bed rises on the left"),
    ("flow_pos", "g cm s-1", "f->: sum over grains of max(0, M v_x)"),
    ("flow_neg", "g cm s-1", "f<-: sum over grains of max(0, -M v_x)"),
    ("steps_per_s", "s-1", "wall-clock speed since this invocation's first chunk (empty before it is measured)"),
)


def phase_of(sim, step=None) -> str:
    """The schedule phase of the step after ``step`` (default the current one): ``settle`` (Ω = 0,
    the bed coming to rest), ``relax`` (at the first stage's Ω, not measured), ``up`` or ``down``
    (the measured stages of each branch); the trajectory's ``stage`` is −1 for the first two."""
    from .schedule import BRANCH_DOWN, segment_at

    step = sim.step if step is None else step
    seg = segment_at(sim.schedule, step)
    if seg.stage < 0:
        return "settle" if (seg is sim.schedule[0] and seg.omega == 0.0) else "relax"
    return "down" if seg.branch == BRANCH_DOWN else "up"


def stage_label(sim, step=None) -> str:
    """``settle``, ``relax``, or ``stage 2 (up)``: the stage as the progress lines name it."""
    from .schedule import segment_at

    seg = segment_at(sim.schedule, sim.step if step is None else step)
    ph = phase_of(sim, step)
    return ph if seg.stage < 0 else f"stage {seg.stage} ({ph})"


def plan_text(sim) -> str:
    """The schedule's plan, honestly: settling that ends when the bed is at rest is capped,
    not planned, so the simulated time is "at most" that of the cap."""
    sched = sim.schedule
    parts = []
    variable = False
    k = 0
    if sched and sched[0].stage < 0 and sched[0].omega == 0.0:
        s0 = sched[0]
        if sim._settling():
            variable = True
            parts.append(f"settling until the bed is at rest (at most {s0.steps * sim.dt:.3g} s)")
        else:
            parts.append(f"settling {s0.steps * sim.dt:.3g} s")
        k = 1
    if k < len(sched) and sched[k].stage < 0:
        parts.append(f"relaxing {sched[k].steps * sim.dt:.3g} s at Ω = {sched[k].omega:g} 1/s")
        k += 1
    stages = [s for s in sched[k:] if s.stage >= 0]
    if stages:
        durs = {round(s.steps * sim.dt, 6) for s in stages}
        each = f"{durs.pop():.3g} s each" if len(durs) == 1 else f"{sum(s.steps for s in stages) * sim.dt:.3g} s"
        w = [f"{s.omega:g}" for s in stages]
        parts.append(f"{len(stages)} stages, {each}, at Ω = {', '.join(w)} 1/s")
    total = sim.total_steps * sim.dt
    return f"{'at most ' if variable else ''}{total:.3g} s simulated ({'; '.join(parts)})"


class ThermoTable:
    """``RUN/thermo.csv``: the LAMMPS-style thermo output, one row per frame of simulated time, plain
    CSV with one header row (pandas.read_csv reads numbers as numbers) and its units sidecar
    ``thermo.units.csv`` (``column,unit,description``). A fresh run starts it anew; a resumed run
    keeps the rows up to its checkpoint and appends. Like the log it is a record: a write that fails
    is reported once and then left alone."""

    def __init__(self, run_dir, resume_step: int | None):
        from pathlib import Path

        from .io.atomic import atomic_write_text

        self.path = Path(run_dir) / THERMO_NAME
        header = ",".join(c for c, _, _ in THERMO_COLUMNS)
        units = "column,unit,description\n" + "".join(f"{c},{u},{d}\n" for c, u, d in THERMO_COLUMNS)
        atomic_write_text(Path(run_dir) / THERMO_UNITS_NAME, units)
        keep = [header]
        if resume_step is not None and self.path.is_file():
            for line in self.path.read_text(encoding="utf-8").splitlines()[1:]:
                try:
                    if int(line.split(",", 1)[0]) <= resume_step:
                        keep.append(line)
                except ValueError:
                    break
        atomic_write_text(self.path, "\n".join(keep) + "\n")
        self._f = open(self.path, "a", encoding="utf-8", buffering=1)  # noqa: SIM115 (open for the run's life)

    def row(self, sim, vals: dict, steps_per_s: float | None) -> None:
        if self._f is None:
            return
        v = vals
        cells = [str(sim.step), f"{sim.time:.9g}", phase_of(sim, max(sim.step - 1, 0)), str(int(v["stage"])),
                 f"{v['omega']:.6g}", f"{v['kinetic_energy']:.6g}", f"{v['beam_energy']:.6g}",
                 str(int(v["n_contacts"])), f"{v['max_overlap']:.6g}", f"{v['theta_com'] * 57.29577951308232:.5f}",
                 f"{v['flow_pos']:.6g}", f"{v['flow_neg']:.6g}",
                 f"{steps_per_s:.1f}" if steps_per_s else ""]
        try:
            self._f.write(",".join(cells) + "\n")
        except OSError as exc:
            print(f"warning: {self.path}: cannot write the thermo table ({exc.strerror or exc}); going on "
                  f"without it", file=sys.stderr)
            self.close()

    def close(self) -> None:
        if self._f is not None:
            try:
                self._f.close()
            except OSError:
                pass
            self._f = None


class RunLog:
    """``RUN/log.txt``: appended (a ``--resume`` adds to it), line-buffered, every line prefixed
    with its UTC time (ISO 8601). A log that cannot be written is reported once and then left
    alone: it is a record, and losing it must not stop the run."""

    def __init__(self, path):
        self.path = path
        self._f = open(path, "a", encoding="utf-8", buffering=1)  # noqa: SIM115 (open for the run's life)

    def write(self, text: str, when: str | None = None) -> None:
        """Append ``text`` (one or more lines), each stamped ``when`` (default now, UTC)."""
        if self._f is None:
            return
        stamp = when or utc_now()
        try:
            for line in str(text).splitlines() or [""]:
                self._f.write(f"{stamp} {line.rstrip()}\n")
        except OSError as exc:
            print(f"warning: {self.path}: cannot write the log ({exc.strerror or exc}); going on "
                  f"without it", file=sys.stderr)
            self.close()

    def close(self) -> None:
        if self._f is not None:
            try:
                self._f.close()
            except OSError:
                pass
            self._f = None


def plain_text(renderable) -> str:
    """A rich renderable (a table) as the plain, full-width text a batch console shows."""
    from rich.console import Console

    buf = io.StringIO()
    Console(file=buf, width=BATCH_WIDTH, soft_wrap=True, color_system=None, force_terminal=False).print(renderable)
    return buf.getvalue()


class Reporter:
    def __init__(self, quiet=False, console=None, log: RunLog | None = None):
        self.quiet = quiet
        self.log = log
        self.console = console or make_console(stderr=False)
        self.tty = self.console.is_terminal
        self._bar = None
        self._task = None
        self._last_line = 0.0
        self._t0 = time.perf_counter()
        self._early = []        # lines said before the log was open (written into it at start)
        self.thermo = None      # ThermoTable, from start() on
        self._every_row = None  # steps between thermo rows (the run's frame interval)
        self._planned = None    # s, the schedule's simulated time at the start line
        self._run = None
        self.watch = CompileWatch(self._compile_line)

    def _compile_line(self, text):
        """A line of the compile watch (drumsim.jitwatch): on the console at once (also under a
        bar) and in the log, or kept for the log until it is open."""
        if self.log is not None:
            self.log.write(text)
        else:
            self._early.append((utc_now(), text))
        if not self.quiet:
            self.console.print(text)

    def watch_compiles(self, model: str | None = None):
        """Announce from now on, in this thread, every Numba compile of a drumsim kernel (building
        the Simulation compiles the model's kernels on a cold cache, the first frame with
        ``output.contacts`` the contact output's); ``model``: grains.shape, which names them.
        :meth:`unwatch` ends it."""
        self.watch.model = model
        self.watch.__enter__()

    def unwatch(self):
        self.watch.__exit__(None, None, None)

    def message(self, text):
        """A line on the console (not with --quiet) and in the log."""
        if self.log is not None:
            self.log.write(text)
        if not self.quiet:
            self.console.print(text)

    def start(self, run):
        sim = run.sim
        if self.log is not None:
            for when, line in self._early:     # (printed when they happened, before the log was open)
                self.log.write(line, when=when)
            self._early.clear()
        self.watch.report()
        total_t = sim.total_steps * sim.dt
        self._run = run
        self._planned = total_t
        self.message(f"drumsim: {sim.scenario.n_grains} grains ({sim.cfg['grains.shape']}), "
                     f"{sim.n} bodies, δt = {sim.dt:g} s, {plan_text(sim)}, {sim.threads} thread(s) → {run.dir}")
        self._every_row = getattr(run, "every_frame", None)
        if self._every_row:
            try:
                self.thermo = ThermoTable(run.dir, sim.step if getattr(run, "resumed", False) else None)
                if not getattr(run, "resumed", False):
                    self.thermo.row(sim, sim.measure()[0], None)
            except OSError as exc:
                print(f"warning: {run.dir / THERMO_NAME}: cannot write the thermo table "
                      f"({exc.strerror or exc}); going on without it", file=sys.stderr)
                self.thermo = None
        if self.quiet:
            return
        if self.tty:
            self._bar = Progress(
                TextColumn("t = {task.fields[t]:8.3f} / {task.fields[tt]:.2f} s"),
                BarColumn(),
                TextColumn("{task.fields[stage]:<14}  Ω = {task.fields[omega]:.2f} 1/s"),
                TextColumn("{task.fields[sps]:>7.0f} steps/s"),
                TimeRemainingColumn(),
                console=self.console, transient=False)
            self._bar.start()
            self._task = self._bar.add_task("run", total=sim.total_steps, completed=sim.step,
                                            t=sim.time, tt=total_t, stage=stage_label(sim), omega=0.0, sps=0.0)

    def update(self, sim, steps_per_s):
        if self.watch.compiling:          # a compile announced since the last line (contact output)
            self.watch.report()
        if self.thermo is not None and self._every_row and (
                sim.step % self._every_row == 0 or sim.step == sim.total_steps):
            self.thermo.row(sim, sim.measure()[0], steps_per_s)
        if self.quiet and self.log is None:
            return
        label = stage_label(sim, max(sim.step - 1, 0))
        if self._bar is not None:
            self._bar.update(self._task, total=sim.total_steps, completed=sim.step, t=sim.time, stage=label,
                             tt=sim.total_steps * sim.dt, omega=sim.omega, sps=steps_per_s)
        now = time.perf_counter()
        if now - self._last_line >= PLAIN_EVERY or sim.step == sim.total_steps:
            self._last_line = now
            frac = sim.step / sim.total_steps
            # no rate yet (the first, compiling chunk is not counted): no ETA either
            rate = f"{steps_per_s:.0f} steps/s" if steps_per_s > 0 else "measuring steps/s"
            eta = f"{(sim.total_steps - sim.step) / steps_per_s:.0f} s" if steps_per_s > 0 else "—"
            line = (f"t = {sim.time:.3f} s ({100 * frac:.1f} %), {label}, Ω = {sim.omega:.2f} 1/s, "
                    f"{rate}, ETA {eta}")
            if self.log is not None:
                self.log.write(line)
            if self._bar is None and not self.quiet:
                print(line, file=sys.stdout, flush=True)

    def stop(self):
        if self._bar is not None:
            self._bar.stop()
            self._bar = None
        if self.thermo is not None:
            self.thermo.close()
            self.thermo = None

    def _plan_note(self, sim) -> str:
        """Beside the simulated time: what was planned, and where settling ended, when they differ."""
        planned = self._planned
        if planned is None or abs(planned - sim.time) < 0.5 * sim.dt:
            return ""
        note = f" (planned at most {planned:.4g} s"
        if sim.settle_steps is not None and sim.schedule and sim.schedule[0].stage < 0:
            note += f"; settling ended at t = {sim.settle_steps * sim.dt:.4g} s, the bed at rest"
        return note + ")"

    def summary(self, run):
        self.watch.report()
        sim = run.sim
        last = getattr(run, "last", {})
        t = Table(title=f"drumsim run {run.dir}")
        t.add_column("quantity")
        t.add_column("value", justify="right")
        rows = [
            ("grains / bodies", f"{sim.scenario.n_grains} / {sim.n}"),
            ("simulated time", f"{sim.time:.4f} s" + self._plan_note(sim)),
            ("steps (this invocation)", f"{run.steps_run}"),
            ("wall time", f"{run.wall_seconds:.1f} s"),
            ("steps/s", f"{run.steps_run / run.wall_seconds:.0f}" if run.wall_seconds > 0 else "-"),
            ("final Ω", f"{sim.omega:.2f} 1/s"),
            ("θ_com (last sample)", f"{last.get('theta_com', float('nan')) * 57.29577951308232:.2f}°"),
            ("kinetic energy", f"{last.get('kinetic_energy', float('nan')):.4g} erg"),
            ("contacts / max overlap", f"{last.get('n_contacts', 0)} / {last.get('max_overlap', 0.0):.3g}"),
            ("ω_max·δt (beams, contacts)", f"{sim.stability['omega_dt']:.3f}"),
        ]
        for k, v in rows:
            t.add_row(k, v)
        if self.log is not None:
            self.log.write(plain_text(t))
        if not self.quiet:
            self.console.print(t)

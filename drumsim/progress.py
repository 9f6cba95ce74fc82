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
from .provenance import utc_now

COMPILING = "compiling the kernels (the first run of this drumsim source; about a minute, cached afterwards) …"

PLAIN_EVERY = 30.0   # s of wall time between plain progress lines (and lines of the log)
LOG_NAME = "log.txt"


class RunLog:
    """``RUN/log.txt``: appended (a ``--resume`` adds to it), line-buffered, every line prefixed
    with its UTC time (ISO 8601). A log that cannot be written is reported once and then left
    alone: it is a record, and losing it must not stop the run."""

    def __init__(self, path):
        self.path = path
        self._f = open(path, "a", encoding="utf-8", buffering=1)  # noqa: SIM115 (open for the run's life)

    def write(self, text: str) -> None:
        if self._f is None:
            return
        try:
            for line in str(text).splitlines() or [""]:
                self._f.write(f"{utc_now()} {line.rstrip()}\n")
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
        self._compiling = False

    def announce_compiling(self):
        """Say now, before the Simulation is built (building it compiles the kernels on a cold
        cache), that the kernels are compiling; the line goes into the log at :meth:`start`."""
        self._compiling = True
        if not self.quiet:
            self.console.print(COMPILING)

    def message(self, text):
        """A line on the console (not with --quiet) and in the log."""
        if self.log is not None:
            self.log.write(text)
        if not self.quiet:
            self.console.print(text)

    def start(self, run):
        sim = run.sim
        if self._compiling and self.log is not None:
            self.log.write(COMPILING)          # (printed when it began, before the log was open)
        total_t = sim.total_steps * sim.dt
        self.message(f"drumsim: {sim.scenario.n_grains} grains ({sim.cfg['grains.shape']}), "
                     f"{sim.n} bodies, δt = {sim.dt:g} s, {total_t:.3g} s simulated in "
                     f"{len(sim.schedule)} segments, {sim.threads} thread(s) → {run.dir}")
        if self.quiet:
            return
        if self.tty:
            self._bar = Progress(
                TextColumn("t = {task.fields[t]:8.3f} / {task.fields[tt]:.2f} s"),
                BarColumn(),
                TextColumn("stage {task.fields[stage]:>3}  Ω = {task.fields[omega]:.2f} 1/s"),
                TextColumn("{task.fields[sps]:>7.0f} steps/s"),
                TimeRemainingColumn(),
                console=self.console, transient=False)
            self._bar.start()
            self._task = self._bar.add_task("run", total=sim.total_steps, completed=sim.step,
                                            t=sim.time, tt=total_t, stage=-1, omega=0.0, sps=0.0)

    def update(self, sim, steps_per_s):
        if self.quiet and self.log is None:
            return
        seg_stage = next((s.stage for s in sim.schedule if sim.step < s.end), sim.schedule[-1].stage)
        if self._bar is not None:
            self._bar.update(self._task, completed=sim.step, t=sim.time, stage=seg_stage,
                             omega=sim.omega, sps=steps_per_s)
        now = time.perf_counter()
        if now - self._last_line >= PLAIN_EVERY or sim.step == sim.total_steps:
            self._last_line = now
            frac = sim.step / sim.total_steps
            # no rate yet (the first, compiling chunk is not counted): no ETA either
            rate = f"{steps_per_s:.0f} steps/s" if steps_per_s > 0 else "measuring steps/s"
            eta = f"{(sim.total_steps - sim.step) / steps_per_s:.0f} s" if steps_per_s > 0 else "—"
            line = (f"t = {sim.time:.3f} s ({100 * frac:.1f} %), stage {seg_stage}, Ω = {sim.omega:.2f} 1/s, "
                    f"{rate}, ETA {eta}")
            if self.log is not None:
                self.log.write(line)
            if self._bar is None and not self.quiet:
                print(line, file=sys.stdout, flush=True)

    def stop(self):
        if self._bar is not None:
            self._bar.stop()
            self._bar = None

    def summary(self, run):
        sim = run.sim
        last = getattr(run, "last", {})
        t = Table(title=f"drumsim run {run.dir}")
        t.add_column("quantity")
        t.add_column("value", justify="right")
        rows = [
            ("grains / bodies", f"{sim.scenario.n_grains} / {sim.n}"),
            ("simulated time", f"{sim.time:.4f} s"),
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

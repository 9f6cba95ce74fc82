"""Progress and the end-of-run summary (DESIGN §5): a rich bar on a terminal, plain lines when not
a terminal, nothing with ``--quiet``. Reporting never touches the simulation state."""

from __future__ import annotations

import sys
import time

from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from .console import kernels_cached, make_console


class Reporter:
    def __init__(self, quiet=False, console=None):
        self.quiet = quiet
        self.console = console or make_console(stderr=False)
        self.tty = self.console.is_terminal
        self._bar = None
        self._task = None
        self._last_line = 0.0
        self._t0 = time.perf_counter()

    def message(self, text):
        if not self.quiet:
            self.console.print(text)

    def start(self, run):
        if self.quiet:
            return
        sim = run.sim
        if not kernels_cached():
            self.console.print("compiling the kernels (the first run of this drumsim source; about a minute, "
                               "cached afterwards) …")
        total_t = sim.total_steps * sim.dt
        self.console.print(f"drumsim: {sim.scenario.n_grains} grains ({sim.cfg['grains.shape']}), "
                           f"{sim.n} bodies, δt = {sim.dt:g} s, {total_t:.3g} s simulated in "
                           f"{len(sim.schedule)} segments, {sim.threads} thread(s) → {run.dir}")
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
        if self.quiet:
            return
        seg_stage = next((s.stage for s in sim.schedule if sim.step < s.end), sim.schedule[-1].stage)
        if self._bar is not None:
            self._bar.update(self._task, completed=sim.step, t=sim.time, stage=seg_stage,
                             omega=sim.omega, sps=steps_per_s)
        else:
            now = time.perf_counter()
            if now - self._last_line >= 30.0 or sim.step == sim.total_steps:
                self._last_line = now
                frac = sim.step / sim.total_steps
                # no rate yet (the first, compiling chunk is not counted): no ETA either
                rate = f"{steps_per_s:.0f} steps/s" if steps_per_s > 0 else "measuring steps/s"
                eta = f"{(sim.total_steps - sim.step) / steps_per_s:.0f} s" if steps_per_s > 0 else "—"
                print(f"t = {sim.time:.3f} s ({100 * frac:.1f} %), stage {seg_stage}, Ω = {sim.omega:.2f} 1/s, "
                      f"{rate}, ETA {eta}", file=sys.stdout, flush=True)

    def stop(self):
        if self._bar is not None:
            self._bar.stop()
            self._bar = None

    def summary(self, run):
        if self.quiet:
            return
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
        self.console.print(t)

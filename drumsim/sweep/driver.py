"""The driver behind ``drumsim sweep``: select the points, run them, collect them."""

from __future__ import annotations

import itertools
import os
import sys
from pathlib import Path
from typing import Any, Callable

from drumsim.errors import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, InputError

from .collect import aggregate
from .executors import _Backend, _run_points
from .files import _write_json, point_state
from .grid import expand
from .point import run_point
from .spec import Point, load_sweep


def _select_point(points: list[Point], point: str) -> Point:
    for p in points:
        if p.id == point:
            return p
    if point.isdigit() and int(point) < len(points):
        return points[int(point)]
    raise InputError(f"--point: no point {point!r} in this sweep (see --list; an id or a 0-based index "
                     f"below {len(points)})")


def check_points(sweep, points: list[Point]) -> None:
    """Every point's whole configuration, as its run will load it (the base, the fixed and swept
    keys, the seed: cross-checks, the fill/n_grains rule, "auto" resolved), and its ``run.from``
    source, before anything is written: one bad point is exit 2 with nothing created."""
    from drumsim.config import load_config
    from drumsim.source import parse_from

    where = Path(sweep.path).name
    if Path(sweep.base).resolve() == Path(sweep.path).resolve():
        raise InputError(f"{where}: base: the sweep file itself; base names a scenario config")
    for q in points:
        try:
            cfg = load_config(sweep.base, dict(q.overrides))
            if cfg["run.from"]:
                src, _ = parse_from(cfg["run.from"])
                if not (src / "config.toml").is_file():
                    raise InputError(f"run.from = {cfg['run.from']!r}: {src} is not a run directory "
                                     f"(no config.toml)")
        except InputError as exc:
            raise InputError(f"{where}: point {q.id}: {exc}") from None
        except RecursionError:
            raise InputError(f"{where}: point {q.id}: the base config is nested too deeply") from None


def run_sweep(sweep_path: str | os.PathLike, out_dir: str | os.PathLike | None = None, jobs: int = 1,
              scheduler: str | None = None, console=None, point: str | None = None, list_only: bool = False,
              point_fn: Callable[..., Any] | None = None, aggregate_only: bool = False) -> int:
    """Run a sweep; the engine behind ``drumsim sweep`` (options in the module docstring).

    ``sweep_path``  the sweep file (docs/SWEEPS.md).
    ``out_dir``     default ``results/sweeps/<name>``.
    ``jobs``        ``-j``: local worker processes (1: this process).
    ``scheduler``   ``--scheduler``: a Dask scheduler address; overrides ``jobs``.
    ``point``       ``--point``: run only this point (id or 0-based index) here; returns its exit code
                    (``drumsim.errors.EXIT_*``: 0, 1, 2 or 75) and does not aggregate.
    ``list_only``   ``--list``: print the ids on stdout, one per line; writes nothing.
    ``aggregate_only`` run nothing; only collect the points' state into the table and figures (for a
                    job that runs after a Slurm array; suggested CLI flag ``--aggregate``).
    ``point_fn``    for tests: replaces ``run_point`` (same signature; must be picklable for ``jobs > 1``
                    and Dask).

    Returns 0 when every point is done, 1 when a point failed, 75 when interrupted (resumable: rerun).
    Raises ``InputError`` for a bad sweep file or options.
    """
    sweep = load_sweep(sweep_path)
    points = expand(sweep)
    if list_only:
        sys.stdout.write("".join(p.id + "\n" for p in points))
        sys.stdout.flush()
        return EXIT_OK
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise InputError(f"-j/--jobs: must be a positive integer (got {jobs!r})")
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler.strip()):
        raise InputError(f"--scheduler: not an address: {scheduler!r}")
    if console is None:
        from drumsim.console import make_console

        console = make_console()
    from rich.markup import escape

    out = Path(out_dir) if out_dir is not None else Path("results") / "sweeps" / sweep.name
    out = out.resolve()
    fn = point_fn if point_fn is not None else run_point
    if not aggregate_only:
        check_points(sweep, points if point is None else [_select_point(points, str(point))])

    if point is not None:
        p = _select_point(points, str(point))
        backend = _Backend("inline")
        backend.threads = None  # the engine's default, i.e. NUMBA_NUM_THREADS (Make and Slurm set it)
        selected = [p]
    else:
        if scheduler:
            backend = _Backend("dask", scheduler=scheduler)
        elif jobs > 1:
            backend = _Backend("pool", jobs=jobs)
        else:
            backend = _Backend("inline")
        selected = points
        out.mkdir(parents=True, exist_ok=True)
        _write_json(out / "sweep.json", {"name": sweep.name, "sweep_file": sweep.path, "base": sweep.base,
                                         "out_dir": str(out), "points": [q.to_json() for q in points]})

    states = {q.id: point_state(out / "points" / q.id) for q in selected}
    todo = [q for q in selected if states[q.id] != "done"] if not aggregate_only else []
    n_done = len(selected) - len(todo)
    n_resume = sum(states[q.id] in ("interrupted", "analyze") for q in todo)
    n_retry = sum(states[q.id] == "failed" for q in todo)

    results: dict[str, dict] = {}
    interrupted = False
    if point is not None and not todo:
        console.print(f"[green]✓[/] {escape(selected[0].id)} already done")
    if todo:
        if backend.kind == "pool" and len(todo) < backend.jobs:
            backend.max_in_flight = len(todo)
        bits = [f"{len(todo)} to run"]
        if n_done:
            bits.append(f"{n_done} done (skipped)")
        if n_resume:
            bits.append(f"{n_resume} resumed")
        if n_retry:
            bits.append(f"{n_retry} failed before, restarted")
        if point is None:
            console.print(f"sweep [bold]{escape(sweep.name)}[/]: {len(points)} points, {', '.join(bits)}; "
                          f"on {backend.describe()}; output {escape(str(out))}")
        tasks = [{"id": q.id, "run_dir": str(out / "points" / q.id), "base": sweep.base,
                  "overrides": q.overrides, "threads": backend.threads, "quiet": backend.quiet,
                  "sweep": sweep.path} for q in todo]
        counter = itertools.count(n_done + 1)

        def report(res: dict) -> None:
            results[res["id"]] = res
            k = next(counter)
            total = len(selected)
            st = res.get("status")
            pid = escape(res["id"])
            if st == "done":
                extra = " (resumed)" if res.get("resumed") else ""
                console.print(f"[{k}/{total}] [green]✓[/] {pid} done in {res.get('elapsed_s', 0):.1f} s{extra}")
            elif st == "interrupted":
                console.print(f"[{k}/{total}] [yellow]‖[/] {pid} interrupted (checkpointed; rerun to resume)")
            else:
                console.print(f"[{k}/{total}] [bold red]✗[/] {pid} failed: {escape(str(res.get('error')))}")

        backend.open()
        try:
            interrupted = _run_points(tasks, backend, fn, report)
        finally:
            backend.close()

    if point is not None:
        res = results.get(selected[0].id)
        if res is None:
            return EXIT_INTERRUPTED if interrupted else EXIT_OK
        if res["status"] == "done":
            return EXIT_OK
        if res["status"] == "interrupted":
            return EXIT_INTERRUPTED
        code = res.get("exit_code")
        return code if isinstance(code, int) and code not in (EXIT_OK, EXIT_INTERRUPTED) else EXIT_FAILED

    rows = aggregate(sweep, points, out, results, console=console)
    failed = [r for r in rows if r["status"] == "failed"]
    not_done = [r for r in rows if r["status"] != "done"]
    console.print(f"summary: {escape(str(out / 'summary.csv'))}; figures: "
                  f"{escape(str(out / 'figures'))}")
    if failed:
        console.print(f"[bold red]{len(failed)} of {len(rows)} points failed:[/] "
                      + ", ".join(escape(r["id"]) for r in failed))
        return EXIT_FAILED
    if interrupted or not_done:
        console.print(f"[yellow]interrupted: {len(not_done)} of {len(rows)} points not done; rerun to resume[/]")
        return EXIT_INTERRUPTED
    console.print(f"[green]all {len(rows)} points done[/]")
    return EXIT_OK

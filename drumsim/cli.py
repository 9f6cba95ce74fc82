"""Command line (docs/CLI.md): ``drumsim run | analyze | export | diff | sweep | config | configs``.

Exit codes: 0 done; 1 the run failed (after a checkpoint); 2 bad input (one line on stderr, no
traceback); 75 interrupted by SIGINT/SIGTERM after a checkpoint.
"""

from __future__ import annotations

import sys

import click

from . import __version__
from .errors import EXIT_INPUT, InputError


class _Group(click.Group):
    """Usage errors print one line and exit 2, as every other bad input does."""

    def main(self, *args, **kwargs):
        kwargs.setdefault("standalone_mode", False)
        try:
            rv = super().main(*args, **kwargs)
        except click.exceptions.Exit as exc:
            sys.exit(exc.exit_code)
        except click.exceptions.Abort:
            sys.exit(130)
        except click.ClickException as exc:
            msg = exc.format_message().splitlines()[0] if exc.format_message() else str(exc)
            print(f"error: {msg}", file=sys.stderr)
            sys.exit(EXIT_INPUT)
        except InputError as exc:
            print(f"error: {exc}", file=sys.stderr)
            sys.exit(EXIT_INPUT)
        sys.exit(rv if isinstance(rv, int) else 0)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]}, invoke_without_command=True)
@click.version_option(version=__version__, prog_name="drumsim")
@click.pass_context
def main(ctx):
    """drumsim: rotating drum of non-circular grains (Buchholtz, Pöschel & Tillemans 1995)."""
    if ctx.invoked_subcommand is None:     # no command: the command list, not a usage error
        click.echo(ctx.get_help())
        ctx.exit(0)


@main.command()
@click.argument("config", required=False, type=click.Path(dir_okay=False))
@click.option("-o", "--output", "run_dir", default=None, help="run directory (default runs/<config name>)")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help="override a config key (TOML value)")
@click.option("--resume", is_flag=True, help="continue the run in the run directory from its checkpoint")
@click.option("--quiet", is_flag=True, help="no progress and no summary")
@click.option("--threads", type=click.IntRange(0, 1024), default=None,
              help="Numba threads, 0 = all cores (default run.threads, 1)")
@click.option("--overwrite", is_flag=True, help="replace the drumsim output already in the run directory")
@click.option("--from", "source", default=None, metavar="RUN[:TIME]",
              help="start from another run's state: its last checkpoint, or at TIME s its kept checkpoint "
                   "or nearest trajectory frame (same bodies; settling skipped; docs/RUNS.md)")
def run(config, run_dir, sets, resume, quiet, threads, overwrite, source):
    """Run a scenario (no CONFIG: the built-in demo) into a run directory. CONFIG is a file or the
    name of a shipped scenario (drumsim configs), e.g. `drumsim run paper`."""
    from .config import find_config, parse_set
    from .runner import execute_run

    overrides = parse_set(sets)
    if threads == 0:       # as run.threads = 0: every core Numba may use
        import numba

        threads = numba.config.NUMBA_NUM_THREADS
    if config is not None:
        config = find_config(config)
    if run_dir is None:
        from pathlib import Path
        run_dir = str(Path("runs") / (Path(config).stem if config else "demo"))
    return execute_run(config, run_dir, overrides, resume=resume, quiet=quiet, threads=threads,
                       overwrite=overwrite, source_spec=source)


@main.command()
@click.argument("run_dir", type=click.Path(file_okay=False))
@click.option("--no-figures", is_flag=True, help="compute and write the tables only")
@click.option("--movie", type=click.Choice(["gif", "mp4"]), default=None, help="also write a movie of the run")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
              help="an [analysis] key for this analysis, e.g. analysis.flow_windows=[0,0.5,1] (repeatable)")
def analyze(run_dir, no_figures, movie, sets):
    """Compute the paper's measurements of a run directory (also a running or stopped run)."""
    from .analysis import analyze_run
    from .config import parse_set

    analyze_run(run_dir, figures=not no_figures, movie=movie, settings=parse_set(sets))
    _say_written(run_dir, movie)
    return 0


def _say_written(run_dir, movie):
    """Where ``drumsim analyze`` wrote its files, one line each (docs/CLI.md)."""
    from pathlib import Path

    d = Path(run_dir)
    a = d / "analysis"
    click.echo(f"wrote {a / 'summary.json'}, {a / 'stages.csv'} (units: {a / 'stages.units.csv'})")
    figs = sorted(p.name for p in (a / "figures").glob("*.png")) if (a / "figures").is_dir() else []
    if figs:
        click.echo(f"wrote {len(figs)} figures in {a / 'figures'}/: {', '.join(figs)}")
    if movie:
        click.echo(f"wrote {a / f'movie.{movie}'}")
    if (d / "trajectory.xdmf").is_file():
        click.echo(f"wrote {d / 'trajectory.xdmf'} and {d / 'trajectory-last.xdmf'} (with "
                   f"{d / 'trajectory-polygons.h5'}) for ParaView; `drumsim export {d}` writes LAMMPS dumps for OVITO")


@main.command()
@click.argument("run_dir", type=click.Path(file_okay=False))
@click.option("--format", "fmt", type=click.Choice(["lammps", "gsd"]), default="lammps",
              help="lammps: a dump custom of every body per frame (+ a dump local of the contacts); "
                   "gsd: GSD with each body's polygon shape (needs the gsd package). Both for OVITO")
@click.option("-o", "--output", "out_dir", default=None, help="where to write (default RUN/export)")
def export(run_dir, fmt, out_dir):
    """Write a run's trajectory in a format OVITO reads: LAMMPS dump text (units cgs) or GSD with
    polygon shapes (docs/RUNDIR.md, "export/")."""
    if fmt == "gsd":
        from .io.gsdfile import write_gsd as write
    else:
        from .io.lammpsdump import write_lammps as write

    for path in write(run_dir, out_dir):
        click.echo(f"wrote {path}")
    return 0


@main.command()
@click.argument("run_a", type=click.Path(file_okay=False))
@click.argument("run_b", type=click.Path(file_okay=False))
@click.option("--rtol", type=click.FloatRange(0.0), default=1e-9, show_default=True,
              help="relative tolerance for floating-point datasets")
@click.option("--atol", type=click.FloatRange(0.0), default=0.0, show_default=True,
              help="absolute tolerance for floating-point datasets")
def diff(run_a, run_b, rtol, atol):
    """Say whether two run directories hold the same physics, item by item, ignoring provenance
    (exit 0 the same, 1 different)."""
    from .rundiff import diff_runs

    return 0 if diff_runs(run_a, run_b, rtol=rtol, atol=atol, say=click.echo) else 1


@main.command()
@click.argument("sweep_file", type=click.Path(dir_okay=False))
@click.option("-o", "--output", "out_dir", default=None, help="sweep directory (default results/sweeps/<name>)")
@click.option("-j", "--jobs", type=click.IntRange(1, 1024), default=1, help="points run in parallel (local processes)")
@click.option("--scheduler", default=None, metavar="ADDR", help="Dask scheduler, e.g. tcp://127.0.0.1:8786")
@click.option("--point", default=None, metavar="ID", help="run one point (id or 0-based index), for Make and Slurm")
@click.option("--list", "list_only", is_flag=True, help="print the point ids, one per line")
@click.option("--aggregate", "aggregate_only", is_flag=True, help="only aggregate finished points")
def sweep(sweep_file, out_dir, jobs, scheduler, point, list_only, aggregate_only):
    """Run a parameter sweep: a base config, a grid of dotted keys and seeds. SWEEP_FILE is a file or
    the name of a shipped sweep (drumsim configs), e.g. `drumsim sweep smoke`."""
    from .config import find_config
    from .sweep import run_sweep

    sweep_file = find_config(sweep_file, sweep=True)

    return run_sweep(sweep_file, out_dir=out_dir, jobs=jobs, scheduler=scheduler, point=point,
                     list_only=list_only, aggregate_only=aggregate_only)


@main.command()
def configs():
    """List the shipped scenarios and sweeps, each with its one-line description."""
    from .config import configs_dir, shipped_configs
    from .console import make_console

    rows = shipped_configs()
    if not rows:
        raise InputError(f"no shipped configs found in '{configs_dir()}'")
    con = make_console()
    if con.is_terminal:
        from rich.table import Table

        t = Table(title=f"shipped configs ({configs_dir()})", title_justify="left")
        t.add_column("name", style="bold", no_wrap=True)
        t.add_column("description")
        for name, _, desc in rows:
            t.add_row(name, desc)
        con.print(t)
    else:
        w = max(len(n) for n, _, _ in rows)
        click.echo(f"# shipped configs in {configs_dir()}")
        for name, _, desc in rows:
            click.echo(f"{name.ljust(w)}  {desc}".rstrip())
        con.print("drumsim run NAME runs a scenario, drumsim sweep NAME a sweep (smoke: sweeps/smoke), "
                  "drumsim config NAME prints a resolved configuration.")
    return 0


@main.command("config")
@click.argument("config", required=False)
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help="override a config key (TOML value)")
@click.option("--format", "fmt", type=click.Choice(["table", "plain", "toml", "json", "md"]), default=None,
              help="without CONFIG: table on a terminal, plain otherwise; with CONFIG: toml (or json)")
def config_cmd(config, sets, fmt):
    """Print every config key (default, type, range, unit, doc), or with CONFIG the resolved
    configuration (every default filled in, "auto" resolved) as TOML, without running anything."""
    from .config import describe_keys, find_config, key_rows, load_config, parse_set

    if config is None and not sets:
        from .console import make_console

        con = make_console()
        fmt = fmt or ("table" if con.is_terminal else "plain")
        if fmt == "table":
            from rich.table import Table

            from .config import UNIT_NOTE

            t = Table(caption=UNIT_NOTE, caption_justify="left")
            for col in ("key", "default", "type", "range", "unit", "doc"):
                t.add_column(col, no_wrap=col != "doc", style="bold" if col == "key" else None)
            for r in key_rows():
                t.add_row(r["key"], r["default"], r["type"], r["range"], r["unit"], r["doc"])
            con.print(t)
        else:
            click.echo(describe_keys(fmt), nl=False)
        return 0
    if fmt not in (None, "toml", "json"):
        raise InputError(f"--format {fmt}: with a CONFIG the formats are toml and json")
    from .stability import resolve

    cfg = resolve(load_config(find_config(config) if config else None, parse_set(sets)))
    if fmt == "json":
        import json

        click.echo(json.dumps(cfg.as_dict(), indent=1, ensure_ascii=False))
    else:
        click.echo(cfg.to_toml(), nl=False)
    return 0


if __name__ == "__main__":
    main()

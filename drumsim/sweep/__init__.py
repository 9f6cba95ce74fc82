"""Parameter sweeps: expand a sweep file into points, run them through a ``concurrent.futures``
executor (inline, a local process pool or a Dask cluster), analyze each and aggregate.

Modules, one concept each: ``spec`` (the sweep file), ``grid`` (points and their ids), ``files``
(point-directory markers and the atomic writer), ``point`` (running one point), ``pool`` (the local
process pool and passing a stop to its workers), ``dask_backend``, ``executors`` (the one
``concurrent.futures`` code path), ``collect`` (``summary.csv``, ``stats.csv``, figures, tables),
``meta`` (the sidecar ``summary.meta.json``: units, constants, definitions) and ``driver``
(``run_sweep``). Everything documented is importable from ``drumsim.sweep``.

The command line (wired in ``drumsim/cli.py``) is::

    drumsim sweep SWEEP.toml [-o DIR] [-j N] [--scheduler ADDR] [--point ID] [--list]

``-o DIR``
    output directory, default ``results/sweeps/<name>`` (``name`` from the sweep file, else its stem).
``-j N``
    run N points at once in a local process pool (spawned workers). Every point runs on its own
    config's ``run.threads`` (1 by default: the serial path), whatever N and the machine, so that a
    point's result does not depend on how the sweep was spread; ``NUMBA_NUM_THREADS`` of the
    workers is the cores (this process's CPU affinity), the most a point may ask for. ``-j 1``
    (default) runs the points one after the other in this process.
``--scheduler ADDR``
    run the points on a Dask distributed cluster (``tcp://HOST:PORT``); needs the ``dask`` extra and
    an output directory that the workers see under the same path (a shared file system).
``--point ID``
    run the one point ``ID`` (an id printed by ``--list``, or its 0-based index) in this process and
    return its exit code; no aggregation. Used by ``mk/sweep.mk`` and by Slurm job arrays.
``--list``
    print the point ids, one per line, on stdout, and do nothing else.

The library call also takes ``aggregate_only=True`` (run nothing, just collect the table and figures,
e.g. after a Slurm array) and ``point_fn`` (tests).

Layout of ``DIR``::

    sweep.json                 the expanded points (id, overrides, params, seed)
    points/<id>/               the run directory of each point (docs/RUNDIR.md) plus
        point.json             the point's id and overrides
        .sweep-status.json     running | failed | interrupted, exit code, error, host
        .sweep-ran             the run returned 0 (only the analysis is left)
        .sweep-done            JSON: the point finished and was analyzed (summary inside)
        sweep-error.log        traceback of a point that raised
    summary.csv                one row per point: id, status, seed, swept values, scalar summary keys
    summary.meta.json          what is the same in every row: units of every column (CGS), the fixed
                               overrides and other constants, the analysis's definitions
    stats.csv                  mean, std (ddof=1) and count over seeds of every numeric summary key
    figures/<key>_vs_<param>.png

A rerun skips points with ``.sweep-done``, resumes interrupted points (a ``checkpoint.h5`` and no
recorded failure), only re-analyzes points whose run finished, and starts failed points afresh.
See ``docs/SWEEPS.md``.
"""

# The names ``drumsim.sweep`` had as one module: the public ones, and ``_cpu_count`` (tests).
from .collect import HEADLINE_KEYS, TABLE_KEYS, aggregate, mean_std, plot_key  # noqa: F401
from .driver import run_sweep
from .files import (  # noqa: F401
    DONE_MARKER, ERROR_LOG, POINT_FILE, RAN_MARKER, STATUS_FILE, atomic_write, point_state,
)
from .grid import expand, point_id  # noqa: F401
from .meta import META_FILE  # noqa: F401
from .point import EXIT_NAMES, PointFailed, run_point  # noqa: F401
from .pool import PoolWorkers, _cpu_count, pool_threads  # noqa: F401
from .spec import ALLOWED_KEYS, DEFAULT_PLOT_KEY, PLOT_KEYS, PlotSpec, Point, Sweep, load_sweep  # noqa: F401

__all__ = [
    "Sweep",
    "PlotSpec",
    "Point",
    "PointFailed",
    "load_sweep",
    "expand",
    "run_sweep",
    "run_point",
    "point_state",
    "mean_std",
    "aggregate",
    "DONE_MARKER",
]

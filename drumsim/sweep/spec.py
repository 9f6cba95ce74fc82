"""Parameter sweeps: expand a sweep file into points, run them through a ``concurrent.futures``
executor (inline, a local process pool or a Dask cluster), analyze each and aggregate.

The command line (wired in ``drumsim/cli.py``) is::

    drumsim sweep SWEEP.toml [-o DIR] [-j N] [--scheduler ADDR] [--point ID] [--list]

``-o DIR``
    output directory, default ``results/sweeps/<name>`` (``name`` from the sweep file, else its stem).
``-j N``
    run N points at once in a local process pool (spawned workers, each with
    ``max(1, cores // N)`` Numba threads, set through ``NUMBA_NUM_THREADS`` before numba is imported;
    cores = this process's CPU affinity, i.e. ``os.cpu_count()`` unless restricted). ``-j 1``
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
    points/<id>/               the run directory of each point (DESIGN §4) plus
        point.json             the point's id and overrides
        .sweep-status.json     running | failed | interrupted, exit code, error, host
        .sweep-ran             the run returned 0 (only the analysis is left)
        .sweep-done            JSON: the point finished and was analyzed (summary inside)
        sweep-error.log        traceback of a point that raised
    summary.csv                one row per point: id, status, seed, overrides, scalar summary keys
    stats.csv                  mean, std (ddof=1) and count over seeds of every numeric summary key
    figures/<key>_vs_<param>.png

A rerun skips points with ``.sweep-done``, resumes interrupted points (a ``checkpoint.h5`` and no
recorded failure), only re-analyzes points whose run finished, and starts failed points afresh.
See ``docs/SWEEPS.md``.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import csv
import hashlib
import io
import itertools
import json
import math
import multiprocessing
import numbers
import os
import re
import shutil
import signal
import socket
import sys
import tempfile
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

from drumsim.errors import InputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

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

ALLOWED_KEYS = ("base", "seeds", "grid", "zip", "set", "name", "plot")
PLOT_KEYS = ("key", "x")
DEFAULT_PLOT_KEY = "theta_c_deg"
# summary keys first in the CSV; the rich tables show the plotted keys, then TABLE_KEYS
HEADLINE_KEYS = ("theta_c_deg", "theta_c_err_deg", "omega_cr_up", "omega_cr_down", "hysteresis")
TABLE_KEYS = ("theta_c_deg", "omega_cr_up", "omega_cr_down", "hysteresis")

DONE_MARKER = ".sweep-done"
RAN_MARKER = ".sweep-ran"
STATUS_FILE = ".sweep-status.json"
POINT_FILE = "point.json"
ERROR_LOG = "sweep-error.log"

EXIT_NAMES = {0: "done", 1: "run failed", 2: "bad input", 75: "interrupted"}

_KEY_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]*$")
_ID_VALUE_RE = re.compile(r"[^A-Za-z0-9.+-]")


# --------------------------------------------------------------------------------------------------
# Sweep file and expansion
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PlotSpec:
    keys: tuple[str, ...]
    x: str  # a swept key, or "seed"


@dataclass(frozen=True)
class Sweep:
    path: str  # absolute path of the sweep file
    name: str
    base: str  # absolute path of the base config
    seeds: tuple[int, ...] | None
    grid: dict[str, list]
    zip: dict[str, list]
    set: dict[str, Any]
    plot: PlotSpec

    @property
    def swept_keys(self) -> list[str]:
        """The dotted keys that vary between points (grid then zip, file order); not the seed."""
        return list(self.grid) + list(self.zip)


@dataclass(frozen=True)
class Point:
    id: str
    overrides: dict[str, Any]  # everything passed to the run: [set] + grid + zip + seed
    params: dict[str, Any] = field(default_factory=dict)  # the swept keys only (no seed)
    seed: int | None = None

    def to_json(self) -> dict:
        return {"id": self.id, "overrides": self.overrides, "params": self.params, "seed": self.seed}


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def _short(value: object, n: int = 60) -> str:
    r = repr(value)
    return r if len(r) <= n else r[: n - 3] + "..."


def _flatten(table: dict, where: str, label: str, prefix: str = "") -> dict[str, Any]:
    """``{"grains": {"fill": [..]}}`` (TOML ``grains.fill = [..]``) and ``{"grains.fill": [..]}``
    (TOML ``"grains.fill" = [..]``) both give ``{"grains.fill": [..]}``."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            for kk, vv in _flatten(v, where, label, key + ".").items():
                if kk in out:
                    raise InputError(f"{where}: {label}.{kk}: given twice")
                out[kk] = vv
        else:
            if key in out:
                raise InputError(f"{where}: {label}.{key}: given twice")
            out[key] = v
    return out


def _check_value(value: object, where: str, what: str) -> None:
    if isinstance(value, bool) or isinstance(value, (int, float, str)):
        return
    if isinstance(value, list):
        for v in value:
            _check_value(v, where, what)
        return
    raise InputError(
        f"{where}: {what}: values must be numbers, strings, booleans or lists of them "
        f"(got {type(value).__name__} {_short(value)})"
    )


def _check_key(key: str, where: str, label: str) -> None:
    if not _KEY_RE.match(key):
        raise InputError(f"{where}: {label}.{key}: not a dotted config key like grains.fill")
    if key == "seed":
        raise InputError(f"{where}: {label}.seed: give seeds in the top-level list seeds = [1, 2, ...]")


def _check_schema(key: str, value: object, where: str, label: str) -> None:
    """A swept or fixed key must be a config key of the schema, with a value it allows: checked
    when the sweep file loads, so that a typo fails before any point starts (exit 2)."""
    from drumsim.config import KEYS, _check_value as check_config_value, _unknown

    if key not in KEYS:
        raise InputError(f"{where}: {label}: {_unknown(key)}") from None
    try:
        check_config_value(key, KEYS[key], value)
    except InputError as exc:
        raise InputError(f"{where}: {label}: {exc}") from None


def load_sweep(path: str | os.PathLike) -> Sweep:
    """Read and validate a sweep file (DESIGN §7). Every problem is an ``InputError`` with a one-line
    message that names the file and the key."""
    p = Path(path)
    where = p.name
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"sweep file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"cannot read sweep file {path}: {_one_line(e)}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{where}: invalid TOML: {_one_line(e)}") from None

    unknown = [k for k in data if k not in ALLOWED_KEYS]
    if unknown:
        raise InputError(
            f"{where}: unknown top-level key {unknown[0]!r} (allowed: {', '.join(ALLOWED_KEYS)})"
        )

    # base
    if "base" not in data:
        raise InputError(f"{where}: base: missing (the base config, a path relative to the sweep file)")
    base = data["base"]
    if not isinstance(base, str) or not base:
        raise InputError(f"{where}: base: must be a path string (got {_short(base)})")
    base_path = Path(base)
    if not base_path.is_absolute():
        base_path = p.resolve().parent / base_path
    base_path = Path(os.path.normpath(base_path))
    if not base_path.is_file():
        raise InputError(f"{where}: base: config file not found: {base_path}")

    # name
    name = data.get("name", p.stem)
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise InputError(f"{where}: name: must be a plain file name of letters, digits, . _ + - (got {_short(name)})")

    # seeds
    seeds: tuple[int, ...] | None = None
    if "seeds" in data:
        s = data["seeds"]
        if not isinstance(s, list) or not s:
            raise InputError(f"{where}: seeds: must be a non-empty list of integers (got {_short(s)})")
        for v in s:
            if isinstance(v, bool) or not isinstance(v, int):
                raise InputError(f"{where}: seeds: must be integers (got {_short(v)})")
        if len(set(s)) != len(s):
            dup = next(v for v in s if s.count(v) > 1)
            raise InputError(f"{where}: seeds: {dup} is listed twice")
        seeds = tuple(s)

    # grid, zip, set
    tables: dict[str, dict] = {}
    for label in ("grid", "zip", "set"):
        t = data.get(label, {})
        if not isinstance(t, dict):
            raise InputError(f"{where}: {label}: must be a table [{label}] of dotted keys (got {_short(t)})")
        tables[label] = _flatten(t, where, label)
    grid, zipped, fixed = tables["grid"], tables["zip"], tables["set"]

    for label, t in (("grid", grid), ("zip", zipped)):
        for key, values in t.items():
            _check_key(key, where, label)
            if not isinstance(values, list) or not values:
                raise InputError(f"{where}: {label}.{key}: must be a non-empty list of values (got {_short(values)})")
            _check_value(values, where, f"{label}.{key}")
            for v in values:
                _check_schema(key, v, where, label)
            canon = [_canonical(v) for v in values]
            # a zipped list may repeat a value (one knob at a time); its tuples must differ (below)
            if label == "grid" and len(set(canon)) != len(canon):
                dup = next(v for v, c in zip(values, canon) if canon.count(c) > 1)
                raise InputError(f"{where}: {label}.{key}: value {_short(dup)} is listed twice")
    for key, value in fixed.items():
        _check_key(key, where, "set")
        _check_value(value, where, f"set.{key}")
        _check_schema(key, value, where, "set")

    if zipped:
        lengths = {k: len(v) for k, v in zipped.items()}
        if len(set(lengths.values())) > 1:
            first = next(iter(lengths))
            other = next(k for k in lengths if lengths[k] != lengths[first])
            raise InputError(
                f"{where}: zip.{other}: has {lengths[other]} values but zip.{first} has {lengths[first]} "
                "(zipped lists advance together and must have equal lengths)"
            )
    if zipped:
        tuples = [_canonical(t) for t in zip(*zipped.values())]
        if len(set(tuples)) != len(tuples):
            k = next(i for i, c in enumerate(tuples) if c in tuples[:i])
            raise InputError(f"{where}: zip: entry {k} ({', '.join(f'{key} = {_short(v[k])}' for key, v in zipped.items())}) "
                             "is listed twice")
    for key in grid:
        if key in zipped:
            raise InputError(f"{where}: grid.{key}: also in [zip]; a key is either crossed or zipped")
    for key in fixed:
        if key in grid or key in zipped:
            raise InputError(f"{where}: set.{key}: also swept in [{'grid' if key in grid else 'zip'}]")

    # plot
    plot_t = data.get("plot", {})
    if not isinstance(plot_t, dict):
        raise InputError(f"{where}: plot: must be a table [plot] with key and x (got {_short(plot_t)})")
    bad = [k for k in plot_t if k not in PLOT_KEYS]
    if bad:
        raise InputError(f"{where}: plot.{bad[0]}: unknown key (allowed: {', '.join(PLOT_KEYS)})")
    keys = plot_t.get("key", DEFAULT_PLOT_KEY)
    if isinstance(keys, str):
        keys = [keys]
    if (not isinstance(keys, list) or not keys
            or not all(isinstance(k, str) and _KEY_RE.match(k) for k in keys)):
        raise InputError(f"{where}: plot.key: must be a summary key or a list of them (got {_short(keys)})")
    swept = list(grid) + list(zipped)
    x = plot_t.get("x", swept[0] if swept else "seed")
    if not isinstance(x, str) or (x not in swept and x != "seed"):
        allowed = ", ".join(swept + ["seed"])
        raise InputError(f"{where}: plot.x: {_short(x)} is not a swept key (allowed: {allowed})")
    if x == "seed" and seeds is None:
        raise InputError(f"{where}: plot.x: 'seed' needs a seeds list")

    return Sweep(
        path=str(p.resolve()),
        name=name,
        base=str(base_path),
        seeds=seeds,
        grid=grid,
        zip=zipped,
        set=fixed,
        plot=PlotSpec(keys=tuple(dict.fromkeys(keys)), x=x),
    )


def _canonical(obj: object) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True)


def _format_id_value(v: object) -> str:
    if isinstance(v, bool):
        s = "true" if v else "false"
    elif isinstance(v, float):
        s = format(v, ".6g")
    elif isinstance(v, list):
        s = ",".join(_format_id_value(x) for x in v)
    else:
        s = str(v)
    s = _ID_VALUE_RE.sub("", s.replace(",", "+")) or "x"
    return s[:20]


def point_id(overrides: dict[str, Any], params: dict[str, Any], seed: int | None) -> str:
    """``fill=0.3_seed=1-3fa2c1``: the swept keys (sorted; the last component of each dotted key
    unless that is ambiguous) and the seed, then 6 hex digits of the SHA-256 of the canonical JSON of
    *all* overrides. Independent of the order of keys in the sweep file."""
    digest = hashlib.sha256(_canonical(overrides).encode()).hexdigest()[:6]
    keys = sorted(params)
    last = [k.rsplit(".", 1)[-1] for k in keys]
    parts = []
    for k, short in zip(keys, last):
        label = short if last.count(short) == 1 and short != "seed" else k
        parts.append(f"{label}={_format_id_value(params[k])}")
    if seed is not None:
        parts.append(f"seed={seed}")
    readable = "_".join(parts) or "point"
    if len(readable) > 96:
        readable = readable[:96].rstrip("_=")
    return f"{readable}-{digest}"


def expand(sweep: Sweep) -> list[Point]:
    """Grid lists crossed (file order) × zip tuples × seeds (innermost), each merged over ``[set]``."""
    grid_keys = list(sweep.grid)
    grid_combos = list(itertools.product(*(sweep.grid[k] for k in grid_keys))) if grid_keys else [()]
    zip_keys = list(sweep.zip)
    zip_combos = list(zip(*(sweep.zip[k] for k in zip_keys))) if zip_keys else [()]
    seeds: Iterable[int | None] = sweep.seeds if sweep.seeds is not None else (None,)

    points: list[Point] = []
    seen: dict[str, dict] = {}
    for g in grid_combos:
        for z in zip_combos:
            params = dict(zip(grid_keys, g))
            params.update(zip(zip_keys, z))
            for seed in seeds:
                overrides = dict(sweep.set)
                overrides.update(params)
                if seed is not None:
                    overrides["seed"] = seed
                pid = point_id(overrides, params, seed)
                if pid in seen:  # identical overrides (a duplicate) or, astronomically, a hash clash
                    raise InputError(f"{Path(sweep.path).name}: two points get the id {pid}: {_short(overrides)}")
                seen[pid] = overrides
                points.append(Point(id=pid, overrides=overrides, params=params, seed=seed))
    return points


# --------------------------------------------------------------------------------------------------
# Small file helpers
# --------------------------------------------------------------------------------------------------


def _json_default(o: object):
    if hasattr(o, "tolist"):  # numpy scalars and arrays
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    if isinstance(o, (set, tuple)):
        return list(o)
    return str(o)


def _write_atomic(path: Path, text: str) -> None:
    """Write a file that is either absent, the old version or complete: tmp in the same directory,
    fsync, ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _write_json(path: Path, obj: object) -> None:
    _write_atomic(path, json.dumps(obj, indent=2, default=_json_default) + "\n")


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def point_state(run_dir: str | os.PathLike) -> str:
    """What a rerun does with a point directory:

    ``done``        ``.sweep-done`` exists: skip.
    ``analyze``     the run returned 0 (``.sweep-ran``) but the analysis did not finish: resume (the
                    point function only re-analyzes).
    ``failed``      the last attempt failed: start afresh (the directory is cleared first).
    ``interrupted`` a ``checkpoint.h5`` and no recorded failure (Ctrl-C, SIGTERM, a killed worker or
                    Slurm job): resume.
    ``stale``       files but no checkpoint: start afresh.
    ``new``         nothing there yet.
    """
    d = Path(run_dir)
    if (d / DONE_MARKER).is_file():
        return "done"
    if (d / RAN_MARKER).is_file():
        return "analyze"
    status = _read_json(d / STATUS_FILE) or {}
    if status.get("status") == "failed":
        return "failed"
    if (d / "checkpoint.h5").is_file():
        return "interrupted"
    if d.is_dir() and any(p.name != POINT_FILE for p in d.iterdir()):
        return "stale"
    return "new"


# --------------------------------------------------------------------------------------------------
# The point function (runs in a worker: a process-pool process, a Dask worker or this process)
# --------------------------------------------------------------------------------------------------


class PointFailed(Exception):
    """``execute_run`` returned a non-zero exit code."""

    def __init__(self, exit_code: int, message: str = ""):
        super().__init__(exit_code, message)
        self.exit_code = exit_code
        self.message = message or EXIT_NAMES.get(exit_code, f"exit code {exit_code}")

    def __str__(self) -> str:
        return f"{self.message} (exit {self.exit_code})"


def run_point(base_config: str, run_dir: str, overrides: dict[str, Any], threads: int | None = None,
              resume: bool = False, quiet: bool = True) -> dict:
    """Run one point (``drumsim.runner.execute_run``) and analyze it (``drumsim.analysis.analyze_run``);
    return the summary. Raises ``PointFailed`` on a non-zero exit code.

    Module-level and picklable so that process pools and Dask can ship it. The engine is imported
    here, inside the worker, after ``NUMBA_NUM_THREADS`` has been set."""
    from drumsim.analysis import analyze_run
    from drumsim.runner import execute_run

    d = Path(run_dir)
    if not (d / RAN_MARKER).is_file():
        code = execute_run(str(base_config), str(run_dir), dict(overrides), resume=resume, quiet=quiet,
                           threads=threads)
        if code != 0:
            raise PointFailed(int(code))
        _write_atomic(d / RAN_MARKER, time.strftime("%Y-%m-%dT%H:%M:%S") + "\n")
    console = None
    if quiet:
        from rich.console import Console

        console = Console(quiet=True)
    summary = analyze_run(str(run_dir), figures=True, movie=None, console=console)
    return dict(summary) if summary is not None else {}


def _cpu_count() -> int:
    """The cores this process may use (the affinity mask: a Slurm allocation, taskset, a container);
    ``os.cpu_count()`` where there is no affinity call."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _dask_threads() -> int | None:
    """Inside a Dask worker: ``NUMBA_NUM_THREADS`` if the worker's environment sets it, else the cores
    per task slot (``cores // worker nthreads``), so that the worker's tasks do not oversubscribe."""
    if "distributed" not in sys.modules:
        return None
    try:
        from distributed import get_worker

        w = get_worker()
    except (ImportError, ValueError):
        return None
    env = os.environ.get("NUMBA_NUM_THREADS", "")
    if env.strip().isdigit() and int(env) > 0:
        return int(env)
    n = getattr(getattr(w, "state", w), "nthreads", None) or getattr(w, "nthreads", None)
    if not n:
        return None
    return max(1, _cpu_count() // int(n))


def _clear_dir(d: Path) -> None:
    if d.is_dir():
        for p in d.iterdir():
            if p.name == POINT_FILE:
                continue
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()


def _execute_point(point_fn: Callable[..., Any], task: dict) -> dict:
    """Run ``point_fn`` for one point and record the outcome in the point directory. Never raises an
    ``Exception`` (the outcome is the returned dict), so one bad point cannot take the sweep down."""
    d = Path(task["run_dir"])
    t0 = time.time()
    result = {"id": task["id"], "status": "failed", "exit_code": None, "error": None, "elapsed_s": 0.0,
              "resumed": False, "host": socket.gethostname()}
    try:
        state = point_state(d)
        if state == "done":
            result.update(status="done", skipped=True, summary=(_read_json(d / DONE_MARKER) or {}).get("summary"))
            return result
        if state in ("failed", "stale"):
            _clear_dir(d)
        resume = state in ("interrupted", "analyze")
        result["resumed"] = resume
        d.mkdir(parents=True, exist_ok=True)
        _write_json(d / POINT_FILE, {"id": task["id"], "overrides": task["overrides"], "sweep": task.get("sweep")})
        with contextlib.suppress(FileNotFoundError):
            (d / ERROR_LOG).unlink()
        _write_json(d / STATUS_FILE, {"status": "running", "host": result["host"], "pid": os.getpid(),
                                      "started": time.strftime("%Y-%m-%dT%H:%M:%S"), "resume": resume})
        threads = task.get("threads")
        if threads is None:
            threads = _dask_threads()
        out = point_fn(task["base"], str(d), dict(task["overrides"]), threads, resume=resume,
                       quiet=task.get("quiet", True))
        if isinstance(out, bool) or (isinstance(out, int) and out != 0):
            raise PointFailed(int(out))
        summary = out if isinstance(out, dict) else {}
        elapsed = round(time.time() - t0, 3)
        _write_json(d / DONE_MARKER, {"id": task["id"], "overrides": task["overrides"], "summary": summary,
                                      "elapsed_s": elapsed, "host": result["host"],
                                      "finished": time.strftime("%Y-%m-%dT%H:%M:%S")})
        with contextlib.suppress(FileNotFoundError):
            (d / STATUS_FILE).unlink()
        result.update(status="done", exit_code=0, elapsed_s=elapsed, summary=summary)
        return result
    except Exception as e:  # noqa: BLE001 - reported, and the other points go on
        if isinstance(e, PointFailed):
            status = "interrupted" if e.exit_code == 75 else "failed"
            result.update(status=status, exit_code=e.exit_code, error=str(e))
        else:
            result.update(status="failed", exit_code=None, error=f"{type(e).__name__}: {_one_line(e)}"[:500])
            with contextlib.suppress(OSError):
                d.mkdir(parents=True, exist_ok=True)
                (d / ERROR_LOG).write_text(traceback.format_exc(), encoding="utf-8")
        result["elapsed_s"] = round(time.time() - t0, 3)
        with contextlib.suppress(OSError):
            _write_json(d / STATUS_FILE, {"status": result["status"], "exit_code": result["exit_code"],
                                          "error": result["error"], "host": result["host"],
                                          "finished": time.strftime("%Y-%m-%dT%H:%M:%S")})
        return result


# --------------------------------------------------------------------------------------------------
# Executors: one concurrent.futures code path
# --------------------------------------------------------------------------------------------------


class _InlineExecutor(cf.Executor):
    """Runs each call at ``submit`` in this process (``-j 1`` and ``--point``)."""

    def submit(self, fn, /, *args, **kwargs):
        f: cf.Future = cf.Future()
        f.set_running_or_notify_cancel()
        try:
            f.set_result(fn(*args, **kwargs))
        except Exception as e:  # noqa: BLE001
            f.set_exception(e)
        return f


def _init_pool_worker(threads: int) -> None:
    """Process-pool initializer: Numba threads for this worker, before numba is imported; idle workers
    ignore Ctrl-C (a running point gets it through the engine's own handler and checkpoints)."""
    os.environ["NUMBA_NUM_THREADS"] = str(threads)
    if "numba" in sys.modules:  # imported by the re-imported __main__; lower the count instead
        with contextlib.suppress(Exception):
            sys.modules["numba"].set_num_threads(min(threads, sys.modules["numba"].config.NUMBA_NUM_THREADS))
    with contextlib.suppress(ValueError, OSError):
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def pool_threads(jobs: int) -> int:
    """Numba threads per run when ``jobs`` runs share this machine: ``max(1, cores // jobs)``."""
    return max(1, _cpu_count() // max(1, jobs))


@contextlib.contextmanager
def _environ(**values: str):
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class _Backend:
    """An executor factory plus what the driver needs to know about it."""

    def __init__(self, kind: str, jobs: int = 1, scheduler: str | None = None):
        self.kind = kind  # inline | pool | dask
        self.jobs = jobs
        self.scheduler = scheduler
        self.client = None
        self.threads: int | None = pool_threads(jobs) if kind in ("inline", "pool") else None
        if kind == "inline":  # numba is (or will be) imported here: stay within its NUMBA_NUM_THREADS
            env = os.environ.get("NUMBA_NUM_THREADS", "").strip()
            if env.isdigit() and int(env) > 0:
                self.threads = min(self.threads, int(env))
        self.quiet = kind != "inline"
        self.max_in_flight = jobs if kind != "dask" else 1 << 30
        self._env = None

    def describe(self) -> str:
        if self.kind == "dask":
            return f"Dask scheduler {self.scheduler}"
        if self.kind == "pool":
            return f"{self.jobs} local processes × {self.threads} Numba threads"
        return "this process"

    def new_executor(self) -> cf.Executor:
        if self.kind == "inline":
            return _InlineExecutor()
        if self.kind == "pool":
            if self._env is None:  # children inherit it even if __main__ imports numba before the initializer
                self._env = _environ(NUMBA_NUM_THREADS=str(self.threads))
                self._env.__enter__()
            return cf.ProcessPoolExecutor(max_workers=self.jobs, mp_context=multiprocessing.get_context("spawn"),
                                          initializer=_init_pool_worker, initargs=(self.threads,))
        return self.client.get_executor(pure=False)

    def open(self) -> None:
        if self.kind != "dask":
            return
        try:
            import distributed
        except ImportError:
            raise InputError("--scheduler needs Dask: pip install 'drumsim[dask]' (dask[distributed])") from None
        try:
            self.client = distributed.Client(self.scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as e:
            raise InputError(f"--scheduler: cannot connect to {self.scheduler}: {_one_line(e)}") from None

    def close(self) -> None:
        if self.client is not None:
            with contextlib.suppress(Exception):
                self.client.close()
            self.client = None
        if self._env is not None:
            self._env.__exit__(None, None, None)
            self._env = None


def _run_points(tasks: list[dict], backend: _Backend, point_fn: Callable, on_result: Callable[[dict], None]) -> bool:
    """Submit the tasks (at most ``max_in_flight`` at a time) and report each outcome. Returns True if
    the sweep was interrupted (Ctrl-C here, or a point that reported exit 75)."""
    pending = list(tasks)
    pending.reverse()
    in_flight: dict[cf.Future, dict] = {}
    interrupted = False
    executor = backend.new_executor()

    def failed(task: dict, error: str) -> dict:
        return {"id": task["id"], "status": "failed", "exit_code": None, "error": error, "elapsed_s": 0.0}

    def forward() -> None:
        """Pass the stop to the workers as SIGINT: a running point checkpoints and reports exit 75,
        an idle worker ignores it (``_init_pool_worker``)."""
        for proc in list(getattr(executor, "_processes", {}).values()):
            with contextlib.suppress(OSError):
                os.kill(proc.pid, signal.SIGINT)

    old_handlers = {}
    if threading.current_thread() is threading.main_thread():
        def stop(signum, frame):
            raise KeyboardInterrupt(signal.Signals(signum).name)
        for sig in (signal.SIGINT, signal.SIGTERM):
            old_handlers[sig] = signal.signal(sig, stop)

    try:
        while pending or in_flight:
            while pending and not interrupted and len(in_flight) < backend.max_in_flight:
                task = pending.pop()
                try:
                    fut = executor.submit(_execute_point, point_fn, task)
                except cf.BrokenExecutor:
                    pending.append(task)
                    executor = _renew(executor, backend)
                    continue
                in_flight[fut] = task
            if interrupted and not in_flight:
                break
            if not in_flight:
                continue
            done, _ = cf.wait(list(in_flight), return_when=cf.FIRST_COMPLETED)
            broken = False
            for fut in done:
                task = in_flight.pop(fut)
                if fut.cancelled():
                    continue
                exc = fut.exception()
                if exc is None:
                    res = fut.result()
                elif isinstance(exc, cf.BrokenExecutor):
                    broken = True
                    res = failed(task, "the worker process died (see the point's directory; a rerun resumes it)")
                else:
                    res = failed(task, f"{type(exc).__name__}: {_one_line(exc)}"[:500])
                if res.get("status") == "interrupted":
                    interrupted = True
                on_result(res)
            if broken:
                executor = _renew(executor, backend)
    except KeyboardInterrupt:
        interrupted = True
        for fut in list(in_flight):
            if fut.cancel():
                in_flight.pop(fut)
        # a Ctrl-C on a terminal reaches the workers too; a signal to this process alone does not
        forward()
        # the points checkpoint and report exit 75; collect what they report (a second signal is
        # passed on too, and the wait goes on: nothing is left writing behind this process's back)
        while in_flight:
            try:
                for fut in cf.as_completed(list(in_flight)):
                    task = in_flight.pop(fut)
                    if not fut.cancelled() and fut.exception() is None:
                        on_result(fut.result())
            except KeyboardInterrupt:
                forward()
    finally:
        for sig, old in old_handlers.items():
            signal.signal(sig, old)
        with contextlib.suppress(Exception):
            if isinstance(executor, cf.ProcessPoolExecutor):
                executor.shutdown(wait=not in_flight, cancel_futures=True)
            else:
                executor.shutdown(wait=not in_flight)
    return interrupted


def _renew(executor: cf.Executor, backend: _Backend) -> cf.Executor:
    with contextlib.suppress(Exception):
        executor.shutdown(wait=False)
    return backend.new_executor()


# --------------------------------------------------------------------------------------------------
# Aggregation
# --------------------------------------------------------------------------------------------------


def mean_std(values: Iterable[object]) -> tuple[float, float, int]:
    """Mean, sample standard deviation (ddof=1) and count of the finite numbers in ``values``
    (None, NaN, inf, strings and booleans are left out). std is NaN below two values, mean below one."""
    xs = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            continue
        f = float(v)
        if math.isfinite(f):
            xs.append(f)
    n = len(xs)
    if n == 0:
        return math.nan, math.nan, 0
    m = math.fsum(xs) / n
    if n < 2:
        return m, math.nan, n
    var = math.fsum((x - m) ** 2 for x in xs) / (n - 1)
    return m, math.sqrt(var), n


def _scalar_summary(summary: dict | None, prefix: str = "") -> dict[str, Any]:
    """The scalar entries of a summary, nested tables flattened to dotted keys; lists are left out."""
    out: dict[str, Any] = {}
    if not isinstance(summary, dict):
        return out
    for k, v in summary.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_scalar_summary(v, key + "."))
        elif v is None or isinstance(v, (bool, int, float, str)):
            out[key] = v
        elif hasattr(v, "item"):
            with contextlib.suppress(TypeError, ValueError):
                out[key] = v.item()
    if not prefix and "hysteresis" not in out:
        up, down = out.get("omega_cr_up"), out.get("omega_cr_down")
        if isinstance(up, (int, float)) and isinstance(down, (int, float)) and not isinstance(up, bool):
            out["hysteresis"] = float(up) - float(down)
    return out


def _summary_of(run_dir: Path) -> dict | None:
    s = _read_json(run_dir / "analysis" / "summary.json")
    if isinstance(s, dict):
        return s
    done = _read_json(run_dir / DONE_MARKER)
    if isinstance(done, dict) and isinstance(done.get("summary"), dict):
        return done["summary"]
    return None


def _disk_status(run_dir: Path) -> tuple[str, dict]:
    state = point_state(run_dir)
    info = _read_json(run_dir / STATUS_FILE) or {}
    if state == "done":
        return "done", _read_json(run_dir / DONE_MARKER) or {}
    if state == "failed":
        return "failed", info
    if state in ("interrupted", "analyze"):
        return "interrupted", info
    if info.get("status") == "running":
        return "running", info
    return "pending", info


def _fmt(v: object, exact: bool = False) -> str:
    """A cell: short for tables, round-trip exact (``repr``) for the CSV files."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else (repr(v) if exact else format(v, ".6g"))
    if isinstance(v, list):
        return json.dumps(v)
    return str(v)


def aggregate(sweep: Sweep, points: list[Point], out_dir: Path, results: dict[str, dict] | None = None,
              console=None) -> list[dict]:
    """Collect every point's status and summary; write ``summary.csv``, ``stats.csv`` and the figures;
    print a rich table. Returns the rows."""
    results = results or {}
    swept = sweep.swept_keys
    set_keys = [k for k in sweep.set if k not in swept]
    rows: list[dict] = []
    for p in points:
        d = out_dir / "points" / p.id
        status, info = _disk_status(d)
        res = results.get(p.id)
        if res is not None and res.get("status") in ("failed", "interrupted"):
            status, info = res["status"], res
        summary = _summary_of(d) if status == "done" else None
        if summary is None and res is not None and status == "done":
            summary = res.get("summary")
        row = {"id": p.id, "status": status, "seed": p.seed}
        for k in swept:
            row[k] = p.params.get(k)
        for k in set_keys:
            row[k] = p.overrides.get(k)
        row["exit_code"] = info.get("exit_code") if status != "done" else 0
        row["elapsed_s"] = info.get("elapsed_s") if status == "done" else (res or {}).get("elapsed_s")
        row["error"] = info.get("error") if status != "done" else None
        row["_summary"] = _scalar_summary(summary)
        rows.append(row)

    skeys = list(dict.fromkeys(k for r in rows for k in r["_summary"]))
    skeys = [k for k in HEADLINE_KEYS if k in skeys] + sorted(k for k in skeys if k not in HEADLINE_KEYS)
    head = ["id", "status", "seed", *swept, *set_keys, "exit_code", "elapsed_s", "error"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(head + skeys)
    for r in rows:
        w.writerow([_fmt(r.get(k), True) for k in head] + [_fmt(r["_summary"].get(k), True) for k in skeys])
    _write_atomic(out_dir / "summary.csv", buf.getvalue())

    # stats over seeds for each combination of the swept keys
    numeric = [k for k in skeys if any(isinstance(r["_summary"].get(k), (int, float))
                                       and not isinstance(r["_summary"].get(k), bool) for r in rows)]
    groups = _group(rows, swept)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([*swept, "n_points", "n_done", *[f"{k}_{s}" for k in numeric for s in ("mean", "std", "n")]])
    for combo, members in groups:
        cells = [_fmt(v, True) for v in combo] + [len(members), sum(m["status"] == "done" for m in members)]
        for k in numeric:
            m, s, n = mean_std(r["_summary"].get(k) for r in members if r["status"] == "done")
            cells += [_fmt(m, True), _fmt(s, True), n]
        w.writerow(cells)
    _write_atomic(out_dir / "stats.csv", buf.getvalue())

    for key in sweep.plot.keys:
        plot_key(sweep, rows, key, out_dir / "figures" / f"{key}_vs_{sweep.plot.x}.png")

    if console is not None:
        _print_table(console, sweep, rows, skeys, groups)
    return rows


def _group(rows: list[dict], keys: list[str]) -> list[tuple[tuple, list[dict]]]:
    out: dict[str, tuple[tuple, list[dict]]] = {}
    for r in rows:
        combo = tuple(r.get(k) for k in keys)
        out.setdefault(_canonical(list(combo)), (combo, []))[1].append(r)
    return list(out.values())


def _num(v: object) -> float:
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        return math.nan
    return float(v)


def plot_key(sweep: Sweep, rows: list[dict], key: str, path: Path) -> Path:
    """``key`` against ``sweep.plot.x``: mean ± std over seeds (error bars), each seed a faint dot; one
    line per combination of the other swept keys. With x = seed: each seed's value, the mean and a
    ±std band."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.0, 4.2), layout="constrained")
    ax = fig.add_subplot()
    x = sweep.plot.x
    done = [r for r in rows if r["status"] == "done"]
    any_data = False
    if x == "seed":
        for combo, members in _group(done, sweep.swept_keys):
            xs = [r["seed"] for r in members]
            ys = [_num(r["_summary"].get(key)) for r in members]
            m, s, n = mean_std(ys)
            label = _combo_label(sweep.swept_keys, combo) or None
            line = ax.plot(xs, ys, "o", label=label)[0]
            if n:
                any_data = True
                ax.axhline(m, color=line.get_color(), lw=1)
                if n > 1:
                    ax.axhspan(m - s, m + s, color=line.get_color(), alpha=0.15, lw=0)
                    ax.set_title(f"{key}: {m:.4g} ± {s:.3g} (n={n}, std over seeds)", fontsize=10)
        ax.set_xticks(sorted({r["seed"] for r in done}) or [0])
    else:
        others = [k for k in sweep.swept_keys if k != x]
        xvals = list({_canonical(r[x]): r[x] for r in rows}.values())
        numeric_x = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in xvals)
        if numeric_x:
            xvals.sort()
        pos = {_canonical(v): (v if numeric_x else i) for i, v in enumerate(xvals)}
        for combo, members in _group(done, others):
            by_x = _group(members, [x])
            pts = []
            for (xv,), ms in by_x:
                xp = pos[_canonical(xv)]
                ys = [_num(r["_summary"].get(key)) for r in ms]
                m, s, n = mean_std(ys)
                if n:
                    pts.append((xp, m, 0.0 if math.isnan(s) else s, n))
                ax.plot([xp] * len(ys), ys, ".", color="0.6", ms=4, zorder=1)
            pts.sort(key=lambda t: t[0])
            if pts:
                any_data = True
                ax.errorbar([t[0] for t in pts], [t[1] for t in pts], yerr=[t[2] for t in pts], fmt="o-",
                            capsize=3, label=_combo_label(others, combo) or None, zorder=2)
        if not numeric_x:
            ax.set_xticks(range(len(xvals)), [_fmt(v) for v in xvals])
    ax.set_xlabel(x)
    ax.set_ylabel(key)
    if not any_data:
        ax.text(0.5, 0.5, f"no finite {key} in any finished point", ha="center", va="center",
                transform=ax.transAxes)
    if ax.get_legend_handles_labels()[1]:
        ax.legend(fontsize=8)
    fig.suptitle(f"sweep {sweep.name}" + ("" if x == "seed" else "  (mean ± std over seeds)"), fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".png", dir=path.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=120)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def _combo_label(keys: list[str], combo: tuple) -> str:
    return ", ".join(f"{k.rsplit('.', 1)[-1]}={_fmt(v)}" for k, v in zip(keys, combo))


_STATUS_STYLE = {"done": "green", "failed": "bold red", "interrupted": "yellow", "running": "cyan",
                 "pending": "dim"}


def _print_table(console, sweep: Sweep, rows: list[dict], skeys: list[str], groups) -> None:
    from rich.markup import escape
    from rich.table import Table

    plotted = [k for k in sweep.plot.keys if k in skeys]
    shown = list(dict.fromkeys(plotted + [k for k in TABLE_KEYS if k in skeys] + skeys))[:max(4, len(plotted))]
    table = Table(title=f"sweep {escape(sweep.name)}: {len(rows)} points", title_justify="left")
    table.add_column("id", no_wrap=True, min_width=min(40, max(len(r["id"]) for r in rows)))
    table.add_column("status", no_wrap=True)
    for k in shown:
        table.add_column(escape(k), justify="right", overflow="fold")
    for r in rows:
        status = r["status"]
        cells = [escape(r["id"]), f"[{_STATUS_STYLE.get(status, '')}]{status}[/]"]
        cells += [_fmt(r["_summary"].get(k)) for k in shown]
        table.add_row(*cells)
    console.print(table)

    if len(rows) > len(groups):
        st = Table(title="mean ± std over seeds", title_justify="left")
        for k in sweep.swept_keys:
            st.add_column(escape(k), justify="right", no_wrap=True)
        st.add_column("n", justify="right", no_wrap=True)
        for k in shown:
            st.add_column(escape(k), justify="right", overflow="fold")
        for combo, members in groups:
            ok = [m for m in members if m["status"] == "done"]
            cells = [_fmt(v) for v in combo] + [f"{len(ok)}/{len(members)}"]
            for k in shown:
                m, s, n = mean_std(r["_summary"].get(k) for r in ok)
                if n > 1 and s <= 1e-12 * abs(m):
                    s = 0.0
                cells.append("" if n == 0 else (f"{m:.4g}" if n == 1 else f"{m:.4g} ± {s:.2g}"))
            st.add_row(*cells)
        console.print(st)


# --------------------------------------------------------------------------------------------------
# Driver
# --------------------------------------------------------------------------------------------------


def _select_point(points: list[Point], point: str) -> Point:
    for p in points:
        if p.id == point:
            return p
    if point.isdigit() and int(point) < len(points):
        return points[int(point)]
    raise InputError(f"--point: no point {point!r} in this sweep (see --list; an id or a 0-based index "
                     f"below {len(points)})")


def run_sweep(sweep_path: str | os.PathLike, out_dir: str | os.PathLike | None = None, jobs: int = 1,
              scheduler: str | None = None, console=None, point: str | None = None, list_only: bool = False,
              point_fn: Callable[..., Any] | None = None, aggregate_only: bool = False) -> int:
    """Run a sweep; the engine behind ``drumsim sweep`` (options in the module docstring).

    ``sweep_path``  the sweep file (DESIGN §7).
    ``out_dir``     default ``results/sweeps/<name>``.
    ``jobs``        ``-j``: local worker processes (1: this process).
    ``scheduler``   ``--scheduler``: a Dask scheduler address; overrides ``jobs``.
    ``point``       ``--point``: run only this point (id or 0-based index) here; returns its exit code
                    (0, 1, 2 or 75) and does not aggregate.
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
        return 0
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
            return 75 if interrupted else 0
        if res["status"] == "done":
            return 0
        if res["status"] == "interrupted":
            return 75
        code = res.get("exit_code")
        return code if isinstance(code, int) and code not in (0, 75) else 1

    rows = aggregate(sweep, points, out, results, console=console)
    failed = [r for r in rows if r["status"] == "failed"]
    not_done = [r for r in rows if r["status"] != "done"]
    console.print(f"summary: {escape(str(out / 'summary.csv'))}; figures: "
                  f"{escape(str(out / 'figures'))}")
    if failed:
        console.print(f"[bold red]{len(failed)} of {len(rows)} points failed:[/] "
                      + ", ".join(escape(r["id"]) for r in failed))
        return 1
    if interrupted or not_done:
        console.print(f"[yellow]interrupted: {len(not_done)} of {len(rows)} points not done; rerun to resume[/]")
        return 75
    console.print(f"[green]all {len(rows)} points done[/]")
    return 0

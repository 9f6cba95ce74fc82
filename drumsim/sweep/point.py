"""Running one point (in a worker: a process-pool process, a Dask worker or this process)."""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import time
import traceback
from pathlib import Path
from typing import Any, Callable

from drumsim.errors import EXIT_INTERRUPTED, EXIT_NAMES, EXIT_OK

from .files import (
    DONE_MARKER,
    ERROR_LOG,
    POINT_FILE,
    RAN_MARKER,
    STATUS_FILE,
    _read_json,
    _write_json,
    atomic_write,
    point_state,
)
from .spec import _one_line

__all__ = ["EXIT_NAMES", "PointFailed", "run_point"]  # EXIT_NAMES re-exported from drumsim.errors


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
        atomic_write(d / RAN_MARKER, time.strftime("%Y-%m-%dT%H:%M:%S") + "\n")
    console = None
    if quiet:
        from rich.console import Console

        console = Console(quiet=True)
    summary = analyze_run(str(run_dir), figures=True, movie=None, console=console)
    return dict(summary) if summary is not None else {}


def _clear_dir(d: Path) -> None:
    """Start a failed or stale point afresh: everything but point.json and the lock (the caller
    holds the directory's lock)."""
    from drumsim.io.rundir import LOCK_NAME

    if d.is_dir():
        for p in d.iterdir():
            if p.name in (POINT_FILE, LOCK_NAME):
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
    lock = None
    try:
        if stop_requested():      # the sweep was stopped while this worker started: run nothing
            result.update(status="interrupted", exit_code=EXIT_INTERRUPTED, error="stopped before it started")
            return result
        # the point's directory is locked before anything in it is read or cleared (one writer: a
        # second sweep on the same directory is refused here and touches nothing); the run inside
        # takes the same lock again (RunLock is re-entrant in this thread)
        from drumsim.errors import InputError
        from drumsim.io.rundir import RunLock

        d.mkdir(parents=True, exist_ok=True)
        try:
            lock = RunLock(d).acquire()
        except InputError as exc:
            result.update(status="failed", exit_code=2, error=str(exc), busy=True)
            return result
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
        threads = task.get("threads")      # None: the point's run.threads
        out = point_fn(task["base"], str(d), dict(task["overrides"]), threads, resume=resume,
                       quiet=task.get("quiet", True))
        if isinstance(out, bool) or (isinstance(out, int) and out != EXIT_OK):
            raise PointFailed(int(out))
        summary = out if isinstance(out, dict) else {}
        elapsed = round(time.time() - t0, 3)
        _write_json(d / DONE_MARKER, {"id": task["id"], "overrides": task["overrides"], "summary": summary,
                                      "elapsed_s": elapsed, "host": result["host"],
                                      "finished": time.strftime("%Y-%m-%dT%H:%M:%S")})
        with contextlib.suppress(FileNotFoundError):
            (d / STATUS_FILE).unlink()
        result.update(status="done", exit_code=EXIT_OK, elapsed_s=elapsed, summary=summary)
        return result
    except Exception as e:  # noqa: BLE001 - reported, and the other points go on
        if isinstance(e, PointFailed):
            status = "interrupted" if e.exit_code == EXIT_INTERRUPTED else "failed"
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
    finally:
        if lock is not None:
            lock.release()


def stop_requested() -> bool:
    """True when this process was asked to stop by its sweep (drumsim.sweep.pool)."""
    from .pool import worker_stop_requested

    return worker_stop_requested()

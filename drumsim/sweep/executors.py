"""Executors: one ``concurrent.futures`` code path for this process, a local pool and Dask."""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import signal
import threading
from typing import Callable

from .dask_backend import connect
from .point import _execute_point
from .pool import PoolWorkers, _environ, forward_stop, new_pool, pool_threads
from .spec import _one_line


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


class _Backend:
    """An executor factory plus what the driver needs to know about it."""

    def __init__(self, kind: str, jobs: int = 1, scheduler: str | None = None):
        self.kind = kind  # inline | pool | dask
        self.jobs = jobs
        self.scheduler = scheduler
        self.client = None
        # each point runs on its own config's run.threads (1 by default: the serial path), whatever
        # -j and the machine: a point's round-off, hence its result, must not depend on how the
        # sweep was spread (issue 22). The pool's workers may use every core (NUMBA_NUM_THREADS);
        # a point with run.threads > 1 under -j > 1 shares them (the sweep says so).
        self.threads: int | None = None
        self.worker_threads = pool_threads(1)
        self.quiet = kind != "inline"
        self.max_in_flight = jobs if kind != "dask" else 1 << 30
        self._env = None
        self.workers: PoolWorkers | None = None  # the current pool's workers (kind "pool")

    def describe(self) -> str:
        if self.kind == "dask":
            return f"Dask scheduler {self.scheduler}"
        if self.kind == "pool":
            return f"{self.jobs} local processes, each point on its run.threads Numba threads"
        return "this process"

    def new_executor(self) -> cf.Executor:
        if self.kind == "inline":
            return _InlineExecutor()
        if self.kind == "pool":
            if self._env is None:  # children inherit it even if __main__ imports numba before the initializer
                self._env = _environ(NUMBA_NUM_THREADS=str(self.worker_threads))
                self._env.__enter__()
            if self.workers is not None:
                self.workers.close()
            executor, self.workers = new_pool(self.jobs, self.worker_threads)
            return executor
        return self.client.get_executor(pure=False)

    def open(self) -> None:
        if self.kind != "dask":
            return
        self.client = connect(self.scheduler)

    def close(self) -> None:
        if self.client is not None:
            with contextlib.suppress(Exception):
                self.client.close()
            self.client = None
        if self._env is not None:
            self._env.__exit__(None, None, None)
            self._env = None
        if self.workers is not None:
            self.workers.close()
            self.workers = None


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
        forward_stop(backend.workers)  # local pool only: Dask workers are not our children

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

"""The local process pool: Numba threads per worker, and which workers a stop is passed to."""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing
import os
import signal
import sys


def _cpu_count() -> int:
    """The cores this process may use (the affinity mask: a Slurm allocation, taskset, a container);
    ``os.cpu_count()`` where there is no affinity call."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


# the pool's stop event in a worker process (set by _init_pool_worker)
_STOP_EVENT = None


def worker_stop_requested() -> bool:
    """True in a pool worker whose sweep was stopped (the pool's stop event is set). The run's loop
    asks it between chunks (drumsim.runner), so a stop is not lost while a point starts: a SIGINT
    that arrives while the run compiles, before its handler is installed, is ignored."""
    return _STOP_EVENT is not None and _STOP_EVENT.is_set()


def _init_pool_worker(threads: int, pids=None, stop=None) -> None:
    """Process-pool initializer: idle workers ignore Ctrl-C (a running point gets it through the
    engine's own handler and checkpoints), Numba threads for this worker before numba is imported,
    the pool's stop event; then the worker reports its pid on ``pids`` (a queue of
    :class:`PoolWorkers`) so that a stop can reach it: only once SIGINT is ignored, so that the
    stop cannot kill a worker that is still starting."""
    global _STOP_EVENT
    with contextlib.suppress(ValueError, OSError):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ["NUMBA_NUM_THREADS"] = str(threads)
    if "numba" in sys.modules:  # imported by the re-imported __main__; lower the count instead
        with contextlib.suppress(Exception):
            sys.modules["numba"].set_num_threads(min(threads, sys.modules["numba"].config.NUMBA_NUM_THREADS))
    _STOP_EVENT = stop
    if pids is not None:
        pids.put(os.getpid())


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


class PoolWorkers:
    """The pids of one process pool's workers, as each worker reports it from the pool's initializer.

    ``ProcessPoolExecutor`` has no public list of its processes (only the private ``_processes``), so
    the workers tell us themselves; a pid is signalled only while it is a live child of this process
    (``multiprocessing.active_children``), so a worker that died is never confused with whatever
    process the system later gives its pid."""

    def __init__(self, ctx) -> None:
        self.queue = ctx.SimpleQueue()
        self.stop = ctx.Event()      # set on a stop: workers that start later see it too
        self._pids: set[int] = set()

    def live_pids(self) -> list[int]:
        while not self.queue.empty():
            self._pids.add(self.queue.get())
        alive = {p.pid for p in multiprocessing.active_children()}
        return sorted(self._pids & alive)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.queue.close()


def new_pool(jobs: int, threads: int) -> tuple[cf.ProcessPoolExecutor, PoolWorkers]:
    """A spawn-context pool of ``jobs`` workers with ``threads`` Numba threads each, and its workers."""
    ctx = multiprocessing.get_context("spawn")
    workers = PoolWorkers(ctx)
    pool = cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_init_pool_worker,
                                  initargs=(threads, workers.queue, workers.stop))
    return pool, workers


def forward_stop(workers: PoolWorkers | None) -> None:
    """Pass a stop to the pool's workers: the pool's stop event (a worker that is still starting, or
    a point that has not yet installed its handler, sees it) and SIGINT: a running point checkpoints
    and reports exit 75, an idle worker ignores it (``_init_pool_worker``)."""
    if workers is None:
        return
    workers.stop.set()
    for pid in workers.live_pids():
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGINT)

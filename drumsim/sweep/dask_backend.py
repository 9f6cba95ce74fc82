"""The Dask backend: Numba threads inside a Dask worker, and the connection to a scheduler."""

from __future__ import annotations

import os
import sys

from drumsim.errors import InputError

from .pool import _cpu_count
from .spec import _one_line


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


def connect(scheduler: str):
    """A ``distributed.Client`` on ``scheduler``; Dask is imported only here. ``InputError`` when Dask
    is not installed or the scheduler cannot be reached."""
    try:
        import distributed
    except ImportError:
        raise InputError("--scheduler needs Dask: pip install 'drumsim[dask]' (dask[distributed])") from None
    try:
        return distributed.Client(scheduler, timeout="20s")
    except (OSError, TimeoutError, ValueError) as e:
        raise InputError(f"--scheduler: cannot connect to {scheduler}: {_one_line(e)}") from None

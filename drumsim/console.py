"""The console drumsim prints to: rich on a terminal; full-width, unwrapped lines when not one
(Slurm logs, Make, ``| tee``), where rich would otherwise cut tables at 80 columns."""

from __future__ import annotations

import os
from pathlib import Path

from rich.console import Console

BATCH_WIDTH = 200   # columns of a table when the output is not a terminal


def make_console(**kwargs) -> Console:
    """A rich Console; when it does not write to a terminal (and no width is given), one of
    BATCH_WIDTH columns that does not wrap long lines."""
    c = Console(**kwargs)
    if not c.is_terminal and "width" not in kwargs:
        c = Console(width=BATCH_WIDTH, soft_wrap=True, **kwargs)
    return c


def kernels_cached() -> bool:
    """Whether Numba's disk cache for this drumsim source already holds compiled kernels (False:
    the first run compiles them, about a minute)."""
    d = os.environ.get("NUMBA_CACHE_DIR")
    if not d or not Path(d).is_dir():
        return False
    return any(Path(d).rglob("*.nbi"))

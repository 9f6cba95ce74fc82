"""The console drumsim prints to: rich on a terminal; full-width, unwrapped lines when not one
(Slurm logs, Make, ``| tee``), where rich would otherwise cut tables at 80 columns."""

from __future__ import annotations

from rich.console import Console

BATCH_WIDTH = 200   # columns of a table when the output is not a terminal


def make_console(**kwargs) -> Console:
    """A rich Console; when it does not write to a terminal (and no width is given), one of
    BATCH_WIDTH columns that does not wrap long lines."""
    c = Console(**kwargs)
    if not c.is_terminal and "width" not in kwargs:
        c = Console(width=BATCH_WIDTH, soft_wrap=True, **kwargs)
    return c

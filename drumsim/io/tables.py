"""CSV tables of a run or sweep directory, with their units beside them (docs/RUNDIR.md, "Tables").

A table ``NAME.csv`` keeps one header row and plain values, so that ``pandas.read_csv`` and
``numpy.genfromtxt(names=True)`` read numeric columns as numbers. Its units go in a sidecar
``NAME.units.csv`` with the columns ``column,unit,description``, one row per column of the table,
the unit in the H5MD grammar of the trajectory (``cm s-1``, ``degree``; ``1`` for a dimensionless
number, empty for text). Read both with::

    df = pandas.read_csv("stages.csv")
    units = pandas.read_csv("stages.units.csv", index_col="column", keep_default_na=False)["unit"]

Columns that hold one value in every row (the constants of a sweep's statistics, say) are better
written once: :func:`split_constant_columns` takes them out of the table, and the caller writes
them into ``NAME.constants.csv`` (``column,value``) instead.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

from .atomic import atomic_write_text

__all__ = ["csv_text", "units_path", "write_table", "split_constant_columns"]


def csv_text(header, rows) -> str:
    """The CSV text (``\\n`` line ends) of ``header`` and ``rows`` (sequences of cells)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue()


def units_path(path) -> Path:
    """``DIR/NAME.csv`` → ``DIR/NAME.units.csv``."""
    path = Path(path)
    return path.with_name(path.stem + ".units.csv")


def write_table(path, header, rows, units: dict, descriptions: dict | None = None) -> Path:
    """Write ``path`` (header + rows) and its units sidecar, both atomically. ``units``: column →
    unit string (every column must have an entry; "" for text); ``descriptions``: column → text."""
    header = list(header)
    missing = [c for c in header if c not in units]
    if missing:
        raise ValueError(f"no unit for column(s) {missing}")
    descriptions = descriptions or {}
    sidecar = csv_text(("column", "unit", "description"),
                       ((c, units[c] or "", descriptions.get(c, "")) for c in header))
    atomic_write_text(units_path(path), sidecar)
    return atomic_write_text(path, csv_text(header, rows))


def split_constant_columns(header, rows, keep=()):
    """Take out the columns whose cells are equal in every row (with at least two rows).

    Returns ``(header, rows, constants)``: the remaining columns, the rows without the constant
    cells, and {column: value} of the columns taken out. Columns in ``keep`` always stay (the keys
    a reader joins on). With fewer than two rows nothing is constant."""
    header = list(header)
    rows = [list(r) for r in rows]
    if len(rows) < 2:
        return header, rows, {}
    constant = [j for j, c in enumerate(header)
                if c not in keep and all(r[j] == rows[0][j] for r in rows)]
    constants = {header[j]: rows[0][j] for j in constant}
    kept = [j for j in range(len(header)) if j not in set(constant)]
    return [header[j] for j in kept], [[r[j] for j in kept] for r in rows], constants

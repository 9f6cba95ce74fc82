"""The files a sweep keeps in a point directory (markers, status) and the one atomic writer."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from drumsim.io.atomic import atomic_write_bytes

DONE_MARKER = ".sweep-done"
RAN_MARKER = ".sweep-ran"
STATUS_FILE = ".sweep-status.json"
POINT_FILE = "point.json"
ERROR_LOG = "sweep-error.log"


def _json_default(o: object):
    if hasattr(o, "tolist"):  # numpy scalars and arrays
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    if isinstance(o, (set, tuple)):
        return list(o)
    return str(o)


def atomic_write(path: Path, data: str | bytes) -> None:
    """Write a file that is either absent, the old version or complete (``drumsim.io.atomic``: tmp
    in the same directory, fsync, ``os.replace``, fsync of the directory). Text is written as UTF-8
    without newline translation. The sweep's only writer of files other than the runs' own."""
    atomic_write_bytes(path, data.encode("utf-8") if isinstance(data, str) else bytes(data))


def _write_json(path: Path, obj: object) -> None:
    atomic_write(path, json.dumps(obj, indent=2, default=_json_default) + "\n")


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
    if d.is_dir() and any(p.name not in (POINT_FILE, ".drumsim.lock") for p in d.iterdir()):
        return "stale"
    return "new"

"""The one atomic file write of drumsim (docs/RUNDIR.md, "Atomic writes").

Every file of a run directory is written to a temporary name in the same directory, flushed and
fsynced, ``os.replace``d onto its final name, and then the directory is fsynced, so a kill at any
moment leaves either the old file or the new one, never a partial one. Only the temporary file can
be partial; the next write of the same file truncates or removes it.

* :func:`atomic_write_bytes`, :func:`atomic_write_text`: a whole file from memory.
* :func:`atomic_path`: a context manager yielding a temporary path for writers that want a file
  name (matplotlib, h5py, an external tool); on success the file is moved into place.
* :func:`atomic_h5_file`: a context manager yielding an ``h5py.File`` open for writing.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

__all__ = ["atomic_write_bytes", "atomic_write_text", "atomic_path", "atomic_h5_file", "fsync_path",
           "tmp_name"]


def fsync_path(path) -> None:
    """fsync a file or a directory by path (directories: makes a rename in it durable)."""
    fd = os.open(os.fspath(path), os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def tmp_name(path) -> str:
    """The temporary name of ``path`` while it is being written: ``path + ".tmp"`` in the same
    directory (same filesystem, so the rename is atomic). Fixed, not per process: a file has one
    writer (the run lock sees to that), and a stale one is overwritten by the next write."""
    return os.fspath(path) + ".tmp"


def _commit(tmp: str, path: str, fault_point=None) -> None:
    fsync_path(tmp)
    if fault_point:
        from .rundir import fault

        fault(fault_point)
    os.replace(tmp, path)
    fsync_path(os.path.dirname(os.path.abspath(path)))


def _discard(tmp: str) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.unlink(tmp)


@contextlib.contextmanager
def atomic_path(path, fault_point=None):
    """Yield the temporary path (str) to write ``path`` through; on success it is fsynced and moved
    onto ``path`` and the directory fsynced. If the body raises, the temporary file is removed and
    ``path`` is untouched. Parent directories are created."""
    path = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = tmp_name(path)
    try:
        yield tmp
        _commit(tmp, path, fault_point)
    except BaseException:
        _discard(tmp)
        raise


def atomic_write_bytes(path, data: bytes, fault_point=None) -> Path:
    """Write ``data`` to ``path`` atomically (module docstring); returns ``Path(path)``."""
    with atomic_path(path, fault_point) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
    return Path(path)


def atomic_write_text(path, text: str, fault_point=None) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns ``Path(path)``."""
    return atomic_write_bytes(path, text.encode("utf-8"), fault_point)


@contextlib.contextmanager
def atomic_h5_file(path, fault_point=None):
    """Yield an ``h5py.File`` open for writing at the temporary name; on success it is closed,
    fsynced and moved onto ``path`` (closing writes the last metadata, so the fsync after the close
    covers the whole file). If the body raises, the temporary file is removed and ``path`` is
    untouched. ``fault_point``: a name for the crash tests (drumsim.io.rundir.fault), hit between
    the fsync and the rename."""
    import h5py

    with atomic_path(path, fault_point) as tmp:
        f = h5py.File(tmp, "w")  # "w" truncates a stale .tmp left by a killed writer
        try:
            yield f
            _write_fault(path)
        except BaseException:
            # the write failed (EFBIG, EIO, EDQUOT, …): closing flushes again and fails again;
            # the temporary file is discarded, so only the first error is worth reporting
            with contextlib.suppress(Exception):
                f.close()
            raise
        try:
            f.close()
        except (RuntimeError, ValueError) as exc:   # h5py reports a failed flush at close so
            raise OSError(_errno_of(exc), " ".join(str(exc).split()), tmp) from None


def _errno_of(exc) -> int | None:
    """The errno an HDF5 error message names (``errno = 27``), or None."""
    import re

    m = re.search(r"errno = (\d+)", str(exc))
    return int(m.group(1)) if m else None


def _write_fault(path) -> None:
    """Fault injection (drumsim.io.rundir.fault): an OSError while writing a segment, a checkpoint
    or the trajectory, after the data went in and before the file is closed."""
    if not os.environ.get("DRUMSIM_FAULT"):
        return
    from .rundir import fault

    name = os.path.basename(os.fspath(path))
    kind = ("segment" if name.startswith("seg-") else "checkpoint" if name.startswith("checkpoint")
            else "trajectory" if name == "trajectory.h5" else name)
    fault(kind, path)

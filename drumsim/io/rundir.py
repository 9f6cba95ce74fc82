"""The run directory's promises (docs/RELIABILITY.md): one writer at a time, a finished run never
overwritten by accident, no leftovers after a resume, no write started without the room for it.

- ``RunLock``: an exclusive POSIX record lock (``fcntl.lockf``, which NFS carries through its lock
  manager where HDF5's own file locking is off) on ``RUN/.drumsim.lock``, held for the run's
  lifetime. The file names the owner (pid, host, start time); a second writer is refused with
  that name. The kernel drops the lock when its owner dies, so a lock file that still names an
  owner while the lock is free is stale: it is taken over, and the takeover is reported.
- ``OUTPUTS``: every file or folder drumsim writes in a run directory. A fresh run refuses a
  directory holding any of them unless told to overwrite, and then removes them first.
- ``remove_leftovers``: the ``.tmp`` files a kill can leave behind.
- ``ensure_space``: refuse a write (exit 1, one line) when the file system lacks the room for it,
  before HDF5 starts writing: a full disk in the middle of an HDF5 write can crash the library.
"""

from __future__ import annotations

import datetime
import errno
import fcntl
import os
import shutil
import signal
import socket
from pathlib import Path

from ..config import Config, config_from_text
from ..errors import InputError, RunFailed

LOCK_NAME = ".drumsim.lock"
# what `drumsim run` and `drumsim analyze` write in RUN/ (docs/RUNDIR.md and docs/RELIABILITY.md)
OUTPUTS = ("config.toml", "trajectory.h5", "checkpoint.h5", "failed-state.h5", "segments", "analysis",
           "trajectory.xdmf", "trajectory-last.xdmf", "trajectory-polygons.h5", "log.txt", "run.json",
           "checkpoints")
# room kept free beyond a write's own size (bytes): HDF5 metadata, the directory, other writers
SPACE_MARGIN = 1 << 20


def existing_outputs(run_dir: Path) -> list[str]:
    """The drumsim outputs present in ``run_dir`` (also their ``.tmp`` leftovers)."""
    if not run_dir.is_dir():
        return []
    present = []
    for name in OUTPUTS:
        if (run_dir / name).exists() or (run_dir / (name + ".tmp")).exists():
            present.append(name)
    return present


def remove_outputs(run_dir: Path) -> None:
    """Remove every drumsim output of ``run_dir`` (``--overwrite``), not the lock."""
    for name in OUTPUTS:
        for p in (run_dir / name, run_dir / (name + ".tmp")):
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            elif p.exists() or p.is_symlink():
                p.unlink()


def remove_leftovers(run_dir: Path) -> list[str]:
    """Remove the ``.tmp`` files of the run directory, of its segments and of its kept checkpoints
    (a kill's leftovers); returns their names."""
    gone = []
    for d in (run_dir, run_dir / "segments", run_dir / "checkpoints"):
        if d.is_dir():
            for p in d.iterdir():
                if p.name.endswith(".tmp") and p.is_file():
                    p.unlink()
                    gone.append(str(p.relative_to(run_dir)))
    return gone


def ensure_space(path, nbytes: int, what: str) -> None:
    """Raise RunFailed (one line) when the file system of ``path`` has less than ``nbytes`` plus
    SPACE_MARGIN free."""
    d = os.fspath(path)
    while not os.path.isdir(d):
        d = os.path.dirname(d) or "."
    free = shutil.disk_usage(d).free
    need = int(nbytes) + SPACE_MARGIN
    if free < need:
        raise RunFailed(f"no space left for {what} in {d}: it needs about {need / 1e6:.1f} MB and "
                        f"{free / 1e6:.1f} MB are free")


class RunLock:
    """Exclusive lock on a run directory for one writer (see the module docstring).

    ``acquire()`` raises InputError naming the owner when another live process holds it; after it,
    ``took_over`` is the description of a dead owner whose lock file was left behind (or None).
    """

    def __init__(self, run_dir: Path):
        self.path = Path(run_dir) / LOCK_NAME
        self._fd = None
        self.took_over = None

    def acquire(self) -> "RunLock":
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise InputError(f"run directory {self.path.parent}: cannot create its lock file "
                             f"({exc.strerror})") from None
        try:
            fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            owner = _read(fd)
            os.close(fd)
            if exc.errno in (errno.EACCES, errno.EAGAIN):
                raise InputError(f"run directory {self.path.parent} is in use by {owner or 'another process'}; "
                                 f"one writer per run directory") from None
            raise InputError(f"run directory {self.path.parent}: cannot lock {self.path.name} "
                             f"({exc.strerror})") from None
        old = _read(fd)
        if old:
            self.took_over = old
        me = (f"pid {os.getpid()} on host {socket.gethostname()} "
              f"(since {datetime.datetime.now().astimezone().isoformat(timespec='seconds')})")
        os.ftruncate(fd, 0)
        os.pwrite(fd, me.encode(), 0)
        os.fsync(fd)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            os.ftruncate(self._fd, 0)     # an empty lock file: nobody owns the directory
            fcntl.lockf(self._fd, fcntl.LOCK_UN)
        finally:
            os.close(self._fd)
            self._fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()
        return False


def _read(fd) -> str:
    try:
        return os.pread(fd, 4096, 0).decode(errors="replace").strip()
    except OSError:
        return ""


def fault(point: str) -> None:
    """Fault injection for the tests (docs/RELIABILITY.md): SIGKILL this process at the named write
    step when the environment variable DRUMSIM_FAULT names it. A no-op otherwise."""
    if os.environ.get("DRUMSIM_FAULT") == point:
        os.kill(os.getpid(), signal.SIGKILL)


CHECKPOINT = "checkpoint.h5"   # RUN/checkpoint.h5: the state --resume, --from and from_run start from


def config_hash(text: str) -> str:
    """The hash of a run's resolved config.toml (run.json, checkpoints, --from provenance)."""
    import hashlib

    return hashlib.sha256(text.encode()).hexdigest()[:16]


def read_run_config(run_dir: Path) -> Config:
    """The resolved config.toml of a run directory, validated (exit 2 and one line when it is not)."""
    cfile = Path(run_dir) / "config.toml"
    try:
        text = cfile.read_text(encoding="utf-8")
        return config_from_text(text)
    except InputError as exc:
        raise InputError(f"{cfile}: {exc}") from None
    except (UnicodeDecodeError, ValueError) as exc:   # tomllib.TOMLDecodeError is a ValueError
        raise InputError(f"{cfile} is not a valid drumsim config ({str(exc).splitlines()[0]})") from None
    except OSError as exc:
        raise InputError(f"{cfile}: unreadable ({exc.strerror})") from None

"""The run directory's promises (docs/RELIABILITY.md): one writer at a time, a finished run never
overwritten by accident, no leftovers after a resume, no write started without the room for it.

- ``RunLock``: an exclusive POSIX record lock (``fcntl.lockf``, which NFS carries through its lock
  manager where HDF5's own file locking is off) on ``RUN/.drumsim.lock``, held for the run's
  lifetime, plus a ``flock`` on the directory itself where the file system has one (so a lock
  file deleted by hand during a run lets no second writer in). It is taken before any file of the
  run directory is read, cleared or removed. The lock file is opened with ``O_NOFOLLOW`` and must
  be a regular file with one link (a symlink or a hard link to another file is refused, never
  truncated). The file names the owner (pid, host, start time); a second writer is refused with
  that name. The kernel drops the lock when its owner dies, so a lock file that still names an
  owner while the lock is free is stale: it is taken over, and the takeover is reported.
- ``OUTPUTS``: every file or folder drumsim writes in a run directory. A fresh run refuses a
  directory holding any of them unless told to overwrite, and then removes the files drumsim
  wrote (``remove_outputs``: in ``analysis/``, ``segments/``, ``checkpoints/`` only drumsim's own
  names; a folder that still holds the user's files stays).
- ``interrupted_start``: a directory that a kill left before the run's first checkpoint (run.json
  of one start, no checkpoint, at most the first segment): a fresh run or ``--resume`` restarts it
  without ``--overwrite``.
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
import stat
import threading
import time
from pathlib import Path

from ..config import Config, config_from_text
from ..errors import InputError, RunFailed

LOCK_NAME = ".drumsim.lock"
# what `drumsim run` and `drumsim analyze` write in RUN/ (docs/RUNDIR.md and docs/RELIABILITY.md)
OUTPUTS = ("config.toml", "trajectory.h5", "checkpoint.h5", "failed-state.h5", "segments", "analysis",
           "trajectory.xdmf", "trajectory-last.xdmf", "trajectory-polygons.h5", "log.txt", "run.json",
           "checkpoints", "thermo.csv", "thermo.units.csv", "export")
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


# inside the folders drumsim writes: the names it writes there (anything else is the user's and stays)
_FOLDER_FILES = {
    "analysis": ("summary.json", "stages.csv", "stages.units.csv", "movie.gif", "movie.mp4",
                 "stages.constants.csv"),
    "analysis/figures": ("fig4_snapshot.png", "fig5_spacetime.png", "fig6_vsurf.png", "fig7_sigma_flow.png",
                         "fig8_theta_fcum.png", "fig9_theta_omega.png"),
    # drumsim export (io/lammpsdump.py DUMP_NAME, CONTACTS_NAME; io/gsdfile.py GSD_NAME)
    "export": ("trajectory.lammpstrj", "contacts.lammpstrj", "trajectory.gsd"),
}
_FOLDER_PATTERNS = {"segments": ("seg-", ".h5"), "checkpoints": ("checkpoint-", ".h5")}


def _drumsims(folder: str, name: str) -> bool:
    """Whether ``folder/name`` is a file drumsim writes (also its ``.tmp``)."""
    base = name[:-4] if name.endswith(".tmp") else name
    if folder in _FOLDER_PATTERNS:
        head, tail = _FOLDER_PATTERNS[folder]
        stem = base[len(head):-len(tail)] if base.startswith(head) and base.endswith(tail) else ""
        return stem.isdigit()
    return base in _FOLDER_FILES.get(folder, ())


def _remove_folder(run_dir: Path, folder: str) -> None:
    d = run_dir / folder
    if d.is_symlink():          # a link drumsim did not make: remove the link, not what it points to
        d.unlink()
        return
    if not d.is_dir():
        if d.exists():
            d.unlink()
        return
    for p in d.iterdir():
        sub = f"{folder}/{p.name}"
        if p.is_dir() and not p.is_symlink() and sub in _FOLDER_FILES:
            _remove_folder(run_dir, sub)
        elif not p.is_dir() and _drumsims(folder, p.name):
            p.unlink()
    try:
        d.rmdir()               # only when nothing of the user's is left in it
    except OSError:
        pass


def remove_outputs(run_dir: Path) -> None:
    """Remove the files drumsim wrote in ``run_dir`` (``--overwrite``), not the lock: the top-level
    outputs, and in ``analysis/``, ``segments/``, ``checkpoints/`` and ``export/`` only drumsim's own names (a
    user's ``analysis/notes.txt`` stays, and so does its folder)."""
    for name in OUTPUTS:
        for p in (run_dir / name, run_dir / (name + ".tmp")):
            if name in ("analysis", "segments", "checkpoints", "export") and not p.name.endswith(".tmp"):
                _remove_folder(run_dir, name)
            elif p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            elif p.exists() or p.is_symlink():
                p.unlink()


def interrupted_start(run_dir: Path) -> bool:
    """True when ``run_dir`` is what a kill (or a write error) leaves before a fresh run's first
    checkpoint: a run.json of drumsim with one start and no resume, no checkpoint (``checkpoint.h5`` or kept), no failing
    state, no analysis, a trajectory that is not final and at most the first segment. Nothing in it
    can be resumed or lost, so a fresh run (or ``--resume``) starts it again without ``--overwrite``."""
    import json

    run_dir = Path(run_dir)
    try:
        rec = json.loads((run_dir / "run.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    segs = rec.get("segments") if isinstance(rec, dict) else None
    if not (isinstance(segs, list) and len(segs) == 1 and isinstance(segs[0], dict)
            and segs[0].get("kind") == "start"):
        return False
    for name in ("checkpoint.h5", "failed-state.h5", "analysis", "trajectory.xdmf", "trajectory-polygons.h5"):
        if os.path.lexists(run_dir / name):
            return False
    ck = run_dir / "checkpoints"
    if ck.is_dir() and any(_drumsims("checkpoints", p.name) and not p.name.endswith(".tmp") for p in ck.iterdir()):
        return False
    seg = run_dir / "segments"
    if seg.is_dir() and sum(_drumsims("segments", p.name) and not p.name.endswith(".tmp")
                            for p in seg.iterdir()) > 1:
        return False
    traj = run_dir / "trajectory.h5"
    if traj.is_file():
        try:
            import h5py

            with h5py.File(traj, "r", locking=False) as f:
                if f.attrs.get("drumsim_layout") == "final":
                    return False
        except OSError:
            pass
    return True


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
    SPACE_MARGIN free, or when a file of that size would pass this process's file size limit
    (``ulimit -f``, RLIMIT_FSIZE). Quotas and I/O errors cannot be seen beforehand: they reach the
    writer as OSError, which the runner turns into exit 1 and one line."""
    import resource

    d = os.fspath(path)
    while not os.path.isdir(d):
        d = os.path.dirname(d) or "."
    free = shutil.disk_usage(d).free
    need = int(nbytes) + SPACE_MARGIN
    if free < need:
        raise RunFailed(f"no space left for {what} in {d}: it needs about {need / 1e6:.1f} MB and "
                        f"{free / 1e6:.1f} MB are free")
    need = int(nbytes) + (64 << 10)     # one file of about nbytes, and HDF5's metadata
    try:
        limit = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
    except (OSError, ValueError):
        limit = resource.RLIM_INFINITY
    if limit != resource.RLIM_INFINITY and need > limit:
        raise RunFailed(f"the file size limit (ulimit -f) of {limit / 1e6:.2f} MB is below the about "
                        f"{need / 1e6:.2f} MB that {what} in {d} needs; raise the limit and --resume")


# locks this process holds: directory (st_dev, st_ino) -> [thread ident, depth]; a point of a
# sweep that this thread already locked runs its execute_run inside that lock (POSIX record locks
# belong to the process, so a second lockf would not conflict, and closing its fd would drop the first)
_HELD: dict = {}
_HELD_GUARD = threading.Lock()


class RunLock:
    """Exclusive lock on a run directory for one writer (see the module docstring).

    ``acquire()`` raises InputError naming the owner when another live process holds it; after it,
    ``took_over`` is the description of a dead owner whose lock file was left behind (or None).
    The thread that holds a directory's lock may acquire it again (nested, e.g. a sweep point's run
    inside the point's lock); the outermost release frees it.
    """

    def __init__(self, run_dir: Path):
        self.path = Path(run_dir) / LOCK_NAME
        self._fd = None
        self._dir_fd = None
        self._key = None
        self._nested = False
        self.took_over = None
        self.dir_locked = False
        self.created = False     # this acquire created the lock file

    def _refuse(self, owner: str, note: str = "") -> InputError:
        return InputError(f"run directory {self.path.parent} is in use by {owner or 'another process'}{note}; "
                          f"one writer per run directory")

    def acquire(self) -> "RunLock":
        d = self.path.parent
        try:
            dst = os.stat(d)
        except OSError as exc:
            raise InputError(f"run directory {d}: {exc.strerror}") from None
        key = (dst.st_dev, dst.st_ino)
        with _HELD_GUARD:
            held = _HELD.get(key)
            if held is not None:
                if held[0] != threading.get_ident():
                    raise self._refuse(f"pid {os.getpid()} (another thread of this process)")
                held[1] += 1
                self._key, self._nested = key, True
                self.took_over = held[2]     # the outer acquire's takeover, reported by the run
                return self
        # the directory itself first: a lock file removed by hand cannot let a second writer in
        try:
            dfd = os.open(d, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
        except OSError as exc:
            raise InputError(f"run directory {d}: cannot open it ({exc.strerror})") from None
        try:
            fcntl.flock(dfd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            self.dir_locked = True
        except OSError as exc:
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                owner = self._peek_owner()
                os.close(dfd)
                raise self._refuse(owner, "" if owner else " (its lock file was removed)") from None
            # no flock on this file system (some NFS setups): the lock file's record lock alone,
            # checked at every checkpoint (verify)
        try:
            fd = self._open_lock_file()
            self._fd, self._dir_fd, self._key = fd, dfd, key
        except BaseException:
            os.close(dfd)
            raise
        old = _read(fd)
        if old:
            self.took_over = old
        me = (f"pid {os.getpid()} on host {socket.gethostname()} "
              f"(since {datetime.datetime.now().astimezone().isoformat(timespec='seconds')})")
        os.ftruncate(fd, 0)
        os.pwrite(fd, me.encode(), 0)
        os.fsync(fd)
        with _HELD_GUARD:
            _HELD[key] = [threading.get_ident(), 1, self.took_over]
        return self

    def _peek_owner(self) -> str:
        try:
            fd = os.open(self.path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
        except OSError:
            return ""
        try:
            return _read(fd) if stat.S_ISREG(os.fstat(fd).st_mode) else ""
        finally:
            os.close(fd)

    def _open_lock_file(self) -> int:
        """Open (create) and lock RUN/.drumsim.lock: a regular file of one link, never followed
        through a symlink; the locked file must still be the one at the path (not removed or
        replaced between the open and the lock), else it is tried again."""
        for _ in range(20):
            flags = os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC
            try:
                try:
                    fd = os.open(self.path, flags | os.O_EXCL, 0o644)
                    self.created = True
                except FileExistsError:
                    fd = os.open(self.path, flags, 0o644)
                    self.created = False
            except OSError as exc:
                if exc.errno == errno.ELOOP:
                    raise InputError(f"run directory {self.path.parent}: {self.path.name} is a symbolic link; "
                                     f"the lock must be a regular file (remove the link)") from None
                raise InputError(f"run directory {self.path.parent}: cannot create its lock file "
                                 f"({exc.strerror})") from None
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode) or st.st_nlink != 1:
                os.close(fd)
                what = "not a regular file" if not stat.S_ISREG(st.st_mode) else f"a file of {st.st_nlink} hard links"
                raise InputError(f"run directory {self.path.parent}: {self.path.name} is {what}; the lock must "
                                 f"be a regular file of its own (remove it)")
            try:
                fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                owner = _read(fd)
                os.close(fd)
                if exc.errno in (errno.EACCES, errno.EAGAIN):
                    raise self._refuse(owner) from None
                raise InputError(f"run directory {self.path.parent}: cannot lock {self.path.name} "
                                 f"({exc.strerror})") from None
            if self._same_file(fd):
                return fd
            os.close(fd)          # removed or replaced meanwhile: lock the file that is there now
            time.sleep(0.01)
        raise InputError(f"run directory {self.path.parent}: its lock file keeps changing; another process "
                         f"is removing it")

    def _same_file(self, fd) -> bool:
        try:
            a, b = os.fstat(fd), os.stat(self.path, follow_symlinks=False)
        except OSError:
            return False
        return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)

    def verify(self) -> None:
        """Where the directory could not be locked itself, the lock file must still be ours: a lock
        file removed or replaced during the run would let a second writer in, so stop (RunFailed,
        before the next write; the last checkpoint is kept)."""
        if self._fd is None or self.dir_locked or self._same_file(self._fd):
            return
        raise RunFailed(f"{self.path} was removed or replaced during the run, and this file system has no "
                        f"directory lock: stopped so that no second writer shares {self.path.parent}; "
                        f"--resume continues from the last checkpoint")

    def release(self, discard: bool = False) -> None:
        """Free the lock; ``discard``: remove the lock file too when this acquire created it (a
        command refused before it wrote anything leaves the directory as it found it)."""
        if self._key is None:
            return
        with _HELD_GUARD:
            held = _HELD.get(self._key)
            if held is not None:
                held[1] -= 1
                if held[1] > 0:
                    self._key = None
                    return
                del _HELD[self._key]
        self._key = None
        if self._nested:
            return
        try:
            if self._fd is not None:
                if self._same_file(self._fd):
                    os.ftruncate(self._fd, 0)     # an empty lock file: nobody owns the directory
                    if discard and self.created:
                        os.unlink(self.path)      # while still locked: a waiter re-checks the inode
                fcntl.lockf(self._fd, fcntl.LOCK_UN)
        finally:
            if self._fd is not None:
                os.close(self._fd)
                self._fd = None
            if self._dir_fd is not None:
                os.close(self._dir_fd)      # drops the directory's flock
                self._dir_fd = None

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


def fault(point: str, path=None) -> None:
    """Fault injection for the tests (docs/RELIABILITY.md), a no-op unless the environment asks:
    ``DRUMSIM_FAULT=POINT`` SIGKILLs this process at the named step; ``DRUMSIM_FAULT=pause:POINT``
    sleeps 3 s there (a slow start: the compile of a worker); ``DRUMSIM_FAULT=ERRNO:POINT[:K]`` (e.g.
    ``EIO:segment:2``, ``EDQUOT:checkpoint``) raises that OSError there from the K-th time on (1), as
    a failing disk would."""
    want = os.environ.get("DRUMSIM_FAULT")
    if not want:
        return
    if want == point:
        os.kill(os.getpid(), signal.SIGKILL)
    head, _, tail = want.partition(":")
    where, _, nth = tail.partition(":")     # ERRNO:POINT:K — from the K-th time POINT is reached
    if where != point:
        return
    if head == "pause":
        time.sleep(3.0)
    elif head.startswith("E") and hasattr(errno, head):
        _FAULT_HITS[point] = _FAULT_HITS.get(point, 0) + 1
        if _FAULT_HITS[point] >= (int(nth) if nth.isdigit() else 1):
            code = getattr(errno, head)
            raise OSError(code, os.strerror(code), None if path is None else os.fspath(path))


_FAULT_HITS: dict = {}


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

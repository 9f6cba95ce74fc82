"""Provenance of a run (docs/RUNS.md): what made it, where, when and how.

``build_provenance`` is the one place that collects it: drumsim's version, the git commit of the
checkout drumsim runs from (and whether it has uncommitted changes), the versions of Python, NumPy,
Numba and h5py, host, user, start time (UTC, ISO 8601), the command line, the seed and the thread
count. The runner writes it to ``RUN/run.json`` (one record per invocation: the start and every
``--resume``), the trajectory carries it in ``/h5md/provenance`` and ``drumsim analyze`` copies it
into ``analysis/summary.json``.
"""

from __future__ import annotations

import datetime
import getpass
import json
import os
import platform
import socket
import subprocess
import sys
from pathlib import Path

from . import __version__

RUN_JSON = "run.json"
RUN_FORMAT = "drumsim-run"
RUN_VERSION = 1


def utc_now() -> str:
    """The current time, UTC, ISO 8601 to the second (``2026-12-15T17:06:34Z``)."""
    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def git_state(path: Path | None = None) -> dict | None:
    """``{"commit": sha, "dirty": bool}`` of the git checkout holding ``path`` (default: drumsim's
    own sources), or None when drumsim is not run from a checkout (an installed package) or git is
    missing. ``dirty``: tracked files differ from the commit (untracked files do not count: run
    directories inside a checkout would make every run dirty). An installed package (no checkout)
    gives the commit stamped into it at build time (:func:`build_info`, with ``"source": "build"``)."""
    src = Path(path) if path is not None else Path(__file__).resolve().parent
    root = next((p for p in (src, *src.parents) if (p / ".git").exists()), None)
    if root is None:
        return build_info() if path is None else None
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                                text=True, timeout=10, check=False)
        status = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                                capture_output=True, text=True, timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    if commit.returncode != 0 or status.returncode != 0:
        return None
    return {"commit": commit.stdout.strip(), "dirty": bool(status.stdout.strip())}


BUILD_INFO = "_build_info.json"


def build_info() -> dict | None:
    """The commit stamped into an installed package when it was built (setup.py writes
    ``drumsim/_build_info.json``): ``{"commit", "dirty", "built_utc", "source": "build"}``, or None."""
    p = Path(__file__).resolve().parent / BUILD_INFO
    try:
        info = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(info, dict) or not isinstance(info.get("commit"), str):
        return None
    return {"commit": info["commit"], "dirty": bool(info.get("dirty")), "built_utc": info.get("built_utc"),
            "source": "build"}


def _user() -> str:
    try:
        return getpass.getuser()
    except (KeyError, OSError):     # no passwd entry (containers) and no USER
        return "unknown"


def _versions() -> dict:
    import h5py
    import numba
    import numpy

    return {"python": platform.python_version(), "numpy": numpy.__version__, "numba": numba.__version__,
            "h5py": h5py.__version__, "hdf5": h5py.version.hdf5_version}


def build_provenance(seed: int | None = None, threads: int | None = None, parallel: bool | None = None,
                     config_hash: str | None = None, argv: list[str] | None = None) -> dict:
    """The provenance of this process as a JSON-ready dict: ``drumsim_version``, ``git`` (see
    :func:`git_state`), ``versions`` (python, numpy, numba, h5py, hdf5), ``host``, ``user``,
    ``platform``, ``pid``, ``start_utc``, ``command`` (argv as a list), ``cwd``, and the run's
    ``seed``, ``threads``, ``parallel`` (the thread path) and ``config_hash`` when given."""
    argv = list(sys.argv if argv is None else argv)
    if argv and argv[0]:
        argv[0] = os.path.basename(argv[0])
    return {
        "drumsim_version": __version__,
        "git": git_state(),
        "versions": _versions(),
        "host": socket.gethostname(),
        "user": _user(),
        "platform": platform.platform(),
        "pid": os.getpid(),
        "start_utc": utc_now(),
        "command": argv,
        "cwd": os.getcwd(),
        "seed": seed,
        "threads": threads,
        "parallel": parallel,
        "config_hash": config_hash,
    }


def author(cfg) -> tuple[str, str]:
    """(name, email) for ``/h5md/author``: the config keys ``output.author``/``output.author_email``,
    else the environment ``DRUMSIM_AUTHOR``/``DRUMSIM_AUTHOR_EMAIL``, else the user name and no email."""
    name = cfg["output.author"] or os.environ.get("DRUMSIM_AUTHOR") or _user()
    email = cfg["output.author_email"] or os.environ.get("DRUMSIM_AUTHOR_EMAIL") or ""
    return name, email


def describe(prov: dict) -> str:
    """One line for the log and the figures: version, commit, host, start time."""
    git = prov.get("git")
    commit = f" {git['commit'][:10]}{'+dirty' if git['dirty'] else ''}" if git else ""
    return (f"drumsim {prov.get('drumsim_version')}{commit}, numba {prov['versions']['numba']}, "
            f"numpy {prov['versions']['numpy']}, h5py {prov['versions']['h5py']}, python "
            f"{prov['versions']['python']}; {prov.get('user')}@{prov.get('host')}; started "
            f"{prov.get('start_utc')}")


def run_record(run_dir: Path) -> dict | None:
    """The run.json of a run directory (None if it has none or it is not readable JSON: provenance
    is a record, never a reason for a run or an analysis to fail)."""
    try:
        rec = json.loads((Path(run_dir) / RUN_JSON).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return rec if isinstance(rec, dict) and rec.get("format") == RUN_FORMAT else None


def trajectory_record(trajectory: Path) -> dict | None:
    """The run record stored in a trajectory's ``/h5md/provenance`` (attribute ``json``), or None."""
    import h5py

    try:
        with h5py.File(trajectory, "r") as f:
            text = f["h5md/provenance"].attrs["json"] if "h5md/provenance" in f else None
    except (OSError, KeyError):
        return None
    if text is None:
        return None
    try:
        rec = json.loads(text.decode() if isinstance(text, bytes) else str(text))
    except ValueError:
        return None
    return rec if isinstance(rec, dict) else None


def run_id_of(run_dir: Path) -> str:
    """The run id of a run directory: run.json's ``run_id``, the trajectory's, or the directory name."""
    run_dir = Path(run_dir)
    rec = run_record(run_dir) or trajectory_record(run_dir / "trajectory.h5") or {}
    return str(rec.get("run_id") or run_dir.resolve().name)


def new_record(run_dir: Path, prov: dict, source: dict | None = None) -> dict:
    """A fresh run.json: ``run_id`` (the directory name and the start time, stable across resumes),
    ``source`` (the run a ``--from`` started from, or None) and the list ``segments`` whose first
    entry is ``prov`` with ``kind = "start"``."""
    stamp = prov["start_utc"].replace("-", "").replace(":", "")
    return {"format": RUN_FORMAT, "version": RUN_VERSION,
            "run_id": f"{Path(run_dir).resolve().name}-{stamp}", "source": source,
            "segments": [{"kind": "start", **prov}]}


def summary_provenance(run_dir: Path) -> dict:
    """The ``provenance`` block of ``analysis/summary.json``: ``run``, the run's record (run.json,
    or the trajectory's copy when run.json is gone; None for a run made before provenance existed),
    and ``analysis``, the provenance of the ``drumsim analyze`` process itself."""
    run_dir = Path(run_dir)
    rec = run_record(run_dir) or trajectory_record(run_dir / "trajectory.h5")
    return {"run_id": run_id_of(run_dir), "run": rec, "analysis": build_provenance()}

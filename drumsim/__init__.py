"""drumsim: 2D rotating drum of non-circular grains after Buchholtz, Pöschel & Tillemans (1995).

CGS units throughout (cm, s, g areal masses per cm of depth, dyn, erg).
"""

__version__ = "0.1.0"

import hashlib as _hashlib
import os as _os
from pathlib import Path as _Path


def _numba_cache_dir():
    """Point Numba's disk cache at a directory named after a hash of drumsim's sources, unless the
    user chose one (NUMBA_CACHE_DIR). Numba keys a cached kernel on its own file only, but the
    kernels inline functions from other files (geometry into contacts, simd_math into beams and
    engine): after an edit or a `git pull` that changes only those, the default __pycache__ would
    serve stale machine code. Runs before any kernel module is imported (decorators read it)."""
    if _os.environ.get("NUMBA_CACHE_DIR"):
        return
    src = _Path(__file__).resolve().parent
    h = _hashlib.sha1()
    for p in sorted(src.rglob("*.py")):
        h.update(str(p.relative_to(src)).encode())
        h.update(p.read_bytes())
    base = _os.environ.get("XDG_CACHE_HOME") or str(_Path.home() / ".cache")
    d = _Path(base) / "drumsim" / "numba" / h.hexdigest()[:16]
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError:
        return                      # unwritable: Numba's default (__pycache__) applies
    _os.environ["NUMBA_CACHE_DIR"] = str(d)
    import sys
    if "numba" in sys.modules:      # already imported by the caller: set its live config too
        sys.modules["numba"].config.CACHE_DIR = str(d)


_numba_cache_dir()

from .config import Config, load_config  # noqa: E402,F401
from .errors import BlowUp, InputError, Interrupted, RunFailed  # noqa: E402,F401


def __dir__():
    return sorted(list(globals()) + ["Simulation"])


def __getattr__(name):
    # Simulation pulls in the Numba kernels; import it lazily so `drumsim --help` stays fast.
    if name == "Simulation":
        from .simulation import Simulation
        return Simulation
    raise AttributeError(name)

"""Atomic checkpoint files (docs/RUNDIR.md, "checkpoint.h5") and the atomic HDF5 write that every drumsim output uses.

A checkpoint is an HDF5 file of plain datasets (stored bit for bit: no filters, no conversion) plus
scalar root attributes, tagged with `format = "drumsim-checkpoint"` and `version = 1`.
"""

import os

import h5py
import numpy as np

from drumsim.errors import InputError
from drumsim.io.atomic import atomic_h5_file, fsync_path  # noqa: F401  (atomic_h5_file: old import path)
from drumsim.io.h5md import set_unit

FORMAT = "drumsim-checkpoint"
VERSION = 1
_RESERVED = ("format", "version")
_SCALAR_TYPES = (bool, int, float, str, np.bool_, np.integer, np.floating)


def write_checkpoint(path, arrays, attrs, units=None):
    """Write a checkpoint atomically (see `atomic_h5_file`).

    arrays: name -> numeric numpy array of any shape and dtype (float64, int64, uint64, bool, ...),
        stored exactly, bit for bit (NaN payloads, -0.0 and denormals included). A name with "/"
        creates groups; `read_checkpoint` returns it under the same name.
    attrs: name -> int | float | str | bool, stored as root attributes; "format" and "version"
        are reserved.
    units: optional name -> unit string (CGS, e.g. "cm", "cm/s", "rad") for some of the arrays,
        stored as the dataset attribute `unit`.
    """
    units = units or {}
    for name in _RESERVED:
        if name in attrs:
            raise ValueError(f"checkpoint attribute {name!r} is reserved")
    for name, value in attrs.items():
        if not isinstance(value, _SCALAR_TYPES):
            raise TypeError(f"checkpoint attribute {name!r}: {type(value).__name__} is not int, float, str or bool")
    arrays = {name: np.asarray(a) for name, a in arrays.items()}
    for name, a in arrays.items():
        if a.dtype.kind not in "biufc":
            raise TypeError(f"checkpoint array {name!r}: dtype {a.dtype} is not numeric")
    unknown = set(units) - set(arrays)
    if unknown:
        raise ValueError(f"units given for arrays that are not written: {sorted(unknown)}")

    with atomic_h5_file(path) as f:
        f.attrs["format"] = FORMAT
        f.attrs["version"] = VERSION
        for name, value in attrs.items():
            f.attrs[name] = value
        for name, a in arrays.items():
            dset = f.create_dataset(name, data=a)  # contiguous, unfiltered: bytes go in unchanged
            if name in units:
                set_unit(dset, units[name])


def _python_scalar(value):
    return value.item() if isinstance(value, np.generic) else value


def read_checkpoint(path):
    """Read a checkpoint written by `write_checkpoint`.

    Returns (arrays, attrs): name -> numpy array (same dtype, shape and bits as written) and
    name -> Python int | float | str | bool, without the reserved "format" and "version".
    Raises InputError (one line) if `path` is missing, is not HDF5 or is not a drumsim checkpoint.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputError(f"checkpoint not found: {path}")
    if not h5py.is_hdf5(path):
        raise InputError(f"{path} is not an HDF5 file, so not a drumsim checkpoint")
    arrays = {}

    def collect(name, obj):
        if isinstance(obj, h5py.Dataset):
            arrays[name] = obj[...]

    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != FORMAT:
                raise InputError(f"{path} is an HDF5 file but not a drumsim checkpoint (no format={FORMAT!r})")
            version = f.attrs.get("version")
            if np.ndim(version) != 0 or version != VERSION:
                raise InputError(f"{path}: unsupported checkpoint version {version!r} (this drumsim reads {VERSION})")
            attrs = {k: _python_scalar(v) for k, v in f.attrs.items() if k not in _RESERVED}
            f.visititems(collect)
    except OSError as e:
        message = " ".join(str(e).split())
        raise InputError(f"{path}: unreadable checkpoint ({message})") from e
    return arrays, attrs


# -- kept checkpoints (output.keep_checkpoints) ------------------------------------------------
KEPT_DIR = "checkpoints"
_KEPT_PREFIX = "checkpoint-"


def kept_name(step: int) -> str:
    """File name of the kept checkpoint of ``step`` (zero-padded: names sort as steps do)."""
    return f"{_KEPT_PREFIX}{int(step):012d}.h5"


def kept_checkpoints(run_dir) -> list:
    """The kept checkpoints of a run directory, oldest first: [(step, path)] from
    ``RUN/checkpoints/checkpoint-<step>.h5`` (``.tmp`` leftovers and other files are ignored)."""
    d = os.path.join(os.fspath(run_dir), KEPT_DIR)
    if not os.path.isdir(d):
        return []
    out = []
    for name in os.listdir(d):
        stem = name[len(_KEPT_PREFIX):-3] if name.startswith(_KEPT_PREFIX) and name.endswith(".h5") else ""
        if stem.isdigit():
            out.append((int(stem), os.path.join(d, name)))
    return sorted(out)


def keep_checkpoint(path, run_dir, step: int, keep: int) -> None:
    """Keep the checkpoint just written at ``path`` as ``RUN/checkpoints/checkpoint-<step>.h5`` and
    remove the oldest kept ones beyond ``keep``.

    The kept file is a hard link to ``path`` (no second write: ``path`` is later replaced by a
    rename, so the link keeps this content), a copy where the file system has no hard links; either
    way it appears under its name by an atomic rename, and the directory is fsynced."""
    d = os.path.join(os.fspath(run_dir), KEPT_DIR)
    os.makedirs(d, exist_ok=True)
    final = os.path.join(d, kept_name(step))
    tmp = final + ".tmp"
    if os.path.lexists(tmp):
        os.unlink(tmp)
    try:
        os.link(path, tmp)
    except OSError:
        import shutil

        shutil.copyfile(path, tmp)
        fsync_path(tmp)
    os.replace(tmp, final)
    kept = kept_checkpoints(run_dir)
    for _, old in kept[:max(0, len(kept) - int(keep))]:
        os.unlink(old)
    fsync_path(d)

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


# the largest checkpoint array read without a shape to expect: gear [6, N, 3] float64 of the largest
# run (models.MAX_GRAINS grains of 5 bodies and a wall) is below it
MAX_ARRAY_BYTES = 1 << 30


def _open_checkpoint(path):
    path = os.fspath(path)
    try:
        isfile = os.path.isfile(path)
        if not isfile:
            raise InputError(f"checkpoint not found: {path}")
        with open(path, "rb"):   # unreadable (mode 000, EIO): bad input, named, not a write failure
            pass
        is_h5 = h5py.is_hdf5(path)
    except OSError as e:
        raise InputError(f"{path}: unreadable checkpoint ({e.strerror or e})") from None
    if not is_h5:
        raise InputError(f"{path} is not an HDF5 file, so not a drumsim checkpoint")
    try:
        return h5py.File(path, "r", locking=False)
    except OSError as e:
        message = " ".join(str(e).split())
        raise InputError(f"{path}: unreadable checkpoint ({message})") from None


def _header(path, f):
    if f.attrs.get("format") != FORMAT:
        raise InputError(f"{path} is an HDF5 file but not a drumsim checkpoint (no format={FORMAT!r})")
    version = f.attrs.get("version")
    if np.ndim(version) != 0 or version != VERSION:
        raise InputError(f"{path}: unsupported checkpoint version {version!r} (this drumsim reads {VERSION})")
    attrs = {}
    for k in f.attrs:
        if k in _RESERVED:
            continue
        v = f.attrs[k]
        if np.ndim(v) != 0 or (isinstance(v, (bytes, str)) and len(v) > 1 << 20):
            raise InputError(f"{path}: attribute {k!r} is not a scalar (a checkpoint's attributes are)")
        attrs[k] = _python_scalar(v)
    return attrs


def read_checkpoint_attrs(path):
    """The root attributes of a checkpoint (as :func:`read_checkpoint`), without reading an array."""
    path = os.fspath(path)
    try:
        with _open_checkpoint(path) as f:
            return _header(path, f)
    except OSError as e:
        raise InputError(f"{path}: unreadable checkpoint ({' '.join(str(e).split())})") from None


def _shape_ok(shape, want) -> bool:
    """``shape`` against an expected shape whose entries are lengths or ``range``s of allowed ones."""
    return len(shape) == len(want) and all((d in w) if isinstance(w, range) else d == w
                                           for d, w in zip(shape, want))


def read_checkpoint(path, expect=None, max_bytes=MAX_ARRAY_BYTES):
    """Read a checkpoint written by `write_checkpoint`.

    Returns (arrays, attrs): name -> numpy array (same dtype, shape and bits as written) and
    name -> Python int | float | str | bool, without the reserved "format" and "version".
    Raises InputError (one line) if `path` is missing, unreadable, not HDF5 or not a drumsim
    checkpoint. A file from disk is untrusted, so every array is bounded before it is allocated:
    with ``expect`` (name -> shape; an entry may be a ``range`` of allowed lengths, for an array
    that grows with the run, as a pair list's) only those arrays are read, and one of another shape is refused
    unread; without it no array may exceed ``max_bytes``. Virtual datasets and external storage
    (data in other files) are refused.
    """
    path = os.fspath(path)
    arrays = {}
    found = []

    def collect(name, obj):
        if isinstance(obj, h5py.Dataset):
            found.append(name)

    try:
        with _open_checkpoint(path) as f:
            attrs = _header(path, f)
            f.visititems(collect)
            for name in found:
                if expect is not None and name not in expect:
                    continue
                ds = f[name]
                if ds.is_virtual or ds.external:
                    raise InputError(f"{path}: array {name!r} is stored in other files (virtual or external); "
                                     f"a checkpoint holds its own data")
                if expect is not None and not _shape_ok(ds.shape, expect[name]):
                    raise InputError(f"{path}: array {name!r} has shape {list(ds.shape)}; this run's is "
                                     f"{list(expect[name])}")
                nbytes = int(np.prod(ds.shape, dtype=object)) * ds.dtype.itemsize
                if nbytes > max_bytes:
                    raise InputError(f"{path}: array {name!r} declares shape {list(ds.shape)} "
                                     f"({nbytes / 1e9:.3g} GB); at most {max_bytes / 1e9:.3g} GB")
                arrays[name] = ds[...]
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

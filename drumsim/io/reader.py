"""Read a run directory (docs/RUNDIR.md) for analysis: the reader beside the writers.

Only the run-directory contract is used: ``RUN/trajectory.h5`` (H5MD, possibly made of virtual
datasets over segment files while the run is going) and ``RUN/config.toml``. Names, units and
shapes come from the table in :mod:`drumsim.observables`, which the writer uses too; a dataset
whose ``unit`` attribute names another unit is refused (older spellings such as ``cm/s`` are read). Everything that is
wrong with the input becomes an :class:`~drumsim.errors.InputError` whose one-line message names
the file and the problem.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from drumsim.errors import InputError
from drumsim.observables import BY_NAME, LEGACY_UNITS, OBSERVABLES

try:  # Python ≥ 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["Series", "Bodies", "RunData", "open_run"]

# What analysis cannot do without; anything else is optional.
_REQUIRED = (
    "particles/bodies/position/value",
    "particles/bodies/velocity/value",
    "particles/bodies/angle/value",
    "particles/bodies/mass",
    "particles/bodies/grain",
    "particles/bodies/species",
    "observables/omega/value",
    "observables/stage/value",
    "observables/flow_pos/value",
    "observables/flow_neg/value",
)

# Observables read onto the common sample grid (the first four are required).
_SAMPLE_NAMES = tuple(f.name for f in OBSERVABLES)


def _one_line(text) -> str:
    return " ".join(str(text).split())


@dataclass
class Series:
    """One observable: ``step [S]`` int, ``time [S]`` s, ``value [S, ...]``."""

    step: np.ndarray
    time: np.ndarray
    value: np.ndarray


@dataclass
class Bodies:
    """Static per-body arrays (ARCHITECTURE.md "Bodies").

    ``mass [N]`` g, ``inertia [N]`` g·cm², ``grain [N]`` (−1 wall), ``species [N]`` (0 grain triangle,
    1 grain disk, 2 free wall, 3 driven wall), ``vertices [N, 3, 2]`` cm body frame, ``radius [N]`` cm.
    """

    mass: np.ndarray
    inertia: np.ndarray
    grain: np.ndarray
    species: np.ndarray
    vertices: np.ndarray
    radius: np.ndarray

    @property
    def n(self) -> int:
        return int(self.mass.size)

    def triangle_areas(self) -> np.ndarray:
        """Area of every body's triangle [N] cm² (0 for disks, whose vertices are zeros)."""
        v = self.vertices
        return 0.5 * np.abs((v[:, 1, 0] - v[:, 0, 0]) * (v[:, 2, 1] - v[:, 0, 1])
                            - (v[:, 2, 0] - v[:, 0, 0]) * (v[:, 1, 1] - v[:, 0, 1]))

    @property
    def is_disk(self) -> np.ndarray:
        """[N] bool: a disk body (no triangle, a radius). Wall bodies of the disk models are disks
        too, so the shape data decide, not the species."""
        return (self.triangle_areas() == 0.0) & (self.radius > 0.0)

    @property
    def is_triangle(self) -> np.ndarray:
        return self.triangle_areas() > 0.0

    def areas(self) -> np.ndarray:
        """Solid area of every body [N] cm²: triangle area from its vertices, π r² for disks."""
        return np.where(self.is_disk, math.pi * self.radius ** 2, self.triangle_areas())


# HDF5 shares one open file per process and refuses to open it again with other locking flags
# ("file locking flag values don't match"); the reader opens with locking off (a running writer
# elsewhere must not stop it), h5py.File(path) alone asks for locking on (docs/API.md)
LOCKING_CLASH = ("{path}: already open in this process with HDF5 file locking on (a plain h5py.File(path)?); "
                 "HDF5 cannot open one file twice with different locking flags. The file is fine: close the "
                 "other handle, or open it with h5py.File(path, 'r', locking=False) as drumsim does "
                 "(or use the reader's own handle, RunData.h5)")


def unit_str(raw) -> str | None:
    """A ``unit`` attribute as ``str`` (h5py gives fixed-length ASCII strings as bytes), or None."""
    if raw is None:
        return None
    if isinstance(raw, np.ndarray) and raw.shape == ():
        raw = raw[()]
    return raw.decode("ascii", "replace") if isinstance(raw, (bytes, np.bytes_)) else str(raw)


def _open_h5(path: Path) -> h5py.File:
    if not path.exists():
        raise InputError(f"{path}: no such file (not a drumsim run directory?)")
    if not path.is_file():
        raise InputError(f"{path}: not a regular file")
    try:
        is_h5 = h5py.is_hdf5(str(path))
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({_one_line(exc)})") from None
    if not is_h5:
        raise InputError(f"{path}: not an HDF5 file")
    try:
        # locking=False: a writer elsewhere must not make the reader fail, and we never write
        return h5py.File(path, "r", locking=False)
    except OSError as exc:
        msg = _one_line(exc)
        if "locking flag" in msg or "unable to lock file" in msg.lower():
            raise InputError(LOCKING_CLASH.format(path=path)) from None
        # h5py: "Unable to synchronously open file (truncated file: eof = …, stored_eof = …)"
        detail = msg[msg.find("(") + 1:msg.rfind(")")] if "(" in msg and ")" in msg else msg
        raise InputError(f"{path}: truncated or corrupt HDF5 file ({detail or 'unreadable'})") from None


def _check_unit(path: Path, ds, name: str):
    """Refuse a dataset of a known quantity whose ``unit`` names another unit than drumsim's."""
    field = BY_NAME.get(name)
    if field is None or "unit" not in ds.attrs:
        return
    unit = unit_str(ds.attrs["unit"])
    if unit != field.unit and LEGACY_UNITS.get(unit, "?") != field.unit:
        raise InputError(f"{path}: {ds.name} has unit {unit!r}; drumsim reads {name} in "
                         f"{field.unit or 'no unit (dimensionless)'!s}")


# what a trajectory may declare before it is read whole: bodies of the largest run (models.MAX_GRAINS
# grains of 5 bodies and a wall) and rows of a series (10⁸ samples: 28 h simulated at 1 ms)
MAX_BODIES = 6_000_000
MAX_ROWS = 100_000_000


def _rows(path: Path, ds, limit: int = MAX_ROWS, what: str = "rows") -> int:
    """The declared length of a dataset read whole, refused above ``limit`` before any allocation."""
    n = ds.shape[0] if ds.shape else 1
    if n > limit:
        extra = "" if limit == MAX_ROWS else f" (4 × the {what} its config's schedule can write, and 10⁴)"
        raise InputError(f"{path}: {ds.name} declares {n} rows; at most {limit}{extra}: a damaged or crafted file")
    return n


def _read(path: Path, ds, sel=()):
    try:
        return ds[sel]
    except (OSError, ValueError, KeyError, RuntimeError) as exc:
        raise InputError(f"{path}: cannot read {ds.name} ({_one_line(exc)})") from None


class RunData:
    """An open run directory. Use as a context manager (it holds ``trajectory.h5`` open).

    Attributes (positions are **not** centred here; ``center`` is given):

    * ``run_dir``, ``trajectory_path``, ``config`` (dict, resolved config; {} if none),
      ``config_text``, ``center [2]`` cm, ``radius`` cm, ``virtual`` (frames still in segments)
    * ``bodies``: :class:`Bodies`
    * ``frame_step [T]``, ``frame_time [T]`` s, ``n_frames``
    * ``samples``: dict name → array on the common sample grid ``sample_time [S]`` s,
      ``sample_step [S]``; ``omega``, ``stage``, ``flow_pos``, ``flow_neg`` always, the others of
      ``_SAMPLE_NAMES`` when written
    * ``observables``: dict name → :class:`Series` for every observable in the file
    * grain bookkeeping: ``grain_ids [G]``, ``grain_mass [G]`` g, ``grain_size [G]`` cm
      (√(solid area): the side of a square grain), ``grain_species [G]``
    """

    def __init__(self, run_dir):
        self.run_dir = Path(run_dir)
        if not self.run_dir.exists():
            raise InputError(f"{self.run_dir}: run directory does not exist")
        if not self.run_dir.is_dir():
            raise InputError(f"{self.run_dir}: not a directory (expected a run directory)")
        self.trajectory_path = self.run_dir / "trajectory.h5"
        self._f = _open_h5(self.trajectory_path)
        try:
            self._load()
        except BaseException:
            self._f.close()
            raise
        self._grain_motion = None

    @property
    def h5(self) -> h5py.File:
        """The open ``trajectory.h5`` (read-only, file locking off): read any dataset through it
        rather than opening the file a second time (docs/API.md, "HDF5 file locking")."""
        if self._f is None:
            raise InputError(f"{self.trajectory_path}: the run is closed")
        return self._f

    @property
    def units(self) -> dict:
        """Every dataset of ``trajectory.h5`` that carries a ``unit`` attribute: its path (without the
        leading ``/``) → the unit as ``str`` (``"cm"``, ``"cm s-1"``, ``"g cm+2 s-2"``), and every
        quantity name of the observables and of ``/particles/bodies`` (``"omega"``, ``"position"``,
        ``"mass"``) → its unit. Dimensionless data have no entry."""
        if getattr(self, "_units", None) is None:
            out = {}

            def visit(name, obj):
                if isinstance(obj, h5py.Dataset) and "unit" in obj.attrs:
                    out[name] = unit_str(obj.attrs["unit"])

            self.h5.visititems(visit)
            short = {}
            for name, unit in out.items():
                parts = name.split("/")
                if parts[0] == "observables" and parts[-1] == "value":
                    short[parts[1]] = unit
                elif parts[:2] == ["particles", "bodies"]:
                    key = parts[2] if parts[-1] != "value" else parts[-2]
                    short.setdefault(key if key != "shape" else parts[-1], unit)
            self._units = {**out, **{k: v for k, v in short.items() if k not in out}}
        return dict(self._units)

    # -- context manager -------------------------------------------------------------------
    def close(self):
        if self._f is not None:
            self._f.close()
            self._f = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- loading ---------------------------------------------------------------------------
    def _load(self):
        f, path = self._f, self.trajectory_path
        missing = [name for name in _REQUIRED if name not in f]
        if missing:
            raise InputError(f"{path}: not a drumsim trajectory (missing /{missing[0]})")
        self._check_virtual_sources()

        pb = f["particles/bodies"]
        max_samples, max_frames = self._row_limits()
        _rows(path, pb["mass"], MAX_BODIES)
        mass = np.asarray(_read(path, pb["mass"]), dtype=float)
        N = mass.size
        grain = np.asarray(_read(path, pb["grain"]), dtype=np.int64)
        species = np.asarray(_read(path, pb["species"]), dtype=np.int64)
        inertia = (np.asarray(_read(path, pb["inertia"]), dtype=float) if "inertia" in pb
                   else np.zeros(N))
        vertices = (np.asarray(_read(path, pb["shape/vertices"]), dtype=float)
                    if "shape/vertices" in pb else np.zeros((N, 3, 2)))
        radius = (np.asarray(_read(path, pb["shape/radius"]), dtype=float)
                  if "shape/radius" in pb else np.zeros(N))
        for name in ("mass", "inertia", "shape/vertices", "shape/radius"):
            if name in pb:
                _check_unit(path, pb[name], name)
        if not (grain.shape == species.shape == (N,) and vertices.shape == (N, 3, 2)
                and radius.shape == (N,) and inertia.shape == (N,)):
            raise InputError(f"{path}: inconsistent body arrays under /particles/bodies")
        self.bodies = Bodies(mass, inertia, grain, species, vertices, radius)

        # frames: the common length of the datasets we read (they may differ while being written)
        names = ("position", "velocity", "angle")
        lengths = []
        for name in names:
            ds = pb[name]["value"]
            _check_unit(path, ds, name)
            want = (N, 2) if name != "angle" else (N,)
            if ds.shape[1:] != want:
                raise InputError(f"{path}: /particles/bodies/{name}/value has shape {ds.shape}, "
                                 f"expected [T, {', '.join(map(str, want))}]")
            lengths.append(ds.shape[0])
            for sub in ("time",):
                if sub not in pb[name]:
                    raise InputError(f"{path}: not a drumsim trajectory "
                                     f"(missing /particles/bodies/{name}/{sub})")
        T = min(lengths + [_rows(path, pb["position/time"], max_frames, "frames")])
        self.n_frames = T
        self.frame_time = np.asarray(_read(path, pb["position/time"], slice(0, T)), dtype=float)
        if "step" in pb["position"]:
            self.frame_step = np.asarray(_read(path, pb["position/step"], slice(0, T)),
                                         dtype=np.int64)
        else:
            self.frame_step = None

        # observables
        self.observables = {}
        obs = f["observables"]
        for name in obs:
            g = obs[name]
            if not isinstance(g, h5py.Group) or "value" not in g:
                continue
            _check_unit(path, g["value"], name)
            if "time" not in g:
                continue
            # declared lengths first (a crafted file must not make us allocate terabytes), and one
            # clock for the value: a series shorter or longer than its own clock is damaged
            lens = {sub: _rows(path, g[sub], max_samples, "samples") for sub in ("value", "time", "step") if sub in g}
            if len(set(lens.values())) > 1:
                raise InputError(f"{path}: /observables/{name}: " + ", ".join(f"{k} has {v} rows" for k, v in lens.items())
                                 + "; a series and its clock have one length")
            value = np.asarray(_read(path, g["value"]))
            time = np.asarray(_read(path, g["time"]), dtype=float)
            step = np.asarray(_read(path, g["step"]), dtype=np.int64) if "step" in g else None
            S = min(len(value), len(time), len(step) if step is not None else len(time))
            self.observables[name] = Series(step[:S] if step is not None else None,
                                            time[:S], value[:S])
        core = [self.observables[n] for n in ("omega", "stage", "flow_pos", "flow_neg")
                if n in self.observables]
        if len(core) < 4:
            raise InputError(f"{path}: observables omega, stage, flow_pos, flow_neg need "
                             f"their time datasets")
        S = min(len(s.time) for s in core)
        self.sample_time = core[0].time[:S]
        self.sample_step = core[0].step[:S] if core[0].step is not None else None
        self.samples = {}
        for name in _SAMPLE_NAMES:
            s = self.observables.get(name)
            if s is None:
                continue
            if len(s.time) < S:
                if name in ("omega", "stage", "flow_pos", "flow_neg"):
                    S = len(s.time)
                else:  # an optional observable that lags: leave it out rather than misalign
                    continue
            self.samples[name] = s.value[:S]
        self.sample_time = self.sample_time[:S]
        if self.sample_step is not None:
            self.sample_step = self.sample_step[:S]
        self.samples = {k: v[:S] for k, v in self.samples.items()}
        self.n_samples = S

        # config: RUN/config.toml, else /parameters/config
        self.config, self.config_text = {}, ""
        cfg_path = self.run_dir / "config.toml"
        texts = []
        if cfg_path.is_file():
            try:
                texts.append(cfg_path.read_text())
            except OSError:
                pass
        if "parameters/config" in f:
            raw = _read(path, f["parameters/config"])
            if isinstance(raw, np.ndarray):
                raw = raw.item() if raw.shape == () else raw.ravel()[0]
            texts.append(raw.decode() if isinstance(raw, bytes) else str(raw))
        for text in texts:
            try:
                self.config = tomllib.loads(text)
                self.config_text = text
                break
            except (tomllib.TOMLDecodeError, UnicodeDecodeError):
                continue

        # drum geometry
        center, radius = None, None
        if "parameters/drum" in f:
            attrs = f["parameters/drum"].attrs
            if "center" in attrs:
                center = np.asarray(attrs["center"], dtype=float).ravel()[:2]
            if "radius" in attrs:
                radius = float(np.asarray(attrs["radius"]).ravel()[0])
        if radius is None:
            diameter = self.config.get("drum", {}).get("diameter")
            if isinstance(diameter, (int, float)):
                radius = 0.5 * float(diameter)
        if radius is None or not radius > 0:
            raise InputError(f"{path}: no drum radius (/parameters/drum radius attribute missing)")
        self.center = center if center is not None and center.size == 2 else np.zeros(2)
        self.radius = radius

        # grains
        is_grain = self.bodies.grain >= 0
        self.grain_ids, inv = np.unique(self.bodies.grain[is_grain], return_inverse=True)
        self._grain_bodies = np.flatnonzero(is_grain)
        self._grain_inv = inv
        order = np.argsort(inv, kind="stable")
        self._grain_order = self._grain_bodies[order]
        inv_sorted = inv[order]
        self._grain_starts = np.r_[0, np.flatnonzero(np.diff(inv_sorted)) + 1] if inv.size else \
            np.zeros(0, dtype=np.int64)
        m_sorted = mass[self._grain_order]
        self._grain_body_mass = m_sorted
        G = self.grain_ids.size
        self.grain_mass = (np.add.reduceat(m_sorted, self._grain_starts) if G else np.zeros(0))
        area = self.bodies.areas()[self._grain_order]
        self.grain_size = np.sqrt(np.add.reduceat(area, self._grain_starts)) if G else np.zeros(0)
        self.grain_species = species[self._grain_order][self._grain_starts] if G else \
            np.zeros(0, dtype=np.int64)

    def _row_limits(self) -> tuple[int, int]:
        """(samples, frames): 4 × what the schedule of the run's config.toml can write, plus 10⁴,
        at most MAX_ROWS; MAX_ROWS where the config cannot tell (missing, old, not valid)."""
        try:
            from drumsim.config import config_from_text
            from drumsim.schedule import build_schedule, total_steps

            cfile = self.run_dir / "config.toml"
            if not cfile.is_file() or cfile.stat().st_size > 1 << 20:
                return MAX_ROWS, MAX_ROWS
            cfg = config_from_text(cfile.read_text(encoding="utf-8"))
            steps = total_steps(build_schedule(cfg))
            dt = cfg["time.dt"]
            out = []
            for key in ("output.sample_interval", "output.frame_interval"):
                every = max(1, int(round(cfg[key] / dt)))
                out.append(int(min(MAX_ROWS, 4 * (steps // every + 2) + 10_000)))
            return out[0], out[1]
        except Exception:  # noqa: BLE001 - a bound only: the checks below still run
            return MAX_ROWS, MAX_ROWS

    def _check_virtual_sources(self):
        """Frames of a running job live in segment files behind virtual datasets; a missing segment
        would read back as zeros, so refuse it."""
        f, path = self._f, self.trajectory_path
        self.virtual = False
        seen = set()
        virtual = []
        external = []

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                if obj.is_virtual:
                    virtual.append(name)
                elif obj.external:
                    external.append(name)

        f.visititems(visit)
        if external:
            raise InputError(f"{path}: /{external[0]} keeps its data in external files; drumsim reads only "
                             f"its own segments")
        for name in virtual:
            ds = f[name]
            if name.startswith(("particles/bodies/position", "particles/bodies/velocity", "particles/bodies/angle",
                                "observables/flow_pos", "observables/stage")):
                self.virtual = True
            try:
                sources = ds.virtual_sources()
            except (OSError, RuntimeError) as exc:
                raise InputError(f"{path}: cannot read virtual dataset /{name} "
                                 f"({_one_line(exc)})") from None
            for vs in sources:
                fn = vs.file_name
                if fn in (".", "") or fn in seen:
                    continue
                seen.add(fn)
                # the sources of a run's virtual datasets are its own segments: a relative path inside
                # the run directory. Any other (absolute, or leading out) would read another file.
                inside = path.parent.resolve()
                target = (path.parent / fn).resolve()
                if os.path.isabs(fn) or (target != inside and inside not in target.parents):
                    raise InputError(f"{path}: /{name} is a virtual dataset over {fn}, outside the run "
                                     f"directory; drumsim reads only its own segments")
                candidates = [path.parent / fn]
                found = [c for c in candidates if c.is_file()]
                if not found:
                    raise InputError(f"{path}: segment file {fn} referenced by /{name} is missing")
                try:  # an unreadable source would read back as fill values, too
                    h5py.File(found[0], "r", locking=False).close()
                except OSError as exc:
                    raise InputError(f"{found[0]}: segment of {path.name} is not readable "
                                     f"({_one_line(exc)})") from None

    # -- contacts --------------------------------------------------------------------------
    @property
    def has_contacts(self) -> bool:
        """True when the run recorded per-frame contacts (``output.contacts = true``)."""
        return "contacts/offset" in self._f

    def read_contacts(self, frame: int) -> dict:
        """The contacts of frame ``frame`` (docs/RUNDIR.md, "Contacts"): dict with ``bodies [m, 2]``
        (body ids), ``force [m, 2]`` dyn (on bodies[:, 1]; the negative on bodies[:, 0]) and
        ``point [m, 2]`` cm (where it acts, in the file's frame). InputError without contacts."""
        path = self.trajectory_path
        if not self.has_contacts:
            raise InputError(f"{path}: no per-contact output (run with output.contacts = true)")
        g = self._f["contacts"]
        offset = _read(path, g["offset"])
        if not 0 <= frame < len(offset) - 1:
            raise InputError(f"{path}: frame {frame} has no contacts record (0 … {len(offset) - 2})")
        lo, hi = int(offset[frame]), int(offset[frame + 1])
        if not 0 <= lo <= hi <= g["bodies"].shape[0]:
            raise InputError(f"{path}: /contacts/offset[{frame}:{frame + 2}] = {lo}, {hi} lies outside "
                             f"the {g['bodies'].shape[0]} contact rows")
        return {name: np.asarray(_read(path, g[name], slice(lo, hi))) for name in ("bodies", "force", "point")}

    # -- frames ----------------------------------------------------------------------------
    def read_frames(self, start: int, stop: int, names=("position", "angle", "velocity")):
        """Per-body data of frames [start, stop): dict name → array ``[c, N, 2]`` or ``[c, N]``
        (positions in the file's frame, not centred)."""
        pb = self._f["particles/bodies"]
        out = {}
        for name in names:
            if name not in pb:
                if name == "angular_velocity":
                    out[name] = np.zeros((stop - start, self.bodies.n))
                    continue
                raise InputError(f"{self.trajectory_path}: missing /particles/bodies/{name}")
            out[name] = np.asarray(_read(self.trajectory_path, pb[name]["value"],
                                         slice(start, stop)), dtype=float)
        return out

    def grain_motion(self, chunk: int = 256):
        """Grain centres of mass over all frames, **relative to the drum centre**.

        Returns ``(position [T, G, 2] cm, velocity [T, G, 2] cm/s)``: the mass-weighted mean of each
        grain's bodies (COM position and COM velocity). Read in chunks of frames; cached.
        """
        if self._grain_motion is not None:
            return self._grain_motion
        T, G = self.n_frames, self.grain_ids.size
        pos = np.zeros((T, G, 2))
        vel = np.zeros((T, G, 2))
        if G:
            w = self._grain_body_mass[None, :, None]
            Mg = self.grain_mass[None, :, None]
            for t0 in range(0, T, chunk):
                t1 = min(T, t0 + chunk)
                fr = self.read_frames(t0, t1, names=("position", "velocity"))
                p = fr["position"][:, self._grain_order, :] * w
                v = fr["velocity"][:, self._grain_order, :] * w
                pos[t0:t1] = np.add.reduceat(p, self._grain_starts, axis=1) / Mg - self.center
                vel[t0:t1] = np.add.reduceat(v, self._grain_starts, axis=1) / Mg
        self._grain_motion = (pos, vel)
        return self._grain_motion


def open_run(run_dir) -> RunData:
    """Open a run directory for reading; raises InputError on anything that is not a readable run."""
    return RunData(run_dir)

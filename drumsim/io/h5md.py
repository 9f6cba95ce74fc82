"""Segmented, crash-safe H5MD 1.1 trajectory writer (docs/RUNDIR.md).

While a run goes, every `commit()` writes the frames and samples buffered since the last one as a
new, never-modified segment file `RUN/segments/seg-NNNNNN.h5`, then rebuilds `RUN/trajectory.h5`:
a small file holding the static data and HDF5 virtual datasets over all committed segments, so any
reader sees all committed data. `finalize()` replaces it with a self-contained file and removes the
segments. Every file is written as `.tmp` and renamed into place, so a `kill -9` at any moment leaves
the previous complete files.

Relative VDS source names (`segments/seg-000000.h5`) resolve against the directory of
`trajectory.h5` (HDF5 >= 1.10 searches there before the working directory), so readers in any
working directory see the data; only the environment variable HDF5_VDS_PREFIX would override it.

Layout of a segment (internal): root attrs `format`, `version`, `index`; `/frames/{step, time,
position, angle, velocity, angular_velocity}` and `/samples/{step, time, <observable>...}`, each with
a leading row axis of that segment's frames (samples), possibly zero. With per-contact output,
`/frames/contact_count` (contacts of each frame) and `/contacts/{bodies, force, point}`, one row
per contact, the frames' contacts one after the other.

The layout of trajectory.h5 (units module, connectivity, the `/contacts` group) is documented in
docs/RUNDIR.md; the names, units and shapes come from the table in drumsim/observables.py.
"""

import os
import re
import shutil

import h5py
import numpy as np

from drumsim.errors import InputError
from drumsim.io.atomic import atomic_h5_file
from drumsim.io.rundir import ensure_space, fault
from drumsim.observables import BODY_FIELDS, FRAME_FIELDS, OBSERVABLES

TRAJECTORY = "trajectory.h5"
SEGMENTS = "segments"
SEGMENT_FORMAT = "drumsim-trajectory-segment"
SEGMENT_VERSION = 1
INTEGER_OBSERVABLES = frozenset(f.name for f in OBSERVABLES if f.dtype is np.int64)
# H5MD 1.1 units module: version 1.0; "SI" is the one system the module defines. drumsim's CGS
# values are written in its symbols and grammar: cm (c + m), g, s, rad, signed integer powers
# ("g cm+2 s-2" for erg and dyn·cm, "g cm s-2" for dyn)
UNITS_MODULE_VERSION = np.array([1, 0], dtype=np.int32)
UNIT_SYSTEM = "SI"
# per-contact output (docs/RUNDIR.md, "Contacts"): name -> (unit, per-row shape, dtype)
CONTACT_FIELDS = {
    "bodies": (None, (2,), np.int64),
    "force": ("g cm s-2", (2,), np.float64),
    "point": ("cm", (2,), np.float64),
}
# Root attribute of trajectory.h5: "segmented" while it points into segments/, "final" afterwards.
LAYOUT_ATTR = "drumsim_layout"

_SEGMENT_NAME = re.compile(r"seg-(\d{6})\.h5(\.tmp)?$")
_META_KEYS = ("mass", "inertia", "grain", "species", "vertices", "radius", "config_text",
              "drum_center", "drum_radius", "dt", "creator_version")
# the table's name of each static field -> the meta key it comes from
_BODY_META = {f.name: f.name.split("/")[-1] for f in BODY_FIELDS}
_CHUNK_BYTES = 1 << 20


class _Rows:
    """Growing buffer of rows with a fixed shape and dtype; `append` copies (callers reuse arrays).
    Callers check the row shape: assignment would broadcast a wrong one silently."""

    def __init__(self, row_shape, dtype):
        self.row_shape = tuple(row_shape)
        self._data = np.empty((16, *self.row_shape), dtype)
        self.n = 0

    def append(self, row):
        self._reserve(1)
        self._data[self.n] = row
        self.n += 1

    def extend(self, rows):
        """Append rows [k, *row_shape] at once (k may be 0)."""
        self._reserve(len(rows))
        self._data[self.n:self.n + len(rows)] = rows
        self.n += len(rows)

    def _reserve(self, k):
        if self.n + k > len(self._data):
            grown = np.empty((max(2 * len(self._data), self.n + k), *self.row_shape), self._data.dtype)
            grown[: self.n] = self._data[: self.n]
            self._data = grown

    @property
    def rows(self):
        return self._data[: self.n]

    def clear(self):
        self.n = 0


class TrajectoryWriter:
    """Buffers frames and observable samples and commits them as segments of `RUN/trajectory.h5`.

    Frames: position [T, N, 2] cm, angle [T, N] rad, velocity [T, N, 2] cm/s,
    angular_velocity [T, N] rad/s, all float64, with step int64 [T] and time float64 [T] s
    (drumsim.observables.FRAME_FIELDS).
    Observables: one row per sample of each, value [S, *shape]; int64 for the counters in
    `INTEGER_OBSERVABLES`, float64 otherwise.

    Parameters
    ----------
    run_dir : path of the run directory (must exist).
    meta : static data, CGS: `mass` [N] g and `inertia` [N] g*cm^2 (areal: per cm of depth),
        `grain` [N] int (-1 wall), `species` [N] int, `vertices` [N, 3, 2] cm (body frame, about
        the centroid), `radius` [N] cm, `config_text` (resolved TOML), `drum_center` (2,) cm,
        `drum_radius` cm, `dt` s, `creator_version` str; optional `author` str and `links` [L, 2]
        int (the bodies each beam joins: /connectivity/beams).
    observables : name -> (H5MD unit string or None, per-row shape), e.g. {"omega": ("s-1", ()),
        "com": ("cm", (2,))}; drumsim.observables.UNITS and SHAPES are the run's.
    contacts : also record per-frame contacts (`add_frame(..., contacts=...)`, /contacts).
    resume_segments : None for a fresh run (existing segments are removed); k to resume from a
        checkpoint that recorded k segments: segments >= k are removed and numbering goes on at k.
    """

    def __init__(self, run_dir, meta, observables, resume_segments=None, contacts=False):
        self.run_dir = os.path.abspath(os.fspath(run_dir))
        self._segment_dir = os.path.join(self.run_dir, SEGMENTS)
        self._path = os.path.join(self.run_dir, TRAJECTORY)
        self._meta = _checked_meta(meta)
        n = len(self._meta["mass"])
        self._frame_fields = {f.name: (f.unit, (n, *f.shape), f.dtype) for f in FRAME_FIELDS}
        self.contacts = bool(contacts)
        if {"step", "time"} & observables.keys():
            raise ValueError("observables may not be called 'step' or 'time'")
        self._sample_fields = {
            name: (unit, tuple(shape), np.int64 if name in INTEGER_OBSERVABLES else np.float64)
            for name, (unit, shape) in observables.items()
        }
        self._buffers = {
            kind: {name: _Rows(shape, dtype) for name, (_, shape, dtype) in fields.items()}
            for kind, fields in (("frames", self._frame_fields), ("samples", self._sample_fields))
        }
        for kind in self._buffers:
            self._buffers[kind]["step"] = _Rows((), np.int64)
            self._buffers[kind]["time"] = _Rows((), np.float64)
        # every frame's contact count, over all committed segments (-> /contacts/offset)
        self._contact_counts = np.zeros(0, dtype=np.int64)
        if self.contacts:
            self._buffers["frames"]["contact_count"] = _Rows((), np.int64)
            self._buffers["contacts"] = {name: _Rows(shape, dtype)
                                         for name, (_, shape, dtype) in CONTACT_FIELDS.items()}
        self._finalized = False

        if resume_segments is None:
            self._segments = []  # per committed segment: {"frames": count, "samples": count}
        else:
            if self._trajectory_is_final():
                raise InputError(f"{self._path} is already finalized: the run is complete and cannot be resumed")
            if resume_segments < 0:
                raise ValueError(f"resume_segments must be >= 0, got {resume_segments}")
            self._segments = [self._read_segment_counts(i) for i in range(resume_segments)]
            if self.contacts:
                self._contact_counts = np.concatenate(
                    [np.zeros(0, dtype=np.int64)] + [self._read_contact_counts(i) for i in range(resume_segments)])
        os.makedirs(self._segment_dir, exist_ok=True)
        # Point trajectory.h5 at the kept segments before deleting the others, so that it never
        # refers to a missing file.
        self._write_trajectory(final=False)
        self._remove_segments_from(len(self._segments))

    @property
    def n_segments(self):
        """Number of committed segments (what a checkpoint records for resuming)."""
        return len(self._segments)

    def add_frame(self, step, time, position, angle, velocity, angular_velocity, contacts=None):
        """Buffer one frame (copied): position [N, 2] cm, angle [N] rad, velocity [N, 2] cm/s,
        angular_velocity [N] rad/s, at integer `step` and `time` s. With per-contact output,
        `contacts` is a mapping with `bodies` [m, 2] int, `force` [m, 2] dyn, `point` [m, 2] cm
        (drumsim.io.contacts.frame_contacts), m >= 0; without it, it must be None."""
        self._check_open()
        values = {"position": position, "angle": angle, "velocity": velocity,
                  "angular_velocity": angular_velocity}
        if self.contacts != (contacts is not None):
            raise ValueError("contacts: required with contacts=True, not allowed without")
        rows = None
        if contacts is not None:
            rows = {name: np.asarray(contacts[name], dtype=dtype) for name, (_, _, dtype) in CONTACT_FIELDS.items()}
            m = len(rows["bodies"])
            for name, (_, shape, _) in CONTACT_FIELDS.items():
                if rows[name].shape != (m, *shape):
                    raise ValueError(f"contacts {name}: shape {rows[name].shape}, expected {(m, *shape)}")
            values["contact_count"] = m
        self._append("frames", step, time, values)
        if rows is not None:
            for name, r in rows.items():
                self._buffers["contacts"][name].extend(r)

    def add_sample(self, step, time, values):
        """Buffer one row of every observable: values name -> float or array of the declared shape."""
        self._check_open()
        if values.keys() != self._sample_fields.keys():
            missing = sorted(self._sample_fields.keys() - values.keys())
            extra = sorted(values.keys() - self._sample_fields.keys())
            raise ValueError(f"sample observables differ from those declared: missing {missing}, unknown {extra}")
        self._append("samples", step, time, values)

    def commit(self):
        """Write the buffered frames and samples (possibly none) as a new segment and rebuild
        trajectory.h5 over all segments. Returns the number of segments."""
        self._check_open()
        ensure_space(self.run_dir, self.pending_bytes() + 64 * 1024 * (1 + len(self._segments) // 64),
                     "a trajectory segment")
        self._write_segment()
        self._write_trajectory(final=False)
        return len(self._segments)

    def finalize(self):
        """Commit anything still buffered, write a self-contained trajectory.h5 (real datasets,
        chunked along time) atomically, then remove `segments/`. The writer is closed afterwards."""
        self._check_open()
        if any(self._buffers[kind]["step"].n for kind in ("frames", "samples")):
            self._write_segment()
        ensure_space(self.run_dir, self.segments_bytes(), "the consolidated trajectory.h5")
        self._write_trajectory(final=True)
        self._finalized = True
        fault("final:before-rmtree")
        shutil.rmtree(self._segment_dir)

    def pending_bytes(self):
        """Bytes of the frames and samples buffered since the last commit (what the next segment holds)."""
        return sum(buf.rows.nbytes + 16 * buf.n for buffers in self._buffers.values() for buf in buffers.values())

    def segments_bytes(self):
        """Bytes of the committed segment files (what the consolidated trajectory.h5 will hold)."""
        total = 0
        for i in range(len(self._segments)):
            try:
                total += os.path.getsize(os.path.join(self._segment_dir, self._segment_name(i)))
            except OSError:
                pass
        return total

    # -- buffering ---------------------------------------------------------------------------

    def _append(self, kind, step, time, values):
        buffers = self._buffers[kind]
        # Validate every row before appending any, so a bad call leaves the buffers aligned.
        rows = {name: np.asarray(v) for name, v in values.items()}
        for name, row in rows.items():
            if row.shape != buffers[name].row_shape:
                raise ValueError(f"{name}: shape {row.shape}, expected {buffers[name].row_shape}")
        step, time = int(step), float(time)
        if len(rows) != len(buffers) - 2:
            raise ValueError(f"{kind}: got {sorted(rows)}, expected {sorted(set(buffers) - {'step', 'time'})}")
        buffers["step"].append(step)
        buffers["time"].append(time)
        for name, row in rows.items():
            buffers[name].append(row)

    def _check_open(self):
        if self._finalized:
            raise RuntimeError(f"{self._path} is finalized; no more frames, samples or commits")

    # -- segments ----------------------------------------------------------------------------

    def _segment_name(self, index):
        return f"seg-{index:06d}.h5"

    def _write_segment(self):
        index = len(self._segments)
        with atomic_h5_file(os.path.join(self._segment_dir, self._segment_name(index))) as f:
            f.attrs["format"] = SEGMENT_FORMAT
            f.attrs["version"] = SEGMENT_VERSION
            f.attrs["index"] = index
            for kind, buffers in self._buffers.items():
                group = f.create_group(kind)
                for name, buf in buffers.items():
                    group.create_dataset(name, data=buf.rows)
        if self.contacts:
            self._contact_counts = np.concatenate(
                [self._contact_counts, self._buffers["frames"]["contact_count"].rows])
        self._segments.append({kind: next(iter(buffers.values())).n if kind == "contacts" else buffers["step"].n
                               for kind, buffers in self._buffers.items()})
        for buffers in self._buffers.values():
            for buf in buffers.values():
                buf.clear()

    def _read_segment_counts(self, index):
        path = os.path.join(self._segment_dir, self._segment_name(index))
        try:
            with h5py.File(path, "r") as f:
                if f.attrs.get("format") != SEGMENT_FORMAT:
                    raise InputError(f"{path} is not a drumsim trajectory segment")
                counts = {}
                for kind, buffers in self._buffers.items():
                    if set(f[kind]) != set(buffers):
                        raise InputError(f"{path}: {kind} {sorted(f[kind])} differ from this run's {sorted(buffers)}")
                    for name, buf in buffers.items():
                        if f[kind][name].shape[1:] != buf.row_shape:
                            raise InputError(f"{path}: {kind}/{name} has rows of shape "
                                             f"{f[kind][name].shape[1:]}, this run {buf.row_shape}")
                    counts[kind] = len(f[kind]["bodies" if kind == "contacts" else "step"])
                return counts
        except (OSError, KeyError) as e:
            raise InputError(f"cannot resume: segment {path} is missing or unreadable ({e})") from e

    def _read_contact_counts(self, index):
        path = os.path.join(self._segment_dir, self._segment_name(index))
        with h5py.File(path, "r") as f:
            counts = f["frames/contact_count"][...]
        if counts.sum() != self._segments[index]["contacts"]:
            raise InputError(f"cannot resume: {path} has {self._segments[index]['contacts']} contact rows, "
                             f"its frames count {counts.sum()}")
        return counts

    def _remove_segments_from(self, first):
        """Delete segments with index >= first and any stale .tmp files."""
        for name in os.listdir(self._segment_dir):
            match = _SEGMENT_NAME.match(name)
            if match and (match.group(2) or int(match.group(1)) >= first):
                os.unlink(os.path.join(self._segment_dir, name))

    def _trajectory_is_final(self):
        try:
            with h5py.File(self._path, "r") as f:
                return f.attrs.get(LAYOUT_ATTR) == "final"
        except OSError:  # missing or unreadable: it gets rebuilt
            return False

    # -- trajectory.h5 -----------------------------------------------------------------------

    def _write_trajectory(self, final):
        with atomic_h5_file(self._path, fault_point="final:before-replace" if final else None) as f:
            f.attrs[LAYOUT_ATTR] = "final" if final else "segmented"
            self._write_static(f)
            copies = []  # (dataset, kind, name): filled from the segments when final
            series = (("frames", "particles/bodies", self._frame_fields),
                      ("samples", "observables", self._sample_fields))
            f.require_group("observables")
            frame_clock = None
            for kind, parent, fields in series:
                counts = [segment[kind] for segment in self._segments]
                clock = None  # step/time datasets, created once and hard-linked into every element
                for name, (unit, shape, dtype) in fields.items():
                    group = f.require_group(f"{parent}/{name}")
                    if clock is None:
                        clock = (self._series(group, "step", kind, (), np.int64, counts, final, copies),
                                 self._series(group, "time", kind, (), np.float64, counts, final, copies))
                        set_unit(clock[1], "s")
                    else:
                        group["step"], group["time"] = clock
                    value = self._series(group, "value", kind, shape, dtype, counts, final, copies, source=name)
                    if unit:
                        set_unit(value, unit)
                if kind == "frames":
                    frame_clock = clock
            if self.contacts:
                self._write_contacts(f, frame_clock, final, copies)
            if copies:
                self._copy_from_segments(copies)

    def _write_contacts(self, f, frame_clock, final, copies):
        """/contacts: per frame (step, time: the frames' clock) the rows offset[k]:offset[k+1] of
        the flat bodies [M, 2], force [M, 2] dyn (on bodies[:, 1], by bodies[:, 0]) and point [M, 2] cm."""
        group = f.create_group("contacts")
        group.attrs["description"] = (
            "per-frame contacts: frame k owns rows offset[k]:offset[k+1] of bodies, force, point; "
            "force (dyn, per cm of depth) acts on bodies[:, 1] at point (cm), its negative on bodies[:, 0]")
        group["step"], group["time"] = frame_clock
        offset = group.create_dataset("offset", data=np.concatenate([[0], np.cumsum(self._contact_counts)])
                                      .astype(np.int64))
        offset.attrs["description"] = "[T + 1] first contact row of each frame, then the row count"
        counts = [segment["contacts"] for segment in self._segments]
        for name, (unit, shape, dtype) in CONTACT_FIELDS.items():
            dset = self._series(group, name, "contacts", shape, dtype, counts, final, copies)
            if unit:
                set_unit(dset, unit)
        group["bodies"].attrs["particles_group"] = f["particles/bodies"].ref

    def _series(self, group, dset_name, kind, row_shape, dtype, counts, final, copies, source=None):
        """Create `group/dset_name` with rows from every segment's `kind/source`: virtual during
        the run, real (to be filled by the copy pass) when final or when there are no rows."""
        source = source or dset_name
        total = sum(counts)
        fill = -1 if np.issubdtype(dtype, np.integer) else np.nan  # shows a segment gone missing
        if final or total == 0:
            row_bytes = int(np.prod(row_shape, dtype=np.int64)) * np.dtype(dtype).itemsize
            chunk_rows = max(1, min(total, _CHUNK_BYTES // max(1, row_bytes)))
            dset = group.create_dataset(dset_name, shape=(total, *row_shape), dtype=dtype,
                                        maxshape=(None, *row_shape), chunks=(chunk_rows, *row_shape))
            if total:
                copies.append((dset, kind, source))
            return dset
        layout = h5py.VirtualLayout(shape=(total, *row_shape), dtype=dtype)
        start = 0
        for index, count in enumerate(counts):
            if count:  # zero-row segments have nothing to map
                layout[start:start + count] = h5py.VirtualSource(
                    f"{SEGMENTS}/{self._segment_name(index)}", f"{kind}/{source}", shape=(count, *row_shape))
                start += count
        return group.create_virtual_dataset(dset_name, layout, fillvalue=fill)

    def _copy_from_segments(self, copies):
        # One pass over the segments (one open file at a time), copying every dataset's rows.
        starts = {kind: 0 for kind in self._buffers}
        for index, counts in enumerate(self._segments):
            with h5py.File(os.path.join(self._segment_dir, self._segment_name(index)), "r") as src:
                for dset, kind, name in copies:
                    if counts[kind]:
                        start = starts[kind]
                        dset[start:start + counts[kind]] = src[f"{kind}/{name}"][...]
            for kind in starts:
                starts[kind] += counts[kind]

    def _write_connectivity(self, f, bodies):
        """H5MD 1.1 /connectivity: tuple lists of body ids (rows of /particles/bodies), enough to
        rebuild the grains without drumsim: `grains` [G, K] (the bodies of grain g, -1 padded) and
        `beams` [L, 2] (the bodies each beam joins, wall beams included). The body-frame shapes are
        static: /particles/bodies/shape/vertices."""
        conn = f.create_group("connectivity")
        grains = conn.create_dataset("grains", data=_grain_table(self._meta["grain"]))
        grains.attrs["description"] = "row g: the body ids of grain g, padded with -1 (wall bodies: grain -1, not listed)"
        beams = conn.create_dataset("beams", data=self._meta["links"])
        beams.attrs["description"] = "the two body ids each beam (elastic link) joins, grains' and wall elements'"
        for dset in (grains, beams):
            dset.attrs["particles_group"] = bodies.ref

    def _write_static(self, f):
        meta = self._meta
        h5md = f.create_group("h5md")
        h5md.attrs["version"] = np.array([1, 1], dtype=np.int32)
        _write_author_and_provenance(h5md, meta)
        creator = h5md.create_group("creator")
        creator.attrs["name"] = "drumsim"
        creator.attrs["version"] = meta["creator_version"]

        units = h5md.create_group("modules/units")
        units.attrs["version"] = UNITS_MODULE_VERSION
        units.attrs["system"] = _fixed_ascii(UNIT_SYSTEM)
        units.attrs["description"] = ("CGS values, written with the symbols of the H5MD SI table (cm, g, s, rad): "
                                      "dyn as g cm s-2, erg and dyn cm as g cm+2 s-2")

        bodies = f.create_group("particles/bodies")
        box = bodies.create_group("box")
        box.attrs["dimension"] = np.int32(2)
        box.attrs["boundary"] = ["none", "none"]
        for field in BODY_FIELDS:
            dset = bodies.create_dataset(field.name, data=meta[_BODY_META[field.name]])
            if field.unit:
                set_unit(dset, field.unit)
            dset.attrs["description"] = field.doc
        self._write_connectivity(f, bodies)

        parameters = f.create_group("parameters")
        parameters.create_dataset("config", data=meta["config_text"], dtype=h5py.string_dtype())
        drum = parameters.create_group("drum")
        drum.attrs["center"] = meta["drum_center"]
        drum.attrs["radius"] = meta["drum_radius"]
        drum.attrs["dt"] = meta["dt"]
        drum.attrs["description"] = "center [2] and radius in cm; dt, the integration time step, in s"


_ASCII = h5py.string_dtype("ascii")


def _fixed_ascii(text: str):
    """A scalar fixed-length ASCII string, as the units module asks of `unit` and `system`."""
    return np.bytes_(text.encode("ascii"))


def set_unit(dset, unit):
    """The H5MD `unit` attribute: a scalar fixed-length ASCII string (units module)."""
    dset.attrs["unit"] = _fixed_ascii(unit)


def _grain_table(grain):
    """[G, K] body ids of each grain (row g: grain g), padded with -1; K the most bodies of a grain."""
    members = np.flatnonzero(grain >= 0)
    if members.size == 0:
        return np.zeros((0, 1), dtype=np.int64)
    g = grain[members]
    n_grains = int(g.max()) + 1
    count = np.bincount(g, minlength=n_grains)
    table = np.full((n_grains, max(1, int(count.max()))), -1, dtype=np.int64)
    order = np.argsort(g, kind="stable")
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    slot = np.arange(members.size) - start[g[order]]
    table[g[order], slot] = members[order]
    return table


def _write_author_and_provenance(h5md, meta):
    """`/h5md/author` (name, and email when given) and `/h5md/provenance`: attribute `json`, the
    run's record (RUN/run.json: run id, source, one provenance entry per start and resume), and the
    latest entry's main fields as plain attributes (docs/RUNS.md)."""
    author = h5md.create_group("author")
    author.attrs["name"] = meta["author"]
    if meta.get("author_email"):
        author.attrs["email"] = str(meta["author_email"])
    record = meta.get("provenance")
    if not record:
        return
    import json

    group = h5md.create_group("provenance")
    group.attrs["json"] = json.dumps(record)
    group.attrs["run_id"] = str(record.get("run_id", ""))
    latest = (record.get("segments") or [{}])[-1]
    git = latest.get("git") or {}
    flat = {"drumsim_version": latest.get("drumsim_version"), "git_commit": git.get("commit"),
            "git_dirty": git.get("dirty"), "host": latest.get("host"), "user": latest.get("user"),
            "start_utc": latest.get("start_utc"), "command": " ".join(latest.get("command") or []),
            "seed": latest.get("seed"), "threads": latest.get("threads"),
            **{f"{k}_version": v for k, v in (latest.get("versions") or {}).items()}}
    for key, value in flat.items():
        if value is not None:
            group.attrs[key] = value


def _checked_meta(meta):
    """Copy of `meta` with arrays of the documented dtypes; raises ValueError on a missing key or
    inconsistent shapes."""
    missing = [key for key in _META_KEYS if key not in meta]
    if missing:
        raise ValueError(f"trajectory meta lacks {missing}")
    out = {
        "mass": np.array(meta["mass"], dtype=np.float64),
        "inertia": np.array(meta["inertia"], dtype=np.float64),
        "grain": np.array(meta["grain"], dtype=np.int64),
        "species": np.array(meta["species"], dtype=np.int64),
        "vertices": np.array(meta["vertices"], dtype=np.float64),
        "radius": np.array(meta["radius"], dtype=np.float64),
        "config_text": str(meta["config_text"]),
        "drum_center": np.array(meta["drum_center"], dtype=np.float64),
        "drum_radius": float(meta["drum_radius"]),
        "dt": float(meta["dt"]),
        "creator_version": str(meta["creator_version"]),
        "author": str(meta.get("author") or os.environ.get("USER") or "unknown"),
        "links": np.array(meta.get("links", np.zeros((0, 2))), dtype=np.int64).reshape(-1, 2),


        "author_email": str(meta.get("author_email") or ""),
        "provenance": meta.get("provenance"),
    }
    n = len(out["mass"])
    expected = {"mass": (n,), "inertia": (n,), "grain": (n,), "species": (n,), "vertices": (n, 3, 2),
                "radius": (n,), "drum_center": (2,)}
    for key, shape in expected.items():
        if out[key].shape != shape:
            raise ValueError(f"trajectory meta {key!r}: shape {out[key].shape}, expected {shape}")
    if out["links"].size and not (0 <= out["links"].min() and out["links"].max() < n):
        raise ValueError(f"trajectory meta 'links': body ids outside 0 … {n - 1}")
    return out

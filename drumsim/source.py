"""The state a new run starts from with ``drumsim run CONFIG --from RUN[:TIME]`` (docs/RUNS.md).

``RUN`` alone is the source run's last checkpoint (``RUN/checkpoint.h5``): every Gear derivative, the
ring's phase. ``RUN:TIME`` (s) is the kept checkpoint at TIME (``output.keep_checkpoints``) when
there is one, else the trajectory frame nearest TIME (positions and velocities; the higher Gear
derivatives then start from the forces, as at any start). A source file from disk is untrusted
input: every field is checked before a kernel sees it, and a bad one is exit 2 and one line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError

# bounds of what a source file may declare before it is read (a crafted file must not make us
# allocate terabytes): bodies of the largest run (models.MAX_GRAINS grains of 5 bodies and a wall),
# and rows of a frame clock or a sample series
MAX_BODIES = 6_000_000
MAX_ROWS = 100_000_000


@dataclass
class SourceState:
    """What ``--from`` takes from the source run: the bodies' state and where it came from.

    ``gear`` [6, N, 3] (cm, rad; scaled derivatives dt^k/k! d^k/dt^k at the source's ``dt``), or
    only rows 0 and 1 meaningful when ``full_gear`` is False (a trajectory frame); ``clock`` [2]
    (ring phase, rad); ``dt`` s, the source's step; ``record``: the provenance entry (path, kind,
    file, time s, step, config hash)."""

    gear: np.ndarray
    clock: np.ndarray
    full_gear: bool
    dt: float
    record: dict
    bodies: dict


def parse_from(spec: str) -> tuple[Path, float | None]:
    """``RUN`` or ``RUN:TIME`` → (run directory, TIME in s or None). A directory whose name holds a
    colon is taken whole when it exists."""
    spec = str(spec)
    if Path(spec).is_dir() or ":" not in spec:
        return Path(spec), None
    head, tail = spec.rsplit(":", 1)
    try:
        t = float(tail)
    except ValueError:
        raise InputError(f"--from {spec}: TIME = {tail!r} is not a number of seconds (RUN or RUN:TIME)") from None
    if not math.isfinite(t) or t < 0:
        raise InputError(f"--from {spec}: TIME = {tail} s; allowed a finite time >= 0 s")
    return Path(head), t


def _bodies_of_trajectory(path: Path, where: str) -> dict:
    import h5py

    try:
        with h5py.File(path, "r", locking=False) as f:
            b = f["particles/bodies"]
            shapes = {"grain": ("grain",), "species": ("species",), "vertices": ("shape/vertices", 3, 2),
                      "radius": ("shape/radius",)}
            n = b["grain"].shape[0] if b["grain"].ndim == 1 else -1
            if not 0 < n <= MAX_BODIES:
                raise InputError(f"{where}: {path}: /particles/bodies/grain has shape {list(b['grain'].shape)}; "
                                 f"allowed [N] with 0 < N <= {MAX_BODIES}")
            out = {}
            for key, (name, *rest) in shapes.items():   # every body array of the same N, checked before reading
                if tuple(b[name].shape) != (n, *rest):
                    raise InputError(f"{where}: {path}: /particles/bodies/{name} has shape {list(b[name].shape)}; "
                                     f"the trajectory has {n} bodies, so [{', '.join(map(str, (n, *rest)))}]")
                out[key] = b[name][...]
            out["drum_radius"] = float(f["parameters/drum"].attrs["radius"])
            return out
    except (OSError, KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{where}: {path} is missing or not a drumsim trajectory ({' '.join(str(exc).split())})") from None


def _read_frame(path: Path, t: float, frame_interval: float, where: str, kept: str = "", n_bodies: int = 0):
    """The frame of ``path`` nearest ``t`` (s): (index, step, time, position, angle, velocity,
    angular_velocity, drum angle at that step)."""
    import h5py

    try:
        with h5py.File(path, "r", locking=False) as f:
            b = f["particles/bodies"]
            for name in ("position/time", "position/step", "observables/drum_angle/step",
                         "observables/drum_angle/value"):
                ds = f[name] if name.startswith("observables") else b[name]
                if ds.ndim != 1 or ds.shape[0] > MAX_ROWS:
                    raise InputError(f"{where}: {path}: {ds.name} has shape {list(ds.shape)}; allowed [T] "
                                     f"with T <= {MAX_ROWS}")
            times = b["position/time"][...]
            steps = b["position/step"][...]
            if times.size == 0:
                raise InputError(f"{where}: {path} holds no frame yet")
            if steps.shape != times.shape:
                raise InputError(f"{where}: {path}: /particles/bodies/position/step and time differ in length")
            k = int(np.argmin(np.abs(times - t)))
            if abs(times[k] - t) > 0.5 * frame_interval + 1e-12:
                raise InputError(f"{where}: t = {t:g} s is outside the trajectory (frames at {times[0]:g} … "
                                 f"{times[-1]:g} s every {frame_interval:g} s{kept})")
            arrays = []
            for name, rest in (("position", (2,)), ("angle", ()), ("velocity", (2,)), ("angular_velocity", ())):
                ds = b[name]["value"]
                if ds.ndim != 2 + len(rest) or ds.shape[0] <= k or tuple(ds.shape[1:]) != (n_bodies, *rest):
                    raise InputError(f"{where}: {path}: {ds.name} has shape {list(ds.shape)}; the trajectory has "
                                     f"{n_bodies} bodies and {times.size} frames, so "
                                     f"[{times.size}, {', '.join(map(str, (n_bodies, *rest)))}]")
                arrays.append(ds[k])
            s_step = f["observables/drum_angle/step"][...]
            s_val = f["observables/drum_angle/value"][...]
    except (OSError, KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{where}: {path} is not a readable drumsim trajectory ({' '.join(str(exc).split())})") from None
    if s_step.size == 0 or s_step.shape != s_val.shape:
        raise InputError(f"{where}: {path} has no ring-angle samples (observables/drum_angle) to place the wall")
    hit = np.flatnonzero(s_step == steps[k])
    # the ring's phase at the frame: the sample of the same step (exact), else between samples
    # (Ω is constant within a segment, so linear in the step)
    phase = float(s_val[hit[0]]) if hit.size else float(np.interp(steps[k], s_step, s_val))
    return (k, int(steps[k]), float(times[k]), *arrays, phase)


def read_source(spec: str) -> SourceState:
    """Resolve ``--from RUN[:TIME]`` into the state to start from (raises InputError, one line)."""
    from .io.checkpoint import kept_checkpoints, read_checkpoint, read_checkpoint_attrs
    from .io.rundir import CHECKPOINT, config_hash as _config_hash, read_run_config

    run_dir, t = parse_from(spec)
    where = f"--from {spec}"
    if not run_dir.is_dir() or not (run_dir / "config.toml").is_file():
        raise InputError(f"{where}: {run_dir} is not a run directory (it needs config.toml and a checkpoint "
                         f"or trajectory)")
    cfg = read_run_config(run_dir)
    dt = cfg["time.dt"]
    config_hash = _config_hash(cfg.run_toml())
    bodies = _bodies_of_trajectory(run_dir / "trajectory.h5", where)
    bodies["shape"] = cfg["grains.shape"]
    record = {"run": str(run_dir.resolve()), "config_hash": config_hash}
    ck_path = None
    if t is None:
        ck_path = run_dir / CHECKPOINT
        if not ck_path.is_file():
            raise InputError(f"{where}: {run_dir} has no {CHECKPOINT} (give RUN:TIME to start from a frame)")
    else:
        candidates = [(s, Path(p)) for s, p in kept_checkpoints(run_dir)]
        if (run_dir / CHECKPOINT).is_file():
            try:
                a = read_checkpoint_attrs(run_dir / CHECKPOINT)
                if isinstance(a.get("step"), int):
                    candidates.append((a["step"], run_dir / CHECKPOINT))
            except InputError:
                pass
        at = [p for s, p in candidates if abs(s * dt - t) <= 0.5 * dt]
        ck_path = at[0] if at else None
    if ck_path is not None:
        n = len(bodies["grain"])
        arrays, attrs = read_checkpoint(ck_path, expect={"gear": (6, n, 3), "clock": (2,)})
        gear, clock = arrays.get("gear"), arrays.get("clock")
        if gear is None or gear.shape != (6, n, 3) or gear.dtype != np.float64:
            raise InputError(f"{where}: {ck_path}: array 'gear' is missing or not float64 [6, {n}, 3]")
        if clock is None or clock.shape != (2,) or clock.dtype != np.float64:
            raise InputError(f"{where}: {ck_path}: array 'clock' is missing or not float64 [2]")
        if not (np.all(np.isfinite(gear)) and np.all(np.isfinite(clock))):
            raise InputError(f"{where}: {ck_path}: the state holds NaN or infinity")
        step = attrs.get("step")
        if isinstance(step, bool) or not isinstance(step, int) or step < 0:
            raise InputError(f"{where}: {ck_path}: attribute 'step' = {step!r}; allowed an integer >= 0")
        if attrs.get("config_hash") != config_hash:
            raise InputError(f"{where}: {ck_path} belongs to another configuration than {run_dir / 'config.toml'}")
        record.update(kind="checkpoint", file=str(ck_path.resolve()), step=step, time=step * dt)
        return SourceState(np.array(gear), np.array(clock), True, dt, record, bodies)
    kept = ", ".join(f"{s * dt:g}" for s, _ in kept_checkpoints(run_dir))
    k, step, time, pos, ang, vel, om, phase = _read_frame(run_dir / "trajectory.h5", t, cfg["output.frame_interval"],
                                                          where, f"; kept checkpoints at {kept} s" if kept else "",
                                                          n_bodies=len(bodies["grain"]))
    for name, a in (("position", pos), ("angle", ang), ("velocity", vel), ("angular_velocity", om)):
        if not np.all(np.isfinite(a)):
            raise InputError(f"{where}: frame {k} ({name}) holds NaN or infinity")
    n = len(bodies["grain"])
    gear = np.zeros((6, n, 3))
    gear[0, :, :2], gear[0, :, 2] = pos, ang
    gear[1, :, :2], gear[1, :, 2] = vel * dt, om * dt
    record.update(kind="frame", file=str((run_dir / "trajectory.h5").resolve()), frame=k, step=step, time=time)
    return SourceState(gear, np.array([phase, 0.0]), False, dt, record, bodies)


def check_bodies(src: SourceState, sim, spec: str) -> None:
    """The bodies of the source and of the new configuration must be the same ones (count, kind,
    grain membership, shape and size): raise InputError naming the first difference."""
    sc = sim.scenario
    where = f"--from {spec}"
    b = src.bodies
    if b["shape"] != sim.cfg["grains.shape"]:
        raise InputError(f"{where}: grains.shape = {b['shape']!r} in the source, {sim.cfg['grains.shape']!r} here")
    if len(b["grain"]) != sim.n:
        raise InputError(f"{where}: the source has {len(b['grain'])} bodies ({int(b['grain'].max()) + 1} grains), "
                         f"this config {sim.n} ({sc.n_grains} grains); grains.fill/n_grains, seed and the "
                         f"drum.* keys must give the same bodies")
    if abs(b["drum_radius"] - sc.drum_radius) > 1e-12 * sc.drum_radius:
        raise InputError(f"{where}: drum.diameter = {2 * b['drum_radius']:g} cm in the source, "
                         f"{2 * sc.drum_radius:g} cm here")
    for name, mine, what in (("species", sc.species, "the body kinds (species)"),
                             ("grain", sc.grain, "the grain each body belongs to"),
                             ("vertices", sc.vertices, ("the bodies' shapes and sizes (vertices; seed, "
                                                        "grains.size_min/size_max, drum.wall_size)")),
                             ("radius", sc.radius, "the bodies' radii")):
        theirs = np.asarray(b[name])
        if theirs.shape != np.shape(mine) or not np.allclose(theirs, mine, rtol=1e-12, atol=0.0):
            raise InputError(f"{where}: {what} differ between the source and this config")

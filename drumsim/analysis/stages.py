"""Split a run's samples and frames into its Ω stages (docs/MODEL.md §10 schedule) and decide completeness."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Stage", "StageTable", "stage_duration_from_config"]


def stage_duration_from_config(config: dict):
    """A function Ω ↦ scheduled stage duration (s) from the resolved config, or None if unknown.

    ``schedule.stage_time`` (s) when set and > 0, else ``schedule.stage_rotations``·2π/Ω (default
    0.5 rotation, docs/CONFIG.md) when the config has a ``[schedule]`` table.
    """
    sched = config.get("schedule") if isinstance(config, dict) else None
    if not isinstance(sched, dict):
        return None
    st = sched.get("stage_time")
    if isinstance(st, (int, float)) and not isinstance(st, bool) and st > 0:
        return lambda omega: float(st)
    rot = sched.get("stage_rotations", 0.5)
    if isinstance(rot, (int, float)) and not isinstance(rot, bool) and rot > 0:
        return lambda omega: float(rot) * 2.0 * math.pi / omega if omega > 0 else math.inf
    return None


@dataclass
class Stage:
    """One measured stage (stage index ≥ 0).

    ``samples [S_k]`` and ``frames [F_k]`` are indices into the run's sample and frame arrays.
    ``duration`` (s) is the time the samples cover (last − first + one sample interval);
    ``expected_duration`` (s) the scheduled one (None if the config does not say).
    """

    index: int
    branch: int  # +1 up, −1 down
    omega: float  # 1/s
    samples: np.ndarray
    frames: np.ndarray
    t_start: float
    t_end: float
    duration: float
    expected_duration: float | None
    complete: bool
    reason: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def branch_name(self) -> str:
        return "up" if self.branch > 0 else "down"


class StageTable:
    """Stages present in a run and whether each is complete.

    A stage is complete when a later stage has started (the engine moved on by its own schedule),
    or, for the last stage present, when its samples cover the scheduled duration within 1.5 sample
    intervals. With no schedule in the config, the last stage counts as complete only if the
    trajectory has been finalized (no virtual datasets, i.e. the run ended).

    Branch: from the ``branch`` observable (sign of its median in the stage); without it, a stage is
    "up" when its Ω is above the previous stage's (the first stage: up unless
    ``schedule.branches = "down"``).

    ``compute(sample_time [S], sample_step [S] | None, stage [S], omega [S], branch [S] | None,
    frame_time [T], frame_step [T] | None)``. Attributes: ``stages`` (all present, list of
    :class:`Stage`), ``complete`` / ``incomplete`` (lists), ``frame_stage [T]`` (−1 relax), ``dt_sample``.
    """

    def __init__(self, config: dict | None = None, finalized: bool = False):
        self.config = config or {}
        self.duration_of = stage_duration_from_config(self.config)
        self.finalized = bool(finalized)

    def compute(self, sample_time, sample_step, stage, omega, branch, frame_time, frame_step):
        t = np.asarray(sample_time, dtype=float)
        st = np.rint(np.asarray(stage, dtype=float)).astype(np.int64)
        om = np.asarray(omega, dtype=float)
        br = None if branch is None else np.asarray(branch, dtype=float)
        self.dt_sample = float(np.median(np.diff(t))) if t.size > 1 else 0.0

        # frames → stage of the latest sample at or before the frame (by step when usable)
        ft = np.asarray(frame_time, dtype=float)
        use_step = (sample_step is not None and frame_step is not None and len(sample_step) > 1
                    and np.all(np.diff(sample_step) > 0))
        if use_step:
            k = np.searchsorted(np.asarray(sample_step), np.asarray(frame_step), side="right") - 1
        else:
            eps = 1e-9 * max(1.0, float(np.max(np.abs(t))) if t.size else 1.0)
            k = np.searchsorted(t, ft + eps, side="right") - 1
        self.frame_stage = np.where(k >= 0, st[np.clip(k, 0, max(len(st) - 1, 0))], -1) \
            if st.size else np.full(ft.size, -1)

        indices = sorted(int(s) for s in np.unique(st) if s >= 0)
        sched = self.config.get("schedule", {}) if isinstance(self.config, dict) else {}
        first_branch = -1 if (isinstance(sched, dict) and sched.get("branches") == "down") else 1
        self.stages = []
        prev_omega = None
        for pos, s in enumerate(indices):
            idx = np.flatnonzero(st == s)
            w = float(np.median(om[idx]))
            if br is not None and np.any(np.isfinite(br[idx])):
                b = 1 if np.nanmedian(br[idx]) >= 0 else -1
            elif prev_omega is None:
                b = first_branch
            else:
                b = 1 if w > prev_omega else (-1 if w < prev_omega else self.stages[-1].branch)
            prev_omega = w
            t0, t1 = float(t[idx[0]]), float(t[idx[-1]])
            duration = t1 - t0 + self.dt_sample
            expected = self.duration_of(w) if self.duration_of is not None else None
            last = pos == len(indices) - 1
            if not last:
                complete, reason = True, ""
            elif expected is not None:
                complete = duration >= expected - 1.5 * self.dt_sample
                reason = "" if complete else (f"data end after {duration:.4g} s of the scheduled "
                                              f"{expected:.4g} s")
            else:
                complete = self.finalized
                reason = "" if complete else "last stage of an unfinished run (no schedule in config)"
            frames = np.flatnonzero(self.frame_stage == s)
            self.stages.append(Stage(index=s, branch=b, omega=w, samples=idx, frames=frames,
                                     t_start=t0, t_end=t1, duration=duration,
                                     expected_duration=expected, complete=bool(complete),
                                     reason=reason))
        self.complete = [s for s in self.stages if s.complete]
        self.incomplete = [s for s in self.stages if not s.complete]
        return self

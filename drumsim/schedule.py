"""The Ω schedule (paper §4, docs/MODEL.md §10) as a list of segments of whole steps.

Settle at Ω = 0 (stage −1), relax at the first stage's Ω (stage −1), then the measured stages 0, 1, …:
up Ω_min, Ω_min + ΔΩ, …, Ω_max; down Ω_max − ΔΩ, …, Ω_min. A stage lasts ``stage_time`` or
``stage_rotations``·2π/Ω (half a rotation by default). Ω changes only at segment boundaries.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

BRANCH_RELAX = 0
BRANCH_UP = 1
BRANCH_DOWN = -1


@dataclass(frozen=True)
class Segment:
    stage: int        # −1 settle/relax, then 0, 1, …
    branch: int       # 0 relax, +1 up, −1 down
    omega: float      # 1/s, clockwise positive
    start: int        # first step (the step count before it)
    steps: int

    @property
    def end(self) -> int:
        return self.start + self.steps


def omegas(cfg) -> list[tuple[int, float]]:
    lo, hi, d = cfg["schedule.omega_min"], cfg["schedule.omega_max"], cfg["schedule.omega_step"]
    n = int(round((hi - lo) / d)) + 1
    up = [round(lo + k * d, 12) for k in range(n)]
    up[-1] = min(up[-1], hi) if n > 1 else up[-1]
    br = cfg["schedule.branches"]
    if br == "up":
        return [(BRANCH_UP, w) for w in up]
    if br == "down":
        return [(BRANCH_DOWN, w) for w in reversed(up)]
    return [(BRANCH_UP, w) for w in up] + [(BRANCH_DOWN, w) for w in reversed(up[:-1])]


def build_schedule(cfg, settle_steps: int | None = None) -> list[Segment]:
    """The segments of a run. ``settle_steps``: the step at which settling ended (the bed came to
    rest, ``schedule.settle_speed``); None while it has not, so that the settle segment runs to its
    cap ``schedule.settle_time``."""
    dt = cfg["time.dt"]
    stages = omegas(cfg)
    segs = []
    t = 0
    settle = int(round(cfg["schedule.settle_time"] / dt)) if settle_steps is None else int(settle_steps)
    if settle:
        segs.append(Segment(-1, BRANCH_RELAX, 0.0, t, settle))
        t += settle
    relax = int(round(cfg["schedule.relax_time"] / dt))
    if relax:
        segs.append(Segment(-1, BRANCH_RELAX, stages[0][1], t, relax))
        t += relax
    for k, (branch, w) in enumerate(stages):
        dur = cfg["schedule.stage_time"] or cfg["schedule.stage_rotations"] * 2.0 * math.pi / w
        n = max(1, int(round(dur / dt)))
        segs.append(Segment(k, branch, w, t, n))
        t += n
    return segs


def segment_at(segs: list[Segment], step: int) -> Segment:
    """The segment that the step after ``step`` belongs to (the last one at the end)."""
    for s in segs:
        if step < s.end:
            return s
    return segs[-1]


def total_steps(segs: list[Segment]) -> int:
    return segs[-1].end

"""The disk models' parts of the stability check (docs/MODELS.md §5). CGS units.

Each part is a linear mode whose Gear map is checked exactly (``numerics.gear_dt_max_1dof``, times
STABILITY_MARGIN); pure damping modes have no frequency and report ω = 0:

* Hertz contact of the two lightest grain disks (and of one on a wall disk) at the largest overlap
  of an impact at ``impact_speed``: ω_c = ``forces.hertz_omega``, damped at rate γ_N;
* normal damping of a disk held by N_CONTACTS_MAX contacts: Γ_N = (N/2)·γ_N;
* shear damping: a free disk's spin mode Γ_S = 2N·γ_S (m a²/J = 2); a compound grain's locked spin
  Γ_S = N·γ_S·(1 + m a²/I) with a its corner disk's outer reach;
* compound springs: ω_s² the top eigenvalue of the smallest grain's stiffness matrix, damped at
  Γ_c = ω_s²·c/k (the damping matrix is c/k times the stiffness matrix).
"""

from __future__ import annotations

import math

import numpy as np

from .forces import compound_layout, compound_stiffness_eigenvalues, hertz_omega
from ...numerics import gear_dt_max_1dof

N_CONTACTS_MAX = 6            # contacts per disk assumed by the damping-rate checks (MODELS §5)
STABILITY_MARGIN = 0.92       # fraction of the exact Gear bound used (MODELS §5: 0.3/0.327, 0.15/0.164)


def impact_speed(cfg) -> float:
    """Largest normal impact speed assumed (cm/s): a fall across the drum, √(2gD) with g =
    ``drum.gravity``, +10 %, plus the wall speed Ω_max·R. About 100 cm/s for D = 4 cm (MODELS §5)."""
    D = cfg["drum.diameter"]
    return 1.1 * math.sqrt(2.0 * cfg["drum.gravity"] * D) + cfg["schedule.omega_max"] * 0.5 * D


def _contact_parts(cfg, sc, part) -> None:
    """The parts every disk model has: Hertz contacts (grain–grain, grain–wall), normal damping."""
    gn = cfg["disks.gamma_n"]
    Y = cfg["disks.Y"]
    m_min = float(sc.mass[sc.grain >= 0].min())
    v = impact_speed(cfg)
    if Y > 0.0:
        part("disk contact (disks.Y)", hertz_omega(0.5 * m_min, v, Y) ** 2, gn)
        part("wall contact (disks.Y)", hertz_omega(m_min, v, Y) ** 2, gn)
    part("normal damping (disks.gamma_n)", 0.0, 0.5 * N_CONTACTS_MAX * gn)


def _collector(cfg):
    out = {}
    c0 = cfg["time.gear_c0"]

    def part(name, w2, gam):
        out[name] = (math.sqrt(w2), STABILITY_MARGIN * gear_dt_max_1dof(w2, gam, c0))
    return out, part


def disk_parts(cfg, sc) -> dict:
    """name → (ω in 1/s, largest stable δt in s) for free disks (module docstring)."""
    out, part = _collector(cfg)
    _contact_parts(cfg, sc, part)
    part("shear damping (disks.gamma_s)", 0.0, 2.0 * N_CONTACTS_MAX * cfg["disks.gamma_s"])
    return out


def compound_parts(cfg, sc) -> dict:
    """name → (ω in 1/s, largest stable δt in s) for compound grains (module docstring)."""
    out, part = _collector(cfg)
    _contact_parts(cfg, sc, part)
    g = int(np.argmin(sc.grain_sizes))
    lay = compound_layout(float(sc.grain_sizes[g]), cfg["grains.density"])
    reach = math.hypot(*lay.offsets[1]) + lay.radius[1]
    I = float(np.sum(lay.mass * np.sum(lay.offsets ** 2, axis=1)))
    part("shear damping (disks.gamma_s)", 0.0, N_CONTACTS_MAX * cfg["disks.gamma_s"] * (1.0 + lay.mass[1] * reach ** 2 / I))
    k, c = cfg["disks.spring_k"], cfg["disks.spring_c"]
    w2 = float(compound_stiffness_eigenvalues(lay, k)[-1])
    part("compound springs (disks.spring_k, spring_c)", w2, w2 * c / k)
    return out

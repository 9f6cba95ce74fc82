"""Stability check before the first step (docs/MODEL.md §7 "Time step and density"; docs/STABILITY.md).

Model-independent: the grain model (drumsim/models/<shape>/stability.py) names its parts, each a
linear mode with its highest frequency ω and the largest δt at which the Gear map
(drumsim/numerics.py) stays stable; δt is stable when it is at most the smallest of them.
ω_max (1/s) reported is the highest undamped natural frequency of these parts. ``time.dt = "auto"``
(``auto_dt``) takes ``time.dt_safety`` of that smallest bound; ``resolve`` turns a config's "auto"
values into numbers.
"""

from __future__ import annotations

import math

import numpy as np

from . import models
from .config import KEYS, Config
from .errors import InputError

from .geometry import segment_depth  # noqa: F401  (its old home: tests and scripts import it from here)

BED_STRAIN_WARN = 0.05
BED_STRAIN_KEYS = ("lower grains.density, or grains.fill or drum.diameter (the bed's depth), or raise "
                   "beams.E or beams.per_link (the links' stiffness)")


def checked_stability_report(cfg, sc) -> dict:
    """``stability_report``, with parameters so extreme that the analysis itself breaks (overflow,
    no convergence) turned into one line that names the keys involved."""
    try:
        with np.errstate(over="raise", invalid="raise"):
            rep = stability_report(cfg, sc)
    except (np.linalg.LinAlgError, FloatingPointError, OverflowError, ZeroDivisionError, ValueError) as exc:
        raise InputError(f"the stability analysis fails for these parameters ({str(exc).splitlines()[0]}): "
                         f"check beams.E = {cfg['beams.E']:g}, beams.I = {cfg['beams.I']:g}, beams.gamma = "
                         f"{cfg['beams.gamma']:g}, contact.Y = {cfg['contact.Y']:g}, grains.density = "
                         f"{cfg['grains.density']:g} and time.dt = {cfg['time.dt']:g}") from None
    if not (math.isfinite(rep["dt_max"]) and rep["dt_max"] > 0):
        raise InputError("the stability analysis finds no stable step for these parameters (beams.E, beams.I, "
                         "beams.gamma, contact.Y, grains.density)")
    return rep


def floor_sig(x: float, digits: int = 2) -> float:
    """x rounded down to ``digits`` significant digits (a resolved δt that reads well and never
    exceeds what was asked)."""
    if not x > 0:
        return x
    e = math.floor(math.log10(x)) - digits + 1
    return float(f"{math.floor(x / 10.0 ** e + 1e-9)}e{e}")


def auto_dt(probe) -> float:
    """``time.dt = "auto"``: ``time.dt_safety`` × the largest stable δt of this scenario (s), rounded
    down to 2 significant digits. ``probe`` is the config with a placeholder ``time.dt`` (the
    bisection starts from it and doubles); the scenario is the one the run will build, and the
    analysis the check before the first step (``stability_report``)."""
    sc = models.get(probe["grains.shape"]).build(probe, np.random.default_rng(probe["seed"]))
    rep = checked_stability_report(probe, sc)
    return floor_sig(probe["time.dt_safety"] * rep["dt_max"], 2)


def resolve(cfg: Config) -> Config:
    """The config with its model-dependent "auto" values made numbers: ``drum.wall_elements``
    becomes the grain model's count for this drum (``models.get(shape).wall_elements``), then
    ``time.dt`` the stable step of ``auto_dt`` (on the scenario with that wall). The runner and
    ``Simulation`` call it; the resolved config is what a run records in its config.toml. A config
    without "auto" comes back unchanged."""
    if cfg["drum.wall_elements"] == "auto":
        n = models.get(cfg["grains.shape"]).wall_elements(cfg)
        hi = KEYS["drum.wall_elements"].hi
        if n > hi:   # say which key the user set: the drum's size, not the count left on "auto"
            raise InputError(f"config key 'drum.diameter' = {cfg['drum.diameter']:g} cm needs {n} wall elements of "
                             f"drum.wall_size = {cfg['drum.wall_size']:g} cm (drum.wall_elements = \"auto\"); at most "
                             f"{hi:g}: a smaller drum or larger wall elements")
        cfg = cfg.with_overrides({"drum.wall_elements": n})
    if cfg["time.dt"] == "auto":
        flat = cfg.flat()
        flat["time.dt"] = 1e-6   # a placeholder: the bisection starts from it and doubles
        cfg = cfg.with_overrides({"time.dt": auto_dt(Config(flat, cfg.source))})
    return cfg


def stability_report(cfg, sc) -> dict:
    """Stability of δt for this scenario: ω_max (1/s), ω_max·δt, the largest stable δt (s), whether
    δt is stable, and the refusal message."""
    dt = cfg["time.dt"]
    model = models.get(cfg["grains.shape"])
    parts = model.stability_parts(cfg, sc)
    omegas = {name: w for name, (w, _) in parts.items()}
    dt_max = {name: d for name, (_, d) in parts.items()}
    which = min(dt_max, key=dt_max.get)
    wmax = max(omegas.values())
    stable = dt <= dt_max[which]
    msg = (f"time.dt = {dt:g} s is unstable for grains.density = {cfg['grains.density']:g} g/cm²: "
           f"ω_max·δt = {wmax * dt:.3g} (ω_max = {wmax:.4g} 1/s); the largest stable δt is "
           f"{dt_max[which]:.3g} s (limited by the {which}); lower time.dt"
           + (" or raise grains.density" if which in model.density_parts else ""))
    return {"omega_max": wmax, "omega_dt": wmax * dt, "dt_max": dt_max[which], "stable": stable,
            "message": msg, "omegas": omegas, "dt_max_parts": dt_max, "limited_by": which}


def self_weight_strain(cfg, sc) -> dict | None:
    """The grain model's estimate of the bed's self-weight link compression (None where the model
    has none): models/squares/stability.py."""
    return models.get(cfg["grains.shape"]).self_weight_strain(cfg, sc)

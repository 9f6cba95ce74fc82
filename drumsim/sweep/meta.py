"""``summary.meta.json``: what is the same in every row of ``summary.csv``, kept out of the rows.

The CSV has one row per point (its id, status, seed, swept values, exit code, time, error and the
scalar results of its analysis). The sidecar holds, once:

- ``columns``: every CSV column in order, with its unit and a short description;
- ``constants``: the fixed overrides of ``[set]`` (the same for every point by construction), and the
  entries of the analysis's summary that describe the analysis rather than measure the run (text,
  and the settings in :data:`ANALYSIS_SETTINGS`) when they are identical in every finished point; a
  value that differs between points stays a column, so nothing is lost;
- ``definitions``: the analysis's ``definitions`` block (what θ, Ω_cr, σ_flow … mean).

Units are CGS in the H5MD/UDUNITS grammar: ``cm``, ``s``, ``s-1``, ``g cm-2``, ``g s-2``, ``deg``,
``rad``; ``1`` for a dimensionless number or a count; ``null`` for text, flags and codes.
"""

from __future__ import annotations

from typing import Any

from drumsim.errors import EXIT_NAMES

from .spec import _canonical

META_FILE = "summary.meta.json"
META_FORMAT = "drumsim-sweep-summary/1"

# summary entries that are settings of the analysis, not results of a run
ANALYSIS_SETTINGS = ("sigma_threshold",)
# nested summary blocks that describe the columns instead of being columns
DEFINITIONS_BLOCK = "definitions"
UNITS_BLOCK = "units"

FIXED_COLUMNS: dict[str, tuple[str | None, str]] = {
    "id": (None, "point id: swept values, seed and a hash of all overrides (docs/SWEEPS.md)"),
    "status": (None, "done | failed | interrupted | running | pending"),
    "seed": ("1", "the point's seed (empty without a seeds list)"),
    "exit_code": (None, "exit code of the point's run: "
                  + ", ".join(f"{code} {name}" for code, name in EXIT_NAMES.items())),
    "elapsed_s": ("s", "wall-clock time of the point's last attempt"),
    "error": (None, "why the point failed"),
}

# Units of the analysis's summary keys, used when a summary.json carries no ``units`` block of its
# own (summaries written before it had one); the block, when present, wins.
SUMMARY_UNITS: dict[str, str | None] = {
    "omega_cr_up": "s-1", "omega_cr_down": "s-1", "hysteresis": "s-1",
    "sigma_threshold": "1",
    "theta_quadratic_a": "deg s+2", "theta_quadratic_a_err": "deg s+2",  # θ = θ_c + a·Ω²
    "theta_lin_slope": "deg s",                                        # θ = b + c·Ω
    "mass_balance": "1", "overlap_max": "1", "overlap_mean": "1",
    "drum_radius": "cm", "grain_size": "cm",
    "theta_com_source": None, "run_finalized": None,
}

def config_unit(key: str) -> str | None:
    """The unit of a config key, as the schema declares it (drumsim/config.py, H5MD grammar);
    None for a string or a flag ("-")."""
    from drumsim.config import KEYS

    k = KEYS.get(key)
    if k is None or k.unit == "-":
        return None
    return k.unit


def summary_unit(key: str, declared: dict[str, Any]) -> str | None:
    """The unit of a summary key: the summary's own ``units`` block, else :data:`SUMMARY_UNITS`,
    else by its name (``…_deg`` degrees, ``n_…`` a count), else ``None`` (text, or not declared)."""
    if isinstance(declared.get(key), str):
        return declared[key]
    if key in SUMMARY_UNITS:
        return SUMMARY_UNITS[key]
    last = key.rsplit(".", 1)[-1]
    if last.endswith("_deg") or "_deg_" in last:
        return "deg"
    if last.startswith("n_"):
        return "1"
    return None


def split_summary(summary: dict[str, Any]) -> tuple[dict[str, Any], dict[str, str], dict[str, Any]]:
    """A flattened scalar summary → (results, definitions, declared units)."""
    results, definitions, units = {}, {}, {}
    for k, v in summary.items():
        head, _, rest = k.partition(".")
        if head == DEFINITIONS_BLOCK and rest:
            definitions[rest] = v
        elif head == UNITS_BLOCK and rest:
            units[rest] = v
        else:
            results[k] = v
    return results, definitions, units


def constant_keys(summaries: list[dict[str, Any]]) -> list[str]:
    """Summary keys that describe the analysis (text, :data:`ANALYSIS_SETTINGS`) and have one value in
    every finished point that has them."""
    out = []
    keys = dict.fromkeys(k for s in summaries for k in s)
    for k in keys:
        values = [s[k] for s in summaries if k in s]
        describes = k in ANALYSIS_SETTINGS or all(isinstance(v, str) for v in values)
        if values and describes and len({_canonical(v) for v in values}) == 1 \
                and all(k in s for s in summaries):
            out.append(k)
    return out


def meta_document(sweep, columns: list[str], config_columns: list[str], constants: dict[str, Any],
                  config_constants: list[str], definitions: dict[str, str], units: dict[str, Any]) -> dict:
    """The sidecar's content (layout in the module docstring and docs/SWEEPS.md)."""
    from drumsim.config import KEYS

    def describe(name: str) -> dict:
        if name in FIXED_COLUMNS:
            unit, doc = FIXED_COLUMNS[name]
        elif name in config_columns or name in config_constants:
            unit, doc = config_unit(name), f"config key {name}" + (f": {KEYS[name].doc}" if
                                                                    name in KEYS and KEYS[name].doc else "")
        else:
            unit, doc = summary_unit(name, units), "from each point's analysis/summary.json"
        return {"unit": unit, "doc": doc}

    return {
        "format": META_FORMAT,
        "csv": "summary.csv",
        "sweep": sweep.name,
        "sweep_file": sweep.path,
        "base": sweep.base,
        "units": "CGS (cm, g, s; masses are areal, g per cm of depth); null: text, a flag or a code",
        "columns": [{"name": c, **describe(c)} for c in columns],
        "constants": {k: {"value": v, **describe(k)} for k, v in constants.items()},
        "definitions": dict(sorted(definitions.items())),
    }

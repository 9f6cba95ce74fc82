"""The point grid: grid lists crossed × zip tuples × seeds, and each point's stable id."""

from __future__ import annotations

import hashlib
import itertools
import re
from pathlib import Path
from typing import Any, Iterable

from drumsim.errors import InputError

from .spec import Point, Sweep, _canonical, _short

_ID_VALUE_RE = re.compile(r"[^A-Za-z0-9.+-]")


def _format_id_value(v: object) -> str:
    if isinstance(v, bool):
        s = "true" if v else "false"
    elif isinstance(v, float):
        s = format(v, ".6g")
    elif isinstance(v, list):
        s = ",".join(_format_id_value(x) for x in v)
    else:
        s = str(v)
    s = _ID_VALUE_RE.sub("", s.replace(",", "+")) or "x"
    return s[:20]


def point_id(overrides: dict[str, Any], params: dict[str, Any], seed: int | None) -> str:
    """``fill=0.3_seed=1-3fa2c1``: the swept keys (sorted; the last component of each dotted key
    unless that is ambiguous) and the seed, then 6 hex digits of the SHA-256 of the canonical JSON of
    *all* overrides. Independent of the order of keys in the sweep file."""
    digest = hashlib.sha256(_canonical(overrides).encode()).hexdigest()[:6]
    keys = sorted(params)
    last = [k.rsplit(".", 1)[-1] for k in keys]
    parts = []
    for k, short in zip(keys, last):
        label = short if last.count(short) == 1 and short != "seed" else k
        parts.append(f"{label}={_format_id_value(params[k])}")
    if seed is not None:
        parts.append(f"seed={seed}")
    readable = "_".join(parts) or "point"
    if len(readable) > 96:
        readable = readable[:96].rstrip("_=")
    return f"{readable}-{digest}"


def expand(sweep: Sweep) -> list[Point]:
    """Grid lists crossed (file order) × zip tuples × seeds (innermost), each merged over ``[set]``."""
    grid_keys = list(sweep.grid)
    grid_combos = list(itertools.product(*(sweep.grid[k] for k in grid_keys))) if grid_keys else [()]
    zip_keys = list(sweep.zip)
    zip_combos = list(zip(*(sweep.zip[k] for k in zip_keys))) if zip_keys else [()]
    seeds: Iterable[int | None] = sweep.seeds if sweep.seeds is not None else (None,)

    points: list[Point] = []
    seen: dict[str, dict] = {}
    for g in grid_combos:
        for z in zip_combos:
            params = dict(zip(grid_keys, g))
            params.update(zip(zip_keys, z))
            for seed in seeds:
                overrides = dict(sweep.set)
                overrides.update(params)
                if seed is not None:
                    overrides["seed"] = seed
                pid = point_id(overrides, params, seed)
                if pid in seen:  # identical overrides (a duplicate) or, astronomically, a hash clash
                    raise InputError(f"{Path(sweep.path).name}: two points get the id {pid}: {_short(overrides)}")
                seen[pid] = overrides
                points.append(Point(id=pid, overrides=overrides, params=params, seed=seed))
    return points

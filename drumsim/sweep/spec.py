"""The sweep file: read, validate (against the config schema too) and hold it (``Sweep``, ``Point``)."""

from __future__ import annotations

import json
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drumsim.errors import InputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


ALLOWED_KEYS = ("base", "seeds", "grid", "zip", "set", "name", "plot")
PLOT_KEYS = ("key", "x")
DEFAULT_PLOT_KEY = "theta_c_deg"

_KEY_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]*$")


@dataclass(frozen=True)
class PlotSpec:
    keys: tuple[str, ...]
    x: str  # a swept key, or "seed"


@dataclass(frozen=True)
class Sweep:
    path: str  # absolute path of the sweep file
    name: str
    base: str  # absolute path of the base config
    seeds: tuple[int, ...] | None
    grid: dict[str, list]
    zip: dict[str, list]
    set: dict[str, Any]
    plot: PlotSpec

    @property
    def swept_keys(self) -> list[str]:
        """The dotted keys that vary between points (grid then zip, file order); not the seed."""
        return list(self.grid) + list(self.zip)


@dataclass(frozen=True)
class Point:
    id: str
    overrides: dict[str, Any]  # everything passed to the run: [set] + grid + zip + seed
    params: dict[str, Any] = field(default_factory=dict)  # the swept keys only (no seed)
    seed: int | None = None

    def to_json(self) -> dict:
        return {"id": self.id, "overrides": self.overrides, "params": self.params, "seed": self.seed}


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def _short(value: object, n: int = 60) -> str:
    r = repr(value)
    return r if len(r) <= n else r[: n - 3] + "..."


def _flatten(table: dict, where: str, label: str, prefix: str = "") -> dict[str, Any]:
    """``{"grains": {"fill": [..]}}`` (TOML ``grains.fill = [..]``) and ``{"grains.fill": [..]}``
    (TOML ``"grains.fill" = [..]``) both give ``{"grains.fill": [..]}``."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            for kk, vv in _flatten(v, where, label, key + ".").items():
                if kk in out:
                    raise InputError(f"{where}: {label}.{kk}: given twice")
                out[kk] = vv
        else:
            if key in out:
                raise InputError(f"{where}: {label}.{key}: given twice")
            out[key] = v
    return out


def _check_value(value: object, where: str, what: str) -> None:
    if isinstance(value, bool) or isinstance(value, (int, float, str)):
        return
    if isinstance(value, list):
        for v in value:
            _check_value(v, where, what)
        return
    raise InputError(
        f"{where}: {what}: values must be numbers, strings, booleans or lists of them "
        f"(got {type(value).__name__} {_short(value)})"
    )


def _check_key(key: str, where: str, label: str) -> None:
    if not _KEY_RE.match(key):
        raise InputError(f"{where}: {label}.{key}: not a dotted config key like grains.fill")
    if key == "seed":
        raise InputError(f"{where}: {label}.seed: give seeds in the top-level list seeds = [1, 2, ...]")


def _check_schema(key: str, value: object, where: str, label: str) -> None:
    """A swept or fixed key must be a config key of the schema, with a value it allows: checked
    when the sweep file loads, so that a typo fails before any point starts (exit 2)."""
    from drumsim.config import KEYS, _unknown
    from drumsim.config import _check_value as check_config_value

    if key not in KEYS:
        raise InputError(f"{where}: {label}: {_unknown(key)}") from None
    try:
        check_config_value(key, KEYS[key], value)
    except InputError as exc:
        raise InputError(f"{where}: {label}: {exc}") from None


def load_sweep(path: str | os.PathLike) -> Sweep:
    """Read and validate a sweep file (docs/SWEEPS.md). Every problem is an ``InputError`` with a one-line
    message that names the file and the key."""
    p = Path(path)
    where = p.name
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"sweep file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"cannot read sweep file {path}: {_one_line(e)}") from None
    from drumsim.config import MAX_DEPTH, _max_nesting

    if _max_nesting(text) > MAX_DEPTH:
        raise InputError(f"{where}: nests brackets {_max_nesting(text)} deep; at most {MAX_DEPTH}")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{where}: invalid TOML: {_one_line(e)}") from None
    except RecursionError:
        raise InputError(f"{where}: nested too deeply") from None

    unknown = [k for k in data if k not in ALLOWED_KEYS]
    if unknown:
        raise InputError(
            f"{where}: unknown top-level key {unknown[0]!r} (allowed: {', '.join(ALLOWED_KEYS)})"
        )

    # base
    if "base" not in data:
        raise InputError(f"{where}: base: missing (the base config, a path relative to the sweep file)")
    base = data["base"]
    if not isinstance(base, str) or not base:
        raise InputError(f"{where}: base: must be a path string (got {_short(base)})")
    base_path = Path(base)
    if not base_path.is_absolute():
        base_path = p.resolve().parent / base_path
    base_path = Path(os.path.normpath(base_path))
    if not base_path.is_file():
        raise InputError(f"{where}: base: config file not found: {base_path}")

    # name
    name = data.get("name", p.stem)
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise InputError(f"{where}: name: must be a plain file name of letters, digits, . _ + - (got {_short(name)})")

    # seeds
    seeds: tuple[int, ...] | None = None
    if "seeds" in data:
        s = data["seeds"]
        if not isinstance(s, list) or not s:
            raise InputError(f"{where}: seeds: must be a non-empty list of integers (got {_short(s)})")
        for v in s:
            if isinstance(v, bool) or not isinstance(v, int):
                raise InputError(f"{where}: seeds: must be integers (got {_short(v)})")
            _check_schema("seed", v, where, "seeds")  # the config's range of a seed
        if len(set(s)) != len(s):
            dup = next(v for v in s if s.count(v) > 1)
            raise InputError(f"{where}: seeds: {dup} is listed twice")
        seeds = tuple(s)

    # grid, zip, set
    tables: dict[str, dict] = {}
    for label in ("grid", "zip", "set"):
        t = data.get(label, {})
        if not isinstance(t, dict):
            raise InputError(f"{where}: {label}: must be a table [{label}] of dotted keys (got {_short(t)})")
        tables[label] = _flatten(t, where, label)
    grid, zipped, fixed = tables["grid"], tables["zip"], tables["set"]

    for label, t in (("grid", grid), ("zip", zipped)):
        for key, values in t.items():
            _check_key(key, where, label)
            if not isinstance(values, list) or not values:
                raise InputError(f"{where}: {label}.{key}: must be a non-empty list of values (got {_short(values)})")
            _check_value(values, where, f"{label}.{key}")
            for v in values:
                _check_schema(key, v, where, label)
            canon = [_canonical(v) for v in values]
            # a zipped list may repeat a value (one knob at a time); its tuples must differ (below)
            if label == "grid" and len(set(canon)) != len(canon):
                dup = next(v for v, c in zip(values, canon) if canon.count(c) > 1)
                raise InputError(f"{where}: {label}.{key}: value {_short(dup)} is listed twice")
    for key, value in fixed.items():
        _check_key(key, where, "set")
        _check_value(value, where, f"set.{key}")
        _check_schema(key, value, where, "set")

    if zipped:
        lengths = {k: len(v) for k, v in zipped.items()}
        if len(set(lengths.values())) > 1:
            first = next(iter(lengths))
            other = next(k for k in lengths if lengths[k] != lengths[first])
            raise InputError(
                f"{where}: zip.{other}: has {lengths[other]} values but zip.{first} has {lengths[first]} "
                "(zipped lists advance together and must have equal lengths)"
            )
    if zipped:
        tuples = [_canonical(t) for t in zip(*zipped.values())]
        if len(set(tuples)) != len(tuples):
            k = next(i for i, c in enumerate(tuples) if c in tuples[:i])
            raise InputError(f"{where}: zip: entry {k} ({', '.join(f'{key} = {_short(v[k])}' for key, v in zipped.items())}) "
                             "is listed twice")
    for key in grid:
        if key in zipped:
            raise InputError(f"{where}: grid.{key}: also in [zip]; a key is either crossed or zipped")
    for key in fixed:
        if key in grid or key in zipped:
            raise InputError(f"{where}: set.{key}: also swept in [{'grid' if key in grid else 'zip'}]")

    # plot
    plot_t = data.get("plot", {})
    if not isinstance(plot_t, dict):
        raise InputError(f"{where}: plot: must be a table [plot] with key and x (got {_short(plot_t)})")
    bad = [k for k in plot_t if k not in PLOT_KEYS]
    if bad:
        raise InputError(f"{where}: plot.{bad[0]}: unknown key (allowed: {', '.join(PLOT_KEYS)})")
    keys = plot_t.get("key", DEFAULT_PLOT_KEY)
    if isinstance(keys, str):
        keys = [keys]
    if (not isinstance(keys, list) or not keys
            or not all(isinstance(k, str) and _KEY_RE.match(k) for k in keys)):
        raise InputError(f"{where}: plot.key: must be a summary key or a list of them (got {_short(keys)})")
    swept = list(grid) + list(zipped)
    x = plot_t.get("x", swept[0] if swept else "seed")
    if not isinstance(x, str) or (x not in swept and x != "seed"):
        allowed = ", ".join(swept + ["seed"])
        raise InputError(f"{where}: plot.x: {_short(x)} is not a swept key (allowed: {allowed})")
    if x == "seed" and seeds is None:
        raise InputError(f"{where}: plot.x: 'seed' needs a seeds list")

    return Sweep(
        path=str(p.resolve()),
        name=name,
        base=str(base_path),
        seeds=seeds,
        grid=grid,
        zip=zipped,
        set=fixed,
        plot=PlotSpec(keys=tuple(dict.fromkeys(keys)), x=x),
    )


def _canonical(obj: object) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True)

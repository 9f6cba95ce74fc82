"""Configuration: TOML → defaults merged → ``--set`` overrides → validated ``Config`` (DESIGN §7).

Every key has a default, a type and an allowed range; unknown keys, wrong types and values out of
range raise ``InputError`` with one line naming the key, the value and what is allowed.
``Config.to_toml()`` is the resolved configuration (every default filled in, the seed recorded).
CGS units: cm, s, g (areal densities g/cm²).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib

import tomli_w

from .errors import InputError


@dataclass(frozen=True)
class Key:
    default: Any
    kind: str                 # "int" | "float" | "str" | "bool" | "float_auto" (a number or "auto")
    lo: float | None = None   # inclusive lower bound
    hi: float | None = None   # inclusive upper bound
    choices: tuple = ()
    positive: bool = False    # strictly > 0
    doc: str = ""


# The fidelity study's default (docs/FIDELITY.md): grains that keep their shape under their own weight.
DEFAULT_DENSITY = 4.0      # g/cm²
# time.dt = "auto" takes this fraction of the largest stable δt of the grain at rest (docs/STABILITY.md:
# grains squashed in a loaded bed lose up to 25 % of it, and a run at 0.82 of it failed after 82 s)
DT_SAFETY = 0.6
# bounds of what one run can hold: grains (any model) and Ω stages of a schedule
MAX_GRAINS = 1_000_000
MAX_STAGES = 10_000
MAX_DT = 1e-2              # s: no granular contact resolves at a coarser step

SCHEMA: dict[str, Any] = {
    "seed": Key(1, "int", lo=0, doc="seed of the generator for sizes and placement"),
    "drum": {
        "diameter": Key(4.0, "float", positive=True, doc="cm"),
        "wall_elements": Key(56, "int", lo=8, hi=100000, doc="two-triangle wall elements (0 < n)"),
        "wall_size": Key(0.15, "float", positive=True, doc="cm, side of a wall element's square"),
        "wall_density": Key(0.0, "float", lo=0.0, doc="g/cm²; 0 = same as grains.density"),
        "wall_per_link": Key(40, "int", lo=1, hi=1000,
                             doc="beams joining a wall element's two triangles (the bed's load bends them)"),
    },
    "grains": {
        "shape": Key("squares", "str", choices=("squares", "disks", "compound")),
        "fill": Key(0.5, "float", lo=0.0, hi=1.0, doc="fraction of the drum area the settled bed occupies"),
        "n_grains": Key(0, "int", lo=0, hi=MAX_GRAINS, doc="number of grains; 0 = from fill"),
        "size_min": Key(0.1, "float", positive=True, doc="cm"),
        "size_max": Key(0.2, "float", positive=True, doc="cm"),
        "density": Key(DEFAULT_DENSITY, "float", positive=True,
                       doc="g/cm² (areal); the default keeps the grains' shape (docs/FIDELITY.md)"),
        "packing": Key(0.82, "float", lo=0.3, hi=0.95, doc="settled solid fraction used to turn fill into N"),
        "tilt": Key(0.05, "float", lo=0.0, hi=0.5, doc="rad, largest random tilt at placement"),
    },
    "beams": {
        "E": Key(1e5, "float", positive=True, doc="g/s²"),
        "I": Key(1e-4, "float", positive=True, doc="cm³"),
        "gamma": Key(5.0, "float", lo=0.0, doc="g/s"),
        "per_link": Key(2, "int", lo=1, hi=16),
        "form": Key("paper", "str", choices=("paper", "consistent")),
    },
    "contact": {
        "Y": Key(2e7, "float", positive=True, doc="g/(cm·s²)"),
    },
    "disks": {
        "Y": Key(2e7, "float", lo=0.0, doc="Hertz constant, F = Y·ξ^1.5 (CGS)"),
        "gamma_n": Key(2000.0, "float", lo=0.0, doc="1/s"),
        "gamma_s": Key(500.0, "float", lo=0.0, doc="1/s (2000 is unstable with Gear at δt = 2e-5, docs/MODELS.md)"),
        "mu": Key(0.5, "float", lo=0.0),
        "spring_k": Key(2e5, "float", positive=True, doc="compound springs, g/s² (2 beams of E = 1e5)"),
        "spring_c": Key(10.0, "float", lo=0.0, doc="compound springs, g/s (2 beams of γ = 5)"),
    },
    "time": {
        "dt": Key("auto", "float_auto", positive=True,
                  doc="s, or \"auto\": dt_safety × the largest stable δt (resolved in config.toml)"),
        "dt_safety": Key(DT_SAFETY, "float", positive=True, hi=1.0,
                         doc="fraction of the largest stable δt that time.dt = \"auto\" takes (docs/STABILITY.md)"),
        "gear_c0": Key(3.0 / 16.0, "float", choices=(3.0 / 16.0, 3.0 / 20.0), doc="3/16 or 3/20"),
        "stability_limit": Key(0.31, "float", positive=True, hi=2.0,
                               doc="largest ω·δt of undamped contacts (Gear, c0 = 3/16: 0.313)"),
    },
    "schedule": {
        "omega_min": Key(0.1, "float", lo=0.0, hi=1000.0, doc="1/s"),
        "omega_max": Key(1.3, "float", lo=0.0, hi=1000.0, doc="1/s"),
        "omega_step": Key(0.1, "float", positive=True, doc="1/s"),
        "settle_time": Key(3.0, "float", lo=0.0,
                           doc="s at Ω = 0 before relaxing: the cap when settle_speed > 0, else fixed"),
        "settle_speed": Key(0.5, "float", lo=0.0,
                            doc="cm/s: settling ends when no grain moves faster (checked every 0.01 s); "
                                "0 = settle for settle_time"),
        "relax_time": Key(1.5, "float", lo=0.0, doc="s at omega_min before the first stage"),
        "stage_rotations": Key(0.5, "float", positive=True, doc="rotations per stage"),
        "stage_time": Key(0.0, "float", lo=0.0, doc="s per stage; 0 = from stage_rotations"),
        "branches": Key("up-down", "str", choices=("up", "down", "up-down")),
    },
    "output": {
        "frame_interval": Key(0.01, "float", positive=True, doc="s of simulated time"),
        "sample_interval": Key(0.001, "float", positive=True, doc="s of simulated time"),
        "checkpoint_interval": Key(1.0, "float", positive=True, doc="s of simulated time"),
        "keep_checkpoints": Key(1, "int", lo=1, hi=100000,
                                doc="checkpoints kept: 1 = checkpoint.h5 only; K > 1 also keeps the last K "
                                    "in checkpoints/ (for --from RUN:TIME, docs/RUNS.md)"),
        "author": Key("", "str", doc="name in the trajectory's /h5md/author; \"\" = $DRUMSIM_AUTHOR, else the user"),
        "author_email": Key("", "str", doc="email in /h5md/author; \"\" = $DRUMSIM_AUTHOR_EMAIL, else none"),
    },
    "run": {
        # 1 by default: on the 2-core machine this project is measured on, the parallel path is
        # slower than the serial one (README, "Speed")
        "threads": Key(1, "int", lo=0, hi=1024, doc="Numba threads (1: the serial path); 0 = all cores"),
        "from": Key("", "str", doc="RUN or RUN:TIME: start from that run's state, as drumsim run --from "
                                   "(a path relative to the working directory; docs/RUNS.md); \"\" = no"),
        "skin": Key(0.2, "float", positive=True, hi=2.0, doc="Verlet skin over size_min"),
        "max_overlap": Key(0.5, "float", positive=True, doc="overlap depth / size that counts as a blow-up"),
        "max_bed_strain": Key(0.2, "float", positive=True,
                              doc="largest estimated self-weight compression of the bottom grain links "
                                  "accepted before the run starts (warning above 0.05; docs/FIDELITY.md)"),
    },
}


def _walk(schema, prefix=""):
    for name, val in schema.items():
        dotted = f"{prefix}{name}"
        if isinstance(val, dict):
            yield from _walk(val, dotted + ".")
        else:
            yield dotted, val


KEYS: dict[str, Key] = dict(_walk(SCHEMA))
SECTIONS = sorted({k.split(".")[0] for k in KEYS if "." in k})


def _fmt(v):
    return repr(v) if isinstance(v, str) else str(v)


def _check_value(dotted: str, key: Key, value: Any) -> Any:
    if key.kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(f"config key '{dotted}' = {_fmt(value)}: expected an integer")
    elif key.kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"config key '{dotted}' = {_fmt(value)}: expected a number")
        value = float(value)
        if not math.isfinite(value):
            raise InputError(f"config key '{dotted}' = {value}: expected a finite number")
    elif key.kind == "float_auto":
        if value == "auto":
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"config key '{dotted}' = {_fmt(value)}: expected a number or \"auto\"")
        value = float(value)
        if not math.isfinite(value):
            raise InputError(f"config key '{dotted}' = {value}: expected a finite number")
        if value > MAX_DT:
            raise InputError(f"config key '{dotted}' = {value:g}: must be <= {MAX_DT:g} s (or \"auto\")")
    elif key.kind == "str":
        if not isinstance(value, str):
            raise InputError(f"config key '{dotted}' = {_fmt(value)}: expected a string")
    if key.choices:
        ok = any(abs(value - c) < 1e-12 for c in key.choices) if key.kind == "float" else value in key.choices
        if not ok:
            allowed = ", ".join(_fmt(c) for c in key.choices)
            raise InputError(f"config key '{dotted}' = {_fmt(value)}: allowed values are {allowed}")
    if key.positive and not value > 0:
        raise InputError(f"config key '{dotted}' = {value}: must be > 0")
    if key.lo is not None and value < key.lo:
        raise InputError(f"config key '{dotted}' = {value}: must be >= {key.lo:g}")
    if key.hi is not None and value > key.hi:
        raise InputError(f"config key '{dotted}' = {value}: must be <= {key.hi:g}")
    return value


def _flatten(data: dict, prefix="") -> dict[str, Any]:
    out = {}
    for name, val in data.items():
        dotted = f"{prefix}{name}"
        if isinstance(val, dict):
            if dotted not in SECTIONS:
                raise InputError(f"unknown config section '{dotted}' (allowed: {', '.join(SECTIONS)})")
            out.update(_flatten(val, dotted + "."))
        else:
            out[dotted] = val
    return out


def _unknown(dotted: str) -> InputError:
    section = dotted.rsplit(".", 1)[0] if "." in dotted else ""
    near = [k for k in KEYS if k.rsplit(".", 1)[0] == section] if section in SECTIONS else []
    hint = f" (keys of [{section}]: {', '.join(k.split('.')[-1] for k in near)})" if near else ""
    return InputError(f"unknown config key '{dotted}'{hint}")


def parse_set(items) -> dict[str, Any]:
    """``["grains.fill=0.4", 'grains.shape="disks"']`` → {key: TOML value}. A bare word is a string."""
    out = {}
    for item in items:
        if "=" not in item:
            raise InputError(f"--set '{item}': expected KEY=VALUE")
        key, raw = item.split("=", 1)
        key = key.strip()
        raw = raw.strip()
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        out[key] = value
    return out


def read_toml(path) -> dict:
    p = Path(path)
    if not p.is_file():
        raise InputError(f"config file '{path}' does not exist")
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        msg = str(exc).splitlines()[0]
        raise InputError(f"config file '{path}' is not valid TOML: {msg}") from None


class Config:
    """A validated, resolved configuration. ``cfg["grains.fill"]``, ``cfg.grains.fill``."""

    def __init__(self, flat: dict[str, Any], source: str | None = None):
        self._flat = dict(flat)
        self.source = source

    def __getitem__(self, dotted: str):
        return self._flat[dotted]

    def __getattr__(self, name):
        if name.startswith("_") or name == "source":
            raise AttributeError(name)
        if name in self._flat:
            return self._flat[name]
        if name in SECTIONS:
            return _Section({k.split(".", 1)[1]: v for k, v in self._flat.items() if k.startswith(name + ".")})
        raise AttributeError(name)

    def as_dict(self) -> dict:
        out: dict[str, Any] = {}
        for dotted, v in self._flat.items():
            parts = dotted.split(".")
            d = out
            for p in parts[:-1]:
                d = d.setdefault(p, {})
            d[parts[-1]] = v
        return out

    def flat(self) -> dict[str, Any]:
        return dict(self._flat)

    def to_toml(self) -> str:
        return tomli_w.dumps(self.as_dict())

    def with_overrides(self, overrides: dict[str, Any]) -> "Config":
        flat = dict(self._flat)
        flat.update(overrides)
        return resolve(validate(flat, self.source))


class _Section:
    def __init__(self, d):
        self.__dict__.update(d)


def validate(flat: dict[str, Any], source: str | None = None) -> Config:
    resolved = {k: copy.deepcopy(key.default) for k, key in KEYS.items()}
    for dotted, value in flat.items():
        if dotted not in KEYS:
            raise _unknown(dotted)
        resolved[dotted] = _check_value(dotted, KEYS[dotted], value)
    _cross_checks(resolved)
    return Config(resolved, source)


def _cross_checks(c: dict[str, Any]):
    if c["grains.size_max"] < c["grains.size_min"]:
        raise InputError(f"config key 'grains.size_max' = {c['grains.size_max']}: must be >= grains.size_min "
                         f"= {c['grains.size_min']}")
    if c["schedule.omega_max"] < c["schedule.omega_min"]:
        raise InputError(f"config key 'schedule.omega_max' = {c['schedule.omega_max']}: must be >= "
                         f"schedule.omega_min = {c['schedule.omega_min']}")
    if c["grains.n_grains"] == 0 and c["grains.fill"] <= 0.0:
        raise InputError("config key 'grains.fill' = 0.0: must be > 0 when grains.n_grains is not set")
    if c["schedule.stage_time"] == 0.0 and c["schedule.omega_min"] == 0.0:
        raise InputError("config key 'schedule.omega_min' = 0.0: stages of stage_rotations need Ω > 0; "
                         "set schedule.stage_time")
    if c["grains.size_max"] > 0.25 * c["drum.diameter"]:
        raise InputError(f"config key 'grains.size_max' = {c['grains.size_max']}: must be <= drum.diameter/4")
    if c["drum.wall_size"] > 0.25 * c["drum.diameter"]:
        raise InputError(f"config key 'drum.wall_size' = {c['drum.wall_size']:g}: must be <= drum.diameter/4 "
                         f"= {0.25 * c['drum.diameter']:g}")
    lo, hi, d = c["schedule.omega_min"], c["schedule.omega_max"], c["schedule.omega_step"]
    if (hi - lo) / d + 1 > MAX_STAGES:
        raise InputError(f"config key 'schedule.omega_step' = {d:g}: (omega_max − omega_min)/omega_step = "
                         f"{(hi - lo) / d:.3g} stages per branch; at most {MAX_STAGES}")


def demo_path() -> Path:
    return Path(__file__).with_name("data") / "demo.toml"


def load_config(path=None, overrides: dict[str, Any] | None = None) -> Config:
    """Read a TOML scenario (None: the built-in demo), merge defaults and overrides, validate."""
    src = str(path) if path is not None else str(demo_path())
    data = read_toml(src)
    flat = _flatten(data)
    _one_of_fill_and_count(flat, f"config file '{src}'")
    if overrides:
        for k in overrides:
            if k not in KEYS:
                raise _unknown(k)
        _one_of_fill_and_count(overrides, "--set")
        # an override of one of fill and n_grains replaces the other from the file
        if overrides.get("grains.n_grains"):
            flat.pop("grains.fill", None)
        if "grains.fill" in overrides:
            flat.pop("grains.n_grains", None)
        flat.update(overrides)
    return resolve(validate(flat, src))


def _one_of_fill_and_count(flat: dict, where: str) -> None:
    """grains.fill and grains.n_grains say the same thing two ways: one source gives one of them."""
    if "grains.fill" in flat and flat.get("grains.n_grains"):
        raise InputError(f"{where} sets both grains.fill = {_fmt(flat['grains.fill'])} and grains.n_grains = "
                         f"{_fmt(flat['grains.n_grains'])}: give one of them")


def resolve(cfg: Config) -> Config:
    """Resolve the values that depend on the model: ``time.dt = "auto"`` becomes a number
    (stability.auto_dt). The resolved config is what a run records in its config.toml."""
    if cfg["time.dt"] == "auto":
        from .stability import auto_dt
        return cfg.with_overrides({"time.dt": auto_dt(cfg)})
    return cfg


def config_from_text(text: str) -> Config:
    return resolve(validate(_flatten(tomllib.loads(text))))

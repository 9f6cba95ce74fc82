"""Configuration: TOML → defaults merged → ``--set`` overrides → validated ``Config`` (docs/CONFIG.md).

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
from typing import Any, Callable

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib

import tomli_w

from .errors import InputError
from .models import MAX_GRAINS, names as model_names


@dataclass(frozen=True)
class Key:
    """One config key: its default, type and allowed values, and for ``drumsim config`` and
    docs/CONFIG.md its unit (CGS, in the H5MD units grammar that every file drumsim writes uses:
    "cm s-1", "g cm-2"; "1" dimensionless, "-" not a quantity) and a one-line doc."""
    default: Any
    kind: str                 # "int" | "float" | "str" | "bool" | "float_auto" | "int_auto" | "float_list"
    lo: float | None = None   # inclusive lower bound
    hi: float | None = None   # inclusive upper bound
    choices: tuple | Callable = ()   # or a function giving them (the registry's grain models)
    positive: bool = False    # strictly > 0
    doc: str = ""
    unit: str = ""
    # a key added after runs were made: the value that reproduces the behaviour from before it
    # existed. At that value the key is left out of the config hash (Config.run_toml), so a run
    # started by an earlier drumsim resumes under a later one (docs/RELIABILITY.md §10).
    neutral: Any = None
    has_neutral: bool = False

    def allowed(self) -> tuple:
        """The allowed values, read when asked: a model registered later is among them."""
        return tuple(self.choices() if callable(self.choices) else self.choices)


# The fidelity study's default (docs/FIDELITY.md): grains that keep their shape under their own weight.
DEFAULT_DENSITY = 4.0      # g/cm²
# time.dt = "auto" takes this fraction of the largest stable δt of the grain at rest (docs/STABILITY.md
# §6: at the default 4 g/cm² the paper's drums (4 and 8 cm) were stable up to 0.9 of it, with θ_c,
# σ_flow, the overlaps and the link strain unchanged, while a 2,000-grain bed in 11.3 cm failed at
# 0.9: 0.8 keeps a step of margin below that. It was 0.6 until 2026-12-20, set when a run at
# 12 g/cm² failed at 0.82 of it after 82 s)
DT_SAFETY = 0.8
# bounds of what one run can hold: Ω stages of a schedule (grains: models.MAX_GRAINS)
MAX_STAGES = 10_000
MAX_DT = 1e-2              # s: no granular contact resolves at a coarser step
MAX_LIST = 64              # values of a list key (analysis.flow_windows)
# the keys of the frictional contact law (each 0 under contact.law = "paper")
FRICTIONAL_KEYS = ("contact.damping", "contact.friction", "contact.tangential_stiffness", "contact.tangential_damping")
MAX_SEED = 2 ** 63 - 1     # a seed is stored as a signed 64-bit integer (checkpoint, trajectory)

# sections that describe what is measured, not what is run: outside the config hash (Config.run_toml)
ANALYSIS_SECTIONS = ("analysis",)

def _contact_laws() -> tuple:
    """The contact laws the grain models declare (``Model.contact_laws``), read when asked."""
    from .models import contact_laws

    return contact_laws()


SCHEMA: dict[str, Any] = {
    "seed": Key(1, "int", lo=0, hi=MAX_SEED, unit="-", doc="seed of the generator for sizes and placement"),
    "drum": {
        "diameter": Key(4.0, "float", positive=True, unit="cm", doc="inner diameter of the drum"),
        "wall_elements": Key("auto", "int_auto", lo=8, hi=100000, unit="1",
                             doc="two-triangle wall elements on the ring, or \"auto\": the grain model's default "
                                 "for this drum (squares: the paper's pitch, 56 in D = 4 cm; disks: touching, 80); "
                                 "resolved in config.toml"),
        "wall_size": Key(0.15, "float", positive=True, unit="cm", doc="side of a wall element's square"),
        "wall_density": Key(0.0, "float", lo=0.0, unit="g cm-2",
                            doc="areal density of the wall elements; 0 = same as grains.density"),
        "wall_per_link": Key(2, "int", lo=1, hi=1000, unit="1",
                             doc="beams joining a wall element's two triangles: 2, the grains' own link, is the "
                                 "paper's wall (docs/FIDELITY.md §4); heavy beds need more (docs/STABILITY.md)"),
        "gravity": Key(981.0, "float", positive=True, unit="cm s-2", doc="gravitational acceleration (along −y)"),
    },
    "grains": {
        "shape": Key("squares", "str", choices=model_names, unit="-",
                     doc="grain model, one folder of drumsim/models/ each (docs/ARCHITECTURE.md): the paper's "
                         "squares of 4 triangles and its comparison models"),
        "fill": Key(0.5, "float", lo=0.0, hi=1.0, unit="1", doc="fraction of the drum area the settled bed occupies"),
        "n_grains": Key(0, "int", lo=0, hi=MAX_GRAINS, unit="1", doc="number of grains; 0 = from fill"),
        "size_min": Key(0.1, "float", positive=True, unit="cm", doc="smallest grain size (uniform in [min, max])"),
        "size_max": Key(0.2, "float", positive=True, unit="cm", doc="largest grain size"),
        "density": Key(DEFAULT_DENSITY, "float", positive=True, unit="g cm-2",
                       doc="areal density; the default keeps the grains' shape (docs/FIDELITY.md)"),
        "packing": Key(0.82, "float", lo=0.3, hi=0.95, unit="1", doc="settled solid fraction used to turn fill into N"),
        "tilt": Key(0.05, "float", lo=0.0, hi=0.5, unit="rad", doc="largest random tilt at placement"),
    },
    "beams": {
        "E": Key(1e5, "float", positive=True, unit="g s-2", doc="Young's modulus of the beams (paper Eqs. 8-19)"),
        "I": Key(1e-4, "float", positive=True, unit="cm+3", doc="moment of inertia of the beams' cross-section"),
        "gamma": Key(5.0, "float", lo=0.0, unit="g s-1", doc="damping of the beams"),
        "per_link": Key(2, "int", lo=1, hi=16, unit="1", doc="beams per link between two triangles of a grain"),
        "form": Key("paper", "str", choices=("paper", "consistent"), unit="-",
                    doc="beam forces as printed in the paper, or the energy-consistent form (docs/MODELS.md)"),
    },
    "contact": {
        "Y": Key(2e7, "float", positive=True, unit="g cm-1 s-2",
                 doc="triangle repulsion per overlap area (paper Eq. 20)"),
        "law": Key("paper", "str", choices=_contact_laws, unit="-", neutral="paper", has_neutral=True,
                   doc="triangle contact law: \"paper\" (Eq. 20, conservative) or \"frictional\" (Eq. 20 with "
                       "the four keys below; docs/MODEL.md §4b)"),
        "damping": Key(0.0, "float", lo=0.0, hi=1e12, unit="g cm-1 s-1", neutral=0.0, has_neutral=True,
                       doc="normal damping γ_n: F_n = Y·Q + γ_n·dQ/dt, never attracting (law = \"frictional\")"),
        "friction": Key(0.0, "float", lo=0.0, hi=100.0, unit="1", neutral=0.0, has_neutral=True,
                        doc="Coulomb μ of the triangles: |F_t| ≤ μ·F_n (law = \"frictional\")"),
        "tangential_stiffness": Key(0.0, "float", lo=0.0, hi=1e15, unit="g s-2", neutral=0.0, has_neutral=True,
                                    doc="k_t of the tangential spring, per contact (law = \"frictional\")"),
        "tangential_damping": Key(0.0, "float", lo=0.0, hi=1e12, unit="g s-1", neutral=0.0, has_neutral=True,
                                  doc="γ_t: F_t = −k_t·ξ − γ_t·v_t before the Coulomb limit (law = \"frictional\")"),
    },
    "disks": {
        "Y": Key(2e7, "float", lo=0.0, unit="g cm-0.5 s-2", doc="Hertz constant, F = Y·ξ^1.5 (disks, compound)"),
        "gamma_n": Key(2000.0, "float", lo=0.0, unit="s-1", doc="normal damping of disk contacts"),
        "gamma_s": Key(500.0, "float", lo=0.0, unit="s-1",
                       doc="tangential damping (2000 is unstable with Gear at δt = 2e-5, docs/MODELS.md)"),
        "mu": Key(0.5, "float", lo=0.0, unit="1", doc="Coulomb friction coefficient of disk contacts"),
        "spring_k": Key(2e5, "float", positive=True, unit="g s-2",
                        doc="stiffness of compound-grain springs (2 beams of E = 1e5)"),
        "spring_c": Key(10.0, "float", lo=0.0, unit="g s-1", doc="damping of compound-grain springs (2 beams of γ = 5)"),
    },
    "time": {
        "dt": Key("auto", "float_auto", positive=True, unit="s",
                  doc="time step, or \"auto\": dt_safety × the largest stable δt (resolved in config.toml)"),
        "dt_safety": Key(DT_SAFETY, "float", positive=True, hi=1.0, unit="1",
                         doc="fraction of the largest stable δt that time.dt = \"auto\" takes (docs/STABILITY.md)"),
        "gear_c0": Key(3.0 / 16.0, "float", choices=(3.0 / 16.0, 3.0 / 20.0), unit="1",
                       doc="Gear corrector coefficient c0: 3/16 or 3/20"),
        "stability_limit": Key(0.31, "float", positive=True, hi=2.0, unit="1",
                               doc="largest ω·δt of undamped contacts (Gear, c0 = 3/16: 0.313)"),
    },
    "schedule": {
        "omega_min": Key(0.1, "float", lo=0.0, hi=1000.0, unit="s-1", doc="lowest drum angular velocity Ω"),
        "omega_max": Key(1.3, "float", lo=0.0, hi=1000.0, unit="s-1", doc="highest drum angular velocity Ω"),
        "omega_step": Key(0.1, "float", positive=True, unit="s-1", doc="Ω step between stages"),
        "settle_time": Key(3.0, "float", lo=0.0, unit="s",
                           doc="time at Ω = 0 before relaxing: the cap when settle_speed > 0, else fixed"),
        "settle_speed": Key(0.5, "float", lo=0.0, unit="cm s-1",
                            doc="settling ends when no grain moves faster (checked every 0.01 s); "
                                "0 = settle for settle_time"),
        "relax_time": Key(1.5, "float", lo=0.0, unit="s", doc="time at omega_min before the first stage"),
        "stage_rotations": Key(0.5, "float", positive=True, unit="1", doc="drum rotations per stage"),
        "stage_time": Key(0.0, "float", lo=0.0, unit="s", doc="time per stage; 0 = from stage_rotations"),
        "branches": Key("up-down", "str", choices=("up", "down", "up-down"), unit="-",
                        doc="Ω schedule: omega_min → omega_max, the reverse, or both"),
    },
    "output": {
        "frame_interval": Key(0.01, "float", positive=True, unit="s",
                              doc="simulated time between trajectory frames"),
        "sample_interval": Key(0.001, "float", positive=True, unit="s",
                               doc="simulated time between observable samples"),
        "checkpoint_interval": Key(1.0, "float", positive=True, unit="s", doc="simulated time between checkpoints"),
        "contacts": Key(False, "bool", unit="-",
                        doc="per frame, every contact's bodies, force (dyn) and point (cm) in trajectory.h5 "
                            "/contacts (docs/RUNDIR.md); squares only"),
        "keep_checkpoints": Key(1, "int", lo=1, hi=100000, unit="1",
                                doc="checkpoints kept: 1 = checkpoint.h5 only; K > 1 also keeps the last K "
                                    "in checkpoints/ (for --from RUN:TIME, docs/RUNS.md)"),
        "author": Key("", "str", unit="-",
                      doc="name in the trajectory's /h5md/author; \"\" = $DRUMSIM_AUTHOR, else the user"),
        "author_email": Key("", "str", unit="-",
                            doc="email in /h5md/author; \"\" = $DRUMSIM_AUTHOR_EMAIL, else none"),
    },
    # What `drumsim analyze` measures (docs/MODEL.md §10); not part of the run: changing it changes no
    # trajectory, so it is left out of the config hash that --resume checks (Config.run_toml).
    "analysis": {
        "flow_windows": Key([0.0, 0.1, 0.25, 0.5, 1.0], "float_list", lo=0.0, hi=1000.0, unit="s",
                            doc="block lengths over which sigma_flow is reported, each beside the floor of a "
                                "steady grain stream; 0 = the raw samples"),
        "criterion_window": Key(0.5, "float", positive=True, hi=1000.0, unit="s",
                                doc="block length of the transition criterion: the flow's fluctuation beyond "
                                    "the floor, sigma_excess, at this tau decides Omega_cr"),
        "sigma_threshold": Key(0.1, "float", positive=True, unit="1",
                               doc="Omega_cr: where sigma_excess at criterion_window falls below this (paper Fig. 7: 0.1)"),
    },
    "run": {
        # 1 by default: on the 2-core machine this project is measured on, the parallel path is
        # slower than the serial one (docs/PERFORMANCE.md)
        "threads": Key(1, "int", lo=0, hi=1024, unit="1", doc="Numba threads (1: the serial path); 0 = all cores"),
        "from": Key("", "str", unit="-",
                    doc="RUN or RUN:TIME: start from that run's state, as drumsim run --from "
                        "(a path relative to the working directory; docs/RUNS.md); \"\" = no"),
        "skin": Key(0.2, "float", positive=True, hi=2.0, unit="1",
                    doc="Verlet skin of the pair list, as a fraction of grains.size_min"),
        "max_overlap": Key(0.5, "float", positive=True, unit="1",
                           doc="overlap depth / grain size that counts as a blow-up"),
        "max_bed_strain": Key(0.2, "float", positive=True, unit="1",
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


def _as_float(dotted: str, value) -> float:
    try:
        return float(value)
    except OverflowError:     # an integer of hundreds of digits
        raise InputError(f"config key '{dotted}' = an integer of {len(str(abs(value)))} digits: expected a "
                         f"finite number") from None


def _check_value(dotted: str, key: Key, value: Any) -> Any:
    if key.kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(f"config key '{dotted}' = {_fmt(value)}: expected an integer")
    elif key.kind == "int_auto":
        if value == "auto":
            return value
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(f"config key '{dotted}' = {_fmt(value)}: expected an integer or \"auto\"")
    elif key.kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"config key '{dotted}' = {_fmt(value)}: expected a number")
        value = _as_float(dotted, value)
        if not math.isfinite(value):
            raise InputError(f"config key '{dotted}' = {value}: expected a finite number")
    elif key.kind == "float_auto":
        if value == "auto":
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"config key '{dotted}' = {_fmt(value)}: expected a number or \"auto\"")
        value = _as_float(dotted, value)
        if not math.isfinite(value):
            raise InputError(f"config key '{dotted}' = {value}: expected a finite number")
        if value > MAX_DT:
            raise InputError(f"config key '{dotted}' = {value:g}: must be <= {MAX_DT:g} s (or \"auto\")")
    elif key.kind == "float_list":
        if not isinstance(value, list) or not value:
            raise InputError(f"config key '{dotted}' = {_fmt(value)}: expected a non-empty list of numbers")
        if len(value) > MAX_LIST:
            raise InputError(f"config key '{dotted}': {len(value)} values; at most {MAX_LIST} are allowed")
        out = []
        for v in value:
            try:   # an int too large for a float raises OverflowError in isfinite
                finite = not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)
            except OverflowError:
                finite = False
            if not finite:
                raise InputError(f"config key '{dotted}': {_fmt(v) if not isinstance(v, int) else 'an integer'} "
                                 f"is not a finite number (expected a list of numbers)")
            if key.lo is not None and v < key.lo:
                raise InputError(f"config key '{dotted}' = {_fmt(value)}: {v} must be >= {key.lo:g}")
            if key.hi is not None and v > key.hi:
                raise InputError(f"config key '{dotted}' = {_fmt(value)}: {v} must be <= {key.hi:g}")
            out.append(float(v))
        if len(set(out)) != len(out):
            raise InputError(f"config key '{dotted}' = {_fmt(value)}: a value is listed twice")
        return sorted(out)
    elif key.kind == "bool":
        if not isinstance(value, bool):
            raise InputError(f"config key '{dotted}' = {_fmt(value)}: expected true or false")
    elif key.kind == "str":
        if not isinstance(value, str):
            raise InputError(f"config key '{dotted}' = {_fmt(value)}: expected a string")
    choices = key.allowed()
    if choices:
        ok = any(abs(value - c) < 1e-12 for c in choices) if key.kind == "float" else value in choices
        if not ok:
            allowed = ", ".join(_fmt(c) for c in choices)
            raise InputError(f"config key '{dotted}' = {_fmt(value)}: allowed values are {allowed}")
    if key.positive and not value > 0:
        raise InputError(f"config key '{dotted}' = {value}: must be > 0")
    shown = value if not isinstance(value, int) or abs(value) < 10 ** 30 else f"an integer of {len(str(abs(value)))} digits"
    if key.lo is not None and value < key.lo:
        raise InputError(f"config key '{dotted}' = {shown}: must be >= {_bound(key, key.lo)}")
    if key.hi is not None and value > key.hi:
        raise InputError(f"config key '{dotted}' = {shown}: must be <= {_bound(key, key.hi)}")
    return value


def _bound(key: Key, v) -> str:
    return str(int(v)) if key.kind in ("int", "int_auto") else f"{v:g}"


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
        except RecursionError:
            raise InputError(f"--set '{key}': the value is nested too deeply") from None
        out[key] = value
    return out


def read_toml(path) -> dict:
    p = Path(path)
    if not p.is_file():
        raise InputError(f"config file '{path}' does not exist")
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"config file '{path}': unreadable ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"config file '{path}' is not valid TOML: {str(exc).splitlines()[0]}") from None
    return loads_toml(text, f"config file '{path}'")


MAX_DEPTH = 32     # tables and arrays nested deeper than this are no drumsim config


def loads_toml(text: str, where: str) -> dict:
    """TOML text → dict; InputError (one line) when it is not TOML or nested beyond MAX_DEPTH
    (a config is two tables deep; a file nested thousands deep would exhaust the recursion)."""
    depth = _max_nesting(text)
    if depth > MAX_DEPTH:
        raise InputError(f"{where} nests brackets {depth} deep; at most {MAX_DEPTH}")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc).splitlines()[0]
        raise InputError(f"{where} is not valid TOML: {msg}") from None
    except RecursionError:
        raise InputError(f"{where} is nested too deeply") from None


def _max_nesting(text: str) -> int:
    """The deepest nesting of [ and { outside strings and comments (an upper bound of TOML's)."""
    depth = top = 0
    quote = None
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if quote:
            if c == "\\" and quote == '"':
                i += 2
                continue
            if c == quote:
                quote = None
            elif c == "\n" and quote in ("'", '"'):
                quote = None
        elif c in "\"'":
            quote = c
        elif c == "#":
            j = text.find("\n", i)
            i = n if j < 0 else j
            continue
        elif c in "[{":
            depth += 1
            top = max(top, depth)
        elif c in "]}":
            depth = max(0, depth - 1)
        i += 1
    return top


class Config:
    """A validated configuration, every default filled in: ``cfg["grains.fill"]``, ``cfg.grains.fill``.
    Values that depend on the grain model may still read "auto" (``drum.wall_elements``,
    ``time.dt``): ``drumsim.stability.resolve`` turns them into numbers; the runner and
    ``Simulation`` call it, config.py builds nothing."""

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

    def run_toml(self) -> str:
        """What the config hash of --resume and --from covers (docs/RELIABILITY.md §10): every key
        but the sections that only the analysis reads (a new analysis key or value does not orphan a
        run) and the keys that stand at their ``neutral`` value (a key added by a later drumsim
        whose value reproduces the earlier behaviour: a run started before it existed resumes)."""
        out: dict[str, Any] = {}
        for dotted, v in self._flat.items():
            key = KEYS.get(dotted)
            if dotted.split(".")[0] in ANALYSIS_SECTIONS or (key is not None and key.has_neutral
                                                             and v == key.neutral):
                continue
            parts = dotted.split(".")
            d = out
            for p in parts[:-1]:
                d = d.setdefault(p, {})
            d[parts[-1]] = v
        return tomli_w.dumps(out)

    def with_overrides(self, overrides: dict[str, Any]) -> "Config":
        """This config with ``{dotted key: value}`` replaced, validated and resolved, by the rule of
        files and ``--set``: fill and n_grains together are refused; a fill replaces the n_grains
        of this config (n_grains = 0: N from the fill), an n_grains its fill."""
        for k in overrides:
            if k not in KEYS:
                raise _unknown(k)
        _one_of_fill_and_count(overrides, "overrides")
        flat = dict(self._flat)
        if overrides.get("grains.n_grains"):
            flat["grains.fill"] = KEYS["grains.fill"].default
        if "grains.fill" in overrides:
            flat["grains.n_grains"] = 0
        flat.update(overrides)
        return validate(flat, self.source)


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
    if c["output.contacts"]:
        from .models import get, with_contacts   # the model declares whether it has this output

        if get(c["grains.shape"]).contacts is None:
            raise InputError(f"config key 'output.contacts' = true: per-contact output exists for grains.shape = "
                             f"{' | '.join(repr(n) for n in with_contacts())}, not {c['grains.shape']!r}; "
                             f"set output.contacts = false")
    if c["contact.law"] != "paper" or any(c[k] for k in FRICTIONAL_KEYS):
        from .models import get   # the model declares its contact laws

        laws = get(c["grains.shape"]).contact_laws
        if c["contact.law"] not in laws:
            raise InputError(f"config key 'contact.law' = {c['contact.law']!r}: grains.shape = {c['grains.shape']!r} "
                             f"has the laws {' | '.join(repr(x) for x in laws)}")
        if c["contact.law"] == "paper":
            k = next(k for k in FRICTIONAL_KEYS if c[k])
            raise InputError(f"config key '{k}' = {c[k]:g}: the paper's contact law has no damping or friction; "
                             f"set contact.law = \"frictional\" (or {k} = 0)")
        if c["contact.friction"] > 0 and c["contact.tangential_stiffness"] == 0 and c["contact.tangential_damping"] == 0:
            raise InputError(f"config key 'contact.friction' = {c['contact.friction']:g}: friction needs a tangential "
                             f"force; set contact.tangential_stiffness (k_t) or contact.tangential_damping > 0")
    lo, hi, d = c["schedule.omega_min"], c["schedule.omega_max"], c["schedule.omega_step"]
    if (hi - lo) / d + 1 > MAX_STAGES:
        raise InputError(f"config key 'schedule.omega_step' = {d:g}: (omega_max − omega_min)/omega_step = "
                         f"{(hi - lo) / d:.3g} stages per branch; at most {MAX_STAGES}")
    if not any(abs(c["analysis.criterion_window"] - w) < 1e-12 for w in c["analysis.flow_windows"]):
        raise InputError(f"config key 'analysis.criterion_window' = {c['analysis.criterion_window']:g}: must be one "
                         f"of analysis.flow_windows = {c['analysis.flow_windows']}")


def configs_dir() -> Path:
    """The shipped scenarios (the repository's ``configs/``, one source of truth): in an installed
    wheel they are copied to ``drumsim/data/configs`` at build time (setup.py); in a checkout
    (an editable install, or ``PYTHONPATH``) they are read from ``configs/`` next to the package."""
    pkg = Path(__file__).resolve().parent
    installed = pkg / "data" / "configs"
    return installed if installed.is_dir() else pkg.parent / "configs"


def demo_path() -> Path:
    """The scenario ``drumsim run`` runs without a CONFIG: the shipped ``demo.toml``."""
    return configs_dir() / "demo.toml"


def _description(path: Path) -> str:
    """The first sentence of a config file's leading comment (its description), without the ``#``s:
    the comment lines are joined, so a sentence that runs over two lines is not cut."""
    lines = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if not line.startswith("#"):
            break
        lines.append(line.lstrip("#").strip())
    text = " ".join(x for x in lines if x)
    # the first sentence: it ends at ". " or "? " before a capital, a backquote or a path, not after
    # an abbreviation ("Eqs.", "ref.": a word of at most four letters)
    for k in range(len(text) - 2):
        if text[k] in ".?" and text[k + 1] == " " and (text[k + 2].isupper() or text[k + 2] in "`δ("
                                                         or text.startswith("docs/", k + 2)):
            word = text[:k].split(" ")[-1]
            if text[k] == "?" or not (word.isalpha() and len(word) <= 4):
                return text[:k + 1]
    return text


def shipped_configs() -> list[tuple[str, Path, str]]:
    """(name, path, description) of every shipped config file, sorted by name; the name is the path
    under configs/ without ``.toml`` ("paper", "compare/disks", "sweeps/fill")."""
    root = configs_dir()
    if not root.is_dir():
        return []
    out = [(p.relative_to(root).with_suffix("").as_posix(), p, _description(p)) for p in root.rglob("*.toml")]
    return sorted(out)


def find_config(arg: str, sweep: bool = False) -> str:
    """A CONFIG argument as a path: an existing file, or else the name of a shipped config ("paper",
    "compare/disks"; for a sweep also "fill" for sweeps/fill). Anything ending in .toml is a path."""
    if Path(arg).is_file() or arg.endswith(".toml"):
        return arg
    root = configs_dir()
    candidates = [root / f"{arg}.toml"] + ([root / "sweeps" / f"{arg}.toml"] if sweep else [])
    for c in candidates:
        if c.is_file():
            return str(c)
    names = [n for n, _, _ in shipped_configs() if n.startswith("sweeps/") == sweep]
    if sweep:
        names = [n.split("/", 1)[1] for n in names]
    what = "sweep file" if sweep else "config file"
    raise InputError(f"{what} '{arg}' is neither a file nor a shipped name (shipped: {', '.join(names)}; "
                     f"see drumsim configs)")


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
    return validate(flat, src)


def _one_of_fill_and_count(flat: dict, where: str) -> None:
    """grains.fill and grains.n_grains say the same thing two ways: one source gives one of them."""
    if "grains.fill" in flat and flat.get("grains.n_grains"):
        raise InputError(f"{where} sets both grains.fill = {_fmt(flat['grains.fill'])} and grains.n_grains = "
                         f"{_fmt(flat['grains.n_grains'])}: give one of them")


def config_from_text(text: str) -> Config:
    return validate(_flatten(loads_toml(text, "the config")))


# ------------------------------------------------------------------ the schema, for people to read
KIND_NAMES = {"int": "int", "float": "float", "str": "str", "bool": "bool", "float_auto": 'float or "auto"',
              "int_auto": 'int or "auto"', "float_list": "list of floats"}


def _toml_value(v) -> str:
    if isinstance(v, list):   # one line, for the tables of docs/CONFIG.md and `drumsim config`
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return tomli_w.dumps({"v": v})[4:].strip()


def key_range(key: Key) -> str:
    """The allowed values of a key as people write them: "squares | disks", "[0, 1]", "> 0", "(0, 1]"."""
    if key.allowed():
        return " | ".join(_toml_value(c) for c in key.allowed())
    def num(v):
        return str(int(v)) if key.kind == "int" else f"{v:g}"

    hi = MAX_DT if key.kind == "float_auto" else key.hi
    if key.positive:
        lo_txt = "(0"
    elif key.lo is not None:
        lo_txt = f"[{num(key.lo)}"
    else:
        lo_txt = None
    if lo_txt and hi is not None:
        text = f"{lo_txt}, {num(hi)}]"
    elif lo_txt:
        text = "> 0" if key.positive else f">= {num(key.lo)}"
    elif hi is not None:
        text = f"<= {num(hi)}"
    else:
        text = "any"
    return text + ' or "auto"' if key.kind == "float_auto" else text


def key_rows() -> list[dict[str, str]]:
    """One row per config key, in schema order: key, default (as TOML), type, range, unit, doc."""
    return [{"key": dotted, "default": _toml_value(key.default), "type": KIND_NAMES[key.kind],
             "range": key_range(key), "unit": key.unit, "doc": key.doc} for dotted, key in KEYS.items()]


COLUMNS = ("key", "default", "type", "range", "unit", "doc")
UNIT_NOTE = ("CGS units: cm, s, g; masses are areal (g/cm², per cm of depth), forces dyn. "
             "Unit \"1\": dimensionless; \"-\": not a quantity.")


def describe_keys(fmt: str = "plain") -> str:
    """Every config key with its default, type, range, unit and doc, as text: ``plain`` (aligned
    columns, never wrapped), ``toml`` (a config with every default, each key's unit, range and doc in
    a comment), ``json`` or ``md`` (the docs/CONFIG.md reference)."""
    import json

    rows = key_rows()
    if fmt == "json":   # defaults as JSON values (numbers, strings, booleans), not as TOML text
        typed = [{**r, "default": KEYS[r["key"]].default} for r in rows]
        return json.dumps(typed, indent=1, ensure_ascii=False) + "\n"
    if fmt == "plain":
        w = {c: max(len(c), *(len(r[c]) for r in rows)) for c in COLUMNS[:-1]}
        lines = ["  ".join(c.ljust(w[c]) if c in w else c for c in COLUMNS).rstrip()]
        lines += ["  ".join(r[c].ljust(w[c]) if c in w else r[c] for c in COLUMNS).rstrip() for r in rows]
        return "\n".join(lines + ["", UNIT_NOTE]) + "\n"
    if fmt == "toml":
        out = [f"# Every drumsim config key at its default. {UNIT_NOTE}", ""]
        section = None
        for r in rows:
            sec, _, name = r["key"].rpartition(".")
            if sec != section:
                out += ["", f"[{sec}]"] if sec else []
                section = sec
            out.append(f"{name} = {r['default']}  # {r['unit']}; {r['range']}; {r['doc']}")
        return "\n".join(out) + "\n"
    if fmt == "md":
        out = ["# Configuration keys", "",
               "<!-- Generated from drumsim/config.py SCHEMA by `drumsim config --format md > docs/CONFIG.md` "
               "(`make config-docs`); tests/test_configs.py fails when it is out of date. -->", "",
               "A config file is TOML; every key is optional and has the default below. `drumsim config` prints "
               "this table, `drumsim config CONFIG [--set KEY=VALUE]...` the resolved configuration of a file, "
               "`drumsim configs` the shipped scenarios. " + UNIT_NOTE, ""]
        section = None
        for r in rows:
            sec = r["key"].rpartition(".")[0] or "top level"
            if sec != section:
                out += ([""] if section else []) + [f"## {sec if sec == 'top level' else f'[{sec}]'}", "",
                                                    "| key | default | type | range | unit | doc |",
                                                    "|---|---|---|---|---|---|"]
                section = sec
            cells = [f"`{r['key']}`", f"`{r['default']}`", r["type"], r["range"], r["unit"], r["doc"]]
            out.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
        return "\n".join(out) + "\n"
    raise InputError(f"--format '{fmt}': allowed values are table, plain, toml, json, md")

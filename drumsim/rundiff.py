"""``drumsim diff RUN_A RUN_B``: do two run directories hold the same physics? (docs/CLI.md)

Two runs of one configuration differ byte for byte (``cmp``) even when every number agrees: the
provenance (``run.json``, ``/h5md/provenance``, author, start times, hosts) is part of the files.
This compares what is physics, ignoring provenance:

- ``config.toml``: key by key, the resolved configurations (``run.threads`` included: it picks the
  thread path, whose force sums differ in round-off);
- ``trajectory.h5``: every dataset under ``/particles``, ``/observables``, ``/connectivity``,
  ``/contacts`` and ``/parameters`` (not ``/h5md``: author, creator, provenance), by shape, then by
  value: equal, or within ``rtol``/``atol`` (``numpy.isclose``), with the largest difference;
- ``analysis/summary.json`` when both have one: every number, without its ``provenance`` block.

Each item is one line, ``same``, ``close`` (within the tolerance, not bit for bit) or
``DIFFERS``; the last line says whether the runs hold the same physics. Exit 0 when they do
(every item same or close), 1 when they do not, 2 when an input is not a run directory.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .errors import InputError

GROUPS = ("particles", "observables", "connectivity", "contacts", "parameters")


def _flat(d, prefix=""):
    out = {}
    if isinstance(d, dict):
        for k, v in d.items():
            out.update(_flat(v, f"{prefix}{k}."))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            out.update(_flat(v, f"{prefix}{i}."))
    else:
        out[prefix[:-1]] = d
    return out


def _datasets(f) -> dict:
    import h5py

    out = {}
    for g in GROUPS:
        if g not in f:
            continue

        def visit(name, obj, g=g):
            if isinstance(obj, h5py.Dataset):
                out[f"{g}/{name}"] = obj

        f[g].visititems(visit)
    return out


def _compare_arrays(a, b, rtol, atol):
    """('same' | 'close' | 'DIFFERS', detail) for two arrays."""
    if a.shape != b.shape:
        return "DIFFERS", f"shape {a.shape} vs {b.shape}"
    if a.dtype.kind in "SUO" or b.dtype.kind in "SUO":
        return ("same", "") if np.array_equal(a, b) else ("DIFFERS", "text differs")
    if a.dtype.kind == "V" or b.dtype.kind == "V":    # references (particles_group) and compounds
        return "same", ""
    if np.array_equal(a, b, equal_nan=a.dtype.kind == "f"):
        return "same", ""
    fa, fb = a.astype(float), b.astype(float)
    diff = np.abs(fa - fb)
    diff[np.isnan(fa) & np.isnan(fb)] = 0.0
    where = np.unravel_index(int(np.nanargmax(diff)), diff.shape) if diff.size else ()
    detail = f"max |Δ| = {np.nanmax(diff):.3g} at {tuple(int(i) for i in where)}"
    if a.dtype.kind in "fc" and np.all(np.isclose(fa, fb, rtol=rtol, atol=atol, equal_nan=True)):
        return "close", detail
    return "DIFFERS", detail


def diff_runs(run_a, run_b, rtol=1e-9, atol=0.0, say=print) -> bool:
    """Compare two run directories (module docstring), one line per item through ``say``; True
    when they hold the same physics. InputError when either is not a run directory."""
    import h5py

    from .io.rundir import read_run_config

    a, b = Path(run_a), Path(run_b)
    for d in (a, b):
        if not (d / "config.toml").is_file() or not (d / "trajectory.h5").is_file():
            raise InputError(f"{d}: not a run directory (needs config.toml and trajectory.h5)")
    ok = True
    ca, cb = read_run_config(a).flat(), read_run_config(b).flat()
    keys = sorted(k for k in set(ca) | set(cb) if ca.get(k) != cb.get(k))
    if keys:
        ok = False
        for k in keys:
            say(f"DIFFERS  config {k}: {ca.get(k)!r} vs {cb.get(k)!r}")
    else:
        say("same     config.toml (every resolved key)")
    from .provenance import run_record

    paths = []
    for d in (a, b):
        seg = ((run_record(d) or {}).get("segments") or [{}])[0]
        paths.append(None if seg.get("parallel") is None else ("parallel" if seg["parallel"] else "one-thread"))
    if None not in paths and paths[0] != paths[1]:
        say(f"note     thread path: {paths[0]} vs {paths[1]} kernels (run.json): their force sums differ in "
            f"round-off, so the trajectories agree within a tolerance (--rtol, --atol), not bit for bit")
    counts = {"same": 0, "close": 0, "DIFFERS": 0}
    try:
        fa = h5py.File(a / "trajectory.h5", "r", locking=False)
        fb = h5py.File(b / "trajectory.h5", "r", locking=False)
    except OSError as exc:
        raise InputError(f"cannot read a trajectory ({exc})") from None
    with fa, fb:
        da, db = _datasets(fa), _datasets(fb)
        for name in sorted(set(da) | set(db)):
            if name not in da or name not in db:
                verdict, detail = "DIFFERS", f"only in {a if name in da else b}"
            else:
                verdict, detail = _compare_arrays(np.asarray(da[name][()]), np.asarray(db[name][()]), rtol, atol)
            counts[verdict] += 1
            if verdict != "same":
                say(f"{verdict:<8} trajectory /{name}: {detail}")
        for name in sorted(set(da) & set(db)):
            for k in sorted(set(da[name].attrs) | set(db[name].attrs)):
                va, vb = da[name].attrs.get(k), db[name].attrs.get(k)
                if k == "particles_group":
                    continue
                if not np.array_equal(np.asarray(va), np.asarray(vb)):
                    counts["DIFFERS"] += 1
                    say(f"DIFFERS  trajectory /{name} attribute {k}: {va!r} vs {vb!r}")
    ok = ok and counts["DIFFERS"] == 0
    say(f"{'same' if counts['DIFFERS'] == 0 and counts['close'] == 0 else 'compared':<8} trajectory.h5: "
        f"{counts['same']} dataset(s) bit for bit, {counts['close']} within rtol = {rtol:g}, atol = {atol:g}, "
        f"{counts['DIFFERS']} differing (/h5md, the provenance, not compared)")
    sa, sb = a / "analysis" / "summary.json", b / "analysis" / "summary.json"
    if sa.is_file() and sb.is_file():
        ja = {k: v for k, v in json.loads(sa.read_text(encoding="utf-8")).items() if k != "provenance"}
        jb = {k: v for k, v in json.loads(sb.read_text(encoding="utf-8")).items() if k != "provenance"}
        xa, xb = _flat(ja), _flat(jb)
        bad = []
        for k in sorted(set(xa) | set(xb)):
            va, vb = xa.get(k), xb.get(k)
            if va == vb:
                continue
            if (isinstance(va, (int, float)) and isinstance(vb, (int, float)) and not isinstance(va, bool)
                    and math.isclose(va, vb, rel_tol=rtol, abs_tol=atol)):
                continue
            bad.append(k)
        if bad:
            ok = False
            for k in bad[:20]:
                say(f"DIFFERS  summary.json {k}: {xa.get(k)!r} vs {xb.get(k)!r}")
            if len(bad) > 20:
                say(f"DIFFERS  summary.json: {len(bad) - 20} more key(s)")
        else:
            say("same     analysis/summary.json (every value but the provenance)")
    elif sa.is_file() or sb.is_file():
        say(f"note     analysis/summary.json only in {a if sa.is_file() else b}: not compared")
    say(f"{a} and {b} hold {'the same physics' if ok else 'different physics'}")
    return ok

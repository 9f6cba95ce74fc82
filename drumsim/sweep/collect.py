"""Collecting the points: ``summary.csv`` and its sidecar ``summary.meta.json``, ``stats.csv``, the
figures and the console tables."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import numbers
from pathlib import Path
from typing import Any, Iterable

from .files import (
    DONE_MARKER,
    STATUS_FILE,
    _read_json,
    _write_json,
    atomic_write,
    point_state,
)
from .meta import META_FILE, constant_keys, meta_document, split_summary
from .spec import Point, Sweep, _canonical

# summary keys first in the CSV; the rich tables show the plotted keys, then TABLE_KEYS
HEADLINE_KEYS = ("theta_c_deg", "theta_c_err_deg", "omega_cr_up", "omega_cr_down", "hysteresis")
TABLE_KEYS = ("theta_c_deg", "omega_cr_up", "omega_cr_down", "hysteresis")


def mean_std(values: Iterable[object]) -> tuple[float, float, int]:
    """Mean, sample standard deviation (ddof=1) and count of the finite numbers in ``values``
    (None, NaN, inf, strings and booleans are left out). std is NaN below two values, mean below one."""
    xs = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            continue
        f = float(v)
        if math.isfinite(f):
            xs.append(f)
    n = len(xs)
    if n == 0:
        return math.nan, math.nan, 0
    m = math.fsum(xs) / n
    if n < 2:
        return m, math.nan, n
    var = math.fsum((x - m) ** 2 for x in xs) / (n - 1)
    return m, math.sqrt(var), n


def _scalar_summary(summary: dict | None, prefix: str = "") -> dict[str, Any]:
    """The scalar entries of a summary, nested tables flattened to dotted keys; lists are left out."""
    out: dict[str, Any] = {}
    if not isinstance(summary, dict):
        return out
    for k, v in summary.items():
        key = f"{prefix}{k}"
        if not prefix and k in ("provenance", "units"):
            continue        # per-run records and the units block, not results (summary.meta.json)
        if isinstance(v, dict):
            out.update(_scalar_summary(v, key + "."))
        elif v is None or isinstance(v, (bool, int, float, str)):
            out[key] = v
        elif hasattr(v, "item"):
            with contextlib.suppress(TypeError, ValueError):
                out[key] = v.item()
    if not prefix and "hysteresis" not in out:
        up, down = out.get("omega_cr_up"), out.get("omega_cr_down")
        if isinstance(up, (int, float)) and isinstance(down, (int, float)) and not isinstance(up, bool):
            out["hysteresis"] = float(up) - float(down)
    return out


def _summary_of(run_dir: Path) -> dict | None:
    s = _read_json(run_dir / "analysis" / "summary.json")
    if isinstance(s, dict):
        return s
    done = _read_json(run_dir / DONE_MARKER)
    if isinstance(done, dict) and isinstance(done.get("summary"), dict):
        return done["summary"]
    return None


def _disk_status(run_dir: Path) -> tuple[str, dict]:
    state = point_state(run_dir)
    info = _read_json(run_dir / STATUS_FILE) or {}
    if state == "done":
        return "done", _read_json(run_dir / DONE_MARKER) or {}
    if state == "failed":
        return "failed", info
    if state in ("interrupted", "analyze"):
        return "interrupted", info
    if info.get("status") == "running":
        return "running", info
    return "pending", info


def _fmt(v: object, exact: bool = False) -> str:
    """A cell: short for tables, round-trip exact (``repr``) for the CSV files."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else (repr(v) if exact else format(v, ".6g"))
    if isinstance(v, list):
        return json.dumps(v)
    return str(v)


def aggregate(sweep: Sweep, points: list[Point], out_dir: Path, results: dict[str, dict] | None = None,
              console=None) -> list[dict]:
    """Collect every point's status and summary; write ``summary.csv`` (one row per point),
    ``summary.meta.json`` (units of every column, the constants, the definitions), ``stats.csv`` and
    the figures; print a rich table. Returns the rows."""
    results = results or {}
    swept = sweep.swept_keys
    set_keys = [k for k in sweep.set if k not in swept]
    rows: list[dict] = []
    definitions: dict[str, str] = {}
    units: dict[str, object] = {}
    for p in points:
        d = out_dir / "points" / p.id
        status, info = _disk_status(d)
        res = results.get(p.id)
        if res is not None and res.get("status") in ("failed", "interrupted"):
            status, info = res["status"], res
        summary = _summary_of(d) if status == "done" else None
        if summary is None and res is not None and status == "done":
            summary = res.get("summary")
        row = {"id": p.id, "status": status, "seed": p.seed}
        for k in swept:
            row[k] = p.params.get(k)
        row["exit_code"] = info.get("exit_code") if status != "done" else 0
        row["elapsed_s"] = info.get("elapsed_s") if status == "done" else (res or {}).get("elapsed_s")
        row["error"] = info.get("error") if status != "done" else None
        row["_summary"], defs, declared = split_summary(_scalar_summary(summary))
        for k, v in defs.items():  # the first point's wording; later ones differ only if the code changed
            definitions.setdefault(k, v)
        for k, v in declared.items():
            units.setdefault(k, v)
        rows.append(row)

    # what is the same in every row goes to the sidecar, once
    constants = {k: sweep.set[k] for k in set_keys}
    done_summaries = [r["_summary"] for r in rows if r["status"] == "done"]
    moved = constant_keys(done_summaries)
    for k in moved:
        constants[k] = done_summaries[0][k]
    skeys = list(dict.fromkeys(k for r in rows for k in r["_summary"] if k not in moved))
    skeys = [k for k in HEADLINE_KEYS if k in skeys] + sorted(k for k in skeys if k not in HEADLINE_KEYS)
    head = ["id", "status", "seed", *swept, "exit_code", "elapsed_s", "error"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(head + skeys)
    for r in rows:
        w.writerow([_fmt(r.get(k), True) for k in head] + [_fmt(r["_summary"].get(k), True) for k in skeys])
    atomic_write(out_dir / "summary.csv", buf.getvalue())
    _write_json(out_dir / META_FILE, meta_document(sweep, head + skeys, swept, constants, set_keys,
                                                   definitions, units))

    # stats over seeds for each combination of the swept keys
    numeric = [k for k in skeys if any(isinstance(r["_summary"].get(k), (int, float))
                                       and not isinstance(r["_summary"].get(k), bool) for r in rows)]
    groups = _group(rows, swept)
    # a result equal at every finished point (the drum radius, the frame count, …) is no statistic:
    # it goes once into stats.constants.csv (column,value) instead of mean/std/n columns
    done_rows = [r for r in rows if r["status"] == "done"]
    constant = {k: done_rows[0]["_summary"].get(k) for k in numeric
                if len(done_rows) >= 2 and all(r["_summary"].get(k) == done_rows[0]["_summary"].get(k)
                                               for r in done_rows)}
    numeric = [k for k in numeric if k not in constant]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([*swept, "n_points", "n_done", *[f"{k}_{s}" for k in numeric for s in ("mean", "std", "n")]])
    for combo, members in groups:
        cells = [_fmt(v, True) for v in combo] + [len(members), sum(m["status"] == "done" for m in members)]
        for k in numeric:
            m, s, n = mean_std(r["_summary"].get(k) for r in members if r["status"] == "done")
            cells += [_fmt(m, True), _fmt(s, True), n]
        w.writerow(cells)
    atomic_write(out_dir / "stats.csv", buf.getvalue())
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["column", "value"])
    for k, v in constant.items():
        w.writerow([k, _fmt(v, True)])
    atomic_write(out_dir / "stats.constants.csv", buf.getvalue())

    for key in sweep.plot.keys:
        plot_key(sweep, rows, key, out_dir / "figures" / f"{key}_vs_{sweep.plot.x}.png")

    if console is not None:
        _print_table(console, sweep, rows, skeys, groups)
    return rows


def _group(rows: list[dict], keys: list[str]) -> list[tuple[tuple, list[dict]]]:
    out: dict[str, tuple[tuple, list[dict]]] = {}
    for r in rows:
        combo = tuple(r.get(k) for k in keys)
        out.setdefault(_canonical(list(combo)), (combo, []))[1].append(r)
    return list(out.values())


def _num(v: object) -> float:
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        return math.nan
    return float(v)


def plot_key(sweep: Sweep, rows: list[dict], key: str, path: Path) -> Path:
    """``key`` against ``sweep.plot.x``: mean ± std over seeds (error bars), each seed a faint dot; one
    line per combination of the other swept keys. With x = seed: each seed's value, the mean and a
    ±std band."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.0, 4.2), layout="constrained")
    ax = fig.add_subplot()
    x = sweep.plot.x
    done = [r for r in rows if r["status"] == "done"]
    any_data = False
    if x == "seed":
        for combo, members in _group(done, sweep.swept_keys):
            xs = [r["seed"] for r in members]
            ys = [_num(r["_summary"].get(key)) for r in members]
            m, s, n = mean_std(ys)
            label = _combo_label(sweep.swept_keys, combo) or None
            line = ax.plot(xs, ys, "o", label=label)[0]
            if n:
                any_data = True
                ax.axhline(m, color=line.get_color(), lw=1)
                if n > 1:
                    ax.axhspan(m - s, m + s, color=line.get_color(), alpha=0.15, lw=0)
                    ax.set_title(f"{key}: {m:.4g} ± {s:.3g} (n={n}, std over seeds)", fontsize=10)
        ax.set_xticks(sorted({r["seed"] for r in done}) or [0])
    else:
        others = [k for k in sweep.swept_keys if k != x]
        xvals = list({_canonical(r[x]): r[x] for r in rows}.values())
        numeric_x = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in xvals)
        if numeric_x:
            xvals.sort()
        pos = {_canonical(v): (v if numeric_x else i) for i, v in enumerate(xvals)}
        for combo, members in _group(done, others):
            by_x = _group(members, [x])
            pts = []
            for (xv,), ms in by_x:
                xp = pos[_canonical(xv)]
                ys = [_num(r["_summary"].get(key)) for r in ms]
                m, s, n = mean_std(ys)
                if n:
                    pts.append((xp, m, 0.0 if math.isnan(s) else s, n))
                ax.plot([xp] * len(ys), ys, ".", color="0.6", ms=4, zorder=1)
            pts.sort(key=lambda t: t[0])
            if pts:
                any_data = True
                ax.errorbar([t[0] for t in pts], [t[1] for t in pts], yerr=[t[2] for t in pts], fmt="o-",
                            capsize=3, label=_combo_label(others, combo) or None, zorder=2)
        if not numeric_x:
            ax.set_xticks(range(len(xvals)), [_fmt(v) for v in xvals])
    ax.set_xlabel(x)
    ax.set_ylabel(key)
    if not any_data:
        ax.text(0.5, 0.5, f"no finite {key} in any finished point", ha="center", va="center",
                transform=ax.transAxes)
    if ax.get_legend_handles_labels()[1]:
        ax.legend(fontsize=8)
    fig.suptitle(f"sweep {sweep.name}" + ("" if x == "seed" else "  (mean ± std over seeds)"), fontsize=10)
    png = io.BytesIO()
    fig.savefig(png, format="png", dpi=120)
    atomic_write(path, png.getvalue())
    return path


def _combo_label(keys: list[str], combo: tuple) -> str:
    return ", ".join(f"{k.rsplit('.', 1)[-1]}={_fmt(v)}" for k, v in zip(keys, combo))


_STATUS_STYLE = {"done": "green", "failed": "bold red", "interrupted": "yellow", "running": "cyan",
                 "pending": "dim"}


def _print_table(console, sweep: Sweep, rows: list[dict], skeys: list[str], groups) -> None:
    from rich.markup import escape
    from rich.table import Table

    plotted = [k for k in sweep.plot.keys if k in skeys]
    shown = list(dict.fromkeys(plotted + [k for k in TABLE_KEYS if k in skeys] + skeys))[:max(4, len(plotted))]
    table = Table(title=f"sweep {escape(sweep.name)}: {len(rows)} points", title_justify="left")
    table.add_column("id", no_wrap=True, min_width=min(40, max(len(r["id"]) for r in rows)))
    table.add_column("status", no_wrap=True)
    for k in shown:
        table.add_column(escape(k), justify="right", overflow="fold")
    for r in rows:
        status = r["status"]
        cells = [escape(r["id"]), f"[{_STATUS_STYLE.get(status, '')}]{status}[/]"]
        cells += [_fmt(r["_summary"].get(k)) for k in shown]
        table.add_row(*cells)
    console.print(table)

    if len(rows) > len(groups):
        st = Table(title="mean ± std over seeds", title_justify="left")
        for k in sweep.swept_keys:
            st.add_column(escape(k), justify="right", no_wrap=True)
        st.add_column("n", justify="right", no_wrap=True)
        for k in shown:
            st.add_column(escape(k), justify="right", overflow="fold")
        for combo, members in groups:
            ok = [m for m in members if m["status"] == "done"]
            cells = [_fmt(v) for v in combo] + [f"{len(ok)}/{len(members)}"]
            for k in shown:
                m, s, n = mean_std(r["_summary"].get(k) for r in ok)
                if n > 1 and s <= 1e-12 * abs(m):
                    s = 0.0
                cells.append("" if n == 0 else (f"{m:.4g}" if n == 1 else f"{m:.4g} ± {s:.2g}"))
            st.add_row(*cells)
        console.print(st)

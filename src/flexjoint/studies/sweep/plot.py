"""Figures and a terminal summary of a sweep's results table (:mod:`flexjoint.studies.sweep.store`).

Runs that diverged, failed or were invalid are marked, never dropped: red "x" markers along the
top edge of a line plot, at their point in a 2-D scatter, or in their cell of a heatmap, always
outside the colour scale. Figures are drawn on the Agg canvas without pyplot, so nothing global
(backend, open figures) is touched.
"""

from __future__ import annotations

import json
import math
import re
import textwrap
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LogNorm, Normalize
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from ...util.errors import InputError
from .store import columns as _columns
from .store import find_table, read_results

#: Columns every table has; with the per-joint metrics, the columns that are not parameters.
FIXED_COLUMNS = ("run_id", "scenario", "seed", "sample", "mise", "t_final", "status", "loop", "wall_time")
PER_JOINT = re.compile(r"^(rms_error|max_abs_error|max_abs_torque|max_abs_voltage|max_abs_current|electrical_energy)\.\d+$")
STATUS_CLASSES = ("ok", "diverged", "failed", "invalid")
#: Up to this many combinations of the other parameters get a line each; more draw a scatter.
MAX_LINES = 8
#: A parameter with more distinct values than this is a continuous sample, not a grid axis.
MAX_GRID = 30
#: summary() breaks the stability fraction down by value for parameters with at most this many.
MAX_BREAKDOWN = 12
#: Automatic log scale when the positive values span more than this many decades.
DECADES = 2
WIDTH = 100
UNITS = {"mise": "rad^2", "rms_error": "rad", "max_abs_error": "rad", "max_abs_torque": "N m", "max_abs_voltage": "V",
         "max_abs_current": "A", "electrical_energy": "J",
         "t_final": "s", "wall_time": "s"}
BAD = "red"
#: tab10 without its red, which marks the runs that did not finish.
LINE_COLORS = [c for i, c in enumerate(matplotlib.colormaps["tab10"].colors) if i != 3]
CMAP = matplotlib.colormaps["viridis"].with_extremes(bad="0.88")


def status_class(status: str | None) -> str:
    """The class of a run's status.

    Parameters
    ----------
    status : str or None
        ``"ok"``, ``"diverged at t=... s"``, ``"failed (...)"`` or ``"invalid (...)"``.

    Returns
    -------
    str
        ``"ok"``, ``"diverged"``, ``"failed"`` or ``"invalid"``; a missing or unknown status
        counts as ``"failed"``.
    """
    word = (status or "").split(" ", 1)[0]
    return word if word in STATUS_CLASSES else "failed"


def parameters(rows: list[dict], out: Path | None = None) -> list[str]:
    """The varied parameters of a results table, in sweep order.

    Parameters
    ----------
    rows : list of dict
        The table's rows (:func:`flexjoint.studies.sweep.store.read_table`).
    out : Path, optional
        The results folder; its ``sweep.json`` names the parameters when it has ``"keys"``.

    Returns
    -------
    list of str
        The ``"keys"`` of ``sweep.json`` that are columns, or else every column that is neither
        a fixed column nor a per-joint metric.
    """
    columns = _columns(rows)
    sidecar = Path(out) / "sweep.json" if out is not None else None
    if sidecar is not None and sidecar.is_file():
        try:
            record = json.loads(sidecar.read_text(encoding="utf-8"))
        except (ValueError, OSError):
            record = None
        keys = record.get("keys") if isinstance(record, dict) else None
        found = [k for k in keys if k in columns] if isinstance(keys, list) else []
        if found:
            return found
    return [c for c in columns if c not in FIXED_COLUMNS and not PER_JOINT.match(c)]


def sweep_plot(out: Path, x: str | None, metric: str, y: str | None = None, fig_path: Path | None = None,
               log: bool | None = None, kind: str = "line") -> Path:
    """Draw a metric of a sweep against one or two parameters and save it as a PNG.

    Parameters
    ----------
    out : Path
        The results folder holding ``runs.parquet`` or ``runs.csv``.
    x : str
        The parameter on the horizontal axis (a dotted key such as ``drive.K``).
    metric : str
        Any numeric column: ``mise``, ``max_abs_torque.2``, ``wall_time``, ...
    y : str, optional
        A second parameter: draws a heatmap over the (x, y) grid, or a 2-D scatter coloured by
        the metric when x or y has more than :data:`MAX_GRID` distinct values.
    fig_path : Path, optional
        Where to save; default ``out/sweep_{metric}_vs_{x}.png`` (``..._{x}_{y}.png`` with y).
    log : bool, optional
        Log scale for the metric and the positive parameters; None (default) chooses one for
        each when its positive values span more than :data:`DECADES` decades.
    kind : {"line"}
        Only ``"line"`` here; histograms and ECDFs are
        :func:`flexjoint.studies.sweep.distribution.distribution_plot`.

    Returns
    -------
    Path
        The saved figure.

    Raises
    ------
    InputError
        No table in ``out``, an empty table, or a bad x, y or metric.
    """
    out = Path(out)
    if kind != "line":
        raise InputError("--kind", f"{kind}: flexjoint.studies.sweep.distribution.distribution_plot draws hist and ecdf")
    if x is None:
        raise InputError("--x", "is required for a line plot or heatmap (the varied key on the x axis)")
    rows = _read(out)
    fig = figure(rows, parameters(rows, out), x, metric, y=y, log=log)
    stem = f"sweep_{metric}_vs_{x}" if y is None else f"sweep_{metric}_vs_{x}_{y}"
    return save(fig, fig_path or out / f"{stem}.png")


def save(fig: Figure, fig_path: Path) -> Path:
    """Write a sweep figure as PNG (folders made as needed); returns the path."""
    fig_path = Path(fig_path)
    fig_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(fig_path, dpi=110)
    return fig_path


def figure(rows: list[dict], params: list[str], x: str, metric: str, y: str | None = None,
           log: bool | None = None) -> Figure:
    """The figure of :func:`sweep_plot`, not saved.

    Parameters
    ----------
    rows : list of dict
        The table's rows.
    params : list of str
        The varied parameters (:func:`parameters`); x and y must be among them.
    x, metric, y, log
        As in :func:`sweep_plot`.

    Returns
    -------
    matplotlib.figure.Figure
        One axes: a line plot (one line per combination of the other parameters, at most
        :data:`MAX_LINES`) or a scatter of all runs without y; a heatmap or a 2-D scatter with y.
        Runs whose status is not ``ok`` are drawn as one red "x" Line2D labelled
        ``"diverged/failed (N)"`` (absent when N = 0).
    """
    _check(rows, params, metric, ("--x", x), ("--y", y))
    if y is None:
        fig = _line_figure(rows, params, x, metric, log)
    elif max(len(_distinct(rows, x)), len(_distinct(rows, y))) > MAX_GRID:
        fig = _scatter_figure(rows, x, y, metric, log)
    else:
        fig = _heatmap_figure(rows, x, y, metric, log)
    return name_the_sweep(fig, rows, params)


def name_the_sweep(fig: Figure, rows: list[dict], params: list[str]) -> Figure:
    """``fig`` headed with what the sweep ran: its scenario and the parameters it varied."""
    scenarios = sorted({str(r["scenario"]) for r in rows if r.get("scenario") is not None})
    what = scenarios[0] if len(scenarios) == 1 else f"{len(scenarios)} scenarios"
    varied = ", ".join(params) if params else "nothing"
    fig.suptitle(textwrap.shorten(f"{what} — varied: {varied}", 110, placeholder=" ..."), fontsize=10)
    return fig


def summary(out_or_rows: Path | list[dict], metric: str = "mise", top: int = 5) -> str:
    """A plain-text summary of a sweep for the terminal (at most 100 columns wide).

    Parameters
    ----------
    out_or_rows : Path or list of dict
        The results folder, or the table's rows.
    metric : str
        The numeric column that ranks the best runs (smallest first).
    top : int
        How many of the best ok runs to list.

    Returns
    -------
    str
        Total runs, counts by status class, the stability fraction (ok / all) overall and per
        value of each parameter with at most :data:`MAX_BREAKDOWN` values, and the best runs.
    """
    if isinstance(out_or_rows, (str, Path)):
        rows = _read(Path(out_or_rows))
        params = parameters(rows, Path(out_or_rows))
    else:
        rows = list(out_or_rows)
        params = parameters(rows)
    _check(rows, params, metric)
    classes = [status_class(r.get("status")) for r in rows]
    n, n_ok = len(rows), classes.count("ok")
    scenarios = sorted({str(r.get("scenario")) for r in rows if r.get("scenario") is not None})
    head = f"{n} runs" + (f" of {', '.join(scenarios)}" if scenarios else "") + (
        f", varying {', '.join(params)}" if params else "")
    lines = [*_wrap(head, "", "    "), "status: " + ", ".join(f"{classes.count(c)} {c}" for c in STATUS_CLASSES),
             f"stable (ok / all): {_percent(n_ok, n)} ({n_ok} of {n})"]
    if params:
        lines += ["", "stability by parameter value (ok / runs):"]
    many = []
    for key in params:
        values = _distinct(rows, key, missing=True)
        if len(values) > MAX_BREAKDOWN:
            many.append(f"{key} ({len(values)})")
            continue
        parts = []
        for v in values:
            sel = [c for r, c in zip(rows, classes) if r.get(key) == v]
            parts.append(f"{_fmt(v)}: {sel.count('ok')}/{len(sel)} ({_percent(sel.count('ok'), len(sel))})")
        lines += _wrap(f"{key}:  " + ";  ".join(parts), "  ", "      ")
    if many:
        lines += _wrap(f"not broken down (more than {MAX_BREAKDOWN} values): " + ", ".join(many), "  ", "      ")
    ranked = sorted((r for r, c in zip(rows, classes) if c == "ok" and math.isfinite(_float(r.get(metric)))),
                    key=lambda r: _float(r.get(metric)))[:max(top, 0)]
    if top <= 0:
        return "\n".join(lines)
    lines.append("")
    if not ranked:
        lines.append(f"no ok run with a finite {metric} to rank")
        return "\n".join(lines)
    lines.append(f"best {len(ranked)} ok runs by {metric} (smallest first):")
    head = ["#", "run_id", *params, metric]
    table = [[str(i + 1), str(r.get("run_id")), *(_fmt(r.get(k)) for k in params), f"{_float(r.get(metric)):.4g}"]
             for i, r in enumerate(ranked)]
    widths = [max(len(row[i]) for row in [head, *table]) for i in range(len(head))]
    if 2 + sum(widths) + 2 * (len(widths) - 1) <= WIDTH:
        for row in [head, *table]:
            lines.append("  " + "  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip())
    else:  # too many parameters for one line per run: each run's values wrapped below it
        for row in table:
            lines.append(f"  {row[0]}. {row[1]}  {metric}={row[-1]}")
            lines += _wrap(", ".join(f"{k}={v}" for k, v in zip(params, row[2:-1])), "      ", "      ")
    return "\n".join(lines)


# --- reading and checking ---------------------------------------------------------------------


def _read(out: Path) -> list[dict]:
    path = find_table(out)
    if path is None:
        raise InputError("--out", f"no results table (runs.parquet or runs.csv) in {out}; run flexjoint sweep first")
    rows = read_results(path)
    _check_numeric_keys(path, rows, Path(out) / "sweep.json")
    return rows


def _check_numeric_keys(path: Path, rows: list[dict], sidecar: Path) -> None:
    """A key the sweep varied over numbers (its ``sweep.json``: grid values, sample draws) holds a
    number in every row (a number, or a number as the JSON text of a column that mixed numbers
    and lists): a row holding anything else is not one flexjoint wrote."""
    try:
        record = json.loads(sidecar.read_text(encoding="utf-8"))
    except (ValueError, OSError):
        return
    if not isinstance(record, dict):
        return
    grid, sample = record.get("grid") or {}, record.get("sample") or {}
    numeric = [k for k, v in grid.items() if isinstance(v, list) and v and all(_is_number(x) for x in v)]
    numeric += [k for k in sample if isinstance(k, str) and "*" not in k]
    for i, row in enumerate(rows):
        for key in numeric:
            value = row.get(key)
            if value is None or _is_number(value):
                continue
            try:
                parsed = json.loads(value) if isinstance(value, str) else value
            except ValueError:
                parsed = value
            if not (_is_number(parsed) or (isinstance(parsed, list) and all(_is_number(x) for x in parsed))):
                raise InputError(str(path), f"row {i + 1} holds {key} = {value!r}, but the sweep drew numbers for "
                                            f"{key}; the row is not one flexjoint wrote: delete it or move the table away")


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.number)) and not isinstance(value, bool)


def _float(value) -> float:
    return float(value) if _is_number(value) else math.nan


def _numeric_columns(rows: list[dict]) -> list[str]:
    return [c for c in _columns(rows) if all(_is_number(r[c]) for r in rows if r.get(c) is not None)]


def _check(rows: list[dict], params: list[str], metric: str, *axes: tuple[str, str | None]) -> None:
    if not rows:
        raise InputError("table", "the results table has no runs")
    columns, numeric = _columns(rows), _numeric_columns(rows)
    if metric not in columns:
        raise InputError("--metric", f"unknown column {metric!r}; choose from {', '.join(numeric)}")
    if metric not in numeric:
        raise InputError("--metric", f"column {metric!r} is not numeric; choose from {', '.join(numeric)}")
    keys = []
    for field, key in axes:
        if key is None:
            continue
        if not params:
            raise InputError(field, f"{key!r} is not a varied parameter; the table has none")
        if key not in params:
            kind = "is not a varied parameter" if key in columns else "is not a column"
            raise InputError(field, f"{key!r} {kind}; choose from {', '.join(params)}")
        if key in keys:
            rest = ", ".join(p for p in params if p != key) or "(no other parameter)"
            raise InputError(field, f"must differ from x ({key!r}); choose from {rest}")
        keys.append(key)


# --- values -------------------------------------------------------------------------------------


def _sort_key(value) -> tuple:
    """Numbers by value, then per-joint lists (TOML text) by their numbers, then other text."""
    if value is None:
        return (3, (), "")
    if isinstance(value, str):
        try:
            parsed = json.loads(value)
        except ValueError:
            parsed = None
        if isinstance(parsed, list) and all(_is_number(p) for p in parsed):
            return (1, tuple(float(p) for p in parsed), value)
        return (2, (), value)
    return (0, (float(value),), "")


def _distinct(rows: list[dict], key: str, missing: bool = False) -> list:
    values = {r.get(key) for r in rows if missing or r.get(key) is not None}
    return sorted(values, key=_sort_key)


def _fmt(value) -> str:
    if value is None:
        return "-"
    return f"{value:.4g}" if _is_number(value) else str(value)


def _wrap(text: str, first: str, rest: str) -> list[str]:
    return textwrap.wrap(text, WIDTH, initial_indent=first, subsequent_indent=rest, break_on_hyphens=False,
                         break_long_words=False)


def _cells(n: int) -> str:
    return f"{n} cell" + ("" if n == 1 else "s")


def _percent(k: int, n: int) -> str:
    return f"{100 * k / n:.1f} %" if n else "-"


def _positions(rows: list[dict], key: str) -> tuple[np.ndarray, list | None]:
    """Each row's coordinate along ``key`` (NaN when missing) and the category labels, None when
    the parameter is numeric; text values are categories at 0, 1, 2, ... in sorted order."""
    values = [r.get(key) for r in rows]
    if all(_is_number(v) for v in values if v is not None):
        return np.array([_float(v) for v in values]), None
    labels = _distinct(rows, key)
    index = {v: i for i, v in enumerate(labels)}
    return np.array([float(index[v]) if v is not None else math.nan for v in values]), labels


def _wants_log(values: np.ndarray, log: bool | None, param: bool = False) -> bool:
    """Log scale for these values: all positive for a parameter, the positive ones for a metric."""
    v = values[np.isfinite(values)]
    if param and (v <= 0).any():
        return False
    v = v[v > 0]
    if v.size == 0:
        return False
    return bool(log) if log is not None else bool(v.max() > 10.0**DECADES * v.min())


def _label(metric: str) -> str:
    unit = UNITS.get(metric.split(".")[0] if PER_JOINT.match(metric) else metric)
    return f"{metric} ({unit})" if unit else metric


# --- figures ------------------------------------------------------------------------------------


def _new_figure(size: tuple[float, float]):
    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot()


def _axis(ax, which: str, key: str, coords: np.ndarray, labels: list | None, log: bool | None) -> None:
    axis = ax.xaxis if which == "x" else ax.yaxis
    axis.set_label_text(key)
    if labels is not None:
        axis.set_ticks(range(len(labels)), [_fmt(v) for v in labels])
        if which == "x" and sum(len(_fmt(v)) for v in labels) > 60:
            ax.tick_params(axis="x", labelrotation=30)
    elif _wants_log(coords, log, param=True):
        (ax.set_xscale if which == "x" else ax.set_yscale)("log")


def _status(rows: list[dict]) -> np.ndarray:
    return np.array([status_class(r.get("status")) == "ok" for r in rows])


def _mark_bad(ax, xs: np.ndarray, ys: np.ndarray | None = None) -> int:
    """Red "x" markers for the runs that did not finish: at (x, ys), or along the top edge of the
    axes (data x, axes y = 0.97) when ys is None. Returns how many were drawn."""
    keep = np.isfinite(xs) if ys is None else np.isfinite(xs) & np.isfinite(ys)
    n = int(keep.sum())
    if n:
        style = {"color": BAD, "marker": "x", "ls": "none", "ms": 8, "mew": 2, "zorder": 5,
                 "label": f"diverged/failed ({n})"}
        if ys is None:
            ax.plot(xs[keep], np.full(n, 0.97), transform=ax.get_xaxis_transform(), clip_on=False, **style)
            at, count = np.unique(xs[keep], return_counts=True)
            for v, k in zip(at[count > 1], count[count > 1]):  # stacked markers: say how many
                ax.text(v, 0.97, f"  {k}", transform=ax.get_xaxis_transform(), color=BAD, fontsize=8,
                        va="center", ha="left")
        else:
            ax.plot(xs[keep], ys[keep], **style)
    return n


def _line_figure(rows: list[dict], params: list[str], x: str, metric: str, log: bool | None) -> Figure:
    fig, ax = _new_figure((7.5, 4.6))
    xs, labels = _positions(rows, x)
    values = np.array([_float(r.get(metric)) for r in rows])
    ok = _status(rows)
    good = ok & np.isfinite(xs) & np.isfinite(values)
    others = [k for k in params if k != x and len(_distinct(rows, k, missing=True)) > 1]
    combo_of = [tuple(r.get(k) for k in others) for r in rows]
    combos = sorted(set(combo_of), key=lambda c: tuple(map(_sort_key, c)))
    if len(combos) <= MAX_LINES:
        for i, combo in enumerate(combos):
            sel = good & np.array([c == combo for c in combo_of])
            order = np.argsort(xs[sel], kind="stable")
            label = ", ".join(f"{k}={_fmt(v)}" for k, v in zip(others, combo))
            if label and not sel.any():
                label += " (no ok run)"
            ax.plot(xs[sel][order], values[sel][order], "o-", color=LINE_COLORS[i % len(LINE_COLORS)], ms=4,
                    lw=1.4, label=label or None)
        what = ("one line per " + ("combination of " if len(others) > 1 else "") + ", ".join(others)) if others else ""
    else:
        ax.scatter(xs[good], values[good], s=14, alpha=0.7, color=LINE_COLORS[0], edgecolors="none",
                   label=f"ok runs ({int(good.sum())})")
        what = f"all runs; the other parameters take {len(combos)} combinations"
    n_bad = _mark_bad(ax, xs[~ok])
    _axis(ax, "x", x, xs, labels, log)
    if _wants_log(values[ok], log):
        ax.set_yscale("log")
    ax.set_ymargin(0.12)  # room under the top-edge markers
    ax.set_ylabel(_label(metric))
    n_ok = int(ok.sum())
    ax.set_title(f"{metric} vs {x}: {n_ok} of {len(rows)} runs ok, {n_bad} diverged/failed"
                 + (f"\n({what})" if what else ""), fontsize=10)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="best", framealpha=0.85)
    return fig


def _norm(values: np.ndarray, log: bool | None) -> Normalize:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return Normalize(0.0, 1.0)
    if _wants_log(v, log):
        v = v[v > 0]
        return LogNorm(v.min(), v.max())
    return Normalize(v.min(), v.max())


def _scatter_figure(rows: list[dict], x: str, y: str, metric: str, log: bool | None) -> Figure:
    fig, ax = _new_figure((7.5, 5.2))
    (xs, xl), (ys, yl) = _positions(rows, x), _positions(rows, y)
    values = np.array([_float(r.get(metric)) for r in rows])
    ok = _status(rows)
    good = ok & np.isfinite(xs) & np.isfinite(ys) & np.isfinite(values)
    norm = _norm(values[good], log)
    if isinstance(norm, LogNorm):
        good &= values > 0
    sc = ax.scatter(xs[good], ys[good], c=values[good], cmap=CMAP, norm=norm, s=28, edgecolors="none")
    n_bad = _mark_bad(ax, xs[~ok], ys[~ok])
    _axis(ax, "x", x, xs, xl, log)
    _axis(ax, "y", y, ys, yl, log)
    fig.colorbar(sc, ax=ax, label=_label(metric))
    ax.set_title(f"{metric} over {x} and {y}: {int(ok.sum())} of {len(rows)} runs ok, {n_bad} diverged/failed",
                 fontsize=10)
    ax.grid(alpha=0.3)
    if n_bad:
        ax.legend(fontsize=8, loc="best", framealpha=0.85)
    return fig


def _heatmap_figure(rows: list[dict], x: str, y: str, metric: str, log: bool | None) -> Figure:
    xv, yv = _distinct(rows, x), _distinct(rows, y)
    ix, iy = {v: i for i, v in enumerate(xv)}, {v: i for i, v in enumerate(yv)}
    runs = np.zeros((len(yv), len(xv)), int)
    bad = np.zeros_like(runs)
    cells: dict[tuple[int, int], list[float]] = {}
    for r in rows:
        if r.get(x) is None or r.get(y) is None:
            continue
        cell = (iy[r[y]], ix[r[x]])
        runs[cell] += 1
        if status_class(r.get("status")) != "ok":
            bad[cell] += 1
        elif math.isfinite(v := _float(r.get(metric))):
            cells.setdefault(cell, []).append(v)
    grid = np.full(runs.shape, np.nan)
    for cell, vals in cells.items():
        grid[cell] = np.median(vals)
    norm = _norm(grid, log)
    if isinstance(norm, LogNorm):
        grid[grid <= 0] = np.nan
    data = np.ma.masked_invalid(grid)
    fig, ax = _new_figure((max(5.5, 2.8 + 0.55 * len(xv)), max(3.8, 1.8 + 0.4 * len(yv))))
    im = ax.imshow(data, origin="lower", aspect="auto", cmap=CMAP, norm=norm)
    masked = np.ma.getmaskarray(data)
    none_ok = np.argwhere(masked & (bad > 0))
    if len(none_ok):
        ax.plot(none_ok[:, 1], none_ok[:, 0], "x", color=BAD, ms=12, mew=2.5, ls="none",
                label=f"no ok run ({_cells(len(none_ok))})")
    partly = np.argwhere(~masked & (bad > 0))
    for i, j in partly:
        ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="//", edgecolor=BAD, lw=0, alpha=0.7))
    if data.size <= 200:
        for i, j in np.argwhere(~masked):
            v, light = grid[i, j], norm(grid[i, j]) > 0.6
            box = {"boxstyle": "round,pad=0.15", "fc": "white" if light else "black", "ec": "none", "alpha": 0.6}
            ax.text(j, i, f"{v:.2g}", ha="center", va="center", fontsize=7, color="black" if light else "white",
                    bbox=box if bad[i, j] else None)
    names = [_fmt(v) for v in xv]
    tilt = sum(map(len, names)) > 6 * len(names) or len(names) > 8
    ax.set_xticks(range(len(xv)), names, rotation=30 if tilt else 0, ha="right" if tilt else "center")
    ax.set_yticks(range(len(yv)), [_fmt(v) for v in yv])
    ax.set(xlabel=x, ylabel=y)
    fig.colorbar(im, ax=ax, label=_label(metric))
    per_cell = sorted({int(k) for k in runs[runs > 0]})
    title = f"{metric} over {x} x {y}: {int(bad.sum())} of {int(runs.sum())} runs diverged/failed"
    notes = []
    if per_cell and per_cell[-1] > 1:
        span = str(per_cell[0]) if len(per_cell) == 1 else f"{per_cell[0]}-{per_cell[-1]}"
        notes.append(f"median over {span} runs per cell (ok runs only)")
    if len(none_ok):
        notes.append(f"red x: no ok run ({_cells(len(none_ok))})")
    if len(partly):
        notes.append(f"hatched: some runs diverged/failed ({_cells(len(partly))})")
    ax.set_title("\n".join([title, *notes]), fontsize=9)
    return fig

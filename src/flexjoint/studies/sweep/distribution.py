"""Distributions of a sweep's metric: histogram and empirical CDF (``flexjoint sweep-plot
--kind hist|ecdf``), one curve per value of a grouping parameter."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from pathlib import Path

from ...util.errors import InputError
from .plot import (
    LINE_COLORS,
    MAX_LINES,
    _check,
    _distinct,
    _float,
    _fmt,
    _label,
    _new_figure,
    _read,
    _wants_log,
    name_the_sweep,
    parameters,
    save,
    status_class,
)

KINDS = ("hist", "ecdf")


def distribution_figure(rows: list[dict], params: list[str], metric: str, kind: str, by: str | None = None,
                        log: bool | None = None) -> Figure:
    """Histogram or ECDF of ``metric`` over the runs that finished ok, one curve per value of
    ``by`` (at most :data:`~flexjoint.studies.sweep.plot.MAX_LINES` values); the title counts the runs
    left out (not ok, or a non-finite metric)."""
    if kind not in KINDS:
        raise InputError("--kind", f"unknown kind {kind!r}; choose one of line, {', '.join(KINDS)}")
    _check(rows, params, metric, ("--x", by))
    groups = [(None, rows)] if by is None else [(v, [r for r in rows if r.get(by) == v]) for v in _distinct(rows, by)]
    if len(groups) > MAX_LINES:
        raise InputError("--x", f"{by!r} has {len(groups)} values; a distribution draws at most {MAX_LINES} "
                                "(leave --x out for all runs together)")
    values = {v: np.array([_float(r.get(metric)) for r in g if status_class(r.get("status")) == "ok"]) for v, g in groups}
    values = {v: a[np.isfinite(a)] for v, a in values.items()}
    kept = sum(a.size for a in values.values())
    if kept == 0:
        raise InputError("--metric", f"no ok run has a finite {metric}")
    every = np.concatenate(list(values.values()))
    logx = _wants_log(every, log)
    fig, ax = _new_figure((6.4, 4.0))
    if logx:
        positive = every[every > 0]
        bins = np.geomspace(positive.min(), positive.max(), 31) if positive.size else 30
        ax.set_xscale("log")
    else:
        bins = np.linspace(every.min(), every.max(), 31) if every.max() > every.min() else 30
    for i, (v, a) in enumerate(values.items()):
        label = "all ok runs" if by is None else f"{by} = {_fmt(v)}"
        color = LINE_COLORS[i % len(LINE_COLORS)]
        if kind == "hist":
            ax.hist(a, bins=bins, histtype="step", lw=1.4, color=color, label=f"{label} ({a.size})")
        else:
            xs = np.sort(a)
            ax.step(xs, np.arange(1, xs.size + 1) / xs.size, where="post", color=color, label=f"{label} ({a.size})")
    ax.set_xlabel(_label(metric))
    ax.set_ylabel("runs" if kind == "hist" else "fraction of ok runs <= x")
    left = len(rows) - kept
    ax.set_title(f"{'Histogram' if kind == 'hist' else 'Empirical CDF'} of {metric}"
                 + (f" ({left} run{'s' * (left != 1)} not ok or not finite, left out)" if left else ""), fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return name_the_sweep(fig, rows, params)



def distribution_plot(out: Path, metric: str, kind: str, by: str | None = None, fig_path: Path | None = None,
                      log: bool | None = None) -> Path:
    """:func:`distribution_figure` of the sweep in ``out``, saved as
    ``out/sweep_{kind}_{metric}[_by_{by}].png`` unless ``fig_path`` is given."""
    out = Path(out)
    rows = _read(out)
    fig = distribution_figure(rows, parameters(rows, out), metric, kind, by=by, log=log)
    return save(fig, fig_path or out / (f"sweep_{kind}_{metric}" + (f"_by_{by}" if by else "") + ".png"))

"""Monte Carlo statistics of a sweep's table: per metric and per grid point, the count, mean,
standard deviation, 5/50/95 percentiles, and the failure probability with its 95 % Wilson
interval (``flexjoint sweep-summary``).

A run *fails* when it did not finish ok (diverged, failed, invalid) or lost tracking (some
max |e_j| above :data:`LOST_TRACKING` rad, as in ``flexjoint compare``). The statistics of a
metric are over the runs that finished ok and have a finite value; the failure probability is
over all runs of the point.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ...util.errors import InputError
from .plot import FIXED_COLUMNS, PER_JOINT, UNITS, _read, parameters, status_class

#: max |e_j| above this (rad) counts as lost tracking, the threshold of flexjoint compare.
LOST_TRACKING = 0.5
PERCENTILES = (5, 50, 95)


def wilson(failures: int, runs: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (scipy's ``binomtest``)."""
    from scipy.stats import binomtest

    if runs == 0:
        return math.nan, math.nan
    ci = binomtest(failures, runs).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


def failed(row: dict) -> bool:
    """Whether a run failed: not ok, or max |e_j| above :data:`LOST_TRACKING` on some joint."""
    if status_class(row.get("status")) != "ok":
        return True
    errors = [v for k, v in row.items() if k.startswith("max_abs_error.") and isinstance(v, (int, float))]
    return any(not math.isfinite(e) or e > LOST_TRACKING for e in errors)


def metric_columns(rows: list[dict], params: list[str]) -> list[str]:
    """The numeric metric columns: MISE, the per-joint metrics and any other numeric column that
    is not a parameter or bookkeeping."""
    seen: dict[str, None] = {}
    for r in rows:
        for k, v in r.items():
            if isinstance(v, (int, float)) and not isinstance(v, bool) and k not in params:
                if k == "mise" or PER_JOINT.match(k) or k not in FIXED_COLUMNS:
                    seen.setdefault(k, None)
    return [k for k in seen if k not in ("seed", "sample", "wall_time", "t_final")]


def _grid_keys(out: Path | None, params: list[str]) -> list[str]:
    """The sweep's grid keys (sweep.json), else its parameters with few distinct values."""
    if out is not None and (Path(out) / "sweep.json").is_file():
        try:
            record = json.loads((Path(out) / "sweep.json").read_text(encoding="utf-8"))
            grid = record.get("design", record).get("grid", {})
            return [k for k in grid if k in params]
        except (ValueError, OSError, AttributeError):
            pass
    return []


def summary(table: Path | list[dict], metrics: list[str] | None = None, by: list[str] | None = None) -> dict:
    """Statistics of a sweep, per grid point and metric.

    Parameters
    ----------
    table : Path or list of dict
        A results folder (its runs table and sweep.json) or the table's rows.
    metrics : list of str, optional
        Metric columns (default: every metric column).
    by : list of str, optional
        The keys whose values make a point (default: the sweep's grid keys; none: one point).

    Returns
    -------
    dict
        ``{"points": [{"point": {key: value}, "runs": N, "failures": k, "p_fail": k/N,
        "p_fail_95": [low, high], "metrics": {name: {"count", "mean", "std", "p5", "p50",
        "p95", "unit"}}}, ...], "lost_tracking_rad": 0.5}``.
    """
    out = Path(table) if isinstance(table, (str, Path)) else None
    rows = _read(out) if out is not None else list(table)
    if not rows:
        raise InputError("table", "has no runs to summarise")
    params = parameters(rows, out)
    keys = list(by) if by is not None else _grid_keys(out, params)
    unknown = [k for k in keys if k not in params]
    if unknown:
        raise InputError("--by", f"{unknown[0]!r} is not a varied parameter; choose from {', '.join(params)}")
    names = metric_columns(rows, params) if metrics is None else list(metrics)
    missing = [m for m in names if not any(m in r for r in rows)]
    if missing:
        raise InputError("--metric", f"{missing[0]!r} is not a column; choose from "
                                     f"{', '.join(metric_columns(rows, params))}")
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(json.dumps(r.get(k), sort_keys=True) for k in keys), []).append(r)
    points = []
    for group in groups.values():
        bad = [failed(r) for r in group]
        k, n = sum(bad), len(group)
        stats = {}
        for m in names:
            values = np.array([float(r[m]) for r, b in zip(group, bad) if status_class(r.get("status")) == "ok"
                               and isinstance(r.get(m), (int, float)) and math.isfinite(float(r[m]))])
            entry = {"count": int(values.size), "unit": UNITS.get(PER_JOINT.sub(r"\1", m).split(".")[0], "")}
            if values.size:
                pct = np.percentile(values, PERCENTILES)
                entry.update(mean=float(values.mean()), std=float(values.std(ddof=1)) if values.size > 1 else math.nan,
                             **{f"p{p}": float(v) for p, v in zip(PERCENTILES, pct)})
            else:
                entry.update(mean=math.nan, std=math.nan, **{f"p{p}": math.nan for p in PERCENTILES})
            stats[m] = entry
        points.append({"point": {key: group[0].get(key) for key in keys}, "runs": n, "failures": k,
                       "p_fail": k / n, "p_fail_95": list(wilson(k, n)), "metrics": stats})
    return {"points": points, "lost_tracking_rad": LOST_TRACKING, "by": keys}


def _g(x: float) -> str:
    return "nan" if not math.isfinite(x) else f"{x:.4g}"


def markdown(result: dict) -> str:
    """The summary as markdown: per point, a failure line and a table of the metrics."""
    lines = []
    for p in result["points"]:
        where = ", ".join(f"{k} = {v}" for k, v in p["point"].items()) or "all runs"
        low, high = p["p_fail_95"]
        lines += [f"### {where}", "",
                  f"{p['runs']} runs, {p['failures']} failed (not ok, or max |e| > {result['lost_tracking_rad']} rad): "
                  f"P(fail) = {p['p_fail']:.3g}, 95 % Wilson interval [{_g(low)}, {_g(high)}]", "",
                  "| metric | unit | n ok | mean | std | p5 | p50 | p95 |", "|---|---|---|---|---|---|---|---|"]
        for name, s in p["metrics"].items():
            lines.append(f"| {name} | {s['unit']} | {s['count']} | {_g(s['mean'])} | {_g(s['std'])} | {_g(s['p5'])} | "
                         f"{_g(s['p50'])} | {_g(s['p95'])} |")
        lines.append("")
    return "\n".join(lines)

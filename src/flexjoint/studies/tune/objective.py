"""What a tuning study minimises, over which scenarios, under which limits.

- The scenario set (:func:`cases`): named conditions of ``flexjoint compare`` (``--over``) and
  seeded Monte Carlo draws (``--over-samples N --sample ...``), every condition with every draw.
  The draws are made once, so every trial meets the same ones (common random numbers).
- The objective (:class:`Objective`): one metric of ``metrics.json`` per run, aggregated over the
  set by ``mean``, ``max`` or ``cvar:ALPHA`` (the mean of the worst 1 - ALPHA share of the runs).
  A per-joint metric counts its largest joint (``max_abs_error``), or one joint
  (``max_abs_error.2``).
- Limits (:class:`Limit`): ``METRIC<=BOUND`` on every run of the set and every joint (a bound per
  joint as a TOML list); a trial that breaks one is infeasible.

A run that diverged or was refused has no value of its own: it counts as a penalty,
``penalty * (2 - t / t_final)`` for a run that diverged at ``t`` (a later divergence is less bad)
and ``2 * penalty`` for a run refused before it started, with ``penalty`` 1e6 in the metric's unit
by default (far above what any run that tracks gives).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...util.errors import InputError
from ...scenario.matrices import condition_overrides, conditions, fits
from ...scenario.schema import parse_value

#: Metrics a run's row holds; the electric ones only on an electric drive.
METRICS = ("mise", "rms_error", "max_abs_error", "max_abs_torque", "rms_torque", "max_abs_joint_torque")
ELECTRIC_METRICS = ("max_abs_voltage", "rms_voltage", "max_abs_current", "electrical_energy")
PER_JOINT = set(METRICS[1:]) | set(ELECTRIC_METRICS)
DEFAULT_PENALTY = 1e6


def _metric(text: str, n: int, electric: bool, where: str) -> tuple[str, int | None]:
    name, _, joint = text.strip().partition(".")
    known = METRICS + (ELECTRIC_METRICS if electric else ())
    if name not in known:
        extra = f"; {', '.join(ELECTRIC_METRICS)} need an electric drive" if name in ELECTRIC_METRICS else ""
        raise InputError(where, f"unknown metric {text!r}; choose one of {', '.join(known)}{extra}")
    if not joint:
        return name, None
    if name not in PER_JOINT or not joint.isdigit() or not 1 <= int(joint) <= n:
        raise InputError(where, f"{text!r}: a joint's value is METRIC.j with a per-joint metric and j in 1..{n}")
    return name, int(joint)


def _value(row: dict, name: str, joint: int | None) -> float:
    v = row.get(name, math.nan)
    if isinstance(v, (list, tuple)):
        v = v[joint - 1] if joint is not None else (max(v) if not any(map(math.isnan, v)) else math.nan)
    return float(v) if v is not None else math.nan


@dataclass(frozen=True)
class Objective:
    """``metric`` of each run, aggregated over the scenario set (see the module docstring)."""

    metric: str = "mise"
    aggregate: str = "mean"
    penalty: float = DEFAULT_PENALTY
    name: str = field(default="mise", compare=False)
    joint: int | None = None

    @classmethod
    def parse(cls, metric: str, aggregate: str, n: int, electric: bool, penalty: float = DEFAULT_PENALTY):
        name, joint = _metric(metric, n, electric, "--objective")
        m = re.fullmatch(r"mean|max|cvar:([0-9.]+)", aggregate.strip())
        if m is None or (m.group(1) is not None and not 0 <= float(m.group(1)) < 1):
            raise InputError("--aggregate", f"expected mean, max or cvar:ALPHA with 0 <= ALPHA < 1 (e.g. cvar:0.9), "
                                            f"got {aggregate!r}")
        if not (math.isfinite(penalty) and penalty > 0):
            raise InputError("--penalty", f"must be a finite number > 0, got {penalty:g}")
        return cls(metric.strip(), aggregate.strip(), penalty, name, joint)

    def run_value(self, row: dict) -> float:
        """The objective's value of one run (its metric, or the penalty of a run without one)."""
        status = row.get("status", "")
        value = _value(row, self.name, self.joint)
        if status == "ok" and math.isfinite(value):
            return value
        m = re.match(r"diverged at t=([0-9.eE+-]+)", status)
        t_final = row.get("t_end")
        if m and t_final:
            return self.penalty * (2.0 - min(1.0, float(m.group(1)) / t_final))
        return 2.0 * self.penalty

    def value(self, rows: list[dict]) -> float:
        """The aggregate over one trial's runs."""
        values = np.sort([self.run_value(r) for r in rows])
        if self.aggregate == "mean":
            return float(values.mean())
        if self.aggregate == "max":
            return float(values[-1])
        alpha = float(self.aggregate.split(":")[1])
        worst = max(1, math.ceil((1.0 - alpha) * values.size - 1e-9))
        return float(values[-worst:].mean())


@dataclass(frozen=True)
class Limit:
    """``metric <= bound`` on every run and joint (``bound`` per joint; inf: none)."""

    metric: str
    bound: tuple[float, ...]
    source: str = "--limit"

    @property
    def text(self) -> str:
        finite = {b for b in self.bound if math.isfinite(b)}
        bound = f"{next(iter(finite)):g}" if len(finite) == 1 and all(map(math.isfinite, self.bound)) else \
            "[" + ", ".join(f"{b:g}" for b in self.bound) + "]"
        return f"{self.metric} <= {bound}"

    def violation(self, rows: list[dict]) -> float:
        """The largest relative excess over the runs and joints, ``(value - bound) / |bound|``
        (<= 0: the limit holds); 1 for a run without the metric (refused before it started)."""
        name, _, joint = self.metric.partition(".")
        worst = -math.inf
        for row in rows:
            values = row.get(name)
            values = values if isinstance(values, (list, tuple)) else [values] * len(self.bound)
            if joint:
                values = [values[int(joint) - 1]]
                bounds = [self.bound[0]]
            else:
                bounds = self.bound
            for v, b in zip(values, bounds):
                if not math.isfinite(b):
                    continue
                if v is None or not math.isfinite(v):
                    return 1.0
                worst = max(worst, (v - b) / abs(b))
        return worst if worst > -math.inf else -1.0


def parse_limit(text: str, n: int, electric: bool) -> Limit:
    """``METRIC<=BOUND`` (``max_abs_torque<=6.5``, ``max_abs_torque<=[6.5, 8, 8]``)."""
    metric, sep, bound = text.partition("<=")
    if not sep or not metric.strip() or not bound.strip():
        raise InputError("--limit", f"expected METRIC<=BOUND (e.g. \"max_abs_torque<=6.5\"), got {text!r}")
    name, joint = _metric(metric, n, electric, f"--limit {metric.strip()}")
    value = parse_value(bound.strip())
    values = value if isinstance(value, list) else [value]
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in values):
        raise InputError(f"--limit {metric.strip()}", f"the bound must be a number > 0 or a list of them, got {bound!r}")
    if isinstance(value, list) and (joint is not None or name not in PER_JOINT or len(values) != n):
        raise InputError(f"--limit {metric.strip()}", f"a bound per joint is a list of {n} numbers for a per-joint "
                                                      "metric")
    per_joint = [float(v) for v in values] * (n if len(values) == 1 and joint is None and name in PER_JOINT else 1)
    return Limit(metric.strip(), tuple(per_joint))


def default_limits(scenario) -> list[Limit]:
    """The robot file's effort limits on the link-side joint torque K (r theta - q), for an arm
    from ``arm.urdf`` (none otherwise, or for a file without ``<limit effort>``)."""
    if scenario.arm.urdf is None:
        return []
    effort = np.asarray(scenario._built[0].rigid.limits.effort, dtype=float)
    if not np.isfinite(effort).any():
        return []
    return [Limit("max_abs_joint_torque", tuple(float(e) for e in effort), source="the robot file's effort limits")]


@dataclass(frozen=True)
class Case:
    """One scenario of the set: a condition, a draw, or both (``model+20/2``)."""

    name: str
    overrides: dict[str, Any]


def cases(scenario, over: list[str], draws: list[dict[str, Any]] | None = None) -> list[Case]:
    """The scenario set: every named condition of ``over`` (default ``nominal``) with every draw."""
    table = conditions()
    electric = scenario.drive.R is not None
    names = over or ["nominal"]
    for name in names:
        if name not in table:
            raise InputError("--over", f"unknown condition {name!r}; choose from {', '.join(table)}")
        if not fits(table[name], electric):
            raise InputError("--over", f"{name!r} needs {'an electric' if table[name]['drive'] == 'electric' else 'a torque'}"
                                       f" drive, and {scenario.name} has {'an electric' if electric else 'a torque'} one")
    if len(set(names)) != len(names):
        raise InputError("--over", "lists a condition more than once")
    out = []
    for name in names:
        base = condition_overrides(scenario, name)
        if not draws:
            out.append(Case(name, base))
            continue
        for i, drawn in enumerate(draws):
            clash = sorted(set(base) & set(drawn))
            if clash:
                raise InputError(f"--sample {clash[0]}", f"the condition {name!r} sets it too; draw another key")
            out.append(Case(f"{name}/{i}", {**base, **drawn}))
    return out

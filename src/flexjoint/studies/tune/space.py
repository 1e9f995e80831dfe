"""The search space of a tuning study: ``--param KEY=DIST`` over dotted scenario keys.

``controller.kp=loguniform(10,2000)``, ``uniform(a,b)``, ``int(a,b)`` (inclusive) and
``choice(v1,v2,...)`` (each value TOML). A trailing ``*`` on ``uniform``/``loguniform`` makes the
value a factor on the scenario's own value. A per-joint key takes one value for every joint
(``controller.gamma=...``: every joint gets it, or every joint's own value times the factor) or
one joint's (``controller.gamma.2=...``, the other joints keep the scenario's values).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...util.errors import InputError
from ...scenario.schema import parse_value
from ..sweep.design import _CALL, _numbers, _split_top, lookup

KINDS = ("uniform(a,b)", "loguniform(a,b)", "int(a,b)", "choice(v1,v2,...)")


@dataclass(frozen=True)
class Param:
    """One tuned value: ``key`` (its Optuna name too) drawn from ``kind`` over ``args``."""

    key: str
    kind: str
    args: tuple
    relative: bool = False

    @property
    def text(self) -> str:
        inner = ",".join(f"{a:g}" if isinstance(a, float) else repr(a) for a in self.args)
        return f"{self.kind}({inner}){'*' if self.relative else ''}"

    def distribution(self):
        """The Optuna distribution of this parameter."""
        from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution

        if self.kind == "int":
            return IntDistribution(int(self.args[0]), int(self.args[1]))
        if self.kind == "choice":
            return CategoricalDistribution(list(self.args))
        return FloatDistribution(self.args[0], self.args[1], log=self.kind == "loguniform")

    def grid(self, points: int) -> list:
        """Values of this parameter for a grid search: every choice or integer, else ``points``
        values spaced evenly (on a log scale for ``loguniform``)."""
        if self.kind == "choice":
            return list(self.args)
        if self.kind == "int":
            return list(range(int(self.args[0]), int(self.args[1]) + 1))
        space = np.geomspace if self.kind == "loguniform" else np.linspace
        return [float(v) for v in space(self.args[0], self.args[1], points)]


def at_edge(param: Param, value, share: float = 0.02) -> bool:
    """Whether ``value`` lies within ``share`` of the range's width (on a log scale for
    ``loguniform``) from either bound: the best may lie outside the range."""
    if param.kind == "choice":
        return False
    a, b = (float(x) for x in param.args)
    x = float(value)
    if param.kind == "loguniform":
        a, b, x = math.log(a), math.log(b), math.log(x)
    return min(x - a, b - x) <= share * (b - a)


def parse_param(item: str) -> Param:
    """``key=DIST`` of ``--param`` (see the module docstring)."""
    key, sep, text = item.partition("=")
    key = key.strip()
    m = _CALL.match(text) if sep and key else None
    if m is None or m.group(1) not in ("uniform", "loguniform", "int", "choice"):
        raise InputError("--param", f"expected key=DIST with DIST one of {', '.join(KINDS)} (a trailing '*' makes "
                                    f"uniform/loguniform a factor on the scenario's value), got {item!r}")
    where = f"--param {key}"
    kind, relative = m.group(1), bool(m.group(3))
    if relative and kind in ("int", "choice"):
        raise InputError(where, f"'*' (a factor on the scenario's value) applies to uniform and loguniform, not {kind}")
    if kind == "choice":
        values = [parse_value(v) for v in _split_top(m.group(2))]
        if not m.group(2).strip() or any(v == "" for v in values):
            raise InputError(where, f"choice(v1,v2,...) needs values, got ({m.group(2)})")
        if len({repr(v) for v in values}) != len(values):
            raise InputError(where, "choice(...) lists a value more than once")
        if any(not isinstance(v, (int, float, str, bool)) for v in values):
            raise InputError(where, "choice(...) takes numbers, booleans or strings; tune a list value one entry at a "
                                    f"time ({key}.1, {key}.2, ...)")
        return Param(key, kind, tuple(values))
    a, b = _numbers(m.group(2), 2, where, f"{kind}(a,b)")
    if not (math.isfinite(a) and math.isfinite(b)) or not a < b:
        raise InputError(where, f"{kind}(a,b) needs finite a < b (a non-empty range), got ({a:g},{b:g})")
    if kind == "loguniform" and a <= 0:
        raise InputError(where, f"loguniform(a,b) needs 0 < a, got {a:g}")
    if kind == "int":
        if a != int(a) or b != int(b):
            raise InputError(where, f"int(a,b) needs integer bounds, got ({a:g},{b:g})")
        return Param(key, kind, (int(a), int(b)))
    return Param(key, kind, (a, b), relative)


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def split_joint(key: str, resolved: dict, n: int) -> tuple[str, int | None]:
    """``("controller.gamma", 2)`` for an entry ``controller.gamma.2`` (1-based) of a per-joint
    value (a number for every joint, or a flat list of n numbers), else ``(key, None)`` (as the
    ``2`` of ``arm.links.2.mass``, which names a link)."""
    head, _, last = key.rpartition(".")
    if not (head and last.isdigit()):
        return key, None
    value = lookup(resolved, head)
    per_joint = _number(value) or (isinstance(value, list) and len(value) in (1, n) and all(map(_number, value)))
    return (head, int(last)) if per_joint and head.split(".")[0] != "arm" else (key, None)


def overrides(params: list[Param], values: dict[str, Any], resolved: dict, n: int) -> dict[str, Any]:
    """The scenario overrides of one trial: each parameter's value (a factor times the resolved
    value for a relative one), the entries of one per-joint key gathered into one list."""
    out: dict[str, Any] = {}
    for p in params:
        key, joint = split_joint(p.key, resolved, n)
        value = values[p.key]
        if joint is None:
            base = lookup(resolved, key)
            if p.relative:
                value = (np.asarray(base, dtype=float) * value).tolist()
            out[key] = value
            continue
        current = out.get(key, lookup(resolved, key))
        entries = np.broadcast_to(np.asarray(current, dtype=float), (n,)).astype(float).tolist()
        base = np.broadcast_to(np.asarray(lookup(resolved, key), dtype=float), (n,))
        entries[joint - 1] = float(base[joint - 1] * value) if p.relative else value
        out[key] = entries
    return out


def check(params: list[Param], resolved: dict, n: int) -> None:
    """Refuse what no trial could use: a key given twice, a joint index outside 1..n, a relative
    value of a key the scenario holds no number for."""
    keys = [p.key for p in params]
    dup = next((k for k in keys if keys.count(k) > 1), None)
    if dup is not None:
        raise InputError(f"--param {dup}", "is given twice; give each key once")
    if not params:
        raise InputError("--param", "nothing to tune; give --param key=DIST, e.g. --param "
                                    "\"controller.kp=loguniform(10,2000)\"")
    for p in params:
        key, joint = split_joint(p.key, resolved, n)
        if joint is not None and not 1 <= joint <= n:
            raise InputError(f"--param {p.key}", f"names joint {joint}; the arm has joints 1..{n}")
        if joint is not None and p.kind == "choice" and any(isinstance(v, (str, bool)) for v in p.args):
            raise InputError(f"--param {p.key}", "a joint's entry takes numbers")
        if joint is not None and any(q.key == key for q in params):
            raise InputError(f"--param {p.key}", f"and --param {key} both set joint {joint}; tune the key for every "
                                                 "joint or its joints one by one")
        if p.relative:
            base = lookup(resolved, key)
            numeric = _number(base) or (isinstance(base, list) and bool(base) and all(map(_number, base)))
            if not numeric:
                raise InputError(f"--param {p.key}", f"a factor ('*') needs a number in the scenario to scale, and "
                                                     f"{key} is {base!r}; give an absolute range instead")

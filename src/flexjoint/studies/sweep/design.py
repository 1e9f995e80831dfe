"""What a sweep runs: a full-factorial grid and seeded samples over dotted scenario keys.

``--grid drive.K=1e4,2e4,4e4`` (also ``linspace(a,b,n)`` and ``geomspace(a,b,n)``) and
``--sample drive.J=loguniform(1e-4,1e-3)`` (also ``uniform(a,b)`` and ``normal(mean,std)``; a
trailing ``*`` makes the draw a factor on the scenario's own value) with ``--samples N --seed S``.
Every grid point gets the same ``N`` draws (common random numbers), and sample ``i``'s draws
depend only on ``(S, i)``, so a longer sweep extends a shorter one instead of replacing it.
Each run's id is a hash of its resolved parameters: the same run always gets the same id.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...util.errors import InputError
from ...scenario.schema import parse_value

DISTRIBUTIONS = ("uniform(a,b)", "loguniform(a,b)", "normal(mean,std)")
_CALL = re.compile(r"^\s*([a-z]+)\s*\((.*)\)\s*(\*?)\s*$")


@dataclass(frozen=True)
class Sampler:
    """One ``--sample`` entry: ``key`` drawn from ``kind(a, b)``, as a factor if ``relative``."""

    key: str
    kind: str
    a: float
    b: float
    relative: bool

    def draw(self, rng: np.random.Generator, base: Any) -> Any:
        """A value for one run; a per-joint ``base`` gets one independent draw per joint."""
        shape = len(base) if isinstance(base, list) else None
        if self.kind == "uniform":
            x = rng.uniform(self.a, self.b, shape)
        elif self.kind == "loguniform":
            x = np.exp(rng.uniform(np.log(self.a), np.log(self.b), shape))
        else:
            x = rng.normal(self.a, self.b, shape)
        if self.relative:
            if base is None or isinstance(base, (str, bool)) or (shape and not all(
                    isinstance(v, (int, float)) for v in base)):
                raise InputError(f"--sample {self.key}", f"a relative draw ('*') needs a numeric value in the "
                                 f"scenario to scale, and {self.key} is {base!r}")
            x = x * np.asarray(base, dtype=float)
        return x.tolist() if shape else float(x)


@dataclass(frozen=True)
class Run:
    """One run of a sweep: its id, the overrides that make it, and where it comes from."""

    run_id: str
    overrides: dict
    sample: int
    seed: int


@dataclass(frozen=True)
class Design:
    """The runs of a sweep over a base scenario, in order."""

    keys: tuple[str, ...]
    runs: tuple[Run, ...]
    grid: dict = field(default_factory=dict)
    samplers: tuple[Sampler, ...] = ()
    samples: int = 0
    seed: int = 0

    def record(self) -> dict:
        """What ``sweep.json`` stores about the design."""
        return {"keys": list(self.keys), "grid": self.grid, "samples": self.samples, "seed": self.seed,
                "sample": {s.key: f"{s.kind}({s.a:g},{s.b:g}){'*' if s.relative else ''}" for s in self.samplers},
                "runs": len(self.runs)}


def _split_top(text: str) -> list[str]:
    """Split at commas outside brackets and quotes."""
    out, depth, quote, cur = [], 0, None, ""
    for ch in text:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{(":
            depth += 1
        elif ch in "]})":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append(cur.strip())
            cur = ""
            continue
        cur += ch
    out.append(cur.strip())
    return out


def _numbers(args: str, count: int, field_name: str, form: str) -> list[float]:
    parts = _split_top(args)
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != count:
        raise InputError(field_name, f"expected {form} with {count} numbers, got ({args})")
    return values


#: Most runs one sweep design may hold (its table would be about 10 GB).
MAX_RUNS = 10**7


def parse_grid(item: str) -> tuple[str, list]:
    """``key=v1,v2,...`` (each value TOML), ``key=linspace(a,b,n)`` or ``key=geomspace(a,b,n)``."""
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key or not text.strip():
        raise InputError("--grid", f"expected key=v1,v2,... (e.g. drive.K=1e4,2e4), got {item!r}")
    where = f"--grid {key}"
    m = _CALL.match(text)
    if m and m.group(1) in ("linspace", "geomspace") and not m.group(3):
        a, b, n = _numbers(m.group(2), 3, where, f"{m.group(1)}(a,b,n)")
        if not math.isfinite(a) or not math.isfinite(b):
            raise InputError(where, f"{m.group(1)}(a,b,n) needs finite a and b, got {a:g} and {b:g}")
        if n != int(n) or n < 1:
            raise InputError(where, f"n must be a positive integer, got {n:g}")
        if n > MAX_RUNS:
            raise InputError(where, f"n = {n:.3g} values is above the limit of {MAX_RUNS:.0e} runs of a sweep")
        if m.group(1) == "geomspace" and (a <= 0 or b <= 0):
            raise InputError(where, "geomspace(a,b,n) needs a > 0 and b > 0")
        space = np.linspace if m.group(1) == "linspace" else np.geomspace
        values = [float(v) for v in space(a, b, int(n))]
    else:
        values = [parse_value(v) for v in _split_top(text)]
        if any(v == "" for v in values):
            raise InputError(where, f"has an empty value in {text!r}")
    canon = [json.dumps(v, sort_keys=True) for v in values]
    dup = next((v for v in canon if canon.count(v) > 1), None)
    if dup is not None:
        raise InputError(where, f"lists the value {dup} more than once; give each value once")
    return key, values


def parse_sample(item: str) -> Sampler:
    """``key=uniform(a,b)``, ``key=loguniform(a,b)``, ``key=normal(mean,std)``; ``*`` at the end
    makes it a factor on the scenario's value."""
    key, sep, text = item.partition("=")
    key = key.strip()
    m = _CALL.match(text) if sep and key else None
    if m is None or m.group(1) not in ("uniform", "loguniform", "normal"):
        raise InputError("--sample", f"expected key=DIST with DIST one of {', '.join(DISTRIBUTIONS)} "
                         f"(add '*' for a factor on the scenario's value), got {item!r}")
    where = f"--sample {key}"
    kind = m.group(1)
    a, b = _numbers(m.group(2), 2, where, f"{kind}(a,b)")
    if kind == "uniform" and not a < b:
        raise InputError(where, f"uniform(a,b) needs a < b, got ({a:g},{b:g})")
    if kind == "loguniform" and not 0 < a < b:
        raise InputError(where, f"loguniform(a,b) needs 0 < a < b, got ({a:g},{b:g})")
    if kind == "normal" and not b > 0:
        raise InputError(where, f"normal(mean,std) needs std > 0, got {b:g}")
    return Sampler(key, kind, a, b, bool(m.group(3)))


def lookup(resolved: dict, key: str) -> Any:
    """The value at a dotted key of a resolved scenario dictionary (None if it has none)."""
    node: Any = resolved
    for part in key.split("."):
        if isinstance(node, list) and part.isdigit() and 1 <= int(part) <= len(node):
            node = node[int(part) - 1]
        elif isinstance(node, dict) and part in node:
            node = node[part]
        else:
            return None
    return node


def _canonical(value: Any) -> Any:
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, dict):
        return {k: _canonical(v) for k, v in value.items()}
    return [_canonical(v) for v in value]


def run_id(resolved: dict, overrides: dict) -> str:
    """16 hex digits of the SHA-256 of the resolved parameters with ``overrides`` applied.

    The scenario's name, description and provenance are not parameters and do not count.
    """
    from ...scenario.schema import _apply

    data = {k: v for k, v in copy.deepcopy(resolved).items() if k not in ("name", "description", "provenance")}
    for key, value in overrides.items():
        _apply(data, key, value)
    text = json.dumps(_canonical(data), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def expand(resolved: dict, samplers: list[Sampler]) -> list[Sampler]:
    """Samplers with a ``*`` path part (``arm.links.*.mass``) become one sampler per matching
    entry of the resolved scenario (``arm.links.1.mass``, ``arm.links.2.mass``, ...), each drawn
    independently."""
    out = []
    for s in samplers:
        if "*" not in s.key.split("."):
            out.append(s)
            continue
        keys = _matches(resolved, s.key.split("."), [])
        if not keys:
            raise InputError(f"--sample {s.key}", "matches no value of the scenario (a '*' stands for one list index "
                                                  "or table key, e.g. arm.links.*.mass)")
        out += [Sampler(k, s.kind, s.a, s.b, s.relative) for k in keys]
    return out


def _matches(node: Any, parts: list[str], prefix: list[str]) -> list[str]:
    if not parts:
        return [".".join(prefix)] if node is not None else []
    head, rest = parts[0], parts[1:]
    if head == "*":
        items = ([(str(i + 1), v) for i, v in enumerate(node)] if isinstance(node, list)
                 else list(node.items()) if isinstance(node, dict) else [])
        return [k for name, v in items for k in _matches(v, rest, prefix + [name])]
    child = lookup(node, head) if isinstance(node, (dict, list)) else None
    return _matches(child, rest, prefix + [head]) if child is not None else []


def make_draws(resolved: dict, samplers: list[Sampler], samples: int, seed: int) -> list[dict]:
    """``samples`` seeded draws of the (expanded) ``samplers``: draw ``i`` depends only on
    ``(seed, i)``, relative draws scale the values of ``resolved``."""
    draws = []
    for i in range(samples):
        rng = np.random.default_rng([seed, i])
        draws.append({s.key: s.draw(rng, lookup(resolved, s.key)) for s in samplers})
    return draws


def make_design(resolved: dict, grid: list[tuple[str, list]], samplers: list[Sampler], samples: int,
                seed: int) -> Design:
    """Every run: the grid's full factorial, each point with ``samples`` seeded draws.

    ``resolved`` is the base scenario's ``model_dump()``; relative draws scale its values, and a
    ``*`` in a sampled key draws one factor per matched value (:func:`expand`).
    """
    samplers = expand(resolved, samplers)
    keys = [k for k, _ in grid] + [s.key for s in samplers]
    inert = next((k for k in keys if k.split(".")[0] in ("name", "description", "provenance")), None)
    if inert is not None:
        raise InputError(inert, "does not change a run (it is a label), so varying it would repeat the same run; "
                                "vary a parameter instead")
    dup = next((k for k in keys if keys.count(k) > 1), None)
    if dup is not None:
        raise InputError(dup, "is varied twice; give each key in one --grid or --sample only")
    if samplers and samples < 1:
        raise InputError("--samples", "--sample needs --samples N (N >= 1) draws")
    if samples and not samplers:
        raise InputError("--samples", "is set but nothing is sampled; add --sample key=DIST")
    if not keys:
        raise InputError("--grid", "nothing to sweep; give --grid key=v1,v2,... and/or --sample key=DIST")
    total = math.prod(len(values) for _, values in grid) * max(samples, 1)
    if total > MAX_RUNS:
        raise InputError("--grid" if grid else "--samples", f"the design has {total:.3g} runs, above the limit of "
                                                            f"{MAX_RUNS:.0e} for one sweep; split it into several")
    draws = make_draws(resolved, samplers, samples if samplers else 1, seed)
    runs, seen = [], set()
    for point in itertools.product(*[values for _, values in grid]):
        fixed = dict(zip([k for k, _ in grid], point))
        for i, drawn in enumerate(draws):
            overrides = {**fixed, **drawn}
            rid = run_id(resolved, overrides)
            if rid in seen:  # e.g. a grid value equal to another written differently (1e4 and 10000)
                raise InputError(",".join(keys), f"two runs of the design resolve to the same parameters "
                                 f"({overrides}); give each grid value once")
            seen.add(rid)
            runs.append(Run(rid, overrides, i if samplers else 0, seed))
    return Design(tuple(keys), tuple(runs), {k: v for k, v in grid}, tuple(samplers), samples, seed)

"""The closed-form dynamics of :mod:`flexjoint.model.closed_form` as straight-line statements.

:func:`dynamics` prints D and h of an arm pattern at given joint angles and rates as lines
``name = expression`` (calls of ``math.cos`` and ``math.sin`` on lines of their own, as
:mod:`.lanes` expects), reading the closed form's coefficients from ``pf``;
:func:`coefficients` prints the lines that compute those coefficients once per parameter set.
:class:`flexjoint.engine.specialised.context.ClosedFormDynamics` serves them to the traced laws through
:func:`text`, which keeps both on disk: sympy takes about a second for the paper's arm (more under
load), and a new law on a known arm should not pay it again.
"""

from __future__ import annotations

import functools
import json
import re
from dataclasses import dataclass
from pathlib import Path


def _printer():
    from sympy.printing.pycode import PythonCodePrinter

    class Printer(PythonCodePrinter):
        def _print_Pow(self, expr, rational=False):  # small integer powers as products
            if expr.exp.is_Integer and 2 <= int(expr.exp) <= 4:
                return "(" + " * ".join([self.parenthesize(expr.base, 100)] * int(expr.exp)) + ")"
            return super()._print_Pow(expr, rational)

    return Printer({"standard": "python3"})


def dynamics(cf, prefix: str, q: list[str], dq: list[str] | None, k0: int, offsets: list, want_d: bool):
    """Lines computing ``{prefix}D{r}{c}`` (r <= c) and ``{prefix}h{i}`` of closed form ``cf``
    (:class:`flexjoint.model.closed_form.ClosedForm`) at joint angles ``q`` and rates ``dq`` (None:
    zero), its coefficients at pf[k0 + j]; and the set of D names that are structurally zero
    (not assigned: the code that reads D leaves them out)."""
    import sympy as sp

    n = cf.n
    count = n * (n + 1) // 2
    names = [f"{prefix}D{r}{c}" for r in range(n) for c in range(r, n)] + [f"{prefix}h{i}" for i in range(n)]
    exprs = list(cf.outputs)
    if not want_d:
        names, exprs = names[count:], exprs[count:]
    subs = {sp.Symbol(f"c{i}"): sp.Symbol(f"{prefix}c{i}") for i in range(n)}
    subs.update({sp.Symbol(f"s{i}"): sp.Symbol(f"{prefix}s{i}") for i in range(n)})
    for i in range(n):
        subs[sp.Symbol(f"dq{i}")] = sp.Symbol(dq[i]) if dq is not None else sp.Integer(0)
    subs.update({sp.Symbol(f"K{j}"): sp.Symbol(f"{prefix}K{j}") for j in range(len(cf.coefficients))})
    exprs = [e.xreplace(subs) for e in exprs]
    used = set().union(*(e.free_symbols for e in exprs))
    lines = []
    calls = []
    for i in range(n):
        if sp.Symbol(f"{prefix}c{i}") in used or sp.Symbol(f"{prefix}s{i}") in used:
            lines.append(f"{prefix}a{i} = {q[i]}" if offsets[i] is None else f"{prefix}a{i} = {q[i]} + {offsets[i]}")
            calls += [f"{prefix}c{i} = math.cos({prefix}a{i})", f"{prefix}s{i} = math.sin({prefix}a{i})"]
    lines += calls
    lines += [f"{prefix}K{j} = pf[{k0 + j}]" for j in range(len(cf.coefficients)) if sp.Symbol(f"{prefix}K{j}") in used]
    replacements, reduced = sp.cse(exprs, symbols=sp.numbered_symbols(f"{prefix}x"), optimizations="basic")
    pr = _printer()
    lines += [f"{s} = {pr.doprint(e)}" for s, e in replacements]
    lines += [f"{nm} = {pr.doprint(e) if e != 0 else '0.0'}" for nm, e in zip(names, reduced)
              if e != 0 or nm.startswith(f"{prefix}h")]
    return lines, {nm for nm, e in zip(names, reduced) if e == 0}


def coefficients(cf, a: int, k0: int) -> list[str]:
    """Lines setting pf[k0 + j] = K_j from the packed arm at pf[a:] (once per parameter set)."""
    import sympy as sp

    used = sorted(set().union(*(e.free_symbols for e in cf.coefficients)), key=lambda s: int(s.name[1:]))
    lines = [f"{s.name} = pf[{a + int(s.name[1:])}]" for s in used]
    replacements, reduced = sp.cse(list(cf.coefficients), symbols=sp.numbered_symbols("y"), optimizations="basic")
    pr = _printer()
    lines += [f"{s} = {pr.doprint(e)}" for s, e in replacements]
    return lines + [f"pf[{k0 + j}] = {pr.doprint(e)}" for j, e in enumerate(reduced)]


# placeholders of the stored text: the prefix, q_i, q'_i and offset_i names, and two slot bases
_PREFIX, _Q, _DQ, _OFF = "ZZP", "ZZQ{}_", "ZZD{}_", "ZZO{}_"
_K0, _ARM = 10 ** 7, 2 * 10 ** 7
_SLOT = re.compile(r"\bpf\[(\d+)\]")
_NAMES = re.compile(r"\bZZ([QDO])(\d+)_")


@dataclass(frozen=True)
class Text:
    """The printed closed form of one arm pattern, with placeholders (see :func:`text`)."""

    n: int
    count: int  # coefficient slots
    coefficient_lines: tuple
    dynamics_lines: dict  # "dq" or "static" -> (lines, zero D names)

    def coefficients(self, a: int, k0: int) -> list[str]:
        """:func:`coefficients` for the arm at pf[a:], slots from k0."""
        return [_SLOT.sub(lambda m: f"pf[{_slot(int(m.group(1)), a, k0)}]", line) for line in self.coefficient_lines]

    def dynamics(self, prefix: str, q: list[str], dq: list[str] | None, k0: int, offsets: list) -> tuple[list, set]:
        """:func:`dynamics` with D wanted."""
        lines, zeros = self.dynamics_lines["static" if dq is None else "dq"]
        names = {"Q": q, "D": dq, "O": offsets}

        def fill(line: str) -> str:
            line = _SLOT.sub(lambda m: f"pf[{_slot(int(m.group(1)), 0, k0)}]", line)
            return _NAMES.sub(lambda m: names[m.group(1)][int(m.group(2))], line).replace(_PREFIX, prefix)

        return [fill(line) for line in lines], {z.replace(_PREFIX, prefix) for z in zeros}


def _slot(k: int, a: int, k0: int) -> int:
    return a + k - _ARM if k >= _ARM else (k0 + k - _K0 if k >= _K0 else k)


@functools.lru_cache(maxsize=None)
def _generator() -> str:
    from importlib.metadata import version  # not sympy itself: importing it takes about a second

    from .store import digest

    here = Path(__file__)
    return digest(version("sympy"), here.read_bytes(), (here.parents[2] / "model" / "closed_form.py").read_bytes())


@functools.lru_cache(maxsize=32)
def text(key: tuple, n: int) -> Text:
    """The closed form of arm pattern ``key`` printed once, with placeholders for the names a
    dynamics call uses; kept in the cache folder (``closed-form-<hash>.json``, named by the
    pattern, sympy's version and the sources of this module and :mod:`flexjoint.model.closed_form`)."""
    from .store import building, cache_dir, digest

    path = cache_dir() / f"closed-form-{digest(_generator(), repr((key, n)))[:24]}.json"
    loaded = _load(path, n)
    if loaded is not None:
        return loaded
    try:
        with building(path) as missing:
            loaded = None if missing else _load(path, n)
            if loaded is None:
                loaded = _make(key, n)
                _save(path, loaded)
    except OSError:  # an unwritable cache: print it for this process only
        loaded = _make(key, n)
    return loaded


def _make(key: tuple, n: int) -> Text:
    from ...model.closed_form import closed_form
    from .store import notice

    notice(f"deriving the closed-form dynamics of a {n}-joint arm (sympy, about a second; "
           "first use of this arm's pattern only)")
    cf = closed_form(key, n)
    offsets = [None if key[16 * n + i] == 0 else _OFF.format(i) for i in range(n)]
    q = [_Q.format(i) for i in range(n)]
    out = {}
    for kind, dq in (("dq", [_DQ.format(i) for i in range(n)]), ("static", None)):
        lines, zeros = dynamics(cf, _PREFIX, q, dq, _K0, offsets, True)
        out[kind] = (tuple(lines), frozenset(zeros))
    return Text(n, len(cf.coefficients), tuple(coefficients(cf, _ARM, _K0)), out)


def _load(path: Path, n: int) -> Text | None:
    try:
        data = json.loads(path.read_text())
        return Text(n, data["count"], tuple(data["coefficients"]),
                    {k: (tuple(v["lines"]), frozenset(v["zeros"])) for k, v in data["dynamics"].items()})
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _save(path: Path, t: Text) -> None:
    from ...util.atomic import write_text_atomic

    data = {"count": t.count, "coefficients": list(t.coefficient_lines),
            "dynamics": {k: {"lines": list(v[0]), "zeros": sorted(v[1])} for k, v in t.dynamics_lines.items()}}
    write_text_atomic(path, json.dumps(data))


__all__ = ["Text", "coefficients", "dynamics", "text"]

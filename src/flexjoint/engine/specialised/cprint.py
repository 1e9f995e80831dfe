"""A C99 printer of the tracer's statements.

:mod:`flexjoint.engine.specialised.trace` records a law as straight-line statements in a small subset of
Python: ``name = expression`` (a name assigned again is reassigned), stores ``base[k] = x``,
and, from dynamics providers, calls with several results ``a, b = f(x, [y, z])``. The numba
modules execute those lines as Python; this module prints the same lines as C, statement by
statement and operation by operation, so the C code computes what the compiled loop computes,
in the same order. It knows nothing of robots: the caller says what each array name means in C
(``subscripts``), which external functions exist (``calls``) and which values are wanted
(:func:`live`).

Every value is a ``double``; comparisons give 1.0 or 0.0 as in the generated Python, and
integer literals print as doubles (``1/2`` is 0.5 in both).
"""

from __future__ import annotations

import ast
import math
from dataclasses import dataclass, field
from typing import Callable

__all__ = ["PrintError", "CPrinter", "Statement", "parse", "live", "c_literal"]


class PrintError(ValueError):
    """A statement outside the printable subset (the text says which and why)."""


#: math functions of the statements -> their <math.h> names
MATH = {"cos": "cos", "sin": "sin", "tan": "tan", "exp": "exp", "log": "log", "tanh": "tanh", "atan": "atan",
        "asin": "asin", "acos": "acos", "sinh": "sinh", "cosh": "cosh", "atan2": "atan2", "pow": "pow",
        "sqrt": "sqrt", "floor": "floor", "fabs": "fabs"}
_BINARY = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}
#: Python comparison nodes and their C operators.
_COMPARE = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}


def c_literal(x: float) -> str:
    """A double literal that reads back to ``x`` exactly (repr's shortest digits)."""
    x = float(x)
    if math.isnan(x):
        return "NAN"
    if math.isinf(x):
        return "INFINITY" if x > 0 else "(-INFINITY)"
    text = repr(x)
    if "e" not in text and "." not in text:
        text += ".0"
    return f"({text})" if text.startswith("-") else text


@dataclass
class Statement:
    """One parsed line: what it defines (names, or store keys such as ``ds[3]``) and reads."""

    text: str
    node: ast.stmt
    defs: tuple[str, ...]
    reads: frozenset[str] = field(default_factory=frozenset)


def _key(node: ast.Subscript) -> str | None:
    """``base[3]`` for a constant index (a store or load tracked by :func:`live`), else None."""
    if not isinstance(node.value, ast.Name):
        return None
    index = node.slice.lower if isinstance(node.slice, ast.Slice) else node.slice  # a slice: where it starts
    if isinstance(index, ast.Constant) and isinstance(index.value, int):
        return f"{node.value.id}[{index.value}]"
    return None


def _reads(node: ast.AST) -> set[str]:
    out: set[str] = set()
    for sub in ast.walk(node):
        if isinstance(sub, ast.Name) and isinstance(sub.ctx, ast.Load):
            out.add(sub.id)
        elif isinstance(sub, ast.Subscript):
            key = _key(sub)
            if key is not None:
                out.add(key)
    return out


def parse(line: str) -> Statement:
    """A statement line as :class:`Statement`."""
    try:
        tree = ast.parse(line.strip())
    except SyntaxError as exc:
        raise PrintError(f"not a statement: {line!r} ({exc.msg})") from None
    if len(tree.body) != 1:
        raise PrintError(f"one statement per line expected: {line!r}")
    node = tree.body[0]
    if isinstance(node, ast.AugAssign):
        node = ast.Assign(targets=[node.target], value=ast.BinOp(
            left=ast.Name(id=node.target.id, ctx=ast.Load()) if isinstance(node.target, ast.Name)
            else ast.Subscript(value=node.target.value, slice=node.target.slice, ctx=ast.Load()),
            op=node.op, right=node.value))
    if not isinstance(node, ast.Assign) or len(node.targets) != 1:
        raise PrintError(f"only assignments can be printed: {line!r}")
    target = node.targets[0]
    if isinstance(target, ast.Name):
        defs = (target.id,)
    elif isinstance(target, ast.Subscript):
        key = None if isinstance(target.slice, ast.Slice) else _key(target)
        if key is None:
            raise PrintError(f"a store needs a constant index: {line!r}")
        defs = (key,)
    elif isinstance(target, ast.Tuple) and all(isinstance(e, ast.Name) for e in target.elts):
        if not isinstance(node.value, ast.Call):
            raise PrintError(f"several targets need a call: {line!r}")
        defs = tuple(e.id for e in target.elts)
    else:
        raise PrintError(f"cannot assign to {ast.unparse(target)}: {line!r}")
    reads = _reads(node.value)
    return Statement(line, node, defs, frozenset(reads))


def live(statements: list[Statement], wanted: Callable[[str], bool]) -> list[Statement]:
    """The statements needed for the definitions ``wanted`` selects (a name or store key), in
    order: backward liveness, so a value nothing wanted reads is not computed (and a C compiler
    sees no unused variable)."""
    needed: set[str] = set()
    keep = []
    for st in reversed(statements):
        if any(d in needed or wanted(d) for d in st.defs):
            keep.append(st)
            needed.difference_update(st.defs)
            needed.update(st.reads)
    keep.reverse()
    return keep


class CPrinter:
    """Prints statements as C.

    Parameters
    ----------
    subscripts : dict
        Array name of the statements -> ``f(index) -> str``, the C expression (an lvalue for a
        store) of element ``index`` (an int, or a tuple for ``noise[row, 3]``); ``index`` is the
        printed C text where it is not a constant.
    calls : dict, optional
        Function name -> C name, for the calls with several results (``a, b = f(...)``, printed
        ``f(args..., &a, &b)``) and other external functions.
    names : dict, optional
        Names of the statements -> C expressions (``t`` -> ``time``).
    """

    def __init__(self, subscripts: dict[str, Callable], calls: dict[str, str] | None = None,
                 names: dict[str, str] | None = None):
        self.subscripts = subscripts
        self.calls = calls or {}
        self.names = names or {}

    # expressions ------------------------------------------------------------------------------
    def expr(self, node: ast.AST) -> str:
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool):
                return "1.0" if node.value else "0.0"
            if isinstance(node.value, (int, float)):
                return c_literal(node.value)
            raise PrintError(f"constant {node.value!r} cannot be printed")
        if isinstance(node, ast.Name):
            if node.id in self.names:
                return self.names[node.id]
            if node.id in ("True", "False"):
                return "1.0" if node.id == "True" else "0.0"
            return node.id
        if isinstance(node, ast.Attribute):
            if isinstance(node.value, ast.Name) and node.value.id == "math":
                constants = {"inf": "INFINITY", "nan": "NAN", "pi": c_literal(math.pi), "e": c_literal(math.e)}
                if node.attr in constants:
                    return constants[node.attr]
            raise PrintError(f"{ast.unparse(node)} cannot be printed")
        if isinstance(node, ast.Subscript):
            return self.subscript(node)
        if isinstance(node, ast.BinOp):
            a, b = self.expr(node.left), self.expr(node.right)
            if isinstance(node.op, ast.Pow):
                return f"pow({a}, {b})"
            op = _BINARY.get(type(node.op))
            if op is None:
                raise PrintError(f"operator {type(node.op).__name__} in {ast.unparse(node)} cannot be printed")
            return f"({a} {op} {b})"
        if isinstance(node, ast.UnaryOp):
            a = self.expr(node.operand)
            if isinstance(node.op, ast.USub):
                return f"(-{a})"
            if isinstance(node.op, ast.UAdd):
                return a
            if isinstance(node.op, ast.Not):
                return f"(!{a})"
            raise PrintError(f"{ast.unparse(node)} cannot be printed")
        if isinstance(node, ast.Compare):
            parts = self.comparisons(node)
            return parts[0] if len(parts) == 1 else "(" + " && ".join(parts) + ")"
        if isinstance(node, ast.BoolOp):
            op = " && " if isinstance(node.op, ast.And) else " || "
            return "(" + op.join(self.expr(v) for v in node.values) + ")"
        if isinstance(node, ast.IfExp):
            return f"({self.expr(node.test)} ? {self.expr(node.body)} : {self.expr(node.orelse)})"
        if isinstance(node, ast.Call):
            return self.call(node)
        raise PrintError(f"{ast.unparse(node)} cannot be printed")

    def subscript(self, node: ast.Subscript) -> str:
        if not isinstance(node.value, ast.Name) or node.value.id not in self.subscripts:
            raise PrintError(f"array {ast.unparse(node.value)} has no C form here ({ast.unparse(node)})")
        index = node.slice
        if isinstance(index, ast.Tuple):
            key = tuple(e.value if isinstance(e, ast.Constant) else self.expr(e) for e in index.elts)
        elif isinstance(index, ast.Constant):
            key = index.value
        else:
            key = index  # the hook prints a computed index itself (it knows its type)
        return self.subscripts[node.value.id](key)

    def comparisons(self, node: ast.Compare) -> list[str]:
        """Each link of a (chained) comparison as a parenthesised C comparison."""
        parts, left = [], node.left
        for op, right in zip(node.ops, node.comparators):
            sym = _COMPARE.get(type(op))
            if sym is None:
                raise PrintError(f"comparison {ast.unparse(node)} cannot be printed")
            parts.append(f"({self.expr(left)} {sym} {self.expr(right)})")
            left = right
        return parts

    def call(self, node: ast.Call) -> str:
        fn = node.func
        args = node.args
        if isinstance(fn, ast.Attribute) and isinstance(fn.value, ast.Name) and fn.value.id == "math":
            if fn.attr not in MATH:
                raise PrintError(f"math.{fn.attr} has no C form")
            return f"{MATH[fn.attr]}({', '.join(self.expr(a) for a in args)})"
        if isinstance(fn, ast.Name):
            if fn.id == "fma" and len(args) == 3:  # flexjoint.util.fma: rounded once, as C99's
                return f"fma({', '.join(self.expr(a) for a in args)})"
            if fn.id == "abs" and len(args) == 1:
                return f"fabs({self.expr(args[0])})"
            if fn.id in ("min", "max") and len(args) == 2:
                a, b = self.expr(args[0]), self.expr(args[1])  # Python's: the first unless the second is beyond
                return f"(({b}) {'<' if fn.id == 'min' else '>'} ({a}) ? ({b}) : ({a}))"
            if fn.id in self.calls:
                return f"{self.calls[fn.id]}({', '.join(self.argument(a) for a in args)})"
        raise PrintError(f"call {ast.unparse(node)} has no C form")

    def argument(self, node: ast.AST) -> str:
        """A call argument: a slice ``a[k:]`` is a pointer to element k, a list a C99 compound
        literal array."""
        if isinstance(node, ast.Subscript) and isinstance(node.slice, ast.Slice):
            start = node.slice.lower
            inner = ast.Subscript(value=node.value, slice=start if start is not None else ast.Constant(0),
                                  ctx=ast.Load())
            return f"&({self.subscript(inner)})"
        if isinstance(node, ast.List):
            return "(const double[]){" + ", ".join(self.expr(e) for e in node.elts) + "}"
        return self.expr(node)

    # statements -------------------------------------------------------------------------------
    def statements(self, statements: list[Statement], declared: set[str] | None = None) -> list[str]:
        """C lines of ``statements``; a name is declared ``double`` where first assigned
        (``declared`` holds names that exist already, and is updated)."""
        declared = set() if declared is None else declared
        out = []
        for st in statements:
            target = st.node.targets[0]
            if isinstance(target, ast.Tuple):
                names = [e.id for e in target.elts]
                fresh = [nm for nm in names if nm not in declared]
                if fresh:
                    out.append("double " + ", ".join(fresh) + ";")
                    declared.update(fresh)
                call = st.node.value
                if not isinstance(call.func, ast.Name) or call.func.id not in self.calls:
                    raise PrintError(f"call {ast.unparse(call.func)} has no C form ({st.text})")
                args = [self.argument(a) for a in call.args] + [f"&{nm}" for nm in names]
                out.append(f"{self.calls[call.func.id]}({', '.join(args)});")
                continue
            value = self.expr(st.node.value)
            if isinstance(target, ast.Name):
                name = self.names.get(target.id, target.id)
                if target.id in declared or target.id in self.names:
                    out.append(f"{name} = {value};")
                else:
                    declared.add(target.id)
                    out.append(f"double {name} = {value};")
            else:
                out.append(f"{self.subscript(target)} = {value};")
        return out

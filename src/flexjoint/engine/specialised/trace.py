"""Tracing: a law written with NumPy becomes straight-line statements.

A law (a controller part, the plant, a reference kind, a disturbance kind, saturation) is an
ordinary Python function on arrays. :mod:`flexjoint.engine.specialised` calls it once per structure
with *traced* arrays (:class:`Traced`, object arrays of :class:`Sym`) instead of numbers: every
arithmetic operation appends one statement ``vK = <expression>`` to the active :class:`Tracer`
and returns a new traced value. Python control flow runs at trace time, so loops over joints
unroll; a branch on a traced value cannot, and is an error naming the line (use ``np.where``).

Values that depend on parameters only (``1 / J``, ``-tau_max``, a reference's ``1 / T**2``)
are *hoisted*: they are computed once per parameter set into extra slots of the parameter
array, and a division by one becomes a multiplication by its reciprocal. Literal zeros fold
away (``0.0 * x`` is ``0.0``), which is how structural zeros of the closed-form dynamics drop
out of every law that uses them.

The same law also runs on NumPy arrays as it stands (the Python loop of
:func:`flexjoint.engine.simulate.simulate_closed_loop` for a user's law, and its tests).

The statement format is what :mod:`.lanes` expects: ``name = expr`` with ``name`` a fresh
identifier, calls of ``math.cos``, ``math.sin``, ``math.exp`` and the other transcendental
functions on a line of their own with a plain name as argument.
"""

from __future__ import annotations

import math
import numbers
import re
import traceback
from contextlib import contextmanager

import numpy as np

from ...util.fma import FUSED, exact_fma

__all__ = ["Sym", "Traced", "TraceError", "Tracer", "atom", "literal", "traced_array", "tracing"]

#: Functions emitted as a call on a line of their own (they do not vectorise in the lanes).
CALLS = {"cos", "sin", "tan", "exp", "log", "tanh", "atan", "asin", "acos", "sinh", "cosh", "atan2", "pow"}


class TraceError(Exception):
    """A construct a compiled law cannot contain; ``where`` is ``file:line`` once located."""

    def __init__(self, problem: str, where: str = "", construct: str = ""):
        self.problem, self.where, self.construct = problem, where, construct
        text = problem if not where else f"{where}: {'`' + construct + '`: ' if construct else ''}{problem}"
        super().__init__(text)


_ACTIVE: list["Tracer"] = []


def _tracer() -> "Tracer":
    if not _ACTIVE:
        raise TraceError("a traced value was used outside of tracing")
    return _ACTIVE[-1]


def literal(x) -> str:
    """Python source of a number."""
    x = float(x)
    if math.isnan(x):
        return "math.nan"
    if math.isinf(x):
        return "math.inf" if x > 0 else "(-math.inf)"
    text = repr(x)
    return f"({text})" if text.startswith("-") else text


def _is_num(x) -> bool:
    return isinstance(x, (numbers.Number, np.number, np.bool_)) and not isinstance(x, Sym)


def atom(x) -> str:
    """Source of a scalar operand: a Sym's name or a literal."""
    return x.name if isinstance(x, Sym) else literal(x)


class Sym:
    """One traced scalar: a name in the generated code (``v12``, ``pf[30]``, ``t``).

    ``param`` marks values that depend on parameters only (hoisted once per parameter set),
    ``boolean`` the results of comparisons.
    """

    __slots__ = ("name", "param", "boolean")
    __array_priority__ = 1000

    def __init__(self, name: str, param: bool = False, boolean: bool = False):
        self.name, self.param, self.boolean = name, param, boolean

    def __repr__(self) -> str:
        return f"Sym({self.name})"

    # arithmetic (an array operand answers for itself: elementwise) ---------------------------
    def _op(fn, swap=False):
        def method(self, o):
            if isinstance(o, np.ndarray):
                return NotImplemented
            return fn(o, self) if swap else fn(self, o)
        return method

    __add__, __radd__ = _op(lambda a, b: add(a, b)), _op(lambda a, b: add(a, b), True)
    __sub__, __rsub__ = _op(lambda a, b: sub(a, b)), _op(lambda a, b: sub(a, b), True)
    __mul__, __rmul__ = _op(lambda a, b: mul(a, b)), _op(lambda a, b: mul(a, b), True)
    __truediv__, __rtruediv__ = _op(lambda a, b: div(a, b)), _op(lambda a, b: div(a, b), True)
    __pow__, __rpow__ = _op(lambda a, b: power(a, b)), _op(lambda a, b: power(a, b), True)
    __lt__ = _op(lambda a, b: compare("<", a, b))
    __le__ = _op(lambda a, b: compare("<=", a, b))
    __gt__ = _op(lambda a, b: compare(">", a, b))
    __ge__ = _op(lambda a, b: compare(">=", a, b))
    __and__, __rand__ = _op(lambda a, b: logical("and", a, b)), _op(lambda a, b: logical("and", a, b), True)
    __or__, __ror__ = _op(lambda a, b: logical("or", a, b)), _op(lambda a, b: logical("or", a, b), True)
    __eq__ = _op(lambda a, b: compare("==", a, b))
    __ne__ = _op(lambda a, b: compare("!=", a, b))
    del _op

    def __neg__(self):
        return neg(self)

    def __pos__(self):
        return self

    def __abs__(self):
        return absolute(self)

    def __invert__(self):
        return logical_not(self)

    __hash__ = object.__hash__

    # what cannot be traced ----------------------------------------------------------------
    def __bool__(self):
        raise TraceError("an `if`, `while`, `and`/`or` or chained comparison on a traced value "
                         "cannot be compiled; select with np.where(condition, a, b)")

    def __float__(self):
        raise TraceError("a traced value cannot become a Python float (math.* functions, float(), "
                         "or storing it in an array of numbers); use the NumPy function (np.sqrt, np.sin, "
                         "...) and make arrays with np.zeros_like(y.q)")

    __int__ = __index__ = __float__

    # NumPy dispatch (np.sin(sym), np.where(c, a, b), ...) ---------------------------------
    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        return _ufunc(ufunc, method, inputs, kwargs)

    def __array_function__(self, func, types, args, kwargs):
        return _function(func, args, kwargs)


def _emit(expr: str, param: bool, boolean: bool = False) -> Sym:
    return _tracer().emit(expr, param, boolean)


def _param(*xs) -> bool:
    return all(_is_num(x) or x.param for x in xs)


def _negated(text: str) -> str:
    return text[2:-1] if text.startswith("(-") and text.endswith(")") else f"(-{text})"


def _product(x) -> tuple[str, str] | None:
    """The operands of ``x`` if it is a product that a sum may fuse (see :func:`add`)."""
    if not isinstance(x, Sym):
        return None
    return _tracer().product(x)


def add(a, b):
    """``a + b``; where the tracer fuses (:data:`flexjoint.util.fma.FUSED`) and ``a`` (else ``b``)
    is a product ``x * y`` of the law's own statements, ``fma(x, y, b)``: one rounding. The
    product stays a statement for its other readers (the printers drop it if it has none), so
    the choice depends on the expression alone, and every compiled form and every export of
    the law makes the same one."""
    if _is_num(a) and _is_num(b):
        return a + b
    if _is_num(a) and a == 0:
        return b
    if _is_num(b) and b == 0:
        return a
    for x, c in ((a, b), (b, a)):
        p = _product(x)
        if p is not None:
            return _emit(f"fma({p[0]}, {p[1]}, {atom(c)})", False)
    return _emit(f"({atom(a)} + {atom(b)})", _param(a, b))


def sub(a, b):
    """``a - b``, fused as :func:`add` fuses: ``fma(x, y, -b)`` or ``fma(-x, y, a)`` (negating an
    operand is exact)."""
    if _is_num(a) and _is_num(b):
        return a - b
    if _is_num(b) and b == 0:
        return a
    if _is_num(a) and a == 0:
        return neg(b)
    p = _product(a)
    if p is not None:
        return _emit(f"fma({p[0]}, {p[1]}, {_negated(atom(b))})", False)
    p = _product(b)
    if p is not None:
        return _emit(f"fma({_negated(p[0])}, {p[1]}, {atom(a)})", False)
    return _emit(f"({atom(a)} - {atom(b)})", _param(a, b))


def mul(a, b):
    if _is_num(a) and _is_num(b):
        return a * b
    for x, y in ((a, b), (b, a)):
        if _is_num(x):
            if x == 0:
                return 0.0
            if x == 1:
                return y
            if x == -1:
                return neg(y)
    out = _emit(f"({atom(a)} * {atom(b)})", _param(a, b))
    _tracer().record_product(out, atom(a), atom(b))
    return out


def fma(a, b, c):
    """``a * b + c`` rounded once (:mod:`flexjoint.util.fma`; unfused, the two operations)."""
    if not _tracer().fused:
        return add(mul(a, b), c)
    if _is_num(a) and _is_num(b) and _is_num(c):
        return exact_fma(a, b, c)
    for x, y in ((a, b), (b, a)):
        if _is_num(x):
            if x == 0:
                return c
            if x == 1:
                return add(y, c)
            if x == -1:
                return sub(c, y)
    if _is_num(c) and c == 0:
        return mul(a, b)
    return _emit(f"fma({atom(a)}, {atom(b)}, {atom(c)})", _param(a, b, c))


def div(a, b):
    if _is_num(a) and _is_num(b):
        return a / b
    if _is_num(b) and b == 1:
        return a
    if _is_num(a) and a == 0:
        return 0.0
    if isinstance(b, Sym) and b.param and not _param(a):
        return mul(a, reciprocal(b))  # hoisted: multiply by 1/b
    return _emit(f"({atom(a)} / {atom(b)})", _param(a, b))


def reciprocal(b):
    if _is_num(b):
        return 1.0 / b
    return _tracer().reciprocal(b)


def neg(a):
    if _is_num(a):
        return -a
    return _emit(f"(-{atom(a)})", a.param)


def power(a, b):
    if _is_num(a) and _is_num(b):
        return a ** b
    if _is_num(b) and float(b).is_integer() and 0 <= b <= 4:
        k = int(b)
        if k == 0:
            return 1.0
        if k == 1:
            return a
        return _emit("(" + " * ".join([atom(a)] * k) + ")", _param(a))
    return call("pow", a, b)


def absolute(a):
    if _is_num(a):
        return abs(a)
    return _emit(f"abs({atom(a)})", a.param)


def compare(op: str, a, b):
    if _is_num(a) and _is_num(b):
        return {"<": a < b, "<=": a <= b, ">": a > b, ">=": a >= b, "==": a == b, "!=": a != b}[op]
    return _emit(f"({atom(a)} {op} {atom(b)})", _param(a, b), boolean=True)


def logical(op: str, a, b):
    if _is_num(a) and _is_num(b):
        return bool(a) and bool(b) if op == "and" else bool(a) or bool(b)
    for x, y in ((a, b), (b, a)):
        if _is_num(x):
            if op == "and":
                return y if x else False
            return True if x else y
    return _emit(f"({atom(a)} {op} {atom(b)})", _param(a, b), boolean=True)


def logical_not(a):
    if _is_num(a):
        return not a
    return _emit(f"(not {atom(a)})", a.param, boolean=True)


def select(c, a, b):
    """``a if c else b`` elementwise (np.where)."""
    if _is_num(c):
        return a if c else b
    if _is_num(a) and _is_num(b) and a == b:
        return a
    return _emit(f"({atom(a)} if {atom(c)} else {atom(b)})", _param(c, a, b))


def minimum(a, b):
    if _is_num(a) and _is_num(b):
        return min(a, b)
    return _emit(f"min({atom(a)}, {atom(b)})", _param(a, b))


def maximum(a, b):
    if _is_num(a) and _is_num(b):
        return max(a, b)
    return _emit(f"max({atom(a)}, {atom(b)})", _param(a, b))


def clip(x, lo, hi):
    return minimum(maximum(x, lo), hi)


def sqrt(a):
    if _is_num(a):
        return math.sqrt(a)
    return _emit(f"math.sqrt({atom(a)})", a.param)


def call(fn: str, *args):
    """``math.fn(args)``: folded for numbers; otherwise a statement of its own (see :data:`CALLS`)."""
    if all(_is_num(x) for x in args):
        return float(getattr(math, fn)(*[float(x) for x in args]))
    tr = _tracer()
    names = [tr.name_of(x) for x in args]
    return tr.emit(f"math.{fn}({', '.join(names)})", _param(*args), own_line=True)


def sign(a):
    return select(compare(">", a, 0.0), 1.0, select(compare("<", a, 0.0), -1.0, 0.0))


_UNARY = {np.negative: neg, np.positive: lambda a: a, np.absolute: absolute, np.sqrt: sqrt,
          np.square: lambda a: mul(a, a), np.reciprocal: lambda a: div(1.0, a), np.sign: sign,
          np.logical_not: logical_not,
          **{getattr(np, u): (lambda fn: lambda a: call(fn, a))(f) for u, f in (
              ("sin", "sin"), ("cos", "cos"), ("tan", "tan"), ("exp", "exp"), ("log", "log"), ("tanh", "tanh"),
              ("arctan", "atan"), ("arcsin", "asin"), ("arccos", "acos"), ("sinh", "sinh"), ("cosh", "cosh"))}}
_BINARY = {np.add: add, np.subtract: sub, np.multiply: mul, np.true_divide: div, np.power: power,
           np.minimum: minimum, np.maximum: maximum, np.fmin: minimum, np.fmax: maximum,
           np.less: lambda a, b: compare("<", a, b), np.less_equal: lambda a, b: compare("<=", a, b),
           np.greater: lambda a, b: compare(">", a, b), np.greater_equal: lambda a, b: compare(">=", a, b),
           np.equal: lambda a, b: compare("==", a, b), np.not_equal: lambda a, b: compare("!=", a, b),
           np.logical_and: lambda a, b: logical("and", a, b), np.logical_or: lambda a, b: logical("or", a, b),
           np.bitwise_and: lambda a, b: logical("and", a, b), np.bitwise_or: lambda a, b: logical("or", a, b),
           np.arctan2: lambda a, b: call("atan2", a, b), np.hypot: lambda a, b: sqrt(add(mul(a, a), mul(b, b)))}
_TERNARY = {np.clip: clip}


def _plain(x):
    if isinstance(x, Traced):
        return x.view(np.ndarray)
    if isinstance(x, np.ndarray) and x.dtype != object:
        return x.astype(object)
    return x


def _wrap(x):
    if isinstance(x, np.ndarray):
        return x.astype(object, copy=False).view(Traced)
    return x


def _ufunc(ufunc, method, inputs, kwargs):
    if kwargs.get("out") is not None:
        raise TraceError(f"np.{ufunc.__name__}(..., out=...) cannot be traced; assign the result instead")
    kwargs = {k: v for k, v in kwargs.items() if k != "out"}
    args = [_plain(x) if isinstance(x, np.ndarray) else x for x in inputs]
    if ufunc is np.matmul and method == "__call__":
        a, b = (np.asarray(x, dtype=object) for x in args)
        return _wrap(np.matmul(a, b))
    table = _UNARY if ufunc.nin == 1 else _BINARY if ufunc.nin == 2 else _TERNARY
    op = table.get(ufunc)
    if op is None:
        raise TraceError(f"np.{ufunc.__name__} is not supported in a compiled law")
    if method == "__call__":
        if all(not isinstance(x, np.ndarray) for x in args):
            return op(*args)
        return _wrap(np.frompyfunc(op, ufunc.nin, 1)(*[np.asarray(x, dtype=object) for x in args]))
    if method == "reduce" and ufunc.nin == 2:
        return _wrap(np.frompyfunc(op, 2, 1).reduce(np.asarray(args[0], dtype=object), **kwargs))
    raise TraceError(f"np.{ufunc.__name__}.{method} is not supported in a compiled law")


def _where(condition, x=None, y=None):
    if x is None or y is None:
        raise TraceError("np.where(condition) without values cannot be traced; use np.where(condition, a, b)")
    c, a, b = (np.asarray(_plain(v), dtype=object) for v in (condition, x, y))
    return _wrap(np.frompyfunc(select, 3, 1)(c, a, b)) if (c.ndim or a.ndim or b.ndim) else select(c[()], a[()], b[()])


def _clip(a, a_min, a_max, **_):
    args = [np.asarray(_plain(v), dtype=object) for v in (a, a_min, a_max)]
    out = np.frompyfunc(clip, 3, 1)(*args)
    return _wrap(out) if isinstance(out, np.ndarray) else out


def _zeros_like(a, *args, **kwargs):
    return _wrap(np.full(np.shape(a), 0.0, dtype=object))


def _ones_like(a, *args, **kwargs):
    return _wrap(np.full(np.shape(a), 1.0, dtype=object))


_FUNCTIONS = {np.where: _where, np.clip: _clip, np.zeros_like: _zeros_like, np.empty_like: _zeros_like,
              np.ones_like: _ones_like}


def _function(func, args, kwargs):
    special = _FUNCTIONS.get(func)
    if special is not None:
        return special(*args, **kwargs)
    if func in (np.linalg.solve, np.linalg.inv, np.linalg.cholesky):
        raise TraceError(f"np.linalg.{func.__name__} is not supported in a compiled law; use m.solve(A, b)")

    def unwrap(x):
        if isinstance(x, (list, tuple)):
            return type(x)(unwrap(v) for v in x)
        return _plain(x) if isinstance(x, np.ndarray) else (np.asarray(x, dtype=object) if isinstance(x, Sym) else x)

    try:
        out = func(*unwrap(args), **{k: unwrap(v) for k, v in kwargs.items()})
    except TraceError:
        raise
    except Exception as exc:
        raise TraceError(f"np.{func.__name__} cannot be traced ({type(exc).__name__}: {exc})") from None
    if isinstance(out, np.ndarray) and out.dtype == object:
        return _wrap(out) if out.ndim else out[()]
    return out


class Traced(np.ndarray):
    """An array of traced scalars (object dtype). Arithmetic, ufuncs, indexing, ``@`` and the
    array functions that only move values work as on numbers; :mod:`.trace` documents what does
    not (branches, float conversion, in-place ``out=``)."""

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        return _ufunc(ufunc, method, inputs, kwargs)

    def __array_function__(self, func, types, args, kwargs):
        return _function(func, args, kwargs)

    def __bool__(self):
        raise TraceError("an `if` or `while` on a traced array cannot be compiled; select with np.where")

    def __float__(self):
        raise TraceError("a traced array cannot become a Python float")

    def __getitem__(self, key):
        out = super().__getitem__(key)
        return out.view(Traced) if isinstance(out, np.ndarray) else out


def traced_array(names, shape=None, param: bool = False) -> Traced:
    """A traced array of existing names (``["pf[3]", "pf[4]"]``, ``["q0", "q1"]``)."""
    syms = np.empty(len(names), dtype=object)
    for i, name in enumerate(names):
        syms[i] = Sym(name, param)
    return syms.reshape(shape if shape is not None else (len(names),)).view(Traced)


_IDENT = re.compile(r"^[A-Za-z_]\w*$")


class Tracer:
    """The statements of one generated module while its laws are traced.

    ``sections`` are named lists of lines (``tracer.section("ctrl")`` switches); ``setup`` holds
    the hoisted parameter-only values, written to ``pf[first_slot:]``.
    """

    #: The section whose values every later section sees (the others are alternatives or
    #: separate functions: a value is reused only within its own section, or from this one).
    COMMON = "state"

    def __init__(self, first_slot: int, fused: bool = FUSED):
        self.first_slot = first_slot
        self.fused = fused
        self._frozen = 0  # inside frozen_while: statements as written, seen by no law
        self._products: dict[tuple[int, str], tuple[str, str]] = {}  # (unit, name) -> (x, y) of x * y
        self._unit = self._units = 0
        self.slots = 0
        self.setup: list[str] = []
        self.sections: dict[str, list[str]] = {}
        self.lines: list[str] = []
        self.name = ""
        self.count = 0
        self.memo: dict = {}
        self._recips: dict[str, Sym] = {}
        self._seen: dict[tuple, Sym] = {}

    @property
    def end(self) -> int:
        """One past the last parameter slot used (the extended parameter size)."""
        return self.first_slot + self.slots

    def section(self, name: str) -> list[str]:
        self.name = name
        self.lines = self.sections.setdefault(name, [])
        return self.lines

    def fresh(self, prefix: str = "v") -> str:
        self.count += 1
        return f"{prefix}{self.count}"

    def slot(self) -> int:
        self.slots += 1
        return self.first_slot + self.slots - 1

    def emit(self, expr: str, param: bool, boolean: bool = False, own_line: bool = False) -> Sym:
        """The value of ``expr``: an earlier identical one where it is in scope (common
        subexpressions are computed once), else a new statement (hoisted if ``param``)."""
        scope = "setup" if param else self.name
        common = self.COMMON
        if self._frozen and not param:
            scope, common = scope + "#frozen", common + "#frozen"
        for key in ((scope, expr), (common, expr)):
            if key in self._seen:
                return self._seen[key]
        if param:
            k = self.slot()
            self.setup.append(f"pf[{k}] = {expr}")
            sym = Sym(f"pf[{k}]", True, boolean)
        else:
            name = self.fresh()
            self.lines.append(f"{name} = {expr}")
            sym = Sym(name, False, boolean)
        self._seen[(scope, expr)] = sym
        return sym

    @contextmanager
    def frozen_while(self):
        """Inside, statements are traced as written (sums of products are not fused) and are a
        scope of their own: a dynamics kernel traced into general C code (:mod:`.inline`), so
        that it computes what its numba twin computes, with the multiply-adds its source spells
        out, and the laws' statements do not depend on whether the kernel is traced or called."""
        self._frozen += 1
        try:
            yield
        finally:
            self._frozen -= 1

    @contextmanager
    def unit(self):
        """Inside, the statements are one component's: a law, the reference, the model, the
        plant. A sum fuses only a product its own component formed (:func:`add`), so a law's
        statements are the same whether its inputs are traced values (the compiled loop) or
        inputs (an exported function, which gets the reference as numbers)."""
        saved = self._unit
        self._units += 1
        self._unit = self._units
        try:
            yield
        finally:
            self._unit = saved

    def record_product(self, sym, x: str, y: str) -> None:
        if self.fused and not self._frozen and isinstance(sym, Sym) and not sym.param:
            self._products[(self._unit, sym.name)] = (x, y)

    def product(self, sym: Sym) -> tuple[str, str] | None:
        """(x, y) of a product ``sym = x * y`` that a sum here may fuse: one this component
        formed, where the tracer fuses, outside a kernel."""
        if not self.fused or self._frozen:
            return None
        return self._products.get((self._unit, sym.name))

    def reciprocal(self, b: Sym) -> Sym:
        if b.name not in self._recips:
            self._recips[b.name] = self.emit(f"(1.0 / {b.name})", True)
        return self._recips[b.name]

    def name_of(self, x) -> str:
        """A plain identifier holding ``x`` (copied to a fresh name if it is a load or a literal)."""
        if isinstance(x, Sym) and _IDENT.match(x.name):
            return x.name
        name = self.fresh()
        self.lines.append(f"{name} = {atom(x)}")
        return name

    def assign(self, target: str, x) -> None:
        """``target = x`` (a store such as ``ds[3]`` or a fixed name such as ``u0``)."""
        self.lines.append(f"{target} = {atom(x)}")

    def raw(self, lines: list[str]) -> None:
        self.lines.extend(lines)


def unit():
    """``with unit():`` the statements traced inside are one component's (:meth:`Tracer.unit`)."""
    return _tracer().unit()


@contextmanager
def tracing(tracer: Tracer):
    _ACTIVE.append(tracer)
    try:
        with np.errstate(all="ignore"):
            yield tracer
    finally:
        _ACTIVE.pop()


def locate(exc: BaseException, files: set[str]) -> tuple[str, str]:
    """(``file:line``, source line) of the innermost frame of ``exc`` in one of ``files``."""
    where, construct = "", ""
    for frame in traceback.extract_tb(exc.__traceback__):
        if frame.filename in files:
            where, construct = f"{frame.filename}:{frame.lineno}", (frame.line or "").strip()
    return where, construct

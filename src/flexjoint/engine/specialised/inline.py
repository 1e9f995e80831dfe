"""The dynamics kernels traced into the laws' own statements, for any arm (general C code).

:func:`flexjoint.model.kernels.mass_bias_flat` (D(q), h = C q' + G) and the Taylor-mode inverse
dynamics :func:`flexjoint.model.jets.rnea_jet_kernel` are plain Python arithmetic over arrays; here
their bodies run on traced values, as the laws do (:mod:`.trace`), with NumPy's ``zeros`` and
``empty`` making arrays of traced values: their loops
unroll for the arm's joint count, and their statements join the right-hand side's. The packed
arm is read through its exact pattern (:meth:`.assemble.Plan.exact_patterns`): entries that are
exactly 0 or +-1 are literals, which fold away without changing any rounding, and the others are
parameter loads, so what depends on parameters alone is hoisted (computed once per parameter
set). There is no second Newton-Euler to keep in step: the statements are the kernels' own
operations, in their order, and give the compiled kernels' numbers.

Being straight-line code, it runs in the SIMD lanes of a batch like the closed form does.
"""

from __future__ import annotations

import types
from types import SimpleNamespace

import numpy as np

from ...model import jets
from ...model import kernels
from ...model.kernels import mass_bias_flat, workspace_size
from .context import _names
from .trace import Sym, Traced, call, fma, sqrt


_MATH = SimpleNamespace(cos=lambda x: call("cos", x), sin=lambda x: call("sin", x), sqrt=sqrt)


def _filled(shape):
    return np.full(shape, 0.0, dtype=object)


_NP = SimpleNamespace(zeros=_filled, empty=_filled)


def _traceable(dispatcher, glob: dict):
    """The Python body of a compiled kernel, with ``glob`` replacing its globals."""
    fn = dispatcher.py_func
    return types.FunctionType(fn.__code__, {**fn.__globals__, **glob}, fn.__name__, fn.__defaults__, fn.__closure__)


def traceable_kernel():
    """:func:`~flexjoint.model.kernels.mass_bias_flat` as Python on traced values (its helpers
    and ``fma`` too: :func:`.trace.fma`, fused as the active tracer says)."""
    glob = {"math": _MATH, "fma": fma}
    helpers = {name: _traceable(getattr(kernels, name), glob) for name in ("_cross", "_dot")}
    return _traceable(mass_bias_flat, {**glob, **helpers})


def _jet_kernel():
    glob = {"math": _MATH, "np": _NP}
    helpers = {name: _traceable(getattr(jets, name), glob)
               for name in ("_sincos", "_cross_add", "_scale_add", "_matvec_add", "_dot")}
    return _traceable(jets.rnea_jet_kernel, {**glob, **helpers})


class InlineKernel:
    """Dynamics provider (:mod:`.context`'s protocol): each dynamics call of a law is the
    kernel's statements for the arm at ``arm_offset``, whose exact pattern is
    ``patterns[arm_offset]``; remembered by its arguments, so the plant and a controller on
    the same arm and state share one evaluation."""

    closed_form = False

    def __init__(self, tracer, n: int, patterns: dict[int, tuple]):
        self.tracer, self.n, self.patterns = tracer, n, patterns
        self._kernel = traceable_kernel()
        self._jets = None

    def _arm(self, arm_offset: int) -> np.ndarray:
        pattern = self.patterns[arm_offset]
        arm = np.empty(len(pattern), dtype=object)
        for k, v in enumerate(pattern):
            arm[k] = float(v) if v is not None else Sym(f"pf[{arm_offset + k}]", True)
        return arm

    def mass_bias(self, arm_offset: int, q, dq, want_d: bool = True):
        tr, n = self.tracer, self.n
        key = ("mb", arm_offset, _names(tr, q), None if dq is None else _names(tr, dq))
        if key in tr.memo:
            return tr.memo[key]
        x = np.empty(2 * n, dtype=object)
        x[:n] = list(q)
        x[n:] = list(dq) if dq is not None else [0.0] * n
        ws = int(workspace_size(n))
        w = np.full(ws + n * n + n, 0.0, dtype=object)
        with tr.frozen_while():  # as the numba kernel computes it (Tracer.frozen_while)
            self._kernel(self._arm(arm_offset), 0, n, x, 0, n, w, 0, ws, ws + n * n)
        d = np.empty((n, n), dtype=object)
        for r in range(n):
            for c in range(n):
                d[r, c] = w[ws + n * r + c]
        h = np.empty(n, dtype=object)
        h[:] = list(w[ws + n * n:ws + n * n + n])
        out = (d.view(Traced), h.view(Traced))
        tr.memo[key] = out
        return out

    def jet(self, arm_offset: int, rows: list):
        """The Taylor-mode inverse dynamics on jets ``rows`` (three (k, n) arrays: q, q', q''
        coefficients); returns the (k, n) result."""
        n = self.n
        arm = self._arm(arm_offset)
        views = (arm[:16 * n].reshape(n, 4, 4), arm[16 * n:17 * n], arm[17 * n:18 * n],
                 arm[18 * n:21 * n].reshape(n, 3), arm[21 * n:30 * n].reshape(n, 3, 3), arm[30 * n:30 * n + 3])
        series = [np.array([[v for v in row] for row in jet], dtype=object) for jet in rows]
        if self._jets is None:
            self._jets = _jet_kernel()
        with self.tracer.frozen_while():
            out = self._jets(*views, *series)
        return np.asarray(out, dtype=object).view(Traced)


__all__ = ["InlineKernel", "traceable_kernel"]

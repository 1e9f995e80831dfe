"""The Newton-Euler dynamics of an n-joint arm as a generated C function.

The general compiled code calls :func:`flexjoint.model.kernels.mass_bias_flat` (D(q) from the COM
Jacobians, h = C q' + G by recursive Newton-Euler). Its Python body is traced here, as the laws
are (:mod:`flexjoint.engine.specialised.trace`), with the arm's packed parameters and the joint state
as traced inputs: the loops unroll for the arm's joint count and the statements are the
kernel's own operations in its own order, printed as one C function by :mod:`.cprint`. So there
is no second Newton-Euler in the repository to keep in step with the kernel.

:class:`KernelCalls` is the dynamics provider that makes the traced laws call that function
(``a, b, ... = mass_bias(pf[k:], [q...], [dq...])`` in the statements).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..model.kernels import arm_block, workspace_size
from ..engine.specialised.trace import Sym, Traced, TraceError, Tracer, atom, traced_array, tracing
from ..engine.specialised.cprint import CPrinter, live, parse
from ..engine.specialised.inline import traceable_kernel

#: The name the statements use for the call (the C printer maps it to the generated function).
CALL = "mass_bias"


@lru_cache(maxsize=8)
def _traced(n: int) -> tuple[tuple[str, ...], tuple]:
    """(statement lines, output values: D row-major upper triangle, then h) of the kernel for n
    joints, reading ``arm[k]``, ``q[i]`` and ``dq[i]``."""
    fn = traceable_kernel()
    tr = Tracer(0)
    arm = np.empty(arm_block(n), dtype=object)
    for k in range(arm.size):
        arm[k] = Sym(f"arm[{k}]")
    x = np.empty(2 * n, dtype=object)
    for i in range(n):
        x[i], x[n + i] = Sym(f"q[{i}]"), Sym(f"dq[{i}]")
    ws = int(workspace_size(n))
    w = np.full(ws + n * n + n, 0.0, dtype=object)
    with tracing(tr), tr.frozen_while():  # the kernel's own multiply-adds, as numba computes them
        tr.section("kernel")
        fn(arm, 0, n, x, 0, n, w, 0, ws, ws + n * n)
    outputs = tuple(w[ws + n * r + c] for r in range(n) for c in range(r, n)) + tuple(w[ws + n * n + i] for i in range(n))
    return tuple(tr.sections["kernel"]), outputs


def output_count(n: int) -> int:
    return n * (n + 1) // 2 + n


def c_function(name: str, n: int) -> list[str]:
    """``static void name(const double *arm, const double *q, const double *dq, double *D00,
    ..., double *h0, ...)``: D (upper triangle, row by row) and h of the arm ``arm`` (the layout
    of :func:`flexjoint.model.kernels.pack_arm`) at q, q'."""
    lines, outputs = _traced(n)
    labels = [f"D{r}{c}" if n <= 10 else f"D{r}_{c}" for r in range(n) for c in range(r, n)] + [f"h{i}" for i in range(n)]
    body = [parse(line) for line in lines]
    body += [parse(f"out[{k}] = {atom(v)}") for k, v in enumerate(outputs)]
    body = live(body, lambda d: d.startswith("out["))
    printer = CPrinter({"arm": lambda k: f"arm[{k}]", "q": lambda k: f"q[{k}]", "dq": lambda k: f"dq[{k}]",
                        "out": lambda k: f"*{labels[k]}"})
    head = (f"static void {name}(const double *arm, const double *q, const double *dq, "
            + ", ".join(f"double *{lab}" for lab in labels) + ")")
    return [f"/* D(q) and h(q, q') = C(q, q') q' + G(q) of the {n}-joint arm packed in arm[] (flexjoint.model.kernels.pack_arm:",
            " * S_i 16n, offsets n, masses n, COMs 3n, inertias 9n, gravity 3): the operations of",
            " * flexjoint.model.kernels.mass_bias_flat, traced for this joint count. */",
            head, "{", *["    " + ln for ln in printer.statements(body)], "}"]


class KernelCalls:
    """Dynamics provider (:mod:`flexjoint.engine.specialised.context`'s protocol): each dynamics call
    of a law is one call of the generated Newton-Euler function, remembered by its arguments."""

    closed_form = False

    def __init__(self, tracer: Tracer, n: int):
        self.tracer, self.n = tracer, n

    def mass_bias(self, arm_offset: int, q, dq, want_d: bool = True):
        tr, n = self.tracer, self.n
        qs = tuple(tr.name_of(v) for v in q)
        dqs = ("0.0",) * n if dq is None else tuple(tr.name_of(v) for v in dq)
        key = ("mb", arm_offset, qs, None if dq is None else dqs)
        if key in tr.memo:
            return tr.memo[key]
        prefix = tr.fresh("ne") + "_"
        d_names = [[f"{prefix}D{r}_{c}" if c >= r else "" for c in range(n)] for r in range(n)]
        h_names = [f"{prefix}h{i}" for i in range(n)]
        targets = [d_names[r][c] for r in range(n) for c in range(r, n)] + h_names
        tr.raw([f"{', '.join(targets)} = {CALL}(pf[{arm_offset}:], [{', '.join(qs)}], [{', '.join(dqs)}])"])
        d = np.empty((n, n), dtype=object)
        for r in range(n):
            for c in range(r, n):
                d[r, c] = d[c, r] = Sym(d_names[r][c])
        out = (d.view(Traced), traced_array(h_names))
        tr.memo[key] = out
        return out

    def jet(self, arm_offset: int, rows: list):
        raise TraceError("Taylor-mode inverse dynamics (m.inverse_dynamics_jet, which efl, pbc and pd-ff use) has "
                         "no C form: exported laws may call m.mass_bias, mass_matrix, bias, gravity and solve")

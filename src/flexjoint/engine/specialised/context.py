"""What a traced law sees: the model of the arm it controls (or drives), with dynamics calls that
each compiled form prints its own way.

:class:`TracedModel` has the interface of :class:`flexjoint.control.law.NumpyModel` (``r``,
``J``, ``B``, ``K``, ``mass_bias``, ``mass_matrix``, ``bias``, ``gravity``, ``solve``,
``inverse_dynamics_jet``), so one law runs traced or on numbers. Its dynamics calls go to a
provider:

- :class:`GeneralDynamics`: calls of the compiled Newton-Euler kernel
  (:func:`flexjoint.model.kernels.mass_bias_flat`) and of the Taylor-mode kernel
  (:func:`flexjoint.model.jets.rnea_jet_kernel`), for any arm;
- :class:`ClosedFormDynamics`: D and h as closed-form statements (:mod:`flexjoint.model.closed_form`,
  printed by :func:`.rhs.dynamics` and kept on disk by :func:`.rhs.text`), with their structural
  zeros as literal zeros.

Both remember a call by its arguments, so the plant and a controller on the same arm and the
same measured state share one evaluation.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from ...model.kernels import offset_slot
from ...model.arm import ELECTRIC, FRICTION
from .rhs import text
from .trace import Sym, Traced, TraceError, Tracer, atom, sqrt, traced_array, unit


class NotSpecialisable(TraceError):
    """A law uses something the closed-form code does not have (the general code does)."""


def cholesky_solve(a, b):
    """x = a^-1 b for a small symmetric positive-definite ``a``, on numbers or traced values;
    zeros fold away. The order of :func:`flexjoint.model.kernels.solve_flat`.

    The square-root-free Cholesky factorisation a = L diag(d) L^T (L unit lower triangular),
    then L y = b, and L^T x = y / d. It takes n divisions and no square root, where the
    factorisation with a square root takes n roots and n (n + 3) / 2 divisions; the divisions
    and roots are the longest steps of a dependency chain that ends in the plant's
    accelerations, so this matters at 7 joints. Each back-substitution sum runs from the last
    unknown down, the order the unknowns are found in, so every term is added as soon as its
    unknown is known.
    """
    n = len(b)
    low = [[0.0] * n for _ in range(n)]  # L[i][k], k < i
    scaled = [[0.0] * n for _ in range(n)]  # L[i][k] d[k], k < i
    inv_d = [0.0] * n
    for j in range(n):
        for i in range(j, n):
            acc = a[i, j]
            for k in range(j):
                acc = acc - low[i][k] * scaled[j][k]
            if i == j:
                inv_d[j] = 1.0 / acc
            else:
                scaled[i][j] = acc
        for i in range(j + 1, n):
            low[i][j] = scaled[i][j] * inv_d[j]
    fwd = [0.0] * n
    for i in range(n):
        acc = b[i]
        for k in range(i):
            acc = acc - low[i][k] * fwd[k]
        fwd[i] = acc
    out = [0.0] * n
    for i in range(n - 1, -1, -1):
        acc = fwd[i] * inv_d[i]
        for k in range(n - 1, i, -1):
            acc = acc - low[k][i] * out[k]
        out[i] = acc
    arr = np.empty(n, dtype=object)
    arr[:] = out
    return arr.view(type(b)) if isinstance(b, np.ndarray) else arr


def _names(tracer: Tracer, values) -> tuple[str, ...]:
    return tuple(tracer.name_of(v) for v in values)


class Workspace:
    """Offsets of the general code's float workspace ``w``: the kernel's scratch first, then the
    recorder's reference output, motor currents and joint torques, then one slot per dynamics
    call."""

    def __init__(self, n: int):
        from ...model.kernels import workspace_size

        self.n = n
        self.scratch = 0
        self.size = int(workspace_size(n))
        self.ref_out = self.take(2 * n)
        self.cur_out = self.take(n)
        self.spring_out = self.take(n)

    def take(self, count: int) -> int:
        offset = self.size
        self.size += count
        return offset


class GeneralDynamics:
    """Dynamics calls as calls of the compiled kernels (any arm)."""

    closed_form = False

    def __init__(self, tracer: Tracer, n: int, workspace: Workspace):
        self.tracer, self.n, self.ws = tracer, n, workspace

    def mass_bias(self, arm_offset: int, q, dq, want_d: bool = True):
        tr, n = self.tracer, self.n
        key = ("mb", arm_offset, _names(tr, q), None if dq is None else _names(tr, dq))
        if key in tr.memo:
            return tr.memo[key]
        x = self.ws.take(2 * n)
        mo = self.ws.take(n * n)
        ho = self.ws.take(n)
        rates = key[3] if dq is not None else ("0.0",) * n
        lines = [f"w[{x + i}] = {name}" for i, name in enumerate(key[2])]
        lines += [f"w[{x + n + i}] = {name}" for i, name in enumerate(rates)]
        lines.append(f"mass_bias_flat(pf, {arm_offset}, {n}, w, {x}, {x + n}, w, {self.ws.scratch}, {mo}, {ho})")
        d = np.empty((n, n), dtype=object)
        for r in range(n):
            for c in range(r, n):
                name = tr.fresh("wD")
                lines.append(f"{name} = w[{mo + n * r + c}]")
                d[r, c] = d[c, r] = Sym(name)
        h = []
        for i in range(n):
            name = tr.fresh("wh")
            lines.append(f"{name} = w[{ho + i}]")
            h.append(name)
        tr.raw(lines)
        out = (d.view(Traced), traced_array(h))
        tr.memo[key] = out
        return out

    def jet(self, arm_offset: int, rows: list):
        """The Taylor-mode inverse dynamics of :func:`flexjoint.model.jets.rnea_jet_kernel` on jets
        ``rows`` (three (k, n) arrays: q, q', q'' coefficients); returns the (k, n) result."""
        tr, n = self.tracer, self.n
        k = len(rows[0])
        names = [tr.fresh("jin") for _ in range(3)]
        lines = []
        for name, jet in zip(names, rows):
            lines.append(f"{name} = np.empty(({k}, {n}))")
            for a in range(k):
                for i in range(n):
                    lines.append(f"{name}[{a}, {i}] = {atom(jet[a][i])}")
        out = tr.fresh("jout")
        lines.append(f"{out} = rnea_jet_kernel(*arm_views(pf, {arm_offset}, {n}), {', '.join(names)})")
        result = np.empty((k, n), dtype=object)
        for a in range(k):
            for i in range(n):
                name = tr.fresh("jv")
                lines.append(f"{name} = {out}[{a}, {i}]")
                result[a, i] = Sym(name)
        tr.raw(lines)
        return result.view(Traced)


class ClosedFormDynamics:
    """Dynamics calls as closed-form statements for arms of known zero pattern."""

    closed_form = True

    def __init__(self, tracer: Tracer, n: int, patterns: dict[int, tuple]):
        self.tracer, self.n, self.patterns = tracer, n, patterns
        self._coefficients: dict[int, tuple] = {}

    def _form(self, arm_offset: int):
        if arm_offset not in self._coefficients:
            cf = text(self.patterns[arm_offset], self.n)
            k0 = self.tracer.first_slot + self.tracer.slots
            self.tracer.slots += cf.count
            self.tracer.setup.extend(cf.coefficients(arm_offset, k0))
            self._coefficients[arm_offset] = (cf, k0)
        return self._coefficients[arm_offset]

    def mass_bias(self, arm_offset: int, q, dq, want_d: bool = True):
        tr, n = self.tracer, self.n
        key = ("mb", arm_offset, _names(tr, q), None if dq is None else _names(tr, dq))
        if key in tr.memo:
            return tr.memo[key]
        cf, k0 = self._form(arm_offset)
        prefix = tr.fresh("c") + "_"
        pattern = self.patterns[arm_offset]
        slots = [offset_slot(n, i) for i in range(n)]
        offsets = [None if pattern[k] == 0 else f"pf[{arm_offset + k}]" for k in slots]
        lines, zeros = cf.dynamics(prefix, list(key[2]), None if dq is None else list(key[3]), k0, offsets)
        tr.raw(lines)
        d = np.empty((n, n), dtype=object)
        for r in range(n):
            for c in range(r, n):
                name = f"{prefix}D{r}{c}"
                d[r, c] = d[c, r] = 0.0 if name in zeros else Sym(name)
        out = (d.view(Traced), traced_array([f"{prefix}h{i}" for i in range(n)]))
        tr.memo[key] = out
        return out

    def jet(self, arm_offset: int, rows: list):
        raise NotSpecialisable("Taylor-mode inverse dynamics (m.inverse_dynamics_jet) has no closed form here")


class TracedModel:
    """The arm a law controls or drives, traced: drive parameters as parameter loads and
    dynamics through ``provider`` (see the module docstring)."""

    def __init__(self, n: int, arm_offset: int, drive: dict, provider):
        self.n = n
        self._arm = arm_offset
        self.r, self.J, self.B, self.K = drive["r"], drive["J"], drive["B"], drive["K"]
        #: the circuit of an electric drive (R, L, kb, km), None for a torque-driven one
        self.electric = SimpleNamespace(**{k: drive[k] for k in ELECTRIC}) if "R" in drive else None
        #: the motor-side Coulomb friction (Fc, friction_velocity), None for a drive without it
        self.friction = SimpleNamespace(**{k: drive[k] for k in FRICTION}) if "Fc" in drive else None
        self._dyn = provider

    def mass_bias(self, q, dq):
        """(D(q), h(q, q') = C q' + G), eq. (1)."""
        with unit():
            return self._dyn.mass_bias(self._arm, q, dq)

    def mass_matrix(self, q):
        with unit():
            return self._dyn.mass_bias(self._arm, q, None)[0]

    def bias(self, q, dq):
        with unit():
            return self._dyn.mass_bias(self._arm, q, dq)[1]

    def gravity(self, q):
        with unit():
            return self._dyn.mass_bias(self._arm, q, None)[1]

    def solve(self, a, b):
        with unit():
            return cholesky_solve(a, b)

    def inverse_dynamics_jet(self, qj, dqj, ddqj):
        with unit():
            return self._dyn.jet(self._arm, [qj, dqj, ddqj])

"""A closed loop as data and as statements: :class:`Plan` (what a run is made of, its parameter
layout and values) and :func:`statements` (its laws traced into one right-hand side).

The pieces, each defined once where it belongs: the controller parts (``law`` of each
:class:`flexjoint.control.law.Law`), the reference kinds (``law`` of :mod:`flexjoint.model.reference`),
the disturbance kinds, measurement noise and saturation (:mod:`flexjoint.model.conditions`) and the
plant (:func:`flexjoint.model.plant.plant_law`). A plan packs their values by name
(:class:`.layout.Layout`); the statements are printed by :mod:`.source` as the scalar
right-hand side and by :mod:`.lanes` over SIMD lanes.
"""

from __future__ import annotations

import inspect
import re
import types
from dataclasses import dataclass
from functools import cached_property
from types import SimpleNamespace

import numpy as np

from ...model.closed_form import pattern
from ...control.base import Measurement, Sum
from ...control.law import CompiledPart, law_identity
from ...model.kernels import arm_block, pack_arm
from ...model.arm import ELECTRIC, FRICTION
from .context import ClosedFormDynamics, GeneralDynamics, TracedModel, Workspace
from .layout import Layout
from .trace import Sym, Traced, TraceError, Tracer, locate, traced_array, tracing, unit

DRIVE = ("r", "J", "B", "K")


@dataclass(frozen=True)
class Plan:
    """The compiled form of a run's pieces: structure and parameter values.

    ``parts`` are the controller parts' :class:`~flexjoint.control.law.CompiledPart`, with
    ``part_models`` naming the model block each one's dynamics calls use; ``arms`` names the
    packed-arm blocks (their zero patterns choose the closed form).
    """

    n: int
    layout: Layout
    pf: np.ndarray
    parts: tuple
    part_models: tuple
    cuts: tuple
    reference: object
    disturbance: object
    noisy: bool
    arms: tuple
    plant_size: int = 0

    @property
    def state_size(self) -> int:
        return self.plant_size + self.cuts[-1]

    @property
    def specialisable(self) -> bool:
        """Whether closed-form code can exist: every part has it, at most MAX_JOINTS joints and
        every DH twist a multiple of pi/2 (see :func:`flexjoint.engine.specialised.structure`)."""
        return all(p.specialisable for p in self.parts)

    def patterns(self, pf: np.ndarray | None = None) -> tuple:
        pf = self.pf if pf is None else pf
        size = arm_block(self.n)
        return tuple(pattern(pf[self.layout.offset(a):self.layout.offset(a) + size], self.n) for a in self.arms)

    def exact_patterns(self, pf: np.ndarray | None = None) -> tuple:
        """Per arm block, each entry that is exactly 0, 1 or -1 as that number, the others None:
        what general code may fold without changing a single rounding (nothing is snapped)."""
        pf = self.pf if pf is None else pf
        size = arm_block(self.n)
        return tuple(tuple(float(v) if v in (0.0, 1.0, -1.0) else None
                           for v in pf[self.layout.offset(a):self.layout.offset(a) + size].tolist()) for a in self.arms)

    def switch_pattern(self, pf: np.ndarray | None = None) -> tuple:
        """Per switch of the parts (:class:`~flexjoint.control.law.CompiledPart` ``switches``),
        ``(name, entries)``: each entry that is exactly 0 or +-inf as that number, the others
        None. The generated code folds those entries (it depends on this pattern)."""
        pf = self.pf if pf is None else pf
        out = []
        for j, cp in enumerate(self.parts):
            for switch in cp.switches:
                name = f"part{j}.{switch}"
                offset, shape = self.layout.blocks[name]
                values = pf[offset:offset + int(np.prod(shape))].tolist()
                out.append((name, tuple(float(v) if v == 0.0 or abs(v) == np.inf else None for v in values)))
        return tuple(out)

    def identity(self) -> tuple:
        """The structure apart from the arms' zero patterns: laws, layout, state, conditions."""
        return self._identity

    @cached_property
    def _identity(self) -> tuple:
        laws = tuple((law_identity(p.law), p.state_size, m) for p, m in zip(self.parts, self.part_models))
        dist = None if self.disturbance is None else law_identity(self.disturbance[0])
        return (self.n, self.plant_size, self.noisy, self.layout.signature(), laws, law_identity(self.reference.law),
                dist)


def _parts(controller) -> list:
    return list(controller.parts) if isinstance(controller, Sum) else [controller]


def plan(arm, controller, reference, disturbance, noisy: bool = False) -> Plan | None:
    """The compiled form of a run, or None if a piece has none (the Python loop runs it)."""
    n = arm.n
    parts = []
    for part in _parts(controller):
        make = getattr(part, "compiled_part", None)
        cp = make() if make is not None else None
        if not isinstance(cp, CompiledPart):
            return None
        parts.append(cp)
    make_ref = getattr(reference, "compiled", None)
    if make_ref is None:
        return None
    ref = make_ref()
    dist = None
    if disturbance is not None:
        if not hasattr(disturbance, "compiled"):
            return None
        dist = disturbance.compiled()
    layout, values = Layout(), {}

    def put(name, value):
        value = np.asarray(value, dtype=float)
        layout.add(name, value.shape)
        values[name] = value

    put("plant.arm", pack_arm(arm.rigid))
    for k in _drive_keys(arm.drive):
        put(f"plant.drive.{k}", getattr(arm.drive, k))
    arms, models, part_models = ["plant.arm"], {}, []
    for cp in parts:
        model = cp.model
        if model is None:
            part_models.append(None)
            continue
        if id(model) not in models:
            name = f"model{len(models)}"
            models[id(model)] = name
            if model.rigid is not arm.rigid:
                put(f"{name}.arm", pack_arm(model.rigid))
                arms.append(f"{name}.arm")
            for k in _drive_keys(model.drive):
                put(f"{name}.drive.{k}", getattr(model.drive, k))
        part_models.append(models[id(model)])
    for j, cp in enumerate(parts):
        for key, value in cp.values.items():
            put(f"part{j}.{key}", value)
    for key, value in ref.values.items():
        if np.ndim(value) == 1:
            if np.size(value) not in (1, n):
                return None
            value = np.broadcast_to(value, (n,))
        put(f"reference.{key}", value)
    if dist is not None:
        for key, value in dist[1].items():
            put(f"disturbance.{key}", value)
    put("saturation.tau_max", np.full(n, np.inf))
    cuts = tuple(np.cumsum([0] + [cp.state_size for cp in parts]).tolist())
    arm_of = {m: (f"{m}.arm" if f"{m}.arm" in layout.blocks else "plant.arm") for m in models.values()}
    part_models = tuple(None if m is None else (m, arm_of[m]) for m in part_models)
    return Plan(n, layout, layout.pack(values), tuple(parts), part_models, cuts, ref, dist, noisy, tuple(arms),
                (5 if arm.drive.inductive else 4) * n)


def _drive_keys(drive) -> tuple:
    return DRIVE + (ELECTRIC if drive.electric else ()) + (FRICTION if drive.coulomb else ())


def with_tau_max(plan_: Plan, tau_max) -> np.ndarray:
    """The plan's parameters with the torque limits set."""
    pf = plan_.pf.copy()
    if tau_max is not None:
        off = plan_.layout.offset("saturation.tau_max")
        pf[off:off + plan_.n] = tau_max
    return pf


def _namespace(layout: Layout, prefix: str, switched: dict | None = None) -> SimpleNamespace:
    """A law's parameters ``prefix*`` as traced loads; the entries of ``switched``
    (:meth:`Plan.switch_pattern`) that hold a number are that number."""
    out = {}
    for name in layout.blocks:
        if not name.startswith(prefix):
            continue
        value = layout.traced(name)
        fixed = (switched or {}).get(name)
        if fixed is not None and any(v is not None for v in fixed):
            flat = np.array(value, dtype=object).reshape(-1)
            for k, v in enumerate(fixed):
                if v is not None:
                    flat[k] = v
            value = flat[0] if np.ndim(value) == 0 else flat.reshape(np.shape(value)).view(Traced)
        out[name[len(prefix):]] = value
    return SimpleNamespace(**out)


def _model(layout: Layout, n: int, block: str, arm: str, provider) -> TracedModel:
    drive = {k: layout.traced(f"{block}.drive.{k}") for k in DRIVE + ELECTRIC + FRICTION
             if f"{block}.drive.{k}" in layout.blocks}
    return TracedModel(n, layout.offset(arm), drive, provider)


class _Ref:
    """The reference as a law sees it: q, dq, ddq, d3q, d4q, each traced on first use."""

    def __init__(self, law, t, p, n: int):
        self._law, self._t, self._p, self._n, self._done = law, t, p, n, {}

    def order(self, k: int):
        if k not in self._done:
            out = np.asarray(_call(self._law, self._t, self._p, k), dtype=object)
            self._done[k] = np.broadcast_to(out, (self._n,)).copy().view(Traced)
        return self._done[k]

    q = property(lambda self: self.order(0))
    dq = property(lambda self: self.order(1))
    ddq = property(lambda self: self.order(2))
    d3q = property(lambda self: self.order(3))
    d4q = property(lambda self: self.order(4))


def _law_files(law) -> set[str]:
    fn = getattr(law, "__func__", law)
    try:
        return {inspect.getsourcefile(fn)}
    except TypeError:
        return set()


class _ClassView:
    """``self`` of a law while it is traced: the class's constants and methods, but no instance
    values (a number read from ``self`` would become a constant of code that every instance of
    the structure shares; parameters come from ``p``)."""

    def __init__(self, cls: type):
        object.__setattr__(self, "_cls", cls)

    def __getattr__(self, name: str):
        import dataclasses

        cls = object.__getattribute__(self, "_cls")
        fields = {f.name for f in dataclasses.fields(cls)} if dataclasses.is_dataclass(cls) else set()
        for klass in cls.__mro__:
            if name in vars(klass) and name not in fields:
                value = vars(klass)[name]
                if isinstance(value, (staticmethod, classmethod)):
                    return value.__get__(None, cls)
                if isinstance(value, property):
                    break
                if callable(value) and not isinstance(value, type):
                    return types.MethodType(value, self)
                return value
        raise TraceError(f"the law reads self.{name}, a value of one instance; compiled code is shared by every "
                         f"instance of its structure, so read parameters from p (declare them in Params or prepare)")


def _call(law, *args):
    """Trace ``law(*args)``; an error becomes a :class:`TraceError` naming the law's file and line."""
    owner = getattr(law, "__self__", None)
    if owner is not None and not isinstance(owner, type):
        law = types.MethodType(law.__func__, _ClassView(type(owner)))
    try:
        with unit():  # a component of its own (Tracer.unit)
            return law(*args)
    except TraceError as exc:
        if exc.where:
            raise
        where, construct = locate(exc, _law_files(law))
        raise type(exc)(exc.problem, where, construct) from None
    except Exception as exc:
        where, construct = locate(exc, _law_files(law))
        raise TraceError(f"{type(exc).__name__}: {exc}", where, construct) from None


class _RefInputs:
    """The reference as inputs ``ref_in[k * n + i]`` (order k, joint i) instead of its law; the
    orders a law reads are recorded in ``used``."""

    def __init__(self, n: int):
        self._n, self.used = n, set()

    def order(self, k: int):
        self.used.add(k)
        return traced_array([f"ref_in[{k * self._n + i}]" for i in range(self._n)])

    q = property(lambda self: self.order(0))
    dq = property(lambda self: self.order(1))
    ddq = property(lambda self: self.order(2))
    d3q = property(lambda self: self.order(3))
    d4q = property(lambda self: self.order(4))


_VALUE = re.compile(r"^(v\d+) = ")
_READ = re.compile(r"\bv\d+\b")


def _without_unread(sections: dict[str, list[str]]) -> dict[str, list[str]]:
    """``sections`` without the values nothing reads: the products whose every reader fused them
    (:func:`.trace.add`). Repeated until none is left, as a dropped statement frees its operands."""
    while True:
        reads: dict[str, int] = {}
        for lines in sections.values():
            for line in lines:
                for name in _READ.findall(line.split(" = ", 1)[1] if _VALUE.match(line) else line):
                    reads[name] = reads.get(name, 0) + 1
        dead = {m.group(1) for lines in sections.values() for m in map(_VALUE.match, lines)
                if m and m.group(1) not in reads}
        if not dead:
            return sections
        sections = {k: [ln for ln in lines if not ((m := _VALUE.match(ln)) and m.group(1) in dead)]
                    for k, lines in sections.items()}


def statements(p: Plan, variant: str, pf: np.ndarray | None = None, *, dynamics=None,
               reference_inputs: bool = False, disturbance_inputs: bool = False, switches: bool = True) -> dict:
    """The right-hand side of plan ``p`` in sections of statement lines, for ``variant``
    ``"general"`` (kernel calls) or ``"specialised"`` (closed-form dynamics):

    ``state`` (state loads, the plant's D and h), ``ctrl`` (measurement, reference, parts,
    saturation; ends with ``u{i}``), ``given`` (``u{i}`` from the held torque), ``out``,
    ``plant`` (the state derivative), ``ref_out`` (q_ref, q_ref' for the recorder) and
    ``ref_lane`` (q_ref as ``r0_{i}``, for the lanes' recorder); plus ``setup`` (hoisted
    parameter values) and the sizes.

    For other printers (:mod:`flexjoint.export`): ``dynamics(tracer, n)`` makes the dynamics
    provider instead of the variant's; with ``reference_inputs`` the laws read the reference
    from ``ref_in[k * n + i]`` (order k, joint i), and a section ``ref_in`` computes those
    values (the orders read, at least q_ref and q_ref'; ``ref_orders`` their count); with
    ``disturbance_inputs`` the plant adds ``phi_in[i]`` to the link-side disturbance. With
    ``switches`` (the default) the laws' switched-off terms fold away (:meth:`Plan.switch_pattern`);
    without, every switch stays a parameter (an exported law keeps all its terms). Multiply-adds
    are fused where the processor has the instruction (:data:`flexjoint.util.fma.FUSED`,
    :func:`.trace.add`).
    """
    n, layout = p.n, p.layout
    switched = dict(p.switch_pattern(pf)) if switches else {}
    tr = Tracer(layout.size)
    ws = Workspace(n)
    if dynamics is not None:
        provider = dynamics(tr, n)
    elif variant == "specialised":
        offsets = [layout.offset(a) for a in p.arms]
        provider = ClosedFormDynamics(tr, n, dict(zip(offsets, p.patterns(pf))))
    else:
        provider = GeneralDynamics(tr, n, ws)
    t = Sym("t")
    with tracing(tr):
        tr.section("state")
        nx = p.plant_size
        names = [[f"{v}{i}" for i in range(n)] for v in ("q", "dq", "th", "dth", "cur")[:nx // n]]
        for k, group in enumerate(names):
            for i, name in enumerate(group):
                tr.assign(name, Sym(f"s[{k * n + i}]"))
        x = Measurement(*(traced_array(g) for g in names))
        plant_model = _model(layout, n, "plant", "plant.arm", provider)
        plant_model.mass_bias(x.q, x.dq)  # the controller shares it when it measures the state exactly

        tr.section("ctrl")
        from ...model.conditions import measurement_law, saturation_law

        y = x
        if p.noisy:
            noise = [traced_array([f"noise[row, {k * n + i}]" for i in range(n)]) for k in range(4)]
            y = Measurement(*(_call(measurement_law, a, b) for a, b in zip(x[:4], noise)), x.i)  # currents exact
        ref = _RefInputs(n) if reference_inputs else _Ref(p.reference.law, t, _namespace(layout, "reference."), n)
        u = np.zeros(n, dtype=object).view(Traced)
        for j, (cp, model) in enumerate(zip(p.parts, p.part_models)):
            m = None if model is None else _model(layout, n, model[0], model[1], provider)
            z = traced_array([f"s[{nx + p.cuts[j] + k}]" for k in range(cp.state_size)])
            extra = (u,) if cp.wraps else ()
            out = _call(cp.law, t, y, ref, _namespace(layout, f"part{j}.", switched), m, z, *extra)
            uj, dz = out if isinstance(out, tuple) else (out, [])
            uj = np.broadcast_to(np.asarray(uj, dtype=object), (n,)).copy().view(Traced)
            if len(dz) != cp.state_size:
                raise TraceError(f"the law returns {len(dz)} state derivatives for a state of {cp.state_size}")
            u = uj if cp.wraps else u + uj
            for k, v in enumerate(np.asarray(dz, dtype=object).ravel()):
                tr.assign(f"ds[{nx + p.cuts[j] + k}]", v)
        u = _call(saturation_law, u, _namespace(layout, "saturation."))
        for i in range(n):
            tr.assign(f"u{i}", u[i])

        tr.section("given")
        for i in range(n):
            tr.assign(f"u{i}", Sym(f"u_given[{i}]"))
        tr.section("out")
        for i in range(n):
            tr.assign(f"u_out[{i}]", Sym(f"u{i}"))

        tr.section("plant")
        from ...model.plant import plant_law

        phi = 0.0
        if p.disturbance is not None:
            phi = np.broadcast_to(np.asarray(_call(p.disturbance[0], t, _namespace(layout, "disturbance.")),
                                             dtype=object), (n,))
        if disturbance_inputs:
            phi = phi + traced_array([f"phi_in[{i}]" for i in range(n)])
        derivs = _call(plant_law, x, traced_array([f"u{i}" for i in range(n)]), phi, plant_model)
        for k, group in enumerate(derivs):
            for i in range(n):
                tr.assign(f"ds[{k * n + i}]", group[i])

        tr.section("ref_out")
        ref_out = _Ref(p.reference.law, t, _namespace(layout, "reference."), n)
        for k in range(2):
            for i in range(n):
                tr.assign(f"w[{ws.ref_out + k * n + i}]", ref_out.order(k)[i])
        tr.section("ref_lane")
        ref_lane = _Ref(p.reference.law, t, _namespace(layout, "reference."), n)
        for i in range(n):
            tr.assign(f"r0_{i}", ref_lane.order(0)[i])
        orders = 0
        if reference_inputs:
            tr.section("ref_in")
            ref_in = _Ref(p.reference.law, t, _namespace(layout, "reference."), n)
            orders = max(ref.used | {1}) + 1
            for k in range(orders):
                for i in range(n):
                    tr.assign(f"ref_in[{k * n + i}]", ref_in.order(k)[i])
        tr.section("cur_out")  # an electric drive's currents for the recorder (applied voltage uu{i})
        if plant_model.electric is not None:
            from ...model.plant import current_law

            state = traced_array([f"s[{4 * n + i}]" for i in range(n)]) if nx > 4 * n else None
            current = _call(current_law, state, traced_array([f"uu{i}" for i in range(n)]),
                            traced_array([f"s[{3 * n + i}]" for i in range(n)]), plant_model.electric)
            for i in range(n):
                tr.assign(f"c0_{i}", current[i])
        tr.section("spring_out")  # the link-side joint torques for the recorder
        from ...model.plant import spring_law

        spring = _call(spring_law, traced_array([f"s[{2 * n + i}]" for i in range(n)]),
                       traced_array([f"s[{i}]" for i in range(n)]), plant_model)
        for i in range(n):
            tr.assign(f"k0_{i}", spring[i])
    return {**_without_unread(tr.sections), "setup": tr.setup, "extended": tr.end, "size": layout.size, "n": n, "nx": p.plant_size,
            "m": p.state_size, "wsize": ws.size, "w_ref": ws.ref_out, "w_cur": ws.cur_out, "w_spring": ws.spring_out,
            "electric": plant_model.electric is not None, "general": variant != "specialised", "ref_orders": orders}

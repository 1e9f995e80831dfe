"""A scenario's closed loop as statements to print: the same plan and the same traced laws as
the compiled loop (:func:`flexjoint.engine.specialised.statements`), cut into the units the C files
hold.

- the controller: its law (state loads, measurement, parts, saturation; the reference read as
  inputs), the reference trajectory, and the hoisted parameter values they read;
- the plant: the state derivative of eq. (4)-(5) under a given input, the armature currents of
  an electric drive, and their hoisted values.

Each unit keeps only the statements its outputs need (:func:`.cprint.live`) and the parameter
blocks they read, under readable names (:func:`field_names`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from ..util.errors import InputError
from ..engine.specialised.cprint import PrintError, Statement, live, parse

_PF = re.compile(r"^pf\[(\d+)\]$")


@dataclass
class Unit:
    """Statements of one C file: ``functions`` name -> live statements, ``setup`` the hoisted
    values they read (``pf[k] = ...``), ``blocks`` the parameter blocks read, in layout order,
    ``derived`` the hoisted slots, in order."""

    functions: dict[str, list[Statement]]
    setup: list[Statement]
    blocks: list[str]
    derived: list[int]


@dataclass
class Lowered:
    """What the C files of a scenario are printed from."""

    name: str
    scenario: object
    n: int
    nx: int
    nz: int
    ref_orders: int
    electric: bool
    variant: str
    layout: object
    values: np.ndarray  # pf[:SIZE] of the scenario
    x0: np.ndarray
    z0: np.ndarray
    weights: list[str]  # the adaptive state's names, as timeseries.csv names them
    kinds: list[str]  # each controller part's kind
    law_names: str
    dt: float
    t_final: float
    controller: Unit = field(default=None)
    plant: Unit = field(default=None)


def _law_names(p) -> str:
    out = []
    for cp in p.parts:
        owner = getattr(cp.law, "__self__", None)
        out.append(type(owner).__name__ if owner is not None else getattr(cp.law, "__qualname__", "?"))
    return " + ".join(out)


def _kinds(p) -> list[str]:
    kinds, seen = [], set()
    for j, cp in enumerate(p.parts):
        owner = getattr(cp.law, "__self__", None)
        kind = getattr(owner, "kind", "") or type(owner).__name__.lower()
        kind = re.sub(r"\W", "_", kind.split(":")[-1]).strip("_").lower() or f"part{j}"
        if kind[0].isdigit() or kind in seen:
            kind = f"part{j}_{kind}"
        seen.add(kind)
        kinds.append(kind)
    return kinds


def field_names(layout, kinds: list[str], unit: str) -> dict[str, str]:
    """Layout block -> C field name in ``unit`` ("controller" or "plant"): the arm and drive
    values by their symbols (``arm``, ``K``, ``J``), a part's values by its kind (``fl_kp``),
    the reference's and disturbance's with their prefix, the input limit ``u_max``."""
    out, taken = {}, set()
    for name in layout.blocks:
        head, _, rest = name.partition(".")
        symbol = rest.split(".")[-1]
        if rest == "arm" and (head == "plant" or unit == "controller" and head.startswith("model")):
            label = "arm" if head in ("plant", "model0") else f"{head}_arm"
        elif head == "plant":
            label = symbol if unit == "plant" else f"plant_{symbol}"
        elif head.startswith("model"):
            label = symbol if head == "model0" else f"{head}_{symbol}"
        elif head.startswith("part") and head[4:].isdigit():
            label = f"{kinds[int(head[4:])]}_{rest}"
        elif head == "saturation":
            label = "u_max"
        else:
            label = f"{head}_{rest}"
        label = re.sub(r"\W", "_", label)
        if label in taken:
            label = re.sub(r"\W", "_", name)
        taken.add(label)
        out[name] = label
    return out


def _prepare_sections(st: dict) -> dict:
    from ..engine.specialised.lanes import vector_exp

    # the compiled code uses the lanes' exp everywhere (a run equals its batch row): so does the C
    return {**st, **{k: vector_exp(st[k]) for k in ("state", "ctrl", "given", "plant", "ref_in")}}


def lower(scenario, name: str) -> Lowered:
    """Trace ``scenario`` (a loaded :class:`flexjoint.scenario.schema.Scenario`) for printing as C
    identifier ``name``."""
    from ..engine import specialised
    from ..scenario.api import prepare
    from ..engine.specialised import plan, statements, with_tau_max
    from ..engine.specialised.context import NotSpecialisable
    from ..engine.specialised.trace import TraceError
    from .newton_euler import KernelCalls

    scenario, arm, controller, reference, kwargs = prepare(scenario)
    p = plan(arm, controller, reference, kwargs.get("disturbance"), False)
    kind = scenario.controller.kind
    if p is None:
        raise InputError("controller.kind", f"{kind!r} cannot be exported to C: a piece of the loop has no traced law "
                                            "(only laws the compiled loop runs can be exported)")
    laws = _law_names(p)
    limit = kwargs.get("v_max") if arm.drive.electric else kwargs.get("tau_max")
    pf = with_tau_max(p, limit)
    variant = specialised.variant(p, pf)
    st = None
    for attempt in ((variant,) if variant == "general" else (variant, "general")):
        try:
            # switches=False: the exported parameters all stay live (a leak set to 0 at export
            # can be set again in the C struct)
            st = statements(p, attempt, pf, dynamics=None if attempt == "specialised" else KernelCalls,
                            reference_inputs=True, disturbance_inputs=True, switches=False)
            variant = attempt
            break
        except NotSpecialisable:
            continue
        except TraceError as exc:
            raise InputError("controller.kind", f"the law {laws} ({kind!r}) cannot be exported to C: {exc}") from None
    st = _prepare_sections(st)
    n, nx = p.n, p.plant_size
    z0 = np.asarray(controller.init(), dtype=float)
    weights = [f"{key}_{j + 1}_{l + 1}" for key, w in controller.unpack(np.zeros((1, z0.size))).items()
               for j in range(n) for l in range(w.shape[-1])]
    sim = scenario.simulation
    low = Lowered(name, scenario, n, nx, p.cuts[-1], st["ref_orders"], bool(st["electric"]), variant, p.layout,
                  pf[:p.layout.size].copy(), np.asarray(kwargs["x0"], dtype=float), z0, weights, _kinds(p), laws,
                  float(sim.dt), float(sim.t_final))
    try:
        low.controller = _controller_unit(st, low)
        low.plant = _plant_unit(st, low)
    except PrintError as exc:
        raise InputError("controller.kind", f"the law {laws} ({kind!r}) cannot be exported to C: {exc}") from None
    return low


def _parse(lines: list[str]) -> list[Statement]:
    return [parse(line) for line in lines]


def _unit(functions: dict[str, list[Statement]], st: dict, size: int) -> Unit:
    reads = set().union(*(s.reads for f in functions.values() for s in f)) if functions else set()
    setup = live(_parse(st["setup"]), lambda d: d in reads)
    reads |= set().union(*(s.reads for s in setup)) if setup else set()
    slots = sorted(int(m.group(1)) for m in map(_PF.match, reads) if m)
    return Unit(functions, setup, [], [k for k in slots if k >= size])


def _blocks(unit: Unit, layout) -> list[str]:
    reads = set().union(*(s.reads for f in unit.functions.values() for s in f), *(s.reads for s in unit.setup))
    used = {int(m.group(1)) for m in map(_PF.match, reads) if m}
    out = []
    for name, (offset, shape) in layout.blocks.items():
        size = int(np.prod(shape)) if shape else 1
        if any(offset <= k < offset + size for k in used):
            out.append(name)
    return out


def _controller_unit(st: dict, low: Lowered) -> Unit:
    n, nx = low.n, low.nx
    outs = [f"u_out[{i}] = u{i}" for i in range(n)]
    law = live(_parse(st["state"] + st["ctrl"] + outs), lambda d: d.startswith("u_out[") or (
        d.startswith("ds[") and int(d[3:-1]) >= nx))
    ref = live(_parse(st["ref_in"]), lambda d: d.startswith("ref_in["))
    unit = _unit({"law": law, "reference": ref}, st, st["size"])
    unit.blocks = _blocks(unit, low.layout)
    return unit


def _plant_unit(st: dict, low: Lowered) -> Unit:
    n, nx = low.n, low.nx
    rhs = live(_parse(st["state"] + st["given"] + st["plant"]), lambda d: d.startswith("ds[") and int(d[3:-1]) < nx)
    functions = {"derivatives": rhs}
    if low.electric:
        functions["currents"] = live(_parse(st["cur_out"] + [f"cur[{i}] = c0_{i}" for i in range(n)]),
                                     lambda d: d.startswith("cur["))
    unit = _unit(functions, st, st["size"])
    unit.blocks = _blocks(unit, low.layout)
    return unit

"""The C files of a scenario: the controller (``flexjoint_<name>.h/.c``) and the plant
(``flexjoint_<name>_plant.h/.c``), printed from :func:`.lower.lower`'s units by :mod:`.cprint`.

The interface is documented in docs/export.md; each header repeats it in its comments.
"""

from __future__ import annotations

import ast
import re

import numpy as np

from ..engine.specialised.cprint import CPrinter, PrintError, c_literal
from .lower import Lowered, Unit, field_names

_VERSION = None


def _version() -> str:
    global _VERSION
    if _VERSION is None:
        from importlib.metadata import PackageNotFoundError, version

        try:
            _VERSION = version("flexjoint")
        except PackageNotFoundError:  # pragma: no cover - a source tree without metadata
            _VERSION = "?"
    return _VERSION


def _pow2(printer: CPrinter):
    """``POW2[int(k) + 1074]`` (the lanes' exp's table of 2^k) as ``ldexp(1.0, k)``, exact."""

    def load(node):
        if (isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add) and isinstance(node.left, ast.Call)
                and isinstance(node.left.func, ast.Name) and node.left.func.id == "int"
                and isinstance(node.right, ast.Constant) and node.right.value == 1074):
            return f"ldexp(1.0, (int)({printer.expr(node.left.args[0])}))"
        raise PrintError(f"POW2[{ast.unparse(node) if isinstance(node, ast.AST) else node}] has no C form")

    return load


class _Fields:
    """A unit's parameter struct: layout blocks as named fields, hoisted slots as ``derived``."""

    def __init__(self, unit: Unit, low: Lowered, kind: str):
        self.names = field_names(low.layout, low.kinds, kind)
        self.blocks = unit.blocks
        self.size = low.layout.size
        self.slot: dict[int, str] = {}
        for block in unit.blocks:
            offset, shape = low.layout.blocks[block]
            count = int(np.prod(shape)) if shape else 1
            for i in range(count):
                self.slot[offset + i] = f"p->{self.names[block]}" + (f"[{i}]" if shape else "")
        for j, k in enumerate(unit.derived):
            self.slot[k] = f"p->derived[{j}]"
        self.derived = len(unit.derived)

    def __call__(self, k):
        if k not in self.slot:
            raise PrintError(f"parameter slot pf[{k}] is not in this file's parameters")
        return self.slot[k]


def _describe(block: str, shape: tuple, n: int) -> str:
    head, _, rest = block.partition(".")
    if rest == "arm":
        return (f"the packed arm (flexjoint.model.kernels.pack_arm: S_i [0, {16 * n}), joint offsets [{16 * n}, {17 * n}), "
                f"masses [{17 * n}, {18 * n}), COMs [{18 * n}, {21 * n}), inertias [{21 * n}, {30 * n}), gravity "
                f"[{30 * n}, {30 * n + 3}))")
    what = {"r": "gear ratio q = r theta", "J": "motor inertia, kg m^2", "B": "motor damping, N m s/rad",
            "K": "joint stiffness, N m/rad", "R": "armature resistance, ohm", "L": "armature inductance, H",
            "kb": "back-EMF constant, V s/rad", "km": "torque constant, N m/A"}.get(rest.split(".")[-1], "")
    if head == "saturation":
        what = "input limit: |u| <= u_max (torque N m, or voltage V on an electric drive)"
    dims = "x".join(str(s) for s in shape) if shape else "scalar"
    return f"{block} ({dims}{', row-major' if len(shape) > 1 else ''}){': ' + what if what else ''}"


def _struct(fields: _Fields, low: Lowered, typename: str, extra: list[tuple[str, int, str]]) -> list[str]:
    out = ["typedef struct {"]
    for block in fields.blocks:
        _, shape = low.layout.blocks[block]
        count = int(np.prod(shape)) if shape else 1
        decl = f"double {fields.names[block]}" + (f"[{count}]" if shape else "")
        out.append(f"    {decl};  /* {_describe(block, shape, low.n)} */")
    for name, count, comment in extra:
        out.append(f"    double {name}[{count}];  /* {comment} */")
    if fields.derived:
        out.append(f"    double derived[{fields.derived}];  /* computed from the fields above by *_prepare() */")
    if not fields.blocks and not extra and not fields.derived:
        out.append("    double unused;  /* this part has no parameters */")
    out.append(f"}} {typename};")
    return out


def _defaults(fields: _Fields, low: Lowered, extra: list[tuple[str, np.ndarray]]) -> list[str]:
    out = []
    for block in fields.blocks:
        offset, shape = low.layout.blocks[block]
        count = int(np.prod(shape)) if shape else 1
        for i in range(count):
            value = low.values[offset + i]
            out.append(f"{fields.slot[offset + i]} = {c_literal(value)};")
    for name, values in extra:
        out += [f"p->{name}[{i}] = {c_literal(v)};" for i, v in enumerate(values)]
    return out


def _body(lines: list[str], params: list[str]) -> list[str]:
    text = "\n".join(lines)
    unused = [p for p in params if not re.search(rf"\b{p}\b", text)]
    return ["    " + ln for ln in [f"(void){p};" for p in unused] + lines]


def _printer(fields: _Fields, subscripts: dict, calls: dict, names: dict | None = None) -> CPrinter:
    printer = CPrinter({"pf": fields, **subscripts}, calls, names)
    printer.subscripts["POW2"] = _pow2(printer)
    return printer


def _ne(low: Lowered, prefix: str) -> tuple[list[str], dict]:
    if low.variant != "general":
        return [], {}
    from .newton_euler import CALL, c_function

    name = f"{prefix}_mass_bias"
    return c_function(name, low.n) + [""], {CALL: name}


def _banner(low: Lowered, what: str) -> list[str]:
    sc = low.scenario
    return [f"/* {what} of flexjoint scenario '{sc.name}', generated by flexjoint {_version()} (do not edit:",
            f" * re-export instead). Controller {sc.controller.kind!r} ({low.law_names}); "
            f"{'closed-form' if low.variant == 'specialised' else 'Newton-Euler'} dynamics, {low.n} joints.",
            " * C99, <math.h> only: no allocation, no I/O, no global state. Interface: flexjoint's docs/export.md. */"]


def controller_files(low: Lowered) -> dict[str, str]:
    """``{"flexjoint_<name>.h": text, "flexjoint_<name>.c": text}``."""
    unit, n, nx, nz = low.controller, low.n, low.nx, low.nz
    pre = f"flexjoint_{low.name}"
    up = pre.upper()
    fields = _Fields(unit, low, "controller")
    ptype, stype = f"{pre}_params", f"{pre}_state"
    nref = low.ref_orders * n
    zslots = max(nz, 1)
    extra = [("initial_z", nz, "the adaptive state's initial value (copied by *_init())")] if nz else []
    state_names = ", ".join(low.weights[:6]) + (", ..." if len(low.weights) > 6 else "")
    measured = "q, q', theta, theta'" + (", i (armature currents)" if nx > 4 * n else "")
    header = _banner(low, "The controller") + [
        f"#ifndef {up}_H", f"#define {up}_H", "", "#ifdef __cplusplus", 'extern "C" {', "#endif", "",
        f"#define {up}_N {n}  /* joints */",
        f"#define {up}_NY {nx}  /* measured state y: {measured}, {n} values each */",
        f"#define {up}_NZ {nz}  /* adaptive state z{' (' + state_names + ')' if nz else ''} */",
        f"#define {up}_REF_ORDERS {low.ref_orders}  /* reference derivatives the law reads: q_ref, q_ref', ... */",
        f"#define {up}_NREF {nref}  /* reference input ref[k * N + i]: derivative k of joint i */",
        f"#define {up}_DT {c_literal(low.dt)}  /* the scenario's step, s */", "",
        *_struct(fields, low, ptype, extra), "",
        "typedef struct {", f"    double z[{zslots}];  /* the adaptive state{'' if nz else ' (none: unused)'} */",
        f"}} {stype};", "",
        f"/* The scenario's values, then {pre}_prepare(p). */",
        f"void {pre}_default_params({ptype} *p);",
        "/* The derived values (p->derived) from the fields: call it after changing a field. */",
        f"void {pre}_prepare({ptype} *p);",
        "/* The adaptive state's initial value. */",
        f"void {pre}_init(const {ptype} *p, {stype} *s);",
        f"/* The reference at time t (s): ref[k * N + i], derivative k < {up}_REF_ORDERS of joint i. */",
        f"void {pre}_reference(double t, const {ptype} *p, double ref[{up}_NREF]);",
        "/* The law itself: input u (N m, or V on an electric drive; saturated at u_max) and the adaptive",
        " * state's rate dz at time t, measured state y, reference ref and adaptive state z. */",
        f"void {pre}_law(double t, const double y[{up}_NY], const double ref[{up}_NREF], const {ptype} *p,",
        f"    const double z[], double u[{up}_N], double dz[]);",
        "/* One control period: u = law(t, y, ref, s->z), and s->z advanced over dt as flexjoint advances it",
        " * under sampled control (simulation.control_rate = 1/dt): the RK4 step with u and dz held",
        " * (zero-order hold), i.e. z + dt dz. */",
        f"void {pre}_step(double t, const double y[{up}_NY], const double ref[{up}_NREF], const {ptype} *p,",
        f"    {stype} *s, double dt, double u[{up}_N]);", "",
        "#ifdef __cplusplus", "}", "#endif", "", f"#endif  /* {up}_H */", ""]
    ne, calls = _ne(low, pre)
    law = _printer(fields, {"s": lambda k: f"y[{k}]" if k < nx else f"z[{k - nx}]",
                            "ds": lambda k: f"dz[{k - nx}]", "ref_in": lambda k: f"ref[{k}]",
                            "u_out": lambda k: f"u[{k}]"}, calls)
    ref = _printer(fields, {"ref_in": lambda k: f"ref[{k}]"}, calls)
    prep = _printer(fields, {}, calls)
    step = [f"double dz[{zslots}];", f"{pre}_law(t, y, ref, p, s->z, u, dz);"]
    if nz:
        step += [f"for (int k = 0; k < {up}_NZ; ++k) {{",
                 "    s->z[k] = s->z[k] + (dt / 6.0) * (dz[k] + 2.0 * dz[k] + 2.0 * dz[k] + dz[k]);", "}"]
    source = _banner(low, "The controller") + [
        "#include <math.h>", "", f'#include "{pre}.h"', "", *ne,
        f"void {pre}_default_params({ptype} *p)", "{",
        *_body(_defaults(fields, low, [("initial_z", low.z0)] if nz else []) + [f"{pre}_prepare(p);"], ["p"]), "}", "",
        f"void {pre}_prepare({ptype} *p)", "{", *_body(prep.statements(unit.setup), ["p"]), "}", "",
        f"void {pre}_init(const {ptype} *p, {stype} *s)", "{",
        *_body([f"for (int k = 0; k < {up}_NZ; ++k) s->z[k] = p->initial_z[k];"] if nz else ["s->z[0] = 0.0;"],
               ["p", "s"]), "}", "",
        f"void {pre}_reference(double t, const {ptype} *p, double ref[{up}_NREF])", "{",
        *_body(ref.statements(unit.functions["reference"]), ["t", "p", "ref"]), "}", "",
        f"void {pre}_law(double t, const double y[{up}_NY], const double ref[{up}_NREF], const {ptype} *p,",
        f"    const double z[], double u[{up}_N], double dz[])", "{",
        *_body(law.statements(unit.functions["law"]), ["t", "y", "ref", "p", "z", "u", "dz"]), "}", "",
        f"void {pre}_step(double t, const double y[{up}_NY], const double ref[{up}_NREF], const {ptype} *p,",
        f"    {stype} *s, double dt, double u[{up}_N])", "{", *_body(step, ["dt"]), "}", ""]
    return {f"{pre}.h": "\n".join(header), f"{pre}.c": "\n".join(source)}


def plant_files(low: Lowered) -> dict[str, str]:
    """``{"flexjoint_<name>_plant.h": text, "flexjoint_<name>_plant.c": text}``."""
    unit, n, nx = low.plant, low.n, low.nx
    pre = f"flexjoint_{low.name}_plant"
    up = pre.upper()
    fields = _Fields(unit, low, "plant")
    ptype = f"{pre}_params"
    extra = [("initial_x", nx, "the scenario's initial state (copied by *_initial_state())")]
    state = "q, q', theta, theta'" + (", i (armature currents)" if nx > 4 * n else "")
    u_is = "motor voltage v, V" if low.electric else "motor torque tau_m, N m"
    header = _banner(low, "The plant (eq. 4-5" + (", with the armature circuits)" if low.electric else ")")) + [
        f"#ifndef {up}_H", f"#define {up}_H", "", "#ifdef __cplusplus", 'extern "C" {', "#endif", "",
        f"#define {up}_N {n}  /* joints */",
        f"#define {up}_NX {nx}  /* state x: {state}, {n} values each */",
        f"#define {up}_DT {c_literal(low.dt)}  /* the scenario's step, s */", "",
        *_struct(fields, low, ptype, extra), "",
        f"/* The scenario's values, then {pre}_prepare(p). */",
        f"void {pre}_default_params({ptype} *p);",
        "/* The derived values (p->derived) from the fields: call it after changing a field. */",
        f"void {pre}_prepare({ptype} *p);",
        f"void {pre}_initial_state(const {ptype} *p, double x[{up}_NX]);",
        f"/* dx/dt at time t, state x, input u ({u_is}) and an external link-side torque phi (N m, added",
        " * to the scenario's disturbance). */",
        f"void {pre}_derivatives(double t, const double x[{up}_NX], const double u[{up}_N], const double phi[{up}_N],",
        f"    const {ptype} *p, double dx[{up}_NX]);",
        "/* One RK4 step of dt from time t, u and phi held: the step of flexjoint's compiled loop. */",
        f"void {pre}_step(double t, double x[{up}_NX], const double u[{up}_N], const double phi[{up}_N],",
        f"    const {ptype} *p, double dt);"]
    if low.electric:
        header += ["/* The armature currents (A) at state x and applied voltage u. */",
                   f"void {pre}_currents(const double x[{up}_NX], const double u[{up}_N], const {ptype} *p, "
                   f"double current[{up}_N]);"]
    header += ["", "#ifdef __cplusplus", "}", "#endif", "", f"#endif  /* {up}_H */", ""]
    ne, calls = _ne(low, pre)
    rhs = _printer(fields, {"s": lambda k: f"x[{k}]", "ds": lambda k: f"dx[{k}]", "u_given": lambda k: f"u[{k}]",
                            "phi_in": lambda k: f"phi[{k}]"}, calls)
    prep = _printer(fields, {}, calls)
    step = [f"double k1[{nx}], k2[{nx}], k3[{nx}], k4[{nx}], tmp[{nx}];", "const double half = 0.5 * dt;",
            f"{pre}_derivatives(t, x, u, phi, p, k1);",
            f"for (int i = 0; i < {nx}; ++i) tmp[i] = x[i] + half * k1[i];",
            f"{pre}_derivatives(t + half, tmp, u, phi, p, k2);",
            f"for (int i = 0; i < {nx}; ++i) tmp[i] = x[i] + half * k2[i];",
            f"{pre}_derivatives(t + half, tmp, u, phi, p, k3);",
            f"for (int i = 0; i < {nx}; ++i) tmp[i] = x[i] + dt * k3[i];",
            f"{pre}_derivatives(t + dt, tmp, u, phi, p, k4);",
            f"for (int i = 0; i < {nx}; ++i) x[i] = x[i] + (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);"]
    source = _banner(low, "The plant") + [
        "#include <math.h>", "", f'#include "{pre}.h"', "", *ne,
        f"void {pre}_default_params({ptype} *p)", "{",
        *_body(_defaults(fields, low, [("initial_x", low.x0)]) + [f"{pre}_prepare(p);"], ["p"]), "}", "",
        f"void {pre}_prepare({ptype} *p)", "{", *_body(prep.statements(unit.setup), ["p"]), "}", "",
        f"void {pre}_initial_state(const {ptype} *p, double x[{up}_NX])", "{",
        f"    for (int i = 0; i < {up}_NX; ++i) x[i] = p->initial_x[i];", "}", "",
        f"void {pre}_derivatives(double t, const double x[{up}_NX], const double u[{up}_N], const double phi[{up}_N],",
        f"    const {ptype} *p, double dx[{up}_NX])", "{",
        *_body(rhs.statements(unit.functions["derivatives"]), ["t", "x", "u", "phi", "p", "dx"]), "}", "",
        f"void {pre}_step(double t, double x[{up}_NX], const double u[{up}_N], const double phi[{up}_N],",
        f"    const {ptype} *p, double dt)", "{", *_body(step, []), "}", ""]
    if low.electric:
        cur = _printer(fields, {"s": lambda k: f"x[{k}]", "cur": lambda k: f"current[{k}]"}, calls,
                       {f"uu{i}": f"u[{i}]" for i in range(n)})
        source += [f"void {pre}_currents(const double x[{up}_NX], const double u[{up}_N], const {ptype} *p, "
                   f"double current[{up}_N])", "{",
                   *_body(cur.statements(unit.functions["currents"]), ["x", "u", "p", "current"]), "}", ""]
    return {f"{pre}.h": "\n".join(header), f"{pre}.c": "\n".join(source)}

"""A structure's statements as C: the scalar unit (single runs) and the lane unit (batches).

The same statements :mod:`.source` prints for numba (:func:`.assemble.statements`, the lanes'
exp everywhere, so a run alone equals its batch row to the bit), printed line by line and
operation by operation by :class:`flexjoint.engine.specialised.cprint.CPrinter`, around the engine of
:mod:`.ctemplates`. Each unit is self-contained C99 (``<math.h>``, ``<stdint.h>``,
``<string.h>``), so its text is all a compiled library depends on (:mod:`.cmodule` names the
library by a hash of it).

The lane unit prints the lanes' segments (:func:`.lanes.segments`: arithmetic, which the C
compiler vectorises, apart from the calls) as ``for (l = 0; l < LANES; l++)`` loops over one
workspace ``G``, in :class:`.lanes.Layout`'s places. What gcc vectorises is what it can turn
into selects: comparisons, ``and``/``or``/``not`` and conditionals print as selects of doubles
(:meth:`_Printer.expr`), 2^k in the exp without a conversion to an integer (:data:`POW2`), both
with the values they had; ``-fno-trapping-math`` (:data:`.cmodule.FLAGS`) lets it evaluate both
arms of a select.
"""

from __future__ import annotations

import ast

from .. import fused
from .cprint import CPrinter, PrintError, parse
from .lanes import LANES, Layout, exp_lines, exp_runs, segments, vector_exp

_SECTIONS = ("state", "ctrl", "given", "out", "plant")  # the recorder's outputs keep libm's, as in .source

_HEAD = r"""/* flexjoint generated closed loop (flexjoint.engine.specialised.csource; do not edit).
   {description} */
#include <math.h>
#include <stdint.h>
#include <string.h>

#define N {n}
#define NX {nx}
#define M {m}
#define SIZE {size}
#define EXTENDED {extended}
#define WSIZE {wsize}
#define W_REF {w_ref}
#define W_CUR {w_cur}
#define W_SPRING {w_spring}
#define ELECTRIC {electric}
#define NOISE_COLS {noise_cols}
#define LANES {lanes}
#define ACC_SIZE {acc_size}
{acc}

{pow2}
/* Python's (and numba's) max(a, b): a unless b is beyond */
static inline double fj_max(double a, double b) {{ return b > a ? b : a; }}

/* The hoisted parameter-only values into pf[SIZE:EXTENDED]. */
static void fj_coefficients(double *pf)
{{
{setup}
}}

/* Parameter rows (rows, EXTENDED) with pf[:SIZE] set: their hoisted values. */
void fj_extend(int64_t rows, double *pfs)
{{
    for (int64_t r = 0; r < rows; r++) fj_coefficients(pfs + r * EXTENDED);
}}
"""


#: 2^k for the lanes' exp (:c:func:`fj_pow2`), in every unit.
POW2 = r"""/* 2^j for an integral j in [-1022, 1023]: j + 1023 + 2^52 holds j + 1023 in its low bits, shifted
   into the exponent field (no conversion to an integer, which AVX2 has no vector form of) */
static inline double fj_pow2_normal(double j)
{
    const double biased = (j + 1023.0) + 4503599627370496.0;
    uint64_t bits;
    memcpy(&bits, &biased, sizeof bits);
    bits <<= 52;
    double out;
    memcpy(&out, &bits, sizeof out);
    return out;
}

/* 2^k exactly, for an integral k in [-1074, 1023]: the lanes' exp's table POW2[k + 1074]; below
   -1022 as 2^-1022 2^(k + 1022), a product of powers of two that is exact */
static inline double fj_pow2(double k)
{
    const double normal = k > -1022.0 ? k : -1022.0;
    return fj_pow2_normal(normal) * fj_pow2_normal(k - normal);
}
"""


def _acc_defines() -> str:
    names = ["ACC_TRAP", "ACC_T0", "ACC_TPREV", "ACC_E2PREV", "ACC_HEAD", "ACC_E2", "ACC_MAX_E", "ACC_MAX_U",
             "ACC_E2_PREV", "ACC_MAX_I", "ACC_VI", "ACC_VI_PREV", "ACC_U2", "ACC_U2_PREV", "ACC_I2", "ACC_I2_PREV",
             "ACC_MAX_JOINT"]
    return "\n".join(f"#define {name} {getattr(fused, name)}" for name in names)


def _indent(lines: list[str], depth: int = 1) -> list[str]:
    return ["    " * depth + line for line in lines]


class _Printer(CPrinter):
    """The statements' arrays in C: ``places`` maps an array name to ``f(index) -> C``; the lanes'
    exp table ``POW2[int(k) + 1074]`` is :c:func:`fj_pow2`."""

    def __init__(self, places: dict, names: dict | None = None):
        super().__init__({**places, "POW2": self._pow2}, names=names)

    def _pow2(self, node) -> str:
        if (isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add) and isinstance(node.left, ast.Call)
                and isinstance(node.left.func, ast.Name) and node.left.func.id == "int"
                and isinstance(node.right, ast.Constant) and node.right.value == 1074):
            return f"fj_pow2({self.expr(node.left.args[0])})"
        raise PrintError(f"POW2[{ast.unparse(node) if isinstance(node, ast.AST) else node}] has no C form")

    def expr(self, node: ast.AST) -> str:
        """As :meth:`CPrinter.expr`, with the same values, but comparisons, ``and``, ``or``,
        ``not`` and ``a if c else b`` as selects of doubles that evaluate every operand: no
        short-circuit branch, and no mix of truth types, which keep gcc from vectorising the
        lanes' loops."""
        if isinstance(node, ast.Compare):
            return self._select(self._test(node), "1.0", "0.0")
        if isinstance(node, ast.BoolOp):  # C's && and || (1.0 or 0.0), as products of truths
            truths = [self._select(self._test(v), "1.0", "0.0") for v in node.values]
            if isinstance(node.op, ast.And):
                return "(" + " * ".join(truths) + ")"
            falses = " * ".join(f"(1.0 - {t})" for t in truths)
            return f"(1.0 - {falses})"
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
            return self._select(f"({self.expr(node.operand)} == 0.0)", "1.0", "0.0")
        if isinstance(node, ast.IfExp):
            return self._select(self._test(node.test), self.expr(node.body), self.expr(node.orelse))
        return super().expr(node)

    @staticmethod
    def _select(test: str, a: str, b: str) -> str:
        return f"({test} ? {a} : {b})"

    def _test(self, node: ast.AST) -> str:
        """``node`` as a C truth value (an int): a comparison itself, any other value ``!= 0.0``
        (Python's truth of a double, NaN true)."""
        if isinstance(node, ast.Compare):
            parts = self.comparisons(node)
            return parts[0] if len(parts) == 1 else "(" + " & ".join(parts) + ")"
        return f"({self.expr(node)} != 0.0)"

    def lines(self, lines: list[str], declared: set[str] | None = None) -> list[str]:
        return self.statements([parse(line) for line in lines], declared)


def _scalar_printer(noise_cols: int) -> _Printer:
    plain = {name: (lambda name: lambda k: f"{name}[{k}]")(name) for name in ("pf", "s", "ds", "u_out", "u_given", "w")}
    return _Printer({**plain, "noise": lambda k: f"noise[row * {noise_cols} + {k[1]}]"})


def _exp_simd() -> str:
    """:c:func:`fj_exp_simd`: the lanes' exp (:func:`.lanes.exp_lines`) of ``count`` arguments in
    one ``omp simd`` loop, the same operations as the exp of every other form (each lane of a
    vector instruction rounds as its scalar form does)."""
    pr = _Printer({}, names={"fj_arg": "x[i]"})
    body = pr.lines(exp_lines("fj_e", "fj_arg"))
    return "\n".join(["/* exp(x[i]) for i < count, in vector lanes: the exps of a run of independent statements */",
                      "static inline void fj_exp_simd(int count, const double *restrict x, double *restrict y)", "{",
                      "#pragma omp simd", "    for (int i = 0; i < count; i++) {", *_indent(body, 2),
                      "        y[i] = fj_e;", "    }", "}", ""])


def _scalar_lines(pr: _Printer, lines: list[str], declared: set[str], tag: str) -> list[str]:
    """C of one section of the scalar unit: each run of consecutive exps (:func:`.lanes.exp_runs`,
    the memberships of every joint) as one call of :c:func:`fj_exp_simd`, the rest line by line."""
    out: list[str] = []
    for k, (run, chunk) in enumerate(exp_runs(lines)):
        if not run:
            out += pr.lines(vector_exp(chunk), declared)
            continue
        group = f"fj_exps_{tag}{k}"
        args = ", ".join(pr.expr(parse(f"_ = {arg}").node.value) for _, arg in chunk)
        out += [f"double {group}_in[{len(chunk)}] = {{{args}}};", f"double {group}_out[{len(chunk)}];",
                f"fj_exp_simd({len(chunk)}, {group}_in, {group}_out);"]
        for i, (name, _) in enumerate(chunk):
            c_name = pr.names.get(name, name)
            out.append(f"{c_name} = {group}_out[{i}];" if name in declared or name in pr.names
                       else f"double {c_name} = {group}_out[{i}];")
            declared.add(name)
    return out


def _sections(st: dict) -> dict:
    # the lanes' exp in the right-hand side of every form (.source does the same): a run alone
    # equals its batch row
    return {**st, **{k: vector_exp(st[k]) for k in _SECTIONS}}


def _head(st: dict, description: str, printer: _Printer) -> str:
    return _HEAD.format(description=description.replace("*/", "* /"), n=st["n"], nx=st["nx"], m=st["m"],
                        size=st["size"], extended=st["extended"], wsize=st["wsize"], w_ref=st["w_ref"],
                        w_cur=st["w_cur"], w_spring=st["w_spring"], electric=int(bool(st["electric"])),
                        noise_cols=4 * st["n"], lanes=LANES, acc_size=fused.acc_size(st["n"]), acc=_acc_defines(),
                        pow2=POW2, setup="\n".join(_indent(printer.lines(st["setup"]))))


def scalar(st: dict, description: str) -> str:
    """The C of single runs: the right-hand side, the recorder's outputs and ``fj_loop``."""
    from .ctemplates import SCALAR

    n = st["n"]
    pr = _scalar_printer(4 * n)
    declared: set[str] = set()
    body = _scalar_lines(pr, st["state"], declared, "state")
    u = [f"u{i}" for i in range(n)]
    declared |= set(u)
    rhs = ["static void fj_rhs(double t, const double *s, const double *u_given, int use_given, const double *noise,",
           "                   int64_t row, const double *pf, double *w, double *u_out, double *ds)", "{",
           *_indent(body), f"    double {', '.join(u)};", "    if (use_given) {",
           *_indent(_scalar_lines(pr, st["given"], set(declared), "given"), 2), "    } else {",
           *_indent(_scalar_lines(pr, st["ctrl"], set(declared), "ctrl"), 2), "    }",
           *_indent(_scalar_lines(pr, st["out"] + st["plant"], declared, "plant")),
           "    (void)t; (void)noise; (void)row; (void)w;", "}", "",
           "/* fj_rhs for callers outside (tests, inspection); the loop calls the static one. */",
           "void fj_rhs_call(double t, const double *s, const double *u_given, int64_t use_given, const double *noise,",
           "                 int64_t row, const double *pf, double *w, double *u_out, double *ds)",
           "{", "    fj_rhs(t, s, u_given, (int)use_given, noise, row, pf, w, u_out, ds);", "}", ""]
    ref = ["static void fj_ref_out(double t, const double *pf, double *w)", "{",
           *_indent(pr.lines(st["ref_out"])), "    (void)t; (void)pf; (void)w;", "}", ""]
    current = _Printer({**{k: (lambda k: lambda i: f"{k}[{i}]")(k) for k in ("pf", "s", "w")}},
                       names={f"uu{i}": f"u[{i}]" for i in range(n)})
    cur_lines = current.lines(st["cur_out"]) + ([f"w[{st['w_cur'] + i}] = c0_{i};" for i in range(n)]
                                               if st["electric"] else [])
    cur = ["static void fj_cur_out(const double *s, const double *u, const double *pf, double *w)", "{",
           *_indent(cur_lines), "    (void)s; (void)u; (void)pf; (void)w;", "}", ""]
    spring = ["static void fj_spring_out(const double *s, const double *pf, double *w)", "{",
              *_indent(pr.lines(st["spring_out"])), *[f"    w[{st['w_spring'] + i}] = k0_{i};" for i in range(n)],
              "    (void)pf;", "}", ""]
    return "\n".join([_head(st, description, pr), _exp_simd(), *rhs, *ref, *cur, *spring, SCALAR])


def _lane_printer(lay: Layout, state: str = "s", inputs: str = "u") -> _Printer:
    """Arrays as lane places: pf[k] at G[k LANES + l], the state, derivative and torques in their
    regions; the recorder reads the recorded state S and torques U instead (``state``,
    ``inputs``)."""
    def at(base):
        return lambda k: f"G[{base + int(k) * LANES} + l]"

    places = {"pf": at(lay.pf), "ds": at(lay.ds), "u_out": at(lay.u_out), "u_given": at(lay.u_given),
              "noise": lambda k: "0.0"}  # a batch has no measurement noise
    places["s"] = at(lay.s) if state == "s" else (lambda k: f"S[{int(k) * LANES} + l]")
    names = {} if inputs == "u" else {f"uu{i}": f"U[{i * LANES} + l]" for i in range(lay.n)}
    return _Printer(places, names=names)


def _lane_function(name: str, lines: list[str], lay: Layout) -> list[str]:
    pr = _lane_printer(lay)
    out = [f"static void {name}(double t, double *restrict G)", "{"]
    for live_in, seg, live_out in segments(lines, lay):
        out += ["#pragma omp simd", f"    for (int l = 0; l < LANES; l++) {{"]
        declared = set(live_in)
        out += [f"        double {v} = G[{lay.slot(v)} + l];" for v in live_in]
        out += _indent(pr.lines(seg, declared), 2)
        out += [f"        G[{lay.slot(v)} + l] = {v};" for v in live_out]
        out.append("    }")
    return out + ["    (void)t;", "}", ""]


def _record_lanes(st: dict, lay: Layout) -> list[str]:
    """The lanes' recorder (:func:`.lanes.record` in C): metrics only, one lane."""
    n = lay.n
    pr = _lane_printer(lay, state="S", inputs="U")
    lines = st["ref_lane"] + st["spring_out"] + (st["cur_out"] if st["electric"] else [])
    out = ["static void fj_record_lanes(int64_t k, double t, const double *S, const double *U, const double *G,",
           "                            double *acc, int l)", "{", "    const int64_t h = ACC_HEAD;",
           *_indent(pr.lines(lines)), "    double e2 = 0.0, e, u;", "    const double dt = t - acc[ACC_TPREV];"]
    for j in range(n):
        out += [f"    e = r0_{j} - S[{j * LANES} + l];", "    e2 += e * e;",
                f"    if (k > 0) acc[h + {j}] += 0.5 * (acc[h + {3 * n + j}] + e * e) * dt;",
                f"    acc[h + {3 * n + j}] = e * e;", f"    acc[h + {n + j}] = fj_max(acc[h + {n + j}], fabs(e));",
                f"    acc[h + {2 * n + j}] = fj_max(acc[h + {2 * n + j}], fabs(U[{j * LANES} + l]));",
                f"    u = U[{j * LANES} + l];",
                f"    if (k > 0) acc[h + {7 * n + j}] += 0.5 * (acc[h + {8 * n + j}] + u * u) * dt;",
                f"    acc[h + {8 * n + j}] = u * u;",
                f"    acc[h + {11 * n + j}] = fj_max(acc[h + {11 * n + j}], fabs(k0_{j}));"]
    if st["electric"]:
        out.append("    double power;")
        for j in range(n):
            out += [f"    power = U[{j * LANES} + l] * c0_{j};",
                    f"    acc[h + {4 * n + j}] = fj_max(acc[h + {4 * n + j}], fabs(c0_{j}));",
                    "    if (k > 0) {", f"        acc[h + {5 * n + j}] += 0.5 * (acc[h + {6 * n + j}] + power) * dt;",
                    f"        acc[h + {9 * n + j}] += 0.5 * (acc[h + {10 * n + j}] + c0_{j} * c0_{j}) * dt;",
                    "    }", f"    acc[h + {6 * n + j}] = power;", f"    acc[h + {10 * n + j}] = c0_{j} * c0_{j};"]
    out += ["    if (k == 0) acc[ACC_T0] = t;", "    else acc[ACC_TRAP] += 0.5 * (acc[ACC_E2PREV] + e2) * dt;",
            "    acc[ACC_E2PREV] = e2;", "    acc[ACC_TPREV] = t;", "    (void)G;", "}", ""]
    return out


def lanes(st: dict, description: str) -> str:
    """The C of batches: the right-hand side over LANES runs, the lanes' recorder, the lane RK4
    loop and ``fj_batch_lanes``."""
    from .ctemplates import LANES as DRIVER

    st = _sections(st)
    lay = Layout(st["extended"], st["m"], st["n"], st["nx"])
    body = _lane_function("fj_rhs_lanes", st["state"] + st["ctrl"] + st["out"] + st["plant"], lay)
    body += _lane_function("fj_rhs_lanes_given", st["state"] + st["given"] + st["out"] + st["plant"], lay)
    body += _record_lanes(st, lay)
    consts = [f"#define SO {lay.s}", f"#define DO {lay.ds}", f"#define GO {lay.u_given}", f"#define UO {lay.u_out}",
              f"#define GSIZE {lay.size}", ""]
    return "\n".join([_head(st, description, _scalar_printer(4 * st["n"])), *consts, *body, DRIVER])


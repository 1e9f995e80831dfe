"""The right-hand side of one structure as straight-line statements.

Each function returns lines of Python (``name = expression``, ``name += expression`` or a store
``ds[k] = ...``) that read the parameters as ``pf[k]``, the state as ``s[k]`` and the time as
``t``, with every index a literal. :mod:`.source` prints them as the scalar right-hand side and
:mod:`.lanes` as the same computation over a lane axis. Every call of ``math.cos``,
``math.sin`` or ``math.exp`` is a statement of its own, ``name = math.f(name)``, and the calls
of one stage are emitted together, so that the lane form can run them apart from the
arithmetic. The arithmetic is that of :mod:`flexjoint.fused` in the same order, so the two
paths agree to rounding.
"""

from __future__ import annotations

from ..fused import (
    COMPENSATOR,
    CONST_DIST,
    FL,
    I_DIST,
    I_DISTP,
    I_DRIVE,
    I_FP,
    I_N,
    I_NPARTS,
    I_PARTS,
    I_REF,
    I_RKIND,
    I_TABLE,
    I_TAUMAX,
    I_WIDTH,
    PD,
    SINE_DIST,
    SP,
    STEP_DIST,
)


class Derived:
    """Parameter-only values (reciprocals, ratios) computed once per parameter set into
    pf[start:], so the right-hand side multiplies instead of dividing."""

    def __init__(self, start: int):
        self.start = start
        self.exprs: dict[str, int] = {}

    def __call__(self, expr: str) -> str:
        if expr not in self.exprs:
            self.exprs[expr] = self.start + len(self.exprs)
        return f"pf[{self.exprs[expr]}]"

    @property
    def end(self) -> int:
        return self.start + len(self.exprs)

    def lines(self) -> list[str]:
        return [f"pf[{k}] = {expr}" for expr, k in self.exprs.items()]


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
    (:class:`flexjoint.closed_form.ClosedForm`) at joint angles ``q`` and rates ``dq`` (None:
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


def reference(pi, orders: int, der: Derived | None = None, prefix: str = "r") -> list[str]:
    """q_ref and its first ``orders - 1`` derivatives as ``{prefix}{k}_{i}``, as
    :func:`flexjoint.fused._reference` computes them (with ``der``, dividing by the duration
    becomes multiplying by its reciprocal)."""
    n = int(pi[I_N])
    rp, tb = int(pi[I_REF]), int(pi[I_TABLE])
    lines = []
    if pi[I_RKIND] == 0:
        big_t = f"pf[{rp + 2 * n}]"
        lines.append(f"big_t = {big_t}")
        if der is None:
            lines.append("sr = min(max(t, 0.0), big_t) / big_t")
        else:
            lines.append(f"sr = min(max(t, 0.0), big_t) * {der(f'1.0 / {big_t}')}")
        for k in range(orders):
            horner = f"pf[{tb + 8 * k + 7}]"
            for j in range(6, -1, -1):
                horner = f"({horner}) * sr + pf[{tb + 8 * k + j}]"
            if k == 0:
                lines.append(f"cr0 = {horner}")
            else:
                tk = " * ".join([big_t] * k)
                scale = f"/ ({tk})" if der is None else f"* {der(f'1.0 / ({tk})')}"
                # computed, then selected: a load inside a conditional keeps LLVM from vectorising
                lines += [f"cv{k} = ({horner}) {scale}", f"cr{k} = cv{k} if 0.0 <= t <= big_t else 0.0"]
            for i in range(n):
                base = f"pf[{rp + i}] + " if k == 0 else ""
                lines.append(f"{prefix}{k}_{i} = {base}pf[{rp + n + i}] * cr{k}")
        return lines
    lines.append(f"om = pf[{rp + 3 * n}]")
    lines += [f"arg{i} = om * t + pf[{rp + 2 * n + i}]" for i in range(n)]
    lines += [f"sn{i} = math.sin(arg{i})" for i in range(n)] + [f"cs{i} = math.cos(arg{i})" for i in range(n)]
    for i in range(n):
        lines += [f"amp{i} = pf[{rp + n + i}]", f"{prefix}0_{i} = amp{i} * sn{i} + pf[{rp + i}]"]
        if orders > 1:
            lines.append(f"{prefix}1_{i} = amp{i} * om * cs{i}")
        if orders > 2:
            lines.append(f"{prefix}2_{i} = amp{i} * (om * om) * -sn{i}")
    return lines


def _mu_p(out: str, x: str) -> list[str]:
    # flexjoint.kernels._mu_p, eq. (22)
    return [f"{out}c = min(max({x}, 0.0), 1.0)",
            f"{out} = 2.0 * {out}c * {out}c if {out}c <= 0.5 else 1.0 - 2.0 * (({out}c - 1.0) * ({out}c - 1.0))"]


def fuzzy(pi, p: int, comp: bool, der: Derived) -> list[str]:
    """Part p's adaptive fuzzy law, eq. (24)-(25) with (35) or (55), as
    :func:`flexjoint.fused._fuzzy_joint` on every joint: u_j += w_j^T psi_j and dz to ds."""
    n = int(pi[I_N])
    wd = int(pi[I_WIDTH])
    fb = int(pi[I_FP]) + 6 * wd * p
    za = 4 * n + int(pi[I_PARTS + int(pi[I_NPARTS]) + p])
    f = f"f{p}_"
    sigma = f"pf[{fb + 3 * wd + 2}]"
    lines = [f"{f}isc1 = {der(f'1.0 / pf[{fb + 3 * wd}]')}", f"{f}isc2 = {der(f'1.0 / pf[{fb + 3 * wd + 1}]')}",
             f"{f}its2 = {der(f'1.0 / (2.0 * ({sigma} * {sigma}))')}",
             f"{f}p01 = pf[{fb + 4 * wd}]", f"{f}p11 = pf[{fb + 4 * wd + 1}]",
             f"{f}leak = pf[{fb + 5 * wd}]", f"{f}bound = pf[{fb + 5 * wd + 1}]"]
    for j in range(n):
        g = f"{f}{j}_"
        if comp:
            ir = der(f"1.0 / pf[{fb + 2 * wd + j}]")
            lines += [f"{g}x1 = yt{j} - yq{j} * {ir}", f"{g}x2 = ydt{j} - yd{j} * {ir}"]
        else:
            lines += [f"{g}x1 = r0_{j} - yq{j}", f"{g}x2 = r1_{j} - yd{j}"]
        lines += [f"{g}a = {g}x1 * {f}isc1", f"{g}b = {g}x2 * {f}isc2",
                  f"{g}ea = -{g}a * {g}a * {f}its2", f"{g}eb = -{g}b * {g}b * {f}its2"]
    for j in range(n):
        lines += [f"{f}{j}_ma1 = math.exp({f}{j}_ea)", f"{f}{j}_mb1 = math.exp({f}{j}_eb)"]
    sign = "-1.0" if comp else "1.0"
    for j in range(n):
        g = f"{f}{j}_"
        zo = za + 9 * j
        lines += [f"{g}xp2 = pf[{fb + j}] * ({g}x1 * {f}p01 + {g}x2 * {f}p11)"]
        lines += _mu_p(f"{g}ma0", f"{g}a") + _mu_p(f"{g}ma2", f"-{g}a")
        lines += _mu_p(f"{g}mb0", f"{g}b") + _mu_p(f"{g}mb2", f"-{g}b")
        lines.append(f"{g}inv = 1.0 / (({g}ma0 + {g}ma1 + {g}ma2) * ({g}mb0 + {g}mb1 + {g}mb2))")
        lines += [f"{g}ia{i} = {g}ma{i} * {g}inv" for i in range(3)]
        out = "0.0"
        for i in range(3):
            for k in range(3):
                lines += [f"{g}z{3 * i + k} = s[{zo + 3 * i + k}]", f"{g}psi{3 * i + k} = {g}ia{i} * {g}mb{k}"]
                out = f"{out} + {g}z{3 * i + k} * {g}psi{3 * i + k}"
        lines.append(f"{g}out = {out}")
        lines += [f"{g}dz{m} = {sign} * ({g}xp2 * {g}psi{m}) - {f}leak * {g}z{m}" for m in range(9)]
        lines.append(f"{g}n2 = " + " + ".join(f"{g}z{m} * {g}z{m}" for m in range(9)))
        lines.append(f"{g}ow = " + " + ".join(f"{g}z{m} * {g}dz{m}" for m in range(9)))
        # the projection of the robust option: (dz - outward/|z|^2 z) where |z| >= bound
        lines.append(f"{g}pr = {g}ow / {g}n2 if ({f}bound < math.inf and {g}n2 >= {f}bound * {f}bound"
                     f" and {g}ow > 0.0) else 0.0")
        lines += [f"ds[{zo + m}] = {g}dz{m} - {g}pr * {g}z{m}" for m in range(9)]
        lines.append(f"u{j} += {g}out")
    return lines


def part(pi, p: int, code: int, dname, zeros: set, der: Derived) -> list[str]:
    """The torque of part p added to u{i} (and its dz written to ds), as :func:`fused._control`."""
    n = int(pi[I_N])
    wd = int(pi[I_WIDTH])
    fb = int(pi[I_FP]) + 6 * wd * p
    lines = []
    if code in (FL, SP):
        for i in range(n):
            lines.append(f"v{p}_{i} = r2_{i} + pf[{fb + wd + i}] * (r1_{i} - yd{i}) + pf[{fb + i}] * (r0_{i} - yq{i})")
        for i in range(n):
            dv = " + ".join(f"{dname('D', i, k)} * v{p}_{k}" for k in range(n) if dname("D", i, k) not in zeros)
            r = f"rr{p}_{i}"
            lines.append(f"{r} = pf[{fb + 2 * wd + i}]")
            jr = der(f"pf[{fb + 3 * wd + i}] / pf[{fb + 2 * wd + i}]")
            br = der(f"pf[{fb + 4 * wd + i}] / pf[{fb + 2 * wd + i}]")
            ui = f"{r} * (({dv or '0.0'}) + {dname('h', i)}) + {jr} * v{p}_{i} + {br} * yd{i}"
            if code == SP:
                ui = f"({ui}) + {r} * pf[{fb + 5 * wd + i}] * (yd{i} - {r} * ydt{i})"
            lines.append(f"u{i} += {ui}")
    elif code == PD:
        for i in range(n):
            r = f"rr{p}_{i}"
            lines += [f"{r} = pf[{fb + 2 * wd + i}]",
                      f"u{i} += {r} * (pf[{fb + i}] * (r0_{i} + gh{i} * {der(f'1.0 / pf[{fb + 5 * wd + i}]')} - {r} * yt{i})"
                      f" - pf[{fb + wd + i}] * {r} * ydt{i} + gh{i})"]
    else:
        lines += fuzzy(pi, p, code == COMPENSATOR, der)
    return lines


def saturation(pi) -> list[str]:
    n, tm = int(pi[I_N]), int(pi[I_TAUMAX])
    return [f"u{i} = min(max(u{i}, -pf[{tm + i}]), pf[{tm + i}])" for i in range(n)]


def plant(pi, hname, der: Derived) -> list[str]:
    """Eq. (4)-(5) but the link accelerations: ds[:n] = q', ds[2n:3n] = theta', ds[3n:4n] =
    theta'' and the right-hand side b{i} = K (r theta - q) - h - disturbance of D q'' = b."""
    n = int(pi[I_N])
    dr, dk, dp = int(pi[I_DRIVE]), int(pi[I_DIST]), int(pi[I_DISTP])
    lines = []
    if dk == SINE_DIST:
        lines += [f"da{i} = 2.0 * math.pi * pf[{dp + n + 1}] * t + pf[{dp + n + 2}]" for i in range(n)]
        lines += [f"dsn{i} = math.sin(da{i})" for i in range(n)]
    for i in range(n):
        phi = "0.0"
        if dk == CONST_DIST:
            phi = f"pf[{dp + i}]"
        elif dk == STEP_DIST:
            lines += [f"dampl{i} = pf[{dp + i}]", f"dstart{i} = pf[{dp + n}]"]
            phi = f"(dampl{i} if t >= dstart{i} else 0.0)"
        elif dk == SINE_DIST:
            phi = f"pf[{dp + i}] * dsn{i}"
        lines += [f"rd{i} = pf[{dr + i}]", f"spring{i} = pf[{dr + 3 * n + i}] * (rd{i} * th{i} - q{i})",
                  f"b{i} = spring{i} - {hname(i)} - {phi}", f"ds[{i}] = dq{i}", f"ds[{2 * n + i}] = dth{i}",
                  f"ds[{3 * n + i}] = (u{i} - pf[{dr + 2 * n + i}] * dth{i} - rd{i} * spring{i})"
                  f" * {der(f'1.0 / pf[{dr + n + i}]')}"]
    return lines


def solve(n: int, dname, zeros: set, b: str) -> list[str]:
    """ds[n + i] = (D^-1 b)_i by Cholesky, as :func:`flexjoint.kernels.solve_flat`; D's
    structural zeros, and the factor entries they make zero, are left out."""
    lines = []
    nonzero = set()
    for i in range(n):
        for j in range(i + 1):
            terms = [f" - l{i}{k} * l{j}{k}" for k in range(j) if f"l{i}{k}" in nonzero and f"l{j}{k}" in nonzero]
            first = dname("D", i, j)
            if first in zeros and not terms:
                continue
            acc = ("0.0" if first in zeros else first) + "".join(terms)
            nonzero.add(f"l{i}{j}")
            lines.append(f"l{i}{j} = math.sqrt({acc})" if i == j else f"l{i}{j} = ({acc}) / l{j}{j}")
    for i in range(n):
        acc = f"{b}{i}" + "".join(f" - l{i}{k} * zf{k}" for k in range(i) if f"l{i}{k}" in nonzero)
        lines.append(f"zf{i} = ({acc}) / l{i}{i}")
    for i in range(n - 1, -1, -1):
        acc = f"zf{i}" + "".join(f" - l{k}{i} * zb{k}" for k in range(i + 1, n) if f"l{k}{i}" in nonzero)
        lines.append(f"zb{i} = ({acc}) / l{i}{i}")
    return lines + [f"ds[{n + i}] = zb{i}" for i in range(n)]


__all__ = ["Derived", "coefficients", "dynamics", "fuzzy", "part", "plant", "reference", "saturation", "solve"]

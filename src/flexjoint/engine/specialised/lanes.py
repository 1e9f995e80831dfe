"""The right-hand side and RK4 loop over a lane axis: LANES runs advanced together, in SIMD.

A batch of parameter variants is the same arithmetic on different numbers, which is what vector
units do. The statements of :mod:`.rhs` are printed as loops over ``l in range(LANES)``, each
value of run ``l`` at ``G[offset + l]`` of one flat workspace ``G`` (parameters, state in,
derivative out, torques, and a slot for every value that crosses from one loop to the next),
every offset a literal. LLVM vectorises such loops, but not the calls of ``math.cos`` and
``math.sin`` (numba has no vector math library here: SVML is absent), so the statements are
cut into segments: arithmetic loops, which vectorise, and loops of calls, which stay scalar.
``math.exp`` (the fuzzy memberships, six per right-hand side) is replaced by a polynomial that
vectorises (:func:`_exp_lines`), within 2 ulp of libm's; everything else is the scalar code's
arithmetic, without fast-math.

:func:`driver` is the RK4 loop of :func:`flexjoint.engine.fused._loop` per lane (same stages, same
output samples and metrics of :func:`flexjoint.engine.fused._record`, the same stop on a non-finite
or too large state, lane by lane), and a batch driver that runs groups of LANES in threads.
"""

from __future__ import annotations

import math
import re

from ..fused import ACC_E2PREV, ACC_HEAD, ACC_T0, ACC_TPREV, ACC_TRAP
from ...util.fma import FUSED
from .trace import CALLS

LANES = 8
_CALL = re.compile(rf"^(\w+) = math\.({'|'.join(sorted(CALLS - {'exp'}))})\(([\w, ]+)\)$")
_EXP = re.compile(r"^(\w+) = math\.exp\((\w+)\)$")
_NAME = re.compile(r"\b([A-Za-z_]\w*)\b")
_KEYWORDS = {"if", "else", "and", "or", "not", "math", "min", "max", "abs", "inf", "pi", "sqrt", "cos", "sin", "exp",
             "t", "pf", "s", "ds", "u_given", "u_out", "noise", "row", "G", "l", "True", "False", "floor", "int",
             "POW2", "fma"}


_TAYLOR = [1.0 / math.factorial(j) for j in range(14)]


def _exp_lines(out: str, x: str, fused: bool) -> list[str]:
    """``out = exp(x)`` for x <= 709 as arithmetic that vectorises: x = k ln2 + r (Cody-Waite,
    |r| <= ln2 / 2), exp(r) by its Taylor polynomial of degree 13 (truncation below 1e-17),
    times 2^k from the table POW2. Within 2 ulp of libm (tests/test_specialised.py); below -745
    it gives 2^-1074 instead of 0, and NaN stays NaN. ``fused``: Horner's steps and the
    reduction as fused multiply-adds (:mod:`flexjoint.util.fma`)."""
    r = f"{out}_r"
    if fused:
        poly = _estrin(out, r)
    else:
        poly = repr(_TAYLOR[13])
        for c in reversed(_TAYLOR[:13]):
            poly = f"({poly}) * {r} + {c!r}"
    reduce = (f"{r} = fma({out}_k, -1.9082149292705877e-10, fma({out}_k, -0.6931471803691238, {out}_x))" if fused
              else f"{r} = ({out}_x - {out}_k * 0.6931471803691238) - {out}_k * 1.9082149292705877e-10")
    return [f"{out}_x = max({x}, -745.0)",
            f"{out}_k = math.floor({out}_x * 1.4426950408889634 + 0.5)",
            f"{out}_k = {out}_k if {out}_k >= -1074.0 else -1074.0",  # NaN too: the index stays in the table
            f"{out}_k = {out}_k if {out}_k <= 1023.0 else 1023.0",
            reduce,
            *([f"{out}_r2 = {r} * {r}", f"{out}_r4 = {out}_r2 * {out}_r2", f"{out}_r8 = {out}_r4 * {out}_r4"]
              if fused else []),
            f"{out} = ({poly}) * POW2[int({out}_k) + 1074]"]


def _estrin(out: str, r: str) -> str:
    """The Taylor polynomial of :func:`_exp_lines` in Estrin's scheme with fused multiply-adds:
    pairs c_2j + c_2j+1 r, then pairs of those times r^2, r^4, r^8: a chain of 5 operations
    instead of Horner's 13, so the memberships' exps overlap in a run alone."""
    terms = [f"fma({_TAYLOR[j + 1]!r}, {r}, {_TAYLOR[j]!r})" for j in range(0, 14, 2)]
    for power in ("r2", "r4", "r8"):
        terms = [f"fma({terms[j + 1]}, {out}_{power}, {terms[j]})" if j + 1 < len(terms) else terms[j]
                 for j in range(0, len(terms), 2)]
    return terms[0]


def exp_lines(out: str, x: str) -> list[str]:
    """``out = exp(x)`` as the lines of :func:`_exp_lines`, fused where the tracer fuses."""
    return _exp_lines(out, x, FUSED)


def exp_runs(lines: list[str]) -> list[tuple[bool, list]]:
    """``lines`` cut into chunks: (True, [(name, argument), ...]) for each run of two or more
    consecutive ``name = math.exp(argument)`` lines none of which reads another's result, and
    (False, lines) for the rest, in order."""
    out: list[tuple[bool, list]] = []
    i = 0
    while i < len(lines):
        run = []
        while i + len(run) < len(lines) and (m := _EXP.match(lines[i + len(run)])) \
                and all(m.group(2) != name for name, _ in run):
            run.append((m.group(1), m.group(2)))
        if len(run) >= 2:
            out.append((True, run))
            i += len(run)
            continue
        if out and not out[-1][0]:
            out[-1][1].append(lines[i])
        else:
            out.append((False, [lines[i]]))
        i += 1
    return out


def vector_exp(lines: list[str]) -> list[str]:
    """``lines`` with every ``name = math.exp(arg)`` replaced by :func:`_exp_lines`, fused where
    the tracer fuses (:data:`flexjoint.util.fma.FUSED`)."""
    out = []
    for line in lines:
        m = _EXP.match(line)
        out += _exp_lines(m.group(1), m.group(2), FUSED) if m else [line]
    return out


def _segments(lines: list[str]) -> list[tuple[bool, list[str]]]:
    out: list[tuple[bool, list[str]]] = []
    for line in lines:
        call = bool(_CALL.match(line))
        if out and out[-1][0] == call:
            out[-1][1].append(line)
        else:
            out.append((call, [line]))
    return out


def _split(line: str) -> tuple[str | None, str]:
    """(assigned name or None for a store, right-hand side)."""
    m = re.match(r"^(\w+) \+?= (.*)$", line)
    if m:
        return m.group(1), (m.group(1) + " + " + m.group(2)) if " += " in line else m.group(2)
    return None, line.split(" = ", 1)[1]


def _reads(expr: str) -> set[str]:
    expr = re.sub(r"\b(pf|s|u_given)\[\d+\]", "", expr)
    expr = re.sub(r"\bnoise\[row, \d+\]", "", expr)
    expr = re.sub(r"\d+\.\d*(e[-+]?\d+)?|\d+e[-+]?\d+", "", expr)
    return {name for name in _NAME.findall(expr) if name not in _KEYWORDS and not name[0].isdigit()}


class Layout:
    """Offsets of the regions of the lane workspace ``G`` (each entry is LANES wide)."""

    def __init__(self, extended: int, m: int, n: int, nx: int | None = None):
        self.extended, self.m, self.n = extended, m, n
        self.nx = 4 * n if nx is None else nx  # the plant's share of the state
        self.pf = 0
        self.s = extended * LANES
        self.ds = self.s + m * LANES
        self.u_given = self.ds + m * LANES
        self.u_out = self.u_given + n * LANES
        self.slots: dict[str, int] = {}
        self.scratch = self.u_out + n * LANES

    def slot(self, name: str) -> int:
        if name not in self.slots:
            self.slots[name] = len(self.slots)
        return self.scratch + self.slots[name] * LANES

    @property
    def size(self) -> int:
        return self.scratch + len(self.slots) * LANES


def _lane(expr: str, lay: Layout) -> str:
    expr = re.sub(r"\bpf\[(\d+)\]", lambda m: f"G[{lay.pf + int(m.group(1)) * LANES} + l]", expr)
    expr = re.sub(r"\bs\[(\d+)\]", lambda m: f"G[{lay.s + int(m.group(1)) * LANES} + l]", expr)
    expr = re.sub(r"\bu_given\[(\d+)\]", lambda m: f"G[{lay.u_given + int(m.group(1)) * LANES} + l]", expr)
    return re.sub(r"\bnoise\[row, \d+\]", "0.0", expr)  # a batch has no measurement noise


def _store(line: str, lay: Layout) -> str:
    m = re.match(r"^(ds|u_out)\[(\d+)\] = (.*)$", line)
    base = lay.ds if m.group(1) == "ds" else lay.u_out
    return f"G[{base + int(m.group(2)) * LANES} + l] = {_lane(m.group(3), lay)}"


def segments(lines: list[str], lay: Layout) -> list[tuple[list[str], list[str], list[str]]]:
    """``lines`` (with the lanes' exp) cut into segments of arithmetic and of calls: per segment
    (the names it reads from earlier segments, its lines, the names later segments read), each
    crossing name given a slot of ``lay``."""
    segs = _segments(vector_exp(lines))
    defined_in: list[set[str]] = []
    read_in: list[set[str]] = []
    for _, seg in segs:
        defs, reads = set(), set()
        for line in seg:
            target, expr = _split(line)
            reads |= _reads(expr) - defs
            if target is not None:
                defs.add(target)
        defined_in.append(defs)
        read_in.append(reads)
    out = []
    for k, (_, seg) in enumerate(segs):
        live_in = sorted(v for v in read_in[k] if any(v in d for d in defined_in[:k]))
        later = set().union(*read_in[k + 1:]) if k + 1 < len(segs) else set()
        live_out = sorted(v for v in defined_in[k] if v in later)
        for v in live_in + live_out:
            lay.slot(v)
        out.append((live_in, seg, live_out))
    return out


def function(name: str, lines: list[str], lay: Layout) -> list[str]:
    """``def name(t, G)``: ``lines`` (statements of :mod:`.rhs`) for every lane, segment by segment."""
    out = ['@njit(cache=True, error_model="numpy")', f"def {name}(t, G):"]
    for live_in, seg, live_out in segments(lines, lay):
        out.append(f"    for l in range({LANES}):")
        out += [f"        {v} = G[{lay.slot(v)} + l]" for v in live_in]
        for line in seg:
            if line.startswith(("ds[", "u_out[")):
                out.append("        " + _store(line, lay))
            else:
                target, _ = _split(line)
                op = " += " if " += " in line else " = "
                out.append(f"        {target}{op}{_lane(line.split(op, 1)[1], lay)}")
        out += [f"        G[{lay.slot(v)} + l] = {v}" for v in live_out]
    return out + ["    return 0", "", ""]


def record(reference_lines: list[str], lay: Layout, spring_lines: list[str],
           current_lines: list[str] | None = None) -> list[str]:
    """``_record_lanes(k_out, t, S, U, G, ACC, lane)``: :func:`flexjoint.engine.fused._record` (metrics
    only) for one lane; ``spring_lines`` give the joint torques ``k0_{j}`` and ``current_lines``
    (an electric drive's ``c0_{j}``, the applied voltage as ``uu{j}``) add its current and energy
    metrics. Both read the recorded state S (the workspace holds a stage's state at a runaway's
    last sample)."""
    n = lay.n
    out = ['@njit(cache=True, error_model="numpy")', "def _record_lanes(k, t, S, U, G, acc, l):"]
    out += ["    " + (f"{ln.split(' = ', 1)[0]} = {_lane(ln.split(' = ', 1)[1], lay)}") for ln in reference_lines]
    for ln in [*spring_lines, *(current_lines or ())]:
        target, expr = ln.split(" = ", 1)
        expr = re.sub(r"\buu(\d+)\b", lambda m: f"U[{int(m.group(1)) * LANES} + l]", expr)
        expr = re.sub(r"\bs\[(\d+)\]", lambda m: f"S[{int(m.group(1)) * LANES} + l]", expr)
        out.append(f"    {target} = {_lane(expr, lay)}")
    out += [f"    h = {ACC_HEAD}", "    e2 = 0.0", f"    dt = t - acc[{ACC_TPREV}]"]
    for j in range(n):
        out += [f"    e = r0_{j} - S[{j * LANES} + l]", "    e2 += e * e",
                "    if k > 0:", f"        acc[h + {j}] += 0.5 * (acc[h + {3 * n + j}] + e * e) * dt",
                f"    acc[h + {3 * n + j}] = e * e", f"    acc[h + {n + j}] = max(acc[h + {n + j}], abs(e))",
                f"    acc[h + {2 * n + j}] = max(acc[h + {2 * n + j}], abs(U[{j * LANES} + l]))",
                f"    u = U[{j * LANES} + l]", "    if k > 0:",
                f"        acc[h + {7 * n + j}] += 0.5 * (acc[h + {8 * n + j}] + u * u) * dt",
                f"    acc[h + {8 * n + j}] = u * u",
                f"    acc[h + {11 * n + j}] = max(acc[h + {11 * n + j}], abs(k0_{j}))"]
    if current_lines is not None:
        for j in range(n):
            out += [f"    power = U[{j * LANES} + l] * c0_{j}",
                    f"    acc[h + {4 * n + j}] = max(acc[h + {4 * n + j}], abs(c0_{j}))",
                    "    if k > 0:", f"        acc[h + {5 * n + j}] += 0.5 * (acc[h + {6 * n + j}] + power) * dt",
                    f"        acc[h + {9 * n + j}] += 0.5 * (acc[h + {10 * n + j}] + c0_{j} * c0_{j}) * dt",
                    f"    acc[h + {6 * n + j}] = power", f"    acc[h + {10 * n + j}] = c0_{j} * c0_{j}"]
    out += ["    if k == 0:", f"        acc[{ACC_T0}] = t", "    else:",
            f"        acc[{ACC_TRAP}] += 0.5 * (acc[{ACC_E2PREV}] + e2) * dt",
            f"    acc[{ACC_E2PREV}] = e2", f"    acc[{ACC_TPREV}] = t", "    return 0", "", ""]
    return out


_DRIVER = '''
@njit(cache=True, error_model="numpy")
def _group(S0, dt, steps, every, hold, max_state, G, ACC, ENDS):
    """flexjoint.engine.fused._loop (metrics only) for LANES runs at once; S0 (LANES, M), G holds their
    parameters, ACC (LANES, A) and ENDS (LANES, 4) get their metrics and ends."""
    S = np.empty(M * LANES)
    K = np.empty(4 * M * LANES)  # the four stages' derivatives, one after the other
    TMP = np.empty(M * LANES)
    U = np.zeros(N * LANES)
    UH = np.zeros(N * LANES)
    DZH = np.zeros((M - NX) * LANES + 1)
    alive = np.ones(LANES, dtype=np.bool_)
    KEEP = np.ones(LANES, dtype=np.bool_)
    NAN = np.zeros(LANES)
    TOP = np.zeros(LANES)
    k_out = np.zeros(LANES, dtype=np.int64)
    for l in range(LANES):
        for i in range(M):
            S[i * LANES + l] = S0[l, i]
    ACC[:] = 0.0
    half = 0.5 * dt
    k = 0
    # copies are written out as loops: numba's slice assignment goes through a temporary array,
    # and a copy helper measured 20 % slower than the loops inline
    for k in range(steps + 1):
        t = k * dt
        if hold > 0:
            if k % hold == 0:
                for i in range(M * LANES):
                    G[SO + i] = S[i]
                _rhs_lanes(t, G)
                for i in range(N * LANES):
                    UH[i] = G[UO + i]
                for i in range((M - NX) * LANES):
                    DZH[i] = G[DO + NX * LANES + i]
            for i in range(M * LANES):
                G[SO + i] = S[i]
            for i in range(N * LANES):
                G[GO + i] = UH[i]
            _rhs_lanes_given(t, G)
            for i in range(NX * LANES):
                K[i] = G[DO + i]
            for i in range((M - NX) * LANES):
                K[NX * LANES + i] = DZH[i]
            for i in range(N * LANES):
                U[i] = UH[i]
        else:
            for i in range(M * LANES):
                G[SO + i] = S[i]
            _rhs_lanes(t, G)
            for i in range(M * LANES):
                K[i] = G[DO + i]
            for i in range(N * LANES):
                U[i] = G[UO + i]
        if k % every == 0:
            for l in range(LANES):
                if alive[l]:
                    _record_lanes(k_out[l], t, S, U, G, ACC[l], l)
                    k_out[l] += 1
        if k == steps:
            break
        for stage in range(3):
            h = half if stage < 2 else dt
            kin = stage * M * LANES
            kout = kin + M * LANES
            for i in range(M * LANES):
                G[SO + i] = S[i] + h * K[kin + i]
            if hold > 0:
                for i in range(N * LANES):
                    G[GO + i] = UH[i]
                _rhs_lanes_given(t + h, G)
                for i in range(NX * LANES):
                    K[kout + i] = G[DO + i]
                for i in range((M - NX) * LANES):
                    K[kout + NX * LANES + i] = DZH[i]
            else:
                _rhs_lanes(t + h, G)
                for i in range(M * LANES):
                    K[kout + i] = G[DO + i]
        for i in range(M * LANES):
            TMP[i] = S[i] + (dt / 6.0) * (K[i] + 2.0 * K[M * LANES + i] + 2.0 * K[2 * M * LANES + i]
                                           + K[3 * M * LANES + i])
        # per lane, as fused._loop: any non-finite entry (v - v is NaN), and the largest finite
        # |entry| of the plant state; in loops over lanes, which vectorise
        for l in range(LANES):
            NAN[l] = 0.0
            TOP[l] = 0.0
        for i in range(M):
            for l in range(LANES):
                v = TMP[i * LANES + l]
                NAN[l] += v - v
                a = abs(v)
                a = a if a < math.inf else 0.0
                if i < NX:
                    TOP[l] = a if a > TOP[l] else TOP[l]
        running = False
        for l in range(LANES):
            if not alive[l]:
                KEEP[l] = False
                continue
            bad = 0 if NAN[l] == 0.0 else 1
            top = TOP[l]
            if bad == 0 and top > max_state:
                bad = 2
            KEEP[l] = bad == 0
            if bad:
                if k % every != 0:
                    _record_lanes(k_out[l], t, S, U, G, ACC[l], l)
                    k_out[l] += 1
                ENDS[l, 0], ENDS[l, 1], ENDS[l, 2], ENDS[l, 3] = k_out[l], k, bad, top
                alive[l] = False
            else:
                running = True
        for i in range(M):
            for l in range(LANES):
                S[i * LANES + l] = TMP[i * LANES + l] if KEEP[l] else S[i * LANES + l]
        if not running:
            break
    for l in range(LANES):
        if alive[l]:
            ENDS[l, 0], ENDS[l, 1], ENDS[l, 2], ENDS[l, 3] = k_out[l], k, 0, 0.0
    return 0


@njit(cache=True, parallel=True, error_model="numpy")
def _batch_lanes(s0s, dt, steps, every, hold, max_state, pfs, accs, ends):
    """Runs b = 0 .. B-1 (parameters pfs[b] with their coefficients, see ``extend``), LANES at a
    time in SIMD and the groups in parallel threads; as flexjoint.engine.fused._batch."""
    count = s0s.shape[0]
    groups = (count + LANES - 1) // LANES
    for g in prange(groups):
        G = np.zeros(GSIZE)
        S0 = np.empty((LANES, M))
        ACC = np.zeros((LANES, accs.shape[1]))
        ENDS = np.zeros((LANES, 4))
        for l in range(LANES):
            b = min(g * LANES + l, count - 1)  # a short last group repeats its last run
            S0[l] = s0s[b]
            for j in range(EXTENDED):
                G[j * LANES + l] = pfs[b, j]
        _group(S0, dt, steps, every, hold, max_state, G, ACC, ENDS)
        for l in range(LANES):
            b = g * LANES + l
            if b < count:
                accs[b] = ACC[l]
                ends[b] = ENDS[l]
'''


def driver(lay: Layout) -> list[str]:
    """The lane RK4 loop and the batch driver, with this structure's sizes as constants."""
    consts = [f"LANES = {LANES}", f"M = {lay.m}", f"N = {lay.n}", f"NX = {lay.nx}", f"SO = {lay.s}",
              f"DO = {lay.ds}", f"GO = {lay.u_given}", f"UO = {lay.u_out}", f"GSIZE = {lay.size}"]
    return consts + _DRIVER.splitlines()

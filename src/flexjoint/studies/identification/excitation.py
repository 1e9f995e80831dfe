"""Excitation design: a Fourier trajectory that makes the identification regressor well
conditioned, within the arm's joint, speed and torque limits (Swevers et al., IEEE Trans.
Robotics and Automation 13(5), 1997; Gautier & Khalil, IJRR 11(4), 1992).

The trajectory is ``reference.kind = "fourier"`` (:class:`flexjoint.model.reference.Fourier`), H
harmonics per joint over one period, constrained to start (and so end every period) at rest
with zero acceleration at the scenario's start pose: a_1 = -sum_k k a_k and b_1 = -sum_k k^2 b_k
over k >= 2, and the offset puts q(0) at the pose. The free coefficients minimise the condition
number of the regressor of :mod:`.linear` sampled over a period, each column scaled by the
scenario's value of its parameter (so a column is that parameter's share of the torques, N m)
and the link equation seen at the motor (times r): the condition number is small when every
parameter moves the torques as much as the largest does. The drive's motion comes from the
link trajectory through the springs, theta = (q + tau_link / K) / r, differentiated exactly over
the period (FFT). :func:`scipy.optimize.minimize` (SLSQP) runs from several seeded random starts
scaled into the limits; every limit is a constraint on the sampled period.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...util.errors import InputError
from ...model.arm import FlexibleArm
from ...model.reference import Fourier
from .regressor import base_parameters, link_torques, regressor, standard_parameters

#: Samples per period where the regressor and the limits are evaluated.
SAMPLES = 128
#: Defaults where the arm gives no limit: excursion from the start pose (rad) and speed (rad/s).
Q_RANGE = 1.0
DQ_MAX = 2.0
#: Fraction of each position range kept free at its ends.
MARGIN = 0.05


def _spectral(x: np.ndarray, period: float, order: int) -> np.ndarray:
    """The ``order``-th time derivative of samples of a periodic signal over one period (axis 0)."""
    m = x.shape[0]
    w = 2.0 * np.pi * np.fft.rfftfreq(m, d=period / m)
    return np.fft.irfft(np.fft.rfft(x, axis=0) * ((1j * w) ** order)[:, None], n=m, axis=0)


@dataclass(frozen=True)
class _Setup:
    arm: FlexibleArm
    start: np.ndarray
    period: float
    harmonics: int
    lower: np.ndarray
    upper: np.ndarray
    dq_max: np.ndarray
    tau_max: np.ndarray | None
    links: bool


class _Design:
    """The regressor and the limits of a coefficient vector, cached by vector."""

    def __init__(self, setup: _Setup):
        self.s = setup
        n, h = setup.arm.n, setup.harmonics
        self.t = np.arange(SAMPLES) * setup.period / SAMPLES
        self.k = np.arange(1, h + 1)
        self.w = 2.0 * np.pi / setup.period
        self.cache: dict = {}
        self.evaluations = 0
        self.base = base_parameters(setup.arm.rigid) if setup.links else None
        if self.base is not None:
            self.beta = self.base.of(standard_parameters(setup.arm.rigid))
        self.shape = (n, h - 1)

    def reference(self, x: np.ndarray) -> Fourier:
        n, h = self.s.arm.n, self.s.harmonics
        a = np.zeros((n, h))
        b = np.zeros((n, h))
        free = x.reshape(2, n, h - 1)
        a[:, 1:], b[:, 1:] = free[0], free[1]
        a[:, 0] = -(a[:, 1:] * self.k[1:]).sum(axis=1)
        b[:, 0] = -(b[:, 1:] * self.k[1:] ** 2).sum(axis=1)
        return Fourier(self.s.start - b.sum(axis=1), a, b, self.s.period)

    def evaluate(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        key = x.tobytes()
        if key in self.cache:
            return self.cache[key]
        self.evaluations += 1
        s, arm = self.s, self.s.arm
        d = arm.drive
        ref = self.reference(x)
        phase = np.outer(self.t, self.k * self.w)  # (M, H)
        sin, cos = np.sin(phase), np.cos(phase)
        q = ref.offset + sin @ ref.sin.T + cos @ ref.cos.T
        kw = self.k * self.w
        dq = (cos * kw) @ ref.sin.T - (sin * kw) @ ref.cos.T
        ddq = -(sin * kw**2) @ ref.sin.T - (cos * kw**2) @ ref.cos.T
        tau_link = link_torques(arm.rigid, q, dq, ddq)
        delta = tau_link / d.K
        dth = (dq + _spectral(delta, s.period, 1)) / d.r
        ddth = (ddq + _spectral(delta, s.period, 2)) / d.r
        r = d.r
        blocks = []
        for i in range(arm.n):  # motor rows, then link rows at the motor (times r), in N m
            motor = np.zeros((SAMPLES, 3 * arm.n))
            motor[:, 3 * i:3 * i + 3] = np.column_stack([d.J[i] * ddth[:, i], d.B[i] * dth[:, i], r[i] * tau_link[:, i]])
            link = np.zeros((SAMPLES, 3 * arm.n))
            link[:, 3 * i + 2] = r[i] * tau_link[:, i]
            blocks.append((motor, link))
        rows = [m for m, _ in blocks] + [lk for _, lk in blocks]
        a = np.vstack(rows)
        if self.base is not None:
            yb = self.base.columns(regressor(arm.rigid, q, dq, ddq)) * self.beta  # (M, n, b)
            extra = np.zeros((a.shape[0], self.base.size))
            for i in range(arm.n):
                rows_i = slice((arm.n + i) * SAMPLES, (arm.n + i + 1) * SAMPLES)
                extra[rows_i] = -r[i] * yb[:, i, :]
            a = np.hstack([a, extra])
        sv = np.linalg.svd(a, compute_uv=False)
        cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else np.inf
        tau_m = d.J * ddth + d.B * dth + r * tau_link
        span = s.upper - s.lower
        limits = [(s.upper - q.max(axis=0)) / span, (q.min(axis=0) - s.lower) / span,
                  1.0 - np.abs(dq).max(axis=0) / s.dq_max]
        if s.tau_max is not None:
            limits.append(1.0 - np.abs(tau_m).max(axis=0) / s.tau_max)
        out = (cond, np.concatenate(limits))
        if len(self.cache) > 512:
            self.cache.clear()
        self.cache[key] = out
        return out

    def within(self, x: np.ndarray, samples: int = 8192) -> bool:
        """Position and speed inside the limits on a fine grid of the period (between the
        design's samples a peak can rise by about (pi H / M)^2 / 2 of itself)."""
        ref = self.reference(x)
        t = np.arange(samples) * self.s.period / samples
        phase = np.outer(t, self.k * self.w)
        sin, cos = np.sin(phase), np.cos(phase)
        q = ref.offset + sin @ ref.sin.T + cos @ ref.cos.T
        dq = (cos * self.k * self.w) @ ref.sin.T - (sin * self.k * self.w) @ ref.cos.T
        return bool(np.all(q <= self.s.upper) and np.all(q >= self.s.lower) and np.all(np.abs(dq) <= self.s.dq_max))


@dataclass(frozen=True)
class Excitation:
    """A designed excitation: the scenario that runs it and how well it conditions the regressor.

    Attributes
    ----------
    scenario : Scenario
        The input scenario with ``reference.kind = "fourier"`` and ``simulation.t_final`` =
        ``periods`` periods.
    reference : Fourier
    condition_number : float
        Of the regressor at the design (see the module docstring).
    start_condition : float
        The best random start's, before the optimizer.
    limits : dict
        lower, upper (rad), dq_max (rad/s), tau_max (N m or None) per joint.
    evaluations : int
        Regressor evaluations.
    wall_time : float
        s.
    """

    scenario: object
    reference: Fourier
    condition_number: float
    start_condition: float
    limits: dict
    evaluations: int
    wall_time: float

    def write(self, path: str | Path) -> Path:
        """The scenario as TOML at ``path``."""
        from ...util.atomic import write_text_atomic
        from ...scenario.schema import dump_scenario

        path = Path(path)
        if path.parent and not path.parent.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, dump_scenario(self.scenario))
        return path

    def summary(self) -> str:
        return (f"excitation: {self.reference.harmonics} harmonics, period {self.reference.period:g} s; condition "
                f"number {self.condition_number:.4g} (best random start {self.start_condition:.4g}; "
                f"{self.evaluations} evaluations, {self.wall_time:.1f} s)")


def _limits(scenario, arm: FlexibleArm, start: np.ndarray, q_range, dq_max, tau_max) -> tuple:
    n = arm.n
    lim = arm.rigid.limits
    q_range = Q_RANGE if q_range is None else float(q_range)
    if not (np.isfinite(q_range) and q_range > 0):
        raise InputError("--q-range", f"must be > 0 rad, got {q_range}")
    lower, upper = start - q_range, start + q_range
    finite = np.isfinite(lim.lower) & np.isfinite(lim.upper)
    margin = MARGIN * np.where(finite, lim.upper - lim.lower, 0.0)
    lower = np.where(np.isfinite(lim.lower), np.maximum(lower, lim.lower + margin), lower)
    upper = np.where(np.isfinite(lim.upper), np.minimum(upper, lim.upper - margin), upper)
    if np.any(start <= lower) or np.any(start >= upper):
        bad = [i + 1 for i in range(n) if not lower[i] < start[i] < upper[i]]
        raise InputError("reference", f"the start pose of joint(s) {bad} is within {100 * MARGIN:g} % of a joint limit; "
                                      "start the scenario's reference further inside the limits")
    if dq_max is not None:
        if not (np.isfinite(dq_max) and dq_max > 0):
            raise InputError("--dq-max", f"must be > 0 rad/s, got {dq_max}")
        speed = np.full(n, float(dq_max))
    else:
        speed = np.where(np.isfinite(lim.velocity), lim.velocity, DQ_MAX)
    if tau_max is not None:
        if not (np.isfinite(tau_max) and tau_max > 0):
            raise InputError("--tau-max", f"must be > 0 N m, got {tau_max}")
        torque = np.full(n, float(tau_max))
    elif scenario.actuator.tau_max is not None:
        torque = np.broadcast_to(np.asarray(scenario.actuator.tau_max, dtype=float), (n,)).copy()
    elif np.all(np.isfinite(lim.effort)):
        torque = lim.effort * arm.drive.r  # the link torque limit seen at the motor
    else:
        torque = None
    return lower, upper, speed, torque


def excite(scenario, period: float = 10.0, harmonics: int = 5, periods: int = 3, q_range: float | None = None,
           dq_max: float | None = None, tau_max: float | None = None, seed: int = 0, starts: int = 4,
           links: bool = False, max_iterations: int = 200) -> Excitation:
    """Design a Fourier excitation of ``scenario``'s arm (see the module docstring).

    Parameters
    ----------
    scenario : Scenario or str
    period : float
        s, > 0.
    harmonics : int
        H >= 2 (the first harmonic is fixed by starting at rest).
    periods : int
        Periods the written scenario runs.
    q_range : float, optional
        rad: largest excursion from the start pose (within the arm's position limits).
    dq_max : float, optional
        rad/s: joint speed limit (default: the robot file's, else 2 rad/s).
    tau_max : float, optional
        N m: motor torque limit (default: actuator.tau_max, else the robot file's effort limits
        times r, else none).
    seed, starts : int
        The random starts of the optimizer.
    links : bool
        Condition the regressor of the links' base parameters too.
    max_iterations : int
        SLSQP iterations per start.
    """
    from scipy.optimize import minimize

    from ...scenario.build import build
    from ...scenario.schema import Scenario, load_scenario, validate_raw

    t0 = time.perf_counter()
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if not (np.isfinite(period) and period > 0):
        raise InputError("--period", f"must be > 0 s, got {period}")
    if not (isinstance(harmonics, int) and harmonics >= 2):
        raise InputError("--harmonics", f"must be a whole number >= 2 (the first is fixed by the start at rest), "
                                        f"got {harmonics!r}")
    arm, _, reference = build(scenario)
    start = reference(0.0).q if scenario.initial.q is None else np.asarray(scenario.initial.q, dtype=float)
    lower, upper, speed, torque = _limits(scenario, arm, start, q_range, dq_max, tau_max)
    design = _Design(_Setup(arm, start, float(period), int(harmonics), lower, upper, speed, torque, links))
    rng = np.random.default_rng(seed)
    size = 2 * arm.n * (harmonics - 1)
    scale = np.tile(np.outer(np.minimum(upper - start, start - lower), 1.0 / np.arange(2, harmonics + 1)), 2).ravel()

    def feasible(x):
        return np.all(design.evaluate(x)[1] >= 0)

    def largest(x, top: float = 64.0):
        """x scaled by the largest factor (at most ``top``) that keeps it inside the limits."""
        lo, hi = 0.0, 1.0
        while feasible(hi * x) and hi < top:
            lo, hi = hi, 2.0 * hi
        if feasible(hi * x):
            return hi * x
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if feasible(mid * x) else (lo, mid)
        return lo * x if lo > 0 else None

    candidates = []
    for _ in range(starts):
        x = largest(rng.uniform(-1.0, 1.0, size) * scale)
        if x is not None:
            candidates.append(x)
    if not candidates:
        raise InputError("excite", "no random start fits the limits (--q-range, --dq-max, --tau-max): relax them or "
                                   "lengthen --period")
    start_cond = min(design.evaluate(x)[0] for x in candidates)
    best_x, best = None, np.inf
    for x0 in candidates:
        sol = minimize(lambda x: np.log(design.evaluate(x)[0]), x0, method="SLSQP",
                       constraints=[{"type": "ineq", "fun": lambda x: design.evaluate(x)[1]}],
                       options={"maxiter": max_iterations, "ftol": 1e-6})
        # SLSQP may end a hair outside a limit: scaled back in (at most 1)
        for x in (sol.x if feasible(sol.x) else largest(sol.x, 1.0), x0):
            if x is None:
                continue
            cond, lim = design.evaluate(x)
            if np.all(lim >= 0) and cond < best:
                best_x, best = x, cond
    if not design.within(best_x):  # a peak between the samples: scaled back in
        lo, hi = 0.0, 1.0
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if design.within(mid * best_x) else (lo, mid)
        best_x = lo * best_x
        best = design.evaluate(best_x)[0]
    ref = design.reference(best_x)
    raw = scenario.model_dump(exclude_none=True)
    for section in ("model_error", "payload", "disturbance", "noise", "actuator"):
        given = getattr(scenario, section).model_dump(exclude_unset=True, exclude_none=True)
        raw.pop(section, None)
        if given:
            raw[section] = given
    if scenario.simulation.solver == "rk4":
        for key in ("rtol", "atol", "max_step"):
            raw["simulation"].pop(key, None)
    raw["reference"] = {"kind": "fourier", "period": float(period), "offset": ref.offset.tolist(),
                        "sin": ref.sin.tolist(), "cos": ref.cos.tolist()}
    raw["simulation"]["t_final"] = float(periods * period)
    raw["initial"] = {**raw.get("initial", {}), "q": None}
    raw["initial"].pop("q")
    raw["name"] = f"{scenario.name}-excite"
    provenance = dict(raw.get("provenance") or {})
    provenance["excitation"] = (f"flexjoint excite: {harmonics} harmonics, period {period:g} s, condition number "
                                f"{best:.4g}, seed {seed}")
    raw["provenance"] = provenance
    out = validate_raw(raw)
    limits = {"lower": lower.tolist(), "upper": upper.tolist(), "dq_max": speed.tolist(),
              "tau_max": None if torque is None else torque.tolist()}
    return Excitation(out, ref, best, start_cond, limits, design.evaluations, time.perf_counter() - t0)

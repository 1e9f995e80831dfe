"""Identification from motor-side data only (no link encoder): an output-error fit.

Without q the link equation cannot be written, so K, J, B (and Fc) are found by simulating the
flexible model on the logged motor torques and fitting the simulated motor angle to the
measured one, with :func:`scipy.optimize.least_squares`:

    min over p   sum_segments sum_t sum_i ((theta_sim,i(t; p) - theta_i(t)) / s_i)^2

Open-loop playback of an arm drifts: its rigid-body modes integrate the torque noise. So the
log is cut into segments of ``segment`` seconds, each simulated from the state measured at its
start (the link state through the spring: r theta - q = delta, with delta from the motor
equation of the current parameters), and each segment's residual is compared less its best
straight line (the error of the initial angle and speed, and the mean drift). The logged torque
is played back low-passed in the regression's band (its noise above the motion would ring the
simulated springs: an errors-in-variables bias). Every evaluation runs all segments at once,
and the Jacobian's columns (forward differences in log p) run as one batch on the compiled
engine (:class:`.playback.Playback`). The start is the linear estimate of the rigid model,
with K from its first-order compliance correction (:func:`linear_start`). The covariance
treats each segment as a cluster of correlated residuals (:func:`.statistics.cluster_jackknife`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from ...util.errors import InputError
from ...model.arm import FlexibleArm
from ...model.plant import friction_law
from .derivatives import Signals, lowpass, rows
from .linear import drive_names, drive_values
from .playback import Playback
from .regressor import link_torques
from .statistics import Equations, check_rank, warnings_for, weighted_least_squares

#: Relative forward-difference step in log p.
STEP = 1e-5


@dataclass(frozen=True)
class OutputErrorFit:
    """The motor-side fit and its cost.

    Attributes
    ----------
    fit : statistics.Fit
    drive : dict
        J, B, K (, Fc) per joint.
    start : dict
        The rigid model's linear estimate (J, B, Fc) and the scanned K it started from.
    simulations : int
        Segment simulations run (each ``segment`` s of the log).
    records : float
        The same, in simulations of the whole fitted record.
    iterations : int
        Jacobian evaluations of least_squares.
    wall_time : float
        s, the whole fit.
    substeps : int
        RK4 steps per sample interval.
    """

    fit: object
    drive: dict
    start: dict
    simulations: int
    records: float
    iterations: int
    wall_time: float
    substeps: int
    message: str


def segment_states(signals: Signals, r: np.ndarray, drive: dict, starts: np.ndarray,
                   eps: np.ndarray | None = None) -> np.ndarray:
    """Plant states at the samples ``starts`` from motor-side signals: theta, theta' measured,
    and q = r theta - delta, q' = r theta' - delta', with r K delta = tau_m - J theta'' -
    B theta' [- Fc tanh(theta' / eps)] (the motor equation) and its time derivative."""
    th, dth, ddth, d3th = (signals.theta[k][starts] for k in range(4))
    tau, dtau = signals.tau[0][starts], signals.tau[1][starts]
    friction = dfriction = 0.0
    if eps is not None:
        friction = friction_law(dth, SimpleNamespace(Fc=drive["Fc"], friction_velocity=eps))
        dfriction = drive["Fc"] / eps * (1.0 - np.tanh(dth / eps) ** 2) * ddth
    rk = r * drive["K"]
    delta = (tau - drive["J"] * ddth - drive["B"] * dth - friction) / rk
    ddelta = (dtau - drive["J"] * d3th - drive["B"] * ddth - dfriction) / rk
    return np.concatenate([r * th - delta, r * dth - ddelta, th, dth], axis=1)


def _compliance_columns(arm: FlexibleArm, phi: list, u: np.ndarray, smoothing) -> np.ndarray:
    """d tau_link / d c_j at c = 0 of tau_link(phi - c_j u_j e_j) (with the same shift of its
    rates), for every joint j: (N, n rows, n joints). The link angle is q = phi - delta, and
    the motor equation gives K delta = u, so to first order in c = 1 / K, q = phi - c u."""
    from .derivatives import savgol

    rates = [u, savgol(u, smoothing, 1), savgol(u, smoothing, 2)]
    scale = np.max(np.abs(u), axis=0) + 1e-300
    out = np.empty(u.shape + (u.shape[1],))
    for j in range(u.shape[1]):
        h = 1e-4 / scale[j]
        shifted = []
        for sign in (1.0, -1.0):
            args = [x.copy() for x in phi]
            for x, rate in zip(args, rates):
                x[:, j] -= sign * h * rate[:, j]
            shifted.append(link_torques(arm.rigid, *args))
        out[:, :, j] = (shifted[0] - shifted[1]) / (2 * h)
    return out


def linear_start(signals: Signals, arm: FlexibleArm, start: int, stop: int, eps: np.ndarray | None) -> dict:
    """The start of the output-error fit: J, B (, Fc) of the rigid model (q = r theta,
    J theta'' + B theta' [+ Fc tanh] = tau_m - r tau_link(r theta)), a linear fit with the
    columns filtered as in :mod:`.linear`; then K from the same equations to first order in the
    compliance c = 1 / K (q = r theta - c u, u = (tau_m - J theta'' - B theta' [- Fc tanh]) / r),
    which stays linear in (J, B, Fc, c) once u comes from the previous estimate (two rounds).
    A K it cannot determine (c not above 3 standard errors, or not within a factor 5 of the
    scenario's) is the scenario's. Keys J, B, (Fc,) K, and ``rigid``."""
    n, r = arm.n, arm.drive.r
    sm = signals.smoothing
    th, dth, ddth = signals.theta[:3]
    phi = [r * th, r * dth, r * ddth]
    tau_link = link_torques(arm.rigid, *phi)
    cols = [ddth, dth] + ([friction_law(dth, SimpleNamespace(Fc=1.0, friction_velocity=eps))] if eps is not None else [])
    per = len(cols)
    keys = ("J", "B", "Fc")[:per]
    idx = rows(start, stop, sm)
    motor = lowpass(np.concatenate(cols + [signals.tau[0] - r * tau_link], axis=1), sm)[idx]
    names = [f"{k}_{i + 1}" for i in range(n) for k in keys]
    out: dict = {}
    compliance = None
    for round_ in range(3):
        extra = n if compliance is not None else 0
        groups = []
        for i in range(n):
            a = np.zeros((idx.size, per * n + extra))
            for j in range(per):
                a[:, per * i + j] = motor[:, j * n + i]
            if compliance is not None:
                a[:, per * n:] = r[i] * compliance[:, i, :]
            groups.append(Equations(f"motor {i + 1}", a, motor[:, per * n + i]))
        labels = names + [f"c_{j + 1}" for j in range(extra)]
        fit = weighted_least_squares(groups, labels, ["-"] * len(labels), hint=" (e.g. a joint that never moves)")
        values = fit.values[:per * n].reshape(n, per)
        out.update({k: values[:, j] for j, k in enumerate(keys)})
        if round_ == 0:
            out["rigid"] = {k: values[:, j].copy() for j, k in enumerate(keys)}
        else:
            c = fit.values[per * n:]
            se = np.array([e.se for e in fit.estimates[per * n:]])
            k = 1.0 / np.where(c > 0, c, np.inf)
            # a compliance the data determine, within a factor 5 of the scenario's (else its K)
            known = (c > 3.0 * se) & (k > arm.drive.K / 5) & (k < arm.drive.K * 5)
            out["K"] = np.where(known, k, arm.drive.K)
        if round_ < 2:
            u = signals.tau[0] - out["J"] * ddth - out["B"] * dth
            if eps is not None:
                u = u - friction_law(dth, SimpleNamespace(Fc=out["Fc"], friction_velocity=eps))
            compliance = lowpass(_compliance_columns(arm, phi, u / r, sm).reshape(u.shape[0], -1), sm)[idx]
            compliance = compliance.reshape(idx.size, n, n)
    return out


class _Problem:
    """The residuals of the segmented output error, evaluated by batches of playbacks."""

    def __init__(self, signals, log, arm, playback, starts, samples, eps, keys, max_state):
        theta = log.theta
        self.q0 = arm.drive.r * theta[starts[0]]
        self.signals, self.arm, self.playback = signals, arm, playback
        # the logged torque low-passed in the band of the regression: its noise above the motion would
        # ring the simulated springs, which the measured angles do not show (an errors-in-variables bias)
        self.tau = lowpass(log.tau, signals.smoothing)
        self.starts, self.samples, self.eps, self.keys = starts, samples, eps, keys
        self.substeps, self.max_state = 1, max_state
        self.n = arm.n
        self.scale = np.ones(self.n)
        self.cache: dict = {}
        self.jac_cache: dict = {}
        self.iterations = 0
        measured = np.stack([theta[s:s + samples] for s in starts])  # (S, L, n)
        self.measured = measured
        line = np.stack([np.ones(samples), np.linspace(-1.0, 1.0, samples)], axis=1)
        self.trend = line @ np.linalg.pinv(line)  # projection onto a + b t
        self.penalty = 10.0 * (np.ptp(theta, axis=0) + 1.0)

    def drive(self, p: np.ndarray) -> dict:
        table = p.reshape(self.n, len(self.keys))
        return {k: table[:, j] for j, k in enumerate(self.keys)}

    def simulate(self, ps: list[np.ndarray]) -> np.ndarray:
        """theta residuals (unscaled) of every parameter vector in ``ps``: (len(ps), S, L, n)."""
        drives, s0s, starts = [], [], []
        r = self.arm.drive.r
        for p in ps:
            drive = self.drive(p)
            s0 = segment_states(self.signals, r, drive, self.starts, self.eps)
            drives += [drive] * len(self.starts)
            s0s.append(s0)
            starts.append(self.starts)
        # one step size for every run of the fit (a finite difference must not change it), raised
        # only when a candidate's stiffest mode needs it
        needed = self.playback.substeps([self.drive(p) for p in ps], self.q0)
        if needed > self.substeps:
            self.substeps = needed
            self.cache = {}
        out, done = self.playback.run(drives, np.concatenate(s0s), np.concatenate(starts), self.samples,
                                      self.tau, self.substeps, self.max_state)
        n = self.n
        theta = out[:, :, 2 * n:3 * n]
        for b, k in enumerate(done):  # a diverged segment: its remaining samples cost the penalty
            if k < self.samples:
                theta[b, k:] = self.measured[b % len(self.starts), k:] + self.penalty
        theta = theta.reshape(len(ps), len(self.starts), self.samples, n)
        return self.detrend(theta - self.measured[None])

    def detrend(self, res: np.ndarray) -> np.ndarray:
        """Each segment's residual less its best straight line in time, joint by joint: the
        segment's error of initial position and speed (the encoder gives them only to its
        resolution, the speed through a derivative) and its mean drift."""
        return res - np.einsum("kl,...lj->...kj", self.trend, res)

    def residuals(self, x: np.ndarray, p0: np.ndarray) -> np.ndarray:
        key = x.tobytes()
        if key not in self.cache:
            self.cache = {key: self.simulate([p0 * np.exp(x)])[0]}
        return (self.cache[key] / self.scale).ravel()

    def jacobian(self, x: np.ndarray, p0: np.ndarray) -> np.ndarray:
        key = x.tobytes()
        if key in self.jac_cache:
            return self.jac_cache[key]
        self.iterations += 1
        ps = []
        for k in range(x.size):
            xk = x.copy()
            xk[k] += STEP
            ps.append(p0 * np.exp(xk))
        cols = self.simulate(ps)
        base = self.residuals(x, p0)  # after: at the step size the columns used
        jac = np.stack([(c / self.scale).ravel() - base for c in cols], axis=1) / STEP
        self.jac_cache = {key: jac}
        return jac


def fit_output_error(log, signals: Signals, arm: FlexibleArm, start: int, stop: int, eps: np.ndarray | None,
                     segment: float, hold: str, max_iterations: int = 30) -> OutputErrorFit:
    """Identify J, B, K (and Fc where ``eps`` is given) of ``arm``'s drive from samples
    [start, stop) of the motor-side ``log`` (:class:`.data.Log`) and its smoothed ``signals``
    (with theta to the 3rd derivative and tau to the 1st; see the module docstring)."""
    from scipy.optimize import least_squares

    t0 = time.perf_counter()
    n, sm = arm.n, signals.smoothing
    linear = linear_start(signals, arm, start, stop, eps)
    # where the linear model cannot say (a spring deflection that moves gravity more than the
    # rotor's inertia does), the scenario's value is the start
    for key in ("J", "B") + (("Fc",) if eps is not None else ()):
        nominal = getattr(arm.drive, key) if key != "Fc" or arm.drive.coulomb else np.zeros(n)
        floor = 1e-3 * np.abs(arm.drive.J) if key == "J" else 0.0
        linear[key] = np.where(linear[key] > floor, linear[key], nominal)
    length = max(int(round(segment * sm.rate)), 10 * sm.decimation)
    first, last = start + sm.window, stop - sm.window
    if last - first < length:
        raise InputError("DATA", f"the fitted part of the log ({(stop - start) / sm.rate:.3g} s) is shorter than "
                                 f"one output-error segment ({length / sm.rate:.3g} s, --segment); give a longer log")
    starts = np.arange(first, last - length + 1, length)
    keys = ("J", "B", "K") + (("Fc",) if eps is not None else ())
    playback = Playback(arm.with_drive(Fc=np.zeros(n), friction_velocity=eps) if eps is not None else arm,
                        1.0 / sm.rate, hold)
    theta = log.theta
    max_state = 1e4 + 100.0 * float(np.max(np.abs(theta)))
    # log p needs p > 0: a zero damping or friction starts at a small fraction of the torque scale
    tiny = 1e-4 * np.sqrt(np.mean(log.tau[start:stop] ** 2, axis=0)) + 1e-12
    start_drive = {"J": linear["J"], "B": np.maximum(linear["B"], tiny / (np.abs(signals.theta[1]).max(axis=0) + 1e-12)),
                   "K": linear["K"]}
    if eps is not None:
        start_drive["Fc"] = np.maximum(linear["Fc"], tiny)
    problem = _Problem(signals, log, arm, playback, starts, length, eps, keys, max_state)

    def vector(drive):
        return np.stack([drive[k] for k in keys], axis=1).ravel()

    p0 = vector(start_drive)
    # each joint's residual scaled by its RMS at the start
    res0 = problem.simulate([p0])[0]
    problem.scale = np.sqrt(np.mean(res0**2, axis=(0, 1))) + 1e-12
    sol = least_squares(problem.residuals, np.zeros(p0.size), jac=problem.jacobian, args=(p0,), method="trf",
                        x_scale=1.0, max_nfev=max_iterations, xtol=1e-8, ftol=1e-8, gtol=1e-8)
    x = sol.x
    p = p0 * np.exp(x)
    resid = problem.residuals(x, p0)
    res = resid.reshape(len(starts), length, n) * problem.scale
    fit = _statistics(problem.jacobian(x, p0), resid, p, n, eps is not None, len(starts))
    fit.residual_rms.update({f"theta {i + 1}": float(np.sqrt(np.mean(res[..., i] ** 2))) for i in range(n)})
    runs = playback.runs
    return OutputErrorFit(fit, drive_values(p, n, eps is not None), start_drive, runs,
                          runs / len(starts), problem.iterations, time.perf_counter() - t0, problem.substeps,
                          sol.message)


def _statistics(jac_log: np.ndarray, resid: np.ndarray, p: np.ndarray, n: int, friction: bool, segments: int):
    """The fit's statistics from its Jacobian in log p, with each segment a cluster
    (:func:`.statistics.cluster_jackknife`): its residuals drift together, and segments are
    independent. The stiffness is treated as its compliance c = 1 / K, which the angles see
    linearly (a deflection tau / K): K's interval is [1 / c_high, 1 / c_low] (unbounded above
    when the compliance's interval reaches 0), and its standard error SE(c) K^2."""
    from scipy.stats import t as student

    from .statistics import Estimate, Fit, cluster_jackknife

    names, units = drive_names(n, friction)
    stiff = np.array([nm.startswith("K_") for nm in names])
    value = np.where(stiff, 1.0 / p, p)  # J, B, Fc, and c = 1 / K
    jac = np.where(stiff, -jac_log / value, jac_log / value)  # d r / d log c = -d r / d log K
    labels = [f"c_{nm[2:]}" if k else nm for nm, k in zip(names, stiff)]
    cond = check_rank(jac, labels, hint=" (e.g. a joint that never moves)")
    cov = cluster_jackknife(jac, resid, segments)
    dof = segments - 1
    quantile = float(student.ppf(0.975, dof))
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    est = []
    for nm, unit, v, s_, k in zip(names, units, value, se, stiff):
        if k:
            high = 1.0 / (v - quantile * s_) if v > quantile * s_ else float("inf")
            est.append(Estimate(nm, float(1.0 / v), float(s_ / v**2), float(1.0 / (v + quantile * s_)), float(high), unit))
        else:
            est.append(Estimate(nm, float(v), float(s_), float(v - quantile * s_), float(v + quantile * s_), unit))
    est = tuple(est)
    return Fit(est, cov, cond, jac.shape[0], dof, 0, {}, warnings_for(est))

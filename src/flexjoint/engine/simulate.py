"""Closed-loop simulation: plant and controller state integrated together.

The default is fixed-step RK4 with the control evaluated inside the right-hand side
(continuous control, as an ODE-solver simulation of the paper does). Options: an adaptive
scipy solver with explicit tolerances, and sampled control with a zero-order hold.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..model.conditions import MeasurementNoise, saturate
from ..control.base import Measurement
from ..util.errors import InputError
from ..model.arm import FlexibleArm
from ..model.plant import flexible_dynamics, rest_state, split_state, state_size, stiffest_mode
from ..results.response import SimulationResult

#: |lambda dt| limit of classical RK4 on the imaginary axis (undamped oscillation).
RK4_STABILITY = 2.0 * math.sqrt(2.0)
#: Most RK4 steps one run may take (about a day of wall time at 1 us per step).
MAX_STEPS = 10**11
#: Most bytes of time series one run may hold (a run keeps what it computed in memory).
MAX_OUTPUT_BYTES = 4 * 2**30


@dataclass(frozen=True)
class RK4:
    """Classical fixed-step 4th-order Runge-Kutta with step ``dt`` (s)."""

    dt: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise InputError("simulation.dt", f"must be a positive step in s, got {self.dt}")

    @property
    def name(self) -> str:
        return "rk4"


@dataclass(frozen=True)
class Adaptive:
    """An adaptive scipy ``solve_ivp`` method with explicit tolerances."""

    method: str = "DOP853"
    rtol: float = 1e-8
    atol: float = 1e-10
    max_step: float = math.inf

    def __post_init__(self) -> None:
        if self.method not in ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA"):
            raise InputError("simulation.method", f"unknown method {self.method!r}; use RK45, RK23, DOP853, Radau, BDF or LSODA")
        for attr in ("rtol", "atol", "max_step"):
            if not getattr(self, attr) > 0:
                raise InputError(f"simulation.{attr}", f"must be > 0, got {getattr(self, attr)}")

    @property
    def name(self) -> str:
        return f"scipy-{self.method}"


#: RK4's stability interval on the negative real axis, |lambda dt| <= 2.785 (a decaying mode).
RK4_REAL_STABILITY = 2.785


def electrical_rate(arm: FlexibleArm) -> float:
    """The fastest electrical decay rate of the drive, 1/s: R/L of an inductive circuit, or the
    rotor's back-EMF braking (B + km kb / R) / J of a quasi-static one; 0 without a circuit."""
    d = arm.drive
    if not d.electric:
        return 0.0
    if d.inductive:
        return float(np.max(d.R / d.L))
    return float(np.max((d.B + d.km * d.kb / d.R) / d.J))


def friction_rate(arm: FlexibleArm) -> float:
    """The motor's fastest decay rate near rest, 1/s, of a drive with Coulomb friction:
    (B + Fc / friction_velocity) / J, the smooth sign's slope at theta' = 0; 0 without it."""
    d = arm.drive
    return float(np.max((d.B + d.Fc / d.friction_velocity) / d.J)) if d.coulomb else 0.0


def rk4_step_bound(arm: FlexibleArm, q: np.ndarray) -> tuple[float, float]:
    """(largest stable RK4 step, stiffest mode frequency in rad/s) at link angles ``q``: the
    springs' fastest mode, for an electric drive also its electrical pole
    (:func:`electrical_rate`), and for Coulomb friction its slope at rest (:func:`friction_rate`)."""
    omega = stiffest_mode(arm, q)
    bound = RK4_STABILITY / omega
    rate = max(electrical_rate(arm), friction_rate(arm))
    if rate > 0:
        bound = min(bound, RK4_REAL_STABILITY / rate)
    return bound, omega


def _check_multiple(value: float, dt: float, field: str) -> int:
    k = round(value / dt)
    if k < 1 or abs(k * dt - value) > 1e-9 * value:
        raise InputError(field, f"must be a whole multiple of simulation.dt = {dt:g} s, got {value:g} s")
    return k


def simulate_closed_loop(
    arm: FlexibleArm,
    controller,
    reference: Callable,
    t_final: float,
    solver: RK4 | Adaptive,
    x0: np.ndarray | None = None,
    z0: np.ndarray | None = None,
    control_rate: float | None = None,
    output_dt: float | None = None,
    disturbance: Callable[[float], np.ndarray] | None = None,
    max_state: float = 1e4,
    engine: str = "fast",
    tau_max: np.ndarray | None = None,
    v_max: np.ndarray | None = None,
    noise: MeasurementNoise | None = None,
) -> SimulationResult:
    """Simulate the plant of eq. (4)-(5) under ``controller`` tracking ``reference``.

    Parameters
    ----------
    arm : FlexibleArm
        The true plant.
    controller : Controller
        Called as ``controller(t, y, ref, z) -> (u, dz)``; its state z is integrated here.
    reference : callable
        ``reference(t) -> RefSample``.
    t_final : float
        Horizon in s.
    solver : RK4 or Adaptive
    x0 : ndarray (4n,), optional
        Initial plant state; default at rest at q_ref(0) with relaxed springs.
    z0 : ndarray, optional
        Initial controller state; default ``controller.init()``.
    control_rate : float, optional
        If given (Hz), sampled control: u and dz are computed every 1/rate s and held (RK4 only).
    output_dt : float, optional
        Spacing of the stored samples (a multiple of dt for RK4); default every step.
    disturbance : callable, optional
        External link-side torque phi(t) of eq. (39).
    max_state : float
        A plant state entry beyond this magnitude (rad, rad/s) counts as divergence.
    engine : {"fast", "reference"}
        ``"fast"``: with RK4, the whole loop (plant, controller, reference, conditions) runs
        compiled (:mod:`flexjoint.engine.fused`) whenever every piece has a compiled form, which holds for
        every controller flexjoint ships; otherwise the Python loop runs with compiled dynamics
        kernels. ``"reference"``: the Python loop with the NumPy dynamics. ``meta["loop"]`` says
        which loop ran. (Controllers carry their own choice of dynamics terms;
        :func:`flexjoint.simulate` sets both.)
    tau_max : ndarray (n,), optional
        Motor torque limits, N m: the plant receives clip(u, -tau_max, tau_max), and the stored
        torque is the applied one (a torque-driven arm only).
    v_max : ndarray (n,), optional
        Supply voltage limits of an electric drive, V: the motors receive clip(v, -v_max, v_max),
        and the stored input is the applied voltage.
    noise : MeasurementNoise, optional
        Added to what the controller measures (never to the plant state). RK4 only: sample k
        is held over integration step k, or over control period k with sampled control.

    Returns
    -------
    SimulationResult
        ``status`` is ``"ok"`` or ``"diverged at t=..."``; a diverged run keeps what it computed.
    """
    if not (math.isfinite(t_final) and t_final > 0):
        raise InputError("simulation.t_final", f"must be a positive horizon in s, got {t_final}")
    terms = mass_and_bias_for(engine)
    n = arm.n
    nx = state_size(arm)
    x0 = rest_state(arm, reference(0.0).q) if x0 is None else np.asarray(x0, dtype=float)
    z0 = controller.init() if z0 is None else np.asarray(z0, dtype=float)
    if x0.shape != (nx,) or z0.shape != (controller.state_size,):
        raise ValueError(f"x0 must have shape ({nx},) and z0 ({controller.state_size},); "
                         f"got {x0.shape} and {z0.shape}")
    s0 = np.concatenate((x0, z0))
    meta = {"solver": solver.name, "engine": engine, "t_final": float(t_final), "max_state": max_state,
            "control": "continuous" if control_rate is None else f"zoh@{control_rate:g}Hz"}

    electric = arm.drive.electric
    from ..control.base import output_of

    try:
        output = output_of(controller)
    except ValueError as exc:
        raise InputError("controller", str(exc)) from None
    if output != ("voltage" if electric else "torque"):
        raise InputError("controller", f"outputs motor {output}, but the drive takes motor "
                                       f"{'voltage: add a current loop (flexjoint.control.CurrentLoop)' if electric else 'torque'}")
    if tau_max is not None and electric:
        raise InputError("actuator.tau_max", "this drive takes the motor voltage: limit it with actuator.v_max")
    if v_max is not None and not electric:
        raise InputError("actuator.v_max", "this drive takes motor torque (no drive.R, L, kb, km): use actuator.tau_max")
    if tau_max is not None:
        tau_max = np.broadcast_to(np.asarray(tau_max, dtype=float), (n,))
        meta["tau_max"] = tau_max.tolist()
    meta["input"] = "voltage" if electric else "torque"
    meta["r"] = arm.drive.r.tolist()
    if electric:
        meta["circuit"] = {k: getattr(arm.drive, k).tolist() for k in ("R", "L", "kb", "km")}
    if v_max is not None:
        meta["v_max"] = np.broadcast_to(np.asarray(v_max, dtype=float), (n,)).tolist()
        tau_max = np.broadcast_to(np.asarray(v_max, dtype=float), (n,))  # the one input limit of the loop
    if noise is not None:
        if noise.std.size != 4 * n:
            raise ValueError(f"noise needs {4 * n} standard deviations (q, q', theta, theta'), got {noise.std.size}")
        meta["noise_seed"] = int(noise.seed)
    sensed = [np.zeros(4 * n)]  # the current noise sample, set by the integrator loop (currents: none)

    def control(t, s):
        x = s[:4 * n] if noise is None else s[:4 * n] + sensed[0]
        q, dq, th, dth = split_state(x, n)
        current = s[4 * n:nx] if nx > 4 * n else None
        u, dz = controller(t, Measurement(q, dq, th, dth, current), reference(t), s[nx:])
        return saturate(u, tau_max), dz

    def plant(t, s, u):
        return flexible_dynamics(arm, s[:nx], u, None if disturbance is None else disturbance(t), terms)

    def rhs(t, s):
        u, dz = control(t, s)
        return np.concatenate((plant(t, s, u), dz)), u

    start = time.perf_counter()
    with np.errstate(all="ignore"):
        compiled = None
        if isinstance(solver, RK4) and engine == "fast":
            from .specialised import plan

            compiled = plan(arm, controller, reference, disturbance, noise is not None)
        out = None
        if compiled is not None:
            out = _run_compiled(compiled, arm, solver.dt, t_final, s0, control_rate, output_dt, max_state, meta,
                                noise, tau_max)
        meta["loop"] = "compiled" if out is not None else "python"
        if out is not None:
            pass
        elif isinstance(solver, RK4):
            out = _run_rk4(arm, solver.dt, t_final, s0, rhs, control, plant, control_rate, output_dt, nx, max_state,
                           meta, noise, sensed)
        else:
            if control_rate is not None:
                raise InputError("simulation.control_rate", "sampled control needs simulation.solver = \"rk4\"")
            if noise is not None:
                raise InputError("noise", "measurement noise needs simulation.solver = \"rk4\" (one sample per step)")
            out = _run_adaptive(solver, t_final, s0, rhs, output_dt, nx, max_state, meta)
    meta["wall_time"] = time.perf_counter() - start
    t, s, tau, status = out[:4]
    meta["status"] = status
    if len(out) > 4:  # the compiled loop evaluates the reference itself
        q_ref, dq_ref = out[4], out[5]
    else:
        refs = [reference(ti) for ti in t]
        q_ref = np.array([r.q for r in refs]).reshape(len(t), n)
        dq_ref = np.array([r.dq for r in refs]).reshape(len(t), n)
    return SimulationResult(arm=arm, t=t, x=s[:, :nx], z=s[:, nx:], tau=tau, q_ref=q_ref, dq_ref=dq_ref,
                            weights=controller.unpack(s[:, nx:]), status=status, meta=meta)


def mass_and_bias_for(engine: str):
    """The ``(rigid, q, dq) -> (D, C q' + G)`` implementation of an engine: ``"fast"`` (compiled
    kernels) or ``"reference"`` (NumPy)."""
    if engine == "fast":
        from ..model.kernels import mass_and_bias as fast

        return fast
    if engine == "reference":
        from ..model.dynamics import mass_and_bias as reference

        return reference
    raise InputError("simulation.engine", f"must be \"fast\" or \"reference\", got {engine!r}")


def _bad(s: np.ndarray, nx: int, max_state: float) -> str | None:
    if not np.all(np.isfinite(s)):
        return "non-finite state"
    peak = np.abs(s[:nx]).max()
    if peak > max_state:
        return f"|state| = {peak:.3g} > max_state = {max_state:g}"
    return None


def _rk4_grid(arm, dt, t_final, s0, control_rate, output_dt, meta, keep: bool = True) -> tuple[int, int, int | None]:
    """Check the step against the stability bound and the run's size (what it would hold, if it
    ``keep``s its time series); (steps, output every, control hold or None)."""
    bound, omega = rk4_step_bound(arm, s0[: arm.n])
    if dt > bound:
        rate = max(electrical_rate(arm), friction_rate(arm))
        if rate > 0 and RK4_REAL_STABILITY / rate <= RK4_STABILITY / omega:
            pole = "R/L" if arm.drive.inductive else "(B + km kb / R) / J"
            what = f"drive's electrical pole {pole}" if rate == electrical_rate(arm) else \
                "motor's Coulomb friction slope (B + Fc / friction_velocity) / J"
            raise InputError(
                "simulation.dt",
                f"{dt:g} s exceeds the RK4 stability bound 2.785/rate = {bound:.3g} s of the {what} "
                f"= {rate:.4g} /s; use simulation.dt <= {bound:.3g}")
        raise InputError(
            "simulation.dt",
            f"{dt:g} s exceeds the RK4 stability bound 2*sqrt(2)/omega_max = {bound:.3g} s of the stiffest "
            f"joint mode (omega_max = {omega:.4g} rad/s); use simulation.dt <= {bound:.3g}",
        )
    count = t_final / dt
    if not math.isfinite(count) or count > MAX_STEPS:
        raise InputError("simulation.t_final", f"{t_final:g} s at simulation.dt = {dt:g} s would be {count:.3g} RK4 "
                                               f"steps, above the limit of {MAX_STEPS:.0e}; lower t_final or raise dt")
    steps = int(round(count))
    if abs(steps * dt - t_final) > 1e-9 * t_final:
        raise InputError("simulation.dt", f"{dt:g} s does not divide t_final = {t_final:g} s into whole steps")
    every = 1 if output_dt is None else _check_multiple(output_dt, dt, "simulation.output_dt")
    if output_dt is not None and output_dt > t_final:
        raise InputError("simulation.output_dt", f"{output_dt:g} s is longer than t_final = {t_final:g} s: the run "
                                                 "would keep one sample and no metric; use output_dt <= t_final")
    samples = steps // every + 1
    width = s0.size + 3 * arm.n + 1  # time, state, torque, q_ref, q_ref'
    size = 8.0 * samples * width
    if keep and size > MAX_OUTPUT_BYTES:
        raise InputError("simulation.output_dt", f"the run would keep {samples:.3g} samples x {width} values "
                                                 f"({size / 2**30:.3g} GiB, limit {MAX_OUTPUT_BYTES / 2**30:g} GiB); "
                                                 "raise simulation.output_dt or lower simulation.t_final")
    hold = None if control_rate is None else _check_multiple(1.0 / control_rate, dt, "simulation.control_rate (its period)")
    meta.update(dt=dt, stability_bound=bound, omega_max=omega)
    return steps, every, hold


def _run_compiled(compiled, arm, dt, t_final, s0, control_rate, output_dt, max_state, meta, noise, tau_max):
    from .run import run_single

    steps, every, hold = _rk4_grid(arm, dt, t_final, s0, control_rate, output_dt, meta)
    out = run_single(compiled, s0, dt, steps, every, hold or 0, max_state, noise, tau_max)
    if out is None:
        return None
    t, s, tau, q_ref, dq_ref, k, code, peak, kind = out
    meta["steps"] = k
    meta["code"] = kind
    return t, s, tau, compiled_status(code, k, dt, peak, max_state), q_ref, dq_ref


def compiled_status(code: int, k: int, dt: float, peak: float, max_state: float) -> str:
    """The status text of a compiled run that ended at step k with status ``code``."""
    if not code:
        return "ok"
    reason = "non-finite state" if code == 1 else f"|state| = {peak:.3g} > max_state = {max_state:g}"
    return f"diverged at t={k * dt + dt:.4g} s ({reason})"


def _run_rk4(arm, dt, t_final, s0, rhs, control, plant, control_rate, output_dt, nx, max_state, meta,
             noise=None, sensed=None):
    steps, every, hold = _rk4_grid(arm, dt, t_final, s0, control_rate, output_dt, meta)
    n_out = steps // every + 1
    ts = np.empty(n_out)
    ss = np.empty((n_out, s0.size))
    us = np.empty((n_out, arm.n))
    s = s0.copy()
    status = "ok"
    k_out = 0
    half = 0.5 * dt
    u_held = dz_held = None

    def held_rhs(tt, ss):  # sampled control: u and dz frozen over the sample period
        return np.concatenate((plant(tt, ss, u_held), dz_held)), u_held

    step_fn = rhs if hold is None else held_rhs
    for k in range(steps + 1):
        t = k * dt
        if noise is not None and (hold is None or k % hold == 0):
            sensed[0] = noise.sample(k if hold is None else k // hold)
        if hold is not None and k % hold == 0:
            u_held, dz_held = control(t, s)
        k1, u = step_fn(t, s)
        if k % every == 0:
            ts[k_out], ss[k_out], us[k_out] = t, s, u
            k_out += 1
        if k == steps:
            break
        k2 = step_fn(t + half, s + half * k1)[0]
        k3 = step_fn(t + half, s + half * k2)[0]
        k4 = step_fn(t + dt, s + dt * k3)[0]
        s_new = s + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        reason = _bad(s_new, nx, max_state)
        if reason is not None:
            status = f"diverged at t={t + dt:.4g} s ({reason})"
            if k % every != 0:  # keep the last good state too
                ts[k_out], ss[k_out], us[k_out] = t, s, u
                k_out += 1
            break
        s = s_new
    meta["steps"] = k
    return ts[:k_out], ss[:k_out], us[:k_out], status


def _run_adaptive(solver, t_final, s0, rhs, output_dt, nx, max_state, meta):
    from scipy.integrate import solve_ivp  # here: importing scipy.integrate costs about 0.2 s

    def fun(t, s):
        return rhs(t, s)[0]

    def runaway(t, s):
        return max_state - np.abs(s[:nx]).max() if np.all(np.isfinite(s)) else -1.0

    runaway.terminal = True
    grid = None if output_dt is None else np.arange(0.0, t_final + 0.5 * output_dt, output_dt)
    sol = solve_ivp(fun, (0.0, t_final), s0, method=solver.method, t_eval=grid, rtol=solver.rtol,
                    atol=solver.atol, max_step=solver.max_step, events=runaway)
    meta.update(rtol=solver.rtol, atol=solver.atol, steps=int(sol.t.size), nfev=int(sol.nfev))
    t, s = sol.t, sol.y.T
    good = np.all(np.isfinite(s), axis=1)
    t, s = t[good], s[good]
    status = "ok"
    if sol.status == 1 and sol.t_events[0].size:
        status = f"diverged at t={sol.t_events[0][0]:.4g} s (|state| > max_state = {max_state:g})"
    elif sol.status != 0:
        status = f"diverged at t={t[-1] if t.size else 0.0:.4g} s (solver: {sol.message})"
    tau = np.array([rhs(ti, si)[1] for ti, si in zip(t, s)]).reshape(t.size, -1)
    return t, s, tau, status

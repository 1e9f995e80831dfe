"""Validation on held-out data: the identified model simulated on the logged motor torques.

The last ``--validate`` fraction of the log is not used by the fit. The identified model plays
it back (:class:`.playback.Playback`) with the logged torque (low-passed in the regression's
band, as the output-error fit does), restarting from the measured state every ``SEGMENT``
seconds: played back open loop, an arm drifts away from any log, because its rigid-body modes
integrate the torque noise, so a restart keeps each stretch a test of the model, not of the
noise. The motor-torque residual is what the identified motor equation misses with the
measured motion, tau_m - (J theta'' + B theta' [+ Fc tanh] + r K (r theta - q)); without a link
encoder the spring torque K (r theta - q) is the link's inverse dynamics along the measured
motor motion, through the identified spring's deflection.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from ...model.arm import FlexibleArm
from ...model.plant import friction_law
from .derivatives import Signals, lowpass
from .playback import Playback

#: Seconds between restarts from the measured state.
SEGMENT = 1.0


@dataclass(frozen=True)
class Validation:
    """Measured and simulated signals over the held-out part of the log.

    Attributes
    ----------
    t : ndarray (M,)
    theta, theta_sim : ndarray (M, n)
        Logged and simulated motor angles, rad.
    q, q_sim : ndarray (M, n)
        Logged link angles (None on motor-side data) and simulated ones, rad.
    tau_residual : ndarray (M, n)
        Logged motor torque minus the identified motor equation's, N m.
    restarts : ndarray
        Times of the restarts from the measured state, s.
    rms : dict
        ``theta``, ``q`` (absent on motor-side data) and ``tau``: per-joint RMS errors.
    segment : float
        s between restarts.
    """

    t: np.ndarray
    theta: np.ndarray
    theta_sim: np.ndarray
    q: np.ndarray | None
    q_sim: np.ndarray
    tau_residual: np.ndarray
    restarts: np.ndarray
    rms: dict
    segment: float


def validate(log, signals: Signals, arm: FlexibleArm, start: int, hold: str, motor_states=None,
             segment: float = SEGMENT) -> Validation | None:
    """Simulate ``arm`` (the identified model) over samples [start, N) of ``log`` (None if
    that part is shorter than two filter windows). ``motor_states(starts)`` gives the initial
    plant states on motor-side data (:func:`.output_error.segment_states`); with a link
    encoder they are measured."""
    sm = signals.smoothing
    stop = log.t.size - sm.window // 2
    first = start + sm.window // 2
    if stop - first < 2 * sm.window:
        return None
    n, d = arm.n, arm.drive
    length = max(2, min(int(round(segment * sm.rate)), stop - first))
    starts = np.arange(first, stop - length + 1, length)
    if motor_states is None:
        th, dth = signals.theta[0], signals.theta[1]
        q, dq = signals.q[0], signals.q[1]
        s0 = np.concatenate([q[starts], dq[starts], th[starts], dth[starts]], axis=1)
    else:
        s0 = motor_states(starts)
    playback = Playback(arm, 1.0 / sm.rate, hold)
    drive = {k: getattr(d, k) for k in ("J", "B", "K") + (("Fc", "friction_velocity") if d.coulomb else ())}
    substeps = playback.substeps([drive], d.r * log.theta[start])
    max_state = 1e4 + 100.0 * float(np.max(np.abs(log.theta)))
    out, done = playback.run([drive] * starts.size, s0, starts, length, lowpass(log.tau, sm), substeps, max_state)
    for k in range(starts.size):  # a diverged stretch: NaN where it did not run
        out[k, done[k]:] = np.nan
    idx = (starts[:, None] + np.arange(length)[None, :]).ravel()
    sim = out.reshape(-1, out.shape[-1])
    q_sim, theta_sim = sim[:, :n], sim[:, 2 * n:3 * n]
    th, dth, ddth = (x[idx] for x in signals.theta[:3])
    if signals.q is not None:
        spring = d.K * (d.r * th - signals.q[0][idx])
    else:
        spring = _link_torque(arm, signals, idx)
    predicted = d.J * ddth + d.B * dth + d.r * spring
    if d.coulomb:
        predicted = predicted + friction_law(dth, SimpleNamespace(Fc=d.Fc, friction_velocity=d.friction_velocity))
    residual = log.tau[idx] - predicted
    rms = {"theta": np.sqrt(np.nanmean((log.theta[idx] - theta_sim) ** 2, axis=0)),
           "tau": np.sqrt(np.nanmean(residual**2, axis=0))}
    if log.q is not None:
        rms["q"] = np.sqrt(np.nanmean((log.q[idx] - q_sim) ** 2, axis=0))
    return Validation(log.t[idx], log.theta[idx], theta_sim, None if log.q is None else log.q[idx], q_sim, residual,
                      log.t[starts], rms, length / sm.rate)


def _link_torque(arm: FlexibleArm, signals: Signals, idx: np.ndarray) -> np.ndarray:
    """Without a link encoder, the spring torque K (r theta - q) along the measured motor
    motion from the link equation: the link's inverse dynamics at q = r theta - delta, with
    the deflection delta = tau_link / K of the first pass (rigid, q = r theta)."""
    from .derivatives import savgol
    from .regressor import link_torques

    d = arm.drive
    phi = [d.r * x for x in signals.theta[:3]]
    delta = link_torques(arm.rigid, *phi) / d.K
    rates = [delta] + [savgol(delta, signals.smoothing, k) for k in (1, 2)]
    return link_torques(arm.rigid, *(p[idx] - r[idx] for p, r in zip(phi, rates)))

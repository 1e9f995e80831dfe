"""Metrics: pure functions of a :class:`~flexjoint.results.response.SimulationResult`."""

from __future__ import annotations

import numpy as np

trapezoid = getattr(np, "trapezoid", None) or np.trapz  # numpy >= 2.0 renamed it


def mise(t: np.ndarray, e: np.ndarray) -> float:
    """Mean integral of squared error, eq. (64): (1/T) int_0^T sum_j e_j^2 dt (trapezoidal)."""
    if t.size < 2 or t[-1] <= t[0]:
        return float("nan")
    return float(trapezoid(np.sum(e**2, axis=1), t) / (t[-1] - t[0]))


def rms(t: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Per-joint root-mean-square over time, sqrt((1/T) int e_j^2 dt)."""
    if t.size < 2 or t[-1] <= t[0]:
        return np.full(e.shape[1], np.nan)
    return np.sqrt(trapezoid(e**2, t, axis=0) / (t[-1] - t[0]))


def summary(result) -> dict:
    """The metrics of ``flexjoint run``'s metrics.json: mise, rms_error, max_abs_error,
    max_abs_torque, rms_torque and max_abs_joint_torque (the link-side K (r theta - q); per joint,
    SI units), status and the final simulated time; for
    an electric drive also max_abs_voltage, rms_voltage, max_abs_current and electrical_energy (per
    joint), with the torques those of the motor, km i."""
    e = result.e
    out = {
        "mise": mise(result.t, e),
        "rms_error": rms(result.t, e).tolist(),
        "max_abs_error": np.abs(e).max(axis=0).tolist(),
        "max_abs_torque": np.abs(result.tau).max(axis=0).tolist(),
        "rms_torque": rms(result.t, result.tau).tolist(),
        "max_abs_joint_torque": np.abs(result.joint_torque).max(axis=0).tolist(),
        "status": result.status,
        "t_final": float(result.t[-1]),
    }
    if result.electric:  # tau holds the voltages; the motor torque is km i
        i = result.current
        out["max_abs_torque"] = np.abs(result.motor_torque).max(axis=0).tolist()
        out["rms_torque"] = rms(result.t, result.motor_torque).tolist()
        out["max_abs_voltage"] = np.abs(result.voltage).max(axis=0).tolist()
        out["rms_voltage"] = rms(result.t, result.voltage).tolist()
        out["max_abs_current"] = np.abs(i).max(axis=0).tolist()
        out["electrical_energy"] = electrical_energy(result.t, result.voltage, i).tolist()
    return out


def electrical_energy(t: np.ndarray, v: np.ndarray, i: np.ndarray) -> np.ndarray:
    """Energy drawn from the supply per joint, J: the trapezoid of v i over the run (power fed
    back while braking counts negative)."""
    if t.size < 2:
        return np.zeros(v.shape[1])
    return trapezoid(v * i, t, axis=0)

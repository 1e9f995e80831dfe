"""Identification from link and motor encoders: one stacked linear least-squares problem.

With q, theta and tau_m measured, eq. (4)-(5) are linear in their unknowns:

    motor, per joint:  J theta'' + B theta' [+ Fc tanh(theta' / eps)] + r K (r theta - q) = tau_m
    link:              D(q) q'' + C q' + G = K (r theta - q)

With the links known (the scenario's arm), the link equation of joint i gives K_i alone
(tau_link,i = K_i delta_i, delta = r theta - q); with ``links``, its left-hand side is the
regressor of the base inertial parameters, Y_b(q, q', q'') beta, and the equation reads
Y_b beta - K delta = 0: the motor equations fix the scale. Every column is filtered and
decimated as one (:mod:`.derivatives`), the groups are weighted by their residuals, and the
covariance is robust to correlated residuals (:mod:`.statistics`).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from ...model.arm import FlexibleArm
from ...model.plant import friction_law
from .derivatives import Signals, lowpass, rows
from .regressor import BaseParameters, base_parameters, link_torques, regressor
from .statistics import Equations, Fit, weighted_least_squares

DRIVE_UNITS = {"J": "kg m^2", "B": "N m s/rad", "K": "N m/rad", "Fc": "N m"}


def drive_names(n: int, friction: bool) -> tuple[list[str], list[str]]:
    """Names and units of the drive parameters, joint by joint: J_i, B_i, K_i (, Fc_i)."""
    keys = ("J", "B", "K") + (("Fc",) if friction else ())
    return [f"{k}_{i + 1}" for i in range(n) for k in keys], [DRIVE_UNITS[k] for _ in range(n) for k in keys]


def drive_values(fit_values: np.ndarray, n: int, friction: bool) -> dict[str, np.ndarray]:
    """The drive parameters of a parameter vector laid out by :func:`drive_names`."""
    keys = ("J", "B", "K") + (("Fc",) if friction else ())
    table = np.asarray(fit_values[:n * len(keys)]).reshape(n, len(keys))
    return {k: table[:, j].copy() for j, k in enumerate(keys)}


@dataclass(frozen=True)
class LinearFit:
    """The linear identification: the fit and what it says about the drive (and links)."""

    fit: Fit
    drive: dict
    base: BaseParameters | None
    base_truth: np.ndarray | None  # the scenario's base parameters, for comparison


def motor_columns(signals: Signals, r: np.ndarray, q_link: np.ndarray, eps: np.ndarray | None) -> dict:
    """The motor equation's columns at every sample (N, n): theta'', theta', r delta, and the
    friction's smooth sign (with Fc = 1), and its left-hand side tau_m."""
    th, dth, ddth = signals.theta[:3]
    cols = {"J": ddth, "B": dth, "K": r * (r * th - q_link), "tau": signals.tau[0]}
    if eps is not None:
        cols["Fc"] = friction_law(dth, SimpleNamespace(Fc=1.0, friction_velocity=eps))
    return cols


def fit_linear(signals: Signals, arm: FlexibleArm, start: int, stop: int, eps: np.ndarray | None,
               links: bool) -> LinearFit:
    """Identify J, B, K (and Fc where ``eps`` is given, and the base inertial parameters with
    ``links``) from samples [start, stop) of the smoothed ``signals``."""
    n, r = arm.n, arm.drive.r
    sm = signals.smoothing
    q, dq, ddq = signals.q
    motor = motor_columns(signals, r, q, eps)
    delta = r * signals.theta[0] - q
    keys = [k for k in ("J", "B", "K", "Fc") if k in motor]
    base = base_parameters(arm.rigid) if links else None
    # the parallel filter over every column at once, then the regression rows
    blocks = [motor[k] for k in keys] + [motor["tau"], delta]
    if links:
        yb = base.columns(regressor(arm.rigid, q, dq, ddq))  # (N, n, b)
        blocks.append(yb.reshape(yb.shape[0], -1))
    else:
        blocks.append(link_torques(arm.rigid, q, dq, ddq))
    stacked = np.concatenate(blocks, axis=1)
    idx = rows(start, stop, sm)
    filtered = lowpass(stacked, sm)[idx]
    width = len(keys) + 2
    parts = filtered[:, :width * n].reshape(idx.size, width, n)
    cols = {k: parts[:, j] for j, k in enumerate(keys + ["tau", "delta"])}
    names, units = drive_names(n, eps is not None)
    extra = base.size if links else 0
    if links:
        names, units = names + list(base.names), units + list(base.units)
        ylink = filtered[:, width * n:].reshape(idx.size, n, base.size)
    else:
        tau_link = filtered[:, width * n:]
    p = len(names)
    per = len(keys)
    groups = []
    for i in range(n):
        a = np.zeros((idx.size, p))
        for j, k in enumerate(keys):
            a[:, per * i + j] = cols[k][:, i]
        groups.append(Equations(f"motor {i + 1}", a, cols["tau"][:, i]))
    for i in range(n):
        a = np.zeros((idx.size, p))
        a[:, per * i + keys.index("K")] = cols["delta"][:, i]
        if links:
            a[:, per * n:per * n + extra] = -ylink[:, i, :]
            y = np.zeros(idx.size)
        else:
            y = tau_link[:, i]
        groups.append(Equations(f"link {i + 1}", a, y))
    fit = weighted_least_squares(groups, names, units, hint=" (e.g. a joint that never moves)")
    truth = base.of(_standard(arm)) if links else None
    return LinearFit(fit, drive_values(fit.values, n, eps is not None), base, truth)


def _standard(arm: FlexibleArm) -> np.ndarray:
    from .regressor import standard_parameters

    return standard_parameters(arm.rigid)

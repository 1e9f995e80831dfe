"""Logs of robots flexjoint did not simulate (test-only oracle for flexjoint.studies.identification).

scipy's DOP853 integrates the NumPy reference plant :func:`flexjoint.model.plant.flexible_dynamics`
with the rigid-body terms D(q) and C q' + G from Pinocchio (not flexjoint's dynamics or its
compiled engine), under a motor-side PD with a rigid feedforward written here, along a Fourier
excitation designed by ``flexjoint excite``. The log is what encoders and a torque sensor would
give: link angles quantised to 2^19 counts per turn, motor angles to 2^14, the motor torque
with Gaussian noise.
"""

from __future__ import annotations

import fcntl
import json
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.integrate import solve_ivp

from flexjoint.model.arm import FlexibleArm
from flexjoint.model.plant import flexible_dynamics, rest_state
from flexjoint.model.reference import Fourier

LINK_COUNTS = 2**19
MOTOR_COUNTS = 2**14


def pinocchio_model(rigid, urdf: str | None = None) -> pin.Model:
    """Pinocchio's model of a DH arm (tests/pinocchio_oracle.py) or of a robot file (the chain's
    joints kept, every other joint locked at 0)."""
    if urdf is None:
        from pinocchio_oracle import to_pinocchio

        return to_pinocchio(rigid)
    full = pin.buildModelFromUrdf(urdf)
    names = [ln.name for ln in rigid.links]
    lock = [full.getJointId(full.names[i]) for i in range(1, full.njoints) if full.names[i] not in names]
    return pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full


class Terms:
    """``terms(rigid, q, dq) -> (D, C q' + G)`` for :func:`flexible_dynamics`, and the inverse
    dynamics, by Pinocchio."""

    def __init__(self, model: pin.Model):
        self.model, self.data = model, model.createData()

    def __call__(self, rigid, q, dq):
        m = pin.crba(self.model, self.data, q)
        return np.triu(m) + np.triu(m, 1).T, pin.nonLinearEffects(self.model, self.data, q, dq).copy()

    def rnea(self, q, dq, ddq):
        return pin.rnea(self.model, self.data, q, dq, ddq).copy()


def simulate_log(arm: FlexibleArm, ref: Fourier, t_final: float, terms: Terms, kp: float, kd: float,
                 noise: float, relative: bool = False, seed: int = 0, rate: float = 1000.0) -> dict:
    """The log of ``arm`` tracking ``ref`` for ``t_final`` s at ``rate`` Hz, with Gaussian motor
    torque noise of standard deviation ``noise`` N m (``relative``: that fraction of each joint's
    peak |tau_m|). Also returns the true state and torque."""
    d, n = arm.drive, arm.n

    def torque(t, x):
        qr = ref.derivatives(t, 2)
        tau_link = terms.rnea(qr[0], qr[1], qr[2])
        theta_ref = (qr[0] + tau_link / d.K) / d.r
        feedforward = d.J / d.r * qr[2] + d.B / d.r * qr[1] + d.r * tau_link
        if d.coulomb:
            feedforward = feedforward + d.Fc * np.tanh(qr[1] / (d.r * d.friction_velocity))
        return feedforward + kp * (theta_ref - x[2 * n:3 * n]) + kd * (qr[1] / d.r - x[3 * n:4 * n])

    x0 = rest_state(arm, ref(0.0).q, preload=True)
    t_eval = np.arange(int(round(t_final * rate)) + 1) / rate
    start = time.perf_counter()
    sol = solve_ivp(lambda t, x: flexible_dynamics(arm, x, torque(t, x), terms=terms), (0.0, t_eval[-1]), x0,
                    method="DOP853", t_eval=t_eval, rtol=1e-8, atol=1e-8)
    assert sol.status == 0, sol.message
    x = sol.y.T
    tau = np.array([torque(t, xi) for t, xi in zip(sol.t, x)])
    rng = np.random.default_rng(seed)
    link, motor = 2 * np.pi / LINK_COUNTS, 2 * np.pi / MOTOR_COUNTS
    return {"t": sol.t, "q": np.round(x[:, :n] / link) * link, "theta": np.round(x[:, 2 * n:3 * n] / motor) * motor,
            "tau_m": tau + rng.normal(0.0, 1.0, tau.shape) * (noise * np.abs(tau).max(axis=0) if relative else noise),
            "x": x, "tau_true": tau,
            "seconds": time.perf_counter() - start}


def write_csv(log: dict, path: Path, columns=("q", "theta", "tau_m")) -> Path:
    n = log["theta"].shape[1]
    names = ["t"] + [f"{c}_{i + 1}" for c in columns for i in range(n)]
    table = np.column_stack([log["t"]] + [log[c] for c in columns])
    np.savetxt(path, table, delimiter=",", header=",".join(names), comments="", fmt="%.17g")
    return path


def cached(folder: Path, key: str, make) -> dict:
    """``make()``'s log, computed once for every pytest-xdist worker: stored in ``folder`` (shared
    by the workers) under a lock."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{key}.npz"
    with open(folder / f"{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if not path.exists():
                log = make()
                tmp = folder / f"{key}.tmp.npz"
                np.savez(tmp, **{k: v for k, v in log.items() if k != "seconds"},
                         meta=json.dumps({"seconds": log["seconds"]}))
                tmp.replace(path)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    with np.load(path) as data:
        return {k: data[k] for k in data.files}

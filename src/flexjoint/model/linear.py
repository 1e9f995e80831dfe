"""The flexible-joint plant linearised about an equilibrium, as a python-control ``StateSpace``.

At link angles q0 with the springs carrying gravity (theta0 = (q0 + K^-1 G(q0)) / r, at rest),
eq. (4)-(5) linearise to, with dG = dG/dq at q0 (Coriolis terms are quadratic in the rates and
drop out; the equilibrium makes the derivative of D^-1 vanish against the zero net torque):

    D(q0) dq'' = -(K + dG) dq + K r dtheta
    J dtheta'' = r K dq - r^2 K dtheta - B dtheta' + du

and for an electric drive the circuit, L di' = dv - R di - kb dtheta' with km di the torque
(L > 0), or km (dv - kb dtheta') / R (L = 0). dG comes from central differences of the NumPy
gravity (step 1e-6 rad). python-control is the optional ``control`` extra.
"""

from __future__ import annotations

import numpy as np

from .dynamics import gravity, mass_matrix
from ..util.errors import InputError
from .arm import FlexibleArm
from .plant import rest_state


def equilibrium(arm: FlexibleArm, q0) -> tuple[np.ndarray, np.ndarray]:
    """(x0, u0): the rest state at ``q0`` with the springs holding gravity, and the input that
    holds it (motor torque r G(q0), or the voltage R i0 of an electric drive)."""
    q0 = np.asarray(q0, dtype=float)
    x0 = rest_state(arm, q0, preload=True)
    d = arm.drive
    torque = d.r * gravity(arm.rigid, q0)
    u0 = torque if not d.electric else d.R * torque / d.km
    return x0, u0


def gravity_jacobian(arm: FlexibleArm, q0, step: float = 1e-6) -> np.ndarray:
    """dG/dq at q0 (n, n), N m/rad, by central differences."""
    q0 = np.asarray(q0, dtype=float)
    cols = []
    for j in range(arm.n):
        e = np.zeros(arm.n)
        e[j] = step
        cols.append((gravity(arm.rigid, q0 + e) - gravity(arm.rigid, q0 - e)) / (2 * step))
    return np.column_stack(cols)


def matrices(arm: FlexibleArm, q0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of the linearisation at ``q0``; outputs are the link angles q."""
    n, d = arm.n, arm.drive
    q0 = np.asarray(q0, dtype=float)
    if q0.shape != (n,):
        raise InputError("q0", f"needs {n} link angles, got {q0.size}")
    nx = (5 if d.inductive else 4) * n
    eye = np.eye(n)
    dinv = np.linalg.inv(mass_matrix(arm.rigid, q0))
    k = np.diag(d.K)
    a = np.zeros((nx, nx))
    b = np.zeros((nx, n))
    q, dq, th, dth, cur = (slice(i * n, (i + 1) * n) for i in range(5))
    a[q, dq] = eye
    a[dq, q] = -dinv @ (k + gravity_jacobian(arm, q0))
    a[dq, th] = dinv @ k @ np.diag(d.r)
    a[th, dth] = eye
    a[dth, q] = np.diag(d.r * d.K / d.J)
    a[dth, th] = -np.diag(d.r**2 * d.K / d.J)
    a[dth, dth] = -np.diag(d.B / d.J)
    if d.coulomb:  # the smooth sign's slope at rest, Fc / friction_velocity
        a[dth, dth] -= np.diag(d.Fc / (d.friction_velocity * d.J))
    if not d.electric:
        b[dth] = np.diag(1.0 / d.J)
    elif d.inductive:
        a[dth, cur] = np.diag(d.km / d.J)
        a[cur, dth] = -np.diag(d.kb / d.L)
        a[cur, cur] = -np.diag(d.R / d.L)
        b[cur] = np.diag(1.0 / d.L)
    else:
        a[dth, dth] -= np.diag(d.km * d.kb / (d.R * d.J))
        b[dth] = np.diag(d.km / (d.R * d.J))
    c = np.zeros((n, nx))
    c[:, q] = eye
    return a, b, c


def linearize(arm: FlexibleArm, q0):
    """The plant (4)-(5) (with the circuits of an electric drive) linearised about the
    equilibrium at link angles ``q0`` (springs holding gravity, at rest), as a
    ``control.StateSpace``.

    Parameters
    ----------
    arm : FlexibleArm
    q0 : array_like, shape (n,)
        Link angles of the equilibrium, rad.

    Returns
    -------
    control.StateSpace
        States ``q1..qn, dq1.., theta1.., dtheta1..`` (and ``i1..`` for an inductive drive) as
        deviations from :func:`equilibrium`; inputs ``tau_m1..`` (N m) or ``v1..`` (V) as
        deviations from its u0; outputs the link angles ``q1..``.

    Raises
    ------
    InputError
        python-control is not installed (``pip install control``, the ``control`` extra), or q0
        has the wrong size.
    """
    try:
        import control
    except ImportError:
        raise InputError("linearize", "needs python-control: pip install control (flexjoint's [control] extra)") from None
    n, d = arm.n, arm.drive
    a, b, c = matrices(arm, q0)
    groups = ["q", "dq", "theta", "dtheta"] + (["i"] if d.inductive else [])
    states = [f"{g}{j + 1}" for g in groups for j in range(n)]
    inputs = [f"{'v' if d.electric else 'tau_m'}{j + 1}" for j in range(n)]
    return control.ss(a, b, c, np.zeros((n, n)), states=states, inputs=inputs,
                      outputs=[f"q{j + 1}" for j in range(n)], name=f"{arm.rigid.name} at q0")

"""The flexible-joint plant of eq. (4)-(5) as a pure right-hand side, plus its energy, its
stiffest mode and its stiff-joint (rigid) limit.

State layout: ``x = [q, q', theta, theta']`` (4n), link angles q and motor angles theta in rad;
with an inductive electric drive (:class:`~flexjoint.model.arm.Drive` with L > 0) the motor currents
i (A) follow, ``x = [q, q', theta, theta', i]`` (5n). The input is the motor torque, or for an
electric drive the motor voltage v, with ``L i' + R i + kb theta' = v`` and ``tau_m = km i``.
"""

from __future__ import annotations

import numpy as np

from .dynamics import gravity, mass_and_bias, mass_matrix, potential_energy
from .arm import FlexibleArm


def split_state(x: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(q, q', theta, theta')`` views of a plant state (works on time-first arrays too)."""
    return x[..., :n], x[..., n:2 * n], x[..., 2 * n:3 * n], x[..., 3 * n:4 * n]


def state_size(arm: FlexibleArm) -> int:
    """Length of the plant state: 4n, or 5n with the motor currents of an inductive drive."""
    return (5 if arm.drive.inductive else 4) * arm.n


def currents(arm: FlexibleArm, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Motor currents, A (time-first arrays too): the state's for an inductive drive, else
    ``(v - kb theta') / R`` of the quasi-static circuit; NaN for a torque-driven arm."""
    n, d = arm.n, arm.drive
    if not d.electric:
        return np.full(np.shape(u), np.nan)
    if d.inductive:
        return x[..., 4 * n:5 * n]
    return (u - d.kb * x[..., 3 * n:4 * n]) / d.R


def motor_torque(arm: FlexibleArm, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """tau_m of eq. (5): the input itself, or ``km i`` for an electric drive."""
    return u if not arm.drive.electric else arm.drive.km * currents(arm, x, u)


def rest_state(arm: FlexibleArm, q0: np.ndarray, preload: bool = False) -> np.ndarray:
    """A state at rest at link angles ``q0``.

    With ``preload=False`` the springs are relaxed (theta = q / r). With ``preload=True`` they
    carry gravity, theta = (q + K^-1 G(q)) / r, so the arm is in static balance.
    """
    q0 = np.asarray(q0, dtype=float)
    d = arm.drive
    theta = q0 / d.r
    held = np.zeros(arm.n)
    if preload:
        held = gravity(arm.rigid, q0)
        theta = (q0 + held / d.K) / d.r
    parts = [q0, np.zeros(arm.n), theta, np.zeros(arm.n)]
    if d.inductive:  # the currents that hold the springs' load: km i = r K (r theta - q)
        parts.append(d.r * held / d.km)
    return np.concatenate(parts)


def flexible_dynamics(arm: FlexibleArm, x: np.ndarray, tau_m: np.ndarray,
                      tau_ext: np.ndarray | None = None, terms=mass_and_bias) -> np.ndarray:
    """Time derivative of the plant state, eq. (4)-(5).

    D(q) q'' + C(q, q') q' + G(q) = K (r theta - q) - phi
    J theta'' + B theta' [+ Fc tanh(theta' / friction_velocity)] + r K (r theta - q) = tau_m

    (the Coulomb term only for a drive that has it, :attr:`flexjoint.model.arm.Drive.coulomb`).

    Parameters
    ----------
    arm : FlexibleArm
    x : ndarray, shape (4n,) or (5n,)
    tau_m : ndarray, shape (n,)
        Motor torques, N m; for an electric drive, the motor voltages v, V.
    tau_ext : ndarray, shape (n,), optional
        External disturbance phi on the link side (eq. 39), N m.
    terms : callable
        ``terms(rigid, q, dq) -> (D, C q' + G)``: :func:`flexjoint.model.dynamics.mass_and_bias`
        (NumPy reference) or its compiled twin :func:`flexjoint.model.kernels.mass_and_bias`. If it
        has a ``solve`` attribute, that solves D q'' = rhs (the compiled Cholesky); otherwise
        :func:`numpy.linalg.solve` does.
    """
    n = arm.n
    x = np.asarray(x, dtype=float)
    q, dq, theta, dtheta = split_state(x, n)
    d = arm.drive
    spring = d.K * (d.r * theta - q)
    mass, bias = terms(arm.rigid, q, dq)
    rhs = spring - bias
    if tau_ext is not None:
        rhs = rhs - tau_ext
    ddq = getattr(terms, "solve", np.linalg.solve)(mass, rhs)
    ddtheta = (motor_torque(arm, x, tau_m) - d.B * dtheta - d.r * spring) / d.J
    if d.coulomb:
        ddtheta = ddtheta - d.Fc * np.tanh(dtheta / d.friction_velocity) / d.J
    if d.inductive:
        di = (tau_m - d.R * x[4 * n:5 * n] - d.kb * dtheta) / d.L
        return np.concatenate((dq, ddq, dtheta, ddtheta, di))
    return np.concatenate((dq, ddq, dtheta, ddtheta))


def current_law(i, v, dtheta, circuit):
    """The armature current: the state ``i`` of an inductive circuit, or (L = 0) the quasi-static
    ``(v - kb theta') / R`` (traced; shared by the plant and the recorder's metrics)."""
    return i if i is not None else (v - circuit.kb * dtheta) / circuit.R


def spring_law(theta, q, plant):
    """The link-side joint torque K (r theta - q) of eq. (4) (traced; shared by the plant and the
    recorder's metrics)."""
    return plant.K * (plant.r * theta - q)


def friction_law(dtheta, friction):
    """Motor-side Coulomb friction with a smooth sign, ``Fc tanh(theta' / friction_velocity)``
    (traced; the plant's term, and the identification's regressor column with Fc = 1)."""
    return friction.Fc * np.tanh(dtheta / friction.friction_velocity)


def plant_law(x, u, phi, plant):
    """Eq. (4)-(5) for the compiled loops, on the state views ``x`` (q, dq, theta, dtheta, and the
    currents i of an inductive drive), the input u (motor torque, or voltage for an electric
    drive: ``plant.electric`` holds R, L, kb, km) and link-side disturbance phi, with ``plant``
    the arm's traced model (:class:`flexjoint.engine.specialised.context.TracedModel`); returns
    (q', q'', theta', theta''[, i']). :func:`flexible_dynamics` is the NumPy reference."""
    mass, bias = plant.mass_bias(x.q, x.dq)
    spring = spring_law(x.theta, x.q, plant)
    ddq = plant.solve(mass, spring - bias - phi)
    damping = plant.B * x.dtheta
    if plant.friction is not None:  # a drive with Coulomb friction
        damping = damping + friction_law(x.dtheta, plant.friction)
    if plant.electric is None:
        return x.dq, ddq, x.dtheta, (u - damping - plant.r * spring) / plant.J
    e = plant.electric
    ddtheta = (e.km * current_law(x.i, u, x.dtheta, e) - damping - plant.r * spring) / plant.J
    if x.i is None:  # quasi-static circuit: no current state
        return x.dq, ddq, x.dtheta, ddtheta
    return x.dq, ddq, x.dtheta, ddtheta, (u - e.R * x.i - e.kb * x.dtheta) / e.L


def energy(arm: FlexibleArm, x: np.ndarray) -> float:
    """Total energy, J: link and rotor kinetic, gravity and spring potential, and the magnetic
    energy 0.5 L i^2 of an inductive drive's windings."""
    n = arm.n
    x = np.asarray(x, dtype=float)
    q, dq, theta, dtheta = split_state(x, n)
    d = arm.drive
    kinetic = 0.5 * dq @ mass_matrix(arm.rigid, q) @ dq + 0.5 * np.sum(d.J * dtheta**2)
    spring = 0.5 * np.sum(d.K * (d.r * theta - q) ** 2)
    magnetic = 0.5 * np.sum(d.L * x[4 * n:5 * n] ** 2) if d.inductive else 0.0
    return float(kinetic + spring + magnetic + potential_energy(arm.rigid, q))


def stiffest_mode(arm: FlexibleArm, q: np.ndarray) -> float:
    """Largest undamped natural frequency (rad/s) of the linearised plant at link angles ``q``.

    Solves the generalised eigenproblem of the spring stiffness, [[K, -rK], [-rK, r^2 K]], over
    the inertia it acts on, blockdiag(D(q), J).
    """
    d = arm.drive
    kmat = np.block([[np.diag(d.K), -np.diag(d.r * d.K)], [-np.diag(d.r * d.K), np.diag(d.r**2 * d.K)]])
    n = arm.n
    mmat = np.zeros((2 * n, 2 * n))
    mmat[:n, :n] = mass_matrix(arm.rigid, q)
    mmat[n:, n:] = np.diag(d.J)
    low_inv = np.linalg.inv(np.linalg.cholesky(mmat))  # K x = w^2 M x as a symmetric eigenproblem
    return float(np.sqrt(np.linalg.eigvalsh(low_inv @ kmat @ low_inv.T).max()))


def rigid_limit_dynamics(arm: FlexibleArm, x_rigid: np.ndarray, tau_m: np.ndarray) -> np.ndarray:
    """The K -> infinity limit of eq. (4)-(5): a rigid arm with reflected rotor inertia.

    With q = r theta, (D + J / r^2) q'' + (C + B / r^2) q' + G = tau_m / r.
    ``x_rigid = [q, q']``; returns its derivative.
    """
    n = arm.n
    q, dq = x_rigid[:n], x_rigid[n:]
    d = arm.drive
    mass, bias = mass_and_bias(arm.rigid, q, dq)
    motor = tau_m / d.r
    if d.coulomb:  # the friction at the motor speed theta' = q' / r, seen through the gear
        motor = motor - d.Fc * np.tanh(dq / (d.r * d.friction_velocity)) / d.r
    ddq = np.linalg.solve(mass + np.diag(d.J / d.r**2), motor - bias - d.B / d.r**2 * dq)
    return np.concatenate((dq, ddq))

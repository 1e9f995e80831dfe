"""Pure rigid-body dynamics of a serial arm, eq. (1): D(q) q'' + C(q, q') q' + G(q) = tau.

Every function takes the model first and never changes it. ``mass_matrix``, ``coriolis_matrix``
and ``gravity`` come from the COM Jacobians (the Lagrangian form); ``inverse_dynamics`` is an
independent recursive Newton-Euler pass, so the tests can check one against the other.
"""

from __future__ import annotations

import numpy as np

from .kinematics import Kinematics, cross, jacobian_rates, kinematics
from .arm import FlexibleArm, RigidArm


def _rigid(model: RigidArm | FlexibleArm) -> RigidArm:
    return model.rigid if isinstance(model, FlexibleArm) else model


def _mass_matrix(arm: RigidArm, kin: Kinematics) -> np.ndarray:
    n = arm.n
    av = (np.sqrt(arm._mass)[:, None, None] * kin.jv).reshape(3 * n, n)
    bw = (kin.rl.transpose(0, 2, 1) @ kin.jw).reshape(3 * n, n)
    return av.T @ av + bw.T @ bw


def _coriolis_matrix(arm: RigidArm, kin: Kinematics, dq: np.ndarray) -> np.ndarray:
    n = arm.n
    jv_dot, jw_dot, omega = jacobian_rates(arm, kin, dq)
    sm = np.sqrt(arm._mass)[:, None, None]
    cv = (sm * kin.jv).reshape(3 * n, n).T @ (sm * jv_dot).reshape(3 * n, n)
    iw = kin.iw
    # body term B(w) = (S(w) I - I S(w) - S(I w)) / 2, the Christoffel-consistent split of w x I w
    iw_jw = (iw @ kin.jw).transpose(0, 2, 1)  # (link, joint, xyz)
    i_w = np.einsum("iab,ib->ia", iw, omega)
    spin = 0.5 * (cross(omega[:, None, :], iw_jw) - cross(i_w[:, None, :], kin.jw.transpose(0, 2, 1)))
    spin = spin.transpose(0, 2, 1) - 0.5 * iw @ cross(omega[:, None, :], kin.jw.transpose(0, 2, 1)).transpose(0, 2, 1)
    cw = kin.jw.reshape(3 * n, n).T @ (iw @ jw_dot + spin).reshape(3 * n, n)
    return cv + cw


def _gravity(arm: RigidArm, kin: Kinematics) -> np.ndarray:
    return -np.einsum("icj,c,i->j", kin.jv, arm.gravity, arm._mass)


def mass_matrix(model: RigidArm | FlexibleArm, q: np.ndarray) -> np.ndarray:
    """Link inertia matrix D(q) of eq. (1), shape (n, n), symmetric positive definite.

    Parameters
    ----------
    model : RigidArm or FlexibleArm
        The arm (a flexible arm's ``.rigid`` part is used).
    q : array_like, shape (n,)
        Joint angles in rad.
    """
    arm = _rigid(model)
    return _mass_matrix(arm, kinematics(arm, q))


def coriolis_matrix(model: RigidArm | FlexibleArm, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """Coriolis/centrifugal matrix C(q, q') of eq. (1), shape (n, n).

    C = sum_i m_i Jv_i^T Jv_i' + Jw_i^T (I_i Jw_i' + B_i(w_i) Jw_i), with the body term
    B(w) = (S(w) I - I S(w) - S(I w)) / 2. This is the Christoffel-symbol factorisation: D' - 2C
    is skew-symmetric and C(q, x) y = C(q, y) x (Echeandia & Wensing 2021, the form Pinocchio's
    ``computeCoriolisMatrix`` returns).
    """
    arm = _rigid(model)
    return _coriolis_matrix(arm, kinematics(arm, q), np.asarray(dq, dtype=float))


def gravity(model: RigidArm | FlexibleArm, q: np.ndarray) -> np.ndarray:
    """Gravity torque G(q) of eq. (1), shape (n,), N m."""
    arm = _rigid(model)
    return _gravity(arm, kinematics(arm, q))


def rigid_terms(model: RigidArm | FlexibleArm, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """D(q), C(q, q') and G(q) from one kinematics pass (what controllers and plants need)."""
    arm = _rigid(model)
    kin = kinematics(arm, q)
    return _mass_matrix(arm, kin), _coriolis_matrix(arm, kin, np.asarray(dq, dtype=float)), _gravity(arm, kin)


# 3-vectors as tuples of floats, for _newton_euler
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _scale(s, a):
    return (s * a[0], s * a[1], s * a[2])


def _matvec(m, v):
    return (m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2], m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
            m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2])


def _newton_euler(arm: RigidArm, kin: Kinematics, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
    """Recursive Newton-Euler in base-frame coordinates: velocities and accelerations outward
    from the base, forces and moments inward from the tip. Gravity enters as an upward base
    acceleration. Written on Python floats (3-tuples): on arrays of 3 numbers NumPy's per-call
    cost is several times the arithmetic."""
    n = arm.n
    z, o, com, inertia = kin.z.tolist(), kin.o.tolist(), kin.com.tolist(), kin.iw.tolist()
    mass, dq, ddq = arm._mass.tolist(), np.asarray(dq, float).tolist(), np.asarray(ddq, float).tolist()
    w = dw = (0.0, 0.0, 0.0)  # angular velocity and acceleration of link i
    a_o = _scale(-1.0, arm.gravity.tolist())  # acceleration of o_i
    force, moment = [], []  # of each link, the moment about its centre of mass
    for i in range(n):
        if i:  # o_i is a point of link i-1
            lever = _sub(o[i], o[i - 1])
            a_o = _add(a_o, _add(_cross(dw, lever), _cross(w, _cross(w, lever))))
        z_dq = _scale(dq[i], z[i])
        dw = _add(dw, _add(_scale(ddq[i], z[i]), _cross(w, z_dq)))
        w = _add(w, z_dq)
        rc = _sub(com[i], o[i])
        a_c = _add(a_o, _add(_cross(dw, rc), _cross(w, _cross(w, rc))))
        force.append(_scale(mass[i], a_c))
        moment.append(_add(_matvec(inertia[i], dw), _cross(w, _matvec(inertia[i], w))))
    tau = [0.0] * n
    f = m = (0.0, 0.0, 0.0)  # force of links i..n-1 and their moment about o_i
    for i in reversed(range(n)):
        if i < n - 1:
            m = _add(m, _cross(_sub(o[i + 1], o[i]), f))
        m = _add(m, _add(moment[i], _cross(_sub(com[i], o[i]), force[i])))
        f = _add(f, force[i])
        tau[i] = z[i][0] * m[0] + z[i][1] * m[1] + z[i][2] * m[2]
    return np.array(tau)


def inverse_dynamics(model: RigidArm | FlexibleArm, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
    """Joint torques tau of eq. (1) for a given motion, by recursive Newton-Euler, shape (n,).

    Independent of the Jacobian-based :func:`mass_matrix`, :func:`coriolis_matrix` and
    :func:`gravity`, which the tests check it against.
    """
    arm = _rigid(model)
    return _newton_euler(arm, kinematics(arm, q), np.asarray(dq, dtype=float), np.asarray(ddq, dtype=float))


#: The last call of :func:`mass_and_bias`: (arm, q bytes, q' bytes, D, h). A model-based
#: controller and the plant ask for the same state at every stage of a noise-free run.
_last_mass_and_bias: tuple | None = None


def mass_and_bias(model: RigidArm | FlexibleArm, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """D(q) and the bias h = C(q, q') q' + G(q) from one kinematics pass (what plants and
    model-based controllers need in their inner loop). Fresh arrays on every call."""
    global _last_mass_and_bias
    arm = _rigid(model)
    q = np.asarray(q, dtype=float)
    dq = np.asarray(dq, dtype=float)
    key = (q.tobytes(), dq.tobytes())
    last = _last_mass_and_bias
    if last is not None and last[0] is arm and last[1:3] == key:
        return last[3].copy(), last[4].copy()
    kin = kinematics(arm, q)
    mass, bias = _mass_matrix(arm, kin), _newton_euler(arm, kin, dq, np.zeros(arm.n))
    _last_mass_and_bias = (arm, *key, mass, bias)
    return mass.copy(), bias.copy()


def forward_dynamics(model: RigidArm | FlexibleArm, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Joint accelerations q'' = D^-1 (tau - C q' - G), shape (n,)."""
    mass, bias = mass_and_bias(model, q, dq)
    return np.linalg.solve(mass, np.asarray(tau, dtype=float) - bias)


def potential_energy(model: RigidArm | FlexibleArm, q: np.ndarray) -> float:
    """Gravitational potential energy of the links, J (zero at the base-frame origin)."""
    arm = _rigid(model)
    kin = kinematics(arm, q)
    return float(-arm._mass @ (kin.com @ arm.gravity))


def kinetic_energy(model: RigidArm | FlexibleArm, q: np.ndarray, dq: np.ndarray) -> float:
    """Kinetic energy of the links, 0.5 q'^T D(q) q', J."""
    dq = np.asarray(dq, dtype=float)
    return float(0.5 * dq @ mass_matrix(model, q) @ dq)


def end_effector(model: RigidArm | FlexibleArm, q: np.ndarray) -> np.ndarray:
    """Position of the end-effector frame's origin (frame n: the last DH frame, or the last
    link's frame times ``tip``) in the base frame, m."""
    arm = _rigid(model)
    return kinematics(arm, q).o[-1].copy()

"""The rigid-body torque regressor, D(q) q'' + C(q, q') q' + G(q) = Y(q, q', q'') phi, over many
samples at once, and the base parameters it identifies.

phi holds 10 standard inertial parameters per link, in the link's own frame (frame i+1 of
:mod:`flexjoint.model.kinematics`): mass m, first moments m c (3), and the inertia about the frame's
origin I_o = I_c + m (|c|^2 1 - c c^T) as (xx, xy, xz, yy, yz, zz). Y comes from the
Newton-Euler equations of each link written in its frame, which are linear in phi
(Khalil & Dombre, "Modeling, Identification and Control of Robots", 2002, ch. 9):

    f = m a + alpha x (m c) + w x (w x (m c))
    n_o = I_o alpha + w x (I_o w) + (m c) x a

with w, alpha the link's angular velocity and acceleration and a the acceleration of its frame
origin minus gravity, then summed from the tip to each joint axis. Not every parameter
reaches the torques: :func:`base_parameters` finds the independent combinations (QR with column
pivoting on random motions, Gautier 1990).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...model.arm import RigidArm

NAMES = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz")
UNITS = ("kg", "kg m", "kg m", "kg m", "kg m^2", "kg m^2", "kg m^2", "kg m^2", "kg m^2", "kg m^2")


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for vectors stored as rows of components, (3, N)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _rotate(rot: np.ndarray, v: np.ndarray) -> np.ndarray:
    """rot v for rotations (3, 3, N) and vectors (3, N)."""
    return rot[:, 0] * v[0] + rot[:, 1] * v[1] + rot[:, 2] * v[2]


def _unrotate(rot: np.ndarray, v: np.ndarray) -> np.ndarray:
    """rot^T v for rotations (3, 3, N) and vectors (3, N)."""
    return np.array([np.einsum("kn,kn->n", rot[:, j], v) for j in range(3)])


@dataclass(frozen=True)
class _Link:
    """One link's motion at N samples: its joint axis z and origin o (base frame), its frame's
    rotation and origin p, and in its own frame the angular velocity w, angular acceleration
    alpha and the acceleration a of p (gravity as lift); vectors (3, N), rotations (3, 3, N)."""

    z: np.ndarray
    o: np.ndarray
    rot: np.ndarray
    p: np.ndarray
    w: np.ndarray
    alpha: np.ndarray
    a: np.ndarray


def _motion(arm: RigidArm, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> list[_Link]:
    """The forward Newton-Euler pass (kinematics, velocities, accelerations) of every link."""
    q, dq, ddq = (np.atleast_2d(np.asarray(x, dtype=float)).T for x in (q, dq, ddq))  # (n, N)
    n, samples = q.shape
    base = np.eye(4) if arm._frame0 is None else arm._frame0
    rot = np.broadcast_to(base[:3, :3][:, :, None], (3, 3, samples))
    origin = np.broadcast_to(base[:3, 3][:, None], (3, samples))
    w = np.zeros((3, samples))
    alpha = np.zeros((3, samples))
    accel = np.broadcast_to(-arm.gravity[:, None], (3, samples))
    angle = q + arm._offset[:, None]
    cos, sin = np.cos(angle), np.sin(angle)
    links = []
    for i in range(n):
        z = rot[:, 2]
        # R Rz(angle): its first two columns turn, the third (the axis) stays
        turned = (rot[:, 0] * cos[i] + rot[:, 1] * sin[i], rot[:, 1] * cos[i] - rot[:, 0] * sin[i], z)
        static = arm._static[i]
        nxt = np.stack([sum(turned[k] * static[k, c] for k in range(3)) for c in range(3)], axis=1)
        point = origin + sum(turned[k] * static[k, 3] for k in range(3))
        spin = z * dq[i]
        alpha = alpha + z * ddq[i] + _cross(w, spin)
        w = w + spin
        lever = point - origin
        accel = accel + _cross(alpha, lever) + _cross(w, _cross(w, lever))
        links.append(_Link(z, origin, nxt, point, _unrotate(nxt, w), _unrotate(nxt, alpha), _unrotate(nxt, accel)))
        rot, origin = nxt, point
    return links


def _tip_sums(links: list[_Link], force: list[np.ndarray], moment: list[np.ndarray]) -> np.ndarray:
    """Joint j's torque about its axis from the link wrenches (base frame; moments about each
    link's frame origin), summed over links j..n-1: arrays (3, N, ...) -> (N, n, ...)."""
    n = len(links)
    out = None
    f_out = m_out = None
    for j in range(n - 1, -1, -1):
        if f_out is None:
            f_out, m_out = force[j], moment[j] + _cross_any(links[j].p, force[j])
        else:
            f_out = f_out + force[j]
            m_out = m_out + moment[j] + _cross_any(links[j].p, force[j])
        about = m_out - _cross_any(links[j].o, f_out)  # moments about the base origin, moved to o_j
        tau = np.einsum("kn,kn...->n...", links[j].z, about)
        if out is None:
            out = np.zeros((tau.shape[0], n) + tau.shape[1:])
        out[:, j] = tau
    return out


def _cross_any(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for a (3, N) and b (3, N, ...)."""
    extra = (slice(None),) + (None,) * (b.ndim - 2)
    a0, a1, a2 = a[0][extra], a[1][extra], a[2][extra]
    return np.array([a1 * b[2] - a2 * b[1], a2 * b[0] - a0 * b[2], a0 * b[1] - a1 * b[0]])


def standard_parameters(arm: RigidArm) -> np.ndarray:
    """phi of ``arm`` (10 n), in the order of :data:`NAMES` per link."""
    out = []
    for m, c, inertia in zip(arm._mass, arm._com, arm._inertia):
        io = inertia + m * (c @ c * np.eye(3) - np.outer(c, c))
        out.append([m, *(m * c), io[0, 0], io[0, 1], io[0, 2], io[1, 1], io[1, 2], io[2, 2]])
    return np.asarray(out, dtype=float).reshape(-1)


def parameter_names(n: int) -> list[str]:
    """``link<i>.<name>`` for the 10 n standard parameters."""
    return [f"link{i + 1}.{name}" for i in range(n) for name in NAMES]


def _inertia_times(v: np.ndarray) -> np.ndarray:
    """L(v) with I v = L(v) (xx, xy, xz, yy, yz, zz), for v (3, N): shape (3, N, 6)."""
    x, y, z = v
    zero = np.zeros_like(x)
    return np.array([[x, y, z, zero, zero, zero], [zero, x, zero, y, z, zero],
                     [zero, zero, x, zero, y, z]]).transpose(0, 2, 1)


def regressor(arm: RigidArm, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
    """Y(q, q', q'') for N samples (rows of q, dq, ddq, each (N, n)): shape (N, n, 10 n)."""
    links = _motion(arm, q, dq, ddq)
    n = len(links)
    samples = links[0].z.shape[1]
    forces, moments = [], []
    for i, link in enumerate(links):
        w, al, a = link.w, link.alpha, link.a
        force = np.zeros((3, samples, 10 * n))  # in the link's frame, then rotated
        moment = np.zeros((3, samples, 10 * n))
        col = 10 * i
        force[:, :, col] = a
        for k in range(3):  # f = m a + alpha x mc + w x (w x mc), column mc_k = e_k
            e = np.zeros((3, 1))
            e[k] = 1.0
            force[:, :, col + 1 + k] = _cross(al, e) + _cross(w, _cross(w, e))
            moment[:, :, col + 1 + k] = -_cross(a, e)  # mc x a
        moment[:, :, col + 4:col + 10] = _inertia_times(al) + _cross_any(w, _inertia_times(w))
        forces.append(np.einsum("ijn,jnp->inp", link.rot, force))
        moments.append(np.einsum("ijn,jnp->inp", link.rot, moment))
    return _tip_sums(links, forces, moments)


def link_torques(arm: RigidArm, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
    """D(q) q'' + C q' + G of ``arm`` at N samples (rows), (N, n): the same Newton-Euler
    equations as :func:`regressor`, with the arm's own parameters put in first."""
    links = _motion(arm, q, dq, ddq)
    forces, moments = [], []
    for link, m, c, inertia in zip(links, arm._mass, arm._com, arm._inertia):
        mc = (m * c)[:, None]
        io = inertia + m * (c @ c * np.eye(3) - np.outer(c, c))
        w, al, a = link.w, link.alpha, link.a
        force = m * a + _cross(al, mc) + _cross(w, _cross(w, mc))
        moment = io @ al + _cross(w, io @ w) + _cross(mc, a)
        forces.append(_rotate(link.rot, force))
        moments.append(_rotate(link.rot, moment))
    return _tip_sums(links, forces, moments)


@dataclass(frozen=True)
class BaseParameters:
    """The independent combinations of the standard parameters: beta = phi[independent] +
    combine @ phi[dependent] (columns of Y that are zero, or combinations of others, drop out).

    Attributes
    ----------
    independent, dependent : ndarray of int
        Indices into phi (the dependent ones include those that never reach a torque).
    combine : ndarray (b, len(dependent))
    names : list of str
        One per base parameter: its leading standard parameter, ``+ ...`` when others regroup
        into it.
    """

    independent: np.ndarray
    dependent: np.ndarray
    combine: np.ndarray
    names: list[str]
    units: list[str]

    @property
    def size(self) -> int:
        return self.independent.size

    def of(self, phi: np.ndarray) -> np.ndarray:
        """beta of a standard parameter vector phi."""
        return phi[self.independent] + self.combine @ phi[self.dependent]

    def columns(self, y: np.ndarray) -> np.ndarray:
        """The base regressor Y_b: the independent columns of Y (..., 10 n)."""
        return y[..., self.independent]

    def describe(self, k: int, n: int) -> str:
        """Base parameter k as its combination of standard parameters."""
        names = parameter_names(n)
        terms = [names[self.independent[k]]]
        for c, d in zip(self.combine[k], self.dependent):
            if abs(c) > 1e-9:
                terms.append(f"{c:+.4g} {names[d]}")
        return " ".join(terms)


def base_parameters(arm: RigidArm, samples: int = 400, seed: int = 0, tol: float = 1e-8) -> BaseParameters:
    """The base parameters of ``arm``'s regressor, from random motions (they depend on the
    arm's geometry only, not on its inertias)."""
    from scipy.linalg import qr

    rng = np.random.default_rng(seed)
    n = arm.n
    q = rng.uniform(-np.pi, np.pi, (samples, n))
    dq = rng.uniform(-2.0, 2.0, (samples, n))
    ddq = rng.uniform(-5.0, 5.0, (samples, n))
    w = regressor(arm, q, dq, ddq).reshape(samples * n, 10 * n)
    scale = np.linalg.norm(w, axis=0)
    alive = scale > tol * scale.max()
    _, r, perm = qr(w[:, alive] / scale[alive], mode="economic", pivoting=True)
    diag = np.abs(np.diag(r))
    rank = int(np.sum(diag > tol * diag[0]))
    cols = np.flatnonzero(alive)
    independent = cols[perm[:rank]]
    order = np.argsort(independent)
    independent = independent[order]
    dependent = np.setdiff1d(np.arange(10 * n), independent)
    # Y_d = Y_b X (least squares, exact up to rounding): beta = phi_b + X phi_d
    x = np.linalg.lstsq(w[:, independent], w[:, dependent], rcond=None)[0] if dependent.size else np.zeros((rank, 0))
    x[np.abs(x) < 1e-10] = 0.0
    names = parameter_names(n)
    labels, units = [], []
    for k, idx in enumerate(independent):
        extra = int(np.sum(np.abs(x[k]) > 1e-9))
        labels.append(names[idx] + (f" + {extra} regrouped" if extra else ""))
        units.append(UNITS[idx % 10])
    return BaseParameters(independent, dependent, x, labels, units)

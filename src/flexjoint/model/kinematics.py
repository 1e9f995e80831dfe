"""Forward kinematics of a serial arm: frames, joint axes and centre-of-mass Jacobians.

Conventions (:class:`~flexjoint.model.arm.RigidArm`): joint i (0-based) turns about ``z_i``, the z
axis of frame i, at its origin ``o_i``; link i carries frame i+1 (``A_i = Rz(q_i + offset_i)
S_i``), in which its centre of mass is held. Positions are in the arm's base frame. Array layouts
are ``(link, xyz, joint)`` for Jacobians.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .arm import RigidArm

_LEVI_CIVITA = np.zeros((3, 3, 3))
_LEVI_CIVITA[0, 1, 2] = _LEVI_CIVITA[1, 2, 0] = _LEVI_CIVITA[2, 0, 1] = 1.0
_LEVI_CIVITA[0, 2, 1] = _LEVI_CIVITA[2, 1, 0] = _LEVI_CIVITA[1, 0, 2] = -1.0
_IDENTITY = np.eye(4)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis, broadcasting (leaner than ``np.cross`` on tiny arrays)."""
    return np.einsum("kij,...i,...j->...k", _LEVI_CIVITA, a, b)


class Kinematics(NamedTuple):
    """Kinematic quantities at one configuration (all in base-frame coordinates)."""

    rot: np.ndarray  # (n, 3, 3) rotation of frame i+1 (link i)
    z: np.ndarray  # (n, 3) axis of joint i
    o: np.ndarray  # (n + 1, 3) origin of frame i (o[n] is the end effector)
    com: np.ndarray  # (n, 3) centre of mass of link i
    lower: np.ndarray  # (n, n) mask: joint j moves link i iff j <= i
    jv: np.ndarray  # (n, 3, n) linear COM Jacobian of each link
    jw: np.ndarray  # (n, 3, n) angular Jacobian of each link
    rl: np.ndarray  # (n, 3, 3) R_i L_i, with L_i L_i^T the COM inertia in frame i
    iw: np.ndarray  # (n, 3, 3) COM inertia of link i in base axes, (R L)(R L)^T


def frames(arm: RigidArm, q: np.ndarray) -> np.ndarray:
    """Homogeneous transforms of frames 0..n in the base frame, shape (n + 1, 4, 4)."""
    theta = q + arm._offset
    n = arm.n
    ct, st = np.cos(theta), np.sin(theta)
    # A_i = Rz(theta_i) S_i with S_i = Tz(d_i) Tx(a_i) Rx(alpha_i) constant
    rz = np.zeros((n, 4, 4))
    rz[:, 0, 0] = rz[:, 1, 1] = ct
    rz[:, 1, 0] = st
    rz[:, 0, 1] = -st
    rz[:, 2, 2] = rz[:, 3, 3] = 1.0
    a = rz @ arm._static
    t = np.empty((n + 1, 4, 4))
    t[0] = _IDENTITY if arm._frame0 is None else arm._frame0
    for i in range(n):
        t[i + 1] = t[i] @ a[i]
    return t


def kinematics(arm: RigidArm, q: np.ndarray) -> Kinematics:
    """Frames, axes, centres of mass and COM Jacobians at configuration ``q``."""
    t = frames(arm, np.asarray(q, dtype=float))
    n = arm.n
    rot = t[1:, :3, :3]
    z = t[:n, :3, 2]
    o = t[:, :3, 3]
    com = o[1:] + (rot @ arm._com[:, :, None])[:, :, 0]
    lower = arm._lower
    mask = lower[:, None, :]
    jv = np.where(mask, cross(z[None, :, :], com[:, None, :] - o[None, :n, :]).transpose(0, 2, 1), 0.0)
    jw = np.where(mask, z.T[None, :, :], 0.0)
    rl = rot @ arm._inertia_sqrt
    return Kinematics(rot, z, o, com, lower, jv, jw, rl, rl @ rl.transpose(0, 2, 1))


def jacobian_rates(arm: RigidArm, kin: Kinematics, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Time derivatives of the COM Jacobians along joint velocity ``dq``.

    Returns
    -------
    jv_dot, jw_dot : ndarray, shape (n, 3, n)
    omega : ndarray, shape (n, 3)
        Angular velocity of each link.
    """
    n = arm.n
    z, o, com = kin.z, kin.o[:n], kin.com
    omega = np.cumsum(z * dq[:, None], axis=0)
    omega_frame = np.vstack((np.zeros((1, 3)), omega[:-1]))  # frame i turns with link i-1
    z_dot = cross(omega_frame, z)
    v_com = np.einsum("icj,j->ic", kin.jv, dq)
    # velocity of joint origin o_i, which rides on link i-1
    strict = arm._strict
    v_o = np.einsum("ikc,k->ic", np.where(strict[:, :, None], cross(z[None, :, :], o[:, None, :] - o[None, :, :]), 0.0), dq)
    mask = kin.lower[:, None, :]
    jv_dot = cross(z_dot[None, :, :], com[:, None, :] - o[None, :, :]) + cross(z[None, :, :], v_com[:, None, :] - v_o[None, :, :])
    jv_dot = np.where(mask, jv_dot.transpose(0, 2, 1), 0.0)
    jw_dot = np.where(mask, z_dot.T[None, :, :], 0.0)
    return jv_dot, jw_dot, omega

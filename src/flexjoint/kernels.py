"""Compiled (numba) kernels for the inner loop: D(q) and h = C q' + G in one pass, and the
fuzzy basis of eq. (25).

They compute exactly what :func:`flexjoint.dynamics.mass_and_bias` and
:func:`flexjoint.fuzzy.basis` compute (the NumPy reference; the tests hold them to it), with
explicit loops instead of array operations, so a call costs microseconds rather than hundreds
of microseconds. The numba cache lives beside this file and is keyed by numba on the source.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .model import FlexibleArm, RigidArm


@njit(cache=True)
def _cross(a, b):
    return np.array((a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]))


@njit(cache=True)
def mass_bias_kernel(dh_static, offset, mass, com, inertia, gravity, q, dq):
    """D(q) and h(q, q') = C q' + G for a standard-DH revolute arm.

    D from the COM Jacobians, h from recursive Newton-Euler with zero acceleration.
    """
    n = q.size
    t = np.eye(4)
    z = np.empty((n, 3))
    o = np.empty((n + 1, 3))
    pc = np.empty((n, 3))
    iw = np.empty((n, 3, 3))
    for i in range(n):
        z[i] = t[:3, 2]
        o[i] = t[:3, 3]
        c = math.cos(q[i] + offset[i])
        s = math.sin(q[i] + offset[i])
        rz = np.eye(4)
        rz[0, 0] = c
        rz[0, 1] = -s
        rz[1, 0] = s
        rz[1, 1] = c
        t = t @ (rz @ dh_static[i])
        rot = np.ascontiguousarray(t[:3, :3])
        pc[i] = t[:3, 3] + rot @ com[i]
        iw[i] = rot @ inertia[i] @ rot.T
    o[n] = t[:3, 3]

    m_out = np.zeros((n, n))
    for i in range(n):
        jv = np.empty((i + 1, 3))
        for j in range(i + 1):
            jv[j] = _cross(z[j], pc[i] - o[j])
        for j in range(i + 1):
            iz = iw[i] @ z[j]
            for k in range(j + 1):
                val = mass[i] * (jv[j, 0] * jv[k, 0] + jv[j, 1] * jv[k, 1] + jv[j, 2] * jv[k, 2])
                val += z[k, 0] * iz[0] + z[k, 1] * iz[1] + z[k, 2] * iz[2]
                m_out[j, k] += val
    for j in range(n):
        for k in range(j):
            m_out[k, j] = m_out[j, k]

    w = np.zeros(3)
    dw = np.zeros(3)
    a_o = -gravity.copy()
    force = np.empty((n, 3))
    moment = np.empty((n, 3))
    for i in range(n):
        if i > 0:
            lever = o[i] - o[i - 1]
            a_o = a_o + _cross(dw, lever) + _cross(w, _cross(w, lever))
        zq = z[i] * dq[i]
        dw = dw + _cross(w, zq)
        w = w + zq
        rc = pc[i] - o[i]
        a_c = a_o + _cross(dw, rc) + _cross(w, _cross(w, rc))
        force[i] = mass[i] * a_c
        moment[i] = iw[i] @ dw + _cross(w, iw[i] @ w) + _cross(rc, force[i])
    h = np.empty(n)
    f_out = np.zeros(3)
    n_out = np.zeros(3)
    for i in range(n - 1, -1, -1):
        if i < n - 1:
            n_out = n_out + _cross(o[i + 1] - o[i], f_out)
        f_out = force[i] + f_out
        n_out = moment[i] + n_out
        h[i] = z[i, 0] * n_out[0] + z[i, 1] * n_out[1] + z[i, 2] * n_out[2]
    return m_out, h


_LAST: list = [None, b"", b"", None]  # arm, q bytes, dq bytes, (D, h) of the last call


def mass_and_bias(model: RigidArm | FlexibleArm, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Compiled twin of :func:`flexjoint.dynamics.mass_and_bias`.

    The last result is remembered: the plant and a model-based controller on the same arm ask
    for the same (q, q') within one right-hand side. The arrays returned are shared, hence
    read-only.
    """
    arm = model.rigid if isinstance(model, FlexibleArm) else model
    q = np.asarray(q, dtype=np.float64)
    dq = np.asarray(dq, dtype=np.float64)
    qb, dqb = q.tobytes(), dq.tobytes()
    last = _LAST
    if last[0] is arm and last[1] == qb and last[2] == dqb:
        return last[3]
    out = mass_bias_kernel(arm._dh_static, arm._offset, arm._mass, arm._com, arm._inertia, arm.gravity, q, dq)
    for a in out:
        a.setflags(write=False)
    last[0], last[1], last[2], last[3] = arm, qb, dqb, out
    return out


@njit(cache=True)
def solve_spd(a, b):
    """x = a^-1 b for a small symmetric positive-definite a (Cholesky, no pivoting needed)."""
    n = b.size
    low = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            acc = a[i, j]
            for k in range(j):
                acc -= low[i, k] * low[j, k]
            low[i, j] = math.sqrt(acc) if i == j else acc / low[j, j]
    y = np.empty(n)
    for i in range(n):
        acc = b[i]
        for k in range(i):
            acc -= low[i, k] * y[k]
        y[i] = acc / low[i, i]
    x = np.empty(n)
    for i in range(n - 1, -1, -1):
        acc = y[i]
        for k in range(i + 1, n):
            acc -= low[k, i] * x[k]
        x[i] = acc / low[i, i]
    return x


#: The linear solver that goes with these terms (used by :func:`flexjoint.plant.flexible_dynamics`).
mass_and_bias.solve = solve_spd


@njit(cache=True)
def _mu_p(x):
    xc = min(max(x, 0.0), 1.0)
    return 2.0 * xc * xc if xc <= 0.5 else 1.0 - 2.0 * (xc - 1.0) ** 2


@njit(cache=True)
def basis_kernel(x1, x2, sigma):
    """Fuzzy basis psi (n, 9) of eq. (25) for per-joint inputs x1, x2 (n,)."""
    n = x1.size
    out = np.empty((n, 9))
    m1 = np.empty(3)
    m2 = np.empty(3)
    two_s2 = 2.0 * sigma * sigma
    for j in range(n):
        m1[0] = _mu_p(x1[j])
        m1[1] = math.exp(-x1[j] * x1[j] / two_s2)
        m1[2] = _mu_p(-x1[j])
        m2[0] = _mu_p(x2[j])
        m2[1] = math.exp(-x2[j] * x2[j] / two_s2)
        m2[2] = _mu_p(-x2[j])
        total = 0.0
        for a in range(3):
            for b in range(3):
                v = m1[a] * m2[b]
                out[j, 3 * a + b] = v
                total += v
        for l in range(9):
            out[j, l] /= total
    return out

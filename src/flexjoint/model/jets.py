"""Time derivatives of the rigid inverse dynamics along a motion, by Taylor-mode ("jet")
arithmetic through recursive Newton-Euler.

Why: the exact feedback linearisation of a flexible-joint arm (Spong 1987) differentiates the
link equation D(q) q'' + C(q, q') q' + G(q) = K (theta/r - q) twice along the motion, so the
motor-side control law needs

    tau(t) = ID(q(t), q'(t), q''(t)),   d tau / dt   and   d^2 tau / dt^2,

where ID is the rigid inverse dynamics, evaluated with the link trajectory's derivatives up to
the fourth (q, q', q'', q''', q''''). Assembling those derivatives by hand from D, C and G
means derivatives of the Christoffel symbols; finite differences lose half the digits.

How: every quantity of the recursive Newton-Euler pass (the rotations and origins of the DH
frames, the link rates, accelerations, forces and moments) is carried as a truncated Taylor
series in t around t0, ``x(t0 + h) = x_0 + x_1 h + ... + x_m h^m`` with normalised
coefficients ``x_k = x^(k)(t0) / k!``. Sums are coefficient-wise; products (scalar, matrix,
cross and dot) are Cauchy products ``(ab)_k = sum_j a_j b_(k-j)``; the joint rotations use the
recurrences of sin and cos of a series,

    k s_k = sum_(j=1..k) j x_j c_(k-j),    k c_k = -sum_(j=1..k) j x_j s_(k-j).

This is forward-mode automatic differentiation of order m, exact to rounding (no finite
differences), at a cost of O(m^2) times one RNEA pass. The recursion follows
:func:`flexjoint.model.kernels.mass_bias_kernel` and :func:`flexjoint.model.dynamics.inverse_dynamics`
(base-frame coordinates; gravity enters as an upward base acceleration), and its order-0
coefficient is exactly the inverse dynamics.

q, q' and q'' enter as three independent series, so :func:`rnea_jet_kernel` also serves for
motions where they are not derivatives of one another; :func:`trajectory_jets` builds the
consistent series of one trajectory from its derivatives, and :func:`tau_derivatives` returns
(tau, tau', tau'') directly.
"""

from __future__ import annotations

from ..util import numba_cache as _numba_cache  # noqa: F401

import math
from collections.abc import Sequence

import numpy as np
from numba import njit

from ..util.errors import InputError
from .arm import FlexibleArm, RigidArm

__all__ = [
    "inverse_dynamics_jet", "jets_from_derivatives", "rnea_jet_kernel", "tau_derivatives", "trajectory_jets",
]


# ----------------------------------------------------------------------------- series helpers
# Series are arrays whose first axis is the Taylor coefficient index k = 0..m. The helpers write
# into (or accumulate onto) a caller-owned output, so the kernel allocates only once per call.


@njit(cache=True)
def _sincos(x, s, c):
    """s, c (K,) <- the series of sin(x), cos(x) for a scalar series x (K,)."""
    s[0] = math.sin(x[0])
    c[0] = math.cos(x[0])
    for k in range(1, x.shape[0]):
        acc_s = 0.0
        acc_c = 0.0
        for j in range(1, k + 1):
            acc_s += j * x[j] * c[k - j]
            acc_c += j * x[j] * s[k - j]
        s[k] = acc_s / k
        c[k] = -acc_c / k


@njit(cache=True)
def _cross_add(a, b, out):
    """out (K,3) += a x b for vector series a, b (K,3)."""
    for k in range(out.shape[0]):
        x = 0.0
        y = 0.0
        z = 0.0
        for j in range(k + 1):
            l = k - j
            x += a[j, 1] * b[l, 2] - a[j, 2] * b[l, 1]
            y += a[j, 2] * b[l, 0] - a[j, 0] * b[l, 2]
            z += a[j, 0] * b[l, 1] - a[j, 1] * b[l, 0]
        out[k, 0] += x
        out[k, 1] += y
        out[k, 2] += z


@njit(cache=True)
def _scale_add(v, s, out):
    """out (K,3) += v * s for a vector series v (K,3) and a scalar series s (K,)."""
    for k in range(out.shape[0]):
        for j in range(k + 1):
            sj = s[k - j]
            out[k, 0] += v[j, 0] * sj
            out[k, 1] += v[j, 1] * sj
            out[k, 2] += v[j, 2] * sj


@njit(cache=True)
def _matvec_add(m, v, out):
    """out (K,3) += m v for a matrix series m (K,3,3) and a vector series v (K,3)."""
    for k in range(out.shape[0]):
        for j in range(k + 1):
            l = k - j
            for r in range(3):
                out[k, r] += m[j, r, 0] * v[l, 0] + m[j, r, 1] * v[l, 1] + m[j, r, 2] * v[l, 2]


@njit(cache=True)
def _dot(a, b, out):
    """out (K,) <- a . b for vector series a, b (K,3)."""
    for k in range(out.shape[0]):
        acc = 0.0
        for j in range(k + 1):
            l = k - j
            acc += a[j, 0] * b[l, 0] + a[j, 1] * b[l, 1] + a[j, 2] * b[l, 2]
        out[k] = acc


# ----------------------------------------------------------------------------- kernel


@njit(cache=True)
def rnea_jet_kernel(static, offset, mass, com, inertia, gravity, qj, dqj, ddqj):
    """Taylor coefficients of the inverse dynamics tau(t) = ID(q(t), q'(t), q''(t)).

    Recursive Newton-Euler in base-frame coordinates (gravity as an upward base acceleration)
    carried out on truncated Taylor series of order m, with the conventions of
    :func:`flexjoint.model.kernels.mass_bias_kernel`.

    Parameters
    ----------
    static : ndarray, shape (n, 4, 4)
        S_i, the constant factor of each link transform ``Rz(q_i + offset_i) S_i`` (``Tz(d) Tx(a)
        Rx(alpha)`` for a DH link; ``RigidArm._static``).
    offset : ndarray, shape (n,)
        Joint-angle offsets, rad (``RigidArm._offset``).
    mass : ndarray, shape (n,)
        Link masses, kg (``RigidArm._mass``).
    com : ndarray, shape (n, 3)
        Centres of mass in frame i, m (``RigidArm._com``).
    inertia : ndarray, shape (n, 3, 3)
        Inertia tensors about the COM in frame-i axes, kg m^2 (``RigidArm._inertia``).
    gravity : ndarray, shape (3,)
        Gravity in frame-0 coordinates, m/s^2 (``RigidArm._gravity0``).
    qj, dqj, ddqj : ndarray, shape (m + 1, n), float64
        Normalised Taylor coefficients ``x_k = x^(k)(t0) / k!`` of q(t), q'(t) and q''(t),
        treated as three independent time functions. ``qj[0]`` excludes the offsets.

    Returns
    -------
    tauj : ndarray, shape (m + 1, n)
        Normalised Taylor coefficients of tau(t), N m: ``tauj[0]`` is the inverse dynamics at
        t0 and ``k! * tauj[k]`` its k-th time derivative.
    """
    kk, n = qj.shape
    # forward kinematics on series
    rot = np.zeros((kk, 3, 3))  # rotation of frame i-1 (then i)
    pos = np.zeros((kk, 3))  # origin of frame i-1 (then i)
    tmp_r = np.empty((kk, 3, 3))
    for r in range(3):
        rot[0, r, r] = 1.0
    z = np.empty((n, kk, 3))  # joint axes z_{i-1}
    o = np.empty((n + 1, kk, 3))  # frame origins o_{i-1}, o_n last
    pc = np.empty((n, kk, 3))  # centres of mass
    iw = np.zeros((n, kk, 3, 3))  # inertia tensors in base axes
    ang = np.empty(kk)
    sn = np.empty(kk)
    cs = np.empty(kk)
    for i in range(n):
        for k in range(kk):
            for r in range(3):
                z[i, k, r] = rot[k, r, 2]
                o[i, k, r] = pos[k, r]
            ang[k] = qj[k, i]
        ang[0] += offset[i]
        _sincos(ang, sn, cs)
        # tmp_r = rot @ Rz(angle): columns 0 and 1 rotate, column 2 stays
        for k in range(kk):
            for r in range(3):
                c0 = 0.0
                c1 = 0.0
                for j in range(k + 1):
                    l = k - j
                    c0 += rot[j, r, 0] * cs[l] + rot[j, r, 1] * sn[l]
                    c1 += rot[j, r, 1] * cs[l] - rot[j, r, 0] * sn[l]
                tmp_r[k, r, 0] = c0
                tmp_r[k, r, 1] = c1
                tmp_r[k, r, 2] = rot[k, r, 2]
        # rot <- tmp_r @ S, pos <- pos + tmp_r @ t (S, t constant: coefficient-wise)
        st = static[i]
        for k in range(kk):
            for r in range(3):
                for col in range(3):
                    rot[k, r, col] = (tmp_r[k, r, 0] * st[0, col] + tmp_r[k, r, 1] * st[1, col]
                                      + tmp_r[k, r, 2] * st[2, col])
                pos[k, r] += tmp_r[k, r, 0] * st[0, 3] + tmp_r[k, r, 1] * st[1, 3] + tmp_r[k, r, 2] * st[2, 3]
        # COM and R I R^T (tmp_r <- R I coefficient-wise, then a Cauchy product with R^T)
        ci = com[i]
        ii = inertia[i]
        for k in range(kk):
            for r in range(3):
                pc[i, k, r] = pos[k, r] + rot[k, r, 0] * ci[0] + rot[k, r, 1] * ci[1] + rot[k, r, 2] * ci[2]
                for col in range(3):
                    tmp_r[k, r, col] = rot[k, r, 0] * ii[0, col] + rot[k, r, 1] * ii[1, col] + rot[k, r, 2] * ii[2, col]
        for k in range(kk):
            for j in range(k + 1):
                l = k - j
                for r in range(3):
                    for col in range(3):
                        iw[i, k, r, col] += (tmp_r[j, r, 0] * rot[l, col, 0] + tmp_r[j, r, 1] * rot[l, col, 1]
                                             + tmp_r[j, r, 2] * rot[l, col, 2])
    for k in range(kk):
        for r in range(3):
            o[n, k, r] = pos[k, r]

    # outward recursion: rates, accelerations, link forces and moments
    w = np.zeros((kk, 3))
    dw = np.zeros((kk, 3))
    a_o = np.zeros((kk, 3))
    for r in range(3):
        a_o[0, r] = -gravity[r]
    zq = np.empty((kk, 3))
    vec = np.empty((kk, 3))  # lever / rc
    aux = np.empty((kk, 3))
    aux2 = np.empty((kk, 3))
    a_c = np.empty((kk, 3))
    dqs = np.empty(kk)
    ddqs = np.empty(kk)
    force = np.empty((n, kk, 3))
    moment = np.zeros((n, kk, 3))
    for i in range(n):
        if i > 0:
            for k in range(kk):
                for r in range(3):
                    vec[k, r] = o[i, k, r] - o[i - 1, k, r]
            _cross_add(dw, vec, a_o)
            aux[:] = 0.0
            _cross_add(w, vec, aux)
            _cross_add(w, aux, a_o)
        for k in range(kk):
            dqs[k] = dqj[k, i]
            ddqs[k] = ddqj[k, i]
        zi = z[i]
        zq[:] = 0.0
        _scale_add(zi, dqs, zq)
        _scale_add(zi, ddqs, dw)
        _cross_add(w, zq, dw)  # w is still the previous link's rate
        for k in range(kk):
            for r in range(3):
                w[k, r] += zq[k, r]
                vec[k, r] = pc[i, k, r] - o[i, k, r]
                a_c[k, r] = a_o[k, r]
        _cross_add(dw, vec, a_c)
        aux[:] = 0.0
        _cross_add(w, vec, aux)
        _cross_add(w, aux, a_c)
        fi = force[i]
        mi = moment[i]
        for k in range(kk):
            for r in range(3):
                fi[k, r] = mass[i] * a_c[k, r]
        iwi = iw[i]
        _matvec_add(iwi, dw, mi)
        aux2[:] = 0.0
        _matvec_add(iwi, w, aux2)
        _cross_add(w, aux2, mi)
        _cross_add(vec, fi, mi)

    # inward recursion: forces and moments at the joints, projected on the axes
    tauj = np.empty((kk, n))
    f_out = np.zeros((kk, 3))
    n_out = np.zeros((kk, 3))
    proj = np.empty(kk)
    for i in range(n - 1, -1, -1):
        if i < n - 1:
            for k in range(kk):
                for r in range(3):
                    vec[k, r] = o[i + 1, k, r] - o[i, k, r]
            _cross_add(vec, f_out, n_out)
        for k in range(kk):
            for r in range(3):
                f_out[k, r] += force[i, k, r]
                n_out[k, r] += moment[i, k, r]
        _dot(z[i], n_out, proj)
        for k in range(kk):
            tauj[k, i] = proj[k]
    return tauj


# ----------------------------------------------------------------------------- Python wrappers


def _as_jet(value, name: str) -> np.ndarray:
    arr = np.ascontiguousarray(value, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[0] < 1:
        raise InputError(name, f"must be a 2-D array of Taylor coefficients, shape (m + 1, n); got shape {arr.shape}")
    return arr


def inverse_dynamics_jet(model: RigidArm | FlexibleArm, qj: np.ndarray, dqj: np.ndarray,
                         ddqj: np.ndarray) -> np.ndarray:
    """Taylor coefficients of tau(t) = ID(q(t), q'(t), q''(t)), the rigid inverse dynamics.

    Parameters
    ----------
    model : RigidArm or FlexibleArm
        The arm (a flexible arm's ``.rigid`` part is used).
    qj, dqj, ddqj : array_like, shape (m + 1, n)
        Normalised Taylor coefficients ``x_k = x^(k)(t0) / k!`` of q(t), q'(t) and q''(t) in
        rad, rad/s, rad/s^2, k = 0..m. They are independent series: for one trajectory,
        build them with :func:`trajectory_jets` or :func:`jets_from_derivatives`.

    Returns
    -------
    tauj : ndarray, shape (m + 1, n)
        Normalised Taylor coefficients of tau(t), N m, exact to rounding: ``tauj[0]`` equals
        :func:`flexjoint.model.dynamics.inverse_dynamics` at t0 and ``k! * tauj[k]`` is
        ``d^k tau / dt^k`` at t0.

    Raises
    ------
    InputError
        If the three arrays are not 2-D with one common shape (m + 1, n), n the arm's joints.
    """
    arm = model.rigid if isinstance(model, FlexibleArm) else model
    qj = _as_jet(qj, "qj")
    dqj = _as_jet(dqj, "dqj")
    ddqj = _as_jet(ddqj, "ddqj")
    if qj.shape[1] != arm.n:
        raise InputError("qj", f"needs one column per joint ({arm.n}), got shape {qj.shape}")
    if dqj.shape != qj.shape or ddqj.shape != qj.shape:
        raise InputError("dqj/ddqj", f"must have the shape of qj {qj.shape}, got {dqj.shape} and {ddqj.shape}")
    return rnea_jet_kernel(arm._static, arm._offset, arm._mass, arm._com, arm._inertia, arm._gravity0,
                           qj, dqj, ddqj)


def jets_from_derivatives(derivatives: Sequence[np.ndarray],
                          order: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Series of q, q' and q'' for one trajectory, from its time derivatives at t0.

    Parameters
    ----------
    derivatives : sequence of array_like, each shape (n,)
        ``[q, q', q'', ..., q^(p)]`` at t0, p >= 2.
    order : int, optional
        Series order m, 0 <= m <= p - 2 (default p - 2, the most the derivatives allow).

    Returns
    -------
    qj, dqj, ddqj : ndarray, shape (m + 1, n)
        ``qj[k] = q^(k) / k!``, ``dqj[k] = q^(k+1) / k!``, ``ddqj[k] = q^(k+2) / k!``.

    Raises
    ------
    InputError
        If fewer than 3 derivatives are given, they differ in shape, or ``order`` is out of range.
    """
    rows = [np.asarray(d, dtype=np.float64) for d in derivatives]
    if len(rows) < 3 or rows[0].ndim != 1 or any(r.shape != rows[0].shape for r in rows):
        raise InputError("derivatives", "needs q, q', q'' (and higher derivatives), each of one shape (n,); got "
                                        f"shapes {[r.shape for r in rows]}")
    ders = np.array(rows)
    top = ders.shape[0] - 3
    m = top if order is None else int(order)
    if not 0 <= m <= top:
        raise InputError("order", f"must be in 0..{top}: order m needs q .. q^(m + 2) and {ders.shape[0]} "
                                  f"derivatives were given; got {order}")
    fact = np.array([1.0 / math.factorial(k) for k in range(m + 1)])[:, None]
    return fact * ders[:m + 1], fact * ders[1:m + 2], fact * ders[2:m + 3]


def trajectory_jets(q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, d3q: np.ndarray, d4q: np.ndarray,
                    order: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Series of q, q' and q'' (order <= 2) for one trajectory with known derivatives at t0.

    Parameters
    ----------
    q, dq, ddq, d3q, d4q : array_like, shape (n,)
        q and its first four time derivatives at t0 (rad, rad/s, ..., rad/s^4).
    order : {0, 1, 2}
        Series order m (default 2). Higher orders need higher derivatives: use
        :func:`jets_from_derivatives`.

    Returns
    -------
    qj, dqj, ddqj : ndarray, shape (order + 1, n)
        For order 2: ``qj = [q, dq, ddq/2]``, ``dqj = [dq, ddq, d3q/2]``,
        ``ddqj = [ddq, d3q, d4q/2]``; lower orders keep the leading rows. With these,
        :func:`inverse_dynamics_jet` gives ``tauj[1] = d tau/dt`` and
        ``2 tauj[2] = d^2 tau/dt^2`` along the trajectory.
    """
    m = int(order)
    if m not in (0, 1, 2):
        raise InputError("order", f"must be 0, 1 or 2 with derivatives up to d4q (use jets_from_derivatives "
                                  f"for higher orders), got {order}")
    return _trajectory_jets_kernel(*_five(q, dq, ddq, d3q, d4q), m)


def _five(*ders) -> list[np.ndarray]:
    """The five derivatives as float64 arrays of one shape (n,)."""
    out = []
    for d in ders:
        out.append(np.asarray(d, dtype=np.float64))
    shape = out[0].shape
    for d in out:
        if d.shape != shape or len(shape) != 1:
            raise InputError("q, dq, ddq, d3q, d4q", f"must all have shape (n,); got {[d.shape for d in out]}")
    return out


@njit(cache=True)
def _trajectory_jets_kernel(q, dq, ddq, d3q, d4q, m):
    n = q.size
    qj = np.empty((m + 1, n))
    dqj = np.empty((m + 1, n))
    ddqj = np.empty((m + 1, n))
    for i in range(n):
        qj[0, i] = q[i]
        dqj[0, i] = dq[i]
        ddqj[0, i] = ddq[i]
        if m >= 1:
            qj[1, i] = dq[i]
            dqj[1, i] = ddq[i]
            ddqj[1, i] = d3q[i]
        if m >= 2:
            qj[2, i] = 0.5 * ddq[i]
            dqj[2, i] = 0.5 * d3q[i]
            ddqj[2, i] = 0.5 * d4q[i]
    return qj, dqj, ddqj


@njit(cache=True)
def _tau_derivatives_kernel(static, offset, mass, com, inertia, gravity, q, dq, ddq, d3q, d4q):
    qj, dqj, ddqj = _trajectory_jets_kernel(q, dq, ddq, d3q, d4q, 2)
    tauj = rnea_jet_kernel(static, offset, mass, com, inertia, gravity, qj, dqj, ddqj)
    return tauj[0].copy(), tauj[1].copy(), 2.0 * tauj[2]


def tau_derivatives(model: RigidArm | FlexibleArm, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray,
                    d3q: np.ndarray, d4q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """tau, d tau/dt and d^2 tau/dt^2 of the rigid inverse dynamics along a trajectory.

    Parameters
    ----------
    model : RigidArm or FlexibleArm
        The arm (a flexible arm's ``.rigid`` part is used).
    q, dq, ddq, d3q, d4q : array_like, shape (n,)
        The link trajectory and its first four time derivatives at the current instant.

    Returns
    -------
    tau, dtau, ddtau : ndarray, shape (n,)
        ``ID(q, q', q'')`` and its first and second time derivatives, N m, N m/s, N m/s^2,
        exact to rounding (Taylor-mode differentiation of recursive Newton-Euler).
    """
    arm = model.rigid if isinstance(model, FlexibleArm) else model
    ders = _five(q, dq, ddq, d3q, d4q)
    if ders[0].size != arm.n:
        raise InputError("q", f"needs one value per joint ({arm.n}), got {ders[0].size}")
    return _tau_derivatives_kernel(arm._static, arm._offset, arm._mass, arm._com, arm._inertia, arm._gravity0,
                                   *ders)

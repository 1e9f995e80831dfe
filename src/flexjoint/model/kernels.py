"""Compiled (numba) kernels for the inner loop: D(q) and h = C q' + G in one pass, and a
square-root-free Cholesky solve.

They compute what :func:`flexjoint.model.dynamics.mass_and_bias`
computes (the NumPy reference; the tests hold them to it, to rounding), with
explicit loops instead of array operations, so a call costs microseconds rather than hundreds
of microseconds, and their sums of products as fused multiply-adds (:mod:`flexjoint.util.fma`). The numba cache lives beside this file and is keyed by numba on the source.
"""

from __future__ import annotations

from ..util import numba_cache as _numba_cache  # noqa: F401

import math

import numpy as np
from numba import njit

from ..util.fma import fma
from .arm import FlexibleArm, RigidArm


@njit(cache=True, error_model="numpy")
def arm_block(n):
    """Length of an n-link arm's block in a flat parameter array (see :func:`pack_arm`)."""
    return 30 * n + 3


def offset_slot(n: int, i: int) -> int:
    """Where joint i's DH angle offset sits in an n-link arm block (see :func:`pack_arm`)."""
    return 16 * n + i


@njit(cache=True, error_model="numpy")
def workspace_size(n):
    """Scratch floats :func:`mass_bias_flat` needs for an n-link arm."""
    return 3 * (9 * n + 4)


@njit(cache=True, error_model="numpy")
def _pack(static, offset, mass, com, inertia, gravity, out, a):
    n = offset.size
    for i in range(n):
        for r in range(4):
            for c in range(4):
                out[a + 16 * i + 4 * r + c] = static[i, r, c]
        out[a + 16 * n + i] = offset[i]
        out[a + 17 * n + i] = mass[i]
        for r in range(3):
            out[a + 18 * n + 3 * i + r] = com[i, r]
            for c in range(3):
                out[a + 21 * n + 9 * i + 3 * r + c] = inertia[i, r, c]
    for r in range(3):
        out[a + 30 * n + r] = gravity[r]


def pack_arm(rigid: RigidArm) -> np.ndarray:
    """The arm as one flat float array: per-link S_i (16 n; ``Tz(d) Tx(a) Rx(alpha)`` for DH), offsets, masses,
    COMs (3 n), inertias (9 n), then gravity (3); the layout :func:`mass_bias_flat` reads."""
    out = np.empty(arm_block(rigid.n))
    _pack(rigid._static, rigid._offset, rigid._mass, rigid._com, rigid._inertia, rigid._gravity0, out, 0)
    return out


@njit(cache=True, error_model="numpy")
def _cross(ax, ay, az, bx, by, bz):
    return fma(ay, bz, -(az * by)), fma(az, bx, -(ax * bz)), fma(ax, by, -(ay * bx))


@njit(cache=True, error_model="numpy")
def _dot(ax, ay, az, bx, by, bz):
    return fma(az, bz, fma(ay, by, ax * bx))


@njit(cache=True, error_model="numpy")
def mass_bias_flat(pf, a, n, x, qo, dqo, w, ks, mo, ho):
    """D(q) and h(q, q') = C q' + G (eq. 1) of a standard-DH revolute arm, allocating nothing.

    The arm is ``pf[a:]`` in the layout of :func:`pack_arm`; q = ``x[qo:qo + n]`` and
    q' = ``x[dqo:dqo + n]``. D goes to ``w[mo:mo + n*n]`` (row-major) and h to
    ``w[ho:ho + n]``; ``w[ks:ks + workspace_size(n)]`` is scratch. Flat arrays and offsets keep
    a call cheap inside the compiled loop (each array argument costs a reference count).

    D comes from composite rigid bodies (O(n^2)), h from recursive Newton-Euler with zero
    acceleration. Sums of products are fused multiply-adds (:mod:`flexjoint.util.fma`).
    """
    # scratch rows of 3: axes z, origins o, COMs, world inertias, rotation, then forces, moments
    zr, orow, pcr, iwr, rrow = ks, ks + 3 * n, ks + 3 * (2 * n + 1), ks + 3 * (3 * n + 1), ks + 3 * (6 * n + 1)
    fr, mr = ks + 3 * (6 * n + 4), ks + 3 * (7 * n + 4)
    com, inertia, grav = a + 18 * n, a + 21 * n, a + 30 * n
    for r in range(3):
        for c in range(3):
            w[rrow + 3 * r + c] = 1.0 if r == c else 0.0
    px = py = pz = 0.0
    for i in range(n):
        for r in range(3):
            w[zr + 3 * i + r] = w[rrow + 3 * r + 2]
        w[orow + 3 * i], w[orow + 3 * i + 1], w[orow + 3 * i + 2] = px, py, pz
        c = math.cos(x[qo + i] + pf[a + 16 * n + i])
        s = math.sin(x[qo + i] + pf[a + 16 * n + i])
        st = a + 16 * i
        # R_i = R_{i-1} Rz(q) St, p_i = p_{i-1} + R_{i-1} Rz(q) st_p
        sx, sy, sz = pf[st + 3], pf[st + 7], pf[st + 11]
        lx, ly = fma(c, sx, -(s * sy)), fma(s, sx, c * sy)
        for r in range(3):
            r0, r1, r2 = w[rrow + 3 * r], w[rrow + 3 * r + 1], w[rrow + 3 * r + 2]
            e0 = fma(r1, s, r0 * c)
            e1 = fma(r1, c, -(r0 * s))
            for cc in range(3):
                w[rrow + 9 + 3 * r + cc] = _dot(e0, e1, r2, pf[st + cc], pf[st + 4 + cc], pf[st + 8 + cc])
        px, py, pz = (fma(w[rrow + 2], sz, fma(w[rrow + 1], ly, fma(w[rrow], lx, px))),
                      fma(w[rrow + 5], sz, fma(w[rrow + 4], ly, fma(w[rrow + 3], lx, py))),
                      fma(w[rrow + 8], sz, fma(w[rrow + 7], ly, fma(w[rrow + 6], lx, pz))))
        for r in range(9):
            w[rrow + r] = w[rrow + 9 + r]
        cx, cy, cz = pf[com + 3 * i], pf[com + 3 * i + 1], pf[com + 3 * i + 2]
        w[pcr + 3 * i] = fma(w[rrow + 2], cz, fma(w[rrow + 1], cy, fma(w[rrow], cx, px)))
        w[pcr + 3 * i + 1] = fma(w[rrow + 5], cz, fma(w[rrow + 4], cy, fma(w[rrow + 3], cx, py)))
        w[pcr + 3 * i + 2] = fma(w[rrow + 8], cz, fma(w[rrow + 7], cy, fma(w[rrow + 6], cx, pz)))
        ib = inertia + 9 * i
        for r in range(3):  # R I into the scratch rows, then R I R^T (symmetric: its upper triangle)
            for cc in range(3):
                w[rrow + 9 + 3 * r + cc] = _dot(w[rrow + 3 * r], w[rrow + 3 * r + 1], w[rrow + 3 * r + 2],
                                                pf[ib + cc], pf[ib + 3 + cc], pf[ib + 6 + cc])
        for r in range(3):
            for cc in range(r, 3):
                v = _dot(w[rrow + 9 + 3 * r], w[rrow + 9 + 3 * r + 1], w[rrow + 9 + 3 * r + 2],
                         w[rrow + 3 * cc], w[rrow + 3 * cc + 1], w[rrow + 3 * cc + 2])
                w[iwr + 9 * i + 3 * r + cc] = v
                w[iwr + 9 * i + 3 * cc + r] = v
    w[orow + 3 * n], w[orow + 3 * n + 1], w[orow + 3 * n + 2] = px, py, pz

    # D by composite rigid bodies, O(n^2): the links j..n-1 as one body (mass cm, first moment
    # (chx, chy, chz) and inertia J about the joint origin o_j, base axes), carried from the tip
    # inwards; joint j turning at unit rate about z_j gives that body the angular momentum
    # J z_j about o_j and the linear momentum z_j x ch, and D[k, j] (k <= j) is z_k . (its angular
    # momentum about o_k) = z_k . (J z_j + (o_j - o_k) x (z_j x ch)).
    cm = chx = chy = chz = 0.0
    j00 = j01 = j02 = j11 = j12 = j22 = 0.0
    for j in range(n - 1, -1, -1):
        ox, oy, oz = w[orow + 3 * j], w[orow + 3 * j + 1], w[orow + 3 * j + 2]
        if j < n - 1:  # the composite's inertia and first moment moved from o_{j+1} to o_j
            dx, dy, dz = w[orow + 3 * j + 3] - ox, w[orow + 3 * j + 4] - oy, w[orow + 3 * j + 5] - oz
            hd2 = 2.0 * _dot(chx, chy, chz, dx, dy, dz)
            xx, yy = dx * dx, dy * dy
            j00 += fma(-2.0 * chx, dx, fma(cm, fma(dz, dz, yy), hd2))
            j11 += fma(-2.0 * chy, dy, fma(cm, fma(dz, dz, xx), hd2))
            j22 += fma(-2.0 * chz, dz, fma(cm, fma(dy, dy, xx), hd2))
            cdx, cdy = cm * dx, cm * dy
            j01 -= fma(dx, chy, fma(chx, dy, cdx * dy))
            j02 -= fma(dx, chz, fma(chx, dz, cdx * dz))
            j12 -= fma(dy, chz, fma(chy, dz, cdy * dz))
            chx, chy, chz = chx + cdx, chy + cdy, fma(cm, dz, chz)
        mi = pf[a + 17 * n + j]  # link j, its COM at r from o_j
        rx, ry, rz = w[pcr + 3 * j] - ox, w[pcr + 3 * j + 1] - oy, w[pcr + 3 * j + 2] - oz
        ib = iwr + 9 * j
        mx, my = mi * rx, mi * ry
        j00 += fma(mi, fma(rz, rz, ry * ry), w[ib])
        j11 += fma(mi, fma(rz, rz, rx * rx), w[ib + 4])
        j22 += fma(mi, fma(ry, ry, rx * rx), w[ib + 8])
        j01 += fma(-mx, ry, w[ib + 1])
        j02 += fma(-mx, rz, w[ib + 2])
        j12 += fma(-my, rz, w[ib + 5])
        chx, chy, chz = chx + mx, chy + my, fma(mi, rz, chz)
        cm += mi
        zx, zy, zz = w[zr + 3 * j], w[zr + 3 * j + 1], w[zr + 3 * j + 2]
        lx = _dot(j00, j01, j02, zx, zy, zz)
        ly = _dot(j01, j11, j12, zx, zy, zz)
        lz = _dot(j02, j12, j22, zx, zy, zz)
        px, py, pz = _cross(zx, zy, zz, chx, chy, chz)
        w[mo + n * j + j] = _dot(zx, zy, zz, lx, ly, lz)
        for k in range(j):
            tx, ty, tz = _cross(ox - w[orow + 3 * k], oy - w[orow + 3 * k + 1], oz - w[orow + 3 * k + 2], px, py, pz)
            d = _dot(w[zr + 3 * k], w[zr + 3 * k + 1], w[zr + 3 * k + 2], lx + tx, ly + ty, lz + tz)
            w[mo + n * k + j] = d
            w[mo + n * j + k] = d

    # Newton-Euler with zero joint acceleration: forward pass, then the backward force sum.
    wx = wy = wz = 0.0
    dwx = dwy = dwz = 0.0
    ax, ay, az = -pf[grav], -pf[grav + 1], -pf[grav + 2]
    for i in range(n):
        if i > 0:
            lx = w[orow + 3 * i] - w[orow + 3 * i - 3]
            ly = w[orow + 3 * i + 1] - w[orow + 3 * i - 2]
            lz = w[orow + 3 * i + 2] - w[orow + 3 * i - 1]
            t1 = _cross(dwx, dwy, dwz, lx, ly, lz)
            t2 = _cross(wx, wy, wz, lx, ly, lz)
            t3 = _cross(wx, wy, wz, t2[0], t2[1], t2[2])
            ax, ay, az = ax + t1[0] + t3[0], ay + t1[1] + t3[1], az + t1[2] + t3[2]
        dqi = x[dqo + i]
        zqx, zqy, zqz = w[zr + 3 * i] * dqi, w[zr + 3 * i + 1] * dqi, w[zr + 3 * i + 2] * dqi
        t1 = _cross(wx, wy, wz, zqx, zqy, zqz)
        dwx, dwy, dwz = dwx + t1[0], dwy + t1[1], dwz + t1[2]
        wx, wy, wz = wx + zqx, wy + zqy, wz + zqz
        rcx = w[pcr + 3 * i] - w[orow + 3 * i]
        rcy = w[pcr + 3 * i + 1] - w[orow + 3 * i + 1]
        rcz = w[pcr + 3 * i + 2] - w[orow + 3 * i + 2]
        t1 = _cross(dwx, dwy, dwz, rcx, rcy, rcz)
        t2 = _cross(wx, wy, wz, rcx, rcy, rcz)
        t3 = _cross(wx, wy, wz, t2[0], t2[1], t2[2])
        mi = pf[a + 17 * n + i]
        fx, fy, fz = mi * (ax + t1[0] + t3[0]), mi * (ay + t1[1] + t3[1]), mi * (az + t1[2] + t3[2])
        ib = iwr + 9 * i
        g1 = _cross(wx, wy, wz, _dot(w[ib], w[ib + 1], w[ib + 2], wx, wy, wz),
                    _dot(w[ib + 3], w[ib + 4], w[ib + 5], wx, wy, wz), _dot(w[ib + 6], w[ib + 7], w[ib + 8], wx, wy, wz))
        g2 = _cross(rcx, rcy, rcz, fx, fy, fz)
        w[fr + 3 * i], w[fr + 3 * i + 1], w[fr + 3 * i + 2] = fx, fy, fz
        w[mr + 3 * i] = _dot(w[ib], w[ib + 1], w[ib + 2], dwx, dwy, dwz) + g1[0] + g2[0]
        w[mr + 3 * i + 1] = _dot(w[ib + 3], w[ib + 4], w[ib + 5], dwx, dwy, dwz) + g1[1] + g2[1]
        w[mr + 3 * i + 2] = _dot(w[ib + 6], w[ib + 7], w[ib + 8], dwx, dwy, dwz) + g1[2] + g2[2]
    fox = foy = foz = 0.0
    nox = noy = noz = 0.0
    for i in range(n - 1, -1, -1):
        if i < n - 1:
            t1 = _cross(w[orow + 3 * i + 3] - w[orow + 3 * i], w[orow + 3 * i + 4] - w[orow + 3 * i + 1],
                        w[orow + 3 * i + 5] - w[orow + 3 * i + 2], fox, foy, foz)
            nox, noy, noz = nox + t1[0], noy + t1[1], noz + t1[2]
        fox, foy, foz = w[fr + 3 * i] + fox, w[fr + 3 * i + 1] + foy, w[fr + 3 * i + 2] + foz
        nox, noy, noz = w[mr + 3 * i] + nox, w[mr + 3 * i + 1] + noy, w[mr + 3 * i + 2] + noz
        w[ho + i] = _dot(w[zr + 3 * i], w[zr + 3 * i + 1], w[zr + 3 * i + 2], nox, noy, noz)


@njit(cache=True, error_model="numpy")
def mass_bias_kernel(static, offset, mass, com, inertia, gravity, q, dq):
    """D(q) and h(q, q') = C q' + G as new arrays, from the arm's arrays (``RigidArm._static``
    ... ``RigidArm._gravity0``); see :func:`mass_bias_flat`."""
    n = q.size
    pf = np.empty(arm_block(n))
    _pack(static, offset, mass, com, inertia, gravity, pf, 0)
    x = np.empty(2 * n)
    x[:n] = q
    x[n:] = dq
    w = np.empty(workspace_size(n) + n * n + n)
    mass_bias_flat(pf, 0, n, x, 0, n, w, 0, workspace_size(n), workspace_size(n) + n * n)
    return w[workspace_size(n):workspace_size(n) + n * n].copy().reshape((n, n)), w[workspace_size(n) + n * n:].copy()


_LAST: list = [None, b"", b"", None]  # arm, q bytes, dq bytes, (D, h) of the last call


def mass_and_bias(model: RigidArm | FlexibleArm, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Compiled twin of :func:`flexjoint.model.dynamics.mass_and_bias`.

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
    out = mass_bias_kernel(arm._static, arm._offset, arm._mass, arm._com, arm._inertia, arm._gravity0, q, dq)
    for a in out:
        a.setflags(write=False)
    last[0], last[1], last[2], last[3] = arm, qb, dqb, out
    return out


@njit(cache=True, error_model="numpy")
def solve_flat(w, mo, bo, lo, n, x, xo):
    """x[xo:xo + n] = D^-1 b for the symmetric positive-definite D = ``w[mo:mo + n*n]`` and
    b = ``w[bo:bo + n]``, by the square-root-free Cholesky factorisation D = L diag(d) L^T (no
    pivoting needed); ``w[lo:lo + n*n]`` is scratch: L below its diagonal, 1/d on it, L d above.
    The traced solve, :func:`flexjoint.engine.specialised.context.cholesky_solve`, takes the same steps."""
    for j in range(n):
        for i in range(j, n):
            acc = w[mo + n * i + j]
            for k in range(j):
                acc -= w[lo + n * i + k] * w[lo + n * k + j]
            if i == j:
                w[lo + n * j + j] = 1.0 / acc
            else:
                w[lo + n * j + i] = acc
        for i in range(j + 1, n):
            w[lo + n * i + j] = w[lo + n * j + i] * w[lo + n * j + j]
    for i in range(n):
        acc = w[bo + i]
        for k in range(i):
            acc -= w[lo + n * i + k] * x[xo + k]
        x[xo + i] = acc
    for i in range(n - 1, -1, -1):
        acc = x[xo + i] * w[lo + n * i + i]
        for k in range(n - 1, i, -1):
            acc -= w[lo + n * k + i] * x[xo + k]
        x[xo + i] = acc


@njit(cache=True, error_model="numpy")
def solve_spd(a, b):
    """x = a^-1 b as a new array, for a small symmetric positive-definite a (see :func:`solve_flat`)."""
    n = b.size
    w = np.empty(2 * n * n + n)
    w[:n * n] = a.ravel()
    w[n * n:n * n + n] = b
    x = np.empty(n)
    solve_flat(w, 0, n * n, n * n + n, n, x, 0)
    return x


#: The linear solver that goes with these terms (used by :func:`flexjoint.model.plant.flexible_dynamics`).
mass_and_bias.solve = solve_spd


@njit(cache=True, error_model="numpy")
def arm_views(pf, a, n):
    """Array views of the packed arm at ``pf[a:]`` (:func:`pack_arm`), the arguments of
    :func:`flexjoint.model.jets.rnea_jet_kernel`."""
    return (pf[a:a + 16 * n].reshape((n, 4, 4)), pf[a + 16 * n:a + 17 * n], pf[a + 17 * n:a + 18 * n],
            pf[a + 18 * n:a + 21 * n].reshape((n, 3)), pf[a + 21 * n:a + 30 * n].reshape((n, 3, 3)),
            pf[a + 30 * n:a + 30 * n + 3])

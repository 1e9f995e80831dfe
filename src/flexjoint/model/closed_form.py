"""Closed-form D(q) and h(q, q') = C(q, q') q' + G(q) of a DH arm, as straight-line code.

sympy carries the dynamics through symbols (D from the COM Jacobians, h from Newton-Euler with
zero joint acceleration, as :func:`flexjoint.model.kernels.mass_bias_flat` computes h), then
common-subexpression elimination turns the result into a few hundred assignments. The
parameters stay symbols read from the packed arm (:func:`flexjoint.model.kernels.pack_arm`), so one
piece of code serves every arm with the same *pattern*: which packed entries are zero (and which
DH rotation entries are exactly +-1). Varied masses, inertias, lengths or stiffnesses keep the
pattern; the zeros are what make the closed form short (an articulated arm's q1 drops out of
D and h altogether).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

#: A DH rotation entry this close to 0 or +-1 is that constant in the generated code.
ROTATION_SNAP = 1e-12
_ROTATION = [4 * r + c for r in range(3) for c in range(3)]


def pattern(block: np.ndarray, n: int) -> tuple:
    """The structure key of a packed arm ``block`` (layout of :func:`~flexjoint.model.kernels.pack_arm`):
    per entry ``0``, ``1``, ``-1`` (rotation entries of the DH factors only) or ``None`` (a
    parameter read at run time)."""
    key = []
    for k, v in enumerate(np.asarray(block, dtype=float)):
        if k < 16 * n and (k % 16) in _ROTATION:
            for const in (0.0, 1.0, -1.0):
                if abs(v - const) < ROTATION_SNAP:
                    key.append(int(const))
                    break
            else:
                key.append(None)
        elif k < 16 * n and (k % 16) in (12, 13, 14, 15):  # the constant last row of a transform
            key.append(int(v))
        else:
            key.append(0 if v == 0.0 else None)
    return tuple(key)


def _cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _mat_vec(m, v):
    return [_dot(m[r], v) for r in range(3)]


def _mat_mat(a, b):
    return [[sum(a[r][k] * b[k][c] for k in range(3)) for c in range(3)] for r in range(3)]


@dataclass(frozen=True)
class ClosedForm:
    """D(q) and h(q, q') of one arm pattern as polynomials in cos/sin of the joint angles and q'.

    Attributes
    ----------
    coefficients : tuple of sympy.Expr
        K_j as expressions in the packed-arm entries ``P{k}``: computed once per parameter set.
    outputs : tuple of sympy.Expr
        D's upper triangle (row-major), then h, as sums of ``K{j}`` times monomials in ``c{i}``,
        ``s{i}`` (cos and sin of q_i + offset_i) and ``dq{i}``.
    trig : tuple of int
        The joints whose cos/sin the outputs use (an articulated arm's first joint drops out).
    """

    n: int
    coefficients: tuple
    outputs: tuple
    trig: tuple


@functools.lru_cache(maxsize=32)
def closed_form(key: tuple, n: int) -> ClosedForm:
    """The closed form of an n-joint arm of pattern ``key`` (see :func:`pattern`).

    The algorithm runs on sparse polynomials (sympy's polynomial rings, exact integer
    coefficients: the arm's parameters, the cos/sin of the joint angles and the rates are the
    ring's generators), so every product is expanded as it is formed; then ``s_i^2`` becomes
    ``1 - c_i^2`` and the terms are grouped by monomial in (c, s, q'), whose parameter-only
    coefficients become the K_j. Cost grows steeply with n (about 0.2 s for the paper's 3-joint
    arm).
    """
    import sympy as sp  # here, not at import: loading sympy costs about a second
    from sympy.polys.domains import ZZ
    from sympy.polys.rings import ring

    params = [f"P{k}" for k, v in enumerate(key) if v is None]
    names = params + [f"c{i}" for i in range(n)] + [f"s{i}" for i in range(n)] + [f"dq{i}" for i in range(n)]
    R, *gens = ring(",".join(names), ZZ)
    by_name = dict(zip(names, gens))
    P = [R(int(v)) if v is not None else by_name[f"P{k}"] for k, v in enumerate(key)]
    cs = [by_name[f"c{i}"] for i in range(n)]
    sn = [by_name[f"s{i}"] for i in range(n)]
    dq = [by_name[f"dq{i}"] for i in range(n)]
    zero, one = R(0), R(1)
    com, inertia, grav = 18 * n, 21 * n, 30 * n
    rot = [[one if r == c else zero for c in range(3)] for r in range(3)]
    pos = [zero] * 3
    axes, origins, coms, iworld = [], [], [], []
    for i in range(n):
        axes.append([rot[r][2] for r in range(3)])
        origins.append(pos)
        st = 16 * i
        rz = [[cs[i], -sn[i], zero], [sn[i], cs[i], zero], [zero, zero, one]]
        static = [[P[st + 4 * r + c] for c in range(3)] for r in range(3)]
        rrz = _mat_mat(rot, rz)
        pos = [pos[r] + _dot(rrz[r], [P[st + 3], P[st + 7], P[st + 11]]) for r in range(3)]
        rot = _mat_mat(rrz, static)
        c = [P[com + 3 * i + r] for r in range(3)]
        coms.append([pos[r] + _dot(rot[r], c) for r in range(3)])
        inertia_i = [[P[inertia + 9 * i + 3 * r + cc] for cc in range(3)] for r in range(3)]
        ri = _mat_mat(rot, inertia_i)
        iworld.append([[_dot(ri[r], rot[cc]) for cc in range(3)] for r in range(3)])
    origins.append(pos)
    mass = [P[17 * n + i] for i in range(n)]

    d = [[zero] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            vj = _cross(axes[j], [coms[i][r] - origins[j][r] for r in range(3)])
            iz = _mat_vec(iworld[i], axes[j])
            for k in range(j + 1):
                vk = _cross(axes[k], [coms[i][r] - origins[k][r] for r in range(3)])
                d[j][k] += mass[i] * _dot(vj, vk) + _dot(axes[k], iz)

    w = [zero] * 3
    dw = [zero] * 3
    acc = [-P[grav + r] for r in range(3)]
    forces, moments = [], []
    for i in range(n):
        if i > 0:
            lnk = [origins[i][r] - origins[i - 1][r] for r in range(3)]
            t1 = _cross(dw, lnk)
            t3 = _cross(w, _cross(w, lnk))
            acc = [acc[r] + t1[r] + t3[r] for r in range(3)]
        zq = [axes[i][r] * dq[i] for r in range(3)]
        t1 = _cross(w, zq)
        dw = [dw[r] + t1[r] for r in range(3)]
        w = [w[r] + zq[r] for r in range(3)]
        rc = [coms[i][r] - origins[i][r] for r in range(3)]
        t1 = _cross(dw, rc)
        t3 = _cross(w, _cross(w, rc))
        f = [mass[i] * (acc[r] + t1[r] + t3[r]) for r in range(3)]
        g1 = _cross(w, _mat_vec(iworld[i], w))
        g2 = _cross(rc, f)
        iw_dw = _mat_vec(iworld[i], dw)
        forces.append(f)
        moments.append([iw_dw[r] + g1[r] + g2[r] for r in range(3)])
    fo = [zero] * 3
    no = [zero] * 3
    h = [zero] * n
    for i in range(n - 1, -1, -1):
        if i < n - 1:
            t1 = _cross([origins[i + 1][r] - origins[i][r] for r in range(3)], fo)
            no = [no[r] + t1[r] for r in range(3)]
        fo = [forces[i][r] + fo[r] for r in range(3)]
        no = [moments[i][r] + no[r] for r in range(3)]
        h[i] = _dot(axes[i], no)

    # s_i^2 -> 1 - c_i^2, then the terms grouped by their monomial in (c, s, q')
    npar = len(params)
    reduced = [_reduce_sines(e, R, cs, npar, n) for e in [d[c][r] for r in range(n) for c in range(r, n)] + h]
    symbols = [sp.Symbol(nm) for nm in names]
    index: dict = {}
    outputs = []
    used_trig: set = set()
    for poly in reduced:
        groups: dict = {}
        for monom, coeff in poly.terms():
            groups.setdefault(monom[npar:], []).append((monom[:npar], coeff))
        total = sp.Integer(0)
        for mono in sorted(groups):
            coeff = sp.Add(*[sp.Integer(int(cf)) * sp.Mul(*(s ** e for s, e in zip(symbols[:npar], m) if e))
                             for m, cf in groups[mono]])
            if coeff == 0:
                continue
            j = index.setdefault(coeff, len(index))
            total += sp.Symbol(f"K{j}") * sp.Mul(*(s ** e for s, e in zip(symbols[npar:], mono) if e))
            used_trig |= {i for i in range(n) if mono[i] or mono[n + i]}
        outputs.append(total)
    return ClosedForm(n, tuple(index), tuple(outputs), tuple(sorted(used_trig)))


def _reduce_sines(poly, R, cs, npar: int, n: int):
    """``poly`` with every s_i^k (k >= 2) written as s_i^(k mod 2) (1 - c_i^2)^(k // 2)."""
    out = R(0)
    for monom, coeff in poly.terms():
        term = R({monom[:npar + n] + tuple(e % 2 for e in monom[npar + n:npar + 2 * n]) + monom[npar + 2 * n:]: coeff})
        for i in range(n):
            half = monom[npar + n + i] // 2
            if half:
                term *= (1 - cs[i] ** 2) ** half
        out += term
    return out

"""The shared core of the paper's two adaptive fuzzy laws (18)/(35) and (46)/(55), and the
robust modifications of the adaptive-control literature that the paper does not use.

Two implementations, on purpose: :func:`adaptive_fuzzy_law` and :func:`robust_update` are the
NumPy reference (on :mod:`flexjoint.control.fuzzy`); :func:`fuzzy_law` is the one definition the
compiled loops are traced from (docs/architecture.md).
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field

from ..util.errors import InputError
from .fuzzy import FuzzyBasis
from .law import LawParams, per_joint_values

Weights = float | list[float] | list[list[float]]


class FuzzyScaling(LawParams):
    """Input scaling of a fuzzy basis: x / ``x`` and x' / ``dx`` enter the universe [-1, 1]."""

    x: float = Field(default=1.0, gt=0, description="the error that maps to the universe's edge, rad")
    dx: float = Field(default=1.0, gt=0, description="the error rate that maps to the universe's edge, rad/s")


class AdaptiveFuzzyParams(LawParams):
    """Keys both adaptive fuzzy laws take (shared when both run: one k1, k2, Q, ...)."""

    k1: float = Field(default=5.0, gt=0, description="designed error dynamics, eq. (27)/(48)")
    k2: float = Field(default=200.0, gt=0, description="designed error dynamics, eq. (27)/(48): e'' + k1 e' + k2 e")
    Q: list[list[float]] = Field(default=[[1.0, 0.0], [0.0, 1.0]], description="Q of eq. (32)")
    sigma: float = Field(default=0.3, gt=0, description="width of the Z set, eq. (22)")
    sigma_mod: float = Field(default=0.0, ge=0, description="sigma-modification leak, 1/s (0: paper's law)")
    weight_bound: float = Field(default=float("inf"), gt=0, allow_inf_nan=True,
                                description="projection radius of each joint's weights (inf: no projection)")


#: The values of :func:`fuzzy_values` that switch a robust modification off at 0 (``leak``) or
#: inf (``bound``): the paper's laws compile without them (:class:`flexjoint.control.law.CompiledPart`).
SWITCHES = ("leak", "bound")


def fuzzy_values(gain: np.ndarray, scale: FuzzyScaling | FuzzyBasis, p: np.ndarray, leakage: float,
                 bound: float) -> dict[str, np.ndarray]:
    """The compiled parameters of :func:`fuzzy_law`."""
    s1, s2 = (scale.x, scale.dx) if isinstance(scale, FuzzyScaling) else (scale.scale1, scale.scale2)
    sigma = getattr(scale, "sigma", 0.3)
    return {"gain": np.asarray(gain, float), "scale": np.array([s1, s2], float), "sigma": np.array(float(sigma)),
            "p01": np.array(p[0, 1]), "p11": np.array(p[1, 1]), "leak": np.array(float(leakage)),
            "bound": np.array(float(bound))}


def _mu_pn(x):
    # mu_P(x) and mu_N(x) = mu_P(-x) of eq. (22), 2x^2 up to 0.5 and 1 - 2(x - 1)^2 up to 1 (the
    # reading of flexjoint.control.fuzzy.mu_p): one of them is 0, the other the same grade of |x|
    xc = np.minimum(np.abs(x), 1.0)
    grade = np.where(xc <= 0.5, 2.0 * xc * xc, 1.0 - 2.0 * ((xc - 1.0) * (xc - 1.0)))
    return np.where(x > 0.0, grade, 0.0), np.where(x < 0.0, grade, 0.0)


def fuzzy_law(z, x1, x2, p, sign: float):
    """Eq. (24)-(25) per joint with its weight update (35) (``sign`` -1) or (55) (``sign`` +1),
    sigma-modified and projected as :func:`robust_update`; returns (u (n,), dz (9n,)).

    ``p`` holds :func:`fuzzy_values`. Memberships (22) of the scaled inputs, rules in Table 1
    order (P, Z, N), product inference, centre-average defuzzification.
    """
    n = len(x1)
    a = x1 / p.scale[0]
    b = x2 / p.scale[1]
    its2 = 1.0 / (2.0 * (p.sigma * p.sigma))
    pa, na = _mu_pn(a)
    pb, nb = _mu_pn(b)
    ma = [pa, np.exp(-(a * a) * its2), na]
    mb = [pb, np.exp(-(b * b) * its2), nb]
    inv = 1.0 / ((ma[0] + ma[1] + ma[2]) * (mb[0] + mb[1] + mb[2]))
    ia = [m * inv for m in ma]
    psi = np.stack([ia[i] * mb[k] for i in range(3) for k in range(3)], axis=-1)  # (n, 9)
    w = z.reshape(n, 9)
    u = np.sum(w * psi, axis=1)
    xp2 = p.gain * (x1 * p.p01 + x2 * p.p11)
    dw = (sign * xp2)[:, None] * psi - p.leak * w
    norm2 = np.sum(w * w, axis=1)
    outward = np.sum(w * dw, axis=1)
    active = (p.bound < math.inf) & (norm2 >= p.bound * p.bound) & (outward > 0.0)
    dw = dw - np.where(active, outward / np.where(active, norm2, 1.0), 0.0)[:, None] * w
    return u, dw.reshape(-1)


def adaptive_params(params, n: int, gain_key: str) -> dict:
    """Validated numbers of an adaptive fuzzy law's keys (for its NumPy object)."""
    values = per_joint_values(params, n)
    return {"gain": values[gain_key], "q_lyap": np.array(params.Q, dtype=float), "k1": params.k1, "k2": params.k2,
            "leakage": params.sigma_mod, "bound": params.weight_bound}


def adaptive_fuzzy_law(weights: np.ndarray, x1: np.ndarray, x2: np.ndarray, fuzzy: FuzzyBasis,
                       p: np.ndarray, gain: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint fuzzy output and the magnitude of its Lyapunov-based weight update.

    Returns ``u_j = w_j^T psi(x1_j, x2_j)`` (eq. 24) and
    ``gain_j ([x1_j, x2_j] P_2) psi(x1_j, x2_j)``, the right-hand side of (35) and (55) up to
    their signs. ``weights`` has shape (n * 9,), rules in Table 1 order.
    """
    psi = fuzzy(x1, x2)
    w = weights.reshape(psi.shape)
    u = np.einsum("jl,jl->j", w, psi)
    xp2 = x1 * p[0, 1] + x2 * p[1, 1]
    return u, ((gain * xp2)[:, None] * psi).reshape(-1)


def check_robust_options(leakage: float, bound: float) -> tuple[float, float]:
    """Validate the sigma-modification rate and the projection radius of an adaptive law."""
    leakage, bound = float(leakage), float(bound)
    if not (math.isfinite(leakage) and leakage >= 0):
        raise InputError("controller.sigma_mod", f"must be a rate >= 0 in 1/s (0 = the paper's law), got {leakage:g}")
    if not bound > 0:
        raise InputError("controller.weight_bound", f"must be > 0 (inf = no projection), got {bound:g}")
    return leakage, bound


def robust_update(weights: np.ndarray, dw: np.ndarray, leakage: float, bound: float) -> np.ndarray:
    """Apply sigma-modification and parameter projection to a weight derivative.

    - sigma-modification (Ioannou & Kokotovic 1983): ``dw - leakage * w``, a leak that keeps the
      weights bounded when the error never vanishes (noise, disturbance, unmodelled dynamics);
    - projection onto the ball ``|w_j| <= bound`` of each joint's 9 weights (Wang 1994, the
      standard projection of adaptive fuzzy control): on the boundary, the outward component of
      the update is removed.

    With ``leakage = 0`` and ``bound = inf`` the update is returned unchanged (the paper's laws).

    Parameters
    ----------
    weights, dw : ndarray, shape (n * 9,)
    leakage : float
        sigma in 1/s.
    bound : float
        Radius M of the ball per joint.
    """
    if leakage == 0.0 and math.isinf(bound):
        return dw
    w = weights.reshape(-1, 9)
    out = (dw - leakage * weights).reshape(-1, 9)
    if not math.isinf(bound):
        norm2 = np.einsum("jl,jl->j", w, w)
        outward = np.einsum("jl,jl->j", w, out)
        active = (norm2 >= bound * bound) & (outward > 0)
        if np.any(active):
            out = out - np.where(active, outward / np.where(active, norm2, 1.0), 0.0)[:, None] * w
    return out.reshape(-1)

"""The shared core of the paper's two adaptive fuzzy laws (18)/(35) and (46)/(55), and the
robust modifications of the adaptive-control literature that the paper does not use."""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError
from ..fuzzy import FuzzyBasis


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

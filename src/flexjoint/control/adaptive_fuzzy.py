"""The shared core of the paper's two adaptive fuzzy laws (18)/(35) and (46)/(55)."""

from __future__ import annotations

import numpy as np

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

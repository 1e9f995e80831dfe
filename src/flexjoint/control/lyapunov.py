"""The Lyapunov matrix P of eq. (32) for the error dynamics matrix A of eq. (29) and (51)."""

from __future__ import annotations

import functools

import numpy as np

from ..util.errors import InputError


def error_dynamics_matrix(k1: float, k2: float) -> np.ndarray:
    """A = [[0, 1], [-k2, -k1]] of eq. (29)/(51); Hurwitz for k1, k2 > 0."""
    return np.array([[0.0, 1.0], [-float(k2), -float(k1)]])


def lyapunov_p(k1: float, k2: float, q: np.ndarray | None = None) -> np.ndarray:
    """Solve A^T P + P A = -Q (eq. 32) for the symmetric positive-definite P.

    Parameters
    ----------
    k1, k2 : float
        Positive gains of the designed error dynamics (k1 multiplies the rate).
    q : array_like, shape (2, 2), optional
        Symmetric positive-definite Q; the identity by default (assumed, docs/paper-notes.md).
    """
    if not (k1 > 0 and k2 > 0):
        raise InputError("controller.k1/k2", f"must both be > 0 for a Hurwitz A, got k1={k1}, k2={k2}")
    q = np.eye(2) if q is None else np.asarray(q, dtype=float)
    if q.shape != (2, 2):
        raise InputError("controller.Q", "must be a symmetric positive-definite 2x2 matrix, e.g. [[1, 0], [0, 1]]")
    return _solved(float(k1), float(k2), q.tobytes()).copy()


@functools.lru_cache(maxsize=1024)
def _solved(k1: float, k2: float, q_bytes: bytes) -> np.ndarray:
    q = np.frombuffer(q_bytes).reshape(2, 2)
    if not np.allclose(q, q.T) or not np.all(np.isfinite(q)) or np.linalg.eigvalsh(q).min() <= 0:
        raise InputError("controller.Q", "must be a symmetric positive-definite 2x2 matrix, e.g. [[1, 0], [0, 1]]")
    a = error_dynamics_matrix(k1, k2)
    import scipy.linalg  # here, not at import: it costs a tenth of a second

    # scipy solves M X + X M^H = C; with M = A^T and C = -Q this is eq. (32).
    p = scipy.linalg.solve_continuous_lyapunov(a.T, -q)
    return 0.5 * (p + p.T)

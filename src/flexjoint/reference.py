"""Reference trajectories with exact derivatives."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .control.base import RefSample
from .errors import InputError


@dataclass(frozen=True)
class Cubic:
    """Rest-to-rest cubic q_ref = q0 + (q1 - q0)(3s^2 - 2s^3), s = t / T, held after T.

    With q0 = 0, q1 = pi/2 and T = 20 s this is the paper's eq. (63),
    q_ref = (3 pi / 800) t^2 - (pi / 8000) t^3 (NOTES.md's reading). Its velocity is zero at both
    ends; its acceleration jumps at t = 0 and t = T, its 3rd derivative is constant inside and its
    4th is zero.
    """

    q0: np.ndarray
    q1: np.ndarray
    duration: float

    def __post_init__(self) -> None:
        if not self.duration > 0:
            raise InputError("reference.duration", f"must be > 0 s, got {self.duration}")
        object.__setattr__(self, "q0", np.atleast_1d(np.asarray(self.q0, dtype=float)))
        object.__setattr__(self, "q1", np.atleast_1d(np.asarray(self.q1, dtype=float)))

    def derivatives(self, t: float, order: int = 2) -> np.ndarray:
        """q_ref and its derivatives up to ``order`` at time t, shape (order + 1, n)."""
        big_t = self.duration
        s = min(max(t, 0.0), big_t) / big_t
        inside = 0.0 <= t <= big_t
        delta = self.q1 - self.q0
        poly = [3 * s**2 - 2 * s**3, (6 * s - 6 * s**2) / big_t, (6 - 12 * s) / big_t**2, -12 / big_t**3, 0.0]
        out = np.empty((order + 1, self.q0.size))
        for k in range(order + 1):
            c = poly[k] if (k == 0 or inside) else 0.0
            out[k] = (self.q0 if k == 0 else 0.0) + delta * c
        return out

    def __call__(self, t: float) -> RefSample:
        d = self.derivatives(t, 2)
        return RefSample(d[0], d[1], d[2])


def paper_reference(n: int = 3) -> Cubic:
    """Eq. (63): every joint from 0 to pi/2 rad over 20 s."""
    return Cubic(np.zeros(n), np.full(n, np.pi / 2), 20.0)

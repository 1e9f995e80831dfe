"""Feedback linearisation on the rigid model through the drives, eq. (17)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..dynamics import mass_and_bias
from ..errors import InputError
from ..model import FlexibleArm
from .base import Measurement, ModelBasedLaw, RefSample


@dataclass(frozen=True)
class FeedbackLinearization(ModelBasedLaw):
    """tau_m1 = (rD + J r^-1)[q''_ref + Kd e' + Kp e] + (rC + B r^-1) q' + rG, eq. (17).

    With e = q_ref - q. The model is the controller's own (it may differ from the plant's).

    Parameters
    ----------
    model : FlexibleArm
        The controller's model of the arm and drives.
    kp, kd : float or array_like
        Diagonal gains K_p and K_d (the paper uses 200 and 5).
    terms : callable
        ``terms(rigid, q, dq) -> (D, C q' + G)``; the NumPy reference by default, or
        :func:`flexjoint.kernels.mass_and_bias`.
    """

    model: FlexibleArm
    kp: np.ndarray
    kd: np.ndarray
    terms: Callable = mass_and_bias
    name: str = "FL"

    def __post_init__(self) -> None:
        for attr in ("kp", "kd"):
            v = np.broadcast_to(np.asarray(getattr(self, attr), dtype=float), (self.model.n,)).copy()
            if np.any(v <= 0):
                raise InputError(f"controller.{attr}", f"must be > 0, got {v.tolist()}")
            object.__setattr__(self, attr, v)

    def __call__(self, t: float, y: Measurement, ref: RefSample, z: np.ndarray):
        d = self.model.drive
        mass, bias = self.terms(self.model.rigid, y.q, y.dq)  # bias = C q' + G
        v = ref.ddq + self.kd * (ref.dq - y.dq) + self.kp * (ref.q - y.q)
        u = d.r * (mass @ v + bias) + d.J / d.r * v + d.B / d.r * y.dq
        return u, np.zeros(0)

"""Feedback linearisation on the rigid model through the drives, eq. (17)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from pydantic import Field

from ..model.dynamics import mass_and_bias
from ..util.errors import InputError
from ..model.arm import FlexibleArm
from .base import Measurement, RefSample
from .law import CompiledPart, LawParams, ModelBasedLaw, PerJointPositive


class FLParams(LawParams):
    kp: PerJointPositive = Field(default=200.0, description="position gain of eq. (17), 1/s^2")
    kd: PerJointPositive = Field(default=5.0, description="rate gain of eq. (17), 1/s")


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
        :func:`flexjoint.model.kernels.mass_and_bias`.
    """

    model: FlexibleArm
    kp: np.ndarray
    kd: np.ndarray
    terms: Callable = mass_and_bias
    name: str = "FL"

    kind = "fl"
    Params = FLParams

    @classmethod
    def from_params(cls, params, model, engine: str = "fast") -> "FeedbackLinearization":
        return cls(model, params.kp, params.kd, _terms(engine))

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

    def compiled_part(self) -> CompiledPart:
        return CompiledPart(self.law, {"kp": self.kp, "kd": self.kd}, self.model, 0)

    def law(self, t, y, ref, p, m, z):
        """Eq. (17): computed torque on the rigid model, reflected through the drives."""
        v = ref.ddq + p.kd * (ref.dq - y.dq) + p.kp * (ref.q - y.q)
        mass, bias = m.mass_bias(y.q, y.dq)
        return m.r * (mass @ v + bias) + m.J / m.r * v + m.B / m.r * y.dq


def _terms(engine: str):
    """The dynamics terms of the NumPy object for an engine (compiled kernels or NumPy)."""
    if engine == "reference":
        return mass_and_bias
    from ..model.kernels import mass_and_bias as fast

    return fast

"""Composite control from the singular-perturbation model of the flexible-joint arm.

Source: M. W. Spong, K. Khorasani and P. V. Kokotovic, "An integral manifold approach to the
feedback control of flexible joint robots", IEEE J. Robotics and Automation 3(4), 1987,
pp. 291-300.

With the stiffness written K = k / eps^2, the arm splits into a slow subsystem (the rigid arm
with reflected rotor inertia, the K -> infinity limit of eq. (4)-(5)) and a fast subsystem, the
joint deflection z = K (r theta - q). The composite control is u = u_s + u_f:

- u_s, the slow part: computed torque on the rigid model, which in motor units is exactly the
  paper's eq. (17) (:class:`~flexjoint.control.feedback_linearization.FeedbackLinearization`);
- u_f, the fast part, damps the deflection rate: in link units u_f = K_v (q' - r theta'),
  so tau_m = u_s + r K_v (q' - r theta').

Without u_f the fast subsystem is only marginally stable (the joint resonance is undamped but
for the motor's B); K_v makes it exponentially stable, and the slow part's tracking holds up to
O(eps) (Tikhonov's theorem). This is the zeroth-order (uncorrected) composite law of the paper.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from pydantic import Field

from ..model.dynamics import mass_and_bias
from ..model.arm import FlexibleArm
from .base import Measurement, RefSample
from .feedback_linearization import FeedbackLinearization, FLParams, _terms
from .gains import per_joint_gain
from .law import CompiledPart, ModelBasedLaw, PerJointNonNeg


class SPParams(FLParams):
    kv: PerJointNonNeg = Field(default=20.0, description="deflection-rate damping of the fast subsystem, N m s/rad")


@dataclass(frozen=True)
class CompositeSingularPerturbation(ModelBasedLaw):
    """u = (eq. 17 computed torque, the slow part) + r K_v (q' - r theta') (the fast part).

    Parameters
    ----------
    model : FlexibleArm
        The controller's model.
    kp, kd : float or array_like
        Gains of the slow computed-torque part (as in eq. 17).
    kv : float or array_like
        Deflection-rate damping of the fast part, N m s/rad (link side).
    terms : callable
        ``terms(rigid, q, dq) -> (D, C q' + G)`` for the slow part.
    """

    model: FlexibleArm
    kp: np.ndarray
    kd: np.ndarray
    kv: np.ndarray
    terms: Callable = mass_and_bias
    name: str = "SP"

    kind = "sp"
    Params = SPParams

    @classmethod
    def from_params(cls, params, model, engine: str = "fast") -> "CompositeSingularPerturbation":
        return cls(model, params.kp, params.kd, params.kv, _terms(engine))

    def __post_init__(self) -> None:
        object.__setattr__(self, "kv", per_joint_gain(self.kv, self.model.n, "controller.kv", allow_zero=True))
        object.__setattr__(self, "slow", FeedbackLinearization(self.model, self.kp, self.kd, self.terms))

    def __call__(self, t: float, y: Measurement, ref: RefSample, z: np.ndarray):
        r = self.model.drive.r
        u_slow, _ = self.slow(t, y, ref, z)
        return u_slow + r * self.kv * (y.dq - r * y.dtheta), np.zeros(0)

    def compiled_part(self) -> CompiledPart:
        return CompiledPart(self.law, {"kp": self.slow.kp, "kd": self.slow.kd, "kv": self.kv}, self.model, 0)

    def law(self, t, y, ref, p, m, z):
        """The slow part, eq. (17), plus the fast part r K_v (q' - r theta')."""
        return FeedbackLinearization.law(self, t, y, ref, p, m, z) + m.r * p.kv * (y.dq - m.r * y.dtheta)

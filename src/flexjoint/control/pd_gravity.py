"""PD control of the motor positions with gravity compensation (Tomei 1991), and its tracking
form with a model-based feedforward.

Source: P. Tomei, "A simple PD controller for robots with elastic joints", IEEE Trans.
Automatic Control 36(8), 1991, pp. 1208-1213. In link-side units (motor angle r theta, motor
torque tau_m / r) the law is

    tau_m / r = Kp (q~_d - r theta) - Kd r theta' + G(q_d),   q~_d = q_d + K^-1 G(q_d),

with q~_d the motor position that holds the arm at q_d against gravity through the springs
(the equilibrium of eq. (4)-(5)). Tomei proves global asymptotic stability of the set point
when the smallest eigenvalue of [[K, -K], [-K, K + Kp]] exceeds the bound of the gravity
gradient. It needs only motor measurements and G at the set point.

The tracking form follows the reference's motor trajectory, obtained from the link equation
(4) of the controller's model: r theta_ref = q_ref + K^-1 tau_r, with tau_r = D q''_ref +
C q'_ref + G the rigid inverse dynamics along q_ref, and feeds forward the motor torque (5) that
this trajectory needs:

    tau_m = r [Kp (r theta_ref - r theta) + Kd (r theta'_ref - r theta')] + u_ff,
    u_ff = (J / r) (r theta''_ref) + (B / r) (r theta'_ref) + r K (r theta_ref - q_ref).

theta'_ref and theta''_ref need tau_r' and tau_r'' along the reference, i.e. q_ref up to its 4th
derivative; they are exact (Taylor-mode inverse dynamics, :mod:`flexjoint.model.jets`). On an exact
model and with zero initial error, the tracking form tracks exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import Field

from ..model.dynamics import gravity
from ..util.errors import InputError
from ..model.arm import FlexibleArm
from .base import Measurement, RefSample
from .gains import per_joint_gain
from .law import CompiledPart, LawParams, ModelBasedLaw, PerJointNonNeg, PerJointPositive


class PDParams(LawParams):
    pd_kp: PerJointPositive = Field(default=2000.0, description="motor position gain, N m/rad")
    pd_kd: PerJointNonNeg = Field(default=100.0, description="motor rate gain, N m s/rad")


def _motor_reference(model: FlexibleArm, ref: RefSample) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(r theta_ref, its rate, its acceleration) for link reference ``ref``, from eq. (4)."""
    from ..model.jets import tau_derivatives

    if ref.d3q is None or ref.d4q is None:
        raise InputError("reference", "this controller needs q_ref up to its 4th derivative; the reference gives only 2")
    tau, dtau, ddtau = tau_derivatives(model, ref.q, ref.dq, ref.ddq, ref.d3q, ref.d4q)
    k = model.drive.K
    return ref.q + tau / k, ref.dq + dtau / k, ref.ddq + ddtau / k


@dataclass(frozen=True)
class PDGravity(ModelBasedLaw):
    """Tomei's PD on motor position with gravity compensation; ``tracking=True`` adds the
    motor-trajectory feedforward (see the module docstring for both laws).

    Parameters
    ----------
    model : FlexibleArm
        The controller's model (G, and for tracking D, C, and the drives).
    kp, kd : float or array_like
        Link-side gains in N m/rad and N m s/rad (they act on r theta; the motor sees r times
        the torque).
    tracking : bool
        False: the regulation law with set point q_d = q_ref(t). True: the tracking law.
    """

    model: FlexibleArm
    kp: np.ndarray
    kd: np.ndarray
    tracking: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "kp", per_joint_gain(self.kp, self.model.n, "controller.pd_kp"))
        object.__setattr__(self, "kd", per_joint_gain(self.kd, self.model.n, "controller.pd_kd", allow_zero=True))

    kind = "pd"
    Params = PDParams

    @classmethod
    def from_params(cls, params, model, engine: str = "fast") -> "PDGravity":
        return cls(model, params.pd_kp, params.pd_kd, tracking=cls is PDTracking)

    @property
    def name(self) -> str:
        return "PD+FF" if self.tracking else "PD+G"

    @property
    def specialisable(self) -> bool:
        return not self.tracking  # the tracking form's Taylor-mode dynamics run in general code

    def compiled_part(self) -> CompiledPart:
        return CompiledPart(self.law_tracking if self.tracking else self.law, {"kp": self.kp, "kd": self.kd},
                            self.model, 0, self.specialisable)

    def law(self, t, y, ref, p, m, z):
        """The regulation law, set point q_ref(t): motor PD towards q_ref + K^-1 G(q_ref), plus G."""
        g = m.gravity(ref.q)
        return m.r * (p.kp * (ref.q + g / m.K - m.r * y.theta) - p.kd * m.r * y.dtheta + g)

    def law_tracking(self, t, y, ref, p, m, z):
        """The tracking law: motor PD on the motor trajectory of eq. (4) along q_ref, plus the
        torque (5) that trajectory needs; tau_r and its two derivatives by Taylor-mode RNEA."""
        tau = m.inverse_dynamics_jet(np.stack([ref.q, ref.dq, 0.5 * ref.ddq]),
                                     np.stack([ref.dq, ref.ddq, 0.5 * ref.d3q]),
                                     np.stack([ref.ddq, ref.d3q, 0.5 * ref.d4q]))
        phi_ref = ref.q + tau[0] / m.K
        dphi_ref = ref.dq + tau[1] / m.K
        ddphi_ref = ref.ddq + 2.0 * tau[2] / m.K
        u_ff = m.J / m.r * ddphi_ref + m.B / m.r * dphi_ref + m.r * m.K * (phi_ref - ref.q)
        return m.r * (p.kp * (phi_ref - m.r * y.theta) + p.kd * (dphi_ref - m.r * y.dtheta)) + u_ff

    def __call__(self, t: float, y: Measurement, ref: RefSample, z: np.ndarray):
        d = self.model.drive
        phi, dphi = d.r * y.theta, d.r * y.dtheta  # motor angle and rate in link units
        if not self.tracking:
            g = gravity(self.model.rigid, ref.q)
            u = d.r * (self.kp * (ref.q + g / d.K - phi) - self.kd * dphi + g)
            return u, np.zeros(0)
        phi_ref, dphi_ref, ddphi_ref = _motor_reference(self.model, ref)
        u_ff = d.J / d.r * ddphi_ref + d.B / d.r * dphi_ref + d.r * d.K * (phi_ref - ref.q)
        u = d.r * (self.kp * (phi_ref - phi) + self.kd * (dphi_ref - dphi)) + u_ff
        return u, np.zeros(0)


class PDTracking(PDGravity):
    """``controller.kind = "pd-ff"``: :class:`PDGravity` with ``tracking=True``."""

    kind = "pd-ff"
    specialisable = False

    def __init__(self, model: FlexibleArm, kp, kd, tracking: bool = True):
        super().__init__(model, kp, kd, tracking=True)

"""Exact (static state-feedback) linearisation of the reduced flexible-joint model.

Source: M. W. Spong, "Modeling and control of elastic joint robots", ASME J. Dynamic Systems,
Measurement, and Control 109(4), 1987, pp. 310-319, with the motor damping B of eq. (5) kept.

In link units (motor angle phi = r theta) the plant of eq. (4)-(5) reads

    D(q) q'' + h(q, q') = K (phi - q),                 h = C q' + G,
    (J / r^2) phi'' + (B / r^2) phi' + K (phi - q) = tau_m / r.

The link angle q is a flat output: with tau_r(t) = D q'' + h the rigid inverse dynamics along
the motion, phi = q + K^-1 tau_r, so phi'' = q'' + K^-1 tau_r'' and tau_r'' = D q'''' + a_2,
where a_2 collects everything else. From the full state:

    q''  = D^-1 (K (phi - q) - h)                      (link equation),
    q''' = D^-1 (K (phi' - q') - a_1),                 tau_r' = D q''' + a_1,

and choosing q'''' = v gives the control

    tau_m = (J / r) [q'' + K^-1 (D v + a_2)] + (B / r) phi' + r K (phi - q),
    v = q_ref'''' + c_3 e''' + c_2 e'' + c_1 e' + c_0 e,     e = q_ref - q,

which makes every joint's error obey e'''' + c_3 e''' + c_2 e'' + c_1 e' + c_0 e = 0, the
polynomial with the chosen poles. a_1 and a_2 are the first and second time derivatives of the
inverse dynamics with the highest derivative set to zero; they come exactly (to rounding) from
Taylor-mode inverse dynamics, :mod:`flexjoint.model.jets`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..model.dynamics import mass_and_bias
from ..util.errors import InputError
from ..model.arm import FlexibleArm
from pydantic import Field

from .base import Measurement, RefSample
from .law import CompiledPart, LawParams, ModelBasedLaw, link_motion


class EFLParams(LawParams):
    efl_poles: list[float] = Field(default=[-40.0, -40.0, -40.0, -40.0], min_length=4, max_length=4,
                                   description="exact linearisation error poles, 1/s")


def poles_to_gains(poles) -> np.ndarray:
    """Coefficients (c_0, c_1, c_2, c_3) of prod (s - p_i) for four real negative poles."""
    p = np.array(poles, dtype=float).reshape(-1)
    if p.shape != (4,) or not np.all(np.isfinite(p)) or np.any(p >= 0):
        raise InputError("controller.efl_poles", f"needs 4 real negative poles in 1/s, e.g. [-20, -20, -20, -20]; got {p.tolist()}")
    coeffs = np.poly(p)  # s^4 + c3 s^3 + c2 s^2 + c1 s + c0, highest power first
    return coeffs[:0:-1].copy()


@dataclass(frozen=True)
class ExactLinearization(ModelBasedLaw):
    """Spong's exact linearisation of the flexible-joint arm: 4th-order linear error dynamics
    per joint with the given poles (see the module docstring for the law).

    Parameters
    ----------
    model : FlexibleArm
        The controller's model (it may differ from the plant's).
    poles : array_like, shape (4,)
        Real negative poles of each joint's error dynamics, 1/s.
    terms : callable
        ``terms(rigid, q, dq) -> (D, C q' + G)``.
    """

    model: FlexibleArm
    poles: np.ndarray
    terms: Callable = mass_and_bias
    name: str = "EFL"

    kind = "efl"
    Params = EFLParams
    specialisable = False

    @classmethod
    def from_params(cls, params, model, engine: str = "fast") -> "ExactLinearization":
        from .feedback_linearization import _terms

        return cls(model, params.efl_poles, _terms(engine))

    def __post_init__(self) -> None:
        object.__setattr__(self, "poles", np.array(self.poles, dtype=float).reshape(-1))
        object.__setattr__(self, "gains", poles_to_gains(self.poles))

    def __call__(self, t: float, y: Measurement, ref: RefSample, z: np.ndarray):
        from ..model.jets import inverse_dynamics_jet

        if ref.d3q is None or ref.d4q is None:
            raise InputError("reference", "exact linearisation needs q_ref up to its 4th derivative")
        d = self.model.drive
        phi, dphi = d.r * y.theta, d.r * y.dtheta
        mass, bias = self.terms(self.model.rigid, y.q, y.dq)
        solve = getattr(self.terms, "solve", np.linalg.solve)
        ddq = solve(mass, d.K * (phi - y.q) - bias)
        zero = np.zeros_like(ddq)
        a1 = inverse_dynamics_jet(self.model, np.array([y.q, y.dq]), np.array([y.dq, ddq]), np.array([ddq, zero]))[1]
        d3q = solve(mass, d.K * (dphi - y.dq) - a1)
        jq = np.array([y.q, y.dq, 0.5 * ddq])
        a2 = 2.0 * inverse_dynamics_jet(self.model, jq, np.array([y.dq, ddq, 0.5 * d3q]),
                                        np.array([ddq, d3q, zero]))[2]
        c0, c1, c2, c3 = self.gains
        v = ref.d4q + c3 * (ref.d3q - d3q) + c2 * (ref.ddq - ddq) + c1 * (ref.dq - y.dq) + c0 * (ref.q - y.q)
        ddphi = ddq + (mass @ v + a2) / d.K
        u = d.J / d.r * ddphi + d.B / d.r * dphi + d.r * d.K * (phi - y.q)
        return u, np.zeros(0)

    def compiled_part(self) -> CompiledPart:
        return CompiledPart(self.law, {"gains": self.gains}, self.model, 0, False)

    def law(self, t, y, ref, p, m, z):
        """The fourth derivative of q set to v from the full state (see the module docstring)."""
        phi, dphi = m.r * y.theta, m.r * y.dtheta
        mass, ddq, d3q = link_motion(m, y)
        zero = np.zeros_like(ddq)
        a2 = 2.0 * m.inverse_dynamics_jet(np.stack([y.q, y.dq, 0.5 * ddq]), np.stack([y.dq, ddq, 0.5 * d3q]),
                                          np.stack([ddq, d3q, zero]))[2]
        c0, c1, c2, c3 = p.gains[0], p.gains[1], p.gains[2], p.gains[3]
        v = ref.d4q + c3 * (ref.d3q - d3q) + c2 * (ref.ddq - ddq) + c1 * (ref.dq - y.dq) + c0 * (ref.q - y.q)
        ddphi = ddq + (mass @ v + a2) / m.K
        return m.J / m.r * ddphi + m.B / m.r * dphi + m.r * m.K * (phi - y.q)

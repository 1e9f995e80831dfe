"""The adaptive fuzzy flexibility compensator, eq. (18), (24)-(25) with adaptive law (35)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pydantic import Field

from ..util.errors import InputError
from .fuzzy import FuzzyBasis
from .adaptive_fuzzy import (
    AdaptiveFuzzyParams,
    FuzzyScaling,
    Weights,
    adaptive_fuzzy_law,
    adaptive_params,
    check_robust_options,
    fuzzy_law,
    fuzzy_values,
    robust_update,
    SWITCHES,
)
from .base import Measurement, RefSample
from .law import CompiledPart, Law, PerJointPositive
from .lyapunov import lyapunov_p


def _per_joint(value, n: int, label: str) -> np.ndarray:
    v = np.array(value, dtype=float).reshape(-1)
    if v.size == 1:
        v = np.full(n, v[0])
    if v.shape != (n,) or np.any(~np.isfinite(v)) or np.any(v <= 0):
        raise InputError(label, f"needs 1 or {n} positive values, got {np.asarray(value).tolist()}")
    return v


def _initial_weights(value, n: int, label: str) -> np.ndarray:
    try:
        w = np.asarray(value, dtype=float)
        w = np.broadcast_to(w, (n, 9)) if w.ndim < 2 and w.size in (1, 9) else w
    except (TypeError, ValueError):
        w = None
    if w is None or w.shape != (n, 9) or not np.all(np.isfinite(w)):
        raise InputError(label, f"must be a number, 9 values (one per rule) or an {n}x9 table of finite values")
    return np.array(w)


class CompensatorParams(AdaptiveFuzzyParams):
    gamma: PerJointPositive = Field(default=10.0, description="adaptation gain of law (35), per joint")
    f0: Weights = Field(default=0.0, description="initial weights (a number, or n x 9)")
    compensator_scale: FuzzyScaling = Field(default=FuzzyScaling(), description="input scaling of the "
                                                                                    "compensator's fuzzy basis")


@dataclass(frozen=True)
class FlexibilityCompensator(Law):
    """tau_m2 = f_hat^T psi(delta, delta') per joint, eq. (18), with delta = theta - q / r (13).

    Adaptive law (35), as printed: f_hat' = -gamma (X^T P_2) psi(delta, delta'), X = [delta,
    delta']^T, P_2 the second column of P from eq. (32).

    Parameters
    ----------
    r : array_like, shape (n,)
        The controller's gear ratios, used to form delta.
    gamma : array_like
        Adaptation gains per joint (Simulation 1: 100, 10, 10).
    k1, k2 : float
        Gains of the designed deflection dynamics, eq. (27)-(29).
    q_lyap : array_like, shape (2, 2)
        Q of eq. (32).
    fuzzy : FuzzyBasis
        Membership functions and input scaling.
    f0 : float or array_like, shape (n, 9)
        Initial weights.
    leakage : float
        sigma-modification rate in 1/s; 0 (default) keeps law (35) exact.
    bound : float
        Projection radius of each joint's weight vector; inf (default) keeps law (35) exact.
        See :func:`flexjoint.control.adaptive_fuzzy.robust_update`.
    """

    r: np.ndarray
    gamma: np.ndarray
    k1: float = 5.0
    k2: float = 200.0
    q_lyap: np.ndarray = field(default_factory=lambda: np.eye(2))
    fuzzy: FuzzyBasis = field(default_factory=FuzzyBasis)
    f0: np.ndarray | float = 0.0
    leakage: float = 0.0
    bound: float = np.inf
    name: str = "compensator"
    decentralized: bool = True

    kind = "compensator"
    Params = CompensatorParams
    complete = False
    state = {"f_hat": 9}

    @classmethod
    def from_params(cls, params, model, engine: str = "fast") -> "FlexibilityCompensator":
        c = adaptive_params(params, model.n, "gamma")
        fuzzy = FuzzyBasis(params.compensator_scale.x, params.compensator_scale.dx, params.sigma)
        return cls(model.drive.r, c["gain"], c["k1"], c["k2"], c["q_lyap"], fuzzy, params.f0, c["leakage"], c["bound"])

    def __post_init__(self) -> None:
        r = np.array(self.r, dtype=float).reshape(-1)
        object.__setattr__(self, "r", r)
        object.__setattr__(self, "gamma", _per_joint(self.gamma, r.size, "controller.gamma"))
        object.__setattr__(self, "f0", _initial_weights(self.f0, r.size, "controller.f0"))
        object.__setattr__(self, "p", lyapunov_p(self.k1, self.k2, self.q_lyap))
        leakage, bound = check_robust_options(self.leakage, self.bound)
        object.__setattr__(self, "leakage", leakage)
        object.__setattr__(self, "bound", bound)

    @property
    def n(self) -> int:
        return self.r.size

    @property
    def state_size(self) -> int:
        return 9 * self.n

    def init(self) -> np.ndarray:
        return self.f0.reshape(-1).copy()

    def __call__(self, t: float, y: Measurement, ref: RefSample, z: np.ndarray):
        delta = y.theta - y.q / self.r
        ddelta = y.dtheta - y.dq / self.r
        u, update = adaptive_fuzzy_law(z, delta, ddelta, self.fuzzy, self.p, self.gamma)
        return u, robust_update(z, -update, self.leakage, self.bound)

    def unpack(self, z: np.ndarray) -> dict[str, np.ndarray]:
        return {"f_hat": z.reshape(z.shape[:-1] + (self.n, 9))}

    def compiled_part(self) -> CompiledPart:
        values = {"r": self.r, **fuzzy_values(self.gamma, self.fuzzy, self.p, self.leakage, self.bound)}
        return CompiledPart(self.law, values, None, self.state_size, switches=SWITCHES)

    def law(self, t, y, ref, p, m, z):
        """Eq. (18) with (13) and law (35): the deflection delta = theta - q / r and its rate
        drive the fuzzy system; its weights adapt with gain -gamma."""
        return fuzzy_law(z, y.theta - y.q / p.r, y.dtheta - y.dq / p.r, p, -1.0)

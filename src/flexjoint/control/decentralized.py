"""Decentralized direct adaptive fuzzy control, eq. (46) with adaptive law (55)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pydantic import Field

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
    SWITCHES,
    robust_update,
)
from .base import Measurement, RefSample
from .compensator import _initial_weights, _per_joint
from .law import CompiledPart, Law, PerJointPositive
from .lyapunov import lyapunov_p


class DecentralizedParams(AdaptiveFuzzyParams):
    alpha: PerJointPositive = Field(default=5000.0, description="adaptation gain of law (55), per joint")
    y0: Weights = Field(default=0.0, description="initial weights (a number, or n x 9)")
    dafc_scale: FuzzyScaling = Field(default=FuzzyScaling(), description="input scaling of the decentralized "
                                                                           "law's fuzzy basis")


@dataclass(frozen=True)
class DecentralizedAdaptiveFuzzy(Law):
    """tau_m1 = y_hat^T psi(e, e') per joint, eq. (46), with e = q_ref - q.

    Adaptive law (55), as printed: y_hat' = +alpha (E^T P_2) psi(e, e'), E = [e, e']^T.
    Joint j uses only its own error, so the law is decentralized by construction.

    Parameters
    ----------
    alpha : array_like
        Adaptation gains per joint (Simulation 2: 5000).
    k1, k2 : float
        Gains of the designed error dynamics, eq. (48)-(51).
    q_lyap : array_like, shape (2, 2)
        Q of eq. (32).
    fuzzy : FuzzyBasis
        Membership functions and input scaling.
    y0 : float or array_like, shape (n, 9)
        Initial weights.
    n_joints : int
        Number of joints; needed when ``alpha`` is a scalar.
    leakage : float
        sigma-modification rate in 1/s; 0 (default) keeps law (55) exact.
    bound : float
        Projection radius of each joint's weight vector; inf (default) keeps law (55) exact.
    """

    alpha: np.ndarray
    k1: float = 5.0
    k2: float = 200.0
    q_lyap: np.ndarray = field(default_factory=lambda: np.eye(2))
    fuzzy: FuzzyBasis = field(default_factory=FuzzyBasis)
    y0: np.ndarray | float = 0.0
    n_joints: int = 0
    leakage: float = 0.0
    bound: float = np.inf
    name: str = "DAFC"
    decentralized: bool = True

    kind = "dafc"
    Params = DecentralizedParams
    state = {"y_hat": 9}

    @classmethod
    def from_params(cls, params, model, engine: str = "fast") -> "DecentralizedAdaptiveFuzzy":
        c = adaptive_params(params, model.n, "alpha")
        fuzzy = FuzzyBasis(params.dafc_scale.x, params.dafc_scale.dx, params.sigma)
        return cls(c["gain"], c["k1"], c["k2"], c["q_lyap"], fuzzy, params.y0, model.n, c["leakage"], c["bound"])

    def __post_init__(self) -> None:
        if not self.n_joints and np.ndim(self.alpha) == 0:
            raise ValueError("DecentralizedAdaptiveFuzzy: give n_joints, or one alpha per joint")
        n = self.n_joints or np.size(self.alpha)
        object.__setattr__(self, "n_joints", int(n))
        object.__setattr__(self, "alpha", _per_joint(self.alpha, n, "controller.alpha"))
        object.__setattr__(self, "y0", _initial_weights(self.y0, n, "controller.y0"))
        object.__setattr__(self, "p", lyapunov_p(self.k1, self.k2, self.q_lyap))
        leakage, bound = check_robust_options(self.leakage, self.bound)
        object.__setattr__(self, "leakage", leakage)
        object.__setattr__(self, "bound", bound)

    @property
    def n(self) -> int:
        return self.n_joints

    @property
    def state_size(self) -> int:
        return 9 * self.n

    def init(self) -> np.ndarray:
        return self.y0.reshape(-1).copy()

    def __call__(self, t: float, y: Measurement, ref: RefSample, z: np.ndarray):
        u, update = adaptive_fuzzy_law(z, ref.q - y.q, ref.dq - y.dq, self.fuzzy, self.p, self.alpha)
        return u, robust_update(z, update, self.leakage, self.bound)

    def unpack(self, z: np.ndarray) -> dict[str, np.ndarray]:
        return {"y_hat": z.reshape(z.shape[:-1] + (self.n, 9))}

    def compiled_part(self) -> CompiledPart:
        return CompiledPart(self.law, fuzzy_values(self.alpha, self.fuzzy, self.p, self.leakage, self.bound), None,
                            self.state_size, switches=SWITCHES)

    def law(self, t, y, ref, p, m, z):
        """Eq. (46) with law (55): the tracking error e = q_ref - q and its rate drive the fuzzy
        system; its weights adapt with gain +alpha."""
        return fuzzy_law(z, ref.q - y.q, ref.dq - y.dq, p, 1.0)

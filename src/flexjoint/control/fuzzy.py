"""The fuzzy system of eq. (21)-(25): three sets P, Z, N per input, nine Mamdani rules in
Table 1 order, singleton fuzzifier, product inference and centre-average defuzzification.

All functions are vectorised: inputs of any shape ``S`` give memberships ``S + (3,)`` and basis
functions ``S + (9,)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..util.errors import InputError

#: Set order of :func:`memberships`.
SETS = ("P", "Z", "N")
#: Table 1: rule l = 1..9 is (A_l, B_l).
RULES = tuple((a, b) for a in SETS for b in SETS)
#: Width of the Z set, eq. (22).
SIGMA_Z = 0.3


def mu_p(x: np.ndarray) -> np.ndarray:
    """mu_P of eq. (22): 0 for x <= 0, 2x^2 up to 0.5, 1 - 2(x - 1)^2 up to 1, then 1.

    The extraction prints (x + 1) in the third piece; only (x - 1) is continuous (docs/paper-notes.md).
    """
    xc = np.minimum(np.maximum(x, 0.0), 1.0)
    return np.where(xc <= 0.5, 2.0 * (xc * xc), 1.0 - 2.0 * ((xc - 1.0) * (xc - 1.0)))


def mu_n(x: np.ndarray) -> np.ndarray:
    """mu_N of eq. (22), the mirror image of mu_P: 1 for x <= -1, 1 - 2(x + 1)^2 up to -0.5,
    2x^2 up to 0, then 0."""
    return mu_p(-np.asarray(x))


def mu_z(x: np.ndarray, sigma: float = SIGMA_Z) -> np.ndarray:
    """mu_Z of eq. (22): exp(-x^2 / (2 sigma^2))."""
    return np.exp(-np.square(x) / (2.0 * sigma**2))


def memberships(x: np.ndarray, sigma: float = SIGMA_Z) -> np.ndarray:
    """Grades of (P, Z, N), shape ``x.shape + (3,)``."""
    x = np.asarray(x, dtype=float)
    grades = np.empty(x.shape + (3,))
    p_n = mu_p(np.array((x, -x)))  # mu_N(x) = mu_P(-x): both in one pass
    grades[..., 0], grades[..., 1], grades[..., 2] = p_n[0], mu_z(x, sigma), p_n[1]
    return grades


def basis(x1: np.ndarray, x2: np.ndarray, sigma: float = SIGMA_Z) -> np.ndarray:
    """Fuzzy basis functions psi_l(x1, x2) of eq. (25), shape ``x1.shape + (9,)``.

    psi_l = mu_Al(x1) mu_Bl(x2) / sum_l mu_Al(x1) mu_Bl(x2), rules in Table 1 order, so the
    output of eq. (24) is ``weights @ psi``. The psi_l sum to 1 (mu_Z > 0 everywhere).
    """
    m1, m2 = memberships(np.array(np.broadcast_arrays(x1, x2)), sigma)  # both inputs in one pass
    w = (m1[..., :, None] * m2[..., None, :]).reshape(m1.shape[:-1] + (9,))
    return w / w.sum(axis=-1, keepdims=True)


@dataclass(frozen=True)
class FuzzyBasis:
    """A configured fuzzy basis: eq. (25) applied to scaled inputs (x1 / scale1, x2 / scale2).

    The paper gives no input scaling (scale 1, its literal reading); a scale maps the physical
    range of an input onto the [-1, 1] universe of Fig. 1. ``engine`` is accepted for older code
    and changes nothing: the compiled loops trace the laws' own fuzzy system
    (:func:`flexjoint.control.adaptive_fuzzy.fuzzy_law`).
    """

    scale1: float = 1.0
    scale2: float = 1.0
    sigma: float = SIGMA_Z
    engine: str = "reference"

    def __post_init__(self) -> None:
        for attr in ("scale1", "scale2", "sigma"):
            v = float(getattr(self, attr))
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"controller.fuzzy.{attr}", f"must be > 0, got {v:g}")
            object.__setattr__(self, attr, v)
        if self.engine not in ("reference", "fast"):
            raise InputError("simulation.engine", f"must be \"reference\" or \"fast\", got {self.engine!r}")

    def __call__(self, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
        return basis(np.asarray(x1) / self.scale1, np.asarray(x2) / self.scale2, self.sigma)

"""Controllers: configured objects with explicit adaptive state, composed with ``+``.

The paper's: :class:`FeedbackLinearization` (eq. 17), :class:`FlexibilityCompensator` (eq. 18,
35), :class:`DecentralizedAdaptiveFuzzy` (eq. 46, 55). Baselines from the flexible-joint
literature: :class:`PDGravity` (Tomei 1991), :class:`CompositeSingularPerturbation` (Spong,
Khorasani & Kokotovic 1987), :class:`ExactLinearization` (Spong 1987).
"""

from .base import Controller, Measurement, RefSample, Sum
from .compensator import FlexibilityCompensator
from .decentralized import DecentralizedAdaptiveFuzzy
from .exact_linearization import ExactLinearization
from .feedback_linearization import FeedbackLinearization
from .lyapunov import error_dynamics_matrix, lyapunov_p
from .pd_gravity import PDGravity
from .singular_perturbation import CompositeSingularPerturbation

__all__ = [
    "Controller", "Measurement", "RefSample", "Sum", "FeedbackLinearization",
    "FlexibilityCompensator", "DecentralizedAdaptiveFuzzy", "PDGravity", "CompositeSingularPerturbation",
    "ExactLinearization", "lyapunov_p", "error_dynamics_matrix",
]

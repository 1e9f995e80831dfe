"""Controllers: configured objects with explicit adaptive state, composed with ``+``."""

from .base import Controller, Measurement, RefSample, Sum
from .compensator import FlexibilityCompensator
from .decentralized import DecentralizedAdaptiveFuzzy
from .feedback_linearization import FeedbackLinearization
from .lyapunov import error_dynamics_matrix, lyapunov_p

__all__ = [
    "Controller", "Measurement", "RefSample", "Sum", "FeedbackLinearization",
    "FlexibilityCompensator", "DecentralizedAdaptiveFuzzy", "lyapunov_p", "error_dynamics_matrix",
]

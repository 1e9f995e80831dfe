"""Identification: from a robot's log to a model of its drives.

``flexjoint identify`` / :func:`identify` estimates per joint the stiffness K, rotor inertia J
and viscous damping B of the Spong model (optionally motor-side Coulomb friction and the links'
base inertial parameters), with standard errors, 95 % intervals and the regressor's condition
number; ``flexjoint excite`` / :func:`excite` designs the periodic excitation
(``reference.kind = "fourier"``). One concept per module:

- :mod:`.data`: the log (CSV, Parquet, a run folder), checked;
- :mod:`.derivatives`: Savitzky-Golay derivatives, the parallel filter;
- :mod:`.regressor`: the rigid-body torque regressor and its base parameters;
- :mod:`.statistics`: weighted least squares, robust covariances, condition number, rank;
- :mod:`.linear`: the stacked linear problem (link and motor encoders);
- :mod:`.playback`: the plant alone under logged torques, on the compiled engine;
- :mod:`.output_error`: the motor-side fit;
- :mod:`.validation`, :mod:`.report`, :mod:`.result`: the held-out check and the outputs;
- :mod:`.excitation`: the excitation design;
- :mod:`.pipeline`: :func:`identify`, from a log to an :class:`Identification`.
"""

from .pipeline import identify  # noqa: F401
from .result import Identification  # noqa: F401


def __getattr__(name: str):
    if name == "excite":
        from .excitation import excite

        return excite
    if name == "write_identification":
        from .report import write_identification

        return write_identification
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

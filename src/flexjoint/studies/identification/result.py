"""What an identification returns: :class:`Identification`, a response object with the
estimates, their statistics, the identified scenario and the validation."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Identification:
    """The result of :func:`flexjoint.identify`.

    Attributes
    ----------
    method : str
        ``"linear"`` (link and motor encoders: stacked least squares) or ``"output-error"``
        (motor-side data: simulation fit).
    estimates : tuple of Estimate
        Every identified parameter (``J_i``, ``B_i``, ``K_i``, ``Fc_i``, base inertial
        parameters) with its standard error and 95 % interval.
    drive : dict
        The identified drive, arrays per joint: r (given), J, B, K, and Fc,
        friction_velocity with Coulomb friction.
    condition_number : float
        Of the regressor (linear) or of the output Jacobian (output error), columns scaled to
        unit norm.
    warnings : list of str
        Parameters the data hardly excite (relative standard error above 10 %), and notes.
    scenario : Scenario
        The input scenario with the identified drive: runnable as it is.
    nominal : dict
        The input scenario's drive values (the comparison column of the report).
    source : str
        The data read.
    fitted, held_out : tuple of float
        Time spans (s) used by the fit and held out for validation.
    smoothing : Smoothing
        The derivative and regression filters.
    fit : statistics.Fit
        Rows, degrees of freedom, residual RMS per equation group, covariance.
    validation : Validation or None
    base : BaseParameters or None
        With ``links``: the base parameters (their estimates are in ``estimates``).
    base_nominal : ndarray or None
        The scenario's base parameters, for comparison.
    cost : dict
        Wall time (s) of the identification; for the output-error fit also its simulations,
        full-record equivalents, Jacobian evaluations and RK4 substeps.
    friction_velocity : ndarray or None
        The speed scale of the friction's smooth sign, rad/s (given, not identified).
    """

    method: str
    estimates: tuple
    drive: dict
    condition_number: float
    warnings: list
    scenario: object
    nominal: dict
    source: str
    fitted: tuple
    held_out: tuple | None
    smoothing: object
    fit: object
    validation: object = None
    base: object = None
    base_nominal: np.ndarray | None = None
    cost: dict = field(default_factory=dict)
    friction_velocity: np.ndarray | None = None

    def __getitem__(self, name: str):
        """The estimate named ``name`` (``"K_2"``, ``"J_1"``, ...)."""
        for e in self.estimates:
            if e.name == name:
                return e
        raise KeyError(f"{name!r}; estimates: {', '.join(e.name for e in self.estimates)}")

    @property
    def n(self) -> int:
        return int(np.size(self.drive["K"]))

    def table(self) -> str:
        """The estimates as a markdown table, with the scenario's values beside them."""
        head = "| parameter | estimate | standard error | 95 % interval | relative SE | scenario | unit |\n" \
               "|---|---|---|---|---|---|---|"
        lines = [head]
        base_names = set(self.base.names) if self.base is not None else set()
        for k, e in enumerate(self.estimates):
            if e.name in base_names:
                nominal = self.base_nominal[list(self.base.names).index(e.name)]
            else:
                key, _, joint = e.name.partition("_")
                values = self.nominal.get(key)
                nominal = float(np.broadcast_to(values, (self.n,))[int(joint) - 1]) if values is not None else None
            ref = "" if nominal is None else f"{nominal:.5g}"
            lines.append(f"| {e.name} | {e.value:.5g} | {e.se:.2g} | [{e.low:.5g}, {e.high:.5g}] | "
                         f"{100 * e.relative_se:.2g} % | {ref} | {e.unit} |")
        return "\n".join(lines)

    def summary(self) -> str:
        """One line per joint: K, J, B (, Fc) with their standard errors."""
        out = []
        for i in range(self.n):
            parts = []
            for key in ("K", "J", "B", "Fc"):
                try:
                    e = self[f"{key}_{i + 1}"]
                except KeyError:
                    continue
                parts.append(f"{key} = {e.value:.5g} ± {e.se:.2g} {e.unit}")
            out.append(f"joint {i + 1}: " + ", ".join(parts))
        return "\n".join(out)

"""The result of a closed-loop simulation: time-first arrays plus metadata."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ..model.plant import split_state


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Time-first arrays of one run, and how it was computed.

    Attributes
    ----------
    t : ndarray (N,)
    x : ndarray (N, 4n) or (N, 5n)
        Plant states [q, q', theta, theta'] (and the motor currents i of an inductive drive).
    z : ndarray (N, m)
        Controller states (adaptive weights).
    tau : ndarray (N, n)
        The input applied at each sample: motor torques, N m, or for an electric drive the
        motor voltages, V (``meta["input"]``; :attr:`voltage`, :attr:`current`,
        :attr:`motor_torque`).
    q_ref, dq_ref : ndarray (N, n)
        Desired link angles and rates.
    weights : dict of str to ndarray
        Named views of z, e.g. ``"f_hat"`` and ``"y_hat"`` of shape (N, n, 9).
    status : str
        ``"ok"`` or ``"diverged at t=... s (...)"``.
    meta : dict
        Solver, dt, steps, wall time and whatever else the run recorded.
    """

    t: np.ndarray
    x: np.ndarray
    z: np.ndarray
    tau: np.ndarray
    q_ref: np.ndarray
    dq_ref: np.ndarray
    weights: dict
    status: str
    meta: dict = field(default_factory=dict)
    #: the simulated arm (for :meth:`animate`); not part of the saved outputs
    arm: object = field(default=None, repr=False, compare=False)

    @property
    def n(self) -> int:
        return self.q_ref.shape[1]

    @property
    def q(self) -> np.ndarray:
        return split_state(self.x, self.n)[0]

    @property
    def dq(self) -> np.ndarray:
        return split_state(self.x, self.n)[1]

    @property
    def theta(self) -> np.ndarray:
        return split_state(self.x, self.n)[2]

    @property
    def dtheta(self) -> np.ndarray:
        return split_state(self.x, self.n)[3]

    @property
    def electric(self) -> bool:
        """Whether the run's drive took motor voltage (its circuit is in ``meta["circuit"]``)."""
        return self.meta.get("input") == "voltage"

    @property
    def voltage(self) -> np.ndarray:
        """Applied motor voltages, V (NaN for a torque-driven run)."""
        return self.tau if self.electric else np.full_like(self.tau, np.nan)

    @property
    def current(self) -> np.ndarray:
        """Motor currents, A: the states of an inductive drive, else (v - kb theta') / R; NaN for a
        torque-driven run."""
        if not self.electric:
            return np.full_like(self.tau, np.nan)
        c = {k: np.asarray(v) for k, v in self.meta["circuit"].items()}
        n = self.n
        if self.x.shape[1] >= 5 * n:
            return self.x[:, 4 * n:5 * n]
        return (self.tau - c["kb"] * self.dtheta) / c["R"]

    @property
    def motor_torque(self) -> np.ndarray:
        """Motor torques tau_m, N m: the input, or km i for an electric drive."""
        if not self.electric:
            return self.tau
        return np.asarray(self.meta["circuit"]["km"]) * self.current

    @property
    def joint_torque(self) -> np.ndarray:
        """Link-side joint torques K (r theta - q), N m (eq. (4); what a robot file's effort limits
        bound)."""
        if self.arm is None:
            return np.full_like(self.q, np.nan)
        d = self.arm.drive
        return d.K * (d.r * self.theta - self.q)

    @property
    def e(self) -> np.ndarray:
        """Tracking error e = q_ref - q (the paper's sign)."""
        return self.q_ref - self.q

    @property
    def diverged(self) -> bool:
        return self.status != "ok"

    def plot(self, kind: str = "errors", joint: int | None = None, ax=None, title: str | None = None):
        """A figure of this run, returned as a matplotlib Figure (shown inline in Jupyter).

        Parameters
        ----------
        kind : str
            ``"errors"`` (e = q_ref - q), ``"torques"`` (tau_m), ``"deflections"`` (r theta - q),
            ``"reference"``, ``"weights"`` (the controller's first state, e.g. f_hat; or name a
            state such as ``"y_hat"``), and for an electric drive ``"voltages"``, ``"currents"``.
        joint : int, optional
            For weights: the joint, 1-based (default 1).
        ax : matplotlib Axes, optional
            Draw into these axes instead of a new figure.
        title : str, optional
            The figure's title (default: what is drawn, and the run's scenario).

        Notes
        -----
        The command line's figures (``flexjoint run``) are drawn by the same functions
        (:mod:`flexjoint.results.plots`).
        """
        from .plots import plot

        return plot(self, kind, joint, ax, title)

    def animate(self, path, fps: int = 20, speed: float = 1.0):
        """Write an animation of the arm (``.gif``, or ``.mp4`` with ffmpeg) with the reference
        pose as a ghost; see :func:`flexjoint.results.animate.animate`. Returns the path."""
        from .animate import animate
        from ..util.errors import InputError

        if self.arm is None:
            raise InputError("arm", "this result does not carry its arm; use flexjoint.results.animate.animate(t, q, ...)")
        return animate(self.t, self.q, self.q_ref, self.arm.rigid, path, fps=fps, speed=speed,
                       title=str(self.meta.get("scenario", "")))

    def view(self, path=None, **options):
        """The run in the browser: an :class:`~flexjoint.results.view.ArmView` page (shown inline in
        Jupyter) of the arm animated in 3D, the reference pose as a ghost, with a time slider and
        play/pause; written to ``path`` (``.html``) if given. ``options``: ``fps``, ``sticks``,
        ``max_faces``, ``title`` (:func:`flexjoint.results.view.view`). Needs the ``view`` extra."""
        from ..util.errors import InputError
        from .view import html_path, view

        if path is not None:
            html_path(path)
        if self.arm is None:
            raise InputError("arm", "this result does not carry its arm; use flexjoint.results.view.view(t, q, q_ref, rigid)")
        options.setdefault("title", str(self.meta.get("scenario", "")))
        page = view(self.t, self.q, self.q_ref, self.arm.rigid, robot_file=self.meta.get("robot_file"), **options)
        if path is not None:
            page.save(path)
        return page

    @cached_property
    def metrics(self) -> dict:
        """MISE, per-joint RMS and max |e|, per-joint max |tau_m| (see :mod:`flexjoint.results.metrics`)."""
        from .metrics import summary

        return summary(self)

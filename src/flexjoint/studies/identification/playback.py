"""The plant alone, played back under measured motor torques on flexjoint's compiled engine.

Identification simulates its candidate models on the log's own inputs: the validation of every
method, and the output-error fit of motor-side data. :class:`Playback` is the compiled plan of
one model structure (its arm; drive values are data), run through
:func:`flexjoint.engine.run.run_playback`: many rows, each its own drive values, initial state and
stretch of the log, in parallel threads. Between two samples the torque is linear in time
(``hold="linear"``, a log of a continuous signal) or held (``hold="zoh"``, a log of the commands
of a digital drive); each sample interval takes ``substeps`` RK4 steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ...control.law import CompiledPart
from ...util.errors import InputError
from ...model.arm import FRICTION, FlexibleArm
from ...model.reference import Cubic
from ...engine.simulate import rk4_step_bound

#: RK4 steps are at most this fraction of the period of the stiffest mode over 2 pi (omega dt).
OMEGA_DT = 0.6
HOLDS = ("linear", "zoh")


def _no_input(t, y, ref, p, m, z):
    """The playback's controller part: nothing (its loop feeds the logged input itself)."""
    return 0.0 * y.q


_no_input.label = "no controller (the plant alone, for the open-loop playback)"  # in the compile notice


class _Given:
    """A controller part that outputs nothing, for the plan of the plant alone."""

    def compiled_part(self) -> CompiledPart:
        return CompiledPart(_no_input, {}, None, 0)


@dataclass
class Playback:
    """Open-loop simulations of ``arm``'s structure (torque-driven) at the log's sample period.

    Parameters
    ----------
    arm : FlexibleArm
        The structure and nominal values (a drive with Coulomb friction makes another
        structure than one without).
    period : float
        The log's sample period, s.
    hold : {"linear", "zoh"}
        The torque between samples.
    """

    arm: FlexibleArm
    period: float
    hold: str = "linear"
    runs: int = field(default=0, init=False)
    wall_time: float = field(default=0.0, init=False)

    def __post_init__(self) -> None:
        from ...engine.specialised import plan

        if self.hold not in HOLDS:
            raise InputError("--hold", f"must be one of {', '.join(HOLDS)}, got {self.hold!r}")
        if self.arm.drive.electric:  # the log's input is the motor torque: the circuit is not simulated
            d = self.arm.drive
            self.arm = self.arm.with_drive(R=None, L=None, kb=None, km=None) if d.electric else self.arm
        n = self.arm.n
        self.plan = plan(self.arm, _Given(), Cubic(np.zeros(n), np.zeros(n), 1.0), None)
        keys = ("r", "J", "B", "K") + (FRICTION if self.arm.drive.coulomb else ())
        self._offsets = {k: self.plan.layout.offset(f"plant.drive.{k}") for k in keys}

    def pf(self, drive: dict) -> np.ndarray:
        """The plan's parameters with the drive values of ``drive`` (J, B, K, Fc, ... by name)."""
        pf = self.plan.pf.copy()
        n = self.arm.n
        for key, value in drive.items():
            if key not in self._offsets:
                raise KeyError(f"the playback's drive has no {key!r}")
            pf[self._offsets[key]:self._offsets[key] + n] = value
        return pf

    def substeps(self, drives: list[dict], q: np.ndarray) -> int:
        """RK4 steps per sample interval so that omega_max dt <= OMEGA_DT for every drive."""
        worst = 0.0
        for drive in drives:
            arm = self.arm.with_drive(**{k: np.maximum(v, 0.0) if k in ("B", "Fc") else v for k, v in drive.items()})
            bound, omega = rk4_step_bound(arm, q)
            worst = max(worst, omega, 2.8 / bound if bound > 0 else 0.0)
        return max(1, math.ceil(self.period * worst / OMEGA_DT))

    def run(self, drives: list[dict], s0s: np.ndarray, starts: np.ndarray, samples: int, tau: np.ndarray,
            substeps: int, max_state: float) -> tuple[np.ndarray, np.ndarray]:
        """Rows b: drive ``drives[b]`` from plant state s0s[b] at log sample starts[b], for
        ``samples`` samples under the logged torques ``tau`` (N, n). Returns (states (B, samples,
        4n), samples each row completed before a divergence (== samples when it did not))."""
        import time

        from ...engine.run import run_playback

        t0 = time.perf_counter()
        n = self.arm.n
        pfs = np.array([self.pf(d) for d in drives])
        out, ends, _ = run_playback(self.plan, pfs, s0s, starts, self.period / substeps, substeps, samples, tau,
                                    self.hold == "linear", np.arange(4 * n), max_state)
        self.runs += len(drives)
        self.wall_time += time.perf_counter() - t0
        return out, ends[:, 0]

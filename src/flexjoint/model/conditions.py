"""Operating conditions a real arm meets, beyond the paper's perfect model: an external
disturbance torque phi (eq. 39), seeded measurement noise and motor torque saturation.

(Model mismatch and payloads are model changes: :meth:`flexjoint.model.arm.RigidArm.scaled` and
:meth:`flexjoint.model.arm.RigidArm.with_payload`; sampled control is ``control_rate`` of
:func:`flexjoint.engine.simulate.simulate_closed_loop`.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..util.errors import InputError

DISTURBANCE_KINDS = ("constant", "step", "sine")


@dataclass(frozen=True)
class Disturbance:
    """External link-side torque phi(t) of eq. (39), N m per joint.

    Parameters
    ----------
    kind : {"constant", "step", "sine"}
        ``constant``: phi = amplitude; ``step``: phi = amplitude for t >= start, else 0;
        ``sine``: phi = amplitude sin(2 pi frequency t + phase).
    amplitude : ndarray, shape (n,)
    start : float
        Step time, s.
    frequency : float
        Hz.
    phase : float
        rad.
    """

    kind: str
    amplitude: np.ndarray
    start: float = 0.0
    frequency: float = 1.0
    phase: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in DISTURBANCE_KINDS:
            raise InputError("disturbance.kind", f"unknown kind {self.kind!r}; use none, {', '.join(DISTURBANCE_KINDS)}")
        object.__setattr__(self, "amplitude", np.array(self.amplitude, dtype=float).reshape(-1))

    def compiled(self) -> tuple:
        """(law(t, p), parameter values) for the compiled loops."""
        law = {"constant": self.law_constant, "step": self.law_step, "sine": self.law_sine}[self.kind]
        return law, {"amplitude": self.amplitude, "start": np.array(self.start),
                     "frequency": np.array(self.frequency), "phase": np.array(self.phase)}

    def law_constant(self, t, p):
        return p.amplitude

    def law_step(self, t, p):
        return np.where(t >= p.start, p.amplitude, 0.0)

    def law_sine(self, t, p):
        return p.amplitude * np.sin(2.0 * math.pi * p.frequency * t + p.phase)

    def __call__(self, t: float) -> np.ndarray:
        if self.kind == "constant":
            return self.amplitude
        if self.kind == "step":
            return self.amplitude if t >= self.start else np.zeros_like(self.amplitude)
        return self.amplitude * math.sin(2.0 * math.pi * self.frequency * t + self.phase)


@dataclass(frozen=True)
class MeasurementNoise:
    """Seeded Gaussian noise on the measured q, q', theta, theta' (standard deviations in rad
    and rad/s, per joint).

    Sample k (one per integration step, or one per control period with sampled control) is a
    pure function of ``(seed, k)``: the stream is drawn in blocks of ``block`` samples, block b
    from ``numpy.random.default_rng([seed, b])``, so the same seed gives the same numbers
    whatever the order of access.
    """

    std: np.ndarray  # (4n,), ordered like the plant state
    seed: int
    block: int = 4096
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        std = np.array(self.std, dtype=float).reshape(-1)
        if not np.all(np.isfinite(std)) or np.any(std < 0):
            raise InputError("noise", f"standard deviations must be >= 0, got {std.tolist()}")
        object.__setattr__(self, "std", std)
        if int(self.seed) != self.seed or self.seed < 0:
            raise InputError("noise.seed", f"must be an integer >= 0, got {self.seed!r}")

    def sample(self, k: int) -> np.ndarray:
        """Noise vector of sample ``k`` (shape (4n,))."""
        b, i = divmod(int(k), self.block)
        table = self._cache.get(b)
        if table is None:
            self._cache.clear()
            table = np.random.default_rng([int(self.seed), b]).standard_normal((self.block, self.std.size)) * self.std
            self._cache[b] = table
        return table[i]


def saturate(u: np.ndarray, tau_max: np.ndarray | None) -> np.ndarray:
    """Clip motor torques to +/- tau_max (N m per joint); ``None`` means no limit."""
    return u if tau_max is None else np.clip(u, -tau_max, tau_max)


def saturation_law(u, p):
    """The torque the plant receives: u clipped to +/- ``p.tau_max`` (traced form of :func:`saturate`)."""
    return np.clip(u, -p.tau_max, p.tau_max)


def measurement_law(x, noise):
    """What a controller measures: the plant state plus the noise sample (traced)."""
    return x + noise

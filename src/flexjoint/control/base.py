"""The controller protocol and composition.

A controller is a configured, immutable object. Its adaptive state ``z`` is explicit: the
simulator integrates it with the plant. The call shape is ``(t, y, ref, z) -> (u, dz)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from ..model.reference import RefSample  # noqa: F401  (the controllers' reference input, defined with the trajectories)


class Measurement(NamedTuple):
    """What a controller sees: link and motor angles and rates, each shape (n,), and the motor
    currents of an inductive electric drive (None otherwise)."""

    q: np.ndarray
    dq: np.ndarray
    theta: np.ndarray
    dtheta: np.ndarray
    i: np.ndarray | None = None


@runtime_checkable
class Controller(Protocol):
    """Protocol every controller follows.

    Attributes
    ----------
    n : int
        Number of joints.
    state_size : int
        Length of the adaptive state z (0 for a static law).
    decentralized : bool
        True if the torque at joint j depends only on joint j's own measurements, reference
        and state.
    """

    n: int
    state_size: int
    decentralized: bool

    def init(self) -> np.ndarray:
        """Initial adaptive state z0, shape (state_size,)."""

    def __call__(self, t: float, y: Measurement, ref: RefSample, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Motor torque u (n,) and state derivative dz (state_size,)."""

    def unpack(self, z: np.ndarray) -> dict[str, np.ndarray]:
        """Named views of the state (time-first arrays allowed), e.g. ``{"f_hat": (..., n, 9)}``."""


@dataclass(frozen=True)
class Sum:
    """The sum of controllers, u = u_1 + u_2 + ..., with their states concatenated (eq. 16).

    ``FeedbackLinearization(...) + FlexibilityCompensator(...)`` builds one.
    """

    parts: tuple

    def __post_init__(self) -> None:
        flat = []
        for p in self.parts:
            flat.extend(p.parts if isinstance(p, Sum) else (p,))
        if len({p.n for p in flat}) != 1:
            raise ValueError("all parts of a Sum must drive the same number of joints")
        object.__setattr__(self, "parts", tuple(flat))
        object.__setattr__(self, "_cuts", np.cumsum([0] + [p.state_size for p in flat]))

    @property
    def n(self) -> int:
        return self.parts[0].n

    @property
    def state_size(self) -> int:
        return int(self._cuts[-1])

    @property
    def decentralized(self) -> bool:
        return all(p.decentralized for p in self.parts)

    @property
    def name(self) -> str:
        return " + ".join(p.name for p in self.parts)

    def init(self) -> np.ndarray:
        return np.concatenate([p.init() for p in self.parts]) if self.parts else np.zeros(0)

    @property
    def output(self) -> str:
        return output_of(self)

    def __call__(self, t, y, ref, z):
        u = np.zeros(self.n)
        dz = []
        for p, a, b in zip(self.parts, self._cuts[:-1], self._cuts[1:]):
            if getattr(p, "wraps", False):  # an output stage: it turns the sum so far into its own output
                u, dzi = p(t, y, ref, z[a:b], u)
            else:
                ui, dzi = p(t, y, ref, z[a:b])
                u = u + ui
            dz.append(dzi)
        return u, np.concatenate(dz)

    def unpack(self, z: np.ndarray) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        for p, a, b in zip(self.parts, self._cuts[:-1], self._cuts[1:]):
            out.update(p.unpack(z[..., a:b]))
        return out

    def __add__(self, other) -> "Sum":
        return Sum((self, other))


class Composable:
    """Mixin giving controllers ``a + b`` -> :class:`Sum`."""

    def __add__(self, other) -> Sum:
        return Sum((self, other))


def output_of(controller) -> str:
    """What a controller outputs: ``"torque"`` or ``"voltage"`` (its last output stage's, else its
    parts', which must agree)."""
    parts = list(controller.parts) if isinstance(controller, Sum) else [controller]
    wrapped = [i for i, p in enumerate(parts) if getattr(p, "wraps", False)]
    if wrapped:
        if wrapped != [len(parts) - 1]:
            raise ValueError("an output stage (a current loop) must be the last part, and only one")
        return parts[-1].output
    kinds = {getattr(p, "output", "torque") for p in parts}
    if len(kinds) != 1:
        raise ValueError(f"the parts output different inputs ({', '.join(sorted(kinds))}); they cannot be summed")
    return kinds.pop()

"""Reference trajectories with exact derivatives up to order 4.

Every reference is a callable ``reference(t) -> RefSample`` that gives q_ref and its first four time
derivatives (the exact linearisation of Spong (1987) needs q_ref up to the 4th derivative). It also
has ``derivatives(t, order)``, which returns them stacked as an array of shape ``(order + 1, n)``.

* :class:`Cubic`, :class:`Quintic` and :class:`Septic` are rest-to-rest polynomials from q0 to q1
  over ``duration`` seconds. They stay at q0 before t = 0 and at q1 after t = duration.
* :class:`Sinusoid` is a sine wave with its own offset, amplitude and phase for each joint.
* :class:`Fourier` is a finite Fourier series per joint with one period: the periodic
  excitation of identification experiments (:mod:`flexjoint.identify`).
* :func:`make_reference` builds any of them from a kind name and keyword parameters, with scalars
  broadcast to n joints.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np
from numpy.polynomial import polynomial as _poly

from ..util.errors import InputError

MAX_ORDER = 4
"""Highest derivative order every reference provides exactly."""


class RefSample(NamedTuple):
    """Desired link motion at one instant: q_ref and its first four derivatives, each (n,).

    The 3rd and 4th derivatives are needed only by the exact linearisation of Spong (1987); a
    reference that cannot give them leaves them ``None``.
    """

    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    d3q: np.ndarray | None = None
    d4q: np.ndarray | None = None


def _check_order(order: int) -> int:
    order = operator.index(order)
    if not 0 <= order <= MAX_ORDER:
        raise ValueError(f"order must be between 0 and {MAX_ORDER}, got {order}")
    return order


def _vector(value, field: str) -> np.ndarray:
    """``value`` as a finite 1-D float array (a scalar becomes one element)."""
    try:
        arr = np.atleast_1d(np.asarray(value, dtype=float))
    except (TypeError, ValueError):
        raise InputError(field, f"must be a number or a list of numbers, got {value!r}") from None
    if arr.ndim != 1:
        raise InputError(field, f"must be a number or a flat list of numbers, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(field, f"must be finite, got {arr.tolist()}")
    return arr


def _positive(value, field: str, unit: str) -> float:
    """``value`` as a finite float > 0."""
    try:
        if np.ndim(value) != 0:
            raise TypeError
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(field, f"must be a single number > 0 {unit}, got {value!r}") from None
    if not (np.isfinite(x) and x > 0):
        raise InputError(field, f"must be > 0 {unit}, got {value}")
    return x


def _broadcast(field_a: str, a: np.ndarray, field_b: str, *others: np.ndarray) -> tuple[np.ndarray, ...]:
    try:
        return tuple(np.array(x) for x in np.broadcast_arrays(a, *others))
    except ValueError:
        sizes = ", ".join(str(x.size) for x in (a, *others))
        raise InputError(field_b, f"has a size that does not match {field_a} (sizes {sizes}); "
                         "give 1 value or one per joint") from None


@dataclass(frozen=True)
class CompiledReference:
    """What the engine needs of a reference: ``law(t, p, order)`` (traced into the compiled
    loops) and its parameter values by name."""

    law: object
    values: dict


def _horner(coeffs, s):
    c = coeffs[-1]
    for cj in reversed(coeffs[:-1]):
        c = c * s + cj
    return c


class _Reference:
    """What every reference shares: ``__call__`` from ``derivatives``."""

    def derivatives(self, t: float, order: int = 2) -> np.ndarray:  # pragma: no cover - abstract
        """q_ref and its time derivatives up to ``order`` at time ``t``.

        Parameters
        ----------
        t : float
            Time [s].
        order : int, default 2
            Highest derivative, 0 to 4.

        Returns
        -------
        numpy.ndarray
            Shape ``(order + 1, n)``. Row k is the k-th derivative [rad/s^k].

        Raises
        ------
        ValueError
            If ``order`` is outside 0 to 4.
        """
        raise NotImplementedError

    def __call__(self, t: float) -> RefSample:
        """The reference at time ``t`` [s]: ``RefSample(q, dq, ddq, d3q, d4q)``, each shape (n,)."""
        d = self.derivatives(t, MAX_ORDER)
        return RefSample(d[0], d[1], d[2], d[3], d[4])


@dataclass(frozen=True)
class _RestToRest(_Reference):
    """A rest-to-rest move q_ref = q0 + (q1 - q0) p(s), with s = t / T and T = ``duration``.

    p is a polynomial on [0, 1] with p(0) = 0 and p(1) = 1. A subclass gives its coefficients in
    ascending powers of s in ``_COEFFS``. The k-th time derivative inside [0, T] is
    (q1 - q0) p^(k)(s) / T^k, where p^(k) comes from :func:`numpy.polynomial.polynomial.polyder`.
    Outside [0, T] the position is held (s is clamped to [0, 1]) and every derivative is zero. At
    t = 0 and t = T exactly, the polynomial's own values are used.
    """

    q0: np.ndarray
    q1: np.ndarray
    duration: float

    _COEFFS: ClassVar[tuple[float, ...]] = ()
    _TABLE: ClassVar[tuple[tuple[float, ...], ...]] = ()

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        coeffs = np.asarray(cls._COEFFS, dtype=float)
        cls._TABLE = tuple(tuple(float(c) for c in _poly.polyder(coeffs, k)) for k in range(MAX_ORDER + 1))

    def __post_init__(self) -> None:
        duration = _positive(self.duration, "reference.duration", "s")
        q0, q1 = _broadcast("reference.q0", _vector(self.q0, "reference.q0"),
                            "reference.q1", _vector(self.q1, "reference.q1"))
        object.__setattr__(self, "duration", duration)
        object.__setattr__(self, "q0", q0)
        object.__setattr__(self, "q1", q1)

    def derivatives(self, t: float, order: int = 2) -> np.ndarray:
        """q_ref and its derivatives up to ``order`` (0-4) at ``t``, shape (order + 1, n); see
        :meth:`_Reference.derivatives`."""
        order = _check_order(order)
        big_t = self.duration
        s = min(max(t, 0.0), big_t) / big_t
        inside = 0.0 <= t <= big_t
        delta = self.q1 - self.q0
        coeffs = []
        for k in range(order + 1):
            c = 0.0
            if k == 0 or inside:
                # Sum c_j s^j term by term rather than by Horner's rule, so that the cubic gives
                # exactly the floating-point numbers of its original closed-form code.
                for j, cj in enumerate(self._TABLE[k]):
                    if cj != 0.0:
                        c = c + cj * s**j
                if k:
                    c = c / big_t**k
            coeffs.append(c)
        out = np.asarray(coeffs)[:, None] * delta
        out[0] = self.q0 + out[0]
        return out

    def compiled(self) -> CompiledReference:
        return CompiledReference(self.law, {"q0": self.q0, "delta": self.q1 - self.q0,
                                            "duration": np.array(self.duration)})

    def law(self, t, p, order: int):
        """The ``order``-th derivative for the compiled loops: Horner's rule on this kind's
        polynomial (a traced form of :meth:`derivatives`, held outside [0, T])."""
        big_t = p.duration
        s = np.clip(t, 0.0, big_t) / big_t
        c = _horner(self._TABLE[order], s)
        if order == 0:
            return p.q0 + p.delta * c
        return p.delta * np.where((t >= 0.0) & (t <= big_t), c / big_t**order, 0.0)


@dataclass(frozen=True)
class Cubic(_RestToRest):
    """Rest-to-rest cubic q_ref = q0 + (q1 - q0)(3s^2 - 2s^3), s = t / T, held after T.

    With q0 = 0, q1 = pi/2 and T = 20 s this is the paper's eq. (63),
    q_ref = (3 pi / 800) t^2 - (pi / 8000) t^3 (docs/paper-notes.md's reading). Its velocity is zero at both
    ends. Its acceleration jumps at t = 0 and t = T. Its 3rd derivative is constant inside and
    jumps at the ends, and its 4th is zero.

    Parameters
    ----------
    q0, q1 : array_like
        Start and end positions [rad], each a scalar or shape (n,). They are broadcast together.
    duration : float
        T [s], > 0.

    Raises
    ------
    InputError
        ``reference.duration`` if T is not a finite number > 0. ``reference.q0`` or ``reference.q1``
        if a position is not numeric, not finite, or has a size that does not match the other.

    See Also
    --------
    Quintic, Septic : smoother rest-to-rest moves.
    paper_reference : eq. (63) for n joints.

    Notes
    -----
    This is the cubic with the smallest integral of squared acceleration among those that start
    and end at rest.
    """

    _COEFFS: ClassVar[tuple[float, ...]] = (0.0, 0.0, 3.0, -2.0)


@dataclass(frozen=True)
class Quintic(_RestToRest):
    """Rest-to-rest quintic q_ref = q0 + (q1 - q0)(10s^3 - 15s^4 + 6s^5), s = t / T, held after T.

    This is the minimum-jerk profile (Flash & Hogan, 1985). Its velocity and acceleration are zero
    at both ends, so q_ref and its first two derivatives are continuous for all t. Its 3rd
    derivative (jerk) jumps at t = 0 and t = T, and its 4th derivative is non-zero inside.

    Parameters and errors are those of :class:`Cubic`.
    """

    _COEFFS: ClassVar[tuple[float, ...]] = (0.0, 0.0, 0.0, 10.0, -15.0, 6.0)


@dataclass(frozen=True)
class Septic(_RestToRest):
    """Rest-to-rest septic q_ref = q0 + (q1 - q0)(35s^4 - 84s^5 + 70s^6 - 20s^7), s = t / T.

    It is held at q0 before t = 0 and at q1 after T. This is the minimum-snap profile. Its velocity,
    acceleration and jerk are zero at both ends, so q_ref and its first three derivatives are
    continuous for all t. Only the 4th derivative (snap) jumps, at t = 0 and t = T.

    Parameters and errors are those of :class:`Cubic`.
    """

    _COEFFS: ClassVar[tuple[float, ...]] = (0.0, 0.0, 0.0, 0.0, 35.0, -84.0, 70.0, -20.0)


@dataclass(frozen=True)
class Sinusoid(_Reference):
    """Sine wave q_ref = offset + amplitude sin(2 pi f t + phase), defined for every t.

    The k-th derivative is amplitude w^k sin(w t + phase + k pi / 2), with w = 2 pi f. Note that
    q_ref'(0) = amplitude w cos(phase) is generally not zero, so a simulation that starts at rest
    at q_ref(0) begins with a velocity error.

    Parameters
    ----------
    offset, amplitude : array_like
        Mean position [rad] and amplitude [rad], each a scalar or shape (n,).
    frequency : float
        f [Hz], > 0. Every joint uses the same f.
    phase : array_like, default 0.0
        Phase [rad], a scalar or shape (n,). ``offset``, ``amplitude`` and ``phase`` are
        broadcast together.

    Raises
    ------
    InputError
        ``reference.frequency`` if f is not a finite number > 0. ``reference.offset``,
        ``reference.amplitude`` or ``reference.phase`` if one is not numeric, not finite, or has
        a size that does not match the others.
    """

    offset: np.ndarray
    amplitude: np.ndarray
    frequency: float
    phase: np.ndarray = 0.0

    def __post_init__(self) -> None:
        frequency = _positive(self.frequency, "reference.frequency", "Hz")
        offset = _vector(self.offset, "reference.offset")
        amplitude = _vector(self.amplitude, "reference.amplitude")
        phase = _vector(self.phase, "reference.phase")
        offset, amplitude = _broadcast("reference.offset", offset, "reference.amplitude", amplitude)
        offset, amplitude, phase = _broadcast("reference.offset", offset, "reference.phase", amplitude, phase)
        object.__setattr__(self, "frequency", frequency)
        object.__setattr__(self, "offset", offset)
        object.__setattr__(self, "amplitude", amplitude)
        object.__setattr__(self, "phase", phase)

    def derivatives(self, t: float, order: int = 2) -> np.ndarray:
        """q_ref and its derivatives up to ``order`` (0-4) at ``t``, shape (order + 1, n); see
        :meth:`_Reference.derivatives`."""
        order = _check_order(order)
        w = 2.0 * np.pi * self.frequency
        arg = w * t + self.phase
        sin, cos = np.sin(arg), np.cos(arg)
        cycle = (sin, cos, -sin, -cos)  # d^k/dx^k sin x for k = 0, 1, 2, 3 (mod 4)
        out = np.empty((order + 1, self.offset.size))
        for k in range(order + 1):
            out[k] = self.amplitude * w**k * cycle[k % 4]
        out[0] += self.offset
        return out

    def compiled(self) -> CompiledReference:
        return CompiledReference(self.law, {"offset": self.offset, "amplitude": self.amplitude, "phase": self.phase,
                                            "omega": np.array(2.0 * np.pi * self.frequency)})

    def law(self, t, p, order: int):
        """The ``order``-th derivative for the compiled loops (a traced form of :meth:`derivatives`)."""
        arg = p.omega * t + p.phase
        wave = np.sin(arg) if order % 2 == 0 else np.cos(arg)
        out = p.amplitude * p.omega**order * (wave if order % 4 < 2 else -wave)
        return out + p.offset if order == 0 else out


def _table(value, field: str) -> np.ndarray:
    """``value`` as a finite 2-D float array of rows of harmonics (a scalar or one flat row is
    one row, used for every joint)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(field, f"must be a number, a list of numbers or a list of rows, got {value!r}") from None
    if arr.ndim > 2:
        raise InputError(field, f"must be one row of harmonics per joint, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(field, f"must be finite, got {arr.tolist()}")
    return arr.reshape((1, -1)) if arr.ndim < 2 else arr


@dataclass(frozen=True)
class Fourier(_Reference):
    """Finite Fourier series q_ref = offset + sum_k [a_k sin(k w t) + b_k cos(k w t)], k = 1..H.

    w = 2 pi / period, so q_ref repeats every ``period`` seconds. The m-th derivative is
    sum_k (k w)^m [a_k sin(k w t + m pi / 2) + b_k cos(k w t + m pi / 2)], exact to the 4th.
    This is the periodic excitation of identification experiments (Swevers et al., IEEE Trans.
    Robotics and Automation 13(5), 1997): periodic data can be averaged over periods, and its
    spectrum is known. ``flexjoint excite`` chooses the coefficients (:mod:`flexjoint.identify`).

    Parameters
    ----------
    offset : array_like
        Mean position [rad], a scalar or shape (n,).
    sin, cos : array_like
        a_k and b_k [rad]: one row of H harmonics per joint, shape (n, H); a single row (or a
        scalar) is used for every joint. They are broadcast together (a scalar 0 for the one
        not given).
    period : float
        [s], > 0: the fundamental frequency is 1 / period.

    Raises
    ------
    InputError
        ``reference.period`` if the period is not a finite number > 0; ``reference.offset``,
        ``reference.sin`` or ``reference.cos`` if one is not numeric, not finite, or has a
        shape that does not match the others.
    """

    offset: np.ndarray
    sin: np.ndarray
    cos: np.ndarray
    period: float

    def __post_init__(self) -> None:
        period = _positive(self.period, "reference.period", "s")
        offset = _vector(self.offset, "reference.offset")
        sin, cos = _table(self.sin, "reference.sin"), _table(self.cos, "reference.cos")
        scalar = [np.ndim(x) == 0 for x in (self.sin, self.cos)]
        try:
            if not any(scalar) and sin.shape[1] != cos.shape[1]:
                raise ValueError  # a row of one harmonic is one harmonic, not one for all
            sin, cos = (np.array(x) for x in np.broadcast_arrays(sin, cos))
        except ValueError:
            raise InputError("reference.cos", f"has shape {cos.shape}, which does not match reference.sin's "
                                              f"{sin.shape}; give one row of the same harmonics per joint") from None
        try:
            sin, cos, offset2 = (np.array(x) for x in np.broadcast_arrays(sin, cos, offset[:, None]))
        except ValueError:
            raise InputError("reference.offset", f"has {offset.size} values for {sin.shape[0]} rows of harmonics; "
                                                 "give 1 value or one per joint") from None
        object.__setattr__(self, "period", period)
        object.__setattr__(self, "offset", offset2[:, 0].copy())
        object.__setattr__(self, "sin", sin)
        object.__setattr__(self, "cos", cos)

    @property
    def harmonics(self) -> int:
        """H, the number of harmonics."""
        return self.sin.shape[1]

    def derivatives(self, t: float, order: int = 2) -> np.ndarray:
        """q_ref and its derivatives up to ``order`` (0-4) at ``t``, shape (order + 1, n); see
        :meth:`_Reference.derivatives`. Evaluated as the real part of sum_k c_k (i k w)^m
        e^(i k w t), with c_k = b_k - i a_k."""
        order = _check_order(order)
        w = 2.0 * np.pi / self.period
        k = np.arange(1, self.harmonics + 1)
        wave = (self.cos - 1j * self.sin) * np.exp(1j * k * w * t)
        out = np.empty((order + 1, self.offset.size))
        for m in range(order + 1):
            out[m] = np.real(wave * (1j * k * w) ** m).sum(axis=1)
        out[0] += self.offset
        return out

    def compiled(self) -> CompiledReference:
        return CompiledReference(self.law, {"offset": self.offset, "sin": self.sin, "cos": self.cos,
                                            "omega": np.array(2.0 * np.pi / self.period)})

    def law(self, t, p, order: int):
        """The ``order``-th derivative for the compiled loops (a traced form of
        :meth:`derivatives`, harmonic by harmonic)."""
        x = p.omega * t
        out = 0.0
        for k in range(1, p.sin.shape[-1] + 1):
            s, c = np.sin(k * x), np.cos(k * x)
            a, b = p.sin[..., k - 1], p.cos[..., k - 1]
            wave = a * s + b * c if order % 2 == 0 else a * c - b * s
            scale = (k * p.omega) ** order
            out = out + (scale if order % 4 < 2 else -scale) * wave
        return out + p.offset if order == 0 else out


def paper_reference(n: int = 3) -> Cubic:
    """Eq. (63): every joint moves from 0 to pi/2 rad over 20 s (a :class:`Cubic`)."""
    return Cubic(np.zeros(n), np.full(n, np.pi / 2), 20.0)


_KINDS: dict[str, tuple[type, tuple[str, ...], tuple[str, ...], dict[str, object]]] = {
    # kind: (class, per-joint parameters, scalar parameters, defaults)
    "cubic": (Cubic, ("q0", "q1"), ("duration",), {}),
    "quintic": (Quintic, ("q0", "q1"), ("duration",), {}),
    "septic": (Septic, ("q0", "q1"), ("duration",), {}),
    "sine": (Sinusoid, ("offset", "amplitude", "phase"), ("frequency",), {"phase": 0.0}),
    "fourier": (Fourier, ("offset",), ("period", "sin", "cos"), {"offset": 0.0, "sin": 0.0, "cos": 0.0}),
}
#: Parameters given as one row of values per joint (rows of harmonics).
_TABLES = {"sin", "cos"}


def _per_joint(value, n: int, name: str) -> np.ndarray:
    field = f"reference.{name}"
    arr = _vector(value, field)
    if arr.size not in (1, n):
        raise InputError(field, f"needs 1 or {n} values (one per joint), got {arr.size}")
    return np.full(n, arr[0]) if arr.size == 1 else arr


def make_reference(kind: str, n: int, **params) -> Cubic | Quintic | Septic | Sinusoid | Fourier:
    """Build a reference of a named ``kind`` for ``n`` joints.

    Parameters
    ----------
    kind : {"cubic", "quintic", "septic", "sine", "fourier"}
        :class:`Cubic`, :class:`Quintic`, :class:`Septic`, :class:`Sinusoid` or :class:`Fourier`.
    n : int
        Number of joints, >= 1.
    **params
        For "cubic", "quintic" and "septic": ``q0``, ``q1`` [rad] and ``duration`` [s], all
        required. For "sine": ``offset``, ``amplitude`` [rad] and ``frequency`` [Hz], which are
        required, and ``phase`` [rad], default 0. Each position-like parameter (q0, q1, offset,
        amplitude, phase) is a scalar, which is broadcast to all n joints, or n values.
        ``duration`` and ``frequency`` are single numbers. For "fourier": ``period`` [s],
        required, ``offset`` [rad], default 0, and ``sin``, ``cos`` [rad], one row of H
        harmonics per joint (or one row for all), default 0 (at least one of them non-zero).

    Returns
    -------
    Cubic or Quintic or Septic or Sinusoid or Fourier
        Its ``__call__(t)`` gives ``RefSample(q, dq, ddq, d3q, d4q)``, each of shape (n,).

    Raises
    ------
    InputError
        ``reference.kind`` for an unknown kind; the message lists the valid kinds.
        ``reference.n`` if n is not a positive integer. ``reference.<name>`` for a parameter that
        the kind does not take, for a missing required parameter, for a per-joint value whose size
        is neither 1 nor n, or for a value that is out of range.

    Examples
    --------
    >>> ref = make_reference("quintic", 3, q0=0.0, q1=[0.5, 1.0, 1.5], duration=4.0)
    >>> ref(4.0).q.tolist()
    [0.5, 1.0, 1.5]
    """
    if not isinstance(kind, str) or kind not in _KINDS:
        raise InputError("reference.kind", f"must be one of {', '.join(map(repr, _KINDS))}; got {kind!r}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise InputError("reference.n", f"must be a positive integer (number of joints), got {n!r}")
    cls, per_joint, scalar, defaults = _KINDS[kind]
    allowed = per_joint + scalar
    for name in params:
        if name not in allowed:
            raise InputError(f"reference.{name}",
                             f"is not a parameter of a {kind!r} reference, which takes {', '.join(allowed)}")
    values = {**defaults, **params}
    for name in allowed:
        if name not in values:
            raise InputError(f"reference.{name}", f"is required for a {kind!r} reference")
    kwargs = {name: _per_joint(values[name], int(n), name) for name in per_joint}
    kwargs.update({name: values[name] for name in scalar})
    for name in _TABLES.intersection(scalar):
        if np.ndim(values[name]) == 0:
            continue  # a number: every coefficient of the other table's harmonics
        rows = _table(values[name], f"reference.{name}")
        if rows.shape[0] not in (1, n):
            raise InputError(f"reference.{name}", f"needs 1 row or {n} rows of harmonics (one per joint), "
                                                  f"got {rows.shape[0]}")
        kwargs[name] = np.broadcast_to(rows, (int(n), rows.shape[1])).copy()
    if kind == "fourier" and not (np.any(kwargs["sin"]) or np.any(kwargs["cos"])):
        raise InputError("reference.sin", "a Fourier reference needs harmonics: give reference.sin and/or "
                                          "reference.cos, one row of H coefficients (rad) per joint")
    return cls(**kwargs)

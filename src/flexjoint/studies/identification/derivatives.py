"""Derivatives of measured positions, and the parallel filter of the regression.

Positions are differentiated by Savitzky-Golay filters (:func:`scipy.signal.savgol_filter`):
the k-th derivative of a least-squares polynomial of degree ``POLYORDER`` fitted over a window
centred on each sample. The window is symmetric, so the filters are zero-phase: they delay
nothing. Its length comes from the sample rate: ``SPAN`` seconds (an odd number of samples, at
least ``POLYORDER + 3``).

Every measured signal is first low-passed by a zero-phase Butterworth filter
(:func:`scipy.signal.sosfiltfilt`) whose cutoff is half the Savitzky-Golay filter's -3 dB
frequency, so the derivative filters see only the band where they are exact and the
derivatives of one signal agree with each other. The regression's columns and its left-hand
side are then low-passed again together by the same filter ("parallel filtering", Gautier &
Khalil: one linear filter applied to every term of a linear equation keeps the equation; it
removes what the nonlinear link equation makes above the band) and decimated, 2.5 rows per
cutoff period, so the residuals are close to white.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...util.errors import InputError

#: Degree of the Savitzky-Golay polynomial (2nd derivatives need >= 2; 4 keeps the pass band flat).
POLYORDER = 4
#: Default window span, s.
SPAN = 0.04
#: Order of the parallel Butterworth low-pass (applied forward and backward: twice this).
LOWPASS_ORDER = 4


@dataclass(frozen=True)
class Smoothing:
    """The derivative and regression filters of a log sampled at ``rate`` Hz.

    Attributes
    ----------
    rate : float
        Samples per second, Hz.
    window : int
        Savitzky-Golay window, samples (odd).
    polyorder : int
        Savitzky-Golay polynomial degree.
    cutoff : float
        Parallel low-pass cutoff, Hz.
    decimation : int
        Regression rows are every ``decimation``-th sample.
    """

    rate: float
    window: int
    polyorder: int
    cutoff: float
    decimation: int

    @classmethod
    def for_rate(cls, rate: float, span: float = SPAN, cutoff: float | None = None) -> "Smoothing":
        """The filters for ``rate`` Hz: a window of ``span`` s and, unless given, the cutoff
        from the window (half the Savitzky-Golay -3 dB frequency, Schafer 2011:
        f_3dB ~ (p + 1) rate / (3.2 m - 4.6) / 2 for half-width m)."""
        if not (np.isfinite(span) and span > 0):
            raise InputError("--window", f"must be a span > 0 in s, got {span}")
        window = max(int(round(rate * span)) // 2 * 2 + 1, POLYORDER + 3 + (POLYORDER + 3 + 1) % 2)
        half = (window - 1) / 2
        f3db = (POLYORDER + 1) * rate / max(3.2 * half - 4.6, POLYORDER + 1) / 2
        if cutoff is None:
            cutoff = 0.5 * min(f3db, 0.4 * rate)
        if not (np.isfinite(cutoff) and 0 < cutoff < 0.5 * rate):
            raise InputError("--cutoff", f"must be between 0 and half the sample rate ({0.5 * rate:g} Hz), got {cutoff}")
        decimation = max(1, int(rate / (5.0 * cutoff)))
        return cls(float(rate), window, POLYORDER, float(cutoff), decimation)

    @property
    def margin(self) -> int:
        """Samples at each end of a record where the filters see past its edge (dropped)."""
        return self.window // 2 + int(np.ceil(3.0 * self.rate / self.cutoff))

    def describe(self) -> str:
        return (f"Savitzky-Golay, degree {self.polyorder}, window {self.window} samples "
                f"({self.window / self.rate * 1e3:.3g} ms at {self.rate:.6g} Hz); parallel Butterworth low-pass "
                f"{self.cutoff:.3g} Hz (order {LOWPASS_ORDER}, zero-phase), rows every {self.decimation} samples")


def check_length(samples: int, smoothing: Smoothing, what: str = "DATA") -> None:
    """Refuse a record too short for the filters (one window and the margins, with rows left)."""
    need = 2 * smoothing.margin + 10 * smoothing.decimation
    if samples < need:
        raise InputError(what, f"{samples} samples are too few for the derivative window and filters "
                               f"({smoothing.window}-sample window, {need} samples needed at {smoothing.rate:.6g} Hz: "
                               f"{need / smoothing.rate:.3g} s); give a longer log")


def savgol(x: np.ndarray, smoothing: Smoothing, deriv: int) -> np.ndarray:
    """The ``deriv``-th time derivative of the columns of ``x`` (N, ...) by Savitzky-Golay."""
    from scipy.signal import savgol_filter

    if deriv > smoothing.polyorder:
        raise ValueError(f"derivative {deriv} above the polynomial degree {smoothing.polyorder}")
    return savgol_filter(x, smoothing.window, smoothing.polyorder, deriv=deriv, delta=1.0 / smoothing.rate, axis=0,
                         mode="interp")


def position_derivatives(x: np.ndarray, dx: np.ndarray | None, smoothing: Smoothing,
                         orders: int = 2) -> list[np.ndarray]:
    """Smoothed position and its derivatives up to ``orders``: from the positions ``x``, or,
    where velocities ``dx`` were measured, the velocity and its derivatives from them."""
    out = [savgol(x, smoothing, 0)]
    if dx is None:
        out += [savgol(x, smoothing, k) for k in range(1, orders + 1)]
    else:
        out += [savgol(dx, smoothing, k - 1) for k in range(1, orders + 1)]
    return out


def lowpass(columns: np.ndarray, smoothing: Smoothing) -> np.ndarray:
    """The parallel filter: every column of ``columns`` (N, ...) low-passed, zero-phase."""
    from scipy.signal import butter, sosfiltfilt

    sos = butter(LOWPASS_ORDER, smoothing.cutoff, fs=smoothing.rate, output="sos")
    return sosfiltfilt(sos, columns, axis=0)


def rows(start: int, stop: int, smoothing: Smoothing) -> np.ndarray:
    """Indices of the regression rows of samples [start, stop): decimated, the margins dropped."""
    return np.arange(start + smoothing.margin, stop - smoothing.margin, smoothing.decimation)


@dataclass(frozen=True)
class Signals:
    """A log's smoothed signals: motor angle and its derivatives ``theta[k]`` (k = 0 ..), link
    angle and its derivatives ``q[k]`` (None without a link encoder), motor torque and its
    derivatives ``tau[k]``; each (N, n)."""

    smoothing: Smoothing
    theta: list
    q: list | None
    tau: list


def smooth(log, smoothing: Smoothing, motor_orders: int = 2, torque_orders: int = 0) -> Signals:
    """The :class:`Signals` of ``log`` (:class:`~flexjoint.studies.identification.data.Log`): every
    measured signal low-passed first (the parallel filter), then differentiated. So the
    Savitzky-Golay filters only see the band where their derivatives are exact, and the
    derivatives of a signal agree with each other (a spring mode above the band, which the
    k-th derivative filter would pass differently from the (k-1)-th, is gone first)."""

    def band(x):
        return None if x is None else lowpass(x, smoothing)

    theta = position_derivatives(band(log.theta), band(log.dtheta), smoothing, motor_orders)
    q = None if log.q is None else position_derivatives(band(log.q), band(log.dq), smoothing, 2)
    low = band(log.tau)
    tau = [savgol(low, smoothing, k) for k in range(torque_orders + 1)]
    return Signals(smoothing, theta, q, tau)

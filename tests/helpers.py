"""Assertions shared by the test modules."""

import numpy as np


def assert_close(actual, expected, rtol, what=""):
    """Norm-relative agreement: |a - b| <= rtol * max(1, |b|) (Frobenius / 2-norm)."""
    actual = np.asarray(actual, dtype=float)
    expected = np.asarray(expected, dtype=float)
    assert actual.shape == expected.shape, f"{what}: shape {actual.shape} != {expected.shape}"
    err = np.linalg.norm(actual - expected)
    scale = max(1.0, np.linalg.norm(expected))
    assert err <= rtol * scale, f"{what}: |a - b| = {err:.3e} > {rtol:g} * {scale:.3e}"


def divergence_time(status: str) -> float:
    """The t of a ``"diverged at t=... s (...)"`` status."""
    assert status.startswith("diverged at t="), status
    return float(status[len("diverged at t="):].split(" s", 1)[0])


def assert_same_runaway(fast, ref, window: tuple[float, float], agree_until: float, rtol: float = 1e-9):
    """Two implementations of a loop that runs away from rounding.

    A runaway amplifies rounding (the literal Simulation 2 law by about e^(600 t), faster near
    its end), so the step at which it crosses ``max_state`` depends on the CPU's BLAS kernels and
    is no property of the code. What is one: both runs diverge inside ``window``, and their states
    agree to ``rtol`` (relative to the largest state) up to ``agree_until``."""
    for result in (fast, ref):
        t_div = divergence_time(result.status)
        assert window[0] <= t_div <= window[1], (result.status, window)
    m = int(np.searchsorted(ref.t, agree_until, side="right"))
    np.testing.assert_allclose(fast.t[:m], ref.t[:m], rtol=1e-12, atol=1e-12)
    scale = np.abs(ref.x[:m]).max()
    err = np.abs(fast.x[:m] - ref.x[:m]).max()
    assert err <= rtol * scale, f"states part by {err:.3e} > {rtol:g} * {scale:.3e} before t = {agree_until} s"

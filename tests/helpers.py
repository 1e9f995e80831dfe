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

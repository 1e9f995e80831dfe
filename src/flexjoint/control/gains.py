"""Validation of per-joint gains shared by the model-based controllers."""

from __future__ import annotations

import numpy as np

from ..util.errors import InputError


def per_joint_gain(value, n: int, field: str, allow_zero: bool = False) -> np.ndarray:
    """A gain broadcast to ``(n,)``; every entry finite and > 0 (or >= 0 with ``allow_zero``)."""
    v = np.array(value, dtype=float).reshape(-1)
    if v.size == 1:
        v = np.full(n, v[0])
    if v.shape != (n,):
        raise InputError(field, f"needs 1 or {n} values, got {v.size}")
    low_ok = v >= 0 if allow_zero else v > 0
    if not np.all(np.isfinite(v)) or not np.all(low_ok):
        raise InputError(field, f"must be {'>= 0' if allow_zero else '> 0'} and finite, got {v.tolist()}")
    return v

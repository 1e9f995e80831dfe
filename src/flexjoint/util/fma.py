"""The fused multiply-add ``fma(a, b, c)``: a * b + c rounded once (IEEE 754 fusedMultiplyAdd).

One operation where the processor has it, for the dynamics kernels (:mod:`flexjoint.model.kernels`)
and the generated code (:func:`flexjoint.engine.specialised.trace.add`): it halves the instructions of
the dot products that make up most of a right-hand side. Being correctly rounded, it gives the
same bits in Python, in numba (LLVM's ``llvm.fma``) and in C (``fma`` of <math.h>).

:data:`FUSED` says whether flexjoint uses it. It is on where the processor multiplies and adds in
one instruction (LLVM's host features: x86-64 since 2013, every 64-bit ARM), because elsewhere
``fma`` is a slow library call; ``FLEXJOINT_FMA=0`` turns it off (``=1`` on). Off, :func:`fma` is
the plain ``a * b + c`` in every form, with two roundings, as before.
"""

from __future__ import annotations

import math
import os
from fractions import Fraction

from numba import types
from numba.core.extending import intrinsic, overload

__all__ = ["FUSED", "fma", "exact_fma", "llvm_fma"]


def _host_has_fma() -> bool:
    try:
        import llvmlite.binding as llvm

        return bool(llvm.get_host_cpu_features().get("fma", False)) or _arm64()
    except Exception:  # an llvmlite that cannot tell: the safe, unfused code
        return False


def _arm64() -> bool:
    import platform

    return platform.machine().lower() in ("aarch64", "arm64")


def _flag() -> bool:
    value = os.environ.get("FLEXJOINT_FMA", "").strip()
    if value in ("0", "1"):
        return value == "1"
    return _host_has_fma()


#: Whether multiply-adds are fused in this process (fixed at import).
FUSED: bool = _flag()


def exact_fma(a: float, b: float, c: float) -> float:
    """a * b + c rounded once, in Python (``math.fma`` from Python 3.13, else exactly in rationals)."""
    if hasattr(math, "fma"):
        return math.fma(a, b, c)
    a, b, c = float(a), float(b), float(c)
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
        return a * b + c
    exact = Fraction(a) * Fraction(b) + Fraction(c)
    if exact == 0:
        return a * b + c  # the sign of an exact zero is the rounded sum's
    try:
        return float(exact)  # int / int is correctly rounded in CPython
    except OverflowError:
        return math.inf if exact > 0 else -math.inf


def fma(a, b, c):
    """``a * b + c``: rounded once where :data:`FUSED`, else twice (Python's own arithmetic)."""
    return exact_fma(a, b, c) if FUSED else a * b + c


@intrinsic
def llvm_fma(typingctx, a, b, c):
    """fma in numba code alone: LLVM's ``llvm.fma``, typed and inlined without the overload of
    :func:`fma` (a generated module has a thousand calls, which typing then makes 25 % slower)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        return builder.fma(*args)

    return sig, codegen


@overload(fma)
def _fma_jit(a, b, c):
    if FUSED:
        return lambda a, b, c: llvm_fma(a, b, c)
    return lambda a, b, c: a * b + c

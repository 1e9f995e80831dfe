"""The fused multiply-add (flexjoint.util.fma) and where the tracer uses it (trace.add, trace.sub)."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from numba import njit

from flexjoint.engine.specialised.trace import Sym, Tracer, tracing, unit
from flexjoint.util import fma as fma_module
from flexjoint.util.fma import FUSED, exact_fma, fma


def _rounded_once(a, b, c):
    return float(Fraction(a) * Fraction(b) + Fraction(c))


def test_exact_fma_rounds_once():
    rng = np.random.default_rng(7)
    a, b, c = rng.standard_normal((3, 3000)) * np.exp(rng.uniform(-20, 20, (3, 3000)))
    for x, y, z in zip(a, b, c):
        assert exact_fma(x, y, z) == _rounded_once(x, y, z)
    # where rounding twice loses everything: 0.1 * 10 is 1 after rounding, not before
    assert exact_fma(0.1, 10.0, -1.0) == 2.0 ** -54 and 0.1 * 10.0 - 1.0 == 0.0
    assert exact_fma(1e308, 10.0, -1e308) == math.inf
    assert math.isnan(exact_fma(math.inf, 0.0, 1.0)) and exact_fma(2.0, 3.0, math.inf) == math.inf


@njit
def _jit_fma(a, b, c, out):
    for i in range(a.size):
        out[i] = fma(a[i], b[i], c[i])


def test_numba_fma_gives_the_python_bits():
    """Compiled (LLVM's llvm.fma where FUSED, else the two operations) and in Python alike."""
    rng = np.random.default_rng(8)
    a, b, c = rng.standard_normal((3, 2000))
    c = -a * b * (1 + 1e-9 * rng.standard_normal(2000))  # near-cancellation, where the roundings show
    out = np.empty_like(a)
    _jit_fma(a, b, c, out)
    expected = np.array([fma(x, y, z) for x, y, z in zip(a, b, c)])
    np.testing.assert_array_equal(out, expected)
    if FUSED:
        assert (out != a * b + c).mean() > 0.1
        np.testing.assert_array_equal(expected, [_rounded_once(x, y, z) for x, y, z in zip(a, b, c)])
    else:
        np.testing.assert_array_equal(out, a * b + c)


def test_the_flag_follows_the_environment(monkeypatch):
    monkeypatch.setenv("FLEXJOINT_FMA", "0")
    assert fma_module._flag() is False
    monkeypatch.setenv("FLEXJOINT_FMA", "1")
    assert fma_module._flag() is True
    monkeypatch.delenv("FLEXJOINT_FMA")
    assert fma_module._flag() is fma_module._host_has_fma()


def _trace(fn, fused: bool):
    tr = Tracer(100, fused)
    with tracing(tr):
        tr.section("ctrl")
        out = fn(Sym("a"), Sym("b"), Sym("c"), Sym("d"))
    return tr.sections["ctrl"], out


def test_a_sum_fuses_the_product_its_component_formed():
    lines, out = _trace(lambda a, b, c, d: a * b + c, True)
    assert lines[-1] == f"{out.name} = fma(a, b, c)"
    lines, out = _trace(lambda a, b, c, d: c - a * b, True)
    assert lines[-1] == f"{out.name} = fma((-a), b, c)"
    lines, out = _trace(lambda a, b, c, d: a * b - c, True)
    assert lines[-1] == f"{out.name} = fma(a, b, (-c))"
    lines, out = _trace(lambda a, b, c, d: a * b + c, False)
    assert lines[-1] == f"{out.name} = (v1 + c)" and lines[0] == "v1 = (a * b)"
    # a dot product: one product, then fused steps
    lines, out = _trace(lambda a, b, c, d: a * b + c * d + a * d, True)
    assert [ln.split(" = ")[1].split("(")[0] for ln in lines] == ["", "", "fma", "", "fma"]


def test_a_product_from_another_component_or_a_kernel_is_not_fused():
    def across(a, b, c, d):
        with unit():
            p = a * b  # the reference's, say
        return p + c  # the law's sum: as an exported law reading the reference as an input

    lines, out = _trace(across, True)
    assert lines[-1] == f"{out.name} = (v1 + c)"

    tr = Tracer(100, True)
    with tracing(tr):
        tr.section("ctrl")
        with tr.frozen_while():
            inside = Sym("a") * Sym("b") + Sym("c")
        outside = Sym("a") * Sym("b") + Sym("d")
    lines = tr.sections["ctrl"]
    assert f"{inside.name} = (v1 + c)" in lines  # the kernel as written
    assert lines[-1] == f"{outside.name} = fma(a, b, d)"  # the law's own product: not the kernel's
    assert lines.count("v1 = (a * b)") == 1 and sum("(a * b)" in ln for ln in lines) == 2


@pytest.mark.parametrize("fused", [True, False])
def test_traced_fma_folds_literals_as_the_two_operations_would(fused):
    from flexjoint.engine.specialised.trace import fma as traced_fma

    tr = Tracer(100, fused)
    with tracing(tr):
        tr.section("ctrl")
        a, c = Sym("a"), Sym("c")
        assert traced_fma(0.0, a, c) is c
        assert traced_fma(a, 1.0, 0.0) is a
        assert traced_fma(2.0, 3.0, 4.0) == 10.0
        out = traced_fma(a, 2.0, c)
    assert tr.sections["ctrl"][-1].endswith("fma(a, 2.0, c)" if fused else "(v1 + c)")
    assert isinstance(out, Sym)


_UNFUSED_RUN = """
import sys, numpy as np
from flexjoint import load_scenario, simulate
from flexjoint.util.fma import FUSED
out = {"fused": np.array(FUSED)}
for name, t in (("paper-sim1", 0.3), ("panda-elastic", 0.02)):
    r = simulate(load_scenario(name, {"simulation.t_final": t}), warn=False)
    out[name] = r.x
    out[name + " code"] = np.array(r.meta["code"])
np.savez(sys.argv[1], **out)
"""


@pytest.mark.slow
def test_without_fma_the_compiled_code_is_the_plain_one_and_agrees_to_rounding(tmp_path):
    """FLEXJOINT_FMA=0 (a processor without the instruction takes this path): no fma in the
    generated C, and the runs equal the fused ones to rounding (closed-form and general code)."""
    import os
    import subprocess
    import sys

    from flexjoint import load_scenario, simulate

    env = {**os.environ, "FLEXJOINT_FMA": "0", "FLEXJOINT_CACHE_DIR": str(tmp_path / "cache"),
           "FLEXJOINT_BACKEND": "c"}
    subprocess.run([sys.executable, "-c", _UNFUSED_RUN, str(tmp_path / "plain.npz")], env=env, check=True,
                   capture_output=True, timeout=600)
    plain = np.load(tmp_path / "plain.npz")
    assert not plain["fused"]
    sources = list((tmp_path / "cache").rglob("*.c"))
    assert sources and not any("fma(" in p.read_text() for p in sources)
    for name, t in (("paper-sim1", 0.3), ("panda-elastic", 0.02)):
        run = simulate(load_scenario(name, {"simulation.t_final": t}), warn=False)
        assert str(plain[name + " code"]) == run.meta["code"]
        scale = np.abs(run.x).max(axis=0) + 1e-12
        # measured 4e-14 (paper-sim1) and 1e-10 (Panda); a fast move amplifies roundings more
        # (paper-sim1 with its move shortened to 0.3 s: 6 % of a state's peak after 0.3 s)
        assert (np.abs(plain[name] - run.x) / scale).max() <= 1e-8, name
        if FUSED:
            assert not np.array_equal(plain[name], run.x)  # the fused code is another rounding

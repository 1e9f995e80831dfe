"""The C backend of the generated code (flexjoint.engine.specialised.csource / cmodule) against the
numba backend, and the cache around it: named by what the code is made of, built once across
processes started together, honest notices, and numba where there is no C compiler.

The numba forms are the fallback; the C engine (specialised/ctemplates.py) is the same
operations in the same order, so for closed-form code both give the same bits.
"""

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from flexjoint import load_scenario
from flexjoint import simulate
from flexjoint.engine import specialised
from flexjoint.scenario.batch import run_batch
from flexjoint.util.errors import InputError
from flexjoint.engine.specialised import cmodule

ROOT = Path(__file__).resolve().parents[1]


def _short(name="paper-sim1", t_final=0.3, **over):
    return load_scenario(name, {"simulation.t_final": t_final, **over})


def _rows_without_time(rows):
    return [{k: v for k, v in r.items() if k != "wall_time"} for r in rows]


@pytest.fixture
def fresh_backend(monkeypatch):
    """Forget the compiler found and the code loaded, so the environment set by a test decides."""
    monkeypatch.setattr(specialised, "_loaded", {})
    monkeypatch.setattr(specialised, "_failed", set())
    cmodule.compiler.cache_clear()
    yield
    cmodule.compiler.cache_clear()


@pytest.mark.slow
def test_c_and_numba_give_the_same_bits(monkeypatch):
    """Closed-form code, a single run and batch rows (SIMD lanes, a padded group): C and numba
    agree to the bit, so the fallback is not another answer (general code: the next test)."""
    scenarios = [_short(**{"drive.K": k}) for k in (1.3e4, 1.5e4, 1.7e4)]
    out = {}
    for back in ("c", "numba"):
        monkeypatch.setenv("FLEXJOINT_BACKEND", back)
        alone = simulate(scenarios[0])
        assert alone.meta["code"] == "specialised"
        out[back] = alone.x, _rows_without_time(run_batch(scenarios, chunk=8))
    np.testing.assert_array_equal(out["c"][0], out["numba"][0])
    assert out["c"][1] == out["numba"][1]


def test_general_c_code_matches_numba_and_runs_batches_in_lanes(monkeypatch):
    """General code: in C the kernel traced with the arm's exact zeros and ones folded (the same
    roundings as the numba kernel's loops: the same bits), every batch in SIMD lanes, each row
    equal to its run alone."""
    monkeypatch.setenv("FLEXJOINT_SPECIALISE", "never")
    sc = _short("paper-sim1-nocomp", 0.2)
    monkeypatch.setenv("FLEXJOINT_BACKEND", "numba")
    ref = simulate(sc)
    monkeypatch.setenv("FLEXJOINT_BACKEND", "c")
    fast = simulate(sc)
    assert fast.meta["code"] == ref.meta["code"] == "general"
    np.testing.assert_array_equal(fast.x, ref.x)
    np.testing.assert_array_equal(fast.tau, ref.tau)
    from flexjoint.engine import run as engine

    jobs = [_short("paper-sim1-nocomp", 0.05, **{"drive.K": k}) for k in (1.4e4, 1.5e4, 1.6e4)]
    from flexjoint.scenario.api import prepare

    prepared = [prepare(j) for j in jobs]
    plans = [specialised.plan(arm, c, r, None) for _, arm, c, r, _ in prepared]
    s0s = np.array([np.concatenate((kw["x0"], c.init())) for _, _, c, _, kw in prepared])
    pfs = np.array([p.pf for p in plans])
    accs, ends, codes = engine.run_batch(plans, pfs, s0s, 2.5e-4, 200, 4, 0, 1e6)
    assert codes == ["general-lanes"] * 3
    for b, p in enumerate(plans):
        alone = engine.run_single(p, s0s[b], 2.5e-4, 200, 4, 0, 1e6, None, None)
        assert int(ends[b, 1]) == alone[5] == 200
    one, _, _ = engine.run_batch(plans[1:2], pfs[1:2], s0s[1:2], 2.5e-4, 200, 4, 0, 1e6)
    np.testing.assert_array_equal(one[0], accs[1])  # a row does not depend on the batch it is in


@pytest.mark.parametrize("specialise", ["auto", "never"])
@pytest.mark.parametrize("hold", ["linear", "zoh"])
def test_c_playback_gives_numbas_bits(monkeypatch, hold, specialise):
    """The open-loop playback of identification (the plant alone under a logged input): C and
    numba, closed-form and general code, agree to the bit, rows run on several threads, and a
    row that runs away stops with its status."""
    from flexjoint.model.arm import Drive, FlexibleArm
    from flexjoint.studies.identification.playback import Playback

    monkeypatch.setenv("FLEXJOINT_SPECIALISE", specialise)
    rigid = load_scenario("paper-sim1")._built[0].rigid
    arm = FlexibleArm(rigid, Drive(r=0.04, n=3, J=2e-4, B=1e-3, K=1.5e4))
    rng = np.random.default_rng(3)
    tau = 0.5 * np.cumsum(rng.normal(size=(400, 3)), axis=0) / 20.0
    drives = [{"K": np.full(3, k), "B": np.full(3, b)} for k, b in ((1.2e4, 1e-3), (1.6e4, 2e-3), (1.9e4, 5e-4))]
    drives.append({"K": np.full(3, 1.5e4), "B": np.full(3, -50.0)})  # negative damping: runs away
    s0s = np.zeros((4, 12))
    s0s[:, :3], s0s[:, 6:9] = 0.1, 0.1 / 0.04  # at rest on the springs: theta = q / r
    starts = np.array([0, 10, 20, 5])
    out = {}
    for back in ("c", "numba"):
        monkeypatch.setenv("FLEXJOINT_BACKEND", back)
        play = Playback(arm, 1e-3, hold)
        out[back] = play.run(drives, s0s, starts, 300, tau, 2, 1e3)
    np.testing.assert_array_equal(out["c"][0], out["numba"][0])
    np.testing.assert_array_equal(out["c"][1], out["numba"][1])
    done = out["c"][1]
    assert list(done[:3]) == [300] * 3 and done[3] < 300
    assert np.isfinite(out["c"][0][:3]).all()


def test_library_is_named_by_its_text_alone(tmp_path, monkeypatch):
    """Parameter values are data (one library); an edited law is another text, another library;
    an unchanged text is never rebuilt, whatever else changed."""
    monkeypatch.setenv("FLEXJOINT_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("FLEXJOINT_BACKEND", "c")
    monkeypatch.setattr(specialised, "_loaded", {})
    from flexjoint.scenario.api import prepare

    def module(sc):
        _, arm, c, r, kw = prepare(sc)
        p = specialised.plan(arm, c, r, None)
        return specialised.code(p, p.pf)[0]

    a, b = module(_short(**{"drive.K": 1.2e4})), module(_short(**{"drive.K": 1.9e4}))
    assert a is b and a._units["_loop"] == b._units["_loop"]
    assert "flexjoint sources" not in a._units["_loop"]  # no stamp of other files in the text
    laws = (ROOT / "docs" / "custom-controllers" / "my_laws.py").read_text()
    (tmp_path / "my_laws.py").write_text(laws)
    (tmp_path / "my-pd.toml").write_text((ROOT / "docs" / "custom-controllers" / "my-pd.toml").read_text())
    first = module(load_scenario(str(tmp_path / "my-pd.toml"), {"simulation.t_final": 0.1}))
    edited = laws.replace("return m.r * (p.kp * (ref.q", "return m.r * (1.5 * p.kp * (ref.q")
    assert edited != laws
    (tmp_path / "my_laws.py").write_text(edited + "\n# the law, edited\n")
    second = module(load_scenario(str(tmp_path / "my-pd.toml"), {"simulation.t_final": 0.1}))
    assert first._units["_loop"] != second._units["_loop"]
    simulate(load_scenario(str(tmp_path / "my-pd.toml"), {"simulation.t_final": 0.01}))
    libs = sorted((tmp_path / "specialised").glob("c-*.so"))
    assert len(libs) == 1
    before = libs[0].stat().st_mtime_ns
    monkeypatch.setattr(specialised, "_loaded", {})
    simulate(load_scenario(str(tmp_path / "my-pd.toml"), {"simulation.t_final": 0.01}))
    assert sorted((tmp_path / "specialised").glob("c-*.so")) == libs and libs[0].stat().st_mtime_ns == before


_CC_WRAPPER = """#!/bin/sh
# a slow compiler that logs each compile (not --version): the processes must overlap
case "$*" in *--version*) exec {cc} "$@";; esac
echo "$$ $*" >> {log}
sleep 1
exec {cc} "$@"
"""

_CHILD = textwrap.dedent("""
    import sys
    from flexjoint import load_scenario, simulate
    r = simulate(load_scenario("paper-sim1-nocomp", {"simulation.t_final": 0.05}))
    print(repr(r.x[-1].tolist()), r.meta["code"])
""")


def test_two_processes_started_at_once_compile_once(tmp_path):
    """Two processes need the same new structure at the same moment: the closed form is derived
    once and the C compiled once (the other waits for it and loads it); each notice is one line
    with what is compiling and about how long it takes, printed by the process doing it."""
    cc = cmodule.compiler()
    if cc is None:
        pytest.skip("needs a C compiler (cc, gcc or clang; apt-get install gcc): it counts the calls of one")
    log = tmp_path / "cc.log"
    wrapper = tmp_path / "cc"
    wrapper.write_text(_CC_WRAPPER.format(cc=" ".join(cc), log=log))
    wrapper.chmod(0o755)
    env = {**os.environ, "FLEXJOINT_CACHE_DIR": str(tmp_path / "cache"), "CC": str(wrapper),
           "FLEXJOINT_BACKEND": "c", "PYTHONWARNINGS": "ignore"}
    env.pop("FLEXJOINT_SPECIALISE", None)
    procs = [subprocess.Popen([sys.executable, "-c", _CHILD], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1] for o in outs]
    assert outs[0][0] == outs[1][0] and outs[0][0].strip().endswith("specialised")
    compiles = log.read_text().splitlines()
    assert len(compiles) == 1, compiles
    notices = [line for _, err in outs for line in err.splitlines() if line.startswith("flexjoint: ")]
    c_lines = [line for line in notices if "(C, " in line]
    assert len(c_lines) == 1 and "compiling the closed loop of" in c_lines[0]
    assert re.search(r" lines, (about \d+ s|under a second); first run only\)$", c_lines[0]), c_lines[0]
    closed = [line for line in notices if "closed-form dynamics" in line]
    assert len(closed) == 1 and "sympy, about" in closed[0]
    cache = tmp_path / "cache" / "specialised"
    assert len(list(cache.glob("c-*.so"))) == 1 and len(list(cache.glob("closed-form-*.json"))) == 1


def test_no_compiler_means_numba_and_backend_is_checked(monkeypatch, fresh_backend):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    monkeypatch.delenv("FLEXJOINT_BACKEND", raising=False)
    assert specialised.backend() == "numba"
    monkeypatch.setenv("FLEXJOINT_BACKEND", "c")
    with pytest.raises(InputError, match="FLEXJOINT_BACKEND.*no C compiler"):
        specialised.backend()
    monkeypatch.setenv("FLEXJOINT_BACKEND", "fortran")
    with pytest.raises(InputError, match="auto, c or numba"):
        specialised.backend()


def test_a_failing_compiler_is_reported_and_numba_runs(tmp_path, monkeypatch, fresh_backend):
    """C that does not compile: a warning quoting the compiler, then the same run on numba."""
    broken = tmp_path / "cc"
    broken.write_text("#!/bin/sh\ncase \"$*\" in *--version*) echo broken 1.0; exit 0;; esac\n"
                      "echo 'error: no space left on device' >&2\nexit 1\n")
    broken.chmod(0o755)
    monkeypatch.setenv("CC", str(broken))
    monkeypatch.setenv("FLEXJOINT_BACKEND", "c")
    sc = _short()
    with pytest.warns(RuntimeWarning, match="the C compiler failed.*no space left.*runs on numba"):
        res = simulate(sc)
    assert res.status == "ok" and res.meta["code"] == "specialised"
    monkeypatch.setenv("FLEXJOINT_BACKEND", "numba")
    np.testing.assert_array_equal(res.x, simulate(sc).x)


_SELECTS = {  # statement -> whether its value is a truth (C's 1.0 or 0.0) rather than an operand
    "r = (x < y)": True, "r = (x >= y)": True, "r = (x == y)": True, "r = (x != y)": True,
    "r = (x < y < z)": True, "r = (x and y)": True, "r = (x and y and z)": True, "r = (x or y)": True,
    "r = (not x)": True, "r = (y if x else z)": False, "r = (y if (x > z) else z)": False,
    "r = min(x, y)": False, "r = max(x, y)": False, "r = abs(x)": False,
}


def test_pow2_and_selects_give_the_values_of_the_statements(tmp_path, monkeypatch):
    """What the C printer writes so that gcc vectorises the lanes: 2^k without an integer
    conversion (fj_pow2) is 2^k to the bit for every k of the exp's table, and comparisons,
    and/or/not and conditionals as branch-free selects give the statements' values, NaN, signed
    zeros and infinities included, under the backend's flags."""
    import ctypes

    from flexjoint.engine.specialised import csource

    if cmodule.compiler() is None:
        pytest.skip("needs a C compiler (cc, gcc or clang; apt-get install gcc)")
    monkeypatch.setenv("FLEXJOINT_CACHE_DIR", str(tmp_path))
    printer = csource._Printer({})
    bodies = []
    for j, line in enumerate(_SELECTS):
        (c_line,) = printer.lines([line], {"x", "y", "z", "r"})
        bodies.append(f"        {c_line} out[i * {len(_SELECTS)} + {j}] = r;")
    source = "\n".join([
        "#include <math.h>", "#include <stdint.h>", "#include <string.h>", csource.POW2,
        "void pow2_all(double *out) { for (int k = -1074; k <= 1023; k++) out[k + 1074] = fj_pow2((double)k); }",
        "void selects(int64_t count, const double *xs, double *out)", "{",
        "    for (int64_t i = 0; i < count; i++) {",
        "        const double x = xs[3 * i], y = xs[3 * i + 1], z = xs[3 * i + 2];", "        double r;",
        *bodies, "    }", "}", ""])
    lib = ctypes.CDLL(str(cmodule.build(source, "a test of fj_pow2 and the selects")))
    pow2 = np.empty(2098)
    lib.pow2_all(ctypes.c_void_p(pow2.ctypes.data))
    np.testing.assert_array_equal(pow2.view(np.int64), np.ldexp(1.0, np.arange(-1074, 1024)).view(np.int64))

    values = [0.0, -0.0, 1.0, 2.5, -3.0, np.inf, -np.inf, np.nan]
    xs = np.array([(x, y, z) for x in values for y in values for z in values])
    out = np.empty((len(xs), len(_SELECTS)))
    lib.selects(ctypes.c_int64(len(xs)), ctypes.c_void_p(xs.ctypes.data), ctypes.c_void_p(out.ctypes.data))
    for j, (line, truth) in enumerate(_SELECTS.items()):
        expr = line.split(" = ", 1)[1]
        want = np.array([eval(expr, {}, {"x": x, "y": y, "z": z}) for x, y, z in xs.tolist()], dtype=float)
        if truth:
            want = (want != 0.0).astype(float)  # C's truths; Python's `and` / `or` return an operand
        np.testing.assert_array_equal(out[:, j].view(np.int64), want.view(np.int64), err_msg=line)

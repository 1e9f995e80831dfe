"""The C export (docs/export.md): the exported law, compiled by the system C compiler and run in
closed loop with flexjoint's own compiled plant, gives the compiled loop's torques, adaptive
state and states (1e-12 relative to each channel's peak; measured: bit-equal); it compiles with
-std=c99 -O2 -Wall -Wextra -Werror and needs nothing beyond <math.h>; bad input is one exit-2
line."""

import ctypes
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from flexjoint import export, load_scenario
from flexjoint import simulate
from flexjoint.engine import specialised
from flexjoint.scenario.api import prepare
from flexjoint.cli.main import main
from flexjoint.util.errors import InputError
from flexjoint.util.compiler import STRICT, find, shared_library

DOCS = Path(__file__).resolve().parents[1] / "docs" / "custom-controllers"
needs_cc = pytest.mark.skipif(find() is None, reason="no C compiler")  # gcc is part of the test machine's image

#: (scenario, overrides): short runs whose reference moves within the run
CASES = {
    "paper-sim1": ("paper-sim1", {"simulation.t_final": 0.4, "reference.duration": 0.4}),  # fl + compensator
    "dafc+compensator": ("paper-sim2", {"simulation.t_final": 0.1}),  # it loses tracking within 1 s
    "user-law": (None, {"simulation.t_final": 0.4}),  # MyPID of docs/custom-controllers (adaptive state)
    "panda-fl": ("panda-elastic", {"simulation.t_final": 0.1, "reference.duration": 0.1}),  # 7 joints, general code
}


def _scenario(case, tmp_path):
    name, sets = CASES[case]
    if name is None:
        path = tmp_path / "pid.toml"
        path.write_text((DOCS / "my-pd.toml").read_text().replace('"my_laws.py:MyPD"',
                                                                   f'"{DOCS / "my_laws.py"}:MyPID"'))
        name = path
    return name, sets


class CLaw:
    """The exported controller of a scenario as a shared library, called through ctypes."""

    def __init__(self, out: Path, name: str, low):
        shim = out / "sizes.c"
        shim.write_text(f'#include <stddef.h>\n#include "flexjoint_{name}.h"\n'
                        f"size_t sizes_params(void) {{ return sizeof(flexjoint_{name}_params); }}\n"
                        f"size_t sizes_state(void) {{ return sizeof(flexjoint_{name}_state); }}\n")
        lib = ctypes.CDLL(str(shared_library([out / f"flexjoint_{name}.c", shim], out / "law.so", [out])))
        self.lib, self.low, self.pre = lib, low, f"flexjoint_{name}"
        lib.sizes_params.restype = lib.sizes_state.restype = ctypes.c_size_t
        self.params = ctypes.create_string_buffer(lib.sizes_params())
        self.state = ctypes.create_string_buffer(lib.sizes_state())
        d, p = ctypes.c_double, ctypes.c_void_p
        self.fn("default_params", [p])(self.params)
        self.fn("init", [p, p])(self.params, self.state)
        self._ref = self.fn("reference", [d, p, p])
        self._step = self.fn("step", [d, p, p, p, p, d, p])
        self._law = self.fn("law", [d, p, p, p, p, p, p])
        self.z = np.frombuffer(self.state, dtype=float, count=max(low.nz, 1))[:low.nz]

    def fn(self, name, args):
        f = getattr(self.lib, f"{self.pre}_{name}")
        f.argtypes, f.restype = args, None
        return f

    def reference(self, t):
        ref = np.zeros(self.low.ref_orders * self.low.n)
        self._ref(t, self.params, ref.ctypes.data)
        return ref

    def step(self, t, y, dt):
        u, y = np.zeros(self.low.n), np.ascontiguousarray(y, dtype=float)
        self._step(t, y.ctypes.data, self.reference(t).ctypes.data, self.params, self.state, dt, u.ctypes.data)
        return u

    def law(self, t, y, z):
        u, dz = np.zeros(self.low.n), np.zeros(max(self.low.nz, 1))
        y, z = np.ascontiguousarray(y, dtype=float), np.ascontiguousarray(z, dtype=float)
        self._law(t, y.ctypes.data, self.reference(t).ctypes.data, self.params,
                  (z if z.size else np.zeros(1)).ctypes.data, u.ctypes.data, dz.ctypes.data)
        return u, dz[:self.low.nz]


class Plant:
    """flexjoint's compiled right-hand side of the scenario (the module the compiled loop runs),
    with the input given: the plant alone."""

    def __init__(self, sc):
        _, arm, controller, reference, kw = prepare(sc)
        p = specialised.plan(arm, controller, reference, kw.get("disturbance"), False)
        pf = specialised.with_tau_max(p, kw.get("tau_max"))
        self.module, self.code, _ = specialised.code(p, pf)
        self.pf, self.n, self.nx = self.module.extend(pf), p.n, p.plant_size
        self.noise, self.w = np.zeros((1, 4 * p.n)), np.zeros(self.module.WSIZE)

    def __call__(self, t, s, u):
        ds, out = np.zeros(s.size), np.zeros(self.n)
        self.module._rhs(t, s, np.ascontiguousarray(u), True, self.noise, 0, self.pf, self.w, out, ds)
        return ds


def _rk4(f, t, s, dt):
    half = 0.5 * dt
    k1 = f(t, s)
    k2 = f(t + half, s + half * k1)
    k3 = f(t + half, s + half * k2)
    k4 = f(t + dt, s + dt * k3)
    return s + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _worst(a, b) -> float:
    """max |a - b| relative to the peak of b, per channel, worst channel."""
    a, b = np.asarray(a), np.asarray(b)
    if not b.size:
        return 0.0
    peak = np.maximum(np.abs(b).max(axis=0), 1e-300)
    return float((np.abs(a - b).max(axis=0) / peak).max())


_WORST: dict = {}


@needs_cc
@pytest.mark.parametrize("case", list(CASES))
def test_the_c_law_in_closed_loop_equals_the_compiled_loop(case, tmp_path):
    """Sampled control (the C step, z advanced in C) and continuous control (the C law in every
    RK4 stage), each against the compiled loop run the same way, over the whole run."""
    name, sets = _scenario(case, tmp_path)
    ex = export.c(name, tmp_path / "c", sets, name="case")  # compiles with the strict flags as a check
    low = ex.lowered
    claw = CLaw(tmp_path / "c", "case", low)
    dt, nx = low.dt, low.nx
    sampled = load_scenario(name, {**sets, "simulation.control_rate": 1.0 / dt, "simulation.output_dt": dt})
    continuous = load_scenario(name, {**sets, "simulation.output_dt": dt})
    plant = Plant(sampled)
    worst = {}
    for mode, sc in (("sampled", sampled), ("continuous", continuous)):
        run = simulate(sc, warn=False)
        assert run.status == "ok" and run.meta["code"] == plant.code
        s = np.concatenate([run.x[0], run.z[0]])
        us, zs, xs = [], [], []
        for k in range(len(run.t)):
            t = k * dt
            xs.append(s[:nx].copy())
            if mode == "sampled":
                zs.append(claw.z.copy())
                u = claw.step(t, s[:nx], dt)  # z advances inside
                us.append(u)
                if k + 1 < len(run.t):
                    s = _rk4(lambda tt, ss: plant(tt, ss, u), t, s, dt)
            else:
                zs.append(s[nx:].copy())
                us.append(claw.law(t, s[:nx], s[nx:])[0])

                def rhs(tt, ss):
                    u, dz = claw.law(tt, ss[:nx], ss[nx:])
                    ds = plant(tt, ss, u)
                    ds[nx:] = dz
                    return ds

                if k + 1 < len(run.t):
                    s = _rk4(rhs, t, s, dt)
        worst[mode] = {"u": _worst(us, run.tau), "z": _worst(zs, run.z), "x": _worst(xs, run.x)}
        assert np.abs(run.tau).max() > 0 and (low.nz == 0 or np.abs(run.z).max() > 0)
        for key, value in worst[mode].items():
            assert value <= 1e-12, f"{case} {mode}: {key} differs by {value:.3g} of its peak"
    _WORST[case] = worst
    print(f"{case}: worst relative differences {worst}")


@needs_cc
def test_the_files_are_plain_c99(tmp_path):
    """<math.h> only, no allocation, I/O or file-scope state; a C++ compiler takes the headers."""
    ex = export.c("panda-elastic", tmp_path, {"simulation.t_final": 0.1})
    assert ex.compiled and {f.name for f in ex.files} == {"flexjoint_panda_elastic.h", "flexjoint_panda_elastic.c",
                                                          "flexjoint_panda_elastic_plant.h",
                                                          "flexjoint_panda_elastic_plant.c"}
    for f in ex.files:
        text = f.read_text()
        includes = set(re.findall(r"#include\s+[<\"]([^>\"]+)[>\"]", text))
        assert includes <= {"math.h", "flexjoint_panda_elastic.h", "flexjoint_panda_elastic_plant.h"}, includes
        assert not re.search(r"\b(malloc|calloc|realloc|free|printf|fopen|FILE)\b", text)
        # file scope: only type definitions, prototypes and functions (the traced Newton-Euler one static)
        assert not re.search(r"^(static\s+)?(const\s+)?double\s+\w+\s*(\[|=|;)", text, re.M)
    assert "_mass_bias(const double *arm" in (tmp_path / "flexjoint_panda_elastic.c").read_text()
    cxx = shutil.which("g++") or shutil.which("c++")
    if cxx:
        import subprocess

        (tmp_path / "use.cpp").write_text('#include "flexjoint_panda_elastic.h"\n#include "flexjoint_panda_elastic_plant.h"\n'
                                          "int main() { flexjoint_panda_elastic_params p; (void)p; return 0; }\n")
        proc = subprocess.run([cxx, "-Wall", "-Werror", "-c", "use.cpp", "-o", "use.o"], cwd=tmp_path,
                              capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr


def test_the_default_parameters_are_the_scenarios(tmp_path):
    ex = export.c("paper-sim1", tmp_path, {"controller.kp": 321.0, "drive.K": 2.5e4}, sources_only=True)
    text = (tmp_path / "flexjoint_paper_sim1.c").read_text()
    assert "p->fl_kp[0] = 321.0;" in text and "p->fl_kp[2] = 321.0;" in text
    assert "p->K[1] = 25000.0;" in (tmp_path / "flexjoint_paper_sim1_plant.c").read_text()
    header = (tmp_path / "flexjoint_paper_sim1.h").read_text()
    assert "double fl_kp[3];" in header and "#define FLEXJOINT_PAPER_SIM1_NZ 27" in header
    assert not ex.compiled
    # switched off in the scenario (0 and inf), the robust terms stay live parameters of the C law:
    # the compiled loop folds them away, an export does not
    assert "double compensator_leak;" in header and "p->compensator_leak * z[0]" in text
    assert text.count("p->compensator_bound") > 1  # its default, and the law's projection test


# ------------------------------------------------------------------------------------- the CLI


def _cli(args):
    return CliRunner().invoke(main, ["export", *args])


def _one_error_line(res, *needles):
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.startswith("flexjoint: error:")]
    assert len(lines) == 1 and "Traceback" not in res.output, res.output
    for needle in needles:
        assert needle in lines[0], lines[0]


@needs_cc
def test_cli_writes_checks_and_names(tmp_path):
    res = _cli(["paper-sim1", "--format", "c", "--out", str(tmp_path / "a"), "--set", "simulation.t_final=1"])
    assert res.exit_code == 0, res.output
    assert "'paper-sim1' is not a C identifier; the exported names use 'paper_sim1'" in res.output
    assert "compiled with -std=c99 -O2 -Wall -Wextra -Werror" in res.output
    assert (tmp_path / "a" / "flexjoint_paper_sim1.c").is_file()
    res = _cli(["paper-sim1", "--out", str(tmp_path / "b"), "--name", "arm1", "--sources-only"])
    assert res.exit_code == 0 and (tmp_path / "b" / "flexjoint_arm1.h").is_file() and "notice" not in res.output


def test_cli_bad_input_is_one_line(tmp_path):
    _one_error_line(_cli(["paper-sim1", "--format", "cpp", "--out", str(tmp_path / "x")]), "--format", "'cpp'")
    _one_error_line(_cli(["paper-sim1", "--format", "fmu", "--fmu-kind", "arm", "--out", str(tmp_path / "x")]),
                    "--fmu-kind")
    full = tmp_path / "full"
    full.mkdir()
    (full / "keep.txt").write_text("mine")
    _one_error_line(_cli(["paper-sim1", "--out", str(full), "--sources-only"]), "--out", "--force")
    assert (full / "keep.txt").read_text() == "mine" and len(list(full.iterdir())) == 1
    res = _cli(["paper-sim1", "--out", str(full), "--sources-only", "--force"])
    assert res.exit_code == 0 and (full / "flexjoint_paper_sim1.c").is_file()


def test_a_law_that_cannot_be_exported_is_named(tmp_path):
    """A law only the Python loop can run (a branch on a measured value): one line naming the
    law, its file and line, and the reason."""
    (tmp_path / "branchy.py").write_text(
        "import numpy as np\nfrom flexjoint.control import Law\n\n\nclass Branchy(Law):\n"
        "    def law(self, t, y, ref, p, m, z):\n        if y.q[0] > 0:\n            return -y.q\n"
        "        return y.q\n")
    path = tmp_path / "branchy.toml"
    path.write_text((DOCS / "my-pd.toml").read_text().replace('"my_laws.py:MyPD"\nkp = 2000.0\nkd = 100.0',
                                                              '"branchy.py:Branchy"')
                    .replace("[simulation]", '[simulation]\nengine = "reference"'))
    res = _cli([str(path), "--out", str(tmp_path / "out"), "--sources-only"])
    _one_error_line(res, "Branchy", "cannot be exported to C", "branchy.py:7", "if y.q[0] > 0", "np.where")
    with pytest.raises(InputError, match="Branchy"):
        export.fmu(path, tmp_path / "out2", sources_only=True)


def test_no_compiler_is_one_line_and_sources_only_still_writes(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    monkeypatch.delenv("CC", raising=False)
    for fmt in ("c", "fmu"):
        _one_error_line(_cli(["paper-sim1", "--format", fmt, "--out", str(tmp_path / fmt)]), "C compiler",
                        "--sources-only")
        res = _cli(["paper-sim1", "--format", fmt, "--out", str(tmp_path / fmt), "--sources-only"])
        assert res.exit_code == 0, res.output
    assert (tmp_path / "c" / "flexjoint_paper_sim1_plant.c").is_file()
    import zipfile

    names = zipfile.ZipFile(tmp_path / "fmu" / "paper_sim1.fmu").namelist()
    assert "sources/fmu.c" in names and not any(n.startswith("binaries/") for n in names)
    monkeypatch.setenv("CC", "no-such-cc")
    _one_error_line(_cli(["paper-sim1", "--out", str(tmp_path / "cc")]), "CC='no-such-cc'")


# ------------------------------------------------------------------- the real-time harness


@needs_cc
@pytest.mark.skipif(shutil.which("make") is None, reason="no make")
def test_the_harness_example_builds_and_tracks_the_run(tmp_path):
    """examples/export: make exports paper-sim1 and builds the harness; its fixed-rate loop of
    the exported law against the exported plant ends where flexjoint run under sampled control
    at the same period does."""
    import subprocess
    import sys

    here = Path(__file__).resolve().parents[1] / "examples" / "export"
    sets = {"simulation.t_final": 0.1, "reference.duration": 0.1}
    flags = " ".join(f"--set {k}={v}" for k, v in sets.items())
    subprocess.run(["make", "-f", str(here / "Makefile"), f"GEN={tmp_path / 'gen'}", f"BIN={tmp_path / 'harness'}",
                    f"FLEXJOINT={sys.executable} -m flexjoint.cli.main", f"SET={flags}"], check=True, capture_output=True)
    for substeps in (1, 4):
        calls = 400 // substeps
        proc = subprocess.run([str(tmp_path / "harness"), "--calls", str(calls), "--substeps", str(substeps)],
                              check=True, capture_output=True, text=True)
        lines = dict(line.split(":", 1) for line in proc.stdout.splitlines())
        assert f"{calls} calls" in lines["law"] and "median" in lines["law"]
        final = np.array(lines["final"].split()[3:], dtype=float)
        dt = 2.5e-4
        run = simulate(load_scenario("paper-sim1", {**sets, "simulation.control_rate": 1.0 / (substeps * dt),
                                                     "simulation.output_dt": substeps * dt}), warn=False)
        assert float(lines["final"].split()[1]) == pytest.approx(0.1, abs=1e-12)
        # one period: bit-equal; four: z advanced by period * dz at once rather than in four steps of dt
        np.testing.assert_allclose(final, run.x[-1], rtol=0, atol=1e-12 * np.abs(run.x).max())
        assert float(lines["max |e|"].split()[0]) == pytest.approx(np.abs(run.e).max(), rel=1e-12)
    proc = subprocess.run([str(tmp_path / "harness"), "--calls", "20", "--substeps", "4", "--rate", "1000"],
                          check=True, capture_output=True, text=True)
    assert "periods of 1 ms overran" in proc.stdout


@needs_cc
def test_the_worked_example_of_the_docs_compiles_and_runs(tmp_path):
    """docs/export.md: a user's law (MyPID) to a compiled binary, as written there."""
    import subprocess

    text = (Path(__file__).resolve().parents[1] / "docs" / "export.md").read_text()
    main_c = re.findall(r"```c\n(#include <stdio.h>.*?)```", text, re.S)[0]
    (tmp_path / "main.c").write_text(main_c)
    scenario = tmp_path / "my-pid.toml"
    scenario.write_text((DOCS / "my-pd.toml").read_text().replace('"my_laws.py:MyPD"', f'"{DOCS / "my_laws.py"}:MyPID"'))
    export.c(scenario, tmp_path / "gen" / "pid", name="pid")
    gen = tmp_path / "gen" / "pid"
    subprocess.run([*find(), *STRICT, f"-I{gen}", "main.c", str(gen / "flexjoint_pid.c"), str(gen / "flexjoint_pid_plant.c"),
                    "-lm", "-o", "pid"], cwd=tmp_path, check=True, capture_output=True)
    out = subprocess.run([str(tmp_path / "pid")], check=True, capture_output=True, text=True).stdout
    q = [float(v) for v in out.split("=")[1].split(",")[0].split()]
    assert np.allclose(q, np.pi / 2, atol=0.01), out  # the paper's move ends at pi/2 after 20 s

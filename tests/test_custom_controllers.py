"""Users' own controllers (docs/custom-controllers.md): the worked example runs compiled and
matches the built-in pd, from a scenario and from Python, in batches; bad laws and bad keys are
refused with the file, line or field named."""

import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import flexjoint
from flexjoint import load_scenario, presets
from flexjoint import simulate
from flexjoint.cli.main import main
from flexjoint.util.errors import InputError

DOCS = Path(__file__).resolve().parents[1] / "docs" / "custom-controllers"
SCENARIO = DOCS / "my-pd.toml"


@pytest.fixture(scope="module")
def my_laws():
    sys.path.insert(0, str(DOCS))
    try:
        import my_laws

        yield my_laws
    finally:
        sys.path.remove(str(DOCS))


def _pair(t_final=1.0, **extra):
    mine = simulate(load_scenario(SCENARIO, {"simulation.t_final": t_final, **extra}))
    builtin = simulate(load_scenario(SCENARIO, {"simulation.t_final": t_final, **extra,
                                                "controller": {"kind": "pd", "pd_kp": 2000.0, "pd_kd": 100.0}}))
    return mine, builtin


def test_the_worked_example_matches_the_builtin_pd():
    mine, builtin = _pair()
    assert mine.meta["loop"] == builtin.meta["loop"] == "compiled"
    assert mine.meta["code"] == builtin.meta["code"]
    assert mine.status == builtin.status == "ok"
    np.testing.assert_allclose(mine.x, builtin.x, rtol=0, atol=1e-12 * np.abs(builtin.x).max())
    np.testing.assert_allclose(mine.tau, builtin.tau, rtol=0, atol=1e-12 * np.abs(builtin.tau).max())


def test_the_python_loop_runs_the_same_law_when_asked():
    fast = simulate(load_scenario(SCENARIO, {"simulation.t_final": 0.05}))
    slow = simulate(load_scenario(SCENARIO, {"simulation.t_final": 0.05, "simulation.engine": "reference"}))
    assert slow.meta["loop"] == "python" and fast.meta["loop"] == "compiled"
    np.testing.assert_allclose(fast.x, slow.x, rtol=0, atol=1e-9 * np.abs(slow.x).max())


def test_from_python_composed_with_a_builtin(my_laws):
    from flexjoint.control import FlexibilityCompensator
    from flexjoint.model.reference import paper_reference
    from flexjoint.engine.simulate import RK4, simulate_closed_loop

    arm = presets.paper_arm()
    ctrl = my_laws.MyPD(arm, kp=2000.0, kd=100.0) + FlexibilityCompensator(arm.drive.r, gamma=[100, 10, 10])
    fast = simulate_closed_loop(arm, ctrl, paper_reference(), t_final=0.05, solver=RK4(2.5e-4))
    slow = simulate_closed_loop(arm, ctrl, paper_reference(), t_final=0.05, solver=RK4(2.5e-4), engine="reference")
    assert fast.meta["loop"] == "compiled" and slow.meta["loop"] == "python"
    np.testing.assert_allclose(fast.x, slow.x, rtol=0, atol=1e-9 * np.abs(slow.x).max())
    with pytest.raises(InputError, match="controller.kp"):
        my_laws.MyPD(arm, kp=-1.0)


def test_state_is_integrated_and_named(tmp_path):
    path = tmp_path / "pid.toml"
    path.write_text(SCENARIO.read_text().replace('"my_laws.py:MyPD"', f'"{DOCS / "my_laws.py"}:MyPID"'))
    sc = load_scenario(path, {"simulation.t_final": 0.2, "simulation.output_dt": 0.01})
    fast = simulate(sc)
    slow = simulate(load_scenario(path, {"simulation.t_final": 0.2, "simulation.output_dt": 0.01,
                                         "simulation.engine": "reference"}))
    assert fast.weights["integral"].shape == (21, 3, 1) and np.abs(fast.z[-1]).max() > 0
    np.testing.assert_allclose(fast.z, slow.z, rtol=0, atol=1e-9 * np.abs(slow.z).max())
    result = CliRunner().invoke(main, ["run", str(path), "--set", "simulation.t_final=0.2", "--no-figures",
                                       "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    header = (tmp_path / "out" / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert {"integral_1_1", "integral_3_1"} <= set(header)


def test_batches_and_sweeps_take_user_laws():
    from flexjoint.scenario.batch import run_batch

    variants = [load_scenario(SCENARIO, {"simulation.t_final": 0.2, "controller.kp": kp}) for kp in (1500.0, 2500.0)]
    rows = run_batch(variants)
    for sc, row in zip(variants, rows):
        assert row["loop"] == "compiled-batch"
        alone = simulate(sc).metrics
        assert row["status"] == alone["status"] == "ok"
        np.testing.assert_allclose(row["mise"], alone["mise"], rtol=1e-12)


@pytest.mark.parametrize("body,construct", [
    ("        if y.q[0] > 0:\n            return y.q\n        return -y.q\n", "if y.q[0] > 0:"),
    ("        import math\n        return y.q * math.sin(t)\n", "return y.q * math.sin(t)"),
    ("        u = np.zeros(3)\n        u[0] = y.q[0]\n        return u\n", "u[0] = y.q[0]"),
    ("        return np.linalg.solve(m.mass_matrix(y.q), y.q)\n", "np.linalg.solve"),
    ("        return self.gain * y.q\n", "return self.gain * y.q"),
])
def test_a_law_that_cannot_compile_is_refused_with_file_and_line(tmp_path, body, construct):
    law = tmp_path / "bad_laws.py"
    law.write_text("import numpy as np\nfrom flexjoint.control import Law\n\n\nclass Bad(Law):\n    gain = 0\n\n"
                   "    def __init__(self, model, **params):\n        super().__init__(model, **params)\n"
                   "        self.gain = 2.0\n\n    def law(self, t, y, ref, p, m, z):\n" + body)
    path = tmp_path / "bad.toml"
    path.write_text(SCENARIO.read_text().replace('"my_laws.py:MyPD"\nkp = 2000.0\nkd = 100.0', '"bad_laws.py:Bad"'))
    if "self.gain" in body:
        law.write_text(law.read_text().replace("    gain = 0\n", ""))
    with pytest.raises(InputError) as info:
        load_scenario(path)
    text = str(info.value)
    assert text.startswith("controller.kind: a law cannot be compiled:") and f"{law}:" in text
    assert construct in text and "\n" not in text and "::" not in text
    result = CliRunner().invoke(main, ["run", str(path), "--out", str(tmp_path / "x")])
    assert result.exit_code == 2 and "Traceback" not in result.output
    # the same law runs in the Python loop when asked for, unless it is broken there too
    if "if y.q" in body:
        assert simulate(load_scenario(path, {"simulation.engine": "reference", "simulation.t_final": 0.01})).status


def test_keys_are_validated_like_a_builtins():
    with pytest.raises(InputError, match=r"controller.kq: unknown key; valid keys for kind .*: kind, kp, kd"):
        load_scenario(SCENARIO, {"controller.kq": 1.0})
    with pytest.raises(InputError, match="controller.kp: Input should be greater than 0"):
        load_scenario(SCENARIO, {"controller.kp": -1.0})
    with pytest.raises(InputError, match="controller.kind: 'nope.py:X': file"):
        load_scenario(SCENARIO, {"controller.kind": "nope.py:X"})
    with pytest.raises(InputError, match="is not a flexjoint.control.Law subclass"):
        load_scenario(SCENARIO, {"controller.kind": "my_laws.py:np"})


def test_importable_modules_and_entry_points(monkeypatch, my_laws):
    sc = load_scenario(SCENARIO, {"controller.kind": "my_laws:MyPD", "simulation.t_final": 0.05})
    assert simulate(sc).meta["loop"] == "compiled"

    class EntryPoint:
        name = "my-pd"

        def load(self):
            return my_laws.MyPD

    import importlib.metadata

    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group=None: [EntryPoint()] if group else [])
    sc = load_scenario(SCENARIO, {"controller.kind": "my-pd", "simulation.t_final": 0.05})
    assert type(flexjoint.build(sc)[1]).__name__ == "MyPD"


_NAMES = """
import sys
from flexjoint import load_scenario
from flexjoint.scenario.api import prepare
from flexjoint.engine import specialised
names = []
for path, overrides in [(sys.argv[1], {}), ("paper-sim1", {}), ("paper-sim2", {}), ("paper-sim1-electric", {}),
                        ("paper-sim1", {"disturbance.kind": "sine", "disturbance.amplitude": 1.0,
                                        "disturbance.frequency": 1.0,
                                        "noise.q": 1e-4, "noise.seed": 3, "model_error.mass": 1.2})]:
    sc, arm, ctrl, ref, kw = prepare(load_scenario(path, overrides))
    p = specialised.plan(arm, ctrl, ref, kw.get("disturbance"), kw.get("noise") is not None)
    for backend in ("c", "numba"):
        for variant in ("general", "specialised"):
            names.append(specialised.name(p, backend, variant))
print(names)
"""


def test_structure_names_do_not_depend_on_the_hash_seed(tmp_path):
    """Every input of a compiled module's name (laws, layout, conditions, patterns) is the same in
    every process: Python salts ``hash()`` of a str per process, which once renamed a user's law."""
    law = tmp_path / "elsewhere" / "my_laws.py"
    law.parent.mkdir()
    law.write_text((DOCS / "my_laws.py").read_text())
    scenario = law.parent / "my-pd.toml"
    scenario.write_text(SCENARIO.read_text())
    outs = [_python(["-c", _NAMES, str(scenario)], seed).stdout.strip().splitlines()[-1] for seed in ("1", "2")]
    assert outs[0] == outs[1] and outs[0].count("flexjoint_specialised_") == 10 and outs[0].count("flexjoint_c_") == 10
    # the same law from another folder: the same structure (the module is the law's source)
    same = _python(["-c", _NAMES, str(SCENARIO)], "3").stdout.strip().splitlines()[-1]
    assert same == outs[0]


def _python(args, seed, cwd=None):
    import os
    import subprocess

    env = {**os.environ, "PYTHONHASHSEED": seed}
    res = subprocess.run([sys.executable, *args], env=env, cwd=cwd, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    return res


def test_an_unchanged_law_compiles_once_across_processes(tmp_path):
    """Two ``flexjoint run`` processes of one new law file, with different hash seeds: the first
    compiles it, the second loads it from the cache with no compile notice."""
    import secrets

    law = tmp_path / "my_laws.py"
    # a structure no other run has compiled: the law with a gain formula of its own (the code is
    # named by its text: a new comment alone would not be a new structure)
    text = (DOCS / "my_laws.py").read_text()
    edited = text.replace("return m.r * (p.kp * (ref.q", f"return m.r * ({1 + secrets.randbelow(10**6) / 1e12!r} * p.kp * (ref.q")
    assert edited != text
    law.write_text(edited)
    (tmp_path / "my-pd.toml").write_text(SCENARIO.read_text())
    run = ["-m", "flexjoint.cli.main", "run", "my-pd.toml", "--no-figures", "--set", "simulation.t_final=0.05"]
    first = _python([*run, "--out", "a"], "11", cwd=tmp_path)
    second = _python([*run, "--out", "b"], "12", cwd=tmp_path)
    assert "compiling" in first.stderr
    assert "compiling" not in second.stderr, second.stderr


@pytest.mark.parametrize("where", ["root", "elsewhere"])
def test_the_documented_sweep_of_a_user_law_runs_from_any_folder(tmp_path, monkeypatch, where):
    """docs/custom-controllers.md's sweep, from the repository root and from another folder: the
    law's file is relative to the scenario file, for --grid, --sample and the Python API."""
    root = SCENARIO.parents[2]
    monkeypatch.chdir(root if where == "root" else tmp_path)
    scenario = str(SCENARIO.relative_to(root)) if where == "root" else str(SCENARIO)
    short = ["--set", "simulation.t_final=0.05", "--quiet"]
    for design in (["--grid", "controller.kp=1000,2000"], ["--sample", "controller.kd=uniform(0.9,1.1)*",
                                                           "--samples", "2", "--seed", "1"]):
        out = tmp_path / design[0].strip("-")
        res = CliRunner().invoke(main, ["sweep", scenario, "--out", str(out), *design, *short])
        assert res.exit_code == 0, res.output
        assert "2 ok" in res.output
    sc = load_scenario(scenario, {"controller.kp": 1500.0, "simulation.t_final": 0.05})
    assert sc.controller.kind == f"{DOCS / 'my_laws.py'}:MyPD"
    assert simulate(sc).status == "ok"


def test_a_law_defined_without_a_file_is_named_by_its_source():
    """A law defined in a notebook cell or by exec has no file to hash: two such laws of the same
    name but other code are two structures, the same code twice one (a stale module is never
    reused for an edited cell)."""
    from flexjoint.control.law import law_identity

    def define(gain: str):
        code = ("from flexjoint.control import Law, LawParams\n\n\nclass Cell(Law):\n    class Params(LawParams):\n"
                "        pass\n\n    def law(self, t, y, ref, p, m, z):\n        return " + gain + " * (ref.q - y.q)\n")
        namespace: dict = {}
        exec(compile(code, "<cell>", "exec"), namespace)
        return namespace["Cell"]

    arm = presets.paper_arm()
    one, two, again = (define(g)(arm) for g in ("10.0", "20.0", "10.0"))
    assert law_identity(one.law) != law_identity(two.law)
    assert law_identity(one.law) == law_identity(again.law)

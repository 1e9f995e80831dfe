"""The FMU export (docs/export.md), checked with FMPy, which we did not write: its model-description
validation passes; FMPy's co-simulation of the closed-loop FMU equals `flexjoint run` (1e-9
rad); the plant FMU driven by a run's recorded input follows the run's states (1e-9 rad for a
run whose input is held over each step, which is what a recording at every step represents)."""

import zipfile

import numpy as np
import pytest

from flexjoint import export, load_scenario
from flexjoint import simulate
from flexjoint.util.compiler import find

fmpy = pytest.importorskip("fmpy", reason="FMPy is in the test extra")
from fmpy import simulate_fmu  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

pytestmark = pytest.mark.skipif(find() is None, reason="no C compiler")

SIM1 = {"simulation.t_final": 0.3, "reference.duration": 0.3, "simulation.output_dt": 2.5e-4}
ELECTRIC = {"simulation.t_final": 0.2, "reference.duration": 0.2, "simulation.output_dt": 2.5e-4}


def _stack(out, label, n):
    return np.stack([out[f"{label}_{j + 1}"] for j in range(n)], axis=1)


@pytest.mark.parametrize("name,sets", [("paper-sim1", SIM1), ("paper-sim1-electric", ELECTRIC)])
def test_closed_loop_fmu_equals_flexjoint_run(name, sets, tmp_path):
    ex = export.fmu(name, tmp_path, "closed-loop", sets)
    fmu = str(ex.files[0])
    assert validate_fmu(fmu) == []
    run = simulate(load_scenario(name, sets), warn=False)
    n = run.n
    names = [f"{k}_{j + 1}" for k in ("q", "dq", "theta", "dtheta", "e", "tau_m", "q_ref") for j in range(n)]
    weights = [k for k in ex.lowered.weights][:3]
    out = simulate_fmu(fmu, stop_time=sets["simulation.t_final"], output_interval=sets["simulation.output_dt"],
                       output=names + weights)
    assert np.allclose(out["time"], run.t, rtol=0, atol=1e-12)
    for label, ours in (("q", run.q), ("dq", run.dq), ("theta", run.theta), ("dtheta", run.dtheta), ("e", run.e),
                        ("q_ref", run.q_ref)):
        worst = np.abs(_stack(out, label, n) - ours).max()
        assert worst <= 1e-9, f"{name}: {label} differs by {worst:.3g}"
    tau = _stack(out, "tau_m", n)
    assert np.abs(tau - run.tau).max() <= 1e-9 * np.abs(run.tau).max()
    z = run.z[:, :len(weights)]
    assert np.abs(np.stack([out[w] for w in weights], 1) - z).max() <= 1e-9 * max(np.abs(run.z).max(), 1.0)
    assert np.abs(run.q[-1] - run.q[0]).max() > 0.01  # the arm moved


@pytest.mark.parametrize("name,sets", [("paper-sim1", SIM1), ("paper-sim1-electric", ELECTRIC)])
def test_plant_fmu_follows_a_run_driven_by_its_input(name, sets, tmp_path):
    sc = load_scenario(name, sets)
    ex = export.fmu(name, tmp_path, "plant", sets)
    fmu = str(ex.files[0])
    assert validate_fmu(fmu) == []
    md = fmpy.read_model_description(fmu)
    params = {v.name for v in md.modelVariables if v.causality == "parameter"}
    electric = sc.drive.R is not None
    expected = {f"{k}_{j}" for k in ("r", "J", "B", "K") + (("R", "L", "kb", "km") if electric else ())
                for j in (1, 2, 3)}
    assert params == expected, params ^ expected
    dt = sc.simulation.dt
    run = simulate(load_scenario(name, {**sets, "simulation.control_rate": 1.0 / dt}), warn=False)
    n, label = run.n, "v" if electric else "tau_m"
    signal = np.zeros(run.t.size, dtype=[("time", float)] + [(f"{label}_{j + 1}", float) for j in range(n)]
                      + [(f"phi_{j + 1}", float) for j in range(n)])
    signal["time"] = run.t
    for j in range(n):
        signal[f"{label}_{j + 1}"] = run.tau[:, j]
    states = ("q", "dq", "theta", "dtheta") + (("i",) if electric else ())
    out = simulate_fmu(fmu, stop_time=sets["simulation.t_final"], output_interval=dt, input=signal,
                       output=[f"{k}_{j + 1}" for k in states for j in range(n)])
    ours = {"q": run.q, "dq": run.dq, "theta": run.theta, "dtheta": run.dtheta}
    if electric:
        ours["i"] = run.x[:, 4 * n:5 * n]
    for key, value in ours.items():
        worst = np.abs(_stack(out, key, n) - value).max()
        assert worst <= 1e-9 * max(1.0, np.abs(value).max()), f"{name}: {key} differs by {worst:.3g}"
    # a parameter by name changes the plant: a stiffer joint 2 moves it elsewhere
    stiff = simulate_fmu(fmu, stop_time=sets["simulation.t_final"], output_interval=dt, input=signal,
                         start_values={"K_2": 3.0 * float(md.modelVariables[[v.name for v in md.modelVariables]
                                                                              .index("K_2")].start)},
                         output=["q_2"])
    assert np.abs(stiff["q_2"] - run.q[:, 1]).max() > 1e-4


def test_a_source_fmu_lists_its_sources(tmp_path):
    ex = export.fmu("paper-sim1", tmp_path, "plant", SIM1, sources_only=True)
    with zipfile.ZipFile(ex.files[0]) as zf:
        names = set(zf.namelist())
        xml = zf.read("modelDescription.xml").decode()
    assert {"sources/fmu.c", "sources/flexjoint_paper_sim1_plant.c", "sources/flexjoint_paper_sim1_plant.h",
            "modelDescription.xml"} <= names
    assert not any(n.startswith("binaries/") for n in names)
    assert '<File name="fmu.c"/>' in xml and '<File name="flexjoint_paper_sim1_plant.c"/>' in xml
    assert not ex.compiled

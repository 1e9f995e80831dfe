"""Slow checks on the full paper scenarios: each default dt is converged (halving it changes
MISE by under 1%), the fast engine gives the NumPy reference's MISE, and ``flexjoint reproduce``
writes its report."""

import json

import pytest
from click.testing import CliRunner

from flexjoint import load_scenario
from flexjoint import simulate
from flexjoint.cli.main import main

from helpers import assert_same_runaway

pytestmark = pytest.mark.slow


def test_fast_engine_gives_the_reference_mise_over_the_full_paper_sim1():
    """Over the full 20 s the adaptive fuzzy loop amplifies rounding differences, so the two
    engines are compared on MISE (within 0.1 %), not on states. The NumPy path takes 80-120 s."""
    fast = simulate(load_scenario("paper-sim1"))
    ref = simulate(load_scenario("paper-sim1", {"simulation.engine": "reference"}))
    assert fast.meta["loop"] == "compiled" and ref.meta["loop"] == "python"
    assert fast.status == ref.status == "ok"
    assert fast.metrics["mise"] == pytest.approx(ref.metrics["mise"], rel=1e-3)


@pytest.mark.parametrize("name", ["paper-sim1", "paper-sim1-nocomp", "paper-sim2-stiff"])
def test_default_dt_is_converged(name):
    sc = load_scenario(name)
    coarse = simulate(sc)
    fine = simulate(load_scenario(name, {"simulation.dt": sc.simulation.dt / 2}))
    assert coarse.status == fine.status == "ok"
    change = abs(coarse.metrics["mise"] - fine.metrics["mise"]) / fine.metrics["mise"]
    assert change < 0.01, f"{name}: halving dt changed MISE by {100 * change:.3g}%"
    recorded = sc.provenance["dt_study"]
    i = recorded["dt"].index(sc.simulation.dt)
    assert recorded["MISE"][i] == pytest.approx(coarse.metrics["mise"], rel=1e-3)


def test_fast_engine_gives_the_reference_divergence_of_paper_sim2():
    """The literal Simulation 2 runs away at about t = 0.134 s in both engines. Its alpha = gamma
    = 5000 law amplifies rounding (1e-17 at t = 0.06 s, 3e-11 at 0.078 s, measured), so the
    step at which each engine crosses max_state depends on the CPU's BLAS kernels: the window and
    the agreement before the runaway are held, and the compiled forms to the bit."""
    from flexjoint.scenario.batch import run_batch

    fast = simulate(load_scenario("paper-sim2"))
    ref = simulate(load_scenario("paper-sim2", {"simulation.engine": "reference"}))
    assert_same_runaway(fast, ref, window=(0.125, 0.145), agree_until=0.07)
    # the same compiled code alone and as a batch row: the same states, so the same step
    row = run_batch([load_scenario("paper-sim2")])[0]
    assert row["status"] == fast.status


def test_paper_sim2_diverges_at_dt_and_half_dt():
    """The literal Simulation 2 on the default drives has no converged MISE: it loses tracking
    at every step tried (its provenance says so); check the outcome is the same at dt and dt/2."""
    sc = load_scenario("paper-sim2", {"simulation.t_final": 2.0})
    for dt in (sc.simulation.dt, sc.simulation.dt / 2):
        res = simulate(load_scenario("paper-sim2", {"simulation.t_final": 2.0, "simulation.dt": dt}))
        assert res.status.startswith("diverged at t=")
    assert "diverges at every step" in sc.provenance["dt_study"]["summary"]


def test_reproduce_writes_report(tmp_path):
    out = tmp_path / "repro"
    # one process: the suite already runs on both cores under xdist
    res = CliRunner().invoke(main, ["reproduce", "--out", str(out), "--jobs", "1"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    report = (out / "REPORT.md").read_text()
    for name in ("paper-sim1", "paper-sim1-nocomp", "paper-sim2", "paper-sim2-stiff", "paper-sim1-calibrated",
                 "paper-sim2-calibrated"):
        assert f"| `{name}` |" in report
        assert json.loads((out / name / "metrics.json").read_text())["status"]
    assert "1.057e-05" in report and "2.220e-05" in report
    assert "Every assumed value" in report and "## Conclusion" in report
    assert "- **Calibrated set** (`docs/calibration.md`: K = 1e6" in report
    sim2 = json.loads((out / "paper-sim2" / "metrics.json").read_text())
    if sim2["status"] != "ok":
        assert "diverged at t=" in report
        # one vocabulary with the CLI: a diverged run's MISE is the one flexjoint run prints, over its part
        assert f"{sim2['mise']:.3e} (over 0 … {sim2['t_final']:.4g} s)" in report
    assert "| ok |" in report and "completed" not in report
    # progress: a line per scenario as it ends, and per stage
    assert "6/6 " in res.output and "drawing Figs. 3-9" in res.output and "] done" in res.output
    for fig in ("fig3_reference", "fig4_error_sim1", "fig5_torque_sim1", "fig6_fhat_joint2_sim1",
                "fig7_error_sim2", "fig8_torque_sim2", "fig9_weights_joint2_sim2", "drift_sim1"):
        assert (out / "figures" / f"{fig}.png").stat().st_size > 10_000
        assert f"figures/{fig}.png" in report

"""flexjoint.scenario.batch: many runs, metrics only, equal to one-by-one simulation."""

import math

import numpy as np
import pytest

from flexjoint import simulate
from flexjoint.scenario.batch import iter_batch, run_batch
from flexjoint.studies.compare import conditions, controllers
from flexjoint.results.metrics import summary
from flexjoint.scenario.schema import load_scenario


def _scenario(controller: str, condition: str, t_final: float, **extra):
    ctrl = {k: v for k, v in controllers()[controller].items() if k != "description"}
    return load_scenario("paper-sim1", {"controller": ctrl, **conditions()[condition]["set"],
                                        "simulation.t_final": t_final, **extra})


CASES = [("fl-comp", "nominal"), ("fl-comp-proj", "model+20"), ("sp", "payload"), ("pd", "dist-sine"),
         ("efl", "dist-step"), ("fl", "saturation"), ("fl-comp", "zoh-1khz"), ("pd-ff", "K1e5"),
         ("dafc-comp", "nominal"), ("fl-comp", "noise")]


def _assert_row_matches(row: dict, ref: dict) -> None:
    assert row["status"] == ref["status"]
    assert row["t_final"] == pytest.approx(ref["t_final"], rel=1e-12)
    assert row["mise"] == pytest.approx(ref["mise"], rel=1e-9)
    for key in ("rms_error", "max_abs_error", "max_abs_torque", "rms_torque", "max_abs_joint_torque"):
        np.testing.assert_allclose(row[key], ref[key], rtol=1e-9, err_msg=key)


def test_batch_rows_equal_one_by_one_simulation():
    """Every row equals flexjoint.results.metrics.summary of the same run simulated alone, for model-based,
    adaptive and diverging controllers under the conditions (noise falls back to the Python loop)."""
    scenarios = [_scenario(c, k, 0.3) for c, k in CASES]
    rows = run_batch(scenarios, chunk=4)
    assert len(rows) == len(CASES)
    for (ctrl, cond), sc, row in zip(CASES, scenarios, rows):
        ref = summary(simulate(sc))
        _assert_row_matches(row, ref)
        assert row["loop"] == ("python" if cond == "noise" else "compiled-batch"), (ctrl, cond)
        assert row["wall_time"] >= 0
    dafc = rows[CASES.index(("dafc-comp", "nominal"))]
    assert dafc["status"].startswith("diverged at t=")  # a diverging run is a row; the others ran
    assert all(r["status"] == "ok" for r, case in zip(rows, CASES) if case[0] != "dafc-comp")


def test_batch_of_variants_is_in_order_and_independent_of_chunking_and_threads():
    rng = np.random.default_rng(7)
    scenarios = [load_scenario("paper-sim1", {"simulation.t_final": 0.2, "drive.K": float(k),
                                              "arm.links.2.mass": float(m)})
                 for k, m in zip(1.5e4 * rng.uniform(0.8, 1.2, 6), 3.0 * rng.uniform(0.8, 1.2, 6))]
    one = run_batch(scenarios, chunk=1, threads=1)
    many = list(iter_batch(iter(scenarios), chunk=4))
    assert [r["mise"] for r in one] == [r["mise"] for r in many]
    assert len({r["mise"] for r in one}) == 6
    _assert_row_matches(many[3], summary(simulate(scenarios[3])))


def test_chunk_must_be_positive():
    with pytest.raises(ValueError, match="chunk"):
        list(iter_batch([], chunk=0))


def test_runs_without_a_compiled_form_fall_back_to_the_python_loop():
    sc = load_scenario("paper-sim1", {"simulation.t_final": 0.01, "simulation.solver": "RK45",
                                      "arm.links.1.mass": 1.0})
    row = run_batch([sc])[0]
    assert row["loop"] == "python" and row["status"] == "ok" and math.isfinite(row["mise"])


def test_batch_rows_equal_the_run_alone_to_rounding():
    """The code depends on the structure alone and a run alone uses the lanes' arithmetic, so a
    batch row and the run simulated alone follow the same states; their metrics differ only in
    the order of the sums (accumulated during the run, or by numpy from the stored samples)."""
    for name in ("fl-comp", "efl"):
        scenarios = [_scenario(name, "nominal", 0.2, **{"drive.K": k}) for k in (1.4e4, 1.5e4, 1.6e4)]
        for row, sc in zip(run_batch(scenarios), scenarios):
            alone = summary(simulate(sc))
            assert row["status"] == alone["status"] == "ok"
            assert row["mise"] == pytest.approx(alone["mise"], rel=1e-12, abs=0)
            for key in ("rms_error", "max_abs_error", "max_abs_torque", "rms_torque", "max_abs_joint_torque"):
                np.testing.assert_allclose(row[key], alone[key], rtol=1e-12, atol=0, err_msg=key)

"""The calibrated scenarios of docs/calibration.md reproduce what the study says they do."""

import pytest

import flexjoint

PAPER_MISE = {"paper-sim1-calibrated": 1.057e-5, "paper-sim2-calibrated": 2.22e-5}


@pytest.mark.parametrize("name", sorted(PAPER_MISE))
def test_calibrated_scenario_reproduces_the_paper_within_a_factor_2(name):
    sc = flexjoint.load_scenario(name)
    assert (sc.drive.K, sc.drive.J, sc.drive.r, sc.drive.B) == (1e6, 2e-3, 0.015, 1e-3)
    assert "docs/calibration.md" in sc.provenance["calibration"]
    res = flexjoint.simulate(sc)
    assert res.status == "ok"
    ratio = res.metrics["mise"] / PAPER_MISE[name]
    assert 0.5 <= ratio <= 2.0, ratio
    assert -4.0 <= res.tau.min() and res.tau.max() <= 6.0, (res.tau.min(), res.tau.max())


def test_calibration_report_matches_its_scenarios():
    from pathlib import Path

    text = (Path(__file__).parents[1] / "docs" / "calibration.md").read_text()
    for name in PAPER_MISE:
        sc = flexjoint.load_scenario(name)
        q = sc.controller.Q
        assert f"Q = diag({q[0][0]:g}, {q[1][1]:g})" in text, name
    assert "K = 1e+06 N m/rad, J = 0.002 kg m^2, r = 0.015" in text

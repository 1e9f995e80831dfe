"""flexjoint compare: the controllers x conditions matrix, its table, report and figures."""

import csv

import numpy as np
import pytest
from click.testing import CliRunner

from flexjoint.cli.main import main
from flexjoint.studies.compare import compare, conditions, controllers, plan, select
from flexjoint.util.errors import InputError


def test_every_named_controller_and_condition_validates():
    """Each controller under each condition is a valid scenario (checked before anything runs);
    on an electric scenario the torque laws run under the current loop, and the electric-only
    entries are refused on a torque-driven one."""
    from flexjoint.studies.compare import applicable

    ctrls, conds = applicable(controllers(), False), applicable(conditions(), False)
    runs = plan("paper-sim1", ctrls, conds)
    assert len(runs) == len(ctrls) * len(conds) and "voltage" not in ctrls and "supply-24v" not in conds
    electric = plan("paper-sim1-electric", ["fl-comp", "voltage"], ["nominal", "supply-24v", "L-x10", "R+30"])
    kinds = {dict(r.overrides)["controller"]["kind"] for r in electric}
    assert kinds == {"fl+compensator+current", "voltage"}
    r30 = dict(next(r for r in electric if r.condition == "R+30").overrides)
    assert r30["drive.R"] == pytest.approx(1.6 * 1.3) and r30["model_error.R"] == pytest.approx(1 / 1.3)
    with pytest.raises(InputError, match="--controllers: 'voltage' needs an electric drive"):
        plan("paper-sim1", ["voltage"], ["nominal"])
    with pytest.raises(InputError, match="--conditions: 'saturation' is for torque-driven arms"):
        plan("paper-sim1-electric", ["fl"], ["saturation"])


def test_select():
    assert select("all", controllers(), "--controllers", []) == list(controllers())  # the CLI filters by drive
    assert select(None, conditions(), "--conditions", ["nominal"]) == ["nominal"]
    assert select("fl, efl,fl", controllers(), "--controllers", []) == ["fl", "efl"]
    with pytest.raises(InputError, match="--conditions: unknown name 'windy'"):
        select("nominal,windy", conditions(), "--conditions", [])


def test_matrix_with_a_diverging_run(tmp_path):
    report = compare("paper-sim1", ["fl", "dafc-comp"], ["nominal", "noise"], tmp_path,
                     overrides={"simulation.t_final": 0.3}, jobs=2)
    with open(tmp_path / "comparison.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["controller"], r["condition"]) for r in rows] == [
        ("fl", "nominal"), ("dafc-comp", "nominal"), ("fl", "noise"), ("dafc-comp", "noise")]
    assert set(rows[0]) >= {"mise", "max_abs_e_1", "max_abs_e_3", "max_abs_tau_1", "max_abs_tau_3", "status"}
    by = {(r["controller"], r["condition"]): r for r in rows}
    assert by[("fl", "nominal")]["status"] == "ok" and float(by[("fl", "nominal")]["mise"]) < 1e-6
    assert by[("dafc-comp", "nominal")]["status"].startswith("diverged at t=")  # recorded, the rest ran
    assert by[("fl", "noise")]["status"] == "ok"
    text = report.read_text()
    assert report == tmp_path / "COMPARISON.md"
    assert "| fl |" in text and "diverged" in text and "## Findings" in text
    assert "**dafc-comp** stays stable and tracks in 0/2 conditions" in text
    assert "The paper's scheme **dafc-comp** fails under nominal, noise." in text
    for name in ("overlay-nominal.png", "overlay-noise.png", "mise-map.png"):
        assert (tmp_path / "figures" / name).stat().st_size > 1000
        assert f"figures/{name}" in text


def test_cli_compare_and_help(tmp_path):
    res = CliRunner().invoke(main, ["compare", "--help"])
    assert res.exit_code == 0
    for name in list(controllers()) + list(conditions()) + ["all"]:
        assert name in res.output
    out = tmp_path / "cmp"
    res = CliRunner().invoke(main, ["compare", "paper-sim1", "--controllers", "sp", "--out", str(out), "--jobs", "1",
                                    "--set", "simulation.t_final=0.2", "--report", str(tmp_path / "r.md")])
    assert res.exit_code == 0, res.output
    assert "sp" in res.output and "nominal" in res.output
    text = (tmp_path / "r.md").read_text()
    assert "](cmp/figures/overlay-nominal.png)" in text  # links relative to the report
    assert "--report" in text and "simulation.t_final=0.2" in text


def test_findings_tell_diverged_lost_and_rescued_apart():
    from flexjoint.studies.compare_report import findings

    def row(c, k, status="ok", e=0.01, mise=1e-6):
        return {"controller": c, "condition": k, "status": status, "max_abs_error": [e, e, e],
                "max_abs_torque": [1.0, 2.0, 3.0], "mise": mise}

    rows = [row("fl-comp", "nominal"), row("fl-comp", "noise", e=0.9, mise=0.3),
            row("fl-comp", "K1e4", status="diverged at t=1 s (x)"),
            row("fl-comp-sigma", "nominal", mise=2e-6), row("fl-comp-sigma", "noise", mise=1e-5),
            row("fl-comp-sigma", "K1e4", status="diverged at t=2 s (x)")]
    text = findings(rows, ["fl-comp", "fl-comp-sigma"], ["nominal", "noise", "K1e4"])
    assert ("**fl-comp** stays stable and tracks in 1/3 conditions; it stays bounded but loses tracking "
            "(max |e| > 0.5 rad) under noise; it diverges under K1e4.") in text
    assert "The paper's scheme **fl-comp** fails under noise, K1e4." in text
    assert "Under **noise** the lowest MISE is **fl-comp-sigma** (1.00e-05 rad^2) at a peak |tau_m| of 3.00 N m." in text
    assert any(t.startswith("**fl-comp-sigma** against fl-comp: rescues noise; both fail under K1e4") for t in text)
    # a robot with effort limits: the peak link-side torque is given as a share of the limit
    limited = [{**r, "max_abs_joint_torque": [10.0, 60.0, 3.0], "effort": [87.0, 87.0, 12.0]} for r in rows]
    text = findings(limited, ["fl-comp", "fl-comp-sigma"], ["nominal", "noise", "K1e4"])
    assert ("Under **noise** the lowest MISE is **fl-comp-sigma** (1.00e-05 rad^2) at a peak |tau_m| of 3.00 N m "
            "(link-side joint torque up to 69% of joint 2's effort limit).") in text


def test_a_numerical_failure_is_a_row_not_a_crash(monkeypatch):
    import flexjoint.scenario.api
    from flexjoint.studies import compare as cmp

    def broken(scenario):
        raise np.linalg.LinAlgError("Singular matrix")

    monkeypatch.setattr(flexjoint.scenario.api, "simulate", broken)
    row = cmp.execute(cmp.plan("paper-sim1", ["fl"], ["nominal"])[0])
    assert row["status"] == "failed (LinAlgError: Singular matrix)" and np.isnan(row["mise"])

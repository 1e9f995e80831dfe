"""flexjoint tune-compare (issue 21, point 4): every controller tuned with the same budget on the
same conditions, then judged at typed and tuned gains on conditions it was not tuned on."""

import pytest
from click.testing import CliRunner

pytest.importorskip("optuna")

from flexjoint.cli.main import main  # noqa: E402
from flexjoint.studies.fair_report import lost, score  # noqa: E402

SETS = ["--set", "simulation.t_final=0.5", "--set", "reference.duration=2"]


def test_every_controller_gets_the_same_study_and_is_judged_on_held_out_conditions(tmp_path):
    out = tmp_path / "fair"
    # seed 3: fl's 4 trials all break the torque limit, fl-comp finds feasible gains
    res = CliRunner().invoke(main, ["tune-compare", "paper-sim1", "--out", str(out), "--trials", "4", "--seed", "3",
                                    "--controllers", "fl,fl-comp", "--train", "nominal,model+20", "--test",
                                    "payload,noise", "--limit", "max_abs_torque<=20", "--batch", "4", "--quiet", *SETS])
    assert res.exit_code == 0, res.output
    lines = [line for line in res.output.splitlines() if not line.startswith("flexjoint: ")]  # notices
    assert lines[lines.index("fl: tuning kp, kd over nominal, model+20 (4 trials)") + 1] == "  no feasible trial in 4"
    report = (out / "FAIR.md").read_text()
    for name in ("fl", "fl-comp"):
        assert (out / name / "TUNING.md").exists() and f"| {name} | typed |" in report
    assert not (out / "fl" / "best.toml").exists() and "| fl | tuned | no feasible trial | — |" in report
    assert (out / "fl-comp" / "best.toml").exists() and "| fl-comp | tuned | 2.81e-07 |" in report
    import json

    records = [json.loads((out / n / "tune.json").read_text()) for n in ("fl", "fl-comp")]
    same = ("sampler", "seed", "objective", "aggregate", "cases", "limits", "batch")
    assert all(records[0][k] == records[1][k] for k in same)  # the same rules for both
    assert records[0]["params"] == ["controller.kp=loguniform(10,100000)", "controller.kd=loguniform(0.5,1000)"]
    assert "| nominal (train) | model+20 (train) | payload | noise |" in report
    assert "does the compensator help?** Not answered: fl found no feasible gains." in report
    assert "most robust on the held-out conditions?** fl-comp" in report
    assert "| fl-comp | `controller.gamma` | [100, 10, 10] |" in report


def test_scores_count_a_lost_run_as_infinite():
    ok = {"status": "ok", "mise": 1e-4, "max_abs_error": [0.01, 0.02, 0.01]}
    far = {"status": "ok", "mise": 0.3, "max_abs_error": [0.1, 0.9, 0.1]}
    gone = {"status": "diverged at t=1 s (...)", "mise": 0.1, "max_abs_error": [1.0, 2.0, 3.0]}
    assert not lost(ok) and lost(far) and lost(gone)
    assert score([ok, ok], "max") == 1e-4 and score([ok, far], "max") == float("inf")
    assert score([ok, gone], "mean") == float("inf")


@pytest.mark.parametrize("args,text", [
    (["--controllers", "fl,nope"], "--controllers: unknown controller 'nope'"),
    (["--controllers", "fl", "--train", "nominal", "--test", "nominal"], "--test: 'nominal' is a training condition"),
    (["--controllers", "fl", "--test", "windy"], "--test: unknown condition 'windy'"),
    (["--controllers", "fl", "--train", "noise", "--test", "payload"], "--train: 'noise' adds measurement noise"),
])
def test_bad_input_is_one_line(tmp_path, args, text):
    res = CliRunner().invoke(main, ["tune-compare", "paper-sim1", "--out", str(tmp_path / "f"), "--trials", "2",
                                    "--quiet", *SETS, *args])
    assert res.exit_code == 2, res.output
    errors = [ln for ln in res.output.splitlines() if ln.startswith("flexjoint: error")]
    assert len(errors) == 1 and text in errors[0], res.output


def test_when_both_tuned_laws_lose_a_condition_the_answer_compares_the_ones_both_hold():
    from types import SimpleNamespace

    from flexjoint.studies.fair_report import findings

    def rows(**mise):
        return {c: {"status": "ok" if m < 1 else "diverged at t=1 s (x)", "mise": m, "max_abs_error": [0.01]}
                for c, m in mise.items()}

    test = ["payload", "zoh-1khz", "noise"]
    entries = [SimpleNamespace(name="fl", tuned=rows(payload=2e-7, **{"zoh-1khz": 5.0}, noise=1e-7),
                               result=SimpleNamespace(best_params={})),
               SimpleNamespace(name="fl-comp", tuned=rows(payload=1e-7, **{"zoh-1khz": 5.0}, noise=3e-7),
                               result=SimpleNamespace(best_params={"controller.gamma": 0.5}))]
    inf = float("inf")
    text = "\n".join(findings(entries, {("fl", "tuned"): (1e-8, inf), ("fl-comp", "tuned"): (2e-8, inf)},
                              ["nominal"], test))
    assert ("Neither holds every held-out condition: tuned fl-comp loses `zoh-1khz`, tuned fl `zoh-1khz`. "
            "On the 2 both hold, no: fl-comp 3e-07 against fl 2e-07 (1.5x)") in text
    assert "fl-comp is better under `payload` and worse or tied under `zoh-1khz`, `noise`." in text

"""flexjoint tune (issue 21): search spaces, scenario sets, objectives and limits; seeded studies
are bitwise reproducible on any threads or backend and across Ctrl-C and kill -9; the outputs a
user acts on; bad input is one line."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time

import pytest
from click.testing import CliRunner

pytest.importorskip("optuna")

from flexjoint import load_scenario
from flexjoint import simulate  # noqa: E402
from flexjoint.cli.main import main  # noqa: E402
from flexjoint.util.errors import InputError  # noqa: E402
from flexjoint.studies.tune import tune  # noqa: E402
from flexjoint.studies.tune.objective import Limit, Objective  # noqa: E402
from flexjoint.studies.tune.space import overrides, parse_param  # noqa: E402
from flexjoint.studies.tune.study import LOST, result  # noqa: E402

SHORT = {"simulation.t_final": 0.5, "reference.duration": 2.0}  # the first quarter of a 2 s move
PARAMS = ["controller.kp=loguniform(50,1000)", "controller.kd=loguniform(1,50)"]


def _trials(result):
    return [(t.number, t.params, t.value, t.state.name) for t in result.study.get_trials(deepcopy=False)]


def test_space_keys_factors_and_joints():
    resolved = load_scenario("paper-sim1").model_dump()  # gamma = [100, 10, 10]
    params = [parse_param("controller.gamma=loguniform(0.1,10)*"), parse_param("controller.kp=uniform(1,2)*"),
              parse_param("drive.K.2=loguniform(1e3,1e5)"), parse_param("drive.J.3=uniform(0.5,2)*"),
              parse_param("arm.links.2.mass=uniform(1,4)")]
    got = overrides(params, {"controller.gamma": 2.0, "controller.kp": 1.5, "drive.K.2": 2e4, "drive.J.3": 0.5,
                             "arm.links.2.mass": 3.5}, resolved, 3)
    assert got["controller.gamma"] == [200.0, 20.0, 20.0]
    assert got["controller.kp"] == 300.0
    assert got["drive.K"] == [1.5e4, 2e4, 1.5e4]  # one joint; the others keep the scenario's value
    assert got["drive.J"] == [2e-4, 2e-4, 1e-4]
    assert got["arm.links.2.mass"] == 3.5  # a link index is part of the key
    assert parse_param("controller.kp=int(1,9)").distribution().high == 9
    assert parse_param("simulation.control_rate=choice(500, 1000)").args == (500, 1000)


def test_objective_aggregates_and_penalties():
    rows = [{"mise": v, "status": "ok", "t_end": 1.0} for v in (1.0, 2.0, 3.0, 10.0)]
    assert Objective.parse("mise", "mean", 3, False).value(rows) == 4.0
    assert Objective.parse("mise", "max", 3, False).value(rows) == 10.0
    assert Objective.parse("mise", "cvar:0.5", 3, False).value(rows) == 6.5  # the worst half
    early = {"mise": 0.1, "status": "diverged at t=0.25 s (|state| > max)", "t_end": 1.0}
    late = {"mise": 0.1, "status": "diverged at t=0.75 s (|state| > max)", "t_end": 1.0}
    refused = {"mise": math.nan, "status": "invalid (simulation.dt: ...)"}
    goal = Objective.parse("mise", "mean", 3, False)
    assert goal.run_value(early) == 1.75e6 and goal.run_value(late) == 1.25e6 and goal.run_value(refused) == 2e6
    joint = Objective.parse("max_abs_error.2", "mean", 3, False)
    assert joint.run_value({"max_abs_error": [1.0, 5.0, 2.0], "status": "ok"}) == 5.0
    limit = Limit("max_abs_torque", (6.5, 6.5, 6.5))
    assert limit.violation([{"max_abs_torque": [1.0, 6.5, 2.0]}]) == 0.0
    assert limit.violation([{"max_abs_torque": [1.0, 13.0, 2.0]}]) == pytest.approx(1.0)
    assert limit.violation([{"status": "invalid (...)"}]) == 1.0


def test_a_seeded_study_is_the_same_on_one_or_two_threads(tmp_path):
    one = tune("paper-sim1", tmp_path / "one", PARAMS, 12, seed=3, sets=SHORT, over=["nominal", "model+20"],
               batch=4, threads=1)
    two = tune("paper-sim1", tmp_path / "two", PARAMS, 12, seed=3, sets=SHORT, over=["nominal", "model+20"],
               batch=4, threads=2)
    other = tune("paper-sim1", tmp_path / "other", PARAMS, 12, seed=4, sets=SHORT, over=["nominal", "model+20"],
                 batch=4)
    assert _trials(one) == _trials(two)  # parameters and objectives, to the bit
    assert one.best_params == two.best_params and one.best_value == two.best_value
    assert _trials(one) != _trials(other)
    assert one.trials == 12 and one.runs == 24


def test_extending_and_resuming_give_the_study_run_at_once(tmp_path):
    whole = tune("paper-sim1", tmp_path / "whole", PARAMS, 16, seed=5, sets=SHORT, batch=4)
    part = tune("paper-sim1", tmp_path / "part", PARAMS, 8, seed=5, sets=SHORT, batch=4)
    assert _trials(part) == _trials(whole)[:8]
    again = tune("paper-sim1", tmp_path / "part", PARAMS, 8, seed=5, sets=SHORT, batch=4)
    assert again.runs == 0  # nothing left to run
    more = tune("paper-sim1", tmp_path / "part", PARAMS, 16, seed=5, sets=SHORT, batch=4)
    assert _trials(more) == _trials(whole) and more.best_value == whole.best_value
    with pytest.raises(InputError, match="holds a study with a different seed"):
        tune("paper-sim1", tmp_path / "part", PARAMS, 16, seed=6, sets=SHORT, batch=4)


def test_outputs_a_user_can_act_on(tmp_path):
    import pyarrow.parquet as pq

    res = tune("paper-sim1", tmp_path / "t", PARAMS, 8, seed=1, sets=SHORT, over=["nominal", "dist-const"], batch=4,
               limits=["max_abs_torque<=20"])
    table = pq.read_table(tmp_path / "t" / "trials.parquet").to_pylist()
    assert len(table) == 8 and {"controller.kp", "controller.kd", "objective", "feasible", "state",
                                "nominal/mise", "dist-const/max_abs_torque.2", "nominal/status"} <= set(table[0])
    best = min((r for r in table if r["feasible"]), key=lambda r: r["objective"])
    assert best["trial"] == res.best_trial and best["objective"] == res.best_value
    # best.toml runs as it is and gives the best trial's nominal MISE (a run alone equals its row)
    sc = load_scenario(tmp_path / "t" / "best.toml")
    assert sc.controller.kp == res.best_params["controller.kp"]
    assert simulate(sc).metrics["mise"] == pytest.approx(best["nominal/mise"], rel=1e-12)
    report = (tmp_path / "t" / "TUNING.md").read_text()
    for fig in ("objective_by_trial", "objective_by_parameter", "importances", "best_against_start"):
        assert f"figures/{fig}.png" in report and (tmp_path / "t" / "figures" / f"{fig}.png").stat().st_size > 5000
    assert "| `dist-const` |" in report and "max_abs_torque <= 20" in report


def test_a_limit_makes_trials_infeasible_not_the_best(tmp_path):
    res = tune("paper-sim1", tmp_path / "t", ["controller.kp=loguniform(10,5000)"], 16, seed=2, sets=SHORT, batch=8,
               limits=["max_abs_torque<=9"])
    trials = res.study.get_trials(deepcopy=False)
    feasible = [t for t in trials if result(t)["feasible"]]
    assert 0 < len(feasible) < len(trials)
    assert all(t.constraints and max(t.constraints.values()) > 0 for t in trials if not result(t)["feasible"])
    assert res.best_trial in {t.number for t in feasible}
    assert res.best_value == min(result(t)["objective"] for t in feasible)


@pytest.mark.parametrize("sampler", ["cmaes", "random", "grid"])
def test_the_other_samplers(tmp_path, sampler):
    res = tune("paper-sim1", tmp_path / sampler, PARAMS, 8, seed=1, sets=SHORT, sampler=sampler, batch=4)
    assert res.trials == 8 and res.best_value is not None
    again = tune("paper-sim1", tmp_path / f"{sampler}2", PARAMS, 8, seed=1, sets=SHORT, sampler=sampler, batch=4)
    assert _trials(again) == _trials(res)


def test_monte_carlo_draws_are_the_same_for_every_trial(tmp_path):
    res = tune("paper-sim1", tmp_path / "mc", ["controller.kp=uniform(0.5,2)*"], 4, seed=1, sets=SHORT, batch=4,
               sample=["drive.K=uniform(0.8,1.2)*"], samples=3, over=["nominal", "model+20"])
    cases = [run["case"] for run in result(res.study.trials[0])["runs"]]
    assert cases == ["nominal/0", "nominal/1", "nominal/2", "model+20/0", "model+20/1", "model+20/2"]
    # a trial's runs on draw i of both conditions share its stiffness (common random numbers)
    record = json.loads((tmp_path / "mc" / "tune.json").read_text())["cases"]
    assert record["nominal/1"]["drive.K"] == record["model+20/1"]["drive.K"] != record["nominal/2"]["drive.K"]


@pytest.mark.parametrize("args,field,text", [
    (["--param", "controller.kpp=uniform(1,2)"], "--param controller.kpp", "unknown key"),
    (["--param", "controller.kp=uniform(2,1)"], "--param controller.kp", "non-empty range"),
    (["--param", "controller.alpha=uniform(1,2)"], "--param controller.alpha", "used only by the dafc"),
    (["--param", "drive.KK=uniform(1,2)"], "--param drive.KK", "unknown key"),
    (["--param", "controller.kp=uniform(1,2)", "--objective", "msie"], "--objective", "unknown metric 'msie'"),
    (["--param", "controller.kp=uniform(1,2)", "--over", "nominal,windy"], "--over", "unknown condition 'windy'"),
    (["--param", "controller.kp=uniform(1,2)", "--limit", "max_abs_torqe<=5"], "--limit max_abs_torqe", "unknown"),
    (["--param", "controller.kp=uniform(1,2)", "--aggregate", "median"], "--aggregate", "mean, max or cvar"),
    (["--param", "drive.K=uniform(1e4,2e4)", "--over", "K1e5"], "--param drive.K", "sets it too"),
    (["--param", "controller.kp=uniform(1,2)", "--set", "simulation.t_final=1e4", "--set", "reference.duration=1e4",
      "--trials", "100000"], "--trials", "above the limit"),
])
def test_bad_input_is_one_line_before_anything_runs(tmp_path, args, field, text):
    out = tmp_path / "t"
    argv = ["tune", "paper-sim1", "--out", str(out), *args]
    argv += [] if "--trials" in args else ["--trials", "4"]
    res = CliRunner().invoke(main, argv)
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.strip().splitlines() if not ln.startswith("flexjoint: warning")]
    assert len(lines) == 1 and lines[0].startswith(f"flexjoint: error: {field}"), res.output
    assert text in lines[0], lines[0]
    assert not (out / "study.journal").exists()


def test_a_second_tune_into_the_same_folder_is_refused(tmp_path):
    from flexjoint.util.guard import only_one

    (tmp_path / "t").mkdir()
    with only_one(tmp_path / "t", ".tune.lock", "flexjoint tune"):
        with pytest.raises(InputError, match="another flexjoint tune"):
            tune("paper-sim1", tmp_path / "t", PARAMS, 4, sets=SHORT)


def _command(out, trials, *extra):
    return [sys.executable, "-m", "flexjoint.cli.main", "tune", "paper-sim1", "--out", str(out), "--trials", str(trials),
            "--seed", "7", "--batch", "4", "--param", PARAMS[0], "--param", PARAMS[1], "--set",
            "simulation.t_final=2", "--set", "reference.duration=2", "--over", "nominal,model+20", "--quiet", *extra]


def _wait_for_trials(out, count, proc, timeout=300):
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        journal = out / "study.journal"
        if journal.exists() and journal.read_text().count('"state":1') >= count:
            return
        time.sleep(0.05)
    raise AssertionError(f"{count} trials did not finish in time")


def test_kill_9_loses_at_most_the_batch_in_flight_and_resuming_equals_the_uninterrupted_study(tmp_path):
    # a warm batch of 4 can take under 0.1 s: 24 trials leave the kill room to land mid-study
    whole = tune("paper-sim1", tmp_path / "whole", PARAMS, 24, seed=7, sets={"simulation.t_final": 2.0,
                                                                          "reference.duration": 2.0},
                 over=["nominal", "model+20"], batch=4)
    out = tmp_path / "killed"
    proc = subprocess.Popen(_command(out, 24), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _wait_for_trials(out, 4, proc)
    time.sleep(0.05)  # into the next batch, being asked or run
    proc.kill()
    proc.wait()
    import optuna

    from flexjoint.studies.tune.journal import storage

    states = [t.state.name for t in optuna.load_study(study_name="flexjoint", storage=storage(out)).trials]
    assert 4 <= states.count("COMPLETE") < 24  # killed part-way
    with open(out / "study.journal", "ab") as fh:  # and a line torn by the kill
        fh.write(b'{"op_code": 6, "worker_id": "x", "trial_id": 99, "us')
    res = subprocess.run(_command(out, 24), capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    study = optuna.load_study(study_name="flexjoint", storage=storage(out))
    assert _completed(study) == _completed(whole.study)
    lost = [t for t in study.get_trials(deepcopy=False) if t.state.name != "COMPLETE"]
    # the batch in flight (4 trials) at most: all of it when the kill struck while it was being asked
    assert len(lost) <= 4 and all(t.state.name == "FAIL" and LOST in t.user_attrs for t in lost)


def _completed(study):
    return [(t.params, t.value) for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"]


@pytest.mark.parametrize("asked", [0, 1, 3])
def test_a_batch_killed_while_it_was_asked_is_asked_again_from_its_start(tmp_path, asked):
    import optuna

    from flexjoint.studies.tune.journal import storage

    sets = {"simulation.t_final": 0.3, "reference.duration": 2.0}
    whole = tune("paper-sim1", tmp_path / "whole", PARAMS, 8, seed=3, sets=sets, batch=4)
    out = tmp_path / "killed"
    tune("paper-sim1", out, PARAMS, 4, seed=3, sets=sets, batch=4)
    study = optuna.load_study(study_name="flexjoint", storage=storage(out))
    dists = {k: v for k, v in whole.study.trials[0].distributions.items()}
    for _ in range(asked):  # what a kill leaves: trials with their parameters, no batch mark ...
        study.ask(dists)
    study.ask()  # ... and one created before its parameters were stored
    resumed = tune("paper-sim1", out, PARAMS, 8, seed=3, sets=sets, batch=4)
    assert _completed(resumed.study) == _completed(whole.study)
    states = [t.state.name for t in resumed.study.get_trials(deepcopy=False)]
    assert states == ["COMPLETE"] * 4 + ["FAIL"] * (asked + 1) + ["COMPLETE"] * 4


def test_ctrl_c_exits_130_with_every_finished_trial_stored(tmp_path):
    out = tmp_path / "t"
    proc = subprocess.Popen(_command(out, 40), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_trials(out, 4, proc)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 130, stderr
    assert stderr.strip().splitlines()[-1].startswith("flexjoint: error: interrupted:")
    import pyarrow.parquet as pq

    rows = pq.read_table(out / "trials.parquet").to_pylist()
    assert sum(r["state"] == "complete" for r in rows) >= 4
    assert (out / "TUNING.md").exists() and (out / "best.toml").exists()


def test_dask_evaluates_the_same_study(tmp_path):
    pytest.importorskip("distributed")
    local = tune("paper-sim1", tmp_path / "local", PARAMS, 8, seed=9, sets=SHORT, batch=4)
    dask = tune("paper-sim1", tmp_path / "dask", PARAMS, 8, seed=9, sets=SHORT, batch=4, backend="dask", workers=2)
    assert _trials(local) == _trials(dask)


def test_without_optuna_the_command_says_how_to_install_it(monkeypatch, tmp_path):
    import builtins

    real = builtins.__import__

    def no_optuna(name, *args, **kwargs):
        if name == "optuna" or name.startswith("optuna."):
            raise ImportError(name)
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_optuna)
    res = CliRunner().invoke(main, ["tune", "paper-sim1", "--out", str(tmp_path / "t"), "--trials", "2", "--param",
                                    PARAMS[0]])
    assert res.exit_code == 2 and "pip install 'flexjoint[tune]'" in res.output
    assert len(res.output.strip().splitlines()) == 1


def test_a_killed_dask_worker_costs_no_trial(tmp_path):
    """A study on a real cluster (a scheduler and two workers on loopback): one worker is killed
    while it runs a batch; the study finishes and equals the same study run locally."""
    distributed = pytest.importorskip("distributed")
    from test_sweep_dask import _start, _wait

    sets = {"simulation.t_final": 2.0, "reference.duration": 2.0}
    local = tune("paper-sim1", tmp_path / "local", PARAMS, 24, seed=11, sets=sets, over=["nominal", "model+20"],
                 batch=4)
    sched_file = tmp_path / "scheduler.json"
    log = open(tmp_path / "cluster.log", "w")
    procs = [_start(["distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                     "--scheduler-file", str(sched_file)], log)]
    try:
        _wait(sched_file.is_file, 60, "the scheduler file")
        address = json.loads(sched_file.read_text())["address"]
        for name in ("a", "b"):
            procs.append(_start(["distributed.cli.dask_worker", address, "--name", name, "--nthreads", "1",
                                 "--no-nanny", "--no-dashboard", "--host", "127.0.0.1"], log))
        watcher = distributed.Client(address, timeout="30s")
        _wait(lambda: len(watcher.scheduler_info()["workers"]) == 2, 120, "two workers")
        pids = watcher.run(os.getpid)
        out = tmp_path / "dask"
        proc = subprocess.Popen(_command(out, 24, "--seed", "11", "--backend", "dask", "--scheduler", address),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        _wait(lambda: (out / "study.journal").is_file() and (out / "study.journal").read_text().count('"state":1') >= 4
              and all(watcher.processing().values()), 300, "a batch on both workers")
        victim = next(w for w, tasks in watcher.processing().items() if tasks)
        os.kill(pids[victim], signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=600)
        assert proc.returncode == 0, stderr
        assert len(watcher.scheduler_info()["workers"]) == 1
        watcher.close()
    finally:
        if "proc" in locals() and proc.poll() is None:
            proc.kill()
        for p in procs:
            p.kill()
            p.wait()
        log.close()
    import optuna

    from flexjoint.studies.tune.journal import storage

    study = optuna.load_study(study_name="flexjoint", storage=storage(out))
    assert [(t.number, t.params, t.value, t.state.name) for t in study.get_trials(deepcopy=False)] == _trials(local)

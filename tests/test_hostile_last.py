"""The last hostile inputs of issue 20: each a one-line exit 2 naming the field, or accepted where
a user would expect it (NumPy values from Python, infinity as "no runaway limit")."""

import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from click.testing import CliRunner

from flexjoint import InputError, load_scenario
from flexjoint.cli.main import main

SHORT = ["--set", "simulation.t_final=0.01"]


def _one_line_exit_2(args, field, text=""):
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.strip().splitlines() if not ln.startswith("flexjoint: warning")]
    assert len(lines) == 1 and "Traceback" not in res.output, res.output
    assert lines[0].startswith(f"flexjoint: error: {field}"), lines[0]
    assert text in lines[0], lines[0]
    return lines[0]


def _scenario(tmp_path, drive_k='K = 1.5e4', name='name = "mine"'):
    path = tmp_path / "mine.toml"
    path.write_text(f'{name}\n[arm]\npreset = "paper"\n[drive]\nr = 0.04\nJ = 2e-4\nB = 1e-3\n{drive_k}\n'
                    '[controller]\nkind = "fl"\n[simulation]\ndt = 2.5e-4\nt_final = 0.01\n')
    return path


def test_a_quoted_number_stays_a_string(tmp_path):
    """A TOML string is not a number, in the file and in --set (which is parsed once)."""
    line = _one_line_exit_2(["run", str(_scenario(tmp_path, 'K = "1e5"')), "--out", str(tmp_path / "o")], "drive.K")
    assert "write it without quotes" in line
    _one_line_exit_2(["run", "paper-sim1", "--out", str(tmp_path / "o"), "--set", 'drive.K="1e5"', *SHORT], "drive.K",
                     "without quotes")
    with pytest.raises(InputError, match="drive.K"):
        load_scenario("paper-sim1", {"drive.K": '"1e5"'})
    assert load_scenario("paper-sim1", {"drive.K": "1e5"}).drive.K == 1e5  # Python: a string is TOML text


def test_a_name_must_be_text(tmp_path):
    _one_line_exit_2(["run", str(_scenario(tmp_path, name="name = 1")), "--out", str(tmp_path / "o")], "name",
                     "in quotes")
    _one_line_exit_2(["run", "paper-sim1", "--out", str(tmp_path / "o"), "--set", "name=1", *SHORT], "name")
    assert load_scenario("paper-sim1", {"name": '"1"', "simulation.t_final": 0.01}).name.startswith("1 (")


def test_a_misspelled_required_key_is_named(tmp_path):
    line = _one_line_exit_2(["run", str(_scenario(tmp_path, "Kk = 7000.0")), "--out", str(tmp_path / "o")],
                            "drive.K", "drive.Kk is not a key")
    assert "misspelling of K" in line


def test_a_control_period_longer_than_the_run(tmp_path):
    _one_line_exit_2(["run", "paper-sim1", "--out", str(tmp_path / "o"), "--set", "simulation.control_rate=10",
                      *SHORT], "simulation.control_rate", "never be sampled after t = 0")
    assert load_scenario("paper-sim1", {"simulation.control_rate": 1000.0, "simulation.t_final": 0.01})


def test_the_same_step_twice_in_a_dt_study():
    _one_line_exit_2(["dt-study", "paper-sim1", "--dt", "2.5e-4", "--dt", "2.5e-4", *SHORT], "--dt", "more than once")


def _foreign_table(out, run_id, value):
    out.mkdir(parents=True, exist_ok=True)
    (out / "runs.csv").write_text("run_id,scenario,drive.K,seed,sample,mise,status,loop,wall_time\n"
                                  f"{run_id},paper-sim1,{value},0,0,0.1,ok,compiled-batch,0.1\n")


def test_a_table_flexjoint_never_wrote_is_refused_by_sweep_and_sweep_plot(tmp_path):
    out = tmp_path / "sweep"
    _foreign_table(out, "abc", "notanumber")
    sweep = ["sweep", "paper-sim1", "--out", str(out), "--format", "csv", "--grid", "drive.K=1e4,2e4", "--quiet",
             *SHORT]
    _one_line_exit_2(sweep, "--out", "row 1 is not one flexjoint wrote (run_id 'abc'")
    _one_line_exit_2(["sweep-plot", str(out), "--x", "drive.K"], str(out / "runs.csv"), "run_id 'abc'")
    _one_line_exit_2(["sweep-summary", str(out)], str(out / "runs.csv"), "run_id 'abc'")
    # a well-formed row whose value is not the one its run had
    (out / "runs.csv").unlink()
    res = CliRunner().invoke(main, sweep)
    assert res.exit_code == 0, res.output
    text = (out / "runs.csv").read_text().splitlines()
    first = text[1].split(",")
    first[2] = "notanumber"
    (out / "runs.csv").write_text("\n".join([text[0], ",".join(first), *text[2:]]) + "\n")
    _one_line_exit_2(sweep, "--out", "holds drive.K = 'notanumber', but that run of this sweep has 10000")
    _one_line_exit_2(["sweep-plot", str(out), "--x", "drive.K"], str(out / "runs.csv"), "drew numbers for drive.K")


def test_numpy_values_from_python_are_taken_as_the_same_lists():
    short = {"simulation.t_final": 0.01}
    for value in (np.array([1e5, 1e5, 1e5]), (1e5, 1e5, 1e5), [np.float64(1e5)] * 3):
        assert load_scenario("paper-sim1", {"drive.K": value, **short}).drive.K == [1e5, 1e5, 1e5]
    for value in (np.float64(1e5), np.float32(1e5), np.array(1e5), np.int64(100000)):
        assert load_scenario("paper-sim1", {"drive.K": value, **short}).drive.K == 1e5
    sc = load_scenario("paper-sim1", {"noise.q": np.array([1e-4] * 3), "noise.seed": np.int64(3), **short})
    assert sc.noise.seed == 3 and sc.noise.q == [1e-4] * 3
    with pytest.raises(InputError, match="drive.K"):
        load_scenario("paper-sim1", {"drive.K": np.bool_(True)})


def test_a_grid_value_no_run_can_use_is_refused_before_anything_runs(tmp_path):
    out = tmp_path / "sweep"
    _one_line_exit_2(["sweep", "paper-sim1", "--out", str(out), "--set", "simulation.t_final=1e5", "--grid",
                      "simulation.dt=1e-7,2e-7", "--quiet"], "--grid simulation.dt", "above the limit of 1e+11")
    assert not out.exists()


def test_max_state_inf_means_no_runaway_limit(tmp_path):
    sc = load_scenario("paper-sim1", {"simulation.max_state": math.inf, "simulation.t_final": 0.01})
    assert sc.simulation.max_state == math.inf
    res = CliRunner().invoke(main, ["run", "paper-sim2", "--out", str(tmp_path / "o"), "--no-figures", "--set",
                                    "simulation.max_state=inf", "--set", "simulation.t_final=0.3"])
    assert res.exit_code == 3 and "non-finite state" in res.output  # the runaway still ends the run
    assert '"max_state": "inf"' in (tmp_path / "o" / "metrics.json").read_text()  # valid JSON
    with pytest.raises(InputError, match="simulation.max_state"):
        load_scenario("paper-sim1", {"simulation.max_state": math.nan})


def test_ctrl_c_in_a_dask_sweep_is_one_line(tmp_path):
    """Ctrl-C reaches the terminal's whole process group: the Dask workers leave it to the sweep,
    which stops with exit 130 and one line, and no worker prints a traceback."""
    pytest.importorskip("distributed")
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "flexjoint.cli.main", "sweep", "paper-sim1", "--out", str(out), "--sample",
           "drive.K=uniform(0.8,1.2)*", "--samples", "4000", "--set", "simulation.t_final=1", "--backend", "dask",
           "--workers", "2", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and not (out / "runs.parquet").exists():
        time.sleep(0.5)
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole group
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    lines = [ln for ln in stderr.strip().splitlines() if not ln.startswith("flexjoint: warning")]
    assert len(lines) == 1 and lines[0].startswith("flexjoint: error: interrupted:"), stderr


def test_switching_the_kind_says_which_keys_it_keeps(capsys):
    """--set controller.kind keeps the scenario's keys the new kind takes, in place of its own
    defaults: one notice line names them."""
    load_scenario("paper-sim1", {"controller.kind": "sp", "simulation.t_final": 0.01})
    err = capsys.readouterr().err
    assert "flexjoint: note: controller.kind = 'sp' keeps the scenario's controller.kp, controller.kd" in err
    load_scenario("paper-sim1", {"controller.kind": "sp", "controller.kp": 300.0, "simulation.t_final": 0.01})
    assert "controller.kp," not in capsys.readouterr().err  # an override is no kept key


def test_figures_name_the_scenario_and_what_was_varied(tmp_path):
    from flexjoint import simulate

    res = simulate(load_scenario("paper-sim1", {"simulation.t_final": 0.05}), warn=False)
    for kind in ("errors", "torques", "weights"):
        assert res.meta["scenario"] in res.plot(kind).axes[0].get_title()
    assert res.plot("errors", title="mine").axes[0].get_title() == "mine"
    from flexjoint.studies.sweep import run_sweep
    from flexjoint.studies.sweep.plot import figure, parameters
    from flexjoint.studies.sweep.store import find_table, read_table

    out = tmp_path / "s"
    run_sweep("paper-sim1", out, grid=["drive.K=1e4,2e4"], overrides={"simulation.t_final": 0.01}, quiet=True)
    rows = read_table(find_table(out))
    fig = figure(rows, parameters(rows, out), "drive.K", "mise")
    assert "varied: drive.K" in fig._suptitle.get_text() and "paper-sim1" in fig._suptitle.get_text()

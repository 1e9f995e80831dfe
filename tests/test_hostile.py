"""Hostile input (issue 13, in part): each refused where it enters, with the field named, as a
one-line exit 2 and never a traceback. The classes covered so far: non-finite values, files that
are not UTF-8 or not regular files."""

import math
from pathlib import Path

import pytest
from click.testing import CliRunner

from flexjoint import InputError, load_scenario
from flexjoint.cli.main import main


@pytest.mark.parametrize("overrides,field", [
    ({"initial.q": [math.nan, 0.0, 0.0]}, "initial.q.1"),
    ({"controller.kp": math.inf}, "controller.kp"),
    ({"disturbance.kind": "sine", "disturbance.amplitude": math.inf}, "disturbance.amplitude"),
    ({"disturbance.kind": "sine", "disturbance.frequency": math.inf}, "disturbance.frequency"),
    ({"model_error.K": math.inf}, "model_error.K"),
    ({"payload.mass": 1.0, "payload.com": [math.nan, 0.0, 0.0]}, "payload.com.1"),
    ({"simulation.t_final": math.nan}, "simulation.t_final"),
])
def test_non_finite_values_are_refused_where_they_enter(overrides, field):
    with pytest.raises(InputError) as info:
        load_scenario("paper-sim1", overrides)
    assert info.value.field == field and "finite" in str(info.value) and "\n" not in str(info.value)


def test_infinity_where_it_means_no_limit():
    assert load_scenario("paper-sim1", {"controller.weight_bound": math.inf}).controller.weight_bound == math.inf


def test_files_that_are_not_utf8_or_not_files(tmp_path):
    latin = tmp_path / "latin.toml"
    latin.write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
    with pytest.raises(InputError, match="is not UTF-8 text"):
        load_scenario(latin)
    folder = tmp_path / "x.toml"
    folder.mkdir()
    with pytest.raises(InputError, match="is not a regular file"):
        load_scenario(folder)
    for path in (latin, folder):
        res = CliRunner().invoke(main, ["run", str(path), "--out", str(tmp_path / "out")])
        assert res.exit_code == 2 and "Traceback" not in res.output
        assert len(res.output.strip().splitlines()) == 1


@pytest.mark.parametrize("overrides,field", [
    ({"drive.K": True}, "drive.K"),
    ({"noise.q": 1e-4, "noise.seed": 5.5}, "noise.seed"),
])
def test_wrong_types_are_not_converted(overrides, field):
    with pytest.raises(InputError) as info:
        load_scenario("paper-sim1", overrides)
    assert info.value.field == field


@pytest.mark.parametrize("overrides,field,text", [
    ({"simulation.t_final": 1e308}, "simulation.t_final", "RK4 steps, above the limit"),
    ({"simulation.dt": 1e-9, "simulation.t_final": 1e6}, "simulation.t_final", "1e+15 RK4 steps"),
    ({"simulation.output_dt": 1e9}, "simulation.output_dt", "longer than t_final"),
    ({"simulation.dt": 1e-7, "simulation.t_final": 1e3, "simulation.output_dt": 1e-7}, "simulation.output_dt",
     "GiB, limit 4 GiB"),
])
def test_runs_are_sized_before_they_start(overrides, field, text):
    from flexjoint import simulate

    with pytest.raises(InputError) as info:
        simulate(load_scenario("paper-sim1", overrides))
    assert info.value.field == field and text in str(info.value)


@pytest.mark.parametrize("args,text", [
    (["--grid", "drive.K=linspace(1e5,2e5,1e12)"], "above the limit of 1e+07 runs"),
    (["--grid", "drive.K=linspace(nan,2e5,3)"], "needs finite a and b"),
    (["--sample", "drive.K=uniform(0.9,1.1)*", "--samples", "1000000000000"], "above the limit of 1e+07"),
    (["--grid", "drive.K=linspace(1e4,2e4,10000)", "--grid", "drive.J=linspace(1e-4,2e-4,10000)"],
     "the design has 1e+08 runs"),
    (["--grid", "drive.K=1e4,2e4", "--seed", "-1"], "--seed"),
])
def test_sweep_designs_are_sized_before_they_start(tmp_path, args, text):
    res = CliRunner().invoke(main, ["sweep", "paper-sim1", "--out", str(tmp_path / "s"), "--quiet", *args])
    assert res.exit_code == 2 and "Traceback" not in res.output and text in res.output, res.output


@pytest.mark.parametrize("content", [b"", b"PAR1 garbage", b"\x00\x01\x02", b"abc,notanumber\n1,2\n"])
def test_sweep_and_sweep_plot_refuse_a_foreign_table(tmp_path, content):
    for name in ("runs.parquet", "runs.csv"):
        if content == b"" and name == "runs.csv":
            continue  # an empty CSV is an empty table (tests/test_sweep_plot.py): nothing to lose
        folder = tmp_path / name.replace(".", "-")
        folder.mkdir()
        (folder / name).write_bytes(content)
        for args in (["sweep-plot", str(folder), "--x", "drive.K"],
                     ["sweep", "paper-sim1", "--out", str(folder), "--grid", "drive.K=1e4,2e4", "--quiet",
                      "--format", name.split(".")[1]]):
            res = CliRunner().invoke(main, args)
            assert res.exit_code == 2 and "Traceback" not in res.output, (args, res.output)
            assert len(res.output.strip().splitlines()) == 1
        assert (folder / name).read_bytes() == content  # never overwritten
        # a sweep.json that is JSON but not an object is ignored, not a traceback
        (folder / "sweep.json").write_text("[1, 2]")
        res = CliRunner().invoke(main, ["sweep-plot", str(folder), "--x", "drive.K"])
        assert res.exit_code == 2 and "Traceback" not in res.output


def test_the_python_api_takes_a_mapping_of_dotted_keys():
    for bad in ([("drive.K", 1e4)], {1: 2.0}, "drive.K=1e4"):
        with pytest.raises(InputError) as info:
            load_scenario("paper-sim1", bad)
        assert info.value.field == "overrides"


def test_a_varied_label_is_refused_and_a_bad_grid_value_before_anything_runs(tmp_path):
    """An explicit grid value the schema refuses is bad input (exit 2, checked before any run);
    a sampled one is an invalid row (tests/test_sweep.py)."""
    res = CliRunner().invoke(main, ["sweep", "paper-sim1", "--out", str(tmp_path / "a"), "--grid", "name=a,b", "--quiet"])
    assert res.exit_code == 2 and "name: does not change a run" in res.output
    res = CliRunner().invoke(main, ["sweep", "paper-sim1", "--out", str(tmp_path / "b"), "--quiet",
                                    "--grid", "simulation.t_final=inf,0.05"])
    assert res.exit_code == 2 and "simulation.t_final: Input should be a finite number" in res.output
    assert len(res.output.strip().splitlines()) == 1


def test_an_unexpected_error_is_called_a_bug_not_a_traceback(monkeypatch):
    import flexjoint.scenario.api

    def broken(scenario):
        raise RuntimeError("boom")

    monkeypatch.setattr(flexjoint.scenario.api, "simulate", broken)
    res = CliRunner().invoke(main, ["run", "paper-sim1", "--no-figures", "--out", "/tmp/flexjoint-test-bug"])
    assert res.exit_code == 1 and "internal error (RuntimeError: boom); this is a bug" in res.output
    assert "Traceback" not in res.output


def test_a_second_sweep_into_the_same_folder_is_refused(tmp_path):
    import fcntl

    from flexjoint.studies.sweep import run_sweep

    out = tmp_path / "s"
    out.mkdir()
    with open(out / ".sweep.lock", "a+") as held:  # another sweep holding the folder
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        held.write("pid 12345")
        held.flush()
        with pytest.raises(InputError, match=r"another flexjoint sweep \(pid 12345\) is writing into"):
            run_sweep("paper-sim1", out, ["drive.K=1e4,2e4"], overrides={"simulation.t_final": 0.05}, quiet=True)
    res = run_sweep("paper-sim1", out, ["drive.K=1e4,2e4"], overrides={"simulation.t_final": 0.05}, quiet=True)
    assert res.runs == 2 and res.computed == 2


def test_a_csv_of_foreign_rows_is_refused():
    from flexjoint.studies.sweep import store

    with pytest.raises(InputError, match="no run_id column"):
        import tempfile

        with tempfile.TemporaryDirectory() as d:
            path = store.table_path(Path(d), "csv")
            path.write_text("abc,notanumber\n1,2\n")
            store.read_table(path)


def test_more_examples_of_the_issue(tmp_path):
    """run --out "" is not the current folder; a gravity of 1e300 is not an arm; dt-study at
    1e-12 s is sized before it runs; a seed that is not an integer is a usage error."""
    res = CliRunner().invoke(main, ["run", "paper-sim1", "--out", ""])
    assert res.exit_code == 2 and "--out: is empty" in res.output
    with pytest.raises(InputError, match="arm.gravity: a gravity of 1e\\+300"):
        load_scenario("paper-sim1", {"arm.gravity": [0.0, 0.0, -1e300]})
    res = CliRunner().invoke(main, ["dt-study", "paper-sim1", "--dt", "1e-12"])
    assert res.exit_code == 2 and "RK4 steps, above the limit" in res.output, res.output
    res = CliRunner().invoke(main, ["sweep", "paper-sim1", "--out", str(tmp_path), "--grid", "drive.K=1e4",
                                    "--seed", "1e23"])
    assert res.exit_code == 2 and "Traceback" not in res.output
    with pytest.raises(InputError, match="controller.f0"):
        load_scenario("paper-sim1", {"controller.f0": []})


def test_the_dask_backend_without_dask_is_one_line_exit_2(tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # as if the cluster extra were not installed
    res = CliRunner().invoke(main, ["sweep", "paper-sim1", "--out", str(tmp_path), "--grid", "drive.K=1e4,2e4",
                                    "--backend", "dask", "--quiet", "--set", "simulation.t_final=0.05"])
    assert res.exit_code == 2 and "install the cluster extra" in res.output and "Traceback" not in res.output

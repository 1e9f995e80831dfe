"""flexjoint sweep: design, run ids, the table, resuming, Ctrl-C, atomic writes, the CLI."""

import json
import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from click.testing import CliRunner

import flexjoint
from flexjoint.cli.main import main
from flexjoint.util.errors import InputError
from flexjoint.results.metrics import summary
from flexjoint.studies.sweep import read_table, run_sweep, store
from flexjoint.studies.sweep.design import lookup, make_design, parse_grid, parse_sample, run_id

SHORT = {"simulation.t_final": 0.2}


def base_dump(name="paper-sim1"):
    return flexjoint.load_scenario(name).model_dump()


# --- design ---------------------------------------------------------------------------------------

def test_grid_values_ranges_and_lists():
    assert parse_grid("drive.K=1e4,2e4") == ("drive.K", [1e4, 2e4])
    assert parse_grid("controller.gamma=[100,10,10],[50, 5, 5]") == ("controller.gamma", [[100, 10, 10], [50, 5, 5]])
    assert parse_grid("controller.kind=fl,\"fl+compensator\"") == ("controller.kind", ["fl", "fl+compensator"])
    key, values = parse_grid("drive.K=geomspace(1e4,1e6,3)")
    assert key == "drive.K" and np.allclose(values, [1e4, 1e5, 1e6])
    assert parse_grid("drive.B=linspace(0,1e-3,3)")[1] == [0.0, 5e-4, 1e-3]


@pytest.mark.parametrize("item, match", [
    ("drive.K", r"^--grid: expected key=v1,v2"),
    ("drive.K=1e4,1e4", r"^--grid drive\.K: lists the value 10000\.0 more than once"),
    ("drive.K=geomspace(0,1,3)", r"geomspace\(a,b,n\) needs a > 0"),
    ("drive.K=linspace(1,2)", r"expected linspace\(a,b,n\) with 3 numbers"),
    ("drive.K=linspace(1,2,0)", r"n must be a positive integer"),
])
def test_grid_errors(item, match):
    with pytest.raises(InputError, match=match):
        parse_grid(item)


@pytest.mark.parametrize("item, match", [
    ("drive.K=gauss(1,2)", r"^--sample: expected key=DIST with DIST one of uniform\(a,b\), loguniform"),
    ("drive.K=uniform(2,1)", r"^--sample drive\.K: uniform\(a,b\) needs a < b"),
    ("drive.K=loguniform(0,1)", r"needs 0 < a < b"),
    ("drive.K=normal(1,0)", r"needs std > 0"),
    ("drive.K=uniform(1)", r"expected uniform\(a,b\) with 2 numbers"),
])
def test_sample_errors(item, match):
    with pytest.raises(InputError, match=match):
        parse_sample(item)


def test_design_is_a_factorial_with_common_seeded_draws():
    dump = base_dump()
    grid = [parse_grid("drive.K=1e4,2e4,3e4"), parse_grid("drive.B=0,1e-3")]
    samplers = [parse_sample("drive.J=loguniform(1e-4,1e-3)"), parse_sample("controller.gamma=uniform(0.8,1.2)*")]
    design = make_design(dump, grid, samplers, samples=4, seed=7)
    assert design.keys == ("drive.K", "drive.B", "drive.J", "controller.gamma")
    assert len(design.runs) == 3 * 2 * 4 == len({r.run_id for r in design.runs})
    points = {(r.overrides["drive.K"], r.overrides["drive.B"]) for r in design.runs}
    assert len(points) == 6
    # every grid point gets the same draws; draw i depends only on (seed, i)
    by_sample = {}
    for r in design.runs:
        by_sample.setdefault(r.sample, set()).add(json.dumps([r.overrides["drive.J"], r.overrides["controller.gamma"]]))
    assert all(len(v) == 1 for v in by_sample.values()) and sorted(by_sample) == [0, 1, 2, 3]
    longer = make_design(dump, grid, samplers, samples=9, seed=7)
    assert {r.run_id for r in design.runs} <= {r.run_id for r in longer.runs}
    other_seed = make_design(dump, grid, samplers, samples=4, seed=8)
    assert not {r.run_id for r in design.runs} & {r.run_id for r in other_seed.runs}
    # a relative draw scales the scenario's own per-joint value, one factor per joint
    gammas = np.array([r.overrides["controller.gamma"] for r in longer.runs])
    factors = gammas / np.array(lookup(dump, "controller.gamma"))
    assert factors.shape[1] == 3 and np.all((factors >= 0.8) & (factors <= 1.2))
    assert np.std(factors[:, 0] - factors[:, 1]) > 0.01  # independent across joints
    js = np.array([r.overrides["drive.J"] for r in longer.runs])
    assert np.all((js >= 1e-4) & (js <= 1e-3))


def test_design_errors():
    dump = base_dump()
    with pytest.raises(InputError, match=r"^--grid: nothing to sweep"):
        make_design(dump, [], [], 0, 0)
    with pytest.raises(InputError, match=r"^--samples: --sample needs --samples N"):
        make_design(dump, [], [parse_sample("drive.K=uniform(1,2)")], 0, 0)
    with pytest.raises(InputError, match=r"^--samples: is set but nothing is sampled"):
        make_design(dump, [parse_grid("drive.K=1,2")], [], 3, 0)
    with pytest.raises(InputError, match=r"^drive\.K: is varied twice"):
        make_design(dump, [parse_grid("drive.K=1,2")], [parse_sample("drive.K=uniform(1,2)")], 2, 0)
    with pytest.raises(InputError, match=r"two runs of the design resolve to the same parameters"):
        make_design(dump, [parse_grid("drive.K=1e4,10000")], [], 0, 0)
    with pytest.raises(InputError, match=r"a relative draw \('\*'\) needs a numeric value"):
        make_design(dump, [], [parse_sample("controller.kind=uniform(1,2)*")], 1, 0)


def test_run_id_is_derived_from_the_resolved_parameters():
    dump = base_dump()
    a = run_id(dump, {"drive.K": 2e4})
    assert len(a) == 16 and int(a, 16) >= 0
    assert run_id(dump, {"drive.K": 20000}) == a  # the same value written as an integer
    assert run_id(base_dump(), {"drive.K": 2e4}) == a  # stable across loads
    assert run_id(dump, {"drive.K": 2.0000001e4}) != a
    assert run_id(dump, {"drive.K": 2e4, "drive.B": dump["drive"]["B"]}) == a  # setting the value it has
    renamed = {**dump, "name": "other", "description": "x", "provenance": {"note": "y"}}
    assert run_id(renamed, {"drive.K": 2e4}) == a  # names and provenance are not parameters


# --- running --------------------------------------------------------------------------------------

def test_rows_equal_runs_simulated_alone(tmp_path):
    res = run_sweep("paper-sim1", tmp_path, grid=["drive.K=1e4,3e4"], sample=["drive.J=uniform(0.8,1.2)*"],
                    samples=2, seed=3, overrides=SHORT, quiet=True)
    assert (res.runs, res.computed, res.skipped, res.statuses) == (4, 4, 0, {"ok": 4})
    rows = read_table(res.table)
    assert [r["sample"] for r in rows] == [0, 1, 0, 1] and {r["seed"] for r in rows} == {3}
    record = json.loads((tmp_path / "sweep.json").read_text())
    assert record["keys"] == ["drive.K", "drive.J"] and record["runs"] == 4
    for row in rows:
        sc = flexjoint.load_scenario("paper-sim1", {**SHORT, "drive.K": row["drive.K"], "drive.J": row["drive.J"]})
        alone = store.flatten(summary(flexjoint.simulate(sc)))
        assert row["status"] == alone["status"] == "ok"
        for key in ("mise", "rms_error.2", "max_abs_error.3", "max_abs_torque.1", "t_final"):
            assert row[key] == pytest.approx(alone[key], rel=1e-9, abs=1e-15), key
        assert row["loop"] == "compiled-batch" and row["wall_time"] > 0


def test_diverged_and_invalid_runs_are_rows(tmp_path):
    # paper-sim2 diverges at t = 0.134 s; a negative sampled stiffness is refused by the schema
    res = run_sweep("paper-sim2", tmp_path, sample=["drive.K=normal(1.5e4,3e4)"], samples=12, seed=0,
                    overrides={"simulation.t_final": 0.3}, fmt="csv", quiet=True)
    rows = read_table(res.table)
    assert len(rows) == 12 and res.table.name == "runs.csv"
    for row in rows:
        if row["drive.K"] <= 0:
            assert row["status"].startswith("invalid (drive.K") and math.isnan(row["mise"] or math.nan)
        else:
            assert row["status"].startswith("diverged at t=") or row["status"] == "ok"
    kinds = {r["status"].split(" ")[0] for r in rows}
    assert {"invalid", "diverged"} <= kinds, kinds


def test_resume_skips_finished_runs_and_never_duplicates(tmp_path):
    kw = dict(grid=["drive.K=1e4,2e4"], sample=["drive.B=uniform(0,2e-3)"], seed=1, overrides=SHORT, quiet=True)
    first = run_sweep("paper-sim1", tmp_path, samples=2, **kw)
    before = read_table(first.table)
    again = run_sweep("paper-sim1", tmp_path, samples=2, **kw)
    assert (again.computed, again.skipped) == (0, 4)
    assert read_table(again.table) == before
    more = run_sweep("paper-sim1", tmp_path, samples=3, **kw)
    assert (more.computed, more.skipped, more.runs) == (2, 4, 6)
    rows = read_table(more.table)
    assert len(rows) == len({r["run_id"] for r in rows}) == 6
    kept = {r["run_id"]: r for r in rows}
    assert all(kept[r["run_id"]] == r for r in before)  # finished rows are not recomputed


def test_writes_are_atomic(tmp_path, monkeypatch):
    path = tmp_path / "runs.parquet"
    store.write_table(path, [{"run_id": "a", "mise": 1.0}])
    import pyarrow.parquet as pq

    def broken(table, where, **kw):
        with open(where, "wb") as f:
            f.write(b"PAR1 half")
        raise OSError("disk full")

    monkeypatch.setattr(pq, "write_table", broken)
    with pytest.raises(OSError, match="disk full"):
        store.write_table(path, [{"run_id": "a", "mise": 1.0}, {"run_id": "b", "mise": 2.0}])
    assert store.read_table(path) == [{"run_id": "a", "mise": 1.0}]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs.parquet"]


def test_csv_round_trip_keeps_types(tmp_path):
    rows = [{"run_id": "0a", "scenario": "s", "drive.K": 1e4, "controller.gamma": "[1.0, 2.0]", "seed": 3,
             "sample": 0, "mise": math.inf, "rms_error.1": None, "status": "ok", "loop": "python", "wall_time": 0.1}]
    for fmt in store.FORMATS:
        store.write_table(tmp_path / f"runs.{fmt}", rows)
        back = store.read_table(tmp_path / f"runs.{fmt}")
        assert back == rows, fmt


# --- the command ----------------------------------------------------------------------------------

def test_cli_sweep_writes_the_table_and_reports(tmp_path):
    out = tmp_path / "s"
    args = ["sweep", "paper-sim1", "--out", str(out), "--set", "simulation.t_final=0.2",
            "--grid", "drive.K=1e4,2e4", "--format", "csv", "--quiet"]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 0, res.output
    assert "2 runs (0 already done, 2 computed; 2 ok)" in res.output and "runs.csv" in res.output
    res = CliRunner().invoke(main, args)
    assert "2 runs (2 already done, 0 computed; 2 ok)" in res.output


@pytest.mark.parametrize("extra, field", [
    (["--grid", "drive.KK=1,2"], "--grid drive.KK: unknown key; valid keys in drive: r, J, B, K"),
    (["--grid", "drive.K=-1,2"], "--grid drive.K: Input should be greater than 0 (got -1)"),
    (["--sample", "drive.K=uniform(1,2)"], "--samples: --sample needs --samples N"),
    (["--grid", "drive.K=1,2", "--backend", "local", "--scheduler", "tcp://127.0.0.1:1"],
     "--scheduler: applies only to --backend dask"),
    (["--grid", "drive.K=1,2", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--workers: starts a local"),
    (["--grid", "drive.K=1,2", "--backend", "dask", "--threads", "2"], "--threads: applies only to --backend local"),
])
def test_cli_sweep_bad_input_is_one_line_exit_2(tmp_path, extra, field):
    res = CliRunner().invoke(main, ["sweep", "paper-sim1", "--out", str(tmp_path / "o"), *extra])
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"flexjoint: error: {field}"), res.output
    assert "Traceback" not in res.output


def test_cli_sweep_refuses_a_table_of_the_other_format(tmp_path):
    store.write_table(tmp_path / "runs.parquet", [{"run_id": "x"}])
    res = CliRunner().invoke(main, ["sweep", "paper-sim1", "--out", str(tmp_path), "--grid", "drive.K=1e4,2e4",
                                    "--format", "csv", "--quiet"])
    assert res.exit_code == 2 and "already holds runs.parquet; resume it with --format parquet" in res.output


def test_missing_dask_says_how_to_install(monkeypatch):
    from flexjoint.studies.sweep import backends

    monkeypatch.setitem(sys.modules, "dask.distributed", None)
    with pytest.raises(InputError, match=r"^--backend: dask is not installed; install the cluster extra: "
                                         r"pip install 'flexjoint\[cluster\]'$"):
        backends._client(None, 2)


def _wait_for_rows(path, count, proc, timeout=600):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if path.is_file() and len(store.read_table(path)) >= count:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    raise AssertionError(f"no {count} rows in {path} after {timeout} s")


def test_ctrl_c_keeps_every_finished_run_and_a_rerun_resumes(tmp_path):
    out = tmp_path / "s"
    args = [sys.executable, "-m", "flexjoint.cli.main", "sweep", "paper-sim1", "--out", str(out),
            "--set", "simulation.t_final=1.0", "--sample", "drive.K=uniform(0.9,1.1)*", "--samples", "400",
            "--chunk", "2", "--threads", "1", "--quiet"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_rows(out / "runs.parquet", 2, proc)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, (stdout, stderr)
    assert "Traceback" not in stderr and "run the same command again to resume" in stderr
    assert stderr.strip().splitlines()[-1].startswith("flexjoint: error: interrupted: "), stderr
    rows = read_table(out / "runs.parquet")
    assert 2 <= len(rows) < 400 and all(r["status"] == "ok" for r in rows)
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]
    # resuming finishes the rest, keeps the finished rows as they were, duplicates nothing
    n_before = len(rows)
    done = subprocess.run(args, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    assert f"400 runs ({n_before} already done, {400 - n_before} computed; 400 ok)" in done.stdout
    final = read_table(out / "runs.parquet")
    assert len(final) == len({r["run_id"] for r in final}) == 400
    by_id = {r["run_id"]: r for r in final}
    assert all(by_id[r["run_id"]] == r for r in rows)


def test_a_run_refused_before_it_starts_is_a_row(tmp_path):
    # K = 1e7 with J = 5e-5 puts the stiffest mode's RK4 bound below the scenario's dt
    res = run_sweep("paper-sim1", tmp_path, grid=["drive.K=1e7,1e4", "drive.J=5e-5"], overrides=SHORT, quiet=True)
    rows = {r["drive.K"]: r for r in read_table(res.table)}
    assert rows[1e7]["status"].startswith("invalid (simulation.dt: 0.00025 s exceeds the RK4 stability bound")
    assert rows[1e4]["status"] == "ok" and res.statuses == {"invalid": 1, "ok": 1}


def test_a_key_varied_over_numbers_and_lists_is_stored_as_text(tmp_path):
    rows = [{"run_id": "a", "controller.y0": 0, "initial.preload": False},
            {"run_id": "b", "controller.y0": "[[1.0, 2.0]]", "initial.preload": True}]
    for fmt in store.FORMATS:
        store.write_table(tmp_path / f"runs.{fmt}", rows)
        back = store.read_table(tmp_path / f"runs.{fmt}")
        assert [r["controller.y0"] for r in back] == ["0.0", "[[1.0, 2.0]]"], fmt
        assert [r["initial.preload"] for r in back] == [False, True], fmt


def test_an_unreadable_table_is_refused_not_overwritten(tmp_path):
    (tmp_path / "runs.csv").write_text("something,else\n1,2\n")
    res = CliRunner().invoke(main, ["sweep", "paper-sim1", "--out", str(tmp_path), "--grid", "drive.K=1e4,2e4",
                                    "--format", "csv", "--quiet"])
    assert res.exit_code == 2 and "is not a flexjoint results table (no run_id column)" in res.output
    assert (tmp_path / "runs.csv").read_text() == "something,else\n1,2\n"


def test_progress_bar_shows_rate_and_eta_unless_quiet(tmp_path):
    args = ["sweep", "paper-sim1", "--out", str(tmp_path / "p"), "--set", "simulation.t_final=0.05",
            "--grid", "drive.K=1e4,2e4,3e4"]
    shown = CliRunner().invoke(main, args)
    assert shown.exit_code == 0, shown.output
    bar = shown.stderr.replace("\r", "\n").splitlines()
    assert any("3/3" in line and ("run/s" in line or "s/run" in line) and "<" in line for line in bar), shown.stderr
    quiet = CliRunner().invoke(main, [*args[:3], str(tmp_path / "q"), *args[4:], "--quiet"])
    assert quiet.exit_code == 0 and quiet.stderr == ""

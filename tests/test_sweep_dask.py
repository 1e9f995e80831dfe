"""The dask backend on a real cluster: a scheduler and two workers as separate processes on
loopback. One worker is killed in the middle of the sweep; the table must still equal the same
sweep run locally (same run ids, metrics to 1e-12, no row lost or duplicated)."""

import json
import math
import os
import signal
import subprocess
import sys
import time

import pytest

distributed = pytest.importorskip("distributed", reason="the cluster extra (dask[distributed]) is not installed")

from flexjoint.studies.sweep import read_table, run_sweep  # noqa: E402

SWEEP = dict(sample=["drive.K=uniform(0.8,1.2)*", "drive.J=uniform(0.8,1.2)*"], samples=400, seed=5,
             overrides={"simulation.t_final": 2.0})
METRICS = ("mise", "t_final", *(f"{m}.{j}" for m in ("rms_error", "max_abs_error", "max_abs_torque") for j in (1, 2, 3)))


def _start(args, log):
    return subprocess.Popen([sys.executable, "-m", *args], stdout=log, stderr=subprocess.STDOUT)


def _wait(predicate, timeout, what):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


@pytest.mark.slow
def test_dask_sweep_survives_a_killed_worker_and_equals_local(tmp_path):
    local = run_sweep("paper-sim1", tmp_path / "local", quiet=True, **SWEEP)  # also warms the compiled cache
    assert local.statuses == {"ok": 400}

    sched_file = tmp_path / "scheduler.json"
    log = open(tmp_path / "cluster.log", "w")
    procs = [_start(["distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                     "--scheduler-file", str(sched_file)], log)]
    try:
        _wait(sched_file.is_file, 60, "the scheduler file")
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for name in ("a", "b"):
            procs.append(_start(["distributed.cli.dask_worker", address, "--name", name, "--nthreads", "1",
                                 "--no-nanny", "--no-dashboard", "--host", "127.0.0.1"], log))
        watcher = distributed.Client(address, timeout="30s")
        _wait(lambda: len(watcher.scheduler_info()["workers"]) == 2, 120, "two workers")
        pids = watcher.run(os.getpid)  # worker address -> process id
        out = tmp_path / "dask"
        sweep = subprocess.Popen(
            [sys.executable, "-m", "flexjoint.cli.main", "sweep", "paper-sim1", "--out", str(out), "--backend", "dask",
             "--scheduler", address, "--chunk", "2", "--seed", "5", "--samples", "400", "--quiet",
             "--sample", SWEEP["sample"][0], "--sample", SWEEP["sample"][1], "--set", "simulation.t_final=2.0"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        table = out / "runs.parquet"

        def mid_sweep():
            busy = {w for w, tasks in watcher.processing().items() if tasks}
            return table.is_file() and len(read_table(table)) > 0 and len(busy) == 2

        _wait(mid_sweep, 300, "rows written while both workers are busy")
        victim = next(w for w, tasks in watcher.processing().items() if tasks)
        rows_at_kill = len(read_table(table))
        os.kill(pids[victim], signal.SIGKILL)
        stdout, stderr = sweep.communicate(timeout=600)
        assert sweep.returncode == 0, stderr
        assert rows_at_kill < 400, "the sweep had finished before the kill"
        assert list(watcher.scheduler_info()["workers"]) == [w for w in pids if w != victim]
        watcher.close()
    finally:
        if "sweep" in locals() and sweep.poll() is None:
            sweep.kill()
        for p in procs:
            p.kill()
            p.wait()
        log.close()

    assert "400 runs (0 already done, 400 computed; 400 ok)" in stdout
    got = read_table(table)
    want = read_table(local.table)
    assert len(got) == len({r["run_id"] for r in got}) == 400  # nothing lost, nothing duplicated
    assert [r["run_id"] for r in got] == [r["run_id"] for r in want]  # same ids, in design order
    by_id = {r["run_id"]: r for r in want}
    for row in got:
        ref = by_id[row["run_id"]]
        assert row["status"] == ref["status"] == "ok"
        assert row["drive.K"] == ref["drive.K"] and row["drive.J"] == ref["drive.J"]
        for m in METRICS:
            assert math.isclose(row[m], ref[m], rel_tol=1e-12, abs_tol=1e-300), (m, row[m], ref[m])


def test_workers_starts_a_local_cluster_with_the_same_rows(tmp_path):
    kw = dict(grid=["drive.K=1e4,2e4,4e4"], overrides={"simulation.t_final": 0.2}, quiet=True)
    local = read_table(run_sweep("paper-sim1", tmp_path / "local", **kw).table)
    res = run_sweep("paper-sim1", tmp_path / "dask", backend="dask", workers=2, chunk=1, **kw)
    assert res.statuses == {"ok": 3}
    got = read_table(res.table)
    assert [r["run_id"] for r in got] == [r["run_id"] for r in local]
    for a, b in zip(got, local):
        assert all(a[m] == b[m] for m in METRICS), (a, b)

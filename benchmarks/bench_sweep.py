"""Scale of ``flexjoint sweep``: a Monte Carlo on the local backend and on a two-worker Dask
cluster, against the batch engine alone, and the driver's peak memory against the run count.

- ``--runs`` (default 10000) seeded variants of paper-sim1 over ``--horizon`` s (default 1):
  K, J and the three link masses each x U(0.8, 1.2). Throughput in runs/s of
  ``flexjoint sweep`` (local backend, every core) beside :func:`flexjoint.scenario.batch.run_batch` on
  the same scenarios in this process (the engine with no sweep around it).
- The same sweep with ``--backend dask --workers 2`` (a local cluster of two single-threaded
  worker processes, started by the command): its wall time and overhead against local.
- The driver's peak RSS: each sweep runs in a child process that reports its own
  ``ru_maxrss``, at ``--runs`` / 10 and at ``--runs``, beside the size of the results table it
  holds (the rows, measured with tracemalloc).

Run: ``python benchmarks/bench_sweep.py [--runs 10000] [--horizon 1] [--skip-dask]``.
The numba cache must be warm (any earlier flexjoint run); the first call below warms it too.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SAMPLE = ["drive.K=uniform(0.8,1.2)*", "drive.J=uniform(0.8,1.2)*",
          *(f"arm.links.{i}.mass=uniform(0.8,1.2)*" for i in (1, 2, 3))]
GOAL_DASK_OVERHEAD = 0.20

CHILD = r'''
import json, resource, sys, time, tracemalloc
from flexjoint.studies.sweep import run_sweep, read_table
args = json.loads(sys.argv[1])
t0 = time.perf_counter()
res = run_sweep("paper-sim1", args["out"], sample=args["sample"], samples=args["runs"], seed=1,
                overrides={"simulation.t_final": args["horizon"]}, backend=args["backend"],
                workers=args["workers"], quiet=True)
wall = time.perf_counter() - t0
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
tracemalloc.start()
rows = read_table(res.table)
table_bytes = tracemalloc.get_traced_memory()[0]
print(json.dumps({"wall": wall, "peak": peak, "table_bytes": table_bytes, "statuses": res.statuses,
                  "computed": res.computed}))
'''


def child(out: Path, runs: int, horizon: float, backend: str = "local", workers: int | None = None) -> dict:
    arg = json.dumps({"out": str(out), "runs": runs, "horizon": horizon, "sample": SAMPLE, "backend": backend,
                      "workers": workers})
    done = subprocess.run([sys.executable, "-c", CHILD, arg], capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def engine_alone(runs: int, horizon: float) -> float:
    """runs/s of run_batch on the same scenarios, built from the same design (build time included)."""
    from flexjoint.scenario.batch import run_batch
    from flexjoint.scenario.schema import _read, load_scenario, validate_raw
    from flexjoint.studies.sweep.design import make_design, parse_sample

    over = {"simulation.t_final": horizon}
    base = load_scenario("paper-sim1", over)
    raw, _ = _read("paper-sim1")
    raw["name"] = "paper-sim1"
    design = make_design(base.model_dump(), [], [parse_sample(s) for s in SAMPLE], runs, 1)
    t0 = time.perf_counter()
    run_batch([validate_raw(raw, {**over, **run.overrides}) for run in design.runs])
    return runs / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10000)
    ap.add_argument("--horizon", type=float, default=1.0)
    ap.add_argument("--skip-dask", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        child(tmp / "warm", 4, 0.01)
        print(f"warm-up (import, cache load, 4 runs): {time.perf_counter() - t0:.1f} s")
        base_rate = engine_alone(args.runs, args.horizon)
        print(f"engine alone (run_batch, this process): {base_rate:.1f} runs/s")

        small = child(tmp / "small", args.runs // 10, args.horizon)
        local = child(tmp / "local", args.runs, args.horizon)
        rate = args.runs / local["wall"]
        print(f"local sweep: {args.runs} runs x {args.horizon:g} s in {local['wall']:.1f} s = {rate:.1f} runs/s "
              f"({rate / base_rate:.2f}x the engine alone); {local['statuses']}")
        mib = 2.0**20
        grow = (local["peak"] - small["peak"]) / mib
        table_grow = (local["table_bytes"] - small["table_bytes"]) / mib
        verdict = "met" if grow <= table_grow + 1.0 else "missed"
        print(f"driver peak RSS: {small['peak'] / mib:.0f} MiB at {args.runs // 10} runs, "
              f"{local['peak'] / mib:.0f} MiB at {args.runs} runs: {grow:+.1f} MiB, against {table_grow:+.1f} MiB "
              f"of results table in memory (growth within the table's own, +1 MiB: {verdict})")
        if not args.skip_dask:
            dask = child(tmp / "dask", args.runs, args.horizon, backend="dask", workers=2)
            over = dask["wall"] / local["wall"] - 1.0
            verdict = "met" if over <= GOAL_DASK_OVERHEAD else "missed"
            print(f"dask sweep (local cluster, 2 workers x 1 thread, cluster start included): {dask['wall']:.1f} s = "
                  f"{args.runs / dask['wall']:.1f} runs/s; overhead against local {100 * over:+.1f} % "
                  f"(goal <= {100 * GOAL_DASK_OVERHEAD:.0f} %: {verdict}); {dask['statuses']}")
            print(f"  driver peak RSS with dask: {dask['peak'] / mib:.0f} MiB")


if __name__ == "__main__":
    main()

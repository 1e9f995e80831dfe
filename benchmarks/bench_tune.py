"""The tuner's cost over the same runs through :func:`flexjoint.scenario.batch.run_batch`, in one process.

A study of ``--trials`` trials (default 500) tunes FL + compensator on paper-sim1 (kp, kd and one
gamma for every joint, TPE, batches of 8) over 4 conditions (nominal, model+20, payload,
dist-const) of ``--horizon`` seconds (default the scenario's 20 s), on every core. The baseline
is the same runs (every trial's values under every condition, read back from the finished
study) through ``run_batch`` in chunks of the same size, on the same cores: once from scenarios
built beforehand (the engine alone), once with building them timed in (what a script that
loops over gains does). Printed: both rates in runs/s, the tuner's in trials/s x runs per trial,
and the overhead ratios. Compilation happens in a warm-up study first.

Run: ``python benchmarks/bench_tune.py [--trials 500] [--horizon 20]``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numba

from flexjoint import load_scenario
from flexjoint.scenario.batch import run_batch
from flexjoint.scenario.matrices import condition_overrides
from flexjoint.studies.tune import tune

TARGET_OVERHEAD = 0.10  # issue 21: the tuner adds at most 10 % to the same runs through run_batch
PARAMS = ["controller.kp=loguniform(20,2000)", "controller.kd=loguniform(0.5,100)",
          "controller.gamma=loguniform(0.01,1000)"]
OVER = ["nominal", "model+20", "payload", "dist-const"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=500)
    ap.add_argument("--horizon", type=float, default=20.0)
    ap.add_argument("--batch", type=int, default=8)
    args = ap.parse_args()
    sets = {"simulation.t_final": args.horizon, "reference.duration": min(20.0, args.horizon)}
    print(f"threads: {numba.get_num_threads()}, cores: {os.cpu_count()}, load average: "
          f"{', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    work = Path(tempfile.mkdtemp(prefix="flexjoint-bench-tune-"))
    try:
        start = time.perf_counter()
        tune("paper-sim1", work / "warm", PARAMS, args.batch, sets={**sets, "simulation.t_final": 0.5}, over=OVER,
             batch=args.batch)
        print(f"compile + warm-up study ({args.batch} trials of 0.5 s): {time.perf_counter() - start:.1f} s")

        start = time.perf_counter()
        result = tune("paper-sim1", work / "study", PARAMS, args.trials, seed=1, sets=sets, over=OVER,
                      batch=args.batch)
        wall = time.perf_counter() - start
        runs = result.runs
        print(f"tune: {args.trials} trials x {len(OVER)} conditions x {args.horizon:g} s = {runs} runs in {wall:.1f} s: "
              f"{args.trials / wall:.3g} trials/s x {len(OVER)} = {runs / wall:.3g} runs/s "
              f"(best {result.best_value:.4g} at trial {result.best_trial})")

        base = load_scenario("paper-sim1", sets)
        cases = [condition_overrides(base, name) for name in OVER]
        trials = sorted(result.study.get_trials(deepcopy=False), key=lambda t: t.number)
        from flexjoint.studies.tune.space import overrides, parse_param

        params = [parse_param(p) for p in PARAMS]
        resolved = base.model_dump()
        wanted = [{**sets, **overrides(params, t.params, resolved, 3), **case} for t in trials for case in cases]
        start = time.perf_counter()
        scenarios = [load_scenario("paper-sim1", o) for o in wanted]
        build = time.perf_counter() - start
        start = time.perf_counter()
        chunk = args.batch * len(OVER)
        for i in range(0, len(scenarios), chunk):
            run_batch(scenarios[i:i + chunk])
        engine = time.perf_counter() - start
        print(f"run_batch, the same {len(scenarios)} runs in chunks of {chunk}: {engine:.1f} s ({len(scenarios) / engine:.3g} "
              f"runs/s); building the scenarios: {build:.1f} s ({1e3 * build / len(scenarios):.1f} ms each)")
        over_engine = wall / engine - 1.0
        over_script = wall / (engine + build) - 1.0
        print(f"tuner overhead over run_batch alone: {100 * over_engine:+.1f} % (target <= "
              f"{100 * TARGET_OVERHEAD:.0f} %); over building + run_batch: {100 * over_script:+.1f} %")
        print(f"wall time of the {args.trials}-trial, {len(OVER)}-condition study: {wall:.1f} s on "
              f"{numba.get_num_threads()} threads")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()

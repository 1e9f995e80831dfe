"""The electric plant's cost: ``paper-sim1-electric`` (armature circuits, 3 more states, the PI
current loop) against the torque-driven ``paper-sim1``, in one process, on every compiled path.

- single run, specialised code and general code (``FLEXJOINT_SPECIALISE=never``): the loop's
  wall time (``meta["wall_time"]``) over its RK4 steps, 2 s, best of ``--repeat``;
- batch, metrics only (specialised SIMD lanes): ``--runs`` variants (R or K x U(0.9, 1.1)) over
  1 s, warm; runs per second.

Run: ``python benchmarks/bench_electric.py [--repeat 3] [--runs 1000]``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from flexjoint import load_scenario
from flexjoint import simulate
from flexjoint.scenario.batch import run_batch

PAIR = ("paper-sim1", "paper-sim1-electric")


def per_step(name: str, repeat: int, mode: str) -> tuple[float, str]:
    os.environ["FLEXJOINT_SPECIALISE"] = mode
    try:
        sc = load_scenario(name, {"simulation.t_final": 2.0})
        simulate(load_scenario(name, {"simulation.t_final": 0.01}))  # compile / load
        walls, code = [], ""
        for _ in range(repeat):
            res = simulate(sc)
            walls.append(res.meta["wall_time"] / res.meta["steps"])
            code = res.meta["code"]
        return min(walls), code
    finally:
        os.environ.pop("FLEXJOINT_SPECIALISE", None)


def batch_rate(name: str, runs: int, seed: int) -> float:
    rng = np.random.default_rng(seed)
    key = "drive.R" if "electric" in name else "drive.K"
    base = float(load_scenario(name).model_dump()["drive"][key.split(".")[1]])
    scenarios = [load_scenario(name, {"simulation.t_final": 1.0, key: base * float(rng.uniform(0.9, 1.1))})
                 for _ in range(runs)]
    run_batch(scenarios[:16])
    start = time.perf_counter()
    rows = run_batch(scenarios)
    wall = time.perf_counter() - start
    assert all(r["status"] == "ok" for r in rows)
    return runs / wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--runs", type=int, default=1000)
    args = ap.parse_args()
    for mode in ("auto", "never"):
        (torque, code_t), (electric, code_e) = (per_step(n, args.repeat, mode) for n in PAIR)
        print(f"single run, {code_t}/{code_e} code: paper-sim1 {torque * 1e6:.3f} us/step, paper-sim1-electric "
              f"{electric * 1e6:.3f} us/step, ratio {electric / torque:.2f}", flush=True)
    torque, electric = (batch_rate(n, args.runs, 0) for n in PAIR)
    print(f"batch of {args.runs} x 1 s (SIMD lanes): paper-sim1 {torque:.1f} runs/s, paper-sim1-electric "
          f"{electric:.1f} runs/s, cost ratio {torque / electric:.2f}")


if __name__ == "__main__":
    main()

"""The law's cost per step inside flexjoint's compiled simulation, for the README beside the C
harness's per-call time.

Three compiled runs of the same scenario, timed in this process (best of ``--repeat``):

- continuous control (the default): every RK4 step evaluates law + plant 4 times;
- the plant alone: control sampled once per run (``control_rate = 1 / t_final``), so every
  step evaluates the plant 4 times with the input held;
- the law's share of a step is the difference, and one evaluation a quarter of it.

    python examples/export/compiled_cost.py [SCENARIO] [--t-final 20] [--repeat 5]
"""

from __future__ import annotations

import argparse
import time

from flexjoint import load_scenario
from flexjoint import simulate


def per_step(name: str, t_final: float, repeat: int, **sets) -> float:
    sc = load_scenario(name, {"simulation.t_final": t_final, **sets})
    simulate(sc, warn=False)  # compiled and cached before the timing
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        run = simulate(sc, warn=False)
        best = min(best, time.perf_counter() - start)
    return best / run.meta["steps"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="paper-sim1")
    ap.add_argument("--t-final", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    full = per_step(args.scenario, args.t_final, args.repeat)
    plant = per_step(args.scenario, args.t_final, args.repeat, **{"simulation.control_rate": 1.0 / args.t_final})
    law = full - plant
    print(f"{args.scenario}: compiled RK4 step {1e9 * full:.0f} ns (law + plant, 4 evaluations each); "
          f"plant alone {1e9 * plant:.0f} ns; the law {1e9 * law:.0f} ns per step, {1e9 * law / 4:.0f} ns per "
          "evaluation")


if __name__ == "__main__":
    main()

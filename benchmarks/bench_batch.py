"""Batches of paper-sim1 variants through :func:`flexjoint.scenario.batch.run_batch`, metrics only.

- ``--runs`` variants (default 1000) of paper-sim1 over its full 20 s: every link mass and the
  joint stiffness K scaled by independent factors uniform in [0.8, 1.2] (``--seed``), on all
  cores. Compilation and warm-up are timed apart; building the scenarios is timed apart too.
  The baseline printed beside it is the same runs one by one through ``flexjoint.simulate``
  (time series kept), measured on a few runs in this process.
- Linearity: wall time against batch size (fixed horizon) and against horizon (fixed batch),
  with the fitted slope and R^2 of a straight line.

Run: ``python benchmarks/bench_batch.py [--runs 1000] [--horizon 20] [--seed 0]``.
"""

from __future__ import annotations

import argparse
import os
import time

import numba
import numpy as np

from flexjoint import load_scenario
from flexjoint import simulate
from flexjoint.scenario.batch import run_batch
from flexjoint.engine.specialised.lanes import LANES

TARGET_1000 = 30.0  # s wall for 1000 runs of paper-sim1 on 2 cores (issue 4)


def variants(count: int, seed: int, horizon: float) -> list:
    """``count`` seeded variants of paper-sim1: link masses and K each x U(0.8, 1.2)."""
    base = load_scenario("paper-sim1")
    masses = [ln.mass for ln in base.arm.links]
    k_nominal = float(np.mean(base.drive.K))
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        f = rng.uniform(0.8, 1.2, len(masses) + 1)
        out.append(load_scenario("paper-sim1", {"simulation.t_final": horizon, "drive.K": k_nominal * float(f[-1]),
                                                **{f"arm.links.{i + 1}.mass": float(m * f[i])
                                                   for i, m in enumerate(masses)}}))
    return out


def timed_batch(scenarios: list) -> tuple[float, list]:
    start = time.perf_counter()
    rows = run_batch(scenarios)
    return time.perf_counter() - start, rows


def fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    slope, intercept = np.polyfit(x, y, 1)
    resid = y - (slope * x + intercept)
    return slope, intercept, 1.0 - resid.var() / y.var()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--horizon", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    # the short runs of the linearity fits would otherwise take the general loop (auto mode)
    os.environ.setdefault("FLEXJOINT_SPECIALISE", "always")
    print(f"threads: {numba.get_num_threads()}, FLEXJOINT_SPECIALISE={os.environ['FLEXJOINT_SPECIALISE']}")

    # as many runs as the SIMD lanes, so what the timed batch runs is compiled here
    warm = 1.0
    start = time.perf_counter()
    run_batch(variants(LANES, args.seed + 1, warm))
    print(f"compile + warm-up (first batch, {LANES} runs of {warm:g} s): {time.perf_counter() - start:.2f} s")

    start = time.perf_counter()
    scenarios = variants(args.runs, args.seed, args.horizon)
    build = time.perf_counter() - start
    wall, rows = timed_batch(scenarios)
    ok = sum(r["status"] == "ok" for r in rows)
    mise = np.array([r["mise"] for r in rows if r["status"] == "ok"])
    per_run = wall / args.runs
    print(f"batch: {args.runs} paper-sim1 variants x {args.horizon:g} s: {wall:.2f} s wall "
          f"({per_run * 1e3:.1f} ms per run, {args.runs / wall:.1f} runs/s), scenarios built in {build:.2f} s")
    print(f"  {ok}/{args.runs} ok; MISE median {np.median(mise):.3e}, range {mise.min():.3e} .. {mise.max():.3e}")
    if args.runs == 1000 and args.horizon == 20.0:
        verdict = "met" if wall + build <= TARGET_1000 else f"missed by {(wall + build) / TARGET_1000:.1f}x"
        print(f"  target <= {TARGET_1000:g} s for 1000 runs incl. building them: {wall + build:.2f} s, {verdict}")

    few = scenarios[:3]
    start = time.perf_counter()
    for sc in few:
        simulate(sc)
    one = (time.perf_counter() - start) / len(few)
    print(f"one by one (flexjoint.simulate, time series kept), measured on {len(few)} runs: {one * 1e3:.1f} ms per run; "
          f"the batch is {one / per_run:.2f}x faster per run")

    sizes = np.array([25, 50, 100, 200])
    walls = np.array([timed_batch(variants(int(b), args.seed, 2.0))[0] for b in sizes])
    slope, icpt, r2 = fit(sizes, walls)
    print("linearity in batch size (2 s horizon): " + ", ".join(f"{b}: {w:.2f} s" for b, w in zip(sizes, walls)))
    print(f"  fitted slope {slope * 1e3:.2f} ms per run, intercept {icpt:.3f} s, R^2 {r2:.4f}")
    horizons = np.array([0.5, 1.0, 2.0, 4.0])
    walls = np.array([timed_batch(variants(50, args.seed, float(h)))[0] for h in horizons])
    slope, icpt, r2 = fit(horizons, walls)
    print("linearity in horizon (50 runs): " + ", ".join(f"{h:g} s: {w:.2f} s" for h, w in zip(horizons, walls)))
    print(f"  fitted slope {slope:.3f} s wall per simulated s, intercept {icpt:.3f} s, R^2 {r2:.4f}")


if __name__ == "__main__":
    main()

"""The C lanes against numba's lanes: batches of paper-sim1 variants, both backends in one process.

The same scenarios (link masses and K each x U(0.8, 1.2)) go through
:func:`flexjoint.scenario.batch.run_batch` with ``FLEXJOINT_BACKEND=c`` and ``=numba`` in turn,
interleaved, ``--repeat`` times; the best rate of each and their ratio are printed (C / numba
in runs/s: above 1 the C lanes are faster). Both backends are compiled and warmed first (numba's
first compile takes 15-30 s; its cache serves later processes). The rows of the two backends
are compared too (largest relative difference of the metrics).

Run: ``python benchmarks/bench_lanes.py [--runs 1000 --horizon 1] [--repeat 3]``; the issue's two
figures are ``--runs 1000 --horizon 1`` and ``--runs 200 --horizon 20``.
"""

from __future__ import annotations

import argparse
import os
import time

import numba
import numpy as np
from bench_batch import variants  # this folder is on sys.path

from flexjoint.scenario.batch import run_batch

BACKENDS = ("c", "numba")


def timed(scenarios: list, backend: str) -> tuple[float, list]:
    """Wall seconds of ``run_batch(scenarios)`` on ``backend``, and its rows."""
    os.environ["FLEXJOINT_BACKEND"] = backend
    start = time.perf_counter()
    rows = run_batch(scenarios)
    return time.perf_counter() - start, rows


def largest_difference(a: list, b: list) -> float:
    """Largest relative difference of the metrics of rows ``a`` and ``b`` (not their wall times)."""
    worst = 0.0
    for ra, rb in zip(a, b):
        for key, va in ra.items():
            if key == "wall_time" or isinstance(va, str):
                continue
            va, vb = np.asarray(va, dtype=float), np.asarray(rb[key], dtype=float)
            scale = np.maximum(np.maximum(abs(va), abs(vb)), 1e-300)
            worst = max(worst, float(np.nanmax(abs(va - vb) / scale)))
    return worst


def compare(runs: int, horizon: float, repeat: int, seed: int) -> float:
    """Print both backends' best rates on ``runs`` x ``horizon`` s and return C / numba."""
    scenarios = variants(runs, seed, horizon)
    best = {b: np.inf for b in BACKENDS}
    rows = {}
    for _ in range(repeat):
        for backend in BACKENDS:
            wall, rows[backend] = timed(scenarios, backend)
            best[backend] = min(best[backend], wall)
    rates = {b: runs / best[b] for b in BACKENDS}
    ratio = rates["c"] / rates["numba"]
    print(f"{runs} x {horizon:g} s: C {rates['c']:.1f} runs/s, numba {rates['numba']:.1f} runs/s, "
          f"C / numba {ratio:.2f} (best of {repeat}; rows differ by {largest_difference(rows['c'], rows['numba']):.1e}"
          f" at most; load {os.getloadavg()[0]:.2f})")
    return ratio


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, nargs="*", default=[1000, 200])
    ap.add_argument("--horizon", type=float, nargs="*", default=[1.0, 20.0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    os.environ.setdefault("FLEXJOINT_SPECIALISE", "always")
    print(f"threads: {numba.get_num_threads()}, load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    warm = variants(8, args.seed + 1, 0.5)
    for backend in BACKENDS:
        start = time.perf_counter()
        timed(warm, backend)
        print(f"compile + warm-up, {backend}: {time.perf_counter() - start:.2f} s")
    for runs, horizon in zip(args.runs, args.horizon):
        compare(runs, horizon, args.repeat, args.seed)


if __name__ == "__main__":
    main()

"""Peak memory of a large metrics-only batch: ``--runs`` (default 10,000) paper-sim1 variants
through :func:`flexjoint.scenario.batch.iter_batch`, rows kept, time series never stored.

Each measurement runs in a fresh child process, which reports its own peak RSS
(``resource.getrusage``), beside the same child's RSS after importing flexjoint and compiling
(the baseline, measured in the same process). The horizon (default 0.5 s) sets the run time, not
the memory: the loop's state is a few arrays of ~40 floats whatever the horizon.

Run: ``python benchmarks/bench_memory.py [--runs 10000] [--horizon 0.5]``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

TARGET_MIB = 1024.0

CHILD = r"""
import json, resource, sys, time
sys.path.insert(0, {bench_dir!r})
from bench_batch import variants
from flexjoint.scenario.batch import iter_batch

def rss_mib():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")

list(iter_batch(variants(2, 1, 0.01)))
base = rss_mib()
runs, horizon = {runs}, {horizon}

def scenarios():
    for start in range(0, runs, 500):  # made lazily, a chunk at a time
        yield from variants(min(500, runs - start), start, horizon)

start = time.perf_counter()
rows = list(iter_batch(scenarios(), chunk=256))
wall = time.perf_counter() - start
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
print(json.dumps(dict(base=base, peak=peak, rows=len(rows), wall=wall,
                      ok=sum(r["status"] == "ok" for r in rows))))
"""


def measure(runs: int, horizon: float) -> dict:
    from pathlib import Path

    code = CHILD.format(bench_dir=str(Path(__file__).resolve().parent), runs=runs, horizon=horizon)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10_000)
    ap.add_argument("--horizon", type=float, default=0.5)
    args = ap.parse_args()
    small = measure(max(1, args.runs // 10), args.horizon)
    big = measure(args.runs, args.horizon)
    for label, m in ((f"{args.runs // 10} runs", small), (f"{args.runs} runs", big)):
        print(f"{label}: peak RSS {m['peak']:.0f} MiB (after import + compile: {m['base']:.0f} MiB), "
              f"{m['rows']} rows, {m['ok']} ok, {m['wall']:.1f} s wall")
    verdict = "met" if big["peak"] < TARGET_MIB else "missed"
    print(f"target: peak < {TARGET_MIB:.0f} MiB for {args.runs} runs: {big['peak']:.0f} MiB, {verdict}; "
          f"growth over 10x the runs: {big['peak'] - small['peak']:+.0f} MiB")


if __name__ == "__main__":
    main()

"""The command line end to end: ``flexjoint --help`` and a warm ``flexjoint run paper-sim1``,
each timed as a fresh process (the installed console script), from this one.

- ``--help``: wall time of the whole process (interpreter start, imports, exit), best and median
  of ``--repeat`` runs; ``run --help`` and ``compare --help`` (which reads the matrix tables)
  beside it. Target: ``flexjoint --help`` within 0.5 s.
- ``run``: one run first to fill the caches (numba's, the specialised code's), then
  ``--repeat`` warm runs into a temporary folder; each one's end-to-end wall time beside the
  loop's own wall time (``meta.wall_time`` of its ``metrics.json``: ``simulate``'s timed
  section). Target: end to end within 3 x the loop + 2 s, on the best run.
- the breakdown: one more warm run under ``python -X importtime``, its import time in total
  and by package (self times; importtime itself adds a little).

Run: ``python benchmarks/bench_cli.py [--repeat 5] [--scenario paper-sim1]``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

TARGET_HELP = 0.5  # s, flexjoint --help
TARGET_FACTOR, TARGET_SLACK = 3.0, 2.0  # warm run: end to end <= 3 x loop + 2 s


def command() -> list[str]:
    """The installed console script (beside this interpreter, else on PATH), else ``-m``."""
    here = Path(sys.executable).with_name("flexjoint")
    if here.is_file():
        return [str(here)]
    found = shutil.which("flexjoint")
    return [found] if found else [sys.executable, "-m", "flexjoint.cli.main"]


def timed(args: list[str], ok: tuple[int, ...] = (0,)) -> tuple[float, subprocess.CompletedProcess]:
    start = time.perf_counter()
    proc = subprocess.run(args, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if proc.returncode not in ok:
        raise SystemExit(f"{' '.join(args)} failed ({proc.returncode}):\n{proc.stderr.strip()}")
    return wall, proc


def help_times(cmd: list[str], extra: list[str], repeat: int) -> list[float]:
    return [timed(cmd + extra + ["--help"])[0] for _ in range(repeat)]


def warm_run(cmd: list[str], scenario: str, out: Path) -> tuple[float, float, str]:
    """(end-to-end wall, loop wall from metrics.json, stderr) of one ``flexjoint run``."""
    wall, proc = timed(cmd + ["run", scenario, "--out", str(out)], ok=(0, 3))  # 3: diverged, outputs written
    meta = json.loads((out / "metrics.json").read_text())["meta"]
    return wall, float(meta["wall_time"]), proc.stderr


def import_breakdown(stderr: str, top: int = 8) -> tuple[float, list[tuple[str, float]]]:
    """Total import seconds (top-level imports' cumulative times) and the packages with the
    largest self times, from ``-X importtime`` output."""
    total, by_package = 0.0, Counter()
    for line in stderr.splitlines():
        m = re.match(r"import time:\s+(\d+) \|\s+(\d+) \|( *)(\S+)", line)
        if not m:
            continue
        self_us, cumulative_us, indent, name = int(m[1]), int(m[2]), len(m[3]), m[4]
        if indent == 1:  # a top-level import (not nested in another one)
            total += cumulative_us / 1e6
        by_package[name if name.startswith("flexjoint") else name.split(".")[0]] += self_us / 1e6
    return total, by_package.most_common(top)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="timed runs of each command (best and median reported)")
    ap.add_argument("--scenario", default="paper-sim1")
    args = ap.parse_args()
    cmd = command()
    print(f"command: {' '.join(cmd)}  ({os.cpu_count()} CPUs)")
    if os.environ.get("PYTHONDONTWRITEBYTECODE"):
        print("  note: PYTHONDONTWRITEBYTECODE is set, so flexjoint's own modules are compiled from source "
              "in every process (no .pyc)")

    helps = {label: help_times(cmd, extra, args.repeat)
             for label, extra in (("flexjoint --help", []), ("flexjoint run --help", ["run"]),
                                  ("flexjoint compare --help", ["compare"]))}
    for label, walls in helps.items():
        print(f"  {label:26s} best {min(walls):6.3f} s, median {statistics.median(walls):6.3f} s wall "
              f"({args.repeat} runs)")
    best_help = min(helps["flexjoint --help"])
    print(f"  target: flexjoint --help <= {TARGET_HELP} s: {best_help:.3f} s, "
          f"{'met' if best_help <= TARGET_HELP else f'missed by {best_help / TARGET_HELP:.1f}x'}")

    with tempfile.TemporaryDirectory(prefix="bench_cli_") as tmp:
        out = Path(tmp) / "run"
        first_wall, first_loop, _ = warm_run(cmd, args.scenario, out)
        runs = [warm_run(cmd, args.scenario, out) for _ in range(args.repeat)]
        wall, loop, _ = min(runs)
        figures = len(list((out / "figures").glob("*.png")))
        csv_mb = (out / "timeseries.csv").stat().st_size / 2**20
        imp_wall, imp_loop, stderr = warm_run([sys.executable, "-X", "importtime", "-m", "flexjoint.cli.main"],
                                              args.scenario, out)
    imports, packages = import_breakdown(stderr)
    target = TARGET_FACTOR * loop + TARGET_SLACK
    print(f"flexjoint run {args.scenario} (outputs: metrics.json, scenario.toml, timeseries.csv {csv_mb:.1f} MiB, "
          f"{figures} figures)")
    print(f"  first run (fills the caches if they are cold): {first_wall:.2f} s wall, loop {first_loop:.2f} s")
    print(f"  warm, end to end: best {wall:.3f} s (loop {loop:.3f} s of it: {wall / loop:.1f}x the loop), "
          f"median {statistics.median(w for w, _, _ in runs):.3f} s; all: "
          f"{', '.join(f'{w:.2f} ({lp:.2f})' for w, lp, _ in runs)} s, (loop) in brackets")
    print(f"  outside the loop: {wall - loop:.3f} s; under -X importtime ({imp_wall:.2f} s wall, loop {imp_loop:.2f} s) "
          f"the imports take {imports:.3f} s, by package (self): "
          + ", ".join(f"{name} {sec:.3f}" for name, sec in packages))
    verdict = "met" if wall <= target else f"missed by {wall - target:.2f} s"
    print(f"  target: end to end <= {TARGET_FACTOR:g} x loop + {TARGET_SLACK:g} s = {target:.2f} s: "
          f"{wall:.3f} s, {verdict}")


if __name__ == "__main__":
    main()

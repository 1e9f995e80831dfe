"""Identification speed: 3 joints from 60 s of a 1 kHz log, excluding file reading (target: < 1 s).

The log: paper-sim1's arm (feedback linearization) along a Fourier excitation for ``--seconds``
s (flexjoint's own compiled loop writes it; speed, not accuracy, is measured here), its encoders
quantised to 2^19 / 2^14 counts per turn and Gaussian noise of 0.01 N m on the motor torque,
written to CSV and Parquet. Timed, after a warm-up call (imports, the compiled playback):

- reading the file (CSV and Parquet), and building the Log;
- ``flexjoint.identify`` on the Log without validation (derivatives, filters, the stacked
  regression, its covariance): the figure of the target;
- the same with ``--friction coulomb``, with ``--links``, and the held-out validation
  playback of the default;
- a yardstick in the same process: one ``scipy.signal.savgol_filter`` pass over the log's six
  angle columns, so the ratio identification / yardstick does not depend on this VM's speed.

With ``--motor-only`` it also times the output-error fit on the same log (motor columns only),
with its simulation count. Prints the load average, the best of ``--repeat`` timings, and the
ratios. Run: ``python benchmarks/bench_identify.py [--seconds 60] [--repeat 5] [--motor-only]``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from flexjoint import identify, load_scenario
from flexjoint import simulate
from flexjoint.studies.identification.data import Log, read_log

EXCITATION = {  # flexjoint excite paper-sim1 --period 6 --harmonics 4 (tests/test_identify.py)
    "reference.kind": "fourier", "reference.period": 6.0,
    "reference.offset": [0.1547, -0.4600, -0.2465],
    "reference.sin": [[0.0608, 0.1525, 0.1957, -0.2382], [-0.0546, 0.0110, -0.0685, 0.0595],
                      [0.0660, -0.0072, -0.2530, 0.1768]],
    "reference.cos": [[-0.0802, -0.0618, -0.0759, 0.0632], [0.2229, 0.2184, 0.1994, -0.1807],
                      [0.2585, 0.0483, -0.0734, 0.0131]],
    "controller.kind": "fl",
}


def make_log(seconds: float, folder: Path) -> tuple[Path, Path]:
    run = simulate(load_scenario("paper-sim1", {**EXCITATION, "simulation.t_final": seconds}), warn=False)
    rng = np.random.default_rng(0)
    link, motor = 2 * np.pi / 2**19, 2 * np.pi / 2**14
    columns = {"t": run.t}
    for name, values in (("q", np.round(run.q / link) * link), ("theta", np.round(run.theta / motor) * motor),
                         ("tau_m", run.tau + rng.normal(0.0, 0.01, run.tau.shape))):
        columns.update({f"{name}_{i + 1}": values[:, i] for i in range(3)})
    import pyarrow as pa
    import pyarrow.csv as pa_csv
    import pyarrow.parquet as pq

    table = pa.table(columns)
    csv, parquet = folder / "log.csv", folder / "log.parquet"
    pa_csv.write_csv(table, csv)
    pq.write_table(table, parquet)
    return csv, parquet


def best(fn, repeat: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return min(times), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--motor-only", action="store_true")
    args = ap.parse_args()
    print(f"load average (1, 5, 15 min): {', '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        csv, parquet = make_log(args.seconds, Path(tmp))
        sc = load_scenario("paper-sim1")
        identify(csv, sc)  # warm-up: imports, the compiled playback of the validation
        read_csv, log = best(lambda: read_log(csv, 3), args.repeat)
        read_pq, _ = best(lambda: read_log(parquet, 3), args.repeat)
        log = Log(log.t, log.q, log.theta, log.tau, source=log.source)
        fit, result = best(lambda: identify(log, sc, validate=0.0), args.repeat)
        friction, _ = best(lambda: identify(log, sc, validate=0.0, friction="coulomb"), args.repeat)
        links, _ = best(lambda: identify(log, sc, validate=0.0, links=True), max(1, args.repeat // 2))
        full, with_validation = best(lambda: identify(log, sc), args.repeat)
        from scipy.signal import savgol_filter

        angles = np.hstack([log.q, log.theta])
        yard, _ = best(lambda: savgol_filter(angles, 41, 4, deriv=2, axis=0), args.repeat)
        samples = log.t.size
        print(f"log: {samples} samples x 3 joints ({samples / log.rate:.4g} s at {log.rate:.6g} Hz)")
        print(f"reading: CSV {read_csv:.3f} s, Parquet {read_pq:.3f} s (not counted)")
        print(f"identify (K, J, B; no validation): {fit:.3f} s  [target < 1 s]  "
              f"= {fit / yard:.1f} x the yardstick (one Savitzky-Golay pass over 6 columns: {yard * 1e3:.1f} ms)")
        print(f"  of which its own timer (derivatives, filters, regression, covariance): {result.cost['wall_time']:.3f} s")
        print(f"identify --friction coulomb: {friction:.3f} s; --links: {links:.3f} s; "
              f"with the 30 % validation playback: {full:.3f} s")
        stiffness = ", ".join(f"{result[name].value:.6g}" for name in ("K_1", "K_2", "K_3"))
        print(f"condition number {result.condition_number:.4g}; K = {stiffness} N m/rad (run: 1.5e4)")
        if args.motor_only:
            start = time.perf_counter()
            oe = identify(Log(log.t, None, log.theta, log.tau, source=log.source), sc, motor_only=True, validate=0.0)
            wall = time.perf_counter() - start
            c = oe.cost
            stiffness = ", ".join(f"{oe[name].value:.6g}" for name in ("K_1", "K_2", "K_3"))
            print(f"--motor-only: {wall:.1f} s wall ({c['wall_time']:.1f} s in the fit), {c['simulations']} segment "
                  f"simulations = {c['records']:.4g} records of {samples / log.rate:.3g} s, {c['iterations']} "
                  f"Jacobians, {c['substeps']} RK4 steps per sample; K = {stiffness}")


if __name__ == "__main__":
    main()

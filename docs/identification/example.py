"""The worked example of docs/identification.md: excite, "measure", identify, validate, then run a
controller on the identified model. Writes everything under docs/identification/.

Run from the repository root: ``python docs/identification/example.py`` (about two minutes).

1. ``flexjoint excite``: a Fourier excitation of paper-sim1's arm, within 1 rad of its start
   pose and 1.5 rad/s, tracked by the singular-perturbation controller (``sp``).
2. "Measure": ``flexjoint run`` of that excitation on the *real* arm, whose drive is not the
   paper's (different on every joint: TRUTH below), then the log an experiment would give:
   encoders quantised to 2^19 (link) and 2^14 (motor) counts per turn, Gaussian noise of
   0.01 N m on the motor torque.
3. ``flexjoint identify``: from the log and the nominal scenario (paper-sim1: the links and
   r are right, its J, B, K are guesses).
4. A controller on the identified model: the paper's reference tracked on the real arm by
   Spong's exact linearisation (``efl``, poles -40), once built on the nominal drive values and
   once on the identified ones (``model_error`` = model / real).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path("docs/identification")  # run from the repository root: the outputs name relative paths
TRUTH = {"J": [1.8e-4, 2.2e-4, 2.6e-4], "B": [0.8e-3, 1.2e-3, 1.0e-3], "K": [1.2e4, 1.5e4, 1.9e4]}
NOMINAL = {"J": 2e-4, "B": 1e-3, "K": 1.5e4}


def flexjoint(*args: str) -> str:
    print("$ flexjoint " + " ".join(args), flush=True)
    out = subprocess.run([sys.executable, "-m", "flexjoint.cli.main", *args], capture_output=True, text=True)
    print(out.stdout, end="", flush=True)
    if out.returncode:
        sys.exit(f"failed ({out.returncode}): {out.stderr}")
    return out.stdout


def main() -> None:
    if not (HERE / "example.py").is_file():
        sys.exit("run it from the repository root: python docs/identification/example.py")
    work = HERE / "work"  # the run and the log (not kept in the repository)
    work.mkdir(exist_ok=True)
    excite = HERE / "excite.toml"
    flexjoint("excite", "paper-sim1", "--out", str(excite), "--period", "6", "--harmonics", "4", "--periods", "3",
              "--dq-max", "1.5", "--q-range", "1", "--starts", "2", "--iterations", "60", "--set", "controller.kind=sp")
    real = [f"--set=drive.{k}={v}" for k, v in TRUTH.items()]
    flexjoint("run", str(excite), "--out", str(work / "real-run"), "--no-figures", *real)

    import pyarrow as pa
    import pyarrow.csv as pa_csv

    table = pa_csv.read_csv(work / "real-run" / "timeseries.csv")
    rng = np.random.default_rng(0)
    link, motor = 2 * np.pi / 2**19, 2 * np.pi / 2**14
    log = {"t": table.column("t").to_numpy()}
    for i in range(1, 4):
        log[f"q_{i}"] = np.round(table.column(f"q_{i}").to_numpy() / link) * link
        log[f"theta_{i}"] = np.round(table.column(f"theta_{i}").to_numpy() / motor) * motor
        log[f"tau_m_{i}"] = table.column(f"tau_m_{i}").to_numpy() + rng.normal(0.0, 0.01, len(table))
    pa_csv.write_csv(pa.table(log), work / "log.csv")

    flexjoint("identify", str(work / "log.csv"), "--scenario", "paper-sim1", "--out", str(HERE / "result"))

    from flexjoint import load_scenario
    from flexjoint import simulate

    identified = load_scenario(HERE / "result" / "identified.toml").drive
    rows = {}
    for label, model in (("nominal (paper-sim1's guesses)", NOMINAL),
                         ("identified", {k: getattr(identified, k) for k in ("J", "K")})):
        factors = {f"model_error.{k}": (np.broadcast_to(model[k], 3) / np.asarray(TRUTH[k])).tolist() for k in ("J", "K")}
        sc = load_scenario("paper-sim1", {"controller.kind": "efl", "controller.efl_poles": [-40.0] * 4,
                                          **{f"drive.{k}": v for k, v in TRUTH.items()}, **factors})
        run = simulate(sc)
        rows[label] = {"status": run.status, "mise": run.metrics["mise"], "max_abs_error": run.metrics["max_abs_error"]}
    (HERE / "controller.json").write_text(json.dumps(rows, indent=2) + "\n")
    for label, row in rows.items():
        print(f"efl on the real arm, model {label}: {row['status']}, MISE {row['mise']:.4g} rad^2, max|e| "
              f"{', '.join(f'{e:.3g}' for e in row['max_abs_error'])} rad")


if __name__ == "__main__":
    main()

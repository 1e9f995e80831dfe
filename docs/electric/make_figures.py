"""The figures of docs/electric.md: tracking error, motor voltage and armature current of the
paper's scheme under the current loop and of Fateh's voltage law on ``paper-sim1-electric``, at
the 40 V supply and at 24 V.

Run from the repository root: ``python docs/electric/make_figures.py`` (about a minute, the
first compilations included).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from flexjoint import load_scenario
from flexjoint import simulate  # noqa: E402
from flexjoint.results.plots import plot_currents, plot_errors, plot_voltages  # noqa: E402

OUT = Path(__file__).resolve().parent / "figures"
RUNS = {
    "fl-comp + current, 40 V": {},
    "fl-comp + current, 24 V": {"actuator.v_max": 24.0},
    "voltage law (V1), kp = 0.03 /s, 40 V": {"controller": {"kind": "voltage", "vc_kp": 0.03}},
    "voltage law (V1), kp = 2 /s, 40 V": {"controller": {"kind": "voltage", "vc_kp": 2.0}},
}


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    results = {label: simulate(load_scenario("paper-sim1-electric", sets)) for label, sets in RUNS.items()}
    for stem, draw in (("error", plot_errors), ("voltage", plot_voltages), ("current", plot_currents)):
        fig, axes = plt.subplots(1, len(results), figsize=(4.2 * len(results), 3.2), sharey=stem != "error")
        for ax, (label, result) in zip(axes, results.items()):
            draw(result, ax=ax, title=f"{label}: {result.status}")
        fig.tight_layout()
        fig.savefig(OUT / f"{stem}.png", dpi=90)
        plt.close(fig)
        print(OUT / f"{stem}.png")


if __name__ == "__main__":
    main()

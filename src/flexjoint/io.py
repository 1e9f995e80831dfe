"""Writing a run to disk: resolved scenario, metrics, time series and figures."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .results import SimulationResult
from .scenario import Scenario, dump_scenario


@contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; on success it replaces ``path`` in one
    rename, on failure it is removed. Readers see the old file or the new one, never half of one."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through :func:`atomic_path`."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def timeseries_columns(result: SimulationResult) -> tuple[list[str], np.ndarray]:
    """Column names and the (N, columns) table of ``timeseries.csv``."""
    n = result.n
    names = ["t"]
    cols = [result.t[:, None]]
    for label, arr in (("q_ref", result.q_ref), ("q", result.q), ("dq", result.dq), ("theta", result.theta),
                       ("dtheta", result.dtheta), ("e", result.e), ("tau_m", result.tau)):
        names += [f"{label}_{j + 1}" for j in range(n)]
        cols.append(arr)
    for key, w in result.weights.items():
        names += [f"{key}_{j + 1}_{l + 1}" for j in range(n) for l in range(9)]
        cols.append(w.reshape(w.shape[0], -1))
    return names, np.hstack(cols)


def write_run(result: SimulationResult, scenario: Scenario, out: Path, figures: bool = True) -> dict:
    """Write ``scenario.toml``, ``metrics.json``, ``timeseries.csv`` and ``figures/*.png``.

    Returns the metrics dictionary (also holding the run's metadata under ``"meta"``).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "scenario.toml", dump_scenario(scenario))
    metrics = dict(result.metrics)
    metrics["meta"] = {k: v for k, v in result.meta.items() if isinstance(v, (int, float, str))}
    write_text_atomic(out / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    names, table = timeseries_columns(result)
    with atomic_path(out / "timeseries.csv") as tmp:
        np.savetxt(tmp, table, delimiter=",", header=",".join(names), comments="", fmt="%.9g")
    if figures:
        from .plots import run_figures

        run_figures(result, out / "figures")
    return metrics

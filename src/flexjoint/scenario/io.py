"""Writing a run to disk: resolved scenario, metrics, time series and figures."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING

from ..util.atomic import atomic_path, write_text_atomic  # noqa: F401  (the writers' home; re-exported)

if TYPE_CHECKING:  # imported where used: many modules import this one for atomic_path alone
    import numpy as np

    from ..results.response import SimulationResult
    from .schema import Scenario


def timeseries_columns(result: SimulationResult) -> tuple[list[str], np.ndarray]:
    """Column names and the (N, columns) table of ``timeseries.csv``.

    Time first, then per joint ``q_ref``, ``q``, ``dq``, ``theta``, ``dtheta``, ``e`` (rad, rad/s)
    and ``tau_m`` (the motor torque, N m); an electric drive adds its motor voltage ``v`` (V) and
    armature current ``i`` (A), with ``tau_m`` = km i; then every adaptive weight."""
    import numpy as np

    n = result.n
    names = ["t"]
    cols = [result.t[:, None]]
    series = [("q_ref", result.q_ref), ("q", result.q), ("dq", result.dq), ("theta", result.theta),
              ("dtheta", result.dtheta), ("e", result.e), ("tau_m", result.motor_torque)]
    if result.electric:
        series += [("v", result.voltage), ("i", result.current)]
    for label, arr in series:
        names += [f"{label}_{j + 1}" for j in range(n)]
        cols.append(arr)
    for key, w in result.weights.items():
        names += [f"{key}_{j + 1}_{l + 1}" for j in range(n) for l in range(w.shape[-1])]
        cols.append(w.reshape(w.shape[0], -1))
    return names, np.hstack(cols)


def write_table_csv(path: Path, names: list[str], table: np.ndarray) -> None:
    """Write ``table`` (rows x ``names``) to ``path`` as CSV: one header line of the bare names,
    then one line per row, each float in its shortest form that reads back to the same double
    (``repr``'s digits: ``0``, ``1e-8``, ``0.30000000000000004``; ``nan``, ``inf``).

    Written by Arrow's CSV writer, which formats in C++ without the GIL (a few times faster
    than ``np.savetxt``, and exact where ``%.9g`` rounded); not atomic by itself."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.csv as pa_csv

    table = np.asarray(table, dtype=float)
    if table.ndim != 2 or table.shape[1] != len(names):
        raise ValueError(f"table of shape {table.shape} for {len(names)} column names")
    columns = np.ascontiguousarray(table.T)  # one contiguous block per column: no copy per column
    arrow = pa.Table.from_arrays([pa.array(c) for c in columns], names=[f"c{i}" for i in range(len(names))])
    with pa.OSFile(os.fspath(path), "wb") as sink:
        sink.write((",".join(names) + "\n").encode())
        if len(arrow):
            pa_csv.write_csv(arrow, sink, pa_csv.WriteOptions(include_header=False, quoting_style="none",
                                                              batch_size=4096))


def write_timeseries(result: SimulationResult, path: Path) -> None:
    """``timeseries.csv`` of ``result`` (:func:`timeseries_columns`), replaced atomically."""
    names, table = timeseries_columns(result)
    with atomic_path(path) as tmp:
        write_table_csv(tmp, names, table)


def write_run(result: SimulationResult, scenario: Scenario, out: Path, figures: bool = True) -> dict:
    """Write ``scenario.toml``, ``metrics.json``, ``timeseries.csv`` and ``figures/*.png``.

    Returns the metrics dictionary (also holding the run's metadata under ``"meta"``). The
    time series is written in a second thread while the figures are drawn (its formatting
    runs without the GIL); both are finished when this returns.
    """
    from .schema import dump_scenario

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "scenario.toml", dump_scenario(scenario))
    metrics = dict(result.metrics)
    # JSON has no infinity: a limit that is off (max_state = inf) is written as the string "inf"
    metrics["meta"] = {k: v if not isinstance(v, float) or math.isfinite(v) else repr(v)
                       for k, v in result.meta.items() if isinstance(v, (int, float, str))}
    write_text_atomic(out / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    if not figures:
        write_timeseries(result, out / "timeseries.csv")
        return metrics
    from concurrent.futures import ThreadPoolExecutor

    import pyarrow.csv  # noqa: F401  (imported here, not in the thread, while nothing else imports)

    from ..results.plots import run_figures

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="flexjoint-csv") as pool:
        csv_job = pool.submit(write_timeseries, result, out / "timeseries.csv")
        try:
            run_figures(result, out / "figures")
        finally:
            csv_exc = csv_job.exception()  # waits: the file is complete (or removed) either way
    if csv_exc is not None:
        raise csv_exc
    return metrics

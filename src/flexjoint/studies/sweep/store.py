"""The results table of a sweep: one row per run, written atomically, read back for resuming.

The table lives in ``DIR/runs.parquet`` (or ``DIR/runs.csv``). Its columns:

- ``run_id``: 16 hex digits derived from the resolved parameters (:func:`flexjoint.studies.sweep.design.run_id`);
- ``scenario``: the base scenario's name;
- one column per varied key, named as the key (``drive.K``), holding the value the run used
  (a list value is stored as one line of TOML text, e.g. ``"[100.0, 10.0, 10.0]"``);
- ``seed`` and ``sample``: the sweep's ``--seed`` and the run's sample index (0 for a pure grid);
- the metrics of :func:`flexjoint.results.metrics.summary`, per joint as ``rms_error.1``, ``rms_error.2``, ...;
- ``status`` (``ok``, ``diverged at t=... s``, ``failed (...)``, ``invalid (...)``), ``loop``
  and ``wall_time`` (s).

Every write goes to a temporary file in the same folder and is then renamed over the table, so
a reader (or a crash) never sees a half-written file.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
from pathlib import Path

from ...scenario.io import atomic_path

FORMATS = ("parquet", "csv")
#: Columns that are text; every other column is a float, except ``seed`` and ``sample`` (integers).
TEXT_COLUMNS = ("run_id", "scenario", "status", "loop")
INT_COLUMNS = ("seed", "sample")


def table_path(out: Path, fmt: str) -> Path:
    """``out/runs.parquet`` or ``out/runs.csv``."""
    return Path(out) / f"runs.{fmt}"


def find_table(out: Path) -> Path | None:
    """The results table in ``out``, whichever format it was written in (None if there is none)."""
    found = [table_path(out, fmt) for fmt in FORMATS if table_path(out, fmt).is_file()]
    if len(found) > 1:
        from ...util.errors import InputError

        raise InputError("--out", f"{out} holds both runs.parquet and runs.csv; keep one of them")
    return found[0] if found else None


def columns(rows: list[dict]) -> list[str]:
    """Every column of ``rows``, in order of first appearance."""
    return list(dict.fromkeys(k for row in rows for k in row))


def _cell(value, name: str):
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return None
    if name in TEXT_COLUMNS or isinstance(value, str):
        return str(value)
    if isinstance(value, bool):
        return value
    if name in INT_COLUMNS:
        return int(value)
    return float(value)


def _column(rows: list[dict], name: str) -> list:
    cells = [_cell(row.get(name), name) for row in rows]
    kinds = {type(c) for c in cells if c is not None}
    if len(kinds) > 1:  # a key varied over numbers and lists (0 and [[...]]): all as TOML text
        cells = [c if c is None or isinstance(c, str) else json.dumps(c) for c in cells]
    return cells


def write_table(path: Path, rows: list[dict]) -> None:
    """Write ``rows`` (flat dicts) to ``path`` atomically, in the format its suffix names."""
    path = Path(path)
    names = columns(rows)
    cells = {name: _column(rows, name) for name in names}
    with atomic_path(path) as tmp:
        if path.suffix == ".parquet":
            import pyarrow as pa
            import pyarrow.parquet as pq

            pq.write_table(pa.table(cells), tmp)
        else:
            with open(tmp, "w", newline="") as f:
                writer = csv.writer(f)
                writer.writerow(names)
                for i in range(len(rows)):
                    writer.writerow([_csv_text(cells[n][i]) for n in names])
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())  # the rows reach the disk before the rename publishes them


def _csv_text(cell) -> str:
    if cell is None:
        return ""
    if isinstance(cell, bool):
        return "true" if cell else "false"
    return repr(cell) if isinstance(cell, float) else str(cell)


def _parse_csv_column(texts: list[str], name: str) -> list:
    """Cells of one CSV column, typed as the whole column allows (as :func:`_column` wrote them)."""
    if name in TEXT_COLUMNS:
        return [t if t != "" else None for t in texts]
    if name in INT_COLUMNS:
        return [int(t) if t != "" else None for t in texts]
    given = [t for t in texts if t != ""]
    if given and all(t in ("true", "false") for t in given):
        return [t == "true" if t != "" else None for t in texts]
    try:
        return [float(t) if t != "" else None for t in texts]
    except ValueError:
        return [t if t != "" else None for t in texts]


def read_table(path: Path) -> list[dict]:
    """The rows of a results table (missing cells are None); a file that is not one of
    flexjoint's tables (unreadable, or without a ``run_id`` column) is an
    :class:`~flexjoint.util.errors.InputError` naming it."""
    from ...util.errors import InputError

    path = Path(path)
    try:
        if path.suffix == ".parquet":
            import pyarrow.parquet as pq

            table = pq.read_table(path)
            names, rows = table.column_names, table.to_pylist()
        else:
            with open(path, newline="", encoding="utf-8") as f:
                reader = csv.reader(f)
                names = next(reader, [])
                body = list(reader)
            if any(len(cells) != len(names) for cells in body):
                raise ValueError("rows of unequal length")
            columns = [_parse_csv_column([cells[i] for cells in body], name) for i, name in enumerate(names)]
            rows = [dict(zip(names, values)) for values in zip(*columns)] if body else []
    except Exception as exc:
        raise InputError(str(path), f"is not a readable results table ({type(exc).__name__}: {exc}); move it away "
                                    "or choose another folder") from None
    if not names and not rows:
        return []  # an empty table (what write_table writes for no rows)
    if "run_id" not in names:
        raise InputError(str(path), "is not a flexjoint results table (no run_id column); move it away or choose "
                                    "another folder")
    return rows


def read_results(path: Path) -> list[dict]:
    """:func:`read_table` of a sweep's results, refusing a row flexjoint never writes (a run_id that
    is not 16 hex digits, an unknown status, a metric that is not a number): resuming or plotting
    it would mix foreign data into the sweep."""
    from ...util.errors import InputError

    rows = read_table(path)
    for i, row in enumerate(rows):
        problem = _foreign(row)
        if problem:
            raise InputError(str(path), f"row {i + 1} is not one flexjoint wrote ({problem}); move the table away, "
                                        "or delete the row to re-run it")
    return rows


#: Metrics (per joint as ``name.1``, ...) of a row: numbers, or empty where a run has none.
METRIC_COLUMNS = ("mise", "rms_error", "max_abs_error", "max_abs_torque", "rms_torque", "max_abs_joint_torque",
                  "max_abs_voltage",
                  "rms_voltage", "max_abs_current", "electrical_energy", "t_final", "wall_time")
_STATUS = re.compile(r"ok|diverged at t=.*|failed \(.*|invalid \(.*", re.DOTALL)
_RUN_ID = re.compile(r"[0-9a-f]{16}")


def _foreign(row: dict) -> str:
    """What makes ``row`` one flexjoint never writes ("" if nothing)."""
    run_id = row.get("run_id")
    if not isinstance(run_id, str) or not _RUN_ID.fullmatch(run_id):
        return f"run_id {run_id!r} is not 16 hex digits"
    status = row.get("status")
    if not isinstance(status, str) or not _STATUS.fullmatch(status):
        return f"status {status!r} is not ok, diverged at t=..., failed (...) or invalid (...)"
    for name in INT_COLUMNS:
        value = row.get(name)
        if value is not None and (not isinstance(value, int) or isinstance(value, bool) or value < 0):
            return f"{name} {value!r} is not a count"
    for name, value in row.items():
        if name.partition(".")[0] in METRIC_COLUMNS and value is not None and (
                not isinstance(value, (int, float)) or isinstance(value, bool)):
            return f"{name} {value!r} is not a number"
    return ""


def flatten(metrics: dict) -> dict:
    """A metrics row with per-joint lists spread over ``name.1``, ``name.2``, ... columns."""
    out = {}
    for key, value in metrics.items():
        if isinstance(value, (list, tuple)):
            out.update({f"{key}.{j + 1}": v for j, v in enumerate(value)})
        else:
            out[key] = value
    return out

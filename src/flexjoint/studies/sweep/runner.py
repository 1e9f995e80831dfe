"""Running a sweep: skip what is done, compute the rest on a backend, and never lose a row.

The table is rewritten atomically (:func:`flexjoint.studies.sweep.store.write_table`) every few
seconds and when the sweep ends for any reason, so after Ctrl-C, a killed worker or a crash it
holds every run that finished. Re-running the same command reads it and skips those run ids.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from ...util.errors import FlexjointError, InputError
from ...scenario.io import write_text_atomic
from ...scenario.api import warn_short_horizon
from ...util.guard import only_one, stop_on_sigint
from ...scenario.schema import _apply, _read, load_scenario, parse_value, scenario_folder, validate_raw
from .backends import dask as dask_backend
from .backends import local as local_backend
from .design import Design, Run, make_design, parse_grid, parse_sample
from .store import FORMATS, find_table, flatten, read_results, table_path, write_table

EXIT_INTERRUPTED = 130
EXIT_INCOMPLETE = 4
BACKENDS = ("local", "dask")


class SweepStopped(FlexjointError):
    """The sweep ended before every run finished; the table holds the finished ones."""

    exit_code = EXIT_INCOMPLETE

    def __init__(self, problem: str):
        self.problem = problem
        super().__init__(problem)


class SweepInterrupted(SweepStopped):
    exit_code = EXIT_INTERRUPTED


@dataclass(frozen=True)
class SweepResult:
    """How a sweep ended: the table, its run counts and the wall time of this invocation."""

    table: Path
    runs: int
    skipped: int
    computed: int
    statuses: dict
    wall_time: float


def _value(value):
    # a per-joint or matrix value as one line of TOML (JSON's arrays and numbers are TOML too)
    return json.dumps(value) if isinstance(value, list) else value


def row_for(scenario: str, design: Design, run: Run, metrics: dict) -> dict:
    """The table row of a finished run (see :mod:`flexjoint.studies.sweep.store` for the columns)."""
    row = {"run_id": run.run_id, "scenario": scenario}
    row.update({key: _value(run.overrides[key]) for key in design.keys})
    row.update({"seed": run.seed, "sample": run.sample})
    row.update(flatten(metrics))
    return row


def plan(scenario: str, grid: list[str], sample: list[str], samples: int, seed: int,
         overrides: dict | None = None) -> tuple[dict, Path | None, str, Design]:
    """The raw base scenario (with ``overrides``), the folder its relative files are relative to
    (None for a built-in scenario), its name and the sweep's design."""
    base = load_scenario(scenario, overrides)
    warn_short_horizon(base)
    raw, origin = _read(scenario)
    folder = scenario_folder(scenario, origin)
    raw.setdefault("name", Path(str(scenario)).stem)
    for key, value in (overrides or {}).items():
        _apply(raw, key, parse_value(value) if isinstance(value, str) else value)
    design = make_design(base.model_dump(), [parse_grid(g) for g in grid], [parse_sample(s) for s in sample],
                         samples, seed)
    for key, values in design.grid.items():  # a bad key or value fails here, before any run
        for v in values:
            _check(raw, folder, {key: v}, f"--grid {key}")
    _check(raw, folder, design.runs[0].overrides, "--sample" if sample else "--grid")
    _check_steps(base.simulation, design)
    return raw, folder, base.name, design


def _check_steps(simulation, design: Design) -> None:
    """An explicit ``--grid`` value of ``simulation.t_final`` or ``simulation.dt`` with which every
    run of the grid would exceed the step limit is bad input: no run could use it."""
    from ...engine.simulate import MAX_STEPS

    keys = ("simulation.t_final", "simulation.dt")
    if not any(k in design.grid for k in keys) or any(s.key in keys for s in design.samplers):
        return
    t_finals = design.grid.get("simulation.t_final", [simulation.t_final])
    dts = design.grid.get("simulation.dt", [simulation.dt])
    numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in [*t_finals, *dts])
    if not numbers:
        return  # the schema refuses them, per run

    def over(t_final, dt):
        return t_final / dt > MAX_STEPS

    for key, values, others in (("simulation.dt", dts, t_finals), ("simulation.t_final", t_finals, dts)):
        if key not in design.grid:
            continue
        for v in values:
            pairs = [(o, v) if key == "simulation.dt" else (v, o) for o in others]
            if all(over(*p) for p in pairs):
                t_final, dt = min(pairs, key=lambda p: p[0] / p[1])
                raise InputError(f"--grid {key}", f"{v:g} makes every run of the grid {t_final / dt:.3g} RK4 steps or "
                                                  f"more (t_final = {t_final:g} s, dt = {dt:g} s), above the limit "
                                                  f"of {MAX_STEPS:.0e}; drop the value, raise dt or lower t_final")


def _check(raw: dict, folder: Path | None, overrides: dict, where: str) -> None:
    try:
        validate_raw(raw, overrides, folder, parsed=True)
    except InputError as exc:
        problem = exc.problem if exc.field in overrides else str(exc)
        raise InputError(where, problem) from None


def run_sweep(scenario: str, out: Path, grid: list[str] = (), sample: list[str] = (), samples: int = 0,
              seed: int = 0, fmt: str = "parquet", backend: str = "local", scheduler: str | None = None,
              workers: int | None = None, chunk: int | None = None, threads: int | None = None,
              overrides: dict | None = None, quiet: bool = False, flush_seconds: float = 2.0) -> SweepResult:
    """Run (or resume) a sweep of ``scenario`` into ``out`` and return how it ended.

    Parameters
    ----------
    scenario : str
        Built-in scenario name or path of a ``.toml`` file.
    out : Path
        Folder of ``runs.parquet`` (or ``runs.csv``) and ``sweep.json``.
    grid, sample : list of str
        ``key=v1,v2,...`` grid axes and ``key=DIST`` samplers (:mod:`flexjoint.studies.sweep.design`).
    samples, seed : int
        Draws per grid point and the seed they come from.
    fmt : {"parquet", "csv"}
    backend : {"local", "dask"}
        ``local`` uses ``threads`` threads of this process (default: every core); ``dask`` uses
        the cluster at ``scheduler`` or starts ``workers`` local worker processes.
    chunk : int, optional
        Runs per unit of work (default 16). Ctrl-C takes effect between
        chunks locally.

    Raises
    ------
    SweepInterrupted
        On Ctrl-C, after writing every finished run (exit code 130).
    SweepStopped
        When a backend fails (a task killed its workers repeatedly, the cluster went away),
        after writing every finished run.
    """
    t0 = time.perf_counter()
    if fmt not in FORMATS:
        raise InputError("--format", f"unknown format {fmt!r}; choose {' or '.join(FORMATS)}")
    if backend not in BACKENDS:
        raise InputError("--backend", f"unknown backend {backend!r}; choose {' or '.join(BACKENDS)}")
    if backend == "local" and (scheduler or workers):
        raise InputError("--scheduler" if scheduler else "--workers", "applies only to --backend dask")
    if backend == "dask" and threads is not None:
        raise InputError("--threads", "applies only to --backend local; a Dask worker runs one run at a time per "
                         "thread (set its threads when starting the worker)")
    if scheduler and workers:
        raise InputError("--workers", "starts a local cluster; it cannot be combined with --scheduler")
    raw, folder, name, design = plan(scenario, list(grid), list(sample), samples, seed, overrides)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with only_one(out, ".sweep.lock", "flexjoint sweep"):
        return _run(out, (raw, folder), name, design, fmt, backend, scheduler, workers, chunk, threads, quiet,
                    flush_seconds, t0)


def _run(out, base, name, design, fmt, backend, scheduler, workers, chunk, threads, quiet, flush_seconds, t0):
    existing = find_table(out)
    if existing is not None and existing.suffix != f".{fmt}":
        raise InputError("--format", f"{out} already holds {existing.name}; resume it with --format "
                         f"{existing.suffix[1:]}, or choose another --out")
    path = table_path(out, fmt)
    try:
        rows = read_results(path) if existing is not None else []
    except InputError as exc:  # not a table we wrote: never overwrite it
        raise InputError("--out", f"{exc}") from None
    _check_resumed(path, rows, design)
    done = {row["run_id"] for row in rows}
    todo = [run for run in design.runs if run.run_id not in done]
    _write_record(out, name, design, fmt, backend)

    chunk = chunk or 16
    if chunk < 1:
        raise InputError("--chunk", f"must be >= 1, got {chunk}")
    if backend == "local":
        source = local_backend(base, todo, chunk, threads)
    else:
        source = dask_backend(base, todo, chunk, scheduler, workers)
    from tqdm import tqdm

    bar = tqdm(total=len(design.runs), initial=len(design.runs) - len(todo), unit="run", disable=quiet,
               dynamic_ncols=True, desc=name, file=sys.stderr)
    new: list[dict] = []
    last_flush, interval = time.perf_counter(), flush_seconds
    stopped: SweepStopped | None = None
    with stop_on_sigint(raise_now=backend != "local") as stop:
        try:
            for finished in source:
                new += [row_for(name, design, run, metrics) for run, metrics in finished]
                bar.update(len(finished))
                if time.perf_counter() - last_flush >= interval:
                    t_write = time.perf_counter()
                    write_table(path, rows + new)
                    # rewriting the whole table costs O(rows): keep that under 5 % of the wall time
                    interval = max(flush_seconds, 20.0 * (time.perf_counter() - t_write))
                    last_flush = time.perf_counter()
                if stop.is_set():
                    break
        except KeyboardInterrupt:
            stop.set()
        except FlexjointError:
            raise
        except Exception as exc:  # a backend failure: keep what finished, then report
            stopped = SweepStopped(f"stopped by an unexpected {type(exc).__name__} ({exc}): a failure of the backend "
                                   "or a bug in flexjoint, not your input")
        finally:
            source.close()
            bar.close()
            write_table(path, _ordered(rows + new, design))
    statuses: dict[str, int] = {}
    ids = {run.run_id for run in design.runs}
    for row in rows + new:
        if row["run_id"] in ids:
            kind = str(row.get("status", "")).split(" ")[0]
            statuses[kind] = statuses.get(kind, 0) + 1
    finished = sum(statuses.values())
    if stop.is_set() and finished < len(design.runs):
        raise SweepInterrupted(f"interrupted: {finished} of {len(design.runs)} runs are in {path}; "
                               "run the same command again to resume")
    if stopped is not None:
        raise SweepStopped(f"{stopped.problem}; {finished} of {len(design.runs)} runs are in {path}; "
                           "run the same command again to resume")
    return SweepResult(path, len(design.runs), len(design.runs) - len(todo), len(new), statuses,
                       time.perf_counter() - t0)


def _ordered(rows: list[dict], design: Design) -> list[dict]:
    position = {run.run_id: i for i, run in enumerate(design.runs)}
    return sorted(rows, key=lambda row: position.get(row["run_id"], len(position)))


def _same(cell, value) -> bool:
    # a column that mixed numbers and lists holds every cell as JSON text (store._column)
    if cell == value:
        return True
    try:
        return isinstance(cell, str) and not isinstance(value, str) and json.loads(cell) == value
    except ValueError:
        return False


def _check_resumed(path: Path, rows: list[dict], design: Design) -> None:
    """Rows of this design's runs hold the values of those runs (else the table is not the one
    this sweep wrote, and resuming would mix another sweep's rows into it)."""
    runs = {run.run_id: run for run in design.runs}
    for i, row in enumerate(rows):
        run = runs.get(row["run_id"])
        if run is None:
            continue
        for key in design.keys:
            if key in row and not _same(row[key], _value(run.overrides[key])):
                raise InputError("--out", f"{path}: row {i + 1} (run {run.run_id}) holds {key} = {row[key]!r}, but that run "
                                            f"of this sweep has {_value(run.overrides[key])!r}; move the table away "
                                            "or choose another --out")


def _write_record(out: Path, name: str, design: Design, fmt: str, backend: str) -> None:
    record_path = out / "sweep.json"
    keys = list(design.keys)
    if record_path.is_file():
        try:
            before = json.loads(record_path.read_text(encoding="utf-8"))
        except (ValueError, OSError):
            before = {}
        before = before.get("keys", []) if isinstance(before, dict) else []
        before = [k for k in before if isinstance(k, str)] if isinstance(before, list) else []
        keys = [k for k in before if k not in keys] + keys
    record = {"scenario": name, "format": fmt, "backend": backend, "command": sys.argv[1:],
              **design.record(), "keys": keys}
    write_text_atomic(record_path, json.dumps(record, indent=2) + "\n")

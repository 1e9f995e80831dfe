"""Controllers x conditions: run the matrix, tabulate and plot it.

``compare("paper-sim1", ["fl-comp", "efl"], ["nominal", "noise"], out)`` runs every pair on the
scenario's arm, reference and integrator, with the controller table replaced by the named
controller (``matrix/controllers.toml``) and the named condition's overrides
(``matrix/conditions.toml``) applied. A run that diverges is a row with its status; the others
still run.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from ..util.errors import InputError
from ..scenario.io import atomic_path
from ..scenario.matrices import condition_overrides, conditions, controller_table, controllers, fits

# NumPy, the scenario loader and the process pool are imported where they are used: the CLI
# imports this module for ``flexjoint compare --help`` (the tables below), which should stay quick.

#: Samples kept per run for the overlay figures.
TRACE_POINTS = 2000


def select(given: str | list[str] | None, table: dict, label: str, default: list[str]) -> list[str]:
    """Resolve a comma-separated selection (``all`` = every entry) against a named table."""
    if given is None or given == "" or given == []:
        return list(default)
    names = [g.strip() for g in (given.split(",") if isinstance(given, str) else given) if g.strip()]
    if "all" in names:
        return list(table)
    unknown = [g for g in names if g not in table]
    if unknown:
        raise InputError(label, f"unknown name {unknown[0]!r}; choose from all, {', '.join(table)}")
    return list(dict.fromkeys(names))


@dataclass(frozen=True)
class Run:
    """One cell of the matrix: what to run."""

    scenario: str
    controller: str
    condition: str
    overrides: tuple  # ((dotted key, value), ...), applied in order


def plan(scenario: str, controller_names: list[str], condition_names: list[str],
         overrides: dict[str, Any] | None = None) -> list[Run]:
    """The runs of the matrix, each validated now (bad input fails before anything runs)."""
    ctrl_table, cond_table = controllers(), conditions()
    base = _load(Run(scenario, "", "", ()))
    own = base.compare  # the scenario's own gains for named controllers
    for name in own:
        if name not in ctrl_table:
            raise InputError(f"compare.{name}", f"is not a named controller; choose from {', '.join(ctrl_table)}")
    electric = base.drive.R is not None
    for label, table, names in (("--controllers", ctrl_table, controller_names),
                                ("--conditions", cond_table, condition_names)):
        for name in names:
            if table[name].get("drive") == "electric" and not electric:
                raise InputError(label, f"{name!r} needs an electric drive (drive.R, L, kb, km); {scenario} has none")
            if table[name].get("drive") == "torque" and electric:
                raise InputError(label, f"{name!r} is for torque-driven arms; {scenario} has an electric drive")
    runs = []
    for cond in condition_names:
        for ctrl in controller_names:
            items = (("controller", controller_table(base, ctrl)),) + tuple(condition_overrides(base, cond).items())
            items += tuple((overrides or {}).items())
            run = Run(scenario, ctrl, cond, items)
            try:
                _load(run)
            except InputError as exc:
                raise InputError(exc.field, f"{exc.problem} (in controller {ctrl!r} under condition {cond!r})") from None
            runs.append(run)
    return runs


def applicable(table: dict, electric: bool) -> list[str]:
    """The entries of a named table that run on a drive of this kind (``all``)."""
    return [k for k, v in table.items() if fits(v, electric)]


def _load(run: Run):
    from ..scenario.schema import load_scenario

    return load_scenario(run.scenario, dict(run.overrides))


def execute(run: Run) -> dict:
    """Simulate one cell and reduce it to its row and a short trace for the figures."""
    import numpy as np

    from ..scenario.api import simulate

    scenario = _load(run)
    try:
        result = simulate(scenario)
    except (ArithmeticError, np.linalg.LinAlgError) as exc:  # a numerical failure is a row, not a crash
        n = scenario._built[0].n
        nan = [float("nan")] * n
        return {"controller": run.controller, "condition": run.condition, "mise": float("nan"),
                "max_abs_error": nan, "max_abs_torque": nan, "rms_torque": nan, "max_abs_joint_torque": nan,
                "effort": scenario._built[0].rigid.limits.effort.tolist(), "status": f"failed ({type(exc).__name__}: {exc})",
                "wall_time": 0.0, "t": np.zeros(0), "e_norm": np.zeros(0), "tau_norm": np.zeros(0)}
    m = result.metrics
    step = max(1, result.t.size // TRACE_POINTS)
    arm = scenario._built[0]
    return {
        "controller": run.controller, "condition": run.condition, "mise": m["mise"],
        "max_abs_error": m["max_abs_error"], "max_abs_torque": m["max_abs_torque"], "rms_torque": m["rms_torque"],
        "max_abs_joint_torque": m["max_abs_joint_torque"], "effort": arm.rigid.limits.effort.tolist(),
        "status": result.status,
        "wall_time": result.meta["wall_time"], "t": result.t[::step],
        "e_norm": np.linalg.norm(result.e, axis=1)[::step], "tau_norm": np.abs(result.motor_torque).max(axis=1)[::step],
    }


def run_matrix(runs: list[Run], jobs: int = 1, echo: Callable[[str], None] | None = None) -> list[dict]:
    """Execute the runs (``jobs`` processes); rows come back in plan order."""
    def report(row):
        if echo:
            echo(f"  {row['controller']:16s} {row['condition']:12s} {_mise_text(row)}  ({row['wall_time']:.1f} s)")

    if jobs <= 1 or len(runs) == 1:
        rows = []
        for run in runs:
            rows.append(execute(run))
            report(rows[-1])
        return rows
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = [pool.submit(execute, run) for run in runs]
        rows = []
        for f in futures:
            rows.append(f.result())
            report(rows[-1])
        return rows


def _mise_text(row: dict) -> str:
    return f"MISE {row['mise']:.3e}" if row["status"] == "ok" else row["status"]


def write_csv(rows: list[dict], path: Path) -> None:
    """``comparison.csv``: one row per run."""
    n = len(rows[0]["max_abs_error"])
    head = ["controller", "condition", "mise"] + [f"max_abs_e_{j + 1}" for j in range(n)]
    head += [f"max_abs_tau_{j + 1}" for j in range(n)] + [f"max_abs_joint_tau_{j + 1}" for j in range(n)]
    head += ["status", "wall_time"]
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(head)
        for r in rows:
            w.writerow([r["controller"], r["condition"], f"{r['mise']:.6e}"] + [f"{v:.6e}" for v in r["max_abs_error"]]
                       + [f"{v:.6e}" for v in r["max_abs_torque"]] + [f"{v:.6e}" for v in r["max_abs_joint_torque"]]
                       + [r["status"], f"{r['wall_time']:.3f}"])


def compare(scenario: str, controller_names: list[str], condition_names: list[str], out: Path,
            overrides: dict[str, Any] | None = None, jobs: int = 1, report: Path | None = None,
            title: str | None = None, echo: Callable[[str], None] | None = None) -> Path:
    """Run the matrix and write ``comparison.csv``, the figures and the markdown report.

    Returns the path of the report (``out/COMPARISON.md`` unless ``report`` is given).
    """
    from .compare_report import write_report

    runs = plan(scenario, controller_names, condition_names, overrides)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if echo:
        echo(f"{len(runs)} runs: {len(controller_names)} controllers x {len(condition_names)} conditions, {jobs} process(es)")
    rows = run_matrix(runs, jobs, echo)
    write_csv(rows, out / "comparison.csv")
    report = Path(report) if report else out / "COMPARISON.md"
    write_report(rows, scenario, controller_names, condition_names, overrides or {}, out, report, title)
    return report

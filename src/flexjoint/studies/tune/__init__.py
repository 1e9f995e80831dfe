"""Robust gain tuning: ``flexjoint tune`` and :func:`tune`.

A study (Optuna, ask-and-tell) searches the values of chosen scenario keys (:mod:`.space`) for
the least objective over a set of scenarios, under limits (:mod:`.objective`); each batch of
trials runs as one set of compiled batch runs (:mod:`.evaluate`, :mod:`.study`), and the study
lives in Optuna's journal file in the output folder, which resumes and extends it
(:mod:`.journal`). The outputs are :mod:`.outputs`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .study import BATCH, SAMPLERS  # noqa: F401  (the package's surface)

__all__ = ["tune", "TuneResult", "SAMPLERS", "BATCH"]


@dataclass
class TuneResult:
    """How a study stands after :func:`tune`.

    ``best_params`` are the best feasible trial's values by scenario key (None if there is none),
    ``best_value`` its objective, ``best_overrides`` the scenario overrides they make and
    ``best_scenario`` the path of ``best.toml``; ``trials`` the finished trials, ``study`` the
    Optuna study, ``interrupted`` whether Ctrl-C stopped it before ``--trials`` finished.
    """

    out: Path
    study: Any
    trials: int
    feasible: int
    best_trial: int | None
    best_value: float | None
    best_params: dict | None
    best_overrides: dict | None
    best_scenario: Path | None
    report: Path
    interrupted: bool
    wall_time: float
    runs: int

    def __repr__(self) -> str:
        best = "no feasible trial" if self.best_trial is None else \
            f"best trial {self.best_trial}: {self.best_value:.4g} at {self.best_params}"
        return f"TuneResult({self.trials} trials, {self.feasible} feasible; {best}; {self.out})"


def tune(scenario: str, out: str | Path, params: list[str], trials: int = 50, *, seed: int = 0,
         sets: dict | None = None, objective: str = "mise", aggregate: str = "mean", over: list[str] | None = None,
         sample: list[str] = (), samples: int = 0, limits: list[str] = (), robot_limits: bool = True,
         sampler: str = "tpe", batch: int = BATCH, penalty: float | None = None, backend: str = "local",
         threads: int | None = None, scheduler: str | None = None, workers: int | None = None,
         quiet: bool = True, command: list[str] | None = None) -> TuneResult:
    """Tune ``params`` of ``scenario`` for the least ``objective`` over a scenario set.

    Parameters
    ----------
    scenario : str
        A built-in scenario or a ``.toml`` path; ``sets`` are ``--set`` overrides on it.
    out : path
        The study's folder (journal, ``trials.parquet``, ``best.toml``, ``TUNING.md``). Calling
        again with the same options resumes it; a larger ``trials`` extends it.
    params : list of str
        ``"key=DIST"`` search space entries (:mod:`flexjoint.studies.tune.space`).
    trials : int
        Finished trials to reach.
    seed : int
        Seeds the sampler and the Monte Carlo draws: the same seed gives the same trials.
    objective, aggregate : str
        A metric of ``metrics.json`` (``mise``, ``max_abs_error.2``, ...) and ``mean``, ``max`` or
        ``cvar:ALPHA`` over the set.
    over : list of str
        Named conditions of ``flexjoint compare`` (default ``["nominal"]``).
    sample, samples : list of str, int
        ``--sample`` draws (the sweep's syntax) and their number: every condition with every draw.
    limits : list of str
        ``"METRIC<=BOUND"`` on every run and joint; with ``robot_limits``, a robot file's effort
        limits bound the link-side joint torque as well.
    sampler : {"tpe", "cmaes", "random", "grid"}
    batch : int
        Trials asked and run together.
    penalty : float, optional
        What a diverged or refused run counts as (default 1e6, in the metric's unit).
    backend, threads, scheduler, workers
        Where the runs go, as for ``flexjoint sweep``.

    Returns
    -------
    TuneResult
    """
    from ...util.guard import only_one
    from .evaluate import Evaluator
    from .journal import optuna
    from .objective import DEFAULT_PENALTY
    from .outputs import read_baseline, write_baseline, write_best, write_report, write_trials
    from .setup import RECORD, check_record, make_plan, record
    from .study import best_trial, result, run

    optuna()  # first: without Optuna, the one-line "install the tune extra"
    plan, base, scenario_obj = make_plan(str(scenario), list(params), sets=sets, objective=objective,
                                         aggregate=aggregate, over=over, sample=list(sample), samples=samples,
                                         limits=list(limits), robot_limits=robot_limits, sampler=sampler, seed=seed,
                                         batch=batch, penalty=DEFAULT_PENALTY if penalty is None else penalty,
                                         trials=trials)
    if backend not in ("local", "dask"):
        from ...util.errors import InputError

        raise InputError("--backend", f"unknown backend {backend!r}; choose local or dask")
    out = Path(out)
    design = record(plan, scenario, sets)
    out.mkdir(parents=True, exist_ok=True)
    with only_one(out, ".tune.lock", "flexjoint tune"):
        check_record(out, design)
        from ...util.atomic import write_text_atomic

        write_text_atomic(out / RECORD, json.dumps({**design, "command": command or []}, indent=1) + "\n")
        evaluator = Evaluator(base, backend, threads, scheduler, workers)
        try:
            baseline = read_baseline(out)
            if baseline is None:
                from .evaluate import trial_runs

                rows = evaluator.rows(trial_runs(-1, {}, list(plan.cases)))
                write_baseline(rows, plan, out)
                baseline = read_baseline(out)
            outcome = run(plan, out, trials, evaluator, quiet=quiet)
        finally:
            evaluator.close()
        study = outcome.study
        write_trials(study, plan, out)
        best_path = write_best(study, plan, base, out, scenario_obj.name)
        report = write_report(study, plan, baseline, out, scenario_obj.name, {**design, "command": command or []},
                              outcome.wall_time)
    best = best_trial(study)
    done = [t for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"]
    return TuneResult(out, study, len(done), sum(bool(result(t).get("feasible", True)) for t in done),
                      None if best is None else best.number, None if best is None else result(best)["objective"],
                      None if best is None else dict(best.params),
                      None if best is None else plan.overrides(dict(best.params)), best_path, report,
                      outcome.interrupted, outcome.wall_time, outcome.runs)

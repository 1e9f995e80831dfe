"""The tuning loop: Optuna's ask-and-tell in batches, each batch one set of compiled runs.

A batch asks ``batch`` trials, runs every trial's scenario set together (:mod:`.evaluate`) and
tells the results in trial order. The sampler is made anew for each batch with a seed drawn from
the study's seed and the batch's first trial number, so the trials depend on the seed and the
results alone, not on threads, backends or interruptions: a study resumed after Ctrl-C or
``kill -9`` asks what the uninterrupted one asked.

A batch is marked whole once all its trials are asked (each carries the attribute
:data:`BATCH_MARK`: the batch's start, its count of completed trials, and its size). A batch lost in
flight after that is in the journal as running, with its parameters: a resumed study runs it
first. A batch killed while it was being asked is incomplete: its trials are failed (they stay
in the journal, marked lost) and the batch is asked again from the same start, so the study's
completed trials are those of the uninterrupted study. The budget counts completed trials.
"""

from __future__ import annotations

import math
import sys
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ...util.errors import InputError
from .evaluate import Evaluator, batch_runs
from .journal import STUDY, optuna, storage
from .objective import Case, Limit, Objective
from .space import Param, overrides

SAMPLERS = ("tpe", "cmaes", "random", "grid")
#: Trials per batch by default: one compiled group fills the SIMD lanes.
BATCH = 8
#: Values per continuous parameter of a grid search.
GRID_POINTS = 5


@dataclass(frozen=True)
class Plan:
    """What a study runs (everything but the budget and the machinery)."""

    params: tuple[Param, ...]
    cases: tuple[Case, ...]
    objective: Objective
    limits: tuple[Limit, ...]
    sampler: str
    seed: int
    batch: int
    resolved: dict = field(compare=False, repr=False)
    n: int = field(compare=False, default=0)
    t_end: tuple[float, ...] = field(compare=False, default=())

    def overrides(self, values: dict[str, Any]) -> dict[str, Any]:
        return overrides(list(self.params), values, self.resolved, self.n)

    @property
    def constrained(self) -> bool:
        """Whether the sampler takes the limits as constraints (TPE); the others see an
        infeasible trial's objective with a penalty on top."""
        return bool(self.limits) and self.sampler == "tpe"


def _seed(seed: int, first_trial: int) -> int:
    return int(np.random.SeedSequence([seed, first_trial]).generate_state(1)[0])


def make_sampler(plan: Plan, first_trial: int):
    """The sampler of the batch that starts at ``first_trial``."""
    opt = optuna()
    seed = _seed(plan.seed, first_trial)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", opt.exceptions.ExperimentalWarning)
        if plan.sampler == "tpe":
            return opt.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True)
        if plan.sampler == "cmaes":
            return opt.samplers.CmaEsSampler(seed=seed, popsize=max(plan.batch, 4),
                                             warn_independent_sampling=False)
        if plan.sampler == "random":
            return opt.samplers.RandomSampler(seed=seed)
        return opt.samplers.GridSampler({p.key: p.grid(GRID_POINTS) for p in plan.params}, seed=seed)


def grid_size(plan: Plan) -> int:
    return math.prod(len(p.grid(GRID_POINTS)) for p in plan.params)


@dataclass
class Outcome:
    """How a call of :func:`run` ended."""

    study: Any
    told: int
    interrupted: bool
    wall_time: float
    runs: int


def run(plan: Plan, out, trials: int, evaluator: Evaluator, quiet: bool = False,
        echo: Callable[[str], None] | None = None) -> Outcome:
    """Run (or resume, or extend) the study in ``out`` until it holds ``trials`` finished trials."""
    from tqdm import tqdm

    from ...util.guard import stop_on_sigint

    opt = optuna()
    study = opt.create_study(study_name=STUDY, storage=storage(out), direction="minimize", load_if_exists=True,
                             sampler=make_sampler(plan, 0))
    distributions = {p.key: p.distribution() for p in plan.params}
    start = time.perf_counter()
    told = runs = 0
    finished = _finished(study)
    bar = tqdm(total=trials, initial=min(finished, trials), unit="trial", disable=quiet, dynamic_ncols=True,
               file=sys.stderr, desc="tune")
    best = _best_value(study, plan)
    if best is not None:
        bar.set_postfix_str(f"best {best:.4g}")
    interrupted = False
    with stop_on_sigint(raise_now=evaluator.backend != "local") as stop:
        try:
            while True:
                pending = _pending(study, opt)
                finished = _finished(study)
                if not pending and finished >= trials:
                    break
                if pending:
                    batch = [(opt.trial.Trial(study, t._trial_id), dict(t.params)) for t in pending]
                else:
                    count = min(plan.batch, trials - finished)
                    study.sampler = make_sampler(plan, finished)
                    asked = [study.ask(distributions) for _ in range(count)]
                    for t in asked:  # written last: the batch is whole
                        t.set_user_attr(BATCH_MARK, [asked[0].number, finished, count])
                    batch = [(t, dict(t.params)) for t in asked]
                work = batch_runs([(t.number, plan.overrides(values)) for t, values in batch], plan.cases)
                per_trial = len(plan.cases)
                rows = evaluator.rows(work, stop, done=lambda k: bar.update(k / per_trial))
                if rows is None:
                    interrupted = True
                    break
                bar.update(-len(work) / per_trial)
                by_run = {run.run_id: row for run, row in zip(work, rows)}
                for trial, _ in batch:
                    told += 1
                    _tell(study, plan, trial, [by_run[f"{trial.number}:{k}"] for k in range(per_trial)])
                    bar.update(1)
                runs += len(work)
                best = _best_value(study, plan)
                rate = told / max(time.perf_counter() - start, 1e-9)
                bar.set_postfix_str((f"best {best:.4g}, " if best is not None else "no feasible trial, ")
                                    + f"{rate:.3g} trials/s")
                if stop.is_set():
                    interrupted = True
                    break
        except KeyboardInterrupt:
            interrupted = True
        finally:
            bar.close()
    return Outcome(study, told, interrupted, time.perf_counter() - start, runs)


#: The user attribute that holds what flexjoint recorded of a trial (one journal line).
RESULT = "flexjoint"


def result(trial) -> dict:
    """What flexjoint recorded of a finished trial: ``objective`` (the aggregate, unpenalised),
    ``feasible``, ``constraints`` (each limit's excess) and ``runs`` (each scenario's metrics)."""
    return trial.user_attrs.get(RESULT, {})


#: The user attribute that marks a trial of a whole batch: [first trial number, completed
#: trials before the batch, trials in the batch].
BATCH_MARK = "flexjoint_batch"
#: The user attribute of a trial failed on resuming because its batch was never whole.
LOST = "flexjoint_lost"


def _finished(study) -> int:
    """The completed trials: the budget (a lost trial does not count)."""
    return sum(t.state.name == "COMPLETE" for t in study.get_trials(deepcopy=False))


def _pending(study, opt) -> list:
    """The running trials of the batch in flight if it was asked whole; otherwise they are
    failed (the batch is asked again) and the list is empty."""
    trials = study.get_trials(deepcopy=False)
    running = [t for t in trials if t.state.name == "RUNNING"]
    if not running:
        return []
    marks = {tuple(t.user_attrs.get(BATCH_MARK, ())) for t in running}
    if len(marks) == 1 and () not in marks:
        mark = marks.pop()
        if sum(tuple(t.user_attrs.get(BATCH_MARK, ())) == mark for t in trials) == mark[2]:
            return running
    for t in running:
        opt.trial.Trial(study, t._trial_id).set_user_attr(LOST, "killed while its batch was being asked")
        study.tell(t.number, state=opt.trial.TrialState.FAIL)
    return []


def _tell(study, plan: Plan, trial, rows: list[dict]) -> None:
    for row, t_end in zip(rows, plan.t_end):
        row["t_end"] = t_end
    value = plan.objective.value(rows)
    violations = [limit.violation(rows) for limit in plan.limits]
    feasible = all(v <= 0 for v in violations)
    trial.set_user_attr(RESULT, {"objective": value, "feasible": feasible, "constraints": violations,
                                 "runs": [_compact(case.name, row) for case, row in zip(plan.cases, rows)]})
    if plan.constrained:  # the sampler's own constraint handling (Trial.set_constraint)
        for limit, excess in zip(plan.limits, violations):
            trial.set_constraint(limit.text, excess)
    elif not feasible:
        value += plan.objective.penalty * (2.0 + max(violations))
    study.tell(trial, value)


def _compact(case: str, row: dict) -> dict:
    keep = {k: v for k, v in row.items() if k not in ("loop", "wall_time", "t_end")}
    return {"case": case, **keep}


def _best_value(study, plan: Plan) -> float | None:
    best = best_trial(study)
    return None if best is None else result(best)["objective"]


def best_trial(study):
    """The feasible finished trial of the least objective (the lowest number among equals), or
    None."""
    done = [t for t in study.get_trials(deepcopy=False)
            if t.state.name == "COMPLETE" and result(t).get("feasible", True)]
    if not done:
        return None
    return min(done, key=lambda t: (result(t)["objective"], t.number))


def check_budget(plan: Plan, trials: int, steps_per_case: list[int]) -> None:
    """Refuse a study whose runs could not finish: more RK4 steps in all than one run may take."""
    from ...engine.simulate import MAX_STEPS
    from ..sweep.design import MAX_RUNS

    if trials < 1:
        raise InputError("--trials", f"must be >= 1, got {trials}")
    total_runs = trials * len(plan.cases)
    if total_runs > MAX_RUNS:
        raise InputError("--trials", f"{trials} trials x {len(plan.cases)} scenarios = {total_runs:.3g} runs, above the "
                                     f"limit of {MAX_RUNS:.0e}; lower --trials or the scenario set")
    steps = trials * sum(steps_per_case)
    if steps > MAX_STEPS:
        raise InputError("--trials", f"{trials} trials x {len(plan.cases)} scenarios x {sum(steps_per_case) / len(plan.cases):.3g} "
                                     f"RK4 steps a run = {steps:.3g} steps, above the limit of {MAX_STEPS:.0e}; lower "
                                     "--trials, the scenario set or simulation.t_final")

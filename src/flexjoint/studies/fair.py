"""A fair comparison of controllers: every one tuned with the same budget, judged on conditions
it was not tuned on (``flexjoint tune-compare``).

Each named controller gets the same study (:func:`flexjoint.studies.tune.tune`): the same sampler, seed,
number of trials, training conditions, objective, limits and ``--set`` values (so the same
reference, drive and sample rate), over its own search space (``matrix/search.toml``). Then
each runs at its typed gains (``matrix/controllers.toml``) and at its tuned ones under the
training and the held-out conditions, as single runs (:func:`flexjoint.studies.compare.execute`; held-out
conditions may add measurement noise), and :mod:`flexjoint.studies.fair_report` writes what they show.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from .compare import Run, run_matrix
from ..util.errors import InputError
from ..scenario.matrices import condition_overrides, conditions, controller_table, controllers, fits, search_spaces


@dataclass
class Entry:
    """One controller of the comparison: its study and its rows at typed and tuned gains."""

    name: str
    params: list[str]
    result: Any  # flexjoint.studies.tune.TuneResult
    typed: dict[str, dict]  # condition -> row
    tuned: dict[str, dict]


def _check(scenario, names: list[str], train: list[str], test: list[str]) -> None:
    table, conds, spaces = controllers(), conditions(), search_spaces()
    electric = scenario.drive.R is not None
    for name in names:
        if name not in table:
            raise InputError("--controllers", f"unknown controller {name!r}; choose from {', '.join(spaces)}")
        if name not in spaces:
            raise InputError("--controllers", f"{name!r} has no search space in matrix/search.toml; choose from "
                                              f"{', '.join(k for k in spaces if k in table)}")
        if not fits(table[name], electric):
            raise InputError("--controllers", f"{name!r} does not run on this drive")
    for label, names_ in (("--train", train), ("--test", test)):
        for name in names_:
            if name not in conds:
                raise InputError(label, f"unknown condition {name!r}; choose from {', '.join(conds)}")
    noisy = next((c for c in train if any(k.startswith("noise.") for k in conds[c].get("set", {}))), None)
    if noisy is not None:
        raise InputError("--train", f"{noisy!r} adds measurement noise, which the studies' batches would run in the "
                                    "Python loop (about a thousand times slower); keep it among the held-out conditions")
    shared = sorted(set(train) & set(test))
    if shared:
        raise InputError("--test", f"{shared[0]!r} is a training condition too; held-out conditions are the ones a "
                                   "controller was not tuned on")
    if not train or not test:
        raise InputError("--train" if not train else "--test", "needs at least one condition")


def fair_comparison(scenario: str, names: list[str], train: list[str], test: list[str], trials: int, out: Path, *,
                    seed: int = 0, sets: dict | None = None, objective: str = "mise", aggregate: str = "max",
                    limits: list[str] = (), sampler: str = "tpe", batch: int = 8, jobs: int = 2,
                    quiet: bool = True, echo: Callable[[str], None] | None = None) -> Path:
    """Tune every controller of ``names`` alike, then run each at typed and tuned gains under the
    ``train`` and the held-out ``test`` conditions; returns the path of ``out/FAIR.md``.

    Parameters
    ----------
    scenario : str
        The arm, drive, reference and integrator every controller runs on.
    names : list of str
        Named controllers (``matrix/controllers.toml``) with a search space (``matrix/search.toml``).
    train, test : list of str
        Named conditions: the studies' scenario set, and the held-out ones.
    trials : int
        The budget: finished trials of every controller's study.
    seed, objective, aggregate, limits, sampler, batch
        As for :func:`flexjoint.studies.tune.tune`, the same for every controller.
    jobs : int
        Processes for the evaluation runs.
    """
    from .fair_report import write_fair_report
    from ..scenario.schema import load_scenario
    from .tune import tune

    base = load_scenario(scenario, sets)
    _check(base, names, train, test)
    out = Path(out)
    entries = []
    for name in names:
        table = controller_table(base, name)
        params = [f"controller.{key}={dist}" for key, dist in search_spaces()[name].items()]
        if echo:
            echo(f"{name}: tuning {', '.join(search_spaces()[name])} over {', '.join(train)} ({trials} trials)")
        result = tune(scenario, out / name, params, trials, seed=seed, sets={**(sets or {}), "controller": table},
                      objective=objective, aggregate=aggregate, over=train, limits=list(limits), sampler=sampler,
                      batch=batch, quiet=quiet)
        if echo:
            echo(f"  no feasible trial in {trials}" if result.best_value is None else
                 f"  best {objective} ({aggregate}) {result.best_value:.4g} at {result.best_params}")
        entries.append((name, params, table, result))
    runs, keys = [], []
    for name, _, table, result in entries:
        for gains, over in (("typed", {}), ("tuned", result.best_overrides)):
            if over is None:  # no feasible trial: nothing tuned to run
                continue
            for cond in [*train, *test]:
                items = (("controller", table), *over.items(), *condition_overrides(base, cond).items(),
                         *(sets or {}).items())
                runs.append(Run(scenario, name, cond, items))
                keys.append((name, gains, cond))
    if echo:
        echo(f"evaluating {len(runs)} runs: typed and tuned gains x {len(train)} training + {len(test)} held-out "
             "conditions")
    rows = run_matrix(runs, jobs)
    found = {key: row for key, row in zip(keys, rows)}
    done = [Entry(name, params, result, {c: found[(name, "typed", c)] for c in [*train, *test]},
                  {c: found[(name, "tuned", c)] for c in [*train, *test] if (name, "tuned", c) in found})
            for name, params, _, result in entries]
    return write_fair_report(done, base, train, test, trials, out, objective=objective, aggregate=aggregate,
                             limits=list(limits), sampler=sampler, seed=seed, sets=sets or {})

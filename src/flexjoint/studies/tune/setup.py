"""From a command's options to a checked study plan: every bad input is refused here, before any
run (unknown keys, empty ranges, parameters the controller does not have, unknown metrics and
conditions, a budget that could not finish)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ...util.errors import InputError
from ...scenario.schema import _apply, _read, load_scenario, parse_value, scenario_folder, validate_raw
from ..sweep.design import expand, make_draws, parse_sample
from .objective import DEFAULT_PENALTY, Objective, cases, default_limits, parse_limit
from .space import Param, check, overrides, parse_param
from .study import BATCH, SAMPLERS, Plan, check_budget, grid_size

RECORD = "tune.json"


def base_raw(scenario: str, sets: dict | None) -> tuple[dict, Path | None]:
    """The raw scenario with the ``--set`` overrides applied, and the folder its files are
    relative to (what the runs of :mod:`flexjoint.studies.sweep.backends` take)."""
    raw, origin = _read(scenario)
    raw.setdefault("name", Path(str(scenario)).stem)
    for key, value in (sets or {}).items():
        _apply(raw, key, parse_value(value) if isinstance(value, str) else value)
    return raw, scenario_folder(scenario, origin)


def make_plan(scenario: str, params: list[str], *, sets: dict | None = None, objective: str = "mise",
              aggregate: str = "mean", over: list[str] | None = None, sample: list[str] = (), samples: int = 0,
              limits: list[str] = (), robot_limits: bool = True, sampler: str = "tpe", seed: int = 0,
              batch: int = BATCH, penalty: float = DEFAULT_PENALTY, trials: int = 1) -> tuple[Plan, tuple, Any]:
    """The checked plan of a study, the base ``(raw, folder)`` its runs start from, and the base
    scenario."""
    base = load_scenario(scenario, sets)
    resolved = base.model_dump()
    arm = base._built[0]
    n, electric = arm.n, base.drive.R is not None
    parsed = [parse_param(p) for p in params]
    check(parsed, resolved, n)
    if sampler not in SAMPLERS:
        raise InputError("--sampler", f"unknown sampler {sampler!r}; choose one of {', '.join(SAMPLERS)}")
    if not isinstance(batch, int) or batch < 1:
        raise InputError("--batch", f"must be an integer >= 1, got {batch!r}")
    if seed < 0:
        raise InputError("--seed", f"must be >= 0, got {seed}")
    draws = None
    if sample or samples:
        if not sample:
            raise InputError("--over-samples", "needs --sample key=DIST: what to draw")
        if samples < 1:
            raise InputError("--over-samples", "--sample needs --over-samples N (N >= 1) draws")
        samplers = expand(resolved, [parse_sample(s) for s in sample])
        for s in samplers:
            p = next((p for p in parsed if _overlap(s.key, p.key)), None)
            if p is not None:
                raise InputError(f"--sample {s.key}", f"--param {p.key} tunes it too; draw another key")
        draws = make_draws(resolved, samplers, samples, seed)
    case_list = cases(base, list(over or []), draws)
    noisy = next((c.name for c in case_list if any(k.startswith("noise.") for k in c.overrides)), None)
    if noisy is not None:
        raise InputError("--over", f"{noisy!r} adds measurement noise, which batches run in the Python loop (about a "
                                   "thousand times slower than the compiled one); keep it for a held-out set "
                                   "(flexjoint tune-compare --test)")
    for p in parsed:
        for case in case_list:
            if any(_overlap(k, p.key) for k in case.overrides):
                raise InputError(f"--param {p.key}", f"the scenario {case.name!r} of the set sets it too; tune it or "
                                                     "vary it, not both")
    goal = Objective.parse(objective, aggregate, n, electric, penalty)
    bounds = [parse_limit(text, n, electric) for text in limits]
    if robot_limits:
        bounds += [b for b in default_limits(base) if all(x.metric != b.metric for x in bounds)]
    raw, folder = base_raw(scenario, sets)
    t_end, steps = [], []
    probes = _probes(parsed)
    for case in case_list:
        for probe in probes:
            run = {**overrides(parsed, probe, resolved, n), **case.overrides}
            try:
                checked = validate_raw(raw, run, folder, parsed=True)
            except InputError as exc:
                param = next((p.key for p in parsed if _overlap(exc.field, p.key)), None)
                at = ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in probe.items())
                where = f"--param {param}" if param else exc.field
                raise InputError(where, f"{exc.problem} (at {at}, scenario {case.name!r})") from None
        sim = checked.simulation
        t_end.append(sim.t_final)
        steps.append(int(round(sim.t_final / sim.dt)))
    plan = Plan(tuple(parsed), tuple(case_list), goal, tuple(bounds), sampler, seed, batch, resolved, n, tuple(t_end))
    if sampler == "grid" and trials > grid_size(plan):
        raise InputError("--trials", f"{trials} trials exceed the grid's {grid_size(plan)} points; lower --trials")
    check_budget(plan, trials, steps)
    return plan, (raw, folder), base


def _overlap(a: str, b: str) -> bool:
    """Whether two dotted keys name the same value or one holds the other."""
    return a == b or a.startswith(b + ".") or b.startswith(a + ".")


def _probes(params: list[Param]) -> list[dict]:
    """Trial values to validate every case with: every parameter at its lower bound, then at its
    upper bound (every choice is tried)."""
    low = {p.key: p.args[0] for p in params}
    high = {p.key: p.args[-1] for p in params}
    out = [low, high]
    for p in params:
        if p.kind == "choice":
            out += [{**low, p.key: v} for v in p.args[1:-1]]
    return out


def record(plan: Plan, scenario: str, sets: dict | None) -> dict:
    """What ``tune.json`` holds: the design a resumed study must share."""
    return {"scenario": str(scenario), "set": {k: str(v) for k, v in (sets or {}).items()},
            "params": [f"{p.key}={p.text}" for p in plan.params], "objective": plan.objective.metric,
            "aggregate": plan.objective.aggregate, "penalty": plan.objective.penalty,
            "cases": {c.name: c.overrides for c in plan.cases}, "limits": [lim.text for lim in plan.limits],
            "sampler": plan.sampler, "seed": plan.seed, "batch": plan.batch}


def check_record(out: Path, new: dict) -> None:
    """A study folder holds one design: resuming it with other options is refused."""
    path = Path(out) / RECORD
    if not path.is_file():
        return
    try:
        old = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, OSError):
        raise InputError("--out", f"{path} is not a study record flexjoint wrote; choose another --out") from None
    differ = [k for k in new if old.get(k) != json.loads(json.dumps(new[k]))]
    if differ:
        raise InputError("--out", f"{out} holds a study with a different {', '.join(differ)}; re-run it with the same "
                                  "options (only --trials may grow), or choose another --out")

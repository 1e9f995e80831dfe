"""What a study leaves in its folder: ``trials.parquet`` (one row per trial), ``best.toml`` (the
scenario with the best values, runnable as it is), ``baseline.json`` (the scenario's own values
on the same set) and ``TUNING.md`` with its figures."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ...util.atomic import write_text_atomic
from ..sweep.store import flatten, write_table
from .study import Plan, best_trial, result

#: Metrics the before/after figure shows, with their axis labels.
SHOWN = (("mise", "MISE (rad²)"), ("max_abs_error", "max |e| (rad)"), ("max_abs_torque", "peak |τ_m| (N·m)"))


def trial_rows(study, plan: Plan) -> list[dict]:
    """One row per trial: number, state, its parameters by scenario key, objective, feasibility,
    the largest limit excess, and every metric of every scenario of the set (``<case>/<metric>``)."""
    rows = []
    for t in study.get_trials(deepcopy=False):
        row = {"trial": t.number, "state": t.state.name.lower()}
        row.update({p.key: t.params.get(p.key) for p in plan.params})
        attrs = result(t)
        row["objective"] = attrs.get("objective", math.nan)
        row["feasible"] = attrs.get("feasible")
        row["limit_excess"] = max(attrs.get("constraints") or [math.nan])
        for run in attrs.get("runs", []):
            case = run["case"]
            for key, value in flatten({k: v for k, v in run.items() if k != "case"}).items():
                row[f"{case}/{key}"] = value
        rows.append(row)
    return rows


def write_trials(study, plan: Plan, out: Path) -> Path:
    path = Path(out) / "trials.parquet"
    write_table(path, trial_rows(study, plan))
    return path


def best_overrides(study, plan: Plan) -> dict | None:
    best = best_trial(study)
    return None if best is None else plan.overrides(dict(best.params))


def write_best(study, plan: Plan, raw_base: tuple, out: Path, name: str) -> Path | None:
    """``best.toml``: the base scenario with the best trial's values, validated and resolved."""
    from ...scenario.schema import dump_scenario, validate_raw

    best = best_trial(study)
    if best is None:
        return None
    raw, folder = raw_base
    raw = dict(raw)
    provenance = dict(raw.get("provenance") or {})
    provenance["tuned"] = (f"flexjoint tune, trial {best.number} of {len(study.trials)}: {plan.objective.metric} "
                           f"({plan.objective.aggregate} over {', '.join(c.name for c in plan.cases)}) = "
                           f"{result(best)['objective']:.6g}; tuned " +
                           ", ".join(f"{p.key} ({p.text})" for p in plan.params))
    raw["provenance"] = provenance
    raw["name"] = f"{name} (tuned)"
    scenario = validate_raw(raw, plan.overrides(dict(best.params)), folder, parsed=True)
    path = Path(out) / "best.toml"
    write_text_atomic(path, dump_scenario(scenario))
    return path


def _axes(size=(7, 3.6)):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    return path


def _wrap(title: str, width: int = 72) -> str:
    """A figure title on lines short enough for the figure (a scenario's overrides can be long)."""
    import textwrap

    return "\n".join(textwrap.wrap(title, width)) or title


def figures(study, plan: Plan, baseline: list[dict] | None, out: Path, title: str) -> dict[str, Path]:
    """The study's figures in ``out/figures``: objective by trial with the best so far, objective
    against each parameter, parameter importances, and the best values against the scenario's own
    per scenario of the set."""
    folder = Path(out) / "figures"
    folder.mkdir(parents=True, exist_ok=True)
    done = [t for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"]
    paths: dict[str, Path] = {}
    if not done:
        return paths
    number = np.array([t.number for t in done])
    value = np.array([result(t)["objective"] for t in done])
    feasible = np.array([bool(result(t).get("feasible", True)) for t in done])
    log = bool((value > 0).all() and value.max() / value.min() > 100)

    fig = _axes()
    ax = fig.add_subplot()
    ax.scatter(number[feasible], value[feasible], s=12, color="tab:blue", label="feasible trial")
    if (~feasible).any():
        ax.scatter(number[~feasible], value[~feasible], s=14, marker="x", color="crimson",
                   label="breaks a limit")
    masked = np.where(feasible, value, np.inf)
    so_far = np.minimum.accumulate(masked)
    ok = np.isfinite(so_far)
    ax.step(number[ok], so_far[ok], where="post", color="black", lw=1.4, label="best so far")
    ax.set(xlabel="trial", ylabel=_label(plan), title=_wrap(f"{title}: objective by trial"))
    if log:
        ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    paths["history"] = _save(fig, folder / "objective_by_trial.png")

    k = len(plan.params)
    cols = min(k, 3)
    fig = _axes((3.3 * cols, 2.9 * math.ceil(k / cols)))
    for i, p in enumerate(plan.params):
        ax = fig.add_subplot(math.ceil(k / cols), cols, i + 1)
        xs = [t.params[p.key] for t in done]
        if p.kind == "choice":
            labels = [str(v) for v in p.args]
            xs = [labels.index(str(v)) for v in xs]
            ax.set_xticks(range(len(labels)), labels)
        ax.scatter(np.asarray(xs)[feasible], value[feasible], s=10, color="tab:blue")
        if (~feasible).any():
            ax.scatter(np.asarray(xs)[~feasible], value[~feasible], s=12, marker="x", color="crimson")
        ax.set_xlabel(p.key + (" (factor)" if p.relative else ""), fontsize=8)
        if p.kind == "loguniform":
            ax.set_xscale("log")
        if log:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
        if i % cols == 0:
            ax.set_ylabel(_label(plan), fontsize=8)
    fig.suptitle(_wrap(f"{title}: objective against each parameter"), fontsize=10)
    paths["parameters"] = _save(fig, folder / "objective_by_parameter.png")

    weights = importances(study, plan)
    if weights:
        fig = _axes((6, 0.5 + 0.45 * len(weights)))
        ax = fig.add_subplot()
        names = list(weights)[::-1]
        ax.barh(names, [weights[n] for n in names], color="tab:blue")
        ax.set(xlabel="importance (PED-ANOVA, normalised)", title=_wrap(f"{title}: parameter importances"))
        ax.grid(alpha=0.3, axis="x")
        paths["importances"] = _save(fig, folder / "importances.png")

    best = best_trial(study)
    if best is not None and baseline is not None:
        fig = _axes((3.4 * len(SHOWN), 3.4))
        cases = [c.name for c in plan.cases]
        tuned = {r["case"]: r for r in result(best)["runs"]}
        start = {r["case"]: r for r in baseline}
        x = np.arange(len(cases))
        for i, (metric, label) in enumerate(SHOWN):
            ax = fig.add_subplot(1, len(SHOWN), i + 1)
            for shift, rows, name, color in ((-0.2, start, "scenario's values", "tab:gray"),
                                             (0.2, tuned, f"best (trial {best.number})", "tab:blue")):
                heights = [_peak(rows[c].get(metric)) if rows[c].get("status") == "ok" else np.nan for c in cases]
                ax.bar(x + shift, heights, width=0.4, color=color, label=name)
                for xi, h, c in zip(x, heights, cases):
                    if not np.isfinite(h):
                        ax.text(xi + shift, 0, "✕", ha="center", va="bottom", color="crimson", fontsize=9)
            ax.set_xticks(x, cases, rotation=30 if len(cases) > 3 else 0, ha="right" if len(cases) > 3 else "center",
                          fontsize=8)
            ax.set_ylabel(label, fontsize=9)
            values = [_peak(r.get(metric)) for rows in (start, tuned) for r in rows.values() if r.get("status") == "ok"]
            values = [v for v in values if np.isfinite(v) and v > 0]
            if values and max(values) / min(values) > 100:
                ax.set_yscale("log")
            ax.grid(alpha=0.3, axis="y")
            if i == 0:
                ax.legend(fontsize=7)
        fig.suptitle(_wrap(f"{title}: the scenario's values and the best trial's, per scenario of the set "
                           "(✕: diverged or refused)", 100), fontsize=10)
        paths["before_after"] = _save(fig, folder / "best_against_start.png")
    return paths


def _peak(value) -> float:
    if isinstance(value, (list, tuple)):
        return float(max(value)) if value else math.nan
    return float(value) if value is not None else math.nan


def _label(plan: Plan) -> str:
    return f"{plan.objective.metric} ({plan.objective.aggregate})"


def importances(study, plan: Plan) -> dict[str, float]:
    """Optuna's PED-ANOVA importances of the parameters over the finished trials (how much each
    parameter's distribution in the best 10 % of the trials differs from the whole; the evaluator
    that needs no scikit-learn); empty with fewer than two trials."""
    from .journal import optuna

    opt = optuna()
    done = [t for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"]
    if len(done) < 2 or len(plan.params) < 2:
        return {p.key: 1.0 for p in plan.params} if done and len(plan.params) == 1 else {}
    evaluator = opt.importance.PedAnovaImportanceEvaluator()
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "computes the importances ... to achieve low target values"
            return opt.importance.get_param_importances(study, evaluator=evaluator,
                                                        target=lambda t: result(t)["objective"])
    except (RuntimeError, ValueError):  # too few distinct values to split on
        return {}


def write_report(study, plan: Plan, baseline: list[dict] | None, out: Path, name: str, record: dict,
                 wall_time: float | None = None) -> Path:
    """``TUNING.md``: the design, the best trial against the scenario's own values per scenario,
    and the figures."""
    out = Path(out)
    paths = figures(study, plan, baseline, out, name)
    trials = study.get_trials(deepcopy=False)
    done = [t for t in trials if t.state.name == "COMPLETE"]
    feasible = [t for t in done if result(t).get("feasible", True)]
    best = best_trial(study)
    lines = [f"# Tuning of {name}", "",
             f"{len(done)} finished trials ({len(feasible)} feasible, {len(trials) - len(done)} failed or running) "
             f"with the {plan.sampler} sampler, seed {plan.seed}, in batches of {plan.batch}.", "",
             "| what | value |", "|---|---|",
             f"| objective | `{plan.objective.metric}`, {plan.objective.aggregate} over the scenario set "
             f"(a run that diverged or was refused counts as a penalty of {plan.objective.penalty:g}) |",
             f"| scenario set | {', '.join(f'`{c.name}`' for c in plan.cases)} |",
             f"| limits | {'; '.join(f'`{lim.text}` ({lim.source})' for lim in plan.limits) or 'none'} |",
             "| search space | " + "; ".join(f"`{p.key}` = {p.text}" for p in plan.params) + " |"]
    if wall_time is not None:
        lines.append(f"| wall time of this call | {wall_time:.1f} s |")
    lines.append("")
    if best is None:
        lines += ["No feasible trial yet: every finished trial broke a limit or none finished.", ""]
    else:
        lines += [f"## Best: trial {best.number}, {plan.objective.metric} = {result(best)['objective']:.4g}", "",
                  "| parameter | scenario's value | best |", "|---|---|---|"]
        from ..sweep.design import lookup
        from .space import at_edge, split_joint

        for p in plan.params:
            key, joint = split_joint(p.key, plan.resolved, plan.n)
            start = lookup(plan.resolved, key)
            if joint is not None:
                start = np.broadcast_to(np.asarray(start, dtype=float), (plan.n,))[joint - 1]
            value = best.params[p.key]
            shown = f"{value:.4g}" if isinstance(value, float) else str(value)
            if p.relative:
                shown = f"{shown} x the scenario's"
            if at_edge(p, value):
                shown += " (at the edge of its range: widen it)"
            lines.append(f"| `{p.key}` | {_fmt(start)} | {shown} |")
        lines += ["", "Per scenario of the set, the scenario's own values against the best trial's:", "",
                  "| scenario | MISE, own | MISE, best | max abs(e), own | best | peak abs(τ_m), own | best | status, own | best |",
                  "|---|---|---|---|---|---|---|---|---|"]
        tuned = {r["case"]: r for r in result(best)["runs"]}
        start_rows = {r["case"]: r for r in (baseline or [])}
        for c in plan.cases:
            s, b = start_rows.get(c.name, {}), tuned[c.name]
            lines.append(f"| `{c.name}` | {_fmt(s.get('mise'))} | {_fmt(b.get('mise'))} | "
                         f"{_fmt(_peak(s.get('max_abs_error')))} | {_fmt(_peak(b.get('max_abs_error')))} | "
                         f"{_fmt(_peak(s.get('max_abs_torque')))} | {_fmt(_peak(b.get('max_abs_torque')))} | "
                         f"{s.get('status', '—')} | {b.get('status')} |")
        lines += ["", "`best.toml` is the scenario with these values: `flexjoint run best.toml` runs it.", ""]
    weights = importances(study, plan)
    if weights:
        lines += ["## Parameter importances (Optuna's PED-ANOVA)", "", "| parameter | importance |", "|---|---|"]
        lines += [f"| `{k}` | {v:.3f} |" for k, v in weights.items()] + [""]
    captions = {"history": "The objective of every trial, and the best feasible one so far.",
                "parameters": "The objective against each parameter (x: broke a limit).",
                "importances": "How much each parameter decides whether a trial is among the best 10 % "
                               "(Optuna's PED-ANOVA, normalised to sum to 1).",
                "before_after": "The scenario's own values and the best trial's, per scenario of the set."}
    lines += ["## Figures", ""]
    for key, path in paths.items():
        lines += [captions[key], "", f"![{key}]({path.relative_to(out).as_posix()})", ""]
    lines += ["## How to reproduce", "", "```", "flexjoint " + " ".join(record.get("command", [])), "```", "",
              "The same command resumes the study (re-running only what did not finish) or, with a larger "
              "`--trials`, extends it; the same seed gives the same trials and the same best.", ""]
    path = out / "TUNING.md"
    write_text_atomic(path, "\n".join(lines))
    return path


def _fmt(x) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    if isinstance(x, (list, tuple)):
        return "[" + ", ".join(_fmt(v) for v in x) + "]"
    return f"{x:.4g}" if isinstance(x, (int, float)) else str(x)


def write_baseline(rows: list[dict], plan: Plan, out: Path) -> None:
    data = [{"case": c.name, **{k: v for k, v in r.items() if k not in ("loop", "wall_time", "t_end")}}
            for c, r in zip(plan.cases, rows)]
    write_text_atomic(Path(out) / "baseline.json", json.dumps(data, indent=1) + "\n")


def read_baseline(out: Path) -> list[dict] | None:
    path = Path(out) / "baseline.json"
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None

"""``FAIR.md`` of ``flexjoint tune-compare``: every controller at its typed and its tuned gains,
on the training and the held-out conditions, effort beside tracking, and what the numbers say.

A run is *lost* when it did not finish ok or its max |e| passed 0.5 rad (the threshold of
``flexjoint compare``). A controller's score over a set of conditions is the study's aggregate
(``max``, ``mean`` or ``cvar``) of their MISE, a lost run counting as infinite: so a controller
that loses the arm anywhere in the set ranks after every one that does not.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..util.atomic import write_text_atomic

LOST_ERROR = 0.5  # rad, as flexjoint compare


def lost(row: dict) -> bool:
    return row["status"] != "ok" or not (max(row["max_abs_error"]) <= LOST_ERROR)


def score(rows: list[dict], aggregate: str) -> float:
    values = np.sort([math.inf if lost(r) else r["mise"] for r in rows])
    if aggregate == "mean":
        return float(values.mean())
    if aggregate == "max":
        return float(values[-1])
    alpha = float(aggregate.split(":")[1])
    worst = max(1, math.ceil((1.0 - alpha) * values.size - 1e-9))
    return float(values[-worst:].mean())


def _e(x: float) -> str:
    return "lost" if not math.isfinite(x) else f"{x:.3g}"


def _cell(row: dict) -> str:
    if row["status"] != "ok":
        return "diverged" if row["status"].startswith("diverged") else "failed"
    return f"{row['mise']:.3g}" + (" (lost)" if lost(row) else "")


def _effort(rows: list[dict]) -> tuple[float, float]:
    """Mean over the runs of the largest joint's RMS torque, and the peak torque over them."""
    ok = [r for r in rows if r["status"] == "ok"]
    if not ok:
        return math.nan, math.nan
    return float(np.mean([max(r["rms_torque"]) for r in ok])), float(max(max(r["max_abs_torque"]) for r in ok))


def write_fair_report(entries: list, base, train: list[str], test: list[str], trials: int, out: Path, *,
                      objective: str, aggregate: str, limits: list[str], sampler: str, seed: int, sets: dict) -> Path:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lines = [f"# A fair comparison on `{base.name}`", "",
             "Every controller was tuned by `flexjoint tune` with the same budget and the same rules, then run at "
             "its typed gains (`matrix/controllers.toml`) and at its tuned ones on the training conditions and on "
             "held-out ones it was not tuned on.", "",
             "| what | the same for every controller |", "|---|---|",
             f"| budget | {trials} trials, {sampler} sampler, seed {seed} |",
             f"| objective | `{objective}`, {aggregate} over the training conditions |",
             f"| training conditions | {', '.join(f'`{c}`' for c in train)} |",
             f"| held-out conditions | {', '.join(f'`{c}`' for c in test)} |",
             f"| limits | {', '.join(f'`{lim}`' for lim in limits) or 'none'}"
             f"{' and the robot file effort limits' if base.arm.urdf else ''} |",
             f"| scenario | `{base.name}`: its arm, drive, reference, integrator (dt {base.simulation.dt:g} s, "
             f"{base.simulation.t_final:g} s) |"]
    if sets:
        lines.append(f"| overrides | {', '.join(f'`{k}={v}`' for k, v in sets.items())} |")
    lines += ["", f"A run is lost when it does not finish ok or its max abs(e) passes {LOST_ERROR} rad; a score is the "
              f"{aggregate} of the MISE (rad²) over a set of conditions, a lost run counting as infinite (shown as "
              "lost). Effort: the mean over the held-out runs of the largest joint's RMS motor torque, and the peak "
              "motor torque over them (N·m).", "",
              "## Scores", "",
              "| controller | gains | training score | held-out score | held-out runs lost | RMS τ_m | peak τ_m |",
              "|---|---|---|---|---|---|---|"]
    scores = {}
    for e in entries:
        for gains, rows in (("typed", e.typed), ("tuned", e.tuned)):
            if not rows:
                lines.append(f"| {e.name} | tuned | no feasible trial | — | — | — | — |")
                continue
            tr = score([rows[c] for c in train], aggregate)
            te = score([rows[c] for c in test], aggregate)
            scores[(e.name, gains)] = (tr, te)
            n_lost = sum(lost(rows[c]) for c in test)
            rms, peak = _effort([rows[c] for c in test])
            lines.append(f"| {e.name} | {gains} | {_e(tr)} | {_e(te)} | {n_lost}/{len(test)} | {rms:.3g} | "
                         f"{peak:.3g} |")
    lines += ["", "## MISE by condition (rad²)", "",
              "| controller | gains | " + " | ".join(f"{c}{' (train)' if c in train else ''}" for c in [*train, *test])
              + " |", "|---|---|" + "---|" * (len(train) + len(test))]
    for e in entries:
        for gains, rows in (("typed", e.typed), ("tuned", e.tuned)):
            if rows:
                lines.append(f"| {e.name} | {gains} | " + " | ".join(_cell(rows[c]) for c in [*train, *test]) + " |")
    lines += ["", "## Tuned gains", "", "| controller | key | typed | tuned | study |", "|---|---|---|---|---|"]
    from .tune.space import at_edge, parse_param

    for e in entries:
        edges = {p.key for p in map(parse_param, e.params)
                 if e.result.best_params and at_edge(p, e.result.best_params[p.key])}
        for key, value in (e.result.best_overrides or {}).items():
            edge = " (at the edge of its range)" if key in edges else ""
            lines.append(f"| {e.name} | `{key}` | {_fmt(_typed(base, e.name, key))} | {_fmt(value)}{edge} | "
                         f"[{e.name}/TUNING.md]({e.name}/TUNING.md) |")
    lines += ["", "## What the numbers say", ""]
    lines += findings(entries, scores, train, test)
    path = out / "FAIR.md"
    write_text_atomic(path, "\n".join(lines) + "\n")
    return path


def _typed(base, name: str, key: str):
    from ..scenario.matrices import controller_table

    table = controller_table(base, name)
    field = key.split(".", 1)[1]
    if field in table:
        return table[field]
    params = base.controller.model_dump() if base.controller.kind == table["kind"] else {}
    return params.get(field, "default")


def _fmt(v) -> str:
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _ratio(a: float, b: float) -> str:
    if not (math.isfinite(a) and math.isfinite(b)):
        return "—"
    return f"{a / b:.3g}x" if b > 0 else "—"


def _names(conditions: list[str]) -> str:
    return ", ".join(f"`{c}`" for c in conditions) or "none"


def findings(entries: list, scores: dict, train: list[str], test: list[str]) -> list[str]:
    """The comparison's answers, computed from the rows (only for the controllers present)."""
    names = {e.name for e in entries}
    by = {e.name: e for e in entries}
    out = []

    def tuned(name):
        return scores.get((name, "tuned"), (math.inf, math.inf))

    def versus(a, b, question):
        ta, tb = tuned(a), tuned(b)
        rows_a, rows_b = by[a].tuned, by[b].tuned
        if not rows_a or not rows_b:
            out.append(f"- **{question}** Not answered: {a if not rows_a else b} found no feasible gains.")
            return
        wins = [c for c in test if not lost(rows_a[c]) and (lost(rows_b[c]) or rows_a[c]["mise"] < rows_b[c]["mise"])]
        losses = [c for c in test if c not in wins]
        per_condition = (f"Per held-out condition {a} is better under {_names(wins)} and worse or tied under "
                         f"{_names(losses)}.")
        training = f"training {_e(ta[0])} against {_e(tb[0])} ({_ratio(ta[0], tb[0])})"
        if math.isfinite(ta[1]) or math.isfinite(tb[1]):
            verdict = "yes" if ta[1] < tb[1] else "no"
            out.append(f"- **{question}** {verdict.capitalize()}, on the held-out score: tuned {a} {_e(ta[1])} against "
                       f"tuned {b} {_e(tb[1])} ({_ratio(ta[1], tb[1])}); {training}. {per_condition}")
            return
        lost_a = [c for c in test if lost(rows_a[c])]
        lost_b = [c for c in test if lost(rows_b[c])]
        held = [c for c in test if c not in lost_a and c not in lost_b]
        if not held:
            out.append(f"- **{question}** Not decided: tuned, both lose every held-out condition; {training}.")
            return
        sa, sb = (max(rows[c]["mise"] for c in held) for rows in (rows_a, rows_b))
        verdict = "yes" if sa < sb else "no"
        out.append(f"- **{question}** Neither holds every held-out condition: tuned {a} loses {_names(lost_a)}, "
                   f"tuned {b} {_names(lost_b)}. On the {len(held)} both hold, {verdict}: {a} {_e(sa)} against {b} "
                   f"{_e(sb)} ({_ratio(sa, sb)}); {training}. {per_condition}")

    if {"fl", "fl-comp"} <= names:
        versus("fl-comp", "fl", "Once FL and FL + compensator are both tuned, does the compensator help?")
        gamma = (by["fl-comp"].result.best_params or {}).get("controller.gamma")
        if gamma is not None:
            out.append(f"  The study chose a compensator rate of {gamma:.3g} x the typed (100, 10, 10).")
    if {"dafc-comp", "pd"} <= names:
        versus("dafc-comp", "pd", "Does the decentralized scheme (dafc + compensator) beat PD at an equal budget?")
    ranked = sorted(((scores[(e.name, "tuned")][1], e.name) for e in entries if (e.name, "tuned") in scores))
    if ranked:
        best = ranked[0]
        order = ", ".join(f"{n} {_e(s)}" for s, n in ranked)
        out.append(f"- **Which scheme is most robust on the held-out conditions?** {best[1]}, with a held-out "
                   f"score of {_e(best[0])}. All tuned, best first: {order}.")
        winners = {}
        for c in test:
            live = [(by[n].tuned[c]["mise"], n) for _, n in ranked if by[n].tuned and not lost(by[n].tuned[c])]
            winners[c] = min(live)[1] if live else None
        varied = sorted({w for w in winners.values() if w})
        if len(varied) > 1:
            out.append("- **It depends on the condition:** the best tuned controller per held-out condition is " +
                       ", ".join(f"`{c}`: {w or 'none (all lost)'}" for c, w in winners.items()) + ".")
        changed = [e.name for e in entries if (e.name, "typed") in scores and (e.name, "tuned") in scores
                   and scores[(e.name, "typed")][1] < scores[(e.name, "tuned")][1]]
        if changed:
            out.append(f"- Tuning on the training conditions made the held-out score worse for {', '.join(changed)} "
                       "(tuned to the training set, not to the held-out one).")
    return out

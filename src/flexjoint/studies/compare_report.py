"""The markdown report and figures of a comparison (:mod:`flexjoint.studies.compare`)."""

from __future__ import annotations

import math
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..scenario.io import write_text_atomic  # noqa: E402

ROBUST_SUFFIXES = ("sigma", "proj")
#: A run that stays bounded but whose largest joint error exceeds this has lost tracking, rad.
LOST_TRACKING = 0.5


def _ran(row: dict) -> bool:
    return row["status"] == "ok"


def _ok(row: dict) -> bool:
    """Bounded and tracking: no divergence and max |e| <= LOST_TRACKING on every joint."""
    return _ran(row) and max(row["max_abs_error"]) <= LOST_TRACKING


def _cell(row: dict) -> str:
    if _ok(row):
        return f"{row['mise']:.2e}"
    if _ran(row):
        return f"{row['mise']:.2e} (lost)"
    return "diverged" + (f" ({row['status'].split('at ')[1].split(' (')[0]})" if "at t=" in row["status"] else "")


def _grid(rows: list[dict]) -> dict[tuple[str, str], dict]:
    return {(r["controller"], r["condition"]): r for r in rows}


def overlay_figure(rows: list[dict], condition: str, path: Path) -> None:
    """Tracking-error norm and peak motor torque over time, one line per controller."""
    fig, (ax_e, ax_u) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True, layout="constrained")
    colors = matplotlib.colormaps["tab20"].colors
    for i, row in enumerate(rows):
        label = row["controller"] + ("" if _ran(row) else " (diverged)")
        style = {"color": colors[(2 * i) % 20 + (2 * i) // 20], "lw": 1.1, "ls": "-" if i < 10 else "--"}
        ax_e.semilogy(row["t"], np.maximum(row["e_norm"], 1e-12), label=label, **style)
        ax_u.plot(row["t"], row["tau_norm"], **style)
        if not _ran(row) and row["t"].size:
            ax_e.plot(row["t"][-1], max(row["e_norm"][-1], 1e-12), "x", color=style["color"], ms=8)
    ax_e.set(ylabel="|e| (rad)", title=f"Tracking error and motor torque: {condition}")
    ax_u.set(xlabel="time (s)", ylabel="max_j |tau_m,j| (N m)")
    tracking = [np.percentile(r["tau_norm"], 99.5) for r in rows if _ok(r) and r["tau_norm"].size]
    if tracking:  # scaled to the runs that track; a runaway leaves the axes
        ax_u.set_ylim(0, 1.3 * max(tracking))
    for ax in (ax_e, ax_u):
        ax.grid(alpha=0.3)
    ax_e.legend(fontsize=7, ncol=3)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def mise_map(rows: list[dict], ctrl_names: list[str], cond_names: list[str], path: Path) -> None:
    """log10 MISE over controllers x conditions; failed cells are marked (diverged, or lost
    tracking), not dropped."""
    grid = _grid(rows)
    values = np.full((len(ctrl_names), len(cond_names)), np.nan)
    for i, c in enumerate(ctrl_names):
        for j, k in enumerate(cond_names):
            r = grid[(c, k)]
            if _ok(r) and r["mise"] > 0:
                values[i, j] = math.log10(r["mise"])
    fig, ax = plt.subplots(figsize=(max(5.0, 2.5 + 0.75 * len(cond_names)), max(3.0, 1.5 + 0.42 * len(ctrl_names))),
                           layout="constrained")
    cmap = matplotlib.colormaps["viridis"].with_extremes(bad="lightgrey")
    im = ax.imshow(np.ma.masked_invalid(values), cmap=cmap, aspect="auto")
    for i, c in enumerate(ctrl_names):
        for j, k in enumerate(cond_names):
            if np.isnan(values[i, j]):
                text = "lost" if _ran(grid[(c, k)]) else "div"
            else:
                text = f"{values[i, j]:.1f}"
            ax.text(j, i, text, ha="center", va="center", fontsize=7,
                    color="crimson" if text in ("div", "lost") else "white")
    ax.set_xticks(range(len(cond_names)), cond_names, rotation=45, ha="right", fontsize=8)
    ax.set_yticks(range(len(ctrl_names)), ctrl_names, fontsize=8)
    fig.colorbar(im, ax=ax, label="log10 MISE (rad^2); grey: div = diverged, lost = lost tracking")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def findings(rows: list[dict], ctrl_names: list[str], cond_names: list[str]) -> list[str]:
    """Plain statements read off the matrix: who stays stable where, who wins, at what torque,
    and whether the robust variants rescue their base scheme."""
    from ..scenario.matrices import controllers

    grid = _grid(rows)
    out = []
    for c in ctrl_names:
        lost = [k for k in cond_names if _ran(grid[(c, k)]) and not _ok(grid[(c, k)])]
        div = [k for k in cond_names if not _ran(grid[(c, k)])]
        text = f"**{c}** stays stable and tracks in {len(cond_names) - len(lost) - len(div)}/{len(cond_names)} conditions"
        if lost:
            text += f"; it stays bounded but loses tracking (max |e| > {LOST_TRACKING} rad) under {', '.join(lost)}"
        if div:
            text += f"; it diverges under {', '.join(div)}"
        out.append(text + ".")
    described = controllers()
    for c in ctrl_names:
        if not described.get(c, {}).get("description", "").startswith("paper scheme"):
            continue
        fails = [k for k in cond_names if not _ok(grid[(c, k)])]
        out.append(f"The paper's scheme **{c}** fails under " + (", ".join(fails) if fails else "no condition") + ".")
    for k in cond_names:
        good = [grid[(c, k)] for c in ctrl_names if _ok(grid[(c, k)])]
        if not good:
            out.append(f"Under **{k}** every controller fails.")
            continue
        best = min(good, key=lambda r: r["mise"])
        out.append(f"Under **{k}** the lowest MISE is **{best['controller']}** ({best['mise']:.2e} rad^2) at a peak "
                   f"|tau_m| of {max(best['max_abs_torque']):.2f} N m{_effort_text(best)}.")
    out.append("(\"Fails\" means diverged or lost tracking; a stable run's MISE counts only if it tracks.)")
    for c in ctrl_names:
        base, _, suffix = c.rpartition("-")
        if suffix not in ROBUST_SUFFIXES or base not in ctrl_names:
            continue
        rescued = [k for k in cond_names if not _ok(grid[(base, k)]) and _ok(grid[(c, k)])]
        both = [k for k in cond_names if not _ok(grid[(base, k)]) and not _ok(grid[(c, k)])]
        lost = [k for k in cond_names if _ok(grid[(base, k)]) and not _ok(grid[(c, k)])]
        ratios = [grid[(c, k)]["mise"] / grid[(base, k)]["mise"] for k in cond_names
                  if _ok(grid[(base, k)]) and _ok(grid[(c, k)]) and grid[(base, k)]["mise"] > 0]
        text = f"**{c}** against {base}: "
        text += f"rescues {', '.join(rescued)}; " if rescued else "rescues no condition; "
        text += f"both fail under {', '.join(both)}; " if both else ""
        text += f"it newly fails under {', '.join(lost)}; " if lost else ""
        if ratios:
            text += f"where both run, its MISE is {min(ratios):.2g}x to {max(ratios):.2g}x the base's."
        out.append(text.rstrip("; ") + ("" if text.endswith(".") else "."))
    return out


def _effort_share(row: dict) -> tuple[float, int]:
    """The largest link-side joint torque as a share of its effort limit, and its joint (0-based)."""
    shares = [t / e if math.isfinite(e) and e > 0 else math.nan
              for t, e in zip(row.get("max_abs_joint_torque", ()), row.get("effort", ()))]
    finite = [(s, j) for j, s in enumerate(shares) if math.isfinite(s)]
    return max(finite) if finite else (math.nan, -1)


def _effort_text(row: dict) -> str:
    share, j = _effort_share(row)
    if j < 0:
        return ""
    return f" (link-side joint torque up to {share:.0%} of joint {j + 1}'s effort limit)"


def _joint_list(values) -> str:
    return ", ".join(f"{v:.3g}" for v in values)


def write_report(rows: list[dict], scenario: str, ctrl_names: list[str], cond_names: list[str], overrides: dict,
                 out: Path, report: Path, title: str | None = None) -> None:
    """Write the figures under ``out/figures`` and the markdown at ``report``."""
    from ..scenario.matrices import conditions, controllers

    figures = Path(out) / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    grid = _grid(rows)
    for k in cond_names:
        overlay_figure([grid[(c, k)] for c in ctrl_names], k, figures / f"overlay-{k}.png")
    mise_map(rows, ctrl_names, cond_names, figures / "mise-map.png")
    rel = lambda p: os.path.relpath(p, Path(report).parent).replace(os.sep, "/")  # noqa: E731
    ctrl_table, cond_table = controllers(), conditions()
    cmd = (f"flexjoint compare {scenario} --controllers {','.join(ctrl_names)} --conditions {','.join(cond_names)}"
           + "".join(f" --set {k}={v}" for k, v in overrides.items()) + f" --out {out}")
    lines = [f"# {title or f'Comparison on {scenario}'}", "",
             f"Generated by `{cmd}" + (f" --report {report}" if Path(report) != Path(out) / "COMPARISON.md" else "")
             + (f" --title {title!r}" if title else "") + "`.",
             "Rows of every run are in `comparison.csv`. MISE is eq. (64) over the whole horizon (rad^2);",
             "a diverged run shows the time the simulation stopped.", "", "## Findings", ""]
    lines += [f"- {f}" for f in findings(rows, ctrl_names, cond_names)]
    lines += ["", "## MISE (rad^2)", "", f"\"(lost)\": bounded, but max |e| > {LOST_TRACKING} rad on some joint.", "", "| controller | " + " | ".join(cond_names) + " |",
              "|---|" + "---|" * len(cond_names)]
    for c in ctrl_names:
        lines.append(f"| {c} | " + " | ".join(_cell(grid[(c, k)]) for k in cond_names) + " |")
    lines += ["", "## Peak motor torque max_j |tau_m,j| (N m)", "", "| controller | " + " | ".join(cond_names) + " |",
              "|---|" + "---|" * len(cond_names)]
    for c in ctrl_names:
        lines.append(f"| {c} | " + " | ".join(f"{max(grid[(c, k)]['max_abs_torque']):.2f}" for k in cond_names) + " |")
    if any(_effort_share(r)[1] >= 0 for r in rows):
        lines += ["", "## Peak link-side joint torque K (r theta - q) against the robot's effort limits",
                  "", "Largest max_t |tau_j| / effort_j over the joints (the joint in brackets); over 100 % the motors "
                  "could not deliver it.", "", "| controller | " + " | ".join(cond_names) + " |",
                  "|---|" + "---|" * len(cond_names)]
        for c in ctrl_names:
            cells = []
            for k in cond_names:
                share, j = _effort_share(grid[(c, k)])
                cells.append(f"{share:.0%} ({j + 1})" if j >= 0 else "n/a")
            lines.append(f"| {c} | " + " | ".join(cells) + " |")
    lines += ["", f"![log10 MISE]({rel(figures / 'mise-map.png')})", "", "## Controllers", ""]
    from ..scenario.schema import load_scenario

    own = load_scenario(scenario).compare
    lines += [f"- **{c}**: {ctrl_table[c]['description']}"
              + (f"; on this arm {', '.join(f'{k} = {v}' for k, v in own[c].items())} ([compare.{c}] of the scenario)"
                 if c in own else "") for c in ctrl_names]
    lines += ["", "## Conditions", ""]
    lines += [f"- **{k}**: {cond_table[k]['description']}" for k in cond_names]
    lines += ["", "## Every run", "", "| controller | condition | MISE | max abs e per joint (rad) | "
              "max abs tau_m per joint (N m) | status |", "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['controller']} | {r['condition']} | {r['mise']:.3e} | {_joint_list(r['max_abs_error'])} | "
                     f"{_joint_list(r['max_abs_torque'])} | {r['status']} |")
    lines += ["", "## Tracking error and torque, per condition", ""]
    for k in cond_names:
        lines += [f"### {k}", "", f"![{k}]({rel(figures / f'overlay-{k}.png')})", ""]
    Path(report).parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(Path(report), "\n".join(lines) + "\n")

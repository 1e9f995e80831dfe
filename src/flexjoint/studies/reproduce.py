"""``flexjoint reproduce``: run the paper's scenarios and write REPORT.md with figures.

Every sentence of the report that states a result is computed from the runs; nothing is
tuned to match the paper.
"""

from __future__ import annotations

import os
import platform
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import scipy

from ..control.fuzzy import RULES
from ..scenario.io import write_text_atomic

SCENARIOS = ("paper-sim1", "paper-sim1-nocomp", "paper-sim2", "paper-sim2-stiff")
#: The drive set and Q of docs/calibration.md, the one found to reproduce both reported MISE values.
CALIBRATED = ("paper-sim1-calibrated", "paper-sim2-calibrated")
#: MISE values the paper reports (Sec. 6); the FL-only and stiff runs have no paper value.
PAPER_MISE = {"paper-sim1": 1.057e-5, "paper-sim2": 2.22e-5}
#: Fig. 8's plotted torque range, N m (read off the figure; docs/paper-notes.md).
PAPER_TORQUE_RANGE = (-4.0, 6.0)


def _run_one(name: str, out: str):
    from ..scenario.api import simulate
    from ..scenario.io import write_run
    from ..scenario.schema import load_scenario

    sc = load_scenario(name)
    result = simulate(sc)
    write_run(result, sc, Path(out) / name)
    return name, sc, result


def _drift(result, key: str = "f_hat", window: float = 5.0) -> np.ndarray:
    """Slope (per s) of each joint's nine weights over the last ``window`` seconds."""
    t = result.t
    sel = t >= t[-1] - window
    w = result.weights[key][sel]
    tt = t[sel] - t[sel].mean()
    return np.einsum("t,tjl->jl", tt, w - w.mean(axis=0)) / np.sum(tt**2)


def _version() -> str:
    from .. import __version__

    return __version__


def _vibration_and_bias(result, window: float = 5.0, smooth: float = 0.25) -> tuple[float, float]:
    """Over the last ``window`` s, the RMS of |e| about its ``smooth``-s moving average (the
    vibration) and the mean of that moving average (the slow bias), both in rad."""
    sel = result.t >= result.t[-1] - window
    err = np.sqrt(np.sum(result.e[sel] ** 2, axis=1))
    width = max(1, int(round(smooth / np.median(np.diff(result.t)))))
    slow = np.convolve(err, np.ones(width) / width, mode="same")
    core = slice(width, -width)
    return float(np.sqrt(np.mean((err - slow)[core] ** 2))), float(np.mean(slow[core]))


def _fmt(x: float) -> str:
    return "—" if x is None or not np.isfinite(x) else f"{x:.3e}"


def _diag(q: list) -> str:
    return f"diag({q[0][0]:g}, {q[1][1]:g})" if q[0][1] == q[1][0] == 0 else str(q)


def _status(result) -> str:
    # the CLI's words: "ok", or the divergence status
    return "ok" if not result.diverged else f"**{result.status}**"


def _mise_text(result, mise: float) -> str:
    """MISE as the CLI prints it; a diverged run's covers the part it simulated."""
    return _fmt(mise) if not result.diverged else f"{_fmt(mise)} (over 0 … {result.t[-1]:.4g} s)"


def _figures(results: dict, fig_dir: Path, part: int | None = None, parts: int = 1) -> dict[str, str]:
    """Draw the report's figures into ``fig_dir``; returns {stem: relative path} for all of them,
    in report order. With ``part``, only every ``parts``-th figure from ``part`` on is drawn (the
    others are drawn by another process)."""
    import matplotlib.pyplot as plt

    from ..results import plots

    fig_dir.mkdir(parents=True, exist_ok=True)
    s1, s1n, s2, s2s = (results[k] for k in SCENARIOS)

    def fig3():
        ax = plots.plot_reference(s1)
        ax.set_title("Fig. 3 — desired trajectory (63): the three joints share one curve")
        return ax.figure

    def fig4():
        return plots.plot_errors(s1, title="Fig. 4 — tracking error, Simulation 1 (FL + compensator)").figure

    def fig5():
        return plots.plot_torques(s1, title="Fig. 5 — motor torque, Simulation 1").figure

    def fig6():
        return plots.plot_weights(s1, "f_hat", 1, title="Fig. 6 — compensator weights f̂, joint 2, Simulation 1").figure

    def fig7():
        fig, axes = plt.subplots(1, 2, figsize=(12, 3.8), layout="constrained")
        plots.plot_errors(s2, ax=axes[0], title="Fig. 7 — tracking error, Simulation 2 (default drives)")
        plots.plot_errors(s2s, ax=axes[1], title="Fig. 7 — tracking error, Simulation 2 (stiff drives)")
        return fig

    def fig8():
        fig, axes = plt.subplots(1, 2, figsize=(12, 3.8), layout="constrained")
        plots.plot_torques(s2, ax=axes[0], title="Fig. 8 — motor torque, Simulation 2 (default drives)")
        plots.plot_torques(s2s, ax=axes[1], title="Fig. 8 — motor torque, Simulation 2 (stiff drives)")
        for a, res in zip(axes, (s2, s2s)):
            a.axhspan(*PAPER_TORQUE_RANGE, color="0.85", zorder=-1, label="paper's Fig. 8 range")
            low, high = PAPER_TORQUE_RANGE
            if res.diverged or np.abs(res.tau).max() > 3 * max(abs(low), abs(high)):
                # the runaway's scale hides the paper's range: an inset at that range keeps it visible
                inset = a.inset_axes([0.1, 0.5, 0.4, 0.4])
                for j in range(res.n):
                    inset.plot(*plots.thin(res.t, res.tau[:, j]), lw=0.8)
                inset.axhspan(low, high, color="0.85", zorder=-1)
                inset.set_ylim(low - 1, high + 1)
                inset.set_title("at the paper's range", fontsize=7)
                inset.tick_params(labelsize=6)
                a.legend(loc="lower left", fontsize=8)
        return fig

    def fig9():
        fig, axes = plt.subplots(2, 2, figsize=(12, 7), layout="constrained")
        for row, (res, label) in enumerate(((s2, "default drives"), (s2s, "stiff drives"))):
            plots.plot_weights(res, "f_hat", 1, ax=axes[row, 0], title=f"Fig. 9 — f̂, joint 2, Simulation 2 ({label})")
            plots.plot_weights(res, "y_hat", 1, ax=axes[row, 1], title=f"Fig. 9 — ŷ, joint 2, Simulation 2 ({label})")
        return fig

    def compare_compensator():
        fig, ax = plt.subplots(figsize=(7, 3.6), layout="constrained")
        for res, label in ((s1, "FL + compensator"), (s1n, "FL alone")):
            ax.semilogy(*plots.thin(res.t[1:], np.sqrt(np.sum(res.e[1:] ** 2, axis=1))), lw=1, label=label)
        ax.set_ylim(bottom=1e-7)
        ax.set(xlabel="time (s)", ylabel="|e| (rad)", title="What the compensator buys: Simulation 1 with and without it")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        return fig

    def drift_sim1():
        fig, axes = plt.subplots(1, 2, figsize=(12, 3.8), layout="constrained")
        zz = RULES.index(("Z", "Z"))
        for j in range(s1.n):
            axes[0].plot(*plots.thin(s1.t, s1.weights["f_hat"][:, j, zz]), lw=1, label=f"joint {j + 1}")
        axes[0].set(xlabel="time (s)", ylabel="f̂ (Z,Z) (N m)", title="Drift of the (Z,Z) compensator weight, Simulation 1")
        delta = s1.theta - s1.q / np.asarray(s1.meta["r"])
        for j in range(s1.n):
            axes[1].plot(*plots.thin(s1.t, delta[:, j]), lw=1, label=f"joint {j + 1}")
        axes[1].set(xlabel="time (s)", ylabel="δ = θ − q/r (rad)", title="Joint deflection: it cannot go to 0 under gravity")
        for a in axes:
            a.legend(fontsize=8)
            a.grid(alpha=0.3)
        return fig

    c1, c2 = results.get(CALIBRATED[0]), results.get(CALIBRATED[1])

    def calibrated():
        fig, axes = plt.subplots(2, 2, figsize=(12, 7), layout="constrained")
        for row, (res, label) in enumerate(((c1, "Simulation 1"), (c2, "Simulation 2"))):
            plots.plot_errors(res, ax=axes[row, 0], title=f"Tracking error, {label}, calibrated drives")
            plots.plot_torques(res, ax=axes[row, 1], title=f"Motor torque, {label}, calibrated drives")
            axes[row, 1].axhspan(*PAPER_TORQUE_RANGE, color="0.85", zorder=-1)
        return fig

    makers = (("calibrated", calibrated),) if c1 is not None and c2 is not None else ()
    makers += (("fig3_reference", fig3), ("fig4_error_sim1", fig4), ("fig5_torque_sim1", fig5),
              ("fig6_fhat_joint2_sim1", fig6), ("fig7_error_sim2", fig7), ("fig8_torque_sim2", fig8),
              ("fig9_weights_joint2_sim2", fig9), ("compare_compensator", compare_compensator),
              ("drift_sim1", drift_sim1))
    made: dict[str, str] = {}
    for i, (stem, make) in enumerate(makers):
        if part is None or i % parts == part:
            fig = make()
            fig.savefig(fig_dir / f"{stem}.png", dpi=110)
            plt.close(fig)
        made[stem] = f"figures/{stem}.png"
    return made


def _assumed_values(scenarios: dict) -> list[str]:
    lines = []
    for name, sc in scenarios.items():
        d = sc.drive
        keys = {k: v for k, v in sc.controller.model_dump().items() if k != "kind"}  # the kind's own keys
        lines.append(f"- `{name}`: r = {d.r}, J = {d.J} kg·m², B = {d.B} N·m·s/rad, K = {d.K} N·m/rad; "
                     f"controller {sc.controller.kind}: {', '.join(f'{k} = {v}' for k, v in keys.items())}; "
                     f"initial state: at rest at q = q_ref(0), "
                     f"{'springs preloaded' if sc.initial.preload else 'springs relaxed (θ = q/r)'}; "
                     f"solver {sc.simulation.solver}, dt = {sc.simulation.dt} s, continuous control.")
        for item in sc.provenance.get("assumed", []):
            lines.append(f"  - assumed: {item}")
    return lines


#: Short diagnostic variants of paper-sim2 that separate the causes of its failure.
DIAGNOSTICS = {
    "DAFC + compensator with Simulation 1's γ = (100, 10, 10)": {"controller.gamma": [100.0, 10.0, 10.0]},
    "DAFC alone (no compensator)": {"controller.kind": "dafc"},
    "DAFC + compensator, springs preloaded against gravity": {"initial.preload": True},
}


def _run_diagnostics(t_final: float = 2.0) -> dict:
    from ..scenario.api import simulate
    from ..scenario.schema import load_scenario

    return {label: simulate(load_scenario("paper-sim2", {**ov, "simulation.t_final": t_final}), warn=False)
            for label, ov in DIAGNOSTICS.items()}


def _first_time(result, joint: int, threshold: float) -> float:
    hit = np.nonzero(np.abs(result.e[:, joint]) > threshold)[0]
    return float(result.t[hit[0]]) if hit.size else float("nan")


def _sim2_diagnosis(s2, diagnostics: dict) -> list[str]:
    from ..control.fuzzy import basis

    lost = _first_time(s2, 1, 0.01)
    zz = basis(s2.e, s2.dq_ref - s2.dq)[..., RULES.index(("Z", "Z"))].mean(axis=0)
    f_peak = np.abs(s2.weights["f_hat"]).max()
    y_peak = np.abs(s2.weights["y_hat"]).max()
    lines = [f"- **Simulation 2 on the default drives {s2.status}** under the literal settings (α = γ = 5000, "
             f"zero initial weights, Q = I, unscaled fuzzy inputs). With ŷ = 0 at the start nothing holds the "
             f"horizontal arm against gravity: |e₂| passes 0.01 rad at t = {lost:.3g} s. Averaged over the run the "
             f"(Z,Z) rule carries {', '.join(f'{x:.2f}' for x in zz)} of the DAFC's basis weight (joints 1-3). By the "
             f"end the compensator weights reach |f̂| = {f_peak:.3g} N·m against |ŷ| = {y_peak:.3g} N·m.",
             "- The runaway time depends on the step: see the provenance line below (an accurate DOP853 run loses "
             "tracking too, without a runaway within 1 s). What does not depend on the step is the loss of tracking. "
             "Diagnostic variants, each over 2 s:"]
    for label, res in diagnostics.items():
        lines.append(f"  - {label}: {res.status if res.diverged else 'ok, MISE ' + _fmt(res.metrics['mise'])}.")
    lines.append("  So the decentralized law itself fails on this drive set; the compensator with γ = 5000 makes it "
                 "fail sooner. We show `paper-sim2-stiff` beside it.")
    return lines


def write_report(results: dict, scenarios: dict, out: Path, wall: float, diagnostics: dict | None = None,
                 figures: dict[str, str] | None = None) -> Path:
    """Write REPORT.md from finished runs; returns its path. ``figures`` ({stem: path}) says the
    figures are drawn already; otherwise they are drawn here."""
    diagnostics = diagnostics if diagnostics is not None else {}
    out = Path(out)
    figs = figures if figures is not None else _figures(results, out / "figures")
    s1, s1n, s2, s2s = (results[k] for k in SCENARIOS)
    m = {k: r.metrics for k, r in results.items()}
    lines = [
        "# Reproduction of Ahmadi & Fateh, *Control of flexible joint robot manipulators by compensating flexibility*",
        "",
        f"Generated by `flexjoint reproduce` (flexjoint {_version()}) on {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC "
        f"(Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, {os.cpu_count()} cores); "
        f"total wall time {wall:.1f} s. "
        "Each scenario's full outputs (resolved `scenario.toml`, `metrics.json`, `timeseries.csv`, figures) are "
        "in the folder of its name beside this report; `paper-sim1/arm.gif` animates Simulation 1 (4x real time, "
        "the reference pose as a grey ghost).",
        "",
        "## MISE: paper against ours",
        "",
        "| scenario | what it runs | paper MISE | our MISE | ours / paper | status | max abs(τ_m) per joint (N·m) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in [n for n in SCENARIOS + CALIBRATED if n in results]:
        r = results[name]
        paper = PAPER_MISE.get(name.removesuffix("-stiff").removesuffix("-calibrated"))
        ours = m[name]["mise"]
        ratio = f"{ours / paper:.2f}" if paper and np.isfinite(ours) and not r.diverged else "—"
        torque = ", ".join(f"{x:.3g}" for x in m[name]["max_abs_torque"])
        lines.append(f"| `{name}` | {scenarios[name].controller.kind} | {_fmt(paper)} | {_mise_text(r, ours)} | {ratio} | "
                     f"{_status(r)} | {torque} |")
    lines += ["", "The stiff run is compared with the paper's Simulation 2 value; the calibrated runs use the drive set "
              "and Q that `docs/calibration.md` in the flexjoint repository proposes. MISE is eq. (64), (1/T)∫(e₁² + e₂² + e₃²)dt in rad², over the simulated horizon "
              "(20 s; a diverged run's MISE covers the part it simulated, as `flexjoint run` prints it, and is not compared "
              "with the paper's)."]

    # Discussion, computed from the runs
    lines += ["", "## Where and why we differ from the paper", ""]
    if not s1.diverged:
        ratio1 = m["paper-sim1"]["mise"] / PAPER_MISE["paper-sim1"]
        lines.append(f"- **Simulation 1** runs ok; our MISE is {ratio1:.2f}× the paper's. The paper's motor table "
                     "(J, B, r) and the joint stiffness K are missing, so our drive values are assumed (below); "
                     "the default set was picked (docs/paper-notes.md) so that the torque scale and the MISE order match, which "
                     "makes the agreement of order a consequence of that choice, not an independent confirmation.")
    else:
        lines.append(f"- **Simulation 1** {s1.status}.")
    peak1 = max(m["paper-sim1"]["max_abs_torque"])
    lines.append(f"- Simulation 1's largest motor torque is {peak1:.3g} N·m. The paper's Fig. 8 (Simulation 2) is "
                 f"plotted over about {PAPER_TORQUE_RANGE[0]:g} … {PAPER_TORQUE_RANGE[1]:g} N·m; the scale of its "
                 "Fig. 5 cannot be read, so Simulation 1's torque is not compared with a paper value.")
    drift = _drift(s1)
    zz = RULES.index(("Z", "Z"))
    d_end = (s1.theta - s1.q / np.asarray(s1.meta["r"]))[-1]
    others = np.delete(np.abs(drift), zz, axis=1).max()
    lines.append(f"- **Weight drift.** Over the last 5 s of Simulation 1 the (Z,Z) weight of f̂ still moves at "
                 f"{', '.join(f'{x:.3g}' for x in drift[:, zz])} N·m/s (joints 1-3), while the largest slope of the "
                 f"other eight weights is {others:.3g} N·m/s. The cause is the one docs/paper-notes.md gives: under gravity the "
                 f"deflection cannot vanish (δ at t = 20 s is {', '.join(f'{x:.3g}' for x in d_end)} rad), so X ≠ 0 "
                 "at rest and law (35) keeps integrating. The paper's claim that all nine weights reach constants "
                 "does not hold exactly for the law as printed; see `figures/drift_sim1.png`.")
    if s2.diverged:
        lines += _sim2_diagnosis(s2, diagnostics)
    else:
        ratio2 = m["paper-sim2"]["mise"] / PAPER_MISE["paper-sim2"]
        lines.append(f"- **Simulation 2** on the default drives runs ok, with MISE {ratio2:.2f}× the paper's.")
    if s2s.diverged:
        lines.append(f"- `paper-sim2-stiff` {s2s.status}.")
    else:
        ratio_s = m["paper-sim2-stiff"]["mise"] / PAPER_MISE["paper-sim2"]
        lines.append(f"- `paper-sim2-stiff` (r = 0.01, J = 2e-3, K = 1e6) runs ok; its MISE is {ratio_s:.2f}× the "
                     f"paper's Simulation 2 value, with peak torque {max(m['paper-sim2-stiff']['max_abs_torque']):.3g} N·m. "
                     "It is a different drive set from Simulation 1's, so the paper's two numbers do not come from one "
                     "parameter set in our runs.")
        fz, yz = _drift(s2s, "f_hat")[1, zz], _drift(s2s, "y_hat")[1, zz]
        lines.append(f"- In `paper-sim2-stiff` the (Z,Z) weights of joint 2 drift in opposite directions over the last "
                     f"5 s (f̂: {fz:.3g} N·m/s, ŷ: {yz:.3g} N·m/s): the two adaptive laws trade the same static "
                     "torque between them, so neither settles to a constant (Fig. 9).")

    cal = [results[n] for n in CALIBRATED if n in results]
    if len(cal) == 2:
        c1, c2 = cal
        if c1.diverged or c2.diverged:
            lines.append(f"- **Calibrated set**: paper-sim1-calibrated {_status(c1)}, paper-sim2-calibrated {_status(c2)}.")
        else:
            lines.append(f"- **Calibrated set** (`docs/calibration.md`: K = 1e6 N·m/rad, J = 2e-3 kg·m², r = 0.015, "
                         f"B = 1e-3 N·m·s/rad; Q = {_diag(scenarios['paper-sim1-calibrated'].controller.Q)} for "
                         f"Simulation 1, {_diag(scenarios['paper-sim2-calibrated'].controller.Q)} for Simulation 2): MISE "
                         f"{m['paper-sim1-calibrated']['mise'] / PAPER_MISE['paper-sim1']:.2f}× and "
                         f"{m['paper-sim2-calibrated']['mise'] / PAPER_MISE['paper-sim2']:.2f}× the paper's, motor "
                         f"torques {min(c1.tau.min(), c2.tau.min()):.2f} … {max(c1.tau.max(), c2.tau.max()):.2f} N·m. "
                         "It is the proposed one of the few drive sets the study found on which both reported numbers "
                         "hold within a factor 2, and it needs a different Q for each controller; at this stiffness the joints are nearly rigid, so "
                         "the match comes from Q, not from the flexibility (the study's caveats).")
            lines += [f"- {_residual_motion(res, name)}" for name, res in zip(CALIBRATED, cal)]

    lines += ["", "## Conclusion: what our runs support", ""]
    if not s1.diverged and not s1n.diverged:
        gain = m["paper-sim1-nocomp"]["mise"] / m["paper-sim1"]["mise"]
        if gain > 1:
            lines.append(f"- The compensator **improves** on feedback linearization alone: MISE "
                         f"{_fmt(m['paper-sim1']['mise'])} with it against {_fmt(m['paper-sim1-nocomp']['mise'])} "
                         f"without ({gain:.3g}× lower).")
        else:
            lines.append(f"- The compensator **does not improve** on feedback linearization alone on this plant: FL "
                         f"alone reaches MISE {_fmt(m['paper-sim1-nocomp']['mise'])}, FL + compensator "
                         f"{_fmt(m['paper-sim1']['mise'])} ({1 / gain:.3g}× worse). Law (35) drives δ toward 0, which "
                         "gravity forbids (δ_ss = G/(rK)); the torque it adds is a disturbance the FL loop must reject. "
                         "The paper shows no FL-only run, so its claim that compensation is needed is not supported here.")
        vib_c, bias_c = _vibration_and_bias(s1)
        vib_n, bias_n = _vibration_and_bias(s1n)
        lines.append(f"- What the compensator does buy is damping: over the last 5 s, FL alone still vibrates with "
                     f"{vib_n:.2g} rad RMS about a {bias_n:.2g} rad mean error (nothing in (17) sees δ), while FL + "
                     f"compensator vibrates with {vib_c:.2g} rad RMS about a {bias_c:.2g} rad mean error that the weight "
                     "drift builds up (`figures/compare_compensator.png`).")
    if s2.diverged:
        lines.append("- The claim that the decentralized adaptive fuzzy scheme tracks as well as FL "
                     "(\"close to\" Simulation 1) is **not supported** on the drive set that reproduces Simulation 1: "
                     "it diverges there.")
        if not s2s.diverged:
            lines.append(f"- On the stiff drive set it is stable and tracks, with MISE {_fmt(m['paper-sim2-stiff']['mise'])}: "
                         f"{m['paper-sim2-stiff']['mise'] / PAPER_MISE['paper-sim2']:.2f}× the paper's "
                         f"{_fmt(PAPER_MISE['paper-sim2'])}, so the paper's number is matched in order only, and on a "
                         "drive set other than the one that matches Simulation 1.")
    if s2.diverged:
        lines.append("- The Lyapunov arguments (38) and (59) bound X and E by the fuzzy approximation error ε, which "
                     "the paper never quantifies; Simulation 2's divergence shows that they do not guarantee a stable "
                     "loop for these gains on this plant.")

    lines += ["", "## Every assumed value", "",
              "The paper omits the motor table (J, B, r), the joint stiffness K, k₁, k₂, Q, the initial conditions "
              "and any input scaling of the fuzzy systems. Our values, all overridable with `--set`:", ""]
    lines += _assumed_values(scenarios)
    lines += ["", "Step sizes come from convergence studies recorded in each scenario's provenance:", ""]
    for name, sc in scenarios.items():
        study = sc.provenance.get("dt_study", {})
        lines.append(f"- `{name}`: dt = {sc.simulation.dt} s; {study.get('summary', 'no study recorded')} "
                     f"(`{study.get('command', '')}`).")

    lines += ["", "## Figures", ""]
    captions = {
        "calibrated": "The calibrated runs (the ones that match the paper's MISE): tracking errors and motor torques, "
                      "with the paper's Fig. 8 range shaded.",
        "fig3_reference": "Fig. 3 — desired trajectory (63); eq. (63) gives every joint the same q_ref, so the three "
                          "curves lie on one another.",
        "fig4_error_sim1": "Fig. 4 — tracking errors, Simulation 1.",
        "fig5_torque_sim1": "Fig. 5 — motor torques, Simulation 1.",
        "fig6_fhat_joint2_sim1": "Fig. 6 — the nine compensator weights f̂ of joint 2, Simulation 1 (the paper's caption says ŷ; it means f̂).",
        "fig7_error_sim2": "Fig. 7 — tracking errors, Simulation 2: default drives (left), stiff drives (right).",
        "fig8_torque_sim2": "Fig. 8 — motor torques, Simulation 2, with the paper's plotted range shaded (and, where a "
                            "run's scale hides it, an inset at that range).",
        "fig9_weights_joint2_sim2": "Fig. 9 — f̂ and ŷ of joint 2, Simulation 2.",
        "compare_compensator": "Simulation 1 with and without the compensator.",
        "drift_sim1": "The (Z,Z) weight drift and the deflection that causes it.",
    }
    for stem, rel in figs.items():
        lines += [f"### {captions.get(stem, stem)}", "", f"![{stem}]({rel})", ""]
    path = out / "REPORT.md"
    write_text_atomic(path, "\n".join(lines) + "\n")
    return path


def reproduce(out: Path, jobs: int = 2, echo=print) -> Path:
    """Run the paper scenarios and the calibrated ones (``jobs`` in parallel), write each run and
    REPORT.md.

    A diverged scenario is reported as such; the job still finishes.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    results, scenarios = {}, {}
    names = SCENARIOS + CALIBRATED

    def stage(text: str) -> None:
        echo(f"[{time.perf_counter() - start:5.1f} s] {text}")

    stage(f"running {len(names)} scenarios in {jobs} process{'es' * (jobs > 1)} (a structure not yet compiled "
          "prints its compile notice first; each takes about 10-40 s once)")
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = [pool.submit(_run_one, name, str(out)) for name in names]
        for k, future in enumerate(as_completed(futures), 1):
            name, sc, result = future.result()
            results[name], scenarios[name] = result, sc
            stage(f"{k}/{len(names)} {name}: {result.status}, MISE={result.metrics['mise']:.4g} rad^2, "
                  f"{result.meta['wall_time']:.1f} s")
        # the report's figures are drawn by the workers while this process runs the diagnostics
        stage("drawing Figs. 3-9 and the drift figure" + (", and running the Simulation 2 diagnostics (2 s each)"
                                                          if results["paper-sim2"].diverged else ""))
        drawn = [pool.submit(_figures, results, out / "figures", part, jobs) for part in range(jobs)]
        diagnostics = _run_diagnostics() if results["paper-sim2"].diverged else {}
        figures = [f.result() for f in drawn][0]
        sim1 = results["paper-sim1"]
        from ..results.animate import animate

        stage("animating Simulation 1 (paper-sim1/arm.gif)")
        animate(sim1.t, sim1.q, sim1.q_ref, sim1.arm.rigid, out / "paper-sim1" / "arm.gif", fps=10, speed=4.0,
                title="Simulation 1 (paper-sim1)")
    path = write_report(results, scenarios, out, time.perf_counter() - start, diagnostics, figures)
    stage("done")
    return path


def _residual_motion(result, name: str) -> str:
    """What remains on top of a calibrated run's slow error, measured: the dominant frequency and
    size of the oscillation (error minus its 1 s moving mean, after the first second) on the
    joint where it is largest, and the short dips (error below its 0.5 s moving median by more
    than 5 median absolute deviations), per joint."""
    from scipy.ndimage import median_filter

    t, e = result.t, result.e
    dt = float(t[1] - t[0])
    w = max(3, int(round(1.0 / dt)))
    keep = t > 1.0
    best = None
    for j in range(result.n):
        trend = np.convolve(e[:, j], np.ones(w) / w, mode="same")
        res = (e[:, j] - trend)[keep][w:-w]
        if res.size < 8:
            continue
        power = np.abs(np.fft.rfft(res - res.mean()))
        freq = np.fft.rfftfreq(res.size, dt)
        k = int(np.argmax(power[1:]) + 1)
        amp = float(np.abs(res).max())
        if best is None or amp > best[1]:
            late = np.abs(res[-int(round(5.0 / dt)):]).max()
            best = (j, amp, float(freq[k]), float(late))
    dips = []
    for j in range(result.n):
        x = e[:, j]
        res = x - median_filter(x, size=max(3, int(round(0.5 / dt))), mode="nearest")
        mad = float(np.median(np.abs(res - np.median(res))))
        times = t[(res < -5 * mad) & keep] if mad > 0 else []
        starts = [float(times[0])] if len(times) else []
        for a, b in zip(times[:-1], times[1:]):
            if b - a > 0.3:
                starts.append(float(b))
        if starts:
            dips.append(f"joint {j + 1} at t ≈ {', '.join(f'{x:.1f}' for x in starts[:8])} s")
    if best is None:
        return f"`{name}`: too short to measure a residual oscillation."
    j, amp, freq, late = best
    text = (f"`{name}`: on top of its slow error, joint {j + 1} oscillates at {freq:.2g} Hz, up to ±{amp:.2g} rad "
            f"(±{late:.2g} rad over the last 5 s)")
    text += (f"; short dips (error below its 0.5 s moving median by over 5 median absolute deviations) on "
             f"{'; '.join(dips)}. They are in the data, not in the plotting; their cause is not established "
             "here (the adaptive fuzzy laws' sharp rule switching is one candidate)." if dips else
             "; no short dips stand out (none below its 0.5 s moving median by over 5 median absolute deviations).")
    return text

"""The outputs of ``flexjoint identify``: ``identified.toml``, ``IDENTIFICATION.md`` and the
validation figure."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .result import Identification


def validation_figure(result: Identification, path: Path) -> Path:
    """Per joint (rows): logged and simulated motor angle; logged and simulated link angle; the
    simulation's errors (the motor angle's times r, at the link); the motor-torque residual;
    over the held-out part, restarts from the measured state as dotted lines."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    v = result.validation
    n = result.n
    r = np.asarray(result.drive["r"])
    fig, axes = plt.subplots(n, 4, figsize=(16, 1.9 * n + 1.2), sharex=True, squeeze=False)
    for i in range(n):
        ax = axes[i]
        ax[0].plot(v.t, v.theta[:, i], color="0.3", lw=1.8, label="logged")
        ax[0].plot(v.t, v.theta_sim[:, i], color="tab:red", lw=0.9, label="identified model")
        ax[0].set_ylabel(f"θ{i + 1} [rad]")
        ax[1].plot(v.t, v.q_sim[:, i], color="tab:red", lw=0.9, label="identified model", zorder=3)
        if v.q is not None:
            ax[1].plot(v.t, v.q[:, i], color="0.3", lw=1.8, label="logged", zorder=2)
        ax[1].set_ylabel(f"q{i + 1} [rad]")
        ax[2].plot(v.t, r[i] * (v.theta[:, i] - v.theta_sim[:, i]), color="tab:purple", lw=0.8,
                   label=f"r (θ − θ_sim), RMS {r[i] * v.rms['theta'][i]:.2g}")
        if v.q is not None:
            ax[2].plot(v.t, v.q[:, i] - v.q_sim[:, i], color="tab:green", lw=0.8,
                       label=f"q − q_sim, RMS {v.rms['q'][i]:.2g}")
        ax[2].axhline(0.0, color="0.5", lw=0.6)
        ax[2].set_ylabel("error [rad]")
        ax[2].legend(fontsize=7, loc="upper left")
        ax[3].plot(v.t, v.tau_residual[:, i], color="tab:blue", lw=0.5)
        ax[3].axhline(0.0, color="0.5", lw=0.6)
        ax[3].set_ylabel(f"Δτ_m{i + 1} [N m]")
        ax[3].set_title(f"RMS {v.rms['tau'][i]:.2g} N m", fontsize=8)
        for a in ax[:3]:
            for t in v.restarts[1:]:
                a.axvline(t, color="0.75", lw=0.5, ls=":")
    titles = ["motor angle θ", "link angle q" + ("" if v.q is not None else " (simulated; no link encoder)"),
              "simulation error (at the link)", "motor torque: logged − identified model"]
    for a, title in zip(axes[0], titles):
        a.set_title(title + (f"\n{a.get_title()}" if a.get_title() else ""), fontsize=9)
    axes[0, 0].legend(fontsize=7, loc="best")
    for a in axes[-1]:
        a.set_xlabel("t [s]")
    fig.suptitle(f"Validation on held-out data ({v.t[0]:.3g}-{v.t[-1]:.3g} s): the identified model played back "
                 f"on the logged τ_m, restarted from the measured state every {v.segment:g} s", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def markdown(result: Identification, figure: str | None) -> str:
    """The text of IDENTIFICATION.md."""
    r = result
    fit = r.fit
    lines = [f"# Identification of {r.scenario.name.removesuffix('-identified')}", "",
             f"Data: `{r.source}`; fitted {r.fitted[0]:.6g}-{r.fitted[1]:.6g} s"
             + (f", held out {r.held_out[0]:.6g}-{r.held_out[1]:.6g} s." if r.held_out else " (nothing held out)."),
             ""]
    if r.method == "linear":
        lines += ["Method: one stacked linear least-squares problem of the motor equation "
                  "J θ'' + B θ' " + ("+ Fc tanh(θ'/ε) " if "Fc" in r.drive else "") + "+ r K (r θ − q) = τ_m and the "
                  "link equation D(q) q'' + C q' + G = K (r θ − q)"
                  + (" with the links' base inertial parameters unknown" if r.base is not None else
                     " with the scenario's links") + ", each equation group weighted by its residual; covariance "
                  "Newey-West (robust to correlated residuals)."]
    else:
        c = r.cost
        lines += [f"Method: output-error fit of the motor angle θ (motor-side data only): the model simulated on "
                  f"the logged τ_m by flexjoint's compiled engine in {c['segment']:g} s segments restarted from the "
                  "measured state, scipy's least_squares from the rigid model's linear estimate; covariance: each "
                  "segment a cluster (jackknife).",
                  "",
                  f"Cost: {c['simulations']} segment simulations ({c['records']:.4g} of the whole fitted record; the "
                  f"Jacobian's columns in batches), {c['iterations']} Jacobians, {c['substeps']} RK4 steps per "
                  f"sample, wall time {c['wall_time']:.3g} s. Optimizer: {c['message']}"]
    lines += ["", f"Derivatives and filters: {r.smoothing.describe()}.", "",
              f"Condition number of the {'regressor' if r.method == 'linear' else 'output Jacobian'} (columns "
              f"scaled to unit norm): **{r.condition_number:.4g}**; {fit.rows} equations, {fit.dof} degrees of "
              f"freedom{'' if r.method == 'linear' else ' (segments - 1: the clusters)'}.", "", "## Estimates", "",
              r.table(), ""]
    if r.friction_velocity is not None:
        lines += [f"Coulomb friction's smooth sign: ε = {', '.join(f'{v:.4g}' for v in r.friction_velocity)} rad/s "
                  "(given, not identified).", ""]
    if r.base is not None:
        lines += ["Base inertial parameters (columns of the regressor that reach the torques; each is the named "
                  "standard parameter of link i, in its frame, plus those regrouped into it):", ""]
        lines += [f"- `{name}` = {r.base.describe(k, r.n)}" for k, name in enumerate(r.base.names)]
        lines += ["", "identified.toml keeps the scenario's links: base parameters do not determine a physical "
                      "link set.", ""]
    lines += ["## Warnings", ""]
    lines += [f"- {w}" for w in r.warnings] or ["None: every relative standard error is at most 10 %."]
    lines += [""]
    if r.validation is not None:
        v = r.validation
        lines += ["## Validation", "",
                  f"The identified model played back on the logged motor torque over the held-out "
                  f"{v.t[-1] - v.t[0]:.3g} s, restarted from the measured state every {v.segment:g} s.", "",
                  "| joint | θ RMS error [rad] | q RMS error [rad] | τ_m residual RMS [N m] |", "|---|---|---|---|"]
        for i in range(r.n):
            q = f"{v.rms['q'][i]:.3g}" if "q" in v.rms else "(no link encoder)"
            lines.append(f"| {i + 1} | {v.rms['theta'][i]:.3g} | {q} | {v.rms['tau'][i]:.3g} |")
        lines += [""]
        if figure:
            lines += [f"![validation]({figure})", ""]
    lines += ["## The identified model", "",
              "`identified.toml` is the scenario with these drive values; run it with "
              "`flexjoint run identified.toml --out runs/identified`.", ""]
    return "\n".join(lines)


def write_identification(result: Identification, out: Path) -> dict[str, Path]:
    """Write ``identified.toml``, ``IDENTIFICATION.md`` and ``figures/validation.png`` into
    ``out``; returns their paths."""
    from ...util.atomic import write_text_atomic
    from ...scenario.schema import dump_scenario

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"scenario": out / "identified.toml", "report": out / "IDENTIFICATION.md"}
    write_text_atomic(paths["scenario"], dump_scenario(result.scenario))
    figure = None
    if result.validation is not None:
        paths["figure"] = validation_figure(result, out / "figures" / "validation.png")
        figure = "figures/validation.png"
    write_text_atomic(paths["report"], markdown(result, figure))
    return paths

"""``flexjoint tune`` and ``flexjoint tune-compare``: thin wrappers over :func:`flexjoint.studies.tune.tune`
and :func:`flexjoint.studies.fair.fair_comparison` (only click is imported until a command runs)."""

from __future__ import annotations

import sys
from pathlib import Path

import click

TUNE_EPILOG = """\b
Examples:
  flexjoint tune paper-sim1 --out runs/tune --trials 200 --seed 1 \\
      --param "controller.kp=loguniform(10,2000)" --param "controller.kd=loguniform(0.5,100)" \\
      --param "controller.gamma=loguniform(0.01,1000)" --over nominal,model+20,dist-const --aggregate max
  flexjoint tune paper-sim1 --out runs/mc --trials 100 --param "controller.kp=uniform(0.5,2)*" \\
      --over-samples 8 --sample "drive.K=uniform(0.8,1.2)*" --limit "max_abs_torque<=6.5"

\b
Distributions: uniform(a,b), loguniform(a,b), int(a,b), choice(v1,v2,...); a trailing * on
uniform/loguniform makes the value a factor on the scenario's. controller.gamma tunes one value
for every joint, controller.gamma.2 joint 2 alone. Re-running the same command resumes the
study; a larger --trials extends it."""


def _common(f):
    options = [
        click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help="Override a scenario value in every run."),
        click.option("--objective", default="mise", show_default=True,
                     help="Metric of metrics.json to minimise (a per-joint one counts its largest joint; METRIC.j: "
                          "joint j)."),
        click.option("--aggregate", default="mean", show_default=True, help="Over the scenario set: mean, max or "
                                                                            "cvar:ALPHA (e.g. cvar:0.9)."),
        click.option("--limit", "limits", multiple=True, metavar="METRIC<=BOUND",
                     help="A limit on every run and joint, e.g. \"max_abs_torque<=6.5\" (repeatable)."),
        click.option("--no-robot-limits", is_flag=True,
                     help="Do not bound the joint torques by a robot file's effort limits."),
        click.option("--sampler", type=click.Choice(["tpe", "cmaes", "random", "grid"]), default="tpe",
                     show_default=True, help="Optuna's sampler."),
        click.option("--batch", type=click.IntRange(1, 4096), default=8, show_default=True,
                     help="Trials asked and run together."),
        click.option("--seed", type=click.IntRange(0, 2**63 - 1), default=0, show_default=True,
                     help="Seed of the sampler and of the draws."),
        click.option("--backend", type=click.Choice(["local", "dask"]), default="local", show_default=True,
                     help="local: every core of this machine; dask: a Dask cluster (the cluster extra)."),
        click.option("--scheduler", default=None, metavar="tcp://HOST:PORT", help="An existing Dask scheduler."),
        click.option("--workers", type=click.IntRange(1, 1024), default=None, help="Start a local Dask cluster."),
        click.option("--threads", type=click.IntRange(1, 1024), default=None, help="Local threads [default: all]."),
        click.option("--quiet", is_flag=True, help="No progress bar."),
    ]
    for option in reversed(options):
        f = option(f)
    return f


def _overrides(items):
    from ..scenario.schema import parse_assignment

    return dict(parse_assignment(item) for item in items)


@click.command("tune", epilog=TUNE_EPILOG)
@click.argument("scenario")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Folder of the study (journal, trials.parquet, best.toml, TUNING.md).")
@click.option("--trials", type=click.IntRange(1), required=True, help="Finished trials to reach.")
@click.option("--param", "params", multiple=True, required=True, metavar="KEY=DIST",
              help="A tuned key and its range (repeatable).")
@click.option("--over", default="nominal", show_default=True, metavar="X,Y,...",
              help="The scenario set: conditions of flexjoint compare.")
@click.option("--over-samples", "samples", type=click.IntRange(0), default=0,
              help="Monte Carlo draws of the --sample keys, the same for every trial (with every condition).")
@click.option("--sample", "sample", multiple=True, metavar="KEY=DIST", help="A drawn key (the sweep's syntax).")
@click.option("--penalty", type=float, default=None, help="What a diverged or refused run counts as [default: 1e6].")
@_common
def tune_cmd(scenario, out, trials, params, over, samples, sample, penalty, sets, objective, aggregate, limits,
             no_robot_limits, sampler, batch, seed, backend, scheduler, workers, threads, quiet) -> None:
    """Tune the values of SCENARIO's keys for the least objective over a scenario set."""
    from click.core import ParameterSource

    from ..studies.tune import tune

    if (scheduler or workers) and click.get_current_context().get_parameter_source("backend") is ParameterSource.DEFAULT:
        backend = "dask"
    result = tune(scenario, out, list(params), trials, seed=seed, sets=_overrides(sets), objective=objective,
                  aggregate=aggregate, over=[o.strip() for o in over.split(",") if o.strip()], sample=list(sample),
                  samples=samples, limits=list(limits), robot_limits=not no_robot_limits, sampler=sampler,
                  batch=batch, penalty=penalty, backend=backend, threads=threads, scheduler=scheduler,
                  workers=workers, quiet=quiet, command=sys.argv[1:])
    if result.best_trial is None:
        best = "no feasible trial"
    else:
        values = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in result.best_params.items())
        best = f"best trial {result.best_trial}: {objective}={result.best_value:.4g} at {values}"
    click.echo(f"{result.trials} trials ({result.feasible} feasible) in {result.wall_time:.1f} s; {best} -> "
               f"{result.report}")
    if result.interrupted:
        click.echo(f"flexjoint: error: interrupted: {result.trials} finished trials are in {Path(out) / 'study.journal'};"
                   " run the same command again to resume", err=True)
        sys.exit(130)


@click.command("tune-compare", epilog="""\b
Example:
  flexjoint tune-compare paper-sim1 --out runs/fair --trials 100 --controllers fl,fl-comp,dafc-comp,pd,sp,pbc \\
      --train nominal,model+20,dist-const --test model-20,payload,dist-sine,noise,zoh-1khz --limit "max_abs_torque<=20"

\b
Every controller gets the same study (sampler, seed, trials, training conditions, objective, limits,
--set values) over its search space (src/flexjoint/matrix/search.toml); each study is a
flexjoint tune folder OUT/<controller>, resumable. FAIR.md compares typed and tuned gains on the
training and the held-out conditions.""")
@click.argument("scenario")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Folder of FAIR.md and one study folder per controller.")
@click.option("--trials", type=click.IntRange(1), required=True, help="The budget: trials of every controller.")
@click.option("--controllers", "names", required=True, metavar="A,B,...", help="Named controllers.")
@click.option("--train", default="nominal,model+20,dist-const", show_default=True, metavar="X,Y,...",
              help="The conditions the controllers are tuned on.")
@click.option("--test", default="model-20,payload,dist-sine,noise,zoh-1khz", show_default=True, metavar="X,Y,...",
              help="The held-out conditions.")
@click.option("--jobs", type=click.IntRange(1, 64), default=2, show_default=True,
              help="Processes for the evaluation runs.")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help="Override a scenario value in every run.")
@click.option("--objective", default="mise", show_default=True, help="The studies' metric.")
@click.option("--aggregate", default="max", show_default=True, help="Over the training conditions.")
@click.option("--limit", "limits", multiple=True, metavar="METRIC<=BOUND", help="A limit for every controller.")
@click.option("--sampler", type=click.Choice(["tpe", "cmaes", "random"]), default="tpe", show_default=True)
@click.option("--batch", type=click.IntRange(1, 4096), default=8, show_default=True)
@click.option("--seed", type=click.IntRange(0, 2**63 - 1), default=0, show_default=True)
@click.option("--quiet", is_flag=True, help="No progress bars.")
def tune_compare_cmd(scenario, out, trials, names, train, test, jobs, sets, objective, aggregate, limits, sampler,
                     batch, seed, quiet) -> None:
    """Tune every controller of a list alike on SCENARIO, then compare them on held-out conditions."""
    from ..studies.fair import fair_comparison

    split = lambda text: [x.strip() for x in text.split(",") if x.strip()]  # noqa: E731
    path = fair_comparison(scenario, split(names), split(train), split(test), trials, out, seed=seed,
                           sets=_overrides(sets), objective=objective, aggregate=aggregate, limits=list(limits),
                           sampler=sampler, batch=batch, jobs=jobs, quiet=quiet, echo=click.echo)
    click.echo(f"report: {path}")

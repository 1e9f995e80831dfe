"""The ``flexjoint`` command. Each subcommand is a thin wrapper over one library call.

Only click and :mod:`flexjoint.util.errors` are imported here; every subcommand imports what it
needs when it runs, so ``flexjoint --help`` (and a subcommand's ``--help``) starts in a fraction
of a second instead of loading NumPy, SciPy, numba and pydantic first.
"""

from __future__ import annotations

import gc
import sys
from contextlib import contextmanager
from pathlib import Path

import click

from ..util.errors import EXIT_DIVERGED, FlexjointError


def _fail(exc: FlexjointError) -> None:
    click.echo(f"flexjoint: error: {exc}", err=True)
    sys.exit(exc.exit_code)


class _Group(click.Group):
    #: True while the group runs as the program itself (the console script, ``python -m
    #: flexjoint.cli.main``: arguments from sys.argv), False when called in a process that goes on
    #: (click's CliRunner, ``main(args=[...])``).
    own_process = False

    def main(self, args=None, *rest, **kwargs):
        self.own_process = args is None
        try:
            return super().main(args, *rest, **kwargs)
        finally:
            self.own_process = False

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except FlexjointError as exc:
            _fail(exc)
        except BrokenPipeError:  # the reader of stdout left (| head): nothing more to say, to anyone
            import os

            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            sys.exit(1)
        except OSError as exc:  # an output folder that cannot be written, a full disk, ...
            click.echo(f"flexjoint: error: {exc.filename or 'output'}: {exc.strerror or exc}; "
                       "choose a writable --out folder", err=True)
            sys.exit(2)
        except (click.exceptions.Exit, click.exceptions.Abort, click.ClickException, KeyboardInterrupt):
            raise
        except Exception as exc:  # not the input: a bug, said as such (FLEXJOINT_DEBUG=1 shows the traceback)
            import os

            if os.environ.get("FLEXJOINT_DEBUG"):
                raise
            click.echo(f"flexjoint: internal error ({type(exc).__name__}: {exc}); this is a bug in flexjoint, not "
                       "your input: please report it with the command (FLEXJOINT_DEBUG=1 shows the traceback)",
                       err=True)
            sys.exit(1)


@contextmanager
def _collector_paused():
    """Run the body with Python's cyclic garbage collector paused.

    A run's imports and set-up build a heap of ~300,000 long-lived objects (NumPy, numba,
    pydantic, matplotlib, ...) and make little cyclic garbage; every full collection walks the
    whole heap again (on paper-sim1 the collections took ~0.3 s during the run and ~0.35 s more
    at interpreter exit). As the program itself, the heap is then frozen (``gc.freeze``), so the
    exit does not walk it either; in a process that goes on, collecting resumes as it was."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        ctx = click.get_current_context(silent=True)
        if ctx is not None and getattr(ctx.find_root().command, "own_process", False):
            gc.freeze()  # about to exit: nothing left worth collecting
        if enabled:
            gc.enable()


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="flexjoint")
def main() -> None:
    """Model, simulate and control flexible-joint robot manipulators."""


@main.command("list")
def list_cmd() -> None:
    """List the built-in scenarios."""
    from ..scenario.schema import list_scenarios

    scenarios = list_scenarios()
    width = max(map(len, scenarios), default=0)
    for name, description in scenarios.items():
        click.echo(f"{name:<{width}}  {description}".rstrip())


@main.command("robots")
@click.option("--all", "show_all", is_flag=True, help="Also list the files flexjoint cannot read, and why.")
def robots_cmd(show_all: bool) -> None:
    """List the robot files (URDF) of the installed robot package, as arm.urdf takes them.

    Each line: the arm.urdf string, the file's moving joints, the leaf links a chain can end at
    (arm.tip, with the revolute joints from the root to it) and the built-in scenarios that use
    it."""
    from importlib import metadata

    from ..scenario.schema import scenario_dir
    from ..model.urdf import installed_robots

    found = installed_robots()
    used: dict[str, list[str]] = {}
    import tomllib

    for f in sorted(scenario_dir().iterdir(), key=lambda p: p.name):
        if f.name.endswith(".toml"):
            urdf = tomllib.loads(f.read_text()).get("arm", {}).get("urdf")
            if urdf:
                used.setdefault(urdf, []).append(f.name[:-5])
    version = metadata.version("example-robot-data")
    readable = [r for r in found if "error" not in r]
    click.echo(f"robot files of example-robot-data {version} (scenario key arm.urdf; arm.tip = a link of the chain):")
    width = max((len(r["path"]) for r in readable), default=0)
    for r in readable:
        ranked = sorted(r["tips"].items(), key=lambda item: -item[1])
        tips = ", ".join(f"{leaf} ({k})" for leaf, k in ranked[:3]) or "no revolute chain"
        tips += f", +{len(ranked) - 3} more" if len(ranked) > 3 else ""
        note = f"  [{', '.join(used[r['path']])}]" if r["path"] in used else ""
        click.echo(f"{r['path']:<{width}}  {r['joints']:>2} moving joints  tips: {tips}{note}")
    refused = [r for r in found if "error" in r]
    if refused and show_all:
        click.echo("files flexjoint cannot read:")
        for r in refused:
            click.echo(f"{r['path']}  {r['error']}")
    elif refused:
        click.echo(f"({len(refused)} more files cannot be read, e.g. an inertia that is not positive definite: "
                   "flexjoint robots --all says why)")


class _Folder(click.Path):
    """An output folder: an empty string is refused (it is not the current folder)."""

    def __init__(self):
        super().__init__(file_okay=False, path_type=Path)

    def convert(self, value, param, ctx):
        if isinstance(value, str) and not value.strip():
            from ..util.errors import InputError

            raise InputError(f"--{param.name}" if param is not None else "--out",
                             "is empty; give a folder for the outputs, e.g. --out runs/sim1")
        return super().convert(value, param, ctx)


def _overrides(items: tuple[str, ...]) -> dict:
    from ..scenario.schema import parse_assignment

    return dict(parse_assignment(item) for item in items)


@main.command()
@click.argument("scenario")
@click.option("--out", type=_Folder(), default=None,
              help="Output folder [default: results/SCENARIO].")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
              help="Override a scenario value, e.g. --set drive.K=1e5 (repeatable).")
@click.option("--no-figures", is_flag=True, help="Skip the PNG figures.")
def run(scenario: str, out: Path | None, sets: tuple[str, ...], no_figures: bool) -> None:
    """Simulate SCENARIO (a built-in name or a .toml path) and write its results."""
    with _collector_paused():
        from ..scenario.api import simulate
        from ..scenario.io import write_run
        from ..scenario.schema import load_scenario

        sc = load_scenario(scenario, _overrides(sets))
        out = out or Path("results") / sc.name
        out.mkdir(parents=True, exist_ok=True)  # an unwritable folder fails now, not after the run
        result = simulate(sc)
        m = write_run(result, sc, out, figures=not no_figures)
    fmt = lambda xs: "[" + ", ".join(f"{x:.3g}" for x in xs) + "]"  # noqa: E731
    loop = f"{result.meta['loop']} loop" + (f", {result.meta['code']} code" if "code" in result.meta else "")
    over = f" (over 0 … {m['t_final']:.4g} s)" if result.diverged else ""
    click.echo(f"{sc.name}: {m['status']}  MISE={m['mise']:.4g} rad^2{over}  max|e|={fmt(m['max_abs_error'])} rad  "
               f"max|tau_m|={fmt(m['max_abs_torque'])} N m  ({result.meta['steps']} steps, "
               f"{result.meta['wall_time']:.1f} s wall; {loop}) -> {out}")
    if result.diverged:
        sys.exit(EXIT_DIVERGED)


@main.command()
@click.option("--out", type=_Folder(), default=Path("results/reproduce"),
              show_default=True, help="Output folder.")
@click.option("--jobs", type=click.IntRange(1, 64), default=2, show_default=True,
              help="Scenarios run in parallel processes.")
def reproduce(out: Path, jobs: int) -> None:
    """Run the paper scenarios and the calibrated ones, and write REPORT.md with figures."""
    from ..studies.reproduce import reproduce as run_reproduction

    report = run_reproduction(out, jobs=jobs, echo=click.echo)
    click.echo(f"report: {report}")


@main.command("dt-study")
@click.argument("scenario")
@click.option("--dt", "dts", multiple=True, type=float, help="Steps to try (repeatable) [default: dt, dt/2, dt/4].")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help="Override a scenario value.")
def dt_study_cmd(scenario: str, dts: tuple[float, ...], sets: tuple[str, ...]) -> None:
    """Step-size convergence study: MISE at several dt and the change at each halving."""
    from ..studies.convergence import dt_study, format_study
    from ..scenario.schema import load_scenario

    sc = load_scenario(scenario, _overrides(sets))
    steps = list(dts) or [sc.simulation.dt * f for f in (1.0, 0.5, 0.25)]
    for row in format_study(dt_study(sc, steps)).split("; "):
        click.echo(row)


def _compare_epilog() -> str:
    from ..studies.compare import conditions, controllers

    def block(title, table):
        return f"\b\n{title}:\n" + "\n".join(f"  {k:16s} {v['description']}" for k, v in table.items())

    return block("Controllers (--controllers)", controllers()) + "\n\n" + block("Conditions (--conditions)", conditions())


class _LazyEpilogCommand(click.Command):
    """A command whose epilog is built by ``epilog_factory`` when it is first read (when its
    help is shown), not when the CLI is imported: the compare epilog reads two TOML tables."""

    def __init__(self, *args, epilog_factory=None, **kwargs):
        self._epilog, self._epilog_factory = None, epilog_factory
        super().__init__(*args, **kwargs)

    @property
    def epilog(self):
        if self._epilog is None and self._epilog_factory is not None:
            self._epilog = self._epilog_factory()
        return self._epilog

    @epilog.setter
    def epilog(self, value):
        self._epilog = value


@main.command(cls=_LazyEpilogCommand, epilog_factory=_compare_epilog)
@click.argument("scenario")
@click.option("--controllers", "ctrl", required=True, metavar="A,B,...",
              help="Comma-separated controller names (listed below), or all.")
@click.option("--conditions", "cond", default="nominal", show_default=True, metavar="X,Y,...",
              help="Comma-separated condition names (listed below), or all.")
@click.option("--out", type=_Folder(), required=True,
              help="Output folder for comparison.csv, COMPARISON.md and figures/.")
@click.option("--report", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write the markdown report here instead of OUT/COMPARISON.md.")
@click.option("--title", default=None, help="Title of the report.")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
              help="Override a scenario value in every run, e.g. --set simulation.t_final=5.")
@click.option("--jobs", type=click.IntRange(1, 64), default=2, show_default=True, help="Runs in parallel processes.")
def compare(scenario, ctrl, cond, out, report, title, sets, jobs) -> None:
    """Run controllers x conditions on SCENARIO and write a side-by-side comparison."""
    from ..studies.compare import compare as run_compare
    from ..studies.compare import conditions, controllers, select

    from ..studies.compare import applicable
    from ..scenario.schema import load_scenario

    electric = load_scenario(scenario).drive.R is not None if "all" in f"{ctrl},{cond}".split(",") else True
    names = select(ctrl, {k: controllers()[k] for k in applicable(controllers(), electric)}, "--controllers", [])
    if not names:
        raise click.UsageError("--controllers needs at least one name")
    conds = select(cond, {k: conditions()[k] for k in applicable(conditions(), electric)}, "--conditions", ["nominal"])
    path = run_compare(scenario, names, conds, out, _overrides(sets), jobs=jobs, report=report, title=title,
                       echo=click.echo)
    click.echo(f"report: {path}")


@main.command(epilog="""\b
Examples:
  flexjoint sweep paper-sim1 --out runs/kj --grid "drive.K=geomspace(5e3,1e5,9)" --grid "drive.J=1e-4,2e-4,4e-4"
  flexjoint sweep paper-sim1 --out runs/mc --sample "drive.K=uniform(0.8,1.2)*" --samples 1000 --seed 1
  flexjoint sweep paper-sim1 --out runs/mc --backend dask --scheduler tcp://10.0.0.5:8786 ...

\b
Distributions: uniform(a,b), loguniform(a,b), normal(mean,std); a trailing * makes the draw a
factor on the scenario's value (one independent factor per joint for a per-joint value).
Grid values: v1,v2,... (each parsed as TOML, so [1,2,3] is one value), linspace(a,b,n),
geomspace(a,b,n). Re-running the same command resumes: finished run ids are skipped.""")
@click.argument("scenario")
@click.option("--out", type=_Folder(), required=True,
              help="Folder of runs.parquet (or runs.csv) and sweep.json.")
@click.option("--grid", "grid", multiple=True, metavar="KEY=V1,V2,...", help="A grid axis (repeatable; full factorial).")
@click.option("--sample", "sample", multiple=True, metavar="KEY=DIST", help="A sampled key (repeatable).")
@click.option("--samples", type=click.IntRange(0), default=0, help="Draws per grid point (with --sample).")
@click.option("--seed", type=click.IntRange(0, 2**63 - 1), default=0, show_default=True, help="Seed of the draws.")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help="Override a scenario value in every run.")
@click.option("--format", "fmt", type=click.Choice(["parquet", "csv"]), default="parquet", show_default=True)
@click.option("--backend", type=click.Choice(["local", "dask"]), default="local", show_default=True,
              help="local: every core of this machine; dask: a Dask cluster (the cluster extra).")
@click.option("--scheduler", default=None, metavar="tcp://HOST:PORT", help="An existing Dask scheduler.")
@click.option("--workers", type=click.IntRange(1, 1024), default=None, help="Start a local Dask cluster of N workers.")
@click.option("--threads", type=click.IntRange(1, 1024), default=None, help="Local threads [default: every core].")
@click.option("--chunk", type=click.IntRange(1), default=None, help="Runs per unit of work (a Dask task) [default: 16].")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def sweep(scenario, out, grid, sample, samples, seed, sets, fmt, backend, scheduler, workers, threads, chunk,
          quiet) -> None:
    """Run SCENARIO over a grid and/or seeded samples of its keys; one row per run in OUT."""
    from click.core import ParameterSource

    from ..studies.sweep import run_sweep

    if (scheduler or workers) and click.get_current_context().get_parameter_source("backend") is ParameterSource.DEFAULT:
        backend = "dask"  # --scheduler or --workers alone mean the Dask backend
    result = run_sweep(scenario, out, grid, sample, samples, seed, fmt, backend, scheduler, workers, chunk, threads,
                       _overrides(sets), quiet)
    counts = ", ".join(f"{v} {k}" for k, v in sorted(result.statuses.items()))
    click.echo(f"{result.runs} runs ({result.skipped} already done, {result.computed} computed; {counts}) "
               f"in {result.wall_time:.1f} s -> {result.table}")


@main.command("sweep-plot")
@click.argument("out", type=click.Path(file_okay=False, path_type=Path))
@click.option("--x", "x", default=None, metavar="KEY",
              help="Varied key on the x axis (with --kind hist/ecdf: one curve per value; optional).")
@click.option("--kind", type=click.Choice(["line", "hist", "ecdf"]), default="line", show_default=True,
              help="line: the metric against x (and y); hist, ecdf: its distribution over the ok runs.")
@click.option("--y", "y", default=None, metavar="KEY", help="Second varied key: a heatmap over (x, y).")
@click.option("--metric", default="mise", show_default=True, help="Metric column (mise, max_abs_torque.2, ...).")
@click.option("--fig", "fig", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="PNG path [default: OUT/sweep_METRIC_vs_X[_Y].png].")
@click.option("--top", type=click.IntRange(0), default=5, show_default=True, help="Best runs listed.")
@click.option("--scale", type=click.Choice(["auto", "log", "linear"]), default="auto", show_default=True,
              help="Axes and colour scale; auto: log where values span more than 2 decades.")
def sweep_plot_cmd(out, x, kind, y, metric, fig, top, scale) -> None:
    """Plot a finished (or partial) sweep in OUT and print its summary."""
    from ..studies.sweep.plot import summary, sweep_plot

    log = {"auto": None, "log": True, "linear": False}[scale]
    if kind == "line":
        path = sweep_plot(out, x, metric, y=y, fig_path=fig, log=log)
    else:
        from ..util.errors import InputError
        from ..studies.sweep.distribution import distribution_plot

        if y is not None:
            raise InputError("--y", f"a {kind} groups by --x only")
        path = distribution_plot(out, metric, kind, by=x, fig_path=fig, log=log)
    click.echo(summary(out, metric, top=top))
    click.echo(f"figure: {path}")


@main.command("animate")
@click.argument("run_dir", type=click.Path(file_okay=False, path_type=Path))
@click.option("--out", "out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="The animation, .gif or .mp4 (ffmpeg) [default: RUN_DIR/arm.gif].")
@click.option("--fps", type=click.IntRange(1, 120), default=20, show_default=True, help="Frames per second.")
@click.option("--speed", type=click.FloatRange(min=0, min_open=True), default=1.0, show_default=True,
              help="Simulated seconds per second of animation.")
def animate_cmd(run_dir, out, fps, speed) -> None:
    """Animate the arm of the flexjoint run in RUN_DIR in 3D, the reference pose as a ghost."""
    from ..scenario.run_folder import animate_run

    path = animate_run(run_dir, out or Path(run_dir) / "arm.gif", fps=fps, speed=speed)
    click.echo(f"animation: {path}")


@main.command("view", epilog="""\b
Examples:
  flexjoint view results/paper-sim1                     (writes results/paper-sim1/arm.html)
  flexjoint view results/panda-elastic --out panda.html --max-faces 20000
docs/view.md describes the page.""")
@click.argument("run_dir", type=click.Path(file_okay=False, path_type=Path))
@click.option("--out", "out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="The page, .html [default: RUN_DIR/arm.html].")
@click.option("--fps", type=click.IntRange(1, 120), default=30, show_default=True,
              help="Poses recorded per simulated second.")
@click.option("--max-faces", "max_faces", type=click.IntRange(min=0), default=None,
              help="Triangles kept of a robot's meshes, all together [default: 60000; 0: every triangle].")
@click.option("--sticks", is_flag=True, help="Draw link cylinders and joint axes even for a robot file with meshes.")
def view_cmd(run_dir, out, fps, max_faces, sticks) -> None:
    """Write the arm of the flexjoint run in RUN_DIR as one HTML page for the browser: the run
    animated in 3D (a robot file's meshes, or link cylinders and joint axes), the reference pose
    as a ghost, a time slider and play/pause. It opens from disk, without a server."""
    from ..results.view import MAX_FACES
    from ..scenario.run_folder import view_run

    path, page = view_run(run_dir, out, fps=fps, sticks=sticks, max_faces=MAX_FACES if max_faces is None else max_faces)
    click.echo(f"view: {path} ({path.stat().st_size / 1e6:.1f} MB, {page.frames} frames"
               + (f", {page.faces} mesh triangles" if page.faces else "") + "); open it in a browser")


@main.command("sweep-summary")
@click.argument("out", type=click.Path(file_okay=False, path_type=Path))
@click.option("--metric", "metrics", multiple=True, metavar="NAME",
              help="Metric column to summarise (repeatable; default: every metric).")
@click.option("--by", "by", multiple=True, metavar="KEY",
              help="Group by these varied keys (repeatable; default: the sweep's --grid keys).")
def sweep_summary_cmd(out, metrics, by) -> None:
    """Monte Carlo statistics of the sweep in OUT: per grid point and metric, count, mean, std,
    5/50/95 percentiles and the failure probability with its 95 % Wilson interval. Prints the
    markdown and writes OUT/summary.md and OUT/summary.json."""
    import json

    from ..util.atomic import write_text_atomic
    from ..studies.sweep.stats import markdown, summary

    result = summary(out, list(metrics) or None, list(by) if by else None)
    text = markdown(result)
    write_text_atomic(Path(out) / "summary.md", text + "\n")
    write_text_atomic(Path(out) / "summary.json", json.dumps(result, indent=2, allow_nan=True) + "\n")
    click.echo(text)
    click.echo(f"written: {Path(out) / 'summary.md'}, {Path(out) / 'summary.json'}")


@main.command("export", epilog="""\b
Examples:
  flexjoint export paper-sim1 --format c --out gen/sim1
  flexjoint export paper-sim1 --format fmu --out gen/fmu                  (closed loop)
  flexjoint export paper-sim1 --format fmu --fmu-kind plant --out gen/fmu --force
docs/export.md describes the C interface and the FMU's variables.""")
@click.argument("scenario")
@click.option("--format", "fmt", default="c", show_default=True, metavar="c|fmu",
              help="c: the controller (with its reference) and the plant as C99 files; fmu: an FMI 2.0 "
                   "co-simulation FMU.")
@click.option("--out", type=_Folder(), required=True, help="Output folder (new or empty, unless --force).")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help="Override a scenario value (repeatable).")
@click.option("--fmu-kind", "fmu_kind", default="closed-loop", show_default=True, metavar="closed-loop|plant",
              help="With --format fmu: the closed loop, or the plant alone (inputs: motor torques or voltages).")
@click.option("--name", default=None, help="C name of the files and functions [default: the scenario's name].")
@click.option("--force", is_flag=True, help="Write into an existing non-empty --out folder.")
@click.option("--sources-only", is_flag=True, help="Write the sources without compiling them (no C compiler needed).")
def export_cmd(scenario, fmt, out, sets, fmu_kind, name, force, sources_only) -> None:
    """Write SCENARIO's traced laws as C for a real-time loop, or its arm as an FMU."""
    from .. import export
    from ..util.errors import InputError

    if fmt not in export.FORMATS:
        raise InputError("--format", f"unknown format {fmt!r}; use c or fmu")
    if fmu_kind not in ("closed-loop", "plant"):
        raise InputError("--fmu-kind", f"unknown kind {fmu_kind!r}; use closed-loop or plant")
    if fmt == "c":
        result = export.c(scenario, out, _overrides(sets), name=name, force=force, sources_only=sources_only)
    else:
        result = export.fmu(scenario, out, fmu_kind, _overrides(sets), name=name, force=force,
                            sources_only=sources_only)
    low = result.lowered
    what = "compiled with -std=c99 -O2 -Wall -Wextra -Werror" if result.compiled else "sources only, not compiled"
    click.echo(f"{low.scenario.name}: {low.law_names}, {low.n} joints, "
               f"{'closed-form' if low.variant == 'specialised' else 'Newton-Euler'} dynamics ({what}) -> "
               + ", ".join(str(f) for f in result.files))


@main.command(epilog="""\b
Examples:
  flexjoint identify runs/excite --out id                     # a flexjoint run folder (its scenario.toml)
  flexjoint identify log.parquet --scenario arm.toml --out id --friction coulomb --links
  flexjoint identify log.csv --scenario arm.toml --out id --motor-only

\b
DATA columns (flexjoint's timeseries.csv names): t, q_i, theta_i, tau_m_i, and dq_i, dtheta_i where
velocities were measured. Writes DIR/identified.toml and DIR/IDENTIFICATION.md (docs/identification.md).""")
@click.argument("data", type=click.Path(path_type=Path))
@click.option("--out", type=_Folder(), required=True, help="Output folder for identified.toml and IDENTIFICATION.md.")
@click.option("--scenario", "scenario", default=None, metavar="FILE",
              help="The arm ([arm] and drive.r) [default: DATA/scenario.toml of a run folder].")
@click.option("--friction", type=click.Choice(["coulomb"]), default=None,
              help="Also identify motor-side Coulomb friction Fc tanh(theta'/eps).")
@click.option("--friction-velocity", type=float, default=None, metavar="RAD/S",
              help="eps of the friction's smooth sign [default: drive.friction_velocity, else 1 % of peak |theta'|].")
@click.option("--links", is_flag=True, help="Also identify the links' base inertial parameters.")
@click.option("--motor-only", is_flag=True, help="Motor encoder and torque only: output-error fit.")
@click.option("--validate", type=float, default=0.3, show_default=True, metavar="FRACTION",
              help="Hold out the last FRACTION of the log for validation (0: none).")
@click.option("--window", type=float, default=None, metavar="S",
              help="Savitzky-Golay window span [default: 0.04 s].")
@click.option("--cutoff", type=float, default=None, metavar="HZ", help="Parallel low-pass [default: from the window].")
@click.option("--segment", type=float, default=None, metavar="S", help="Output-error segment [default: 0.25 s].")
@click.option("--hold", type=click.Choice(["linear", "zoh"]), default="linear", show_default=True,
              help="The logged torque between samples in simulations.")
@click.option("--max-iterations", type=click.IntRange(1), default=30, show_default=True,
              help="Residual evaluations of the output-error fit.")
def identify(data, out, scenario, friction, friction_velocity, links, motor_only, validate, window, cutoff, segment,
             hold, max_iterations) -> None:
    """Identify K, J, B per joint (and friction, links) from the log DATA (CSV, Parquet or a run folder)."""
    with _collector_paused():
        from ..studies.identification import identify as run_identify
        from ..studies.identification.derivatives import SPAN
        from ..studies.identification.pipeline import SEGMENT
        from ..studies.identification.report import write_identification

        result = run_identify(data, scenario, friction=friction, links=links, motor_only=motor_only,
                              validate=validate, window=SPAN if window is None else window, cutoff=cutoff,
                              friction_velocity=friction_velocity, segment=SEGMENT if segment is None else segment,
                              hold=hold, max_iterations=max_iterations)
        paths = write_identification(result, out)
    click.echo(result.summary())
    extra = ""
    if result.method == "output-error":
        c = result.cost
        extra = f"; {c['simulations']} segment simulations ({c['records']:.3g} records), {c['iterations']} Jacobians"
    click.echo(f"{result.method}: condition number {result.condition_number:.4g}, {result.cost['wall_time']:.2f} s"
               f"{extra}")
    for warning in result.warnings:
        click.echo(f"warning: {warning}")
    click.echo(f"written: {paths['scenario']}, {paths['report']}")


@main.command(epilog="""\b
Example:
  flexjoint excite paper-sim1 --out excite.toml --period 10 --harmonics 5 --tau-max 8
  flexjoint run excite.toml --out runs/excite && flexjoint identify runs/excite --out id""")
@click.argument("scenario")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="The scenario to write (its reference: the excitation).")
@click.option("--period", type=float, default=10.0, show_default=True, metavar="S", help="Period of the series.")
@click.option("--harmonics", type=click.IntRange(1, 20), default=5, show_default=True, help="Harmonics per joint.")
@click.option("--periods", type=click.IntRange(1), default=3, show_default=True,
              help="Periods the written scenario runs (simulation.t_final).")
@click.option("--q-range", type=float, default=None, metavar="RAD",
              help="Largest excursion from the centre on joints without position limits [default: 1 rad].")
@click.option("--dq-max", type=float, default=None, metavar="RAD/S",
              help="Joint speed limit where the arm gives none [default: 2 rad/s].")
@click.option("--tau-max", type=float, default=None, metavar="N M",
              help="Motor torque limit [default: actuator.tau_max, or the robot file's effort limits times r].")
@click.option("--seed", type=click.IntRange(0), default=0, show_default=True, help="Seed of the random starts.")
@click.option("--starts", type=click.IntRange(1), default=4, show_default=True, help="Random starts of the optimizer.")
@click.option("--iterations", type=click.IntRange(1), default=200, show_default=True,
              help="SLSQP iterations per start.")
@click.option("--links", is_flag=True, help="Condition the links' base-parameter regressor too.")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help="Override a scenario value.")
def excite(scenario, out, period, harmonics, periods, q_range, dq_max, tau_max, seed, starts, iterations, links,
           sets) -> None:
    """Choose a Fourier excitation of SCENARIO's arm that minimises the identification regressor's
    condition number within the joint, speed and torque limits; write a scenario that runs it."""
    with _collector_paused():
        from ..studies.identification.excitation import excite as run_excite
        from ..scenario.schema import load_scenario

        design = run_excite(load_scenario(scenario, _overrides(sets)), period=period, harmonics=harmonics,
                            periods=periods, q_range=q_range, dq_max=dq_max, tau_max=tau_max, seed=seed, starts=starts,
                            links=links, max_iterations=iterations)
        design.write(out)
    click.echo(design.summary())
    click.echo(f"written: {out} (run it: flexjoint run {out} --out runs/excite)")


def _register() -> None:
    from .tune import tune_cmd, tune_compare_cmd

    main.add_command(tune_cmd)
    main.add_command(tune_compare_cmd)


_register()


if __name__ == "__main__":  # pragma: no cover
    main()

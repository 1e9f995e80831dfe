"""A ``flexjoint run`` folder read back: its arm from ``scenario.toml``, its motion from
``timeseries.csv``, drawn as an animation (``flexjoint animate RUN_DIR``) or in the browser
(``flexjoint view RUN_DIR``)."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..results.animate import animate
from ..results.view import ArmView, require_viser, html_path, view
from ..util.errors import InputError
from .build import build
from .schema import load_scenario


class RunFolder(NamedTuple):
    """What a ``flexjoint run`` folder holds for drawing its arm."""

    scenario: object  #: the run's Scenario (``scenario.toml``)
    rigid: object  #: its RigidArm
    t: np.ndarray  #: (N,) s
    q: np.ndarray  #: (N, n) link angles, rad
    q_ref: np.ndarray  #: (N, n) reference angles, rad


def read_run(run_dir: str | Path) -> RunFolder:
    """The arm and motion of a ``flexjoint run`` folder: its ``scenario.toml`` gives the arm, its
    ``timeseries.csv`` the motion."""
    run_dir = Path(run_dir)
    for name in ("scenario.toml", "timeseries.csv"):
        if not (run_dir / name).is_file():
            raise InputError("RUN_DIR", f"{run_dir} has no {name}; give the folder of a flexjoint run")
    scenario = load_scenario(run_dir / "scenario.toml")
    rigid = build(scenario)[0].rigid
    with open(run_dir / "timeseries.csv", newline="") as fh:
        reader = csv.reader(fh)
        head = next(reader)
        data = np.array([[float(v) for v in row] for row in reader])
    col = {name: i for i, name in enumerate(head)}
    n = rigid.n
    try:
        q = data[:, [col[f"q_{j + 1}"] for j in range(n)]]
        q_ref = data[:, [col[f"q_ref_{j + 1}"] for j in range(n)]]
    except KeyError as exc:
        raise InputError("RUN_DIR", f"{run_dir / 'timeseries.csv'} has no column {exc.args[0]}") from None
    return RunFolder(scenario, rigid, data[:, col["t"]], q, q_ref)


def animate_run(run_dir: str | Path, out: str | Path, fps: int = 20, speed: float = 1.0) -> Path:
    """:func:`flexjoint.results.animate.animate` of a ``flexjoint run`` folder (:func:`read_run`)."""
    run = read_run(run_dir)
    return animate(run.t, run.q, run.q_ref, run.rigid, out, fps=fps, speed=speed, title=run.scenario.name)


def view_run(run_dir: str | Path, out: str | Path | None = None, **options) -> tuple[Path, ArmView]:
    """:func:`flexjoint.results.view.view` of a ``flexjoint run`` folder (:func:`read_run`), written to
    ``out`` (default ``RUN_DIR/arm.html``); ``options`` as for :func:`flexjoint.results.view.view`."""
    require_viser()  # the extra is there before the run is read
    out = html_path(out if out is not None else Path(run_dir) / "arm.html")
    run = read_run(run_dir)
    arm = run.scenario.arm
    page = view(run.t, run.q, run.q_ref, run.rigid, robot_file=arm.urdf, title=run.scenario.name, **options)
    return page.save(out), page

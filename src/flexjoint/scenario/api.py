"""The one-call Python surface: ``simulate(scenario)``."""

from __future__ import annotations

import numpy as np

from .build import build, plant_conditions
from ..model.plant import rest_state
from ..results.response import SimulationResult
from .schema import Scenario, load_scenario
from ..engine.simulate import RK4, Adaptive, simulate_closed_loop


def solver_for(scenario: Scenario) -> RK4 | Adaptive:
    """The integrator a scenario asks for, with its explicit step or tolerances."""
    s = scenario.simulation
    if s.solver == "rk4":
        return RK4(s.dt)
    return Adaptive(s.solver, s.rtol, s.atol, s.max_step)


def prepare(scenario: Scenario | str) -> tuple:
    """Everything a run of ``scenario`` needs: ``(scenario, arm, controller, reference, kwargs)``,
    where ``kwargs`` are the remaining arguments of :func:`simulate_closed_loop`."""
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    arm, controller, reference = build(scenario)
    init = scenario.initial
    q0 = reference(0.0).q if init.q is None else np.asarray(init.q, dtype=float)
    sim = scenario.simulation
    # adaptive solvers choose their own steps; they report every output_dt, or else every dt
    output_dt = sim.output_dt if sim.solver == "rk4" else (sim.output_dt or sim.dt)
    kwargs = dict(t_final=sim.t_final, solver=solver_for(scenario), x0=rest_state(arm, q0, preload=init.preload),
                  control_rate=sim.control_rate, output_dt=output_dt, max_state=sim.max_state, engine=sim.engine,
                  **plant_conditions(scenario, arm.n))
    return scenario, arm, controller, reference, kwargs


_warned: set = set()


def warn_short_horizon(scenario: Scenario) -> None:
    """One line on stderr, once per process and pair of times, when the run stops before its
    rest-to-rest reference arrives (a shortened t_final silently cutting the move in half)."""
    ref, t_final = scenario.reference, scenario.simulation.t_final
    duration = ref.params().get("duration") if ref.kind != "sine" else None
    if duration is not None and t_final < duration and (t_final, duration) not in _warned:
        _warned.add((t_final, duration))
        import sys

        print(f"flexjoint: warning: simulation.t_final = {t_final:g} s ends before the reference does "
              f"(reference.duration = {duration:g} s); set reference.duration too to shorten the move",
              file=sys.stderr, flush=True)


def simulate(scenario: Scenario | str, warn: bool = True) -> SimulationResult:
    """Run a scenario (an object from :func:`load_scenario`, or a name or path).

    With ``warn`` (the default), a ``simulation.t_final`` that ends before a rest-to-rest
    reference does prints one warning line on stderr, once per process.

    Returns
    -------
    SimulationResult
        With ``.t``, ``.q``, ``.q_ref``, ``.tau``, ``.metrics`` and ``.meta`` (which records the
        solver, dt, steps, status, wall time and the scenario's name).
    """
    scenario, arm, controller, reference, kwargs = prepare(scenario)
    result = simulate_closed_loop(arm, controller, reference, **kwargs)
    if warn:  # after the run: a refused run's one-line error stays one line
        warn_short_horizon(scenario)
    result.meta["scenario"] = scenario.name
    result.meta["r"] = arm.drive.r.tolist()
    result.meta["controller"] = getattr(controller, "name", type(controller).__name__)
    if scenario.arm.urdf is not None:  # for result.view(), which draws the file's meshes
        result.meta["robot_file"] = scenario.arm.urdf
    return result

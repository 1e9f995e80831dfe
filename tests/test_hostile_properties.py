"""Property-based hostile input (hypothesis): generated overrides and command-line assignments
either give a valid scenario or an InputError naming a field, in one line; never another
exception. Floats include NaN, infinities and subnormals; integers are huge; types are wrong;
lists are nested to the wrong shape; strings are anything."""

import math

from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from flexjoint import InputError, load_scenario
from flexjoint.scenario.schema import parse_assignment

KEYS = ["drive.K", "drive.J", "drive.r", "drive.B", "simulation.dt", "simulation.t_final", "simulation.output_dt",
        "simulation.control_rate", "simulation.max_state", "simulation.solver", "controller.kind", "controller.kp",
        "controller.gamma", "controller.Q", "controller.f0", "controller.sigma_mod", "controller.weight_bound",
        "initial.q", "initial.preload", "arm.gravity", "arm.preset", "arm.links.2.mass", "arm.links.1.com",
        "arm.links.3.inertia", "disturbance.kind", "disturbance.amplitude", "disturbance.frequency", "noise.q",
        "noise.seed", "reference.kind", "reference.q1", "reference.duration", "actuator.tau_max", "model_error.K",
        "model_error.mass", "payload.mass", "payload.com", "name", "nonsense.key", "drive"]

SCALARS = (st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True)
           | st.sampled_from([math.nan, math.inf, -math.inf, 5e-324, 1e308, -0.0, 0.0, 1.0, 2e4])
           | st.integers(min_value=-10**40, max_value=10**40) | st.booleans() | st.text(max_size=12) | st.none())
VALUES = st.recursive(SCALARS, lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner,
                                                                                          max_size=2), max_leaves=8)


def _check(overrides) -> None:
    try:
        load_scenario("paper-sim1", overrides)
    except InputError as exc:
        assert exc.field and "\n" not in str(exc), str(exc)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(st.sampled_from(KEYS), VALUES, max_size=3))
@example({"drive": {"\n": None}})  # found by hypothesis: a key holding a line break
def test_generated_overrides_are_a_scenario_or_an_input_error(overrides):
    _check(overrides)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(KEYS), st.text(max_size=24) | st.from_regex(r"\[?[-+0-9.eEinfa, \[\]\"]{0,20}\]?", fullmatch=True))
def test_generated_command_line_assignments(key, text):
    try:
        overrides = dict([parse_assignment(f"{key}={text}")])
    except InputError as exc:
        assert exc.field == "--set"
        return
    _check(overrides)

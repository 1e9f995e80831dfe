"""The closed-loop simulator: RK4 order, solvers, sampled control, divergence, the dt bound."""

import numpy as np
import pytest

from flexjoint import presets
from flexjoint.control import DecentralizedAdaptiveFuzzy, FeedbackLinearization, FlexibilityCompensator
from flexjoint.util.errors import InputError
from flexjoint.control.fuzzy import FuzzyBasis
from flexjoint.model.kernels import mass_and_bias as fast_terms
from flexjoint.model.plant import rest_state
from flexjoint.model.reference import paper_reference
from flexjoint.engine.simulate import RK4, Adaptive, rk4_step_bound, simulate_closed_loop

from helpers import assert_same_runaway

ARM = presets.paper_arm()
REF = paper_reference()


def _fl():
    return FeedbackLinearization(ARM, 200, 5, fast_terms)


def _x0():
    x0 = rest_state(ARM, np.zeros(3), preload=True)
    x0[3:6] = 0.05  # a non-zero initial link rate excites the joint modes
    return x0


def test_rk4_converges_with_order_four():
    t_final = 0.16
    reference = simulate_closed_loop(ARM, _fl(), REF, t_final, RK4(3.125e-5), x0=_x0()).x[-1]
    dts = np.array([1e-3, 5e-4, 2.5e-4])
    errors = [np.abs(simulate_closed_loop(ARM, _fl(), REF, t_final, RK4(dt), x0=_x0()).x[-1] - reference).max()
              for dt in dts]
    slope = np.polyfit(np.log(dts), np.log(errors), 1)[0]
    assert 3.7 < slope < 4.4, (errors, slope)


def test_result_arrays_are_time_first_with_metadata():
    comp = FlexibilityCompensator(ARM.drive.r, [100, 10, 10], fuzzy=FuzzyBasis(engine="fast"))
    res = simulate_closed_loop(ARM, _fl() + comp, REF, 0.05, RK4(5e-4), output_dt=1e-3)
    assert res.t.shape == (51,) and res.q.shape == (51, 3) and res.tau.shape == (51, 3)
    assert res.z.shape == (51, 27) and res.weights["f_hat"].shape == (51, 3, 9)
    np.testing.assert_allclose(res.t[1] - res.t[0], 1e-3)
    assert res.status == "ok"
    for key in ("solver", "dt", "steps", "wall_time"):
        assert key in res.meta
    assert res.meta["solver"] == "rk4" and res.meta["dt"] == 5e-4 and res.meta["steps"] == 100
    np.testing.assert_allclose(res.q_ref[-1], REF(0.05).q)


def test_adaptive_solver_agrees_with_rk4():
    rk = simulate_closed_loop(ARM, _fl(), REF, 0.1, RK4(1e-4), x0=_x0(), output_dt=1e-2)
    ad = simulate_closed_loop(ARM, _fl(), REF, 0.1, Adaptive("DOP853", rtol=1e-10, atol=1e-12), x0=_x0(), output_dt=1e-2)
    assert ad.meta["rtol"] == 1e-10 and ad.meta["solver"] == "scipy-DOP853"
    np.testing.assert_allclose(ad.t, rk.t)
    np.testing.assert_allclose(ad.x, rk.x, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(ad.tau, rk.tau, rtol=1e-5, atol=1e-5)


def test_sampled_control_holds_torque_between_samples():
    res = simulate_closed_loop(ARM, _fl(), REF, 0.02, RK4(2.5e-4), x0=_x0(), control_rate=1000.0)
    tau = res.tau
    # four steps per 1 ms sample: torque constant within each sample, changing between samples
    for k in range(0, 76, 4):
        np.testing.assert_array_equal(tau[k], tau[k + 3])
    assert not np.allclose(tau[0], tau[4])
    assert res.meta["control"] == "zoh@1000Hz"
    cont = simulate_closed_loop(ARM, _fl(), REF, 0.02, RK4(2.5e-4), x0=_x0())
    assert not np.allclose(cont.tau[1], cont.tau[0])


def test_sampled_control_period_must_fit_dt():
    with pytest.raises(InputError, match="control_rate"):
        simulate_closed_loop(ARM, _fl(), REF, 0.03, RK4(3e-4), control_rate=1000.0)


def test_step_above_stability_bound_is_refused_with_the_bound():
    bound, omega = rk4_step_bound(ARM, np.zeros(3))
    assert 300 < omega < 500  # ~379 rad/s on the default drive
    with pytest.raises(InputError) as info:
        simulate_closed_loop(ARM, _fl(), REF, 1.0, RK4(1.5 * bound))
    msg = str(info.value)
    assert msg.startswith("simulation.dt") and f"{bound:.3g}" in msg and "\n" not in msg


def test_divergence_stops_with_status_and_keeps_partial_results():
    ctrl = DecentralizedAdaptiveFuzzy([5000] * 3, fuzzy=FuzzyBasis(engine="fast")) + \
        FlexibilityCompensator(ARM.drive.r, 5000, fuzzy=FuzzyBasis(engine="fast"))
    res = simulate_closed_loop(ARM, ctrl, REF, 2.0, RK4(2.5e-4), output_dt=1e-3)
    assert res.status.startswith("diverged at t=")
    t_div = float(res.status.split("t=")[1].split(" ")[0])
    assert 0 < t_div < 2.0 and res.t[-1] <= t_div
    assert res.t.size > 10 and np.all(np.isfinite(res.x))
    assert res.metrics["status"] == res.status and res.metrics["t_final"] == res.t[-1]


def test_bad_horizon_and_step():
    with pytest.raises(InputError, match="simulation.dt"):
        RK4(0.0)
    with pytest.raises(InputError, match="t_final"):
        simulate_closed_loop(ARM, _fl(), REF, -1.0, RK4(1e-4))
    with pytest.raises(InputError, match="divide"):
        simulate_closed_loop(ARM, _fl(), REF, 0.01, RK4(3e-4))


def test_reference_and_fast_engines_agree_over_short_horizon():
    a = simulate_closed_loop(ARM, FeedbackLinearization(ARM, 200, 5), REF, 0.05, RK4(5e-4), x0=_x0(), engine="reference")
    b = simulate_closed_loop(ARM, _fl(), REF, 0.05, RK4(5e-4), x0=_x0(), engine="fast")
    np.testing.assert_allclose(a.x, b.x, rtol=1e-9, atol=1e-12)


def _general_only() -> set[str]:
    """Named controllers whose compiled form is general code only (Taylor-mode dynamics)."""
    from flexjoint.studies.compare import controllers
    from flexjoint.control.registry import parts

    return {name for name, entry in controllers().items() if any(c.specialisable is False for c in parts(entry["kind"]))}


GENERAL_ONLY = _general_only()


@pytest.fixture(params=["general", "specialised"])
def code(request, monkeypatch):
    """Run a test with the fast engine's general loop, then with specialised code
    (flexjoint.engine.specialised) wherever the structure has it."""
    monkeypatch.setenv("FLEXJOINT_SPECIALISE", "always" if request.param == "specialised" else "never")
    return request.param


def _each_code(monkeypatch, overrides, scenario: str = "paper-sim1"):
    """The NumPy reference run once, and the fast engine's run with its general loop and with
    specialised code (flexjoint.engine.specialised) wherever the structure has it:
    (reference, {code: fast run})."""
    from flexjoint import load_scenario
    from flexjoint import simulate

    fasts = {}
    for code in ("general", "specialised"):
        monkeypatch.setenv("FLEXJOINT_SPECIALISE", "always" if code == "specialised" else "never")
        fasts[code] = simulate(load_scenario(scenario, {**overrides, "simulation.engine": "fast"}))
    ref = simulate(load_scenario(scenario, {**overrides, "simulation.engine": "reference"}))
    return ref, fasts


def _named_controllers():
    from flexjoint.studies.compare import controllers

    return {k: {kk: vv for kk, vv in v.items() if kk not in ("description", "drive")} for k, v in controllers().items()}


@pytest.mark.parametrize("name", list(_named_controllers()))
def test_compiled_loop_matches_the_numpy_reference(name, monkeypatch):
    """Every named controller runs in the compiled loop (general and specialised code) and gives
    the NumPy reference's states within 1e-9 (relative) over 1 s of paper-sim1 (an electric-only
    law: of paper-sim1-electric)."""
    # The literal Simulation 2 law (alpha = gamma = 5000) amplifies rounding differences by about
    # e^(600 t): any two correct implementations part by 1e-9 after ~0.07 s, so the dafc family is
    # compared over 0.05 s (its divergence time is compared below and in test_paper_slow.py).
    from flexjoint.studies.compare import controllers

    horizon = 0.05 if name.startswith("dafc") else 1.0
    scenario = "paper-sim1-electric" if controllers()[name].get("drive") == "electric" else "paper-sim1"
    ref, fasts = _each_code(monkeypatch, {"simulation.t_final": horizon, "controller": _named_controllers()[name]},
                            scenario)
    assert ref.meta["loop"] == "python"
    for code, fast in fasts.items():
        assert fast.meta["loop"] == "compiled", code
        assert fast.meta["code"] == ("general" if name in GENERAL_ONLY else code)
        assert fast.status == ref.status, code
        scale = np.abs(ref.x).max()
        assert np.abs(fast.x - ref.x).max() < 1e-9 * scale, code
        np.testing.assert_allclose(fast.tau, ref.tau, rtol=1e-9, atol=1e-9 * np.abs(ref.tau).max(), err_msg=code)
        if ref.z.size:
            np.testing.assert_allclose(fast.z, ref.z, rtol=0, atol=1e-9 * max(1.0, np.abs(ref.z).max()), err_msg=code)
        np.testing.assert_allclose(fast.q_ref, ref.q_ref, rtol=1e-13, atol=1e-15, err_msg=code)  # Horner vs power sums


@pytest.mark.parametrize("overrides", [
    {"disturbance.kind": "step", "disturbance.amplitude": [1.0, 5.0, -2.0], "disturbance.start": 0.1},
    {"disturbance.kind": "sine", "disturbance.amplitude": 4.0, "disturbance.frequency": 3.0},
    {"noise.q": 1e-4, "noise.dtheta": 1e-2, "noise.seed": 5, "actuator.tau_max": 6.5},
    {"simulation.control_rate": 200.0, "noise.dq": 1e-3, "model_error.mass": 1.2, "payload.mass": 1.0},
    {"reference.kind": "sine", "reference.amplitude": 0.3, "reference.frequency": 0.5, "controller.kind": "fl"},
    {"reference.kind": "septic", "controller.sigma_mod": 0.5, "controller.weight_bound": 0.05},
], ids=["step", "sine-dist", "noise-sat", "zoh-noise-mismatch-payload", "sine-ref", "septic-robust"])
def test_compiled_loop_matches_under_conditions(overrides, monkeypatch):
    ref, fasts = _each_code(monkeypatch, {"simulation.t_final": 0.25, **overrides})
    for code, fast in fasts.items():
        assert fast.meta["loop"] == "compiled" and fast.meta["code"] == code
        assert fast.status == ref.status, code
        assert np.abs(fast.x - ref.x).max() < 1e-9 * np.abs(ref.x).max(), code


def test_compiled_loop_keeps_a_diverging_run(monkeypatch):
    ref, fasts = _each_code(monkeypatch, {"simulation.t_final": 0.5, "controller": _named_controllers()["dafc-comp"]})
    for code, fast in fasts.items():
        assert fast.meta["code"] == code
        # the step at which a runaway crosses max_state is the CPU's rounding, not the code's
        assert_same_runaway(fast, ref, window=(0.125, 0.145), agree_until=0.07)
        assert fast.metrics["t_final"] == fast.t[-1]  # a diverged run keeps what it computed


def _right_angled(rigid):
    from dataclasses import replace

    return replace(rigid, links=tuple(replace(ln, alpha=a) for ln, a in zip(rigid.links, (np.pi / 2, 0.0, -np.pi / 2))))


@pytest.mark.parametrize("rigid", [presets.planar_two_link(), _right_angled(presets.random_arm(3, seed=8)),
                                   presets.random_arm(3, seed=8), presets.random_arm(5, seed=3)],
                         ids=["2dof", "3dof-right-angled", "3dof-random", "5dof"])
def test_compiled_loop_matches_the_numpy_reference_on_any_arm(rigid, code):
    """The compiled loop is general in n: FL (17) + compensator (18)/(35) on a planar 2-dof arm and
    random 3- and 5-dof arms with full inertia tensors, COMs and offsets gives the NumPy
    reference's states. Specialised code covers the first two; general twists and 5 joints are
    beyond it (flexjoint.engine.specialised.structure), so those run general code either way."""
    from flexjoint.model.dynamics import mass_and_bias as numpy_terms
    from flexjoint.model.arm import Drive, FlexibleArm
    from flexjoint.model.reference import Cubic

    n = rigid.n
    arm = FlexibleArm(rigid, Drive(r=np.full(n, 0.02), J=np.full(n, 5e-4), B=np.full(n, 1e-3), K=np.full(n, 2e4), n=n))
    ref = Cubic(q0=0.0, q1=np.linspace(0.3, -0.4, n), duration=1.0)
    x0 = rest_state(arm, np.zeros(n))
    runs = {}
    for engine, terms in (("fast", fast_terms), ("reference", numpy_terms)):
        ctrl = (FeedbackLinearization(arm, 200, 5, terms)
                + FlexibilityCompensator(arm.drive.r, np.full(n, 50.0), fuzzy=FuzzyBasis(engine=engine)))
        runs[engine] = simulate_closed_loop(arm, ctrl, ref, t_final=0.2, solver=RK4(1e-4), x0=x0, engine=engine)
    fast, slow = runs["fast"], runs["reference"]
    assert fast.meta["loop"] == "compiled" and slow.meta["loop"] == "python"
    specialisable = n <= 3 and np.allclose(np.sin(2 * np.array([ln.alpha for ln in rigid.links])), 0.0)
    assert fast.meta["code"] == (code if specialisable else "general")
    assert fast.status == slow.status == "ok"
    assert np.abs(fast.x - slow.x).max() < 1e-9 * np.abs(slow.x).max()
    np.testing.assert_allclose(fast.z, slow.z, rtol=0, atol=1e-9 * max(1.0, np.abs(slow.z).max()))

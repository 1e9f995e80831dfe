"""The baseline controllers against what their theory promises, on an exact model."""

import numpy as np
import pytest

from flexjoint import presets
from flexjoint.control import (
    CompositeSingularPerturbation,
    ExactLinearization,
    FeedbackLinearization,
    Measurement,
    PDGravity,
)
from flexjoint.control.adaptive_fuzzy import robust_update
from flexjoint.control.exact_linearization import poles_to_gains
from flexjoint.control.pd_gravity import _motor_reference
from flexjoint.util.errors import InputError
from flexjoint.model.kernels import mass_and_bias as fast_terms
from flexjoint.model.plant import flexible_dynamics, rest_state
from flexjoint.model.reference import Cubic, Septic, Sinusoid
from flexjoint.engine.simulate import RK4, simulate_closed_loop

ARM = presets.paper_arm()


def test_poles_to_gains():
    np.testing.assert_allclose(poles_to_gains([-1, -2, -3, -4]), [24, 50, 35, 10])
    with pytest.raises(InputError, match="controller.efl_poles"):
        poles_to_gains([-1, -2, 3, -4])


@pytest.mark.parametrize("terms", [None, fast_terms], ids=["reference", "fast"])
def test_exact_linearization_gives_the_designed_4th_order_error_dynamics(terms):
    """From a non-zero initial error, e(t) must lie in the span of exp(p_i t), i = 1..4, to
    integrator accuracy: the closed loop is exactly e'''' + c3 e''' + c2 e'' + c1 e' + c0 e = 0."""
    poles = np.array([-8.0, -10.0, -12.0, -15.0])
    ctrl = ExactLinearization(ARM, poles) if terms is None else ExactLinearization(ARM, poles, terms)
    ref = Sinusoid(np.array([0.2, 0.3, -0.1]), np.array([0.3, 0.2, 0.4]), 0.5)
    r0 = ref(0.0)
    q0 = r0.q + np.array([0.02, -0.01, 0.015])
    x0 = np.concatenate((q0, r0.dq + [0.05, 0.0, -0.03], (q0 + 0.004) / ARM.drive.r, r0.dq / ARM.drive.r))
    res = simulate_closed_loop(ARM, ctrl, ref, 1.0, RK4(2e-4), x0=x0, engine="fast" if terms else "reference")
    assert res.status == "ok"
    basis = np.exp(np.outer(res.t, poles))
    coef, *_ = np.linalg.lstsq(basis, res.e, rcond=None)
    scale = np.abs(res.e).max()
    assert scale > 1e-2  # a real transient, not a trivially small one
    assert np.abs(res.e - basis @ coef).max() < 1e-9 * scale
    # the fit reproduces the initial error and rate, and e'' from the plant's own dynamics
    ddq0 = flexible_dynamics(ARM, x0, np.zeros(3))[3:6]
    e0 = coef.T @ np.ones(4), coef.T @ poles, coef.T @ poles**2
    np.testing.assert_allclose(e0[0], r0.q - q0, atol=1e-9)
    np.testing.assert_allclose(e0[1], r0.dq - x0[3:6], atol=1e-8)
    np.testing.assert_allclose(e0[2], r0.ddq - ddq0, rtol=1e-6, atol=1e-6)


def test_exact_linearization_needs_reference_derivatives():
    ctrl = ExactLinearization(ARM, [-20.0] * 4)
    y = Measurement(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    from flexjoint.control import RefSample

    with pytest.raises(InputError, match="4th derivative"):
        ctrl(0.0, y, RefSample(np.zeros(3), np.zeros(3), np.zeros(3)), np.zeros(0))


def test_pd_feedforward_tracks_exactly_from_the_motor_trajectory():
    """Started on the motor trajectory that the link reference needs (eq. 4), the tracking form
    with its exact feedforward keeps the error at integrator accuracy."""
    ref = Septic(np.zeros(3), np.array([0.6, -0.4, 0.8]), 1.0)
    r0 = ref(0.0)
    phi, dphi, _ = _motor_reference(ARM, r0)
    x0 = np.concatenate((r0.q, r0.dq, phi / ARM.drive.r, dphi / ARM.drive.r))
    res = simulate_closed_loop(ARM, PDGravity(ARM, 2000.0, 100.0, tracking=True), ref, 1.5, RK4(2.5e-4), x0=x0)
    assert res.status == "ok"
    assert np.abs(res.e).max() < 1e-8
    # the same start under the regulation form lags the moving reference
    res_reg = simulate_closed_loop(ARM, PDGravity(ARM, 2000.0, 100.0), ref, 1.5, RK4(2.5e-4), x0=x0)
    assert np.abs(res_reg.e).max() > 1e-3


def test_pd_gravity_regulates_to_the_set_point():
    """Tomei (1991): a constant set point is reached from rest elsewhere, with no steady error."""
    target = np.array([0.3, 0.5, -0.4])
    ref = Cubic(target, target, 1.0)
    x0 = rest_state(ARM, np.zeros(3))
    res = simulate_closed_loop(ARM, PDGravity(ARM, 2000.0, 100.0), ref, 6.0, RK4(2.5e-4), x0=x0, output_dt=1e-2)
    assert res.status == "ok"
    assert np.abs(res.e[0]).max() > 0.3
    assert np.abs(res.e[-1]).max() < 1e-5
    assert np.abs(res.dq[-1]).max() < 1e-4


def test_singular_perturbation_is_fl_plus_deflection_damping():
    rng = np.random.default_rng(1)
    y = Measurement(*rng.normal(size=(4, 3)))
    from flexjoint.control import RefSample

    ref = RefSample(*rng.normal(size=(5, 3)))
    u_fl = FeedbackLinearization(ARM, 200, 5)(0.0, y, ref, np.zeros(0))[0]
    np.testing.assert_array_equal(CompositeSingularPerturbation(ARM, 200, 5, 0.0)(0.0, y, ref, np.zeros(0))[0], u_fl)
    u_sp = CompositeSingularPerturbation(ARM, 200, 5, 20.0)(0.0, y, ref, np.zeros(0))[0]
    r = ARM.drive.r
    np.testing.assert_allclose(u_sp - u_fl, r * 20.0 * (y.dq - r * y.dtheta), rtol=1e-12)


def test_fast_damping_damps_the_joint_vibration():
    """The fast part's point: the deflection rate q' - r theta' decays much faster than under
    the rigid computed torque alone."""
    ref = Cubic(np.zeros(3), np.full(3, np.pi / 2), 20.0)

    def vibration(kv):
        res = simulate_closed_loop(ARM, CompositeSingularPerturbation(ARM, 200, 5, kv), ref, 1.0, RK4(2.5e-4))
        rate = res.dq - ARM.drive.r * res.dtheta
        return np.sqrt(np.mean(rate[res.t > 0.5] ** 2))

    assert vibration(20.0) < 0.05 * vibration(0.0)


def test_robust_update_defaults_leave_the_paper_law():
    w, dw = np.arange(18.0), np.ones(18)
    assert robust_update(w, dw, 0.0, np.inf) is dw


def test_sigma_modification_leaks():
    w, dw = np.arange(18.0), np.ones(18)
    np.testing.assert_allclose(robust_update(w, dw, 0.5, np.inf), dw - 0.5 * w)


def test_projection_removes_only_the_outward_part_on_the_boundary():
    w = np.concatenate((np.full(9, 1.0 / 3.0), np.full(9, 0.1)))  # joint 1 on |w| = 1, joint 2 inside
    out = robust_update(w, np.ones(18), 0.0, 1.0)
    assert abs(w[:9] @ out[:9]) < 1e-12  # tangent on the boundary
    np.testing.assert_array_equal(out[9:], 1.0)  # inside the ball: untouched
    inward = robust_update(w, -np.ones(18), 0.0, 1.0)
    np.testing.assert_array_equal(inward, -1.0)  # pointing inwards: untouched


def test_projection_bounds_the_weights_in_closed_loop():
    from flexjoint import load_scenario
    from flexjoint import simulate

    sc = load_scenario("paper-sim1", {"controller.weight_bound": 0.05, "simulation.t_final": 2.0})
    res = simulate(sc)
    norms = np.linalg.norm(res.weights["f_hat"], axis=2)
    assert norms.max() > 0.05  # the bound is active
    # a step can carry the weights across the boundary (here by < 10 %, in one 0.25 ms step),
    # but from there on they move out by no more than the tangential drift of the steps (0.1 %)
    assert norms.max() < 0.05 * 1.1
    for j in range(3):
        over = np.flatnonzero(norms[:, j] >= 0.05)
        if over.size:
            assert norms[over[0]:, j].max() <= norms[over[0], j] * (1 + 1e-3)
    free = simulate(load_scenario("paper-sim1", {"simulation.t_final": 2.0}))
    assert np.linalg.norm(free.weights["f_hat"], axis=2).max() > 0.1  # without projection they do


@pytest.mark.parametrize("field,kwargs", [("controller.sigma_mod", {"leakage": -1.0}),
                                          ("controller.weight_bound", {"bound": 0.0})])
def test_robust_options_are_validated(field, kwargs):
    from flexjoint.control import FlexibilityCompensator

    with pytest.raises(InputError, match=field):
        FlexibilityCompensator(ARM.drive.r, 10.0, **kwargs)

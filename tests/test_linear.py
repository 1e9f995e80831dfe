"""python-control interop (issue 16, point 4): the flexible plant linearised about an
equilibrium, held to finite differences of the nonlinear plant, to the stiffest-mode estimate,
and to the rigid limit K -> infinity."""

from __future__ import annotations

import importlib.util
from dataclasses import replace

import numpy as np
import pytest

from flexjoint import presets
from flexjoint.model.dynamics import mass_matrix
from flexjoint.model.linear import equilibrium, gravity_jacobian, linearize, matrices
from flexjoint.model.arm import Drive, FlexibleArm
from flexjoint.model.plant import flexible_dynamics, stiffest_mode

Q0 = np.array([0.3, 0.5, -0.4])


def _fd(arm, q0, h=1e-6):
    x0, u0 = equilibrium(arm, q0)
    assert np.abs(flexible_dynamics(arm, x0, u0)).max() < 1e-9  # it is an equilibrium
    cols = [(flexible_dynamics(arm, x0 + h * e, u0) - flexible_dynamics(arm, x0 - h * e, u0)) / (2 * h)
            for e in np.eye(x0.size)]
    ucols = [(flexible_dynamics(arm, x0, u0 + h * e) - flexible_dynamics(arm, x0, u0 - h * e)) / (2 * h)
             for e in np.eye(arm.n)]
    return np.column_stack(cols), np.column_stack(ucols)


@pytest.mark.parametrize("drive", ["torque", "electric L>0", "electric L=0"])
def test_linearisation_matches_finite_differences_of_the_plant(drive):
    rigid = presets.paper_rigid_arm()
    extra = {} if drive == "torque" else {"R": 1.6, "L": 4.8e-3 if "L>0" in drive else 0.0, "kb": 0.26, "km": 0.26}
    arm = FlexibleArm(rigid, Drive(n=3, r=0.04, J=2e-4, B=1e-3, K=1.5e4, **extra))
    a, b, _ = matrices(arm, Q0)
    a_fd, b_fd = _fd(arm, Q0)
    np.testing.assert_allclose(a, a_fd, rtol=0, atol=1e-6 * np.abs(a).max())
    np.testing.assert_allclose(b, b_fd, rtol=0, atol=1e-6 * np.abs(b).max())


def test_undamped_eigenvalues_are_the_stiffest_mode_without_gravity():
    """With B = 0 and no gravity the linear plant is conservative: its eigenvalues are +-i w, and
    the largest w is plant.stiffest_mode."""
    rigid = replace(presets.paper_rigid_arm(), gravity=np.zeros(3))
    arm = FlexibleArm(rigid, Drive(n=3, r=0.04, J=2e-4, B=0.0, K=1.5e4))
    a, _, _ = matrices(arm, Q0)
    eig = np.linalg.eigvals(a)
    assert np.abs(eig.real).max() < 1e-6 * np.abs(eig).max()
    assert np.abs(eig.imag).max() == pytest.approx(stiffest_mode(arm, Q0), rel=1e-9)


def test_stiff_limit_is_the_rigid_arm_with_reflected_rotor_inertia():
    """K -> infinity: the slow eigenvalues tend to those of (D + J/r^2) q'' + (B/r^2) q' + dG q = 0
    (plant.rigid_limit_dynamics linearised), to 1e-4 at K = 1e9. Joint 1 turns about the vertical,
    where gravity has no stiffness: one of them is 0."""
    rigid = presets.paper_rigid_arm()
    d = Drive(n=3, r=0.04, J=2e-4, B=1e-3, K=1e9)
    arm = FlexibleArm(rigid, d)
    slow = sorted(np.linalg.eigvals(matrices(arm, Q0)[0]), key=abs)[:6]
    m = mass_matrix(rigid, Q0) + np.diag(d.J / d.r**2)
    minv = np.linalg.inv(m)
    rigid_a = np.block([[np.zeros((3, 3)), np.eye(3)],
                        [-minv @ gravity_jacobian(arm, Q0), -minv @ np.diag(d.B / d.r**2)]])
    expected = sorted(np.linalg.eigvals(rigid_a), key=abs)
    slow, expected = np.sort_complex(np.array(slow)), np.sort_complex(np.array(expected))
    np.testing.assert_allclose(slow, expected, rtol=1e-4, atol=1e-4 * np.abs(expected).max())  # joint 1: a zero mode


def test_state_space_has_named_signals():
    sys = linearize(presets.paper_arm(), Q0)
    assert sys.nstates == 12 and sys.ninputs == 3 and sys.noutputs == 3
    assert sys.state_labels[:2] == ["q1", "q2"] and sys.state_labels[-1] == "dtheta3"
    assert sys.input_labels == ["tau_m1", "tau_m2", "tau_m3"] and sys.output_labels == ["q1", "q2", "q3"]


def test_python_control_is_in_the_test_extra():
    assert importlib.util.find_spec("control") is not None


def test_lqr_example_runs_a_linear_design_on_the_nonlinear_plant():
    """docs/examples/lqr_vs_sp.py: control.lqr on the linearisation, run as a user-written Law in
    the compiled loop beside sp; both hold the arm and track the move."""
    import runpy

    example = runpy.run_path("docs/examples/lqr_vs_sp.py")
    out = example["main"](t_final=2.5)
    lqr, sp = out["lqr"], out["sp"]
    assert lqr.status == sp.status == "ok" and lqr.meta["loop"] == "compiled"
    assert np.abs(lqr.e[-1]).max() < 5e-3 and np.abs(sp.e).max() < 1e-3


def test_linearize_is_importable_from_the_package():
    import flexjoint
    from flexjoint import linearize as top

    assert top is flexjoint.linearize is linearize and "linearize" in flexjoint.__all__
    from flexjoint import presets

    arm = presets.paper_arm()
    np.testing.assert_array_equal(top(arm, np.zeros(3)).A, matrices(arm, np.zeros(3))[0])

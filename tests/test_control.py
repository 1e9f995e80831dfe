"""Controllers: eq. (17), (18)+(35), (46)+(55), the Lyapunov matrix (32) and composition."""

import numpy as np
import pytest

from flexjoint import dynamics, presets
from flexjoint.control import (
    CompositeSingularPerturbation,
    Controller,
    DecentralizedAdaptiveFuzzy,
    ExactLinearization,
    FeedbackLinearization,
    FlexibilityCompensator,
    Measurement,
    PDGravity,
    RefSample,
    Sum,
    error_dynamics_matrix,
    lyapunov_p,
)
from flexjoint.control.fuzzy import FuzzyBasis, basis
from flexjoint.model.kernels import mass_and_bias as fast_terms

ARM = presets.paper_arm()


def _state(rng, n=3):
    q, dq = rng.normal(size=(2, n))
    theta = q / ARM.drive.r + rng.normal(scale=0.3, size=n)
    dtheta = dq / ARM.drive.r + rng.normal(scale=0.5, size=n)
    y = Measurement(q, dq, theta, dtheta)
    ref = RefSample(*rng.normal(size=(5, n)))
    return y, ref


def registry():
    """Every controller flexjoint ships, in its plain and its robust (sigma-mod / projection)
    configurations, on both engines where it has a choice."""
    r = ARM.drive.r
    return {
        "fl": FeedbackLinearization(ARM, 200, 5),
        "fl-fast": FeedbackLinearization(ARM, 200, 5, fast_terms),
        "compensator": FlexibilityCompensator(r, [100, 10, 10]),
        "compensator-sigma-proj": FlexibilityCompensator(r, [100, 10, 10], leakage=0.5, bound=0.3),
        "dafc": DecentralizedAdaptiveFuzzy([5000] * 3),
        "dafc-sigma-proj": DecentralizedAdaptiveFuzzy([5000] * 3, leakage=0.5, bound=0.3),
        "fl+compensator": FeedbackLinearization(ARM, 200, 5) + FlexibilityCompensator(r, [100, 10, 10]),
        "dafc+compensator": DecentralizedAdaptiveFuzzy([5000] * 3) + FlexibilityCompensator(r, 5000),
        "pd": PDGravity(ARM, 400, 40),
        "pd-ff": PDGravity(ARM, 400, 40, tracking=True),
        "sp": CompositeSingularPerturbation(ARM, 200, 5, 20),
        "sp-fast": CompositeSingularPerturbation(ARM, 200, 5, 20, fast_terms),
        "efl": ExactLinearization(ARM, [-20] * 4),
        "efl-fast": ExactLinearization(ARM, [-20] * 4, fast_terms),
    }


def test_lyapunov_matches_notes_and_equation():
    p = lyapunov_p(5.0, 200.0)
    # docs/paper-notes.md: with k1 = 5, k2 = 200, Q = I, P = [[20.1125, 0.0025], [0.0025, 0.1005]]
    np.testing.assert_allclose(p, [[20.1125, 0.0025], [0.0025, 0.1005]], rtol=1e-12)
    a = error_dynamics_matrix(5.0, 200.0)
    q = np.array([[2.0, 0.3], [0.3, 0.5]])
    p = lyapunov_p(5.0, 200.0, q)
    # sign convention of eq. (32): A^T P + P A = -Q, with P positive definite
    np.testing.assert_allclose(a.T @ p + p @ a, -q, atol=1e-12)
    assert np.linalg.eigvalsh(p).min() > 0


def test_lyapunov_rejects_bad_gains():
    with pytest.raises(ValueError, match="k1"):
        lyapunov_p(-1.0, 200.0)
    with pytest.raises(ValueError, match="Q"):
        lyapunov_p(5.0, 200.0, [[1.0, 0.0], [0.0, -1.0]])


def test_feedback_linearization_is_eq17():
    rng = np.random.default_rng(3)
    y, ref = _state(rng)
    fl = FeedbackLinearization(ARM, 200, 5)
    u, dz = fl(0.0, y, ref, np.zeros(0))
    d = ARM.drive
    D = dynamics.mass_matrix(ARM, y.q)
    C = dynamics.coriolis_matrix(ARM, y.q, y.dq)
    G = dynamics.gravity(ARM, y.q)
    v = ref.ddq + 5 * (ref.dq - y.dq) + 200 * (ref.q - y.q)
    expected = (d.r[:, None] * D + np.diag(d.J / d.r)) @ v + (d.r[:, None] * C + np.diag(d.B / d.r)) @ y.dq + d.r * G
    np.testing.assert_allclose(u, expected, rtol=1e-12)
    assert dz.size == 0


def test_compensator_is_eq18_and_law35():
    rng = np.random.default_rng(4)
    y, ref = _state(rng)
    comp = FlexibilityCompensator(ARM.drive.r, [100, 10, 10])
    z = rng.normal(size=27)
    u, dz = comp(0.0, y, ref, z)
    delta = y.theta - y.q / ARM.drive.r
    ddelta = y.dtheta - y.dq / ARM.drive.r
    psi = basis(delta, ddelta)
    f_hat = z.reshape(3, 9)
    np.testing.assert_allclose(u, (f_hat * psi).sum(axis=1))
    p = lyapunov_p(5, 200)
    for j, g in enumerate([100, 10, 10]):
        x = np.array([delta[j], ddelta[j]])
        np.testing.assert_allclose(dz.reshape(3, 9)[j], -g * (x @ p[:, 1]) * psi[j])


def test_dafc_is_eq46_and_law55():
    rng = np.random.default_rng(5)
    y, ref = _state(rng)
    dafc = DecentralizedAdaptiveFuzzy([5000, 4000, 3000])
    z = rng.normal(size=27)
    u, dz = dafc(0.0, y, ref, z)
    e, de = ref.q - y.q, ref.dq - y.dq
    psi = basis(e, de)
    np.testing.assert_allclose(u, (z.reshape(3, 9) * psi).sum(axis=1))
    p = lyapunov_p(5, 200)
    for j, a in enumerate([5000, 4000, 3000]):
        np.testing.assert_allclose(dz.reshape(3, 9)[j], a * (np.array([e[j], de[j]]) @ p[:, 1]) * psi[j])


def test_gains_are_configurable():
    y, ref = _state(np.random.default_rng(6))
    z = np.ones(27)
    base = DecentralizedAdaptiveFuzzy(5000, n_joints=3)(0.0, y, ref, z)
    for changed in (DecentralizedAdaptiveFuzzy(5000, k1=2.0, n_joints=3), DecentralizedAdaptiveFuzzy(5000, k2=50.0, n_joints=3),
                    DecentralizedAdaptiveFuzzy(5000, q_lyap=np.diag([3.0, 1.0]), n_joints=3),
                    DecentralizedAdaptiveFuzzy(10.0, n_joints=3)):
        assert not np.allclose(changed(0.0, y, ref, z)[1], base[1])


@pytest.mark.parametrize("name", list(registry()))
def test_generic_controller_contract(name):
    ctrl = registry()[name]
    assert isinstance(ctrl, Controller) and ctrl.n == 3
    rng = np.random.default_rng(7)
    y, ref = _state(rng)
    z = ctrl.init() + rng.normal(size=ctrl.state_size)
    given = [a for a in (*y, *ref, z) if a is not None]
    frozen = [a.copy() for a in given]
    u1, dz1 = ctrl(0.1, y, ref, z)
    u2, dz2 = ctrl(0.1, y, ref, z)
    assert u1.shape == (3,) and dz1.shape == (ctrl.state_size,) == z.shape
    assert np.all(np.isfinite(u1)) and np.all(np.isfinite(dz1))
    np.testing.assert_array_equal(u1, u2)
    np.testing.assert_array_equal(dz1, dz2)
    for before, after in zip(frozen, given):
        np.testing.assert_array_equal(before, after)


@pytest.mark.parametrize("name", [k for k, c in registry().items() if c.decentralized])
def test_decentralized_torque_is_local(name):
    """Changing joints k != j's measurements, references and states leaves u_j unchanged."""
    ctrl = registry()[name]
    rng = np.random.default_rng(8)
    y, ref = _state(rng)
    z = rng.normal(size=ctrl.state_size)
    u, _ = ctrl(0.0, y, ref, z)
    n = 3
    for j in range(n):
        others = np.arange(n) != j
        y2 = Measurement(*(np.where(others, a + rng.normal(size=n), a) for a in y[:4]))
        ref2 = RefSample(*(np.where(others, a + rng.normal(size=n), a) for a in ref))
        z2 = z.copy().reshape(-1, n, 9)  # every decentralized part keeps 9 weights per joint
        z2[:, others, :] += rng.normal(size=z2[:, others, :].shape)
        u2, _ = ctrl(0.0, y2, ref2, z2.reshape(-1))
        assert u2[j] == u[j]
        assert not np.allclose(u2[others], u[others])


def test_fl_is_not_decentralized():
    assert not registry()["fl"].decentralized


def test_sum_composes_and_unpacks():
    r = ARM.drive.r
    fl, comp = FeedbackLinearization(ARM, 200, 5), FlexibilityCompensator(r, 10, f0=0.5)
    ctrl = fl + comp
    assert isinstance(ctrl, Sum) and ctrl.state_size == 27
    y, ref = _state(np.random.default_rng(9))
    z = ctrl.init()
    np.testing.assert_array_equal(z, 0.5)
    u, dz = ctrl(0.0, y, ref, z)
    np.testing.assert_allclose(u, fl(0.0, y, ref, z[:0])[0] + comp(0.0, y, ref, z)[0])
    views = ctrl.unpack(np.tile(z, (4, 1)))
    assert views["f_hat"].shape == (4, 3, 9)


def test_fast_terms_match_reference_in_fl():
    y, ref = _state(np.random.default_rng(10))
    a = FeedbackLinearization(ARM, 200, 5)(0.0, y, ref, np.zeros(0))[0]
    b = FeedbackLinearization(ARM, 200, 5, fast_terms)(0.0, y, ref, np.zeros(0))[0]
    np.testing.assert_allclose(a, b, rtol=1e-12)


def test_fuzzy_engines_agree_in_compensator():
    y, ref = _state(np.random.default_rng(11))
    z = np.random.default_rng(12).normal(size=27)
    a = FlexibilityCompensator(ARM.drive.r, 10)(0.0, y, ref, z)
    b = FlexibilityCompensator(ARM.drive.r, 10, fuzzy=FuzzyBasis(engine="fast"))(0.0, y, ref, z)
    np.testing.assert_allclose(a[0], b[0], rtol=1e-12)
    np.testing.assert_allclose(a[1], b[1], rtol=1e-12)


def test_scalar_alpha_needs_joint_count():
    with pytest.raises(ValueError, match="n_joints"):
        DecentralizedAdaptiveFuzzy(5000)


def test_bad_gains_are_input_errors():
    with pytest.raises(ValueError, match="controller.gamma"):
        FlexibilityCompensator(ARM.drive.r, [1.0, 2.0])
    with pytest.raises(ValueError, match="controller.kp"):
        FeedbackLinearization(ARM, -1.0, 5.0)


@pytest.mark.parametrize("pair", [("fl", "fl-fast"), ("sp", "sp-fast"), ("efl", "efl-fast")])
def test_engines_agree_for_model_based_controllers(pair):
    reg = registry()
    y, ref = _state(np.random.default_rng(13))
    a = reg[pair[0]](0.0, y, ref, np.zeros(0))[0]
    b = reg[pair[1]](0.0, y, ref, np.zeros(0))[0]
    np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-11)

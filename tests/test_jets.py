"""Taylor-mode inverse dynamics of :mod:`flexjoint.model.jets`: tau(t) = ID(q(t), q'(t), q''(t)) and
its time derivatives along a motion, by truncated-series arithmetic through Newton-Euler.

Checked against:

- the NumPy reference :func:`flexjoint.model.dynamics.inverse_dynamics` (order-0 coefficient);
- Pinocchio's analytical RNEA derivatives (``computeRNEADerivatives``), an oracle we did not
  write, for the first-order coefficient (both along a trajectory and for independent q, q',
  q'' series);
- central finite differences of the reference tau along polynomial trajectories, for the first
  to fourth coefficients;
- structural properties: the low coefficients do not depend on the series order, and the
  (k+1)-th coefficient is the time derivative of the k-th along the motion.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import assert_close

from flexjoint import dynamics, presets
from flexjoint.model import jets
from flexjoint.util.errors import InputError
from flexjoint.model.arm import FlexibleArm

ARMS = {
    "paper": presets.paper_rigid_arm,
    "puma560-3": presets.puma560_three_links,
    "random5-s0": lambda: presets.random_arm(5, 0),
    "random5-s1": lambda: presets.random_arm(5, 1),
    "random4-s7": lambda: presets.random_arm(4, 7),
}
N_STATES = 6


@pytest.fixture(params=list(ARMS), scope="module")
def arm(request):
    return ARMS[request.param]()


# ----------------------------------------------------------------------------- helpers


def random_derivatives(n, seed, count=5):
    """Seeded q, q', ..., q^(count-1) at t0: angles over the full circle, rates of order 1-2."""
    rng = np.random.default_rng(seed)
    out = [rng.uniform(-np.pi, np.pi, n), 2.0 * rng.normal(size=n)]
    out += [rng.normal(size=n) for _ in range(count - 2)]
    return out


def polynomial_motion(ders):
    """q(t) = sum_k ders[k] t^k / k! and its first two derivatives, as functions of t."""
    coef = [d / math.factorial(k) for k, d in enumerate(ders)]

    def deriv(t, r):
        return sum(math.factorial(k) / math.factorial(k - r) * c * t ** (k - r)
                   for k, c in enumerate(coef) if k >= r)

    return lambda t: (deriv(t, 0), deriv(t, 1), deriv(t, 2))


def fd_weights(offsets, order):
    """Weights w with sum_j w_j f(x + o_j h) = h^order f^(order)(x) + O(h^len(offsets))."""
    offsets = np.asarray(offsets, dtype=float)
    vander = np.vander(offsets, increasing=True).T
    rhs = np.zeros(offsets.size)
    rhs[order] = math.factorial(order)
    return np.linalg.solve(vander, rhs)


def central_difference(f, order, h, points):
    """d^order f / dt^order at t = 0 by a central stencil of `points` points."""
    offsets = np.arange(points) - points // 2
    weights = fd_weights(offsets, order)
    return sum(w * f(o * h) for w, o in zip(weights, offsets) if w != 0.0) / h ** order


def shifted_derivatives(ders, t):
    """q, q', ... at time t of the polynomial motion with derivatives `ders` at t = 0."""
    return [sum(ders[k] * t ** (k - r) / math.factorial(k - r) for k in range(r, len(ders)))
            for r in range(len(ders))]


def tau_along(arm, ders):
    motion = polynomial_motion(ders)
    return lambda t: dynamics.inverse_dynamics(arm, *motion(t))


# ----------------------------------------------------------------------------- 1. order 0


def test_order_zero_is_inverse_dynamics(arm):
    """tauj[0] equals the NumPy RNEA to 1e-12, for every order m and independent series."""
    for seed in range(N_STATES):
        q, dq, ddq, d3q, d4q = random_derivatives(arm.n, seed)
        expected = dynamics.inverse_dynamics(arm, q, dq, ddq)
        tau, _, _ = jets.tau_derivatives(arm, q, dq, ddq, d3q, d4q)
        assert_close(tau, expected, 1e-12, f"tau_derivatives {arm.name} seed {seed}")
        for m in (0, 1, 3):
            rng = np.random.default_rng(100 + seed)
            qj, dqj, ddqj = (rng.normal(size=(m + 1, arm.n)) for _ in range(3))
            qj[0], dqj[0], ddqj[0] = q, dq, ddq
            tauj = jets.inverse_dynamics_jet(arm, qj, dqj, ddqj)
            assert tauj.shape == (m + 1, arm.n)
            assert_close(tauj[0], expected, 1e-12, f"m={m} {arm.name} seed {seed}")


# ----------------------------------------------------------------------------- 2. Pinocchio


@pytest.fixture(scope="module")
def pin_model(arm):
    __import__("pinocchio")
    from pinocchio_oracle import to_pinocchio

    model = to_pinocchio(arm)
    return model, model.createData()


def pin_derivatives(pin_model, q, v, a):
    import pinocchio as pin

    model, data = pin_model
    pin.computeRNEADerivatives(model, data, q, v, a)
    mass = np.triu(data.M) + np.triu(data.M, 1).T  # symmetric whether or not M is filled below
    return data.dtau_dq.copy(), data.dtau_dv.copy(), mass


def test_first_derivative_matches_pinocchio(arm, pin_model):
    """d tau/dt = dtau_dq q' + dtau_dv q'' + M q''' (Pinocchio's analytical derivatives)."""
    for seed in range(N_STATES):
        q, dq, ddq, d3q, d4q = random_derivatives(arm.n, seed)
        tau_q, tau_v, mass = pin_derivatives(pin_model, q, dq, ddq)
        _, dtau, _ = jets.tau_derivatives(arm, q, dq, ddq, d3q, d4q)
        assert_close(dtau, tau_q @ dq + tau_v @ ddq + mass @ d3q, 1e-10, f"{arm.name} seed {seed}")


def test_independent_series_match_pinocchio_directional_derivative(arm, pin_model):
    """With q, q', q'' as independent series [x, u], the first coefficient is the directional
    derivative dtau_dq u_q + dtau_dv u_v + M u_a."""
    for seed in range(N_STATES):
        rng = np.random.default_rng(200 + seed)
        q, dq, ddq = random_derivatives(arm.n, seed, count=3)
        u_q, u_v, u_a = (rng.normal(size=arm.n) for _ in range(3))
        tau_q, tau_v, mass = pin_derivatives(pin_model, q, dq, ddq)
        tauj = jets.inverse_dynamics_jet(arm, np.array([q, u_q]), np.array([dq, u_v]), np.array([ddq, u_a]))
        assert_close(tauj[1], tau_q @ u_q + tau_v @ u_v + mass @ u_a, 1e-10, f"{arm.name} seed {seed}")


# ----------------------------------------------------------------------------- 3. finite differences


def test_first_and_second_derivative_match_finite_differences(arm):
    """Along q(t) = q0 + q1 t + q2 t^2 + q3 t^3 + q4 t^4: 5-point central differences of the
    reference tau agree with tau' and tau'' to 1e-6 relative."""
    for seed in range(N_STATES):
        ders = random_derivatives(arm.n, seed)
        _, dtau, ddtau = jets.tau_derivatives(arm, *ders)
        f = tau_along(arm, ders)
        assert_close(dtau, central_difference(f, 1, 5e-4, 5), 1e-6, f"tau' {arm.name} seed {seed}")
        assert_close(ddtau, central_difference(f, 2, 1e-3, 5), 1e-6, f"tau'' {arm.name} seed {seed}")


def test_trajectory_jets_layout():
    q, dq, ddq, d3q, d4q = random_derivatives(3, 0)
    qj, dqj, ddqj = jets.trajectory_jets(q, dq, ddq, d3q, d4q)
    np.testing.assert_array_equal(qj, [q, dq, ddq / 2])
    np.testing.assert_array_equal(dqj, [dq, ddq, d3q / 2])
    np.testing.assert_array_equal(ddqj, [ddq, d3q, d4q / 2])
    for m in (0, 1):
        low = jets.trajectory_jets(q, dq, ddq, d3q, d4q, order=m)
        for got, full in zip(low, (qj, dqj, ddqj)):
            np.testing.assert_array_equal(got, full[:m + 1])
    general = jets.jets_from_derivatives([q, dq, ddq, d3q, d4q])
    for got, full in zip(general, (qj, dqj, ddqj)):
        np.testing.assert_allclose(got, full, rtol=1e-15, atol=0)


# ----------------------------------------------------------------------------- 4. generic order


def test_higher_orders_match_finite_differences(arm):
    """Order-4 jets: coefficients 0..2 equal the order-2 jet's; 3! tauj[3] and 4! tauj[4]
    agree with central differences of the reference tau (7 points) and, much more tightly,
    with 5-point differences of the lower exact coefficients along the motion."""
    m = 4
    for seed in range(N_STATES // 2):
        ders = random_derivatives(arm.n, seed, count=m + 3)  # q .. q^(6): a degree-6 motion
        tauj = jets.inverse_dynamics_jet(arm, *jets.jets_from_derivatives(ders))
        assert tauj.shape == (m + 1, arm.n)
        low = jets.inverse_dynamics_jet(arm, *jets.trajectory_jets(*ders[:5]))
        assert_close(tauj[:3], low, 1e-13, f"truncation {arm.name} seed {seed}")

        tag = f"{arm.name} seed {seed}"
        f = tau_along(arm, ders)
        assert_close(6.0 * tauj[3], central_difference(f, 3, 2.5e-3, 7), 1e-5, f"tau''' {tag}")
        assert_close(24.0 * tauj[4], central_difference(f, 4, 4e-3, 7), 2e-5, f"tau'''' {tag}")

        # the same motion re-expanded around t, its jets evaluated exactly
        def jet_at(t, order, ders=ders):
            return jets.inverse_dynamics_jet(arm, *jets.jets_from_derivatives(shifted_derivatives(ders, t), order))

        d2 = central_difference(lambda t: 2.0 * jet_at(t, 2)[2], 1, 1e-3, 5)
        d3 = central_difference(lambda t: 6.0 * jet_at(t, 3)[3], 1, 1e-3, 5)
        assert_close(6.0 * tauj[3], d2, 1e-8, f"tau''' from tau'' {tag}")
        assert_close(24.0 * tauj[4], d3, 1e-8, f"tau'''' from tau''' {tag}")


# ----------------------------------------------------------------------------- wrappers


def test_flexible_arm_uses_its_rigid_part():
    flex = presets.paper_arm()
    assert isinstance(flex, FlexibleArm)
    ders = random_derivatives(flex.rigid.n, 3)
    for a, b in zip(jets.tau_derivatives(flex, *ders), jets.tau_derivatives(flex.rigid, *ders)):
        np.testing.assert_array_equal(a, b)
    qj, dqj, ddqj = jets.trajectory_jets(*ders)
    np.testing.assert_array_equal(jets.inverse_dynamics_jet(flex, qj, dqj, ddqj),
                                  jets.inverse_dynamics_jet(flex.rigid, qj, dqj, ddqj))


def test_tau_derivatives_is_the_scaled_jet():
    arm = presets.puma560_three_links()
    ders = random_derivatives(arm.n, 5)
    tauj = jets.inverse_dynamics_jet(arm, *jets.trajectory_jets(*ders))
    tau, dtau, ddtau = jets.tau_derivatives(arm, *ders)
    np.testing.assert_allclose(tau, tauj[0], rtol=1e-15, atol=0)
    np.testing.assert_allclose(dtau, tauj[1], rtol=1e-15, atol=0)
    np.testing.assert_allclose(ddtau, 2.0 * tauj[2], rtol=1e-15, atol=0)


def test_bad_shapes_are_input_errors():
    arm = presets.paper_rigid_arm()
    good = np.zeros((3, arm.n))
    with pytest.raises(InputError):
        jets.inverse_dynamics_jet(arm, np.zeros((3, arm.n + 1)), np.zeros((3, arm.n + 1)), np.zeros((3, arm.n + 1)))
    with pytest.raises(InputError):
        jets.inverse_dynamics_jet(arm, good, np.zeros((2, arm.n)), good)
    with pytest.raises(InputError):
        jets.inverse_dynamics_jet(arm, np.zeros(arm.n), np.zeros(arm.n), np.zeros(arm.n))
    with pytest.raises(InputError):
        jets.trajectory_jets(*[np.zeros(arm.n)] * 5, order=3)
    with pytest.raises(InputError):
        jets.jets_from_derivatives([np.zeros(arm.n)] * 4, order=2)
    with pytest.raises(InputError):
        jets.jets_from_derivatives([np.zeros(arm.n)] * 4 + [np.zeros(arm.n + 1)])
    with pytest.raises(InputError):
        jets.tau_derivatives(arm, *[np.zeros(arm.n + 1)] * 5)
    with pytest.raises(InputError):
        jets.tau_derivatives(arm, np.zeros(arm.n), np.zeros(arm.n), np.zeros(arm.n), np.zeros(arm.n),
                             np.zeros(arm.n + 1))

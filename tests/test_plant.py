"""The flexible-joint plant of :mod:`flexjoint.model.plant`: the Spong model of the paper, eq. (4)-(5),

    D(q) q'' + C(q, q') q' + G(q) = K (r theta - q) - phi
    J theta'' + B theta' + r K (r theta - q) = tau_m

(Spong, "Modeling and control of elastic joint robots", J. Dyn. Sys. Meas. Control 109, 1987),
checked through its energy balance, its stiff-joint (rigid) limit, the linearised stiffest mode
and the preloaded static equilibrium.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexjoint import dynamics, plant, presets
from flexjoint.model import kernels
from flexjoint.model.arm import Drive, FlexibleArm, Link, RigidArm

#: |lambda dt| limit of classical RK4 on the imaginary axis (2 sqrt 2).
RK4_LIMIT = 2.0 * math.sqrt(2.0)


def rk4(f, x0, dt, n_steps, every=1):
    """Classical fixed-step RK4 of x' = f(x); returns the states every ``every`` steps
    (the initial state first), shape (n_steps // every + 1, x0.size)."""
    x = np.array(x0, dtype=float)
    out = [x.copy()]
    for k in range(n_steps):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if (k + 1) % every == 0:
            out.append(x.copy())
    return np.array(out)


def random_configuration(n, seed):
    return np.random.default_rng(seed).uniform(-np.pi, np.pi, n)


# ----------------------------------------------------------------------------- energy


def test_energy_conserved_without_damping_or_input():
    """With B = 0, tau_m = 0 and phi = 0, eq. (4)-(5) is conservative: plant.energy (link and
    rotor kinetic + gravity + spring) stays constant to 1e-6 relative over 2 s of RK4 from a
    moving, deflected state (~2 J in the springs). With omega_max ~ 380 rad/s, dt = 1e-4 s
    gives omega_max dt ~ 0.04; the RK4 drift scales like dt^4 and measures 1.8e-8 relative
    here (1.4e-7 at dt = 1.5e-4, 5.8e-7 at dt = 2e-4)."""
    arm = presets.paper_arm().with_drive(B=0.0)
    d = arm.drive
    q0 = np.array([0.3, -0.2, 0.5])
    dq0 = np.array([0.5, -1.0, 0.8])
    deflection = np.array([0.01, -0.008, 0.012])  # r theta - q, rad
    x0 = np.concatenate((q0, dq0, (q0 + deflection) / d.r, dq0 / d.r + np.array([3.0, -2.0, 1.0])))
    dt, duration = 1e-4, 2.0
    tau_m = np.zeros(3)
    xs = rk4(lambda x: plant.flexible_dynamics(arm, x, tau_m, terms=kernels.mass_and_bias),
             x0, dt, round(duration / dt), every=100)

    # the step really is stable and resolved all along the trajectory
    assert max(plant.stiffest_mode(arm, x[:3]) for x in xs[::10]) * dt < 0.05

    e = np.array([plant.energy(arm, x) for x in xs])
    e0 = e[0]
    drift = np.abs(e - e0).max()
    assert drift <= 1e-6 * abs(e0), f"energy drift {drift:.3e} J on E0 = {e0:.3f} J"

    # the test is not trivial: energy flows between its forms by far more than the drift
    kinetic = np.array([dynamics.kinetic_energy(arm, x[:3], x[3:6]) for x in xs])
    spring = np.array([0.5 * np.sum(d.K * (d.r * x[6:9] - x[:3]) ** 2) for x in xs])
    assert kinetic.max() - kinetic.min() > 10.0
    assert spring.max() > 1.0
    assert np.abs(xs[-1, :3] - q0).max() > 0.5


@pytest.mark.parametrize("terms", [dynamics.mass_and_bias, kernels.mass_and_bias], ids=["numpy", "kernel"])
def test_power_balance_of_the_plant(terms):
    """dE/dt along eq. (4)-(5) equals theta'.tau_m - B theta'^2 - q'.phi (the motor does work,
    the rotor damping and the disturbance phi take it away). Central difference of E along
    the vector field, on random states of the damped paper arm."""
    arm = presets.paper_arm()
    d = arm.drive
    step = 1e-7
    for seed in range(10):
        rng = np.random.default_rng(seed)
        q = rng.uniform(-np.pi, np.pi, 3)
        dq = rng.normal(size=3)
        theta = (q + 0.01 * rng.normal(size=3)) / d.r
        dtheta = (dq + 0.1 * rng.normal(size=3)) / d.r
        x = np.concatenate((q, dq, theta, dtheta))
        tau_m = 5.0 * rng.normal(size=3)
        phi = 20.0 * rng.normal(size=3)
        f = plant.flexible_dynamics(arm, x, tau_m, tau_ext=phi, terms=terms)
        rate = (plant.energy(arm, x + step * f) - plant.energy(arm, x - step * f)) / (2 * step)
        power = dtheta @ tau_m - np.sum(d.B * dtheta**2) - dq @ phi
        assert rate == pytest.approx(power, rel=1e-5, abs=1e-5), f"seed {seed}"


def test_compiled_and_numpy_terms_give_the_same_plant():
    """flexible_dynamics with kernels.mass_and_bias equals the NumPy reference to 1e-12."""
    for arm in (presets.paper_arm(), presets.paper_arm("stiff")):
        for seed in range(5):
            rng = np.random.default_rng(seed)
            x = np.concatenate((rng.uniform(-np.pi, np.pi, 3), rng.normal(size=3),
                                rng.uniform(-np.pi, np.pi, 3) / arm.drive.r, rng.normal(size=3) / arm.drive.r))
            tau, phi = rng.normal(size=3), rng.normal(size=3)
            a = plant.flexible_dynamics(arm, x, tau, tau_ext=phi, terms=kernels.mass_and_bias)
            b = plant.flexible_dynamics(arm, x, tau, tau_ext=phi)
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())


def test_flexible_dynamics_terms_and_disturbance_sign():
    """Eq. (4)-(5) term by term: q'' = D^-1 (K (r theta - q) - C q' - G - phi) and
    theta'' = (tau_m - B theta' - r K (r theta - q)) / J."""
    arm = presets.paper_arm()
    d = arm.drive
    rng = np.random.default_rng(3)
    q, dq = rng.uniform(-1, 1, 3), rng.normal(size=3)
    theta, dtheta = (q + 0.01 * rng.normal(size=3)) / d.r, rng.normal(size=3) / d.r
    tau, phi = rng.normal(size=3), rng.normal(size=3)
    x = np.concatenate((q, dq, theta, dtheta))
    spring = d.K * (d.r * theta - q)
    mass, cor, grav = dynamics.rigid_terms(arm, q, dq)
    expected = np.concatenate((dq, np.linalg.solve(mass, spring - cor @ dq - grav - phi), dtheta,
                               (tau - d.B * dtheta - d.r * spring) / d.J))
    x_saved = x.copy()
    got = plant.flexible_dynamics(arm, x, tau, tau_ext=phi)
    np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-10 * np.abs(expected).max())
    np.testing.assert_array_equal(x, x_saved)  # the state is not changed in place
    # phi = None means no disturbance
    np.testing.assert_allclose(plant.flexible_dynamics(arm, x, tau, tau_ext=np.zeros(3)),
                               plant.flexible_dynamics(arm, x, tau), rtol=0, atol=0)


# ----------------------------------------------------------------------------- rigid limit


def test_stiff_joints_approach_the_rigid_limit():
    """As K -> infinity, eq. (4)-(5) tends to the rigid arm with reflected rotor inertia,
    (D + J / r^2) q'' + (C + B / r^2) q' + G = tau_m / r (Spong 1987, the singular-perturbation
    slow system). From a preloaded rest state under tau_m = 1.05 r G(q0), the link trajectory
    over 0.3 s approaches the rigid-limit one monotonically as K = 1e4 ... 1e7, with the
    deviation ~ 0.2 / K rad (measured 0.205, 0.201, 0.202, 0.199, each x 1/K).

    Both are fixed-step RK4 sampled on a common 1 ms grid; the flexible step keeps
    omega_max dt <= 0.3 (the RK4 bound is 2.83); halving it changes the deviation by < 1%.
    """
    base = presets.paper_arm()
    q0 = np.array([0.3, -0.2, 0.5])
    tau_m = 1.05 * base.drive.r * dynamics.gravity(base, q0)
    sample, n_samples = 1e-3, 300  # 0.3 s

    rigid = rk4(lambda x: plant.rigid_limit_dynamics(base, x, tau_m), np.concatenate((q0, np.zeros(3))),
                sample, n_samples)
    motion = np.abs(rigid[:, :3] - q0).max()
    assert motion > 0.02  # the arm really moves (0.029 rad on joint 2)

    stiffnesses = (1e4, 1e5, 1e6, 1e7)
    deviations = []
    for k in stiffnesses:
        arm = base.with_drive(K=k)
        omega = plant.stiffest_mode(arm, q0)
        sub = math.ceil(sample * omega / 0.3)
        dt = sample / sub
        assert omega * dt < RK4_LIMIT
        flex = rk4(lambda x: plant.flexible_dynamics(arm, x, tau_m, terms=kernels.mass_and_bias),
                   plant.rest_state(arm, q0, preload=True), dt, sub * n_samples, every=sub)
        deviations.append(np.abs(flex[:, :3] - rigid[:, :3]).max())

    deviations = np.array(deviations)
    assert np.all(np.diff(deviations) < 0), deviations
    assert deviations[-1] < 3e-8, deviations
    # roughly 1/K: each decade of stiffness buys about a decade of accuracy
    scaled = deviations * np.array(stiffnesses)
    assert np.all((scaled > 0.1) & (scaled < 0.4)), scaled
    ratios = deviations[:-1] / deviations[1:]
    assert np.all((ratios > 5) & (ratios < 20)), ratios


def test_rigid_limit_dynamics_by_hand():
    """rigid_limit_dynamics: q'' = (D + J/r^2)^-1 (tau_m / r - C q' - G - B q' / r^2); at rest
    under tau_m = r G it is in balance."""
    arm = presets.paper_arm()
    d = arm.drive
    rng = np.random.default_rng(8)
    for _ in range(5):
        q, dq, tau = rng.uniform(-np.pi, np.pi, 3), rng.normal(size=3), 5.0 * rng.normal(size=3)
        mass, cor, grav = dynamics.rigid_terms(arm, q, dq)
        ddq = np.linalg.solve(mass + np.diag(d.J / d.r**2), tau / d.r - cor @ dq - grav - d.B / d.r**2 * dq)
        np.testing.assert_allclose(plant.rigid_limit_dynamics(arm, np.concatenate((q, dq)), tau),
                                   np.concatenate((dq, ddq)), rtol=1e-10, atol=1e-10)
        rest = plant.rigid_limit_dynamics(arm, np.concatenate((q, np.zeros(3))), d.r * dynamics.gravity(arm, q))
        np.testing.assert_allclose(rest, 0.0, atol=1e-9)


# ----------------------------------------------------------------------------- stiffest mode


def _one_link_arm(r, J, K):
    """A single revolute joint about z0 (alpha = 0, so z1 = z0): the link inertia about the
    joint axis is D = Izz + m ((a + cx)^2 + cy^2)."""
    link = Link(d=0.1, a=0.5, alpha=0.0, mass=2.0, com=(-0.25, 0.05, 0.1), inertia=(0.01, 0.02, 0.03))
    rigid = RigidArm(links=(link,), gravity=(0.0, 0.0, -9.81), name="one-link")
    return FlexibleArm(rigid, Drive(r=r, J=J, B=0.0, K=K, n=1))


@pytest.mark.parametrize("r, J, K", [(0.05, 1e-3, 2e3), (0.04, 2e-4, 1.5e4), (1.0, 0.5, 10.0)])
def test_stiffest_mode_of_one_joint_two_mass_oscillator(r, J, K):
    """One joint is a two-mass oscillator, link D and motor J coupled by the spring
    K (r theta - q): its non-zero mode has omega^2 = K (r^2 / J + 1 / D)."""
    arm = _one_link_arm(r, J, K)
    d_link = 0.03 + 2.0 * ((0.5 - 0.25) ** 2 + 0.05**2)  # 0.16 kg m^2
    for q in (0.0, 1.0, -2.5):
        np.testing.assert_allclose(dynamics.mass_matrix(arm, np.array([q])), [[d_link]], rtol=1e-13)
        expected = math.sqrt(K * (r**2 / J + 1.0 / d_link))
        assert plant.stiffest_mode(arm, np.array([q])) == pytest.approx(expected, rel=1e-10)


def test_stiffest_mode_one_link_matches_simulated_oscillation():
    """The frequency of stiffest_mode is the one the plant actually oscillates at: a small
    spring deflection of the gravity-free one-link arm (B = 0) rings at omega, with period
    2 pi / omega (zero crossings of the deflection r theta - q, 4 periods)."""
    arm = _one_link_arm(0.05, 1e-3, 2e3)  # joint axis along gravity: no gravity torque
    np.testing.assert_allclose(dynamics.gravity(arm, np.array([0.7])), 0.0, atol=1e-15)
    omega = plant.stiffest_mode(arm, np.zeros(1))
    x0 = np.array([0.0, 0.0, 0.01 / 0.05, 0.0])  # deflection 0.01 rad, at rest
    dt = 0.05 / omega  # RK4 frequency error ~ (omega dt)^4 / 120 ~ 5e-8
    n_steps = round(4 * 2 * np.pi / omega / dt)
    xs = rk4(lambda x: plant.flexible_dynamics(arm, x, np.zeros(1)), x0, dt, n_steps)
    deflection = 0.05 * xs[:, 2] - xs[:, 0]
    crossings = np.flatnonzero(np.sign(deflection[1:]) != np.sign(deflection[:-1]))
    # linear interpolation of the crossing times
    t_cross = (crossings + deflection[crossings] / (deflection[crossings] - deflection[crossings + 1])) * dt
    half_periods = np.diff(t_cross)
    assert len(half_periods) >= 6
    np.testing.assert_allclose(half_periods, np.pi / omega, rtol=1e-4)


def test_stiffest_mode_paper_arm_bounds():
    """On the paper arm the stiffest mode is at least the locked-link rotor mode sqrt(K r^2 / J)
    (Rayleigh quotient on a motor coordinate) and about 380 rad/s on the default drive; it
    scales like sqrt(K)."""
    arm = presets.paper_arm()
    d = arm.drive
    for seed in range(5):
        q = random_configuration(3, seed)
        omega = plant.stiffest_mode(arm, q)
        assert omega >= math.sqrt(np.max(d.K * d.r**2 / d.J)) * (1 - 1e-12)
        assert 340.0 < omega < 420.0
        assert plant.stiffest_mode(arm.with_drive(K=4 * d.K), q) == pytest.approx(2 * omega, rel=1e-10)


# ----------------------------------------------------------------------------- rest state


@pytest.mark.parametrize("make", [lambda: presets.paper_arm(), lambda: presets.paper_arm("stiff"),
                                  lambda: FlexibleArm(presets.random_arm(4, 5),
                                                      Drive(r=[0.02, 0.05, 0.1, 0.03], J=[1e-4, 3e-4, 1e-3, 2e-4],
                                                            B=2e-3, K=[2e4, 5e3, 1e4, 8e3], n=4))],
                         ids=["paper-default", "paper-stiff", "random4"])
def test_preloaded_rest_state_is_static_equilibrium(make):
    """rest_state(preload=True) sets theta = (q + K^-1 G(q)) / r, so the springs carry gravity
    and, under tau_m = r G(q0), eq. (4)-(5) gives zero accelerations: q'' to 1e-9 rad/s^2, and
    the motor side to 1e-9 N m in torque units (J theta''). A relaxed rest state is not in
    balance under the same torque."""
    arm = make()
    d = arm.drive
    n = arm.n
    for seed in range(10):
        q0 = random_configuration(n, seed)
        x0 = plant.rest_state(arm, q0, preload=True)
        q, dq, theta, dtheta = plant.split_state(x0, n)
        np.testing.assert_array_equal(q, q0)
        np.testing.assert_array_equal(dq, 0.0)
        np.testing.assert_array_equal(dtheta, 0.0)
        grav = dynamics.gravity(arm, q0)
        np.testing.assert_allclose(d.K * (d.r * theta - q), grav, rtol=1e-9, atol=1e-9)
        tau_m = d.r * grav
        for terms in (dynamics.mass_and_bias, kernels.mass_and_bias):
            f = plant.flexible_dynamics(arm, x0, tau_m, terms=terms)
            np.testing.assert_array_equal(f[:n], 0.0)
            np.testing.assert_array_equal(f[2 * n:3 * n], 0.0)
            # link accelerations are zero to 1e-9 rad/s^2; the motor side is checked in torque
            # units, J theta'' (its acceleration has a round-off floor eps |q| K r / J ~ 1e-9
            # rad/s^2 from forming r theta - q, measured up to 2e-9 on the default drive)
            assert np.abs(f[n:2 * n]).max() <= 1e-9, f[n:2 * n]
            assert np.abs(dynamics.mass_matrix(arm, q0) @ f[n:2 * n]).max() <= 1e-9
            assert np.abs(d.J * f[3 * n:]).max() <= 1e-9, d.J * f[3 * n:]
            assert np.abs(f[3 * n:]).max() <= 1e-7, f[3 * n:]
        # without the preload the same torque does not hold the arm (where there is a load)
        if np.abs(grav).max() > 1.0:
            relaxed = plant.rest_state(arm, q0, preload=False)
            np.testing.assert_allclose(relaxed[2 * n:3 * n], q0 / d.r, rtol=1e-15)
            assert np.abs(plant.flexible_dynamics(arm, relaxed, tau_m)[n:2 * n]).max() > 1e-3


def test_split_state_layout():
    """x = [q, q', theta, theta'] (4n), also on time-first arrays."""
    x = np.arange(12.0)
    q, dq, theta, dtheta = plant.split_state(x, 3)
    np.testing.assert_array_equal(np.concatenate((q, dq, theta, dtheta)), x)
    np.testing.assert_array_equal(dtheta, [9.0, 10.0, 11.0])
    xs = np.vstack((x, x + 100))
    np.testing.assert_array_equal(plant.split_state(xs, 3)[2], [[6.0, 7.0, 8.0], [106.0, 107.0, 108.0]])

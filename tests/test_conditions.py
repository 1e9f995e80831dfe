"""Operating conditions: payload, model error, disturbance, noise, saturation, sampled control."""

import numpy as np
import pytest

from flexjoint import build
from flexjoint import dynamics, load_scenario, presets
from flexjoint import simulate
from flexjoint.model.conditions import Disturbance, MeasurementNoise, saturate
from flexjoint.util.errors import InputError
from flexjoint.model.kinematics import frames

ARM = presets.paper_rigid_arm()


def _payload_point(arm, q, cp):
    t = frames(arm, q)[-1]
    return t[:3, :3] @ cp + t[:3, 3]


def test_payload_adds_a_point_mass_exactly():
    cp, mp = np.array([0.05, -0.02, 0.1]), 2.0
    loaded = ARM.with_payload(mp, cp)
    assert loaded.links[-1].mass == pytest.approx(ARM.links[-1].mass + mp)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(-2, 2, 3)
        p = _payload_point(ARM, q, cp)
        # potential energy and gravity: the arm's plus the point mass's
        pe = dynamics.potential_energy(ARM, q) - mp * ARM.gravity @ p
        assert dynamics.potential_energy(loaded, q) == pytest.approx(pe, rel=1e-12)
        # inertia: D + m J_p^T J_p, with the point's Jacobian by central differences
        jac = np.column_stack([(_payload_point(ARM, q + h, cp) - _payload_point(ARM, q - h, cp)) / 2e-6
                               for h in np.eye(3) * 1e-6])
        np.testing.assert_allclose(dynamics.mass_matrix(loaded, q), dynamics.mass_matrix(ARM, q) + mp * jac.T @ jac,
                                   atol=1e-8)


def test_payload_with_its_own_inertia():
    ip = np.diag([0.01, 0.02, 0.03])
    a = ARM.with_payload(1.0, (0.0, 0.0, 0.0), ip)
    b = ARM.with_payload(1.0, (0.0, 0.0, 0.0))
    q = np.array([0.3, -0.2, 0.5])
    f = frames(ARM, q)
    t = f[-1]
    wjac = np.column_stack([f[i][:3, 2] for i in range(3)])  # joint axes z_0, z_1, z_2
    # the extra rotational inertia is Jw^T R I R^T Jw of the last link
    extra = wjac.T @ t[:3, :3] @ ip @ t[:3, :3].T @ wjac
    np.testing.assert_allclose(dynamics.mass_matrix(a, q) - dynamics.mass_matrix(b, q), extra, atol=1e-12)
    assert ARM.with_payload(0.0) is ARM
    with pytest.raises(InputError, match="payload.mass"):
        ARM.with_payload(-1.0)


def test_scenario_payload_and_model_error_go_where_they_belong():
    arm, ctrl, _ = build(load_scenario("paper-sim1", {"payload.mass": 2.0, "model_error.mass": 1.2,
                                                       "model_error.inertia": [1.0, 0.8, 1.1], "model_error.K": 0.5}))
    true = presets.paper_arm()
    assert arm.rigid.links[-1].mass == pytest.approx(true.rigid.links[-1].mass + 2.0)  # the plant carries it
    model = ctrl.parts[0].model  # fl + compensator
    np.testing.assert_allclose([ln.mass for ln in model.rigid.links], [1.2 * ln.mass for ln in true.rigid.links])
    np.testing.assert_allclose(model.rigid.links[1].inertia, 0.8 * true.rigid.links[1].inertia)
    np.testing.assert_allclose(model.drive.K, 0.5 * true.drive.K)
    np.testing.assert_allclose(arm.drive.K, true.drive.K)


def test_disturbance_kinds():
    a = np.array([1.0, -2.0, 3.0])
    np.testing.assert_array_equal(Disturbance("constant", a)(7.0), a)
    step = Disturbance("step", a, start=2.0)
    np.testing.assert_array_equal(step(1.999), 0.0)
    np.testing.assert_array_equal(step(2.0), a)
    sine = Disturbance("sine", a, frequency=2.0, phase=0.5)
    np.testing.assert_allclose(sine(0.3), a * np.sin(2 * np.pi * 2.0 * 0.3 + 0.5))
    with pytest.raises(InputError, match="disturbance.kind"):
        Disturbance("ramp", a)


def test_disturbance_enters_the_link_equation():
    quiet = simulate(load_scenario("paper-sim1", {"simulation.t_final": 0.5, "controller.kind": "fl"}))
    loud = simulate(load_scenario("paper-sim1", {"simulation.t_final": 0.5, "controller.kind": "fl",
                                                 "disturbance.kind": "constant", "disturbance.amplitude": 5.0}))
    assert loud.metrics["mise"] > 100 * quiet.metrics["mise"]


def test_noise_is_seeded_and_order_independent():
    std = np.arange(1, 13) * 1e-3
    a, b = MeasurementNoise(std, seed=3), MeasurementNoise(std, seed=3)
    forward = np.array([a.sample(k) for k in range(0, 9000, 7)])
    backward = np.array([b.sample(k) for k in reversed(range(0, 9000, 7))])[::-1]
    np.testing.assert_array_equal(forward, backward)
    other = MeasurementNoise(std, seed=4)
    assert not np.allclose(other.sample(5), a.sample(5))
    draws = np.array([a.sample(k) for k in range(8192)])
    np.testing.assert_allclose(draws.std(axis=0), std, rtol=0.05)
    with pytest.raises(InputError, match="noise.seed"):
        MeasurementNoise(std, seed=-1)


def test_noisy_runs_repeat_with_the_seed_and_change_without_it():
    def run(seed):
        return simulate(load_scenario("paper-sim1", {"simulation.t_final": 0.3, "noise.q": 1e-3, "noise.dtheta": 0.1,
                                                     "noise.seed": seed}))

    a, b, c = run(1), run(1), run(2)
    np.testing.assert_array_equal(a.x, b.x)
    assert not np.array_equal(a.x, c.x)
    assert a.meta["noise_seed"] == 1


def test_noise_needs_a_fixed_step_solver():
    sc = load_scenario("paper-sim1", {"simulation.t_final": 0.1, "simulation.solver": "DOP853", "noise.q": 1e-4})
    with pytest.raises(InputError, match="noise"):
        simulate(sc)


def test_saturation_limits_the_applied_torque():
    free = simulate(load_scenario("paper-sim1", {"simulation.t_final": 0.5}))
    assert max(free.metrics["max_abs_torque"]) > 6.5
    held = simulate(load_scenario("paper-sim1", {"simulation.t_final": 0.5, "actuator.tau_max": 6.5}))
    assert max(held.metrics["max_abs_torque"]) <= 6.5
    np.testing.assert_array_equal(saturate(np.array([-9.0, 1.0, 9.0]), np.array([2.0, 2.0, 2.0])), [-2.0, 1.0, 2.0])


def test_sampled_control_holds_the_torque():
    res = simulate(load_scenario("paper-sim1", {"simulation.t_final": 0.1, "simulation.control_rate": 200.0,
                                                "simulation.output_dt": 2.5e-4}))
    hold = round(5e-3 / 2.5e-4)
    blocks = res.tau[: (res.tau.shape[0] - 1) // hold * hold].reshape(-1, hold, 3)
    np.testing.assert_array_equal(blocks, np.repeat(blocks[:, :1], hold, axis=1))
    assert res.meta["control"] == "zoh@200Hz"


def test_softer_and_stiffer_joints_keep_the_dt_rule():
    assert simulate(load_scenario("paper-sim1", {"drive.K": 1e4, "simulation.t_final": 0.05})).status == "ok"
    with pytest.raises(InputError, match="simulation.dt"):
        simulate(load_scenario("paper-sim1", {"drive.K": 1e8, "simulation.t_final": 0.05}))

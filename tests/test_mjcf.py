"""The MJCF export of :mod:`flexjoint.model.mjcf`, loaded in MuJoCo and held to flexjoint's own model:

- MuJoCo's mass matrix (``mj_fullM``) is blockdiag(D(q), diag(J)) of :mod:`flexjoint.model.dynamics`;
- its bias force ``qfrc_bias`` is h = C(q, q') q' + G(q) on the links and 0 on the rotors; its
  passive force is the tendon spring K (r theta - q), -r K (r theta - q) plus the rotor damping
  -B theta'; its accelerations are those of :func:`flexjoint.model.plant.flexible_dynamics`;
- an open-loop run (0.2 s) in MuJoCo's RK4 agrees with flexjoint's plant integrated by the same
  RK4 to rounding, and with a tight DOP853 solution to the RK4 truncation error (checked to
  shrink at 4th order).

Arms: the paper arm (every link exported exactly), the planar two-link arm (every tensor replaced
by its dynamically equivalent realisable one), the Puma 560's first three links, whose link 3
tensor (Corke's moments) no rigid body has: exported through :func:`realisable_inertias`, and
also with Corke's moments written back into the compiled ``mjModel``, which then matches the
original preset; and a seeded random 4-link arm (DH offsets, general twists, full tensors).
"""

from __future__ import annotations

import mujoco  # in the [test] extra (mujoco>=3); no silent skip
import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from flexjoint import dynamics, plant, presets
from flexjoint.util.errors import InputError
from flexjoint.model.mjcf import INTEGRATORS, realisable_inertias, to_mjcf
from flexjoint.model.arm import Drive, FlexibleArm

DT = 2.5e-4  # paper-sim1's step
RTOL_M = 1e-10  # mass matrix and bias force, relative to the largest entry


def puma_arm() -> FlexibleArm:
    """The Puma preset on a per-joint drive (distinct values catch index mix-ups)."""
    return FlexibleArm(presets.puma560_three_links(),
                       Drive(n=3, r=[0.02, 0.05, 0.1], J=[1e-4, 3e-4, 2e-3], B=[1e-3, 2e-3, 0.0], K=[1e4, 2e4, 5e3]))


def random_arm() -> FlexibleArm:
    return FlexibleArm(presets.random_arm(4, 3), Drive(n=4, r=[0.05, 0.1, 0.02, 0.2], J=[1e-3, 2e-4, 5e-4, 1e-4],
                                                       B=[0.01, 0.0, 1e-3, 2e-3], K=[1e3, 5e3, 2e4, 800.0]))


def planar_arm() -> FlexibleArm:
    return FlexibleArm(presets.planar_two_link(), Drive(n=2, r=0.1, J=1e-3, B=0.01, K=1e3))


def load(arm: FlexibleArm, **kw) -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_string(to_mjcf(arm, timestep=kw.pop("timestep", DT), **kw))
    return model, mujoco.MjData(model)


def with_original_inertia(model: mujoco.MjModel, arm: FlexibleArm, link: int) -> None:
    """Write ``arm``'s (non-realisable) inertia of ``link`` (0-based) into the compiled model, in
    the principal frame MuJoCo chose for its realisable neighbour (same principal axes)."""
    ln = arm.rigid.links[link]
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"link{link + 1}")
    ca, sa = np.cos(ln.alpha), np.sin(ln.alpha)
    rot_x = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    frame = np.zeros(9)
    mujoco.mju_quat2Mat(frame, model.body_iquat[body])
    frame = frame.reshape(3, 3)
    principal = frame.T @ (rot_x @ ln.inertia @ rot_x.T) @ frame
    assert np.abs(principal - np.diag(np.diag(principal))).max() < 1e-15 * np.abs(principal).max()
    model.body_inertia[body] = np.diag(principal)


def linear(coefficients: np.ndarray, rows: int) -> np.ndarray:
    """The linear coefficient per row of a MuJoCo stiffness or damping array."""
    return np.reshape(coefficients, (rows, -1))[:, 0]


def full_mass_matrix(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """Dense mass matrix from ``mj_fullM`` (MuJoCo 4 takes ``data``, MuJoCo 3 ``data.qM``)."""
    full = np.zeros((model.nv, model.nv))
    try:
        mujoco.mj_fullM(model, data, full)
    except TypeError:
        mujoco.mj_fullM(model, full, data.qM)
    return full


def dof(model: mujoco.MjModel, joint: str) -> int:
    return int(model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)])


def set_state(model, data, arm, q, dq, theta, dtheta) -> None:
    """Set the MuJoCo state by joint name, so the test does not assume the dof order."""
    for i in range(arm.n):
        for name, pos, vel in ((f"q{i + 1}", q, dq), (f"theta{i + 1}", theta, dtheta)):
            k = dof(model, name)
            data.qpos[k], data.qvel[k] = pos[i], vel[i]


def split(model, data_vec, arm) -> tuple[np.ndarray, np.ndarray]:
    """(link part, rotor part) of a dof-indexed MuJoCo vector."""
    return (np.array([data_vec[dof(model, f"q{i + 1}")] for i in range(arm.n)]),
            np.array([data_vec[dof(model, f"theta{i + 1}")] for i in range(arm.n)]))


def random_states(n, seed, count=5):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield (rng.uniform(-np.pi, np.pi, n), 2.0 * rng.normal(size=n),
               rng.uniform(-30.0, 30.0, n), 50.0 * rng.normal(size=n))


# name -> (arm exported, arm flexjoint compares with, link whose original inertia is patched back)
CASES = {
    "paper": (presets.paper_arm, presets.paper_arm, None),
    "puma560-3links (realisable)": (lambda: realisable_inertias(puma_arm()), lambda: realisable_inertias(puma_arm()), None),
    "puma560-3links (Corke's link 3)": (lambda: realisable_inertias(puma_arm()), puma_arm, 2),
    "planar-two-link": (planar_arm, planar_arm, None),
    # DH offsets, general twists, off-axis COMs and full (non-diagonal) tensors
    "random4 (realisable)": (lambda: realisable_inertias(random_arm()), lambda: realisable_inertias(random_arm()), None),
}


@pytest.fixture(params=list(CASES), scope="module")
def case(request):
    exported, reference, patch = CASES[request.param]
    arm = reference()
    model, data = load(exported())
    if patch is not None:
        with_original_inertia(model, arm, patch)
    return arm, model, data


# ----------------------------------------------------------------------------- structure


def test_model_structure_and_dof_order():
    arm = presets.paper_arm()
    model, _ = load(arm)
    n = arm.n
    assert (model.nq, model.nv, model.nu, model.ntendon) == (2 * n, 2 * n, n, n)
    # link joints first, then the rotors: qpos = [q, theta]
    assert [dof(model, f"q{i + 1}") for i in range(n)] == list(range(n))
    assert [dof(model, f"theta{i + 1}") for i in range(n)] == list(range(n, 2 * n))
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert model.opt.timestep == DT
    np.testing.assert_array_equal(model.opt.gravity, arm.rigid.gravity)
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    # linear coefficients (newer MuJoCo stores polynomial stiffness/damping coefficients beside them)
    np.testing.assert_array_equal(linear(model.tendon_stiffness, n), arm.drive.K)
    np.testing.assert_array_equal(model.tendon_lengthspring, 0.0)
    np.testing.assert_array_equal(model.actuator_gear[:, 0], 1.0)
    np.testing.assert_array_equal(model.dof_armature[:n], 0.0)
    np.testing.assert_array_equal(linear(model.dof_damping, 2 * n), np.r_[np.zeros(n), arm.drive.B])
    np.testing.assert_array_equal(model.dof_armature[n:] + model.body_inertia[n + 1:, 2], arm.drive.J)
    # link masses as given, rotor bodies negligible
    for i, link in enumerate(arm.rigid.links):
        assert model.body_mass[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"link{i + 1}")] == link.mass
        assert model.body_mass[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"rotor{i + 1}")] <= 1e-6


@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_every_integrator_loads(integrator):
    model, _ = load(presets.paper_arm(), integrator=integrator)
    assert mujoco.mjtIntegrator(model.opt.integrator).name.lower() == f"mjint_{integrator}".lower()


@pytest.mark.parametrize("make_arm", [presets.paper_arm, lambda: realisable_inertias(random_arm())],
                         ids=["paper", "random4"])
def test_kinematics_end_effector_matches_dh(make_arm):
    """DH frame n's origin is Tz(d_n) Tx(a_n) in the last body: checks the body placements."""
    arm = make_arm()
    model, data = load(arm)
    rng = np.random.default_rng(4)
    last = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"link{arm.n}")
    link = arm.rigid.links[-1]
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, arm.n)
        data.qpos[:arm.n] = q
        mujoco.mj_kinematics(model, data)
        tip = data.xpos[last] + data.xmat[last].reshape(3, 3) @ np.array([link.a, 0.0, link.d])
        np.testing.assert_allclose(tip, dynamics.end_effector(arm.rigid, q), rtol=0, atol=1e-14)


# ----------------------------------------------------------------------------- (a) mass matrix


def test_mass_matrix_is_blockdiag_D_J(case):
    arm, model, data = case
    n = arm.n
    for q, dq, theta, dtheta in random_states(n, seed=1):
        set_state(model, data, arm, q, dq, theta, dtheta)
        mujoco.mj_forward(model, data)
        full = full_mass_matrix(model, data)
        mass = dynamics.mass_matrix(arm.rigid, q)
        order = [dof(model, f"q{i + 1}") for i in range(n)] + [dof(model, f"theta{i + 1}") for i in range(n)]
        full = full[np.ix_(order, order)]
        expected = scipy.linalg.block_diag(mass, np.diag(arm.drive.J))
        np.testing.assert_allclose(full, expected, rtol=0, atol=RTOL_M * np.abs(mass).max())
        # the rotor block on its own scale: J to rounding ((J - eps) + eps), no coupling at all
        np.testing.assert_allclose(np.diag(full[n:, n:]), arm.drive.J, rtol=1e-14)
        np.testing.assert_array_equal(full[:n, n:], 0.0)
        np.testing.assert_array_equal(full[n:, n:] - np.diag(np.diag(full[n:, n:])), 0.0)


# ----------------------------------------------------------------------------- (b) forces


def test_bias_force_is_coriolis_plus_gravity(case):
    arm, model, data = case
    for q, dq, theta, dtheta in random_states(arm.n, seed=2):
        set_state(model, data, arm, q, dq, theta, dtheta)
        mujoco.mj_forward(model, data)
        _, h = dynamics.mass_and_bias(arm.rigid, q, dq)
        link, rotor = split(model, data.qfrc_bias, arm)
        np.testing.assert_allclose(link, h, rtol=0, atol=RTOL_M * np.abs(h).max())
        np.testing.assert_allclose(rotor, 0.0, rtol=0, atol=1e-15)  # rotor COM on its fixed axis


def test_passive_force_is_tendon_spring_and_rotor_damping(case):
    arm, model, data = case
    d = arm.drive
    for q, dq, theta, dtheta in random_states(arm.n, seed=3):
        set_state(model, data, arm, q, dq, theta, dtheta)
        mujoco.mj_forward(model, data)
        np.testing.assert_allclose(data.ten_length, d.r * theta - q, rtol=1e-14, atol=1e-14)
        spring = d.K * (d.r * theta - q)
        scale = np.abs(spring).max()
        link, rotor = split(model, data.qfrc_passive, arm)
        np.testing.assert_allclose(link, spring, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(rotor, -d.r * spring - d.B * dtheta, rtol=0, atol=1e-12 * scale)
        link, rotor = split(model, data.qfrc_spring, arm)  # the spring alone (mujoco >= 3.1)
        np.testing.assert_allclose(link, spring, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(rotor, -d.r * spring, rtol=0, atol=1e-12 * scale)


def test_accelerations_are_the_plant_of_eq_4_5(case):
    """With motor torques in ctrl, MuJoCo's qacc is flexible_dynamics' (q'', theta'')."""
    arm, model, data = case
    n = arm.n
    rng = np.random.default_rng(5)
    for q, dq, theta, dtheta in random_states(n, seed=4):
        u = rng.normal(size=n)
        set_state(model, data, arm, q, dq, theta, dtheta)
        data.ctrl[:] = u
        mujoco.mj_forward(model, data)
        xdot = plant.flexible_dynamics(arm, np.concatenate((q, dq, theta, dtheta)), u)
        link, rotor = split(model, data.qacc, arm)
        np.testing.assert_allclose(link, xdot[n:2 * n], rtol=0, atol=1e-9 * np.abs(xdot[n:2 * n]).max())
        np.testing.assert_allclose(rotor, xdot[3 * n:], rtol=0, atol=1e-11 * np.abs(xdot[3 * n:]).max())


# ----------------------------------------------------------------------------- (c) open loop


T_OPEN = 0.2
Q0 = np.array([0.3, -0.4, 0.5])


def _open_loop_setup():
    arm = presets.paper_arm()
    x0 = plant.rest_state(arm, Q0, preload=True)  # springs carry gravity: at rest for u = r G
    hold = arm.drive.r * dynamics.gravity(arm.rigid, Q0)
    return arm, x0, hold


def mujoco_run(arm, x0, torque, dt):
    model, data = load(arm, timestep=dt)
    n = arm.n
    set_state(model, data, arm, x0[:n], x0[n:2 * n], x0[2 * n:3 * n], x0[3 * n:])
    for k in range(int(round(T_OPEN / dt))):
        data.ctrl[:] = torque(k * dt)  # held over the step (all four RK4 stages)
        mujoco.mj_step(model, data)
    (q, th), (dq, dth) = split(model, data.qpos, arm), split(model, data.qvel, arm)
    return np.concatenate((q, dq, th, dth))


def flexjoint_rk4(arm, x0, torque, dt):
    """Classical RK4 of flexible_dynamics with the torque held over each step, like MuJoCo."""
    x = x0.copy()
    for k in range(int(round(T_OPEN / dt))):
        u = torque(k * dt)
        k1 = plant.flexible_dynamics(arm, x, u)
        k2 = plant.flexible_dynamics(arm, x + 0.5 * dt * k1, u)
        k3 = plant.flexible_dynamics(arm, x + 0.5 * dt * k2, u)
        k4 = plant.flexible_dynamics(arm, x + dt * k3, u)
        x = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def test_open_loop_sine_matches_the_same_rk4_to_rounding():
    """Sinusoidal motor torque (zero-order hold at dt): MuJoCo's RK4 step and the classical RK4
    of eq. (4)-(5) are the same map, so the 800-step runs differ only by rounding. Tolerance
    1e-10 rad (links) and 1e-9 rad (rotors, 1/r = 25 times larger angles): rounding of ~1e-16
    per evaluation, amplified by the lightly damped spring modes over 800 steps, stays orders
    below (measured: 1e-16 rad and 1e-14 rad)."""
    arm, x0, hold = _open_loop_setup()
    n = arm.n

    def torque(t):
        return hold + 0.3 * np.array([1.0, -1.0, 0.5]) * np.sin(2 * np.pi * 5.0 * t)

    mj, fj = mujoco_run(arm, x0, torque, DT), flexjoint_rk4(arm, x0, torque, DT)
    assert np.abs(mj[:n] - Q0).max() > 0.01  # the arm does move
    np.testing.assert_allclose(mj[:n], fj[:n], rtol=0, atol=1e-10)
    np.testing.assert_allclose(mj[2 * n:3 * n], fj[2 * n:3 * n], rtol=0, atol=1e-9)
    np.testing.assert_allclose(mj[n:2 * n], fj[n:2 * n], rtol=0, atol=1e-8)
    np.testing.assert_allclose(mj[3 * n:], fj[3 * n:], rtol=0, atol=1e-6)


def test_open_loop_constant_torque_matches_the_exact_solution():
    """Constant motor torque (no hold error): MuJoCo's RK4 at dt = 2.5e-4 s against DOP853 at
    rtol = atol = 1e-12 (the exact solution, to 1e-11). The difference is RK4's truncation error:
    it shrinks at 4th order (x16 per halving; > x10 is asserted) and is 4e-10 rad on the links,
    7e-8 rad on the rotors at dt. Tolerances 1e-8 rad (links) and 2e-6 rad (rotors) are ~25x
    those, far below anything a controller comparison would resolve."""
    arm, x0, hold = _open_loop_setup()
    n = arm.n
    u = hold + np.array([0.2, -0.1, 0.1])
    sol = solve_ivp(lambda t, x: plant.flexible_dynamics(arm, x, u), (0.0, T_OPEN), x0, method="DOP853",
                    rtol=1e-12, atol=1e-12)
    exact = sol.y[:, -1]
    errors = []
    for dt in (DT, DT / 2):
        mj = mujoco_run(arm, x0, lambda t: u, dt)
        errors.append((np.abs(mj[:n] - exact[:n]).max(), np.abs(mj[2 * n:3 * n] - exact[2 * n:3 * n]).max()))
    assert np.abs(exact[:n] - Q0).max() > 0.01
    (eq, eth), (eq2, eth2) = errors
    assert eq <= 1e-8, eq
    assert eth <= 2e-6, eth
    assert eq / eq2 > 10 and eth / eth2 > 10, errors  # 4th-order convergence to the exact solution


# ----------------------------------------------------------------------------- input errors


def test_input_errors():
    arm = presets.paper_arm()
    for bad in (0.0, -1e-3, float("nan"), float("inf"), "x"):
        with pytest.raises(InputError, match="timestep"):
            to_mjcf(arm, timestep=bad)
    with pytest.raises(InputError, match="integrator.*RK4"):
        to_mjcf(arm, timestep=DT, integrator="rk4")
    with pytest.raises(InputError, match="FlexibleArm"):
        to_mjcf(arm.rigid, timestep=DT)
    with pytest.raises(InputError, match=r"link3\.inertia.*A \+ B >= C.*realisable_inertias"):
        to_mjcf(puma_arm(), timestep=DT)


def test_realisable_inertias_changes_only_what_mujoco_rejects():
    arm = puma_arm()
    fixed = realisable_inertias(arm)
    old, new = arm.rigid.links, fixed.rigid.links
    assert new[0] is old[0] and new[1] is old[1]  # link 1 spins about z0 only: exported as is
    e_old, e_new = np.linalg.eigvalsh(old[2].inertia), np.linalg.eigvalsh(new[2].inertia)
    assert e_new[0] + e_new[1] > e_new[2]
    np.testing.assert_allclose(e_new - e_old, (e_old[2] - e_old[0] - e_old[1]) / 3 * np.array([1, 1, -1]), rtol=1e-6)
    paper = presets.paper_arm()
    assert realisable_inertias(paper) is paper


def test_parallel_axis_links_are_replaced_with_a_note():
    xml = to_mjcf(planar_arm(), timestep=DT)
    assert xml.count("dynamically equivalent") == 2
    assert "dynamically equivalent" not in to_mjcf(presets.paper_arm(), timestep=DT)

"""Robots from URDF files (flexjoint.model.urdf, flexjoint.model.chain) against Pinocchio loaded from the same
file by its own parser (urdfdom, C++), and MuJoCo on the exported flexible model.

Real robots come from the example-robot-data package (in the [test] extra): the Franka Emika
Panda (7 joints, fingers locked), the xArm7 (7), the UR5 (6) and the Kinova Jaco j2s6s200 (6,
continuous joints). Each test names its robot.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from flexjoint import dynamics, plant
from flexjoint.util.errors import InputError
from flexjoint.model.kernels import mass_and_bias
from flexjoint.model.mjcf import to_mjcf
from flexjoint.model.arm import Drive, FlexibleArm, Joint, Link, RigidArm, modified_dh, transform
from flexjoint.model.urdf import load_urdf, resolve

ROBOTS = {  # name -> (file in example-robot-data, tip)
    "panda": ("panda_description/urdf/panda.urdf", "panda_hand"),
    "xarm7": ("xarm_description/urdf/xarm7.urdf", None),
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "tool0"),
    "kinova-j2s6s200": ("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector"),
}
RTOL = 1e-9


def _pinocchio(path: str, names: list[str]) -> pin.Model:
    """Pinocchio's model of the file, every joint not in ``names`` locked at its neutral value."""
    full = pin.buildModelFromUrdf(path)
    lock = [full.getJointId(full.names[i]) for i in range(1, full.njoints) if full.names[i] not in names]
    model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    assert [model.names[i] for i in range(1, model.njoints)] == names
    return model


def _pin_q(model: pin.Model, names: list[str], q: np.ndarray) -> np.ndarray:
    """Pinocchio's configuration vector (a continuous joint is (cos, sin))."""
    out = pin.neutral(model)
    for name, v in zip(names, q):
        j = model.joints[model.getJointId(name)]
        out[j.idx_q:j.idx_q + j.nq] = [np.cos(v), np.sin(v)] if j.nq == 2 else [v]
    return out


def _oracle_errors(arm: RigidArm, model: pin.Model, states: int = 20, seed: int = 1) -> dict[str, float]:
    names = [ln.name for ln in arm.links]
    data = model.createData()
    rng = np.random.default_rng(seed)
    worst: dict[str, float] = {}
    for _ in range(states):
        q, dq, ddq = rng.uniform(-np.pi, np.pi, arm.n), rng.uniform(-2, 2, arm.n), rng.uniform(-5, 5, arm.n)
        qp = _pin_q(model, names, q)
        m = pin.crba(model, data, qp)
        m = np.triu(m) + np.triu(m, 1).T
        g = pin.computeGeneralizedGravity(model, data, qp).copy()
        cq = pin.nonLinearEffects(model, data, qp, dq) - g
        tau = pin.rnea(model, data, qp, dq, ddq)
        d_kernel, h_kernel = mass_and_bias(arm, q, dq)
        pairs = {"M": (dynamics.mass_matrix(arm, q), m), "C dq": (dynamics.coriolis_matrix(arm, q, dq) @ dq, cq),
                 "g": (dynamics.gravity(arm, q), g), "RNEA": (dynamics.inverse_dynamics(arm, q, dq, ddq), tau),
                 "M (compiled)": (d_kernel, m), "h (compiled)": (h_kernel, cq + g)}
        for key, (ours, theirs) in pairs.items():
            worst[key] = max(worst.get(key, 0.0), float(np.abs(ours - theirs).max() / np.abs(theirs).max()))
    return worst


@pytest.mark.parametrize("robot", list(ROBOTS))
def test_real_robot_dynamics_match_pinocchio(robot):
    """M, C q', g and RNEA (NumPy and compiled) of the chain match Pinocchio on the same file to
    1e-9 relative over 20 seeded states (measured: 6e-14 at worst, C q' of the Panda)."""
    file, tip = ROBOTS[robot]
    arm = load_urdf(f"example-robot-data:{file}", tip=tip)
    model = _pinocchio(str(resolve(f"example-robot-data:{file}")), [ln.name for ln in arm.links])
    worst = _oracle_errors(arm, model)
    assert max(worst.values()) < RTOL, (robot, worst)


def test_panda_reads_limits_locks_fingers_and_merges_the_hand():
    arm = load_urdf("example-robot-data:panda_description/urdf/panda.urdf", tip="panda_hand")
    assert arm.n == 7 and [ln.name for ln in arm.links] == [f"panda_joint{i}" for i in range(1, 8)]
    np.testing.assert_array_equal(arm.limits.effort, [87, 87, 87, 87, 12, 12, 12])
    assert arm.limits.lower[3] == pytest.approx(-3.0718) and arm.limits.upper[3] == pytest.approx(-0.0698)
    assert "locked at 0: panda_finger_joint1, panda_finger_joint2" in arm.source
    assert "panda_hand" in arm.source and np.all(np.isnan(arm.reductions))
    assert arm.tip is not None  # panda_hand sits at a fixed transform from link 7


def test_xarm7_reads_transmission_reductions():
    """xArm7's <transmission> elements give mechanicalReduction 100 on every joint."""
    arm = load_urdf("example-robot-data:xarm_description/urdf/xarm7.urdf")
    np.testing.assert_array_equal(arm.reductions, np.full(7, 100.0))


def test_kinova_continuous_joints_have_no_position_limits():
    arm = load_urdf("example-robot-data:kinova_description/robots/kinova.urdf", tip="j2s6s200_end_effector")
    assert np.isinf(arm.limits.lower[0]) and np.isinf(arm.limits.upper[3])
    assert np.isfinite(arm.limits.lower[1])


SMALL = """<?xml version="1.0"?>
<robot name="small">
  <link name="world"/>
  <link name="base"><inertial><mass value="2.0"/><inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.01"/></inertial></link>
  <link name="l1">
    <inertial><origin xyz="0.1 0.02 -0.03" rpy="0.1 0.2 0.3"/><mass value="1.5"/>
      <inertia ixx="0.011" ixy="0.001" ixz="-0.002" iyy="0.012" iyz="0.0005" izz="0.013"/></inertial>
  </link>
  <link name="sensor">
    <inertial><origin xyz="0.05 0 0" rpy="0.4 -0.2 1.0"/><mass value="0.3"/>
      <inertia ixx="0.0004" ixy="0.0001" ixz="0" iyy="0.0005" iyz="0" izz="0.0003"/></inertial>
  </link>
  <link name="l2">
    <inertial><origin xyz="0 0.03 0.1" rpy="0 0.5 0"/><mass value="0.5"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.0015"/></inertial>
  </link>
  <link name="l3">
    <inertial><origin xyz="0.02 0 0.04"/><mass value="0.4"/>
      <inertia ixx="0.0008" ixy="0" ixz="0" iyy="0.0007" iyz="0" izz="0.0006"/></inertial>
  </link>
  <link name="tool"><inertial><origin xyz="0 0 0.02"/><mass value="0.2"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial></link>
  <joint name="mount" type="fixed"><parent link="world"/><child link="base"/><origin xyz="0.1 0 0.3" rpy="0.3 0 0"/></joint>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.2" rpy="0 0 0.5"/><axis xyz="0 0 1"/><limit lower="-2.5" upper="2.5" effort="40" velocity="3"/></joint>
  <joint name="fix_sensor" type="fixed"><parent link="l1"/><child link="sensor"/><origin xyz="0.1 0.05 0" rpy="0 1.2 0"/></joint>
  <joint name="j2" type="revolute"><parent link="sensor"/><child link="l2"/>
    <origin xyz="0.3 0 0" rpy="1.5707963 0 0"/><axis xyz="0 1 0"/><limit lower="-1" upper="1.2" effort="20" velocity="2"/></joint>
  <joint name="j3" type="continuous"><parent link="l2"/><child link="l3"/>
    <origin xyz="0 0.1 0.25" rpy="0.2 0.3 -0.4"/><axis xyz="0.3 -0.5 0.8"/></joint>
  <joint name="jtool" type="fixed"><parent link="l3"/><child link="tool"/><origin xyz="0 0 0.1" rpy="0 0 0.7"/></joint>
  <transmission name="t1" type="pr2_mechanism_model/SimpleTransmission">
    <joint name="j1"/><actuator name="m1"/><mechanicalReduction>50</mechanicalReduction></transmission>
  <transmission name="t2"><type>transmission_interface/SimpleTransmission</type>
    <joint name="j2"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="m2"><mechanicalReduction>120.5</mechanicalReduction></actuator></transmission>
</robot>
"""


def test_fixed_links_rotated_inertials_and_a_general_axis_match_pinocchio(tmp_path):
    """A fixed sensor between two joints (merged into link 1), inertial frames rotated by rpy, a
    joint axis off every coordinate axis, a mounted base (gravity seen in the tilted base frame)
    and a fixed tool: Pinocchio on the same file agrees to 1e-9 (measured: 1e-15)."""
    path = tmp_path / "small.urdf"
    path.write_text(SMALL)
    arm = load_urdf(path)
    assert [ln.name for ln in arm.links] == ["j1", "j2", "j3"]
    assert "sensor" in arm.source and "tool" in arm.source
    np.testing.assert_array_equal(arm.reductions[:2], [50.0, 120.5])
    assert np.isnan(arm.reductions[2])
    full = pin.buildModelFromUrdf(str(path))
    worst = _oracle_errors(arm, full)
    assert max(worst.values()) < RTOL, worst
    np.testing.assert_array_equal(arm.gravity, [0, 0, -9.81])  # the base defaults to the root, "world"
    # from the tilted mount (roll 0.3 in the world) the arm sees gravity tilted back; same dynamics
    mounted = load_urdf(path, base="base")
    np.testing.assert_allclose(mounted.gravity, transform(rpy=(0.3, 0, 0))[:3, :3].T @ [0, 0, -9.81], atol=1e-15)
    assert max(_oracle_errors(mounted, full).values()) < RTOL


def test_quarter_turns_in_a_file_are_exact():
    """rpy of pi/2 as written in a URDF (to double precision) is a quarter turn: exact zeros
    and ones, not cos(pi/2) = 6e-17, so the compiled dynamics fold them; other angles as before."""
    half = 1.5707963267948966
    for rpy in [(half, 0, 0), (0, -half, 0), (0, 0, 2 * half), (half, half, -half), (3 * half, 0, 4 * half)]:
        rot = transform(rpy=rpy)[:3, :3]
        assert set(np.unique(rot)) <= {-1.0, 0.0, 1.0}, rot
        np.testing.assert_allclose(rot, _rpy_by_cosines(rpy), atol=1e-15)
    tilted = transform(rpy=(half + 1e-9, 0.3, 0))[:3, :3]
    np.testing.assert_allclose(tilted, _rpy_by_cosines((half + 1e-9, 0.3, 0)), rtol=0, atol=3e-16)
    assert tilted[1, 1] != 0.0  # 1e-9 rad from a quarter turn is not one


def _rpy_by_cosines(rpy):
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def test_modified_dh_matches_the_same_arm_in_standard_dh():
    """Craig's modified DH and the standard DH of one 3-joint arm (the same frames renamed) give
    the same D, C q' and g."""
    # standard: a = (0.1, 0.4, 0.3), alpha = (pi/2, 0, -pi/2), d = (0.3, 0, 0.05)
    a, alpha, d = [0.1, 0.4, 0.3], [np.pi / 2, 0.0, -np.pi / 2], [0.3, 0.0, 0.05]
    masses, coms = [3.0, 2.0, 1.0], [(0.0, -0.1, 0.02), (-0.2, 0.0, 0.01), (-0.1, 0.02, 0.0)]
    inertias = [(0.05, 0.04, 0.03), (0.02, 0.06, 0.05), (0.01, 0.02, 0.015)]
    standard = RigidArm(tuple(Link(d=d[i], a=a[i], alpha=alpha[i], mass=masses[i], com=coms[i],
                                   inertia=inertias[i]) for i in range(3)))
    # modified: link i's frame is standard frame i+1 moved back along its x by a_i and about it by
    # alpha_i; COMs and inertias re-expressed in that frame
    links = []
    for i in range(3):
        ca, sa = np.cos(alpha[i]), np.sin(alpha[i])
        rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
        com = rx @ np.asarray(coms[i]) + [a[i], 0, 0]
        inertia = rx @ np.diag(inertias[i]) @ rx.T
        prev = (a[i - 1], alpha[i - 1]) if i else (0.0, 0.0)
        links.append(modified_dh(prev[0], prev[1], d[i], mass=masses[i], com=com, inertia=inertia, name=f"m{i}"))
    tip = np.eye(4)
    tip[:3, :3] = np.array([[1, 0, 0], [0, np.cos(alpha[2]), -np.sin(alpha[2])], [0, np.sin(alpha[2]), np.cos(alpha[2])]])
    tip[0, 3] = a[2]
    modified = RigidArm(tuple(links), tip=tip)
    rng = np.random.default_rng(4)
    for _ in range(5):
        q, dq = rng.uniform(-3, 3, 3), rng.uniform(-2, 2, 3)
        for f in (dynamics.mass_matrix, dynamics.gravity):
            np.testing.assert_allclose(f(modified, q), f(standard, q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(dynamics.coriolis_matrix(modified, q, dq) @ dq,
                                   dynamics.coriolis_matrix(standard, q, dq) @ dq, rtol=0, atol=1e-12)
        np.testing.assert_allclose(dynamics.end_effector(modified, q), dynamics.end_effector(standard, q), atol=1e-12)


def test_dh_presets_are_unchanged_bit_for_bit():
    """A DH arm's internal arrays are its DH factors exactly (no frame change on the way)."""
    from flexjoint import presets
    from flexjoint.model.arm import _dh_static

    arm = presets.paper_rigid_arm()
    assert arm._frame0 is None and arm._gravity0 is not None
    for ln, s, c, i in zip(arm.links, arm._static, arm._com, arm._inertia):
        assert np.array_equal(s, _dh_static(ln)) and np.array_equal(c, ln.com) and np.array_equal(i, ln.inertia)
    assert np.array_equal(arm._gravity0, arm.gravity)


def test_panda_mjcf_export_matches_flexjoint_open_loop():
    """The Panda (7 elastic joints) exported to MJCF: MuJoCo's mass matrix and bias are D, h of
    the URDF chain, and a 0.2 s open-loop run with MuJoCo's RK4 matches flexjoint's plant under
    the same RK4 to 1e-9 rad."""
    rigid = load_urdf("example-robot-data:panda_description/urdf/panda.urdf", tip="panda_hand")
    n = rigid.n
    arm = FlexibleArm(rigid, Drive(n=n, r=1 / 120, J=4.2e-5, B=1e-4, K=7000.0))
    dt = 2.5e-4
    model = mujoco.MjModel.from_xml_string(to_mjcf(arm, timestep=dt))
    data = mujoco.MjData(model)
    q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])
    x = plant.rest_state(arm, q0, preload=True)
    data.qpos[:] = np.concatenate((x[:n], x[2 * n:3 * n]))
    mujoco.mj_forward(model, data)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    d, h = dynamics.mass_and_bias(rigid, q0, np.zeros(n))
    np.testing.assert_allclose(full[:n, :n], d, rtol=0, atol=1e-12 * np.abs(d).max())
    np.testing.assert_allclose(data.qfrc_bias[:n], h, rtol=0, atol=1e-12 * np.abs(h).max())
    hold = arm.drive.r * dynamics.gravity(rigid, q0)
    steps = int(round(0.2 / dt))

    def torque(k):
        return hold + 0.02 * np.sin(2 * np.pi * 3.0 * k * dt) * np.array([1, -1, 1, -1, 0.5, -0.5, 0.3])

    for k in range(steps):
        u = torque(k)
        data.ctrl[:] = u
        mujoco.mj_step(model, data)
        k1 = plant.flexible_dynamics(arm, x, u)
        k2 = plant.flexible_dynamics(arm, x + 0.5 * dt * k1, u)
        k3 = plant.flexible_dynamics(arm, x + 0.5 * dt * k2, u)
        k4 = plant.flexible_dynamics(arm, x + dt * k3, u)
        x = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    assert np.abs(x[:n] - q0).max() > 1e-3  # it moves
    np.testing.assert_allclose(data.qpos[:n], x[:n], rtol=0, atol=1e-9)
    np.testing.assert_allclose(data.qpos[n:], x[2 * n:3 * n], rtol=0, atol=1e-7)


BAD = {
    "missing file": (None, "no such file"),
    "malformed XML": ("<robot name='x'><link name='a'></robot>", "is not well-formed XML"),
    "missing inertial": ("""<robot name="x"><link name="a"/><link name="b"/>
        <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
        <limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>""", "link 'b': has no <inertial>"),
    "zero mass": ("""<robot name="x"><link name="a"/><link name="b"><inertial><mass value="0"/>
        <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
        <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
        <limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>""", "link 'b': has zero mass"),
    "non-positive-definite inertia": ("""<robot name="x"><link name="a"/><link name="b"><inertial><mass value="1"/>
        <inertia ixx="0.1" ixy="0.5" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
        <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
        <limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>""", "link 'b' <inertia>: is not positive definite"),
    "unknown link": ("""<robot name="x"><link name="a"/>
        <joint name="j" type="revolute"><parent link="a"/><child link="nope"/><axis xyz="0 0 1"/>
        <limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>""", "joint 'j' <child>: names link 'nope'"),
    "prismatic on the chain": ("""<robot name="x"><link name="a"/><link name="b"><inertial><mass value="1"/>
        <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
        <joint name="j" type="prismatic"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
        <limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>""", "joint 'j': is prismatic"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_robot_files_name_the_file_and_element(tmp_path, case):
    text, message = BAD[case]
    path = tmp_path / "bad.urdf"
    if text is not None:
        path.write_text(text)
    with pytest.raises(InputError, match=message) as info:
        load_urdf(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_tip_not_in_tree_and_branching_tree_list_the_choices():
    with pytest.raises(InputError, match="arm.tip: .* has no link 'hand'; its links: panda_link0, panda_link1"):
        load_urdf("example-robot-data:panda_description/urdf/panda.urdf", tip="hand")
    with pytest.raises(InputError, match="arm.tip: .*branches below 'panda_link0'; name the chain's end link: one of "
                                         "panda_hand_tcp, panda_leftfinger, panda_rightfinger"):
        load_urdf("example-robot-data:panda_description/urdf/panda.urdf")


def test_joint_model_validates_its_fields():
    with pytest.raises(InputError, match="j.axis: must be 3 finite numbers, not all zero"):
        Joint(origin=np.eye(4), axis=(0, 0, 0), mass=1.0, com=(0, 0, 0), inertia=(1, 1, 1), name="j")
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(InputError, match="j.origin: must be a rigid transform"):
        Joint(origin=bad, axis=(0, 0, 1), mass=1.0, com=(0, 0, 0), inertia=(1, 1, 1), name="j")


# ----------------------------------------------------------------------------- scenarios


def test_robot_scenarios_build_and_run():
    """panda-elastic (7 joints) and ur5-elastic (6) build from their URDF files and run."""
    from flexjoint import simulate
    from flexjoint.scenario.schema import load_scenario

    for name, n in (("panda-elastic", 7), ("ur5-elastic", 6)):
        sc = load_scenario(name, {"simulation.t_final": 0.05})
        arm = sc._built[0]
        assert arm.n == n and np.all(np.isfinite(arm.rigid.limits.effort))
        result = simulate(sc)
        assert result.status == "ok" and result.meta["loop"] == "compiled", name


def _user_scenario(tmp_path, arm: str, drive: str = "r = 0.01\nJ = 4e-5\nB = 1e-4\nK = 7000.0", extra: str = "") -> str:
    (tmp_path / "robots").mkdir(exist_ok=True)
    (tmp_path / "robots" / "small.urdf").write_text(SMALL)
    path = tmp_path / "mine.toml"
    path.write_text(f"""name = "mine"
[arm]
{arm}
[drive]
{drive}
[reference]
kind = "quintic"
q0 = [0.0, 0.0, 0.0]
q1 = [0.3, 0.2, 0.5]
duration = 0.1
[controller]
kind = "fl"
kp = 200.0
kd = 5.0
[simulation]
dt = 2.5e-4
t_final = 0.1
{extra}
""")
    return str(path)


def test_scenario_urdf_path_is_relative_to_the_scenario_file(tmp_path, monkeypatch):
    from click.testing import CliRunner

    from flexjoint.cli.main import main

    path = _user_scenario(tmp_path, 'urdf = "robots/small.urdf"\nbase = "base"\ntip = "tool"')
    monkeypatch.chdir("/")
    res = CliRunner().invoke(main, ["run", path, "--no-figures", "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    saved = (tmp_path / "out" / "scenario.toml").read_text()
    assert str(tmp_path / "robots" / "small.urdf") in saved  # resolved, so the saved scenario runs anywhere


def test_gear_ratio_defaults_to_the_files_reductions(tmp_path):
    from flexjoint.scenario.schema import load_scenario

    path = _user_scenario(tmp_path, 'urdf = "robots/small.urdf"', drive="J = 4e-5\nB = 1e-4\nK = 7000.0")
    with pytest.raises(InputError, match=r"drive.r: .*small.urdf gives no <transmission> reduction for j3; set drive.r"):
        load_scenario(path)
    sc = load_scenario(path, {"drive.r": [0.02, 0.01, 0.05]})
    np.testing.assert_array_equal(sc._built[0].drive.r, [0.02, 0.01, 0.05])
    xarm = load_scenario("panda-elastic", {"arm.urdf": "example-robot-data:xarm_description/urdf/xarm7.urdf",
                                           "arm.tip": "link_eef", "drive.r": None,
                                           "reference.q0": 0.0, "reference.q1": 0.2})
    np.testing.assert_array_equal(xarm._built[0].drive.r, np.full(7, 0.01))  # 1 / 100 from <transmission>


@pytest.mark.parametrize("arm,overrides,message", [
    ('urdf = "robots/small.urdf"\npreset = "paper"', {}, "give arm.urdf or arm.preset/arm.links, not both"),
    ('preset = "paper"\ntip = "tool"', {}, "arm.base and arm.tip name links of a robot file"),
    ('urdf = "robots/small.urdf"', {"arm.links.1.mass": 2.0}, "arm.links.1.mass: this arm comes from a robot file"),
    ('urdf = "robots/small.urdf"', {"reference.q1": [3.0, 0.2, 0.5]},
     r"reference: joint 1 \(j1\) goes over \[0, 3\] rad, outside its limits \[-2.5, 2.5\] rad"),
    ('urdf = "robots/missing.urdf"', {}, "arm.urdf: .*missing.urdf: no such file"),
    ('urdf = "robots/small.urdf"\ntip = "hand"', {}, "arm.tip: .* has no link 'hand'"),
])
def test_robot_scenario_errors_are_one_line_exit_2(tmp_path, arm, overrides, message):
    from click.testing import CliRunner

    from flexjoint.cli.main import main

    path = _user_scenario(tmp_path, arm)
    args = ["run", path, "--no-figures", "--out", str(tmp_path / "out")]
    for key, value in overrides.items():
        args += ["--set", f"{key}={value}"]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 2, res.output
    assert re_search(message, res.output) and "Traceback" not in res.output
    assert len(res.output.strip().splitlines()) == 1, res.output


def re_search(pattern: str, text: str) -> bool:
    import re

    return re.search(pattern, text) is not None


def test_list_shows_the_robot_scenarios():
    from click.testing import CliRunner

    from flexjoint.cli.main import main

    res = CliRunner().invoke(main, ["list"])
    assert res.exit_code == 0 and "panda-elastic" in res.output and "ur5-elastic" in res.output


def test_robot_package_missing_is_an_install_hint(monkeypatch):
    """Without the optional example-robot-data package a robot scenario is exit 2 with the
    install command, not a traceback."""
    from importlib import metadata

    from flexjoint.scenario.schema import load_scenario

    real = metadata.distribution

    def missing(name):
        if name == "example-robot-data":
            raise metadata.PackageNotFoundError(name)
        return real(name)

    monkeypatch.setattr(metadata, "distribution", missing)
    with pytest.raises(InputError, match=r"arm.urdf: example-robot-data:.* needs the example-robot-data package: "
                                         r"pip install example-robot-data \(flexjoint's \[robots\] extra\)"):
        load_scenario("panda-elastic")

"""The arm in the browser (flexjoint view, result.view): what the page draws and where, against
Pinocchio's placement of the same robot files' visuals and the paper arm's DH table in closed
form; what the page records; the command and its errors. The page in a real browser:
test_view_browser.py."""

from __future__ import annotations

import html as html_lib
import sys

import numpy as np
import pytest

pytest.importorskip("viser", reason="the view extra (viser) is not installed: pip install 'flexjoint[view]'")

from click.testing import CliRunner  # noqa: E402
from view_helpers import poses_at, recording, rotation, smooth_move, write_run_folder  # noqa: E402

from flexjoint.cli.main import main  # noqa: E402
from flexjoint.util.errors import InputError  # noqa: E402
from flexjoint.model.presets import paper_rigid_arm  # noqa: E402
from flexjoint.model.urdf import load_urdf, resolve  # noqa: E402
from flexjoint.results.view import MAX_FACES, view  # noqa: E402
from flexjoint.scenario.run_folder import view_run  # noqa: E402
from flexjoint.results.visuals import BASE, link_frames, robot_figure, stick_figure  # noqa: E402

ROBOTS = {  # name -> (file in example-robot-data, tip), as in test_robots.py
    "panda": ("panda_description/urdf/panda.urdf", "panda_hand"),
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "tool0"),
    "kinova-j2s6s200": ("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector"),
}
PANDA_READY = np.array([0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398])


def _placed(fig, q):
    """World pose of every visual at q, by (link, mesh file)."""
    frames = link_frames(fig.rigid, q)[0]
    out: dict = {}
    for v in fig.visuals:
        pose = fig.world @ (v.pose if v.body == BASE else frames[v.body] @ v.pose)
        out.setdefault((v.label, str(v.file)), []).append(pose)
    return out


@pytest.mark.parametrize("robot", sorted(ROBOTS))
def test_robot_visuals_sit_where_pinocchio_puts_them(robot):
    """Every <visual> of the file, with its resolved mesh file, at the world pose Pinocchio's own
    URDF parser and geometry model give it, at random configurations (off-chain joints at zero)."""
    import pinocchio as pin

    file, tip = ROBOTS[robot]
    path = "example-robot-data:" + file
    rigid = load_urdf(path, tip=tip)
    fig = robot_figure(path, rigid)
    assert fig.kind == "meshes"
    urdf = str(resolve(path))
    model = pin.buildModelFromUrdf(urdf)
    geom = pin.buildGeomFromUrdf(model, urdf, pin.GeometryType.VISUAL,
                                 package_dirs=[str(resolve("example-robot-data:").parents[1])])
    data, gdata = model.createData(), pin.GeometryData(geom)
    rng = np.random.default_rng(7)
    for _ in range(3):
        q = rng.uniform(-np.pi, np.pi, rigid.n)
        qp = pin.neutral(model)
        for k, link in enumerate(rigid.links):
            j = model.joints[model.getJointId(link.name)]
            qp[j.idx_q:j.idx_q + j.nq] = [np.cos(q[k]), np.sin(q[k])] if j.nq == 2 else [q[k]]
        pin.forwardKinematics(model, data, qp)
        pin.updateGeometryPlacements(model, data, geom, gdata)
        ours = _placed(fig, q)
        for g, placement in zip(geom.geometryObjects, gdata.oMg):
            key = (model.frames[g.parentFrame].name, str(g.meshPath))
            assert key in ours, f"{key} not drawn; drawn: {sorted(ours)}"
            np.testing.assert_allclose(ours[key].pop(0), placement.homogeneous, rtol=0, atol=1e-9)
        assert not any(ours.values()), "visuals Pinocchio does not have"


def test_stick_figure_of_the_paper_arm_follows_its_dh_table():
    """Link cylinders run joint to joint and the end-effector sphere sits at the tip of the DH
    table written out by hand (d1 = 0.28, a2 = 0.76, a3 = 0.93 m, alpha1 = pi/2); the joint
    cylinders lie along the joint axes."""
    rigid = paper_rigid_arm()
    fig = stick_figure(rigid)
    q = np.array([0.4, -0.7, 1.1])
    c1, s1 = np.cos(q[0]), np.sin(q[0])
    reach_xy = 0.76 * np.cos(q[1]) + 0.93 * np.cos(q[1] + q[2])
    elbow = np.array([c1 * 0.76 * np.cos(q[1]), s1 * 0.76 * np.cos(q[1]), 0.28 + 0.76 * np.sin(q[1])])
    tip = np.array([c1 * reach_xy, s1 * reach_xy, 0.28 + 0.76 * np.sin(q[1]) + 0.93 * np.sin(q[1] + q[2])])
    frames = link_frames(rigid, q)[0]

    def world(v):
        return fig.world @ (v.pose if v.body == BASE else frames[v.body] @ v.pose)

    sphere = [v for v in fig.visuals if v.shape == "sphere"]
    assert len(sphere) == 1
    np.testing.assert_allclose(world(sphere[0])[:3, 3], tip, atol=1e-12)
    ends = set()
    for v in fig.visuals:
        if v.label.startswith("link"):
            pose = world(v)
            for sign in (-1, 1):
                ends.add(tuple(np.round(pose[:3, 3] + sign * 0.5 * v.size[1] * pose[:3, 2], 9)))
    for point in (np.zeros(3) + [0, 0, 0.28], elbow, tip):  # joint 2 sits at (0, 0, d1)
        assert tuple(np.round(point, 9)) in ends
    axes = {2: np.array([s1, -c1, 0.0]), 1: np.array([0.0, 0.0, 1.0])}  # z1 = (sin q1, -cos q1, 0)
    for v in fig.visuals:
        if v.label in ("joint 1", "joint 2"):
            z = world(v)[:3, 2]
            assert abs(abs(z @ axes[int(v.label[-1])]) - 1) < 1e-12


def test_the_page_records_the_run(tmp_path):
    """The page carries viser's player and the run: one pose per frame and link for the arm
    (q) and its ghost (q_ref), where flexjoint's kinematics put the links, over the run's
    duration; nothing is loaded from elsewhere."""
    t = np.linspace(0.0, 2.0, 41)  # one sample per recorded frame
    q_ref = smooth_move(np.zeros(3), [1.2, 0.6, -0.9], t)
    q = smooth_move(np.zeros(3), [1.2, 0.6, -0.9], t, lag=0.3)
    run = write_run_folder(tmp_path / "run", "paper-sim1", t, q, q_ref)
    path, page = view_run(run, fps=20)
    assert path == run / "arm.html" and path.read_text() == page.html
    assert page.frames == 41  # 2 s at 20 per second, both ends
    rec = recording(page.html)
    assert rec["durationSeconds"] == pytest.approx(2.0)
    rigid = paper_rigid_arm()
    for row in (0, 13, 40):
        poses = poses_at(rec, t[row] + 1e-6)
        for layer, angles in (("arm", q), ("ghost", q_ref)):
            expected = link_frames(rigid, angles[row])[0]
            for k in range(3):
                position, wxyz = poses[f"/{layer}/link{k + 1}"]
                np.testing.assert_allclose(position, expected[k, :3, 3], atol=1e-9)
                np.testing.assert_allclose(rotation(wxyz), expected[k, :3, :3], atol=1e-9)
    assert "<script src=" not in page.html and 'rel="stylesheet" href=' not in page.html
    assert "<title>paper-sim1 · flexjoint</title>" in page.html and "green ghost" in page.html


def test_panda_page_draws_its_meshes_within_the_budget(tmp_path):
    """The Panda's meshes, thinned together to the triangle budget, drawn once for the arm and
    once for the ghost from the same buffers (the page carries each mesh once)."""
    rigid = load_urdf("example-robot-data:panda_description/urdf/panda.urdf", tip="panda_hand")
    t = np.linspace(0.0, 1.0, 11)
    q = smooth_move(PANDA_READY, PANDA_READY + 0.5, t)
    page = view(t, q, q, rigid, robot_file="example-robot-data:panda_description/urdf/panda.urdf", fps=10)
    assert 0.8 * MAX_FACES < page.faces <= 1.02 * MAX_FACES
    rec = recording(page.html)
    meshes = [m for _, m in rec["messages"] if m["type"] == "MeshMessage"]
    ghost = [m for m in meshes if m["name"].startswith("/ghost/")]
    assert len(ghost) and len(meshes) == 2 * len(ghost) + sum(m["name"].startswith("/arm/base/") for m in meshes)
    index = {m["name"]: (m["props"]["vertices"]["__binary_index"], m["props"]["faces"]["__binary_index"])
             for m in meshes}
    for m in ghost:
        assert index[m["name"]] == index[m["name"].replace("/ghost/", "/arm/", 1)]
    assert len(rec["binaryBufferLengths"]) <= 2 * (len(meshes) - len(ghost))  # vertices + faces, once
    assert len(page.html) < 2.5e6
    full = view(t[:2], q[:2], q[:2], rigid, robot_file="example-robot-data:panda_description/urdf/panda.urdf",
                max_faces=0)
    assert full.faces > 2 * MAX_FACES  # every triangle of the files


def _urdf(tmp_path, visual: str) -> str:
    text = f"""<robot name="r">
  <material name="red"><color rgba="1 0 0 1"/></material>
  <link name="base"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="arm"><inertial><mass value="1"/><origin xyz="0.2 0 0"/>
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>{visual}</link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="arm"/><origin xyz="0 0 0.1"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
</robot>"""
    path = tmp_path / "r.urdf"
    path.write_text(text)
    return str(path)


def test_robot_files_primitives_meshes_and_missing_meshes(tmp_path):
    """Boxes, cylinders and spheres with their materials, a mesh beside the file, a file with no
    visual (a stick figure, said so), and a mesh that is not there (an error naming it and the
    way out)."""
    import trimesh

    trimesh.creation.box((0.1, 0.1, 0.1)).export(tmp_path / "part.stl")
    path = _urdf(tmp_path, """
      <visual><origin xyz="0.2 0 0"/><geometry><box size="0.4 0.05 0.05"/></geometry><material name="red"/></visual>
      <visual><geometry><cylinder radius="0.03" length="0.1"/></geometry>
        <material name="blue"><color rgba="0 0 1 0.5"/></material></visual>
      <visual><origin xyz="0.4 0 0"/><geometry><sphere radius="0.04"/></geometry></visual>
      <visual><geometry><mesh filename="part.stl" scale="2 2 2"/></geometry></visual>""")
    rigid = load_urdf(path)
    fig = robot_figure(path, rigid)
    shapes = {v.shape: v for v in fig.visuals}
    assert set(shapes) == {"box", "cylinder", "sphere", "mesh"}
    assert shapes["box"].colour == (1.0, 0.0, 0.0, 1.0) and shapes["cylinder"].colour == (0.0, 0.0, 1.0, 0.5)
    assert shapes["mesh"].file == tmp_path / "part.stl" and shapes["mesh"].size == (2.0, 2.0, 2.0)
    pose = link_frames(rigid, [0.5])[0, 0] @ shapes["sphere"].pose
    np.testing.assert_allclose(pose[:3, 3], [0.4 * np.cos(0.5), 0.4 * np.sin(0.5), 0.1], atol=1e-12)
    page = view(np.array([0.0, 1.0]), np.array([[0.0], [1.0]]), np.zeros((2, 1)), rigid, robot_file=path)
    assert page.faces == 12  # the box mesh of part.stl

    bare = _urdf(tmp_path, "")
    fig = robot_figure(bare, load_urdf(bare))
    assert fig.kind == "sticks" and "has no <visual>" in fig.note
    missing = _urdf(tmp_path, '<visual><geometry><mesh filename="package://nowhere/meshes/x.dae"/></geometry></visual>')
    with pytest.raises(InputError, match=r"link 'arm' <visual> <mesh>: package://nowhere/meshes/x.dae: no such "
                                         r"file .*flexjoint view --sticks"):
        robot_figure(missing, load_urdf(missing))


def test_view_command(tmp_path):
    """flexjoint view on the folder flexjoint run wrote; its one-line errors (exit 2)."""
    run = tmp_path / "run"
    res = CliRunner().invoke(main, ["run", "paper-sim1", "--set", "simulation.t_final=0.2", "--no-figures",
                                    "--out", str(run)])
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(main, ["view", str(run), "--fps", "50"])
    assert res.exit_code == 0, res.output
    assert f"view: {run / 'arm.html'}" in res.output and " frames); open it in a browser" in res.output
    assert recording((run / "arm.html").read_text())["durationSeconds"] == pytest.approx(0.2)
    res = CliRunner().invoke(main, ["view", str(run), "--out", str(tmp_path / "arm.png")])
    assert res.exit_code == 2 and "arm.png: give an .html file" in res.output
    res = CliRunner().invoke(main, ["view", str(tmp_path)])
    assert res.exit_code == 2 and "has no scenario.toml" in res.output


def test_a_missing_view_extra_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "viser", None)  # import viser raises ImportError
    res = CliRunner().invoke(main, ["view", str(tmp_path)])
    assert res.exit_code == 2
    assert res.output.strip() == "flexjoint: error: view: the browser view needs viser: pip install 'flexjoint[view]'"


def test_result_view_shows_inline_in_jupyter(tmp_path):
    """result.view() is shown by IPython's display machinery as the page in an iframe, and
    writes it when given a path; a robot run's result knows its robot file."""
    from IPython.core.interactiveshell import InteractiveShell

    from flexjoint import load_scenario
    from flexjoint import simulate

    result = simulate(load_scenario("paper-sim1", {"simulation.t_final": 0.2}))
    page = result.view(tmp_path / "r.html", fps=20)
    assert (tmp_path / "r.html").read_text() == page.html
    assert page.frames == int(np.floor((result.t[-1] - result.t[0]) * 20)) + 1
    shown = InteractiveShell.instance().display_formatter.format(page)[0]["text/html"]
    assert shown.startswith('<iframe srcdoc="')
    assert html_lib.unescape(shown.split('srcdoc="', 1)[1].split('" width=', 1)[0]) == page.html
    with pytest.raises(InputError, match="give an .html file"):
        result.view(tmp_path / "r.gif")


def test_a_run_that_turns_non_finite_is_shown_up_to_there():
    t = np.linspace(0.0, 1.0, 11)
    q = smooth_move(np.zeros(3), [1.0, 0.5, 0.2], t)
    q[6:] = np.nan
    page = view(t, q, q, paper_rigid_arm(), fps=10)
    assert page.frames == 6 and "the run turns non-finite at t = 0.6 s: shown up to there" in page.html
    assert recording(page.html)["durationSeconds"] == pytest.approx(0.5)
    with pytest.raises(InputError, match="view: the run has no finite sample"):
        view(t, np.full_like(q, np.nan), q, paper_rigid_arm())
    with pytest.raises(InputError, match=r"--fps: must be a whole number"):
        view(t, q, q, paper_rigid_arm(), fps=0)


def test_collada_without_pycollada_says_what_to_install(monkeypatch):
    import trimesh.exchange.dae  # noqa: F401  (imported first: it keeps the import failure for the whole process)

    from flexjoint.results import meshes

    monkeypatch.setitem(sys.modules, "collada", None)
    meshes._read.cache_clear()
    link = resolve("example-robot-data:panda_description/meshes/visual/link1.dae")
    with pytest.raises(InputError, match=r"link1.dae: COLLADA meshes need pycollada: pip install 'flexjoint\[view\]'"):
        meshes.read_mesh(link)
    meshes._read.cache_clear()

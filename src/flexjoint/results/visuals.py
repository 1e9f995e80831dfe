"""What the browser view (:mod:`flexjoint.results.view`) draws of an arm, and where.

Each :class:`Visual` is fixed in the frame of one link (or of the base). At every sample the
link frames come from flexjoint's own kinematics (:func:`flexjoint.model.kinematics.frames`), so the
picture is the arm that was simulated: a robot file's ``<visual>`` elements (meshes, boxes,
cylinders, spheres) placed on the chain links they ride with, or for a DH arm (and a robot file
without visuals) a stick figure of link cylinders and joint axes.

Link k's frame is the frame of the robot file's link that joint k moves (for a DH link, frame
k+1); :func:`link_frames` gets it from the joint frames of :class:`~flexjoint.model.arm.RigidArm`,
which differ from it by the next joint's constant placement.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote

import numpy as np

from ..util.errors import InputError
from ..model.kinematics import frames
from ..model.arm import RigidArm

#: The body of a visual fixed to the base (the others are link indices, 0-based).
BASE = -1

#: Stick figure: link radius as a fraction of the arm's reach, and colours (RGBA, 0..1).
STICK_RADIUS = 0.02
LINK_COLOUR = (0.30, 0.51, 0.71, 1.0)
JOINT_COLOUR = (0.94, 0.59, 0.16, 1.0)
AXIS_COLOUR = (0.15, 0.15, 0.15, 1.0)
BASE_COLOUR = (0.45, 0.45, 0.45, 1.0)


@dataclass(frozen=True)
class Visual:
    """One shape fixed in a body's frame.

    Attributes
    ----------
    body : int
        :data:`BASE`, or the link (0-based) whose frame carries it.
    pose : ndarray (4, 4)
        The shape's frame in the body's frame.
    shape : str
        ``"mesh"``, ``"box"``, ``"cylinder"`` (along its z axis, centred) or ``"sphere"``.
    size : tuple of float
        Mesh: scale (x, y, z); box: edge lengths, m; cylinder: (radius, length), m; sphere:
        (radius,), m.
    file : Path, optional
        The mesh file.
    colour : tuple of float, optional
        RGBA in 0..1; None for a mesh: the colours of its own materials.
    label : str
        The robot file's link, or ``"link k"`` / ``"joint k"`` of the stick figure.
    """

    body: int
    pose: np.ndarray
    shape: str
    size: tuple
    file: Path | None = None
    colour: tuple | None = None
    label: str = ""


@dataclass(frozen=True)
class Drawing:
    """An arm as the view draws it: its visuals and where its base stands."""

    rigid: RigidArm
    visuals: tuple[Visual, ...]
    #: the base frame in the world (the robot file's root frame); identity for a DH arm
    world: np.ndarray
    #: ``"meshes"`` (the robot file's visuals) or ``"sticks"``
    kind: str
    #: what the page should say about how the arm is drawn (e.g. why a robot's meshes are not)
    note: str = ""


def _inverse(t: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = t[:3, :3].T
    out[:3, 3] = -t[:3, :3].T @ t[:3, 3]
    return out


def _link_offsets(rigid: RigidArm) -> np.ndarray:
    """(n, 4, 4): link k's frame in joint frame k+1, the inverse of the next joint's placement
    (or of ``tip``)."""
    nxt = [ln.placement for ln in rigid.links[1:]] + [rigid.tip]
    return np.array([np.eye(4) if p is None else _inverse(p) for p in nxt])


def link_frames(rigid: RigidArm, q: np.ndarray) -> np.ndarray:
    """Link frames in the base frame for each row of ``q`` (N, n): shape (N, n, 4, 4), from
    :func:`flexjoint.model.kinematics.frames`."""
    offsets = _link_offsets(rigid)
    return np.array([frames(rigid, row)[1:] @ offsets for row in np.atleast_2d(np.asarray(q, dtype=float))])


def _along(start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """The frame at the midpoint of a segment whose z axis points along it."""
    z = (end - start) / np.linalg.norm(end - start)
    helper = np.eye(3)[int(np.argmin(np.abs(z)))]
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    t = np.eye(4)
    t[:3, :3] = np.column_stack((x, np.cross(z, x), z))
    t[:3, 3] = 0.5 * (start + end)
    return t


def reach(rigid: RigidArm) -> float:
    """Length of the arm's kinematic chain at q = 0 (sum of the joint-to-joint distances), m."""
    o = frames(rigid, np.zeros(rigid.n))[:, :3, 3]
    return float(np.linalg.norm(np.diff(o, axis=0), axis=1).sum())


def stick_figure(rigid: RigidArm, note: str = "") -> Drawing:
    """The arm as link cylinders (each link from its joint along the joint axis, then across to
    the next joint: d, then a, for a DH link), joint cylinders with their axes, a base and an
    end-effector sphere, sized by the arm's reach."""
    n = rigid.n
    zero = frames(rigid, np.zeros(n))
    to_link = [_inverse(f) for f in link_frames(rigid, np.zeros(n))[0]]
    size = max(reach(rigid), 1e-3)
    r = STICK_RADIUS * size
    visuals = []
    for k in range(n):
        o, z, nxt = zero[k, :3, 3], zero[k, :3, 2], zero[k + 1, :3, 3]
        elbow = o + z * float(z @ (nxt - o))
        for a, b in ((o, elbow), (elbow, nxt)):
            if np.linalg.norm(b - a) > 1e-9:
                visuals.append(Visual(k, to_link[k] @ _along(a, b), "cylinder", (r, float(np.linalg.norm(b - a))),
                                      colour=LINK_COLOUR, label=f"link {k + 1}"))
        joint = to_link[k] @ zero[k]  # joint k's frame: its z axis is the joint axis
        visuals.append(Visual(k, joint, "cylinder", (1.7 * r, 4.0 * r), colour=JOINT_COLOUR, label=f"joint {k + 1}"))
        visuals.append(Visual(k, joint, "cylinder", (0.3 * r, 9.0 * r), colour=AXIS_COLOUR,
                              label=f"joint {k + 1} axis"))
    base = zero[0].copy()
    base[:3, 3] -= base[:3, 2] * 2.5 * r
    visuals.append(Visual(BASE, base, "cylinder", (3.0 * r, 1.5 * r), colour=BASE_COLOUR, label="base"))
    tip = to_link[n - 1].copy()
    tip[:3, 3] = (to_link[n - 1] @ np.append(zero[n, :3, 3], 1.0))[:3]
    visuals.append(Visual(n - 1, tip, "sphere", (1.4 * r,), colour=JOINT_COLOUR, label="end effector"))
    world = np.eye(4) if rigid.base is None else rigid.base
    return Drawing(rigid, tuple(visuals), world, "sticks", note)


def mesh_file(uri: str, urdf: Path, where: str) -> Path:
    """The file a URDF ``<mesh filename>`` names: ``package://PKG/path`` (PKG a folder above the
    URDF file, in ``ROS_PACKAGE_PATH``, under ``share/`` of ``AMENT_PREFIX_PATH`` /
    ``CMAKE_PREFIX_PATH``, or beside example-robot-data's robots), ``file://``, or a path
    relative to the URDF file's folder."""
    looked: list[Path] = []
    if uri.startswith("package://"):
        package, _, rest = uri[len("package://"):].partition("/")
        looked += [folder / rest for folder in urdf.resolve().parents if folder.name == package]
        for root in filter(None, os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep)):
            looked += [Path(root) / package / rest] + ([Path(root) / rest] if Path(root).name == package else [])
        for var in ("AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH"):
            looked += [Path(p) / "share" / package / rest for p in filter(None, os.environ.get(var, "").split(os.pathsep))]
        from ..model.urdf import PACKAGE_PREFIX, resolve

        try:
            looked.append(resolve(PACKAGE_PREFIX).parents[1] / package / rest)
        except InputError:  # example-robot-data is not installed
            pass
    elif uri.startswith("file://"):
        looked.append(Path(unquote(uri[len("file://"):])))
    else:
        path = Path(uri).expanduser()
        looked.append(path if path.is_absolute() else urdf.parent / path)
    for path in looked:
        if path.is_file():
            return path
    raise InputError(where, f"{uri}: no such file (looked in {', '.join(map(str, looked)) or 'no package folder'}); "
                            "install the robot's package, or draw the stick figure (flexjoint view --sticks)")


def _carrier(link: str, by_child: dict, chain: dict[str, int]) -> tuple[int, np.ndarray]:
    """The chain link a robot-file link rides with (or :data:`BASE`) and its pose in that link's
    frame (in the root frame for the base), every joint off the chain at zero."""
    from ..model.urdf import _pose

    pose = np.eye(4)
    while link in by_child:
        joint = by_child[link]
        if joint.name in chain:
            return chain[joint.name], pose
        pose = _pose(joint.origin) @ pose
        link = joint.parent
    return BASE, pose


def robot_figure(urdf: str | Path, rigid: RigidArm) -> Drawing:
    """The ``<visual>`` elements of a URDF robot on the chain links of ``rigid`` (built from
    that file), a stick figure if the file has none.

    Parameters
    ----------
    urdf : str or Path
        The file (or ``example-robot-data:<path>``) ``rigid`` was loaded from.
    rigid : RigidArm
        Its joints are the file's joints of the same names.

    Raises
    ------
    InputError
        A joint of ``rigid`` the file does not have, a mesh file that cannot be found.
    """
    from ..model.urdf import _pose, parse, resolve

    file = resolve(urdf)
    robot = parse(file)
    by_child = {j.child: j for j in robot.joints}
    chain = {ln.name: k for k, ln in enumerate(rigid.links)}
    missing = set(chain) - {j.name for j in robot.joints}
    if missing:
        raise InputError("arm.urdf", f"{urdf} has no joint {sorted(missing)[0]!r} of the simulated arm; "
                                     "view the run with the robot file it was simulated with")
    named = {m.name: tuple(m.color.rgba) for m in robot.materials if m.color is not None}
    to_base = np.eye(4) if rigid.base is None else _inverse(rigid.base)
    visuals = []
    for link in robot.links:
        body, pose = _carrier(link.name, by_child, chain)
        if body == BASE:
            pose = to_base @ pose
        for v in link.visuals or ():
            g, where = v.geometry, f"{urdf}: link {link.name!r} <visual>"
            material = v.material
            colour = None
            if material is not None:
                colour = tuple(material.color.rgba) if material.color is not None else named.get(material.name)
            placed = pose @ _pose(v.origin)
            kind = type(g).__name__.lower()
            if kind == "mesh":
                scale = tuple(float(s) for s in (g.scale if g.scale is not None else (1.0, 1.0, 1.0)))
                visuals.append(Visual(body, placed, "mesh", scale, mesh_file(g.filename, file, where + " <mesh>"),
                                      colour, link.name))
            elif kind == "box":
                visuals.append(Visual(body, placed, "box", tuple(map(float, g.size)), colour=colour, label=link.name))
            elif kind == "cylinder":
                visuals.append(Visual(body, placed, "cylinder", (float(g.radius), float(g.length)), colour=colour,
                                      label=link.name))
            elif kind == "sphere":
                visuals.append(Visual(body, placed, "sphere", (float(g.radius),), colour=colour, label=link.name))
            else:
                raise InputError(where, f"has a {kind} geometry; a visual is a mesh, box, cylinder or sphere")
    if not visuals:
        return stick_figure(rigid, note=f"{Path(str(urdf)).name} has no <visual>: drawn as a stick figure")
    world = np.eye(4) if rigid.base is None else rigid.base
    return Drawing(rigid, tuple(visuals), world, "meshes")

"""Rigid arms from URDF files, read by ROS's own Python parser (``urdf_parser_py``, from the
``urdfdom-py`` package).

The parser was chosen by measurement against yourdfpy, urchin, urdf-parser-py and MuJoCo's
compiler (README, "Robot files"): it is the one that returned every joint, inertial and
transmission (old and new form) of the test robots exactly, at 3 packages and 16 MB. flexjoint
adds what it leaves out: a check that every joint names existing links, and one-line errors
naming the file and element.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .chain import Body, Edge, serial_arm
from ..util.errors import InputError
from .arm import RigidArm, transform

#: Where ``example-robot-data:<path>`` points: the robots folder of that package.
PACKAGE_PREFIX = "example-robot-data:"


def resolve(path: str | Path, relative_to: Path | None = None) -> Path:
    """The file a robot path names: ``example-robot-data:<path inside its robots folder>`` (the
    optional ``example-robot-data`` package, the ``[robots]`` extra), or a file
    path, relative to ``relative_to`` if given and not absolute."""
    text = str(path)
    if text.startswith(PACKAGE_PREFIX):
        from importlib import metadata

        try:
            dist = metadata.distribution("example-robot-data")
        except metadata.PackageNotFoundError:
            raise InputError("arm.urdf", f"{text} needs the example-robot-data package: "
                                         "pip install example-robot-data (flexjoint's [robots] extra)") from None
        root = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
        return root / text[len(PACKAGE_PREFIX):]
    p = Path(text).expanduser()
    return p if p.is_absolute() or relative_to is None else relative_to / p


def _pose(origin) -> np.ndarray:
    if origin is None:
        return np.eye(4)
    return transform(origin.xyz or (0.0, 0.0, 0.0), origin.rpy or (0.0, 0.0, 0.0))


def _body(link, file: str) -> Body:
    inertial = link.inertial
    if inertial is None:
        return Body(link.name)
    mass = float(inertial.mass or 0.0)
    if not (np.isfinite(mass) and mass >= 0):
        raise InputError(f"{file}: link {link.name!r} <inertial><mass>", f"must be >= 0 kg, got {mass:g}")
    if mass == 0.0:
        return Body(link.name, 0.0)
    if inertial.inertia is None:
        raise InputError(f"{file}: link {link.name!r} <inertial>", "has a mass but no <inertia>; give ixx..izz")
    tensor = np.array(inertial.inertia.to_matrix(), dtype=float)
    if not np.all(np.isfinite(tensor)) or np.linalg.eigvalsh(tensor).min() <= 0:
        raise InputError(f"{file}: link {link.name!r} <inertia>",
                         f"is not positive definite (eigenvalues {np.round(np.linalg.eigvalsh(tensor), 9).tolist()} "
                         "kg m^2); give ixx, iyy, izz > 0 and |products| that keep it positive definite")
    pose = _pose(inertial.origin)  # the inertial frame in the link frame: its axes may be rotated
    rot = pose[:3, :3]
    return Body(link.name, mass, pose[:3, 3].copy(), rot @ tensor @ rot.T)


def _reductions(robot) -> dict[str, float]:
    out = {}
    for t in getattr(robot, "transmissions", None) or ():
        if hasattr(t, "actuators"):  # the current form: <joint> and <actuator><mechanicalReduction>
            values = [a.mechanicalReduction for a in t.actuators if a.mechanicalReduction is not None]
            names = [j.name for j in t.joints]
        else:  # the old form: <transmission type=...><joint/><mechanicalReduction/>
            values = [t.mechanicalReduction] if t.mechanicalReduction is not None else []
            names = [t.joint.name if hasattr(t.joint, "name") else t.joint] if t.joint is not None else []
        for name in names:
            if values:
                out[name] = abs(float(values[0]))
    return out


def parse(path: str | Path):
    """The ``urdf_parser_py`` robot of a URDF file (links with their inertials and visuals,
    joints, materials, transmissions).

    Raises
    ------
    InputError
        A missing or unreadable file, malformed XML, a required attribute missing.
    """
    path = Path(path)
    file = str(path)
    if not path.is_file():
        raise InputError("arm.urdf", f"{file}: no such file" if not path.exists() else f"{file}: not a regular file")
    from lxml import etree
    from urdf_parser_py import urdf as parser
    from urdf_parser_py.xml_reflection import core

    core.on_error = lambda message: None  # unknown tags (hardwareInterface, vendor attributes) are no error
    try:
        robot = parser.URDF.from_xml_string(path.read_bytes())
    except etree.XMLSyntaxError as exc:
        raise InputError("arm.urdf", f"{file} is not well-formed XML: {exc}") from None
    except (core.ParseError, ValueError, TypeError, AttributeError, KeyError) as exc:
        message = str(exc).strip().replace("\n", " ")
        raise InputError("arm.urdf", f"{file} is not a valid URDF: {message}") from None
    return robot


def read_tree(path: str | Path):
    """Parse a URDF file into the parser-neutral tree of :mod:`flexjoint.model.chain`: ``(bodies,
    edges, reductions)``.

    Raises
    ------
    InputError
        As :func:`parse`, and a joint naming a link the file does not have.
    """
    file = str(Path(path))
    robot = parse(path)
    bodies = {link.name: _body(link, file) for link in robot.links}
    edges = []
    for j in robot.joints:
        for role in ("parent", "child"):
            if getattr(j, role) not in bodies:
                raise InputError(f"{file}: joint {j.name!r} <{role}>", f"names link {getattr(j, role)!r}, which the "
                                                                       "file does not have")
        limit = j.limit
        axis = np.array(j.axis if j.axis is not None else (1.0, 0.0, 0.0), dtype=float)
        if j.type not in ("fixed",) and (axis.shape != (3,) or not np.linalg.norm(axis) > 0):
            raise InputError(f"{file}: joint {j.name!r} <axis>", f"must be a non-zero 3-vector, got {j.axis}")

        def value(attr: str, default: float) -> float:
            v = getattr(limit, attr, None) if limit is not None else None
            return default if v is None else float(v)

        edges.append(Edge(j.name, j.type, j.parent, j.child, _pose(j.origin), axis,
                          lower=value("lower", -np.inf), upper=value("upper", np.inf),
                          effort=value("effort", np.inf) or np.inf, velocity=value("velocity", np.inf) or np.inf))
    return bodies, edges, _reductions(robot)


def load_urdf(path: str | Path, base: str | None = None, tip: str | None = None,
              gravity=(0.0, 0.0, -9.81)) -> RigidArm:
    """The rigid arm of the serial chain of a URDF robot from ``base`` to ``tip``.

    Parameters
    ----------
    path : str or Path
        The URDF file, or ``"example-robot-data:<path>"`` for a robot of that package.
    base, tip : str, optional
        Link names; default the root link and the tree's single leaf (a branching tree needs
        ``tip``: the error lists the leaves).
    gravity : array_like, shape (3,)
        Gravity in the root link's frame, m/s^2.

    Returns
    -------
    RigidArm
        One :class:`~flexjoint.model.arm.Joint` per revolute or continuous joint of the chain (fixed
        links merged into their parent, off-chain moving joints locked at zero; both listed in
        ``source``), gravity in the base link's frame, ``tip`` the tip link's frame, ``limits``
        from ``<limit>`` (continuous joints have none), ``reductions`` from ``<transmission>``.

    Raises
    ------
    InputError
        Naming the file and element: see :func:`read_tree` and :func:`flexjoint.model.chain.serial_arm`.

    Examples
    --------
    >>> arm = load_urdf("example-robot-data:panda_description/urdf/panda.urdf", tip="panda_hand")  # doctest: +SKIP
    >>> arm.n  # doctest: +SKIP
    7
    """
    file = resolve(path)
    bodies, edges, reductions = read_tree(file)
    return serial_arm(str(path), bodies, edges, base=base, tip=tip, gravity=gravity, reductions=reductions)



def installed_robots() -> list[dict]:
    """The URDF files of the installed robot package (``example-robot-data``, the ``[robots]``
    extra), sorted by path, each as ``{"path": "example-robot-data:<path>", "joints": moving
    joints of the file, "tips": {leaf link: revolute joints from the root to it}}`` (leaves a
    prismatic or floating joint leads to are left out: a chain cannot hold them); a file the
    parser refuses has ``"error"`` instead."""
    root = resolve(PACKAGE_PREFIX)
    found = []
    for file in sorted(root.rglob("*.urdf")):
        entry = {"path": PACKAGE_PREFIX + file.relative_to(root).as_posix()}
        try:
            bodies, edges, _ = read_tree(file)
        except InputError as exc:
            found.append({**entry, "error": str(exc).replace(str(file), file.name)})
            continue
        into = {e.child: e for e in edges}
        parents = {e.parent for e in edges}
        tips = {}
        for leaf in (b for b in bodies if b not in parents):
            count, link, ok = 0, leaf, True
            while link in into:
                edge = into[link]
                count += edge.kind in ("revolute", "continuous")
                ok = ok and edge.kind in ("revolute", "continuous", "fixed")
                link = edge.parent
            if ok and count:
                tips[leaf] = count
        found.append({**entry, "joints": sum(e.kind != "fixed" for e in edges), "tips": tips})
    return found

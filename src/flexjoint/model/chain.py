"""From a robot's kinematic tree (as a robot file describes it) to a serial :class:`RigidArm`.

A robot file is a tree of links joined by joints. :func:`serial_arm` takes the chain of
revolute joints from a ``base`` link to a ``tip`` link and makes each of them a
:class:`~flexjoint.model.arm.Joint`. Every other link moves rigidly with one chain link and is merged
into it (mass, centre of mass and inertia combined by the parallel-axis theorem): links hanging
by fixed joints, and links behind a moving joint that is not on the chain, which is locked at
zero (a gripper's fingers, say) and listed in the arm's ``source``. Links on the base's side of
the first chain joint are fixed to the world.

The tree is parser-neutral (:class:`Body`, :class:`Edge`); :mod:`flexjoint.model.urdf` fills it from a
URDF file.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..util.errors import InputError
from .arm import Joint, JointLimits, RigidArm

#: Joint types that move (and are locked when off the chain) and the ones that turn.
REVOLUTE = ("revolute", "continuous")


@dataclass(frozen=True)
class Body:
    """A link's mass properties in its own frame; ``mass`` None when it has no inertial."""

    name: str
    mass: float | None = None
    com: np.ndarray = field(default_factory=lambda: np.zeros(3))
    inertia: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))


@dataclass(frozen=True)
class Edge:
    """A joint of the tree: ``child``'s frame is ``origin @ motion(q)`` in ``parent``'s."""

    name: str
    kind: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    lower: float = -np.inf
    upper: float = np.inf
    effort: float = np.inf
    velocity: float = np.inf


def _combine(parts: list[tuple[float, np.ndarray, np.ndarray]]):
    """Total mass, COM and inertia about it of bodies ``(mass, com, inertia about own COM)``,
    all in one frame."""
    mass = sum(m for m, _, _ in parts)
    if mass <= 0:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    com = sum(m * c for m, c, _ in parts) / mass
    inertia = np.zeros((3, 3))
    for m, c, i in parts:
        d = c - com
        inertia += i + m * (d @ d * np.eye(3) - np.outer(d, d))
    return mass, com, 0.5 * (inertia + inertia.T)


def serial_arm(file: str, bodies: dict[str, Body], edges: list[Edge], *, base: str | None = None,
               tip: str | None = None, gravity=(0.0, 0.0, -9.81), name: str = "",
               reductions: dict[str, float] | None = None) -> RigidArm:
    """The serial arm of the revolute joints from ``base`` to ``tip``.

    Parameters
    ----------
    file : str
        The robot file, for messages and the arm's ``source``.
    bodies, edges : dict of Body, list of Edge
        The tree.
    base, tip : str, optional
        Link names. Default: the root, and the single leaf (a branching tree needs ``tip``).
    gravity : array_like, shape (3,)
        In the root link's frame, m/s^2.
    reductions : dict, optional
        Transmission reductions by joint name (motor turns per joint turn).

    Returns
    -------
    RigidArm
        With ``limits``, ``reductions`` (NaN where none), ``base``, ``tip`` and ``source``.

    Raises
    ------
    InputError
        Naming the file and element: no single root, an unknown or unreachable ``base``/``tip``, a
        branching tree without ``tip``, a prismatic or floating joint on the chain, a chain without
        a revolute joint, a moving link without mass.
    """
    where = f"{file}"
    by_child = {e.child: e for e in edges}
    children: dict[str, list[Edge]] = {}
    for e in edges:
        children.setdefault(e.parent, []).append(e)
    roots = [b for b in bodies if b not in by_child]
    if len(roots) != 1:
        raise InputError(where, f"the links must form one tree; found roots {roots}")
    for label, link in (("base", base), ("tip", tip)):
        if link is not None and link not in bodies:
            raise InputError(f"arm.{label}", f"{where} has no link {link!r}; its links: {', '.join(bodies)}")
    base = base or roots[0]
    if tip is None:
        leaves = [b for b in bodies if b not in children and _below(b, base, by_child)]
        if len(leaves) != 1:
            raise InputError("arm.tip", f"{where} branches below {base!r}; name the chain's end link: one of "
                                        f"{', '.join(leaves)}")
        tip = leaves[0]
    path = []
    link = tip
    while link != base:
        if link not in by_child:
            raise InputError("arm.tip", f"{where}: link {tip!r} is not below base {base!r}")
        path.append(by_child[link])
        link = by_child[link].parent
    path.reverse()
    moving = [e for e in path if e.kind != "fixed"]
    for e in moving:
        if e.kind not in REVOLUTE:
            raise InputError(f"{where}: joint {e.name!r}",
                             f"is {e.kind}; flexjoint models revolute joints only (lock it as fixed in the file, "
                             "or choose base/tip around it)")
    if not moving:
        raise InputError(where, f"no revolute joint between {base!r} and {tip!r}")
    on_chain = {e.name for e in moving}

    locked: list[str] = []
    merged: list[str] = []

    def group(root: str, record: bool = True) -> list[tuple[str, np.ndarray]]:
        """Links moving with ``root`` and their poses in its frame."""
        out, stack = [], [(root, np.eye(4))]
        while stack:
            link, pose = stack.pop()
            out.append((link, pose))
            for e in children.get(link, ()):
                if e.name in on_chain:
                    continue
                if record:
                    (merged if e.kind == "fixed" else locked).append(e.name if e.kind != "fixed" else e.child)
                stack.append((e.child, pose @ e.origin))
        return out

    world = dict(group(base, record=False))
    links = []
    frame_of = world  # poses in the previous group's reference frame
    for k, e in enumerate(moving):
        origin = frame_of[e.parent] @ e.origin
        members = group(e.child)
        parts = []
        for link, pose in members:
            b = bodies[link]
            if b.mass is None or b.mass == 0.0:
                continue
            rot = pose[:3, :3]
            parts.append((b.mass, rot @ b.com + pose[:3, 3], rot @ b.inertia @ rot.T))
        if not parts:
            missing = [link for link, _ in members if bodies[link].mass is None]
            problem = ("has no <inertial>" if len(missing) == len(members) else "has zero mass")
            raise InputError(f"{where}: link {e.child!r}",
                             f"{problem}, but joint {e.name!r} moves it: give it an <inertial> with mass > 0")
        mass, com, inertia = _combine(parts)
        if np.linalg.eigvalsh(inertia).min() <= 0:
            raise InputError(f"{where}: link {e.child!r} <inertial>",
                             "the inertia is not positive definite; give ixx, iyy, izz > 0 (and a realisable tensor)")
        links.append(Joint(origin=origin, axis=e.axis, mass=mass, com=com, inertia=inertia, name=e.name))
        frame_of = dict(members)
    tip_pose = frame_of.get(tip, np.eye(4))
    base_pose = _pose_in_root(base, by_child)
    g_base = base_pose[:3, :3].T @ np.asarray(gravity, dtype=float)
    limits = JointLimits(lower=[e.lower if e.kind == "revolute" else -np.inf for e in moving],
                         upper=[e.upper if e.kind == "revolute" else np.inf for e in moving],
                         effort=[e.effort for e in moving], velocity=[e.velocity for e in moving])
    notes = [f"{file}, chain {base} -> {tip}"]
    if locked:
        notes.append("locked at 0: " + ", ".join(sorted(set(locked))))
    if merged:
        notes.append("fixed links merged: " + ", ".join(sorted(set(merged))))
    red = reductions or {}
    return RigidArm(links=tuple(links), gravity=g_base, name=name or tip,
                    tip=None if np.array_equal(tip_pose, np.eye(4)) else tip_pose,
                    base=base_pose, limits=limits, source="; ".join(notes),
                    reductions=np.array([red.get(e.name, np.nan) for e in moving]))


def _below(link: str, base: str, by_child: dict[str, Edge]) -> bool:
    while link != base:
        if link not in by_child:
            return False
        link = by_child[link].parent
    return True


def _pose_in_root(link: str, by_child: dict[str, Edge]) -> np.ndarray:
    """The pose of ``link`` in the root's frame, every joint above it at zero."""
    pose = np.eye(4)
    while link in by_child:
        pose = by_child[link].origin @ pose
        link = by_child[link].parent
    return pose

"""Immutable models: the rigid arm (DH table + link inertias), the joint drives, and the
flexible-joint arm that pairs them (paper eq. 1-5).

Models are frozen dataclasses that check their invariants on construction. A variant is made
with :func:`dataclasses.replace` (or :meth:`FlexibleArm.with_drive`), never by mutation.
"""

from __future__ import annotations

import math

import functools

from dataclasses import dataclass, field, replace

import numpy as np

from ..util.errors import InputError

GRAVITY = 9.81


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _check_body(body, label: str) -> None:
    """Validate and freeze the mass properties shared by :class:`Link` and :class:`Joint`."""
    mass = float(body.mass)
    if not (np.isfinite(mass) and mass > 0):
        raise InputError(f"{label}.mass", f"must be a positive mass in kg, got {mass:g}")
    object.__setattr__(body, "mass", mass)
    try:
        com, inertia = np.asarray(body.com, dtype=float), np.asarray(body.inertia, dtype=float)
    except (TypeError, ValueError):
        com, inertia = _mass_properties(label, body.com, body.inertia)
    else:  # the same properties were checked before (a study builds the same arm many times)
        com, inertia = _cached_properties(label, com.shape, com.tobytes(), inertia.shape, inertia.tobytes())
    object.__setattr__(body, "com", com)
    object.__setattr__(body, "inertia", inertia)


@functools.lru_cache(maxsize=4096)
def _cached_properties(label: str, com_shape, com_bytes: bytes, inertia_shape, inertia_bytes: bytes):
    com = np.frombuffer(com_bytes).reshape(com_shape)
    inertia = np.frombuffer(inertia_bytes).reshape(inertia_shape)
    return _mass_properties(label, com, inertia)


def _mass_properties(label: str, com, inertia) -> tuple[np.ndarray, np.ndarray]:
    """The centre of mass (3,) and inertia tensor (3, 3) of a body, checked and read-only."""
    com = np.array(com, dtype=float).reshape(-1)
    if com.shape != (3,) or not np.all(np.isfinite(com)):
        raise InputError(f"{label}.com", "must be 3 finite numbers (x, y, z) in m")
    inertia = np.array(inertia, dtype=float)
    if inertia.shape == (3,):
        inertia = np.diag(inertia)
    if inertia.shape != (3, 3) or not np.all(np.isfinite(inertia)):
        raise InputError(f"{label}.inertia", "must be a 3x3 matrix or 3 diagonal values")
    if not np.allclose(inertia, inertia.T, rtol=0, atol=1e-12 * max(1.0, np.abs(inertia).max())):
        raise InputError(f"{label}.inertia", "must be symmetric")
    eig = np.linalg.eigvalsh(inertia)
    if eig.min() <= 0:
        raise InputError(
            f"{label}.inertia",
            f"must be positive definite (smallest eigenvalue {eig.min():g} kg m^2); "
            "give principal moments > 0",
        )
    return _frozen(com), _frozen(inertia)


def _finite(body, label: str, attrs: tuple[str, ...]) -> None:
    for attr in attrs:
        value = float(getattr(body, attr))
        if not np.isfinite(value):
            raise InputError(f"{label}.{attr}", f"must be a finite number, got {value}")
        object.__setattr__(body, attr, value)


@dataclass(frozen=True)
class Link:
    """One rigid link of a serial arm with a revolute joint at its proximal end, in standard
    Denavit-Hartenberg form.

    Parameters
    ----------
    d, a, alpha : float
        Standard Denavit-Hartenberg parameters in m, m and rad:
        ``A_i = Rz(q_i + offset) Tz(d) Tx(a) Rx(alpha)``.
    mass : float
        Link mass in kg, > 0.
    com : array_like, shape (3,)
        Centre of mass in frame i (the DH frame at the distal end of link i), in m.
    inertia : array_like, shape (3, 3)
        Inertia tensor about the centre of mass, in frame-i axes, kg m^2; symmetric positive
        definite.
    offset : float
        Constant joint-angle offset in rad.

    See Also
    --------
    Joint : the general form (a fixed placement, then a rotation about any axis), which URDF
        and MJCF use; :func:`modified_dh` builds modified-DH links as joints.
    """

    d: float
    a: float
    alpha: float
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    offset: float = 0.0
    name: str = ""

    def __post_init__(self) -> None:
        label = self.name or "link"
        _finite(self, label, ("d", "a", "alpha", "offset"))
        _check_body(self, label)

    @property
    def placement(self) -> None:
        """A DH link's joint turns about the z axis of the previous link's frame: no placement."""
        return None

    @property
    def after(self) -> np.ndarray:
        """``Tz(d) Tx(a) Rx(alpha)``: the link frame in the frame turned by the joint."""
        return _dh_static(self)


def _axis_frame(axis: np.ndarray) -> np.ndarray:
    """A rotation P with P e_z = ``axis`` (unit): a signed permutation for a coordinate axis, so
    that the joint frames of such joints keep exact zeros and ones."""
    for k in range(3):
        for sign in (1.0, -1.0):
            if axis[k] == sign:
                p = np.zeros((3, 3))
                i, j = (k + 1) % 3, (k + 2) % 3
                p[k, 2] = sign
                p[i, 0] = 1.0
                p[j, 1] = sign
                return p
    z = axis
    helper = np.eye(3)[int(np.argmin(np.abs(z)))]
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack((x, np.cross(z, x), z))


def _homogeneous(rot: np.ndarray, pos=(0.0, 0.0, 0.0)) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = rot
    t[:3, 3] = pos
    return t


def _cos_sin(angle: float) -> tuple[float, float]:
    """cos and sin of an angle; a whole number of quarter turns as written in a file (pi/2 to
    the digits given, within 1e-12 rad) gives exact zeros and ones, not cos(pi/2) = 6e-17, so
    that the compiled dynamics drop the products with them (their exact zeros fold away)."""
    k = round(angle / (0.5 * math.pi))
    if abs(angle - k * 0.5 * math.pi) <= 1e-12:
        return ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[k % 4]
    return math.cos(angle), math.sin(angle)


def transform(xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The 4x4 transform of a URDF ``<origin xyz=... rpy=...>``: translation, then the fixed-axis
    roll-pitch-yaw rotation ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    (cr, sr), (cp, sp), (cy, sy) = (_cos_sin(float(v)) for v in rpy)
    rot = np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                    [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                    [-sp, cp * sr, cp * cr]])
    return _homogeneous(rot, xyz)


def _rigid_transform(value, label: str) -> np.ndarray:
    t = np.array(value, dtype=float)
    if t.shape != (4, 4) or not np.all(np.isfinite(t)):
        raise InputError(label, "must be a finite 4x4 homogeneous transform")
    rot = t[:3, :3]
    if not (np.allclose(rot.T @ rot, np.eye(3), rtol=0, atol=1e-9) and np.linalg.det(rot) > 0
            and np.array_equal(t[3], [0.0, 0.0, 0.0, 1.0])):
        raise InputError(label, "must be a rigid transform (a rotation with determinant +1, "
                                "a translation, last row 0 0 0 1)")
    return _frozen(t)


@dataclass(frozen=True)
class Joint:
    """One revolute joint and the rigid link it moves, in the form URDF and MJCF use.

    The link frame is ``origin @ R(axis, q + offset)`` in the parent link's frame, the joint
    turning about ``axis`` through the joint frame's origin.

    Parameters
    ----------
    origin : array_like, shape (4, 4)
        The joint frame in the parent link's frame at q = 0 (URDF ``<joint><origin>``; see
        :func:`transform`). For the first joint, the parent is the arm's base frame.
    axis : array_like, shape (3,)
        The rotation axis in the joint frame; normalised here.
    mass : float
        Link mass, kg, > 0.
    com : array_like, shape (3,)
        Centre of mass in the link frame, m.
    inertia : array_like, shape (3, 3) or (3,)
        Inertia about the centre of mass in link-frame axes, kg m^2 (an inertia given in a
        rotated frame, URDF ``<inertial><origin rpy>``, is rotated into these axes by the loader).
    offset : float
        Constant joint-angle offset, rad.
    name : str
        The joint's name (e.g. the URDF joint name).
    """

    origin: np.ndarray
    axis: np.ndarray
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    offset: float = 0.0
    name: str = ""

    def __post_init__(self) -> None:
        label = self.name or "joint"
        _finite(self, label, ("offset",))
        object.__setattr__(self, "origin", _rigid_transform(self.origin, f"{label}.origin"))
        axis = np.array(self.axis, dtype=float).reshape(-1)
        norm = float(np.linalg.norm(axis)) if axis.shape == (3,) and np.all(np.isfinite(axis)) else 0.0
        if norm < 1e-9:
            raise InputError(f"{label}.axis", "must be 3 finite numbers, not all zero")
        object.__setattr__(self, "axis", _frozen(axis / norm))
        _check_body(self, label)

    @property
    def placement(self) -> np.ndarray:
        """``origin @ P``: the frame whose z axis is the joint axis (P e_z = axis)."""
        return self.origin @ _homogeneous(_axis_frame(self.axis))

    @property
    def after(self) -> np.ndarray:
        """``P^T``: the link frame in the frame turned by the joint."""
        return _homogeneous(_axis_frame(self.axis).T)


def modified_dh(a: float, alpha: float, d: float, **body) -> Joint:
    """A link in modified (Craig) DH form, ``Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(q_i + offset) Tz(d_i)``,
    as a :class:`Joint`; ``a`` and ``alpha`` are those of the previous link (``a_{i-1}``,
    ``alpha_{i-1}``), and ``com``/``inertia`` are in the link's own frame i.

    Parameters
    ----------
    a, alpha, d : float
        m, rad, m.
    **body
        ``mass``, ``com``, ``inertia``, and optionally ``offset`` and ``name``, as for
        :class:`Joint`.
    """
    ca, sa = np.cos(alpha), np.sin(alpha)
    origin = np.array([[1.0, 0.0, 0.0, a], [0.0, ca, -sa, -sa * d], [0.0, sa, ca, ca * d], [0.0, 0.0, 0.0, 1.0]])
    return Joint(origin=origin, axis=(0.0, 0.0, 1.0), **body)


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits read from a robot file; +-inf where none is given.

    Attributes
    ----------
    lower, upper : ndarray
        Joint position limits, rad.
    effort : ndarray
        Link-side joint torque limits, N m.
    velocity : ndarray
        Joint speed limits, rad/s.
    """

    lower: np.ndarray
    upper: np.ndarray
    effort: np.ndarray
    velocity: np.ndarray

    def __post_init__(self) -> None:
        for attr in ("lower", "upper", "effort", "velocity"):
            arr = np.array(getattr(self, attr), dtype=float).reshape(-1)
            if np.any(np.isnan(arr)):
                raise InputError(f"limits.{attr}", "must be numbers (use inf for no limit)")
            object.__setattr__(self, attr, _frozen(arr))
        if np.any(self.lower > self.upper):
            raise InputError("limits", f"a lower joint limit is above its upper one: {self.lower} > {self.upper}")

    @staticmethod
    def none(n: int) -> "JointLimits":
        """No limits on n joints."""
        inf = np.full(n, np.inf)
        return JointLimits(-inf, inf, inf, inf)


@dataclass(frozen=True)
class RigidArm:
    """A serial arm of revolute joints (paper eq. 1): DH links, general joints, or both.

    Internally every link i is ``A_i = Rz(q_i + offset_i) S_i``, joint i turning about the z axis
    of frame i: for a DH link ``S_i = Tz(d) Tx(a) Rx(alpha)``; a :class:`Joint` ``origin @ R(axis,
    q)`` becomes ``P`` (P e_z = axis) on the parent's side and ``P^T`` on its own, so its frames
    differ from the link frames by constant rotations (``_static``, ``_com`` and ``_inertia``
    hold S_i and each link's mass properties in frame i+1; frame 0 is the first joint's frame).

    Parameters
    ----------
    links : tuple of Link or Joint
        From the base outwards; any number n >= 1.
    gravity : array_like, shape (3,)
        Gravity acceleration in base-frame coordinates, m/s^2 (default 9.81 along -z0).
    name : str
        A label for reports.
    tip : array_like, shape (4, 4), optional
        The end-effector frame in the last link's frame (default: the link frame).
    base : array_like, shape (4, 4), optional
        The base frame in the world (the robot file's root), for reports and exports; the
        dynamics do not depend on it (gravity is given in the base frame).
    limits : JointLimits, optional
        Joint position, effort and speed limits (default: none).
    source : str
        Where the arm comes from (file, chain, merged and locked bodies), for reports.
    reductions : array_like, optional
        Per-joint gear reductions from the robot file (motor turns per joint turn, the drive's
        ``r = 1 / reduction``), NaN where the file gives none.
    """

    links: tuple[Link | Joint, ...]
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -GRAVITY]))
    name: str = "arm"
    tip: np.ndarray | None = None
    base: np.ndarray | None = None
    limits: JointLimits | None = None
    source: str = ""
    reductions: np.ndarray | None = None

    def __post_init__(self) -> None:
        links = tuple(self.links)
        if not links:
            raise InputError("arm.links", "an arm needs at least one link")
        object.__setattr__(self, "links", links)
        g = np.array(self.gravity, dtype=float).reshape(-1)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise InputError("arm.gravity", "must be 3 finite numbers in m/s^2")
        object.__setattr__(self, "gravity", _frozen(g))
        for attr in ("tip", "base"):
            if getattr(self, attr) is not None:
                object.__setattr__(self, attr, _rigid_transform(getattr(self, attr), f"arm.{attr}"))
        limits = self.limits if self.limits is not None else JointLimits.none(len(links))
        if limits.lower.shape != (len(links),):
            raise InputError("arm.limits", f"has {limits.lower.size} joints but the arm has {len(links)}")
        object.__setattr__(self, "limits", limits)
        if self.reductions is not None:
            red = np.array(self.reductions, dtype=float).reshape(-1)
            if red.shape != (len(links),) or np.any(red[~np.isnan(red)] <= 0):
                raise InputError("arm.reductions", f"needs {len(links)} values > 0 (NaN: none)")
            object.__setattr__(self, "reductions", _frozen(red))
        static, com, inertia, frame0 = _joint_frames(links, self.tip)
        # Derived constant arrays used by the dynamics; cached here so the algorithms stay pure.
        object.__setattr__(self, "_frame0", frame0)
        object.__setattr__(self, "_gravity0", _frozen(g if frame0 is None else frame0[:3, :3].T @ g))
        object.__setattr__(self, "_offset", _frozen(np.ascontiguousarray([ln.offset for ln in links], dtype=float)))
        object.__setattr__(self, "_static", _frozen(static))
        object.__setattr__(self, "_lower", _frozen(np.tri(len(links), dtype=bool)))
        object.__setattr__(self, "_strict", _frozen(np.tri(len(links), k=-1, dtype=bool)))
        object.__setattr__(self, "_mass", _frozen(np.array([ln.mass for ln in links])))
        object.__setattr__(self, "_com", _frozen(com))
        object.__setattr__(self, "_inertia", _frozen(inertia))
        object.__setattr__(self, "_inertia_sqrt", _frozen(np.array([np.linalg.cholesky(i) for i in inertia])))

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.links)

    def scaled(self, mass: float | np.ndarray = 1.0, inertia: float | np.ndarray = 1.0) -> "RigidArm":
        """Return a copy with the masses and inertia tensors scaled, one factor for every link or
        one per link (a model-mismatch helper)."""
        ms = np.broadcast_to(np.asarray(mass, dtype=float), (self.n,))
        js = np.broadcast_to(np.asarray(inertia, dtype=float), (self.n,))
        if np.all(ms == 1.0) and np.all(js == 1.0):
            return self
        return replace(self, links=tuple(
            replace(ln, mass=ln.mass * m, inertia=ln.inertia * j) for ln, m, j in zip(self.links, ms, js)))

    def with_payload(self, mass: float, com: np.ndarray = (0.0, 0.0, 0.0),
                     inertia: np.ndarray = (0.0, 0.0, 0.0)) -> "RigidArm":
        """Return a copy with a payload rigidly attached to the last link.

        Parameters
        ----------
        mass : float
            Payload mass, kg (>= 0; 0 returns the arm unchanged).
        com : array_like, shape (3,)
            Payload centre of mass in the end-effector frame (the last DH frame, or the last
            link's frame times ``tip``), m.
        inertia : array_like, shape (3,) or (3, 3)
            Payload inertia about its own COM, end-effector axes, kg m^2 (default: a point mass).

        Notes
        -----
        The last link's mass, COM and inertia become those of the combined body (parallel-axis
        theorem).
        """
        mass = float(mass)
        if not (np.isfinite(mass) and mass >= 0):
            raise InputError("payload.mass", f"must be >= 0 kg, got {mass:g}")
        if mass == 0.0:
            return self
        cp = np.array(com, dtype=float).reshape(3)
        ip = np.array(inertia, dtype=float)
        ip = np.diag(ip) if ip.shape == (3,) else ip.reshape(3, 3)
        if self.tip is not None:  # from the end-effector frame into the last link's frame
            rot = self.tip[:3, :3]
            cp, ip = rot @ cp + self.tip[:3, 3], rot @ ip @ rot.T
        last = self.links[-1]
        total = last.mass + mass
        c = (last.mass * last.com + mass * cp) / total

        def shift(m: float, r: np.ndarray) -> np.ndarray:
            return m * (r @ r * np.eye(3) - np.outer(r, r))

        inertia_c = last.inertia + shift(last.mass, last.com - c) + ip + shift(mass, cp - c)
        return replace(self, links=self.links[:-1] + (replace(last, mass=total, com=c, inertia=inertia_c),))


def _dh_static(link: Link) -> np.ndarray:
    """Tz(d) Tx(a) Rx(alpha), the constant factor of a standard DH transform."""
    ca, sa = np.cos(link.alpha), np.sin(link.alpha)
    return np.array([[1.0, 0.0, 0.0, link.a], [0.0, ca, -sa, 0.0], [0.0, sa, ca, link.d], [0.0, 0.0, 0.0, 1.0]])


def _joint_frames(links, tip) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """S_i, COMs and inertias in frame i+1, and frame 0 in the base frame (None: the base frame
    itself), of a chain of :class:`Link` and :class:`Joint`. Frame i+1 is link i's frame times
    the next link's placement (or ``tip``); DH links have none, which keeps their numbers as they
    are given."""
    n = len(links)
    placements = [ln.placement for ln in links[1:]] + [tip]
    static = np.empty((n, 4, 4))
    com = np.empty((n, 3))
    inertia = np.empty((n, 3, 3))
    for i, (link, nxt) in enumerate(zip(links, placements)):
        after = link.after
        if nxt is None:
            static[i], com[i], inertia[i] = after, link.com, link.inertia
        else:
            static[i] = after @ nxt
            rot = nxt[:3, :3]
            com[i] = rot.T @ (link.com - nxt[:3, 3])
            inertia[i] = rot.T @ link.inertia @ rot
            inertia[i] = 0.5 * (inertia[i] + inertia[i].T)
    return static, com, inertia, links[0].placement


def _per_joint(value, n: int, label: str, positive: bool) -> np.ndarray:
    arr = np.array(value, dtype=float).reshape(-1)
    if arr.size == 1:
        arr = np.full(n, arr[0])
    if arr.shape != (n,):
        raise InputError(label, f"needs 1 value (broadcast) or {n} values (one per joint), got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise InputError(label, "must be finite")
    if positive and np.any(arr <= 0):
        raise InputError(label, f"must be > 0 on every joint, got {arr.tolist()}")
    if not positive and np.any(arr < 0):
        raise InputError(label, f"must be >= 0 on every joint, got {arr.tolist()}")
    return _frozen(arr)


#: The electric drive's circuit parameters (all or none).
ELECTRIC = ("R", "L", "kb", "km")
#: The motor-side Coulomb friction Fc tanh(theta' / friction_velocity) (both or none).
FRICTION = ("Fc", "friction_velocity")


@dataclass(frozen=True)
class Drive:
    """Geared PM DC motors with elastic transmissions, one per joint (paper eq. 2-5).

    Scalars are broadcast to every joint.

    Parameters
    ----------
    r : array_like
        Gear ratio in the paper's form q = r theta for a rigid joint (r < 1 reduces speed).
    J : array_like
        Motor-side inertia (rotor plus gear), kg m^2, > 0.
    B : array_like
        Motor-side viscous damping, N m s/rad, >= 0.
    K : array_like
        Joint stiffness, N m/rad, > 0.
    n : int
        Number of joints.
    R, L, kb, km : array_like, optional
        The PM DC motors' armature circuit ``L i' + R i + kb theta' = v``, torque ``km i``:
        resistance (ohm, > 0), inductance (H, >= 0: 0 on every joint is the quasi-static
        circuit, > 0 on every joint makes the current a state), back-EMF constant (V s/rad, > 0)
        and torque constant (N m/A, > 0). All four or none: without them the drive takes motor
        torque, as in the paper; with them it takes the motor voltage v.
    Fc, friction_velocity : array_like, optional
        Motor-side Coulomb friction, the torque ``Fc tanh(theta' / friction_velocity)`` (N m,
        >= 0; rad/s, > 0): a smooth sign, so the model stays an ODE. Both or none (none: no
        Coulomb friction, as in the paper).
    """

    r: np.ndarray
    J: np.ndarray
    B: np.ndarray
    K: np.ndarray
    n: int
    R: np.ndarray | None = None
    L: np.ndarray | None = None
    kb: np.ndarray | None = None
    km: np.ndarray | None = None
    Fc: np.ndarray | None = None
    friction_velocity: np.ndarray | None = None

    def __post_init__(self) -> None:
        for attr, positive in (("r", True), ("J", True), ("B", False), ("K", True)):
            object.__setattr__(self, attr, _per_joint(getattr(self, attr), self.n, f"drive.{attr}", positive))
        given = [a for a in ELECTRIC if getattr(self, a) is not None]
        if given and len(given) != len(ELECTRIC):
            missing = [a for a in ELECTRIC if a not in given]
            raise InputError(f"drive.{missing[0]}", f"an electric drive needs {', '.join(ELECTRIC)} together; "
                                                   f"{', '.join(given)} given, {', '.join(missing)} missing")
        for attr, positive in (("R", True), ("L", False), ("kb", True), ("km", True)):
            if getattr(self, attr) is not None:
                object.__setattr__(self, attr, _per_joint(getattr(self, attr), self.n, f"drive.{attr}", positive))
        if self.L is not None and np.any(self.L > 0) and np.any(self.L == 0):
            raise InputError("drive.L", "give 0 on every joint (the quasi-static circuit) or > 0 on every joint "
                                        f"(the current as a state), got {self.L.tolist()}")
        if (self.Fc is None) != (self.friction_velocity is None):
            missing = "friction_velocity" if self.Fc is not None else "Fc"
            raise InputError(f"drive.{missing}", "Coulomb friction needs drive.Fc (N m) and drive.friction_velocity "
                                                 "(rad/s, the speed scale of its smooth sign tanh) together")
        for attr, positive in (("Fc", False), ("friction_velocity", True)):
            if getattr(self, attr) is not None:
                object.__setattr__(self, attr, _per_joint(getattr(self, attr), self.n, f"drive.{attr}", positive))

    @property
    def electric(self) -> bool:
        """Whether the drive takes the motor voltage (its circuit is given)."""
        return self.R is not None

    @property
    def inductive(self) -> bool:
        """Whether the motor currents are states (an electric drive with L > 0)."""
        return self.L is not None and bool(np.all(self.L > 0))

    @property
    def coulomb(self) -> bool:
        """Whether the drive has motor-side Coulomb friction (``Fc`` given)."""
        return self.Fc is not None


@dataclass(frozen=True)
class FlexibleArm:
    """A rigid arm driven through elastic joints by geared motors: the Spong model, eq. (4)-(5).

    Attributes
    ----------
    rigid : RigidArm
        The link side. It is accepted by every function of :mod:`flexjoint.model.dynamics`.
    drive : Drive
        Per-joint r, J, B and K.
    """

    rigid: RigidArm
    drive: Drive

    def __post_init__(self) -> None:
        if self.drive.n != self.rigid.n:
            raise InputError("drive", f"has {self.drive.n} joints but the arm has {self.rigid.n}")

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.rigid.n

    def with_drive(self, **changes) -> "FlexibleArm":
        """Return a copy whose drive has some of r, J, B, K (and R, L, kb, km, Fc,
        friction_velocity) replaced."""
        values = {k: getattr(self.drive, k) for k in ("r", "J", "B", "K") + ELECTRIC + FRICTION}
        values.update(changes)
        return FlexibleArm(self.rigid, Drive(n=self.n, **values))

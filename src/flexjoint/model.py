"""Immutable models: the rigid arm (DH table + link inertias), the joint drives, and the
flexible-joint arm that pairs them (paper eq. 1-5).

Models are frozen dataclasses that check their invariants on construction. A variant is made
with :func:`dataclasses.replace` (or :meth:`FlexibleArm.with_drive`), never by mutation.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .errors import InputError

GRAVITY = 9.81


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Link:
    """One rigid link of a serial arm with a revolute joint at its proximal end.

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
        for attr in ("d", "a", "alpha", "offset"):
            value = float(getattr(self, attr))
            if not np.isfinite(value):
                raise InputError(f"{label}.{attr}", f"must be a finite number, got {value}")
            object.__setattr__(self, attr, value)
        mass = float(self.mass)
        if not (np.isfinite(mass) and mass > 0):
            raise InputError(f"{label}.mass", f"must be a positive mass in kg, got {mass:g}")
        object.__setattr__(self, "mass", mass)
        com = np.array(self.com, dtype=float).reshape(-1)
        if com.shape != (3,) or not np.all(np.isfinite(com)):
            raise InputError(f"{label}.com", "must be 3 finite numbers (x, y, z) in m")
        inertia = np.array(self.inertia, dtype=float)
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
        object.__setattr__(self, "com", _frozen(com))
        object.__setattr__(self, "inertia", _frozen(inertia))


@dataclass(frozen=True)
class RigidArm:
    """A serial arm of revolute joints described by a standard DH table (paper eq. 1).

    Parameters
    ----------
    links : tuple of Link
        From the base outwards; any number n >= 1.
    gravity : array_like, shape (3,)
        Gravity acceleration in base-frame coordinates, m/s^2 (default 9.81 along -z0).
    name : str
        A label for reports.
    """

    links: tuple[Link, ...]
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -GRAVITY]))
    name: str = "arm"

    def __post_init__(self) -> None:
        links = tuple(self.links)
        if not links:
            raise InputError("arm.links", "an arm needs at least one link")
        object.__setattr__(self, "links", links)
        g = np.array(self.gravity, dtype=float).reshape(-1)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise InputError("arm.gravity", "must be 3 finite numbers in m/s^2")
        object.__setattr__(self, "gravity", _frozen(g))
        # Derived constant arrays used by the dynamics; cached here so the algorithms stay pure.
        object.__setattr__(self, "_dh", _frozen(np.array(
            [[ln.d, ln.a, ln.alpha, ln.offset] for ln in links])))
        object.__setattr__(self, "_offset", _frozen(np.ascontiguousarray([ln.offset for ln in links], dtype=float)))
        object.__setattr__(self, "_dh_static", _frozen(np.array([_dh_static(ln) for ln in links])))
        object.__setattr__(self, "_lower", _frozen(np.tri(len(links), dtype=bool)))
        object.__setattr__(self, "_strict", _frozen(np.tri(len(links), k=-1, dtype=bool)))
        object.__setattr__(self, "_mass", _frozen(np.array([ln.mass for ln in links])))
        object.__setattr__(self, "_com", _frozen(np.array([ln.com for ln in links])))
        object.__setattr__(self, "_inertia", _frozen(np.array([ln.inertia for ln in links])))
        object.__setattr__(self, "_inertia_sqrt", _frozen(np.array(
            [np.linalg.cholesky(ln.inertia) for ln in links])))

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
            Payload centre of mass in the last DH frame (the end-effector frame), m.
        inertia : array_like, shape (3,) or (3, 3)
            Payload inertia about its own COM, frame-n axes, kg m^2 (default: a point mass).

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
    """

    r: np.ndarray
    J: np.ndarray
    B: np.ndarray
    K: np.ndarray
    n: int

    def __post_init__(self) -> None:
        for attr, positive in (("r", True), ("J", True), ("B", False), ("K", True)):
            object.__setattr__(self, attr, _per_joint(getattr(self, attr), self.n, f"drive.{attr}", positive))


@dataclass(frozen=True)
class FlexibleArm:
    """A rigid arm driven through elastic joints by geared motors: the Spong model, eq. (4)-(5).

    Attributes
    ----------
    rigid : RigidArm
        The link side. It is accepted by every function of :mod:`flexjoint.dynamics`.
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
        """Return a copy whose drive has some of r, J, B, K replaced."""
        values = {k: getattr(self.drive, k) for k in ("r", "J", "B", "K")}
        values.update(changes)
        return FlexibleArm(self.rigid, Drive(n=self.n, **values))

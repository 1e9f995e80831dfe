"""Arm presets with provenance. SI units throughout, angles in rad.

The paper arm is the 3-joint articulated arm of Ahmadi & Fateh, Tables 2-3 (``Table 2`` is the
DH table; the dynamic parameters are the table the text calls both Table 2 and Table 3). The
drive values are **assumed** (the paper's motor table is missing): see ``docs/paper-notes.md``.
"""

from __future__ import annotations

import numpy as np

from .arm import Drive, FlexibleArm, Link, RigidArm

#: Assumed drive values of the default preset (docs/paper-notes.md, "Assumed values").
PAPER_DRIVE_DEFAULT = {"r": 0.04, "J": 2e-4, "B": 1e-3, "K": 1.5e4}
#: The stiff drive set of docs/paper-notes.md, used by ``paper-sim2-stiff``.
PAPER_DRIVE_STIFF = {"r": 0.01, "J": 2e-3, "B": 1e-3, "K": 1e6}
DRIVE_SETS = {"default": PAPER_DRIVE_DEFAULT, "stiff": PAPER_DRIVE_STIFF}

#: Named configurations of the paper arm.
PAPER_CONFIGURATIONS = {
    # q_ref(0) of eq. (63): link 2 and 3 horizontal, the largest static gravity load
    "start": np.zeros(3),
    # q_ref(20 s) = pi/2 on every joint
    "end": np.full(3, np.pi / 2),
}


def paper_rigid_arm() -> RigidArm:
    """The rigid part of the paper's articulated arm (Table 2 and the dynamic-parameter table).

    - DH: d1 = 0.28 m (printed "280", i.e. mm), a2 = 0.76 m, a3 = 0.93 m, alpha1 = pi/2.
    - Masses 19, 18.18, 10.99 kg; centres of mass (0, -0.22, 0), (-0.51, 0, 0), (-0.67, 0, 0) m
      in frame i; inertias about the COM diag(0.34, 0.36, 0.31), diag(0.18, 1.32, 1.31),
      diag(0.07, 0.92, 0.93) kg m^2; products of inertia zero.
    - Gravity 9.81 m/s^2 along -z0.
    """
    return RigidArm(
        links=(
            Link(d=0.28, a=0.0, alpha=np.pi / 2, mass=19.0, com=(0.0, -0.22, 0.0),
                 inertia=(0.34, 0.36, 0.31), name="link1"),
            Link(d=0.0, a=0.76, alpha=0.0, mass=18.18, com=(-0.51, 0.0, 0.0),
                 inertia=(0.18, 1.32, 1.31), name="link2"),
            Link(d=0.0, a=0.93, alpha=0.0, mass=10.99, com=(-0.67, 0.0, 0.0),
                 inertia=(0.07, 0.92, 0.93), name="link3"),
        ),
        name="paper-articulated-3dof",
    )


def paper_arm(drive: str = "default") -> FlexibleArm:
    """The paper's flexible-joint arm: :func:`paper_rigid_arm` plus assumed drives.

    Parameters
    ----------
    drive : {"default", "stiff"}
        ``"default"``: r = 0.04, J = 2e-4 kg m^2, B = 1e-3 N m s/rad, K = 1.5e4 N m/rad
        (assumed, calibrated to Fig. 8's torque scale; docs/paper-notes.md). ``"stiff"``: r = 0.01,
        J = 2e-3, B = 1e-3, K = 1e6 (docs/paper-notes.md's stiff set).

    Returns
    -------
    FlexibleArm
        Its rigid part is ``.rigid``, accepted by :mod:`flexjoint.model.dynamics`.
    """
    if drive not in DRIVE_SETS:
        from ..util.errors import InputError

        raise InputError("drive", f"unknown drive set {drive!r}; choose one of {sorted(DRIVE_SETS)}")
    rigid = paper_rigid_arm()
    return FlexibleArm(rigid, Drive(n=rigid.n, **DRIVE_SETS[drive]))


def planar_two_link(l1: float = 1.0, l2: float = 0.8, m1: float = 2.0, m2: float = 1.5,
                    lc1: float = 0.5, lc2: float = 0.35, izz1: float = 0.2, izz2: float = 0.1) -> RigidArm:
    """A planar two-link arm in a vertical plane (gravity along -y0), with closed-form dynamics.

    The centres of mass lie on the link axes at distance ``lc`` from the proximal joint, so in
    frame i they sit at (lc - l, 0, 0). Closed forms: Spong, Hutchinson & Vidyasagar,
    *Robot Modeling and Control*, section 7.4.
    """
    small = 1e-3  # x and y moments barely matter in the plane but must be > 0
    return RigidArm(
        links=(
            Link(d=0.0, a=l1, alpha=0.0, mass=m1, com=(lc1 - l1, 0.0, 0.0), inertia=(small, small, izz1), name="link1"),
            Link(d=0.0, a=l2, alpha=0.0, mass=m2, com=(lc2 - l2, 0.0, 0.0), inertia=(small, small, izz2), name="link2"),
        ),
        gravity=(0.0, -9.81, 0.0),
        name="planar-two-link",
    )


def puma560_three_links() -> RigidArm:
    """The first three links of the Puma 560 (Corke, Robotics Toolbox ``models/DH/Puma560.py``,
    after Armstrong, Khatib & Burdick 1986): standard DH, SI units.

    Link 1's COM and inertia are Corke's; its x/y moments are zero there, and are set here to
    small positive values so that the tensor is positive definite.
    """
    return RigidArm(
        links=(
            Link(d=0.0, a=0.0, alpha=np.pi / 2, mass=1e-3, com=(0.0, 0.0, 0.0),
                 inertia=(1e-4, 0.35, 1e-4), name="link1"),
            Link(d=0.0, a=0.4318, alpha=0.0, mass=17.4, com=(-0.3638, 0.006, 0.2275),
                 inertia=(0.13, 0.524, 0.539), name="link2"),
            Link(d=0.15005, a=0.0203, alpha=-np.pi / 2, mass=4.8, com=(-0.0203, -0.0141, 0.070),
                 inertia=(0.066, 0.086, 0.0125), name="link3"),
        ),
        name="puma560-3links",
    )


def random_arm(n: int, seed: int) -> RigidArm:
    """A seeded random DH arm with full (non-diagonal) inertia tensors, for property tests."""
    rng = np.random.default_rng(seed)
    links = []
    for i in range(n):
        a_mat = rng.normal(size=(3, 3))
        inertia = a_mat @ a_mat.T * 0.1 + 0.05 * np.eye(3)
        links.append(Link(d=rng.uniform(-0.3, 0.3), a=rng.uniform(0.1, 0.8), alpha=rng.uniform(-np.pi, np.pi),
                          mass=rng.uniform(0.5, 10.0), com=rng.uniform(-0.3, 0.3, size=3), inertia=inertia,
                          offset=rng.uniform(-1, 1), name=f"link{i + 1}"))
    return RigidArm(links=tuple(links), name=f"random-{n}dof-{seed}")

"""Build a Pinocchio model from a flexjoint RigidArm (test-only oracle)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from flexjoint.model.arm import RigidArm


def _static(link) -> pin.SE3:
    """Tz(d) Tx(a) Rx(alpha): the constant part of a standard DH transform."""
    ca, sa = np.cos(link.alpha), np.sin(link.alpha)
    rot = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    return pin.SE3(rot, np.array([link.a, 0.0, link.d]))


def _rz(angle: float) -> pin.SE3:
    c, s = np.cos(angle), np.sin(angle)
    return pin.SE3(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), np.zeros(3))


def to_pinocchio(arm: RigidArm) -> pin.Model:
    model = pin.Model()
    model.gravity = pin.Motion(np.asarray(arm.gravity, float), np.zeros(3))
    parent = 0
    placement = pin.SE3.Identity()
    for i, link in enumerate(arm.links):
        joint = model.addJoint(parent, pin.JointModelRZ(), placement * _rz(link.offset), f"j{i}")
        s = _static(link)
        com = s.act(np.asarray(link.com, float))
        inertia = s.rotation @ link.inertia @ s.rotation.T
        model.appendBodyToJoint(joint, pin.Inertia(link.mass, com, inertia), pin.SE3.Identity())
        parent = joint
        placement = s
    return model

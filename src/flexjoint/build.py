"""From scenario data to objects: the flexible arm, the composed controller and the reference."""

from __future__ import annotations

import numpy as np

from .errors import InputError
from .scenario import Scenario, _controller_parts


def build(scenario: Scenario):
    """Turn a scenario into ``(arm, controller, reference)`` objects.

    Model-level checks happen here (inertia definiteness, per-joint sizes); each failure is an
    :class:`~flexjoint.errors.InputError` naming the scenario field.
    """
    from .control import (
        DecentralizedAdaptiveFuzzy,
        FeedbackLinearization,
        FlexibilityCompensator,
        Sum,
    )
    from .fuzzy import FuzzyBasis
    from .model import Drive, FlexibleArm, Link, RigidArm
    from .reference import Cubic
    from .simulate import mass_and_bias_for

    spec = scenario.arm
    links = tuple(
        Link(d=ls.d, a=ls.a, alpha=ls.alpha, mass=ls.mass, com=ls.com, inertia=ls.inertia, offset=ls.offset,
             name=f"arm.links.{i + 1}")
        for i, ls in enumerate(spec.links or ()))
    rigid = RigidArm(links=links, gravity=spec.gravity, name=spec.preset or "custom")
    d = scenario.drive
    arm = FlexibleArm(rigid, Drive(r=d.r, J=d.J, B=d.B, K=d.K, n=rigid.n))
    n = rigid.n
    c = scenario.controller
    parts = _controller_parts(scenario)  # validated by the schema
    q_lyap = np.array(c.Q, dtype=float)
    engine = scenario.simulation.engine
    terms = mass_and_bias_for(engine)
    built = []
    for part in parts:
        if part == "fl":
            built.append(FeedbackLinearization(arm, c.kp, c.kd, terms))
        elif part == "dafc":
            built.append(DecentralizedAdaptiveFuzzy(
                c.alpha, c.k1, c.k2, q_lyap, FuzzyBasis(c.dafc_scale.x, c.dafc_scale.dx, c.sigma, engine), c.y0, n_joints=n))
        else:
            built.append(FlexibilityCompensator(
                arm.drive.r, c.gamma, c.k1, c.k2, q_lyap,
                FuzzyBasis(c.compensator_scale.x, c.compensator_scale.dx, c.sigma, engine), c.f0))
    controller = built[0] if len(built) == 1 else Sum(tuple(built))
    r = scenario.reference
    if np.size(r.q0) not in (1, n) or np.size(r.q1) not in (1, n):
        raise InputError("reference.q0/q1", f"need 1 or {n} values")
    q0 = np.broadcast_to(np.asarray(r.q0, dtype=float), (n,))
    q1 = np.broadcast_to(np.asarray(r.q1, dtype=float), (n,))
    reference = Cubic(q0, q1, r.duration)
    if scenario.initial.q is not None and len(scenario.initial.q) != n:
        raise InputError("initial.q", f"needs {n} values, got {len(scenario.initial.q)}")
    return arm, controller, reference

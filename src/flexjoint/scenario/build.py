"""From scenario data to objects: the plant (with its payload), the controller built on its own
model (with the model error), the reference, and the plant-side conditions."""

from __future__ import annotations

import functools

import numpy as np

from ..util.errors import InputError


def _per_joint(value, n: int, field: str) -> np.ndarray:
    v = np.array(value, dtype=float).reshape(-1)
    if v.size not in (1, n):
        raise InputError(field, f"needs 1 or {n} values (one per joint), got {v.size}")
    return np.broadcast_to(v, (n,)).copy()


@functools.lru_cache(maxsize=16)
def _robot(path: str, stamp: tuple, base: str | None, tip: str | None, gravity: tuple):
    from ..model.urdf import load_urdf

    return load_urdf(path, base=base, tip=tip, gravity=gravity)


def _rigid_arm(scenario):
    from ..model.arm import Link, RigidArm

    spec = scenario.arm
    if spec.urdf is not None:
        from ..model.urdf import resolve

        file = resolve(spec.urdf)
        try:
            stat = file.stat()
            stamp = (stat.st_mtime_ns, stat.st_size)
        except OSError:
            stamp = ()
        return _robot(spec.urdf, stamp, spec.base, spec.tip, tuple(spec.gravity))
    links = tuple(
        Link(d=ls.d, a=ls.a, alpha=ls.alpha, mass=ls.mass, com=ls.com, inertia=ls.inertia, offset=ls.offset,
             name=f"arm.links.{i + 1}")
        for i, ls in enumerate(spec.links or ()))
    return RigidArm(links=links, gravity=spec.gravity, name=spec.preset or "custom")


def controller_model(scenario, arm):
    """The arm as the controller believes it: the plant without payload, scaled by
    ``model_error`` (masses, inertias, motor inertia J, stiffness K)."""
    from ..model.arm import FlexibleArm

    n = arm.n
    me = scenario.model_error
    rigid = arm.rigid.scaled(_per_joint(me.mass, n, "model_error.mass"), _per_joint(me.inertia, n, "model_error.inertia"))
    model = FlexibleArm(rigid, arm.drive)
    changes = {"J": arm.drive.J * _per_joint(me.J, n, "model_error.J"),
               "K": arm.drive.K * _per_joint(me.K, n, "model_error.K")}
    if arm.drive.electric:
        changes["R"] = arm.drive.R * _per_joint(me.R, n, "model_error.R")
    elif np.any(np.asarray(me.R) != 1.0):
        raise InputError("model_error.R", "needs an electric drive (drive.R, drive.L, drive.kb, drive.km)")
    return model.with_drive(**changes)


def build_controller(scenario, model):
    """The controller of ``scenario.controller`` on the controller's ``model``: each part of
    ``controller.kind`` configured by its own keys (:mod:`flexjoint.control.registry`)."""
    from ..control import Sum
    from ..control.registry import parts

    from ..control.base import output_of

    c = scenario.controller
    built = []
    for cls in parts(c.kind):
        part = cls.from_params(c, model, scenario.simulation.engine)
        if "current_v_max" in cls.Params.model_fields and getattr(c, "current_v_max", None) is None \
                and scenario.actuator.v_max is not None:  # the loop saturates at the supply
            part = cls(model, **{**{k: getattr(c, k) for k in cls.Params.model_fields if hasattr(c, k)},
                                 "current_v_max": scenario.actuator.v_max})
        built.append(part)
    controller = built[0] if len(built) == 1 else Sum(tuple(built))
    try:
        output = output_of(controller)
    except ValueError as exc:
        raise InputError("controller.kind", f"{c.kind!r}: {exc}") from None
    wanted = "voltage" if model.drive.electric else "torque"
    if output != wanted:
        hint = (f"add a current loop: kind = \"{c.kind}+current\"" if wanted == "voltage"
                else "a voltage law needs an electric drive (drive.R, drive.L, drive.kb, drive.km)")
        raise InputError("controller.kind", f"{c.kind!r} outputs motor {output}, but this drive takes motor {wanted}; "
                                            f"{hint}")
    return controller


def build(scenario):
    """Turn a scenario (:class:`flexjoint.scenario.schema.Scenario`) into ``(arm, controller,
    reference)`` objects; a validated scenario keeps the objects it was checked with.

    ``arm`` is the true plant (payload included); the controller is built on
    :func:`controller_model`. Model-level checks happen here (inertia definiteness, per-joint
    sizes); each failure is an :class:`~flexjoint.util.errors.InputError` naming the scenario field.
    """
    from ..model.arm import Drive, FlexibleArm
    from ..model.reference import make_reference

    if getattr(scenario, "_built", None) is not None:
        return scenario._built
    rigid = _rigid_arm(scenario)
    d = scenario.drive
    nominal = FlexibleArm(rigid, Drive(r=_gear_ratio(scenario, rigid), J=d.J, B=d.B, K=d.K, n=rigid.n,
                                       R=d.R, L=d.L, kb=d.kb, km=d.km, Fc=d.Fc,
                                       friction_velocity=d.friction_velocity))
    n = rigid.n
    p = scenario.payload
    arm = FlexibleArm(rigid.with_payload(p.mass, p.com, p.inertia), nominal.drive) if p.mass > 0 else nominal
    controller = build_controller(scenario, controller_model(scenario, nominal))
    r = scenario.reference
    reference = make_reference(r.kind, n, **r.params())
    if scenario.initial.q is not None and len(scenario.initial.q) != n:
        raise InputError("initial.q", f"needs {n} values, got {len(scenario.initial.q)}")
    _within_limits(scenario, rigid, reference)
    plant_conditions(scenario, n)
    return arm, controller, reference


def _gear_ratio(scenario, rigid):
    """``drive.r``, or for a robot file 1 / its transmission reductions."""
    if scenario.drive.r is not None:
        return scenario.drive.r
    if scenario.arm.urdf is None:
        raise InputError("drive.r", "is required: the gear ratio q = r theta, one value or one per joint")
    red = rigid.reductions
    if red is None or np.any(np.isnan(red)):
        missing = [ln.name for ln, v in zip(rigid.links, red if red is not None else [np.nan] * rigid.n)
                   if np.isnan(v)]
        raise InputError("drive.r", f"{scenario.arm.urdf} gives no <transmission> reduction for {', '.join(missing)}; "
                                    "set drive.r (q = r theta, e.g. 0.01 for 100:1)")
    return 1.0 / red


def _within_limits(scenario, rigid, reference) -> None:
    """The reference (sampled over the run) and the initial angles stay inside the joint limits."""
    lower, upper = rigid.limits.lower, rigid.limits.upper
    if not (np.any(np.isfinite(lower)) or np.any(np.isfinite(upper))):
        return
    t = np.linspace(0.0, scenario.simulation.t_final, 201)
    q = np.array([reference.derivatives(ti, 0)[0] for ti in t])
    checks = [("reference", q)]
    if scenario.initial.q is not None:
        checks.append(("initial.q", np.asarray(scenario.initial.q, dtype=float)[None, :]))
    for field, values in checks:
        low, high = values.min(axis=0), values.max(axis=0)
        for i in range(rigid.n):
            if low[i] < lower[i] - 1e-12 or high[i] > upper[i] + 1e-12:
                raise InputError(field, f"joint {i + 1} ({rigid.links[i].name}) goes over [{low[i]:.4g}, "
                                        f"{high[i]:.4g}] rad, outside its limits [{lower[i]:.4g}, {upper[i]:.4g}] "
                                        f"rad from {scenario.arm.urdf}; keep q0/q1 inside them")


def plant_conditions(scenario, n: int) -> dict:
    """Keyword arguments of :func:`flexjoint.engine.simulate.simulate_closed_loop` for the scenario's
    disturbance, measurement noise and torque limits (empty for the paper's ideal conditions)."""
    from ..model.conditions import Disturbance, MeasurementNoise

    out: dict = {}
    dist = scenario.disturbance
    if dist.kind != "none":
        out["disturbance"] = Disturbance(dist.kind, _per_joint(dist.amplitude, n, "disturbance.amplitude"),
                                         dist.start, dist.frequency, dist.phase)
    noise = scenario.noise
    if noise.active:
        std = np.concatenate([_per_joint(getattr(noise, k), n, f"noise.{k}") for k in ("q", "dq", "theta", "dtheta")])
        out["noise"] = MeasurementNoise(std, noise.seed)
    if scenario.actuator.tau_max is not None:
        out["tau_max"] = _per_joint(scenario.actuator.tau_max, n, "actuator.tau_max")
    if scenario.actuator.v_max is not None:
        out["v_max"] = _per_joint(scenario.actuator.v_max, n, "actuator.v_max")
    electric = scenario.drive.R is not None
    if "tau_max" in out and electric:
        raise InputError("actuator.tau_max", "this drive takes the motor voltage (drive.R, L, kb, km): limit it with "
                                             "actuator.v_max")
    if "v_max" in out and not electric:
        raise InputError("actuator.v_max", "needs an electric drive: set drive.R, drive.L, drive.kb and drive.km")
    return out

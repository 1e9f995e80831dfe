"""A PI current loop under any torque law: the torque laws on an electrically driven arm.

An electric drive (:class:`~flexjoint.model.arm.Drive` with R, L, kb, km) takes the motor voltage.
A torque law (eq. (17), the compensator, sp, pbc, ...) asks for a motor torque tau*; this stage
turns it into the voltage that makes the armature current follow i* = tau* / km:

    v = R i* + kb theta' + kp (i* - i) + ki w,    w' = i* - i,

feedforward of the circuit's resistive drop and back-EMF plus PI feedback of the current error.
With L > 0 the current error obeys L e' = -(R + kp) e - ki w (for the exact R, kb): it decays
with time constant about L / (R + kp). With L = 0 the current follows the voltage at once and
the feedforward alone gives i = i* (no feedback, no state growth).

The voltage is clipped to the supply, ``current_v_max`` (by default the scenario's
``actuator.v_max``), with conditional-integration anti-windup: w stops integrating while the
voltage is clipped and the error pushes further into the limit. Used as the last part of a
kind, ``"fl+compensator+current"``.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from .law import Law, LawParams, PerJointNonNeg, PerJointPositive


class CurrentLoopParams(LawParams):
    current_kp: PerJointNonNeg = Field(default=10.0, description="proportional gain of the current loop, V/A")
    current_ki: PerJointNonNeg = Field(default=2000.0, description="integral gain of the current loop, V/(A s)")
    current_v_max: PerJointPositive | None = Field(default=None, description="supply limit the loop saturates at, "
                                                                             "V (default actuator.v_max)")


class CurrentLoop(Law):
    """PI current control turning the torque of the parts before it into motor voltage."""

    kind = "current"
    Params = CurrentLoopParams
    state = {"current_integral": 1}
    complete = False
    decentralized = True
    output = "voltage"
    wraps = True

    def prepare(self, params, model):
        if not model.drive.electric:
            from ..util.errors import InputError

            raise InputError("controller.kind", "+current needs an electric drive: set drive.R, drive.L, drive.kb "
                                                "and drive.km")
        limit = np.inf if params.current_v_max is None else params.current_v_max
        return {"v_limit": np.broadcast_to(np.asarray(limit, dtype=float), (model.n,)).copy()}

    def law(self, t, y, ref, p, m, z, u_in):
        e = m.electric
        i_ref = u_in / e.km
        feedforward = e.R * i_ref + e.kb * y.dtheta
        if y.i is None:  # quasi-static circuit: R i = v - kb theta', so the feedforward gives i = i*
            return np.clip(feedforward, -p.v_limit, p.v_limit), 0.0 * z
        error = i_ref - y.i
        wanted = feedforward + p.current_kp * error + p.current_ki * z
        v = np.clip(wanted, -p.v_limit, p.v_limit)
        clipped = (v != wanted) & (error * wanted > 0.0)
        return v, np.where(clipped, 0.0, error)

"""Fateh's voltage control strategy, in the form this project can justify.

Source: M. M. Fateh, "On the voltage-based control of robot manipulators", Int. J. Control,
Automation, and Systems 6(5), 2008, pp. 702-712. Only its first page could be read here: it
states the idea (feedback linearisation of the motors' electrical equations, cancelling the
current terms that carry the manipulator's dynamics, so the law is free of the manipulator's
model) but not the law's equations. The form below is the one commonly quoted for it, derived
here in full for the Spong plant (4)-(5) with the armature circuit L i' + R i + kb theta' = v.

Let the motor follow the velocity that would close the link error on a rigid joint (q = r theta):

    theta'_d = (q'_ref + kp (q_ref - q)) / r,
    v = R i + kb theta'_d.                                                           (V1)

Then the circuit gives L i' = kb (theta'_d - theta'): the current integrates the motor's
velocity error, and the rotor, J theta'' = km i - B theta' - r K (r theta - q), is pushed to
theta'_d through the electromechanical loop of natural frequency sqrt(km kb / (L J)). On a rigid
joint and with L -> 0 this is e' = -kp e (e = q_ref - q), free of the arm's model, as claimed.

Stability (derived here for a rigid joint, q = r theta): on the motor side the joint carries
J_m = J + r^2 D_jj(q), the rotor plus the link inertia reflected through the gear. The inner loop
theta' -> theta'_d is kb km / (L J_m s^2 + L B s + kb km), a resonance at
w_e = sqrt(km kb / (L J_m)) damped only by the rotor's B (zeta = B / (2 J_m w_e)); the position
loop closes kp w_e^2 / (s (s^2 + (B/J_m) s + w_e^2)) around it, which is stable only for

    kp < B / J_m                                                                      (V2)

(Routh on s^3 + (B/J_m) s^2 + w_e^2 s + kp w_e^2). On the paper arm with its assumed motors
(J = 2e-4 kg m^2, B = 1e-3 N m s/rad, r = 0.04) B / J_m is 0.04 /s on joints 1-2 and 0.35 /s
on joint 3 at q = 0: the law tolerates only a very slow position loop and leans on the velocity
feedforward q'_ref. The default ``vc_kp`` is 0.03 /s; above the bound the loop rings
(docs/electric.md: at 2 /s the flexible arm settles into an oscillation held by the 40 V
supply; at 20 /s it diverges).

With L = 0 the law is not a law: R i = v - kb theta' turns (V1) into the constraint
theta' = theta'_d and leaves v undetermined. The closed loop is then the singular (descriptor)
system E x' = A x + B u with E singular that the critique in the Int. J. Advanced Robotic
Systems (doi 10.5772/53894) analyses; flexjoint refuses the law on a quasi-static circuit. For
L > 0 the loop is an ordinary ODE, but its electromechanical mode grows stiff as L -> 0 (its
frequency ~ 1/sqrt(L)), the same singularity approached.
"""

from __future__ import annotations

from pydantic import Field

from ..util.errors import InputError
from .law import Law, LawParams, PerJointPositive


class VoltageParams(LawParams):
    vc_kp: PerJointPositive = Field(default=0.03, description="link position gain of the velocity demand, 1/s "
                                                              "(stable below B / J_m, eq. (V2) of the module)")


class VoltageControl(Law):
    """Fateh's voltage control strategy, law (V1) of the module docstring."""

    kind = "voltage"
    Params = VoltageParams
    decentralized = True
    output = "voltage"

    def prepare(self, params, model):
        d = model.drive
        if not d.electric:
            raise InputError("controller.kind", "the voltage control strategy needs an electric drive: set drive.R, "
                                                "drive.L, drive.kb and drive.km")
        if not d.inductive:
            raise InputError("drive.L", "the voltage control strategy is singular on a quasi-static circuit (L = 0): "
                                        "its closed loop is a descriptor system with a singular E (IJARS, doi "
                                        "10.5772/53894); give drive.L > 0, or use a torque law + current")
        return {}

    def law(self, t, y, ref, p, m, z):
        e = m.electric
        motor_rate = (ref.dq + p.vc_kp * (ref.q - y.q)) / m.r
        return e.R * y.i + e.kb * motor_rate

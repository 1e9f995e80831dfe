"""A linear design on the flexible plant, run on the nonlinear one (docs/controllers.md).

1. ``flexjoint.model.linear.linearize`` gives the paper arm's plant (4)-(5) about the equilibrium at
   the target pose (springs holding gravity) as a python-control ``StateSpace``.
2. ``control.lqr`` designs a state-feedback gain on it.
3. That gain runs in flexjoint as a user-written controller (:class:`LQR`, the Law protocol of
   docs/custom-controllers.md), compiled like the built-in laws, on the nonlinear plant, moving
   from q = 0 to the target along a septic rest-to-rest reference, beside Spong's singular
   perturbation law ``sp``.

Run: ``python docs/examples/lqr_vs_sp.py`` (needs ``pip install control``).
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from flexjoint.control import CompositeSingularPerturbation, Law, LawParams
from flexjoint.model.linear import linearize
from flexjoint.model.plant import rest_state
from flexjoint.model.presets import paper_arm
from flexjoint.model.reference import Septic
from flexjoint.engine.simulate import RK4, simulate_closed_loop

TARGET = np.array([0.6, 0.5, 0.4])


class LQR(Law):
    """u = r G(q_ref) - F (x - x_ref): the LQR gain F about the equilibrium x_ref of the
    reference's pose (springs holding gravity), plus the torque that holds it."""

    class Params(LawParams):
        gain: list[list[float]] = Field(description="state-feedback gain F (n x 4n), N m per state unit")

    def law(self, t, y, ref, p, m, z):
        g = m.gravity(ref.q)
        x = np.concatenate([y.q, y.dq, y.theta, y.dtheta])
        x_ref = np.concatenate([ref.q, ref.dq, (ref.q + g / m.K) / m.r, ref.dq / m.r])
        dx = x - x_ref
        n = len(ref.q)
        return np.array([m.r[i] * g[i] - sum(p.gain[i, j] * dx[j] for j in range(4 * n)) for i in range(n)])


def design(arm, q_target, q_weight: float = 1e4, r_weight: float = 1.0):
    """The LQR gain on the linearisation at ``q_target``: cost q_weight |q|^2 + r_weight |u|^2."""
    import control

    sys = linearize(arm, q_target)
    n = arm.n
    weights = np.zeros(4 * n)
    weights[:n] = q_weight
    gain, _, poles = control.lqr(sys, np.diag(weights), r_weight * np.eye(n))
    return np.asarray(gain), poles


def main(t_final: float = 3.0) -> dict:
    arm = paper_arm()
    gain, poles = design(arm, TARGET)
    ref = Septic(q0=0.0, q1=TARGET, duration=2.0)
    x0 = rest_state(arm, np.zeros(3), preload=True)
    out = {}
    for name, ctrl in (("lqr", LQR(arm, gain=gain.tolist())),
                       ("sp", CompositeSingularPerturbation(arm, kp=200.0, kd=5.0, kv=20.0))):
        res = simulate_closed_loop(arm, ctrl, ref, t_final=t_final, solver=RK4(2.5e-4), x0=x0)
        out[name] = res
        print(f"{name:4s} {res.status}  MISE {res.metrics['mise']:.3e} rad^2  max|e| {np.abs(res.e).max():.3e} rad  "
              f"max|tau_m| {np.abs(res.tau).max():.2f} N m  ({res.meta['loop']} loop)")
    print(f"closed-loop LQR poles (linear model): slowest {np.abs(poles.real).min():.3g} /s, "
          f"fastest {np.abs(poles).max():.4g} rad/s")
    return out


if __name__ == "__main__":
    main()

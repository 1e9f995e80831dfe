"""Per-step cost: MuJoCo's ``mj_step`` (RK4) on the paper arm's MJCF against flexjoint's compiled
closed loop, all timed in this process.

MuJoCo, on the MJCF of :func:`flexjoint.model.mjcf.to_mjcf` (paper-sim1's arm and drives, RK4,
dt = 2.5e-4 s), after a warm-up:

- ``mj_step`` alone: ``mj_step(m, d, nstep=N)`` (the loop in C) with a constant motor torque
  (the one that holds the arm at rest); the same through a Python ``for`` loop, one binding call
  per step; and ``mj_forward`` alone, one right-hand-side evaluation (MuJoCo's RK4 makes four:
  ``mj_forward`` plus three ``mj_forwardSkip`` stages), to show that the RK4 step is about four
  evaluations' work, like flexjoint's;
- two *user loops*, paper-sim1's reference tracked by feedback linearization, eq. (17)
  (Kp = 200, Kd = 5), written in Python on MuJoCo's own D = ``mj_fullM`` and C q' + G =
  ``qfrc_bias``: (i) control held over each step (zero-order hold; ``mj_fwdPosition`` +
  ``mj_fwdVelocity`` refresh D and h before the law, then ``mj_step``); (ii) control evaluated
  at every RK4 stage through ``mjcb_control``, which is what flexjoint does.

flexjoint: :func:`flexjoint.scenario.api.simulate` on ``paper-sim1`` (engine ``fast``: RK4 loop, plant,
controller (17) + compensator (18), adaptive law (35), reference and recording compiled together
in :mod:`flexjoint.engine.fused`), after a warm-up call that compiles; the api call's wall time (and the
loop's own, ``meta["wall_time"]``) over the number of RK4 steps, once with the specialised loop
(:mod:`flexjoint.engine.specialised`) and once with the general one. ``paper-sim1-nocomp`` (eq. (17)
alone, the user loops' law) is timed too.

Run: ``python benchmarks/bench_mujoco_step.py [--steps 100000] [--horizon 2] [--repeat 3]``.
Needs MuJoCo (``pip install mujoco``, in the test extra).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from flexjoint import build
from flexjoint import load_scenario
from flexjoint import simulate
from flexjoint.model.dynamics import gravity
from flexjoint.model.mjcf import to_mjcf
from flexjoint.model.plant import rest_state


def _best(fn, repeat: int) -> float:
    """Smallest wall time of ``repeat`` calls of ``fn()``, s."""
    walls = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        walls.append(time.perf_counter() - start)
    return min(walls)


class MujocoArm:
    """The paper-sim1 arm in MuJoCo, reset to rest at q_ref(0) with the springs preloaded."""

    def __init__(self, scenario, integrator: str = "RK4") -> None:
        import mujoco

        self.mj = mujoco
        self.arm = build(scenario)[0]
        self.dt = scenario.simulation.dt
        self.model = mujoco.MjModel.from_xml_string(to_mjcf(self.arm, timestep=self.dt, integrator=integrator))
        self.data = mujoco.MjData(self.model)
        self.n = self.arm.n
        self.hold = self.arm.drive.r * gravity(self.arm.rigid, np.zeros(self.n))  # u that keeps x0 at rest

    def reset(self) -> None:
        n, x0 = self.n, rest_state(self.arm, np.zeros(self.n), preload=True)
        self.mj.mj_resetData(self.model, self.data)
        self.data.qpos[:] = np.concatenate((x0[:n], x0[2 * n:3 * n]))  # qpos = [q, theta]
        self.data.qvel[:] = np.concatenate((x0[n:2 * n], x0[3 * n:]))
        self.data.ctrl[:] = self.hold


def paper_reference(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """q_ref, q_ref', q_ref'' of eq. (63) on every joint (0 -> pi/2 over 20 s)."""
    s = min(t, 20.0)
    a, b = 3 * np.pi / 800, np.pi / 8000
    return (np.full(3, a * s**2 - b * s**3), np.full(3, 2 * a * s - 3 * b * s**2), np.full(3, 2 * a - 6 * b * s))


def feedback_linearization(sim: MujocoArm, kp: float = 200.0, kd: float = 5.0):
    """Eq. (17) on MuJoCo's current D (``mj_fullM``) and h (``qfrc_bias``): returns ``law(t)``,
    which writes the motor torques into ``data.ctrl`` and returns them."""
    mj, model, data, n = sim.mj, sim.model, sim.data, sim.n
    d = sim.arm.drive
    r, jm, bm = d.r, d.J, d.B
    full = np.zeros((model.nv, model.nv))
    try:  # MuJoCo 4 takes data, MuJoCo 3 data.qM
        mj.mj_fullM(model, data, full)
        full_m = mj.mj_fullM
    except TypeError:
        def full_m(m, d, dst):
            mj.mj_fullM(m, dst, d.qM)

    def law(t: float) -> np.ndarray:
        full_m(model, data, full)
        q, dq = data.qpos[:n], data.qvel[:n]
        qr, dqr, ddqr = paper_reference(t)
        v = ddqr + kd * (dqr - dq) + kp * (qr - q)
        u = r * (full[:n, :n] @ v + data.qfrc_bias[:n]) + jm / r * v + bm / r * dq
        data.ctrl[:] = u
        return u

    return law


def time_mujoco(scenario, steps: int, horizon: float, repeat: int) -> dict:
    sim = MujocoArm(scenario)
    mj, model, data = sim.mj, sim.model, sim.data
    out = {}

    sim.reset()
    mj.mj_step(model, data, nstep=1000)  # warm-up
    sim.reset()
    out["step_c"] = _best(lambda: mj.mj_step(model, data, nstep=steps), repeat) / steps

    def python_loop() -> None:
        for _ in range(steps):
            mj.mj_step(model, data)

    sim.reset()
    out["step_py"] = _best(python_loop, repeat) / steps

    def forward_loop() -> None:
        for _ in range(steps):
            mj.mj_forward(model, data)

    sim.reset()
    out["forward_py"] = _best(forward_loop, repeat) / steps

    euler = MujocoArm(scenario, integrator="Euler")
    euler.reset()
    out["euler_step_c"] = _best(lambda: mj.mj_step(euler.model, euler.data, nstep=steps), repeat) / steps

    # user loop (i): zero-order hold, D and h refreshed at the start of each step
    n_user = int(round(horizon / sim.dt))
    law = feedback_linearization(sim)

    def user_zoh() -> None:
        sim.reset()
        for k in range(n_user):
            mj.mj_fwdPosition(model, data)
            mj.mj_fwdVelocity(model, data)
            law(k * sim.dt)
            mj.mj_step(model, data)

    user_zoh()
    out["zoh_err"] = float(np.abs(paper_reference(data.time)[0] - data.qpos[:sim.n]).max())
    out["user_zoh"] = _best(user_zoh, repeat) / n_user

    # user loop (ii): the law at every RK4 stage, through the control callback
    def callback(m, d) -> None:
        law(d.time)

    def user_stage() -> None:
        sim.reset()
        mj.mj_step(model, data, nstep=n_user)

    mj.set_mjcb_control(callback)
    try:
        user_stage()
        out["stage_err"] = float(np.abs(paper_reference(data.time)[0] - data.qpos[:sim.n]).max())
        out["user_stage"] = _best(user_stage, repeat) / n_user
    finally:
        mj.set_mjcb_control(None)
    out["user_steps"] = n_user
    return out


def time_flexjoint(name: str, horizon: float, repeat: int, code: str) -> dict:
    # both codes are timed: FLEXJOINT_SPECIALISE chooses
    os.environ["FLEXJOINT_SPECIALISE"] = "always" if code == "specialised" else "never"
    try:
        return _time_flexjoint(name, horizon, repeat)
    finally:
        del os.environ["FLEXJOINT_SPECIALISE"]


def _time_flexjoint(name: str, horizon: float, repeat: int) -> dict:
    start = time.perf_counter()
    simulate(load_scenario(name, {"simulation.t_final": 0.01}))
    compile_wall = time.perf_counter() - start
    best = None
    for _ in range(repeat):
        start = time.perf_counter()
        result = simulate(load_scenario(name, {"simulation.t_final": horizon}))
        wall = time.perf_counter() - start
        if best is None or wall < best[0]:
            best = (wall, result)
    wall, result = best
    steps = result.meta["steps"]
    return {"compile": compile_wall, "step": wall / steps, "loop_step": result.meta["wall_time"] / steps,
            "steps": steps, "loop": result.meta["code"], "max_err": float(np.abs(result.q_ref - result.q).max()),
            "status": result.status}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100_000, help="mj_step calls per timing (tight loops)")
    ap.add_argument("--horizon", type=float, default=2.0, help="s simulated by flexjoint and the user loops")
    ap.add_argument("--repeat", type=int, default=3, help="timings per figure; the best is reported")
    args = ap.parse_args()

    import mujoco

    scenario = load_scenario("paper-sim1")
    dt = scenario.simulation.dt
    us = 1e6
    m = time_mujoco(scenario, args.steps, args.horizon, args.repeat)
    runs = [(f"{name} ({label})", time_flexjoint(name, args.horizon, args.repeat, code))
            for name, label in (("paper-sim1", "eq. 17 + compensator 18 + adaptive law 35"),
                                ("paper-sim1-nocomp", "eq. 17 alone"))
            for code in ("specialised", "general")]

    print(f"paper arm, dt = {dt:g} s, MuJoCo {mujoco.__version__}, best of {args.repeat}")
    print(f"MuJoCo mj_step (RK4), {args.steps} steps after warm-up, constant ctrl:")
    print(f"  mj_step(m, d, nstep=N), loop in C:   {m['step_c'] * us:7.2f} us per step")
    print(f"  mj_step(m, d) in a Python loop:      {m['step_py'] * us:7.2f} us per step")
    print(f"  mj_forward in a Python loop:         {m['forward_py'] * us:7.2f} us per call "
          f"(mj_step RK4 / mj_forward = {m['step_py'] / m['forward_py']:.2f}; Euler mj_step, C loop: "
          f"{m['euler_step_c'] * us:.2f} us, RK4 / Euler = {m['step_c'] / m['euler_step_c']:.2f})")
    print("  MuJoCo's RK4 is 4 stages (mj_forward + 3 mj_forwardSkip) per step, the same 4 right-hand-side "
          "evaluations as flexjoint's RK4")
    print(f"MuJoCo user loops, eq. (17) in Python on mj_fullM + qfrc_bias, {m['user_steps']} steps ({args.horizon:g} s):")
    print(f"  control per step (ZOH, mj_fwdPosition + mj_fwdVelocity + law + mj_step): {m['user_zoh'] * us:7.2f} us "
          f"per step  (|e(T)| {m['zoh_err']:.3e} rad)")
    print(f"  control per RK4 stage (mjcb_control):                                  {m['user_stage'] * us:7.2f} us "
          f"per step  (|e(T)| {m['stage_err']:.3e} rad)")
    for label, r in runs:
        print(f"flexjoint api.simulate {label}, engine fast ({r['loop']} loop), {r['steps']} RK4 steps "
              f"({args.horizon:g} s), first call (compile + 0.01 s) {r['compile']:.2f} s:")
        print(f"  api call:  {r['step'] * us:7.2f} us per step ({r['step'] / 4 * us:.2f} us per RHS evaluation); "
              f"loop only (meta wall_time): {r['loop_step'] * us:.2f} us per step; max |e| over the run {r['max_err']:.3e} rad, "
              f"{r['status']}")
        print(f"  ratio flexjoint / mj_step (C loop): {r['step'] / m['step_c']:.2f} (api call), "
              f"{r['loop_step'] / m['step_c']:.2f} (loop only); flexjoint / user loop per RK4 stage: "
              f"{r['step'] / m['user_stage']:.3f}, per step (ZOH): {r['step'] / m['user_zoh']:.3f}")
    print("  (flexjoint's figures include the controller, reference, adaptive law and output recording; "
          "mj_step's have no controller)")


if __name__ == "__main__":
    main()

"""paper-sim1 (20 s simulated at its default dt): flexjoint's engines against a competent
user's script, all timed in this process.

- ``fast``: flexjoint's default engine (the compiled loop of ``flexjoint.engine.fused``), compilation
  and warm-up timed separately;
- ``reference``: the NumPy path (timed over a shorter horizon and reported per simulated second);
- ``user script``: scipy ``solve_ivp`` (RK45, rtol 1e-6, atol 1e-8, max_step = dt) on the same
  plant, with Pinocchio's M, C, g (``crba``, ``computeCoriolisMatrix``,
  ``computeGeneralizedGravity``) and the same controller, eq. (17) + (18)/(35), written the way a
  user would, in NumPy. Needs Pinocchio (``pip install pin``, in the test extra).

Run: ``python benchmarks/bench_paper_sim1.py [--reference-horizon 2]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from flexjoint import load_scenario
from flexjoint import simulate
from flexjoint.control.fuzzy import basis
from flexjoint.model.presets import paper_arm

TARGET_WALL = 0.1  # s for the 20 s of paper-sim1 (issue 4)


def _timed(overrides: dict) -> tuple[float, object]:
    start = time.perf_counter()
    result = simulate(load_scenario("paper-sim1", overrides))
    return time.perf_counter() - start, result


def user_script(t_final: float, dt: float) -> tuple[float, float]:
    """A competent user's closed loop: solve_ivp + Pinocchio + NumPy controller. Returns
    (wall seconds, MISE)."""
    import pinocchio as pin

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from pinocchio_oracle import to_pinocchio

    arm = paper_arm()
    model = to_pinocchio(arm.rigid)
    data = model.createData()
    r, big_j, big_b, big_k = arm.drive.r, arm.drive.J, arm.drive.B, arm.drive.K
    kp, kd, gamma = 200.0, 5.0, np.array([100.0, 10.0, 10.0])
    p01, p11 = 0.0025, 0.1005  # P of eq. (32) for k1 = 5, k2 = 200, Q = I

    def terms(q, dq):
        m = pin.crba(model, data, q)
        m = np.triu(m) + np.triu(m, 1).T
        c = pin.computeCoriolisMatrix(model, data, q, dq)
        g = pin.computeGeneralizedGravity(model, data, q)
        return m, c @ dq + g

    def reference(t):
        s = min(t, 20.0)
        a, b = 3 * np.pi / 800, np.pi / 8000
        return (np.full(3, a * s**2 - b * s**3), np.full(3, 2 * a * s - 3 * b * s**2), np.full(3, 2 * a - 6 * b * s))

    def rhs(t, x):
        q, dq, th, dth, w = x[:3], x[3:6], x[6:9], x[9:12], x[12:].reshape(3, 9)
        qr, dqr, ddqr = reference(t)
        m, h = terms(q, dq)
        v = ddqr + kd * (dqr - dq) + kp * (qr - q)
        u = r * (m @ v + h) + big_j / r * v + big_b / r * dq
        delta, ddelta = th - q / r, dth - dq / r
        psi = basis(delta, ddelta)
        u = u + np.sum(w * psi, axis=1)
        dw = -(gamma * (delta * p01 + ddelta * p11))[:, None] * psi
        spring = big_k * (r * th - q)
        ddq = np.linalg.solve(m, spring - h)
        ddth = (u - big_b * dth - r * spring) / big_j
        return np.concatenate((dq, ddq, dth, ddth, dw.reshape(-1)))

    from scipy.integrate import solve_ivp

    x0 = np.zeros(12 + 27)
    grid = np.arange(0.0, t_final + 0.5e-3, 1e-3)
    start = time.perf_counter()
    sol = solve_ivp(rhs, (0.0, t_final), x0, method="RK45", rtol=1e-6, atol=1e-8, max_step=dt, t_eval=grid)
    wall = time.perf_counter() - start
    e = np.array([reference(t)[0] for t in sol.t]) - sol.y[:3].T
    return wall, float(np.trapezoid(np.sum(e**2, axis=1), sol.t) / sol.t[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reference-horizon", type=float, default=2.0, help="s simulated by the slow paths")
    args = ap.parse_args()
    horizon = args.reference_horizon
    sc = load_scenario("paper-sim1")
    t_final, dt = sc.simulation.t_final, sc.simulation.dt

    # the 20 s run takes the specialised code (flexjoint.engine.specialised, auto mode); the warm-up call
    # compiles (or loads) that code
    compile_wall, _ = _timed({"simulation.t_final": 0.5})
    runs = [_timed({}) for _ in range(3)]
    fast_wall, fast = min(runs, key=lambda r: r[0])
    per_step = fast.meta["wall_time"] / fast.meta["steps"] * 1e6
    os.environ["FLEXJOINT_SPECIALISE"] = "never"
    try:
        _timed({"simulation.t_final": 0.01})
        general_wall, general = min((_timed({}) for _ in range(3)), key=lambda r: r[0])
    finally:
        del os.environ["FLEXJOINT_SPECIALISE"]
    ref_wall, ref = _timed({"simulation.engine": "reference", "simulation.t_final": horizon})
    ref_per_s = ref_wall / horizon
    fast_per_s = fast_wall / t_final
    print(f"paper-sim1: {t_final:g} s simulated, dt = {dt:g} s, {fast.meta['steps']} RK4 steps")
    print(f"  compile + warm-up (first call, {0.5:g} s simulated): {compile_wall:.2f} s")
    print(f"  fast ({fast.meta['code']} loop): {fast_wall:8.3f} s wall  ({t_final / fast_wall:7.1f}x real time, "
          f"{per_step:.2f} us per step, MISE {fast.metrics['mise']:.4e}; best of 3: "
          f"{', '.join(f'{w:.3f}' for w, _ in runs)} s)  target {TARGET_WALL} s: "
          f"{'met' if fast_wall <= TARGET_WALL else f'missed by {fast_wall / TARGET_WALL:.1f}x'}")
    print(f"  fast, general loop (FLEXJOINT_SPECIALISE=never): {general_wall:.3f} s wall, MISE "
          f"{general.metrics['mise']:.4e} (relative difference {abs(general.metrics['mise'] / fast.metrics['mise'] - 1):.1e}); "
          f"the specialised loop is {general_wall / fast_wall:.2f}x faster")
    print(f"  reference (NumPy):      {ref_per_s * t_final:8.3f} s wall for 20 s (measured over {horizon:g} s)  "
          f"fast is {ref_per_s / fast_per_s:.1f}x faster (target >= 50x)")
    try:
        user_wall, user_mise = user_script(horizon, dt)
    except ImportError:
        print("  user script: Pinocchio not installed (pip install pin); skipped")
        return
    user_per_s = user_wall / horizon
    print(f"  user script (solve_ivp + Pinocchio): {user_per_s * t_final:8.3f} s wall for 20 s (measured over "
          f"{horizon:g} s, MISE there {user_mise:.3e} vs flexjoint {ref.metrics['mise']:.3e})  "
          f"fast is {user_per_s / fast_per_s:.1f}x faster (target >= 20x)")


if __name__ == "__main__":
    main()

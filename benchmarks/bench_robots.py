"""Arms of 2, 3, 6 and 7 joints: flexjoint's compiled closed loop per RK4 step against MuJoCo's
``mj_step`` (RK4) on the same exported flexible model, a 1,000-run metrics-only batch of the
7-joint scenario against the 3-joint one, and the compile time of a new 7-joint structure. All
figures are ratios measured in this one process (absolute speed drifts 3-4x on this machine).

Arms: the planar two-link preset (2), the paper's arm (3), the UR5 (6) and the Franka Panda (7),
the last two from the URDF files of example-robot-data (``pip install -e '.[robots]'``).
Every arm gets the same drive (r = 0.01, J = 4e-5 kg m^2, B = 1e-4 N m s/rad, K = 7000 N m/rad)
and a 2 s cubic move of 0.3 rad on every joint from a rest pose inside the joint limits.

- per step: ``simulate_closed_loop`` (compiled loop: plant, controller, reference, recorder) on
  2 s at dt = 2.5e-4 s, best of ``--repeat``, wall time of the loop (``meta["wall_time"]``) over
  the steps; with feedback linearization (17) alone and with (17) + the compensator (18)/(35).
  MuJoCo: ``mj_step(m, d, nstep=N)`` (its loop in C) on ``to_mjcf`` of the same arm, a constant
  torque; the three loops timed in turn in each of ``--repeat`` rounds, best of each. Target
  (issue 24): flexjoint <= 0.25 of ``mj_step`` at 7 joints, from 0.41.
- batch: ``run_batch`` of ``--runs`` variants (K x U(0.8, 1.2)) of ``panda-elastic`` and of
  ``paper-sim1``, both over 1 s, warm (compiled before timing), timed in turn in each of
  ``--repeat`` rounds; best runs/s of each and their ratio. Target (issue 24): >= 0.35, from 0.11.
- compile: ``panda-elastic`` in a fresh cache folder, in a child process: wall time of the
  first run minus that of the second (the generated module's compile), and the module's size.

Run: ``python benchmarks/bench_robots.py [--repeat 3] [--runs 1000]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from flexjoint import load_scenario, presets
from flexjoint.scenario.batch import run_batch
from flexjoint.control import FeedbackLinearization, FlexibilityCompensator
from flexjoint.control.fuzzy import FuzzyBasis
from flexjoint.model.kernels import mass_and_bias
from flexjoint.model.mjcf import realisable_inertias, to_mjcf
from flexjoint.model.arm import Drive, FlexibleArm
from flexjoint.model.plant import rest_state
from flexjoint.model.reference import Cubic
from flexjoint.engine.simulate import RK4, simulate_closed_loop
from flexjoint.model.urdf import load_urdf

DT = 2.5e-4
HORIZON = 2.0
#: Issue 24's targets at 7 joints, with the figures measured before it: a single run (the worse
#: of FL and FL + compensator) per step against ``mj_step``, and the batch's runs/s against
#: paper-sim1's in the same process. (Issue 14 had asked <= 0.5 per step.)
TARGET_STEP, BEFORE_STEP = 0.25, 0.41
TARGET_BATCH, BEFORE_BATCH = 0.35, 0.11


def arms() -> dict[str, tuple]:
    """name -> (rigid arm, rest pose)."""
    panda = load_urdf("example-robot-data:panda_description/urdf/panda.urdf", tip="panda_hand")
    ur5 = load_urdf("example-robot-data:ur_description/urdf/ur5_robot.urdf", tip="tool0")
    return {
        "planar-two-link (2)": (presets.planar_two_link(), np.zeros(2)),
        "paper arm (3)": (presets.paper_rigid_arm(), np.zeros(3)),
        "UR5 (6)": (ur5, np.array([0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0])),
        "Panda (7)": (panda, np.array([0.0, -0.7854, 0.0, -2.3562, 0.0, 1.5708, 0.7854])),
    }


def per_step(rigid, q0: np.ndarray, repeat: int) -> dict[str, float]:
    """Seconds per RK4 step of each loop and of ``mj_step``, best of ``repeat``; the three are
    timed in turn within each repeat, so a drift of the machine's speed moves them together."""
    import mujoco

    n = rigid.n
    arm = realisable_inertias(FlexibleArm(rigid, Drive(n=n, r=0.01, J=4e-5, B=1e-4, K=7000.0)))
    ref = Cubic(q0=q0, q1=q0 + 0.3, duration=HORIZON)
    x0 = rest_state(arm, q0, preload=True)
    steps = int(round(HORIZON / DT))
    loops = {}
    for label, with_comp in (("FL", False), ("FL+comp", True)):
        ctrl = FeedbackLinearization(arm, 200.0, 5.0, mass_and_bias)
        if with_comp:
            ctrl = ctrl + FlexibilityCompensator(arm.drive.r, np.full(n, 10.0), fuzzy=FuzzyBasis(engine="fast"))
        simulate_closed_loop(arm, ctrl, ref, t_final=0.01, solver=RK4(DT), x0=x0)  # compile / load
        loops[label] = ctrl
    model = mujoco.MjModel.from_xml_string(to_mjcf(arm, timestep=DT))
    data = mujoco.MjData(model)

    def mj_run() -> float:
        mujoco.mj_resetData(model, data)
        data.qpos[:] = np.concatenate((x0[:n], x0[2 * n:3 * n]))
        start = time.perf_counter()
        mujoco.mj_step(model, data, nstep=steps)
        return time.perf_counter() - start

    mj_run()
    walls: dict[str, list[float]] = {"FL": [], "FL+comp": [], "mj_step": []}
    out = {}
    for _ in range(repeat):
        for label, ctrl in loops.items():
            res = simulate_closed_loop(arm, ctrl, ref, t_final=HORIZON, solver=RK4(DT), x0=x0)
            assert res.status == "ok", res.status
            walls[label].append(res.meta["wall_time"])
            out[f"{label} code"] = res.meta["code"]
        walls["mj_step"].append(mj_run())
    out.update({label: min(w) / steps for label, w in walls.items()})
    return out


def batch_rates(names: tuple[str, ...], runs: int, seed: int, rounds: int) -> dict[str, float]:
    """Runs/s of a warm ``run_batch`` of ``runs`` 1-s variants of each scenario, best of
    ``rounds``, the scenarios timed in turn within each round."""
    batches = {}
    for name in names:
        base = load_scenario(name, {"simulation.t_final": 1.0})
        k = np.asarray(base._built[0].drive.K)
        rng = np.random.default_rng(seed)
        batches[name] = [load_scenario(name, {"simulation.t_final": 1.0, "drive.K": (k * rng.uniform(0.8, 1.2)).tolist()})
                         for _ in range(runs)]
        run_batch(batches[name][:16])  # compile / load
    best = dict.fromkeys(names, 0.0)
    for _ in range(rounds):
        for name, scenarios in batches.items():
            start = time.perf_counter()
            rows = run_batch(scenarios)
            wall = time.perf_counter() - start
            assert all(r["status"] == "ok" for r in rows), {r["status"] for r in rows}
            best[name] = max(best[name], runs / wall)
    return best


_CHILD = """
import time, sys
from flexjoint import load_scenario, simulate
sc = load_scenario("panda-elastic", {"simulation.t_final": 0.05})
for _ in range(2):
    t0 = time.perf_counter(); simulate(sc); print(time.perf_counter() - t0, flush=True)
"""


def compile_time() -> tuple[float, int]:
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, FLEXJOINT_CACHE_DIR=cache)
        out = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, check=True)
        first, second = (float(v) for v in out.stdout.split())
        size = sum(p.stat().st_size for p in Path(cache, "specialised").glob("*") if p.suffix in (".c", ".py"))
    return first - second, size


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(f"per RK4 step, dt = {DT} s over {HORIZON} s (best of {args.repeat}); ratio = flexjoint / mj_step")
    print(f"{'arm':22s} {'mj_step us':>10s} {'FL us':>8s} {'ratio':>6s} {'FL+comp us':>10s} {'ratio':>6s}  code")
    ratios = {}
    for name, (rigid, q0) in arms().items():
        r = per_step(rigid, q0, args.repeat)
        ratios[name] = (r["FL"] / r["mj_step"], r["FL+comp"] / r["mj_step"])
        print(f"{name:22s} {r['mj_step'] * 1e6:10.2f} {r['FL'] * 1e6:8.2f} {ratios[name][0]:6.2f} "
              f"{r['FL+comp'] * 1e6:10.2f} {ratios[name][1]:6.2f}  {r['FL code']}", flush=True)
    worst7 = max(ratios["Panda (7)"])
    print(f"target at 7 joints: <= {TARGET_STEP} of mj_step ({BEFORE_STEP} before issue 24); measured {worst7:.3f}: "
          f"{'met' if worst7 <= TARGET_STEP else 'NOT met'}")
    rates = batch_rates(("panda-elastic", "paper-sim1"), args.runs, args.seed, args.repeat)
    seven, three = rates["panda-elastic"], rates["paper-sim1"]
    print(f"batch of {args.runs} x 1 s, metrics only (best of {args.repeat}, alternated): panda-elastic "
          f"{seven:.1f} runs/s, paper-sim1 {three:.1f} runs/s (7-joint / 3-joint = {seven / three:.3f}; target >= "
          f"{TARGET_BATCH}, {BEFORE_BATCH} before issue 24: {'met' if seven / three >= TARGET_BATCH else 'NOT met'})")
    seconds, size = compile_time()
    print(f"new 7-joint structure (panda-elastic, fl+compensator): compile {seconds:.1f} s, generated module "
          f"{size / 1024:.0f} KiB of source (general code: Newton-Euler kernel calls, no closed form)")


if __name__ == "__main__":
    main()

"""The open engine (one definition per law) against the engine before it, in the same run.

The code before is a git worktree of ``--before`` (default 84f5e29, the last commit before the
open-engine change) in a temporary folder; each measurement runs in a fresh child process per
side, the sides alternating, best of ``--repeat``. Both sides get their own empty
``FLEXJOINT_CACHE_DIR``, warmed by one untimed call, so compilation is timed apart.

Printed, each beside its baseline:

- paper-sim1 (20 s, dt 2.5e-4), one run: the loop's wall time per RK4 step, before and after;
- 1,000 paper-sim1 variants (link masses and K x U(0.8, 1.2)) over 20 s, metrics only
  (``flexjoint.scenario.batch.run_batch``): runs per second, before and after (target: within 10 %);
- 2,000 such variants over 1 s (the short-run sweep): runs per second, before and after;
- the user-written PD of docs/custom-controllers against the built-in ``pd``, per step in a
  single 20 s run and per run in a 1,000-run batch (target: within 1.3x);
- ``simulate_closed_loop`` on the README's object example against ``flexjoint.simulate`` on the
  same scenario (target: within 1.5x);
- compilation of a new structure, cold: generating and compiling paper-sim1's single-run code
  and its batch code.

Run: ``python benchmarks/bench_open_engine.py [--repeat 3] [--before 84f5e29]``. The per-step
ratio against MuJoCo's ``mj_step`` is ``benchmarks/bench_mujoco_step.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs" / "custom-controllers"

CHILD = r'''
import json, sys, time
import numpy as np
task = sys.argv[1]
import flexjoint
from flexjoint import load_scenario, simulate

def variants(count, horizon, seed=0, extra=None):
    base = load_scenario("paper-sim1")
    masses = [ln.mass for ln in base.arm.links]
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        f = rng.uniform(0.8, 1.2, len(masses) + 1)
        out.append(load_scenario(base_path, {"simulation.t_final": horizon, "drive.K": 1.5e4 * float(f[-1]),
                                             **{f"arm.links.{i + 1}.mass": float(m * f[i]) for i, m in enumerate(masses)},
                                             **(extra or {})}))
    return out

base_path = sys.argv[2] if len(sys.argv) > 2 else "paper-sim1"
out = {}
if task == "single":
    sc = load_scenario(base_path)
    simulate(sc)  # warm
    res = simulate(sc)
    out = {"wall": res.meta["wall_time"], "steps": res.meta["steps"], "code": res.meta.get("code")}
elif task in ("batch20", "batch1"):
    from flexjoint.scenario.batch import run_batch
    count, horizon = (1000, 20.0) if task == "batch20" else (2000, 1.0)
    run_batch(variants(16, min(horizon, 5.0), seed=1))  # warm: compiles the batch code
    scs = variants(count, horizon)
    t0 = time.perf_counter()
    rows = run_batch(scs)
    wall = time.perf_counter() - t0
    out = {"wall": wall, "runs": count, "rate": count / wall, "ok": sum(r["status"] == "ok" for r in rows)}
elif task == "objects":
    from flexjoint import presets
    from flexjoint.control import FeedbackLinearization, FlexibilityCompensator
    from flexjoint.model.reference import paper_reference
    from flexjoint.engine.simulate import RK4, simulate_closed_loop
    arm = presets.paper_arm()
    ctrl = FeedbackLinearization(arm, kp=200, kd=5) + FlexibilityCompensator(arm.drive.r, gamma=[100, 10, 10])
    sc = load_scenario("paper-sim1", {"simulation.t_final": 2.0, "simulation.output_dt": 2.5e-4,
                                      "simulation.dt": 2.5e-4})
    simulate(sc)
    t0 = time.perf_counter(); res_api = simulate(sc); api = time.perf_counter() - t0
    simulate_closed_loop(arm, ctrl, paper_reference(), t_final=2.0, solver=RK4(2.5e-4))
    t0 = time.perf_counter()
    res = simulate_closed_loop(arm, ctrl, paper_reference(), t_final=2.0, solver=RK4(2.5e-4))
    obj = time.perf_counter() - t0
    out = {"api": api, "objects": obj, "loop": res.meta["loop"], "code": res.meta.get("code")}
elif task == "compile":
    from flexjoint.scenario.batch import run_batch
    sc = load_scenario(base_path, {"simulation.t_final": 0.05})
    t0 = time.perf_counter(); simulate(sc); single = time.perf_counter() - t0
    t0 = time.perf_counter(); run_batch(variants(8, 0.05)); batch = time.perf_counter() - t0
    out = {"single": single, "batch": batch}
print(json.dumps(out))
'''


def _child(src: Path, task: str, cache: Path, *args: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(src), "FLEXJOINT_CACHE_DIR": str(cache)}
    proc = subprocess.run([sys.executable, "-c", CHILD, task, *args], env=env, capture_output=True, text=True,
                          timeout=3600)
    if proc.returncode:
        raise RuntimeError(f"{task} failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _best(runs: list[dict], key: str, high: bool = False) -> dict:
    return (max if high else min)(runs, key=lambda r: r[key])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--before", default="84f5e29")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="flexjoint-bench-"))
    before = tmp / "before"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(before), args.before], check=True,
                   capture_output=True)
    try:
        sides = {"before": (before / "src", tmp / "cache-before"), "after": (ROOT / "src", tmp / "cache-after")}
        pd_user = str(DOCS / "my-pd.toml")
        print(f"baseline: {args.before} (worktree {before}); after: the working tree; best of {args.repeat}")

        cold = _child(ROOT / "src", "compile", tmp / "cache-cold")
        print(f"compile, cold cache: paper-sim1's single-run code {cold['single']:.1f} s, its batch code "
              f"(lanes) {cold['batch']:.1f} s more")

        single = {s: [] for s in sides}
        batch20 = {s: [] for s in sides}
        batch1 = {s: [] for s in sides}
        for _ in range(args.repeat):
            for side, (src, cache) in sides.items():
                single[side].append(_child(src, "single", cache))
                batch1[side].append(_child(src, "batch1", cache))
                batch20[side].append(_child(src, "batch20", cache))
        b, a = _best(single["before"], "wall"), _best(single["after"], "wall")
        print(f"paper-sim1 one run: before {b['wall'] / b['steps'] * 1e6:.3f} us/step ({b['wall']:.3f} s, "
              f"{b['code']}), after {a['wall'] / a['steps'] * 1e6:.3f} us/step ({a['wall']:.3f} s, {a['code']}): "
              f"after/before {a['wall'] / b['wall']:.2f}")
        for label, table in (("1,000 x 20 s", batch20), ("2,000 x 1 s", batch1)):
            b, a = _best(table["before"], "rate", True), _best(table["after"], "rate", True)
            print(f"batch {label}: before {b['rate']:.1f} runs/s, after {a['rate']:.1f} runs/s: after/before "
                  f"{a['rate'] / b['rate']:.2f} ({a['ok']} ok)")

        user = []
        for _ in range(args.repeat):
            user.append(_child(ROOT / "src", "single", tmp / "cache-after", pd_user))
        pd_builtin = tmp / "builtin-pd.toml"
        pd_builtin.write_text((DOCS / "my-pd.toml").read_text().replace(
            'kind = "my_laws.py:MyPD"\nkp = 2000.0\nkd = 100.0', 'kind = "pd"\npd_kp = 2000.0\npd_kd = 100.0'))
        built = [_child(ROOT / "src", "single", tmp / "cache-after", str(pd_builtin)) for _ in range(args.repeat)]
        u, k = _best(user, "wall"), _best(built, "wall")
        print(f"user PD vs built-in pd, one 20 s run: {u['wall'] / u['steps'] * 1e6:.3f} vs "
              f"{k['wall'] / k['steps'] * 1e6:.3f} us/step: {u['wall'] / k['wall']:.2f}x (target <= 1.3)")
        (tmp / "my_laws.py").write_text((DOCS / "my_laws.py").read_text())
        user_toml = tmp / "user-pd.toml"
        user_toml.write_text((DOCS / "my-pd.toml").read_text())
        ub = [_child(ROOT / "src", "batch20", tmp / "cache-after", str(user_toml)) for _ in range(args.repeat)]
        kb = [_child(ROOT / "src", "batch20", tmp / "cache-after", str(pd_builtin)) for _ in range(args.repeat)]
        u, k = _best(ub, "rate", True), _best(kb, "rate", True)
        print(f"user PD vs built-in pd, 1,000 x 20 s batch: {u['rate']:.1f} vs {k['rate']:.1f} runs/s: "
              f"{k['rate'] / u['rate']:.2f}x the cost (target <= 1.3)")

        objs = [_child(ROOT / "src", "objects", tmp / "cache-after") for _ in range(args.repeat)]
        o = _best(objs, "objects")
        print(f"README objects (simulate_closed_loop, 2 s): {o['objects']:.3f} s ({o['loop']}, {o['code']}) vs "
              f"flexjoint.simulate {o['api']:.3f} s: {o['objects'] / o['api']:.2f}x (target <= 1.5)")
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(before)], capture_output=True)


if __name__ == "__main__":
    main()

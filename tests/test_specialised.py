"""Specialised code (flexjoint.engine.specialised) and the closed-form dynamics it is built on.

The closed form is checked against Pinocchio (an oracle flexjoint did not write); the
specialised loops against the general compiled loop and, through tests/test_simulate.py (its
``code`` fixture), against the NumPy reference for every named controller and condition.
"""

import math
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from pinocchio_oracle import to_pinocchio

from flexjoint import simulate

from flexjoint.engine import run as engine, specialised
from flexjoint import load_scenario, presets
from flexjoint.model.closed_form import closed_form, pattern
from flexjoint.model.kernels import pack_arm
from flexjoint.model.arm import Link, RigidArm


def _evaluate(arm: RigidArm, q, dq):
    """D and h of ``arm`` from its closed form, evaluated in plain Python."""
    n = arm.n
    block = pack_arm(arm)
    cf = closed_form(pattern(block, n), n)
    env = {f"P{k}": v for k, v in enumerate(block)}
    values = {}
    for j, expr in enumerate(cf.coefficients):
        values[f"K{j}"] = float(expr.evalf(subs={s: env[s.name] for s in expr.free_symbols}))
    for i in range(n):
        values[f"c{i}"] = math.cos(q[i] + arm._offset[i])
        values[f"s{i}"] = math.sin(q[i] + arm._offset[i])
        values[f"dq{i}"] = dq[i]
    out = [float(e.evalf(subs={s: values[s.name] for s in e.free_symbols})) for e in cf.outputs]
    d = np.zeros((n, n))
    d[np.triu_indices(n)] = out[:n * (n + 1) // 2]
    d = d + np.triu(d, 1).T
    return d, np.array(out[n * (n + 1) // 2:]), cf


def _right_angled(rigid):
    from dataclasses import replace

    return replace(rigid, links=tuple(replace(ln, alpha=a) for ln, a in zip(rigid.links, (np.pi / 2, 0.0, -np.pi / 2))))


ARMS = {"paper": presets.paper_rigid_arm(), "planar": presets.planar_two_link(),
        "random3": _right_angled(presets.random_arm(3, seed=8)), "one": _right_angled(presets.random_arm(1, seed=2))}


@pytest.mark.parametrize("name", list(ARMS))
def test_closed_form_matches_pinocchio(name):
    arm = ARMS[name]
    model = to_pinocchio(arm)
    data = model.createData()
    rng = np.random.default_rng(4)
    for _ in range(3):
        q, dq = rng.uniform(-2, 2, arm.n), rng.uniform(-3, 3, arm.n)
        d, h, _ = _evaluate(arm, q, dq)
        d_pin = pin.crba(model, data, q)
        d_pin = np.triu(d_pin) + np.triu(d_pin, 1).T
        h_pin = pin.rnea(model, data, q, dq, np.zeros(arm.n))
        np.testing.assert_allclose(d, d_pin, rtol=1e-12, atol=1e-12 * np.abs(d_pin).max())
        np.testing.assert_allclose(h, h_pin, rtol=1e-12, atol=1e-12 * np.abs(h_pin).max())


def test_closed_form_uses_the_arms_zeros():
    """The first joint's angle drops out of D and h (its axis is z0, along gravity), the paper
    arm has D[0, 1] = D[0, 2] = 0 and few coefficients; a general 3-dof arm has many more."""
    _, _, cf = _evaluate(ARMS["paper"], np.zeros(3), np.zeros(3))
    assert cf.trig == (1, 2)
    assert cf.outputs[1] == 0 and cf.outputs[2] == 0
    assert len(cf.coefficients) < 25
    _, _, general = _evaluate(ARMS["random3"], np.zeros(3), np.zeros(3))
    assert general.trig == (1, 2) and general.outputs[1] != 0 and len(general.coefficients) > 3 * len(cf.coefficients)
    from flexjoint.scenario.api import prepare

    _, arm, ctrl, ref, _ = prepare(load_scenario("paper-sim1", {"arm.links.1.alpha": 0.3}))
    assert specialised.structure(specialised.plan(arm, ctrl, ref, None), "specialised") is None  # a general twist


def test_pattern_snaps_rotation_entries_only():
    link = Link(d=0.0, a=0.5, alpha=math.pi / 2, mass=1.0, com=(0.1, 0.0, 0.0), inertia=(0.1, 0.1, 0.1))
    key = pattern(pack_arm(RigidArm(links=(link,))), 1)
    block = pack_arm(RigidArm(links=(link,)))
    assert abs(block[5]) < 1e-15 and key[5] == 0  # cos(pi/2) in the rotation: a structural zero
    assert key[6] == -1 and key[9] == 1  # -sin, sin
    assert key[3] is None and key[11] == 0  # a = 0.5 read at run time, d = 0 exactly
    assert key[17 + 1] is None and key[18 + 1] == 0  # mass; com y = 0


def _variant(mass_factor=1.0, k=1.5e4, t_final=1.0):
    base = load_scenario("paper-sim1")
    return load_scenario("paper-sim1", {"simulation.t_final": t_final, "drive.K": k,
                                        **{f"arm.links.{i + 1}.mass": ln.mass * mass_factor
                                           for i, ln in enumerate(base.arm.links)}})


def test_the_code_depends_on_the_structure_only(monkeypatch):
    """auto (the default) and always: specialised code wherever it can serve, for short and long
    runs alike; never: general code; anything else is refused."""
    monkeypatch.delenv("FLEXJOINT_SPECIALISE", raising=False)
    assert specialised.mode() == "auto"
    assert simulate(_variant(t_final=0.01)).meta["code"] == "specialised"
    over = {"simulation.t_final": 0.01, "arm.links.1.alpha": 0.3}  # a general twist: no closed form
    assert simulate(load_scenario("paper-sim1", over)).meta["code"] == "general"
    monkeypatch.setenv("FLEXJOINT_SPECIALISE", "never")
    assert simulate(_variant(t_final=0.01)).meta["code"] == "general"
    monkeypatch.setenv("FLEXJOINT_SPECIALISE", "sometimes")
    with pytest.raises(Exception, match="FLEXJOINT_SPECIALISE"):
        specialised.mode()


def test_one_module_serves_every_parameter_set_of_a_structure(monkeypatch):
    """Varied masses and K keep the structure: one module, and its runs equal the general loop's."""
    monkeypatch.setenv("FLEXJOINT_SPECIALISE", "always")
    runs = [_variant(f, k, t_final=0.5) for f, k in ((1.0, 1.5e4), (1.15, 1.2e4), (0.85, 1.8e4))]
    modules = set()
    for sc in runs:
        from flexjoint.scenario.api import prepare

        _, arm, ctrl, ref, kw = prepare(sc)
        plan = specialised.plan(arm, ctrl, ref, None)
        modules.add(specialised.module_for(plan, "specialised", plan.pf))
    assert len(modules) == 1 and None not in modules
    fast = [simulate(sc) for sc in runs]
    monkeypatch.setenv("FLEXJOINT_SPECIALISE", "never")
    general = [simulate(sc) for sc in runs]
    for a, b in zip(fast, general):
        assert a.meta["code"] == "specialised" and b.meta["code"] == "general"
        assert np.abs(a.x - b.x).max() < 1e-9 * np.abs(b.x).max()
    assert len({round(r.metrics["mise"], 12) for r in fast}) == 3  # the parameters do reach the code


def test_batch_groups_rows_by_structure(monkeypatch):
    """A batch whose rows differ in their zero pattern (a link offset) runs each group through its
    own code; every row equals the general loop's."""
    from flexjoint.scenario.batch import run_batch

    scenarios = [_variant(1.0, t_final=0.3), _variant(1.1, t_final=0.3),
                 load_scenario("paper-sim1", {"simulation.t_final": 0.3, "arm.links.2.offset": 0.1})]
    monkeypatch.setenv("FLEXJOINT_SPECIALISE", "always")
    fast = run_batch(scenarios, chunk=8, threads=1)
    monkeypatch.setenv("FLEXJOINT_SPECIALISE", "never")
    general = run_batch(scenarios, chunk=8, threads=1)
    for a, b in zip(fast, general):
        assert a["status"] == b["status"] == "ok"
        assert a["mise"] == pytest.approx(b["mise"], rel=1e-9)


@pytest.mark.parametrize("variant", ["specialised", "general"])
def test_switched_off_terms_fold_away_and_a_batch_mixing_on_and_off_rows_equals_each_run_alone(monkeypatch, variant):
    """The robust modifications at their off values (sigma_mod 0, weight_bound inf) are no code:
    their statements fold away. Rows with them on and off are different structures; a batch that
    mixes them runs each row as it runs alone, to the bit."""
    from flexjoint.scenario.api import prepare
    from flexjoint.scenario.batch import run_batch

    monkeypatch.setenv("FLEXJOINT_SPECIALISE", "always" if variant == "specialised" else "never")
    sets = [{}, {"controller.sigma_mod": 0.5}, {"controller.weight_bound": 0.05},
            {"controller.sigma_mod": 0.5, "controller.weight_bound": 0.05}]
    scenarios = [load_scenario("paper-sim1", {"simulation.t_final": 0.3, **s}) for s in sets]
    plans = []
    for sc in scenarios:
        _, arm, ctrl, ref, _ = prepare(sc)
        plans.append(specialised.plan(arm, ctrl, ref, None))
    keys = [specialised.code_key(p, p.pf) for p in plans]
    assert len(set(keys)) == 4
    lines = [sum(len(v) for k, v in specialised.statements(p, variant).items() if k in ("ctrl", "state"))
             for p in plans]
    assert lines[0] < min(lines[1:])  # leak and projection: no statement when off
    folded = specialised.statements(plans[0], variant)
    unfolded = specialised.statements(plans[0], variant, switches=False)
    assert len(folded["ctrl"]) < len(unfolded["ctrl"])  # an export keeps every term (switches=False)
    alone = [simulate(sc) for sc in scenarios]
    assert all(r.meta["code"] == variant for r in alone)
    rows = run_batch(scenarios, chunk=8, threads=1)
    for r, row in zip(alone, rows):
        assert row["status"] == r.status == "ok"
        assert row["mise"] == pytest.approx(r.metrics["mise"], rel=1e-12, abs=0)
    assert len({round(row["mise"], 12) for row in rows}) == 4  # each modification reaches its code


def test_unsupported_pieces_use_the_general_loop(monkeypatch):
    monkeypatch.setenv("FLEXJOINT_SPECIALISE", "always")
    for kind in ("efl", "pd-ff"):
        over = {"simulation.t_final": 0.02, "controller.kind": kind}
        assert simulate(load_scenario("paper-sim1", over)).meta["code"] == "general"


def test_generated_module_is_named_by_structure_and_sources(monkeypatch, tmp_path):
    """The module file is written to FLEXJOINT_CACHE_DIR, once, under a name that changes with
    the structure; an unwritable cache directory means the Python loop, with a warning."""
    from flexjoint.scenario.api import prepare

    monkeypatch.setenv("FLEXJOINT_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(specialised, "_loaded", {})
    sc = _variant(t_final=0.1)
    _, arm, ctrl, ref, kw = prepare(sc)
    plan = specialised.plan(arm, ctrl, ref, None)
    module = specialised.module_for(plan, "specialised")
    files = sorted((tmp_path / "specialised").glob("flexjoint_specialised_*.py"))
    assert [Path(module.__file__) for _ in files] == files and len(files) == 1
    text = files[0].read_text()
    assert "do not edit" in text and "def _rhs(" in text and "def _loop(" in text
    noisy = specialised.plan(arm, ctrl, ref, None, noisy=True)  # noisy: no sharing of D and h
    assert specialised.structure(noisy, "specialised") != specialised.structure(plan, "specialised")
    assert specialised.structure(plan, "general") != specialised.structure(plan, "specialised")
    blocked = tmp_path / "file"
    blocked.write_text("")
    monkeypatch.setenv("FLEXJOINT_CACHE_DIR", str(blocked))
    monkeypatch.setattr(specialised, "_loaded", {})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert specialised.module_for(plan, "specialised") is None
        assert simulate(sc).meta["loop"] == "python"
    assert any("FLEXJOINT_CACHE_DIR" in str(w.message) for w in caught)



def _kp_variants(kps, t_final=0.3, extra=None):
    return [load_scenario("paper-sim1", {"simulation.t_final": t_final, "controller.kp": kp, "drive.K": 1.5e4 * f,
                                         **(extra or {})})
            for kp, f in zip(kps, np.linspace(0.8, 1.2, len(kps)))]


@pytest.mark.parametrize("extra", [{}, {"simulation.control_rate": 1000.0}], ids=["continuous", "zoh"])
def test_simd_lanes_equal_the_general_loop_run_by_run(monkeypatch, extra):
    """11 runs (a group of 8 lanes and a padded group of 3), two of them diverging at their own
    step: each row equals the general loop's, and a diverging lane neither stops nor disturbs the
    others."""
    from flexjoint.scenario.batch import run_batch
    from flexjoint.engine.specialised.lanes import LANES

    kps = [200.0, 150.0, 5e6, 250.0, 300.0, 180.0, 220.0, 120.0, 260.0, 2e7, 210.0]
    scenarios = _kp_variants(kps, extra=extra)
    assert len(scenarios) > LANES
    monkeypatch.setenv("FLEXJOINT_SPECIALISE", "always")
    lanes = run_batch(scenarios, chunk=64)
    monkeypatch.setenv("FLEXJOINT_SPECIALISE", "never")
    general = run_batch(scenarios, chunk=64)
    statuses = [row["status"] for row in general]
    assert sum(s.startswith("diverged") for s in statuses) == 2 and statuses.count("ok") == 9
    for a, b in zip(lanes, general):
        assert a["status"] == b["status"]
        assert a["t_final"] == b["t_final"]
        if b["status"] == "ok":
            assert a["mise"] == pytest.approx(b["mise"], rel=1e-9)
            np.testing.assert_allclose(a["max_abs_torque"], b["max_abs_torque"], rtol=1e-9)


def test_simd_lanes_are_used_for_groups_of_lanes(monkeypatch):
    from flexjoint.scenario.api import prepare
    from flexjoint.engine.specialised.lanes import LANES

    monkeypatch.setenv("FLEXJOINT_SPECIALISE", "always")
    jobs = [prepare(sc) for sc in _kp_variants([200.0] * (LANES + 1), t_final=0.01)]
    plans = [specialised.plan(arm, c, r, None) for _, arm, c, r, _ in jobs]
    s0s = np.array([np.concatenate((kw["x0"], c.init())) for _, _, c, _, kw in jobs])
    pfs = np.array([p.pf for p in plans])
    accs, ends, codes = engine.run_batch(plans, pfs, s0s, 2.5e-4, 40, 4, 0, 1e6)
    assert codes == ["specialised-lanes"] * (LANES + 1)
    few, _, codes = engine.run_batch(plans[:3], pfs[:3], s0s[:3], 2.5e-4, 40, 4, 0, 1e6)
    assert codes == ["specialised-lanes"] * 3  # a short group fills its lanes by repeating a run
    np.testing.assert_array_equal(few, accs[:3])  # so a row does not depend on the batch it is in
    assert (ends[:, 1] == 40).all() and (ends[:, 2] == 0).all()


@pytest.mark.parametrize("fused", [True, False])
def test_lane_exp_is_within_two_ulp_of_libm(fused):
    """The vectorisable exp of the SIMD lanes (specialised.lanes._exp_lines), compiled by numba
    as in the lanes, with fused multiply-adds and without, against math.exp on the fuzzy
    memberships' range (x <= 0) and beyond; NaN stays NaN."""
    from numba import njit

    from flexjoint.engine.specialised.lanes import _exp_lines
    from flexjoint.util.fma import fma

    namespace = {"math": math, "np": np, "POW2": np.ldexp(1.0, np.arange(-1074, 1024)), "fma": fma}
    body = "\n".join("        " + line for line in _exp_lines("y", "xs[i]", fused))
    exec(f"def lane_exp(xs, out):\n    for i in range(xs.size):\n{body}\n        out[i] = y\n", namespace)
    lane_exp = njit(namespace["lane_exp"])
    rng = np.random.default_rng(3)
    xs = np.concatenate([-rng.exponential(2.0, 4000), rng.uniform(-700, 700, 2000), -rng.uniform(0, 1e-6, 500),
                         [0.0, -0.0, -1e-300, 0.5 * math.log(2), -0.5 * math.log(2), 700.0, -700.0, -708.3]])
    out = np.empty_like(xs)
    lane_exp(xs, out)
    exact = np.array([math.exp(x) for x in xs])
    ulps = np.abs(out - exact) / np.array([math.ulp(v) for v in exact])
    assert ulps.max() <= 2.0, (ulps.max(), xs[ulps.argmax()])
    special = np.array([math.nan, -math.inf, -800.0])
    lane_exp(special, out[:3])
    assert math.isnan(out[0]) and 0.0 <= out[1] < 1e-323 and 0.0 <= out[2] < 1e-323


def test_exp_runs_group_only_independent_consecutive_exps():
    """The scalar C unit's vector exps (fj_exp_simd) take runs of two or more consecutive exps,
    never one that reads an earlier one's result, and keep every other line where it was."""
    from flexjoint.engine.specialised.lanes import exp_runs

    lines = ["a = x + 1.0", "e1 = math.exp(a)", "e2 = math.exp(x)", "e3 = math.exp(e1)", "e4 = math.exp(y)",
             "b = e3 * e4", "e5 = math.exp(b)", "c = e5"]
    chunks = exp_runs(lines)
    assert chunks == [(False, ["a = x + 1.0"]), (True, [("e1", "a"), ("e2", "x")]),
                      (True, [("e3", "e1"), ("e4", "y")]), (False, ["b = e3 * e4", "e5 = math.exp(b)", "c = e5"])]
    flat = [f"{n} = math.exp({a})" for run, c in chunks if run for n, a in c]
    assert sorted(flat + [ln for run, c in chunks if not run for ln in c]) == sorted(lines)

"""Scenario files: loading, provenance, dotted-key overrides, validation, round trip."""

import numpy as np
import pytest

import flexjoint
from flexjoint.scenario.build import build
from flexjoint.util.errors import InputError
from flexjoint.scenario.schema import dump_scenario, list_scenarios, load_scenario

PAPER = ("paper-sim1", "paper-sim1-nocomp", "paper-sim2", "paper-sim2-stiff")
CALIBRATED = ("paper-sim1-calibrated", "paper-sim2-calibrated")


def test_builtin_scenarios_listed_with_provenance():
    names = list_scenarios()
    for name in PAPER + CALIBRATED:
        assert name in names and names[name]
        sc = load_scenario(name)
        assert sc.provenance["source"] and sc.provenance["assumed"]
        study = sc.provenance["dt_study"]  # each paper scenario records its dt convergence study
        assert study["chosen_dt"] == sc.simulation.dt and study["summary"] and study["command"]
        assert len(study["dt"]) == len(study["status"]) >= 4


def test_paper_scenarios_are_what_they_say():
    s1, s1n, s2, s2s = (load_scenario(n) for n in PAPER)
    assert s1.controller.kind == "fl+compensator" and s1.controller.gamma == [100.0, 10.0, 10.0]
    assert s1n.controller.kind == "fl"
    assert s2.controller.kind == "dafc+compensator" and s2.controller.alpha == 5000 and s2.controller.gamma == 5000
    assert (s2s.drive.r, s2s.drive.J, s2s.drive.B, s2s.drive.K) == (0.01, 2e-3, 1e-3, 1e6)
    assert (s1.drive.r, s1.drive.J, s1.drive.B, s1.drive.K) == (0.04, 2e-4, 1e-3, 1.5e4)
    arm, ctrl, ref = build(s1)
    assert arm.n == 3 and ctrl.state_size == 27
    np.testing.assert_allclose(ref(10.0).q, 3 * np.pi / 800 * 100 - np.pi / 8000 * 1000)


@pytest.mark.parametrize("key,value,check", [
    ("drive.K", 1e5, lambda a, c: np.all(a.drive.K == 1e5)),
    ("drive.J", "3e-4", lambda a, c: np.all(a.drive.J == 3e-4)),
    ("drive.B", [0.0, 1e-3, 2e-3], lambda a, c: a.drive.B.tolist() == [0.0, 1e-3, 2e-3]),
    ("drive.r", 0.05, lambda a, c: np.all(a.drive.r == 0.05)),
    ("controller.gamma", "[1, 2, 3]", lambda a, c: c.parts[1].gamma.tolist() == [1, 2, 3]),
    ("arm.links.2.mass", 20.0, lambda a, c: a.rigid.links[1].mass == 20.0),
])
def test_overrides_take_effect(key, value, check):
    arm, ctrl, _ = build(load_scenario("paper-sim1", {key: value}))
    assert check(arm, ctrl)


def test_alpha_dt_and_horizon_overrides():
    sc = load_scenario("paper-sim2", {"controller.alpha": 100.0, "simulation.dt": 1e-4, "simulation.t_final": 2.0})
    _, ctrl, _ = build(sc)
    assert np.all(ctrl.parts[0].alpha == 100.0)
    assert sc.simulation.dt == 1e-4 and sc.simulation.t_final == 2.0


def test_resolved_scenario_round_trips(tmp_path):
    sc = load_scenario("paper-sim1", {"drive.K": 2e4})
    path = tmp_path / "resolved.toml"
    path.write_text(dump_scenario(sc))
    again = load_scenario(path)
    assert dump_scenario(again) == dump_scenario(sc)  # (provenance holds NaN, so compare the text)
    assert again.arm.links[0].mass == 19.0  # links resolved from the preset


@pytest.mark.parametrize("overrides,field", [
    ({"drive.Q": 1}, "drive.Q"),
    ({"foo": 1}, "foo"),
    ({"simulation.dt": "abc"}, "simulation.dt"),
    ({"drive.K": -1.0}, "drive.K"),
    ({"drive.J": 0.0}, "drive.J"),
    ({"simulation.dt": 0.0}, "simulation.dt"),
    ({"arm.links.1.mass": -3.0}, "arm.links.1.mass"),
    ({"arm.links.3.inertia": [0.07, -0.92, 0.93]}, "arm.links.3.inertia"),
    ({"arm.links.9.mass": 1.0}, "arm.links"),
    ({"drive.K": [1e4, 2e4]}, "drive.K"),
    ({"controller.kind": "pid"}, "controller.kind"),
    ({"controller.Q": [[1, 0], [0, -1]]}, "controller.Q"),
])
def test_bad_values_name_the_field(overrides, field):
    with pytest.raises(InputError) as info:
        load_scenario("paper-sim1", overrides)
    assert str(info.value).startswith(field), str(info.value)
    assert "\n" not in str(info.value)


def test_values_the_run_would_ignore_are_refused():
    with pytest.raises(InputError, match="controller.alpha: is used only by the dafc part"):
        load_scenario("paper-sim1", {"controller.alpha": 10.0})
    with pytest.raises(InputError, match="simulation.rtol: applies only to adaptive solvers"):
        load_scenario("paper-sim1", {"simulation.rtol": 1e-6})
    with pytest.raises(InputError, match="controller.gamma: is used only by the compensator"):
        load_scenario("paper-sim1-nocomp", {"controller.gamma": 5.0})


def test_switching_kind_drops_keys_only_the_old_kind_used():
    sc = load_scenario("paper-sim2", {"controller.kind": "dafc"})
    assert "gamma =" not in dump_scenario(sc).split("[controller]")[1]
    sc = load_scenario("paper-sim1", {"simulation.solver": "DOP853", "simulation.rtol": 1e-7})
    assert sc.simulation.rtol == 1e-7


def test_unknown_key_lists_valid_ones():
    with pytest.raises(InputError, match="valid keys in drive: r, J, B, K"):
        load_scenario("paper-sim1", {"drive.stiffness": 1e4})


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(InputError, match="unknown scenario 'nope'"):
        load_scenario("nope")
    with pytest.raises(InputError, match="not found"):
        load_scenario(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[drive\nK = 1\n")
    with pytest.raises(InputError, match="not valid TOML"):
        load_scenario(bad)


def test_explicit_links_need_no_preset(tmp_path):
    path = tmp_path / "one.toml"
    path.write_text("""
name = "one-link"
[[arm.links]]
d = 0.0
a = 0.5
alpha = 0.0
mass = 2.0
com = [-0.25, 0.0, 0.0]
inertia = [0.01, 0.05, 0.05]
[drive]
r = 0.05
J = 1e-4
B = 1e-4
K = 5e3
[controller]
kind = "fl"
[simulation]
t_final = 0.1
dt = 2.5e-4
""")
    sc = load_scenario(path)
    assert sc.arm.preset is None and len(sc.arm.links) == 1
    assert "preset" not in dump_scenario(sc)
    assert flexjoint.simulate(sc).status == "ok"


def test_bad_kind_in_file_and_bad_reference_size(tmp_path):
    path = tmp_path / "kind.toml"
    path.write_text('[drive]\nr = 0.04\nJ = 2e-4\nB = 0.0\nK = 1e4\n[controller]\nkind = "pid"\nkp = 100.0\n')
    with pytest.raises(InputError, match="controller.kind: 'pid' is not valid"):
        load_scenario(path)
    with pytest.raises(InputError, match="reference.q1: needs 1 or 3 values"):
        load_scenario("paper-sim1", {"reference.q1": [1.0, 2.0]})


def test_custom_arm_from_file(tmp_path):
    path = tmp_path / "two.toml"
    path.write_text("""
name = "two-link"
[arm]
preset = "planar-two-link"
[drive]
r = 0.1
J = 1e-4
B = 0.0
K = 1e4
[reference]
q1 = [0.5, 0.2]
duration = 1.0
[controller]
kind = "fl"
[simulation]
dt = 5e-4
t_final = 0.2
""")
    res = flexjoint.simulate(load_scenario(path))
    assert res.status == "ok" and res.q.shape[1] == 2


def test_scenario_solver_options_reach_the_run():
    zoh = flexjoint.simulate(load_scenario("paper-sim1", {"simulation.t_final": 0.02, "simulation.control_rate": 1000.0}))
    assert zoh.meta["control"] == "zoh@1000Hz" and zoh.status == "ok"
    ad = flexjoint.simulate(load_scenario("paper-sim1-nocomp", {
        "simulation.t_final": 0.02, "simulation.solver": "DOP853", "simulation.rtol": 1e-7, "simulation.atol": 1e-9}))
    assert ad.meta["solver"] == "scipy-DOP853" and ad.meta["rtol"] == 1e-7 and ad.status == "ok"
    np.testing.assert_allclose(np.diff(ad.t), 1e-3)  # reported every output_dt
    ref = flexjoint.simulate(load_scenario("paper-sim1-nocomp", {"simulation.t_final": 0.02, "simulation.engine": "reference"}))
    fast = flexjoint.simulate(load_scenario("paper-sim1-nocomp", {"simulation.t_final": 0.02}))
    assert ref.meta["engine"] == "reference" and fast.meta["engine"] == "fast"
    np.testing.assert_allclose(ref.x, fast.x, rtol=1e-9, atol=1e-12)


def test_preload_and_initial_angles():
    sc = load_scenario("paper-sim1-nocomp", {"simulation.t_final": 0.01, "initial.preload": True,
                                             "initial.q": [0.0, 0.1, -0.1]})
    res = flexjoint.simulate(sc)
    np.testing.assert_allclose(res.q[0], [0.0, 0.1, -0.1])
    with pytest.raises(InputError, match="initial.q"):
        load_scenario("paper-sim1", {"initial.q": [0.0, 0.1]})


@pytest.mark.parametrize("kind,params", [
    ("quintic", {"reference.q1": 0.5, "reference.duration": 2.0}),
    ("septic", {"reference.q0": [0.1, 0.2, 0.3]}),
    ("sine", {"reference.amplitude": 0.2, "reference.frequency": 0.5, "reference.offset": [0.0, 0.3, -0.2]}),
    ("fourier", {"reference.period": 4.0, "reference.sin": [[0.1, 0.05], [0.2, 0.0], [0.0, -0.1]],
                 "reference.cos": [0.02, 0.01]}),
])
def test_reference_kinds_from_scenarios(kind, params, tmp_path):
    from flexjoint.scenario.schema import dump_scenario

    sc = load_scenario("paper-sim1", {"reference.kind": kind, **params})
    _, _, ref = build(sc)
    assert type(ref).__name__ == {"quintic": "Quintic", "septic": "Septic", "sine": "Sinusoid", "fourier": "Fourier"}[kind]
    sample = ref(0.7)
    assert sample.d4q is not None and sample.q.shape == (3,)
    path = tmp_path / "s.toml"
    path.write_text(dump_scenario(sc))
    assert load_scenario(path).reference == sc.reference  # the resolved file round-trips


def test_conditions_round_trip_through_the_resolved_file(tmp_path):
    from flexjoint.scenario.schema import dump_scenario

    sc = load_scenario("paper-sim1", {"payload.mass": 1.5, "disturbance.kind": "sine", "disturbance.amplitude": 2.0,
                                      "noise.q": 1e-4, "noise.seed": 7, "actuator.tau_max": 8.0,
                                      "model_error.mass": 1.2, "controller.sigma_mod": 0.5})
    text = dump_scenario(sc)
    assert "[payload]" in text and "[noise]" in text and "seed = 7" in text
    path = tmp_path / "c.toml"
    path.write_text(text)
    again = load_scenario(path)
    for section in ("payload", "disturbance", "noise", "actuator", "model_error", "controller"):
        assert getattr(again, section) == getattr(sc, section)
    assert "seed = 0" in dump_scenario(load_scenario("paper-sim1", {"noise.dq": 1e-3}))  # the default, written
    plain = dump_scenario(load_scenario("paper-sim1"))
    assert "[payload]" not in plain and "[noise]" not in plain  # off conditions are not written


@pytest.mark.parametrize("overrides, field, message", [
    ({"reference.kind": "fourier", "reference.sin": [0.1]}, None, "reference.period is required for kind = 'fourier'"),
    ({"reference.kind": "fourier", "reference.period": 2.0}, "reference.sin", "needs harmonics"),
    ({"reference.kind": "fourier", "reference.period": 2.0, "reference.sin": [[0.1], [0.2]]}, "reference.sin",
     "needs 1 row or 3 rows"),
    ({"reference.kind": "fourier", "reference.period": 2.0, "reference.sin": [0.1, 0.2], "reference.cos": [0.1]},
     None, "give one row of the same harmonics per joint"),
    ({"reference.kind": "fourier", "reference.period": 2.0, "reference.sin": [0.1], "reference.q1": 1.0},
     None, "reference.q1 does not apply to kind = 'fourier'"),
])
def test_fourier_reference_errors_name_the_field(overrides, field, message):
    with pytest.raises(InputError, match=message) as info:
        load_scenario("paper-sim1", overrides)
    if field is not None:
        assert info.value.field == field


def test_the_key_reference_is_written_from_the_schema():
    """The site's "Scenario keys" page comes from the schema: every field of every section and of
    every controller part is there, with its meaning."""
    from flexjoint.control.registry import builtin
    from flexjoint.scenario.schema import _SECTIONS
    from flexjoint.scenario.keys import SECTIONS, markdown

    text = markdown()
    for section in SECTIONS:
        if section == "controller":
            continue
        for name in _SECTIONS[section].model_fields:
            assert f"| `{section}.{name}` |" in text or _SECTIONS[section].model_fields[name].annotation is None
    for kind, cls in builtin().items():
        assert f"| `{kind}` |" in text
        for name in cls.Params.model_fields:
            assert f"| `controller.{name}` |" in text
    rows = [ln for ln in text.splitlines() if ln.startswith("| `") and ln.count("|") == 5]
    assert rows and all(not ln.rstrip().endswith("|  |") for ln in rows)  # every key says what it is

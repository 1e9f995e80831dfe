"""Electrically driven joints: the armature circuit L i' + R i + kb theta' = v, tau_m = km i, in
the plant (NumPy reference and every compiled form), its energy balance, MuJoCo's dcmotor as an
oracle, the PI current loop under torque laws and Fateh's voltage control strategy."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexjoint import presets
from flexjoint.control import CurrentLoop, FeedbackLinearization, FlexibilityCompensator, PassivityBased, VoltageControl
from flexjoint.model.dynamics import mass_and_bias as numpy_terms
from flexjoint.util.errors import InputError
from flexjoint.control.fuzzy import FuzzyBasis
from flexjoint.model.kernels import mass_and_bias as fast_terms
from flexjoint.model.mjcf import to_mjcf
from flexjoint.model.arm import Drive, FlexibleArm
from flexjoint.model.plant import currents, energy, flexible_dynamics, rest_state
from flexjoint.model.reference import Septic, paper_reference
from flexjoint.engine.simulate import RK4, simulate_closed_loop

CIRCUIT = {"R": 1.6, "L": 4.8e-3, "kb": 0.26, "km": 0.26}


def electric_arm(L: float = 4.8e-3, B: float = 1e-3) -> FlexibleArm:
    return FlexibleArm(presets.paper_rigid_arm(),
                       Drive(n=3, r=0.04, J=2e-4, B=B, K=1.5e4, **{**CIRCUIT, "L": L}))


def test_without_circuit_keys_nothing_changes():
    arm = presets.paper_arm()
    assert not arm.drive.electric and rest_state(arm, np.zeros(3)).size == 12


def test_partial_circuit_and_mixed_inductance_are_refused():
    with pytest.raises(InputError, match="drive.kb: an electric drive needs R, L, kb, km together"):
        Drive(n=3, r=0.04, J=2e-4, B=1e-3, K=1.5e4, R=1.6, L=0.0)
    with pytest.raises(InputError, match="drive.L: give 0 on every joint"):
        Drive(n=3, r=0.04, J=2e-4, B=1e-3, K=1.5e4, R=1.6, L=[0.0, 1e-3, 1e-3], kb=0.26, km=0.26)


def test_energy_decays_by_the_joule_losses():
    """v = 0, B = 0, R > 0, km = kb: d/dt (mechanical + spring + gravity + 0.5 L i^2) = -R i^2.
    Integrated tightly (DOP853, rtol 1e-12) from a moving, loaded state, the energy drop equals
    the integral of R i^2 to 1e-6 relative."""
    arm = electric_arm(B=0.0)
    n = arm.n
    x0 = rest_state(arm, np.array([0.2, -0.3, 0.4]), preload=True)
    x0[n:2 * n] = [0.5, -0.4, 0.3]
    x0[3 * n:4 * n] = [10.0, -8.0, 6.0]
    x0[4 * n:] += [2.0, -3.0, 1.0]

    def rhs(t, y):
        x = y[:-1]
        dx = flexible_dynamics(arm, x, np.zeros(n), terms=numpy_terms)
        loss = np.sum(arm.drive.R * x[4 * n:] ** 2)
        return np.concatenate((dx, [loss]))

    sol = solve_ivp(rhs, (0.0, 0.2), np.concatenate((x0, [0.0])), method="DOP853", rtol=1e-12, atol=1e-12)
    drop = energy(arm, x0) - energy(arm, sol.y[:-1, -1])
    joule = sol.y[-1, -1]
    assert joule > 1.0  # the windings do dissipate
    assert abs(drop - joule) < 1e-6 * joule


@pytest.mark.parametrize("inductance", [4.8e-3, 0.0], ids=["L>0", "L=0"])
@pytest.mark.parametrize("mode", ["auto", "never"], ids=["specialised", "general"])
def test_compiled_loops_match_the_numpy_reference(inductance, mode, monkeypatch):
    """FL (17) + compensator (18) under the current loop, on the electric plant with and without
    inductance: the compiled loop (specialised and general code) gives the Python loop's states
    to 1e-9 relative."""
    monkeypatch.setenv("FLEXJOINT_SPECIALISE", mode)
    arm = electric_arm(inductance)
    x0 = rest_state(arm, np.zeros(3), preload=True)
    runs = {}
    for engine, terms in (("fast", fast_terms), ("reference", numpy_terms)):
        ctrl = (FeedbackLinearization(arm, 200, 5, terms)
                + FlexibilityCompensator(arm.drive.r, [100, 10, 10], fuzzy=FuzzyBasis(engine=engine)) + CurrentLoop(arm))
        runs[engine] = simulate_closed_loop(arm, ctrl, paper_reference(), t_final=0.1, solver=RK4(2.5e-4), x0=x0,
                                            engine=engine, v_max=40.0)
    fast, slow = runs["fast"], runs["reference"]
    assert fast.meta["loop"] == "compiled" and fast.meta["code"] == ("general" if mode == "never" else "specialised")
    assert fast.x.shape[1] == (15 if inductance else 12)
    assert np.abs(fast.x - slow.x).max() < 1e-9 * np.abs(slow.x).max()
    assert np.abs(fast.tau).max() <= 40.0 and np.abs(fast.tau).max() > 30.0  # close to the supply at start-up


def test_batch_lanes_match_single_runs():
    """The metrics-only batch (SIMD lanes of the specialised code) of the electric scenario equals
    its single runs, voltage, current, supply energy and motor torque included, with and without
    inductance."""
    from flexjoint import load_scenario
    from flexjoint import simulate
    from flexjoint.scenario.batch import run_batch

    scenarios = [load_scenario("paper-sim1-electric", {"simulation.t_final": 0.2, "drive.R": r}) for r in (1.5, 1.6)]
    scenarios += [load_scenario("paper-sim1-electric", {"simulation.t_final": 0.2, "drive.L": 0.0})]  # quasi-static
    rows = run_batch(scenarios)
    assert {r["loop"] for r in rows} == {"compiled-batch"}
    for sc, row in zip(scenarios, rows):
        alone = simulate(sc)
        assert alone.meta["code"] == "specialised"
        assert row["mise"] == pytest.approx(alone.metrics["mise"], rel=1e-9)
        for key in ("max_abs_voltage", "max_abs_current", "electrical_energy", "max_abs_torque", "rms_torque", "rms_voltage",
                    "max_abs_joint_torque"):
            np.testing.assert_allclose(row[key], alone.metrics[key], rtol=1e-9, err_msg=key)


def test_step_bound_names_the_electrical_pole():
    from flexjoint import load_scenario
    from flexjoint import simulate

    with pytest.raises(InputError, match=r"electrical pole R/L = 1\.6e\+04 /s"):
        simulate(load_scenario("paper-sim1-electric", {"drive.L": 1e-4, "simulation.t_final": 0.01}))


def _mujoco_open_loop(arm: FlexibleArm, dt: float, t_end: float, volts):
    model = mujoco.MjModel.from_xml_string(to_mjcf(arm, timestep=dt))
    data = mujoco.MjData(model)
    n = arm.n
    x = rest_state(arm, np.zeros(n), preload=True)
    data.qpos[:] = np.concatenate((x[:n], x[2 * n:3 * n]))
    if arm.drive.inductive:
        data.act[:] = x[4 * n:]
    ours = x.copy()
    for k in range(int(round(t_end / dt))):
        v = volts(k * dt)
        data.ctrl[:] = v
        mujoco.mj_step(model, data)
        k1 = flexible_dynamics(arm, ours, v)
        k2 = flexible_dynamics(arm, ours + 0.5 * dt * k1, v)
        k3 = flexible_dynamics(arm, ours + 0.5 * dt * k2, v)
        k4 = flexible_dynamics(arm, ours + dt * k3, v)
        ours = ours + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    theirs = np.concatenate((data.qpos[:n], data.qvel[:n], data.qpos[n:], data.qvel[n:],
                             data.act[:n] if arm.drive.inductive else []))
    return ours, theirs


def _volts(arm):
    hold = arm.drive.R * currents(arm, rest_state(arm, np.zeros(3), preload=True), np.zeros(3)) \
        if arm.drive.inductive else None
    g = arm.drive.r * np.array([0.0, 6.18, 1.0]) / arm.drive.km * arm.drive.R  # about the holding voltage

    def volts(t):
        base = hold if hold is not None else g
        return base + 3.0 * np.sin(2 * np.pi * 5.0 * t) * np.array([1.0, -1.0, 0.5])

    return volts


def test_mujoco_dcmotor_matches_the_quasi_static_circuit_to_rounding():
    """L = 0: MuJoCo's dcmotor under its RK4 is the same map as flexjoint's plant under RK4:
    0.2 s of a sinusoidal voltage (held per step) agree to 1e-10 rad on the links and 1e-9 rad on
    the rotors (measured: 1e-15 and 1e-13)."""
    arm = electric_arm(0.0)
    ours, theirs = _mujoco_open_loop(arm, 2.5e-4, 0.2, _volts(arm))
    n = arm.n
    assert np.abs(ours[:n]).max() > 1e-3
    np.testing.assert_allclose(theirs[:n], ours[:n], rtol=0, atol=1e-10)
    np.testing.assert_allclose(theirs[2 * n:3 * n], ours[2 * n:3 * n], rtol=0, atol=1e-9)


def test_mujoco_dcmotor_with_inductance_converges_at_first_order():
    """L > 0: MuJoCo advances the current by its exact first-order filter and feeds the stages the
    predicted current (actearly, forced on for dcmotor), a first-order scheme; flexjoint's RK4 is
    4th order. So the two differ by O(dt): halving dt halves the difference (ratio 1.8-2.2),
    and at dt = 2.5e-4 s it stays under 2 % of the current's range."""
    arm = electric_arm()
    n = arm.n
    diffs = []
    for dt in (5e-4, 2.5e-4, 1.25e-4):
        ours, theirs = _mujoco_open_loop(arm, dt, 0.1, _volts(arm))
        diffs.append(np.abs(theirs[4 * n:] - ours[4 * n:]).max())
    ratios = [diffs[0] / diffs[1], diffs[1] / diffs[2]]
    assert all(1.8 < r < 2.2 for r in ratios), (diffs, ratios)
    span = np.abs(ours[4 * n:]).max()
    assert diffs[1] < 0.02 * span, (diffs, span)


def test_current_loop_tracks_the_current_demand():
    """Under the PI loop the current follows i* = tau* / km: after the start-up transient the
    motor torque km i is the torque law's demand to 1e-3 relative."""
    arm = electric_arm()
    x0 = rest_state(arm, np.zeros(3), preload=True)
    ref = Septic(q0=0.0, q1=[0.3, 0.3, 0.3], duration=0.5)
    torque = FeedbackLinearization(arm, 200, 5)
    res = simulate_closed_loop(arm, torque + CurrentLoop(arm), ref, t_final=0.5, solver=RK4(2.5e-4), x0=x0)
    assert res.status == "ok"
    from flexjoint.control.base import Measurement

    late = res.t > 0.05
    demand = np.array([torque(t, Measurement(*(xk[k * 3:(k + 1) * 3] for k in range(4))), ref(t), np.zeros(0))[0]
                       for t, xk in zip(res.t[late][::50], res.x[late][::50])])
    np.testing.assert_allclose(res.motor_torque[late][::50], demand, rtol=1e-3, atol=1e-3 * np.abs(demand).max())


def test_voltage_law_tracks_and_is_refused_where_singular():
    """Fateh's voltage law (V1) tracks on the inductive drive; on the quasi-static circuit its
    closed loop is the singular (descriptor) system of the IJARS critique, and is refused. As
    L -> 0 its electromechanical mode sqrt(km kb / (L J)) grows like 1/sqrt(L): the loop
    stiffens towards that singularity. Its position gain must stay below B / J_m (eq. V2 of
    flexjoint.control.voltage, 0.04 /s here): kp = 0.03 /s tracks without ringing, kp = 2 /s
    rings at the 40 V supply, kp = 20 /s without a supply limit runs away."""
    arm = electric_arm()
    x0 = rest_state(arm, np.zeros(3), preload=True)
    from flexjoint.model.dynamics import mass_matrix

    runs = {kp: simulate_closed_loop(arm, VoltageControl(arm, vc_kp=kp), paper_reference(), t_final=20.0,
                                     solver=RK4(2.5e-4), x0=x0, v_max=None if kp > 10 else 40.0)
            for kp in (0.03, 2.0, 20.0)}
    d = arm.drive
    bound = (d.B / (d.J + d.r**2 * np.diag(mass_matrix(arm.rigid, np.zeros(3))))).min()  # (V2): kp < B / J_m
    assert 0.03 < bound < 2.0
    calm, ringing, runaway = runs[0.03], runs[2.0], runs[20.0]
    assert calm.status == "ok" and np.abs(calm.e).max() < 0.05 and np.abs(calm.voltage[:, 0]).max() < 5.0
    assert ringing.status == "ok" and np.abs(ringing.voltage[:, 0]).max() == pytest.approx(40.0)  # held by the supply
    assert runaway.status.startswith("diverged")  # no supply limit to hold it
    with pytest.raises(InputError, match="drive.L: the voltage control strategy is singular on a quasi-static circuit"):
        VoltageControl(electric_arm(0.0))
    mode = [np.sqrt(CIRCUIT["km"] * CIRCUIT["kb"] / (L * 2e-4)) for L in (4.8e-3, 4.8e-5)]
    assert mode[1] / mode[0] == pytest.approx(10.0)


def test_torque_law_on_an_electric_drive_needs_the_current_loop():
    from flexjoint import load_scenario

    with pytest.raises(InputError, match=r"controller.kind: 'fl\+compensator' outputs motor torque, but this drive "
                                         r"takes motor voltage; add a current loop"):
        load_scenario("paper-sim1-electric", {"controller.kind": "fl+compensator"})
    with pytest.raises(InputError, match="actuator.tau_max: this drive takes the motor voltage"):
        load_scenario("paper-sim1-electric", {"actuator.tau_max": 5.0})
    with pytest.raises(InputError, match="actuator.v_max: needs an electric drive"):
        load_scenario("paper-sim1", {"actuator.v_max": 40.0})
    with pytest.raises(InputError, match="controller.kind: a voltage law|the voltage control strategy needs an electric"):
        load_scenario("paper-sim1", {"controller.kind": "voltage"})


def test_electric_metrics_and_pbc_under_the_current_loop():
    """metrics.json of an electric run: peak voltage, current, and supply energy; the
    passivity-based baseline runs on the electric plant under the current loop."""
    from flexjoint import load_scenario
    from flexjoint import simulate

    res = simulate(load_scenario("paper-sim1-electric", {"simulation.t_final": 0.5}))
    m = res.metrics
    assert max(m["max_abs_voltage"]) <= 40.0 + 1e-12 and max(m["max_abs_current"]) > 20.0
    assert m["electrical_energy"][1] > 0
    np.testing.assert_allclose(m["max_abs_torque"], 0.26 * np.array(m["max_abs_current"]))
    arm = electric_arm()
    pbc = PassivityBased(arm) + CurrentLoop(arm)
    out = simulate_closed_loop(arm, pbc, paper_reference(), t_final=0.2, solver=RK4(2.5e-4),
                               x0=rest_state(arm, np.zeros(3), preload=True), v_max=40.0)
    assert out.status == "ok" and out.meta["loop"] == "compiled"


def _read_csv(path):
    import csv

    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return {name: np.array([float(r[k]) for r in rows[1:]]) for k, name in enumerate(rows[0])}


@pytest.mark.parametrize("inductance", [4.8e-3, 0.0], ids=["L>0", "L=0"])
def test_an_electric_runs_timeseries_holds_its_circuit(tmp_path, inductance):
    """timeseries.csv of an electric run holds v_j (V) and i_j (A), and tau_m_j is km i_j: the
    circuit L di/dt + R i + kb theta' - v rebuilt from the written samples (central differences
    at the written rate, 1 kHz) is below 1 % of max |v|."""
    from click.testing import CliRunner

    from flexjoint.cli.main import main

    out = tmp_path / "run"
    res = CliRunner().invoke(main, ["run", "paper-sim1-electric", "--out", str(out), "--no-figures", "--set",
                                    "simulation.t_final=0.5", "--set", f"drive.L={inductance}"])
    assert res.exit_code == 0, res.output
    col = _read_csv(out / "timeseries.csv")
    assert np.diff(col["t"]).max() == pytest.approx(1e-3)
    v_max = max(np.abs(col[f"v_{j}"]).max() for j in (1, 2, 3))
    assert v_max > 5.0
    for j in (1, 2, 3):
        i, v, dtheta = col[f"i_{j}"], col[f"v_{j}"], col[f"dtheta_{j}"]
        np.testing.assert_allclose(col[f"tau_m_{j}"], CIRCUIT["km"] * i, rtol=1e-15, atol=0)
        di = np.gradient(i, col["t"])
        residual = inductance * di + CIRCUIT["R"] * i + CIRCUIT["kb"] * dtheta - v
        assert np.abs(residual[1:-1]).max() < 0.01 * v_max, (j, np.abs(residual).max())
        if inductance == 0.0:
            assert np.abs(residual).max() < 1e-12 * v_max

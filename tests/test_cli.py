"""The command line: list, run, bad input (one line, exit 2, no traceback), divergence (exit 3)."""

import json
import subprocess
import sys

import pytest
from click.testing import CliRunner

from flexjoint.cli.main import main


def _run(args):
    return CliRunner().invoke(main, args, catch_exceptions=False)


def test_list_shows_paper_scenarios():
    res = _run(["list"])
    assert res.exit_code == 0
    for name in ("paper-sim1", "paper-sim1-nocomp", "paper-sim2", "paper-sim2-stiff"):
        assert name in res.output


def test_run_writes_all_outputs(tmp_path):
    out = tmp_path / "run"
    res = _run(["run", "paper-sim1", "--out", str(out), "--set", "simulation.t_final=0.1",
                "--set", "drive.K=2e4"])
    assert res.exit_code == 0, res.output
    assert "paper-sim1 (" in res.output and "): ok" in res.output and "MISE=" in res.output  # the name records --set
    metrics = json.loads((out / "metrics.json").read_text())
    for key in ("mise", "rms_error", "max_abs_error", "max_abs_torque", "status", "t_final"):
        assert key in metrics
    assert metrics["status"] == "ok" and metrics["t_final"] == pytest.approx(0.1)
    assert len(metrics["max_abs_error"]) == 3
    resolved = (out / "scenario.toml").read_text()
    assert "K = 20000.0" in resolved and "t_final = 0.1" in resolved
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[:2] == ["t", "q_ref_1"] and "tau_m_3" in header and "f_hat_2_9" in header
    figures = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert {"tracking_error.png", "motor_torque.png", "reference.png", "f_hat_joint2.png"} <= set(figures)


BAD = [
    (["run", "no-such-scenario"], "scenario: unknown scenario"),
    (["run", "missing.toml"], "scenario: file"),
    (["run", "MALFORMED"], "not valid TOML"),
    (["run", "paper-sim1", "--set", "drive.stiffness=1e4"], "drive.stiffness: unknown key"),
    (["run", "paper-sim1", "--set", "simulation.dt=fast"], "simulation.dt: Input should be a valid number"),
    (["run", "paper-sim1", "--set", "arm.links.2.mass=0"], "arm.links.2.mass: Input should be greater than 0"),
    (["run", "paper-sim1", "--set", "drive.K=-1e4"], "drive.K: Input should be greater than 0"),
    (["run", "paper-sim1", "--set", "drive.J=0"], "drive.J: Input should be greater than 0"),
    (["run", "paper-sim1", "--set", "simulation.dt=-1e-4"], "simulation.dt: Input should be greater than 0"),
    (["run", "paper-sim1", "--set", "arm.links.1.inertia=[0.34, -0.36, 0.31]"], "arm.links.1.inertia: must be positive definite"),
    (["run", "paper-sim1", "--set", "simulation.dt=0.01", "--set", "simulation.t_final=1"], "exceeds the RK4 stability bound"),
    (["run", "paper-sim1", "--set", "drive.K=[1e4, 2e4]"], "drive.K: needs 1 value (broadcast) or 3 values"),
    (["run", "paper-sim1", "--set", "drive.K"], "--set: expected key=value"),
    (["run", "paper-sim1", "--set", "controller.kind=pid"], "controller.kind: 'pid' is not valid"),
    (["run", "paper-sim1", "--set", "arm.links.4.mass=1"], "arm.links: has 3 entries"),
    (["run", "paper-sim1", "--set", "simulation.solver=euler"], "simulation.solver: Input should be"),
    # references, robust options, conditions
    (["run", "paper-sim1", "--set", "reference.frequency=1"], "reference.frequency does not apply to kind = 'cubic'"),
    (["run", "paper-sim1", "--set", "reference.kind=sine"], "reference.amplitude is required"),
    (["run", "paper-sim1", "--set", "disturbance.kind=step", "--set", "disturbance.frequency=2"],
     "disturbance.frequency does not apply to kind = 'step'"),
    (["run", "paper-sim1", "--set", "payload.com=[0, 0, 0.1]"], "payload.com is set but payload.mass = 0"),
    (["run", "paper-sim1", "--set", "noise.seed=3"], "noise.seed is set but every noise level is 0"),
    (["run", "paper-sim1", "--set", "controller.kind=fl+sp"], "combines fl and sp"),
    (["run", "paper-sim1", "--set", "controller.kind=pd", "--set", "controller.kp=100"],
     "controller.kp: is used only by the fl or sp part"),
    (["run", "paper-sim1", "--set", "noise.q=1e-4", "--set", "simulation.solver=DOP853", "--set", "simulation.t_final=0.01"],
     "noise: measurement noise needs simulation.solver"),
    (["run", "paper-sim1", "--set", "actuator.tau_max=0"], "actuator.tau_max: Input should be greater than 0"),
    (["run", "paper-sim1", "--set", "model_error.mass=[1.0, 1.2]"], "model_error.mass: needs 1 or 3 values"),
    (["run", "paper-sim1", "--set", "controller.kind=efl", "--set", "controller.efl_poles=[-1, -2, 3, -4]"],
     "controller.efl_poles: needs 4 real negative poles"),
    (["run", "paper-sim1", "--set", "controller.sigma_mod=-1"], "controller.sigma_mod: Input should be greater than or equal to 0"),
    (["run", "paper-sim1", "--set", "disturbance.kind=gust"], "disturbance.kind: Input should be"),
    # compare
    (["compare", "paper-sim1", "--controllers", "fl,nope", "--out", "x"], "--controllers: unknown name 'nope'"),
    (["compare", "paper-sim1", "--controllers", "fl", "--conditions", "storm", "--out", "x"],
     "--conditions: unknown name 'storm'"),
    (["compare", "paper-sim1", "--controllers", "fl", "--set", "drive.KK=1", "--out", "x"], "drive.KK: unknown key"),
    (["compare", "paper-sim1", "--controllers", "pd", "--set", "controller.kp=1", "--out", "x"],
     "controller.kp: is used only by the fl or sp part"),
    (["compare", "nope", "--controllers", "fl", "--out", "x"], "scenario: unknown scenario"),
]


@pytest.mark.parametrize("args,message", BAD, ids=[m for _, m in BAD])
def test_bad_input_is_one_line_exit_2(args, message, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "MALFORMED").write_text("name = [unclosed\n")
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 2, res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)
    lines = res.output.strip().splitlines()
    assert len(lines) == 1, res.output
    assert lines[0].startswith("flexjoint: error: ") and message in lines[0], lines[0]
    assert "Traceback" not in res.output


def test_unwritable_output_is_one_line_exit_2(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    res = CliRunner().invoke(main, ["run", "paper-sim1", "--set", "simulation.t_final=0.01",
                                    "--out", str(blocker / "sub")])
    assert res.exit_code == 2
    assert res.output.strip().startswith("flexjoint: error: ") and len(res.output.strip().splitlines()) == 1


def test_missing_argument_is_a_usage_error():
    res = CliRunner().invoke(main, ["run"])
    assert res.exit_code == 2 and "Missing argument" in res.output


def test_divergence_exits_3_and_keeps_partial_results(tmp_path):
    out = tmp_path / "div"
    res = _run(["run", "paper-sim2", "--out", str(out), "--set", "simulation.t_final=1", "--no-figures"])
    assert res.exit_code == 3
    assert "diverged at t=" in res.output
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"].startswith("diverged at t=") and 0 < metrics["t_final"] < 1
    assert f"MISE={metrics['mise']:.4g} rad^2 (over 0 … {metrics['t_final']:.4g} s)" in res.output
    rows = (out / "timeseries.csv").read_text().splitlines()
    assert len(rows) > 10


def test_console_script_reports_errors_without_traceback(tmp_path):
    """The installed entry point, end to end in a subprocess."""
    proc = subprocess.run([sys.executable, "-m", "flexjoint.cli.main", "run", "paper-sim1", "--set", "drive.K=0"],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "flexjoint: error: drive.K: Input should be greater than 0 (got 0)"
    assert proc.stdout == ""


def test_robots_lists_the_robot_files_a_scenario_takes():
    """``flexjoint robots``: the URDF files of example-robot-data as arm.urdf strings, with their
    joints and the tips a chain can end at; every built-in robot scenario's file is among them."""
    import tomllib

    from flexjoint.scenario.schema import scenario_dir

    res = _run(["robots"])
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    used = [tomllib.loads(f.read_text()).get("arm", {}).get("urdf") for f in scenario_dir().iterdir()
            if f.name.endswith(".toml")]
    used = [u for u in used if u]
    assert len(used) >= 2
    for urdf in used:
        line = next(ln for ln in lines if ln.startswith(urdf + " "))
        assert "moving joints" in line and "[" in line
    panda = next(ln for ln in lines if ln.startswith("example-robot-data:panda_description/urdf/panda.urdf "))
    assert " 9 moving joints" in panda and "panda_hand_tcp (7)" in panda and "[panda-elastic]" in panda
    xarm = next(ln for ln in lines if ln.startswith("example-robot-data:xarm_description/urdf/xarm7.urdf "))
    assert "link_eef (7)" in xarm
    # each listed string loads as it stands
    import flexjoint

    assert flexjoint.load_urdf(xarm.split()[0]).n == 7
    assert "cannot be read" in lines[-1]
    every = _run(["robots", "--all"]).output
    assert "is not positive definite" in every

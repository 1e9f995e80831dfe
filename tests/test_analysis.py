"""Looking at results (issue 16): result.plot, and the run's figures drawn by the same code."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from flexjoint import load_scenario
from flexjoint import simulate  # noqa: E402
from flexjoint.util.errors import InputError  # noqa: E402


@pytest.fixture(scope="module")
def result():
    return simulate(load_scenario("paper-sim1", {"simulation.t_final": 0.2}))


@pytest.mark.parametrize("kind", ["errors", "torques", "deflections", "reference", "weights", "f_hat"])
def test_result_plot_returns_the_figure(result, kind):
    fig = result.plot(kind)
    assert isinstance(fig, Figure) and fig.axes and fig.axes[0].lines
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_result_plot_draws_what_it_says(result):
    import matplotlib.pyplot as plt

    fig = result.plot("deflections")
    r = np.asarray(result.meta["r"])
    np.testing.assert_allclose(fig.axes[0].lines[1].get_ydata(), r[1] * result.theta[:, 1] - result.q[:, 1])
    assert fig.axes[0].get_ylabel() == "r theta - q (rad)"
    plt.close(fig)
    fig = result.plot("weights", joint=3)
    assert len(fig.axes[0].lines) == 9 and "joint 3" in fig.axes[0].get_title()
    np.testing.assert_allclose(fig.axes[0].lines[4].get_ydata(), result.weights["f_hat"][:, 2, 4])
    plt.close(fig)


def test_result_plot_refuses_what_it_cannot_draw(result):
    with pytest.raises(InputError, match="kind: unknown plot 'bode'"):
        result.plot("bode")
    with pytest.raises(InputError, match="kind: voltages needs an electric drive"):
        result.plot("voltages")
    with pytest.raises(InputError, match=r"joint: must be 1..3"):
        result.plot("weights", joint=4)


def test_cli_figures_are_drawn_by_the_same_functions(result, tmp_path, monkeypatch):
    """flexjoint run's figures (plots.run_figures) call the functions result.plot dispatches to."""
    from flexjoint.results import plots

    called = []
    for kind, fn in list(plots.KINDS.items()):
        def spy(*args, _fn=fn, _kind=kind, **kwargs):
            called.append(_kind)
            return _fn(*args, **kwargs)
        monkeypatch.setitem(plots.KINDS, kind, spy)
        monkeypatch.setattr(plots, fn.__name__, spy)
    plots.run_figures(result, tmp_path)
    assert {"reference", "errors", "torques", "deflections"} <= set(called)
    result.plot("errors")
    assert called.count("errors") == 2


def test_a_set_run_records_its_overrides(tmp_path):
    """scenario.toml, the name, the provenance and the figure titles of a --set run say what was
    changed, and the unchanged scenario's dt study is marked as not applying."""
    import tomllib

    from click.testing import CliRunner

    from flexjoint.cli.main import main

    res = CliRunner().invoke(main, ["run", "paper-sim1", "--set", "drive.K=5e4", "--set", "simulation.t_final=0.1",
                                    "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    saved = tomllib.loads((tmp_path / "scenario.toml").read_text())
    assert saved["name"] == "paper-sim1 (drive.K=50000, simulation.t_final=0.1)"
    assert saved["provenance"]["overrides"] == "drive.K=50000, simulation.t_final=0.1"
    assert saved["provenance"]["dt_study"]["applies"] is False
    assert "paper-sim1 (drive.K=50000" in res.output


def test_a_horizon_shorter_than_the_reference_warns_once(capsys):
    from flexjoint.scenario import api

    api._warned.clear()
    for _ in range(2):
        simulate(load_scenario("paper-sim1", {"simulation.t_final": 0.05}))
    err = capsys.readouterr().err
    assert err.count("simulation.t_final = 0.05 s ends before the reference does (reference.duration = 20 s)") == 1
    simulate(load_scenario("paper-sim1", {"simulation.t_final": 0.05, "reference.duration": 0.05}))
    assert "ends before" not in capsys.readouterr().err


def test_animation_of_a_run_folder_and_of_a_result(tmp_path):
    """flexjoint animate RUN_DIR writes a GIF with one frame per 1/fps of animation, the arm's
    joints where the kinematics put them; result.animate does the same from Python."""
    from click.testing import CliRunner
    from PIL import Image

    from flexjoint.results.animate import joint_positions
    from flexjoint.cli.main import main
    from flexjoint.model.dynamics import end_effector

    run = tmp_path / "run"
    res = CliRunner().invoke(main, ["run", "paper-sim1", "--set", "simulation.t_final=1.0", "--no-figures",
                                    "--out", str(run)])
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(main, ["animate", str(run), "--fps", "10", "--speed", "0.5"])
    assert res.exit_code == 0, res.output
    with Image.open(run / "arm.gif") as im:
        assert im.n_frames == 21  # 1 s at half speed, 10 frames per second, both ends
    result = simulate(load_scenario("paper-sim1", {"simulation.t_final": 0.2}))
    path = result.animate(tmp_path / "r.gif", fps=5)
    assert path.is_file()
    xyz = joint_positions(result.arm.rigid, result.q[-1:])[0]
    np.testing.assert_allclose(xyz[-1], end_effector(result.arm.rigid, result.q[-1]))
    res = CliRunner().invoke(main, ["animate", str(run), "--out", str(tmp_path / "a.avi")])
    assert res.exit_code == 2 and "give a .gif or .mp4 file" in res.output
    res = CliRunner().invoke(main, ["animate", str(tmp_path)])
    assert res.exit_code == 2 and "has no scenario.toml" in res.output


def test_mp4_animation_through_imageio_ffmpeg(tmp_path):
    """An .mp4 goes through ffmpeg (the binary of imageio-ffmpeg, in the test extra); its frame
    count is what the frame rate and speed give."""
    import subprocess

    import imageio_ffmpeg

    result = simulate(load_scenario("paper-sim1", {"simulation.t_final": 0.5}))
    path = result.animate(tmp_path / "arm.mp4", fps=10, speed=0.5)
    probe = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-i", str(path), "-map", "0:v:0", "-c", "copy",
                            "-f", "null", "-"], capture_output=True, text=True)
    frames = [line for line in probe.stderr.splitlines() if line.startswith("frame=")]
    assert frames and int(frames[-1].split("frame=")[1].split()[0]) == 11

"""Monte Carlo statistics of sweeps (issue 16, point 1): sweep-summary with Wilson intervals,
histogram and ECDF plots, wildcard sample keys."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from flexjoint.cli.main import main
from flexjoint.util.errors import InputError
from flexjoint.scenario.schema import load_scenario
from flexjoint.studies.sweep import run_sweep
from flexjoint.studies.sweep.design import make_design, parse_sample
from flexjoint.studies.sweep.stats import LOST_TRACKING, markdown, summary, wilson


def test_wilson_interval_matches_the_closed_form():
    """The Wilson score interval, (p + z^2/2n +- z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)."""
    for k, n in ((0, 10), (3, 40), (40, 40), (17, 1000)):
        z, p = 1.959963984540054, k / n
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
        low, high = wilson(k, n)
        assert low == pytest.approx(centre - half, abs=1e-12) and high == pytest.approx(centre + half, abs=1e-12)


def _rows():
    rng = np.random.default_rng(0)
    rows = []
    for k in (1e4, 3e4):
        for i in range(50):
            status = "ok" if i % 10 else "diverged at t=1 s (x)"
            err = 0.9 if i == 1 else 0.01  # one ok run that lost tracking per point
            rows.append({"run_id": f"{k}-{i}", "drive.K": k, "drive.J": rng.uniform(), "status": status,
                         "mise": float(rng.lognormal(-10, 2.5)), "max_abs_error.1": err, "max_abs_error.2": 0.001})
    return rows


def test_summary_per_grid_point():
    rows = _rows()
    res = summary(rows, by=["drive.K"])
    assert len(res["points"]) == 2 and res["lost_tracking_rad"] == LOST_TRACKING
    for p in res["points"]:
        group = [r for r in rows if r["drive.K"] == p["point"]["drive.K"]]
        ok = [r["mise"] for r in group if r["status"] == "ok"]
        assert p["runs"] == 50 and p["failures"] == 6  # 5 diverged + 1 lost tracking
        assert p["p_fail"] == pytest.approx(0.12) and p["p_fail_95"] == pytest.approx(list(wilson(6, 50)))
        m = p["metrics"]["mise"]
        assert m["count"] == 45 and m["unit"] == "rad^2"
        assert m["mean"] == pytest.approx(np.mean(ok)) and m["std"] == pytest.approx(np.std(ok, ddof=1))
        assert [m["p5"], m["p50"], m["p95"]] == pytest.approx(list(np.percentile(ok, [5, 50, 95])))
    text = markdown(res)
    assert "### drive.K = 10000.0" in text and "P(fail) = 0.12, 95 % Wilson interval" in text
    assert "| mise | rad^2 | 45 |" in text


def test_summary_errors():
    with pytest.raises(InputError, match="--by: 'drive.B' is not a varied parameter"):
        summary(_rows(), by=["drive.B"])
    with pytest.raises(InputError, match="--metric: 'energy' is not a column"):
        summary(_rows(), metrics=["energy"])


def test_wildcard_sample_draws_one_factor_per_link():
    base = load_scenario("paper-sim1").model_dump()
    design = make_design(base, [], [parse_sample("arm.links.*.mass=uniform(0.9,1.1)*")], 4, 0)
    assert design.keys == ("arm.links.1.mass", "arm.links.2.mass", "arm.links.3.mass")
    masses = np.array([[r.overrides[k] for k in design.keys] for r in design.runs])
    nominal = np.array([ln["mass"] for ln in base["arm"]["links"]])
    factors = masses / nominal
    assert np.all((factors > 0.9) & (factors < 1.1)) and len({tuple(f) for f in factors.round(12)}) == 4
    assert not np.allclose(factors[:, 0], factors[:, 1])  # independent draws per link
    with pytest.raises(InputError, match=r"--sample arm.joints.\*.mass: matches no value"):
        make_design(base, [], [parse_sample("arm.joints.*.mass=uniform(0.9,1.1)*")], 4, 0)


def test_sweep_summary_and_distribution_plots_from_the_cli(tmp_path):
    run_sweep("paper-sim1", tmp_path, grid=["drive.K=1e4,3e4"], sample=["arm.links.*.mass=uniform(0.9,1.1)*"],
              samples=4, seed=1, overrides={"simulation.t_final": 0.2}, quiet=True)
    res = CliRunner().invoke(main, ["sweep-summary", str(tmp_path), "--metric", "mise"])
    assert res.exit_code == 0, res.output
    data = json.loads((tmp_path / "summary.json").read_text())
    assert [p["point"]["drive.K"] for p in data["points"]] == [1e4, 3e4]
    assert all(p["runs"] == 4 and p["metrics"]["mise"]["count"] == 4 for p in data["points"])
    assert (tmp_path / "summary.md").read_text().startswith("### drive.K = 10000.0")
    for kind in ("hist", "ecdf"):
        res = CliRunner().invoke(main, ["sweep-plot", str(tmp_path), "--kind", kind, "--x", "drive.K"])
        assert res.exit_code == 0, res.output
        assert (tmp_path / f"sweep_{kind}_mise_by_drive.K.png").is_file()
    res = CliRunner().invoke(main, ["sweep-plot", str(tmp_path), "--kind", "hist", "--y", "drive.K"])
    assert res.exit_code == 2 and "a hist groups by --x only" in res.output


def test_distribution_figure_axes_have_units():
    from flexjoint.studies.sweep.distribution import distribution_figure

    rows = _rows()
    fig = distribution_figure(rows, ["drive.K", "drive.J"], "mise", "ecdf", by="drive.K")
    ax = fig.axes[0]
    assert ax.get_xlabel() == "mise (rad^2)" and ax.get_xscale() == "log" and len(ax.lines) == 2
    ys = ax.lines[0].get_ydata()
    assert ys[-1] == pytest.approx(1.0) and np.all(np.diff(ys) >= 0)
    assert "10 runs not ok or not finite" in ax.get_title()

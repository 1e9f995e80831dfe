"""Figures and the summary of a sweep's results table, on synthetic tables."""

from __future__ import annotations

import json

import matplotlib.image as mpimg
import numpy as np
import pytest
from matplotlib.collections import PathCollection
from matplotlib.colors import LogNorm

from flexjoint.util.errors import InputError
from flexjoint.studies.sweep.plot import figure, parameters, status_class, summary, sweep_plot
from flexjoint.studies.sweep.store import write_table

KS = [10.0, 100.0, 1000.0, 10000.0]
JS = [0.01, 0.1, 1.0]
#: (K, J) cells of the grid that diverge.
DIVERGED = {(10.0, 0.1), (10.0, 1.0), (10000.0, 0.01)}


def run(i: int, params: dict, mise: float | None, status: str = "ok") -> dict:
    row = {"run_id": f"{i:016x}", "scenario": "paper-3dof", **params, "seed": 7, "sample": i, "mise": mise,
           "t_final": 5.0 if status == "ok" else 0.1, "status": status, "loop": "fused", "wall_time": 0.2 + 0.01 * i}
    for j in (1, 2, 3):
        for name in ("rms_error", "max_abs_error", "max_abs_torque"):
            row[f"{name}.{j}"] = None if mise is None else j * float(np.sqrt(mise))
    return row


def grid_mise(K: float, J: float) -> float:
    return 1e-2 * J**1.5 / K


def grid_rows() -> list[dict]:
    """4 x 3 grid over drive.K x drive.J; three cells diverge (mise missing or huge)."""
    rows = []
    for K in KS:
        for J in JS:
            i = len(rows)
            if (K, J) in DIVERGED:
                rows.append(run(i, {"drive.K": K, "drive.J": J}, None if i % 2 else 1e30, "diverged at t=0.1 s"))
            else:
                rows.append(run(i, {"drive.K": K, "drive.J": J}, grid_mise(K, J)))
    return rows


def monte_carlo_rows(n: int = 50) -> tuple[list[dict], int]:
    rng = np.random.default_rng(3)
    rows, bad = [], 0
    for i in range(n):
        p = {"drive.K": float(10 ** rng.uniform(1, 4)), "drive.J": float(rng.uniform(0.01, 1.0)),
             "controller.gamma": float(rng.uniform(1, 10))}
        if p["drive.K"] < 30:
            rows.append(run(i, p, None, "diverged at t=0.05 s"))
            bad += 1
        else:
            rows.append(run(i, p, 1e-2 * p["drive.J"] / p["drive.K"]))
    return rows, bad


def red_x(ax):
    lines = [ln for ln in ax.get_lines() if ln.get_label().startswith("diverged/failed")]
    assert len(lines) <= 1
    return lines[0] if lines else None


def assert_png(path, name):
    assert path.name == name and path.is_file()
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300


@pytest.fixture(params=["parquet", "csv"])
def grid_dir(request, tmp_path):
    write_table(tmp_path / f"runs.{request.param}", grid_rows())
    return tmp_path


def test_status_class():
    assert [status_class(s) for s in ("ok", "diverged at t=0.134 s", "failed (nan)", "invalid (K < 0)", None, "?")] \
        == ["ok", "diverged", "failed", "invalid", "failed", "failed"]


def test_parameters_inferred_or_from_sidecar(tmp_path):
    rows = grid_rows()
    assert parameters(rows) == ["drive.K", "drive.J"]
    (tmp_path / "sweep.json").write_text(json.dumps({"keys": ["drive.J", "drive.K"], "seed": 7}))
    assert parameters(rows, tmp_path) == ["drive.J", "drive.K"]
    (tmp_path / "sweep.json").write_text(json.dumps({"seed": 7}))
    assert parameters(rows, tmp_path) == ["drive.K", "drive.J"]


def test_sweep_plot_writes_png_both_formats(grid_dir):
    assert_png(sweep_plot(grid_dir, "drive.K", "mise"), "sweep_mise_vs_drive.K.png")
    assert_png(sweep_plot(grid_dir, "drive.K", "max_abs_torque.2", y="drive.J"),
               "sweep_max_abs_torque.2_vs_drive.K_drive.J.png")
    custom = sweep_plot(grid_dir, "drive.J", "wall_time", fig_path=grid_dir / "figs" / "w.png")
    assert_png(custom, "w.png")


def test_multi_line_marks_diverged_at_top_edge():
    fig = figure(grid_rows(), ["drive.K", "drive.J"], "drive.K", "mise")
    ax = fig.axes[0]
    lines = [ln for ln in ax.get_lines() if ln.get_label().startswith("drive.J=")]
    assert [ln.get_label() for ln in lines] == ["drive.J=0.01", "drive.J=0.1", "drive.J=1"]
    for ln in lines:  # sorted by x, only ok runs
        assert np.all(np.diff(ln.get_xdata()) > 0)
    assert sum(len(ln.get_xdata()) for ln in lines) == 12 - len(DIVERGED)
    bad = red_x(ax)
    assert bad.get_label() == f"diverged/failed ({len(DIVERGED)})"
    assert sorted(bad.get_xdata()) == sorted(K for K, _ in DIVERGED)
    assert np.allclose(bad.get_ydata(), 0.97)
    # blended transform: data x, axes y
    assert bad.get_transform().contains_branch_seperately(ax.transData) == (True, False)
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"  # K and mise span > 2 decades


def test_single_line_and_log_switch(tmp_path):
    rows = [run(i, {"drive.K": K}, 1e-3 * (1 + i)) for i, K in enumerate([300.0, 100.0, 200.0])]
    rows.append(run(3, {"drive.K": 50.0}, None, "failed (solver)"))
    write_table(tmp_path / "runs.csv", rows)
    path = sweep_plot(tmp_path, "drive.K", "mise")
    assert_png(path, "sweep_mise_vs_drive.K.png")
    ax = figure(rows, ["drive.K"], "drive.K", "mise").axes[0]
    (line,) = [ln for ln in ax.get_lines() if not ln.get_label().startswith("diverged")]
    assert list(line.get_xdata()) == [100.0, 200.0, 300.0]
    assert list(line.get_ydata()) == pytest.approx([2e-3, 3e-3, 1e-3])
    assert len(red_x(ax).get_xdata()) == 1
    assert ax.get_xscale() == "linear" and ax.get_yscale() == "linear"  # < 2 decades
    ax = figure(rows, ["drive.K"], "drive.K", "mise", log=True).axes[0]
    assert ax.get_yscale() == "log"
    ax = figure(grid_rows(), ["drive.K", "drive.J"], "drive.K", "mise", log=False).axes[0]
    assert ax.get_xscale() == "linear" and ax.get_yscale() == "linear"


def test_monte_carlo_scatter(tmp_path):
    rows, n_bad = monte_carlo_rows()
    assert 0 < n_bad < 50
    params = ["drive.K", "drive.J", "controller.gamma"]
    ax = figure(rows, params, "drive.K", "mise").axes[0]
    (dots,) = [c for c in ax.collections if isinstance(c, PathCollection)]
    assert len(dots.get_offsets()) == 50 - n_bad
    assert len(red_x(ax).get_xdata()) == n_bad
    assert ax.get_xscale() == "log"
    write_table(tmp_path / "runs.parquet", rows)
    assert_png(sweep_plot(tmp_path, "drive.K", "mise"), "sweep_mise_vs_drive.K.png")


def test_continuous_scatter_coloured_by_metric(tmp_path):
    rows, n_bad = monte_carlo_rows()
    fig = figure(rows, ["drive.K", "drive.J", "controller.gamma"], "drive.K", "mise", y="drive.J")
    ax = fig.axes[0]
    assert not ax.images
    (dots,) = [c for c in ax.collections if isinstance(c, PathCollection)]
    ok = [r for r in rows if r["status"] == "ok"]
    assert np.allclose(np.sort(dots.get_array()), np.sort([r["mise"] for r in ok]))
    bad = red_x(ax)
    assert len(bad.get_xdata()) == n_bad
    assert sorted(bad.get_ydata()) == sorted(r["drive.J"] for r in rows if r["status"] != "ok")
    assert len(fig.axes) == 2  # colour bar
    write_table(tmp_path / "runs.csv", rows)
    assert_png(sweep_plot(tmp_path, "drive.K", "mise", y="drive.J"), "sweep_mise_vs_drive.K_drive.J.png")


def test_heatmap_masks_exactly_the_diverged_cells():
    rows = grid_rows()
    ax = figure(rows, ["drive.K", "drive.J"], "drive.K", "mise", y="drive.J").axes[0]
    data = ax.images[0].get_array()
    assert data.shape == (len(JS), len(KS))  # rows: J, columns: K
    expected_mask = np.array([[(K, J) in DIVERGED for K in KS] for J in JS])
    assert np.array_equal(np.ma.getmaskarray(data), expected_mask)
    expected = np.array([[grid_mise(K, J) for K in KS] for J in JS])
    assert np.allclose(data.filled(np.nan)[~expected_mask], expected[~expected_mask])
    assert isinstance(ax.images[0].norm, LogNorm)
    assert ax.images[0].norm.vmax == pytest.approx(expected[~expected_mask].max())  # 1e30 left out
    (cross,) = [ln for ln in ax.get_lines() if ln.get_label().startswith("no ok run")]
    cells = {(KS[int(j)], JS[int(i)]) for j, i in zip(cross.get_xdata(), cross.get_ydata())}
    assert cells == DIVERGED
    assert "median" not in ax.get_title()


def test_heatmap_median_over_repeated_cells():
    rows = []
    for K in KS[:2]:
        for J in JS[:2]:
            for g, scale in ((1.0, 1.0), (5.0, 3.0)):
                status = "ok"
                if (K, J) == (10.0, 0.01) or ((K, J) == (100.0, 0.1) and g == 5.0):
                    status = "diverged at t=0.2 s"
                rows.append(run(len(rows), {"drive.K": K, "drive.J": J, "controller.gamma": g}, scale * J / K, status))
    ax = figure(rows, ["drive.K", "drive.J", "controller.gamma"], "drive.K", "mise", y="drive.J").axes[0]
    data = ax.images[0].get_array()
    assert np.array_equal(np.ma.getmaskarray(data), [[True, False], [False, False]])
    assert data[1, 1] == pytest.approx(0.1 / 100)  # only the ok run of a half-diverged cell
    assert data[0, 1] == pytest.approx(2 * 0.01 / 100)  # median of 1x and 3x
    assert "median over 2 runs per cell" in ax.get_title()
    hatched = [p for p in ax.patches if p.get_hatch()]
    assert [(p.get_x() + 0.5, p.get_y() + 0.5) for p in hatched] == [(1, 1)]


def test_text_parameter_is_categorical(tmp_path):
    labels = ["[1000.0, 100.0, 100.0]", "[100.0, 10.0, 10.0]", "[300.0, 30.0, 30.0]"]
    rows = [run(i, {"drive.K": s}, 1e-3 * (i + 1)) for i, s in enumerate(labels)]
    write_table(tmp_path / "runs.csv", rows)
    assert_png(sweep_plot(tmp_path, "drive.K", "mise"), "sweep_mise_vs_drive.K.png")
    ax = figure(rows, ["drive.K"], "drive.K", "mise").axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == [labels[1], labels[2], labels[0]]
    (line,) = ax.get_lines()
    assert list(line.get_xdata()) == [0, 1, 2] and list(line.get_ydata()) == pytest.approx([2e-3, 3e-3, 1e-3])


def test_summary_counts_fractions_and_best(grid_dir):
    rows = grid_rows()
    rows[0]["status"], rows[4]["status"] = "failed (nan in state)", "invalid (drive.J <= 0)"
    assert (rows[0]["drive.K"], rows[0]["drive.J"], rows[4]["drive.K"], rows[4]["drive.J"]) == (10, 0.01, 100, 0.1)
    text = summary(rows)
    assert "12 runs of paper-3dof" in text
    assert "status: 7 ok, 3 diverged, 1 failed, 1 invalid" in text
    assert "stable (ok / all): 58.3 % (7 of 12)" in text
    # K=10: J=0.01 failed, J=0.1 and 1 diverged; K=100: J=0.1 invalid; K=1e4: J=0.01 diverged
    assert "drive.K:  10: 0/3 (0.0 %);  100: 2/3 (66.7 %);  1000: 3/3 (100.0 %);  1e+04: 2/3 (66.7 %)" in text
    assert "drive.J:  0.01: 2/4 (50.0 %);  0.1: 2/4 (50.0 %);  1: 3/4 (75.0 %)" in text
    table = text.split("smallest first):\n")[1].splitlines()
    assert table[0].split() == ["#", "run_id", "drive.K", "drive.J", "mise"]
    ok = [r for r in rows if r["status"] == "ok"]
    best = min(ok, key=lambda r: r["mise"])
    first = table[1].split()
    assert first[:2] == ["1", best["run_id"]] and first[-1] == f"{best['mise']:.4g}"
    assert len(table) == 1 + 5
    assert summary(rows, metric="wall_time", top=2).split("smallest first):\n")[1].splitlines()[1].split()[1] \
        == min(ok, key=lambda r: r["wall_time"])["run_id"]
    from_dir = summary(grid_dir)  # the unmodified grid
    assert "status: 9 ok, 3 diverged, 0 failed, 0 invalid" in from_dir and "75.0 % (9 of 12)" in from_dir


def test_summary_monte_carlo_fits_100_columns():
    rows, n_bad = monte_carlo_rows()
    for r in rows:
        r.update({f"arm.links.{k}.mass": 1.0 + 0.1 * r["sample"] for k in (1, 2, 3)})
        r["drive.damping"] = "[0.1, 0.1, 0.1]"
    text = summary(rows, top=3)
    assert f"status: {50 - n_bad} ok, {n_bad} diverged" in text
    assert "not broken down (more than 12 values): drive.K (50), drive.J (50), controller.gamma (50)," in text
    assert "drive.damping:  [0.1, 0.1, 0.1]: " in text
    assert max(len(line) for line in text.splitlines()) <= 100
    best = min((r for r in rows if r["status"] == "ok"), key=lambda r: r["mise"])
    assert text.split("smallest first):\n")[1].splitlines()[0].split()[:2] == ["1.", best["run_id"]]


def test_errors_name_the_field_and_choices(grid_dir):
    with pytest.raises(InputError, match=r"^--x: 'drive\.k' is not a column; choose from drive\.K, drive\.J$"):
        sweep_plot(grid_dir, "drive.k", "mise")
    with pytest.raises(InputError, match=r"^--x: 'mise' is not a varied parameter; choose from drive\.K, drive\.J"):
        sweep_plot(grid_dir, "mise", "mise")
    with pytest.raises(InputError, match=r"^--y: 'gamma' is not a column; choose from drive\.K, drive\.J"):
        sweep_plot(grid_dir, "drive.K", "mise", y="gamma")
    with pytest.raises(InputError, match=r"^--y: must differ from x \('drive\.K'\); choose from drive\.J$"):
        sweep_plot(grid_dir, "drive.K", "mise", y="drive.K")
    with pytest.raises(InputError, match=r"^--metric: unknown column 'MISE'; choose from .*\bmise\b.*max_abs_torque\.3"):
        sweep_plot(grid_dir, "drive.K", "MISE")
    with pytest.raises(InputError, match=r"^--metric: column 'status' is not numeric; choose from .*wall_time") as exc:
        summary(grid_dir, metric="status")
    assert exc.value.field == "--metric" and "\n" not in str(exc.value)
    assert not list(grid_dir.glob("*.png"))


def test_errors_empty_table_and_no_table(tmp_path):
    with pytest.raises(InputError, match=r"^--out: no results table .* in "):
        sweep_plot(tmp_path, "drive.K", "mise")
    for fmt in ("csv", "parquet"):
        d = tmp_path / fmt
        d.mkdir()
        write_table(d / f"runs.{fmt}", [])
        with pytest.raises(InputError, match="has no runs"):
            sweep_plot(d, "drive.K", "mise")
        with pytest.raises(InputError, match="has no runs"):
            summary(d)
    with pytest.raises(InputError, match="has no runs"):
        summary([])

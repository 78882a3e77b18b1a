"""bvs_theory.plots and the figure modules: figures, axes, units, and CSV = plotted numbers."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

import bvs_theory.experiments.fig11_feature_errors as fig11_feature_errors
import bvs_theory.experiments.fig12_pose_errors as fig12_pose_errors
import bvs_theory.experiments.fig13_path_3d as fig13_path_3d
import bvs_theory.experiments.fig15_18_compare_features as fig15_18_compare_features
import bvs_theory.experiments.fig19_compare_pose as fig19_compare_pose
import bvs_theory.experiments.fig20_compare_paths as fig20_compare_paths
from bvs_theory import plots
from bvs_theory.core.geometry import wrap_deg
from bvs_theory.experiments.runs import METHOD_ORDER, RunCache, read_csv, scenario_results, write_csv

REPO = Path(__file__).resolve().parents[1]
UNIT = re.compile(r"\((px|deg|mm|s)\)")


@pytest.fixture(scope="module")
def cache():
    """Quick (2 s) runs shared by the whole module: sim DP and the four methods on the experiment."""
    return RunCache(None, quick=True)


@pytest.fixture(scope="module")
def sim_dp(cache):
    return cache.get("sim_dp")


@pytest.fixture(scope="module")
def exp_runs(cache):
    return scenario_results(cache, "exp", METHOD_ORDER)


def _labels_have_units(ax, z: bool = False) -> None:
    labels = [ax.get_xlabel(), ax.get_ylabel()] + ([ax.get_zlabel()] if z else [])
    for label in labels:
        if label:
            assert UNIT.search(label), f"axis label without unit: {label!r}"


def _lines_by_gid(fig: Figure) -> dict:
    return {line.get_gid(): line for ax in fig.axes for line in ax.lines if line.get_gid()}


# --- figure structure ------------------------------------------------------------------------

def test_feature_errors_figure(sim_dp):
    fig = fig11_feature_errors.plot(sim_dp)
    assert isinstance(fig, Figure) and len(fig.axes) == 2
    assert [len(ax.lines) for ax in fig.axes] == [4, 2]
    assert "(px)" in fig.axes[0].get_ylabel() and "(deg)" in fig.axes[1].get_ylabel()
    assert fig.axes[1].get_xlabel() == "time (s)"
    assert "Fig. 11" in fig.axes[0].get_title()
    assert all(ax.get_legend() is not None for ax in fig.axes)


def test_pose_errors_figure(sim_dp):
    fig = fig12_pose_errors.plot(sim_dp)
    assert len(fig.axes) == 2 and [len(ax.lines) for ax in fig.axes] == [3, 2]
    assert "(mm)" in fig.axes[0].get_ylabel() and "(deg)" in fig.axes[1].get_ylabel()
    assert "Fig. 12" in fig.axes[0].get_title()
    for ax in fig.axes:
        _labels_have_units(ax)


def test_axes_passed_in_are_used(sim_dp, exp_runs, cache):
    host = Figure()
    pair = host.subplots(2, 1)
    assert fig11_feature_errors.plot(sim_dp, axes=pair) is host
    assert fig12_pose_errors.plot(sim_dp, axes=host.subplots(2, 1)) is pair[0].figure
    one = Figure().add_subplot()
    th1 = fig15_18_compare_features.compare_data(exp_runs, "th1")
    assert plots.plot_compare_errors(th1, "th1", plots.method_labels(exp_runs), ax=one, figure=16) is one.figure
    assert len(one.lines) == len(exp_runs)
    ax3 = Figure().add_subplot(projection="3d")
    assert fig13_path_3d.plot(sim_dp, cache.config("sim").rig(), ax=ax3) is ax3.figure
    with pytest.raises(ValueError, match="2 panels"):
        fig12_pose_errors.plot(sim_dp, axes=[one])


def test_path_3d_figure(exp_runs, cache):
    rig = cache.config("exp").rig()
    ax = Figure().add_subplot(projection="3d")
    fig = fig20_compare_paths.plot(exp_runs, rig, ax=ax)
    # one path per run, start, goal, and per camera its centre and its frustum
    assert len(ax.lines) == len(exp_runs) + 2 + 4
    _labels_have_units(ax, z=True)
    assert "Fig. 20" in ax.get_title()
    fig = fig20_compare_paths.plot(exp_runs, rig)
    assert len(fig.axes) == 2  # scene with cameras, close-up without
    assert [len(a.lines) for a in fig.axes] == [len(exp_runs) + 6, len(exp_runs) + 2]


def test_compare_figures(exp_runs):
    for figure, features in fig15_18_compare_features.FIGURES.items():
        fig = fig15_18_compare_features.plot(exp_runs, figure)
        assert len(fig.axes) == len(features)
        assert all(len(ax.lines) == len(exp_runs) for ax in fig.axes)
        assert f"Fig. {figure}" in fig.get_suptitle()
        unit = "(deg)" if features[0].startswith("th") else "(px)"
        assert all(unit in ax.get_ylabel() for ax in fig.axes)
        labels = fig.axes[0].get_legend_handles_labels()[1]
        assert any("DP (paper's method)" in label for label in labels)
        assert any("ref. 9" in label for label in labels)
    fig = fig19_compare_pose.plot(exp_runs)
    assert [len(ax.lines) for ax in fig.axes] == [len(exp_runs)] * 2
    assert "(mm)" in fig.axes[0].get_ylabel() and "(deg)" in fig.axes[1].get_ylabel()


def test_non_converged_run_is_labelled(exp_runs):
    # quick runs stop at 2 s: not converged, and the legend says so
    u1 = fig15_18_compare_features.compare_data(exp_runs, "u1")
    fig = plots.plot_compare_errors(u1, "u1", plots.method_labels(exp_runs), figure=15)
    labels = fig.axes[0].get_legend_handles_labels()[1]
    for method, r in exp_runs.items():
        if r.status != "converged":
            assert any(label.endswith(f"[{r.status}]") for label in labels), method


def test_plots_draw_columns_alone():
    # plots takes arrays, labels and the figure number: no run, no figure module
    t = np.linspace(0.0, 1.0, 5)
    cols = {"t_s": t, "u1_err_px": t, "v2_err_px": -t, "th1_err_deg": 2 * t}
    fig = plots.plot_feature_errors(cols, figure=99, method="kp-oracle", status="timeout: stopped")
    assert [[line.get_gid() for line in ax.lines] for ax in fig.axes] == [["u1_err_px", "v2_err_px"], ["th1_err_deg"]]
    assert fig.axes[0].lines[1].get_linestyle() == ":"  # v2 is not controlled
    assert fig.axes[0].get_title() == "Fig. 99 (simulation, KP-ORACLE): image-feature errors\ntimeout: stopped"
    pose = {"t_s": t, "dp_t_s": t, "dp_position_err_norm_mm": t, "dp_line_direction_err_deg": t}
    fig = plots.plot_compare_pose(pose, {"dp": "mine"}, figure=98)
    assert fig.axes[0].get_legend_handles_labels()[1][0] == "mine" and "Fig. 98" in fig.axes[0].get_title()
    with pytest.raises(ValueError, match="unknown feature"):
        plots.plot_compare_errors(pose, "w1", {"dp": "mine"}, figure=15)


# --- the numbers: data function == CSV == plotted lines -----------------------------------

def _check_csv(csv_path: Path, expected: dict, fig: Figure, x_of) -> None:
    table = read_csv(csv_path)
    assert list(table) == list(expected)
    for name, values in expected.items():
        col = table[name][: np.asarray(values).size]
        np.testing.assert_array_equal(col, np.asarray(values, float), err_msg=name)
        assert np.all(np.isnan(table[name][np.asarray(values).size:])), f"{name}: padding must be nan"
    lines = _lines_by_gid(fig)
    assert lines, "no data line carries a gid"
    for gid, line in lines.items():
        if hasattr(line, "get_data_3d"):
            xs, ys, zs = line.get_data_3d()
            stem = gid.removesuffix("_X_mm")
            for arr, axis in ((xs, "X"), (ys, "Y"), (zs, "Z")):
                np.testing.assert_array_equal(np.asarray(arr, float), expected[f"{stem}_{axis}_mm"], err_msg=gid)
        else:
            np.testing.assert_array_equal(np.asarray(line.get_ydata(), float), expected[gid], err_msg=gid)
            np.testing.assert_array_equal(np.asarray(line.get_xdata(), float), expected[x_of(gid)], err_msg=gid)


def _x_single(gid: str) -> str:
    return "t_s"


def _x_compare(gid: str) -> str:
    return next(f"{m}_t_s" for m in METHOD_ORDER if gid.startswith(f"{m}_"))


def test_fig11_csv_is_what_is_plotted(tmp_path, cache, sim_dp):
    paths = fig11_feature_errors.main(tmp_path, cache=cache)
    assert [p.suffix for p in paths] == [".png", ".csv"]
    expected = fig11_feature_errors.data(sim_dp)
    _check_csv(paths[1], expected, fig11_feature_errors.plot(sim_dp), _x_single)
    # the columns are the true errors: e (controlled) and s - s* (v2), angles wrapped
    np.testing.assert_array_equal(expected["th1_err_deg"], sim_dp.e[:, 3])
    np.testing.assert_allclose(expected["v2_err_px"], sim_dp.s_true[:, 4] - sim_dp.s_star[4])
    header = paths[1].read_text().splitlines()[0].split(",")
    assert all(h.rsplit("_", 1)[1] in {"s", "px", "deg", "mm"} for h in header), header


def test_fig12_csv_is_what_is_plotted(tmp_path, cache, sim_dp):
    paths = fig12_pose_errors.main(tmp_path, cache=cache)
    expected = fig12_pose_errors.data(sim_dp)
    _check_csv(paths[1], expected, fig12_pose_errors.plot(sim_dp), _x_single)
    np.testing.assert_array_equal(expected["line_direction_err_deg"], sim_dp.line_direction_error_deg())
    np.testing.assert_array_equal(expected["Z_err_mm"], sim_dp.position_error_mm()[:, 2])


def test_fig13_and_fig20_csv_is_what_is_plotted(tmp_path, cache, sim_dp, exp_runs):
    paths = fig13_path_3d.main(tmp_path, cache=cache)
    rig = cache.config("sim").rig()
    _check_csv(paths[1], fig13_path_3d.data(sim_dp, rig), fig13_path_3d.plot(sim_dp, rig), _x_single)
    paths = fig20_compare_paths.main(tmp_path, cache=cache)
    rig = cache.config("exp").rig()
    _check_csv(paths[1], fig20_compare_paths.data(exp_runs, rig), fig20_compare_paths.plot(exp_runs, rig),
               _x_single)


def test_fig15_18_and_fig19_csv_is_what_is_plotted(tmp_path, cache, exp_runs):
    paths = fig15_18_compare_features.main(tmp_path, cache=cache)
    assert len(paths) == 8
    for figure, stem in fig15_18_compare_features.STEMS.items():
        expected = fig15_18_compare_features.data(exp_runs, figure)
        _check_csv(tmp_path / f"{stem}.csv", expected, fig15_18_compare_features.plot(exp_runs, figure), _x_compare)
    # Fig. 15 is camera 1's point (u1, v1) = s[:, 0:2] - s*[0:2]; Fig. 16 its wrapped angle
    r = exp_runs["kp-kalman"]
    d15 = fig15_18_compare_features.data(exp_runs, 15)
    np.testing.assert_allclose(d15["kp-kalman_v1_err_px"], r.s_true[:, 1] - r.s_star[1])
    d16 = fig15_18_compare_features.data(exp_runs, 16)
    np.testing.assert_allclose(d16["dp_th1_err_deg"], wrap_deg(exp_runs["dp"].s_true[:, 2] - exp_runs["dp"].s_star[2]))
    paths = fig19_compare_pose.main(tmp_path, cache=cache)
    _check_csv(paths[1], fig19_compare_pose.data(exp_runs), fig19_compare_pose.plot(exp_runs), _x_compare)


def test_csv_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(1)
    cols = {"t_s": rng.normal(size=5), "u1_err_px": np.array([1 / 3, np.nan, -1e-300]), "one_mm": 2.5}
    table = read_csv(write_csv(tmp_path / "x.csv", cols))
    assert list(table) == ["t_s", "u1_err_px", "one_mm"]
    np.testing.assert_array_equal(table["t_s"], cols["t_s"])
    np.testing.assert_array_equal(table["u1_err_px"], [1 / 3, np.nan, -1e-300, np.nan, np.nan])
    np.testing.assert_array_equal(table["one_mm"], [2.5, np.nan, np.nan, np.nan, np.nan])
    with pytest.raises(ValueError, match="1-D"):
        write_csv(tmp_path / "y.csv", {"a": np.zeros((2, 2))})


# --- only plots.py imports matplotlib ---------------------------------------------------------

def test_only_plots_imports_matplotlib():
    offenders = []
    for folder in ("bvs_theory", "experiments"):
        for path in (REPO / folder).rglob("*.py"):
            if path.name == "plots.py" and path.parent.name == "bvs_theory":
                continue
            text = path.read_text(encoding="utf-8")
            if re.search(r"^\s*(import matplotlib|from matplotlib)", text, re.MULTILINE):
                offenders.append(str(path.relative_to(REPO)))
    assert offenders == []


def test_figure_data_needs_no_matplotlib():
    code = ("import sys; import bvs_theory.experiments.reproduce, bvs_theory.experiments.table_accuracy; "
            "print(any(m.split('.')[0] == 'matplotlib' for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"

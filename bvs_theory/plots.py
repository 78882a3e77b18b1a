"""Figures of the paper (Figs. 11-13, 15-20), drawn with matplotlib.

This is the only module of the package that imports matplotlib. It draws; it does not
compute: every plotted array is handed in, as the columns that the figure's module in
:mod:`bvs_theory.experiments` computes with its pure data function (e.g.
:func:`bvs_theory.experiments.fig11_feature_errors.data`) and writes to the figure's CSV, so
the PNG and the CSV show the same numbers. Every data line carries the CSV column of its y
values as its ``gid`` (``line.get_gid()``); 3-D lines carry the column of their X values.

Each function takes the columns, the legend labels and the paper's figure number as
arguments (this module imports no figure module: the library does not import its
applications), optionally the Axes to draw into (``ax=`` for one panel, ``axes=`` for
several), creates a figure if none is given, and returns the Figure. Figures are created
without pyplot (no global state; safe in any backend).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from bvs_theory.control.methods import MethodField
from bvs_theory.engine.results import SimResult
from bvs_theory.vision.camera import Rig
from bvs_theory.vision.features import FEATURE_NAMES, FEATURE_UNITS

__all__ = [
    "METHOD_LABELS",
    "METHOD_COLORS",
    "method_label",
    "method_labels",
    "run_status",
    "save_figure",
    "plot_feature_errors",
    "plot_pose_errors",
    "plot_path_3d",
    "plot_compare_errors",
    "plot_compare_features",
    "plot_compare_pose",
    "plot_pairing",
    "plot_vdot",
    "plot_jacobian_error",
    "plot_certified_region",
    "plot_feature_tracks",
    "plot_sweep_success",
    "plot_sweep_heatmap",
    "plot_sweep_paired",
    "plot_design_rigs",
    "plot_design_history",
]

#: Legend label of each registered method, name -> label (a live view of :data:`bvs_theory.control.methods.METHODS`:
#: DP is the paper's method; KP-Kalman is the paper's "KP").
METHOD_LABELS: Mapping[str, str] = MethodField("label")
#: Colour of each registered method in comparison figures, name -> colour or None (a live view of the registry).
METHOD_COLORS: Mapping[str, str | None] = MethodField("color")


def method_label(name: str, result: SimResult | None = None) -> str:
    """Legend label of a method; a run that did not converge gets its status appended."""
    label = METHOD_LABELS.get(name, name)
    if result is not None and result.status != "converged":
        label += f" [{result.status}]"
    return label


def method_labels(results: Mapping[str, SimResult]) -> dict[str, str]:
    """:func:`method_label` of every run, keyed as ``results`` (the ``labels`` of the comparison figures)."""
    return {name: method_label(name, r) for name, r in results.items()}


def run_status(result: SimResult) -> str:
    """``converged``, or ``<status>: <message>`` (the second title line of Figs. 11-12)."""
    return "converged" if result.status == "converged" else f"{result.status}: {result.message}"


def run_title(result: SimResult, default_method: str = "dp") -> dict[str, str]:
    """The ``method`` and ``status`` title arguments of a one-run figure (Figs. 11-12).

    Parameters
    ----------
    result : SimResult
    default_method : str
        The method when ``result.metadata`` names none.

    Returns
    -------
    dict of str to str
        ``method`` (from ``result.metadata``) and ``status`` (:func:`run_status`).
    """
    return {"method": str(result.metadata.get("method", default_method)), "status": run_status(result)}


def save_figure(fig: Figure, path: Path, dpi: int = 120) -> Path:
    """Save ``fig`` as ``path`` (PNG by suffix), creating the directory; return ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


def _panels(axes: Sequence[Axes] | None, n: int, size: tuple[float, float]) -> tuple[Figure, list[Axes]]:
    if axes is None:
        fig = Figure(figsize=size, layout="constrained")
        return fig, list(fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0])
    axes = list(axes)
    if len(axes) != n:
        raise ValueError(f"this figure has {n} panels, got {len(axes)} axes")
    return axes[0].figure, axes


def _band(ax: Axes, bound: float, unit: str) -> None:
    """Shade the paper's accuracy bound (a patch, not a line: ``ax.lines`` holds data only)."""
    ax.axhspan(-bound, bound, color="0.85", alpha=0.6, lw=0, zorder=0, label=f"paper's bound ±{bound:g} {unit}")


def _line(ax: Axes, x: np.ndarray, y: np.ndarray, gid: str, **kw: Any) -> None:
    (line,) = ax.plot(x, y, **kw)
    line.set_gid(gid)


def _finish_error_panels(axes: Sequence[Axes], units: Sequence[str], ylabels: Sequence[str], title: str) -> None:
    """The paper's +-1 bound, labels, legend and grid on stacked error-vs-time panels."""
    for ax, unit, label in zip(axes, units, ylabels, strict=True):
        _band(ax, 1.0, unit)
        ax.set_ylabel(label)
        ax.legend(loc="best", fontsize="small")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title(title, fontsize="medium")


def plot_feature_errors(data: Mapping[str, np.ndarray], axes: Sequence[Axes] | None = None, *, figure: int,
                        method: str = "dp", status: str = "converged",
                        uncontrolled: Sequence[str] = ("v2_err_px",)) -> Figure:
    """Paper Fig. 11: image-feature errors vs time, point errors (px) and angle errors (deg).

    Parameters
    ----------
    data : mapping of str to ndarray
        ``t_s`` and the error columns ``<feature>_err_px`` (point panel) and ``<feature>_err_deg``
        (angle panel), drawn in their order (:func:`bvs_theory.experiments.fig11_feature_errors.data`).
    axes : pair of Axes, optional
        (point panel, angle panel); a new figure if None.
    figure : int
        Paper figure number for the title.
    method : str
        The run's method, for the title.
    status : str
        The run's status line (:func:`run_status`).
    uncontrolled : sequence of str
        Columns the controller does not use (drawn dotted).

    Returns
    -------
    Figure
        Lines (gid = CSV column): ``u1, u2, v1`` and dotted ``v2`` (not controlled) in panel 1;
        ``th1, th2`` in panel 2.
    """
    fig, (ax_p, ax_a) = _panels(axes, 2, (7.0, 6.0))
    for col in (c for c in data if c.endswith("_err_px")):
        name = col.split("_")[0]
        if col in uncontrolled:
            _line(ax_p, data["t_s"], data[col], col, ls=":", label=f"{name} - {name}* (not controlled)")
        else:
            _line(ax_p, data["t_s"], data[col], col, label=f"{name} - {name}*")
    for col in (c for c in data if c.endswith("_err_deg")):
        name = col.split("_")[0]
        _line(ax_a, data["t_s"], data[col], col, label=f"{name} - {name}* (wrapped)")
    _finish_error_panels((ax_p, ax_a), ("px", "deg"), ("point error (px)", "angle error (deg)"),
                         f"Fig. {figure} (simulation, {method.upper()}): image-feature errors\n{status}")
    return fig


def plot_pose_errors(data: Mapping[str, np.ndarray], axes: Sequence[Axes] | None = None, *, figure: int,
                     method: str = "dp", status: str = "converged") -> Figure:
    """Paper Fig. 12: position error X, Y, Z (mm) and orientation errors (deg) vs time.

    Parameters
    ----------
    data : mapping of str to ndarray
        ``t_s``, the position columns ``X_err_mm, Y_err_mm, Z_err_mm`` (every ``*_err_mm``, in
        order), ``line_direction_err_deg`` and ``rotation_err_deg``
        (:func:`bvs_theory.experiments.fig12_pose_errors.data`).
    axes : pair of Axes, optional
        (position panel, orientation panel); a new figure if None.
    figure, method, status
        As in :func:`plot_feature_errors`.

    Returns
    -------
    Figure
        Lines ``X, Y, Z`` (mm) in panel 1; line direction and dashed full rotation (deg) in
        panel 2 (gid = CSV column).
    """
    fig, (ax_p, ax_o) = _panels(axes, 2, (7.0, 6.0))
    for col in (c for c in data if c.endswith("_err_mm")):
        _line(ax_p, data["t_s"], data[col], col, label=f"{col[0]} - {col[0]}*")
    _line(ax_o, data["t_s"], data["line_direction_err_deg"], "line_direction_err_deg",
          label="line direction p1p2 (servoed)")
    _line(ax_o, data["t_s"], data["rotation_err_deg"], "rotation_err_deg", ls="--",
          label="full rotation (incl. unobserved rotation about the line)")
    _finish_error_panels((ax_p, ax_o), ("mm", "deg"), ("position error (mm)", "orientation error (deg)"),
                         f"Fig. {figure} (simulation, {method.upper()}): pose errors (on rotation matrices)\n{status}")
    return fig


def _draw_paths(ax: Any, d: Mapping[str, np.ndarray], labels: Mapping[str, str], cameras: bool) -> None:
    def line3(prefix: str, **kw: Any) -> None:
        (line,) = ax.plot(d[f"{prefix}_X_mm"], d[f"{prefix}_Y_mm"], d[f"{prefix}_Z_mm"], **kw)
        line.set_gid(f"{prefix}_X_mm")

    for name, label in labels.items():
        line3(name, color=METHOD_COLORS.get(name), lw=2.0 if name == "dp" else 1.2, label=label)
    line3("start", ls="", marker="o", color="k", label="start")
    line3("goal", ls="", marker="*", ms=12, color="gold", mec="k", label="goal")
    if cameras:
        for c in (1, 2):
            color = "tab:purple" if c == 1 else "tab:orange"
            line3(f"camera{c}", ls="", marker="s", color=color, label=f"camera {c} (optical centre)")
            line3(f"camera{c}_frustum", color=color, lw=0.8)
            ax.text(d[f"camera{c}_X_mm"][0], d[f"camera{c}_Y_mm"][0], d[f"camera{c}_Z_mm"][0], f"  camera {c}",
                    color=color, fontsize="small")
    ax.set_xlabel("X (mm)")
    ax.set_ylabel("Y (mm)")
    ax.set_zlabel("Z (mm)")
    ax.set_aspect("equal")
    ax.legend(loc="upper left", fontsize="x-small")


def plot_path_3d(data: Mapping[str, np.ndarray], labels: Mapping[str, str], ax: Axes | None = None, *,
                 figure: int, scenario: str = "simulation", cameras: bool = True) -> Figure:
    """Paper Figs. 13 and 20: 3-D path of the tool point, start, goal and both cameras (mm).

    Parameters
    ----------
    data : mapping of str to ndarray
        :func:`bvs_theory.experiments.fig13_path_3d.path_data`: ``<name>_X_mm, _Y_mm, _Z_mm`` per run,
        ``start_*``, ``goal_*``, and per camera ``c`` its centre ``camera<c>_*`` and frustum
        ``camera<c>_frustum_*``.
    labels : mapping of str to str
        Run name (method) -> legend label (:func:`method_labels`); one run for Fig. 13, several for
        Fig. 20, drawn in this order.
    ax : Axes3D, optional
        A 3-D axes (``projection="3d"``) to draw everything into. If None, a new figure with
        two 3-D panels: the whole scene with the cameras, and a close-up of the paths.
    figure : int
        Paper figure number for the title.
    scenario : str
        ``"simulation"`` or ``"experiment"``, for the title.
    cameras : bool
        Draw the cameras in ``ax``.

    Returns
    -------
    Figure
        3-D lines, each with gid = CSV column of its X values: one path per run, start, goal,
        and (with ``cameras``) per camera its centre and frustum.
    """
    what = "tool-point path" if len(labels) == 1 else "KP vs DP tool-point paths"
    if ax is None:
        fig = Figure(figsize=(13.0, 6.5), layout="constrained")
        ax = fig.add_subplot(1, 2, 1, projection="3d")
        zoom = fig.add_subplot(1, 2, 2, projection="3d")
        _draw_paths(zoom, data, labels, cameras=False)
        zoom.set_title("close-up of the path", fontsize="medium")
        fig.suptitle(f"Fig. {figure} ({scenario}): {what}, world frame")
        _draw_paths(ax, data, labels, cameras=cameras)
        ax.set_title("scene with both cameras", fontsize="medium")
        return fig
    _draw_paths(ax, data, labels, cameras=cameras)
    ax.set_title(f"Fig. {figure} ({scenario}): {what}", fontsize="medium")
    return ax.figure


def plot_compare_errors(data: Mapping[str, np.ndarray], which: str, labels: Mapping[str, str],
                        ax: Axes | None = None, *, figure: int) -> Figure:
    """Paper Figs. 15-18 (one panel): one feature's error vs time for several methods.

    Parameters
    ----------
    data : mapping of str to ndarray
        ``<method>_t_s`` and ``<method>_<which>_err_<unit>`` per run
        (:func:`bvs_theory.experiments.fig15_18_compare_features.compare_data`).
    which : str
        Feature: ``u1, v1, th1, u2, v2, th2`` (true features ``s - s*``, angles wrapped).
    labels : mapping of str to str
        Method -> legend label (:func:`method_labels`), drawn in this order.
    ax : Axes, optional
        A new figure if None.
    figure : int
        Paper figure number for the title.

    Returns
    -------
    Figure
        One line per run, gid ``<method>_<which>_err_<unit>`` (the CSV column).
    """
    if which not in FEATURE_NAMES:
        raise ValueError(f"unknown feature {which!r}; known: {', '.join(FEATURE_NAMES)}")
    unit = FEATURE_UNITS[FEATURE_NAMES.index(which)]
    column = f"{which}_err_{unit}"
    if ax is None:
        fig = Figure(figsize=(7.0, 3.4), layout="constrained")
        ax = fig.add_subplot()
    fig = ax.figure
    for method, label in labels.items():
        _line(ax, data[f"{method}_t_s"], data[f"{method}_{column}"], f"{method}_{column}",
              color=METHOD_COLORS.get(method), lw=2.0 if method == "dp" else 1.2, label=label)
    _band(ax, 1.0, unit)
    cam = which[-1]
    kind = "angle" if which.startswith("th") else "point"
    ax.set_ylabel(f"{which} - {which}* ({unit})")
    ax.set_xlabel("time (s)")
    ax.set_title(f"Fig. {figure} (experiment): {kind} error {which} in camera {cam}", fontsize="medium")
    ax.legend(loc="best", fontsize="small")
    ax.grid(True, alpha=0.3)
    return fig


def plot_compare_features(data: Mapping[str, np.ndarray], features: Sequence[str], labels: Mapping[str, str],
                          axes: Sequence[Axes] | None = None, *, figure: int) -> Figure:
    """Paper Figs. 15-18: :func:`plot_compare_errors` of each feature, one panel each.

    Parameters
    ----------
    data : mapping of str to ndarray
        The columns of every feature (:func:`bvs_theory.experiments.fig15_18_compare_features.data`).
    features : sequence of str
        E.g. ``("u1", "v1")`` (Fig. 15) or ``("th2",)`` (Fig. 18).
    labels : mapping of str to str
        Method -> legend label (:func:`method_labels`).
    axes : sequence of Axes, optional
        One per feature; a new figure if None.
    figure : int
        Paper figure number for the titles.
    """
    features = tuple(features)
    fig, panels = _panels(axes, len(features), (7.0, 2.8 * len(features) + 0.6))
    for ax, feature in zip(panels, features, strict=True):
        plot_compare_errors(data, feature, labels, ax=ax, figure=figure)
        if ax is not panels[-1]:
            ax.set_xlabel("")
    cams = sorted({f[-1] for f in features})
    kind = "angle" if all(f.startswith("th") for f in features) else "point"
    fig.suptitle(f"Fig. {figure} (experiment): KP vs DP, {kind} errors in camera {', '.join(cams)}")
    return fig


def plot_compare_pose(data: Mapping[str, np.ndarray], labels: Mapping[str, str],
                      axes: Sequence[Axes] | None = None, *, figure: int,
                      columns: Sequence[str] = ("position_err_norm_mm", "line_direction_err_deg")) -> Figure:
    """Paper Fig. 19: position-error norm (mm) and line-direction error (deg) vs time, per method.

    Parameters
    ----------
    data : mapping of str to ndarray
        ``<method>_t_s`` and ``<method>_<column>`` per run and column
        (:func:`bvs_theory.experiments.fig19_compare_pose.data`).
    labels : mapping of str to str
        Method -> legend label (:func:`method_labels`), drawn in this order.
    axes : pair of Axes, optional
        (position panel, direction panel); a new figure if None.
    figure : int
        Paper figure number for the title.
    columns : pair of str
        The per-run column of each panel.

    Returns
    -------
    Figure
        One line per run and panel, gid = CSV column.
    """
    fig, panels = _panels(axes, 2, (7.0, 6.0))
    for ax, col in zip(panels, columns, strict=True):
        for method, label in labels.items():
            _line(ax, data[f"{method}_t_s"], data[f"{method}_{col}"], f"{method}_{col}",
                  color=METHOD_COLORS.get(method), lw=2.0 if method == "dp" else 1.2, label=label)
        _band(ax, 1.0, "mm" if col.endswith("mm") else "deg")
        ax.legend(loc="best", fontsize="small")
        ax.grid(True, alpha=0.3)
    panels[0].set_ylabel("|position error| (mm)")
    panels[1].set_ylabel("line-direction error (deg)")
    panels[1].set_xlabel("time (s)")
    panels[0].set_title(f"Fig. {figure} (experiment): KP vs DP pose errors", fontsize="medium")
    return fig


def plot_pairing(data: Mapping[str, np.ndarray], axes: Sequence[Axes] | None = None) -> Figure:
    """Finding: the paired rotation sensitivities (deg/deg) and sigma_min of J5 along a path.

    ``data`` is :func:`bvs_theory.experiments.findings.pairing_data`.
    """
    fig, (top, bottom) = _panels(axes, 2, (8.0, 5.5))
    t = data["t_s"]
    _line(top, t, data["dth1_drotX_deg_per_deg"], "dth1_drotX_deg_per_deg", label="d th1 / d rotX (paired)")
    _line(top, t, data["dth2_drotZ_deg_per_deg"], "dth2_drotZ_deg_per_deg", label="d th2 / d rotZ (paired)")
    top.axhline(0.0, color="0.5", lw=0.8)
    top.set_ylabel("sensitivity (deg/deg)")
    top.set_title("Pairing along the simulation's DP path (true image Jacobian)")
    top.legend(loc="best")
    _line(bottom, t, data["sigma_min"], "sigma_min", color="tab:purple", label="smallest singular value of J5")
    bottom.set_yscale("log")
    bottom.set_ylabel("sigma_min (per mm, per deg)")
    bottom.set_xlabel("time (s)")
    bottom.legend(loc="best")
    return fig


def plot_vdot(data: Mapping[str, np.ndarray], ax: Axes | None = None) -> Figure:
    """Finding: measured dV/dt against the exact expression and the paper's -dq^T Kd dq (eq. 34).

    ``data`` is :func:`bvs_theory.experiments.findings.lyapunov_data`.
    """
    if ax is None:
        fig = Figure(figsize=(8.0, 4.0), layout="constrained")
        ax = fig.subplots()
    t = data["t_s"]
    _line(ax, t, data["vdot_measured"], "vdot_measured", color="k", lw=2.0, label="measured dV/dt")
    _line(ax, t, data["vdot_theory"], "vdot_theory", color="tab:orange", ls="--",
          label="exact: -dq'Kd dq + e'S Kp (S Js - I) J5 dq")
    _line(ax, t, data["vdot_paper"], "vdot_paper", color="tab:blue", ls=":", label="paper eq. 34: -dq'Kd dq")
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("dV/dt (V units per s)")
    ax.set_title("Lyapunov step along the torque-level DP run (experiment)")
    ax.legend(loc="best")
    return ax.figure


def plot_jacobian_error(data: Mapping[str, np.ndarray], ax: Axes | None = None) -> Figure:
    """Relative error of the KP Jacobian estimates along their runs (log scale).

    ``data`` holds ``<scenario>_<method>_t_s`` and ``<scenario>_<method>_relative_error`` columns
    (:func:`bvs_theory.experiments.findings.jacobian_error_data`).
    """
    if ax is None:
        fig = Figure(figsize=(8.0, 4.0), layout="constrained")
        ax = fig.subplots()
    for key in (k[: -len("_relative_error")] for k in data if k.endswith("_relative_error")):
        scenario, method = key.split("_", 1)
        _line(ax, data[f"{key}_t_s"], data[f"{key}_relative_error"], f"{key}_relative_error",
              color=METHOD_COLORS.get(method), ls="-" if scenario == "sim" else "--",
              label=f"{METHOD_LABELS.get(method, method)}, {'simulation' if scenario == 'sim' else 'experiment'}")
    ax.set_yscale("log")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("||J_hat - J|| / ||J|| (-)")
    ax.set_title("KP Jacobian estimates against the true image Jacobian")
    ax.legend(loc="best", fontsize="small")
    return ax.figure


def plot_certified_region(data: Mapping[str, np.ndarray], axes: Sequence[Axes] | None = None) -> Figure:
    """Where DP provably works: ``||D e||∞ / c*`` on two slices through the goal, per scenario (2 x 2 panels).

    ``data`` is :func:`bvs_theory.experiments.certified_region.data`: for each scenario ``<s>`` (rows)
    the ``<s>_xy_*`` (X-Y at the goal's Z) and ``<s>_rot_*`` (rot X - rot Z, p1 at the goal) grids and
    ratios, and the certificate's ``<s>_level``, ``_contraction``, ``_latency_ticks``. The colour is the
    ratio (log scale; white: not seen by both cameras with the margin); the black line is the level set
    1, whose component around the goal (the cross) is the certified region. Each filled patch's gid is
    its ratio column.
    """
    from matplotlib.colors import LogNorm

    scenarios = [k[: -len("_level")] for k in data if k.endswith("_level")]
    names = {"exp": "experiment (paper_exp)", "sim": "simulation (paper_sim)"}
    slices = (("xy", "X_mm", "Y_mm", "X offset (mm)", "Y offset (mm)", "X-Y at the goal's Z"),
              ("rot", "rotX_deg", "rotZ_deg", "rot X (deg)", "rot Z (deg)", "line direction turned, p1 at the goal"))
    if axes is None:
        fig = Figure(figsize=(10.0, 4.3 * len(scenarios)), layout="constrained")
        panels = list(fig.subplots(len(scenarios), 2, squeeze=False).ravel())
    else:
        panels = list(axes)
        if len(panels) != 2 * len(scenarios):
            raise ValueError(f"this figure has {2 * len(scenarios)} panels, got {len(panels)} axes")
        fig = panels[0].figure
    norm = LogNorm(vmin=0.05, vmax=20.0)
    mesh = None
    for row, scenario in enumerate(scenarios):
        level, q = float(data[f"{scenario}_level"][0]), float(data[f"{scenario}_contraction"][0])
        L = int(data[f"{scenario}_latency_ticks"][0])
        for col, (key, xa, ya, xlabel, ylabel, what) in enumerate(slices):
            ax = panels[2 * row + col]
            x, y = data[f"{scenario}_{key}_{xa}"], data[f"{scenario}_{key}_{ya}"]
            ratio = np.asarray(data[f"{scenario}_{key}_ratio"], float).reshape(y.size, x.size)
            shown = np.clip(np.nan_to_num(ratio, nan=np.inf), norm.vmin, None)
            shown = np.where(np.isfinite(ratio), shown, np.nan)
            mesh = ax.pcolormesh(x, y, shown, norm=norm, cmap="RdYlGn_r", shading="nearest")
            mesh.set_gid(f"{scenario}_{key}_ratio")
            if np.nanmin(ratio) < 1 < np.nanmax(ratio):
                ax.contour(x, y, ratio, levels=[1.0], colors="k", linewidths=1.5)
            ax.plot([0.0], [0.0], "k+", ms=10)
            ax.set_xlabel(xlabel)
            ax.set_ylabel(ylabel)
            ax.set_title(f"{names.get(scenario, scenario)}: {what}\nc* = {level:.3g} tolerances, q = {q:.4f}, L = {L}",
                         fontsize="medium")
    if mesh is not None:
        fig.colorbar(mesh, ax=panels, label="||D e||∞ / c*  (≤ 1 and connected to the goal: certified)",
                     shrink=0.8)
    fig.suptitle("Where DP provably works: the sampled certified region (docs/theory/certificate.md), "
                 "slices through the goal")
    return fig


def plot_feature_tracks(tracks: Mapping[str, np.ndarray], moves: Sequence[str], *, paired: Mapping[str, str],
                        figure: int, axes: Sequence[Axes] | None = None) -> Figure:
    """Paper Figs. 7-8: every feature vs the offset of one move at a time (one panel per move).

    ``tracks`` is :func:`bvs_theory.experiments.fig07_08_feature_tracks.data`; ``paired`` maps each
    move to the feature that should follow it (drawn bold; the module's ``PAIRED``).
    """
    fig, panels = _panels(axes, len(moves), (8.0, 2.8 * len(moves)))
    for ax, move in zip(panels, moves, strict=True):
        x = tracks[f"{move}_offset"]
        names = ("u1", "v1", "u2", "v2") if move in ("X", "Y", "Z") else ("th1", "th2")
        for name in names:
            y = tracks[f"{move}_{name}"]
            bold = paired[move] == name
            _line(ax, x, y - y[y.size // 2], f"{move}_{name}", lw=2.5 if bold else 1.0,
                  label=f"{name}{' (paired)' if bold else ''}")
        ax.set_ylabel("change (px)" if move in ("X", "Y", "Z") else "change (deg)")
        ax.set_title(f"move {move}")
        ax.legend(loc="best", fontsize="small")
    panels[-1].set_xlabel("offset (mm)" if moves[0] in ("X", "Y", "Z") else "rotation about the world axis (deg)")
    fig.suptitle(f"Fig. {figure}: feature changes for single-axis moves from the simulation's start")
    return fig


# --- sweep maps (data: bvs_theory.sweep.maps) ---------------------------------------------------

def _series_label(method: str, level: str, levels: int) -> str:
    return METHOD_LABELS.get(method, method) + (f" ({level})" if levels > 1 else "")


def plot_sweep_success(data: Any, column: str, ax: Axes | None = None) -> Figure:
    """Success rate per method (points at the bin centres) with 95 % Wilson intervals vs ``column``.

    ``data`` is :func:`bvs_theory.sweep.maps.success_vs` (a DataFrame).
    """
    if ax is None:
        fig = Figure(figsize=(7.5, 4.2), layout="constrained")
        ax = fig.subplots()
    fig = ax.figure
    levels = data["level"].nunique()
    for i, ((method, level), g) in enumerate(data.groupby(["method", "level"], sort=False)):
        x = g["bin"].to_numpy(float)
        x = x * (1 + 0.01 * (i - 1.5)) if column.endswith(".scale") else x + (i - 1.5) * 0.01 * (np.ptp(x) or 1.0)
        y = g["rate"].to_numpy(float)
        yerr = np.clip(np.vstack([y - g["wilson_lo"].to_numpy(float), g["wilson_hi"].to_numpy(float) - y]), 0, None)
        ax.errorbar(x, y, yerr=yerr, marker="o", ms=4, capsize=3, lw=1.2, color=METHOD_COLORS.get(method),
                    label=_series_label(method, level, levels), gid=f"{method}_{level}")
    ax.set_ylim(-0.03, 1.03)
    if column.endswith(".scale"):  # log-uniform factors: log axis
        ax.set_xscale("log")
    ax.set_xlabel(column)
    ax.set_ylabel("success rate (95 % Wilson interval)")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    ax.set_title(f"success rate vs {column}")
    return fig


def plot_sweep_heatmap(data: Any, x: str, y: str) -> Figure:
    """One panel per method: success rate over (``x``, ``y``) bins (:func:`~bvs_theory.sweep.maps.success_heatmap`)."""
    groups = list(data.groupby(["method", "level"], sort=False))
    fig = Figure(figsize=(3.6 * len(groups) + 1.0, 3.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(groups), sharey=True, squeeze=False)[0])
    xs, ys = np.unique(data["x_bin"]), np.unique(data["y_bin"])
    image = None
    for ax, ((method, level), g) in zip(axes, groups, strict=True):
        grid = np.full((ys.size, xs.size), np.nan)
        grid[np.searchsorted(ys, g["y_bin"]), np.searchsorted(xs, g["x_bin"])] = g["rate"]
        image = ax.imshow(grid, origin="lower", vmin=0, vmax=1, cmap="viridis", aspect="auto")
        ax.set_xticks(range(xs.size), [f"{v:.3g}" for v in xs], rotation=45, fontsize="small")
        ax.set_yticks(range(ys.size), [f"{v:.3g}" for v in ys], fontsize="small")
        ax.set_title(_series_label(method, level, data["level"].nunique()), fontsize="small")
        ax.set_xlabel(x)
    axes[0].set_ylabel(y)
    if image is not None:
        fig.colorbar(image, ax=list(axes), label="success rate")
    return fig


def plot_sweep_paired(data: Any) -> Figure:
    """Paired outcomes per draw: both succeed, only the reference (DP), only the other, neither."""
    fig = Figure(figsize=(7.5, 0.6 * len(data) + 1.6), layout="constrained")
    ax = fig.subplots()
    labels = [f"{r.reference} vs {r.other} ({r.level})" for r in data.itertuples()]
    left = np.zeros(len(data))
    for column, colour in (("both", "tab:green"), ("reference_only", "tab:red"), ("other_only", "tab:blue"),
                           ("neither", "0.6")):
        share = data[column].to_numpy(float) / np.maximum(data["draws"].to_numpy(float), 1)
        ax.barh(labels, share, left=left, color=colour, label=column.replace("_", " "), gid=column)
        left += share
    ax.set_xlim(0, 1)
    ax.set_xlabel("share of paired draws")
    ax.legend(loc="lower right", fontsize="small", ncols=4)
    ax.set_title("paired outcomes on the same draw")
    return fig


def plot_design_rigs(rigs: Mapping[str, Rig], goal_mm: Sequence[float], starts_mm: np.ndarray,
                     certified: Mapping[str, np.ndarray] | None = None, ax: Any = None) -> Figure:
    """The rigs of a design: each camera's centre and optical axis, the goal and the starts.

    Parameters
    ----------
    rigs : mapping name -> Rig
        E.g. ``{"base rig": ..., "designed rig": ...}``; drawn in that order.
    goal_mm : sequence of 3 floats
        p1 at the goal, mm.
    starts_mm : ndarray, shape (N, 3)
        The task's start positions of p1, mm.
    certified : mapping name -> ndarray of bool (N,), optional
        Per rig, which starts it certifies: the last rig's mark the starts (filled: certified).
    ax : 3-D Axes, optional

    Returns
    -------
    Figure
        Lines carry gids ``"<rig>/<camera>"`` (the axis from the centre to the goal's depth).
    """
    if ax is None:
        fig = Figure(figsize=(7.0, 6.0))
        ax = fig.add_subplot(projection="3d")
    else:
        fig = ax.figure
    goal = np.asarray(goal_mm, float)
    colours = ("tab:gray", "tab:red", "tab:blue", "tab:green")
    for (name, rig), colour in zip(rigs.items(), colours, strict=False):
        for cam in rig.cameras:
            t = cam.t_wc_m * 1e3
            depth = float(np.linalg.norm(goal - t))
            end = t + cam.R_wc[:, 2] * depth
            ax.plot(*np.stack([t, end]).T, color=colour, gid=f"{name}/{cam.name}",
                    label=f"{name}: optical axes" if cam.name == "camera1" else None)
            ax.scatter(*t, color=colour, marker="s", s=30)
            ax.text(*t, f" {cam.name[-1]}", color=colour, fontsize=8)
    starts = np.asarray(starts_mm, float).reshape(-1, 3)
    marks = None
    if certified:
        last = list(certified)[-1]
        marks = np.asarray(certified[last], bool)
    if marks is None:
        ax.scatter(*starts.T, s=8, color="k", label="task starts")
    else:
        ax.scatter(*starts[marks].T, s=8, color="k", label=f"starts certified by the {last} ({marks.mean():.0%})")
        ax.scatter(*starts[~marks].T, s=8, facecolors="none", edgecolors="k", label="starts not certified")
    ax.scatter(*goal, s=60, color="gold", edgecolors="k", marker="*", label="goal (p1)")
    ax.set_xlabel("X (mm)")
    ax.set_ylabel("Y (mm)")
    ax.set_zlabel("Z (mm)")
    ax.set_title("Bi-axial rigs: camera 1 about world x, camera 2 about world y")
    ax.legend(fontsize=7, loc="upper left")
    return fig


def plot_design_history(history: Sequence[Mapping[str, Any]], ax: Axes | None = None) -> Figure:
    """The certified share as the optimiser found it: the best so far and each generation's best.

    ``history`` rows have ``evaluations``, ``best_certified_share`` and ``generation_best_share``
    (:func:`bvs_theory.design.designer.optimise`); lines carry those names as gids.
    """
    fig, (ax,) = _panels(None if ax is None else [ax], 1, (6.0, 3.5))
    x = np.array([h["evaluations"] for h in history], float)
    for key, style in (("best_certified_share", "-"), ("generation_best_share", ":")):
        y = 100.0 * np.array([h[key] for h in history], float)
        _line(ax, x, y, key, linestyle=style, marker="o", markersize=3,
              label="best so far" if key.startswith("best") else "best of the generation")
    ax.set_xlabel("objective evaluations")
    ax.set_ylabel("certified share of the starts (%)")
    ax.set_ylim(0, 100)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return fig

"""Paper Fig. 13: the 3-D path of the tool point in the simulation (DP), with both cameras.

The tool point p1 of run ``sim_dp`` in world coordinates (mm), its start and the goal
(the desired pose's position), and each camera as its optical centre plus a small viewing
frustum built from ``R_wc``, ``t_wc_m`` and the intrinsics: the apex is the optical centre,
the rim is the image border (0..width, 0..height px) back-projected to a depth along the
optical axis (default: :data:`FRUSTUM_FRACTION` of the goal's depth in that camera, so the
frustum points at the workspace). :func:`path_data` also serves Fig. 20
(several runs in one plot).

Run alone: ``python -m bvs_theory.experiments.fig13_path_3d --out results/``.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from bvs_theory.engine.results import SimResult
from bvs_theory.experiments.runs import RunCache, figure_cli, figure_main, write_plotted
from bvs_theory.vision.camera import Camera, Rig

if TYPE_CHECKING:
    from bvs_theory.plots import Figure

__all__ = ["FIGURE", "RUN", "STEM", "FRUSTUM_DEPTH_MM", "FRUSTUM_FRACTION", "FRUSTUM_ORDER", "camera_frustum_mm",
           "path_data", "data", "plot", "main"]

#: The paper's figure number.
FIGURE = 13
#: The run the figure shows.
RUN = "sim_dp"
#: File stem of the PNG and CSV.
STEM = "fig13_path_3d"
#: Depth (along the optical axis) of the frustum's rim when no goal depth is known, mm.
FRUSTUM_DEPTH_MM = 300.0
#: Default depth of the frustum's rim, as a fraction of the goal's depth in the camera.
FRUSTUM_FRACTION = 0.5
#: Polyline through the apex A (0) and the image corners C0..C3 (1..4: (0, 0), (w, 0), (w, h),
#: (0, h) px) that draws every edge of the frustum once or twice.
FRUSTUM_ORDER = (0, 1, 2, 3, 4, 1, 0, 2, 3, 0, 4)


def camera_frustum_mm(camera: Camera, depth_mm: float = FRUSTUM_DEPTH_MM) -> NDArray[np.float64]:
    """World points (mm) of a camera's frustum polyline, shape (11, 3), in :data:`FRUSTUM_ORDER`.

    Parameters
    ----------
    camera : Camera
    depth_mm : float
        Depth ``Zc`` of the rim, mm.
    """
    k = camera.intrinsics
    d = depth_mm * 1e-3
    uv = np.array([[0.0, 0.0], [k.width_px, 0.0], [k.width_px, k.height_px], [0.0, k.height_px]])
    Pc = np.column_stack([(uv[:, 0] - k.u0_px) / k.ax_px * d, (uv[:, 1] - k.v0_px) / k.ay_px * d, np.full(4, d)])
    corners = camera.t_wc_m + Pc @ camera.R_wc.T
    points = np.vstack([camera.t_wc_m, corners]) * 1e3
    return points[list(FRUSTUM_ORDER)]


def path_data(results: Mapping[str, SimResult], rig: Rig,
              depth_mm: float | None = None) -> dict[str, NDArray[np.float64]]:
    """The numbers of a 3-D path figure: paths, start, goal and cameras, all in mm.

    Parameters
    ----------
    results : mapping of str to SimResult
        Runs keyed by a short name (the method); each path is ``pose_mm_deg[:, :3]``.
    rig : Rig
        The cameras the runs used.
    depth_mm : float, optional
        Frustum depth (see :func:`camera_frustum_mm`); default :data:`FRUSTUM_FRACTION` of the
        goal's depth in each camera (:data:`FRUSTUM_DEPTH_MM` if that is not positive).

    Returns
    -------
    dict of str to ndarray
        ``<name>_X_mm, <name>_Y_mm, <name>_Z_mm`` per run; ``start_*`` (the first run's
        first sample), ``goal_*`` (the first run's desired position); per camera ``c`` in
        (1, 2): ``camera<c>_X_mm ...`` (optical centre) and ``camera<c>_frustum_X_mm ...``.
    """
    if not results:
        raise ValueError("path_data needs at least one run")
    out: dict[str, NDArray[np.float64]] = {}
    for name, r in results.items():
        xyz = np.asarray(r.pose_mm_deg, float).reshape(-1, 6)[:, :3]
        for j, axis in enumerate("XYZ"):
            out[f"{name}_{axis}_mm"] = xyz[:, j]
    first = next(iter(results.values()))
    start = np.asarray(first.pose_mm_deg, float).reshape(-1, 6)[:1, :3]
    start = start[0] if start.size else np.full(3, np.nan)
    goal = np.asarray(first.desired_pose_mm_deg, float)[:3]
    for label, point in (("start", start), ("goal", goal)):
        for j, axis in enumerate("XYZ"):
            out[f"{label}_{axis}_mm"] = np.array([point[j]])
    for c, cam in enumerate(rig.cameras, start=1):
        centre = cam.t_wc_m * 1e3
        depth = depth_mm
        if depth is None:
            goal_depth = float(cam.world2cam(goal * 1e-3)[2]) * 1e3
            depth = FRUSTUM_FRACTION * goal_depth if goal_depth > 0 else FRUSTUM_DEPTH_MM
        frustum = camera_frustum_mm(cam, depth)
        for j, axis in enumerate("XYZ"):
            out[f"camera{c}_{axis}_mm"] = np.array([centre[j]])
        for j, axis in enumerate("XYZ"):
            out[f"camera{c}_frustum_{axis}_mm"] = frustum[:, j]
    return out


def data(result: SimResult, rig: Rig) -> dict[str, NDArray[np.float64]]:
    """The numbers of Fig. 13: :func:`path_data` of the single run, keyed ``dp``."""
    return path_data({"dp": result}, rig)


def plot(result: SimResult, rig: Rig, ax: Any = None) -> Figure:
    """Draw Fig. 13 (see :func:`bvs_theory.plots.plot_path_3d`)."""
    from bvs_theory import plots

    return plots.plot_path_3d(data(result, rig), plots.method_labels({"dp": result}), ax=ax, figure=FIGURE,
                              scenario="simulation")


@figure_main
def main(out_dir: Path, cache: RunCache) -> list[Path]:
    """Write ``fig13_path_3d.png`` and ``.csv`` into ``out_dir``; return the paths."""
    return write_plotted(out_dir, STEM, data, plot, cache.get(RUN), cache.config("sim").rig())


if __name__ == "__main__":
    sys.exit(figure_cli(main, __doc__.splitlines()[0]))

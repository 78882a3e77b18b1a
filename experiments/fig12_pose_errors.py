"""Paper Fig. 12: pose errors vs time in the simulation (DP, Cartesian level).

Position error of the tool point, X, Y, Z (mm), and two orientation errors computed on
rotation matrices (docs/theory/conventions.md: Euler angles are never subtracted; the desired θ = 89.2° is
next to the xyz convention's singularity):

* the line-direction error (deg): angle between the marker line p1p2 and its desired
  direction, the part of the orientation the cameras see and the controller servoes;
* the full rotation error (deg), for information: it includes the rotation about the line,
  which the features cannot see and the controller does not command.

Run alone: ``python -m bvs_theory.experiments.fig12_pose_errors --out results/``.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from bvs_theory.engine.results import SimResult
from bvs_theory.experiments.runs import RunCache, figure_cli, figure_main, write_plotted

if TYPE_CHECKING:
    from bvs_theory.plots import Figure

__all__ = ["FIGURE", "RUN", "STEM", "POSITION_COLUMNS", "ORIENTATION_COLUMNS", "pose_error_columns", "final_errors",
           "data", "plot", "main"]

#: The paper's figure number.
FIGURE = 12
#: The run the figure shows.
RUN = "sim_dp"
#: File stem of the PNG and CSV.
STEM = "fig12_pose_errors"
#: Columns of the position panel (mm).
POSITION_COLUMNS = ("X_err_mm", "Y_err_mm", "Z_err_mm")
#: Columns of the orientation panel (deg).
ORIENTATION_COLUMNS = ("line_direction_err_deg", "rotation_err_deg")


def pose_error_columns(result: SimResult) -> dict[str, NDArray[np.float64]]:
    """Pose errors of one run vs time, from the :class:`SimResult` methods.

    Parameters
    ----------
    result : SimResult
        Any run; one with no samples gives empty columns.

    Returns
    -------
    dict of str to ndarray, shape (K,)
        ``t_s``, ``X_err_mm``, ``Y_err_mm``, ``Z_err_mm``, ``position_err_norm_mm``,
        ``line_direction_err_deg``, ``rotation_err_deg``.
    """
    t = np.asarray(result.t_s, float)
    if t.size == 0:
        empty = np.zeros(0)
        return {"t_s": t, **{c: empty for c in POSITION_COLUMNS}, "position_err_norm_mm": empty,
                **{c: empty for c in ORIENTATION_COLUMNS}}
    dp = result.position_error_mm()
    return {
        "t_s": t,
        "X_err_mm": dp[:, 0],
        "Y_err_mm": dp[:, 1],
        "Z_err_mm": dp[:, 2],
        "position_err_norm_mm": np.linalg.norm(dp, axis=1),
        "line_direction_err_deg": np.asarray(result.line_direction_error_deg(), float),
        "rotation_err_deg": np.asarray(result.rotation_error_deg(), float),
    }


def data(result: SimResult) -> dict[str, NDArray[np.float64]]:
    """The numbers of Fig. 12: ``t_s``, :data:`POSITION_COLUMNS`, :data:`ORIENTATION_COLUMNS`.

    Parameters
    ----------
    result : SimResult
        Normally run ``sim_dp``.
    """
    cols = pose_error_columns(result)
    return {k: cols[k] for k in ("t_s", *POSITION_COLUMNS, *ORIENTATION_COLUMNS)}


def plot(result: SimResult, axes: Sequence[Any] | None = None) -> Figure:
    """Draw Fig. 12 (see :func:`bvs_theory.plots.plot_pose_errors`): :func:`data`, the run's method and status."""
    from bvs_theory import plots

    return plots.plot_pose_errors(data(result), axes=axes, figure=FIGURE, **plots.run_title(result))


def final_errors(result: SimResult) -> Mapping[str, float]:
    """Last sample of every column of :func:`pose_error_columns` (NaN for an empty run)."""
    cols = pose_error_columns(result)
    return {k: float(v[-1]) if v.size else float("nan") for k, v in cols.items() if k != "t_s"}


@figure_main
def main(out_dir: Path, cache: RunCache) -> list[Path]:
    """Write ``fig12_pose_errors.png`` and ``.csv`` into ``out_dir``; return the paths."""
    return write_plotted(out_dir, STEM, data, plot, cache.get(RUN))


if __name__ == "__main__":
    sys.exit(figure_cli(main, __doc__.splitlines()[0]))

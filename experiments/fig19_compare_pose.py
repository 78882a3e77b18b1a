"""Paper Fig. 19: KP vs DP pose errors vs time in the comparison experiment.

Runs ``exp_<method>`` for DP (the paper's method), ``kp-kalman`` (the paper's KP, ref. 9),
``kp-broyden`` and ``kp-oracle``. Two panels: the norm of the tool point's position error
(mm) and the line-direction error (deg, the orientation the cameras see), both computed by
the :class:`~bvs_theory.engine.results.SimResult` methods (rotation matrices, never Euler
differences). The full rotation error, which includes the unobservable rotation about the
line, is in Fig. 12's data and in the accuracy table.

Run alone: ``python -m bvs_theory.experiments.fig19_compare_pose --out results/``.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from bvs_theory.engine.results import SimResult
from bvs_theory.experiments.fig12_pose_errors import pose_error_columns
from bvs_theory.experiments.runs import COMPARISON_SCENARIO as SCENARIO
from bvs_theory.experiments.runs import RunCache, comparison_results, figure_cli, figure_main, write_plotted

if TYPE_CHECKING:
    from bvs_theory.plots import Figure

__all__ = ["FIGURE", "STEM", "SCENARIO", "COLUMNS", "data", "plot", "main"]

#: The paper's figure number.
FIGURE = 19
#: File stem of the PNG and CSV.
STEM = "fig19_compare_pose_errors"
#: Per-run columns, one panel each: position-error norm (mm), line-direction error (deg).
COLUMNS = ("position_err_norm_mm", "line_direction_err_deg")


def data(results: Mapping[str, SimResult]) -> dict[str, NDArray[np.float64]]:
    """The numbers of Fig. 19.

    Parameters
    ----------
    results : mapping of str to SimResult
        Runs keyed by method name.

    Returns
    -------
    dict of str to ndarray
        ``<method>_t_s``, ``<method>_position_err_norm_mm``, ``<method>_line_direction_err_deg``
        per run (lengths differ: runs stop at convergence).
    """
    out: dict[str, NDArray[np.float64]] = {}
    for method, r in results.items():
        cols = pose_error_columns(r)
        out[f"{method}_t_s"] = cols["t_s"]
        for c in COLUMNS:
            out[f"{method}_{c}"] = cols[c]
    return out


def plot(results: Mapping[str, SimResult], axes: Sequence[Any] | None = None) -> Figure:
    """Draw Fig. 19 (see :func:`bvs_theory.plots.plot_compare_pose`)."""
    from bvs_theory import plots

    return plots.plot_compare_pose(data(results), plots.method_labels(results), axes=axes, figure=FIGURE,
                                   columns=COLUMNS)


@figure_main
def main(out_dir: Path, cache: RunCache) -> list[Path]:
    """Write ``fig19_compare_pose_errors.png`` and ``.csv`` into ``out_dir``; return the paths."""
    return write_plotted(out_dir, STEM, data, plot, comparison_results(cache))


if __name__ == "__main__":
    sys.exit(figure_cli(main, __doc__.splitlines()[0]))

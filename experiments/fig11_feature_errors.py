"""Paper Fig. 11: image-feature errors vs time in the simulation (DP, Cartesian level).

The five controlled errors ``e = (u1, u2, v1, th1, th2) - s*`` (px, px, px, deg, deg; angles
wrapped to (-180, 180], docs/theory/features.md, docs/theory/laws.md) of run ``sim_dp``, in two panels: point errors
(px)
and angle errors (deg). The sixth feature error ``v2 - v2*`` (px), which the controller does
not use, is drawn dotted in the point panel, so the figure shows the whole of ``s - s*``.

Run alone: ``python -m bvs_theory.experiments.fig11_feature_errors --out results/``.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from bvs_theory.core.geometry import wrap_deg
from bvs_theory.engine.results import SimResult
from bvs_theory.experiments.runs import RunCache, figure_cli, figure_main, write_plotted
from bvs_theory.vision.features import FEATURE_NAMES, FEATURE_UNITS, SELECT5

if TYPE_CHECKING:
    from bvs_theory.plots import Figure

__all__ = ["FIGURE", "RUN", "STEM", "POINT_COLUMNS", "ANGLE_COLUMNS", "feature_error_columns", "data", "plot",
           "main"]

#: The paper's figure number.
FIGURE = 11
#: The run the figure shows.
RUN = "sim_dp"
#: File stem of the PNG and CSV.
STEM = "fig11_feature_errors"
#: Columns of the point-error panel: the three controlled ones, then v2 (not controlled).
POINT_COLUMNS = ("u1_err_px", "u2_err_px", "v1_err_px", "v2_err_px")
#: Columns of the angle-error panel.
ANGLE_COLUMNS = ("th1_err_deg", "th2_err_deg")


def feature_error_columns(result: SimResult) -> dict[str, NDArray[np.float64]]:
    """All six true feature errors ``s - s*`` of a run, angles wrapped, keyed ``<name>_err_<unit>``.

    Parameters
    ----------
    result : SimResult

    Returns
    -------
    dict of str to ndarray, shape (K,)
        ``u1_err_px, v1_err_px, th1_err_deg, u2_err_px, v2_err_px, th2_err_deg`` (the order
        of ``s``). The entries of ``e`` equal the corresponding columns (``e`` is the same
        difference, reordered to (u1, u2, v1, th1, th2)).
    """
    ds = np.asarray(result.s_true, float) - np.asarray(result.s_star, float)
    ds = ds.reshape(-1, 6).copy()
    ds[:, [2, 5]] = wrap_deg(ds[:, [2, 5]])
    return {f"{n}_err_{u}": ds[:, i] for i, (n, u) in enumerate(zip(FEATURE_NAMES, FEATURE_UNITS, strict=True))}


def data(result: SimResult) -> dict[str, NDArray[np.float64]]:
    """The numbers of Fig. 11: time (s) and the feature errors (px, deg).

    Parameters
    ----------
    result : SimResult
        Normally run ``sim_dp``.

    Returns
    -------
    dict of str to ndarray
        ``t_s``, then :data:`POINT_COLUMNS` and :data:`ANGLE_COLUMNS`. The controlled columns
        are taken from ``result.e`` (u1, u2, v1, th1, th2); ``v2_err_px`` from ``s_true - s*``.
    """
    e = np.asarray(result.e, float).reshape(-1, 5)
    controlled = [f"{FEATURE_NAMES[i]}_err_{FEATURE_UNITS[i]}" for i in SELECT5]
    out: dict[str, NDArray[np.float64]] = {"t_s": np.asarray(result.t_s, float)}
    full = feature_error_columns(result)
    for name in (*POINT_COLUMNS, *ANGLE_COLUMNS):
        out[name] = e[:, controlled.index(name)] if name in controlled else full[name]
    return out


def plot(result: SimResult, axes: Sequence[Any] | None = None) -> Figure:
    """Draw Fig. 11 (see :func:`bvs_theory.plots.plot_feature_errors`): :func:`data`, the run's method and status."""
    from bvs_theory import plots

    return plots.plot_feature_errors(data(result), axes=axes, figure=FIGURE, uncontrolled=("v2_err_px",),
                                     **plots.run_title(result))


@figure_main
def main(out_dir: Path, cache: RunCache) -> list[Path]:
    """Write ``fig11_feature_errors.png`` and ``.csv`` into ``out_dir``; return the paths."""
    return write_plotted(out_dir, STEM, data, plot, cache.get(RUN))


if __name__ == "__main__":
    sys.exit(figure_cli(main, __doc__.splitlines()[0]))

"""Paper Figs. 15-18: KP vs DP image-feature errors in the comparison experiment.

Runs ``exp_<method>`` (``paper_exp.toml``: 30 Hz, one frame of latency, 0.3 px noise) for
DP (the paper's method) and the image-Jacobian baselines KP: ``kp-kalman`` (the paper's
ref. 9 estimator, the paper's "KP"), ``kp-broyden`` and ``kp-oracle`` (true Jacobian). The
errors are those of the true (noise-free) features, ``s_true - s*``, angles wrapped:

* Fig. 15: point errors in camera 1, ``u1`` and ``v1`` (px);
* Fig. 16: angle error in camera 1, ``th1`` (deg);
* Fig. 17: point errors in camera 2, ``u2`` and ``v2`` (px; ``v2`` is not a controlled feature);
* Fig. 18: angle error in camera 2, ``th2`` (deg).

Run alone: ``python -m bvs_theory.experiments.fig15_18_compare_features --out results/``.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from bvs_theory.engine.results import SimResult
from bvs_theory.experiments.fig11_feature_errors import feature_error_columns
from bvs_theory.experiments.runs import COMPARISON_SCENARIO as SCENARIO
from bvs_theory.experiments.runs import RunCache, comparison_results, figure_cli, figure_main, write_plotted
from bvs_theory.vision.features import FEATURE_NAMES, FEATURE_UNITS

if TYPE_CHECKING:
    from bvs_theory.plots import Figure

__all__ = ["FIGURES", "STEMS", "SCENARIO", "feature_column", "compare_data", "data", "plot", "main"]

#: Paper figure number -> the features it shows (one panel each).
FIGURES: dict[int, tuple[str, ...]] = {15: ("u1", "v1"), 16: ("th1",), 17: ("u2", "v2"), 18: ("th2",)}
#: Paper figure number -> file stem of its PNG and CSV.
STEMS: dict[int, str] = {15: "fig15_camera1_point_errors", 16: "fig16_camera1_angle_error",
                         17: "fig17_camera2_point_errors", 18: "fig18_camera2_angle_error"}


def feature_column(feature: str) -> str:
    """CSV column suffix of a feature's error, e.g. ``"u1" -> "u1_err_px"``, ``"th2" -> "th2_err_deg"``."""
    if feature not in FEATURE_NAMES:
        raise ValueError(f"unknown feature {feature!r}; known: {', '.join(FEATURE_NAMES)}")
    return f"{feature}_err_{FEATURE_UNITS[FEATURE_NAMES.index(feature)]}"


def compare_data(results: Mapping[str, SimResult], feature: str) -> dict[str, NDArray[np.float64]]:
    """One feature's error vs time for several runs.

    Parameters
    ----------
    results : mapping of str to SimResult
        Runs keyed by method name.
    feature : str
        One of ``u1, v1, th1, u2, v2, th2``.

    Returns
    -------
    dict of str to ndarray
        ``<method>_t_s`` and ``<method>_<feature>_err_<unit>`` per run (runs stop at
        convergence, so the lengths differ).
    """
    column = feature_column(feature)
    out: dict[str, NDArray[np.float64]] = {}
    for method, r in results.items():
        out[f"{method}_t_s"] = np.asarray(r.t_s, float)
        out[f"{method}_{column}"] = feature_error_columns(r)[column]
    return out


def data(results: Mapping[str, SimResult], figure: int) -> dict[str, NDArray[np.float64]]:
    """The numbers of Fig. ``figure`` (15-18): :func:`compare_data` of each of its features.

    The time columns are shared between the features of one figure (written once).
    """
    if figure not in FIGURES:
        raise ValueError(f"figure must be one of {sorted(FIGURES)}, got {figure}")
    out: dict[str, NDArray[np.float64]] = {}
    for feature in FIGURES[figure]:
        out.update(compare_data(results, feature))
    return out


def plot(results: Mapping[str, SimResult], figure: int, axes: Sequence[Any] | None = None) -> Figure:
    """Draw Fig. ``figure`` (15-18): one panel per feature (see :func:`bvs_theory.plots.plot_compare_features`)."""
    from bvs_theory import plots

    if figure not in FIGURES:
        raise ValueError(f"figure must be one of {sorted(FIGURES)}, got {figure}")
    return plots.plot_compare_features(data(results, figure), FIGURES[figure], plots.method_labels(results), axes=axes,
                                       figure=figure)


@figure_main
def main(out_dir: Path, cache: RunCache) -> list[Path]:
    """Write the PNG and CSV of Figs. 15-18 into ``out_dir``; return the paths."""
    results = comparison_results(cache)
    return [path for figure, stem in STEMS.items()
            for path in write_plotted(out_dir, stem, data, plot, results, figure)]


if __name__ == "__main__":
    sys.exit(figure_cli(main, __doc__.splitlines()[0]))

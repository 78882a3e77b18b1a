"""Paper Fig. 20: KP vs DP 3-D paths of the tool point in the comparison experiment.

Runs ``exp_<method>`` for DP (the paper's method), ``kp-kalman`` (the paper's KP, ref. 9),
``kp-broyden`` and ``kp-oracle``, drawn in world coordinates (mm) with the common start,
the goal and both cameras (optical centre and viewing frustum, see
:func:`bvs_theory.experiments.fig13_path_3d.camera_frustum_mm`).

Run alone: ``python -m bvs_theory.experiments.fig20_compare_paths --out results/``.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from bvs_theory.engine.results import SimResult
from bvs_theory.experiments.fig13_path_3d import path_data
from bvs_theory.experiments.runs import COMPARISON_SCENARIO as SCENARIO
from bvs_theory.experiments.runs import RunCache, comparison_results, figure_cli, figure_main, write_plotted
from bvs_theory.vision.camera import Rig

if TYPE_CHECKING:
    from bvs_theory.plots import Figure

__all__ = ["FIGURE", "STEM", "SCENARIO", "data", "plot", "path_lengths_mm", "main"]

#: The paper's figure number.
FIGURE = 20
#: File stem of the PNG and CSV.
STEM = "fig20_compare_paths_3d"


def data(results: Mapping[str, SimResult], rig: Rig) -> dict[str, NDArray[np.float64]]:
    """The numbers of Fig. 20: :func:`~bvs_theory.experiments.fig13_path_3d.path_data` of all runs (mm).

    ``results`` are the runs keyed by method name, ``rig`` the cameras of the experiment scenario.
    """
    return path_data(results, rig)


def path_lengths_mm(results: Mapping[str, SimResult]) -> dict[str, float]:
    """Length of each run's tool-point path, mm (a straight line from start to goal is the shortest)."""
    out = {}
    for method, r in results.items():
        xyz = np.asarray(r.pose_mm_deg, float).reshape(-1, 6)[:, :3]
        out[method] = float(np.sum(np.linalg.norm(np.diff(xyz, axis=0), axis=1))) if len(xyz) > 1 else 0.0
    return out


def plot(results: Mapping[str, SimResult], rig: Rig, ax: Any = None) -> Figure:
    """Draw Fig. 20 (see :func:`bvs_theory.plots.plot_path_3d`)."""
    from bvs_theory import plots

    return plots.plot_path_3d(data(results, rig), plots.method_labels(results), ax=ax, figure=FIGURE,
                              scenario="experiment")


@figure_main
def main(out_dir: Path, cache: RunCache) -> list[Path]:
    """Write ``fig20_compare_paths_3d.png`` and ``.csv`` into ``out_dir``; return the paths."""
    return write_plotted(out_dir, STEM, data, plot, comparison_results(cache), cache.config(SCENARIO).rig())


if __name__ == "__main__":
    sys.exit(figure_cli(main, __doc__.splitlines()[0]))

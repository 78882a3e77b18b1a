"""Where DP provably works: the certified region of the Cartesian-level DP law (docs/theory/certificate.md).

For the experiment (``paper_exp.toml``) and the simulation (``paper_sim.toml``), two slices through
the goal of the ratio ``||D e(y)||∞ / c*`` (D the certificate's weights, c* its level; <= 1 on the
sublevel set whose connected component of the goal is the certified region Omega_c*):

* ``xy``: the tool point p1 moved by (X, Y) mm from the goal at the goal's Z, the orientation at
  the goal's;
* ``rot``: the line direction turned by (rot X, rot Z) deg about world x and z at p1 (the law's own
  rotation axes), p1 at the goal.

Each slice spans :data:`SPAN` times the certificate's per-axis radius on each side (the radii are
very unequal: the simulation's rot X is nearly invisible at its goal), on a :data:`GRID` x
:data:`GRID` grid, every pose evaluated in one vectorised call of
:func:`bvs_theory.vision.features.features`; poses not seen by both cameras with the certificate's margin
are NaN. The certificate is the sampled one (:func:`bvs_theory.certificates.contraction.certify`, default
samples): an over-estimate of c*, as it says.

CSV columns (per ``<scenario>`` in exp, sim): ``<scenario>_xy_X_mm``, ``<scenario>_xy_Y_mm`` (the
grid axes), ``<scenario>_xy_ratio`` (GRID x GRID, row-major, Y outer), the same for ``rot``
(``_rot_rotX_deg``, ``_rot_rotZ_deg``, ``_rot_ratio``), and the certificate's scalars
``<scenario>_level``, ``_contraction``, ``_latency_ticks``, ``_radius_mm``, ``_radius_deg``.

Run alone: ``python -m bvs_theory.experiments.certified_region --out results/``.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from bvs_theory.certificates.contraction import MARGIN_PX, Certificate, certify, goal_state
from bvs_theory.config import Config, load_config
from bvs_theory.core.geometry import rotation_from_vector
from bvs_theory.experiments import CONFIGS
from bvs_theory.experiments.runs import RunCache, figure_cli, figure_main, write_figure
from bvs_theory.vision.features import feature_error5, features

if TYPE_CHECKING:
    from bvs_theory.plots import Figure

__all__ = ["STEM", "SCENARIOS", "GRID", "SPAN", "ratio_of_poses", "slice_columns", "data", "plot", "main"]

#: File stem of the PNG and CSV.
STEM = "certified_region"
#: Scenario -> shipped configuration, in panel order.
SCENARIOS: dict[str, Path] = {"exp": CONFIGS / "paper_exp.toml", "sim": CONFIGS / "paper_sim.toml"}
#: Grid points per slice axis.
GRID = 81
#: Half-width of a slice axis in units of the certificate's radius along it.
SPAN = 2.5


def ratio_of_poses(config: Config, cert: Certificate, p_m: NDArray, R: NDArray) -> NDArray[np.float64]:
    """``||D e||∞ / c*`` of N poses (``p_m`` (N, 3) m, ``R`` (N, 3, 3)); NaN where not seen with the margin.

    Parameters
    ----------
    config : Config
        The configuration the certificate was made for.
    cert : Certificate
        With a level > 0.
    p_m, R : ndarray
        Tool points and orientations.

    Returns
    -------
    ndarray, shape (N,)
    """
    goal = goal_state(config)
    res = features(config.rig(), p_m, R, config.markers.p2_offset_m, margin_px=MARGIN_PX)
    z = np.max(np.abs(feature_error5(res.s, goal.s)) * cert.weights, axis=-1)
    return np.where(res.valid, z / cert.level, np.nan)


def slice_columns(config: Config, cert: Certificate, scenario: str, grid: int = GRID,
                  span: float = SPAN) -> dict[str, NDArray[np.float64]]:
    """The two slices of one configuration (see the module docstring) as CSV columns.

    Parameters
    ----------
    config : Config
    cert : Certificate
        ``certify(config)``; its level must be > 0.
    scenario : str
        Column prefix.
    grid : int
        Points per axis.
    span : float
        Half-width per axis in units of the certificate's radius along it.

    Returns
    -------
    dict of str to ndarray
    """
    if cert.level <= 0:
        raise ValueError(f"{scenario}: no certificate ({cert.reason}): nothing to draw")
    goal = goal_state(config)
    x = np.linspace(-1.0, 1.0, grid) * span * cert.radius_mm["X"]
    y = np.linspace(-1.0, 1.0, grid) * span * cert.radius_mm["Y"]
    X, Y = np.meshgrid(x, y)  # Y outer (rows), X inner
    p = goal.p_m + np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1) * 1e-3
    xy = ratio_of_poses(config, cert, p, np.broadcast_to(goal.R, (X.size, 3, 3)))
    a = np.linspace(-1.0, 1.0, grid) * span * cert.radius_deg["rot X"]
    b = np.linspace(-1.0, 1.0, grid) * span * cert.radius_deg["rot Z"]
    A, B = np.meshgrid(a, b)
    w = np.radians(np.stack([A.ravel(), np.zeros(A.size), B.ravel()], axis=1))
    rot = ratio_of_poses(config, cert, np.broadcast_to(goal.p_m, (A.size, 3)), rotation_from_vector(w) @ goal.R)
    return {f"{scenario}_xy_X_mm": x, f"{scenario}_xy_Y_mm": y, f"{scenario}_xy_ratio": xy,
            f"{scenario}_rot_rotX_deg": a, f"{scenario}_rot_rotZ_deg": b, f"{scenario}_rot_ratio": rot,
            f"{scenario}_level": np.array([cert.level]), f"{scenario}_contraction": np.array([cert.contraction]),
            f"{scenario}_latency_ticks": np.array([float(cert.latency_ticks)]),
            f"{scenario}_radius_mm": np.array([cert.radius_mm["overall"]]),
            f"{scenario}_radius_deg": np.array([cert.radius_deg["overall"]])}


def data(scenarios: dict[str, Path] | None = None) -> dict[str, NDArray[np.float64]]:
    """The numbers of the figure: :func:`slice_columns` of each scenario's sampled certificate.

    Parameters
    ----------
    scenarios : dict of str to Path, optional
        Scenario -> configuration file (default :data:`SCENARIOS`).
    """
    out: dict[str, NDArray[np.float64]] = {}
    for name, path in (SCENARIOS if scenarios is None else scenarios).items():
        config = load_config(path)
        out.update(slice_columns(config, certify(config), name))
    return out


def plot(columns: dict[str, NDArray[np.float64]], axes: Any = None) -> Figure:
    """Draw the figure (see :func:`bvs_theory.plots.plot_certified_region`)."""
    from bvs_theory import plots

    return plots.plot_certified_region(columns, axes=axes)


@figure_main
def main(out_dir: Path, cache: RunCache) -> list[Path]:
    """Write ``certified_region.png`` and ``.csv`` into ``out_dir``; return the paths.

    ``cache`` (and so ``quick``) is unused, kept for the common figure-module signature: no run is
    simulated (the certificate and the features only).
    """
    columns = data()
    return write_figure(out_dir, STEM, columns, plot(columns))


if __name__ == "__main__":
    sys.exit(figure_cli(main, __doc__.splitlines()[0]))

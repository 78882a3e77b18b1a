"""Paper Figs. 7-8: feature tracks in both images while the tool moves along one axis at a time.

From the simulation's start pose (``paper_sim.toml``), the tool translates along world X, Y, Z
(+-150 mm, Fig. 7) and rotates about world X and Z at the tool point (+-60 deg, Fig. 8). The
paper reads its pairing off these tracks (u1 <- X, u2 <- Y, v1 <- Z, th1 <- rot X, th2 <- rot Z);
the CSV holds every feature along every move, so the pairing can be judged on numbers: the
"dominance" of each paired feature is its range over the move divided by the largest range of
the other features in the same units (printed by ``main``).

Pure geometry (no simulation). Run alone:
``python -m bvs_theory.experiments.fig07_08_feature_tracks --out results/``.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bvs_theory.config import Config
from bvs_theory.core.geometry import pose_mm_deg_to_position_rotation, rotation_from_vector, wrap_deg
from bvs_theory.experiments.runs import RunCache, figure_cli, figure_main, write_figure
from bvs_theory.vision.features import FEATURE_NAMES, features

__all__ = ["TRANSLATIONS_MM", "ROTATIONS_DEG", "PAIRED", "data", "dominance", "plot", "main"]

#: Half-range of the translations (Fig. 7), mm, and of the rotations (Fig. 8), deg.
TRANSLATIONS_MM = 150.0
ROTATIONS_DEG = 60.0
#: The paper's pairing: move -> the feature that should follow it.
PAIRED = {"X": "u1", "Y": "u2", "Z": "v1", "rotX": "th1", "rotZ": "th2"}
_STEPS = 61


def data(config: Config, pose_mm_deg: Any | None = None) -> dict[str, NDArray[np.float64]]:
    """Features along each single-axis move from ``pose_mm_deg`` (default: the scenario's start).

    Returns
    -------
    dict of str to ndarray
        ``<move>_offset`` (mm or deg) and ``<move>_<feature>`` (px or deg; angles unwrapped
        relative to the start so that tracks do not jump at +-180) for the moves X, Y, Z, rotX, rotZ.
    """
    pose = config.scenario.initial_pose if pose_mm_deg is None else pose_mm_deg
    p0, R0 = pose_mm_deg_to_position_rotation(pose)
    rig, offset = config.rig(), config.markers.p2_offset_m
    out: dict[str, NDArray[np.float64]] = {}
    for move in PAIRED:
        span = TRANSLATIONS_MM if move in ("X", "Y", "Z") else ROTATIONS_DEG
        x = np.linspace(-span, span, _STEPS)
        if move in ("X", "Y", "Z"):
            axis = np.eye(3)["XYZ".index(move)]
            p, R = p0 + np.outer(x * 1e-3, axis), np.broadcast_to(R0, (x.size, 3, 3))
        else:
            axis = np.eye(3)[0 if move == "rotX" else 2]
            p, R = np.broadcast_to(p0, (x.size, 3)), rotation_from_vector(np.outer(np.radians(x), axis)) @ R0
        s = features(rig, p, R, offset).s
        start = s[_STEPS // 2]
        for j in (2, 5):  # angles relative to the start, wrapped, then re-based: continuous tracks
            s[:, j] = start[j] + wrap_deg(s[:, j] - start[j])
        out[f"{move}_offset"] = x
        out.update({f"{move}_{name}": s[:, j] for j, name in enumerate(FEATURE_NAMES)})
    return out


def dominance(tracks: dict[str, NDArray[np.float64]]) -> dict[str, float]:
    """Range of the paired feature over its move / largest range of the other features (same units)."""
    out = {}
    for move, feature in PAIRED.items():
        unit_group = ("u1", "v1", "u2", "v2") if feature[0] in "uv" else ("th1", "th2")
        ranges = {f: float(np.ptp(tracks[f"{move}_{f}"])) for f in unit_group}
        others = max(r for f, r in ranges.items() if f != feature)
        out[move] = ranges[feature] / others if others > 0 else float("inf")
    return out


def plot(tracks: dict[str, NDArray[np.float64]], figure: int) -> Any:
    """Fig. 7 (translations) or Fig. 8 (rotations), see :func:`bvs_theory.plots.plot_feature_tracks`."""
    from bvs_theory import plots

    moves = ("X", "Y", "Z") if figure == 7 else ("rotX", "rotZ")
    return plots.plot_feature_tracks(tracks, moves, paired=PAIRED, figure=figure)


@figure_main
def main(out_dir: Path, cache: RunCache) -> list[Path]:
    """Write ``fig07_feature_tracks`` and ``fig08_feature_tracks`` (PNG + CSV) into ``out_dir``."""
    tracks = data(cache.config("sim"))
    paths = []
    for figure, moves in ((7, ("X", "Y", "Z")), (8, ("rotX", "rotZ"))):
        columns = {k: v for k, v in tracks.items() if k.split("_")[0] in moves}
        paths += write_figure(out_dir, f"fig{figure:02d}_feature_tracks", columns, plot(tracks, figure))
    return paths


if __name__ == "__main__":
    sys.exit(figure_cli(main, __doc__.splitlines()[0]))

"""Time the features of a batch of poses (10^6 poses in well under a second).

Run: ``python benchmarks/bench_features.py [N]``. Reports the best of 5 runs for
(a) poses given as positions + rotation matrices and (b) poses in (mm, deg).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from bvs_theory.config import load_config
from bvs_theory.core.geometry import pose_mm_deg_to_position_rotation
from bvs_theory.vision.features import features, features_of_pose


def best_of(fn, repeat: int = 5) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main(n: int = 1_000_000) -> None:
    cfg = load_config(Path(__file__).resolve().parents[1] / "experiments" / "configs" / "paper.toml")
    rig, offset = cfg.rig(), cfg.markers.p2_offset_m
    rng = np.random.default_rng(0)
    poses = rng.uniform([200, -450, 250, -180, -90, -180], [700, -100, 450, 180, 90, 180], (n, 6))
    p, R = pose_mm_deg_to_position_rotation(poses)
    t_arrays = best_of(lambda: features(rig, p, R, offset))
    t_poses = best_of(lambda: features_of_pose(rig, poses, offset))
    print(f"features of {n} poses (positions + rotation matrices): {t_arrays:.3f} s "
          f"({t_arrays / n * 1e9:.0f} ns/pose)")
    print(f"features of {n} poses (mm, deg, incl. Euler -> matrix): {t_poses:.3f} s")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1_000_000)

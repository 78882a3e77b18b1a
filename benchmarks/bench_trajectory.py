"""Time the start certificate on paper_exp (targets: the point start proved; ``--box 5 1`` in <= 60 s; point
starts drawn within 150 mm / 30 deg of the goal >= 90 % proved, <= 5 s each).

Run: ``python benchmarks/bench_trajectory.py [--box MM DEG] [--order 1|2] [--random N] [--seed S]
[--max-sets N] [--misalignment DEG --centre MM --focal PCT] [--pose X Y Z A B C]``. The verified core (the
robust one of the box of rigs, when one is given) is computed once (its time is printed apart) and passed to
every start; ``--pose`` replaces the shipped start;
``growth`` is the geometric mean over the ticks of the median factor by which one tick multiplies a set's
error part (``--order 1``: the mean-value form with the Jacobian over the set, for comparison).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from bvs_theory.certificates.contraction import certify
from bvs_theory.certificates.trajectory import certify_start
from bvs_theory.certificates.uncertainty import RigUncertainty
from bvs_theory.config import load_config
from bvs_theory.core.geometry import matrix_to_euler_xyz, pose_mm_deg_to_position_rotation, rotation_from_vector

BOX_BUDGET_S = 60.0
POINT_BUDGET_S = 5.0


def random_starts(goal_pose: np.ndarray, n: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Poses ``goal ⊕ delta``: p1 moved by up to 150 mm (uniform direction and length), the tool rotated about
    world x and z at p1 by a vector of length up to 30 deg."""
    p, R = pose_mm_deg_to_position_rotation(goal_pose)
    out = []
    for _ in range(n):
        t = rng.normal(size=3)
        t *= rng.uniform(0, 150.0) / np.linalg.norm(t)
        a = rng.uniform(0, 2 * np.pi)
        w = np.radians(rng.uniform(0, 30.0)) * np.array([np.cos(a), 0.0, np.sin(a)])
        Rs = rotation_from_vector(w) @ R
        out.append(np.concatenate([(p + t * 1e-3) * 1e3, np.degrees(matrix_to_euler_xyz(Rs))]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--box", nargs=2, type=float, metavar=("MM", "DEG"), default=None)
    ap.add_argument("--random", type=int, default=0, help="point starts drawn around the goal")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-sets", type=int, default=4096)
    ap.add_argument("--order", type=int, default=2, choices=(1, 2))
    ap.add_argument("--misalignment", type=float, default=0.0, help="rig box: deg per camera axis")
    ap.add_argument("--centre", type=float, default=0.0, help="rig box: mm per world axis")
    ap.add_argument("--focal", type=float, default=0.0, help="rig box: percent")
    ap.add_argument("--pose", nargs=6, type=float, default=None, metavar=("X", "Y", "Z", "A", "B", "C"))
    args = ap.parse_args()
    cfg = load_config(Path(__file__).resolve().parents[1] / "experiments" / "configs" / "paper_exp.toml")
    unc = RigUncertainty.uniform(misalignment_deg=args.misalignment, centre_mm=args.centre, focal_pct=args.focal)
    t0 = time.perf_counter()
    core = certify(cfg, method="verified", uncertainty=unc)
    print(f"verified core: c* = {core.level:.4g}, radius {core.radius_mm['overall']:.3g} mm, "
          f"{core.radius_deg['overall']:.3g} deg in {time.perf_counter() - t0:.1f} s (rig box {unc.to_dict()})")
    cert = certify_start(cfg, core=core, pose_mm_deg=args.pose, uncertainty=unc)
    print(f"point start: proved={cert.proved} landing tick {cert.landing_tick} "
          f"({(cert.landing_tick or 0) / cfg.controller.rate_hz:.2f} s) in {cert.seconds:.2f} s; core box "
          f"{np.round(cert.core_radius_mm, 2).tolist()} mm, {np.round(cert.core_radius_deg, 3).tolist()} deg "
          f"{cert.reason}")
    if args.box is not None:
        cert = certify_start(cfg, core=core, box_mm=args.box[0], box_deg=args.box[1], max_sets=args.max_sets,
                             order=args.order, pose_mm_deg=args.pose, uncertainty=unc)
        verdict = "within" if cert.seconds <= BOX_BUDGET_S else "OVER"
        print(f"box {args.box[0]:g} mm / {args.box[1]:g} deg: proved={cert.proved} share {cert.proved_share:.3g}, "
              f"{cert.sets} sets, {cert.seconds:.1f} s ({verdict} {BOX_BUDGET_S:g} s), growth {cert.growth:.3f} "
              "per tick "
              f"(order {args.order}) {cert.reason}")
    if args.random:
        rng = np.random.default_rng(args.seed)
        proved, times = 0, []
        for pose in random_starts(np.asarray(cfg.scenario.desired_pose, float), args.random, rng):
            cert = certify_start(cfg, core=core, pose_mm_deg=pose, uncertainty=unc)
            proved += cert.proved
            times.append(cert.seconds)
            if not cert.proved:
                print(f"  not proved {np.round(pose, 1).tolist()}: {cert.reason}")
        print(f"random point starts: {proved}/{args.random} proved ({100 * proved / args.random:.0f} %), "
              f"max {max(times):.2f} s, median {np.median(times):.2f} s (budget {POINT_BUDGET_S:g} s each)")


if __name__ == "__main__":
    main()

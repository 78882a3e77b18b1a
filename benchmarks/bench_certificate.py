"""Time a sampled certificate (at most 50 ms per distinct input, default 64 rays), a sampled robust one
(at most 20 ms per distinct rig of the box) and the verified certificate of paper_exp (at most 20 s of CPU:
it runs in the proof notebook, the docs build and ``bvs reproduce``).

Run: ``python benchmarks/bench_certificate.py [--repeat N]``. For the shipped experiment and
simulation configs (and one drawn-like variant of each: a camera misalignment, so no cache
helps), reports the best of ``N`` wall times of ``certify(config)`` (sampled, the default
samples) and, as a yardstick timed in the same process, the best time of the features and
``image_jacobian5`` of 1000 poses (the work one ray march does). Wall and CPU time (of
this process) are both printed; the budget is checked on the CPU time, and the ratio certificate /
yardstick (CPU) drifts less than either on a shared machine.
"""

from __future__ import annotations

import argparse
import copy
import time

import numpy as np

from bvs_theory.certificates.contraction import certify
from bvs_theory.certificates.uncertainty import RigUncertainty
from bvs_theory.config import parse_config, read_toml
from bvs_theory.core.geometry import pose_mm_deg_to_position_rotation
from bvs_theory.experiments import CONFIGS
from bvs_theory.vision.features import features, image_jacobian5

BUDGET_S = 0.050
#: CPU budget of a sampled robust certificate per distinct rig of the box.
BUDGET_PER_RIG_S = 0.020
#: CPU budget of the nominal verified certificate of paper_exp.
BUDGET_VERIFIED_S = 20.0


def best_of(fn, repeat: int) -> tuple[float, float]:
    """Best wall time and best CPU time of this process (``time.process_time``) of ``repeat`` calls (s).

    On a shared machine the wall time includes waiting for a core; the CPU time does not (it is what
    the call costs when it has a core to itself)."""
    wall, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return min(wall), min(cpu)


def configs() -> dict[str, object]:
    """The shipped experiment and simulation configs, and each with camera 1 misaligned by ~1 deg."""
    out = {}
    for name in ("paper_exp", "paper_sim"):
        table = read_toml(CONFIGS / f"{name}.toml")
        out[name] = parse_config(table, source=name)
        moved = copy.deepcopy(table)
        moved.setdefault("camera1", {})["misalignment_deg"] = [0.8, -0.5, 0.3]
        out[f"{name} (misaligned)"] = parse_config(moved, source=name)
    return out


def main(repeat: int = 5, robust_verified: bool = False) -> None:
    cfgs = configs()
    cfg = next(iter(cfgs.values()))
    rig, off = cfg.rig(), cfg.markers.p2_offset_m
    poses = np.asarray(cfg.scenario.desired_pose) + np.random.default_rng(0).normal(0, [5, 5, 5, 1, 1, 1], (1000, 6))
    p, R = pose_mm_deg_to_position_rotation(poses)
    yard, yard_cpu = best_of(lambda: (features(rig, p, R, off), image_jacobian5(rig, p, R, off)), repeat)
    print(f"yardstick: features + image_jacobian5 of 1000 poses: {yard * 1e3:.1f} ms wall, {yard_cpu * 1e3:.1f} ms CPU")
    for name, config in cfgs.items():
        t, t_cpu = best_of(lambda config=config: certify(config), repeat)
        flag = "ok" if t_cpu <= BUDGET_S else "OVER"
        print(f"certify {name:28s} {t * 1e3:6.1f} ms wall, {t_cpu * 1e3:6.1f} ms CPU ({t_cpu / yard_cpu:5.1f} x "
              f"yardstick; budget {BUDGET_S * 1e3:.0f} ms CPU: {flag})")
    box = RigUncertainty.uniform(misalignment_deg=1.0, centre_mm=5.0, focal_pct=1.0)
    for name in ("paper_exp", "paper_sim"):
        config = cfgs[name]
        rigs = certify(config, uncertainty=box).rigs
        t, t_cpu = best_of(lambda config=config: certify(config, uncertainty=box), max(1, repeat // 2))
        per = t_cpu / rigs
        flag = "ok" if per <= BUDGET_PER_RIG_S else "OVER"
        print(f"robust {name:29s} {rigs} rigs, {t_cpu * 1e3:6.1f} ms CPU, {per * 1e3:5.1f} ms per rig "
              f"({per / yard_cpu:5.2f} x yardstick; budget {BUDGET_PER_RIG_S * 1e3:.0f} ms: {flag})")
    _, t_cpu = best_of(lambda: certify(cfgs["paper_exp"], method="verified"), 1)
    flag = "ok" if t_cpu <= BUDGET_VERIFIED_S else "OVER"
    print(f"verified paper_exp {t_cpu:6.1f} s CPU (budget {BUDGET_VERIFIED_S:.0f} s: {flag})")
    if robust_verified:
        t0 = time.process_time()
        cert = certify(cfgs["paper_exp"], method="verified", uncertainty=box)
        r_mm, r_deg = cert.radius_mm["overall"], cert.radius_deg["overall"]
        flag = "ok" if r_mm >= 3.0 and r_deg >= 0.3 else "UNDER"
        print(f"verified robust paper_exp (1 deg / 5 mm / 1 %): level {cert.level:.4g}, {r_mm:.2f} mm, "
              f"{r_deg:.3f} deg, {time.process_time() - t0:.0f} s CPU (target >= 3 mm and >= 0.3 deg: {flag})")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--robust-verified", action="store_true",
                        help="also the verified robust core of paper_exp over 1 deg / 5 mm / 1 % (minutes)")
    args = parser.parse_args()
    main(args.repeat, args.robust_verified)

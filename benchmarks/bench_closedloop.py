"""Closed-loop speed: a 10 s torque-level run at 1 kHz, and the control laws' cost.

Run: ``python benchmarks/bench_closedloop.py``. Prints the wall time and real-time factor of
a full 10 s DP torque-level run (paper_exp.toml's poses, camera at 50 Hz, control and RK4
at 1 kHz, convergence stop disabled so the full 10 s are simulated), split into the loop and
the post-processing, and the median cost per step of each law at the Cartesian level.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from bvs_theory.config import METHODS, load_config
from bvs_theory.engine.batch import simulate
from bvs_theory.experiments import CONFIGS


def main() -> None:
    cfg = load_config(CONFIGS / "paper_exp.toml")
    torque = cfg.with_controller(level="torque", rate_hz=1000.0, hold_s=1e9)
    torque = dataclasses.replace(torque, scenario=dataclasses.replace(torque.scenario, duration_s=10.0),
                                 sensing=dataclasses.replace(torque.sensing, frame_rate_hz=50.0))
    simulate(torque)  # warm-up (imports, caches)
    best = min((time.perf_counter(), simulate(torque), time.perf_counter()) for _ in range(3))
    wall = best[2] - best[0]
    loop = best[1].metadata["wall_time_s"]
    print(f"torque level, 10 s at 1 kHz: {wall:.3f} s wall ({10.0 / wall:.1f}x real time); "
          f"loop {loop:.3f} s ({10.0 / loop:.1f}x), post-processing {wall - loop:.3f} s")
    for method in METHODS:
        res = simulate(cfg, method=method)
        us = res.controller_us
        print(f"{method:>10} (cartesian, {cfg.controller.rate_hz:g} Hz): {np.nanmedian(us):7.1f} us/step "
              f"median, {np.nanpercentile(us, 95):7.1f} us p95, status {res.status}")


if __name__ == "__main__":
    main()

"""The run engine's speed: Cartesian-level runs in lockstep against the same runs one by one.

Run: ``python benchmarks/bench_engine.py [--batch 256] [--serial 24] [--old PATH] [--repeat N]``. The runs are the
experiment's (paper_exp.toml): DP, KP-Kalman and KP-Broyden in turn, 0.3-1 px of pixel noise,
one frame of latency, starts drawn within 30 mm and 6 deg of the paper's (seeded). Prints the
serial time per run (``simulate`` of each config, the first ``--serial`` runs), the batch's time
per run (``simulate_batch`` of all of them, ``record="series"`` and ``"final"``) and their ratios, in
one process (this machine's speed drifts by up to 50 %: only ratios are compared). ``--old PATH``
also times the serial runs of another checkout (e.g. a git worktree of an earlier commit) in a
subprocess, back to back. ``--repeat N`` interleaves N repetitions of everything and also prints the
medians over them (and the ratios of the medians).
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
import time

import numpy as np

from bvs_theory.config import Config, load_config
from bvs_theory.engine.batch import simulate, simulate_batch

METHODS = ("dp", "kp-kalman", "kp-broyden")


def engine_configs(base: Config, n: int, seed: int = 0) -> list[Config]:
    """``n`` experiment runs: methods in turn, noise 0.3-1 px (own seeds), latency 1, starts near the paper's."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        offset = np.concatenate([rng.uniform(-30, 30, 3), rng.uniform(-6, 6, 3)])
        start = np.asarray(base.scenario.initial_pose) + offset
        cfg = base.with_controller(method=METHODS[i % len(METHODS)])
        cfg = dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, initial_pose=tuple(start.tolist())),
                                  sensing=dataclasses.replace(cfg.sensing, pixel_noise_px=float(rng.uniform(0.3, 1.0)),
                                                              latency_frames=1, seed=int(rng.integers(1 << 31))))
        out.append(cfg)
    return out


def serial_per_run(configs: list[Config]) -> float:
    start = time.perf_counter()
    for cfg in configs:
        simulate(cfg)
    return (time.perf_counter() - start) / len(configs)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--serial", type=int, default=24)
    parser.add_argument("--old", help="another checkout whose serial runs to time (a subprocess)")
    parser.add_argument("--config", default="experiments/configs/paper_exp.toml")
    parser.add_argument("--serial-only", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--repeat", type=int, default=1,
                        help="repetitions of every timing (interleaved); their medians are printed too")
    args = parser.parse_args(argv)
    configs = engine_configs(load_config(args.config), args.batch)
    simulate(configs[0])  # warm-up (imports, caches)
    if args.serial_only:
        print(f"{serial_per_run(configs[:args.serial]):.6f}")
        return
    serial, old, timings = [], [], {"series": [], "final": []}
    results = []
    for _ in range(args.repeat):
        serial.append(serial_per_run(configs[:args.serial]))
        if args.old:
            cmd = [sys.executable, __file__, "--serial-only", "--batch", str(args.batch), "--serial", str(args.serial),
                   "--config", f"{args.old}/experiments/configs/paper_exp.toml"]
            out = subprocess.run(cmd, capture_output=True, text=True, check=True, env={"PYTHONPATH": args.old})
            old.append(float(out.stdout.split()[-1]))
        for record in ("series", "final"):
            start = time.perf_counter()
            results = simulate_batch(configs, record=record)
            timings[record].append((time.perf_counter() - start) / len(configs))
    statuses = {s: sum(r.status == s for r in results) for s in sorted({r.status for r in results})}
    print(f"Cartesian level, {len(configs)} experiment runs ({', '.join(METHODS)}; noise, latency 1): {statuses}")
    for i in range(args.repeat):
        print(f"repetition {i + 1}:")
        _report(serial[i], old[i] if old else None, {record: t[i] for record, t in timings.items()})
    if args.repeat > 1:
        print(f"medians over {args.repeat} interleaved repetitions:")
        _report(float(np.median(serial)), float(np.median(old)) if old else None,
                {record: float(np.median(t)) for record, t in timings.items()})


def _report(serial: float, old: float | None, per_run: dict[str, float]) -> None:
    print(f"  serial simulate: {serial * 1e3:.1f} ms per run")
    if old is not None:
        print(f"  other checkout's serial simulate: {old * 1e3:.1f} ms per run: new / old = {serial / old:.2f}")
    for record, t in per_run.items():
        print(f"  simulate_batch (record={record!r}): {t * 1e3:.2f} ms per run = {t / serial:.3f} x serial")

if __name__ == "__main__":
    main()

"""Sweep engine speed: runs per second serial vs Dask with 1 and 2 workers.

Run: ``python benchmarks/bench_sweep.py [--runs N] [--spec calibration]``. Takes the first N
runs of a shipped sweep (default: ``calibration``, 400 runs) and times

* the yardstick: a plain serial loop ``for run_id: simulate(run_config(spec, run_id))``,
* ``run_sweep(..., workers=0)``: the engine in-process (chunks, rows, atomic chunk files),
* ``run_sweep(..., client=...)`` on a Dask LocalCluster of 1 and 2 workers (the cluster's start
  and warm-up, a few seconds, timed apart).

Prints runs/s and the ratio of each to the yardstick (the machine's speed drifts, the ratio
less). ``--end-to-end`` instead times the command a user runs, ``bvs sweep run SPEC --workers 2``
(cluster start, every chunk, the merge and the maps included), on ``benchmarks/engine_sweep.toml``
by default (the target: 1200 runs at >= 50 runs/s), and the same runs one by one.
the target: 10^4 calibration runs in < 10 min on 2 cores (>= 16.7 runs/s) and
2 workers >= 1.6x the serial loop. Also prints the median time of one valid Cartesian run
and the share of invalid setups (cheap rows) among the runs timed.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from dask.distributed import Client, LocalCluster

from bvs_theory.config import load_config
from bvs_theory.engine.batch import simulate
from bvs_theory.experiments import CONFIGS
from bvs_theory.sweep.engine import run_sweep, setup_problem
from bvs_theory.sweep.spec import SweepSpec, load_spec, run_config


def first_runs(spec: SweepSpec, n: int) -> SweepSpec:
    """The spec shrunk to whole draws covering about ``n`` runs (the first draws of the sweep)."""
    per_draw = len(spec.methods) * len(spec.levels)
    return spec.with_changes(samples=max(1, n // (per_draw * spec.n_cells)))


def serial_loop(spec: SweepSpec) -> tuple[float, list[float], int]:
    """The yardstick: wall time, per-run times of valid runs, count of invalid setups."""
    start, times, invalid = time.perf_counter(), [], 0
    for run_id in range(spec.n_runs):
        config = run_config(spec, run_id)
        if setup_problem(config) is not None:
            invalid += 1
            continue
        t0 = time.perf_counter()
        simulate(config)
        times.append(time.perf_counter() - t0)
    return time.perf_counter() - start, times, invalid


def warm_up() -> None:
    from bvs_theory.arm.robot import load_robot

    load_robot("puma560")


def end_to_end(spec_path: str, workers: int, serial_runs: int) -> None:
    """Wall time of ``bvs sweep run`` (a subprocess) against a serial loop over the spec's first runs."""
    spec = load_spec(spec_path)
    simulate(load_config(CONFIGS / spec.table["sweep"]["base"]))  # warm-up (imports, robot model)
    loop_spec = first_runs(spec, serial_runs)
    wall, _, _ = serial_loop(loop_spec)
    out = Path(tempfile.mkdtemp(prefix="bench_sweep_")) / "s"
    try:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "bvs_theory.cli", "sweep", "run", spec_path, "--out", str(out),
                        "--workers", str(workers), "--quiet"], check=True, capture_output=True)
        dt = time.perf_counter() - t0
    finally:
        shutil.rmtree(out.parent)
    loop_rate = loop_spec.n_runs / wall
    print(f"{spec.name}: {spec.n_runs} runs, `bvs sweep run --workers {workers}` end to end: {dt:.1f} s = "
          f"{spec.n_runs / dt:.1f} runs/s (target >= 50); serial loop over {loop_spec.n_runs} runs: {loop_rate:.1f} "
          f"runs/s; ratio {spec.n_runs / dt / loop_rate:.1f}x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=400)
    parser.add_argument("--spec", default="calibration")
    parser.add_argument("--end-to-end", action="store_true", help="time `bvs sweep run` itself (see above)")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    if args.end_to_end:
        spec = args.spec if args.spec != "calibration" else str(Path(__file__).with_name("engine_sweep.toml"))
        end_to_end(spec, args.workers, min(args.runs, 60))
        return
    spec = first_runs(load_spec(args.spec), args.runs)
    n = spec.n_runs
    simulate(load_config(CONFIGS / spec.table["sweep"]["base"]))  # warm-up (imports, robot model)
    wall, times, invalid = serial_loop(spec)
    print(f"{spec.name}: {n} runs ({invalid} invalid setups, {n - invalid} simulated; one valid run "
          f"{np.median(times) * 1e3:.0f} ms median, {np.percentile(times, 90) * 1e3:.0f} ms p90)")
    print(f"  serial loop      : {n / wall:6.1f} runs/s  (yardstick, {wall:.1f} s)")
    rate = {}
    for workers in (0, 1, 2):
        out = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
        try:
            t0 = time.perf_counter()
            if workers == 0:
                t_start = 0.0
                run_sweep(spec, out / "s", workers=0, progress=False)
            else:
                with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, Client(cluster) as client:
                    client.run(warm_up)  # imports and the robot model in every worker
                    t_start = time.perf_counter() - t0
                    run_sweep(spec, out / "s", client=client, progress=False)
            dt = time.perf_counter() - t0
            rate[workers] = n / (dt - t_start)
        finally:
            shutil.rmtree(out)
        label = "engine in-process" if workers == 0 else f"Dask, {workers} worker{'s' * (workers > 1)}"
        print(f"  {label:<17}: {rate[workers]:6.1f} runs/s  ({rate[workers] / (n / wall):.2f}x the loop's rate; "
              f"{dt - t_start:.1f} s + {t_start:.1f} s cluster start and warm-up)")
    print(f"  10^4 runs of this mix at the 2-worker rate: {1e4 / rate[2]:.0f} s (target < 600 s)")


if __name__ == "__main__":
    main()

"""The engine's entry point: ``simulate_batch(configs) -> list[SimResult]``, any configs, in lockstep.

Maps (basins of attraction, sensing, calibration, certificates checked against runs) need
thousands of runs. One run is bounded by Python's cost per call; a batch advances all its runs
together (:mod:`bvs_theory.engine.lockstep`), so that each operation is one call for all of them.

:func:`simulate_batch` takes any list of configs: Cartesian or torque level, mixed methods,
latencies, rates, noise, cameras, markers and starts. It groups the configs that can run
together (:func:`batch_key`: the level, the arm and the control rate; at the torque level also the
integrator and its RK4 step) and runs each group in lockstep. Start-up (IK, probing) runs per run
with the serial code, before the loop; post-processing per run after it
(:func:`~bvs_theory.engine.lifecycle.finish_run`). A run that ends leaves its batch with its partial
results. Each result equals :func:`simulate` of its config, which is the batch of one (same status,
message and samples; the torque level's states equal to round-off: the batched ABA and kinematics
differ from Pinocchio's serial calls by ~1e-15).
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Sequence
from typing import Literal

from bvs_theory.arm.dynamics import column_stepper
from bvs_theory.arm.robot import Robot
from bvs_theory.config import Config, ConfigError
from bvs_theory.engine.lifecycle import (
    Record,
    Started,
    check_config,
    finish_run,
    robot_from_config,
    start_runs,
)
from bvs_theory.engine.lockstep import CartesianLockstep, TorqueLockstep
from bvs_theory.engine.results import SimResult

__all__ = ["batch_key", "run_group", "simulate", "simulate_batch"]


def batch_key(config: Config) -> tuple:
    """What the configs of one lockstep group share: the level, the arm and the level's control rate
    (:attr:`~bvs_theory.config.ControllerConfig.control_rate_hz`); at the torque level also the
    integrator and its RK4 step (None for a ``solve_ivp`` method)."""
    c = config.controller
    key = (c.level, dataclasses.astuple(config.robot), c.control_rate_hz)
    if c.level == "cartesian":
        return key
    return (*key, c.integrator, c.rk4_step_s if c.integrator == "rk4" else None)


def simulate_batch(configs: Sequence[Config], *, progress: bool = False, record: Record = "series",
                   max_batch: int | None = None, on_error: Literal["raise", "return"] = "raise"
                   ) -> list[SimResult | ConfigError]:
    """Run any configs, the ones that can run together in lockstep; one :class:`SimResult` per config, in order.

    Parameters
    ----------
    configs : sequence of Config
    progress : bool
        A tqdm bar over the control ticks of each group.
    record : ``"series"`` or ``"final"``
        Every sample (as :func:`~bvs_theory.engine.lifecycle.simulate`) or, for a sweep's rows, the last
        sample only, with the convergence time decided by the same rule.
    max_batch : int, optional
        The most runs in one lockstep group (a larger group is run in parts); default: as memory allows.
    on_error : ``"raise"`` or ``"return"``
        A config that fails its checks raises (before any work), or (a sweep) gets its
        :class:`ConfigError` in place of a result while the others run.

    Raises
    ------
    ConfigError
        A config :func:`~bvs_theory.engine.lifecycle.simulate` would refuse (the message names it),
        raised before any work.
    ValueError
        A group whose records would exceed half the machine's memory with ``max_batch`` given.
    """
    configs = list(configs)
    groups: dict[tuple, list[int]] = {}
    robots: dict[tuple, Robot] = {}
    refused: dict[int, ConfigError] = {}
    for i, cfg in enumerate(configs):  # every config checked before any work
        key = batch_key(cfg)
        arm = dataclasses.astuple(cfg.robot)
        try:
            if arm not in robots:
                robots[arm] = robot_from_config(cfg)
            check_config(cfg, robots[arm])
        except ConfigError as exc:
            if on_error == "raise":
                raise ConfigError(f"config {i} ({cfg.source}): {exc}") from None
            refused[i] = exc
            continue
        groups.setdefault(key, []).append(i)
    results: list[SimResult | ConfigError | None] = [refused.get(i) for i in range(len(configs))]
    for key, members in groups.items():
        robot = robots[dataclasses.astuple(configs[members[0]].robot)]
        size = _group_size([configs[i] for i in members], robot.nv, key[0], record, max_batch)
        for part in range(0, len(members), size):
            chunk = members[part:part + size]
            for i, result in zip(chunk, run_group([configs[i] for i in chunk], robot, progress=progress,
                                                   record=record), strict=True):
                results[i] = result
    return results


def run_group(configs: list[Config], robot: Robot, *, progress: bool = False, record: Record = "series"
              ) -> list[SimResult]:
    """Run checked configs of one :func:`batch_key` in lockstep on ``robot`` (their arm)."""
    starts = start_runs(configs, robot, check_goal=record == "series")
    running = [i for i, s in enumerate(starts) if isinstance(s, Started)]
    results: list[SimResult | None] = [s if isinstance(s, SimResult) else None for s in starts]
    if not running:
        return results
    group, started = [configs[i] for i in running], [starts[i] for i in running]
    wall = time.perf_counter()
    if group[0].controller.level == "cartesian":
        loop = CartesianLockstep(group, started, robot, record)
    else:
        c = group[0].controller
        stepper = column_stepper(robot, 1.0 / c.control_rate_hz, len(group), method=c.integrator, dt_s=c.rk4_step_s)
        loop = TorqueLockstep(group, started, robot, stepper, record)
    ended = loop.run(progress)
    share = (time.perf_counter() - wall) / len(running)
    for i, (series, status, message) in zip(running, ended, strict=True):
        start = starts[i]
        start.meta["wall_time_s"] = share  # the batch's loop time per run
        start.meta["batch_size"] = len(running)
        results[i] = finish_run(configs[i], robot, series, start, status, message, record)
    return results


# --- one run: the batch of one -----------------------------------------------------------------------------------

def simulate(config: Config, *, method: str | None = None, level: str | None = None,
             progress: bool = False, record: Record = "series") -> SimResult:
    """Run one closed-loop servo of ``config`` (``[scenario]`` required).

    ``method`` and ``level`` override the ``[controller]`` keys. A failing run stops cleanly
    and keeps its partial results; its ``status`` says why (:class:`bvs_theory.engine.results.Status`).
    A run of either level is the batch of one of :func:`simulate_batch` (:func:`run_group`).
    """
    changes = {k: v for k, v in (("method", method), ("level", level)) if v is not None}
    if changes:
        config = config.with_controller(**changes)
    robot = check_config(config)
    return run_group([config], robot, progress=progress, record=record)[0]


def _memory_limit_bytes() -> int:
    """Half of this machine's physical memory: the most a group's records may take."""
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2


def _group_size(configs: list[Config], nv: int, level: str, record: Record, max_batch: int | None) -> int:
    """Runs per lockstep part: ``max_batch`` (checked against memory), or as many as half the memory holds.

    Records per run and tick: at the Cartesian level ``nq + nv + 37`` floats (``nq`` with ``final``),
    at the torque level ``3 nv + 25`` (``nq`` with ``final``), up to the longest duration.
    """
    rate = configs[0].controller.control_rate_hz
    samples = max(round(cfg.scenario.duration_s * rate) for cfg in configs) + 1
    per_tick = nv if record == "final" else (2 * nv + 37 if level == "cartesian" else 3 * nv + 25)
    per_run, limit = 8 * per_tick * samples, _memory_limit_bytes()
    fits = max(limit // per_run, 1)
    if max_batch is None:
        return int(min(fits, len(configs)))
    if max_batch > fits:
        need = max_batch * per_run / 1e9
        raise ValueError(f"a batch of {max_batch} runs of {samples} samples records {need:.1f} GB, "
                         f"more than half this machine's memory ({limit / 1e9:.1f} GB): use batches of at most {fits}")
    return max_batch


"""Many torque-level runs in lockstep: ``simulate_batch(configs) -> list[SimResult]``.

Torque-level maps (basins of attraction, Lyapunov checks over many starts) need thousands of
10 s runs at 1 kHz. One run is bounded by Python's cost per Pinocchio call; a batch advances
all its runs together, so that each operation is one call for all of them:

* one RK4 stage of every run is one ``pinocchio.abaInParallel`` call
  (:class:`~bvs_theory.integrate.BatchRK4`), gravity one ``rneaInParallel`` call;
* the tool pose and Jacobian of every run come from :class:`~bvs_theory.kinematics.BatchKinematics`;
* the features of every run due a frame are one :func:`~bvs_theory.features.features` call
  on a :class:`~bvs_theory.camera.RigStack` (each run its own cameras and markers), and their
  measurement one :func:`~bvs_theory.sensing.measured_features` call (each run's noise drawn
  from its own sensor's generator, as the serial :meth:`~bvs_theory.sensing.Sensor.measure`);
* the law is the serial path's (:func:`~bvs_theory.controllers.dp_wrench`,
  :func:`~bvs_theory.controllers.dp_torque_from_wrench`) on arrays (runs, ...); each run keeps
  its own :class:`~bvs_theory.sensing.Sensor` (frame times, latency queue, seeded noise), the
  very object the serial path uses; the convergence rule (``closedloop._Tracker``) is judged for
  all runs due a frame at once (``closedloop._Trackers``, beside it).

The runs share the arm (``[robot]``), the control rate and the RK4 step; everything else may
differ (poses, cameras, markers, gains, tolerance, noise, latency, frame rate, seed, duration).
A run that ends (converged, joint limit, feature lost, diverged, timeout) drops out of the
batch with its partial results. Each result equals the serial
:func:`~bvs_theory.closedloop.simulate` of its config (same status and message, same samples;
states equal to round-off: the batched ABA and kinematics differ from the serial calls by
~1e-15). Start-up (IK, probing) and post-processing run per run, with the serial code.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Sequence

import numpy as np
import pinocchio as pin
from tqdm import tqdm

from .camera import RigStack
from .closedloop import _checked, _finish, _start, _Started, _Trackers, robot_from_config
from .config import Config, ConfigError, RobotConfig
from .controllers import dp_torque_from_wrench, dp_wrench
from .features import feature_error5, features
from .integrate import BatchRK4
from .kinematics import BatchKinematics, ToolKinematics
from .results import SimResult
from .robot import Robot
from .sensing import measured_features

__all__ = ["batch_key", "simulate_batch"]


def simulate_batch(configs: Sequence[Config], *, progress: bool = False) -> list[SimResult]:
    """Run torque-level configs in lockstep; one :class:`SimResult` per config, in order.

    Parameters
    ----------
    configs : sequence of Config
        Torque-level (``[controller] level = "torque"``, integrator ``rk4``) configs that share
        ``[robot]``, ``[controller] torque_rate_hz`` and the RK4 step (``rk4_step_s``).
    progress : bool
        A tqdm bar over the control ticks.

    Raises
    ------
    ValueError
        The configs do not share the arm, the rate or the step (the message names the key), or
        one is not a torque-level RK4 config, or the arm has joints the batched kinematics
        does not support. :class:`~bvs_theory.config.ConfigError` (a ValueError): a config
        :func:`~bvs_theory.closedloop.simulate` would refuse. All raised before any work.

    Notes
    -----
    The batch records (q, dq, tau, the measured features, the tool pose and twist, the controller
    time) for every run up to the longest duration: 3 nv + 25 floats per run and control tick
    (43 for a 6-joint arm), 220 MB for 64 runs of 10 s at 1 kHz. A batch whose records would
    exceed half the machine's memory is refused (ValueError, before any work): split it (the
    sweep engine batches one chunk at a time).
    """
    configs = list(configs)
    if not configs:
        return []
    robot = _validated(configs)
    _check_memory(configs, robot.nv)
    c = configs[0].controller
    n_sub = round((1.0 / c.torque_rate_hz) / c.rk4_step_s)
    kinematics, rk4 = BatchKinematics(robot), BatchRK4(robot, n_sub, c.rk4_step_s)
    starts = [_start(cfg, robot) for cfg in configs]
    running = [i for i, s in enumerate(starts) if isinstance(s, _Started)]
    results: list[SimResult | None] = [s if isinstance(s, SimResult) else None for s in starts]
    if running:
        wall = time.perf_counter()
        runs = _Lockstep([configs[i] for i in running], [starts[i] for i in running], robot, kinematics, rk4)
        ended = runs.run(progress)
        share = (time.perf_counter() - wall) / len(running)
        for i, (series, status, message) in zip(running, ended, strict=True):
            start = starts[i]
            start.meta["wall_time_s"] = share  # the batch's loop time per run
            start.meta["batch_size"] = len(running)
            results[i] = _finish(configs[i], robot, series, start.probe, start.s_star, status, message, start.meta)
    return results


def batch_key(config: Config) -> tuple | None:
    """What the configs of one batch share: the arm, the control rate and the RK4 step; None for a
    config :func:`simulate_batch` does not run (not torque level, or not RK4)."""
    c = config.controller
    if c.level != "torque" or c.integrator != "rk4":
        return None
    return (dataclasses.astuple(config.robot), c.torque_rate_hz, c.rk4_step_s)


def _validated(configs: list[Config]) -> Robot:
    """Check every config before any work; the shared arm."""
    for i, cfg in enumerate(configs):
        c = cfg.controller
        if c.level != "torque":
            raise ValueError(f"config {i} ({cfg.source}): simulate_batch runs torque-level configs; "
                             f"[controller] level is {c.level!r}")
        if c.integrator != "rk4":
            raise ValueError(f"config {i} ({cfg.source}): simulate_batch integrates with RK4; "
                             f"[controller] integrator is {c.integrator!r}")
    first = configs[0]
    for i, cfg in enumerate(configs[1:], start=1):
        if batch_key(cfg) != batch_key(first):
            raise ValueError(_difference(first, cfg, i))
    robot = robot_from_config(first)
    for i, cfg in enumerate(configs):
        try:
            _checked(cfg, robot)
        except ConfigError as exc:
            raise ConfigError(f"config {i} ({cfg.source}): {exc}") from None
    return robot


def _difference(first: Config, cfg: Config, i: int) -> str:
    """The message of config ``i``, whose :func:`batch_key` is not config 0's: the key it changes."""
    for f in dataclasses.fields(RobotConfig):
        a, b = getattr(first.robot, f.name), getattr(cfg.robot, f.name)
        if a != b:
            return f"the configs of a batch share the arm: [robot] {f.name} is {a!r} in config 0, {b!r} in config {i}"
    c0, c = first.controller, cfg.controller
    key, what, a, b = (("torque_rate_hz", "control rate", c0.torque_rate_hz, c.torque_rate_hz)
                       if c0.torque_rate_hz != c.torque_rate_hz else
                       ("dt_s", "RK4 step (rk4_step_s)", c0.rk4_step_s, c.rk4_step_s))
    return f"the configs of a batch share the {what}: [controller] {key} gives {a!r} in config 0, {b!r} in config {i}"


def _memory_limit_bytes() -> int:
    """Half of this machine's physical memory: the most a batch's records may take."""
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2


def _check_memory(configs: list[Config], nv: int) -> None:
    """Refuse a batch whose records (:class:`_Lockstep`: 3 nv + 25 floats per run and tick) would not fit."""
    c = configs[0].controller
    samples = max(round(cfg.scenario.duration_s * c.torque_rate_hz) for cfg in configs) + 1
    need, limit = 8 * (3 * nv + 25) * samples * len(configs), _memory_limit_bytes()
    if need > limit:
        raise ValueError(f"a batch of {len(configs)} runs of {samples} samples records {need / 1e9:.1f} GB, more than "
                         f"half this machine's memory ({limit / 1e9:.1f} GB): split it into batches of at most "
                         f"{max(limit // (need // len(configs)), 1)} runs")


class _Lockstep:
    """The torque-level loop of :func:`bvs_theory.closedloop._run_torque`, for many runs at once.

    Arrays over runs are indexed by run (0..R-1); the state ``q``, ``dq`` (nv, A) holds the A
    active runs ``active`` as columns. The event order is the serial one: at tick k the camera
    (frame due or delivered), then the law, then the RK4 step; a run whose step fails, or whose
    camera set a stop reason, or whose last tick this was, ends there with samples 0..k + 1
    (the last: the state after the step, or the failing state of the event).
    """

    def __init__(self, configs: list[Config], starts: list[_Started], robot: Robot, kinematics: BatchKinematics,
                 rk4: BatchRK4) -> None:
        n, nv = len(configs), robot.nv
        self.configs, self.kinematics, self.rk4 = configs, kinematics, rk4
        self.period = 1.0 / configs[0].controller.torque_rate_hz
        self.n_ticks = np.array([round(cfg.scenario.duration_s * cfg.controller.torque_rate_hz) for cfg in configs])
        self.sensors = [s.sensor for s in starts]
        self.trackers = _Trackers(np.array([cfg.controller.tolerance for cfg in configs], dtype=float),
                                  np.array([cfg.controller.hold_s for cfg in configs]))
        self.rigs = RigStack(tuple(s.rig for s in self.sensors))
        self.offsets = np.stack([s.p2_offset_m for s in self.sensors])
        self.s_star = np.stack([s.s_star for s in starts])
        self.signs = np.stack([s.probe.signs for s in starts])
        self.kp = np.array([cfg.controller.torque_kp for cfg in configs], dtype=float)
        self.kd = np.stack([s.kd for s in starts])
        self.wake = np.array([s.wake_s for s in self.sensors])
        # Per run, what the law holds between frames: the frame and its wrench Kp S e; and
        # the true error when that frame was taken (the tracker's e_seen; NaN: no frame yet).
        self.frames: list = [None] * n
        self.e_seen = np.full((n, 5), np.nan)
        self.wrench = np.zeros((n, 6))
        self.s_meas = np.full((n, 6), np.nan)
        self.stop: list[tuple[str, str] | None] = [None] * n  # (status, message) set by the camera
        self.stopped = np.zeros(n, dtype=bool)
        self.q = np.asfortranarray(np.stack([s.q0 for s in starts], axis=1))
        self.dq = np.zeros((nv, n), order="F")
        for i, s in enumerate(starts):
            if not robot.within_limits(s.q0):  # as simulate_dynamics
                raise ValueError(f"run {i}: q0 is outside the joint limits of {robot.name}")
        shapes = {"q": (nv,), "dq": (nv,), "tau": (nv,), "s_meas": (6,), "us": (), "p_m": (3,), "R": (3, 3),
                  "twist": (6,)}
        # Run-major (runs, samples, ...): a run's series is one contiguous block. Not initialised: a run's
        # samples 0 .. last + 1 are all written (by the loop and _record_last), and only those are read.
        self.rec = {key: np.empty((n, int(self.n_ticks.max()) + 1, *shape)) for key, shape in shapes.items()}
        self.t_last = np.full(n, np.nan)  # time of each run's last sample (an event's time, or a tick)

    def run(self, progress: bool) -> list[tuple[dict, str, str]]:
        """Advance every run to its end; per run the recorded series, the status and its message."""
        n = len(self.configs)
        active = np.arange(n)
        ended: dict[int, tuple[int, str, str]] = {}
        zeros = np.zeros((self.q.shape[0], n), order="F")
        pool, rnea, perf = self.rk4.pool, pin.rneaInParallel, time.perf_counter
        rec = self.rec
        for k in tqdm(range(int(self.n_ticks.max())), disable=not progress, desc=f"batch of {n}", unit="tick",
                      leave=False):
            if not active.size:
                break
            t = k * self.period
            a = active.size
            runs = slice(None) if a == n else active  # a view while every run is active
            rec["q"][runs, k], rec["dq"][runs, k] = self.q.T, self.dq.T
            kin = self.kinematics(self.q.T)
            rec["p_m"][runs, k], rec["R"][runs, k], rec["twist"][runs, k] = kin.p_m, kin.R, kin.twist(self.dq.T)
            woken = np.flatnonzero(t >= self.wake[runs])
            if woken.size:
                self._sense(t, active, woken, kin)
            t0 = perf()
            gravity = rnea(1, pool, self.q, zeros[:, :a], zeros[:, :a])
            tau = dp_torque_from_wrench(gravity.T, self.dq.T, kin.joint_torque(self.wrench[runs]), self.kd[runs])
            rec["us"][runs, k] = (perf() - t0) * 1e6 / a
            rec["tau"][runs, k], rec["s_meas"][runs, k] = tau, self.s_meas[runs]
            self.q, self.dq, events = self.rk4.step(t, self.q, self.dq, tau.T)
            ending = self.stopped[runs] | (self.n_ticks[runs] == k + 1)
            ending[list(events)] = True
            if ending.any():
                self._record_last(k, active, np.flatnonzero(ending), events, tau)
                for col in np.flatnonzero(ending):  # a step's event comes before the camera's stop reason
                    run = active[col]
                    if col in events:
                        ended[run] = (k, events[col].status, events[col].message)
                    elif self.stop[run] is not None:
                        ended[run] = (k, *self.stop[run])
                    else:
                        ended[run] = (k, "timeout", f"not converged within {self.configs[run].scenario.duration_s} s")
                keep = ~ending
                active = active[keep]
                self.q, self.dq = np.asfortranarray(self.q[:, keep]), np.asfortranarray(self.dq[:, keep])
        return [self._series(run, *ended[run]) for run in range(n)]

    def _record_last(self, k: int, active: np.ndarray, cols: np.ndarray, events: dict, tau: np.ndarray) -> None:
        """Sample k + 1 of the runs ending after step k (columns ``cols``), as the serial run keeps it:
        the state after the step (the failing state and time of an event), the torque held over the
        step, the frame the controller last had, no controller time."""
        runs = active[cols]
        q, dq = self.q[:, cols].T.copy(), self.dq[:, cols].T.copy()
        t = np.full(cols.size, (k + 1) * self.period)
        for j, col in enumerate(cols):
            if col in events:
                ev = events[col]
                q[j], dq[j], t[j] = ev.q, ev.dq, ev.t
        kin = self.kinematics(q)
        rec = self.rec
        rec["q"][runs, k + 1], rec["dq"][runs, k + 1], rec["tau"][runs, k + 1] = q, dq, tau[cols]
        rec["s_meas"][runs, k + 1], rec["us"][runs, k + 1] = self.s_meas[runs], np.nan
        rec["p_m"][runs, k + 1], rec["R"][runs, k + 1], rec["twist"][runs, k + 1] = kin.p_m, kin.R, kin.twist(dq)
        self.t_last[runs] = t

    def _sense(self, t: float, active: np.ndarray, woken: np.ndarray, kin: ToolKinematics) -> None:
        """The serial ``sense``, for the runs (``active[woken]``) whose camera has something at ``t``.

        The runs due a frame are measured together (true features, each run's own noise from its
        :class:`~bvs_theory.sensing.Sensor`, measured features: one call each for all of them);
        each sensor then queues its frame as :meth:`~bvs_theory.sensing.Sensor.capture` does.
        """
        runs = active[woken]
        sensors = self.sensors
        due = np.array([sensors[r].due(t) for r in runs.tolist()])
        if due.any():
            cols, due_runs = woken[due], runs[due]
            rigs = self.rigs if due_runs.size == len(sensors) else self.rigs.take(due_runs)  # all runs: in order
            p_m, R = kin.p_m[cols], kin.R[cols]
            truth = features(rigs, p_m, R, self.offsets[due_runs])
            due_sensors = [sensors[r] for r in due_runs.tolist()]
            s, valid, _ = measured_features(due_sensors, truth)
            rows = zip(due_sensors, p_m, R, truth.poses(), s, valid.tolist(), strict=True)
            taken = [sensor.capture(t, p_j, R_j, truth=truth_j, measured=(s_j, valid_j))
                     for sensor, p_j, R_j, truth_j, s_j, valid_j in rows]
        for r in runs[~due].tolist():
            sensors[r].deliver(t)
        self.wake[runs] = [sensors[r].wake_s for r in runs.tolist()]
        new = [r for r in runs.tolist() if sensors[r].latest is not self.frames[r]]
        if new:  # the law's error and wrench Kp S e of the new frames, and their true error
            latest = [sensors[r].latest for r in new]
            for r, frame in zip(new, latest, strict=True):
                self.frames[r] = frame
            new = np.array(new)
            s_new, s_star = np.array([frame.s for frame in latest]), self.s_star[new]
            self.s_meas[new] = s_new
            self.wrench[new] = dp_wrench(feature_error5(s_new, s_star), self.signs[new], self.kp[new])
            self.e_seen[new] = feature_error5(np.concatenate([frame.truth.s for frame in latest]), s_star)
        if due.any():  # the stop reasons of the frames taken now (no active run has one yet: it ends with it)
            for j in np.flatnonzero(~valid).tolist():
                self.stop[due_runs[j]] = ("feature_lost", f"t = {t:.3f} s: {taken[j].truth.events(0)}")
            judged = due_runs[valid]  # the tracker judges valid frames only
            e_true = feature_error5(truth.s[valid], self.s_star[judged])
            converged = judged[self.trackers.update(judged, t, e_true, self.e_seen[judged])]
            for r in converged.tolist():
                self.stop[r] = ("converged", f"all errors under tolerance for {self.configs[r].controller.hold_s} s")
            self.stopped[due_runs[~valid]] = True
            self.stopped[converged] = True

    def _series(self, run: int, last: int, status: str, message: str) -> tuple[dict, str, str]:
        """The recorded series of a run whose last step was ``last``: samples 0 .. last + 1."""
        n = last + 2
        series = {key: value[run, :n].copy() for key, value in self.rec.items()}
        series["t"] = np.append(np.arange(n - 1) * self.period, self.t_last[run])
        series["dx"], series["J"] = np.full((n, 5), np.nan), np.full((n, 5, 5), np.nan)
        series["seen_s"] = float(self.trackers.seen_s[run])
        return series, status, message

"""The tick loops of the run lifecycle, on arrays of runs that advance together (a lockstep batch).

Both levels follow the serial event order of one run, for every active run at once:

* :class:`CartesianLockstep`: at tick k the tool pose of every run (kept from the execution's last
  Newton step, which computed it), the cameras (the runs due a frame: features in one call on a
  :class:`~bvs_theory.vision.camera.RigStack`, their noise from each run's own
  :class:`~bvs_theory.vision.sensing.Sensor`), the laws (one :class:`~bvs_theory.control.base.LawStack`
  per method: DP on (M, 5), the KP estimates, their updates and damped pseudo-inverses in arrays),
  the saturation, the record, the run's end (feature lost, converged, timeout), then the execution of
  every remaining run's command (:func:`~bvs_theory.arm.execution.speed_limited_steps`: the Newton steps
  and the uniform joint-speed scaling on all of them) and the joint-limit check.
* :class:`TorqueLockstep`: at tick k the camera (frame due or delivered), the law
  (``tau = g - Kd dq - J^T Kp S e``: gravity and the step from the stepper, ``J^T Kp S e`` from the
  arm's kinematics), then the step of all runs over the control period by a
  :class:`~bvs_theory.arm.dynamics.ColumnStepper` (:class:`~bvs_theory.arm.dynamics.BatchRK4`: one
  ``abaInParallel`` call per RK4 stage; :class:`~bvs_theory.arm.dynamics.SerialColumns`: the serial
  integrators column by column). One run (:func:`~bvs_theory.engine.batch.simulate`) is the batch of one.

A run that ends (converged, joint limit, feature lost, command not executed, diverged, timeout)
leaves the batch with its samples; the others go on. Each run keeps its own sensor, law and
tracker state (arrays indexed by run), so runs never see each other's frames or estimates. The
statuses, messages and the convergence rule are :mod:`bvs_theory.engine.lifecycle`'s; the stop rule
(feature lost, converged, timeout) of both levels is :meth:`LockstepRuns.judge`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
from tqdm import tqdm

from bvs_theory.arm.dynamics import ColumnStepper
from bvs_theory.arm.execution import joint_difference, kinematics_of, speed_limited_steps, within_limits
from bvs_theory.arm.kinematics import ToolKinematics
from bvs_theory.arm.robot import Robot
from bvs_theory.config import Config
from bvs_theory.control import dp_torque_from_wrench, dp_wrench, make_law, saturate
from bvs_theory.control.base import stack_laws
from bvs_theory.engine.lifecycle import (
    JOINT_LIMIT_DETAIL,
    Record,
    RunSeries,
    Started,
    Trackers,
    at_time,
    converged_message,
    execution_line,
    feature_lost_message,
    timeout_message,
)
from bvs_theory.engine.results import Status
from bvs_theory.vision.analysis import estimator_diagnostics
from bvs_theory.vision.camera import RigStack
from bvs_theory.vision.features import feature_error5, features
from bvs_theory.vision.sensing import Frame, Sensor, measured_features

__all__ = ["CartesianLockstep", "LockstepRuns", "TorqueLockstep"]

#: What a loop returns per run: its series, status and message.
Ended = tuple[RunSeries, Status, str]
#: Why a run ends: its status and message.
Reason = tuple[Status, str]


def _take_frames(sensors: Sequence[Sensor], runs: np.ndarray, due: np.ndarray, t: float, rigs: RigStack,
                 offsets: np.ndarray, p_m: np.ndarray, R: np.ndarray, R_reported: np.ndarray | None
                 ) -> tuple[list[Frame | None], np.ndarray, np.ndarray]:
    """The cameras of the runs ``runs`` at ``t``: the runs ``due`` (bool per run) take a frame (measured
    together), the others only deliver. Returns the frames taken (None where none), their validity
    (False where none) and their noise-free features (runs.size, 6) (NaN where none)."""
    taken: list[Frame | None] = [None] * runs.size
    valid = np.zeros(runs.size, dtype=bool)
    true_s = np.full((runs.size, 6), np.nan)
    cols = np.flatnonzero(due)
    if cols.size:
        due_runs = runs[cols]
        stack = rigs if due_runs.size == len(sensors) else rigs.take(due_runs)  # all runs: in order
        truth = features(stack, p_m[cols], R[cols], offsets[due_runs])
        due_sensors = [sensors[r] for r in due_runs.tolist()]
        s, ok, _ = measured_features(due_sensors, truth)
        reported = R[cols] if R_reported is None else R_reported[cols]
        for j, (col, sensor) in enumerate(zip(cols.tolist(), due_sensors, strict=True)):
            taken[col] = sensor.capture(t, p_m[col], R[col], reported[j], truth=truth, truth_row=j,
                                        measured=(s[j], bool(ok[j])))
        valid[cols] = ok
        true_s[cols] = truth.s
    for r in runs[~due].tolist():
        sensors[r].deliver(t)
    return taken, valid, true_s


class LockstepRuns:
    """What the loops of both levels hold per run: its config, sensor and convergence rule, the stacked
    cameras (a RigStack), marker offsets (R, 3) and desired features (R, 6); the control period
    ``period`` (s, of the level's rate :attr:`~bvs_theory.config.ControllerConfig.control_rate_hz`, shared
    by the runs) and each run's tick count ``n_ticks`` (R,); and the stop rule of both levels
    (:meth:`judge`)."""

    def __init__(self, configs: list[Config], starts: list[Started]) -> None:
        self.configs = configs
        self.sensors = [s.sensor for s in starts]
        self.trackers = Trackers(np.array([cfg.controller.tolerance for cfg in configs], dtype=float),
                                 np.array([cfg.controller.hold_s for cfg in configs]))
        self.rigs = RigStack(tuple(s.rig for s in self.sensors))
        self.offsets = np.stack([s.p2_offset_m for s in self.sensors])
        self.s_star = np.stack([s.s_star for s in starts])
        self.period = 1.0 / configs[0].controller.control_rate_hz
        self.n_ticks = np.array([round(cfg.scenario.duration_s * cfg.controller.control_rate_hz) for cfg in configs])

    def judge(self, t: float, runs: np.ndarray, due: np.ndarray, valid: np.ndarray, taken: Sequence[Frame | None],
              true_s: np.ndarray, e_seen: np.ndarray | None, last: np.ndarray, first: dict[int, Reason] | None = None
              ) -> tuple[np.ndarray, dict[int, Reason]]:
        """The stop rule at ``t`` of the runs ``runs`` (A,), in the serial order: a reason decided before the
        camera's (``first``, by column: the torque step's events); else a frame taken now that lost a marker
        (``due`` and not ``valid``): feature lost; else the convergence rule (:class:`Trackers`, which judges
        every valid frame taken now): converged; else the run's last tick (``last``): timeout.

        ``due``, ``valid``, ``last`` bool (A,); ``taken`` the frames taken now (None where none); ``true_s``
        (A, 6) their noise-free features; ``e_seen`` (A, 5) the true error when each controller's latest
        frame was taken (NaN: no frame yet; None when no frame is due). Returns whether each run ends, and
        the status and message of those that do, by column.
        """
        reasons: dict[int, Reason] = dict(first or {})
        for col in np.flatnonzero(due & ~valid).tolist():
            reasons.setdefault(col, (Status.FEATURE_LOST, feature_lost_message(t, taken[col].true_events())))
        judged = np.flatnonzero(due & valid)  # the tracker judges valid frames only
        if judged.size:
            at = runs[judged]
            e_true = feature_error5(true_s[judged], self.s_star[at])
            for col in judged[self.trackers.update(at, t, e_true, e_seen[judged])].tolist():
                reasons.setdefault(col, (Status.CONVERGED, converged_message(self.configs[runs[col]])))
        for col in np.flatnonzero(last).tolist():
            reasons.setdefault(col, (Status.TIMEOUT, timeout_message(self.configs[runs[col]])))
        stop = np.zeros(runs.size, dtype=bool)
        stop[list(reasons)] = True
        return stop, reasons


class CartesianLockstep(LockstepRuns):
    """The Cartesian-level loop of runs that share the arm and the control rate (docs/theory/laws.md).

    Per run (index 0..R-1): its sensor, its law (from :func:`~bvs_theory.control.make_law`), its
    saturation limits, execution line and tick count; ``q`` (R, nq) and the reported tool rotation
    ``R_reported`` (R, 3, 3) of every run, advanced for the active ones.
    """

    def __init__(self, configs: list[Config], starts: list[Started], robot: Robot, record: Record) -> None:
        super().__init__(configs, starts)
        n = len(configs)
        self.robot, self.record = robot, record
        self.kinematics = kinematics_of(robot)
        self.laws = [make_law(cfg.controller.method, s.probe, cfg.controller, rig=s.sensor.rig,
                              p2_offset_m=s.sensor.p2_offset_m, believed_rig=cfg.believed_rig(),
                              noise_px=cfg.law_noise_px) for cfg, s in zip(configs, starts, strict=True)]
        # The laws of each class as one stack (their state as arrays); run r is row row_of[r] of stack kind[r].
        classes = list(dict.fromkeys(type(law) for law in self.laws))
        self.kind = np.array([classes.index(type(law)) for law in self.laws])
        self.row_of = np.zeros(n, dtype=int)
        self.stacks = []
        for c in range(len(classes)):
            members = np.flatnonzero(self.kind == c)
            self.row_of[members] = np.arange(members.size)
            self.stacks.append(stack_laws([self.laws[r] for r in members.tolist()]))
            self.stacks[-1].keep_records(record == "series")  # a sweep reads no estimator diagnostics
        self.max_speed = np.array([cfg.controller.max_speed_mm_s for cfg in configs])
        self.max_rate = np.array([cfg.controller.max_rate_deg_s for cfg in configs])
        lines = [execution_line(cfg) for cfg in configs]
        self.line = np.array([np.full(3, np.nan) if ln is None else ln for ln in lines])
        self.by_line = np.isfinite(self.line[:, 0])
        self.q = np.stack([s.q0 for s in starts])
        self.dq = np.zeros((n, robot.nv))
        # The tool kinematics of q, kept from the execution's last Newton step (which computed them).
        here = self.kinematics(self.q)
        self.p_m, self.R, self.J_tool = here.p_m.copy(), here.R.copy(), np.array(here.jacobian)
        # The orientation the arm reports: its setpoint. With "line" execution it differs from the true
        # one by the (unseen, uncommanded) rotation about the marker line.
        self.R_reported = here.R.copy()
        ticks = int(self.n_ticks.max()) + 1
        every = ticks if record == "series" else 1
        shapes = {"dq": (robot.nv,), "dx": (5,), "us": ()}
        if record == "series":  # with "final", the last J and frame are read off the law and sensor at the end
            shapes |= {"s_meas": (6,), "J": (5, 5)}
        self.rec = {"q": np.empty((n, ticks, robot.nq)), **{k: np.empty((n, every, *s)) for k, s in shapes.items()}}
        self.last = np.zeros(n, dtype=int)

    def _record(self, k: int, runs: np.ndarray, values: dict[str, np.ndarray]) -> None:
        j = k if self.record == "series" else 0
        self.rec["q"][runs, k] = self.q[runs]
        for key, value in values.items():
            self.rec[key][runs, j] = value

    def run(self, progress: bool) -> list[Ended]:
        """Advance every run to its end; per run the recorded series, the status and its message."""
        n = len(self.configs)
        active = np.arange(n)
        ended: dict[int, tuple[Status, str]] = {}
        no_s = np.full(6, np.nan)
        desc = f"{self.configs[0].controller.method} cartesian" if n == 1 else f"cartesian batch of {n}"
        for k in tqdm(range(int(self.n_ticks.max()) + 1), disable=not progress, desc=desc, unit="tick", leave=False):
            if not active.size:
                break
            t = k * self.period
            p_m, R = self.p_m[active], self.R[active]
            line_rows = self.by_line[active]
            R_rep = np.where(line_rows[:, None, None], self.R_reported[active], R)
            due = np.array([self.sensors[r].due(t) for r in active.tolist()])
            taken, valid, true_s = _take_frames(self.sensors, active, due, t, self.rigs, self.offsets, p_m, R, R_rep)
            frames = [self.sensors[r].latest for r in active.tolist()]
            dx, us = np.zeros((active.size, 5)), np.full(active.size, np.nan)
            have = np.array([f is not None for f in frames])
            if have.any():
                self._step_laws(active, np.flatnonzero(have), frames, dx, us)
            values = {"dq": self.dq[active], "dx": dx, "us": us}
            if self.record == "series":  # else the last J and frame are read off the law and sensor at the end
                values["J"] = self._jacobians(active)
                values["s_meas"] = np.array([no_s if f is None else f.s for f in frames])
            self._record(k, active, values)
            self.last[active] = k
            stop, reasons = self.judge(t, active, due, valid, taken, true_s,
                                       self._seen_errors(active, frames) if due.any() else None,
                                       self.n_ticks[active] == k)
            for col, reason in reasons.items():
                ended[int(active[col])] = reason
            go = ~stop
            active, dx, p_m, R, R_rep = active[go], dx[go], p_m[go], R[go], R_rep[go]
            if not active.size:
                continue
            q_next, R_next, _, failures, reached = speed_limited_steps(
                self.robot, self.kinematics, self.q[active], p_m, R_rep, dx, self.line[active], self.period,
                start=ToolKinematics(p_m, R, self.J_tool[active]))
            bad = np.array([f is not None for f in failures])
            for col in np.flatnonzero(bad).tolist():
                ended[int(active[col])] = (Status.IK_FAILED, at_time(t, failures[col]))
            out = ~bad & ~within_limits(self.robot, q_next)
            for col in np.flatnonzero(out).tolist():
                ended[int(active[col])] = (Status.JOINT_LIMIT, at_time(t, JOINT_LIMIT_DETAIL))
            keep = ~(bad | out)
            active, q_next, R_next = active[keep], q_next[keep], R_next[keep]
            self.dq[active] = joint_difference(self.robot, self.q[active], q_next) / self.period
            self.q[active] = q_next
            self.R_reported[active] = R_next
            self.p_m[active], self.R[active], self.J_tool[active] = (reached.p_m[keep], reached.R[keep],
                                                                     reached.jacobian[keep])
        for stack in self.stacks:
            stack.finish()
        self.final_J = self._jacobians(np.arange(n))  # the laws' Jacobians after their last tick
        return [self._series(run, *ended[run]) for run in range(n)]

    def _jacobians(self, runs: np.ndarray) -> np.ndarray:
        """The laws' image Jacobians of ``runs`` (len(runs), 5, 5), NaN for a law without one."""
        J = np.empty((runs.size, 5, 5))
        kind = self.kind[runs]
        for c, stack in enumerate(self.stacks):
            at = kind == c
            if at.any():
                J[at] = stack.J[self.row_of[runs[at]]]
        return J

    def _step_laws(self, active: np.ndarray, cols: np.ndarray, frames: list, dx: np.ndarray, us: np.ndarray) -> None:
        """The increments of the runs ``active[cols]`` (those with a frame), each method's laws stepped together."""
        runs = active[cols]
        s = np.array([frames[c].s for c in cols.tolist()])
        e_meas = feature_error5(s, self.s_star[runs])
        kind = self.kind[runs]
        for c, stack in enumerate(self.stacks):
            idx = np.flatnonzero(kind == c)
            if not idx.size:
                continue
            t0 = time.perf_counter()
            step = stack.step(self.row_of[runs[idx]], e_meas[idx], [frames[j] for j in cols[idx].tolist()],
                              self.period)
            dx[cols[idx]] = saturate(step, self.period, self.max_speed[runs[idx]], self.max_rate[runs[idx]])
            us[cols[idx]] = (time.perf_counter() - t0) * 1e6 / idx.size

    def _seen_errors(self, runs: np.ndarray, frames: list) -> np.ndarray:
        """The true errors (len(runs), 5) when the controllers' latest ``frames`` were taken (NaN: none yet)."""
        no_frame = np.full(6, np.nan)
        return feature_error5(np.array([no_frame if f is None else f.true_s for f in frames]).reshape(-1, 6),
                              self.s_star[runs])

    def _series(self, run: int, status: Status, message: str) -> Ended:
        n = int(self.last[run]) + 1
        upto = n if self.record == "series" else 1
        rec = {key: value[run, :upto].copy() for key, value in self.rec.items() if key != "q"}
        if self.record == "final":  # the law's Jacobian and the controller's frame did not change after the last tick
            frame = self.sensors[run].latest
            rec["J"] = self.final_J[run][None].copy()
            rec["s_meas"] = (np.full((1, 6), np.nan) if frame is None else frame.s[None]).copy()
        estimator = None
        kept = self.stacks[self.kind[run]].estimator_record(int(self.row_of[run]))
        if kept is not None:  # an estimating law: what it was fed, against the truth
            estimator = estimator_diagnostics(kept.pairs, kept.noise_var, self.sensors[run].rig,
                                              self.sensors[run].p2_offset_m)
        series = RunSeries(t=np.arange(n) * self.period, q=self.rec["q"][run, :n].copy(),
                           tau=np.full((upto, self.robot.nv), np.nan), seen_s=float(self.trackers.seen_s[run]),
                           estimator=estimator, **rec)
        return series, status, message


class TorqueLockstep(LockstepRuns):
    """The torque-level loop of runs that share the arm, the control rate and the integrator (and its step).

    Arrays over runs are indexed by run (0..R-1); the state ``q`` (nq, A), ``dq`` (nv, A) holds the A
    active runs ``active`` as columns. The event order is the serial one: at tick k the camera
    (frame due or delivered), then the law, then the step over the control period (``stepper``); a
    run whose step fails, or whose camera set a stop reason (:meth:`LockstepRuns.judge`), or whose last
    tick this was, ends there with samples 0..k + 1 (the last: the state after the step, or the failing
    state of the event).

    Per tick only what the law needs: ``J^T Kp S e`` from
    :meth:`~bvs_theory.arm.kinematics.ArmKinematics.joint_torque` (no tool rotation, no Jacobian kept), the
    tool pose only for the runs whose camera has something then. The tool's pose and twist of the
    records are derived from ``q`` and ``dq`` after the loop (:func:`~bvs_theory.engine.lifecycle.finish_run`);
    with ``record = "final"`` only ``q`` is kept at every tick.
    """

    def __init__(self, configs: list[Config], starts: list[Started], robot: Robot, stepper: ColumnStepper,
                 record: Record) -> None:
        super().__init__(configs, starts)
        n, nv = len(configs), robot.nv
        self.kinematics, self.stepper, self.record = kinematics_of(robot), stepper, record
        self.signs = np.stack([s.probe.signs for s in starts])
        self.kp = np.array([cfg.controller.torque_kp for cfg in configs], dtype=float)
        self.kd = np.asfortranarray(np.stack([s.kd for s in starts], axis=1))  # (nv, R): runs as columns
        self.wake = np.array([s.wake_s for s in self.sensors])
        # Per run, what the law holds between frames: the frame and its wrench Kp S e; and
        # the true error when that frame was taken (the tracker's e_seen; NaN: no frame yet).
        self.frames: list = [None] * n
        self.e_seen = np.full((n, 5), np.nan)
        self.wrench = np.zeros((n, 6))
        self.s_meas = np.full((n, 6), np.nan)
        self.q = np.asfortranarray(np.stack([s.q0 for s in starts], axis=1))
        self.dq = np.zeros((nv, n), order="F")
        for i, s in enumerate(starts):
            if not robot.within_limits(s.q0):  # as simulate_dynamics
                raise ValueError(f"run {i}: q0 is outside the joint limits of {robot.name}")
        ticks = int(self.n_ticks.max()) + 1
        every = ticks if record == "series" else 1
        # Run-major (runs, samples, ...): a run's series is one contiguous block. Not initialised: a run's
        # samples 0 .. last + 1 are all written (by the loop and _record_last), and only those are read.
        # With record = "final" only q keeps every sample (the convergence time is decided from it), and
        # the others only the last, written by _record_last.
        shapes = {"dq": (nv,), "tau": (nv,), "s_meas": (6,), "us": ()}
        self.rec = {"q": np.empty((n, ticks, robot.nq)), **{key: np.empty((n, every, *s)) for key, s in shapes.items()}}
        self.t_last = np.full(n, np.nan)  # time of each run's last sample (an event's time, or a tick)

    def _slot(self, k: int) -> int:
        return k if self.record == "series" else 0

    def run(self, progress: bool) -> list[Ended]:
        """Advance every run to its end; per run the recorded series, the status and its message."""
        n = len(self.configs)
        active = np.arange(n)
        ended: dict[int, tuple[int, Status, str]] = {}
        perf, step, gravity = time.perf_counter, self.stepper.step, self.stepper.gravity
        joint_torque = self.kinematics.joint_torque
        rec, full = self.rec, self.record == "series"
        # Scalars that say when the arrays need looking at: the earliest camera wake-up and timeout of the active runs.
        wake, first_end = float(self.wake.min()), int(self.n_ticks.min())
        desc = f"{self.configs[0].controller.method} torque" if n == 1 else f"torque batch of {n}"
        for k in tqdm(range(int(self.n_ticks.max())), disable=not progress, desc=desc, unit="tick", leave=False):
            if not active.size:
                break
            t = k * self.period
            a = active.size
            runs = slice(None) if a == n else active  # a view while every run is active
            rec["q"][runs, k] = self.q.T
            sensed = None
            if t >= wake:
                woken = np.flatnonzero(t >= self.wake[runs])
                if woken.size:
                    sensed = self._sense(t, active, woken)
                wake = float(self.wake[runs].min())
            t0 = perf()
            tau = dp_torque_from_wrench(gravity(self.q), self.dq, joint_torque(self.q, self.wrench[runs]),
                                        self.kd[:, runs])
            if full:
                rec["us"][runs, k] = (perf() - t0) * 1e6 / a
                rec["dq"][runs, k], rec["tau"][runs, k], rec["s_meas"][runs, k] = self.dq.T, tau.T, self.s_meas[runs]
            self.q, self.dq, events = step(t, self.q, self.dq, tau)
            last = k + 1 == first_end
            if not (events or sensed is not None or last):
                continue
            reasons = {col: (Status(ev.status), ev.message) for col, ev in events.items()}  # a step's event first
            if sensed is not None or last:  # the camera's stop reasons (the tracker judges every frame taken)
                due, valid, taken, true_s = self._spread(a, sensed)
                _, reasons = self.judge(t, active, due, valid, taken, true_s,
                                        None if sensed is None else self.e_seen[active], self.n_ticks[active] == k + 1,
                                        first=reasons)
            if not reasons:
                continue
            cols = np.array(sorted(reasons))
            self._record_last(k, active, cols, events, tau.T)
            for col in cols.tolist():
                ended[int(active[col])] = (k, *reasons[col])
            keep = np.ones(a, dtype=bool)
            keep[cols] = False
            active = active[keep]
            self.q, self.dq = np.asfortranarray(self.q[:, keep]), np.asfortranarray(self.dq[:, keep])
            if active.size:
                wake, first_end = float(self.wake[active].min()), int(self.n_ticks[active].min())
        return [self._series(run, *ended[run]) for run in range(n)]

    @staticmethod
    def _spread(a: int, sensed: tuple | None) -> tuple[np.ndarray, np.ndarray, list, np.ndarray]:
        """:meth:`_sense`'s frames taken (at the woken columns) as arrays over all ``a`` active columns."""
        due, valid, true_s = np.zeros(a, dtype=bool), np.zeros(a, dtype=bool), np.full((a, 6), np.nan)
        taken: list = [None] * a
        if sensed is not None:
            woken, due_w, valid_w, taken_w, true_w = sensed
            due[woken], valid[woken], true_s[woken] = due_w, valid_w, true_w
            for col, frame in zip(woken.tolist(), taken_w, strict=True):
                taken[col] = frame
        return due, valid, taken, true_s

    def _record_last(self, k: int, active: np.ndarray, cols: np.ndarray, events: dict, tau: np.ndarray) -> None:
        """Sample k + 1 of the runs ending after step k (columns ``cols``), as the serial run keeps it:
        the state after the step (the failing state and time of an event), the torque held over the
        step, the frame the controller last had, no controller time."""
        runs = active[cols]
        q, dq = self.q[:, cols].T.copy(), self.dq[:, cols].T.copy()
        t = np.full(cols.size, (k + 1) * self.period)
        for j, col in enumerate(cols.tolist()):
            if col in events:
                ev = events[col]
                q[j], dq[j], t[j] = ev.q, ev.dq, ev.t
        rec, j = self.rec, self._slot(k + 1)
        rec["q"][runs, k + 1], rec["dq"][runs, j], rec["tau"][runs, j] = q, dq, tau[cols]
        rec["s_meas"][runs, j], rec["us"][runs, j] = self.s_meas[runs], np.nan
        self.t_last[runs] = t

    def _sense(self, t: float, active: np.ndarray, woken: np.ndarray) -> tuple | None:
        """The cameras of the runs (``active[woken]``) that have something at ``t`` (a frame due or delivered),
        and the law's error and wrench ``Kp S e`` of the new frames. Returns None if no frame was taken,
        else the frames taken at the columns ``woken``: (woken, due, valid, frames taken, their noise-free
        features (len(woken), 6)), for :meth:`LockstepRuns.judge`."""
        runs = active[woken]
        sensors = self.sensors
        due = np.array([sensors[r].due(t) for r in runs.tolist()])
        p_m, R = np.empty((woken.size, 3)), np.empty((woken.size, 3, 3))
        if due.any():  # the tool poses of the runs that take a frame
            kin = self.kinematics(self.q[:, woken[due]].T)
            p_m[due], R[due] = kin.p_m, kin.R
        taken, valid, true_s = _take_frames(sensors, runs, due, t, self.rigs, self.offsets, p_m, R, None)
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
            self.e_seen[new] = feature_error5(np.array([frame.true_s for frame in latest]), s_star)
        if not due.any():
            return None
        return woken, due, valid, taken, true_s

    def _series(self, run: int, last: int, status: Status, message: str) -> Ended:
        """The recorded series of a run whose last step was ``last``: samples 0 .. last + 1."""
        n = last + 2
        upto = n if self.record == "series" else 1
        rec = {key: value[run, :upto].copy() for key, value in self.rec.items() if key != "q"}
        t = np.append(np.arange(n - 1) * self.period, self.t_last[run])
        series = RunSeries(t=t, q=self.rec["q"][run, :n].copy(), dx=np.full((upto, 5), np.nan),
                           J=np.full((upto, 5, 5), np.nan), seen_s=float(self.trackers.seen_s[run]), **rec)
        return series, status, message

"""The closed loop's run lifecycle: start-up, the convergence rule, the statuses, finish; ``simulate(config)``.

Two levels (docs/theory/laws.md):

* ``cartesian``: every control period the law returns a Cartesian increment
  ``dx = (X, Y, Z, rot X, rot Z)`` (rotation about world y commanded to zero), which the
  arm's own controller executes through its kinematics (:mod:`bvs_theory.arm.execution`).
* ``torque``: ``tau = g(q) - Kd dq - J5^T Kp S e`` on the full dynamics
  ``M ddq + C dq + g = tau`` (paper eqs. 27-28), integrated with zero-order hold.

A run is written once (docs/architecture.md: one lifecycle): :func:`start_run` (IK of the start, visibility,
one probing move per axis, executed by the arm's position controller, arm at rest before and
after; it gives the signs S for DP and the initial Jacobian for KP), the tick loop on arrays of
runs (:mod:`bvs_theory.engine.lockstep`: sense, law, execute or integrate, the convergence rule
:class:`Trackers`), and :func:`finish_run` (status, the derived series, the result). The
desired features ``s*`` are those of the desired pose (teaching by showing). :func:`simulate` is
the batch of one (:func:`bvs_theory.engine.batch.simulate_batch`) at both levels.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from bvs_theory.arm.execution import (
    CartesianStepError,
    cartesian_step,
    cartesian_steps,
    command_targets,
    speed_limited_step,
)
from bvs_theory.arm.ik import IKError, inverse_kinematics
from bvs_theory.arm.kinematics import kinematics_of, kinetic_energy, tool_kinematics
from bvs_theory.arm.robot import Robot, load_robot
from bvs_theory.config import Config, ConfigError, check_arm
from bvs_theory.control import ProbeResult
from bvs_theory.control.dp import joint_damping
from bvs_theory.control.estimators import jacobian_from_probes
from bvs_theory.core.geometry import matrix_to_euler_xyz, pose_mm_deg_to_position_rotation
from bvs_theory.core.version import provenance
from bvs_theory.engine.results import SimResult, Status
from bvs_theory.vision.camera import RigStack
from bvs_theory.vision.features import TWIST5, feature_error5, feature_rates, features, select5
from bvs_theory.vision.sensing import Sensor, measured_features

__all__ = ["CartesianStepError", "ProbeLostError", "Record", "RunSeries", "Started", "Trackers", "cartesian_step",
           "check_config", "converged_since", "execution_line", "finish_run", "probe_many",
           "robot_from_config", "speed_limited_step", "start_run", "start_runs"]

_TWIST5 = np.array(TWIST5)
_NO_ROT_Y = np.isin(np.arange(6), TWIST5).astype(float)  # (1, 1, 1, 1, 0, 1)
#: Pinocchio joints of a floating base: such a model is not an arm bolted to the floor.
_FLOATING_JOINTS = ("JointModelFreeFlyer", "JointModelPlanar", "JointModelSpherical", "JointModelSphericalZYX")
#: What a run records: every sample (``series``: simulate, the figures) or what a sweep row needs
#: (``final``: the last sample, and the true error only where the convergence time is decided).
Record = Literal["series", "final"]
#: ``np.all`` as the ufunc reduction itself (no Python wrapper: the rule runs at every frame).
_ALL = np.logical_and.reduce


class ProbeLostError(RuntimeError):
    """A probing move took a marker out of an image (or made the line degenerate)."""


def robot_from_config(config: Config) -> Robot:
    """Load the ``[robot]`` section's arm with its base placement and tool offset."""
    r = config.robot
    try:
        robot = load_robot(r.model, armature=r.armature, base_placement=np.asarray(r.base_position_mm) * 1e-3,
                           tool_offset_m=np.asarray(r.tool_offset_mm) * 1e-3)
    except (ValueError, KeyError, RuntimeError, OSError) as exc:
        raise ConfigError(f"[robot] model {r.model!r} cannot be loaded: {exc}") from None
    floating = [jm.shortname() for jm in robot.model.joints[1:] if jm.shortname() in _FLOATING_JOINTS]
    if floating:
        raise ConfigError(f"[robot] model {r.model!r} has a free-floating base ({floating[0]}): the servo needs a "
                          "fixed-base arm")
    return robot


def execution_line(config: Config) -> NDArray | None:
    """``line_tool`` of :func:`~bvs_theory.arm.execution.cartesian_step` for the ``[controller] execution`` key."""
    if config.controller.execution == "pose":
        return None
    return config.markers.p2_offset_m / np.linalg.norm(config.markers.p2_offset_m)


def probe_many(robot: Robot, q0: NDArray, sensors: Sequence[Sensor], steps: NDArray, line: NDArray
               ) -> list[tuple[ProbeResult, list[str]] | ProbeLostError | CartesianStepError]:
    """One probing move per axis (X, Y, Z, rot X, rot Z) from each run's start and back, for R runs at once:
    their 5 R moves executed together, their 6 R frames measured together.

    Only measured features are used: ``S_i = sign(ds_paired_i)``, ``J0[:, i] = ds / step_i``; the
    warnings name an axis whose paired feature did not respond above the noise.

    ``q0`` (R, nq), ``steps`` (R, 5) (mm, deg), ``line`` (R, 3) as in
    :func:`~bvs_theory.arm.execution.cartesian_steps`. Per run its result, or the error that ends its start-up:
    the first failing move in axis order (a move the arm cannot execute, or a frame that loses a
    marker). Each sensor's noise is drawn in the serial order (the base frame, then one per axis).
    """
    n = q0.shape[0]
    kin = kinematics_of(robot)
    base = kin(q0)
    dx = np.zeros((n, 5, 5))
    dx[:, np.arange(5), np.arange(5)] = steps
    p_t, R_t = command_targets(np.repeat(base.p_m, 5, axis=0), np.repeat(base.R, 5, axis=0), dx.reshape(-1, 5))
    q_moved, failures, _ = cartesian_steps(robot, kin, np.repeat(q0, 5, axis=0), p_t, R_t, np.repeat(line, 5, axis=0))
    moved = kin(q_moved)
    # Per run: the base frame then its five moves (rows 6 i .. 6 i + 5), measured in that order by its sensor.
    p_m = np.concatenate([base.p_m[:, None], moved.p_m.reshape(n, 5, 3)], axis=1).reshape(-1, 3)
    R = np.concatenate([base.R[:, None], moved.R.reshape(n, 5, 3, 3)], axis=1).reshape(-1, 3, 3)
    offsets = np.repeat(np.array([s.p2_offset_m for s in sensors]), 6, axis=0)
    truth = features(RigStack(tuple(s.rig for s in sensors for _ in range(6))), p_m, R, offsets)
    s_meas, valid, uv = measured_features([s for s in sensors for _ in range(6)], truth)
    out: list = []
    for i, sensor in enumerate(sensors):
        rows = slice(6 * i, 6 * i + 6)
        ds = feature_error5(s_meas[rows][1:], s_meas[6 * i])
        error = None
        for axis in range(5):
            if failures[5 * i + axis] is not None:
                error = CartesianStepError(failures[5 * i + axis])
            elif not (valid[6 * i + 1 + axis] and valid[6 * i]):
                events = truth.take(6 * i + (1 + axis if valid[6 * i] else 0)).events(0)
                error = ProbeLostError(f"probing move {dx[i, axis].tolist()} (mm, deg): {events}")
            if error is not None:
                break
        if error is not None:
            out.append(error)
            continue
        noise = 3.0 * sensor.config.pixel_noise_px * np.sqrt(2) + 1e-9
        signs = np.sign(np.diag(ds))
        warnings = [f"probe of axis {axis}: paired feature changed by {ds[axis, axis]:.3g}, not above "
                    f"the noise ({noise:.3g}); its sign is unreliable"
                    for axis in np.flatnonzero(np.abs(np.diag(ds)) <= noise)]
        signs[signs == 0] = 1.0
        segment = np.linalg.norm(uv[6 * i, :, 1] - uv[6 * i, :, 0], axis=-1)  # measured, per camera
        out.append((ProbeResult(signs, jacobian_from_probes(ds, steps[i]), np.asarray(steps[i], float), segment),
                    warnings))
    return out


# --- the convergence rule and the messages -----------------------------------------------------

class Trackers:
    """Convergence bookkeeping on the true error, for the runs of a batch (one run: a batch of one).

    A run converges when the true error has stayed under tolerance for ``hold_s``, counted from
    no earlier than ``seen_s``: the first tick at which the controller had received a frame
    taken while the true error was under tolerance. A run cannot converge before the controller
    has seen the converged state (a latency longer than the hold time delays it), and pixel noise,
    which the controller cannot tell from error, does not keep a run at the goal from converging.
    :func:`converged_since` applies the same rule to the recorded series. Attributes are arrays
    over runs; ``since`` is NaN while the error is outside (or the hold has not started).
    """

    def __init__(self, tolerance: NDArray, hold_s: NDArray) -> None:
        # (R, 5), (R,)
        self.tolerance, self.hold_s = np.asarray(tolerance, dtype=float), np.asarray(hold_s, dtype=float)
        self.since = np.full(self.hold_s.shape, np.nan)
        self.seen_s = np.full(self.hold_s.shape, np.nan)

    def update(self, runs: NDArray, t: float, e: NDArray, e_seen: NDArray) -> NDArray[np.bool_]:
        """Judge the runs ``runs`` (integer array) at ``t``: ``e`` (len(runs), 5) their true errors at ``t``,
        ``e_seen`` the true errors when their controllers' latest frames were taken (rows of NaN: no
        frame yet). Returns, per run, whether it has converged."""
        tolerance, seen_s, since = self.tolerance[runs], self.seen_s[runs], self.since[runs]  # copies
        seen_now = np.isnan(seen_s) & _ALL(np.abs(e_seen) < tolerance, axis=1)
        seen_s[seen_now] = t
        self.seen_s[runs] = seen_s
        inside = _ALL(np.abs(e) < tolerance, axis=1)
        since[seen_now | ~inside] = np.nan  # the hold starts now at the earliest; outside, there is none
        since[inside & np.isnan(since)] = t
        self.since[runs] = since
        return (t >= seen_s) & inside & (t - since >= self.hold_s[runs] - 1e-12)


def converged_since(t: NDArray, e: NDArray, seen_s: float, tolerance: NDArray) -> float | None:
    """First sample time at or after ``seen_s`` (:attr:`Trackers.seen_s`; NaN: never) after which the
    true error ``e`` (K, 5) stays under ``tolerance``; None if that does not hold at the end.

    The rule of :class:`Trackers`, applied to a recorded run.
    """
    ok = np.all(np.abs(e) < tolerance, axis=1) & (t >= seen_s)
    if not ok.size or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return float(t[bad[-1] + 1]) if bad.size else float(t[0])


def converged_message(config: Config) -> str:
    return f"all errors under tolerance for {config.controller.hold_s} s"


def timeout_message(config: Config) -> str:
    return f"not converged within {config.scenario.duration_s} s"


def feature_lost_message(t: float, events: Any) -> str:
    return f"a marker left an image or the line degenerated at t = {t:.3f} s: {events}"


def at_time(t: float, detail: str) -> str:
    """The message of a run that failed at ``t`` (a command not executed, a joint limit, divergence)."""
    return f"t = {t:.3f} s: {detail}"


JOINT_LIMIT_DETAIL = "command leaves the joint limits"


# --- start-up ----------------------------------------------------------------------------------

def check_config(config: Config, robot: Robot | None = None) -> Robot:
    """The checks of ``config`` that need the arm, before any work; returns the arm (``robot`` if given)."""
    if config.scenario is None:
        raise ConfigError(f"{config.source}: section [scenario] is missing (initial_pose, desired_pose)")
    robot = robot_from_config(config) if robot is None else robot
    check_arm(config, robot.nv)  # a key of the wrong shape for the arm, whatever the level
    star = features(config.rig(), *pose_mm_deg_to_position_rotation(config.scenario.desired_pose),
                    config.markers.p2_offset_m)
    if not star.valid[0]:
        raise ConfigError(f"[scenario] desired_pose is not visible in both cameras: {star.events(0)}")
    return robot


@dataclass(frozen=True, eq=False, kw_only=True)
class Started:
    """A run after its start-up (IK, probing): what the tick loops need."""

    robot: Robot
    sensor: Sensor
    q0: NDArray
    probe: ProbeResult
    s_star: NDArray
    kd: NDArray | None
    meta: dict[str, Any]
    wall: float


def start_run(config: Config, robot: Robot) -> Started | SimResult:
    """Start-up of a run of a checked config: IK of the start, probing; a result (``failed_at_start``) if it fails."""
    return start_runs([config], robot)[0]


def start_runs(configs: Sequence[Config], robot: Robot, *, check_goal: bool = True) -> list[Started | SimResult]:
    """:func:`start_run` of checked configs that share ``robot``: IK per run, the probing of all at once
    (:func:`probe_many`). ``check_goal``: warn (metadata) when the goal is out of the arm's reach, an IK
    per run that a sweep's rows do not read."""
    out: list[Started | SimResult | None] = [None] * len(configs)
    pending = []  # (index, sensor, q0, meta, s_star, wall)
    for i, config in enumerate(configs):
        c, sc = config.controller, config.scenario
        rig, offset = config.rig(), config.markers.p2_offset_m
        p_star, R_star = pose_mm_deg_to_position_rotation(sc.desired_pose)
        s_star = features(rig, p_star, R_star, offset).s[0]
        meta: dict[str, Any] = {"method": c.method, "level": c.level, "control_rate_hz": c.control_rate_hz,
                                "tolerance": list(c.tolerance),
                                "p2_offset_mm": list(config.markers.p2_offset_mm), "config": dict(config.raw),
                                "config_source": config.source, **provenance(), "warnings": []}
        wall = time.perf_counter()
        try:
            q0 = inverse_kinematics(robot, *pose_mm_deg_to_position_rotation(sc.initial_pose))
        except IKError as exc:
            out[i] = _empty(robot, s_star, sc.desired_pose, Status.IK_FAILED, f"start-up: {exc}", meta)
            continue
        pending.append((i, Sensor(rig, offset, config.sensing), q0, meta, s_star, wall))
    if pending:
        lines = [execution_line(configs[i]) for i, *_ in pending]
        probes = probe_many(robot, np.array([q0 for _, _, q0, *_ in pending]), [s for _, s, *_ in pending],
                            np.array([configs[i].controller.probe_step for i, *_ in pending], dtype=float),
                            np.array([np.full(3, np.nan) if ln is None else ln for ln in lines]))
    for (i, sensor, q0, meta, s_star, wall), probed in zip(pending, probes if pending else [], strict=True):
        config = configs[i]
        c, sc = config.controller, config.scenario
        if isinstance(probed, Exception):
            status = Status.FEATURE_LOST if isinstance(probed, ProbeLostError) else Status.IK_FAILED
            out[i] = _empty(robot, s_star, sc.desired_pose, status, f"start-up: {probed}", meta)
            continue
        probe, meta["warnings"] = probed
        try:  # a goal the arm cannot reach makes the run time out: say so up front
            if check_goal:
                inverse_kinematics(robot, *pose_mm_deg_to_position_rotation(sc.desired_pose), q0)
        except IKError as exc:
            meta["warnings"].append(f"desired_pose is not reachable by {robot.name}: {exc}")
        kd = joint_damping(c.torque_kd, robot.nv, robot.name) if c.level == "torque" else None
        out[i] = Started(robot=robot, sensor=sensor, q0=q0, probe=probe, s_star=s_star, kd=kd, meta=meta, wall=wall)
    return out


def _empty(robot: Robot, s_star: NDArray, desired: tuple[float, ...], status: Status, message: str,
           meta: dict[str, Any]) -> SimResult:
    """A result with no samples (the run could not start)."""
    shapes = {"t_s": (), "q": (robot.nq,), "dq": (robot.nv,), "tau_Nm": (robot.nv,), "pose_mm_deg": (6,),
              "s_true": (6,), "s_measured": (6,), "e": (5,), "e_measured": (5,), "dx_cmd": (5,), "V": (),
              "vdot_measured": (), "vdot_paper": (), "vdot_theory": (), "controller_us": (), "J_hat": (5, 5)}
    arrays = {name: np.zeros((0, *shape)) for name, shape in shapes.items()}
    return SimResult(**arrays, s_star=np.asarray(s_star), desired_pose_mm_deg=np.asarray(desired, float),
                     signs=np.full(5, np.nan), J0=np.full((5, 5), np.nan), status=status, message=message,
                     time_to_converge_s=None, failed_at_start=True, metadata=meta)


# --- finish ------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False, kw_only=True)
class RunSeries:
    """What a tick loop recorded of one run (K samples; with ``record = "final"``, ``t`` and ``q`` hold
    every sample and the other series only the last).

    ``t`` (K,) s; ``q`` (K, nq); ``dq`` (., nv); ``tau`` (., nv) N m (NaN at the Cartesian level);
    ``s_meas`` (., 6) the frame the controller used; ``dx`` (., 5) the command (NaN at the torque
    level); ``us`` (.,) the law's time per tick, microseconds; ``J`` (., 5, 5) the Jacobian the law
    used (NaN for DP); ``seen_s`` :attr:`Trackers.seen_s`; ``p_m``, ``R``, ``twist``: the tool's pose
    and twist if the loop computed them (else derived from ``q``, ``dq``); ``estimator``: an
    estimating law's diagnostics (:func:`~bvs_theory.vision.analysis.estimator_diagnostics`).
    """

    t: NDArray
    q: NDArray
    dq: NDArray
    tau: NDArray
    s_meas: NDArray
    dx: NDArray
    us: NDArray
    J: NDArray
    seen_s: float
    p_m: NDArray | None = None
    R: NDArray | None = None
    twist: NDArray | None = None
    estimator: dict[str, Any] | None = field(default=None)


#: The series of :class:`RunSeries` other than ``t`` and ``q`` (the last sample only, with ``record = "final"``).
_PER_SAMPLE = ("dq", "tau", "s_meas", "dx", "us", "J")


def finish_run(config: Config, robot: Robot, series: RunSeries, start: Started, status: Status | str, message: str,
               record: Record = "series") -> SimResult:
    """The result of a run: derived series computed once after the loop (off the hot path).

    With ``record = "final"`` the result's series hold the last sample only, and the true error is
    computed only where the convergence time is decided (from ``seen_s`` on), with the same rule.
    """
    c = config.controller
    meta = start.meta
    if series.estimator is not None:
        meta["estimator"] = series.estimator
    rig, offset = config.rig(), config.markers.p2_offset_m
    tol = np.asarray(c.tolerance)
    t, q = series.t, series.q
    converge = None
    if record == "final":
        if status == Status.CONVERGED:  # samples before seen_s are never "ok": the rule needs only the rest
            window = np.flatnonzero(t >= series.seen_s)
            kin = tool_kinematics(robot, q[window])
            e_window = feature_error5(features(rig, kin.p_m, kin.R, offset).s, start.s_star)
            converge = converged_since(t[window], e_window, series.seen_s, tol)
        t, q = t[-1:], q[-1:]
        series = replace(series, **{name: getattr(series, name)[-1:] for name in _PER_SAMPLE})
    dq = series.dq
    if series.p_m is not None and record == "series":  # the tool's pose and twist, recorded by a batch
        p, R, twist = series.p_m, series.R, series.twist
    else:
        kin = tool_kinematics(robot, q.reshape(-1, robot.nq))
        p, R, twist = kin.p_m, kin.R, kin.twist(dq.reshape(-1, robot.nv))
    pose_mm_deg = np.concatenate([p * 1e3, np.degrees(matrix_to_euler_xyz(R))], axis=1)
    truth = features(rig, p, R, offset)
    e = feature_error5(truth.s, start.s_star)
    e_meas = feature_error5(series.s_meas, start.s_star)
    nan = np.full(t.size, np.nan)
    V = vdot_measured = vdot_paper = vdot_theory = nan
    if c.level == "torque" and t.size and record == "series":
        kp, kd, S = np.asarray(c.torque_kp), joint_damping(c.torque_kd, robot.nv, robot.name), start.probe.signs
        V = kinetic_energy(robot, q, dq) + 0.5 * np.sum(kp * e * e, axis=1)
        vdot_measured = np.gradient(V, t) if t.size > 1 else nan
        vdot_paper = -np.sum(kd * dq * dq, axis=1)
        xdot = twist[:, _TWIST5]  # J5 dq
        # e' = Js J5 dq: the selected features' rates under the twist without its rot-Y part.
        e_dot = select5(feature_rates(rig, p, R, offset, twist * _NO_ROT_Y))
        # V' = -dq^T Kd dq + e^T S Kp (S Js - I) J5 dq (S Kp S = Kp), with the error the law used.
        vdot_theory = vdot_paper + np.sum(kp * e * e_dot, axis=1) - np.sum(kp * S * e_meas * xdot, axis=1)
    if record == "series" and status == Status.CONVERGED:
        converge = converged_since(t, e, series.seen_s, tol)
    meta["record"] = record
    return SimResult(t_s=t, q=q, dq=dq, tau_Nm=series.tau, pose_mm_deg=pose_mm_deg, s_true=truth.s,
                     s_measured=series.s_meas, e=e, e_measured=e_meas, dx_cmd=series.dx, V=V,
                     vdot_measured=vdot_measured, vdot_paper=vdot_paper, vdot_theory=vdot_theory,
                     controller_us=series.us, J_hat=series.J, s_star=np.asarray(start.s_star),
                     desired_pose_mm_deg=np.asarray(config.scenario.desired_pose, float), signs=start.probe.signs,
                     J0=start.probe.J0, status=status, message=message, time_to_converge_s=converge, metadata=meta)

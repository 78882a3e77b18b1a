"""The closed loop: cameras -> features -> servo law -> arm, and ``simulate(config)``.

Two levels (THEORY §6):

* ``cartesian``: every control period the law returns a Cartesian increment
  ``dx = (X, Y, Z, rot X, rot Z)`` (rotation about world y commanded to zero), which the
  arm's own controller executes through its kinematics (as the paper's Denso does):
  the next configuration solves the commanded tool pose by Newton steps on the
  world-aligned geometric Jacobian, warm-started at the current one; a command that would
  exceed a joint's maximum speed is slowed (scaled down uniformly, :func:`speed_limited_step`).
* ``torque``: ``tau = g(q) - Kd dq - J5^T Kp S e`` on the full dynamics
  ``M ddq + C dq + g = tau`` (paper eqs. 27-28), integrated by
  :func:`bvs_theory.integrate.simulate_dynamics` with zero-order hold.

Before the run, one probing move per axis (executed by the arm's position controller,
arm at rest before and after) gives the signs S for DP and the initial Jacobian for KP.
The desired features ``s*`` are those of the desired pose (teaching by showing).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray
from tqdm import tqdm

from . import __version__
from .analysis import estimator_diagnostics
from .config import Config, ConfigError
from .controllers import ProbeResult, dp_torque_from_wrench, dp_wrench, make_law, saturate
from .estimators import jacobian_from_probes
from .features import TWIST5, feature_error5, feature_rates, features, select5
from .geometry import (
    cross3,
    matrix_to_euler_xyz,
    pose_mm_deg_to_position_rotation,
    rotation_from_vector,
    rotation_vector,
)
from .ik import IKError, inverse_kinematics
from .integrate import simulate_dynamics
from .kinematics import kinetic_energy, tool_kinematics
from .results import SimResult
from .robot import Robot, load_robot
from .sensing import Sensor

__all__ = ["CartesianStepError", "ProbeLostError", "cartesian_step", "converged_since", "probe_axes",
           "robot_from_config", "simulate", "speed_limited_step"]

_TWIST5 = np.array(TWIST5)
_NO_ROT_Y = np.isin(np.arange(6), TWIST5).astype(float)  # (1, 1, 1, 1, 0, 1)
#: Pinocchio joints of a floating base: such a model is not an arm bolted to the floor.
_FLOATING_JOINTS = ("JointModelFreeFlyer", "JointModelPlanar", "JointModelSpherical", "JointModelSphericalZYX")
#: Residual below which a Cartesian command counts as executed (m, rad).
_EXEC_TOL = (1e-7, 1e-7)


class CartesianStepError(RuntimeError):
    """The arm could not execute a Cartesian command (singular or unreachable)."""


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


def _target(p_m: NDArray, R: NDArray, dx: NDArray) -> tuple[NDArray, NDArray]:
    """Tool pose after a Cartesian increment (mm, deg) about the world axes at the tool point."""
    w = np.radians([dx[3], 0.0, dx[4]])
    return p_m + dx[:3] * 1e-3, rotation_from_vector(w) @ R


def cartesian_step(robot: Robot, q: NDArray, p_target: NDArray, R_target: NDArray, line_tool: NDArray | None,
                   max_iter: int = 8) -> NDArray:
    """Configuration that executes a Cartesian command, by Newton steps warm-started at ``q``.

    Two ways to execute, as the arm's own controller would:

    * ``line_tool = None`` ("pose"): the full tool pose ``(p_target [m], R_target)``, as an
      industrial controller does with a 6-D target (rotation about world y commanded 0);
    * ``line_tool`` given ("line"): only the tool point and the marker line's direction
      ``R_target @ line_tool``; each step is the minimum-norm joint motion with the
      rotation rows projected onto the plane normal to the line, so the arm does not wind
      its wrist about the line, which the cameras cannot see.

    Parameters
    ----------
    robot : Robot
    q : ndarray, shape (nq,)
    p_target : ndarray, shape (3,)
        Tool point target, m, world frame.
    R_target : ndarray, shape (3, 3)
        Commanded tool orientation.
    line_tool : ndarray, shape (3,), or None
        Unit direction of p1 -> p2 in the tool frame ("line" execution), or None ("pose").

    Raises
    ------
    CartesianStepError
        The residual stays above 1e-7 m / 1e-7 rad (singular configuration or out of reach).
    """
    for _ in range(max_iter):
        p, R = robot.tool_pose(q)
        if line_tool is None:
            w = rotation_vector(R_target @ R.T)
        else:
            d, d_target = R @ line_tool, R_target @ line_tool
            cross = cross3(d, d_target)
            sin_a = np.linalg.norm(cross)
            w = cross / sin_a * np.arctan2(sin_a, d @ d_target) if sin_a > 1e-15 else np.zeros(3)
        err = np.concatenate([p_target - p, w])
        if np.linalg.norm(err[:3]) < _EXEC_TOL[0] and np.linalg.norm(w) < _EXEC_TOL[1]:
            return q
        J = robot.tool_jacobian(q)
        if line_tool is not None:
            J[3:] -= np.outer(d, d @ J[3:])  # drop the rotation about the line
        dq = np.linalg.lstsq(J, err, rcond=1e-10)[0]
        q = pin.integrate(robot.model, q, dq)
    raise CartesianStepError(f"Cartesian command not executed: residual {np.linalg.norm(err[:3]) * 1e3:.3g} mm, "
                             f"{np.degrees(np.linalg.norm(w)):.3g} deg after {max_iter} Newton steps "
                             "(singular or unreachable)")


def speed_limited_step(robot: Robot, q: NDArray, p_m: NDArray, R_reported: NDArray, dx: NDArray,
                       line_tool: NDArray | None, period_s: float, tries: int = 8) -> tuple[NDArray, NDArray, float]:
    """Execute the Cartesian increment ``dx`` within the joints' maximum speeds.

    A command whose joint motion over ``period_s`` would exceed some joint's
    :attr:`~bvs_theory.robot.Robot.max_joint_speed` is slowed, as an industrial controller's
    speed override does: the whole increment ``dx`` is scaled down uniformly (same direction,
    shorter step along it) and re-solved, never clipped joint by joint.

    Returns the next configuration (nq,), its commanded tool rotation (3, 3) and the scale
    applied to ``dx`` (1.0 when nothing was slowed). Raises :class:`CartesianStepError` as
    :func:`cartesian_step`.
    """
    limit = robot.max_joint_speed * period_s
    scale = 1.0
    for _ in range(tries):
        p_next, R_next = _target(p_m, R_reported, scale * dx)
        q_next = cartesian_step(robot, q, p_next, R_next, line_tool)
        ratio = float(np.max(np.abs(pin.difference(robot.model, q, q_next)) / limit))
        if ratio <= 1.0:
            return q_next, R_next, scale
        scale *= 0.99 / ratio  # the joint step is ~linear in dx for a small step
    raise CartesianStepError(f"Cartesian command not executed within the joint speed limits: still {ratio:.3g} "
                             f"times a joint's max speed after {tries} tries (near a singularity)")


def _execution_line(config: Config) -> NDArray | None:
    """``line_tool`` of :func:`cartesian_step` for the ``[controller] execution`` key."""
    if config.controller.execution == "pose":
        return None
    return config.markers.p2_offset_m / np.linalg.norm(config.markers.p2_offset_m)


def probe_axes(robot: Robot, q0: NDArray, sensor: Sensor, steps: NDArray,
               line: NDArray | None = None) -> tuple[ProbeResult, list[str]]:
    """One probing move per axis (X, Y, Z, rot X, rot Z) from ``q0`` and back.

    Only measured features are used: ``S_i = sign(ds_paired_i)``, ``J0[:, i] = ds / step_i``.
    Returns the result and warnings (an axis whose paired feature did not respond).
    """
    p0, R0 = robot.tool_pose(q0)
    base = sensor.measure(0.0, p0, R0)
    ds = np.zeros((5, 5))
    warnings = []
    for axis in range(5):
        dx = np.zeros(5)
        dx[axis] = steps[axis]
        q = cartesian_step(robot, q0, *_target(p0, R0, dx), line)
        frame = sensor.measure(0.0, *robot.tool_pose(q))
        if not (frame.valid and base.valid):
            events = (frame if base.valid else base).truth.events(0)
            raise ProbeLostError(f"probing move {dx.tolist()} (mm, deg): {events}")
        ds[axis] = feature_error5(frame.s, base.s)
    noise = 3.0 * sensor.config.pixel_noise_px * np.sqrt(2) + 1e-9
    signs = np.sign(np.diag(ds))
    for axis in np.flatnonzero(np.abs(np.diag(ds)) <= noise):
        warnings.append(f"probe of axis {axis}: paired feature changed by {ds[axis, axis]:.3g}, not above "
                        f"the noise ({noise:.3g}); its sign is unreliable")
    signs[signs == 0] = 1.0
    segment = np.linalg.norm(base.uv_px[:, 1] - base.uv_px[:, 0], axis=-1)  # measured, per camera
    return ProbeResult(signs, jacobian_from_probes(ds, steps), np.asarray(steps, float), segment), warnings


@dataclass
class _Tracker:
    """Convergence bookkeeping on the true error (checked at every frame).

    A run converges when the true error has stayed under tolerance for ``hold_s``, counted from
    no earlier than ``seen_s``: the first tick at which the controller had received a frame
    taken while the true error was under tolerance. A run cannot converge before the controller
    has seen the converged state (a latency longer than the hold time delays it), and pixel noise,
    which the controller cannot tell from error, does not keep a run at the goal from converging.
    :func:`converged_since` applies the same rule to the recorded series.
    """

    tolerance: NDArray
    hold_s: float
    since: float | None = None
    seen_s: float = math.nan

    def update(self, t: float, e: NDArray, e_seen: NDArray | None) -> bool:
        """``e``: true error at ``t``; ``e_seen``: the true error when the controller's latest frame was
        taken (None: the controller has no frame yet)."""
        if math.isnan(self.seen_s) and e_seen is not None and np.all(np.abs(e_seen) < self.tolerance):
            self.seen_s = t
            self.since = None  # the hold starts now at the earliest
        inside = bool(np.all(np.abs(e) < self.tolerance))
        if not inside:
            self.since = None
        elif self.since is None:
            self.since = t
        return t >= self.seen_s and inside and t - self.since >= self.hold_s - 1e-12


class _Trackers:
    """The convergence rule of :class:`_Tracker` for the runs of a batch at once
    (its attributes as arrays over runs; ``since`` NaN where the serial tracker has None).

    tests/test_batch_sensing.py holds the two against each other on random error sequences.
    """

    def __init__(self, tolerance: np.ndarray, hold_s: np.ndarray) -> None:
        self.tolerance, self.hold_s = tolerance, hold_s  # (R, 5), (R,)
        self.since = np.full(hold_s.shape, np.nan)
        self.seen_s = np.full(hold_s.shape, np.nan)

    def update(self, runs: np.ndarray, t: float, e: np.ndarray, e_seen: np.ndarray) -> np.ndarray:
        """``_Tracker.update`` of the runs ``runs`` (integer array) at ``t``: ``e`` (len(runs), 5) true errors
        at ``t``, ``e_seen`` the true errors when their controllers' latest frames were taken (rows of
        NaN: no frame yet). Returns, per run, whether it has converged."""
        tolerance = self.tolerance[runs]
        seen_now = np.isnan(self.seen_s[runs]) & np.all(np.abs(e_seen) < tolerance, axis=1)
        self.seen_s[runs[seen_now]] = t
        since = np.where(seen_now, np.nan, self.since[runs])  # the hold starts now at the earliest
        inside = np.all(np.abs(e) < tolerance, axis=1)
        since[~inside] = np.nan
        since[inside & np.isnan(since)] = t
        self.since[runs] = since
        return (t >= self.seen_s[runs]) & inside & (t - since >= self.hold_s[runs] - 1e-12)


def converged_since(t: NDArray, e: NDArray, seen_s: float, tolerance: NDArray) -> float | None:
    """First sample time at or after ``seen_s`` (:attr:`_Tracker.seen_s`; NaN: never) after which the
    true error ``e`` (K, 5) stays under ``tolerance``; None if that does not hold at the end.

    The rule of :class:`_Tracker`, applied to a recorded run.
    """
    ok = np.all(np.abs(e) < tolerance, axis=1) & (t >= seen_s)
    if not ok.size or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return float(t[bad[-1] + 1]) if bad.size else float(t[0])


def simulate(config: Config, *, method: str | None = None, level: str | None = None,
             progress: bool = False) -> SimResult:
    """Run one closed-loop servo of ``config`` (``[scenario]`` required).

    ``method`` and ``level`` override the ``[controller]`` keys. A failing run stops cleanly
    and keeps its partial results; its ``status`` says why (:data:`bvs_theory.results.STATUSES`).
    """
    changes = {k: v for k, v in (("method", method), ("level", level)) if v is not None}
    if changes:
        config = config.with_controller(**changes)
    start = _start(config, _checked(config))
    if isinstance(start, SimResult):
        return start
    args = (config, start.robot, start.sensor, start.q0, start.probe, start.s_star)
    if config.controller.level == "cartesian":
        series, status, message = _run_cartesian(*args, progress)
    else:
        series, status, message = _run_torque(*args, start.kd, progress)
    if "estimator" in series:
        start.meta["estimator"] = series.pop("estimator")
    start.meta["wall_time_s"] = time.perf_counter() - start.wall
    return _finish(config, start.robot, series, start.probe, start.s_star, status, message, start.meta)


def _checked(config: Config, robot: Robot | None = None) -> Robot:
    """The checks of ``config`` that need the arm, before any work; returns the arm (``robot`` if given)."""
    c = config.controller
    if config.scenario is None:
        raise ConfigError(f"{config.source}: section [scenario] is missing (initial_pose, desired_pose)")
    robot = robot_from_config(config) if robot is None else robot
    if c.level == "torque":
        c.kd_for(robot.nv, robot.name)
    star = features(config.rig(), *pose_mm_deg_to_position_rotation(config.scenario.desired_pose),
                    config.markers.p2_offset_m)
    if not star.valid[0]:
        raise ConfigError(f"[scenario] desired_pose is not visible in both cameras: {star.events(0)}")
    return robot


@dataclass(frozen=True, eq=False)
class _Started:
    """A run after its start-up (IK, probing): what the runners need."""

    robot: Robot
    sensor: Sensor
    q0: NDArray
    probe: ProbeResult
    s_star: NDArray
    kd: NDArray | None
    meta: dict[str, Any]
    wall: float


def _start(config: Config, robot: Robot) -> _Started | SimResult:
    """Start-up of a run of a checked config: IK of the start, probing; a SimResult if it fails."""
    c, sc = config.controller, config.scenario
    kd = c.kd_for(robot.nv, robot.name) if c.level == "torque" else None
    rig, offset = config.rig(), config.markers.p2_offset_m
    sensor = Sensor(rig, offset, config.sensing)
    p_star, R_star = pose_mm_deg_to_position_rotation(sc.desired_pose)
    s_star = features(rig, p_star, R_star, offset).s[0]
    meta: dict[str, Any] = {"method": c.method, "level": c.level, "control_rate_hz": c.control_rate_hz,
                            "tolerance": list(c.tolerance),
                            "p2_offset_mm": list(config.markers.p2_offset_mm), "config": dict(config.raw),
                            "config_source": config.source, "bvs_theory_version": __version__, "warnings": []}
    wall = time.perf_counter()
    try:
        q0 = inverse_kinematics(robot, *pose_mm_deg_to_position_rotation(sc.initial_pose))
        probe, meta["warnings"] = probe_axes(robot, q0, sensor, np.asarray(c.probe_step), _execution_line(config))
        try:  # a goal the arm cannot reach makes the run time out: say so up front
            inverse_kinematics(robot, p_star, R_star, q0)
        except IKError as exc:
            meta["warnings"].append(f"desired_pose is not reachable by {robot.name}: {exc}")
    except (IKError, CartesianStepError) as exc:
        return _empty(robot, s_star, sc.desired_pose, "ik_failed", f"start-up: {exc}", meta)
    except ProbeLostError as exc:
        return _empty(robot, s_star, sc.desired_pose, "feature_lost", f"start-up: {exc}", meta)
    return _Started(robot, sensor, q0, probe, s_star, kd, meta, wall)


def _empty(robot: Robot, s_star: NDArray, desired: tuple[float, ...], status: str, message: str,
           meta: dict[str, Any]) -> SimResult:
    """A result with no samples (the run could not start)."""
    shapes = {"t_s": (), "q": (robot.nq,), "dq": (robot.nv,), "tau_Nm": (robot.nv,), "pose_mm_deg": (6,),
              "s_true": (6,), "s_measured": (6,), "e": (5,), "e_measured": (5,), "dx_cmd": (5,), "V": (),
              "vdot_measured": (), "vdot_paper": (), "vdot_theory": (), "controller_us": (), "J_hat": (5, 5)}
    arrays = {name: np.zeros((0, *shape)) for name, shape in shapes.items()}
    return SimResult(**arrays, s_star=np.asarray(s_star), desired_pose_mm_deg=np.asarray(desired, float),
                     signs=np.full(5, np.nan), J0=np.full((5, 5), np.nan), status=status, message=message,
                     time_to_converge_s=None, metadata=meta)


#: What a level's runner returns: the recorded series, the status and its message.
_Run = tuple[dict[str, NDArray], str, str]


def _run_cartesian(config: Config, robot: Robot, sensor: Sensor, q0: NDArray, probe: ProbeResult,
                   s_star: NDArray, progress: bool) -> _Run:
    c = config.controller
    T = 1.0 / c.rate_hz
    n = round(config.scenario.duration_s * c.rate_hz)
    law = make_law(c.method, probe, c, rig=sensor.rig, p2_offset_m=sensor.p2_offset_m,
                   believed_rig=config.believed_rig(), noise_px=config.law_noise_px)
    tracker = _Tracker(np.asarray(c.tolerance), c.hold_s)
    line = _execution_line(config)
    rec: dict[str, list] = {k: [] for k in ("t", "q", "dq", "s_meas", "dx", "us", "J")}
    no_J = np.full((5, 5), np.nan)
    q, dq = q0.copy(), np.zeros(robot.nv)
    # The orientation the arm reports: its setpoint. With "line" execution it differs from
    # the true one by the (unseen, uncommanded) rotation about the marker line.
    R_reported = robot.tool_pose(q)[1]
    status, message = "timeout", f"not converged within {config.scenario.duration_s} s"
    for k in tqdm(range(n + 1), disable=not progress, desc=f"{c.method} cartesian", unit="tick", leave=False):
        t = k * T
        p, R = robot.tool_pose(q)
        taken = sensor.capture(t, p, R, R_reported)
        frame = sensor.latest
        dx = np.zeros(5)
        us = np.nan
        if frame is not None:
            e_meas = feature_error5(frame.s, s_star)
            t0 = time.perf_counter()
            dx = saturate(law.step(e_meas, frame, T), T, c.max_speed_mm_s, c.max_rate_deg_s)
            us = (time.perf_counter() - t0) * 1e6
        J_used = getattr(law, "J", no_J)
        for key, value in zip(rec, (t, q, dq, frame.s if frame is not None else np.full(6, np.nan), dx, us, J_used),
                              strict=True):
            rec[key].append(value)
        if taken is not None and not taken.valid:
            status = "feature_lost"
            message = f"a marker left an image or the line degenerated at t = {t:.3f} s: {taken.truth.events(0)}"
            break
        e_seen = None if frame is None else feature_error5(frame.truth.s[0], s_star)
        if taken is not None and tracker.update(t, feature_error5(taken.truth.s[0], s_star), e_seen):
            status, message = "converged", f"all errors under tolerance for {c.hold_s} s"
            break
        if k == n:
            break
        try:
            q_next, R_next, _ = speed_limited_step(robot, q, p, R_reported, dx, line, T)
        except CartesianStepError as exc:
            status, message = "ik_failed", f"t = {t:.3f} s: {exc}"
            break
        if not robot.within_limits(q_next):
            status, message = "joint_limit", f"t = {t:.3f} s: command leaves the joint limits"
            break
        dq = pin.difference(robot.model, q, q_next) / T
        q = q_next
        R_reported = R_next if line is not None else robot.tool_pose(q)[1]
    series = {"t": np.array(rec["t"]), "q": np.array(rec["q"]), "dq": np.array(rec["dq"]),
              "tau": np.full((len(rec["t"]), robot.nv), np.nan), "s_meas": np.array(rec["s_meas"]),
              "dx": np.array(rec["dx"]), "us": np.array(rec["us"]), "J": np.array(rec["J"]).reshape(-1, 5, 5),
              "seen_s": tracker.seen_s}
    if hasattr(law, "pairs"):  # an estimating law: what it was fed, against the truth (metadata)
        gate = getattr(law, "gate", None)
        series["estimator"] = estimator_diagnostics(law.pairs, None if gate is None else gate.var, sensor.rig,
                                                    sensor.p2_offset_m)
    return series, status, message


def _run_torque(config: Config, robot: Robot, sensor: Sensor, q0: NDArray, probe: ProbeResult,
                s_star: NDArray, kd: NDArray, progress: bool) -> _Run:
    c = config.controller
    kp = np.asarray(c.torque_kp)
    tracker = _Tracker(np.asarray(c.tolerance), c.hold_s)
    us: list[float] = []  # controller time of each tick
    # The frame the controller uses changes at 50 Hz: s_meas is recorded as (first tick, s) at each change.
    s_changes: list[tuple[int, NDArray]] = [(0, np.full(6, np.nan))]
    state: dict[str, Any] = {"stop": None, "message": "", "frame": None, "wrench6": np.zeros(6)}
    # Hot path (1 kHz): Pinocchio called directly, the camera only at frame and delivery times.
    model, data, fid, lwa = robot.model, robot.data, robot.tool_frame_id, pin.LOCAL_WORLD_ALIGNED
    gravity, jacobian, perf = pin.computeGeneralizedGravity, pin.computeFrameJacobian, time.perf_counter
    record_us = us.append

    def sense(t: float, q: NDArray) -> None:
        if not sensor.due(t):
            sensor.deliver(t)
            return
        taken = sensor.capture(t, *robot.tool_pose(q))
        if state["stop"] is None and not taken.valid:
            state["stop"], state["message"] = "feature_lost", f"t = {t:.3f} s: {taken.truth.events(0)}"
            return
        frame = sensor.latest  # the true errors now and when the controller's latest frame was taken
        e = feature_error5(taken.truth.s if frame is None else np.concatenate([taken.truth.s, frame.truth.s]),
                           s_star)
        if state["stop"] is None and tracker.update(t, e[0], None if frame is None else e[1]):
            state["stop"], state["message"] = "converged", f"all errors under tolerance for {c.hold_s} s"

    def controller(t: float, q: NDArray, dq: NDArray) -> NDArray:
        if t >= sensor.wake_s:
            sense(t, q)
        t0 = perf()
        frame = sensor.latest
        if frame is not state["frame"]:
            # The controller's error of a new frame; the wrench Kp S e changes with it (50 Hz), J every tick.
            state["wrench6"] = dp_wrench(feature_error5(frame.s, s_star), probe.signs, kp)
            state["frame"] = frame
            s_changes.append((len(us), frame.s))
        jt_wrench = jacobian(model, data, q, fid, lwa).T.dot(state["wrench6"])
        tau = dp_torque_from_wrench(gravity(model, data, q), dq, jt_wrench, kd)
        record_us((perf() - t0) * 1e6)
        return tau

    res = simulate_dynamics(robot, q0, np.zeros(robot.nv), controller, control_period_s=1.0 / c.torque_rate_hz,
                            duration_s=config.scenario.duration_s, method=c.integrator, dt_s=c.rk4_step_s,
                            stop=lambda t, q, dq: state["stop"], progress=progress)
    status = {"completed": "timeout", "joint_limit": "joint_limit", "diverged": "diverged"}.get(res.status)
    message = res.message
    if res.status.startswith("stopped:"):
        status, message = state["stop"], state["message"]
    elif status == "timeout":
        message = f"not converged within {config.scenario.duration_s} s"
    # The last sample (the end of the run, or the sample at which it stopped) has no controller call:
    # it keeps the frame the controller last had, and no controller time.
    n = res.t.size
    missing = max(n - len(us), 0)
    s_meas = np.empty((n, 6))
    for (k, s), (k_next, _) in zip(s_changes, s_changes[1:] + [(n, None)], strict=True):
        s_meas[k:k_next] = s
    series = {"t": res.t, "q": res.q, "dq": res.dq, "tau": res.tau, "s_meas": s_meas,
              "dx": np.full((n, 5), np.nan), "us": np.array(us[:n] + [np.nan] * missing),
              "J": np.full((n, 5, 5), np.nan), "seen_s": tracker.seen_s}
    return series, status, message


def _finish(config: Config, robot: Robot, series: dict[str, NDArray], probe: ProbeResult, s_star: NDArray,
            status: str, message: str, meta: dict[str, Any]) -> SimResult:
    """Derived series, computed once after the run (off the hot path)."""
    c = config.controller
    rig, offset = config.rig(), config.markers.p2_offset_m
    t, q, dq = series["t"], series["q"], series["dq"]
    if "p_m" in series:  # the tool's pose and twist, recorded by a batch (bvs_theory.batch)
        p, R, twist = series["p_m"], series["R"], series["twist"]
    else:
        kin = tool_kinematics(robot, q.reshape(-1, robot.nq))
        p, R, twist = kin.p_m, kin.R, kin.twist(dq.reshape(-1, robot.nv))
    pose_mm_deg = np.concatenate([p * 1e3, np.degrees(matrix_to_euler_xyz(R))], axis=1)
    truth = features(rig, p, R, offset)
    e = feature_error5(truth.s, s_star)
    e_meas = feature_error5(series["s_meas"], s_star)
    nan = np.full(t.size, np.nan)
    V = vdot_measured = vdot_paper = vdot_theory = nan
    if c.level == "torque" and t.size:
        kp, kd, S = np.asarray(c.torque_kp), c.kd_for(robot.nv, robot.name), probe.signs
        V = kinetic_energy(robot, q, dq) + 0.5 * np.sum(kp * e * e, axis=1)
        vdot_measured = np.gradient(V, t) if t.size > 1 else nan
        vdot_paper = -np.sum(kd * dq * dq, axis=1)
        xdot = twist[:, _TWIST5]  # J5 dq
        # e' = Js J5 dq: the selected features' rates under the twist without its rot-Y part.
        e_dot = select5(feature_rates(rig, p, R, offset, twist * _NO_ROT_Y))
        # V' = -dq^T Kd dq + e^T S Kp (S Js - I) J5 dq (S Kp S = Kp), with the error the law used.
        vdot_theory = vdot_paper + np.sum(kp * e * e_dot, axis=1) - np.sum(kp * S * e_meas * xdot, axis=1)
    converge = converged_since(t, e, series["seen_s"], np.asarray(c.tolerance)) if status == "converged" else None
    return SimResult(t_s=t, q=q, dq=dq, tau_Nm=series["tau"], pose_mm_deg=pose_mm_deg, s_true=truth.s,
                     s_measured=series["s_meas"], e=e, e_measured=e_meas, dx_cmd=series["dx"], V=V,
                     vdot_measured=vdot_measured, vdot_paper=vdot_paper, vdot_theory=vdot_theory,
                     controller_us=series["us"], J_hat=series["J"], s_star=np.asarray(s_star),
                     desired_pose_mm_deg=np.asarray(config.scenario.desired_pose, float), signs=probe.signs,
                     J0=probe.J0, status=status, message=message, time_to_converge_s=converge, metadata=meta)

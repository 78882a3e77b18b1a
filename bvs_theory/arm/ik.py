"""Inverse kinematics of the tool frame: damped least squares with restarts and joint limits.

:func:`inverse_kinematics` solves a full tool pose (position and rotation),
:func:`inverse_kinematics5` the tool point and the direction of one tool axis. Both raise
:class:`IKError` naming the reason (unreachable, joint limit) and the best residual instead
of returning a wrong configuration. Units SI; frames as in :mod:`bvs_theory.arm.robot`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from functools import lru_cache

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from bvs_theory.arm.robot import REVOLUTE_JOINTS, Robot
from bvs_theory.core.geometry import direction_error_rad, skew

__all__ = ["IKError", "inverse_kinematics", "inverse_kinematics5"]

Array = NDArray[np.float64]


class IKError(ValueError):
    """Inverse kinematics failed; ``reason`` is ``"unreachable"`` or ``"joint_limit"``.

    Attributes ``residual_m``, ``residual_rad`` (best position / orientation residual),
    ``iterations`` (total), ``q_best`` (nq,) the best configuration found.
    """

    def __init__(self, message: str, *, reason: str, residual_m: float, residual_rad: float,
                 iterations: int, q_best: Array) -> None:
        super().__init__(message)
        self.reason, self.residual_m, self.residual_rad = reason, residual_m, residual_rad
        self.iterations, self.q_best = iterations, q_best


Residual = Callable[[Array], tuple[Array, Array, float, float]]


@lru_cache(maxsize=16)
def _dof_bounds(robot: Robot) -> tuple[NDArray[np.intp], Array, Array]:
    """Index into q of each DOF and its bounds (nv,), +-inf for continuous joints (per arm, cached: read only)."""
    iq = np.zeros(robot.nv, dtype=np.intp)
    lo, hi = np.full(robot.nv, -np.inf), np.full(robot.nv, np.inf)
    for jm in robot.model.joints[1:]:
        iq[jm.idx_v:jm.idx_v + jm.nv] = jm.idx_q + np.arange(jm.nv)
        if jm.nq == jm.nv:
            lo[jm.idx_v:jm.idx_v + jm.nv] = robot.lower[jm.idx_q:jm.idx_q + jm.nq]
            hi[jm.idx_v:jm.idx_v + jm.nv] = robot.upper[jm.idx_q:jm.idx_q + jm.nq]
    return iq, lo, hi


@lru_cache(maxsize=16)
def _angle_range(robot: Robot) -> tuple[Array, Array]:
    """:meth:`Robot.angle_range`, per arm (cached: read only)."""
    return robot.angle_range()


def _levenberg_marquardt(robot: Robot, q: Array, residual: Residual, clamp: bool, max_iter: int,
                         tol_m: float, tol_rad: float) -> tuple[Array, float, float, int, bool]:
    """Damped least squares with Sugihara's (2011) damping E + 1e-9, steps <= 0.5 rad.

    With ``clamp``, configurations are projected on the limits and joints held at a bound
    by the step are frozen (active set).
    """
    best, stall = np.inf, 0
    iq, lo, hi = _dof_bounds(robot)
    pe = ae = np.inf
    for it in range(max_iter):
        r, J, pe, ae = residual(q)
        if pe <= tol_m and ae <= tol_rad:
            return q, pe, ae, it, True
        E = 0.5 * float(r @ r)
        stall = stall + 1 if E > best * (1.0 - 1e-4) else 0
        best = min(best, E)
        if stall > 15:
            return q, pe, ae, it, False
        damp = (E + 1e-9) * np.eye(robot.nv)
        dv = -np.linalg.solve(J.T @ J + damp, J.T @ r)
        if clamp:  # active set: freeze joints at a bound that the step pushes outwards
            free = np.ones(robot.nv, dtype=bool)
            for _ in range(robot.nv):
                push = free & (((q[iq] <= lo) & (dv < 0)) | ((q[iq] >= hi) & (dv > 0)))
                if not push.any():
                    break
                free &= ~push
                Jf = J * free
                dv = -np.linalg.solve(Jf.T @ Jf + damp, Jf.T @ r) * free
        n = np.linalg.norm(dv)
        q = pin.integrate(robot.model, q, dv * min(1.0, 0.5 / n) if n > 0 else dv)
        if clamp:
            q = np.clip(q, robot.lower, robot.upper)
    return q, pe, ae, max_iter, False


def _wrap_into_limits(robot: Robot, q: Array, tol: float = 1e-10) -> Array | None:
    """Shift revolute angles by multiples of 2 pi into the limits (+-tol, then clipped)."""
    q = q.copy()
    for jm in robot.model.joints[1:]:
        i = jm.idx_q
        if jm.shortname() in REVOLUTE_JOINTS and np.isfinite(robot.lower[i]) and np.isfinite(robot.upper[i]):
            for k in (0, -1, 1, -2, 2):
                if robot.lower[i] - tol <= q[i] + 2 * np.pi * k <= robot.upper[i] + tol:
                    q[i] += 2 * np.pi * k
                    break
    q = np.where(np.abs(q - np.clip(q, robot.lower, robot.upper)) <= tol,
                 np.clip(q, robot.lower, robot.upper), q)
    return q if robot.within_limits(q) else None


def _equivalents(robot: Robot, q: Array) -> list[Array]:
    """``q`` and, for a roll-pitch-roll wrist, its flipped twin (same tool pose)."""
    if robot.wrist_flip is None:
        return [q]
    i4, i5, i6 = robot.wrist_flip
    flipped = q.copy()
    flipped[[i4, i5, i6]] = q[i4] + np.pi, -q[i5], q[i6] + np.pi
    return [q, flipped]


class _Starts:
    """The starts of :func:`_solve` in order: ``fixed`` ones, then ``n_random`` seeded random configurations
    (:meth:`Robot.random_configuration`'s draws, in the same order), drawn only when an iteration reaches
    them: most poses are solved from the first start."""

    def __init__(self, fixed: list[Array], n_random: int, robot: Robot, rng: np.random.Generator) -> None:
        self.items, self.total, self.robot, self.rng = list(fixed), len(fixed) + n_random, robot, rng
        self.range = _angle_range(robot)

    @property
    def first(self) -> Array:
        return next(iter(self))

    def __len__(self) -> int:
        return self.total

    def __iter__(self) -> Iterator[Array]:
        for i in range(self.total):
            if i == len(self.items):
                self.items.append(self.robot.configuration(self.rng.uniform(*self.range)))
            yield self.items[i]


def _solve(robot: Robot, residual: Residual, q0: ArrayLike | None, restarts: int, seed: int,
           max_iter: int, tol_m: float, tol_rad: float) -> Array:
    rng = np.random.default_rng(seed)
    starts: list[Array] = []
    for q in ([] if q0 is None else [_as_floats(q0)]) + list(robot.named_poses.values()):
        if not any(np.array_equal(q, s) for s in starts):
            starts.append(q)
    starts = _Starts(starts[:max(restarts, 1)], max(0, restarts - len(starts)), robot, rng)
    total, best, outside = 0, (np.inf, np.inf, starts.first), None
    for clamp in (False, True):
        if clamp and outside is None:  # no start reached the pose even ignoring the limits
            break
        for start in starts:
            q, pe, ae, it, ok = _levenberg_marquardt(robot, start, residual, clamp, max_iter,
                                                     tol_m, tol_rad)
            total += it
            if ok:
                for cand in _equivalents(robot, q):
                    wrapped = _wrap_into_limits(robot, cand)
                    if wrapped is not None:
                        _, _, pe, ae = residual(wrapped)
                        if pe <= 10 * tol_m and ae <= 10 * tol_rad:
                            return wrapped
                outside = q
            elif pe + ae < best[0] + best[1]:
                best = (pe, ae, q)
    if outside is not None:
        bad = np.flatnonzero((outside < robot.lower) | (outside > robot.upper))
        raise IKError(f"pose reachable only outside the joint limits (q[{bad.tolist()}] = "
                      f"{np.rad2deg(outside[bad]).round(1).tolist()} deg; {len(starts)} starts)",
                      reason="joint_limit", residual_m=0.0, residual_rad=0.0, iterations=total,
                      q_best=outside)
    pe, ae, q = best
    raise IKError(f"unreachable pose: residual {pe * 1e3:.4g} mm / {np.rad2deg(ae):.4g} deg after "
                  f"{total} iterations ({len(starts)} starts, joint limits ignored)",
                  reason="unreachable", residual_m=pe, residual_rad=ae, iterations=total, q_best=q)


def inverse_kinematics(robot: Robot, p_m: ArrayLike, R: ArrayLike, q0: ArrayLike | None = None, *,
                       restarts: int = 24, seed: int = 0, max_iter: int = 100, tol_m: float = 1e-9,
                       tol_rad: float = 1e-9) -> Array:
    """Configuration (nq,) inside the joint limits whose tool frame has pose (p_m, R).

    Levenberg-Marquardt on the 6-D error ``log6(oMtool^-1 oMdes)`` (local twist), from ``q0``,
    then the named poses, then seeded random configurations (``restarts`` starts in all),
    first ignoring the joint limits (solutions are then shifted by 2 pi, and wrist-flipped if
    ``robot.wrist_flip``, into the limits), then, if every solution found lay outside the
    limits, a second pass with an active-set projection on the limits.

    Parameters
    ----------
    p_m : (3,) tool point in W, m.   R : (3, 3) tool rotation in W.

    Raises
    ------
    IKError
        ``reason="unreachable"`` with the best residual (mm / deg), or ``"joint_limit"`` when
        the pose is reached only outside the limits.
    """
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-8) or np.linalg.det(R) < 0:
        raise ValueError("R must be a 3 x 3 rotation matrix")
    oMdes = pin.SE3(R, _as_floats(p_m))
    model, data, fid = robot.model, robot.data, robot.tool_frame_id

    def residual(q: Array) -> tuple[Array, Array, float, float]:
        pin.computeJointJacobians(model, data, q)  # FK + joint Jacobians into data
        oMf = pin.updateFramePlacement(model, data, fid)
        J = pin.getFrameJacobian(model, data, fid, pin.LOCAL)
        iMd = oMf.actInv(oMdes)
        r = pin.log6(iMd).vector
        return (r, -pin.Jlog6(iMd.inverse()) @ J, float(np.linalg.norm(oMf.translation - oMdes.translation)),
                float(np.linalg.norm(r[3:])))

    return _solve(robot, residual, q0, restarts, seed, max_iter, tol_m, tol_rad)


def inverse_kinematics5(robot: Robot, p_m: ArrayLike, axis_w: ArrayLike, q0: ArrayLike | None = None, *,
                        axis_tool: ArrayLike = (0.0, 0.0, 1.0), restarts: int = 24, seed: int = 0,
                        max_iter: int = 100, tol_m: float = 1e-9, tol_rad: float = 1e-9) -> Array:
    """5-DOF IK: tool point at ``p_m`` (3,) m and tool axis ``axis_tool`` along ``axis_w`` (3,).

    Rotation about the axis is free (docs/theory/laws.md). Same method and errors as
    :func:`inverse_kinematics`; residual ``(p - p*, a - a*)``, with ``da/dt = -[a]x w``.
    """
    a_des = _as_floats(axis_w) / np.linalg.norm(axis_w)
    a_tool = _as_floats(axis_tool) / np.linalg.norm(axis_tool)
    p_des = _as_floats(p_m)
    model, data, fid = robot.model, robot.data, robot.tool_frame_id

    def residual(q: Array) -> tuple[Array, Array, float, float]:
        pin.computeJointJacobians(model, data, q)
        oMf = pin.updateFramePlacement(model, data, fid)
        J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        p, a = oMf.translation, oMf.rotation @ a_tool
        Jr = np.vstack([J[:3], -skew(a) @ J[3:]])
        return (np.concatenate([p - p_des, a - a_des]), Jr, float(np.linalg.norm(p - p_des)),
                float(direction_error_rad(a, a_des)))

    return _solve(robot, residual, q0, restarts, seed, max_iter, tol_m, tol_rad)


def _as_floats(x: ArrayLike) -> NDArray[np.float64]:
    return np.asarray(x, dtype=float)

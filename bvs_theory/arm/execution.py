"""The arm's own execution of Cartesian commands, for one run or many at once (docs/theory/laws.md).

At the Cartesian level the law's increment ``dx = (X, Y, Z [mm], rot X, rot Z [deg])`` (rotation
about world y commanded zero) is executed as the arm's own controller would: the next
configuration solves the commanded tool pose by Newton steps on the world-aligned geometric
Jacobian, warm-started at the current one (:func:`cartesian_steps`); a command that would
exceed a joint's maximum speed is slowed, scaled down uniformly and solved again
(:func:`speed_limited_steps`), never clipped joint by joint.

Every function works on M configurations at once (the runs of a lockstep batch): the tool
kinematics of all of them is one :class:`~bvs_theory.arm.kinematics.BatchKinematics` call per Newton
step (none for the first: the caller hands in the kinematics it has; the last one's are handed back),
the minimum-norm steps one stacked solve of the normal equations (an SVD where that misses).
:func:`cartesian_step` and :func:`speed_limited_step` are the batch of one. A run whose command fails gets its message;
the others go on.

Two ways to execute (``line``): ``None`` or a row of NaN, the full tool pose (an industrial
controller's 6-D target); a unit direction of p1 -> p2 in the tool frame, only the tool point and
that line's direction, each step the minimum-norm joint motion with the rotation rows on a basis
of the plane normal to the line (the arm does not wind its wrist about the line, which the
cameras cannot see).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from bvs_theory.arm.kinematics import ToolKinematics, kinematics_of
from bvs_theory.arm.robot import Robot
from bvs_theory.core.geometry import cross3, dot_last, rotation_from_vector, rotation_vector

__all__ = ["CartesianStepError", "cartesian_step", "cartesian_steps", "command_targets", "joint_difference",
           "joint_integrate", "kinematics_of", "speed_limited_step", "speed_limited_steps", "within_limits"]

Array = NDArray[np.float64]
#: Residual below which a Cartesian command counts as executed (m, rad).
EXEC_TOL = (1e-7, 1e-7)
#: Singular values at or below this fraction of the largest are dropped by the Newton step (``lstsq``'s rcond).
_RCOND = 1e-10
#: Up to this many systems (or rotations), NumPy's one-matrix routines in a loop are faster than stacked ones.
_FEW = 8


class CartesianStepError(RuntimeError):
    """The arm could not execute a Cartesian command (singular or unreachable)."""


def _euclidean(robot: Robot) -> bool:
    return kinematics_of(robot).euclidean


def joint_integrate(robot: Robot, q: Array, dq: Array) -> Array:
    """``pin.integrate`` of M configurations (M, nq) by joint motions (M, nv)."""
    if _euclidean(robot):
        return q + dq
    return np.array([pin.integrate(robot.model, qi, vi) for qi, vi in zip(q, dq, strict=True)]).reshape(q.shape)


def joint_difference(robot: Robot, q0: Array, q1: Array) -> Array:
    """``pin.difference`` (M, nv) from configurations ``q0`` to ``q1`` (M, nq)."""
    if _euclidean(robot):
        return q1 - q0
    return np.array([pin.difference(robot.model, a, b) for a, b in zip(q0, q1, strict=True)]).reshape(-1, robot.nv)


def within_limits(robot: Robot, q: Array) -> NDArray[np.bool_]:
    """Per configuration (M, nq): :meth:`Robot.within_limits`."""
    return np.logical_and.reduce((q >= robot.lower) & (q <= robot.upper), axis=-1)


def command_targets(p_m: Array, R: Array, dx: Array) -> tuple[Array, Array]:
    """Tool poses after Cartesian increments ``dx`` (M, 5) (mm, deg) about the world axes at the tool point:
    ``p_m + dX`` (M, 3) and ``exp([w]x) R`` (M, 3, 3), ``w = (rot X, 0, rot Z)``."""
    w = np.zeros((dx.shape[0], 3))
    w[:, 0], w[:, 2] = np.radians(dx[:, 3]), np.radians(dx[:, 4])
    return p_m + dx[:, :3] * 1e-3, rotation_from_vector(w) @ R


def _lstsq(J: Array, err: Array) -> Array:
    """Minimum-norm least-squares solutions of M systems ``J (M, r, nv) x = err (M, r)`` (``np.linalg.lstsq``
    with rcond 1e-10, which it is for a few systems; for more, one stacked SVD with the same cut-off)."""
    if J.shape[0] <= _FEW:
        return np.array([np.linalg.lstsq(Ji, ei, rcond=_RCOND)[0] for Ji, ei in zip(J, err, strict=True)])
    U, sig, Vt = np.linalg.svd(J, full_matrices=False)
    keep = sig > _RCOND * sig[:, :1]
    coef = np.where(keep, 1.0 / np.where(keep, sig, 1.0), 0.0) * np.einsum("mji,mj->mi", U, err)
    return np.einsum("mij,mi->mj", Vt, coef)


def _min_norm_step(A: Array, b: Array) -> Array:
    """The minimum-norm solutions of M systems ``A (M, r, nv) x = b (M, r)`` of full row rank,
    ``x = A^T (A A^T)^-1 b`` (one stacked solve: a few us per system, against tens for an SVD).

    A system whose solution misses ``b`` by more than 1e-9 relative (rank-deficient or badly
    conditioned: the normal equations square the condition number) is solved by :func:`_lstsq`
    instead, as is every system of a stack that holds an exactly singular one.
    """
    At = np.swapaxes(A, 1, 2)
    try:
        x = (At @ np.linalg.solve(A @ At, b[..., None]))[..., 0]
    except np.linalg.LinAlgError:
        return _lstsq(A, b)
    with np.errstate(invalid="ignore", over="ignore"):
        r = (A @ x[..., None])[..., 0] - b
        bad = ~(dot_last(r, r) <= 1e-18 * dot_last(b, b) + 1e-300)
    if bad.any():
        x[bad] = _lstsq(A[bad], b[bad])
    return x


def _plane_basis(d: Array) -> Array:
    """Two orthonormal rows (M, 2, 3) normal to the unit vectors ``d`` (M, 3) (Duff et al. 2017,
    "Building an orthonormal basis, revisited": branch-free, no normalisation)."""
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    sign = np.copysign(1.0, z)
    a = -1.0 / (sign + z)
    b = x * y * a
    B = np.empty((d.shape[0], 2, 3))
    B[:, 0, 0], B[:, 0, 1], B[:, 0, 2] = 1.0 + sign * x * x * a, sign * b, -sign * x
    B[:, 1, 0], B[:, 1, 1], B[:, 1, 2] = b, sign + y * y * a, -y
    return B


def _rotation_vectors(R: Array) -> Array:
    """:func:`~bvs_theory.core.geometry.rotation_vector` of M rotations (M, 3, 3), one by one for a few."""
    if R.shape[0] <= _FEW:
        return np.array([rotation_vector(Ri) for Ri in R]).reshape(-1, 3)
    return rotation_vector(R)


def cartesian_steps(robot: Robot, kinematics: Callable[[Array], ToolKinematics], q: Array, p_target: Array,
                    R_target: Array, line: Array, max_iter: int = 8, *, start: ToolKinematics | None = None
                    ) -> tuple[Array, list[str | None], ToolKinematics]:
    """Configurations that execute M Cartesian commands, by Newton steps warm-started at ``q``.

    Parameters
    ----------
    robot : Robot
    kinematics : callable
        :func:`kinematics_of` the arm.
    q : ndarray, shape (M, nq)
    p_target : ndarray, shape (M, 3)
        Tool point targets, m, world frame.
    R_target : ndarray, shape (M, 3, 3)
        Commanded tool orientations.
    line : ndarray, shape (M, 3)
        Per run the unit direction of p1 -> p2 in the tool frame ("line" execution), or NaN ("pose").
    start : ToolKinematics, optional
        The kinematics of ``q``, if the caller has it (the first Newton step then computes none).

    Returns
    -------
    q_next : ndarray, shape (M, nq)
    failures : list of M str or None
        Per run None, or why its command was not executed (the residual stays above 1e-7 m /
        1e-7 rad: singular configuration or out of reach); its row of ``q_next`` is then the last iterate.
    reached : ToolKinematics
        The kinematics of ``q_next`` (computed by the last Newton step; NaN in a failed run's rows).
    """
    by_line = np.isfinite(line[:, 0])
    if by_line.all() or not by_line.any():
        return _newton(robot, kinematics, q, p_target, R_target, line if by_line.all() else None, max_iter, start)
    q_next, failures = np.array(q, dtype=float), [None] * q.shape[0]
    pieces = []
    for rows, mode in ((np.flatnonzero(by_line), line), (np.flatnonzero(~by_line), None)):
        q_rows, f_rows, kin_rows = _newton(robot, kinematics, q[rows], p_target[rows], R_target[rows],
                                           None if mode is None else mode[rows], max_iter,
                                           None if start is None else _take(start, rows))
        q_next[rows] = q_rows
        pieces.append((rows, kin_rows))
        for i, f in zip(rows.tolist(), f_rows, strict=True):
            failures[i] = f
    return q_next, failures, _assemble(pieces, q.shape[0], robot.nv)


def _nan_kinematics(m: int, nv: int) -> ToolKinematics:
    return ToolKinematics(np.full((m, 3), np.nan), np.full((m, 3, 3), np.nan), np.full((m, 6, nv), np.nan))


def _take(kin: ToolKinematics, rows: Array) -> ToolKinematics:
    """The rows ``rows`` of ``kin``."""
    return ToolKinematics(kin.p_m[rows], kin.R[rows], kin.jacobian[rows])


def _put(kin: ToolKinematics, rows: Array, values: ToolKinematics) -> None:
    """Write ``values`` into the rows ``rows`` of ``kin``."""
    kin.p_m[rows], kin.R[rows], kin.jacobian[rows] = values.p_m, values.R, values.jacobian


def _newton(robot: Robot, kinematics: Callable[[Array], ToolKinematics], q: Array, p_target: Array,
            R_target: Array, line: Array | None, max_iter: int, start: ToolKinematics | None
            ) -> tuple[Array, list[str | None], ToolKinematics]:
    """:func:`cartesian_steps` of commands executed the same way (``line`` (M, 3), or None: the pose)."""
    q = np.array(q, dtype=float)
    m = q.shape[0]
    rows = np.arange(m)  # the runs still iterating, and their data below
    q_it, p_t, R_t, ln = q, p_target, R_target, line
    failures: list[str | None] = [None] * m
    pieces: list[tuple[Array, ToolKinematics]] = []  # the kinematics of the runs done, as they finish
    for it in range(max_iter):
        kin = start if it == 0 and start is not None else kinematics(q_it)
        dp = p_t - kin.p_m
        if ln is None:
            w = _rotation_vectors(R_t @ np.swapaxes(kin.R, 1, 2))
        else:
            d, d_target = (kin.R @ ln[..., None])[..., 0], (R_t @ ln[..., None])[..., 0]
            cross = cross3(d, d_target)
            sin_a = np.sqrt(dot_last(cross, cross))
            turn = np.arctan2(sin_a, dot_last(d, d_target)) / np.where(sin_a > 1e-15, sin_a, np.inf)
            w = cross * turn[:, None]
        pos_err, rot_err = dot_last(dp, dp), dot_last(w, w)  # squared
        done = (pos_err < EXEC_TOL[0] ** 2) & (rot_err < EXEC_TOL[1] ** 2)
        J = kin.jacobian
        if done.all():
            q[rows] = q_it
            pieces.append((rows, kin))
            return q, failures, _assemble(pieces, m, robot.nv)
        if done.any():
            q[rows[done]] = q_it[done]
            pieces.append((rows[done], _take(kin, done)))
            go = ~done
            rows, q_it, p_t, R_t, dp, w, J = rows[go], q_it[go], p_t[go], R_t[go], dp[go], w[go], J[go]
            pos_err, rot_err = pos_err[go], rot_err[go]
            if ln is not None:
                ln, d = ln[go], d[go]
        if ln is None:
            step = _min_norm_step(J, np.concatenate([dp, w], axis=1))
        else:  # the rotation about the line dropped: the system on a basis of the plane normal to it, 5 rows
            B = _plane_basis(d)
            A = np.concatenate([J[:, :3], B @ J[:, 3:]], axis=1)
            step = _min_norm_step(A, np.concatenate([dp, (B @ w[..., None])[..., 0]], axis=1))
        q_it = joint_integrate(robot, q_it, step)
    q[rows] = q_it
    for i, pos, rot in zip(rows.tolist(), np.sqrt(pos_err).tolist(), np.sqrt(rot_err).tolist(), strict=True):
        failures[i] = (f"Cartesian command not executed: residual {pos * 1e3:.3g} mm, {np.degrees(rot):.3g} deg after "
                       f"{max_iter} Newton steps (singular or unreachable)")
    return q, failures, _assemble(pieces, m, robot.nv)


def _assemble(pieces: list[tuple[Array, ToolKinematics]], m: int, nv: int) -> ToolKinematics:
    """The kinematics of M runs from pieces (rows, their kinematics); NaN in rows of no piece."""
    if len(pieces) == 1 and pieces[0][0].size == m:  # every run in one piece, in order
        return pieces[0][1]
    out = _nan_kinematics(m, nv)
    for rows, kin in pieces:
        _put(out, rows, kin)
    return out


def speed_limited_steps(robot: Robot, kinematics: Callable[[Array], ToolKinematics], q: Array, p_m: Array,
                        R_reported: Array, dx: Array, line: Array, period_s: float, tries: int = 8, *,
                        start: ToolKinematics | None = None
                        ) -> tuple[Array, Array, Array, list[str | None], ToolKinematics]:
    """Execute M Cartesian increments ``dx`` (M, 5) within the joints' maximum speeds.

    A command whose joint motion over ``period_s`` would exceed some joint's
    :attr:`~bvs_theory.arm.robot.Robot.max_joint_speed` is slowed, as an industrial controller's
    speed override does: the whole increment is scaled down uniformly (same direction, shorter
    step along it) and solved again, never clipped joint by joint.

    ``q`` (M, nq), ``p_m`` (M, 3) and ``R_reported`` (M, 3, 3) the current configuration and reported
    tool pose, ``line`` and ``start`` (the kinematics of ``q``, optional) as in :func:`cartesian_steps`.
    Returns the next configurations (M, nq), their commanded tool rotations (M, 3, 3), the scale
    applied to each ``dx`` (M,) (1.0 when nothing was slowed), per run None or why its command failed
    (the row's other outputs are then meaningless) and the kinematics of the next configurations.
    """
    m = q.shape[0]
    limit = robot.max_joint_speed * period_s
    scale = np.ones(m)
    q_next, R_next = np.array(q, dtype=float), np.array(R_reported, dtype=float)
    failures: list[str | None] = [None] * m
    pieces: list[tuple[Array, ToolKinematics]] = []  # the kinematics of the configurations reached
    rows = np.arange(m)  # the commands still to execute, and their data below
    q_r, p_r, R_r, dx_r, line_r, start_r = q, p_m, R_reported, dx, line, start
    ratio = np.zeros(0)
    for _ in range(tries):
        p_t, R_t = command_targets(p_r, R_r, scale[rows, None] * dx_r)
        solved, failed, solved_kin = cartesian_steps(robot, kinematics, q_r, p_t, R_t, line_r, start=start_r)
        ratio = np.maximum.reduce(np.abs(joint_difference(robot, q_r, solved)) / limit, axis=1)
        ok = np.array([f is None for f in failed])
        fits = ok & (ratio <= 1.0)
        q_next[rows[fits]], R_next[rows[fits]] = solved[fits], R_t[fits]
        pieces.append((rows, solved_kin) if fits.all() else (rows[fits], _take(solved_kin, fits)))
        if not ok.all():
            for i, f in zip(rows.tolist(), failed, strict=True):
                if f is not None:
                    failures[i] = f
        slow = ok & ~fits
        if not slow.any():
            return q_next, R_next, scale, failures, _assemble(pieces, m, robot.nv)
        rows, ratio = rows[slow], ratio[slow]
        q_r, p_r, R_r, dx_r, line_r = q_r[slow], p_r[slow], R_r[slow], dx_r[slow], line_r[slow]
        start_r = None if start_r is None else _take(start_r, slow)
        scale[rows] *= 0.99 / ratio  # the joint step is ~linear in dx for a small step
    for i, r in zip(rows.tolist(), ratio.tolist(), strict=True):
        failures[i] = (f"Cartesian command not executed within the joint speed limits: still {r:.3g} times a "
                       f"joint's max speed after {tries} tries (near a singularity)")
    return q_next, R_next, scale, failures, _assemble(pieces, m, robot.nv)


def _line_row(line_tool: Array | None) -> Array:
    return np.full((1, 3), np.nan) if line_tool is None else np.asarray(line_tool, dtype=float).reshape(1, 3)


def cartesian_step(robot: Robot, q: Array, p_target: Array, R_target: Array, line_tool: Array | None,
                   max_iter: int = 8) -> Array:
    """:func:`cartesian_steps` of one command: the configuration (nq,) that executes the tool target
    ``(p_target [m] (3,), R_target (3, 3))``; ``line_tool`` (3,) or None ("pose").

    Raises
    ------
    CartesianStepError
        The residual stays above 1e-7 m / 1e-7 rad (singular configuration or out of reach).
    """
    q_next, failures, _ = cartesian_steps(robot, kinematics_of(robot), np.asarray(q, dtype=float)[None],
                                          np.asarray(p_target, dtype=float)[None],
                                          np.asarray(R_target, dtype=float)[None], _line_row(line_tool), max_iter)
    if failures[0] is not None:
        raise CartesianStepError(failures[0])
    return q_next[0]


def speed_limited_step(robot: Robot, q: Array, p_m: Array, R_reported: Array, dx: Array, line_tool: Array | None,
                       period_s: float, tries: int = 8) -> tuple[Array, Array, float]:
    """:func:`speed_limited_steps` of one command: the next configuration (nq,), its commanded tool
    rotation (3, 3) and the scale applied to ``dx``. Raises :class:`CartesianStepError`."""
    q_next, R_next, scale, failures, _ = speed_limited_steps(
        robot, kinematics_of(robot), np.asarray(q, dtype=float)[None], np.asarray(p_m, dtype=float)[None],
        np.asarray(R_reported, dtype=float)[None], np.asarray(dx, dtype=float)[None], _line_row(line_tool),
        period_s, tries)
    if failures[0] is not None:
        raise CartesianStepError(failures[0])
    return q_next[0], R_next[0], float(scale[0])

"""Rotations, Euler angles and poses, in the conventions of docs/theory/ section 1.

Conventions
-----------
* Elementary rotations ``Rx, Ry, Rz`` are active, right-handed rotations.
* Orientation of a pose is the "xyz" Euler triple ``(psi, theta, phi)`` with
  ``R = Rx(psi) @ Ry(theta) @ Rz(phi)`` (paper eq. 4).
* A pose is ``(X, Y, Z, psi, theta, phi)`` in (mm, mm, mm, deg, deg, deg) at the
  edges (configs, CLI, tables) and a 4 x 4 homogeneous transform in SI (m) inside.
* Orientation errors are computed on rotation matrices, never by subtracting
  Euler angles (the paper's desired theta = 89.2 deg is next to the singularity).

All functions broadcast over leading dimensions: an angle array of shape ``(...)``
gives rotations of shape ``(..., 3, 3)``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "cross3",
    "dot_last",
    "Rx",
    "Ry",
    "Rz",
    "euler_xyz_to_matrix",
    "matrix_to_euler_xyz",
    "pose_to_transform",
    "transform_to_pose",
    "pose_mm_deg_to_position_rotation",
    "rotation_error_rad",
    "rotation_vector",
    "rotation_from_vector",
    "direction_error_rad",
    "wrap_deg",
    "wrap_rad",
    "skew",
]

#: |cos(theta)| below which the xyz Euler decomposition is treated as singular.
_GIMBAL_EPS = 1e-9


def _elementary(angle_rad: ArrayLike, axis: int) -> NDArray[np.float64]:
    a = np.asarray(angle_rad, dtype=float)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    i, j = [k for k in range(3) if k != axis]
    R[..., axis, axis] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    # Right-handed: for the cyclic order (axis, i, j), R[i, j] = -s, R[j, i] = s.
    sign = 1.0 if (axis, i, j) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    R[..., i, j] = -sign * s
    R[..., j, i] = sign * s
    return R


def Rx(angle_rad: ArrayLike) -> NDArray[np.float64]:
    """Rotation about x by ``angle_rad`` (rad); shape ``(..., 3, 3)``."""
    return _elementary(angle_rad, 0)


def Ry(angle_rad: ArrayLike) -> NDArray[np.float64]:
    """Rotation about y by ``angle_rad`` (rad); shape ``(..., 3, 3)``."""
    return _elementary(angle_rad, 1)


def Rz(angle_rad: ArrayLike) -> NDArray[np.float64]:
    """Rotation about z by ``angle_rad`` (rad); shape ``(..., 3, 3)``."""
    return _elementary(angle_rad, 2)


def euler_xyz_to_matrix(euler_rad: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix ``Rx(psi) Ry(theta) Rz(phi)`` of docs/theory/conventions.md.

    Parameters
    ----------
    euler_rad : array_like, shape (..., 3)
        ``(psi, theta, phi)`` in rad.

    Returns
    -------
    R : ndarray, shape (..., 3, 3)
    """
    e = np.asarray(euler_rad, dtype=float)
    if e.shape[-1:] != (3,):
        raise ValueError(f"euler angles must have shape (..., 3), got {e.shape}")
    # Closed form of Rx(a) Ry(b) Rz(c) (fast for large batches).
    c, s = np.cos(e), np.sin(e)  # two calls on contiguous data, not six on strided columns
    ca, cb, cc = c[..., 0], c[..., 1], c[..., 2]
    sa, sb, sc = s[..., 0], s[..., 1], s[..., 2]
    R = np.empty(e.shape[:-1] + (3, 3))
    R[..., 0, 0] = cb * cc
    R[..., 0, 1] = -cb * sc
    R[..., 0, 2] = sb
    R[..., 1, 0] = ca * sc + sa * sb * cc
    R[..., 1, 1] = ca * cc - sa * sb * sc
    R[..., 1, 2] = -sa * cb
    R[..., 2, 0] = sa * sc - ca * sb * cc
    R[..., 2, 1] = sa * cc + ca * sb * sc
    R[..., 2, 2] = ca * cb
    return R


def matrix_to_euler_xyz(R: ArrayLike) -> NDArray[np.float64]:
    """Inverse of :func:`euler_xyz_to_matrix`.

    Returns ``(psi, theta, phi)`` in rad with ``theta`` in [-pi/2, pi/2] and
    ``psi, phi`` in (-pi, pi]. At the singularity ``|theta| = pi/2`` only
    ``psi +- phi`` is defined; ``phi = 0`` is returned there.

    Parameters
    ----------
    R : array_like, shape (..., 3, 3)

    Returns
    -------
    euler_rad : ndarray, shape (..., 3)
    """
    R = np.asarray(R, dtype=float)
    # R = [[cb cc, -cb sc, sb], [., ., -sa cb], [., ., ca cb]]
    cb = np.hypot(R[..., 0, 0], R[..., 0, 1])
    theta = np.arctan2(R[..., 0, 2], cb)
    regular = cb > _GIMBAL_EPS
    psi = np.where(regular, np.arctan2(-R[..., 1, 2], R[..., 2, 2]),
                   np.arctan2(R[..., 2, 1], R[..., 1, 1]))
    phi = np.where(regular, np.arctan2(-R[..., 0, 1], R[..., 0, 0]), 0.0)
    return np.stack([psi, theta, phi], axis=-1)


def pose_mm_deg_to_position_rotation(
    pose_mm_deg: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Split a pose ``(X, Y, Z [mm], psi, theta, phi [deg])`` into SI parts.

    Parameters
    ----------
    pose_mm_deg : array_like, shape (..., 6)

    Returns
    -------
    p_m : ndarray, shape (..., 3)
        Position of the tool point in the world frame, m.
    R : ndarray, shape (..., 3, 3)
        Tool orientation (tool axes as columns, in world coordinates).
    """
    pose = np.asarray(pose_mm_deg, dtype=float)
    if pose.shape[-1:] != (6,):
        raise ValueError(f"a pose must have 6 numbers (X, Y, Z, psi, theta, phi), got shape {pose.shape}")
    return pose[..., :3] * 1e-3, euler_xyz_to_matrix(np.deg2rad(pose[..., 3:]))


def pose_to_transform(pose_mm_deg: ArrayLike) -> NDArray[np.float64]:
    """Homogeneous transform (SI, m) of a pose in (mm, deg); shape ``(..., 4, 4)``."""
    p, R = pose_mm_deg_to_position_rotation(pose_mm_deg)
    T = np.zeros(p.shape[:-1] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def transform_to_pose(T: ArrayLike) -> NDArray[np.float64]:
    """Pose ``(X, Y, Z [mm], psi, theta, phi [deg])`` of a 4 x 4 transform in m."""
    T = np.asarray(T, dtype=float)
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"a transform must have shape (..., 4, 4), got {T.shape}")
    euler = np.rad2deg(matrix_to_euler_xyz(T[..., :3, :3]))
    return np.concatenate([T[..., :3, 3] * 1e3, euler], axis=-1)


def rotation_error_rad(R_a: ArrayLike, R_b: ArrayLike) -> NDArray[np.float64]:
    """Angle of the relative rotation ``R_a^T R_b`` in [0, pi] (rad).

    Uses ``atan2(|vee(R - R^T)| / 2, (tr R - 1) / 2)``, accurate near 0 and pi.
    """
    R = np.swapaxes(np.asarray(R_a, dtype=float), -1, -2) @ np.asarray(R_b, dtype=float)
    cos_a = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                  R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    sin_a = np.linalg.norm(w, axis=-1) / 2.0
    return np.arctan2(sin_a, cos_a)


#: Cyclic index shifts of 3-vectors: ``a x b = a[_NEXT] b[_AFTER] - a[_AFTER] b[_NEXT]``.
_NEXT, _AFTER = np.array([1, 2, 0]), np.array([2, 0, 1])


def cross3(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Cross product of 3-vectors of shape ``(..., 3)`` (broadcast), the same arithmetic as
    :func:`numpy.cross` without its axis handling (which costs ~20 µs a call on one vector): the
    components taken in the orders (1, 2, 0) and (2, 0, 1), four ``take`` calls in all."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.take(_NEXT, -1) * b.take(_AFTER, -1) - a.take(_AFTER, -1) * b.take(_NEXT, -1)


def dot_last(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Dot products along the last axis of arrays of one shape ``(..., n)`` -> ``(...)``: ``np.sum(a * b, -1)``
    in two ufunc calls (``np.einsum`` and ``np.sum`` cost 2-4 us more a call through their wrappers)."""
    return np.add.reduce(a * b, axis=-1)


def direction_error_rad(d_a: ArrayLike, d_b: ArrayLike) -> NDArray[np.float64]:
    """Angle (rad, in [0, pi]) between direction vectors of shape ``(..., 3)``."""
    a = np.asarray(d_a, dtype=float)
    b = np.asarray(d_b, dtype=float)
    return np.arctan2(np.linalg.norm(cross3(a, b), axis=-1), np.sum(a * b, axis=-1))


def wrap_deg(angle_deg: ArrayLike, *, out: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """Wrap angles (deg) to (-180, 180]: ``180 - mod(180 - a, 360)``.

    ``out``: an array of the input's shape to write the result to (it may be ``angle_deg``
    itself, e.g. the angle columns of an error vector): no temporaries.
    """
    a = np.subtract(180.0, angle_deg, out=out, dtype=float)
    a = np.mod(a, 360.0, out=out)
    return np.subtract(180.0, a, out=out)


def wrap_rad(angle_rad: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles (rad) to (-pi, pi]."""
    a = np.asarray(angle_rad, dtype=float)
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


#: ``[w]x`` as ``(0, w0, w1, w2)[_SKEW_AT] * _SKEW_SIGN``.
_SKEW_AT = np.array([[0, 3, 2], [3, 0, 1], [2, 1, 0]])
_SKEW_SIGN = np.array([[0.0, -1.0, 1.0], [1.0, 0.0, -1.0], [-1.0, 1.0, 0.0]])


def skew(w: ArrayLike) -> NDArray[np.float64]:
    """Skew-symmetric matrix ``[w]x`` with ``[w]x v = w x v``; shape ``(..., 3, 3)``."""
    w = np.asarray(w, dtype=float)
    padded = np.concatenate([np.zeros(w.shape[:-1] + (1,)), w], axis=-1)
    return padded.take(_SKEW_AT, -1) * _SKEW_SIGN


def rotation_vector(R: ArrayLike) -> NDArray[np.float64]:
    """Axis-angle vector ``w`` (rad, ``|w|`` in [0, pi]) with ``exp([w]x) = R``.

    Shape (..., 3, 3) -> (..., 3). Near ``pi`` the axis comes from the symmetric part
    ``n n^T = ((R + R^T)/2 - cos(a) I) / (1 - cos(a))``; at exactly ``pi`` either sign is valid.
    """
    R = np.asarray(R, dtype=float)
    if R.shape == (3, 3):
        return _rotation_vector_single(R)
    angle = rotation_error_rad(np.broadcast_to(np.eye(3), R.shape), R)
    vee = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    sin_a, cos_a = np.sin(angle), np.cos(angle)
    # Regular case: vee = 2 sin(a) n; angle / (2 sin a) -> 1/2 as a -> 0.
    regular = vee * np.where(sin_a > 1e-12, angle / (2.0 * np.where(sin_a > 1e-12, sin_a, 1.0)), 0.5)[..., None]
    # Near pi: largest column of n n^T, sign from vee where it is informative.
    nnT = (0.5 * (R + np.swapaxes(R, -1, -2)) - cos_a[..., None, None] * np.eye(3)) / np.maximum(
        1.0 - cos_a, 1e-12)[..., None, None]
    k = np.argmax(np.diagonal(nnT, axis1=-2, axis2=-1), axis=-1)
    col = np.take_along_axis(nnT, k[..., None, None], axis=-1)[..., 0]
    n = col / np.maximum(np.linalg.norm(col, axis=-1, keepdims=True), 1e-300)
    n = n * np.where(np.sum(n * vee, axis=-1) < 0, -1.0, 1.0)[..., None]
    return np.where((cos_a < -0.99)[..., None], n * angle[..., None], regular)


def _rotation_vector_single(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`rotation_vector` of one matrix with scalar arithmetic (the closed loop's hot path)."""
    vx, vy, vz = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    sin2 = math.sqrt(vx * vx + vy * vy + vz * vz)  # 2 sin(a)
    cos_a = (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0
    angle = math.atan2(sin2 / 2.0, cos_a)
    if cos_a >= -0.99:
        scale = angle / sin2 if sin2 > 1e-12 else 0.5
        return np.array([vx * scale, vy * scale, vz * scale])
    return rotation_vector(R[None])[0]  # near pi: the symmetric-part formula


def rotation_from_vector(w_rad: ArrayLike) -> NDArray[np.float64]:
    """Rodrigues' formula: ``exp([w]x)`` for axis-angle vectors ``w`` (rad), shape (..., 3)."""
    w = np.asarray(w_rad, dtype=float)
    angle = np.sqrt(dot_last(w, w))[..., None, None]
    K = skew(w)
    small = angle < 1e-8
    safe = np.where(small, 1.0, angle)
    a = np.where(small, 1.0, np.sin(safe) / safe)
    b = np.where(small, 0.5, (1.0 - np.cos(safe)) / safe**2)
    return np.eye(3) + a * K + b * (K @ K)

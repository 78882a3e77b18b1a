"""Image features of the two marked points and their image Jacobian (docs/theory/features.md).

For a tool pose (position ``p`` of the tool point, orientation ``R``):
``p1 = p`` and ``p2 = p + R @ p2_offset``. In camera ``i``:

* ``(ui, vi)`` = pixel coordinates of p1 (px);
* ``thi = atan2(v(p2) - v(p1), u(p2) - u(p1))`` in degrees, in (-180, 180].

The full feature vector, in the paper's order, is ``s = (u1, v1, th1, u2, v2, th2)``.
The controller uses the 5-feature selection ``(u1, u2, v1, th1, th2)`` (paper
Figs. 7-8), paired with the Cartesian axes ``(X, Y, Z, rot X, rot Z)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvs_theory.core.geometry import cross3, pose_mm_deg_to_position_rotation, wrap_deg
from bvs_theory.vision.camera import Camera, Rig, RigStack

__all__ = [
    "FEATURE_NAMES",
    "FEATURE_UNITS",
    "PER_MM_DEG",
    "SELECT5",
    "SELECT5_NAMES",
    "TWIST5",
    "FeatureResult",
    "marker_points",
    "features",
    "features_from_pixels",
    "features_of_pose",
    "select5",
    "feature_error5",
    "feature_rates",
    "image_jacobian",
    "image_jacobian5",
]

FEATURE_NAMES = ("u1", "v1", "th1", "u2", "v2", "th2")
FEATURE_UNITS = ("px", "px", "deg", "px", "px", "deg")
#: Indices into ``s`` of the controller's features (u1, u2, v1, th1, th2).
SELECT5 = (0, 3, 1, 2, 5)
SELECT5_NAMES = tuple(FEATURE_NAMES[i] for i in SELECT5)
_SELECT5 = np.array(SELECT5)
#: Indices into the twist (vx, vy, vz, wx, wy, wz) of the controlled axes (X, Y, Z, rot X, rot Z).
TWIST5 = (0, 1, 2, 3, 5)
#: Multiplies the columns of :func:`image_jacobian5` (per m, m, m, rad, rad) into per mm, mm, mm, deg, deg.
PER_MM_DEG = np.array([1e-3, 1e-3, 1e-3, np.pi / 180, np.pi / 180])
PER_MM_DEG.flags.writeable = False
#: Segments shorter than this in an image (px) have no defined angle.
DEGENERATE_PX = 1e-6


@dataclass(frozen=True, eq=False)
class FeatureResult:
    """Features of N poses seen by the two cameras.

    Attributes
    ----------
    s : ndarray, shape (N, 6)
        ``(u1, v1, th1, u2, v2, th2)`` in (px, px, deg, px, px, deg). A camera's three
        entries are NaN when p1 or p2 is not in front of it; its angle is NaN when the
        segment is degenerate in its image.
    uv_px : ndarray, shape (N, 2, 2, 2)
        Pixels indexed ``[pose, camera, point (p1, p2), (u, v)]``.
    depth_m : ndarray, shape (N, 2, 2)
        ``Zc`` indexed ``[pose, camera, point]``.
    in_front, in_image, degenerate : ndarray of bool, shape (N, 2)
        Per camera: both points have ``Zc > 0``; both points are inside the image
        (shrunk by the margin); the segment is shorter than ``DEGENERATE_PX``.
    """

    s: NDArray[np.float64]
    uv_px: NDArray[np.float64]
    depth_m: NDArray[np.float64]
    in_front: NDArray[np.bool_]
    in_image: NDArray[np.bool_]
    degenerate: NDArray[np.bool_]

    @property
    def visible(self) -> NDArray[np.bool_]:
        """Per camera, both markers are in front and inside the image; shape (N, 2)."""
        return self.in_front & self.in_image

    @property
    def valid(self) -> NDArray[np.bool_]:
        """All six features are defined and both markers visible in both images; shape (N,)."""
        ok = self.visible & ~self.degenerate
        return ok[:, 0] & ok[:, 1]  # "&" beats np.all on an axis of 2

    def take(self, index: int) -> FeatureResult:
        """The result of pose ``index`` alone (arrays with a leading dimension 1)."""
        sl = slice(index, index + 1)
        return FeatureResult(self.s[sl], self.uv_px[sl], self.depth_m[sl], self.in_front[sl], self.in_image[sl],
                             self.degenerate[sl])

    def events(self, index: int = 0) -> list[dict[str, object]]:
        """Events of pose ``index``: markers behind a camera, outside an image, degenerate line."""
        out: list[dict[str, object]] = []
        for cam in range(2):
            name = f"camera{cam + 1}"
            if not self.in_front[index, cam]:
                depth = self.depth_m[index, cam]
                out.append({"camera": cam + 1, "kind": "behind_camera",
                            "detail": f"{name}: marker depth Zc = ({depth[0]:.4g}, {depth[1]:.4g}) m, "
                                      "must be > 0; features undefined"})
            elif not self.in_image[index, cam]:
                uv = self.uv_px[index, cam]
                out.append({"camera": cam + 1, "kind": "outside_image",
                            "detail": f"{name}: p1 at ({uv[0, 0]:.1f}, {uv[0, 1]:.1f}) px, "
                                      f"p2 at ({uv[1, 0]:.1f}, {uv[1, 1]:.1f}) px"})
            if self.in_front[index, cam] and self.degenerate[index, cam]:
                out.append({"camera": cam + 1, "kind": "degenerate_line",
                            "detail": f"{name}: p1 and p2 project to the same pixel (line along "
                                      "the line of sight); angle undefined"})
        return out


def marker_points(
    p_m: ArrayLike, R: ArrayLike, p2_offset_m: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """World positions of the markers: ``p1 = p``, ``p2 = p + R @ p2_offset``.

    Parameters
    ----------
    p_m : array_like, shape (..., 3)
        Tool point in the world frame, m.
    R : array_like, shape (..., 3, 3)
        Tool orientation.
    p2_offset_m : array_like, shape (3,) or (..., 3)
        p2 in the tool frame, m (one per pose in a batch of runs).

    Returns
    -------
    p1_m, p2_m : ndarray, shape (..., 3)
    """
    p = np.asarray(p_m, dtype=float)
    R = np.asarray(R, dtype=float)
    return p, p + (R @ np.asarray(p2_offset_m, dtype=float)[..., None])[..., 0]


def features_from_pixels(
    uv_px: ArrayLike, in_front: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Features ``s`` from the markers' pixels (used for true and for noisy measurements).

    Parameters
    ----------
    uv_px : array_like, shape (N, 2, 2, 2)
        Pixels indexed ``[pose, camera, point (p1, p2), (u, v)]``.
    in_front : array_like of bool, shape (N, 2)
        Both markers in front of camera ``i``; otherwise its three features are NaN.

    Returns
    -------
    s : ndarray, shape (N, 6)
        ``(u1, v1, th1, u2, v2, th2)`` (px, px, deg, ...); ``thi`` is NaN when degenerate.
    degenerate : ndarray of bool, shape (N, 2)
        The segment is shorter than ``DEGENERATE_PX`` in image ``i``.
    """
    uv = np.asarray(uv_px, dtype=float)
    in_front = np.asarray(in_front, dtype=bool)
    # (N, camera, (du, dv)) of p2 - p1, in Fortran order: du and dv each one contiguous block for
    # the atan2. atan2 is in [-pi, pi], -pi only for dv = -0.0; adding +0.0 turns -0.0 into +0.0,
    # so the angle lies in (-180, 180] as docs/theory/features.md requires.
    p1 = uv[:, :, 0]
    d = np.subtract(uv[:, :, 1], p1, order="F")
    d += 0.0
    d2 = d * d
    degenerate = d2[..., 0] + d2[..., 1] < DEGENERATE_PX**2
    s = np.empty((uv.shape[0], 2, 3))
    s[:, :, :2] = p1
    theta = s[:, :, 2]
    np.degrees(np.arctan2(d[..., 1], d[..., 0]), out=theta)
    theta[degenerate] = np.nan
    if not in_front.all():  # (every marker in front of both cameras: nothing to mask)
        s[~in_front] = np.nan
    return s.reshape(-1, 6), degenerate


def features(
    rig: Rig | RigStack, p_m: ArrayLike, R: ArrayLike, p2_offset_m: ArrayLike, *, margin_px: float = 0.0
) -> FeatureResult:
    """Features ``s = (u1, v1, th1, u2, v2, th2)`` of N tool poses.

    Parameters
    ----------
    rig : Rig, or RigStack of N rigs (pose i seen by rig i: the runs of a batch)
    p_m : array_like, shape (N, 3) or (3,)
        Tool point (= p1) in the world frame, m.
    R : array_like, shape (N, 3, 3) or (3, 3)
        Tool orientation.
    p2_offset_m : array_like, shape (3,) or (N, 3)
        p2 in the tool frame, m.
    margin_px : float
        The image is shrunk by this on every side for the ``in_image`` test.

    Returns
    -------
    FeatureResult
        Arrays with a leading dimension N (N = 1 for a single pose).
    """
    p = np.atleast_2d(np.asarray(p_m, dtype=float))
    R = np.asarray(R, dtype=float).reshape(-1, 3, 3)
    markers = np.empty((p.shape[0], 2, 3))  # (N, 2 points, 3)
    markers[:, 0], markers[:, 1] = marker_points(p, R, p2_offset_m)
    uv_pc, depth_pc = rig.project(markers)  # (N, 2 points, 2 cameras, ...): both cameras in one product
    inside = rig.in_image(uv_pc, margin_px)
    uv, depth = uv_pc.transpose(0, 2, 1, 3), depth_pc.transpose(0, 2, 1)  # (N, camera, point, ...)
    in_image = inside[:, 0] & inside[:, 1]  # both points; "&" beats np.all on an axis of 2
    in_front = np.minimum(depth_pc[:, 0], depth_pc[:, 1]) > 0  # both points (NaN depth: False)
    s, degenerate = features_from_pixels(uv, in_front)
    return FeatureResult(s, uv, depth, in_front, in_image, degenerate)


def features_of_pose(
    rig: Rig, pose_mm_deg: ArrayLike, p2_offset_m: ArrayLike, *, margin_px: float = 0.0
) -> FeatureResult:
    """:func:`features` of poses ``(X, Y, Z [mm], psi, theta, phi [deg])``, shape (N, 6) or (6,)."""
    p, R = pose_mm_deg_to_position_rotation(np.atleast_2d(np.asarray(pose_mm_deg, dtype=float)))
    return features(rig, p, R, p2_offset_m, margin_px=margin_px)


def select5(s: ArrayLike) -> NDArray[np.float64]:
    """The controller's features ``(u1, u2, v1, th1, th2)`` of ``s``, shape (..., 6) -> (..., 5)."""
    return np.asarray(s, dtype=float).T[_SELECT5].T  # an index on the first axis: cheaper than [..., idx]


def feature_error5(s: ArrayLike, s_star: ArrayLike) -> NDArray[np.float64]:
    """``e = select5(s) - select5(s*)`` (px, px, px, deg, deg), angles wrapped to (-180, 180]."""
    e = select5(s) - select5(s_star)
    wrap_deg(e[..., 3:], out=e[..., 3:])
    return e


def _point_jacobian(camera: Camera, P_w: NDArray) -> NDArray:
    """d(u, v)/dP_w (px/m) of world points, shape (N, 2, 3)."""
    Pc = camera.world2cam(P_w)
    k = camera.intrinsics
    X, Y, Z = Pc[..., 0], Pc[..., 1], Pc[..., 2]
    d = np.zeros(Pc.shape[:-1] + (2, 3))
    d[..., 0, 0] = k.ax_px / Z
    d[..., 0, 2] = -k.ax_px * X / Z**2
    d[..., 1, 1] = k.ay_px / Z
    d[..., 1, 2] = -k.ay_px * Y / Z**2
    return (d.reshape(-1, 3) @ camera.R_wc.T).reshape(d.shape)  # d(u,v)/dPc @ dPc/dPw, dPc/dPw = R_wc^T


def image_jacobian(rig: Rig, p_m: ArrayLike, R: ArrayLike, p2_offset_m: ArrayLike) -> NDArray[np.float64]:
    """Analytic Jacobian ``ds/dtwist`` of ``s = (u1, v1, th1, u2, v2, th2)``.

    The twist ``(vx, vy, vz, wx, wy, wz)`` is the tool's, taken at the tool point p1 on
    world-aligned axes: p1 moves with ``v``, p2 with ``v + w x (p2 - p1)``.

    Parameters
    ----------
    rig : Rig
    p_m : array_like, shape (N, 3) or (3,)
        Tool point, m.
    R : array_like, shape (N, 3, 3) or (3, 3)
        Tool orientation.
    p2_offset_m : array_like, shape (3,)
        p2 in the tool frame, m.

    Returns
    -------
    J : ndarray, shape (N, 6, 6)
        Rows ``u1, v1, th1, u2, v2, th2``; columns ``vx, vy, vz, wx, wy, wz``. Units:
        px/m and px/rad for the pixel rows, deg/m and deg/rad for the angle rows.
        Entries of a camera with a marker behind it, or with a degenerate segment
        (angle rows), are NaN-free but meaningless: check :func:`features` first.
    """
    p = np.atleast_2d(np.asarray(p_m, dtype=float))
    R = np.asarray(R, dtype=float).reshape(-1, 3, 3)
    p1, p2 = marker_points(p, R, p2_offset_m)
    n = p.shape[0]
    # The markers move with the twist as dp1 = v, dp2 = v + w x r (r = p2 - p1): a pixel row g of
    # d(u, v)/dp2 gives g . (w x r) = (r x g) . w on the rotation columns.
    r = (p2 - p1)[:, None, :]
    J = np.zeros((n, 6, 6))
    for cam_index, camera in enumerate(rig.cameras):
        uv1, _ = camera.project(p1)
        uv2, _ = camera.project(p2)
        duv1, duv2 = np.zeros((n, 2, 6)), np.zeros((n, 2, 6))  # d(u, v)/dtwist of p1 and p2
        duv1[:, :, :3] = _point_jacobian(camera, p1)
        duv2[:, :, :3] = _point_jacobian(camera, p2)
        duv2[:, :, 3:] = np.cross(r, duv2[:, :, :3])
        d = uv2 - uv1
        dd = duv2 - duv1
        r2 = np.sum(d**2, axis=-1)[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            dtheta = (d[:, 0:1] * dd[:, 1] - d[:, 1:2] * dd[:, 0]) / r2
        row = 3 * cam_index
        J[:, row : row + 2] = duv1
        J[:, row + 2] = np.degrees(dtheta)
    return J


def feature_rates(rig: Rig, p_m: ArrayLike, R: ArrayLike, p2_offset_m: ArrayLike,
                  twist: ArrayLike) -> NDArray[np.float64]:
    """Time derivatives ``ds/dt`` of the features of N poses moving with tool twists.

    The directional derivative of :func:`image_jacobian` (``image_jacobian(...) @ twist``)
    without forming the Jacobian: p1 moves with ``v``, p2 with ``v + w x (p2 - p1)``, each
    pixel with :meth:`Rig.pixel_rates`, and each segment angle ``th = atan2(dv, du)`` with
    ``(du d(dv) - dv d(du)) / (du^2 + dv^2)``.

    Parameters
    ----------
    rig, p_m, R, p2_offset_m
        As in :func:`image_jacobian`.
    twist : array_like, shape (N, 6) or (6,)
        ``(vx, vy, vz, wx, wy, wz)`` at p1 on world-aligned axes, m/s and rad/s.

    Returns
    -------
    s_dot : ndarray, shape (N, 6)
        ``(u1, v1, th1, u2, v2, th2)`` rates, px/s and deg/s; meaningless where :func:`features`
        is undefined (as :func:`image_jacobian`).
    """
    p = np.atleast_2d(np.asarray(p_m, dtype=float))
    R = np.asarray(R, dtype=float).reshape(-1, 3, 3)
    tw = np.atleast_2d(np.asarray(twist, dtype=float))
    p1, p2 = marker_points(p, R, p2_offset_m)
    markers, velocities = np.stack([p1, p2], axis=1), np.empty((p.shape[0], 2, 3))  # (N, point, 3)
    velocities[:, 0] = tw[:, :3]
    velocities[:, 1] = tw[:, :3] + cross3(tw[:, 3:], p2 - p1)
    uv, duv = rig.pixel_rates(markers, velocities)  # (N, point, camera, 2)
    d, dd = uv[:, 1] - uv[:, 0], duv[:, 1] - duv[:, 0]  # (N, camera, 2): the segment p1 -> p2
    s_dot = np.empty((p.shape[0], 2, 3))
    s_dot[:, :, :2] = duv[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        s_dot[:, :, 2] = np.degrees((d[..., 0] * dd[..., 1] - d[..., 1] * dd[..., 0]) / np.sum(d * d, axis=-1))
    return s_dot.reshape(-1, 6)


def image_jacobian5(rig: Rig, p_m: ArrayLike, R: ArrayLike, p2_offset_m: ArrayLike) -> NDArray[np.float64]:
    """The 5 x 5 block of :func:`image_jacobian`: rows (u1, u2, v1, th1, th2), columns (vx, vy, vz, wx, wz).

    Returns
    -------
    J5 : ndarray, shape (N, 5, 5)
        px/m, px/rad, deg/m, deg/rad as in :func:`image_jacobian`.
    """
    J = image_jacobian(rig, p_m, R, p2_offset_m)
    return J[:, list(SELECT5)][:, :, list(TWIST5)]

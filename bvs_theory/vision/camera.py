"""Pinhole cameras and the two-camera bi-axial parallel configuration (docs/theory/cameras.md).

Frames: world W (z up); camera frame C with x right (u grows), y down (v grows),
z along the optical axis. ``R_wc`` has the camera axes, written in W, as columns;
a world point ``P`` has camera coordinates ``Pc = R_wc^T (P - t_c)`` with ``t_c``
the optical centre in W (paper eq. 7). Pixels follow paper eq. 3:
``u = ax Xc/Zc + u0``, ``v = ay Yc/Zc + v0``.

Bi-axial parallel configuration (paper Fig. 2, docs/theory/cameras.md):

* camera 1: ``R_wc1 = Rx(psi1) B1 Rx(a) Ry(b) Rz(c)``, ``B1 = [x_w, -z_w, y_w]``
  (looks along +y at ``psi1 = 0``, ``psi1 < 0`` looks down);
* camera 2: ``R_wc2 = Ry(psi2) B2 Rx(a) Ry(b) Rz(c)``, ``B2 = [-y_w, -z_w, x_w]``
  (looks along +x at ``psi2 = 0``, ``psi2 > 0`` looks down);

``(a, b, c)`` is an optional misalignment about the camera's own axes (zero for
the ideal configuration).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvs_theory.core.geometry import Rx, Ry, Rz

__all__ = [
    "B1",
    "B2",
    "Intrinsics",
    "Camera",
    "Rig",
    "RigStack",
    "camera1_rotation",
    "camera2_rotation",
    "bi_axial_rig",
    "CameraSection",
    "rig_of",
    "world2cam",
    "cam2pixel",
]


def _frozen(a: ArrayLike, shape: tuple[int, ...], name: str) -> NDArray[np.float64]:
    arr = np.array(a, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


#: Camera 1 axes at psi1 = 0 (columns x_c, y_c, z_c in world coordinates).
B1 = _frozen([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]], (3, 3), "B1")
#: Camera 2 axes at psi2 = 0 (columns x_c, y_c, z_c in world coordinates).
B2 = _frozen([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]], (3, 3), "B2")


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of paper eq. 3.

    Attributes
    ----------
    ax_px, ay_px : float
        Magnifications ``f/dx`` and ``f/dy`` (px, i.e. focal length in pixels); > 0.
    u0_px, v0_px : float
        Principal point (px).
    width_px, height_px : int
        Image size (px); a pixel coordinate is inside when ``0 <= u <= width``.
    """

    ax_px: float
    ay_px: float
    u0_px: float
    v0_px: float
    width_px: int
    height_px: int

    def __post_init__(self) -> None:
        for name in ("ax_px", "ay_px", "u0_px", "v0_px"):
            value = getattr(self, name)
            if not np.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")
        if self.ax_px <= 0 or self.ay_px <= 0:
            raise ValueError(f"ax_px and ay_px must be > 0, got {self.ax_px}, {self.ay_px}")
        if self.width_px <= 0 or self.height_px <= 0:
            raise ValueError(f"image size must be > 0, got {self.width_px} x {self.height_px}")

    @classmethod
    def from_sensor(
        cls,
        resolution_px: tuple[int, int],
        sensor_mm: tuple[float, float],
        focal_mm: float,
        principal_point_px: tuple[float, float] | None = None,
    ) -> Intrinsics:
        """Intrinsics from resolution R1 x R2, sensor S1 x S2 (mm) and focal length (mm).

        ``dx = S1/R1``, ``dy = S2/R2``, ``ax = f/dx``, ``ay = f/dy`` (paper eqs. 2-3, 16);
        the principal point defaults to the image centre ``(R1/2, R2/2)``.
        """
        (r1, r2), (s1, s2) = resolution_px, sensor_mm
        if focal_mm <= 0 or s1 <= 0 or s2 <= 0 or r1 <= 0 or r2 <= 0:
            raise ValueError("focal length, sensor size and resolution must all be > 0")
        u0, v0 = (r1 / 2.0, r2 / 2.0) if principal_point_px is None else principal_point_px
        return cls(focal_mm * r1 / s1, focal_mm * r2 / s2, float(u0), float(v0), int(r1), int(r2))

    @property
    def K(self) -> NDArray[np.float64]:
        """Camera matrix ``[[ax, 0, u0], [0, ay, v0], [0, 0, 1]]`` (px)."""
        return np.array([[self.ax_px, 0.0, self.u0_px], [0.0, self.ay_px, self.v0_px], [0.0, 0.0, 1.0]])


def world2cam(P_w: ArrayLike, R_wc: ArrayLike, t_wc: ArrayLike) -> NDArray[np.float64]:
    """Camera coordinates ``Pc = R_wc^T (P_w - t_wc)`` of world points.

    Parameters
    ----------
    P_w : array_like, shape (..., 3)
        Points in the world frame, m.
    R_wc : array_like, shape (3, 3)
        Camera axes in world coordinates (columns).
    t_wc : array_like, shape (3,)
        Optical centre in the world frame, m.

    Returns
    -------
    Pc : ndarray, shape (..., 3)
        Points in the camera frame, m.
    """
    P = np.asarray(P_w, dtype=float)
    d = (P - np.asarray(t_wc, dtype=float)).reshape(-1, 3)  # 2-D: one BLAS call, not a stack of them
    return (d @ np.asarray(R_wc, dtype=float)).reshape(P.shape)


def cam2pixel(Pc: ArrayLike, intrinsics: Intrinsics) -> NDArray[np.float64]:
    """Pixel coordinates ``(u, v)`` (px) of camera-frame points, shape (..., 3) -> (..., 2).

    No visibility test: points with ``Zc <= 0`` give meaningless (or infinite) pixels.
    """
    Pc = np.asarray(Pc, dtype=float)
    uv = np.empty(Pc.shape[:-1] + (2,))
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_z = 1.0 / Pc[..., 2]
        np.multiply(Pc[..., 0], inv_z, out=uv[..., 0])
        np.multiply(Pc[..., 1], inv_z, out=uv[..., 1])
    uv *= (intrinsics.ax_px, intrinsics.ay_px)
    uv += (intrinsics.u0_px, intrinsics.v0_px)
    return uv


@dataclass(frozen=True, eq=False)
class Camera:
    """A fixed pinhole camera: intrinsics, orientation ``R_wc`` and optical centre ``t_wc_m``."""

    intrinsics: Intrinsics
    R_wc: NDArray[np.float64]
    t_wc_m: NDArray[np.float64]
    name: str = "camera"

    def __post_init__(self) -> None:
        R = _frozen(self.R_wc, (3, 3), f"{self.name}.R_wc")
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
            raise ValueError(f"{self.name}.R_wc is not a rotation matrix")
        object.__setattr__(self, "R_wc", R)
        object.__setattr__(self, "t_wc_m", _frozen(self.t_wc_m, (3,), f"{self.name}.t_wc_m"))
        P = self.projection_matrix()
        object.__setattr__(self, "_P_lin", np.ascontiguousarray(P[:, :3].T))  # (3, 3): h = X @ _P_lin + _P_off
        object.__setattr__(self, "_P_off", P[:, 3].copy())

    def world2cam(self, P_w: ArrayLike) -> NDArray[np.float64]:
        """Camera coordinates (m) of world points (m), shape (..., 3)."""
        return world2cam(P_w, self.R_wc, self.t_wc_m)

    def project(self, P_w: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Pixels and depths of world points.

        Parameters
        ----------
        P_w : array_like, shape (..., 3)
            World points, m.

        Returns
        -------
        uv_px : ndarray, shape (..., 2)
        depth_m : ndarray, shape (...)
            ``Zc``; the point is in front of the lens when ``Zc > 0``.
        """
        # Homogeneous form h = K [R^T | -R^T t] (P, 1): the last row of K is (0, 0, 1), so h_z = Zc.
        # Same numbers as cam2pixel(world2cam(P)) (a test checks it) with a third of the NumPy calls.
        P = np.asarray(P_w, dtype=float)
        h = P.reshape(-1, 3) @ self._P_lin
        h += self._P_off  # in place: no second temporary
        return _dehomogenise(h.reshape(P.shape))

    def in_image(self, uv_px: ArrayLike, margin_px: float = 0.0) -> NDArray[np.bool_]:
        """Whether pixels lie inside the image shrunk by ``margin_px`` on every side."""
        k = self.intrinsics
        return _inside(np.asarray(uv_px, dtype=float), k.width_px, k.height_px, margin_px)

    def visible(self, P_w: ArrayLike, margin_px: float = 0.0) -> NDArray[np.bool_]:
        """Whether world points are in front of the lens and inside the image."""
        uv, depth = self.project(P_w)
        return (depth > 0) & self.in_image(uv, margin_px)

    def projection_matrix(self) -> NDArray[np.float64]:
        """The 3 x 4 matrix ``K [R_wc^T | -R_wc^T t_wc]`` (px, for points in m)."""
        Rt = self.R_wc.T
        return self.intrinsics.K @ np.hstack([Rt, -(Rt @ self.t_wc_m)[:, None]])


@np.errstate(divide="ignore", invalid="ignore")  # Zc = 0: inf or NaN pixels (as a decorator: cheaper than `with`)
def _dehomogenise(h: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pixels ``h[..., :2] / h[..., 2]`` and depths ``h[..., 2]`` of homogeneous image points (..., 3).

    The pixels are laid out in Fortran order (u of all points, then v): the divide runs over whole
    columns instead of (u, v) pairs (several times faster for thousands of points), and so do the
    ``in_image`` tests and the features' differences of pixels that follow. Same numbers.
    """
    return np.divide(h[..., :2], h[..., 2:3], order="F"), h[..., 2]


def _inside(uv: NDArray[np.float64], width: ArrayLike, height: ArrayLike, margin_px: float) -> NDArray[np.bool_]:
    """``margin <= u <= width - margin`` and the same for v; ``width``, ``height`` broadcast against ``u``."""
    u, v = uv[..., 0], uv[..., 1]
    if margin_px:  # (width - 0.0 is width)
        width, height = np.subtract(width, margin_px), np.subtract(height, margin_px)
    return (np.minimum(u, v) >= margin_px) & (u <= width) & (v <= height)  # NaN pixels: outside


@dataclass(frozen=True, eq=False)
class Rig:
    """The two cameras of the bi-axial parallel configuration (camera 1, camera 2)."""

    camera1: Camera
    camera2: Camera

    def __post_init__(self) -> None:
        # Both cameras' projections side by side: one (N, 3) @ (3, 6) product projects into both.
        object.__setattr__(self, "_P_lin", np.hstack([self.camera1._P_lin, self.camera2._P_lin]))
        object.__setattr__(self, "_P_off", np.concatenate([self.camera1._P_off, self.camera2._P_off]))
        object.__setattr__(self, "_size", np.array([[c.intrinsics.width_px, c.intrinsics.height_px]
                                                    for c in self.cameras], dtype=float))

    @property
    def cameras(self) -> tuple[Camera, Camera]:
        return (self.camera1, self.camera2)

    def project(self, P_w: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Pixels (..., 2 cameras, 2) and depths (..., 2 cameras) of world points (..., 3), m.

        The numbers of :meth:`Camera.project` of each camera, in one matrix product.
        """
        P = np.asarray(P_w, dtype=float)
        h = P.reshape(-1, 3) @ self._P_lin
        h += self._P_off  # in place: no second temporary
        return _dehomogenise(h.reshape(P.shape[:-1] + (2, 3)))

    def pixel_rates(self, P_w: ArrayLike, dP_w: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Pixels and pixel velocities of world points moving with velocities ``dP_w``.

        Parameters
        ----------
        P_w, dP_w : array_like, shape (..., 3)
            World points, m, and their velocities, m/s.

        Returns
        -------
        uv_px, duv_px_s : ndarray, shape (..., 2 cameras, 2)
            Pixels and their time derivatives (px/s): with ``h = (x, y, Zc)`` the homogeneous
            image point, ``d(x / Zc) = (dx - u dZc) / Zc``.
        """
        P, dP = np.asarray(P_w, dtype=float), np.asarray(dP_w, dtype=float)
        shape = P.shape[:-1] + (2, 3)
        h = (P.reshape(-1, 3) @ self._P_lin + self._P_off).reshape(shape)
        dh = (dP.reshape(-1, 3) @ self._P_lin).reshape(shape)
        uv, _ = _dehomogenise(h)
        with np.errstate(divide="ignore", invalid="ignore"):
            return uv, np.divide(dh[..., :2] - uv * dh[..., 2:3], h[..., 2:3], order="F")

    def in_image(self, uv_px: NDArray[np.float64], margin_px: float = 0.0) -> NDArray[np.bool_]:
        """:meth:`Camera.in_image` of pixels (..., 2 cameras, 2) in each camera; shape (..., 2 cameras)."""
        return _inside(uv_px, self._size[:, 0], self._size[:, 1], margin_px)


@dataclass(frozen=True, eq=False)
class RigStack:
    """N rigs, one per run of a batch: :class:`Rig`'s ``project`` / ``in_image`` with run i's
    cameras applied to row i (the batch computes the features of all its runs in one call).
    """

    rigs: tuple[Rig, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "_P_lin", np.stack([r._P_lin for r in self.rigs]))  # (N, 3, 6)
        object.__setattr__(self, "_P_off", np.stack([r._P_off for r in self.rigs])[:, None])  # (N, 1, 6)
        object.__setattr__(self, "_size", np.stack([r._size for r in self.rigs]))  # (N, 2, 2)

    def __len__(self) -> int:
        return len(self.rigs)

    def take(self, index: ArrayLike) -> RigStack:
        """The rigs of the runs ``index`` (integer array), in that order (rows of the stacked arrays,
        no re-stacking: a batch takes those of its runs due a frame at every frame)."""
        index = np.asarray(index, dtype=int)
        out = object.__new__(RigStack)
        object.__setattr__(out, "rigs", tuple(self.rigs[i] for i in index))
        for name in ("_P_lin", "_P_off", "_size"):
            object.__setattr__(out, name, getattr(self, name)[index])
        return out

    def project(self, P_w: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Pixels (N, ..., 2 cameras, 2) and depths of points (N, ..., 3), row i seen by rig i."""
        P = np.asarray(P_w, dtype=float)
        n = P.shape[0]
        h = np.matmul(P.reshape(n, -1, 3), self._P_lin) + self._P_off
        return _dehomogenise(h.reshape(P.shape[:-1] + (2, 3)))

    def in_image(self, uv_px: NDArray[np.float64], margin_px: float = 0.0) -> NDArray[np.bool_]:
        """:meth:`Rig.in_image` of pixels (N, ..., 2 cameras, 2), row i in rig i's images."""
        size = self._size.reshape((self._size.shape[0],) + (1,) * (uv_px.ndim - 3) + (2, 2))
        return _inside(uv_px, size[..., 0], size[..., 1], margin_px)


def _misalignment(misalignment_rad: ArrayLike) -> NDArray[np.float64]:
    a, b, c = np.asarray(misalignment_rad, dtype=float).reshape(3)
    return Rx(a) @ Ry(b) @ Rz(c)


def camera1_rotation(psi1_rad: float, misalignment_rad: ArrayLike = (0.0, 0.0, 0.0)) -> NDArray[np.float64]:
    """``R_wc1 = Rx(psi1) B1 Rx(a) Ry(b) Rz(c)`` (docs/theory/cameras.md)."""
    return Rx(psi1_rad) @ B1 @ _misalignment(misalignment_rad)


def camera2_rotation(psi2_rad: float, misalignment_rad: ArrayLike = (0.0, 0.0, 0.0)) -> NDArray[np.float64]:
    """``R_wc2 = Ry(psi2) B2 Rx(a) Ry(b) Rz(c)`` (docs/theory/cameras.md)."""
    return Ry(psi2_rad) @ B2 @ _misalignment(misalignment_rad)


def bi_axial_rig(
    intrinsics: Intrinsics | tuple[Intrinsics, Intrinsics],
    t1_m: ArrayLike,
    t2_m: ArrayLike,
    psi1_rad: float,
    psi2_rad: float,
    misalignment1_rad: ArrayLike = (0.0, 0.0, 0.0),
    misalignment2_rad: ArrayLike = (0.0, 0.0, 0.0),
) -> Rig:
    """Build the two-camera bi-axial parallel configuration.

    Parameters
    ----------
    intrinsics : Intrinsics or pair of Intrinsics
        Shared by both cameras, or one per camera.
    t1_m, t2_m : array_like, shape (3,)
        Optical centres ``(x1, y1, z1)``, ``(x2, y2, z2)`` in the world frame, m.
    psi1_rad, psi2_rad : float
        Tilt of camera 1 about world x and of camera 2 about world y, rad.
    misalignment1_rad, misalignment2_rad : array_like, shape (3,)
        Extra rotations about each camera's own x, y, z axes, rad.
    """
    k1, k2 = (intrinsics, intrinsics) if isinstance(intrinsics, Intrinsics) else intrinsics
    return Rig(
        Camera(k1, camera1_rotation(psi1_rad, misalignment1_rad), t1_m, "camera1"),
        Camera(k2, camera2_rotation(psi2_rad, misalignment2_rad), t2_m, "camera2"),
    )


class CameraSection(Protocol):
    """What :func:`rig_of` reads of a camera's description (a ``[camera1]`` / ``[camera2]`` section)."""

    position_mm: tuple[float, float, float]
    psi_deg: float
    misalignment_deg: tuple[float, float, float]

    def intrinsics(self) -> Intrinsics: ...


@functools.lru_cache(maxsize=1024)
def rig_of(camera1: CameraSection, camera2: CameraSection) -> Rig:
    """The bi-axial rig of two camera descriptions: centres in mm, tilts and misalignments in deg.

    Cached (a run asks for its rig at every stage, a sweep for thousands; a Rig is immutable), so the
    descriptions must be hashable (the configuration's frozen sections are).
    """
    return bi_axial_rig(
        (camera1.intrinsics(), camera2.intrinsics()),
        np.asarray(camera1.position_mm) * 1e-3, np.asarray(camera2.position_mm) * 1e-3,
        math.radians(camera1.psi_deg), math.radians(camera2.psi_deg),
        np.radians(camera1.misalignment_deg), np.radians(camera2.misalignment_deg),
    )

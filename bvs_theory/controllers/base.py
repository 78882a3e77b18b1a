"""Shared pieces of the servo laws: the law interface, probing results, increments, saturation."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..features import feature_error5
from ..geometry import rotation_vector
from ..sensing import Frame

__all__ = ["CartesianLaw", "ProbeResult", "frame_increment", "odometry_increment", "saturate"]


@dataclass(frozen=True, eq=False)
class ProbeResult:
    """What the start-up probing moves found (no camera parameter is read).

    Attributes
    ----------
    signs : ndarray, shape (5,)
        ``S = diag(signs)``: sign of each paired feature's change (u1 for +X, u2 for +Y,
        v1 for +Z, th1 for +rot X, th2 for +rot Z).
    J0 : ndarray, shape (5, 5)
        Finite-difference Jacobian from the same moves (px or deg per mm or deg).
    steps : ndarray, shape (5,)
        The probe step per axis (mm, deg).
    segment_px : ndarray, shape (2,)
        Length of the measured segment p1p2 in camera 1 and 2 at the start (px; NaN: not measured).
        The noise-aware KP laws turn pixel noise into angle noise with it.
    """

    signs: NDArray[np.float64]
    J0: NDArray[np.float64]
    steps: NDArray[np.float64]
    segment_px: NDArray[np.float64] = field(default_factory=lambda: np.full(2, np.nan))


class CartesianLaw(Protocol):
    """A law that returns a Cartesian increment per control period."""

    def step(self, e: NDArray[np.float64], frame: Frame, period_s: float) -> NDArray[np.float64]:
        """Increment ``dx`` (mm, mm, mm, deg, deg) for error ``e`` measured in ``frame``."""
        ...


def odometry_increment(p_prev_m: ArrayLike, R_prev: ArrayLike, p_m: ArrayLike, R: ArrayLike) -> NDArray[np.float64]:
    """The robot's own Cartesian increment ``(dX, dY, dZ [mm], drotX, drotZ [deg])`` between two poses.

    Rotations are the world-frame rotation vector of ``R R_prev^T`` (x and z components).
    """
    w = np.degrees(rotation_vector(np.asarray(R) @ np.asarray(R_prev).T))
    return np.concatenate([(np.asarray(p_m) - np.asarray(p_prev_m)) * 1e3, [w[0], w[2]]])


def frame_increment(prev: Frame, frame: Frame) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Feature change ``ds`` (px, deg; angles wrapped) and odometry change ``dr`` between two frames."""
    ds = feature_error5(frame.s, prev.s)
    return ds, odometry_increment(prev.pose_p_m, prev.pose_R, frame.pose_p_m, frame.pose_R)


def saturate(dx: ArrayLike, period_s: float, max_speed_mm_s: float, max_rate_deg_s: float) -> NDArray[np.float64]:
    """Scale the translation and rotation parts of ``dx`` so that neither exceeds its speed limit."""
    dx = np.array(dx, dtype=float)
    for lo, hi, limit in ((0, 3, max_speed_mm_s), (3, 5, max_rate_deg_s)):
        norm = math.sqrt(float(dx[lo:hi] @ dx[lo:hi]))
        if norm > limit * period_s:
            dx[lo:hi] *= limit * period_s / norm
    return dx

"""Shared pieces of the servo laws: the law interface, probing results, increments, saturation."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..features import feature_error5
from ..geometry import rotation_vector
from ..sensing import Frame

__all__ = ["CartesianLaw", "ProbeResult", "frame_increment", "frame_increments", "odometry_increment", "saturate"]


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
    """A law that returns a Cartesian increment per control period, for one run or many at once.

    A law object holds one run's state. :meth:`step_many` steps several laws of the same class
    together (a lockstep batch: the arithmetic on arrays over runs); :meth:`step` is the batch of one.
    """

    def step(self, e: NDArray[np.float64], frame: Frame, period_s: float) -> NDArray[np.float64]:
        """Increment ``dx`` (5,) (mm, mm, mm, deg, deg) for error ``e`` (5,) measured in ``frame``."""
        ...

    @classmethod
    def step_many(cls, laws: Sequence[CartesianLaw], e: NDArray[np.float64], frames: Sequence[Frame],
                  period_s: float) -> NDArray[np.float64]:
        """Increments (M, 5) of M laws of this class for their errors ``e`` (M, 5) and frames."""
        ...


def odometry_increment(p_prev_m: ArrayLike, R_prev: ArrayLike, p_m: ArrayLike, R: ArrayLike) -> NDArray[np.float64]:
    """The robot's own Cartesian increment ``(dX, dY, dZ [mm], drotX, drotZ [deg])`` between two poses.

    Rotations are the world-frame rotation vector of ``R R_prev^T`` (x and z components).
    Shapes (..., 3) and (..., 3, 3) -> (..., 5).
    """
    R, R_prev = np.asarray(R, dtype=float), np.asarray(R_prev, dtype=float)
    turn = R @ np.swapaxes(R_prev, -1, -2)
    if turn.ndim == 3 and turn.shape[0] <= 8:  # a few: the one-matrix formula (scalar arithmetic) row by row
        w = np.degrees(np.array([rotation_vector(t) for t in turn]).reshape(-1, 3))
    else:
        w = np.degrees(rotation_vector(turn))
    return np.concatenate([(np.asarray(p_m, dtype=float) - np.asarray(p_prev_m, dtype=float)) * 1e3,
                           w[..., [0, 2]]], axis=-1)


def frame_increment(prev: Frame, frame: Frame) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Feature change ``ds`` (px, deg; angles wrapped) and odometry change ``dr`` between two frames."""
    ds, dr = frame_increments([prev], [frame])
    return ds[0], dr[0]


def frame_increments(prevs: Sequence[Frame], frames: Sequence[Frame]
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`frame_increment` of M pairs of frames at once: ``ds`` (M, 5) and ``dr`` (M, 5)."""
    ds = feature_error5(np.array([f.s for f in frames]), np.array([f.s for f in prevs]))
    dr = odometry_increment(np.array([f.pose_p_m for f in prevs]), np.array([f.pose_R for f in prevs]),
                            np.array([f.pose_p_m for f in frames]), np.array([f.pose_R for f in frames]))
    return ds, dr


def saturate(dx: ArrayLike, period_s: ArrayLike, max_speed_mm_s: ArrayLike,
             max_rate_deg_s: ArrayLike) -> NDArray[np.float64]:
    """Scale the translation and rotation parts of ``dx`` so that neither exceeds its speed limit.

    ``dx`` (..., 5) (mm, deg); the period (s) and limits (mm/s, deg/s) broadcast over its leading axes.
    """
    dx = np.array(dx, dtype=float)
    for lo, hi, limit in ((0, 3, max_speed_mm_s), (3, 5, max_rate_deg_s)):
        part = dx[..., lo:hi]
        norm = np.sqrt(np.sum(part * part, axis=-1))
        cap = np.asarray(limit, dtype=float) * np.asarray(period_s, dtype=float)
        over = norm > cap
        if np.any(over):
            part *= np.where(over, cap / np.where(over, norm, 1.0), 1.0)[..., None]
    return dx

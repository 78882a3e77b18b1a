"""Image-Jacobian baselines "KP" (THEORY §7): ``dx_k = -T lambda J_k^+ e_k``.

``J_k`` is estimated online (Kalman filter or Broyden update, initialised from the
probing moves) or, for the calibrated reference, computed from the true cameras.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..camera import Rig
from ..estimators import BroydenJacobian, KalmanJacobian, damped_pinv
from ..features import image_jacobian5
from ..sensing import Frame
from .base import frame_increment

__all__ = ["KalmanLaw", "BroydenLaw", "OracleLaw"]

#: Converts image_jacobian5's columns (per m, per rad) to per mm and per deg.
_PER_MM_DEG = np.array([1e-3, 1e-3, 1e-3, np.pi / 180, np.pi / 180])


class _EstimatedLaw:
    """Shared loop of the estimating laws: update J from the last two frames, then invert."""

    def __init__(self, estimator, lambda_per_s: float, damping: float) -> None:
        self.estimator = estimator
        self.lambda_per_s = lambda_per_s
        self.damping = damping
        self._prev: Frame | None = None
        self.updates = 0

    @property
    def J(self) -> NDArray[np.float64]:
        return self.estimator.J

    def step(self, e: NDArray[np.float64], frame: Frame, period_s: float) -> NDArray[np.float64]:
        if self._prev is not None and frame is not self._prev:
            ds, dr = frame_increment(self._prev, frame)
            new = self.estimator.update(ds, dr)
            self.updates += new is not self.estimator
            self.estimator = new
        self._prev = frame
        return -period_s * self.lambda_per_s * (damped_pinv(self.estimator.J, self.damping) @ e)


class KalmanLaw(_EstimatedLaw):
    """KP with the Kalman-filter estimate of vec(J) (Qian & Su 2002)."""

    def __init__(self, J0: ArrayLike, lambda_per_s: float, damping: float, *, p0: float, q: float, r: float,
                 min_step: float = 0.0):
        super().__init__(KalmanJacobian.start(J0, p0, q, r, min_step), lambda_per_s, damping)


class BroydenLaw(_EstimatedLaw):
    """KP with Broyden's rank-one update (Jägersand 1997)."""

    def __init__(self, J0: ArrayLike, lambda_per_s: float, damping: float, *, alpha: float, min_step: float = 0.0):
        super().__init__(BroydenJacobian(np.array(J0, dtype=float), alpha, min_step), lambda_per_s, damping)


class OracleLaw:
    """KP with the true image Jacobian at the robot's pose: the calibrated reference."""

    def __init__(self, rig: Rig, p2_offset_m: ArrayLike, lambda_per_s: float, damping: float) -> None:
        self.rig, self.p2_offset_m = rig, np.asarray(p2_offset_m, dtype=float)
        self.lambda_per_s, self.damping = lambda_per_s, damping
        self.J = np.full((5, 5), np.nan)

    def step(self, e: NDArray[np.float64], frame: Frame, period_s: float) -> NDArray[np.float64]:
        self.J = image_jacobian5(self.rig, frame.pose_p_m, frame.pose_R, self.p2_offset_m)[0] * _PER_MM_DEG
        return -period_s * self.lambda_per_s * (damped_pinv(self.J, self.damping) @ e)

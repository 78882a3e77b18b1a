"""Image-Jacobian baselines "KP" (THEORY §7): ``dx_k = -T lambda J_k^+ e_k``.

``J_k`` is estimated online (Kalman filter or Broyden update, initialised from the
probing moves) or, for the calibrated reference, computed from the true cameras.

The estimating laws come in two tunings (``[controller] kp_tuning``):

* ``fixed`` (the tuning before issue 19): every pair of consecutive frames updates the
  estimate (moves below ``estimator_min_step`` skipped), the Kalman filter with the constant
  ``kalman_r``, whatever the noise.
* ``noise-aware`` (the default): the law assumes a pixel noise sigma (``assumed_noise_px``) and
  derives from it, with :func:`frame_difference_variance`, the noise variance ``v`` of the
  feature change between two frames. The Kalman filter's measurement noise is
  ``r = kalman_r + v`` per feature (``kalman_r``: the noise-free model error of one step, so
  that no noise gives the fixed filter's ``r``); ``kalman_q`` stays the random walk of J per
  update (J drifts with the motion, not with the noise). A pair spans as many frames as it
  takes for the feature change the probing Jacobian ``J0`` predicts for the odometry to reach
  ``estimator_snr`` standard deviations of ``v`` (:class:`PairGate`): below that a pair carries
  more noise than information. With no noise assumed the noise-aware law is the fixed one.
  At latency 0 the pairs of consecutive frames are also biased (the noise of the older frame is
  in the feature change and, through the command it drove, in the odometry change); longer
  pairs dilute that bias.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..camera import Rig
from ..estimators import BroydenJacobian, KalmanJacobian, damped_pinv_apply
from ..features import PER_MM_DEG, image_jacobian5
from ..sensing import Frame
from .base import frame_increments

__all__ = ["KalmanLaw", "BroydenLaw", "OracleLaw", "PairGate", "PairRecord", "frame_difference_variance"]

def frame_difference_variance(noise_px: float, segment_px: ArrayLike) -> NDArray[np.float64]:
    """Noise variance of the feature change between two frames, per feature.

    Each frame's pixels carry independent noise of standard deviation ``noise_px`` per
    coordinate. A pixel feature's change then has variance ``2 sigma^2``. The angle of the
    segment d = p2 - p1 of length l moves with the noise normal to it, ``(n2 - n1) x d / l^2``:
    variance ``2 sigma^2 / l^2`` rad^2 in one frame (small noise against l), twice that for the
    difference of two frames.

    Parameters
    ----------
    noise_px : float
        sigma per pixel coordinate, px.
    segment_px : array_like, shape (2,)
        Length of the segment p1p2 in camera 1 and camera 2, px (as measured).

    Returns
    -------
    var : ndarray, shape (5,)
        (u1, u2, v1 [px^2], th1, th2 [deg^2]).
    """
    sigma2 = float(noise_px) ** 2
    length = np.asarray(segment_px, dtype=float)
    if sigma2 == 0.0:
        return np.zeros(5)
    if length.shape != (2,) or not np.all(np.isfinite(length) & (length > 0)):
        raise ValueError(f"the noise-aware KP laws need the measured segment length in both images, got "
                         f"{length.tolist()} px")
    var_theta = np.degrees(1.0) ** 2 * 4.0 * sigma2 / length**2
    return np.array([2.0 * sigma2, 2.0 * sigma2, 2.0 * sigma2, var_theta[0], var_theta[1]])


@dataclass(frozen=True, eq=False)
class PairGate:
    """Whether a pair of frames carries information: the feature change that the probing Jacobian
    ``J0`` predicts for the odometry change ``dr``, weighed by the noise variance ``var`` of a frame
    difference, reaches ``snr`` standard deviations: ``sum_i (J0 dr)_i^2 / var_i >= snr^2``.
    Features with no noise (``var_i = 0``) pass any pair."""

    J0: NDArray[np.float64]
    var: NDArray[np.float64]
    snr: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "_noisy", bool(np.any(np.asarray(self.var) > 0)))  # constant: computed once

    def informative(self, dr: NDArray[np.float64]) -> bool:
        return bool(self.informative_many([self], np.asarray(dr, dtype=float)[None])[0])

    @staticmethod
    def informative_many(gates: Sequence[PairGate | None], dr: NDArray[np.float64]) -> NDArray[np.bool_]:
        """:meth:`informative` of M pairs (``dr`` (M, 5)), each weighed by its own gate (None: informative)."""
        out = np.ones(len(gates), dtype=bool)
        rows = [i for i, g in enumerate(gates) if g is not None and g._noisy]
        if rows:
            J0 = np.array([gates[i].J0 for i in rows])
            var = np.array([gates[i].var for i in rows])
            snr = np.array([gates[i].snr for i in rows])
            predicted = (J0 @ dr[rows][..., None])[..., 0]
            noisy = var > 0
            with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
                # a tiny variance: any change is informative (inf >= snr^2)
                terms = np.where(noisy, predicted * predicted / np.where(noisy, var, 1.0), 0.0)
            out[rows] = np.sum(terms, axis=1) >= snr**2
        return out


@dataclass(frozen=True, eq=False, kw_only=True)
class PairRecord:
    """One pair of frames an estimating law looked at (kept in the law's ``pairs``, for analysis).

    Attributes
    ----------
    ref, frame : Frame
        The pair's older and newer frame (their ``t_s`` are the capture times).
    ds : ndarray, shape (5,)
        Measured feature change (px, deg; angles wrapped).
    dr : ndarray, shape (5,)
        Odometry change between the two captures (mm, deg).
    innovation : ndarray, shape (5,)
        ``ds - J dr`` with the estimate before the pair (px, deg).
    used : bool
        Whether the pair updated the estimate.
    """

    ref: Frame
    frame: Frame
    ds: NDArray[np.float64]
    dr: NDArray[np.float64]
    innovation: NDArray[np.float64]
    used: bool


class _EstimatedLaw:
    """Shared loop of the estimating laws: update J from a pair of frames, then invert.

    With no ``gate`` (the fixed tuning) a pair is two consecutive frames. With a gate, the pair
    starts at the frame of the last update and ends at the newest frame once the gate finds it
    informative (and the estimator accepts it). Every pair looked at is kept in ``pairs``
    (:class:`PairRecord`; a few hundred per run).
    """

    def __init__(self, estimator, lambda_per_s: float, damping: float, gate: PairGate | None = None) -> None:
        self.estimator = estimator
        self.lambda_per_s = lambda_per_s
        self.damping = damping
        self.gate = gate
        self._ref: Frame | None = None  # the frame the next pair starts from
        self._last: Frame | None = None  # the newest frame seen
        self.updates = 0
        self.pairs: list[PairRecord] = []
        #: Whether looked-at pairs are kept in :attr:`pairs` (a sweep, which reads no diagnostics, turns it off).
        self.keep_pairs = True

    @property
    def J(self) -> NDArray[np.float64]:
        return self.estimator.J

    def step(self, e: NDArray[np.float64], frame: Frame, period_s: float) -> NDArray[np.float64]:
        return self.step_many([self], np.asarray(e, dtype=float)[None], [frame], period_s)[0]

    @classmethod
    def step_many(cls, laws: Sequence[_EstimatedLaw], e: NDArray[np.float64], frames: Sequence[Frame],
                  period_s: float) -> NDArray[np.float64]:
        """Update M laws of one class from their frames, then their increments (M, 5) for ``e`` (M, 5).

        The laws' estimators are updated together (``update_many``: one stacked solve for all runs);
        each law keeps its own state, so one run's pairs never reach another's estimate.
        """
        paired = []
        for i, (law, frame) in enumerate(zip(laws, frames, strict=True)):
            if law._ref is None:
                law._ref = frame
            elif frame is not law._last:
                paired.append(i)
        if paired:
            pl = [laws[i] for i in paired]
            ds, dr = frame_increments([law._ref for law in pl], [frames[i] for i in paired])
            J = np.array([law.estimator.J for law in pl])
            innovation = ds - (J @ dr[..., None])[..., 0]
            gated = PairGate.informative_many([law.gate for law in pl], dr)
            tried = np.flatnonzero(gated)
            used = np.zeros(len(pl), dtype=bool)
            if tried.size:
                old = [pl[j].estimator for j in tried]
                new = type(old[0]).update_many(old, ds[tried], dr[tried])
                for j, before, after in zip(tried.tolist(), old, new, strict=True):
                    used[j] = after is not before
                    pl[j].estimator = after
            for j, (law, i) in enumerate(zip(pl, paired, strict=True)):
                law.updates += int(used[j])
                if law.keep_pairs:
                    law.pairs.append(PairRecord(ref=law._ref, frame=frames[i], ds=ds[j], dr=dr[j],
                                                innovation=innovation[j], used=bool(used[j])))
                if used[j] or law.gate is None:
                    law._ref = frames[i]
        for law, frame in zip(laws, frames, strict=True):
            law._last = frame
        J = np.array([law.estimator.J for law in laws])
        gain = np.array([period_s * law.lambda_per_s for law in laws])
        damping = np.array([law.damping for law in laws])
        return -gain[:, None] * damped_pinv_apply(J, e, damping)


class KalmanLaw(_EstimatedLaw):
    """KP with the Kalman-filter estimate of vec(J) (Qian & Su 2002).

    ``r``: one variance or one per feature (px^2, deg^2); ``gate``: see :class:`_EstimatedLaw`.
    """

    def __init__(self, J0: ArrayLike, lambda_per_s: float, damping: float, *, p0: float, q: float,
                 r: float | ArrayLike, min_step: float = 0.0, gate: PairGate | None = None):
        super().__init__(KalmanJacobian.start(J0, p0, q, r, min_step), lambda_per_s, damping, gate)


class BroydenLaw(_EstimatedLaw):
    """KP with Broyden's rank-one update (Jägersand 1997); ``gate``: see :class:`_EstimatedLaw`."""

    def __init__(self, J0: ArrayLike, lambda_per_s: float, damping: float, *, alpha: float, min_step: float = 0.0,
                 gate: PairGate | None = None):
        super().__init__(BroydenJacobian(np.array(J0, dtype=float), alpha, min_step), lambda_per_s, damping, gate)


class OracleLaw:
    """KP with the true image Jacobian at the robot's pose: the calibrated reference."""

    def __init__(self, rig: Rig, p2_offset_m: ArrayLike, lambda_per_s: float, damping: float) -> None:
        self.rig, self.p2_offset_m = rig, np.asarray(p2_offset_m, dtype=float)
        self.lambda_per_s, self.damping = lambda_per_s, damping
        self.J = np.full((5, 5), np.nan)

    def step(self, e: NDArray[np.float64], frame: Frame, period_s: float) -> NDArray[np.float64]:
        return self.step_many([self], np.asarray(e, dtype=float)[None], [frame], period_s)[0]

    @classmethod
    def step_many(cls, laws: Sequence[OracleLaw], e: NDArray[np.float64], frames: Sequence[Frame],
                  period_s: float) -> NDArray[np.float64]:
        """Increments (M, 5) of M runs, each with the Jacobian of its own cameras at its frame's odometry."""
        for law, frame in zip(laws, frames, strict=True):
            law.J = image_jacobian5(law.rig, frame.pose_p_m, frame.pose_R, law.p2_offset_m)[0] * PER_MM_DEG
        J = np.array([law.J for law in laws])
        gain = np.array([period_s * law.lambda_per_s for law in laws])
        damping = np.array([law.damping for law in laws])
        return -gain[:, None] * damped_pinv_apply(J, e, damping)

"""Image-Jacobian baselines "KP" (docs/theory/laws.md): ``dx_k = -T lambda J_k^+ e_k``.

``J_k`` is estimated online (Kalman filter or Broyden update, initialised from the
probing moves) or, for the calibrated reference, computed from the true cameras.

The estimating laws come in two tunings (``[controller] kp_tuning``):

* ``fixed`` (the constant-noise tuning): every pair of consecutive frames updates the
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

from bvs_theory.control.base import EstimatorRecord, MemorylessLaw, increments
from bvs_theory.control.estimators import BroydenJacobian, KalmanJacobian, damped_pinv_apply, damped_pinvs
from bvs_theory.vision.camera import Rig
from bvs_theory.vision.features import PER_MM_DEG, image_jacobian5
from bvs_theory.vision.sensing import Frame

__all__ = ["KalmanLaw", "BroydenLaw", "EstimatedStack", "OracleLaw", "PairGate", "PairRecord",
           "frame_difference_variance"]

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
        return _GateArrays(gates).informative(np.arange(len(gates)), dr)


class _GateArrays:
    """M gates as arrays (``J0`` (M, 5, 5), ``var`` (M, 5), ``snr`` (M,)); a gate that is None or sees no
    noise passes every pair."""

    def __init__(self, gates: Sequence[PairGate | None]) -> None:
        self.noisy = np.array([g is not None and g._noisy for g in gates], dtype=bool)
        self.J0 = np.array([g.J0 if g is not None else np.zeros((5, 5)) for g in gates], dtype=float).reshape(-1, 5, 5)
        self.var = np.array([g.var if g is not None else np.zeros(5) for g in gates], dtype=float).reshape(-1, 5)
        self.snr = np.array([g.snr if g is not None else 0.0 for g in gates], dtype=float)

    def informative(self, rows: NDArray[np.intp], dr: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether the pairs of the gates ``rows`` with odometry changes ``dr`` (len(rows), 5) are informative."""
        out = np.ones(rows.size, dtype=bool)
        noisy = self.noisy[rows]
        if noisy.any():
            at = rows[noisy]
            predicted = (self.J0[at] @ dr[noisy][..., None])[..., 0]
            var = self.var[at]
            some = var > 0
            with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
                # a tiny variance: any change is informative (inf >= snr^2)
                terms = np.where(some, predicted * predicted / np.where(some, var, 1.0), 0.0)
            out[noisy] = np.sum(terms, axis=1) >= self.snr[at] ** 2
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

    def keep_records(self, keep: bool) -> None:
        """Whether looked-at pairs are kept in :attr:`pairs`."""
        self.keep_pairs = keep

    def estimator_record(self) -> EstimatorRecord | None:
        """The pairs looked at and the noise variance the gate assumed; None if the pairs are not kept."""
        if not self.keep_pairs:
            return None
        return EstimatorRecord(self.pairs, None if self.gate is None else self.gate.var)

    def step(self, e: NDArray[np.float64], frame: Frame, period_s: float) -> NDArray[np.float64]:
        return self.step_many([self], np.asarray(e, dtype=float)[None], [frame], period_s)[0]

    @classmethod
    def step_many(cls, laws: Sequence[_EstimatedLaw], e: NDArray[np.float64], frames: Sequence[Frame],
                  period_s: float) -> NDArray[np.float64]:
        """Update M laws of one class from their frames, then their increments (M, 5) for ``e`` (M, 5):
        :meth:`stack`'s step of every law, written back."""
        stack = cls.stack(laws)
        dx = stack.step(np.arange(len(laws)), e, frames, period_s)
        stack.finish()
        return dx

    @classmethod
    def stack(cls, laws: Sequence[_EstimatedLaw]) -> EstimatedStack:
        """The state of ``laws`` (of this class) as arrays, stepped together (:class:`EstimatedStack`)."""
        return EstimatedStack(laws)


class EstimatedStack:
    """M estimating laws' state as arrays, stepped together: a lockstep batch's KP laws of one class.

    Holds the estimators (:meth:`KalmanJacobian.stack` or :meth:`BroydenJacobian.stack`), the gates,
    gains and dampings, and per law the frame its next pair starts from (also as arrays of features
    and odometry) and the newest frame seen. Each law keeps its own rows, so one run's pairs never
    reach another's estimate. :meth:`finish` writes the state back into the law objects.
    """

    def __init__(self, laws: Sequence[_EstimatedLaw]) -> None:
        self.laws = list(laws)
        m = len(self.laws)
        self.estimators = type(self.laws[0].estimator).stack([law.estimator for law in self.laws])
        self.gates = _GateArrays([law.gate for law in self.laws])
        self.ungated = np.array([law.gate is None for law in self.laws], dtype=bool)
        self.lambda_per_s = np.array([law.lambda_per_s for law in self.laws], dtype=float)
        self.damping = np.array([law.damping for law in self.laws], dtype=float)
        #: The damped inverses of the estimates (M, 5, 5), computed again where an estimate changes.
        self.inverse = damped_pinvs(self.estimators.J, self.damping)
        self.updates = np.array([law.updates for law in self.laws], dtype=int)
        self.refs: list[Frame | None] = [law._ref for law in self.laws]
        self.lasts: list[Frame | None] = [law._last for law in self.laws]
        self.has_ref = np.array([f is not None for f in self.refs], dtype=bool)
        self.ref_s, self.ref_p, self.ref_R = np.zeros((m, 6)), np.zeros((m, 3)), np.zeros((m, 3, 3))
        for i in np.flatnonzero(self.has_ref).tolist():
            self._set_ref(np.array([i]), [self.refs[i]])

    def _set_ref(self, rows: NDArray[np.intp], frames: Sequence[Frame], s: NDArray | None = None,
                 p: NDArray | None = None, R: NDArray | None = None) -> None:
        self.ref_s[rows] = np.array([f.s for f in frames]) if s is None else s
        self.ref_p[rows] = np.array([f.pose_p_m for f in frames]) if p is None else p
        self.ref_R[rows] = np.array([f.pose_R for f in frames]) if R is None else R
        for i, f in zip(rows.tolist(), frames, strict=True):
            self.refs[i] = f
        self.has_ref[rows] = True

    @property
    def J(self) -> NDArray[np.float64]:
        """The estimates (M, 5, 5)."""
        return self.estimators.J

    def keep_records(self, keep: bool) -> None:
        for law in self.laws:
            law.keep_records(keep)

    def estimator_record(self, row: int) -> EstimatorRecord | None:
        return self.laws[row].estimator_record()

    def step(self, rows: NDArray[np.intp], e: NDArray[np.float64], frames: Sequence[Frame],
             period_s: float) -> NDArray[np.float64]:
        """Update the laws ``rows`` from their newest frames, then their increments (len(rows), 5) for ``e``.

        A law's first frame starts its first pair; a frame seen before (no new one delivered) pairs nothing.
        """
        first = ~self.has_ref[rows]
        fresh = ~first & np.array([f is not self.lasts[i] for i, f in zip(rows.tolist(), frames, strict=True)])
        if first.any():
            at = np.flatnonzero(first)
            self._set_ref(rows[at], [frames[j] for j in at.tolist()])
        if fresh.any():
            self._pair(rows, np.flatnonzero(fresh), frames)
        for i, f in zip(rows.tolist(), frames, strict=True):
            self.lasts[i] = f
        gain = period_s * self.lambda_per_s[rows]
        return -gain[:, None] * (self.inverse[rows] @ e[..., None])[..., 0]

    def _pair(self, rows: NDArray[np.intp], cols: NDArray[np.intp], frames: Sequence[Frame]) -> None:
        """The pairs (reference frame, ``frames[cols]``) of the laws ``rows[cols]``: gated, then estimated."""
        laws_at = rows[cols]
        new = [frames[j] for j in cols.tolist()]
        s, p, R = np.array([f.s for f in new]), np.array([f.pose_p_m for f in new]), np.array([f.pose_R for f in new])
        ds, dr = increments(self.ref_s[laws_at], self.ref_p[laws_at], self.ref_R[laws_at], s, p, R)
        keep = [self.laws[i].keep_pairs for i in laws_at.tolist()]
        innovation = ds - (self.estimators.J[laws_at] @ dr[..., None])[..., 0] if any(keep) else None
        used = np.zeros(cols.size, dtype=bool)
        tried = np.flatnonzero(self.gates.informative(laws_at, dr))
        if tried.size:
            used[tried] = self.estimators.update(laws_at[tried], ds[tried], dr[tried])
        self.updates[laws_at] += used
        if used.any():
            changed = laws_at[used]
            self.inverse[changed] = damped_pinvs(self.estimators.J[changed], self.damping[changed])
        for j, i in enumerate(laws_at.tolist()):
            if keep[j]:
                self.laws[i].pairs.append(PairRecord(ref=self.refs[i], frame=new[j], ds=ds[j], dr=dr[j],
                                                     innovation=innovation[j], used=bool(used[j])))
        moved = used | self.ungated[laws_at]  # the next pair starts here
        if moved.any():
            at = np.flatnonzero(moved)
            self._set_ref(laws_at[at], [new[j] for j in at.tolist()], s[at], p[at], R[at])

    def finish(self) -> None:
        """Write the state back into the law objects (their estimators, update counts and frames)."""
        for i, law in enumerate(self.laws):
            law.estimator = self.estimators.estimator(i)
            law.updates = int(self.updates[i])
            law._ref, law._last = self.refs[i], self.lasts[i]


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


class OracleLaw(MemorylessLaw):
    """KP with the true image Jacobian at the robot's pose: the calibrated reference."""

    def __init__(self, rig: Rig, p2_offset_m: ArrayLike, lambda_per_s: float, damping: float) -> None:
        self.rig, self.p2_offset_m = rig, np.asarray(p2_offset_m, dtype=float)
        self.lambda_per_s, self.damping = lambda_per_s, damping
        #: The true image Jacobian at the last frame's odometry (5, 5); NaN before the first.
        self.J = np.full((5, 5), np.nan)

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

"""Shared pieces of the servo laws: the law interface, probing results, increments, saturation."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvs_theory.core.geometry import rotation_vector
from bvs_theory.vision.features import feature_error5
from bvs_theory.vision.sensing import Frame

__all__ = ["CartesianLaw", "EstimatorRecord", "LawStack", "MemorylessLaw", "ProbeResult", "frame_increment",
           "frame_increments",
           "increments", "odometry_increment", "saturate", "stack_laws"]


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


@dataclass(frozen=True, eq=False)
class EstimatorRecord:
    """What an estimating law kept of its run, for :func:`~bvs_theory.vision.analysis.estimator_diagnostics`.

    Attributes
    ----------
    pairs : sequence of :class:`~bvs_theory.control.kp.PairRecord`
        The pairs of frames the law looked at, in order.
    noise_var : ndarray, shape (5,), or None
        The noise variance of a frame difference the law assumed (px^2, deg^2); None: no noise model.
    """

    pairs: Sequence[Any]
    noise_var: NDArray[np.float64] | None


class CartesianLaw(Protocol):
    """A law that returns a Cartesian increment per control period, for one run or many at once.

    A law object holds one run's state. :meth:`step_many` steps several laws of the same class
    together (a lockstep batch: the arithmetic on arrays over runs); :meth:`step` is the batch of one.
    A class may also offer ``stack(laws) -> LawStack``: the laws' state held as arrays for a whole
    run (what a lockstep loop uses, :func:`stack_laws`), written back at its end.

    What the engine reads of a law besides its increments: :attr:`J`, :meth:`keep_records` and
    :meth:`estimator_record`, through its :class:`LawStack`. A registered method's law that has only
    :meth:`step` is run through :func:`stack_laws`' adapter, which gives it the defaults (no Jacobian,
    no record).
    """

    #: The image Jacobian (5, 5) the law used last (px or deg per mm or deg); NaN for a law that has none (DP).
    J: NDArray[np.float64]

    def keep_records(self, keep: bool) -> None:
        """Whether the law keeps what its estimator looked at (:meth:`estimator_record`); a sweep, which
        reads no diagnostics, turns it off. A law without an estimator ignores it."""
        ...

    def estimator_record(self) -> EstimatorRecord | None:
        """What the law's estimator looked at; None for a law without one, or one told not to keep it."""
        ...

    def step(self, e: NDArray[np.float64], frame: Frame, period_s: float) -> NDArray[np.float64]:
        """Increment ``dx`` (5,) (mm, mm, mm, deg, deg) for error ``e`` (5,) measured in ``frame``."""
        ...

    @classmethod
    def step_many(cls, laws: Sequence[CartesianLaw], e: NDArray[np.float64], frames: Sequence[Frame],
                  period_s: float) -> NDArray[np.float64]:
        """Increments (M, 5) of M laws of this class for their errors ``e`` (M, 5) and frames."""
        ...


class MemorylessLaw:
    """What a law without an estimator shares: nothing to record, and one step as a batch of one of its
    class's ``step_many``. A subclass defines ``step_many`` (and ``J``)."""

    def keep_records(self, keep: bool) -> None:
        """No estimator: nothing to keep."""

    def estimator_record(self) -> EstimatorRecord | None:
        """No estimator: None."""
        return None

    def step(self, e: NDArray[np.float64], frame: Frame, period_s: float) -> NDArray[np.float64]:
        """The increment ``dx`` (5,) of error ``e`` (5,) at ``frame``."""
        return self.step_many([self], np.asarray(e, dtype=float)[None], [frame], period_s)[0]


class LawStack(Protocol):
    """M laws of one class stepped together, their state as arrays (a lockstep batch's laws of one method)."""

    #: The laws' image Jacobians (M, 5, 5), NaN for a law that has none.
    J: NDArray[np.float64]

    def keep_records(self, keep: bool) -> None:
        """:meth:`CartesianLaw.keep_records` of every law of the stack."""
        ...

    def estimator_record(self, row: int) -> EstimatorRecord | None:
        """:meth:`CartesianLaw.estimator_record` of the law ``row`` (after :meth:`finish`)."""
        ...

    def step(self, rows: NDArray[np.intp], e: NDArray[np.float64], frames: Sequence[Frame],
             period_s: float) -> NDArray[np.float64]:
        """Increments (len(rows), 5) of the laws ``rows`` for their errors ``e`` and newest frames."""
        ...

    def finish(self) -> None:
        """Write the stacked state back into the law objects."""
        ...


def stack_laws(laws: Sequence[CartesianLaw]) -> LawStack:
    """The laws (all of one class) as a :class:`LawStack`: the class's own ``stack`` if it has one, else its
    ``step_many`` on the rows asked for, else its ``step`` one by one (a registered method's law)."""
    cls = type(laws[0])
    if hasattr(cls, "stack"):
        return cls.stack(laws)
    return _StepEach(list(laws))


class _StepEach:
    """:class:`LawStack` of laws without array state: their ``step_many`` (or ``step``) on the rows asked for.

    Also the adapter of a registered method's law that has only ``step``: its Jacobian is NaN and it
    keeps no record, where it does not declare :attr:`CartesianLaw.J` or :meth:`CartesianLaw.estimator_record`.
    """

    def __init__(self, laws: list[CartesianLaw]) -> None:
        self.laws = laws

    @property
    def J(self) -> NDArray[np.float64]:
        return np.array([getattr(law, "J", np.full((5, 5), np.nan)) for law in self.laws], dtype=float)

    def keep_records(self, keep: bool) -> None:
        for law in self.laws:
            if hasattr(law, "keep_records"):
                law.keep_records(keep)

    def estimator_record(self, row: int) -> EstimatorRecord | None:
        law = self.laws[row]
        return law.estimator_record() if hasattr(law, "estimator_record") else None

    def step(self, rows: NDArray[np.intp], e: NDArray[np.float64], frames: Sequence[Frame],
             period_s: float) -> NDArray[np.float64]:
        laws = [self.laws[i] for i in rows.tolist()]
        if hasattr(type(laws[0]), "step_many"):
            return type(laws[0]).step_many(laws, e, frames, period_s)
        return np.array([law.step(ei, f, period_s) for law, ei, f in zip(laws, e, frames, strict=True)]).reshape(-1, 5)

    def finish(self) -> None:
        pass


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
    return increments(np.array([f.s for f in prevs]), np.array([f.pose_p_m for f in prevs]),
                      np.array([f.pose_R for f in prevs]), np.array([f.s for f in frames]),
                      np.array([f.pose_p_m for f in frames]), np.array([f.pose_R for f in frames]))


def increments(s_prev: NDArray[np.float64], p_prev_m: NDArray[np.float64], R_prev: NDArray[np.float64],
               s: NDArray[np.float64], p_m: NDArray[np.float64], R: NDArray[np.float64]
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`frame_increments` of frames given as arrays: features (M, 6), odometry positions (M, 3), m,
    and orientations (M, 3, 3) of the older and the newer frames -> ``ds`` (M, 5), ``dr`` (M, 5)."""
    return feature_error5(s, s_prev), odometry_increment(p_prev_m, R_prev, p_m, R)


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

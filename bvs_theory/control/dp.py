"""The paper's decoupled law "DP" (docs/theory/laws.md, paper eqs. 25-28).

One feature per Cartesian axis: u1 -> X, u2 -> Y, v1 -> Z, th1 -> rot X, th2 -> rot Z,
with the signs ``S`` found by probing and no image Jacobian.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvs_theory.control.base import EstimatorRecord, MemorylessLaw
from bvs_theory.vision.features import TWIST5
from bvs_theory.vision.sensing import Frame

__all__ = ["DEFAULT_TORQUE_KD", "DecoupledLaw", "dp_torque", "dp_torque_from_wrench", "dp_wrench", "joint_damping"]

_TWIST5 = np.array(TWIST5)


@dataclass(frozen=True, eq=False)
class DecoupledLaw(MemorylessLaw):
    """Cartesian level, paper eq. 25: ``dx_k = -T K S e_k``.

    Parameters
    ----------
    signs : array_like, shape (5,)
        Diagonal of ``S`` (+1 or -1).
    gain_per_s : array_like, shape (5,)
        Diagonal of ``K``: mm/px/s for X, Y, Z and deg/deg/s for rot X, rot Z.
    """

    signs: NDArray[np.float64]
    gain_per_s: NDArray[np.float64]

    @property
    def J(self) -> NDArray[np.float64]:
        """No image Jacobian: NaN (5, 5)."""
        return np.full((5, 5), np.nan)

    @classmethod
    def step_many(cls, laws: Sequence[DecoupledLaw], e: NDArray[np.float64], frames: Sequence[Frame],
                  period_s: float) -> NDArray[np.float64]:
        """``-T K S e`` of M runs at once: ``e`` (M, 5) -> ``dx`` (M, 5)."""
        return cls.stack(laws).step(np.arange(len(laws)), e, frames, period_s)

    @classmethod
    def stack(cls, laws: Sequence[DecoupledLaw]) -> _DecoupledStack:
        """M laws' ``K S`` as one array (M, 5) (a lockstep batch's DP laws)."""
        return _DecoupledStack(np.array([np.asarray(law.gain_per_s, dtype=float) * law.signs for law in laws]))


@dataclass(frozen=True)
class _DecoupledStack:
    """``K S`` (M, 5) of M DP laws (no state: nothing to write back)."""

    gain_signs: NDArray[np.float64]

    @property
    def J(self) -> NDArray[np.float64]:
        return np.full((self.gain_signs.shape[0], 5, 5), np.nan)  # no image Jacobian

    def keep_records(self, keep: bool) -> None:
        pass

    def estimator_record(self, row: int) -> EstimatorRecord | None:
        return None

    def step(self, rows: NDArray[np.intp], e: NDArray[np.float64], frames: Sequence[Frame],
             period_s: float) -> NDArray[np.float64]:
        return -period_s * self.gain_signs[rows] * e

    def finish(self) -> None:
        pass


def dp_wrench(e: ArrayLike, signs: ArrayLike, kp: ArrayLike) -> NDArray[np.float64]:
    """The wrench ``Kp S e`` of paper eq. 28 on the full twist axes, shape (..., 5) -> (..., 6).

    ``e`` (px, px, px, deg, deg), ``signs`` and ``kp`` (N/px, N m/deg) broadcast against each
    other; the result has (N, N, N, N m, 0, N m) on (vx, vy, vz, wx, wy, wz): nothing about world
    y, so that ``J^T wrench`` with the full world-aligned Jacobian ``J`` equals ``J5^T Kp S e``.
    """
    wrench5 = np.asarray(kp) * np.asarray(signs) * np.asarray(e)
    wrench = np.zeros(wrench5.shape[:-1] + (6,))
    wrench[..., _TWIST5] = wrench5
    return wrench


def dp_torque_from_wrench(gravity_Nm: NDArray, dq: NDArray, jacobian_T_wrench: NDArray,
                          kd: NDArray) -> NDArray[np.float64]:
    """Paper eq. 28 given ``J^T Kp S e`` (N m): ``tau = g(q) - Kd dq - J^T Kp S e``, ndarrays (..., nv).

    The form the simulators' hot loops call (one run or a batch): the wrench changes only when
    a new camera frame arrives (:func:`dp_wrench`), the Jacobian at every tick.
    """
    return gravity_Nm - kd * dq - jacobian_T_wrench  # ndarrays: no conversions on the hot path


def dp_torque(
    gravity_Nm: ArrayLike, dq: ArrayLike, J5: ArrayLike, e: ArrayLike, signs: ArrayLike,
    kp: ArrayLike, kd: ArrayLike,
) -> NDArray[np.float64]:
    """Torque level, paper eq. 28: ``tau = g(q) - Kd dq - J5^T Kp S e``.

    Parameters
    ----------
    gravity_Nm : array_like, shape (nv,)
        ``g(q)``, N m.
    dq : array_like, shape (nv,)
        Joint velocity, rad/s.
    J5 : array_like, shape (5, nv)
        Rows (vx, vy, vz, wx, wz) of the tool point's world-aligned Jacobian (m/rad, rad/rad).
    e : array_like, shape (5,)
        Feature error (px, px, px, deg, deg).
    signs : array_like, shape (5,)
        Diagonal of ``S``.
    kp : array_like, shape (5,)
        Diagonal of ``Kp``: N/px for the three point features, N m/deg for the angles.
    kd : array_like, shape (nv,)
        Diagonal of ``Kd``, N m s/rad.

    Returns
    -------
    tau : ndarray, shape (nv,)
        Joint torques, N m.
    """
    wrench = np.asarray(kp) * np.asarray(signs) * np.asarray(e)  # (N, N, N, N m, N m)
    return np.asarray(gravity_Nm) - np.asarray(kd) * np.asarray(dq) - np.asarray(J5).T @ wrench


#: The torque level's joint damping Kd (N m s/rad) of a 6-joint arm when ``[controller] torque_kd`` is not given.
DEFAULT_TORQUE_KD = (20.0, 20.0, 10.0, 2.0, 2.0, 2.0)


def joint_damping(torque_kd: Sequence[float] | None, nv: int, arm: str) -> NDArray[np.float64]:
    """The joint damping Kd (nv,) N m s/rad of the torque law for an arm with ``nv`` joints: ``torque_kd``,
    or :data:`DEFAULT_TORQUE_KD` for a 6-joint arm when it is None.

    Raises
    ------
    ValueError
        The length does not match the arm, or no default exists for its joint count (the message
        names ``[controller] torque_kd``).
    """
    if torque_kd is None:
        if nv != len(DEFAULT_TORQUE_KD):
            raise ValueError(f"[controller] torque_kd is required for {arm} ({nv} joints): the default "
                             f"{DEFAULT_TORQUE_KD} is for 6-joint arms")
        return np.array(DEFAULT_TORQUE_KD)
    if len(torque_kd) != nv:
        raise ValueError(f"[controller] torque_kd has {len(torque_kd)} values, {arm} has {nv} joints")
    return np.array(torque_kd, dtype=float)

"""Online image-Jacobian estimators for the "KP" baseline (docs/theory/laws.md, REFERENCES.md).

The Jacobian ``J`` maps a Cartesian increment ``dr = (dX, dY, dZ [mm], drotX, drotZ [deg])``
to the feature increment ``ds = (du1, du2, dv1 [px], dth1, dth2 [deg])``: ``ds = J dr``.
Working in (mm, deg) keeps J's entries of comparable size (about 1 px/mm and 1 deg/deg
for the paper's cameras), so the damped pseudo-inverse needs no further scaling.

* :class:`KalmanJacobian`: Kalman filter on ``x = vec(J)`` (column-major),
  ``x_{k+1} = x_k + w`` with ``cov(w) = q I``, measurement ``ds = (dr^T kron I) x + v``,
  ``cov(v) = diag(r)`` (Qian & Su 2002; Liu et al., the paper's ref. 9); ``r`` one value for
  every feature or one per feature (px^2, deg^2).
* :class:`BroydenJacobian`: ``J += alpha (ds - J dr) dr^T / (dr^T dr)``, skipped when the
  move is too small to carry information (Jägersand 1997; Piepmeier et al. 2004).

Both are immutable: ``update`` returns a new estimator.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Self

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["damped_pinv", "damped_pinv_apply", "damped_pinvs", "KalmanJacobian", "KalmanStack", "BroydenJacobian",
           "BroydenStack", "jacobian_from_probes"]


def damped_pinv(J: ArrayLike, damping: ArrayLike) -> NDArray[np.float64]:
    """Damped least-squares inverse ``J^T (J J^T + mu^2 I)^-1`` with ``mu = damping * sigma_max(J)``.

    ``J`` (..., n, m), ``damping`` a scalar or (...,). With ``damping = 0`` this is the
    Moore-Penrose pseudo-inverse. The damping bounds the command near a singular (or badly
    estimated) Jacobian.
    """
    J = np.asarray(J, dtype=float)
    U, sig, Vt = np.linalg.svd(J, full_matrices=False)
    top = sig[..., :1] if sig.shape[-1] else np.zeros(sig.shape[:-1] + (1,))
    mu2 = (np.asarray(damping, dtype=float)[..., None] * top) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(sig**2 + mu2 > 0, sig / (sig**2 + mu2), 0.0)
    return np.swapaxes(Vt, -1, -2) * inv[..., None, :] @ np.swapaxes(U, -1, -2)


def damped_pinv_apply(J: ArrayLike, e: ArrayLike, damping: ArrayLike) -> NDArray[np.float64]:
    """``damped_pinv(J, damping) @ e`` of M systems: ``J`` (M, n, m), ``e`` (M, n), ``damping`` (M,) -> (M, m)."""
    return (damped_pinvs(J, damping) @ np.asarray(e, dtype=float)[..., None])[..., 0]


def damped_pinvs(J: ArrayLike, damping: ArrayLike) -> NDArray[np.float64]:
    """:func:`damped_pinv` of M matrices ``J`` (M, n, m), ``damping`` (M,) -> (M, m, n).

    With ``damping > 0``: ``J^T (J J^T + mu^2 I)^-1`` with ``sigma_max^2`` the largest eigenvalue of
    ``J J^T``, stacked (eigvalsh and solve: a few us per system, against tens for the SVD of
    :func:`damped_pinv`, which the rest use).
    """
    J, damping = np.asarray(J, dtype=float), np.asarray(damping, dtype=float)
    if np.all(damping > 0) and np.all(np.isfinite(J)):
        JJt = J @ np.swapaxes(J, 1, 2)
        mu2 = damping**2 * np.linalg.eigvalsh(JJt)[:, -1]
        if np.all(mu2 > 0):  # (J J^T + mu^2 I) is symmetric: its inverse times J, transposed
            return np.swapaxes(np.linalg.solve(JJt + mu2[:, None, None] * np.eye(J.shape[1]), J), 1, 2)
    return damped_pinv(J, damping)


def jacobian_from_probes(ds: ArrayLike, dr: ArrayLike) -> NDArray[np.float64]:
    """Initial Jacobian from one probing move per axis: column ``i = ds_i / dr_i``.

    Parameters
    ----------
    ds : array_like, shape (5, 5)
        ``ds[i]`` = feature change (px, deg) of the move along axis ``i``.
    dr : array_like, shape (5,)
        Probe step of each axis (mm, deg).
    """
    return np.asarray(ds, dtype=float).T / np.asarray(dr, dtype=float)[None, :]


class KalmanStack:
    """The state of M :class:`KalmanJacobian` filters as arrays, updated in place (a lockstep batch's
    estimators): ``J`` (M, n, m), ``P`` (M, nm, nm), ``q`` (M,), ``r`` (M, n), ``min_step`` (M,)."""

    def __init__(self, filters: Sequence[KalmanJacobian]) -> None:
        n = filters[0].J.shape[0]
        self.J = np.array([f.J for f in filters], dtype=float)
        self.P = np.array([f.P for f in filters], dtype=float)
        self.q = np.array([f.q for f in filters], dtype=float)
        self.r = np.array([np.broadcast_to(f.r, (n,)) for f in filters], dtype=float)
        self.min_step = np.array([f.min_step for f in filters], dtype=float)
        self._scalar_r = [np.ndim(f.r) == 0 for f in filters]

    def update(self, rows: NDArray[np.intp], ds: NDArray[np.float64], dr: NDArray[np.float64]) -> NDArray[np.bool_]:
        """:meth:`KalmanJacobian.update` of the filters ``rows`` with ``ds``, ``dr`` (len(rows), 5), in place;
        returns which were updated (a move of at least ``min_step`` and a finite ``ds``)."""
        moved = (np.sqrt(np.sum(dr * dr, axis=1)) > self.min_step[rows]) & np.isfinite(ds).all(axis=1)
        if not moved.any():
            return moved
        idx, ds, dr = rows[moved], ds[moved], dr[moved]
        _, n, m = self.J.shape
        # H = dr^T kron I (n, n m): ds = H vec(J), vec column-major
        H = np.einsum("ki,ab->kaib", dr, np.eye(n)).reshape(idx.size, n, n * m)
        x = self.J[idx].transpose(0, 2, 1).reshape(idx.size, n * m)
        P = self.P[idx] + self.q[idx, None, None] * np.eye(n * m)
        Ht = np.swapaxes(H, 1, 2)
        HP = H @ P
        S = HP @ Ht + self.r[idx, :, None] * np.eye(n)
        K = np.swapaxes(np.linalg.solve(S, HP), 1, 2)
        x = x + (K @ (ds - (H @ x[..., None])[..., 0])[..., None])[..., 0]
        P = P - K @ H @ P
        self.P[idx] = 0.5 * (P + np.swapaxes(P, 1, 2))
        self.J[idx] = x.reshape(idx.size, m, n).transpose(0, 2, 1)
        return moved

    def estimator(self, i: int) -> KalmanJacobian:
        """Filter ``i`` as a :class:`KalmanJacobian`."""
        r = float(self.r[i, 0]) if self._scalar_r[i] else self.r[i].copy()
        return KalmanJacobian(self.J[i].copy(), self.P[i].copy(), float(self.q[i]), r, float(self.min_step[i]))


class BroydenStack:
    """The state of M :class:`BroydenJacobian` estimates as arrays, updated in place:
    ``J`` (M, n, m), ``alpha`` (M,), ``min_step`` (M,)."""

    def __init__(self, estimates: Sequence[BroydenJacobian]) -> None:
        self.J = np.array([b.J for b in estimates], dtype=float)
        self.alpha = np.array([b.alpha for b in estimates], dtype=float)
        self.min_step = np.array([b.min_step for b in estimates], dtype=float)

    def update(self, rows: NDArray[np.intp], ds: NDArray[np.float64], dr: NDArray[np.float64]) -> NDArray[np.bool_]:
        """:meth:`BroydenJacobian.update` of the estimates ``rows``, in place; returns which were updated."""
        norm2 = np.sum(dr * dr, axis=1)
        moved = (norm2 > self.min_step[rows] ** 2) & np.isfinite(ds).all(axis=1)
        if moved.any():
            idx, ds, dr, norm2 = rows[moved], ds[moved], dr[moved], norm2[moved]
            J = self.J[idx]
            residual = ds - (J @ dr[..., None])[..., 0]
            outer = residual[:, :, None] * dr[:, None, :]
            self.J[idx] = J + self.alpha[idx, None, None] * outer / norm2[:, None, None]
        return moved

    def estimator(self, i: int) -> BroydenJacobian:
        """Estimate ``i`` as a :class:`BroydenJacobian`."""
        return BroydenJacobian(self.J[i].copy(), float(self.alpha[i]), float(self.min_step[i]))


class _Stacked:
    """``update``, ``update_many`` and ``stack`` of an immutable estimate, all through its stack class
    (``_stack``: the arrays of M estimates, updated in place), so each estimator's rule is written once."""

    _stack: ClassVar[type]

    def update(self, ds: ArrayLike, dr: ArrayLike) -> Self:
        """The estimate after a measured ``ds`` (5,) for a move ``dr`` (5,) (itself when the move is skipped)."""
        return self.update_many([self], np.asarray(ds, dtype=float)[None], np.asarray(dr, dtype=float)[None])[0]

    @classmethod
    def update_many(cls, estimates: Sequence[Self], ds: ArrayLike, dr: ArrayLike) -> list[Self]:
        """:meth:`update` of M estimates at once (``ds``, ``dr`` (M, 5)); one not updated is returned as is."""
        stack = cls.stack(estimates)
        used = stack.update(np.arange(len(estimates)), np.asarray(ds, dtype=float), np.asarray(dr, dtype=float))
        return [stack.estimator(i) if u else est for i, (est, u) in enumerate(zip(estimates, used.tolist(),
                                                                                strict=True))]

    @classmethod
    def stack(cls, estimates: Sequence[Self]) -> Any:
        """M estimates as arrays, updated in place (:class:`KalmanStack` or :class:`BroydenStack`)."""
        return cls._stack(estimates)


@dataclass(frozen=True, eq=False)
class KalmanJacobian(_Stacked):
    """Kalman-filter estimate of the 5 x 5 image Jacobian (px or deg per mm or deg): ``update`` is one
    predict/correct step."""

    _stack = KalmanStack

    J: NDArray[np.float64]
    P: NDArray[np.float64]
    q: float = 1e-4
    r: float | NDArray[np.float64] = 0.1
    min_step: float = 0.0

    @classmethod
    def start(cls, J0: ArrayLike, p0: float, q: float, r: float | ArrayLike,
              min_step: float = 0.0) -> KalmanJacobian:
        """Filter with ``J = J0`` and covariance ``p0 I``; moves with ``|dr| < min_step`` are skipped.

        ``r``: the measurement noise variance of ``ds``, one value or one per feature (px^2, deg^2).
        """
        J0 = np.array(J0, dtype=float)
        r_arr = np.broadcast_to(np.asarray(r, dtype=float), (J0.shape[0],))
        if not np.all(np.isfinite(r_arr) & (r_arr > 0)):
            raise ValueError(f"Kalman measurement noise r must be finite and > 0, got {np.asarray(r).tolist()}")
        return cls(J0, p0 * np.eye(J0.size), q, r if np.ndim(r) == 0 else r_arr.copy(), min_step)


@dataclass(frozen=True, eq=False)
class BroydenJacobian(_Stacked):
    """Broyden rank-one estimate of the 5 x 5 image Jacobian: ``update`` is
    ``J += alpha (ds - J dr) dr^T / (dr^T dr)``, no change for moves below ``min_step``."""

    _stack = BroydenStack

    J: NDArray[np.float64]
    alpha: float = 0.5
    min_step: float = 0.0

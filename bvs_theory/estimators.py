"""Online image-Jacobian estimators for the "KP" baseline (THEORY §7, REFERENCES.md).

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
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Up to this many systems, the one-matrix SVD formula is used (the serial run's numbers).
_FEW = 4

__all__ = ["damped_pinv", "damped_pinv_apply", "KalmanJacobian", "BroydenJacobian", "jacobian_from_probes"]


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
    """``damped_pinv(J, damping) @ e`` of M systems: ``J`` (M, n, m), ``e`` (M, n), ``damping`` (M,) -> (M, m).

    For more than a few systems with ``damping > 0``: ``J^T (J J^T + mu^2 I)^-1 e`` with
    ``sigma_max^2`` the largest eigenvalue of ``J J^T``, stacked (eigvalsh and solve: a few us per
    system, against tens for the SVD of :func:`damped_pinv`, which the rest use).
    """
    J, e, damping = np.asarray(J, dtype=float), np.asarray(e, dtype=float), np.asarray(damping, dtype=float)
    if J.shape[0] > _FEW and np.all(damping > 0) and np.all(np.isfinite(J)):
        JJt = J @ np.swapaxes(J, 1, 2)
        mu2 = damping**2 * np.linalg.eigvalsh(JJt)[:, -1]
        if np.all(mu2 > 0):
            y = np.linalg.solve(JJt + mu2[:, None, None] * np.eye(J.shape[1]), e[..., None])
            return (np.swapaxes(J, 1, 2) @ y)[..., 0]
    return (damped_pinv(J, damping) @ e[..., None])[..., 0]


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


@dataclass(frozen=True, eq=False)
class KalmanJacobian:
    """Kalman-filter estimate of the 5 x 5 image Jacobian (px or deg per mm or deg)."""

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

    def update(self, ds: ArrayLike, dr: ArrayLike) -> KalmanJacobian:
        """One predict/correct step with a measured ``ds`` (5,) after a move ``dr`` (5,)."""
        return self.update_many([self], np.asarray(ds, dtype=float)[None], np.asarray(dr, dtype=float)[None])[0]

    @classmethod
    def update_many(cls, filters: Sequence[KalmanJacobian], ds: NDArray[np.float64],
                    dr: NDArray[np.float64]) -> list[KalmanJacobian]:
        """:meth:`update` of M filters at once (``ds``, ``dr`` (M, 5)); a filter not updated is returned as is."""
        ds, dr = np.asarray(ds, dtype=float), np.asarray(dr, dtype=float)
        min_step = np.array([f.min_step for f in filters])
        moved = (np.linalg.norm(dr, axis=1) > min_step) & np.all(np.isfinite(ds), axis=1)
        out = list(filters)
        idx = np.flatnonzero(moved)
        if not idx.size:
            return out
        n, m = filters[0].J.shape
        ds, dr = ds[idx], dr[idx]
        # H = dr^T kron I (n, n m): ds = H vec(J), vec column-major
        H = np.einsum("ki,ab->kaib", dr, np.eye(n)).reshape(idx.size, n, n * m)
        x = np.array([filters[i].J.reshape(-1, order="F") for i in idx])
        q = np.array([filters[i].q for i in idx])
        r = np.array([np.broadcast_to(filters[i].r, (n,)) for i in idx])
        P = np.array([filters[i].P for i in idx]) + q[:, None, None] * np.eye(n * m)
        Ht = np.swapaxes(H, 1, 2)
        HP = H @ P
        S = HP @ Ht + r[:, :, None] * np.eye(n)
        K = np.swapaxes(np.linalg.solve(S, HP), 1, 2)
        x = x + (K @ (ds - (H @ x[..., None])[..., 0])[..., None])[..., 0]
        P = P - K @ H @ P
        P = 0.5 * (P + np.swapaxes(P, 1, 2))
        for j, i in enumerate(idx.tolist()):
            out[i] = replace(filters[i], J=x[j].reshape((n, m), order="F"), P=P[j])
        return out


@dataclass(frozen=True, eq=False)
class BroydenJacobian:
    """Broyden rank-one estimate of the 5 x 5 image Jacobian."""

    J: NDArray[np.float64]
    alpha: float = 0.5
    min_step: float = 0.0

    def update(self, ds: ArrayLike, dr: ArrayLike) -> BroydenJacobian:
        """``J += alpha (ds - J dr) dr^T / (dr^T dr)``; no change for moves below ``min_step``."""
        return self.update_many([self], np.asarray(ds, dtype=float)[None], np.asarray(dr, dtype=float)[None])[0]

    @classmethod
    def update_many(cls, estimates: Sequence[BroydenJacobian], ds: NDArray[np.float64],
                    dr: NDArray[np.float64]) -> list[BroydenJacobian]:
        """:meth:`update` of M estimates at once (``ds``, ``dr`` (M, 5)); one not updated is returned as is."""
        ds, dr = np.asarray(ds, dtype=float), np.asarray(dr, dtype=float)
        norm2 = np.sum(dr * dr, axis=1)
        min_step = np.array([b.min_step for b in estimates])
        out = list(estimates)
        idx = np.flatnonzero((norm2 > min_step**2) & np.all(np.isfinite(ds), axis=1))
        if not idx.size:
            return out
        J = np.array([estimates[i].J for i in idx])
        alpha = np.array([estimates[i].alpha for i in idx])
        residual = ds[idx] - (J @ dr[idx][..., None])[..., 0]
        J = J + alpha[:, None, None] * (residual[:, :, None] * dr[idx][:, None, :]) / norm2[idx][:, None, None]
        for j, i in enumerate(idx.tolist()):
            out[i] = replace(estimates[i], J=J[j])
        return out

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

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["damped_pinv", "KalmanJacobian", "BroydenJacobian", "jacobian_from_probes"]


def damped_pinv(J: ArrayLike, damping: float) -> NDArray[np.float64]:
    """Damped least-squares inverse ``J^T (J J^T + mu^2 I)^-1`` with ``mu = damping * sigma_max(J)``.

    With ``damping = 0`` this is the Moore-Penrose pseudo-inverse. The damping bounds the
    command near a singular (or badly estimated) Jacobian.
    """
    J = np.asarray(J, dtype=float)
    U, sig, Vt = np.linalg.svd(J, full_matrices=False)
    mu2 = (damping * (sig[0] if sig.size else 0.0)) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(sig**2 + mu2 > 0, sig / (sig**2 + mu2), 0.0)
    return (Vt.T * inv) @ U.T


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
        ds, dr = np.asarray(ds, dtype=float), np.asarray(dr, dtype=float)
        if np.linalg.norm(dr) <= self.min_step or not np.all(np.isfinite(ds)):
            return self
        n = self.J.shape[0]
        H = np.kron(dr[None, :], np.eye(n))  # (n, n*m): ds = H vec(J), vec column-major
        x = self.J.reshape(-1, order="F")
        P = self.P + self.q * np.eye(x.size)
        S = H @ P @ H.T + np.diag(np.broadcast_to(self.r, (n,)))
        K = np.linalg.solve(S, H @ P).T
        x = x + K @ (ds - H @ x)
        P = P - K @ H @ P
        return replace(self, J=x.reshape(self.J.shape, order="F"), P=0.5 * (P + P.T))


@dataclass(frozen=True, eq=False)
class BroydenJacobian:
    """Broyden rank-one estimate of the 5 x 5 image Jacobian."""

    J: NDArray[np.float64]
    alpha: float = 0.5
    min_step: float = 0.0

    def update(self, ds: ArrayLike, dr: ArrayLike) -> BroydenJacobian:
        """``J += alpha (ds - J dr) dr^T / (dr^T dr)``; no change for moves below ``min_step``."""
        ds, dr = np.asarray(ds, dtype=float), np.asarray(dr, dtype=float)
        norm2 = float(dr @ dr)
        if norm2 <= self.min_step**2 or not np.all(np.isfinite(ds)):
            return self
        J = self.J + self.alpha * np.outer(ds - self.J @ dr, dr) / norm2
        return replace(self, J=J)

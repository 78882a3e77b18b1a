"""A box of rigs: its parameters and the cameras over them, for the robust core and the loop's tick map
(docs/theory/robust.md).

The rig parameters ``theta`` (p,) are those of :func:`rig_parameters`
(per camera the misalignment ``delta`` (rad), the centre's offset ``dt`` (m), the focal change ``f`` and the
principal point's ``dc`` (px), wherever the box has a nonzero half-width). Over boxes of them the cameras of
:class:`~bvs_theory.certificates.tickmap.LoopModel` become intervals, or forward-mode Duals when ``theta``
are variables of the map (the start certificate carries them as constant coordinates of the state):

* ``R_wc = R_wc0 exp([delta]x)``, enclosed as ``R_wc0 (I + [delta]x + ([delta]x)² / 2 + E)``, the tail E
  and its first and second derivatives bounded by
  :func:`exp_tail_bounds` (``r`` the largest ``|delta|`` on the box);
  applied as ``P^T (R_wc0^T v)``;
* ``t = t0 + dt``, ``ax = ax0 (1 + f)``, ``ay = ay0 (1 + f)``, ``(u0, v0) = (u00, v00) + dc``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bvs_theory.certificates.sets import Dual, Interval
from bvs_theory.certificates.tickmap import LoopModel
from bvs_theory.certificates.uncertainty import RigUncertainty
from bvs_theory.vision.camera import Rig

__all__ = ["RigBox", "camera_constants", "exp_tail_bounds", "rig_model", "rig_parameters"]

_TINY = 2.0 ** -1000


def rig_parameters(unc: RigUncertainty | None) -> tuple[NDArray, NDArray]:
    """The rig parameters a box of rigs varies: their indices (p,) into the 21 of
    :meth:`~bvs_theory.certificates.uncertainty.RigUncertainty.half_widths` (per camera ``delta`` (3, rad),
    ``dt`` (3, m), ``f`` (1), ``dc`` (2, px); the marker offset is not covered) whose half-width is nonzero,
    and those half-widths (p,). None or no uncertainty: empty."""
    if unc is None or unc.is_zero:
        return np.zeros(0, dtype=int), np.zeros(0)
    h = unc.half_widths()[:18]
    index = np.flatnonzero(h > 0)
    return index, h[index]


def exp_tail_bounds(r: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Bounds of the tail ``E = sum_{k>=3} [delta]^k / k!`` of ``exp([delta]x)`` for ``|delta| <= r`` (rad):
    ``|E_ij| <= ||E||_2 <= e^r - 1 - r - r²/2``, ``|dE_ij / d delta_l| <= e^r - 1 - r`` and ``|d²E_ij / d delta_l
    d delta_m| <= e^r - 1`` (each term differentiated j times has at most ``k! / (k - j)!`` terms of 2-norm
    ``<= r^(k - j)``, the [e_l]x of norm 1), each padded for its rounding."""
    r = np.asarray(r, dtype=float)
    em1 = np.expm1(r)
    return ((em1 - r - 0.5 * r * r) * (1 + 1e-6) + _TINY, (em1 - r) * (1 + 1e-6) + _TINY, em1 * (1 + 1e-6) + _TINY)


def camera_constants(rig: Rig) -> tuple:
    """Per camera of ``rig`` the floats ``(R_wc (3, 3), t_wc_m (3,), ax, ay, u0, v0, width, height)`` (px):
    the layout of :attr:`~bvs_theory.certificates.tickmap.LoopModel.cams` and :attr:`RigBox.cams0`."""
    return tuple((np.asarray(c.R_wc), np.asarray(c.t_wc_m), c.intrinsics.ax_px, c.intrinsics.ay_px,
                  c.intrinsics.u0_px, c.intrinsics.v0_px, c.intrinsics.width_px, c.intrinsics.height_px)
                 for c in rig.cameras)


def _tail(r: NDArray, var: list, m: int, order: int) -> Interval | Dual:
    """The tail ``E`` of ``exp([delta]x)`` (value, and for Duals ``var`` its derivative bounds in their rows;
    :func:`exp_tail_bounds`)."""
    rem, d1, d2 = exp_tail_bounds(r)
    value = Interval(-rem, rem)
    duals = [x for x in var if isinstance(x, Dual)]
    if not duals:
        return value
    rows = np.zeros(m, dtype=bool)
    for x in duals:
        rows |= np.any(x.g.hi != 0, axis=tuple(range(x.g.hi.ndim - 1)))
    b1 = d1[..., None]
    g = Interval(np.where(rows, -b1, 0.0), np.where(rows, b1, 0.0))
    h = None
    if order >= 2:
        b2 = d2[..., None, None]
        block = rows[:, None] & rows[None, :]
        h = Interval(np.where(block, -b2, 0.0), np.where(block, b2, 0.0))
    return Dual(value, g, h)


def _rotation(d: list, r: NDArray, m: int, order: int) -> list[list]:
    """``exp([delta]x)`` (3 x 3) of the components ``d`` (Intervals or Duals) with ``|delta| <= r``."""
    tail = _tail(r, d, m, order)
    sq = [x.sqr() * 0.5 for x in d]
    skew = [[0.0, -d[2], d[1]], [d[2], 0.0, -d[0]], [-d[1], d[0], 0.0]]
    P = []
    for i in range(3):
        row = []
        for j in range(3):
            quad = -(sq[(i + 1) % 3] + sq[(i + 2) % 3]) if i == j else d[i] * d[j] * 0.5
            row.append(tail + quad + skew[i][j] + (1.0 if i == j else 0.0))
        P.append(row)
    return P


@dataclass(frozen=True, eq=False)
class RigBox:
    """A box of rigs around the stored one: ``index`` (p,) the varied parameters of
    :func:`rig_parameters`, ``half`` (p,) their half-widths, ``cams0`` the
    stored cameras (:attr:`LoopModel.cams`)."""

    index: NDArray
    half: NDArray
    cams0: tuple

    @property
    def p(self) -> int:
        return len(self.half)

    @property
    def box(self) -> Interval:
        """The whole box (p,)."""
        return Interval(-self.half, self.half)

    def camera_of(self) -> NDArray:
        """The camera (0 or 1) of each varied parameter (p,)."""
        return self.index // 9

    def cameras(self, theta: Interval, first: int | None = None, m: int = 0, order: int = 1, *,
                own: bool = False) -> tuple:
        """The cameras over ``theta`` (Interval (..., p)) in the layout of :attr:`LoopModel.cams`: Interval
        entries, or with ``first`` Duals of ``m`` variables, parameter k the variable ``first + k``
        (``order`` 2: with Hessians). ``own``: each camera's parameters are the variables ``0, 1, ..`` of
        that camera alone (``first`` and ``m`` unused; every quantity of one camera depends on its own
        parameters only, so its derivatives are those in the whole box's)."""
        par: list = [0.0] * 18
        cam = self.camera_of()
        for k, at in enumerate(self.index):
            x = theta[..., k]
            if own:
                par[at] = Dual.var(x, int(np.sum(cam[:k] == cam[k])), int(np.sum(cam == cam[k])), order)
            else:
                par[at] = x if first is None else Dual.var(x, first + k, m, order)
        out = []
        for i, (R0, t0, ax, ay, u0, v0, W, H) in enumerate(self.cams0):
            q = par[9 * i: 9 * i + 9]
            if any(not isinstance(x, float) for x in q[:3]):
                d = [x if not isinstance(x, float) else Interval(np.zeros(theta.shape[:-1])) for x in q[:3]]
                lo = np.stack([theta.lo[..., k] for k, at in enumerate(self.index) if 9 * i <= at < 9 * i + 3], -1)
                hi = np.stack([theta.hi[..., k] for k, at in enumerate(self.index) if 9 * i <= at < 9 * i + 3], -1)
                r = np.sqrt(np.sum(np.maximum(np.abs(lo), np.abs(hi)) ** 2, axis=-1)) * (1 + 1e-12)
                m_i = int(np.sum(cam == i)) if own else m
                R = (np.asarray(R0, dtype=float), _rotation(d, r, m_i, order))
            else:
                R = R0
            t = [q[3 + j] + float(t0[j]) if not isinstance(q[3 + j], float) else float(t0[j]) for j in range(3)]
            f = q[6] + 1.0
            out.append((R, t, f * ax, f * ay, q[7] + u0, q[8] + v0, W, H))
        return tuple(out)


def rig_model(model: LoopModel, unc: RigUncertainty | None) -> LoopModel:
    """``model`` over the box of rigs ``unc`` (its errors then taught on each rig, :func:`errors_enclosure
    <bvs_theory.certificates.tickmap.errors_enclosure>`); ``model`` itself for None or no uncertainty."""
    index, half = rig_parameters(unc)
    if not len(half):
        return model
    return dataclasses.replace(model, rig=RigBox(index, half, model.cams))

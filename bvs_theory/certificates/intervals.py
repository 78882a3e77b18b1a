"""Verified level of the DP certificate: interval bounds over boxes covering Omega_c (docs/theory/certificate.md).

What is verified, and how (:func:`verified_level`):

* Chart. A state is ``xi = (dp [mm] (3), w (2))``: ``p1 = p* + dp``, the line direction
  ``n(w) = (d* + w1 a + w2 b) / sqrt(1 + |w|²)`` (gnomonic chart about the goal's direction d*,
  a, b orthonormal and normal to d*: a bijection of R² onto the open hemisphere around d*), and
  ``p2 = p1 + l n(w)``. The features depend on (p1, p2) only.
* Boxes. A box ``Y`` of the chart (from the sampled region at the candidate level, inflated) is split
  into sub-boxes; on each, outward-rounded interval arithmetic (every operation rounded outwards by at
  least one ulp; IEEE-754 operations are correctly rounded, so the enclosures are rigorous) encloses the
  pixels, the depths, the errors e (the angle errors from the exact corner extremes of atan2 on a
  rectangle in the right half plane after rotating by -th*), and the entries of ``X = T Js K S`` (the
  analytic image Jacobian of :func:`bvs_theory.vision.features.image_jacobian`, the same formulas), each
  as the intersection of the natural extension and mean-value forms (:func:`box_enclosures`).
* Rigs. Over a box of rigs (:func:`rig_parameters`) the camera parameters are variables of the forward
  differentiation too (mean-value forms in state and rig parameters); :func:`box_enclosures` takes a
  sub-box of the rig parameters per box, the covering uses the whole box of rigs for every state box.
* Covering. A sub-box whose enclosure has ``max_i d_i |e_i| > c`` everywhere is outside the level
  set and dropped; the rest (kept boxes) cover ``{||D e||∞ <= c} ∩ Y``. If no kept box touches the
  boundary of Y, the level set has no point on that boundary, so the connected component of the goal,
  Omega_c, lies inside the kept boxes. Kept boxes must have both markers in front of both cameras and
  inside both images with :data:`~bvs_theory.certificates.contraction.MARGIN_PX`.
* Bound. A and B are the elementwise maxima over kept boxes of the upper bounds of
  ``|I - X diag(alpha)|`` (alpha at the four saturation corners; convex in X_ii and alpha) and
  ``|X|``, weighted by D; the level is verified when ``||A + L B B||∞ < 1 - 1e-9`` (the margin covers
  the rounding of the float constants T K S and of the final 5 x 5 products) or ``rho + L mu² < 1 - 1e-9``.
* Splitting. Boxes touching the boundary, not proven visible, or with the largest per-box q are bisected
  along their widest side (relative to Y), up to a box budget; on failure the level is shrunk by 0.6
  and Y re-derived (the first level tried keeps half the goal's margin in the sampled q);
  after a few tries the verified level is 0.
* Radii and starts. :func:`verified_radii` and :func:`verified_start` prove paths from the goal inside
  the level set piece by piece (what a verified certificate reports; never samples).

The chart map's rigour rests on the gnomonic bijection.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bvs_theory.certificates.problem import MARGIN_PX, Level, Problem
from bvs_theory.certificates.rigbox import RigBox, camera_constants, exp_tail_bounds, rig_parameters
from bvs_theory.certificates.sampling import RADIUS_POINTS, Samples, alphas, radius_dicts, radius_paths
from bvs_theory.certificates.sets import Dual, Interval, quadratic_enclosure
from bvs_theory.certificates.uncertainty import RigUncertainty
from bvs_theory.core.geometry import pose_mm_deg_to_position_rotation, rotation_from_vector

__all__ = ["FORMS", "BoxEnclosures", "Iv", "IvD", "RigQuadratic", "verified_level", "box_enclosures", "chart",
           "goal_offsets", "rig_quadratic", "proven_inside", "verified_radii", "verified_start"]

_MAX_BOXES = 120_000
_ROUNDS = 20
_TRIES = 5
_SHRINK = 0.6
_GROW = 1.25
_GROWTHS = 5
_Q_MARGIN = 1e-9
_ULP = 2.0 ** -52
_CHUNK = 16384
_TINY = 2.0 ** -1000


class Iv:
    """Intervals ``[lo, hi]`` on arrays, every operation rounded outwards by one ulp."""

    __slots__ = ("hi", "lo")

    def __init__(self, lo: NDArray | float, hi: NDArray | float | None = None) -> None:
        lo = np.asarray(lo, dtype=float)
        hi = lo if hi is None else np.asarray(hi, dtype=float)
        self.lo = np.fmax(lo, -np.inf)  # NaN (an undefined bound) -> -inf
        self.hi = np.fmin(hi, np.inf)

    @staticmethod
    def _raw(lo: NDArray, hi: NDArray) -> Iv:
        out = Iv.__new__(Iv)
        out.lo, out.hi = lo, hi
        return out

    @staticmethod
    def _out(lo: NDArray, hi: NDArray) -> Iv:
        """Outward by at least one ulp: ``x - (|x| 2^-52 + 2^-1000)`` is below the float before x for a
        normal x (and below any underflowed result); NaN bounds become -inf / +inf."""
        if np.ndim(lo) == 0 or np.ndim(hi) == 0 or not isinstance(lo, np.ndarray) or not isinstance(hi, np.ndarray):
            return Iv._raw(np.fmax(np.asarray(lo - (np.abs(lo) * _ULP + _TINY)), -np.inf),
                           np.fmin(np.asarray(hi + (np.abs(hi) * _ULP + _TINY)), np.inf))
        a = np.abs(lo)
        a *= _ULP
        a += _TINY
        np.subtract(lo, a, out=a)
        b = np.abs(hi)
        b *= _ULP
        b += _TINY
        np.add(hi, b, out=b)
        return Iv._raw(np.fmax(a, -np.inf, out=a), np.fmin(b, np.inf, out=b))

    def __add__(self, o: Iv | float) -> Iv:
        if isinstance(o, IvD):
            return NotImplemented
        if isinstance(o, Iv):
            return Iv._out(self.lo + o.lo, self.hi + o.hi)
        return Iv._out(self.lo + o, self.hi + o)

    __radd__ = __add__

    def __neg__(self) -> Iv:
        return Iv._raw(-self.hi, -self.lo)

    def __sub__(self, o: Iv | float) -> Iv:
        if isinstance(o, IvD):
            return NotImplemented
        return self + (-o)

    def __rsub__(self, o: float) -> Iv:
        return (-self) + o

    def __mul__(self, o: Iv | float) -> Iv:
        if isinstance(o, IvD):
            return NotImplemented
        if isinstance(o, Iv):
            a, b, c, d = self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi
            # fmin / fmax skip a NaN (0 * inf: the product of a zero bound is 0 wherever the factor is finite)
            return Iv._out(np.fmin(np.fmin(a, b), np.fmin(c, d)), np.fmax(np.fmax(a, b), np.fmax(c, d)))
        o = float(o)
        return Iv._out(self.lo * o, self.hi * o) if o >= 0 else Iv._out(self.hi * o, self.lo * o)

    __rmul__ = __mul__

    def recip(self) -> Iv:
        """``1 / x``; the whole line where the interval contains 0."""
        ok = (self.lo > 0) | (self.hi < 0)
        lo = np.where(ok, 1.0 / np.where(ok, self.hi, 1.0), -np.inf)
        hi = np.where(ok, 1.0 / np.where(ok, self.lo, 1.0), np.inf)
        return Iv._out(lo, hi)

    def __truediv__(self, o: Iv) -> Iv:
        return self * o.recip()

    def meet(self, o: Iv) -> Iv:
        """The intersection of two enclosures of the same quantity (both rigorous: so is their meet)."""
        return Iv(np.maximum(self.lo, o.lo), np.minimum(self.hi, o.hi))

    def take(self, keep: NDArray) -> Iv:
        """The intervals at ``keep`` (a mask or index on the last axis)."""
        return Iv(self.lo[..., keep], self.hi[..., keep])

    def sqr(self) -> Iv:
        a, b = self.lo * self.lo, self.hi * self.hi
        lo = np.where((self.lo <= 0) & (self.hi >= 0), 0.0, np.minimum(a, b))
        return Iv._out(lo, np.maximum(a, b))

    def sqrt(self) -> Iv:
        return Iv._out(np.sqrt(np.maximum(self.lo, 0.0)), np.sqrt(np.maximum(self.hi, 0.0)))

    def mag(self) -> NDArray:
        """Upper bound of ``|x|``."""
        return np.maximum(np.abs(self.lo), np.abs(self.hi))

    def mig(self) -> NDArray:
        """Lower bound of ``|x|``."""
        return np.where((self.lo <= 0) & (self.hi >= 0), 0.0, np.minimum(np.abs(self.lo), np.abs(self.hi)))


class IvD:
    """An interval ``v`` (Iv, shape (n,)) with an interval gradient ``g`` (Iv, shape (5, n), or None for a
    constant) with respect to the five chart coordinates: forward-mode differentiation over boxes.

    Every rule is the exact derivative rule evaluated in :class:`Iv` (outward rounded), so ``g`` encloses the
    gradient of the function at every point of the box where it is differentiable; the mean-value form
    ``f(Y) ⊆ f(m) + g(Y) (Y - m)`` follows (:func:`box_enclosures`).
    """

    __slots__ = ("g", "v")

    def __init__(self, v: Iv, g: Iv | None = None) -> None:
        self.v, self.g = v, g

    @property
    def lo(self) -> NDArray:
        return self.v.lo

    @property
    def hi(self) -> NDArray:
        return self.v.hi

    @staticmethod
    def _parts(o: IvD | Iv | float) -> tuple[Iv | float, Iv | None]:
        return (o.v, o.g) if isinstance(o, IvD) else (o, None)

    def __add__(self, o: IvD | Iv | float) -> IvD:
        ov, og = IvD._parts(o)
        g = self.g if og is None else (og if self.g is None else self.g + og)
        return IvD(self.v + ov, g)

    __radd__ = __add__

    def __neg__(self) -> IvD:
        return IvD(-self.v, None if self.g is None else -self.g)

    def __sub__(self, o: IvD | Iv | float) -> IvD:
        return self + (-o)

    def __rsub__(self, o: Iv | float) -> IvD:
        return (-self) + o

    def __mul__(self, o: IvD | Iv | float) -> IvD:
        ov, og = IvD._parts(o)
        g = None if self.g is None else self.g * ov
        if og is not None:
            t = og * self.v
            g = t if g is None else g + t
        return IvD(self.v * ov, g)

    __rmul__ = __mul__

    def recip(self) -> IvD:
        r = self.v.recip()
        return IvD(r, None if self.g is None else -(self.g * r.sqr()))

    def __truediv__(self, o: IvD) -> IvD:
        return self * o.recip()

    def sqr(self) -> IvD:
        return IvD(self.v.sqr(), None if self.g is None else self.g * (self.v * 2.0))

    def sqrt(self) -> IvD:
        r = self.v.sqrt()
        return IvD(r, None if self.g is None else self.g * (r * 2.0).recip())


def _dot(row: list, v: list[Iv]) -> Iv:
    """``sum_j row_j v_j`` for float or :class:`Iv` coefficients."""
    out = v[0] * row[0]
    for coef, x in zip(row[1:], v[1:], strict=True):
        out = out + x * coef
    return out


@dataclass(frozen=True, eq=False)
class _CameraModel:
    """A camera's parameters as floats (one rig) or :class:`Iv` / :class:`IvD` (a box of rigs): ``R`` 3 x 3
    nested lists of floats (the configured R_wc), ``t`` (3, m), ``ax``, ``ay``, ``u0``, ``v0`` (px), the image
    size (px), ``ax0``, ``ay0`` the configured focal lengths (px: the image angles depend on ax / ay only,
    which a box of rigs keeps, since it scales both by 1 + f > 0); over a box of rigs also ``P`` =
    exp([delta]x) (:func:`_rotation_factor`), R_wc = R P, so that camera coordinates are taken as
    ``P^T (R^T v)`` (the float rotation first: the interval widths of P then meet the camera-frame vector,
    not the world one)."""

    R: list
    t: list
    ax: Iv | float
    ay: Iv | float
    u0: Iv | float
    v0: Iv | float
    width: float
    height: float
    ax0: float
    ay0: float
    P: list | None = None

    def to_camera(self, v: list) -> list:
        """``R_wc^T v`` of a world vector ``v`` (3 entries)."""
        q = [_dot([self.R[0][m], self.R[1][m], self.R[2][m]], v) for m in range(3)]
        return q if self.P is None else [_dot([self.P[0][m], self.P[1][m], self.P[2][m]], q) for m in range(3)]

    def to_world(self, g: list) -> list:
        """``R_wc g`` of a camera-frame vector ``g`` (3 entries; float 0 allowed)."""
        h = g if self.P is None else [_dot_sparse(self.P[m], g) for m in range(3)]
        return [_dot_sparse(self.R[j], h) for j in range(3)]


def _dot_sparse(row: list, v: list) -> Iv | IvD:
    """``sum_j row_j v_j`` skipping the exact float zeros of ``v``."""
    out = None
    for coef, x in zip(row, v, strict=True):
        if isinstance(x, float) and x == 0.0:
            continue
        term = x * coef
        out = term if out is None else out + term
    return out


def _rotation_factor(dlo: NDArray, dhi: NDArray, dv: list, nv: int) -> list[list]:
    """``P = exp([delta]x)`` over boxes ``[dlo, dhi]`` (n, 3) of ``delta`` (rad) as ``I + [delta]x +
    ([delta]x)² / 2 + E``: ``dv`` the three components (float 0, :class:`Iv` or :class:`IvD` variables), the
    quadratic term ``(delta delta^T - |delta|² I) / 2`` in their arithmetic (so its derivatives are exact).
    With ``r`` the largest ``|delta|`` on the box and the bounds of :func:`exp_tail_bounds`, ``E`` lies in
    ``E(c) + (e^r - 1 - r) sum_l |delta_l - c_l|`` around the midpoint c, ``E(c)`` in floats padded by 1e-14,
    and in ``|E_ij| <= e^r - 1 - r - r²/2``. For :class:`IvD` components E carries the gradient bound in the
    rows of ``delta``."""
    n = dlo.shape[0]
    c = 0.5 * (dlo + dhi)
    r = np.sqrt(np.sum(np.maximum(np.abs(dlo), np.abs(dhi)) ** 2, axis=1)) * (1 + 1e-12)
    rem, grad, _ = exp_tail_bounds(r)
    skew_c = np.zeros((n, 3, 3))
    skew_c[:, 0, 1], skew_c[:, 0, 2], skew_c[:, 1, 2] = -c[:, 2], c[:, 1], -c[:, 0]
    skew_c[:, 1, 0], skew_c[:, 2, 0], skew_c[:, 2, 1] = c[:, 2], -c[:, 1], c[:, 0]
    E_c = rotation_from_vector(c) - np.eye(3) - skew_c - 0.5 * (skew_c @ skew_c)
    spread = grad * np.sum(0.5 * (dhi - dlo), axis=1) + 1e-14
    skew = [[0.0, -dv[2], dv[1]], [dv[2], 0.0, -dv[0]], [-dv[1], dv[0], 0.0]]
    sq = [x if isinstance(x, float) else x.sqr() * 0.5 for x in dv]  # delta_k² / 2

    def half_product(i: int, j: int) -> Iv | IvD | float:  # (delta delta^T - |delta|² I)_ij / 2
        if i != j:
            return 0.0 if isinstance(dv[i], float) or isinstance(dv[j], float) else dv[i] * dv[j] * 0.5
        others = [sq[k] for k in range(3) if k != i and not isinstance(sq[k], float)]
        return 0.0 if not others else -(others[0] + others[1]) if len(others) == 2 else -others[0]

    rows = [k for k in range(3) if isinstance(dv[k], IvD)]
    P = [[None] * 3 for _ in range(3)]
    for i in range(3):
        for j in range(3):
            E = Iv(E_c[:, i, j] - spread, E_c[:, i, j] + spread).meet(Iv(-rem, rem))
            if rows:  # the gradient bound in the rows of the delta variables
                glo, ghi = np.zeros((nv, n)), np.zeros((nv, n))
                for k in rows:
                    at = np.flatnonzero(np.any(dv[k].g.hi != 0, axis=1))
                    glo[at], ghi[at] = -grad, grad
                E = IvD(E, Iv(glo, ghi))
            P[i][j] = E + half_product(i, j) + skew[i][j] + (1.0 if i == j else 0.0)
    return P


def _camera_models(prob: Problem, unc: RigUncertainty | None, theta_lo: NDArray | None = None,
                   theta_hi: NDArray | None = None, nv: int = 0) -> list[_CameraModel]:
    """The cameras of ``prob.rig``, or of the rigs ``theta`` in ``[theta_lo, theta_hi]`` (n, p) around them (the
    parameters of :func:`rig_parameters`; default: the whole box ``unc``, n = 1): ``R = R0 exp([delta]x)``
    (:func:`_rotation_factor`), ``t = t0 + dt``, ``ax = ax0 (1 + f)``, ``ay = ay0 (1 + f)``, ``u0 = u00 + dc_u``,
    ``v0 = v00 + dc_v``. ``nv > 0``: the parameters are :class:`IvD` variables, the k-th with the gradient row
    ``5 + k`` of ``nv`` (the mean-value form in the rig parameters); else :class:`Iv`."""
    index, half = rig_parameters(unc)
    if theta_lo is None:
        theta_lo, theta_hi = -half[None, :], half[None, :]
    theta_lo, theta_hi = np.atleast_2d(theta_lo), np.atleast_2d(theta_hi)
    n = theta_lo.shape[0]
    par: list = [0.0] * 18
    lo18, hi18 = np.zeros((n, 18)), np.zeros((n, 18))
    for k, at in enumerate(index):
        lo18[:, at], hi18[:, at] = theta_lo[:, k], theta_hi[:, k]
        value = Iv(theta_lo[:, k], theta_hi[:, k])
        if nv:
            g = np.zeros((nv, n))
            g[5 + k] = 1.0
            par[at] = IvD(value, Iv(g))
        else:
            par[at] = value
    out = []
    for i, cam in enumerate(prob.rig.cameras):
        k, R0, t0 = cam.intrinsics, np.asarray(cam.R_wc), np.asarray(cam.t_wc_m)
        q = par[9 * i: 9 * i + 9]
        P = None
        if any(not isinstance(x, float) for x in q[:3]):
            P = _rotation_factor(lo18[:, 9 * i: 9 * i + 3], hi18[:, 9 * i: 9 * i + 3], q[:3], nv)
        t = [q[3 + j] + float(t0[j]) if not isinstance(q[3 + j], float) else float(t0[j]) for j in range(3)]
        f = q[6]
        ax = k.ax_px if isinstance(f, float) else (f + 1.0) * k.ax_px
        ay = k.ay_px if isinstance(f, float) else (f + 1.0) * k.ay_px
        u0 = k.u0_px if isinstance(q[7], float) else q[7] + k.u0_px
        v0 = k.v0_px if isinstance(q[8], float) else q[8] + k.v0_px
        out.append(_CameraModel([[float(R0[r, c]) for c in range(3)] for r in range(3)], t, ax, ay, u0, v0,
                                k.width_px, k.height_px, k.ax_px, k.ay_px, P))
    return out


def _value(x: Iv | IvD | Interval | Dual) -> Iv | Interval:
    """The value enclosure of a quantity (itself for an interval)."""
    return x.v if isinstance(x, IvD | Dual) else x


def _cross(r: list, g: list) -> list:
    return [r[1] * g[2] - r[2] * g[1], r[2] * g[0] - r[0] * g[2], r[0] * g[1] - r[1] * g[0]]


def _angle_error(du: Iv, dv: Iv, theta_star_rad: float) -> tuple[Iv, NDArray]:
    """Enclosure (deg) of ``wrap(atan2(dv, du) - th*)``: rotate by -th*; on a rectangle in the right half
    plane atan2 is monotone in each coordinate, so its range is spanned by the corners (padded by 1e-9
    deg for atan2's last-digit error and the float rotation). Elsewhere [-180, 180]. Also returns where
    the rectangle is in the right half plane (n,): there the error is away from the cut."""
    c, s = math.cos(theta_star_rad), math.sin(theta_star_rad)
    x = du * c + dv * s
    y = dv * c - du * s
    ok = x.lo > 0
    corners = np.stack([np.arctan2(y.lo, x.lo), np.arctan2(y.lo, x.hi), np.arctan2(y.hi, x.lo),
                        np.arctan2(y.hi, x.hi)])
    lo = np.where(ok, np.degrees(corners.min(axis=0)) - 1e-9, -180.0)
    hi = np.where(ok, np.degrees(corners.max(axis=0)) + 1e-9, 180.0)
    return Iv(lo, hi), ok


@dataclass(frozen=True, eq=False)
class BoxEnclosures:
    """Per box (n boxes): ``e`` (5 Iv (n,): px, px, px, deg, deg), ``X`` (5 x 5 Iv (n,) of T Js K S),
    ``visible`` (n,) proven: both markers in front of both cameras and inside both images with the margin;
    ``form`` the enclosure used (``"natural"`` or ``"mean-value"``)."""

    e: list[Iv]
    X: list[list[Iv]]
    visible: NDArray
    form: str = "natural"

    def take(self, keep: NDArray) -> BoxEnclosures:
        """The boxes at ``keep`` (a mask or index)."""
        return BoxEnclosures([x.take(keep) for x in self.e], [[x.take(keep) for x in row] for row in self.X],
                             self.visible[keep], self.form)

    @staticmethod
    def concat(parts: list[BoxEnclosures]) -> BoxEnclosures:
        """The boxes of ``parts`` in order (the same form)."""
        def cat(xs: list[Iv]) -> Iv:
            return Iv._raw(np.concatenate([x.lo for x in xs], axis=-1), np.concatenate([x.hi for x in xs], axis=-1))

        return BoxEnclosures([cat([b.e[i] for b in parts]) for i in range(5)],
                             [[cat([b.X[i][j] for b in parts]) for j in range(5)] for i in range(5)],
                             np.concatenate([b.visible for b in parts]), parts[0].form)


#: The record of :func:`box_enclosures` (the name it had first).
_Boxes = BoxEnclosures

#: The forms :func:`box_enclosures` computes.
FORMS = ("natural", "mean-value")


def _evaluate(prob: Problem, xi: list, n: int, want_X: bool = True, cams: list[_CameraModel] | None = None,
              chart: bool = False) -> tuple[list, list[list], NDArray, NDArray]:
    """The model on chart coordinates ``xi`` (5 :class:`Iv` or :class:`IvD`, each over n boxes): the errors
    ``e`` (5), ``X`` (5 x 5, or None when not ``want_X``), ``visible`` (n,) and ``smooth`` (n,): where both
    angle errors are proven away from the cut at +-180 deg (there e is differentiable and an IvD's gradient
    is the error's; elsewhere the angle errors are [-180, 180]). ``cams``: the cameras (default: the rig's;
    :class:`~bvs_theory.certificates.sets.Dual` entries of the rig parameters allowed, with ``xi`` then
    :class:`~bvs_theory.certificates.sets.Interval`); the errors are against the goal features of ``prob`` (the
    configured rig's). ``chart``: instead of X the chart Jacobian ``de/dxi`` (px or deg per mm and per unit of
    w), from the same formulas with the line direction moved along ``dn/dw_k`` instead of ``e_x x n``,
    ``e_z x n``."""
    cams = _camera_models(prob, None) if cams is None else cams
    g = prob.goal
    a, b = _normal_basis(g.d)
    ell = float(np.linalg.norm(prob.off))
    p1 = [xi[k] * 1e-3 + float(g.p_m[k]) for k in range(3)]
    s = (xi[3].sqr() + xi[4].sqr() + 1.0).sqrt()
    n_ = [(xi[3] * float(a[k]) + xi[4] * float(b[k]) + float(g.d[k])) / s for k in range(3)]
    p2 = [p1[k] + n_[k] * ell for k in range(3)]
    visible = np.ones(n, dtype=bool)
    smooth = np.ones(n, dtype=bool)
    zero = Iv(np.zeros(n))
    s_star = prob.goal.s
    e: list = [zero] * 5
    rows: list[list] = [[zero] * 5 for _ in range(5)]
    # Feature slots (u1, u2, v1, th1, th2): camera 1 gives u1 (0), v1 (2), th1 (3); camera 2 u2 (1), th2 (4).
    slots = (((0, 0), (2, 1), 3, 2), ((1, 3), None, 4, 5))
    for k, (u_slot, v_slot, th_slot, th_index) in zip(cams, slots, strict=True):
        Rw, t = k.R, k.t
        pc = []
        for P in (p1, p2):  # Pc = R_wc^T (P - t), pixels and visibility of both markers
            dP = [P[j] - t[j] for j in range(3)]
            Xc, Yc, Zc = k.to_camera(dP)
            iz = Zc.recip()
            u, v = Xc * iz * k.ax + k.u0, Yc * iz * k.ay + k.v0
            Zv, uv, vv = _value(Zc), _value(u), _value(v)
            visible &= (Zv.lo > 0) & (uv.lo >= MARGIN_PX) & (uv.hi <= k.width - MARGIN_PX)
            visible &= (vv.lo >= MARGIN_PX) & (vv.hi <= k.height - MARGIN_PX)
            pc.append((Xc, Yc, Zc, iz, u, v))
        X1, Y1, Z1, iz1, u1, v1 = pc[0]
        e[u_slot[0]] = u1 - float(s_star[u_slot[1]])
        if v_slot is not None:
            e[v_slot[0]] = v1 - float(s_star[v_slot[1]])
        # The segment's image direction without the cancellation of u(p2) - u(p1): with nc = R_wc^T n,
        # (du, dv) = l / (Z1 Z2) (a / ..., b / ...), a = ax (ncx Z1 - X1 ncz), b = ay (ncy Z1 - Y1 ncz), and
        # l / (Z1 Z2) > 0 in front of the camera, so th = atan2(b, a). A translation moves p1 and p2 alike
        # (n fixed); a rotation w about world x or z moves n by w x n with p1 fixed.
        nc = k.to_camera(n_)
        a_ = (nc[0] * Z1 - X1 * nc[2]) * k.ax0
        b_ = (nc[1] * Z1 - Y1 * nc[2]) * k.ay0
        ir2 = (a_.sqr() + b_.sqr()).recip()
        th_star = math.radians(float(s_star[th_index]))
        if isinstance(a_, IvD):
            angle, ok = _angle_error(a_.v, b_.v, th_star)
            grad = None
            if a_.g is not None or b_.g is not None:  # d atan2(b, a) = (a db - b da) / (a^2 + b^2), in deg
                grad = ((b_.g * a_.v if b_.g is not None else 0.0) - (a_.g * b_.v if a_.g is not None else 0.0))
                grad = grad * ir2.v * (180.0 / math.pi)
            e[th_slot] = IvD(angle, grad)
        else:
            e[th_slot], ok = _angle_error(_value(a_), _value(b_), th_star)
        smooth &= ok
        if not want_X:
            continue
        if k.P is None:
            gu = [(X1 * iz1 * (-Rw[j][2]) + Rw[j][0]) * iz1 * k.ax for j in range(3)]  # du/dp1 (px/m)
            gv = [(Y1 * iz1 * (-Rw[j][2]) + Rw[j][1]) * iz1 * k.ay for j in range(3)]
            da = [(nc[0] * Rw[j][2] - nc[2] * Rw[j][0]) * k.ax0 for j in range(3)]
            db = [(nc[1] * Rw[j][2] - nc[2] * Rw[j][1]) * k.ay0 for j in range(3)]
        else:  # the same, as R_wc (d/dPc): du/dPc = ax iz (1, 0, -Xc iz), da/dPc1 = ax (-ncz, 0, ncx), ...
            fu, fv = iz1 * k.ax, iz1 * k.ay
            gu = k.to_world([fu, 0.0, -(X1 * iz1 * fu)])
            gv = k.to_world([0.0, fv, -(Y1 * iz1 * fv)])
            da = k.to_world([-(nc[2] * k.ax0), 0.0, nc[0] * k.ax0])
            db = k.to_world([0.0, -(nc[2] * k.ay0), nc[1] * k.ay0])
        rows[u_slot[0]] = [*gu, zero, zero]
        if v_slot is not None:
            rows[v_slot[0]] = [*gv, zero, zero]
        if chart:  # dn/dw_k = (a_k - n w_k / s) / s of n = (d* + w1 a + w2 b) / s
            moves = [[(float(v[m]) - n_[m] * (xi[3 + q] / s)) / s for m in range(3)] for q, v in enumerate((a, b))]
        else:
            moves = [_cross([float(axis == m) for m in range(3)], n_) for axis in (0, 2)]  # e_axis x n
        for wn in moves:
            dnc = k.to_camera(wn)
            da.append((dnc[0] * Z1 - X1 * dnc[2]) * k.ax0)
            db.append((dnc[1] * Z1 - Y1 * dnc[2]) * k.ay0)
        rows[th_slot] = [(a_ * db[j] - b_ * da[j]) * ir2 * (180.0 / math.pi) for j in range(5)]
    if not want_X:
        return e, None, visible, smooth
    per_mm_deg = (1e-3, 1e-3, 1e-3, math.pi / 180, math.pi / 180)
    col = [prob.T * float(prob.gain[j] * prob.signs[j]) * per_mm_deg[j] for j in range(5)]
    if chart:
        col = [1e-3, 1e-3, 1e-3, 1.0, 1.0]
    X = [[rows[i][j] * col[j] for j in range(5)] for i in range(5)]
    return e, X, visible, smooth


def _variables(lo: NDArray, hi: NDArray, nv: int = 5) -> list[IvD]:
    """The chart coordinates over boxes (n, 5) as IvD: value the box, gradient the unit vectors (rows 0-4
    of ``nv``; rows 5.. are the rig parameters' of :func:`_camera_models`)."""
    n = lo.shape[0]
    out = []
    for k in range(5):
        unit = np.zeros((nv, n))
        unit[k] = 1.0
        out.append(IvD(Iv(lo[:, k], hi[:, k]), Iv(unit)))
    return out


def _mean_value(centre: Iv, grad: Iv | None, offsets: list[Iv]) -> Iv:
    """``centre + sum_k grad_k offsets_k`` (grad (nv, n), offsets nv Iv (n,))."""
    out = centre
    if grad is None:
        return out
    for k, off in enumerate(offsets):
        if np.any(grad.lo[k] != 0) or np.any(grad.hi[k] != 0):
            out = out + Iv(grad.lo[k], grad.hi[k]) * off
    return out


def goal_offsets(prob: Problem, uncertainty: RigUncertainty | None) -> tuple[list[Iv], bool, bool]:
    """Enclosures (5 Iv (1,)) of ``s*(theta) - s*`` over the box of rigs (the goal's features re-taught on
    each rig, against the configured rig's), whether the angle offsets are proven away from the cut, and
    whether the goal is proven visible with the margin on every rig of the box."""
    cams = _camera_models(prob, uncertainty)
    e0, _, visible, smooth = _evaluate(prob, [Iv(np.zeros(1)) for _ in range(5)], 1, want_X=False, cams=cams)
    return [x.v if isinstance(x, IvD) else x for x in e0], bool(smooth[0]), bool(visible[0])


def box_enclosures(prob: Problem, lo: NDArray, hi: NDArray, *, form: str = "mean-value",
                   uncertainty: RigUncertainty | None = None, theta_lo: NDArray | None = None,
                   theta_hi: NDArray | None = None, quadratic: RigQuadratic | None = None) -> BoxEnclosures:
    """Interval enclosures over chart boxes ``[lo, hi]`` (n, 5): the errors, ``T Js K S`` and visibility.

    ``form="natural"``: the natural interval extension of the model. ``form="mean-value"`` (default): each
    quantity is also enclosed by mean-value forms and the intersection kept (all are rigorous):

    * X: ``X(m) + [dX/d(xi, theta)](Y x Theta) ((Y, Theta) - m)``, m the midpoint of the joint box of state
      and rig parameters (the rig parameters only with ``uncertainty``); over a box of rigs also second order in
      the rig parameters at the state's midpoint and first order in the state, ``X(m) + DX/dtheta(m) (Theta -
      m_theta) + quad + [dX/dxi](Y x Theta) (Y - m_xi)`` (:func:`rig_quadratic`; ``quadratic``: its ``quad``
      computed beforehand over boxes containing these, default over these);
    * e: the same centred form, and, through the goal (chart origin, where e = 0 on every rig),
      ``[de/dxi](hull(0, Y) x Theta) Y``; over a box of rigs also with the chart Jacobian ``de/dxi`` in its
      Taylor form of second order in the rig parameters over ``hull(0, Y)`` (``quadratic.De``); the angle
      errors only where proven away from the cut at +-180 deg on the box (and on the hull for the through-goal
      forms).

    ``uncertainty``: a box of rigs (docs/theory/robust.md; the marker offset is not covered): every enclosure
    holds for every rig of it, the goal's features re-taught on each (``e = s(Y; theta) - s(0; theta)``, both
    terms differentiated in theta, so the centred form subtracts their gradients). ``theta_lo``, ``theta_hi``
    (n, p): per box a sub-box of the rig parameters of :func:`rig_parameters` (units of
    :meth:`~bvs_theory.certificates.uncertainty.RigUncertainty.half_widths`; default: the whole box).
    """
    if form not in FORMS:
        raise ValueError(f"form must be one of {', '.join(FORMS)}, got {form!r}")
    if uncertainty is not None and uncertainty.marker_mm > 0:
        raise ValueError("interval enclosures do not cover an uncertain marker offset (marker_mm > 0)")
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    n = lo.shape[0]
    _, half = rig_parameters(uncertainty)
    p = len(half)
    robust = p > 0
    if theta_lo is None:
        theta_lo, theta_hi = np.broadcast_to(-half, (n, p)), np.broadcast_to(half, (n, p))
    theta_lo, theta_hi = np.asarray(theta_lo, dtype=float), np.asarray(theta_hi, dtype=float)
    if theta_lo.shape != (n, p) or theta_hi.shape != (n, p):
        raise ValueError(f"theta_lo, theta_hi must be ({n}, {p}) (boxes, rig parameters), got {theta_lo.shape}")
    if robust and (np.any(theta_lo < -half * (1 + 1e-12)) or np.any(theta_hi > half * (1 + 1e-12))):
        raise ValueError("theta_lo, theta_hi must lie in the box of rigs")
    zeros = [Iv(np.zeros(n)) for _ in range(5)]

    def grad(x: Iv | IvD) -> Iv | None:
        return x.g if isinstance(x, IvD) else None

    cams_i = _camera_models(prob, uncertainty, theta_lo, theta_hi) if robust else None
    if form == "natural":
        e, X, visible, smooth = _evaluate(prob, [Iv(lo[:, k], hi[:, k]) for k in range(5)], n, cams=cams_i)
        if robust:
            e0, _, _, smooth0 = _evaluate(prob, zeros, n, want_X=False, cams=cams_i)
            e = [_cut(e[i] - e0[i], smooth & smooth0) if i >= 3 else e[i] - e0[i] for i in range(5)]
        return BoxEnclosures(e, X, visible, form)
    nv = 5 + p
    jlo, jhi = np.concatenate([lo, theta_lo], axis=1), np.concatenate([hi, theta_hi], axis=1)
    mid = np.clip(0.5 * (jlo + jhi), jlo, jhi)
    offsets = [Iv(jlo[:, k], jhi[:, k]) - Iv(mid[:, k]) for k in range(nv)]
    cams_d = _camera_models(prob, uncertainty, theta_lo, theta_hi, nv=nv) if robust else None
    cams_m = _camera_models(prob, uncertainty, mid[:, 5:], mid[:, 5:]) if robust else None
    e_d, X_d, visible, smooth = _evaluate(prob, _variables(lo, hi, nv), n, cams=cams_d)
    e_m, X_m, _, _ = _evaluate(prob, [Iv(mid[:, k]) for k in range(5)], n, cams=cams_m)
    if robust:
        e0_d, _, _, smooth0 = _evaluate(prob, zeros, n, want_X=False, cams=cams_d)
        e0_m, _, _, _ = _evaluate(prob, zeros, n, want_X=False, cams=cams_m)
    else:
        e0_d, e0_m, smooth0 = [0.0] * 5, [0.0] * 5, np.ones(n, dtype=bool)
    hlo, hhi = np.minimum(lo, 0.0), np.maximum(hi, 0.0)
    e_h, _, _, smooth_h = _evaluate(prob, _variables(hlo, hhi), n, want_X=False, cams=cams_i)
    through_goal = [Iv(lo[:, k], hi[:, k]) for k in range(5)]
    e_out = []
    for i in range(5):
        diff = e_d[i] - e0_d[i]
        natural = _value(diff)
        centred = _mean_value(_value(e_m[i] - e0_m[i]), grad(diff), offsets)
        goal = _mean_value(Iv(np.zeros(n)), grad(e_h[i]), through_goal)
        if i >= 3:  # angle errors: the forms hold where the error is differentiable on the box / the hull
            natural, centred = _cut(natural, smooth & smooth0), _cut(centred, smooth & smooth0)
            goal = _cut(goal, smooth_h & smooth0)
        e_out.append(natural.meet(centred).meet(goal))
    X_out = [[_value(X_d[i][j]).meet(_mean_value(_value(X_m[i][j]), grad(X_d[i][j]), offsets)) for j in range(5)]
             for i in range(5)]
    if robust:  # second order in the rig parameters
        if quadratic is None:
            quadratic = rig_quadratic(prob, uncertainty, lo, hi, theta_lo, theta_hi)
        # X at the state's midpoint, then first order in the state
        X_t = _rig_taylor(prob, uncertainty, mid[:, :5], mid[:, :5], theta_lo, theta_hi, quadratic.X)
        for i in range(5):
            for j in range(5):
                g = grad(X_d[i][j])
                if X_t[i][j] is not None and g is not None:
                    state = _mean_value(X_t[i][j], Iv(g.lo[:5], g.hi[:5]), offsets[:5])
                    X_out[i][j] = X_out[i][j].meet(state)
        # e through the goal, its chart Jacobian over the hull of the goal and the box
        goal_t = _rig_taylor(prob, uncertainty, hlo, hhi, theta_lo, theta_hi, quadratic.De, chart=True,
                             along=through_goal)
        for i, goal in enumerate(goal_t):
            if goal is not None:
                e_out[i] = e_out[i].meet(_cut(goal, smooth_h & smooth0) if i >= 3 else goal)
    return BoxEnclosures(e_out, X_out, visible, form)


#: The camera (0 or 1) of each row of X and e: u1, u2, v1, th1, th2.
_ROW_CAMERA = (0, 1, 0, 0, 1)

@dataclass(frozen=True, eq=False)
class RigQuadratic:
    """The second-order terms of the Taylor forms in the rig parameters (:func:`rig_quadratic`), per box (n,)
    and entry (Iv, or None where not formed): ``X`` (5 x 5) of ``T Js K S`` at the box's midpoint, ``De``
    (5 x 5) of the chart Jacobian ``de/dxi`` over the hull of the goal and the box."""

    X: list[list[Iv | None]]
    De: list[list[Iv | None]]

    def take(self, keep: NDArray | slice) -> RigQuadratic:
        """The boxes at ``keep`` (an index or a slice)."""
        def pick(m: list[list[Iv | None]]) -> list[list[Iv | None]]:
            return [[None if x is None else x.take(keep) for x in row] for row in m]

        return RigQuadratic(pick(self.X), pick(self.De))


def _rig_cameras(prob: Problem, unc: RigUncertainty, lo: NDArray, hi: NDArray, order: int) -> list[_CameraModel]:
    """The cameras over the rigs ``[lo, hi]`` (n, p) as :class:`~bvs_theory.certificates.sets.Dual` of each
    camera's own parameters (:meth:`~bvs_theory.certificates.rigbox.RigBox.cameras`), of ``order``."""
    rb = RigBox(*rig_parameters(unc), camera_constants(prob.rig))
    out = []
    for (R, t, ax, ay, u0, v0, width, height), c0 in zip(rb.cameras(Interval(lo, hi), order=order, own=True),
                                                         rb.cams0, strict=True):
        R0, P = R if isinstance(R, tuple) else (R, None)
        out.append(_CameraModel([[float(R0[r][c]) for c in range(3)] for r in range(3)], t, ax, ay, u0, v0,
                                width, height, float(c0[2]), float(c0[3]), P))
    return out


def _rig_offsets(unc: RigUncertainty, theta_lo: NDArray, theta_hi: NDArray,
                 theta_mid: NDArray) -> list[Interval]:
    """Per row of X, the offsets ``theta - theta_mid`` (Interval (n, p_c)) of its camera's parameters."""
    which = rig_parameters(unc)[0] // 9
    out = []
    for i in range(5):
        own = which == _ROW_CAMERA[i]
        lo = Interval(theta_lo[:, own]) - Interval(theta_mid[:, own])
        hi = Interval(theta_hi[:, own]) - Interval(theta_mid[:, own])
        out.append(Interval(lo.lo, hi.hi))
    return out


def _rig_mid(theta_lo: NDArray, theta_hi: NDArray) -> NDArray:
    return np.clip(0.5 * (theta_lo + theta_hi), theta_lo, theta_hi)


def _quadratic(prob: Problem, unc: RigUncertainty, lo: NDArray, hi: NDArray, theta_lo: NDArray,
               theta_hi: NDArray, chart: bool) -> list[list[Iv | None]]:
    """``(1/2) d^T [D²_theta M] d`` (5 x 5 Iv (n,)) for M = X (or with ``chart`` the chart Jacobian), the Hessians
    over the chart boxes ``[lo, hi]`` times the rigs ``[theta_lo, theta_hi]`` (n, p), ``d`` in ``theta - m``."""
    n = lo.shape[0]
    xi = [Interval(lo[:, k], hi[:, k]) for k in range(5)]
    _, M2, _, _ = _evaluate(prob, xi, n, cams=_rig_cameras(prob, unc, theta_lo, theta_hi, 2), chart=chart)
    d = _rig_offsets(unc, theta_lo, theta_hi, _rig_mid(theta_lo, theta_hi))
    out: list[list[Iv | None]] = [[None] * 5 for _ in range(5)]
    for i in range(5):
        for j in range(5):
            x = M2[i][j]
            if isinstance(x, Dual) and x.h is not None:
                q = quadratic_enclosure(x.h[:, None], d[i])[:, 0]
                out[i][j] = Iv(q.lo, q.hi)
    return out


def rig_quadratic(prob: Problem, unc: RigUncertainty, lo: NDArray, hi: NDArray, theta_lo: NDArray | None = None,
                  theta_hi: NDArray | None = None) -> RigQuadratic:
    """The second-order terms of :func:`box_enclosures`' Taylor forms in the rig parameters, ``(1/2) d^T [D²_theta
    M] d`` for M = ``T Js K S`` (Hessians over the chart boxes ``[lo, hi]`` (n, 5)) and the chart Jacobian
    ``de/dxi`` (over the hulls of the goal and the boxes), times the rigs ``[theta_lo, theta_hi]`` (n, p; default
    the whole box), ``d`` in ``theta - m`` (m their midpoints). They hold for every box inside these (so they may
    be computed once for a box and used for the boxes it is split into)."""
    n = lo.shape[0]
    half = rig_parameters(unc)[1]
    theta_lo = np.broadcast_to(-half, (n, len(half))) if theta_lo is None else theta_lo
    theta_hi = np.broadcast_to(half, (n, len(half))) if theta_hi is None else theta_hi
    return RigQuadratic(_quadratic(prob, unc, lo, hi, theta_lo, theta_hi, False),
                        _quadratic(prob, unc, np.minimum(lo, 0.0), np.maximum(hi, 0.0), theta_lo, theta_hi, True))


def _rig_taylor(prob: Problem, unc: RigUncertainty, lo: NDArray, hi: NDArray, theta_lo: NDArray, theta_hi: NDArray,
                quad: list[list[Iv | None]], chart: bool = False,
                along: list[Iv] | None = None) -> list[list[Iv | None]] | list[Iv | None]:
    """``M(xi, theta)`` (5 x 5 Iv (n,); None where not formed) for M = ``T Js K S`` (or with ``chart`` the chart
    Jacobian) over the chart boxes ``[lo, hi]`` (n, 5; points for X) and the rigs ``theta`` in ``[theta_lo,
    theta_hi]`` (n, p) by the second-order Taylor form about their midpoints m: ``M(xi, m) + DM/dtheta(xi, m)
    (theta - m) + quad`` (``quad`` of :func:`rig_quadratic`). ``along`` (5 Iv (n,)): instead, per row i the
    form of ``sum_k along_k M_ik`` (5 Iv or None), its gradient summed before it meets ``theta - m`` (the same
    offsets enter every column).

    Each row depends on one camera's parameters only, so the derivatives are taken per camera. The error is of
    third order in the width of the box of rigs: the first-order form's ``([DM(Theta)] - DM(m)) (theta - m)``
    loses the cancellations in the rows of the angles (they do not depend, to first order, on the roll about the
    optical axis, yet their interval gradient over the box is far from 0)."""
    n = lo.shape[0]
    mid = _rig_mid(theta_lo, theta_hi)
    xi = [Interval(lo[:, k], hi[:, k]) for k in range(5)]
    _, M1, _, _ = _evaluate(prob, xi, n, cams=_rig_cameras(prob, unc, mid, mid, 1), chart=chart)
    d = _rig_offsets(unc, theta_lo, theta_hi, mid)

    def jet(i: int, j: int) -> tuple[Iv, Iv | None, Iv | None] | None:  # value, gradient (p_c, n), quad
        x = M1[i][j]
        if not isinstance(x, Dual):
            return _iv(x), None, None  # constant in theta
        if x.g is None or quad[i][j] is None:
            return None
        return _iv(x.v), Iv(x.g.lo.T, x.g.hi.T), quad[i][j]

    def form(i: int, parts: list[tuple[Iv | float, tuple | None]]) -> Iv | None:  # sum_k y_k M_ik
        if any(p[1] is None for p in parts):
            return None
        out = _dot([y for y, _ in parts], [jt[0] for _, jt in parts])
        grads = [(y, jt[1]) for y, jt in parts if jt[1] is not None]
        if grads:
            g = _dot([y for y, _ in grads], [gr for _, gr in grads])  # (p_c, n)
            offsets = [Iv(d[i].lo[:, q], d[i].hi[:, q]) for q in range(d[i].shape[1])]
            out = _mean_value(out, g, offsets)
            quads = [(y, jt[2]) for y, jt in parts if jt[2] is not None]
            out = out + _dot([y for y, _ in quads], [q for _, q in quads])
        return out

    jets = [[jet(i, j) for j in range(5)] for i in range(5)]
    if along is None:
        return [[form(i, [(1.0, jt)]) if jt is not None and jt[1] is not None else None for jt in row]
                for i, row in enumerate(jets)]
    return [form(i, list(zip(along, row, strict=True))) for i, row in enumerate(jets)]


def _iv(x: Iv | Interval) -> Iv:
    return x if isinstance(x, Iv) else Iv(x.lo, x.hi)


def _cut(x: Iv, ok: NDArray) -> Iv:
    """``x`` where ``ok``, the whole circle [-180, 180] deg elsewhere (an angle error not proven continuous)."""
    return Iv(np.where(ok, x.lo, -180.0), np.where(ok, x.hi, 180.0))


def _normal_basis(d: NDArray) -> tuple[NDArray, NDArray]:
    a = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    return a, np.cross(d, a)


def chart(prob: Problem, pose_mm_deg: NDArray) -> NDArray:
    """Chart coordinates (n, 5) of poses (n, 6)."""

    p, R = pose_mm_deg_to_position_rotation(pose_mm_deg)
    n = R @ (prob.off / np.linalg.norm(prob.off))
    a, b = _normal_basis(prob.goal.d)
    dn = n @ prob.goal.d
    return np.column_stack([(p - prob.goal.p_m) * 1e3, (n @ a) / dn, (n @ b) / dn])


def _bounds(bx: BoxEnclosures, d: NDArray, alpha: NDArray,
            L: int) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray]:
    """Per box: A_box, B_box (n, 5, 5) weighted; q_box, rho_box, mu_box (n,)."""
    n = bx.visible.shape[0]
    B = np.empty((n, 5, 5))
    A = np.empty((n, 5, 5))
    scale = d[:, None] / d[None, :]
    for i in range(5):
        for j in range(5):
            x = bx.X[i][j]
            B[:, i, j] = x.mag() * scale[i, j]
            if i == j:
                A[:, i, i] = np.maximum.reduce([np.abs(1 - x.lo), np.abs(1 - x.hi), np.abs(1 - alpha[i] * x.lo),
                                                np.abs(1 - alpha[i] * x.hi)])
            else:
                A[:, i, j] = B[:, i, j]
    q = np.max(np.sum(A + L * (B @ B), axis=-1), axis=-1)
    mu = np.max(np.sum(B, axis=-1), axis=-1)
    rho = np.max(np.sum(A, axis=-1), axis=-1)  # the corner maxima of each row: an upper bound of its norm
    return A, B, q, rho, mu


def verified_level(prob: Problem, d: NDArray, sampled: Level, sam: Samples, *,
                   uncertainty: RigUncertainty | None = None, bisections: int = 0) -> Level:
    """A level ``c <= c*_sampled`` verified by boxes, for the weights ``d`` of the sampled certificate.

    The first level tried is the largest profiled sampled level whose sampled q leaves at least half
    the goal's margin ``1 - q(goal)`` (room for the enclosures' overestimation); then x 0.6 per try
    until one is verified, then x 1.25 while it still verifies (never above the sampled level), then
    ``bisections`` bisections between the last verified level and the first that was not (each one more
    covering: on paper_exp three of them raise the level from 13.7 to 14.1 tolerances at 2.5 x the time).
    ``sam`` are the sampled certificate's rays (they size the chart box Y at each tried level).
    ``uncertainty``: a box of rigs; the bound then holds on every rig of it (:func:`box_enclosures`).
    """
    limit = "no sampled level to verify"
    c = 0.0
    if sampled.c > 0:
        levels = [p for p in sampled.profile if p[0] <= sampled.c] or [(sampled.c, sampled.q, 1.0)]
        target = 1 - 0.5 * (1 - levels[0][1])
        c = max([p[0] for p in levels if p[1] <= target] or [levels[0][0]])
    best = None
    verified: list[tuple[float, float, float]] = []  # every level verified on the way: the profile
    for _ in range(_TRIES if c > 0 else 0):  # down by 0.6 until one level is verified
        best, limit = _try(prob, d, c, sam, uncertainty)
        if best is not None:
            verified += best.profile
            break
        c *= _SHRINK
    failed = None
    while best is not None and best.c < sampled.c:  # then up by 1.25 while it still verifies
        c = min(best.c * _GROW, sampled.c)
        better, _ = _try(prob, d, c, sam, uncertainty)
        if better is None:
            failed = c
            break
        best = better
        verified += best.profile
    for _ in range(bisections if best is not None and failed is not None else 0):  # then between the two
        c = 0.5 * (best.c + failed)
        better, _ = _try(prob, d, c, sam, uncertainty)
        if better is None:
            failed = c
        else:
            best = better
            verified += best.profile
    if best is not None:
        return dataclasses.replace(best, profile=tuple(sorted(verified)),
                                   limit=f"verified at {best.c:.4g} ({best.boxes} boxes); sampled level "
                                         f"{sampled.c:.4g}")
    return Level(c=0.0, A=np.full((5, 5), np.nan), B=np.full((5, 5), np.nan), q=math.nan, alpha_t=1.0, alpha_r=1.0,
                 limit=limit)


def _try(prob: Problem, d: NDArray, c: float, sam: Samples,
         uncertainty: RigUncertainty | None = None) -> tuple[Level | None, str]:

    a_t, a_r = (float(x[0]) for x in alphas(np.array([c]), d, prob.gain, prob.speed, prob.rate))
    result, why = _verify_at(prob, d, c, np.array([a_t, a_t, a_t, a_r, a_r]), sam, uncertainty)
    if result is None:
        return None, why
    A, B, q, rho, mu, boxes = result
    return Level(c=c, A=A, B=B, q=q, alpha_t=a_t, alpha_r=a_r, rho=rho, mu=mu, limit="", boxes=boxes,
                 profile=((c, q, min(a_t, a_r)),)), ""


def _verify_at(prob: Problem, d: NDArray, c: float, alpha: NDArray, sam: Samples,
               uncertainty: RigUncertainty | None = None):
    z = np.where(sam.ok, np.max(np.abs(sam.e) * d, axis=-1), np.inf)
    lev = np.maximum.accumulate(z, axis=1)
    inside = sam.ok & (lev <= c)
    pts = chart(prob, sam.pose[inside]) if inside.any() else np.zeros((1, 5))
    # Omega_c is close to the parallelotope (D J)^-1 [-c, c]^5 near the goal (J = de/dxi there, central
    # differences in floats: this only sizes Y; the covering checks it).
    h = np.array([1e-3, 1e-3, 1e-3, 1e-6, 1e-6])
    steps = np.concatenate([np.diag(h), -np.diag(h)])
    with np.errstate(all="ignore"):
        ez = box_enclosures(prob, steps, steps).e
    e_mid = np.array([[0.5 * (x.lo[k] + x.hi[k]) for x in ez] for k in range(10)])  # (10, 5)
    J = ((e_mid[:5] - e_mid[5:]) / (2 * h[:, None])).T  # (5 errors, 5 chart coordinates)
    linear = c * np.sum(np.abs(np.linalg.inv(d[:, None] * J)), axis=1)
    half = np.maximum(np.maximum(np.max(np.abs(pts), axis=0), linear) * 1.5, 1e-9)
    for _grow in range(_GROWTHS):
        result, why = _cover(prob, d, c, alpha, -half, half, uncertainty)
        if why != "boundary":
            return result, why
        half = np.where(result, half * 1.5, half)  # wider where the level set reaches the chart box's faces
    return None, f"level {c:.4g}: the kept boxes reach the boundary of the chart box"


def _cover(prob: Problem, d: NDArray, c: float, alpha: NDArray, Ylo: NDArray, Yhi: NDArray,
           uncertainty: RigUncertainty | None = None):
    """Split [Ylo, Yhi] until the bound holds (returns (A, B, q, rho, mu, boxes), ""), or until a box touching
    a face of it is proven inside the level set or all touching boxes are small (returns the coordinates (5,)
    bool whose faces are touched, "boundary"), or fails (None, why)."""
    per = 4
    grid = np.stack(np.meshgrid(*[np.arange(per)] * 5, indexing="ij"), axis=-1).reshape(-1, 5)
    width = (Yhi - Ylo) / per
    lo, hi = Ylo + grid * width, Ylo + (grid + 1) * width
    with np.errstate(all="ignore"):
        # the second-order terms in the rig parameters hold on every box a grid cell is split into
        quad = rig_quadratic(prob, uncertainty, lo, hi) if len(rig_parameters(uncertainty)[1]) else None
        cell = np.arange(lo.shape[0])  # each box's grid cell
        bx, done = None, 0  # the first ``done`` boxes keep the enclosures they have (they were not split)
        for _ in range(_ROUNDS):
            fresh = _enclose(prob, lo[done:], hi[done:], uncertainty, None if quad is None else quad.take(cell[done:]))
            bx = fresh if bx is None else BoxEnclosures.concat([bx, fresh])
            out = np.max(np.stack([bx.e[i].mig() * d[i] for i in range(5)]), axis=0) > c
            lo, hi, cell = lo[~out], hi[~out], cell[~out]
            bx = bx.take(~out)
            if lo.shape[0] == 0:
                return None, f"level {c:.4g}: no box kept (the goal's box was dropped)"
            touching = np.any((lo <= Ylo) | (hi >= Yhi), axis=1)
            A, B, _, rho, mu = _bounds(bx, d, alpha, prob.L)
            Ag, Bg = A.max(axis=0), B.max(axis=0)
            q_elem = float(np.max(np.sum(Ag + prob.L * Bg @ Bg, axis=-1)))
            q_norm = float(rho.max() + prob.L * mu.max() ** 2)
            if not touching.any() and bx.visible.all() and min(q_elem, q_norm) < 1 - _Q_MARGIN:
                return (Ag, Bg, min(q_elem, q_norm), float(rho.max()), float(mu.max()), lo.shape[0]), ""
            rel = (hi - lo) / (Yhi - Ylo)
            row = int(np.argmax(np.sum(Ag + prob.L * Bg @ Bg, axis=-1)))  # the binding row
            row_sum = np.sum(A[:, row] + prob.L * (B[:, row] @ Bg), axis=-1)
            split = touching | ~bx.visible | (row_sum >= np.quantile(row_sum, 0.7))
            if touching.any():
                faces = _faces_reached(prob, d, c, lo[touching], hi[touching], Ylo, Yhi, uncertainty,
                                       None if quad is None else quad.take(cell[touching]))
                if np.all(rel[touching].max(axis=1) < 1 / 64):
                    faces = np.any((lo <= Ylo) | (hi >= Yhi), axis=0)
                if faces.any():
                    return faces, "boundary"
            if 2 * lo.shape[0] + split.sum() > _MAX_BOXES:
                why = ("a marker may leave an image" if not bx.visible.all() else
                       "the kept boxes reach the boundary of the chart box" if touching.any() else
                       f"q = {min(q_elem, q_norm):.4f} >= 1 on the boxes")
                return None, f"level {c:.4g}: {why} at the box budget ({lo.shape[0]} boxes)"
            bx, done = bx.take(~split), int(np.sum(~split))
            lo, hi, cell = _bisect(lo, hi, split, Yhi - Ylo, cell)
    return None, f"level {c:.4g}: not verified after {_ROUNDS} rounds of splitting"


def _faces_reached(prob: Problem, d: NDArray, c: float, lo: NDArray, hi: NDArray, Ylo: NDArray, Yhi: NDArray,
                   uncertainty: RigUncertainty | None, quad: RigQuadratic | None) -> NDArray:
    """The coordinates (5,) bool of the faces of the chart box ``[Ylo, Yhi]`` where the level set ``{||D e||∞ <=
    c}`` cannot be excluded even at a point, on the box of rigs: at the centre of a touching box ``[lo, hi]``
    (m, 5) moved onto the face it touches (``quad``: the boxes' second-order terms, which hold there too).
    Splitting cannot drop such a box, so the chart box must grow. (This steers the search only; nothing is
    proven by it.)"""
    at = 0.5 * (lo + hi)
    out = np.zeros(5, dtype=bool)
    for k in range(5):
        for face, on in ((Ylo[k], lo[:, k] <= Ylo[k]), (Yhi[k], hi[:, k] >= Yhi[k])):
            if on.any():
                pts = at[on].copy()
                pts[:, k] = face
                e = _enclose(prob, pts, pts, uncertainty, None if quad is None else quad.take(np.flatnonzero(on))).e
                out[k] |= bool(np.any(np.max(np.stack([e[i].mig() * d[i] for i in range(5)]), axis=0) <= c))
    return out


def _enclose(prob: Problem, lo: NDArray, hi: NDArray, uncertainty: RigUncertainty | None,
             quadratic: RigQuadratic | None = None) -> BoxEnclosures:
    """:func:`box_enclosures` (mean-value) in chunks of :data:`_CHUNK` boxes (the gradients over a box of rigs
    are (5 + p, n) per quantity); ``quadratic`` per box, or None (computed over the boxes)."""
    def part(k: slice) -> BoxEnclosures:
        q = None if quadratic is None else quadratic.take(k)
        return box_enclosures(prob, lo[k], hi[k], uncertainty=uncertainty, quadratic=q)

    return BoxEnclosures.concat([part(slice(k, k + _CHUNK)) for k in range(0, max(lo.shape[0], 1), _CHUNK)])


def _bisect(lo: NDArray, hi: NDArray, which: NDArray, extent: NDArray,
            tag: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Bisect the boxes ``which`` along their widest side relative to ``extent``: the boxes not split first, then
    the lower and the upper halves; ``tag`` (n,) follows the boxes."""
    k = np.argmax((hi[which] - lo[which]) / extent, axis=1)
    mid = 0.5 * (lo[which, k] + hi[which, k]) if which.any() else np.zeros(0)
    lo1, hi1 = lo[which].copy(), hi[which].copy()
    lo2, hi2 = lo[which].copy(), hi[which].copy()
    rows = np.arange(lo1.shape[0])
    hi1[rows, k] = mid
    lo2[rows, k] = mid
    return (np.concatenate([lo[~which], lo1, lo2]), np.concatenate([hi[~which], hi1, hi2]),
            np.concatenate([tag[~which], tag[which], tag[which]]))


# --- what a verified certificate derives from boxes: radii and starts -------------------------------------

def proven_inside(prob: Problem, d: NDArray, c: float, lo: NDArray, hi: NDArray,
                  uncertainty: RigUncertainty | None = None) -> tuple[NDArray, NDArray]:
    """Chart boxes ``[lo, hi]`` (n, 5) proven inside ``{||D e||∞ <= c}`` with both markers in front of and
    inside both images with the margin (on every rig of ``uncertainty``): the mask (n,) and the upper bounds
    (n,) of ``||D e||∞`` on each box (mean-value enclosures)."""
    with np.errstate(all="ignore"):
        bx = _enclose(prob, np.asarray(lo, dtype=float), np.asarray(hi, dtype=float), uncertainty)
    z = np.max(np.stack([bx.e[i].mag() * d[i] for i in range(5)]), axis=0)
    return bx.visible & (z <= c), z


def _leading(ok: NDArray) -> NDArray:
    """The number of leading True entries of each row of ``ok`` (P, K)."""
    return np.sum(np.logical_and.accumulate(ok, axis=1), axis=1)


def _rotation_pieces(prob: Problem, axes: NDArray, r_max_deg: NDArray, k: int) -> tuple[NDArray, NDArray]:
    """Chart boxes (Q, k, 5) enclosing the line direction rotated about ``axes`` (Q, 3) by angles in
    ``[r_j, r_{j+1}]`` (the grid of ``k`` steps to ``r_max_deg`` (Q,) <= 90 deg): ``n = cos(phi) d* +
    sin(phi) (w x d*) + (1 - cos(phi)) (w . d*) w`` with sin, cos monotone on [0, 90] deg (their float values
    padded by 1e-15), then the chart ``(n . a, n . b) / (n . d*)`` in interval arithmetic."""
    grid = np.radians(np.linspace(0.0, 1.0, k + 1)[None, :] * r_max_deg[:, None])  # (Q, k + 1)
    plo, phi_ = grid[:, :-1].ravel(), grid[:, 1:].ravel()
    sin = Iv(np.sin(plo) - 1e-15, np.sin(phi_) + 1e-15)
    cos = Iv(np.cos(phi_) - 1e-15, np.cos(plo) + 1e-15)
    ds = prob.goal.d
    a, b = _normal_basis(ds)
    w = np.repeat(axes, k, axis=0)  # (Q k, 3)
    wxd = np.cross(w, ds)  # float products: padded by 1e-15 (their rounding is ~1e-16)
    wdw = (w @ ds)[:, None] * w
    one_minus = 1.0 - cos
    n_ = [cos * float(ds[j]) + sin * Iv(wxd[:, j] - 1e-15, wxd[:, j] + 1e-15)
          + one_minus * Iv(wdw[:, j] - 1e-15, wdw[:, j] + 1e-15) for j in range(3)]
    dn = _dot([float(ds[j]) for j in range(3)], n_)
    wa = _dot([float(a[j]) for j in range(3)], n_) / dn
    wb = _dot([float(b[j]) for j in range(3)], n_) / dn
    lo = np.zeros((len(plo), 5))
    hi = np.zeros((len(plo), 5))
    lo[:, 3], hi[:, 3], lo[:, 4], hi[:, 4] = wa.lo, wa.hi, wb.lo, wb.hi
    return lo.reshape(len(axes), k, 5), hi.reshape(len(axes), k, 5)


def verified_radii(prob: Problem, d: NDArray, c: float, rng: np.random.Generator, *,
                   uncertainty: RigUncertainty | None = None,
                   pieces: int = 2 * RADIUS_POINTS) -> tuple[dict[str, float], dict[str, float]]:
    """Radii (mm, deg) of Omega_c proven by boxes, on the seeded paths of
    :func:`~bvs_theory.certificates.sampling.radius_paths` (those of the sampled radii): each path cut into
    ``pieces`` pieces, each piece enclosed in a chart box (exactly for a translation; :func:`_rotation_pieces`
    for a rotation); the radius of a path is the end of the last of its leading pieces proven inside
    ``{||D e||∞ <= c}`` and visible (:func:`proven_inside`, on every rig of ``uncertainty``). The path up to
    it is connected to the goal inside the level set, so it lies in Omega_c: a lower bound of the radius
    along that path (the record is the smallest over the seeded paths, as in the sampled mode)."""
    if c <= 0:
        return {"overall": 0.0, "X": 0.0, "Y": 0.0, "Z": 0.0}, {"overall": 0.0, "rot X": 0.0, "rot Z": 0.0}
    paths = radius_paths(prob.rig, prob.goal, prob.off, d, c, prob.Js0, rng)
    t = np.linspace(0.0, 1.0, pieces + 1)
    ends = t[None, :] * paths.r_max_mm[:, None]  # (P, k + 1) mm
    a_ = ends[:, :-1, None] * paths.dirs[:, None, :]
    b_ = ends[:, 1:, None] * paths.dirs[:, None, :]
    P = len(paths.dirs)
    tlo, thi = np.zeros((P, pieces, 5)), np.zeros((P, pieces, 5))
    tlo[..., :3], thi[..., :3] = np.minimum(a_, b_), np.maximum(a_, b_)
    rlo, rhi = _rotation_pieces(prob, paths.axes, paths.r_max_deg, pieces)
    lo = np.concatenate([tlo.reshape(-1, 5), rlo.reshape(-1, 5)])
    hi = np.concatenate([thi.reshape(-1, 5), rhi.reshape(-1, 5)])
    ok, _ = proven_inside(prob, d, c, lo, hi, uncertainty)
    n_mm = _leading(ok[:P * pieces].reshape(P, pieces))
    n_deg = _leading(ok[P * pieces:].reshape(len(paths.axes), pieces))
    r_mm = ends[np.arange(P), n_mm]
    r_deg = t[n_deg] * paths.r_max_deg
    return radius_dicts(r_mm, r_deg)


def verified_start(prob: Problem, d: NDArray, c: float, xi0: NDArray, *, uncertainty: RigUncertainty | None = None,
                   pieces: int = 64) -> tuple[float, bool]:
    """A start at chart point ``xi0`` (5,) against a verified level ``c``: an upper bound of ``||D e(y0)||∞``
    (on every rig of ``uncertainty``; from a box of ``1e-9`` relative around ``xi0``, for the rounding of the
    chart) and whether the straight chart path from the goal to it is proven inside ``{||D e||∞ <= c}`` and
    visible, piece by piece (``pieces`` boxes; then the start is in Omega_c, its connected component)."""
    xi0 = np.asarray(xi0, dtype=float)
    pad = 1e-9 * (np.abs(xi0) + 1e-9)
    t = np.linspace(0.0, 1.0, pieces + 1)
    a_, b_ = t[:-1, None] * xi0, t[1:, None] * xi0
    lo = np.concatenate([np.minimum(a_, b_), (xi0 - pad)[None]])
    hi = np.concatenate([np.maximum(a_, b_), (xi0 + pad)[None]])
    hi[-2] = np.maximum(hi[-2], xi0 + pad)
    lo[-2] = np.minimum(lo[-2], xi0 - pad)
    ok, z = proven_inside(prob, d, c, lo, hi, uncertainty)
    return float(z[-1]), bool(ok[:-1].all())

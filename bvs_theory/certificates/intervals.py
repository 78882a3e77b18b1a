"""Verified level of the DP certificate: interval bounds over boxes covering Omega_c (docs/theory/certificate.md).

What is verified, and how (:func:`verified_level`):

* Chart. A state is ``xi = (dp [mm] (3), w (2))``: ``p1 = p* + dp``, the line direction
  ``n(w) = (d* + w1 a + w2 b) / sqrt(1 + |w|²)`` (gnomonic chart about the goal's direction d*,
  a, b orthonormal and normal to d*: a bijection of R² onto the open hemisphere around d*), and
  ``p2 = p1 + l n(w)``. The features depend on (p1, p2) only.
* Boxes. A box ``Y`` of the chart (from the sampled region at the candidate level, inflated) is split
  into sub-boxes; on each, outward-rounded interval arithmetic (every operation rounded one ulp
  outwards with ``numpy.nextafter``; IEEE-754 operations are correctly rounded, so the enclosures
  are rigorous) encloses the pixels, the depths, the errors e (the angle errors from the exact
  corner extremes of atan2 on a rectangle in the right half plane after rotating by -th*), and
  the entries of ``X = T Js K S`` (natural interval extension of the analytic image Jacobian of
  :func:`bvs_theory.vision.features.image_jacobian`, the same formulas).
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

Not done: the mean-value form (the enclosures are natural extensions refined by splitting only), so
the verified level is conservative; the chart map's rigour rests on the gnomonic bijection.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bvs_theory.certificates.problem import MARGIN_PX, Level, Problem
from bvs_theory.certificates.sampling import Samples, alphas
from bvs_theory.certificates.uncertainty import RigUncertainty
from bvs_theory.core.geometry import pose_mm_deg_to_position_rotation

__all__ = ["FORMS", "BoxEnclosures", "Iv", "IvD", "verified_level", "box_enclosures", "chart", "goal_offsets"]

_MAX_BOXES = 120_000
_ROUNDS = 20
_TRIES = 5
_SHRINK = 0.6
_GROW = 1.25
_Q_MARGIN = 1e-9


class Iv:
    """Intervals ``[lo, hi]`` on arrays, every operation rounded outwards by one ulp."""

    __slots__ = ("hi", "lo")

    def __init__(self, lo: NDArray | float, hi: NDArray | float | None = None) -> None:
        lo = np.asarray(lo, dtype=float)
        hi = lo if hi is None else np.asarray(hi, dtype=float)
        self.lo = np.where(np.isnan(lo), -np.inf, lo)
        self.hi = np.where(np.isnan(hi), np.inf, hi)

    @staticmethod
    def _out(lo: NDArray, hi: NDArray) -> Iv:
        return Iv(np.nextafter(lo, -np.inf), np.nextafter(hi, np.inf))

    def __add__(self, o: Iv | float) -> Iv:
        if isinstance(o, IvD):
            return NotImplemented
        if isinstance(o, Iv):
            return Iv._out(self.lo + o.lo, self.hi + o.hi)
        return Iv._out(self.lo + o, self.hi + o)

    __radd__ = __add__

    def __neg__(self) -> Iv:
        return Iv(-self.hi, -self.lo)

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
            p = np.stack([self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi])
            p = np.where(np.isnan(p), 0.0, p)  # 0 * inf: the factors' bounds are finite where it matters
            return Iv._out(p.min(axis=0), p.max(axis=0))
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
    """A camera's parameters as floats (one rig) or :class:`Iv` (a box of rigs): ``R`` 3 x 3 nested lists
    (R_wc), ``t`` (3, m), ``ax``, ``ay``, ``u0``, ``v0`` (px), the image size (px)."""

    R: list
    t: list
    ax: Iv | float
    ay: Iv | float
    u0: Iv | float
    v0: Iv | float
    width: float
    height: float


def _camera_models(prob: Problem, unc: RigUncertainty | None) -> list[_CameraModel]:
    """The cameras of ``prob.rig``, or the box ``unc`` around them: ``R = R0 (I + [delta]x + E)`` with
    ``|delta_i| <= delta`` and ``|E_ij| <= |delta|^2 / 2 + |delta|^3 / 6`` (the remainder of exp([delta]x),
    ``|delta|^2 <= 3 delta^2``), ``t = t0 + [-eps, eps]``, ``ax = ax0 [1 - f, 1 + f]``, ``u0 = u00 + [-c, c]``."""
    out = []
    for i, cam in enumerate(prob.rig.cameras):
        k, R0, t0 = cam.intrinsics, np.asarray(cam.R_wc), np.asarray(cam.t_wc_m)
        if unc is None or unc.cameras[i].is_zero:
            out.append(_CameraModel([[float(R0[r, c]) for c in range(3)] for r in range(3)], [float(x) for x in t0],
                                    k.ax_px, k.ay_px, k.u0_px, k.v0_px, k.width_px, k.height_px))
            continue
        tol = unc.cameras[i]
        dlt = math.radians(tol.misalignment_deg)
        dn2 = 3 * dlt * dlt
        rem = 0.5 * dn2 + math.sqrt(dn2) ** 3 / 6.0
        dv = [Iv(-dlt, dlt) for _ in range(3)]
        skew = [[0.0, -dv[2], dv[1]], [dv[2], 0.0, -dv[0]], [-dv[1], dv[0], 0.0]]
        P = [[Iv(-rem, rem) + (1.0 if r == c else 0.0) + skew[r][c] for c in range(3)] for r in range(3)]
        R = [[_dot([P[m][c] for m in range(3)], [Iv(float(R0[r, m])) for m in range(3)]) for c in range(3)]
             for r in range(3)]
        eps, f, cpx = tol.centre_mm * 1e-3, tol.focal_pct / 100.0, tol.principal_px
        out.append(_CameraModel(R, [Iv(float(x)) + Iv(-eps, eps) for x in t0], Iv(1 - f, 1 + f) * k.ax_px,
                                Iv(1 - f, 1 + f) * k.ay_px, Iv(-cpx, cpx) + k.u0_px, Iv(-cpx, cpx) + k.v0_px,
                                k.width_px, k.height_px))
    return out


def _cross(r: list[Iv], g: list[Iv]) -> list[Iv]:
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


#: The record of :func:`box_enclosures` (the name it had first).
_Boxes = BoxEnclosures

#: The forms :func:`box_enclosures` computes.
FORMS = ("natural", "mean-value")


def _evaluate(prob: Problem, xi: list, n: int, want_X: bool = True,
              cams: list[_CameraModel] | None = None) -> tuple[list, list[list], NDArray, NDArray]:
    """The model on chart coordinates ``xi`` (5 :class:`Iv` or :class:`IvD`, each over n boxes): the errors
    ``e`` (5), ``X`` (5 x 5, or None when not ``want_X``), ``visible`` (n,) and ``smooth`` (n,): where both
    angle errors are proven away from the cut at +-180 deg (there e is differentiable and an IvD's gradient
    is the error's; elsewhere the angle errors are [-180, 180]). ``cams``: the cameras (default: the rig's);
    the errors are against the goal features of ``prob`` (the configured rig's)."""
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
        col_ = [[Rw[0][m], Rw[1][m], Rw[2][m]] for m in range(3)]
        pc = []
        for P in (p1, p2):  # Pc = R_wc^T (P - t), pixels and visibility of both markers
            dP = [P[j] - t[j] for j in range(3)]
            Xc, Yc, Zc = (_dot(col_[m], dP) for m in range(3))
            iz = Zc.recip()
            u, v = Xc * iz * k.ax + k.u0, Yc * iz * k.ay + k.v0
            visible &= (Zc.lo > 0) & (u.lo >= MARGIN_PX) & (u.hi <= k.width - MARGIN_PX)
            visible &= (v.lo >= MARGIN_PX) & (v.hi <= k.height - MARGIN_PX)
            pc.append((Xc, Yc, Zc, iz, u, v))
        X1, Y1, Z1, iz1, u1, v1 = pc[0]
        e[u_slot[0]] = u1 - float(s_star[u_slot[1]])
        if v_slot is not None:
            e[v_slot[0]] = v1 - float(s_star[v_slot[1]])
        # The segment's image direction without the cancellation of u(p2) - u(p1): with nc = R_wc^T n,
        # (du, dv) = l / (Z1 Z2) (a / ..., b / ...), a = ax (ncx Z1 - X1 ncz), b = ay (ncy Z1 - Y1 ncz), and
        # l / (Z1 Z2) > 0 in front of the camera, so th = atan2(b, a). A translation moves p1 and p2 alike
        # (n fixed); a rotation w about world x or z moves n by w x n with p1 fixed.
        nc = [_dot(col_[m], n_) for m in range(3)]
        a_ = (nc[0] * Z1 - X1 * nc[2]) * k.ax
        b_ = (nc[1] * Z1 - Y1 * nc[2]) * k.ay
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
            e[th_slot], ok = _angle_error(a_, b_, th_star)
        smooth &= ok
        if not want_X:
            continue
        gu = [(X1 * iz1 * (-Rw[j][2]) + Rw[j][0]) * iz1 * k.ax for j in range(3)]  # du/dp1 (px/m)
        gv = [(Y1 * iz1 * (-Rw[j][2]) + Rw[j][1]) * iz1 * k.ay for j in range(3)]
        rows[u_slot[0]] = [*gu, zero, zero]
        if v_slot is not None:
            rows[v_slot[0]] = [*gv, zero, zero]
        da = [(nc[0] * Rw[j][2] - nc[2] * Rw[j][0]) * k.ax for j in range(3)]
        db = [(nc[1] * Rw[j][2] - nc[2] * Rw[j][1]) * k.ay for j in range(3)]
        for axis in (0, 2):
            wn = _cross([Iv(np.full(n, float(axis == m))) for m in range(3)], n_)  # e_axis x n
            dnc = [_dot(col_[m], wn) for m in range(3)]
            da.append((dnc[0] * Z1 - X1 * dnc[2]) * k.ax)
            db.append((dnc[1] * Z1 - Y1 * dnc[2]) * k.ay)
        rows[th_slot] = [(a_ * db[j] - b_ * da[j]) * ir2 * (180.0 / math.pi) for j in range(5)]
    if not want_X:
        return e, None, visible, smooth
    per_mm_deg = (1e-3, 1e-3, 1e-3, math.pi / 180, math.pi / 180)
    col = [prob.T * float(prob.gain[j] * prob.signs[j]) * per_mm_deg[j] for j in range(5)]
    X = [[rows[i][j] * col[j] for j in range(5)] for i in range(5)]
    return e, X, visible, smooth


def _variables(lo: NDArray, hi: NDArray) -> list[IvD]:
    """The chart coordinates over boxes (n, 5) as IvD: value the box, gradient the unit vectors."""
    n = lo.shape[0]
    out = []
    for k in range(5):
        unit = np.zeros((5, n))
        unit[k] = 1.0
        out.append(IvD(Iv(lo[:, k], hi[:, k]), Iv(unit)))
    return out


def _mean_value(centre: Iv, grad: Iv | None, offsets: list[Iv]) -> Iv:
    """``centre + sum_k grad_k offsets_k`` (grad (5, n), offsets 5 Iv (n,))."""
    out = centre
    if grad is None:
        return out
    for k in range(5):
        out = out + Iv(grad.lo[k], grad.hi[k]) * offsets[k]
    return out


def goal_offsets(prob: Problem, uncertainty: RigUncertainty | None) -> tuple[list[Iv], bool, bool]:
    """Enclosures (5 Iv (1,)) of ``s*(theta) - s*`` over the box of rigs (the goal's features re-taught on
    each rig, against the configured rig's), whether the angle offsets are proven away from the cut, and
    whether the goal is proven visible with the margin on every rig of the box."""
    cams = _camera_models(prob, uncertainty)
    e0, _, visible, smooth = _evaluate(prob, [Iv(np.zeros(1)) for _ in range(5)], 1, want_X=False, cams=cams)
    return e0, bool(smooth[0]), bool(visible[0])


def box_enclosures(prob: Problem, lo: NDArray, hi: NDArray, *, form: str = "mean-value",
                   uncertainty: RigUncertainty | None = None) -> BoxEnclosures:
    """Interval enclosures over chart boxes ``[lo, hi]`` (n, 5): the errors, ``T Js K S`` and visibility.

    ``form="natural"``: the natural interval extension of the model. ``form="mean-value"`` (default): each
    quantity is also enclosed by mean-value forms and the intersection kept (all are rigorous):

    * X: ``X(m) + [dX/dxi](Y) (Y - m)``, m the box's midpoint;
    * e: ``e(m) + [de/dxi](Y) (Y - m)`` and, through the goal (chart origin, where e = 0 on every rig),
      ``[de/dxi](hull(0, Y)) Y``; the angle errors only where proven away from the cut at +-180 deg on the
      box (and on the hull for the second form).

    ``uncertainty``: a box of rigs (docs/theory/robust.md; the marker offset is not covered): the camera
    parameters enter as intervals (:func:`_camera_models`) and every enclosure holds for every rig of the
    box, the goal's features re-taught on each (``e = s(Y; theta) - s*(theta)``; through the goal the form
    needs no ``s*`` at all).
    """
    if form not in FORMS:
        raise ValueError(f"form must be one of {', '.join(FORMS)}, got {form!r}")
    if uncertainty is not None and uncertainty.marker_mm > 0:
        raise ValueError("interval enclosures do not cover an uncertain marker offset (marker_mm > 0)")
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    n = lo.shape[0]
    cams = _camera_models(prob, uncertainty)
    robust = uncertainty is not None and not uncertainty.is_zero
    if robust:
        e0, smooth0, _ = goal_offsets(prob, uncertainty)
    else:
        e0, smooth0 = [Iv(np.zeros(1)) for _ in range(5)], True

    def value(x: Iv | IvD) -> Iv:
        return x.v if isinstance(x, IvD) else x

    if form == "natural":
        e, X, visible, smooth = _evaluate(prob, [Iv(lo[:, k], hi[:, k]) for k in range(5)], n, cams=cams)
        if robust:
            e = [_cut(e[i] - e0[i], smooth & smooth0) if i >= 3 else e[i] - e0[i] for i in range(5)]
        return BoxEnclosures(e, X, visible, form)
    mid = np.clip(0.5 * (lo + hi), lo, hi)
    offsets = [Iv(lo[:, k], hi[:, k]) - Iv(mid[:, k]) for k in range(5)]
    e_d, X_d, visible, smooth = _evaluate(prob, _variables(lo, hi), n, cams=cams)
    e_m, X_m, _, _ = _evaluate(prob, [Iv(mid[:, k]) for k in range(5)], n, cams=cams)
    hlo, hhi = np.minimum(lo, 0.0), np.maximum(hi, 0.0)
    e_h, _, _, smooth_h = _evaluate(prob, _variables(hlo, hhi), n, want_X=False, cams=cams)
    through_goal = [Iv(lo[:, k], hi[:, k]) for k in range(5)]
    e_out = []
    for i in range(5):
        natural = value(e_d[i]) - e0[i]
        centred = _mean_value(e_m[i] - e0[i], e_d[i].g if isinstance(e_d[i], IvD) else None, offsets)
        goal = _mean_value(Iv(np.zeros(n)), e_h[i].g if isinstance(e_h[i], IvD) else None, through_goal)
        if i >= 3:  # angle errors: the forms hold where the error is differentiable on the box / the hull
            natural, centred = _cut(natural, smooth & smooth0), _cut(centred, smooth & smooth0)
            goal = _cut(goal, smooth_h & smooth0)
        e_out.append(natural.meet(centred).meet(goal))
    X_out = [[value(X_d[i][j]).meet(_mean_value(X_m[i][j], X_d[i][j].g if isinstance(X_d[i][j], IvD) else None,
                                                 offsets)) for j in range(5)] for i in range(5)]
    return BoxEnclosures(e_out, X_out, visible, form)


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
    for _ in range(_TRIES if c > 0 else 0):  # down by 0.6 until one level is verified
        best, limit = _try(prob, d, c, sam, uncertainty)
        if best is not None:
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
    for _ in range(bisections if best is not None and failed is not None else 0):  # then between the two
        c = 0.5 * (best.c + failed)
        better, _ = _try(prob, d, c, sam, uncertainty)
        if better is None:
            failed = c
        else:
            best = better
    if best is not None:
        return dataclasses.replace(best, limit=f"verified at {best.c:.4g} ({best.boxes} boxes); sampled level "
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
    for _grow in range(3):
        result, why = _cover(prob, d, c, alpha, -half, half, uncertainty)
        if why != "boundary":
            return result, why
        half = half * 1.5
    return None, f"level {c:.4g}: the kept boxes reach the boundary of the chart box"


def _cover(prob: Problem, d: NDArray, c: float, alpha: NDArray, Ylo: NDArray, Yhi: NDArray,
           uncertainty: RigUncertainty | None = None):
    """Split [Ylo, Yhi] until the bound holds (returns (A, B, q, rho, mu, boxes), "") or fails (None, why)."""
    per = 4
    grid = np.stack(np.meshgrid(*[np.arange(per)] * 5, indexing="ij"), axis=-1).reshape(-1, 5)
    width = (Yhi - Ylo) / per
    lo, hi = Ylo + grid * width, Ylo + (grid + 1) * width
    with np.errstate(all="ignore"):
        for _ in range(_ROUNDS):
            bx = box_enclosures(prob, lo, hi, uncertainty=uncertainty)
            out = np.max(np.stack([bx.e[i].mig() * d[i] for i in range(5)]), axis=0) > c
            lo, hi = lo[~out], hi[~out]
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
            if touching.any() and np.all(rel[touching].max(axis=1) < 1 / 64):
                return None, "boundary"
            if 2 * lo.shape[0] + split.sum() > _MAX_BOXES:
                why = ("a marker may leave an image" if not bx.visible.all() else
                       f"q = {min(q_elem, q_norm):.4f} >= 1 on the boxes")
                return None, f"level {c:.4g}: {why} at the box budget ({lo.shape[0]} boxes)"
            lo, hi = _bisect(lo, hi, split, Yhi - Ylo)
    return None, f"level {c:.4g}: not verified after {_ROUNDS} rounds of splitting"


def _bisect(lo: NDArray, hi: NDArray, which: NDArray, extent: NDArray) -> tuple[NDArray, NDArray]:
    """Bisect the boxes ``which`` along their widest side relative to ``extent``."""
    k = np.argmax((hi[which] - lo[which]) / extent, axis=1)
    mid = 0.5 * (lo[which, k] + hi[which, k]) if which.any() else np.zeros(0)
    lo1, hi1 = lo[which].copy(), hi[which].copy()
    lo2, hi2 = lo[which].copy(), hi[which].copy()
    rows = np.arange(lo1.shape[0])
    hi1[rows, k] = mid
    lo2[rows, k] = mid
    return np.concatenate([lo[~which], lo1, lo2]), np.concatenate([hi[~which], hi1, hi2])

"""Rigorous set arithmetic for the trajectory certificate (docs/theory/robust.md): intervals, interval
derivatives and Lohner-type sets.

* :class:`Interval`: arrays of intervals ``[lo, hi]``; every ``+ - * /`` and ``sqrt`` is rounded one ulp
  outwards with :func:`numpy.nextafter` (IEEE-754 rounds those correctly to nearest, so the result
  encloses the exact one). A NaN bound becomes the infinite bound on its side.
* :class:`Dual`: an interval value and an interval gradient (forward mode): over a box, the value
  encloses the function's range and the gradient the range of its derivative (each rule is the
  interval extension of the exact derivative rule). :meth:`Dual.hull` joins two branches of a
  piecewise C¹ function: value and gradient enclosures both contain either branch's, and so the
  convex hull of the branch Jacobians (Clarke's generalised Jacobian).
* :class:`Doubleton`: ``n`` sets ``x = m + C r0 + B r`` in R^N (m (n, N), C (n, N, p), B (n, N, N),
  the boxes r0 (p,) and r (N,) as intervals), the doubleton of CAPD (Mrozek and Zgliczyński; Lohner's QR
  method). :func:`lohner_step` maps them by the mean-value form
  ``F(x) ⊆ [F(m)] + [DF(hull)] (x - m)``: ``C`` follows the midpoint Jacobian, the rest is pushed
  into ``B r`` with ``B`` the Q factor of the midpoint of ``[DF] B`` (columns ordered by size), so a
  rotating set is not wrapped into a growing box. Q is not exactly orthogonal in floats: its inverse
  is enclosed as ``Qᵀ ± e / (1 - e) max|Qᵀ|`` with ``e = ||I - Qᵀ Q||∞`` (a Neumann series).
* :func:`tick_enclosure`: one tick of the ideal DP loop (:mod:`bvs_theory.certificates.trajectory`) over
  boxes, with its (Clarke) Jacobian; the rotation by exact alternating series in theta² with remainders.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from fractions import Fraction
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvs_theory.certificates.problem import MARGIN_PX
from bvs_theory.vision.features import DEGENERATE_PX

if TYPE_CHECKING:
    from bvs_theory.certificates.trajectory import LoopModel

__all__ = ["Interval", "Dual", "Doubleton", "centres", "const", "errors_enclosure", "inverse_enclosure",
           "lohner_step", "matmul", "matvec", "step_enclosure", "tick_enclosure"]

_INF = np.inf


class Interval:
    """Intervals ``[lo, hi]`` on arrays of any shape (broadcasting as numpy), rounded outwards."""

    __slots__ = ("hi", "lo")

    def __init__(self, lo: ArrayLike, hi: ArrayLike | None = None) -> None:
        lo = np.asarray(lo, dtype=float)
        hi = lo if hi is None else np.asarray(hi, dtype=float)
        self.lo = np.where(np.isnan(lo), -_INF, lo)
        self.hi = np.where(np.isnan(hi), _INF, hi)

    @staticmethod
    def out(lo: NDArray, hi: NDArray) -> Interval:
        """``[lo, hi]`` widened by one ulp on each side (the enclosure of a rounded-to-nearest result)."""
        return Interval(np.nextafter(lo, -_INF), np.nextafter(hi, _INF))

    def __getitem__(self, key: object) -> Interval:
        return Interval(self.lo[key], self.hi[key])

    @property
    def shape(self) -> tuple[int, ...]:
        return self.lo.shape

    def __add__(self, o: Interval | ArrayLike) -> Interval:
        if isinstance(o, Interval):
            return Interval.out(self.lo + o.lo, self.hi + o.hi)
        o = np.asarray(o, dtype=float)
        return Interval.out(self.lo + o, self.hi + o)

    __radd__ = __add__

    def __neg__(self) -> Interval:
        return Interval(-self.hi, -self.lo)

    def __sub__(self, o: Interval | ArrayLike) -> Interval:
        return self + (-o if isinstance(o, Interval) else -np.asarray(o, dtype=float))

    def __rsub__(self, o: ArrayLike) -> Interval:
        return (-self) + o

    def __mul__(self, o: Interval | ArrayLike) -> Interval:
        if not isinstance(o, Interval):
            o = np.asarray(o, dtype=float)
            a, b = self.lo * o, self.hi * o
            return Interval.out(np.minimum(a, b), np.maximum(a, b))
        p = np.stack(np.broadcast_arrays(self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi))
        lo, hi = p.min(axis=0), p.max(axis=0)
        bad = np.isnan(p).any(axis=0)  # 0 * inf: give up on the bound (conservative)
        return Interval.out(np.where(bad, -_INF, lo), np.where(bad, _INF, hi))

    __rmul__ = __mul__

    def recip(self) -> Interval:
        """``1 / x``; the whole line where the interval contains 0."""
        ok = (self.lo > 0) | (self.hi < 0)
        one = np.ones_like(self.lo)
        return Interval.out(np.where(ok, one / np.where(ok, self.hi, 1.0), -_INF),
                            np.where(ok, one / np.where(ok, self.lo, 1.0), _INF))

    def __truediv__(self, o: Interval | ArrayLike) -> Interval:
        if isinstance(o, Interval):
            return self * o.recip()
        o = np.asarray(o, dtype=float)  # division by an exact nonzero float: one rounding
        a, b = self.lo / o, self.hi / o
        return Interval.out(np.minimum(a, b), np.maximum(a, b))

    def sqr(self) -> Interval:
        a, b = self.lo * self.lo, self.hi * self.hi
        lo = np.where((self.lo <= 0) & (self.hi >= 0), 0.0, np.minimum(a, b))
        return Interval(np.maximum(np.nextafter(lo, -_INF), 0.0), np.nextafter(np.maximum(a, b), _INF))

    def sqrt(self) -> Interval:
        """``sqrt(max(x, 0))`` (a negative part is cut off: callers check ``lo >= 0`` where it matters)."""
        return Interval(np.maximum(np.nextafter(np.sqrt(np.maximum(self.lo, 0.0)), -_INF), 0.0),
                        np.nextafter(np.sqrt(np.maximum(self.hi, 0.0)), _INF))

    def hull(self, o: Interval) -> Interval:
        return Interval(np.minimum(self.lo, o.lo), np.maximum(self.hi, o.hi))

    def mid(self) -> NDArray:
        """A float inside the interval (the rounded midpoint; 0 for a doubly infinite one)."""
        m = 0.5 * self.lo + 0.5 * self.hi
        return np.where(np.isfinite(m), np.clip(m, self.lo, self.hi), 0.0)

    def mag(self) -> NDArray:
        """Upper bound of ``|x|``."""
        return np.maximum(np.abs(self.lo), np.abs(self.hi))

    def width(self) -> NDArray:
        return self.hi - self.lo

    def within(self, lo: ArrayLike, hi: ArrayLike) -> NDArray:
        """Whether every point lies in ``[lo, hi]`` (elementwise)."""
        return (self.lo >= lo) & (self.hi <= hi)


def const(x: ArrayLike, ulps: int = 1) -> Interval:
    """A float constant known to ``ulps`` units in the last place (a rounded exact value)."""
    x = np.asarray(x, dtype=float)
    lo, hi = x, x
    for _ in range(ulps):
        lo, hi = np.nextafter(lo, -_INF), np.nextafter(hi, _INF)
    return Interval(lo, hi)


def _iv(x: Interval | ArrayLike) -> Interval:
    return x if isinstance(x, Interval) else Interval(x)


class Dual:
    """An interval value ``v`` (n,) and gradient ``g`` (n, m) (``g`` None: value only)."""

    __slots__ = ("g", "v")

    def __init__(self, v: Interval, g: Interval | None) -> None:
        self.v, self.g = v, g

    @staticmethod
    def var(x: Interval, k: int, m: int) -> Dual:
        """The independent variable ``k`` of ``m`` with values ``x`` (n,) (``m = 0``: no gradient)."""
        if m == 0:
            return Dual(x, None)
        g = np.zeros(x.shape + (m,))
        g[..., k] = 1.0
        return Dual(x, Interval(g))

    def _grad(self, f: Callable[[Interval], Interval]) -> Interval | None:
        return None if self.g is None else f(self.g)

    def __add__(self, o: Dual | Interval | float) -> Dual:
        if isinstance(o, Dual):
            g = self.g if o.g is None else (o.g if self.g is None else self.g + o.g)
            return Dual(self.v + o.v, g)
        return Dual(self.v + o, self.g)

    __radd__ = __add__

    def __neg__(self) -> Dual:
        return Dual(-self.v, self._grad(lambda g: -g))

    def __sub__(self, o: Dual | Interval | float) -> Dual:
        return self + (-o)

    def __rsub__(self, o: Interval | float) -> Dual:
        return (-self) + o

    def __mul__(self, o: Dual | Interval | float) -> Dual:
        if isinstance(o, Dual):
            parts = [g * w.v[..., None] for g, w in ((self.g, o), (o.g, self)) if g is not None]
            g = None if not parts else (parts[0] if len(parts) == 1 else parts[0] + parts[1])
            return Dual(self.v * o.v, g)
        if isinstance(o, Interval):
            return Dual(self.v * o, self._grad(lambda g: g * o[..., None] if o.shape else g * o))
        return Dual(self.v * o, self._grad(lambda g: g * o))

    __rmul__ = __mul__

    def recip(self) -> Dual:
        r = self.v.recip()
        return Dual(r, self._grad(lambda g: g * (-r.sqr())[..., None]))

    def __truediv__(self, o: Dual | float) -> Dual:
        if isinstance(o, Dual):
            return self * o.recip()
        return Dual(self.v / o, self._grad(lambda g: g / o))

    def sqr(self) -> Dual:
        return Dual(self.v.sqr(), self._grad(lambda g: g * (self.v * 2.0)[..., None]))

    def sqrt(self) -> Dual:
        r = self.v.sqrt()
        return Dual(r, self._grad(lambda g: g * (r * 2.0).recip()[..., None]))

    def hull(self, o: Dual) -> Dual:
        g = None if self.g is None or o.g is None else self.g.hull(o.g)
        return Dual(self.v.hull(o.v), g)

    def where(self, mask: NDArray, o: Dual) -> Dual:
        """Rows ``mask`` (n,) of ``self``, the others of ``o``."""
        v = Interval(np.where(mask, self.v.lo, o.v.lo), np.where(mask, self.v.hi, o.v.hi))
        if self.g is None or o.g is None:
            return Dual(v, None)
        return Dual(v, Interval(np.where(mask[..., None], self.g.lo, o.g.lo), np.where(mask[..., None], self.g.hi,
                                                                                       o.g.hi)))

    def series(self, coeffs: list[Interval], rem: float) -> Dual:
        """``sum_k a_k x^k + R(x)`` for ``0 <= x <= 1``: an alternating series whose terms decrease, so
        ``|R| <= rem x^K`` and ``|R'| <= K rem x^(K-1)`` (K = len(coeffs)) bound the truncation."""
        out = Dual(coeffs[-1] + Interval(np.zeros(self.v.shape)), None)
        for a in coeffs[-2::-1]:
            out = out * self + a
        K = len(coeffs)
        xh = np.maximum(self.v.hi, 0.0)
        r = np.nextafter(rem * xh ** K, _INF) * 1.0000001
        rd = np.nextafter(K * rem * xh ** (K - 1), _INF) * 1.0000001
        v = out.v + Interval(-r, r)
        if self.g is None:
            return Dual(v, None)
        g = self.g * Interval(-rd, rd)[..., None]
        return Dual(v, g if out.g is None else out.g + g)


def matmul(a: Interval, b: Interval | NDArray) -> Interval:
    """Interval matrix product ``a @ b`` over the last two axes (each sum rounded outwards)."""
    b = _iv(b)
    acc = a[..., :, 0:1] * b[..., 0:1, :]
    for k in range(1, a.shape[-1]):
        acc = acc + a[..., :, k:k + 1] * b[..., k:k + 1, :]
    return acc


def matvec(a: Interval | NDArray, x: Interval) -> Interval:
    """``a @ x`` for matrices (..., N, p) and interval vectors (..., p)."""
    return matmul(_iv(a), Interval(x.lo[..., None], x.hi[..., None]))[..., 0]


def inverse_enclosure(Q: NDArray) -> Interval:
    """An interval enclosure of ``Q⁻¹`` for nearly orthogonal float matrices ``Q`` (..., N, N); rows whose
    ``e = ||I - Qᵀ Q||∞ >= 0.5`` get infinite bounds."""
    Ct = np.swapaxes(Q, -1, -2)
    E = Interval(np.eye(Q.shape[-1])) - matmul(Interval(Ct), Interval(Q))
    e = np.max(np.sum(E.mag(), axis=-1), axis=-1)
    pad = np.where(e < 0.5, np.nextafter(e / (1 - e) * 1.000001, _INF), _INF)
    pad = pad * np.max(np.abs(Ct), axis=(-1, -2))
    return Interval(Ct - pad[..., None, None], Ct + pad[..., None, None])


@dataclass(frozen=True, eq=False)
class Doubleton:
    """``n`` sets ``m + C r0 + B r``: ``m`` (n, N), ``C`` (n, N, p), ``r0`` Interval (n, p), ``B`` (n, N, N),
    ``r`` Interval (n, N). ``r0`` is the start parameter (a split halves one of its sides)."""

    m: NDArray
    C: NDArray
    r0: Interval
    B: NDArray
    r: Interval

    @property
    def n(self) -> int:
        return self.m.shape[0]

    def hull(self) -> Interval:
        """The interval hull (n, N) of every set."""
        return matvec(self.C, self.r0) + matvec(self.B, self.r) + self.m

    def take(self, rows: NDArray) -> Doubleton:
        return Doubleton(self.m[rows], self.C[rows], self.r0[rows], self.B[rows], self.r[rows])

    @staticmethod
    def join(parts: list[Doubleton]) -> Doubleton:
        def cat(f: Callable[[Doubleton], NDArray]) -> NDArray:
            return np.concatenate([f(p) for p in parts])

        r0 = Interval(cat(lambda p: p.r0.lo), cat(lambda p: p.r0.hi))
        return Doubleton(cat(lambda p: p.m), cat(lambda p: p.C), r0, cat(lambda p: p.B),
                         Interval(cat(lambda p: p.r.lo), cat(lambda p: p.r.hi)))

    def split(self, scale: NDArray) -> Doubleton:
        """Each set halved along its widest generator (a column of C or B times its side of r0 or r,
        measured in units ``scale`` (N,)); returns 2n sets (the halves of row i at i and n + i)."""
        cols = np.concatenate([self.C, self.B], axis=-1) / scale[None, :, None]
        sides = np.concatenate([self.r0.width(), self.r.width()], axis=-1)
        k = np.argmax(np.max(np.abs(cols), axis=1) * sides, axis=1)
        p = self.C.shape[-1]
        rows = np.arange(self.n)
        lo = np.concatenate([self.r0.lo, self.r.lo], axis=-1)
        hi = np.concatenate([self.r0.hi, self.r.hi], axis=-1)
        mid = 0.5 * (lo[rows, k] + hi[rows, k])
        hi1, lo2 = hi.copy(), lo.copy()
        hi1[rows, k], lo2[rows, k] = mid, mid
        a = Doubleton(self.m, self.C, Interval(lo[:, :p], hi1[:, :p]), self.B, Interval(lo[:, p:], hi1[:, p:]))
        b = Doubleton(self.m, self.C, Interval(lo2[:, :p], hi[:, :p]), self.B, Interval(lo2[:, p:], hi[:, p:]))
        return Doubleton.join([a, b])


def lohner_step(sets: Doubleton, value: Interval, jac: Interval) -> Doubleton:
    """The images of ``sets`` under a map with ``value`` (n, N) an enclosure of F at the exact centres
    ``m + C mid(r0) + B mid(r)`` (see :meth:`centres`) and ``jac`` (n, N, N) of DF over the hulls.

    ``F(x) = F(c) + J (x - c)`` with ``J`` in ``jac`` (the mean-value theorem row by row, or Lebourg's
    for a Lipschitz F whose Clarke Jacobian ``jac`` encloses) and ``x - c = C r0c + B rc`` (``r0c``,
    ``rc`` the centred boxes); so ``F(x) ∈ y0 + C' r0c + B' r'`` with ``y0 = mid(value)``,
    ``C' = mid(jac C)``, ``B'`` = Q of ``mid(jac B)`` (columns by decreasing size) and
    ``r' ⊇ [B'⁻¹] ((jac B) rc + (value - y0) + (jac C - C') r0c)``.
    """
    r0c, rc = sets.r0 - sets.r0.mid(), sets.r - sets.r.mid()
    JC = matmul(jac, sets.C)
    Cn = JC.mid()
    JB = matmul(jac, sets.B)
    A = JB.mid() * np.maximum(rc.mag(), 1e-300)[:, None, :]
    order = np.argsort(-np.linalg.norm(A, axis=1), axis=-1)
    A = np.take_along_axis(A, order[:, None, :], axis=-1)
    Q = np.linalg.qr(A)[0]
    Q = np.where(np.isfinite(Q).all(axis=(-1, -2), keepdims=True), Q, np.eye(Q.shape[-1]))
    Qi = inverse_enclosure(Q)
    y0 = value.mid()
    rest = (value - y0) + matvec(JC - Cn, r0c)
    r_new = matvec(matmul(Qi, JB), rc) + matvec(Qi, rest)
    return Doubleton(y0, Cn, r0c, Q, r_new)


def centres(sets: Doubleton) -> Interval:
    """An enclosure (n, N) of the exact centres ``m + C mid(r0) + B mid(r)``."""
    return matvec(sets.C, Interval(sets.r0.mid())) + matvec(sets.B, Interval(sets.r.mid())) + sets.m


# --- the tick map of the ideal DP loop ---------------------------------------------------------------------------

_DEG = const(180.0 / math.pi, 2)
_RAD = const(math.pi / 180.0, 2)
_ANGLE_PAD_DEG = 1e-9  # atan2's last digits, degrees(), and the float (cos, sin) of the goal's angle
_TERMS = 5


def _coeffs(offset: int) -> tuple[list[Interval], float]:
    """Coefficients of ``sum_k (-1)^k x^k / (2k + offset)!`` (x = theta²) and the next one's size."""
    a = [Fraction((-1) ** k, math.factorial(2 * k + offset)) for k in range(_TERMS)]
    return [const(float(c), 1) for c in a], float(Fraction(1, math.factorial(2 * _TERMS + offset))) * (1 + 1e-12)


_COS, _SINC, _VERS = _coeffs(0), _coeffs(1), _coeffs(2)  # cos t, sin t / t, (1 - cos t) / t²


def _lin(row: NDArray, v: list[Dual], c: float = 0.0) -> Dual:
    out = v[0] * float(row[0]) + c
    for k in range(1, len(v)):
        out = out + v[k] * float(row[k])
    return out


def errors_enclosure(model: LoopModel, xi: list[Dual]) -> tuple[list[Dual], NDArray]:
    """The errors e (5 Duals, px and deg) at chart states ``xi`` and whether they are proven visible."""
    p1 = [xi[j] / 1000.0 + float(model.p_star[j]) for j in range(3)]
    nt = [xi[3] * float(model.M[j, 1]) + xi[4] * float(model.M[j, 2]) + float(model.M[j, 0]) for j in range(3)]
    inv_norm = (xi[3].sqr() + xi[4].sqr() + 1.0).sqrt().recip()
    p2 = [p1[j] + nt[j] * inv_norm * model.ell for j in range(3)]
    ok = np.ones(xi[0].v.shape, dtype=bool)
    e: list[Dual] = [xi[0]] * 5
    slots = ((0, 2, 3, 0, 1, 2), (1, None, 4, 3, None, 5))  # (e slots u, v, th; s* indices u, v, th)
    for (Rw, t, ax, ay, u0, v0, W, H), (eu, ev, eth, su, _sv, sth) in zip(model.cams, slots, strict=True):
        cam = []
        for P in (p1, p2):
            dP = [P[j] - float(t[j]) for j in range(3)]
            Xc, Yc, Zc = (_lin(Rw[:, m], dP) for m in range(3))
            iz = Zc.recip()
            u, v = Xc * iz * ax + u0, Yc * iz * ay + v0
            ok &= (Zc.v.lo > 0) & u.v.within(MARGIN_PX, W - MARGIN_PX) & v.v.within(MARGIN_PX, H - MARGIN_PX)
            cam.append((Xc, Yc, Zc, u, v))
        X1, Y1, Z1, u1, v1 = cam[0]
        e[eu] = u1 - float(model.s_star[su])
        if ev is not None:
            e[ev] = v1 - float(model.s_star[1])
        # The segment's image direction without the cancellation of u(p2) - u(p1): with nc = R_wc^T n,
        # (du, dv) = l / (Z1 Z2) (ax (ncx Z1 - X1 ncz), ay (ncy Z1 - Y1 ncz)) and l / (Z1 Z2) > 0 in front
        # of the camera, so th = atan2 of the bracket (any positive multiple of n will do).
        nc = [_lin(Rw[:, m], nt) for m in range(3)]
        du = (nc[0] * Z1 - X1 * nc[2]) * ax
        dv = (nc[1] * Z1 - Y1 * nc[2]) * ay
        seg = (cam[1][3] - u1).sqr() + (cam[1][4] - v1).sqr()
        th = math.radians(float(model.s_star[sth]))
        c, s = math.cos(th), math.sin(th)
        x, y = du * c + dv * s, dv * c - du * s  # the segment rotated by -th*: angle error = atan2(y, x)
        r2 = x.sqr() + y.sqr()
        ok &= (x.v.lo > 0) & (seg.v.lo >= DEGENERATE_PX**2)
        with np.errstate(all="ignore"):
            corners = np.stack([np.arctan2(yy, xx) for yy in (y.v.lo, y.v.hi) for xx in (x.v.lo, x.v.hi)])
        pad = _ANGLE_PAD_DEG
        val = Interval(np.degrees(corners.min(axis=0)) - pad, np.degrees(corners.max(axis=0)) + pad)
        val = Interval(np.where(x.v.lo > 0, val.lo, -180.0), np.where(x.v.lo > 0, val.hi, 180.0))
        grad = None
        if x.g is not None:
            grad = (x.v[..., None] * y.g - y.v[..., None] * x.g) * (r2.v.recip() * _DEG)[..., None]
        e[eth] = Dual(val, grad)
    return e, ok


def _saturate(v: list[Dual], cap: Interval) -> list[Dual]:
    """``v min(1, cap / |v|)``: the identity, the scaled branch, or (straddling rows) their hull."""
    r2 = v[0].sqr()
    for x in v[1:]:
        r2 = r2 + x.sqr()
    r = r2.v.sqrt()
    below, above = r.hi <= cap.lo, r.lo > cap.hi
    rc = Interval(np.maximum(r.lo, cap.lo), np.maximum(r.hi, cap.lo))  # branch 2 lives where |v| >= cap
    g = None if r2.g is None else r2.g * (rc * 2.0).recip()[..., None]
    scale = Dual(rc, g).recip() * cap
    out = []
    for x in v:
        y = x * scale
        out.append(x.where(below, y.where(above, x.hull(y))))
    return out


def step_enclosure(model: LoopModel, xi: list[Dual], delta: list[Dual]) -> tuple[list[Dual], NDArray]:
    """``Phi(xi, delta)`` (5 Duals) and whether the step is in the series' range and the result in the
    chart's hemisphere."""
    nt = [xi[3] * float(model.M[j, 1]) + xi[4] * float(model.M[j, 2]) + float(model.M[j, 0]) for j in range(3)]
    wx, wz = delta[3] * _RAD, delta[4] * _RAD
    s2 = wx.sqr() + wz.sqr()
    ok = s2.v.hi <= 1.0
    c, sc, f = s2.series(*_COS), s2.series(*_SINC), s2.series(*_VERS)
    cross = [-(wz * nt[1]), wz * nt[0] - wx * nt[2], wx * nt[1]]
    fd = f * (wx * nt[0] + wz * nt[2])
    n2 = [c * nt[0] + sc * cross[0] + fd * wx, c * nt[1] + sc * cross[1], c * nt[2] + sc * cross[2] + fd * wz]
    q = [n2[0] * model.Minv[i, 0] + n2[1] * model.Minv[i, 1] + n2[2] * model.Minv[i, 2] for i in range(3)]
    ok &= q[0].v.lo > 0
    iq = q[0].recip()
    return [xi[j] + delta[j] for j in range(3)] + [q[1] * iq, q[2] * iq], ok


def tick_enclosure(model: LoopModel, x: Interval, grad: bool = True, path: bool = False
                   ) -> tuple[Interval, Interval | None, NDArray, NDArray]:
    """Enclosures of one tick F over boxes ``x`` (n, 5(L+1)) of windows.

    Returns the values (n, N), the Jacobian (n, N, N) of F over the boxes (None without ``grad``),
    ``visible`` (n,) (the features at ``xi_{k-L}`` proven visible) and ``stepped`` (n,) (the step in the
    series' range, the result in the chart's hemisphere). ``path``: the steps are scaled by ``[0, 1]``
    (an enclosure of the whole step's path instead of its end).
    """
    L, n = model.L, x.shape[0]
    N = 5 * (L + 1)
    m = (10 if L else 5) if grad else 0
    now = [Dual.var(x[:, j], j, m) for j in range(5)]
    old = [Dual.var(x[:, 5 * L + j], (5 + j) if L else j, m) for j in range(5)] if L else now
    e, visible = errors_enclosure(model, old)
    law = [e[i] * model.gain[i] for i in range(5)]
    delta = _saturate(law[:3], model.cap_mm) + _saturate(law[3:], model.cap_deg)
    if path:
        delta = [d * Interval(0.0, 1.0) for d in delta]
    nxt, stepped = step_enclosure(model, now, delta)
    y = Interval(np.concatenate([np.stack([v.v.lo for v in nxt], -1), x.lo[:, :N - 5]], -1),
                 np.concatenate([np.stack([v.v.hi for v in nxt], -1), x.hi[:, :N - 5]], -1))
    if not grad:
        return y, None, visible, stepped
    lo, hi = np.zeros((n, N, N)), np.zeros((n, N, N))
    glo, ghi = np.stack([v.g.lo for v in nxt], 1), np.stack([v.g.hi for v in nxt], 1)  # (n, 5, m)
    lo[:, :5, :5], hi[:, :5, :5] = glo[:, :, :5], ghi[:, :, :5]
    if L:
        lo[:, :5, 5 * L:], hi[:, :5, 5 * L:] = glo[:, :, 5:], ghi[:, :, 5:]
    idx = np.arange(N - 5)
    lo[:, 5 + idx, idx] = hi[:, 5 + idx, idx] = 1.0
    return y, Interval(lo, hi), visible, stepped

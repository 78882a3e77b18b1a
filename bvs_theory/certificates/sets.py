"""Rigorous set arithmetic for the trajectory certificate (docs/theory/robust.md): intervals, interval
derivatives and Lohner-type sets.

* :class:`Interval`: arrays of intervals ``[lo, hi]``; every ``+ - * /`` and ``sqrt`` is rounded outwards
  by at least one ulp (IEEE-754 rounds those correctly to nearest, so the result encloses the exact one;
  :func:`outward`). A NaN bound becomes the infinite bound on its side.
* :class:`Dual`: an interval value, gradient and (optionally) Hessian (forward mode, second order):
  over a box, the value encloses the function's range, the gradient and the Hessian the ranges of its
  derivatives (each rule is the interval extension of the exact derivative rule). :meth:`Dual.hull`
  joins two branches of a piecewise C¹ function: value and gradient enclosures both contain either
  branch's, and so the convex hull of the branch Jacobians (Clarke's generalised Jacobian); its
  Hessian is meaningful only where one branch holds on the whole box.
* :class:`Doubleton`: ``n`` sets ``x = m + C r0 + B r`` in R^N (m (n, N), C (n, N, p), B (n, N, N),
  the boxes r0 (p,) and r (N,) as intervals), the doubleton of CAPD (Mrozek and Zgliczyński; Lohner's QR
  method). :func:`lohner_step` maps them by the mean-value form
  ``F(x) ⊆ [F(m)] + [DF(hull)] (x - m)``: ``C`` follows the midpoint Jacobian, the rest is pushed
  into ``B r`` with ``B`` the Q factor of the midpoint of ``[DF] B`` (columns ordered by size), so a
  rotating set is not wrapped into a growing box. Q is not exactly orthogonal in floats: its inverse
  is enclosed as ``Qᵀ ± e / (1 - e) max|Qᵀ|`` with ``e = ||I - Qᵀ Q||∞`` (a Neumann series). With the
  second-order form ``F(x) ⊆ [F(m)] + [DF(m)] (x - m) + (1/2) (x - m)ᵀ [D²F(hull)] (x - m)``
  (:func:`quadratic_enclosure`) the same step takes the Jacobian at the centre.

The tick map of the loop over these sets is :mod:`bvs_theory.certificates.tickmap`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Interval", "Dual", "Doubleton", "centres", "const", "interval_sum", "inverse_enclosure", "lohner_step",
           "matmul", "matvec", "outer", "outward", "quadratic_enclosure"]

_INF = np.inf
_REL, _TINY = 2.0 ** -51, 2.0 ** -1070


def outward(lo: NDArray, hi: NDArray) -> tuple[NDArray, NDArray]:
    """``lo`` and ``hi`` moved outwards past the exact values they are the rounded-to-nearest results of:
    ``x ∓ (|x| 2^-51 + 2^-1070)``, itself rounded to nearest. The step is at least two ulps of ``x`` (``ulp(x) <=
    2^-52 |x|``) and the final rounding gives back at most one (the result is within a factor two of ``x``),
    so the bound moves by at least one ulp, more than the half ulp by which ``x`` may miss the exact value;
    subnormals and zero move by 2^-1070. About 7 times faster than :func:`numpy.nextafter` (profiled).
    """
    with np.errstate(invalid="ignore"):  # inf - inf: NaN, which Interval turns into the infinite bound
        return lo - (np.abs(lo) * _REL + _TINY), hi + (np.abs(hi) * _REL + _TINY)


class Interval:
    """Intervals ``[lo, hi]`` on arrays of any shape (broadcasting as numpy), rounded outwards."""

    __slots__ = ("hi", "lo")

    def __init__(self, lo: ArrayLike, hi: ArrayLike | None = None) -> None:
        lo = np.asarray(lo, dtype=float)
        hi = lo if hi is None else np.asarray(hi, dtype=float)
        self.lo = np.fmax(lo, -_INF)  # fmax and fmin return the other operand for a NaN: the infinite bound
        self.hi = np.fmin(hi, _INF)

    @staticmethod
    def out(lo: NDArray, hi: NDArray) -> Interval:
        """``[lo, hi]`` widened outwards (:func:`outward`: the enclosure of a rounded-to-nearest result)."""
        return Interval(*outward(lo, hi))

    def __getitem__(self, key: object) -> Interval:
        return Interval(self.lo[key], self.hi[key])

    @property
    def shape(self) -> tuple[int, ...]:
        return self.lo.shape

    def __add__(self, o: Interval | ArrayLike) -> Interval:
        if isinstance(o, Dual):
            return NotImplemented
        if isinstance(o, Interval):
            return Interval.out(self.lo + o.lo, self.hi + o.hi)
        o = np.asarray(o, dtype=float)
        return Interval.out(self.lo + o, self.hi + o)

    __radd__ = __add__

    def __neg__(self) -> Interval:
        return Interval(-self.hi, -self.lo)

    def __sub__(self, o: Interval | ArrayLike) -> Interval:
        if isinstance(o, Dual):
            return NotImplemented
        return self + (-o if isinstance(o, Interval) else -np.asarray(o, dtype=float))

    def __rsub__(self, o: ArrayLike) -> Interval:
        return (-self) + o

    def __mul__(self, o: Interval | ArrayLike) -> Interval:
        if isinstance(o, Dual):
            return NotImplemented
        if not isinstance(o, Interval):
            o = np.asarray(o, dtype=float)
            a, b = self.lo * o, self.hi * o
            return Interval.out(np.minimum(a, b), np.maximum(a, b))
        a, b, c, d = self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi
        # np.minimum and np.maximum propagate a NaN (0 * inf): Interval then gives up on that bound (conservative)
        return Interval.out(np.minimum(np.minimum(a, b), np.minimum(c, d)),
                            np.maximum(np.maximum(a, b), np.maximum(c, d)))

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
        lo, hi = outward(lo, np.maximum(a, b))
        return Interval(np.maximum(lo, 0.0), hi)

    def sqrt(self) -> Interval:
        """``sqrt(max(x, 0))`` (a negative part is cut off: callers check ``lo >= 0`` where it matters)."""
        lo, hi = outward(np.sqrt(np.maximum(self.lo, 0.0)), np.sqrt(np.maximum(self.hi, 0.0)))
        return Interval(np.maximum(lo, 0.0), hi)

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
    """An interval value ``v`` (n,), gradient ``g`` (n, m) and Hessian ``h`` (n, m, m) (forward mode).

    ``g`` None: a value only (a constant); ``h`` None: first order. An operation with a lower-order operand
    is of the lower order. Every rule is the interval extension of the exact first and second derivative
    rules, so over a box ``g`` and ``h`` enclose the ranges of the gradient and the Hessian.
    """

    __slots__ = ("g", "h", "v")

    def __init__(self, v: Interval, g: Interval | None, h: Interval | None = None) -> None:
        self.v, self.g, self.h = v, g, (None if g is None else h)

    @staticmethod
    def var(x: Interval, k: int, m: int, order: int = 1) -> Dual:
        """The independent variable ``k`` of ``m`` with values ``x`` (n,) (``m = 0``: no gradient;
        ``order = 2``: with a (zero) Hessian)."""
        if m == 0:
            return Dual(x, None)
        g = np.zeros(x.shape + (m,))
        g[..., k] = 1.0
        h = Interval(np.zeros(x.shape + (m, m))) if order >= 2 else None
        return Dual(x, Interval(g), h)

    def __add__(self, o: Dual | Interval | float) -> Dual:
        if isinstance(o, Dual):
            if o.g is None:
                return Dual(self.v + o.v, self.g, self.h)
            if self.g is None:
                return Dual(self.v + o.v, o.g, o.h)
            h = None if self.h is None or o.h is None else self.h + o.h
            return Dual(self.v + o.v, self.g + o.g, h)
        return Dual(self.v + o, self.g, self.h)

    __radd__ = __add__

    def __neg__(self) -> Dual:
        return Dual(-self.v, None if self.g is None else -self.g, None if self.h is None else -self.h)

    def __sub__(self, o: Dual | Interval | float) -> Dual:
        return self + (-o)

    def __rsub__(self, o: Interval | float) -> Dual:
        return (-self) + o

    def scale(self, o: Interval | float) -> Dual:
        """``self * o`` for a constant ``o`` (a float, a scalar Interval or one per row)."""
        if isinstance(o, Interval) and o.shape:
            g = None if self.g is None else self.g * o[..., None]
            h = None if self.h is None else self.h * o[..., None, None]
            return Dual(self.v * o, g, h)
        return Dual(self.v * o, None if self.g is None else self.g * o, None if self.h is None else self.h * o)

    def __mul__(self, o: Dual | Interval | float) -> Dual:
        if not isinstance(o, Dual):
            return self.scale(o)
        if o.g is None:
            return self.scale(o.v)
        if self.g is None:
            return o.scale(self.v)
        g = self.g * o.v[..., None] + o.g * self.v[..., None]
        h = None
        if self.h is not None and o.h is not None:
            h = self.h * o.v[..., None, None] + o.h * self.v[..., None, None] + outer(self.g, o.g) + outer(o.g, self.g)
        return Dual(self.v * o.v, g, h)

    __rmul__ = __mul__

    def _chain(self, v: Interval, d1: Interval, d2: Interval | None) -> Dual:
        """``phi(self)`` with ``v``, ``d1``, ``d2`` enclosures of phi, phi' and phi'' over ``self.v``."""
        if self.g is None:
            return Dual(v, None)
        g = self.g * d1[..., None]
        h = None
        if self.h is not None and d2 is not None:
            h = self.h * d1[..., None, None] + outer(self.g, self.g) * d2[..., None, None]
        return Dual(v, g, h)

    def recip(self) -> Dual:
        r = self.v.recip()
        r2 = r.sqr()
        return self._chain(r, -r2, None if self.h is None else r2 * r * 2.0)

    def __truediv__(self, o: Dual | float) -> Dual:
        if isinstance(o, Dual):
            return self * o.recip()
        return Dual(self.v / o, None if self.g is None else self.g / o, None if self.h is None else self.h / o)

    def sqr(self) -> Dual:
        two = Interval(np.full(self.v.shape, 2.0))
        return self._chain(self.v.sqr(), self.v * 2.0, two)

    def sqrt(self) -> Dual:
        r = self.v.sqrt()
        ir = (r * 2.0).recip()
        return self._chain(r, ir, None if self.h is None else -(ir.sqr() * ir * 2.0))

    def hull(self, o: Dual) -> Dual:
        g = None if self.g is None or o.g is None else self.g.hull(o.g)
        h = None if self.h is None or o.h is None else self.h.hull(o.h)
        return Dual(self.v.hull(o.v), g, h)

    def where(self, mask: NDArray, o: Dual) -> Dual:
        """Rows ``mask`` (n,) of ``self``, the others of ``o``."""
        def pick(a: Interval, b: Interval, k: int) -> Interval:
            mk = mask[(...,) + (None,) * k]
            return Interval(np.where(mk, a.lo, b.lo), np.where(mk, a.hi, b.hi))

        v = pick(self.v, o.v, 0)
        if self.g is None or o.g is None:
            return Dual(v, None)
        h = None if self.h is None or o.h is None else pick(self.h, o.h, 2)
        return Dual(v, pick(self.g, o.g, 1), h)

    def with_value(self, v: Interval) -> Dual:
        """The same derivatives with another value enclosure (a tighter one of the same function)."""
        return Dual(v, self.g, self.h)

    def series(self, coeffs: list[Interval], rem: float) -> Dual:
        """``sum_k a_k x^k + R(x)`` for ``0 <= x <= 1``: an alternating series whose terms (and those of its
        first two derivatives) decrease, so ``|R| <= rem x^K``, ``|R'| <= K rem x^(K-1)`` and
        ``|R''| <= K (K - 1) rem x^(K-2)`` (K = len(coeffs)) bound the truncation."""
        out = Dual(coeffs[-1] + Interval(np.zeros(self.v.shape)), None)
        for a in coeffs[-2::-1]:
            out = out * self + a
        K = len(coeffs)
        xh = np.maximum(self.v.hi, 0.0)

        def bound(c: float) -> Interval:
            b = np.nextafter(c, _INF) * 1.0000001
            return Interval(-b, b)

        rest = self._chain(bound(rem * xh ** K), bound(K * rem * xh ** (K - 1)),
                           bound(K * (K - 1) * rem * xh ** (K - 2)))
        if self.g is None:
            return Dual(out.v + rest.v, None)
        return rest + out


def outer(a: Interval, b: Interval) -> Interval:
    """``a_j b_k`` (..., m, m) of interval vectors (..., m)."""
    return a[..., :, None] * b[..., None, :]


def interval_sum(x: Interval, axis: int | tuple[int, ...]) -> Interval:
    """A rigorous sum over ``axis``: numpy's float sums padded by ``1.01 n u sum|x|`` (u = 2^-53, n terms)."""
    n = int(np.prod([x.shape[a] for a in np.atleast_1d(axis)]))
    with np.errstate(invalid="ignore"):
        lo, hi = np.sum(x.lo, axis=axis), np.sum(x.hi, axis=axis)
        pad = 1.01 * n * 2.0 ** -53 * np.sum(np.abs(x.lo) + np.abs(x.hi), axis=axis) + n * 1e-300
    return Interval(np.nextafter(lo - pad, -_INF), np.nextafter(hi + pad, _INF))


def quadratic_enclosure(H: Interval, d: Interval) -> Interval:
    """``(1/2) d^T H_i d`` (..., k) for Hessians ``H`` (..., k, N, N) and offsets ``d`` (..., N): the
    second-order Taylor remainder ``F(c + d) - F(c) - DF(c) d`` for ``H`` enclosing D²F on the segment."""
    D = outer(d, d)
    N = d.shape[-1]
    idx = np.arange(N)
    sq = d.sqr()
    D.lo[..., idx, idx], D.hi[..., idx, idx] = sq.lo, sq.hi
    return interval_sum(H * D[..., None, :, :], axis=(-1, -2)) * 0.5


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

    def generators(self) -> tuple[NDArray, NDArray]:
        """The columns ``[C B]`` (n, N, p + N) and their half sides (n, p + N): ``x - centre = G rc``."""
        return (np.concatenate([self.C, self.B], axis=-1),
                0.5 * np.concatenate([self.r0.width(), self.r.width()], axis=-1))

    def split(self, scale: NDArray, score: NDArray | None = None) -> Doubleton:
        """Each set halved along one generator: the one of largest ``score`` (n, p + N) if given, else the
        widest (a column of C or B times its side of r0 or r, measured in units ``scale`` (N,)); returns 2n
        sets (the halves of row i at i and n + i)."""
        if score is None:
            G, sides = self.generators()
            score = np.max(np.abs(G / scale[None, :, None]), axis=1) * sides
        k = np.argmax(score, axis=1)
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


def lohner_step(sets: Doubleton, value: Interval, jac: Interval, extra: Interval | None = None,
                scale: NDArray | None = None) -> Doubleton:
    """The images of ``sets`` under a map with ``value`` (n, N) an enclosure of F at the exact centres
    ``m + C mid(r0) + B mid(r)`` (see :meth:`centres`) and ``jac`` (n, N, N) of DF over the hulls.

    ``F(x) = F(c) + J (x - c)`` with ``J`` in ``jac`` (the mean-value theorem row by row, or Lebourg's
    for a Lipschitz F whose Clarke Jacobian ``jac`` encloses) and ``x - c = C r0c + B rc`` (``r0c``,
    ``rc`` the centred boxes); so ``F(x) ∈ y0 + C' r0c + B' r'`` with ``y0 = mid(value)``,
    ``C' = mid(jac C)``, ``B'`` = Q of ``mid(jac B)`` (columns by decreasing size) and
    ``r' ⊇ [B'⁻¹] ((jac B) rc + (value - y0) + (jac C - C') r0c + extra)``.

    Second order: with ``jac`` an enclosure of DF at the centres only and ``extra`` (n, N) one of the
    Taylor remainder ``F(x) - F(c) - DF(c) (x - c)`` over the sets (:func:`quadratic_enclosure`), the
    same construction encloses the images (the error part then grows by the curvature, not by the
    spread of DF over the set).

    ``scale`` (N,): the coordinates' units (their powers of two, so that scaling is exact): the QR is taken of
    ``S⁻¹ mid(jac B)`` and ``B' = S Q`` (orthogonal in the scaled coordinates: a set millimetres wide in
    translation is not rotated into radians of direction).
    """
    r0c, rc = sets.r0 - sets.r0.mid(), sets.r - sets.r.mid()
    N = sets.B.shape[-1]
    S = np.ones(N) if scale is None else np.exp2(np.round(np.log2(np.asarray(scale, dtype=float))))
    JC = matmul(jac, sets.C)
    Cn = JC.mid()
    JB = matmul(jac, sets.B)
    A = JB.mid() * np.maximum(rc.mag(), 1e-300)[:, None, :] / S[None, :, None]
    order = np.argsort(-np.linalg.norm(A, axis=1), axis=-1)
    A = np.take_along_axis(A, order[:, None, :], axis=-1)
    Q = np.linalg.qr(A)[0]
    Q = np.where(np.isfinite(Q).all(axis=(-1, -2), keepdims=True), Q, np.eye(Q.shape[-1]))
    Qi = inverse_enclosure(Q)
    Q, Qi = Q * S[None, :, None], Interval(Qi.lo / S[None, None, :], Qi.hi / S[None, None, :])  # exact: powers of 2
    y0 = value.mid()
    rest = (value - y0) + matvec(JC - Cn, r0c)
    if extra is not None:
        rest = rest + extra
    r_new = matvec(matmul(Qi, JB), rc) + matvec(Qi, rest)
    return Doubleton(y0, Cn, r0c, Q, r_new)


def centres(sets: Doubleton) -> Interval:
    """An enclosure (n, N) of the exact centres ``m + C mid(r0) + B mid(r)``."""
    return matvec(sets.C, Interval(sets.r0.mid())) + matvec(sets.B, Interval(sets.r.mid())) + sets.m



"""One tick of the ideal DP loop over boxes of windows, with its derivatives (docs/theory/robust.md).

The map F and its chart are those of :mod:`bvs_theory.certificates.trajectory`; here they are evaluated
in the interval and forward-mode arithmetic of :mod:`bvs_theory.certificates.sets`:

* :func:`errors_enclosure`: the errors e (px, deg) at chart states, on the stored rig or on a rig whose
  parameters are intervals (a box of rigs) or :class:`~bvs_theory.certificates.sets.Dual` variables;
* :func:`saturate_enclosure`: the law's saturation, branch by branch (the hull of both branches where a
  box straddles the switch: then only first derivatives are meaningful);
* :func:`step_enclosure`: the step ``Phi``; the rotation by exact alternating series in theta² with
  remainders (value, first and second derivatives);
* :func:`tick_jet`: F over boxes with its Jacobian and (second order) its Hessian; the errors' value may be
  tightened by the mean-value form about the box's centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bvs_theory.certificates.problem import MARGIN_PX, Problem
from bvs_theory.certificates.sets import Dual, Interval, const, outer
from bvs_theory.vision.features import DEGENERATE_PX

__all__ = ["LoopModel", "TickJet", "angle_enclosure", "errors_enclosure", "saturate_enclosure", "step_enclosure",
           "tick_enclosure", "tick_jet"]

_INF = np.inf
_DEG = const(180.0 / math.pi, 2)
_RAD = const(math.pi / 180.0, 2)
_ANGLE_PAD_DEG = 1e-9  # atan2's last digits, degrees(), and the float (cos, sin) of the goal's angle
_TERMS = 5
# The forms through the goal over a box of rigs cut the segment from the goal into pieces of at most these chart
# extents (mm, mm, mm, w, w), between 2 and _MAX_SEGMENTS of them
_SEGMENT_SCALE = (5.0, 5.0, 5.0, 0.02, 0.02)
_MAX_SEGMENTS = 16



@dataclass(frozen=True, eq=False)
class LoopModel:
    """The constants of the ideal loop (floats of the stored rig, entering as points or ulp intervals).

    ``p_star`` (3,) m and ``M`` (3, 3) (columns d*, a, b) the chart; ``Minv`` its inverse (Interval);
    ``ell`` the marker distance (m, Interval); ``cams`` per camera ``(R_wc, t_wc_m, ax, ay, u0, v0,
    width, height)``; ``s_star`` (6,) the goal's features; ``gain`` (5,) Interval ``-T K_i S_i``;
    ``cap_mm``, ``cap_deg`` the saturation's per-tick limits (Interval); ``L`` ticks; ``prob`` the problem;
    ``rig``: None (the stored rig, ``cams``), or a :class:`~bvs_theory.certificates.rigbox.RigBox`: its
    parameters are then the last coordinates of the state and the errors are taken against the goal's
    features on the same rig (:func:`errors_enclosure`).
    """

    p_star: NDArray
    M: NDArray
    Minv: Interval
    ell: Interval
    cams: tuple
    s_star: NDArray
    gain: Interval
    cap_mm: Interval
    cap_deg: Interval
    L: int
    signs: NDArray
    prob: Problem
    rig: Any = None


def _coeffs(offset: int) -> tuple[list[Interval], float]:
    """Coefficients of ``sum_k (-1)^k x^k / (2k + offset)!`` (x = theta²) and the next one's size."""
    a = [Fraction((-1) ** k, math.factorial(2 * k + offset)) for k in range(_TERMS)]
    return [const(float(c), 1) for c in a], float(Fraction(1, math.factorial(2 * _TERMS + offset))) * (1 + 1e-12)


_COS, _SINC, _VERS = _coeffs(0), _coeffs(1), _coeffs(2)  # cos t, sin t / t, (1 - cos t) / t²


def _lin(row: Any, v: list[Dual], c: float = 0.0) -> Dual:
    """``sum_k row[k] v[k] + c`` (``row`` entries floats, Intervals or Duals)."""
    out = v[0] * row[0] + c
    for k in range(1, len(v)):
        out = out + v[k] * row[k]
    return out


def angle_enclosure(x: Dual, y: Dual) -> Dual:
    """``atan2(y, x)`` in degrees for ``x > 0`` (rows where ``x`` may be <= 0 get ``[-180, 180]``): the value
    from the box's corners (atan2 is monotone in each argument on the half plane), the derivatives
    ``(x dy - y dx) / r²`` and their derivative."""
    r2 = x.sqr() + y.sqr()
    with np.errstate(all="ignore"):
        corners = np.stack([np.arctan2(yy, xx) for yy in (y.v.lo, y.v.hi) for xx in (x.v.lo, x.v.hi)])
    pad = _ANGLE_PAD_DEG
    val = Interval(np.degrees(corners.min(axis=0)) - pad, np.degrees(corners.max(axis=0)) + pad)
    val = Interval(np.where(x.v.lo > 0, val.lo, -180.0), np.where(x.v.lo > 0, val.hi, 180.0))
    if x.g is None or y.g is None:
        return Dual(val, None)
    ir2 = r2.v.recip()
    f = y.g * x.v[..., None] - x.g * y.v[..., None]
    grad = f * (ir2 * _DEG)[..., None]
    hess = None
    if x.h is not None and y.h is not None:
        df = outer(y.g, x.g) - outer(x.g, y.g) + y.h * x.v[..., None, None] - x.h * y.v[..., None, None]
        hess = (df * ir2[..., None, None] - outer(f, r2.g) * ir2.sqr()[..., None, None]) * _DEG
    return Dual(val, grad, hess)


def errors_enclosure(model: LoopModel, xi: list[Dual], theta: Interval | None = None, *, first: int | None = None,
                     m: int = 0, order: int = 1) -> tuple[list[Dual], NDArray]:
    """The errors e (5 Duals, px and deg) at chart states ``xi`` and whether they are proven visible.

    On the stored rig: u1, u2, v1 less the goal's float features and the angles relative to the goal's. On a
    box of rigs (``model.rig``, a :class:`~bvs_theory.certificates.rigbox.RigBox`; ``theta`` (..., p) the
    rigs, default the whole box; ``first``: the rig parameters are the variables ``first..first + p`` of ``m``,
    of ``order``): ``e = s(xi; theta) - s(0; theta)``, the goal's features taught on the same rig, its
    derivatives those of the difference and its value the meet of the difference and of the mean-value form
    through the goal ``sum_k [De(hull(t_k xi, t_(k+1) xi))] xi / K`` over K pieces of the segment from the goal
    (e vanishes at the goal on every rig; left out where a piece is not proven visible); with the rig
    parameters as variables their derivatives likewise met with ``sum_k [d²s/dxi dtheta](piece k) xi / K``
    (de/dtheta vanishes at the goal too).
    """
    if model.rig is None:
        return _errors(model, xi, model.cams)
    theta = model.rig.box if theta is None else theta
    cams = model.rig.cameras(theta, first, m, order)
    e, ok = _errors(model, xi, cams)
    shape = np.broadcast_shapes(xi[0].v.shape, theta.shape[:-1])
    zero = Interval(np.zeros(shape))
    e0, ok0 = _errors(model, [Dual(zero, None)] * 5, cams)
    p = model.rig.p
    tighten = first is not None and order >= 1
    # s over the pieces hull(t_k xi, t_(k+1) xi) x theta of the segment from the goal: its xi-gradient (the
    # value through the goal, e(xi) = int_0^1 De(t xi) xi dt) and, with the rig parameters as variables, its
    # mixed second derivatives (de/dtheta through the goal likewise: it vanishes at xi = 0 on every rig)
    mh = 5 + p if tighten else 5
    boxed = model.rig.cameras(theta, 5, mh, 2) if tighten else cams if first is None else model.rig.cameras(theta)
    goal, grads = [zero] * 5, [[zero] * p for _ in range(5)]
    okh = np.ones(shape, dtype=bool)
    far = max(float(np.max(x.v.mag())) / scale for x, scale in zip(xi, _SEGMENT_SCALE, strict=True))
    segments = int(min(max(math.ceil(far), 2), _MAX_SEGMENTS)) if math.isfinite(far) else _MAX_SEGMENTS
    t = np.linspace(0.0, 1.0, segments + 1)
    for k in range(segments):
        piece = [Dual.var((x.v * float(t[k])).hull(x.v * float(t[k + 1])), j, mh, 2 if tighten else 1)
                 for j, x in enumerate(xi)]
        eh, ok_k = _errors(model, piece, boxed)
        okh &= ok_k
        for i in range(5):
            for j in range(5):
                goal[i] = goal[i] + eh[i].g[..., j] * (xi[j].v / float(segments))
                for q in range(p if tighten else 0):
                    grads[i][q] = grads[i][q] + eh[i].h[..., j, 5 + q] * (xi[j].v / float(segments))
    out = []
    for i in range(5):
        d = e[i] - e0[i]
        d = d.with_value(_intersect(d.v, _where(okh, goal[i])))
        if tighten and d.g is not None:
            glo, ghi = np.array(d.g.lo, copy=True), np.array(d.g.hi, copy=True)
            for q in range(p):
                meet = _intersect(Interval(glo[..., first + q], ghi[..., first + q]), _where(okh, grads[i][q]))
                glo[..., first + q], ghi[..., first + q] = meet.lo, meet.hi
            d = Dual(d.v, Interval(glo, ghi), d.h)
        out.append(d)
    return out, ok & ok0


def _where(ok: NDArray, x: Interval) -> Interval:
    """``x`` where ``ok``, the whole line elsewhere."""
    return Interval(np.where(ok, x.lo, -_INF), np.where(ok, x.hi, _INF))


def _to_camera(Rw: Any) -> Any:
    """``v -> R_wc^T v`` for ``R_wc`` a 3 x 3 of floats or Intervals, or a pair ``(R0, P)`` (``R_wc = R0 P``: floats
    R0, Intervals P), applied as ``P^T (R0^T v)`` (the float rotation first, so that P's widths meet the
    camera-frame vector)."""
    if isinstance(Rw, tuple):
        R0, P = Rw
        c0 = [[float(R0[k][m]) for k in range(3)] for m in range(3)]
        cp = [[P[k][m] for k in range(3)] for m in range(3)]
        return lambda v: [_lin(cp[m], [_lin(c0[j], v) for j in range(3)]) for m in range(3)]
    cols = [[Rw[k][m] for k in range(3)] for m in range(3)]
    return lambda v: [_lin(cols[m], v) for m in range(3)]


def _errors(model: LoopModel, xi: list[Dual], cams: tuple) -> tuple[list[Dual], NDArray]:
    """The errors against the goal's float features (:func:`errors_enclosure`)."""
    p1 = [xi[j] / 1000.0 + float(model.p_star[j]) for j in range(3)]
    nt = [xi[3] * float(model.M[j, 1]) + xi[4] * float(model.M[j, 2]) + float(model.M[j, 0]) for j in range(3)]
    inv_norm = (xi[3].sqr() + xi[4].sqr() + 1.0).sqrt().recip()
    p2 = [p1[j] + (nt[j] * inv_norm) * model.ell for j in range(3)]
    ok = np.ones(xi[0].v.shape, dtype=bool)
    e: list[Dual] = [xi[0]] * 5
    slots = ((0, 2, 3, 0, 1, 2), (1, None, 4, 3, None, 5))  # (e slots u, v, th; s* indices u, v, th)
    for (Rw, t, ax, ay, u0, v0, W, H), (eu, ev, eth, su, _sv, sth) in zip(cams, slots, strict=True):
        to_camera = _to_camera(Rw)
        cam = []
        for P in (p1, p2):
            dP = [P[j] - t[j] for j in range(3)]
            Xc, Yc, Zc = to_camera(dP)
            iz = Zc.recip()
            u, v = (Xc * iz) * ax + u0, (Yc * iz) * ay + v0
            ok &= (Zc.v.lo > 0) & u.v.within(MARGIN_PX, W - MARGIN_PX) & v.v.within(MARGIN_PX, H - MARGIN_PX)
            cam.append((Xc, Yc, Zc, u, v))
        X1, Y1, Z1, u1, v1 = cam[0]
        e[eu] = u1 - float(model.s_star[su])
        if ev is not None:
            e[ev] = v1 - float(model.s_star[1])
        # The segment's image direction without the cancellation of u(p2) - u(p1): with nc = R_wc^T n,
        # (du, dv) = l / (Z1 Z2) (ax (ncx Z1 - X1 ncz), ay (ncy Z1 - Y1 ncz)) and l / (Z1 Z2) > 0 in front
        # of the camera, so th = atan2 of the bracket (any positive multiple of n will do).
        nc = to_camera(nt)
        du = (nc[0] * Z1 - X1 * nc[2]) * ax
        dv = (nc[1] * Z1 - Y1 * nc[2]) * ay
        # the segment's squared length in px, also as (l / (Z1 Z2))² (du² + dv²) (no cancellation over rigs)
        seg = (cam[1][3] - u1).sqr() + (cam[1][4] - v1).sqr()
        seg_lo = np.maximum(seg.v.lo, ((du.v.sqr() + dv.v.sqr()) * (model.ell / (Z1.v * cam[1][2].v)).sqr()).lo)
        th = math.radians(float(model.s_star[sth]))
        c, s = math.cos(th), math.sin(th)
        x, y = du * c + dv * s, dv * c - du * s  # the segment rotated by -th*: angle error = atan2(y, x)
        ok &= (x.v.lo > 0) & (seg_lo >= DEGENERATE_PX**2)
        e[eth] = angle_enclosure(x, y)
    return e, ok


def saturate_enclosure(v: list[Dual], cap: Interval) -> tuple[list[Dual], NDArray]:
    """``v min(1, cap / |v|)``: the identity, the scaled branch, or (straddling rows) their hull; and
    ``smooth`` (n,): one branch holds on the whole box (the Hessians are then those of the map)."""
    r2 = v[0].sqr()
    for x in v[1:]:
        r2 = r2 + x.sqr()
    r = r2.v.sqrt()
    below, above = r.hi <= cap.lo, r.lo > cap.hi
    c2 = max(np.nextafter(float(cap.lo) * float(cap.lo), -_INF), 0.0)
    r2c = r2.with_value(Interval(np.maximum(r2.v.lo, c2), np.maximum(r2.v.hi, c2)))  # branch 2: |v| >= cap
    scale = r2c.sqrt().recip() * cap
    out = [x * scale for x in v]
    if above.any():
        with np.errstate(all="ignore"):  # rows outside the cone (their w_1 spans 0) are left out below
            turned, cone = _saturated_in_cone(v, cap)
        out = [_meet(z, y).where(above & cone, y) for y, z in zip(out, turned, strict=True)]
    return [x.where(below, y.where(above, x.hull(y))) for x, y in zip(v, out, strict=True)], below | above


def _meet(a: Dual, b: Dual) -> Dual:
    """The intersection of two enclosures of the same function's value and derivatives."""
    def both(x: Interval | None, y: Interval | None) -> Interval | None:
        return y if x is None else x if y is None else _intersect(x, y)

    g = both(a.g, b.g)
    return Dual(_intersect(a.v, b.v), g, None if g is None else both(a.h, b.h))


def _saturated_in_cone(v: list[Dual], cap: Interval) -> tuple[list[Dual], NDArray]:
    """The scaled branch ``cap v / |v|`` through a reflection ``H`` taking each box's central direction to the
    first axis: ``w = H v``, ``cap v / |v| = H cap (1, t) / sqrt(1 + |t|²)`` with ``t = w_(2..) / w_1``; and
    ``cone`` (n,): ``w_1 > 0`` on the box, where this holds (:func:`saturate_enclosure` meets it with the product
    form: the gradients of ``v`` over a box enter ``H v`` as intervals, so at first order either may be the
    tighter).

    The same function as ``v cap / |v|``, enclosed without its dependency: along the box's direction the
    curvature of ``v`` enters only through ``t``, multiplied by the box's angular spread, where the product
    rule applied to ``v * (cap / |v|)`` adds the radial curvatures of both factors that cancel exactly. ``H =
    I - 2 h hᵀ / (hᵀ h)`` is orthogonal and symmetric for any float ``h``; its entries enter as intervals
    enclosing the exact ones, in both directions.
    """
    k = len(v)
    c = np.stack([x.v.mid() for x in v], -1)
    norm = np.linalg.norm(c, axis=-1, keepdims=True)
    u = np.divide(c, norm, out=np.zeros_like(c), where=norm > 0)
    h = u - np.eye(k)[0]
    hI = [Interval(h[..., i]) for i in range(k)]
    hh = hI[0].sqr()
    for x in hI[1:]:
        hh = hh + x.sqr()
    f = hh.recip() * 2.0
    flat = np.sum(h * h, axis=-1) < 1e-12  # the direction is the first axis already: H = I (the factor 0)
    f = Interval(np.where(flat, 0.0, f.lo), np.where(flat, 0.0, f.hi))
    H = [[(hI[i] * hI[j] * f) * -1.0 + (1.0 if i == j else 0.0) for j in range(k)] for i in range(k)]
    w = [_lin(H[i], v) for i in range(k)]
    cone = w[0].v.lo > 0
    iw = w[0].recip()
    t = [x * iw for x in w[1:]]
    n2 = t[0].sqr() + 1.0
    for x in t[1:]:
        n2 = n2 + x.sqr()
    head = n2.sqrt().recip() * cap
    local = [head] + [x * head for x in t]
    return [_lin(H[i], local) for i in range(k)], cone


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


@dataclass(frozen=True, eq=False)
class TickJet:
    """F over ``n`` boxes of windows (N = 5 (L+1)): ``value`` (n, N); ``jac`` (n, N, N) (Clarke, None at
    order 0); ``hess`` (n, 5, N, N) of the first five rows (the others are shifts; None below order 2,
    meaningful on ``smooth`` rows only); ``errors`` (n, 5) the errors at ``xi_{k-L}`` (px, deg);
    ``visible``, ``stepped``, ``smooth`` (n,) as in :func:`tick_jet`."""

    value: Interval
    jac: Interval | None
    hess: Interval | None
    errors: Interval
    visible: NDArray
    stepped: NDArray
    smooth: NDArray


def _intersect(a: Interval, b: Interval) -> Interval:
    lo, hi = np.maximum(a.lo, b.lo), np.minimum(a.hi, b.hi)
    ok = lo <= hi
    return Interval(np.where(ok, lo, b.lo), np.where(ok, hi, b.hi))


def _jet(model: LoopModel, x: Interval, order: int, path: bool, centre: Interval | None,
         centre_errors: Interval | None, rig_variables: bool) -> TickJet:
    """:func:`tick_jet` with the rig parameters as variables (``rig_variables``) or as interval constants."""
    L, n = model.L, x.shape[0]
    N = 5 * (L + 1)
    p = 0 if model.rig is None else model.rig.p
    first = 10 if L else 5  # the variables: xi_k (0-4), xi_{k-L} (5-9 when L > 0), then the rig parameters
    q = p if rig_variables else 0
    m = first + q if order else 0
    cols = np.r_[0:5, 5 * L:5 * L + 5, N:N + q] if L else np.r_[0:5, N:N + q]  # variable -> coordinate
    old = [Dual.var(x[:, 5 * L + j], (5 if L else 0) + j, m, order) for j in range(5)]
    theta = x[:, N:] if p else None
    e, visible = errors_enclosure(model, old, theta, first=first if (q and order) else None, m=m, order=order)
    if centre_errors is not None and order:
        for i in range(5):
            mv = centre_errors[:, i]
            for v, col in enumerate(cols[5:] if L else cols):
                mv = mv + e[i].g[:, v + (5 if L else 0)] * (x[:, col] - centre[:, col])
            e[i] = e[i].with_value(_intersect(e[i].v, mv))
    law = [e[i] * model.gain[i] for i in range(5)]
    d_t, sm_t = saturate_enclosure(law[:3], model.cap_mm)
    d_r, sm_r = saturate_enclosure(law[3:], model.cap_deg)
    delta = d_t + d_r
    if path:
        delta = [d * Interval(0.0, 1.0) for d in delta]
    now = [Dual.var(x[:, j], j, m, order) for j in range(5)] if L else old
    nxt, stepped = step_enclosure(model, now, delta)
    y = Interval(np.concatenate([np.stack([v.v.lo for v in nxt], -1), x.lo[:, :N - 5], x.lo[:, N:]], -1),
                 np.concatenate([np.stack([v.v.hi for v in nxt], -1), x.hi[:, :N - 5], x.hi[:, N:]], -1))
    errs = Interval(np.stack([v.v.lo for v in e], -1), np.stack([v.v.hi for v in e], -1))
    smooth = sm_t & sm_r
    if not order:
        return TickJet(y, None, None, errs, visible, stepped, smooth)
    Nz = N + p
    lo, hi = np.zeros((n, Nz, Nz)), np.zeros((n, Nz, Nz))
    glo, ghi = np.stack([v.g.lo for v in nxt], 1), np.stack([v.g.hi for v in nxt], 1)  # (n, 5, m)
    lo[:, :5, cols], hi[:, :5, cols] = glo, ghi
    idx = np.arange(N - 5)
    lo[:, 5 + idx, idx] = hi[:, 5 + idx, idx] = 1.0
    idx = np.arange(N, Nz)
    lo[:, idx, idx] = hi[:, idx, idx] = 1.0
    hess = None
    if order >= 2:
        hlo, hhi = np.zeros((n, 5, Nz, Nz)), np.zeros((n, 5, Nz, Nz))
        ix = np.ix_(cols, cols)
        for i, v in enumerate(nxt):
            hlo[(slice(None), i) + ix], hhi[(slice(None), i) + ix] = v.h.lo, v.h.hi
        hess = Interval(hlo, hhi)
    return TickJet(y, Interval(lo, hi), hess, errs, visible, stepped, smooth)


def tick_jet(model: LoopModel, x: Interval, order: int = 1, *, path: bool = False, centre: Interval | None = None,
             centre_errors: Interval | None = None) -> TickJet:
    """Enclosures of one tick F over boxes ``x`` (n, N + p) of windows, to ``order`` (0, 1 or 2).

    ``N = 5 (L + 1)``; on a box of rigs (``model.rig``) the last ``p`` coordinates are the rig parameters,
    constants of the map (F leaves them unchanged). ``visible`` (n,): the features at ``xi_{k-L}`` proven
    visible; ``stepped`` (n,): the step in the series' range and the result in the chart's hemisphere;
    ``smooth`` (n,): no saturation switch in the box. ``path``: the steps are scaled by ``[0, 1]`` (an
    enclosure of the whole step's path instead of its end). ``centre`` (n, N + p) and ``centre_errors`` (n, 5):
    boxes inside ``x`` and the errors over them; the errors over ``x`` are then also enclosed by the
    mean-value form ``e(c) + [De(x)] (x - c)`` (needs ``order >= 1``).

    On a box of rigs at order 2 (``centre`` needed) the Hessian is that of the window coordinates with the rig
    parameters at the centre's (``F(x, theta_c) - F(c)`` to second order, ``smooth`` for that map), while
    ``value`` and ``jac`` (the rig parameters' columns included) hold over the whole box: the start
    certificate takes ``F(x, theta) - F(x, theta_c)`` by the mean-value form in theta.
    """
    if model.rig is None or order < 2:
        return _jet(model, x, order, path, centre, centre_errors, True)
    if centre is None:
        raise ValueError("tick_jet: order 2 over a box of rigs needs the centre")
    N = 5 * (model.L + 1)
    whole = _jet(model, x, 1, path, centre, centre_errors, True)
    fixed = Interval(np.concatenate([x.lo[:, :N], centre.lo[:, N:]], -1),
                     np.concatenate([x.hi[:, :N], centre.hi[:, N:]], -1))
    at_centre = _jet(model, fixed, 2, path, centre, centre_errors, False)
    Nz = x.shape[1]
    hlo, hhi = np.zeros(at_centre.hess.shape[:2] + (Nz, Nz)), np.zeros(at_centre.hess.shape[:2] + (Nz, Nz))
    hlo[..., :N, :N], hhi[..., :N, :N] = at_centre.hess.lo[..., :N, :N], at_centre.hess.hi[..., :N, :N]
    return TickJet(whole.value, whole.jac, Interval(hlo, hhi), whole.errors, whole.visible & at_centre.visible,
                   whole.stepped & at_centre.stepped, at_centre.smooth)


def tick_enclosure(model: LoopModel, x: Interval, grad: bool = True, path: bool = False
                   ) -> tuple[Interval, Interval | None, NDArray, NDArray]:
    """Enclosures of one tick F over boxes ``x`` (n, 5(L+1)) of windows: the values (n, N), the (Clarke)
    Jacobian (n, N, N) (None without ``grad``), ``visible`` and ``stepped`` (n,) (:func:`tick_jet`)."""
    t = tick_jet(model, x, 1 if grad else 0, path=path)
    return t.value, t.jac, t.visible, t.stepped

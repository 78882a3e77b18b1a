"""Proved from a start: "reach, then contract" for the ideal Cartesian DP loop (docs/theory/robust.md).

The loop with latency L is a map F on ``x_k = (xi_k, xi_{k-1}, ..., xi_{k-L})`` in R^{5(L+1)}:
``xi_{k+1} = Phi(xi_k, sigma(-T K S e(xi_{k-L})))``, ``sigma`` the law's saturation
(:func:`bvs_theory.control.base.saturate`: translation and rotation scaled separately),
``Phi(xi, delta) = chart(p1 + dp, exp([w]x) n)``, ``w = (rot X, 0, rot Z)`` in rad. The chart is the
gnomonic one about the goal's line direction d* (as :func:`bvs_theory.certificates.intervals.chart`):
``xi = (dp [mm] (3), w (2))``, ``p1 = p* + dp / 1000``, ``n ∝ M (1, w1, w2)``, ``M = [d*, a, b]``; the
inverse uses an interval enclosure of ``M⁻¹``, so chart and inverse are exact inverses. A start at rest
is ``x_0 = (xi_0, ..., xi_0)``; a start box is ``{Phi(xi_0, delta)}`` for the steps ``delta`` with
``|dp_i| <= box_mm`` and ``|rot X|, |rot Z| <= box_deg`` (the law's own step axes at the start).

:func:`certify_start` encloses ``F^k(X_0)`` rigorously (:mod:`bvs_theory.certificates.sets`: outward
rounding, interval derivatives, Lohner doubletons, splitting) until every set *lands*: the windows of
ticks ``K - L, ..., K`` and the L steps between them lie in a chart box ``C`` proven inside the verified
core Omega_c* of :func:`bvs_theory.certificates.contraction.certify` — ``C`` is connected, contains the
goal and ``||D e||∞ <= c*`` holds on all of it (an interval enclosure), so it lies in the connected
component of the goal of ``{||D e||∞ <= c*}``, which is Omega_c*. From there the core theorem
(docs/theory/certificate.md) takes over: its induction needs the errors of ``2L + 1`` consecutive ticks
and the L previous steps' paths in Omega_c*, which landing provides. Every enclosure before landing must be
proven visible (markers in front of and inside both images with :data:`MARGIN_PX`, the angle errors
within ±90°, the step small enough for the rotation series); otherwise the start is not proved.

Ideal execution, no noise, no joint limits; the stored float rig (no uncertainty yet).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvs_theory.certificates.contraction import Certificate, certificate_key, certify, ticks_bound
from bvs_theory.certificates.problem import MARGIN_PX, Problem, make_problem
from bvs_theory.certificates.sets import Doubleton, Dual, Interval, centres, const, inverse_enclosure, lohner_step
from bvs_theory.config import Config, ConfigError
from bvs_theory.control.base import saturate
from bvs_theory.core.geometry import pose_mm_deg_to_position_rotation, rotation_from_vector
from bvs_theory.vision.features import DEGENERATE_PX, feature_error5, features

__all__ = ["LoopModel", "CoreBox", "FloatRun", "StartCertificate", "UNCERTAINTY_KEYS", "loop_model", "core_box",
           "tick_enclosure", "float_loop", "chart_point", "certify_start"]

#: The rig-uncertainty half-widths a start certificate reports (all zero: the nominal rig).
UNCERTAINTY_KEYS = ("misalignment_deg", "centre_mm", "focal_pct", "principal_px", "marker_mm")

_DEG = const(180.0 / math.pi, 2)
_RAD = const(math.pi / 180.0, 2)
_ANGLE_PAD_DEG = 1e-9  # atan2's last digits, degrees(), and the float (cos, sin) of the goal's angle
_TERMS = 5


def _coeffs(offset: int) -> tuple[list[Interval], float]:
    """Coefficients of ``sum_k (-1)^k x^k / (2k + offset)!`` (x = theta²) and the next one's size."""
    a = [Fraction((-1) ** k, math.factorial(2 * k + offset)) for k in range(_TERMS)]
    return [const(float(c), 1) for c in a], float(Fraction(1, math.factorial(2 * _TERMS + offset))) * (1 + 1e-12)


_COS, _SINC, _VERS = _coeffs(0), _coeffs(1), _coeffs(2)  # cos t, sin t / t, (1 - cos t) / t²


@dataclass(frozen=True, eq=False)
class LoopModel:
    """The constants of the ideal loop (floats of the stored rig, entering as points or ulp intervals).

    ``p_star`` (3,) m and ``M`` (3, 3) (columns d*, a, b) the chart; ``Minv`` its inverse (Interval);
    ``ell`` the marker distance (m, Interval); ``cams`` per camera ``(R_wc, t_wc_m, ax, ay, u0, v0,
    width, height)``; ``s_star`` (6,) the goal's features; ``gain`` (5,) Interval ``-T K_i S_i``;
    ``cap_mm``, ``cap_deg`` the saturation's per-tick limits (Interval); ``L`` ticks; ``prob`` the problem.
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


def loop_model(prob: Problem, signs: ArrayLike | None = None) -> LoopModel:
    """The loop of ``prob`` with the law's signs S (default: the probed ones, ``prob.signs``)."""
    d = prob.goal.d
    a = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    M = np.column_stack([d, a, np.cross(d, a)])
    Minv = inverse_enclosure(M)  # M is orthogonal up to rounding: M⁻¹ is Mᵀ plus a rigorous pad
    off = Interval(prob.off)
    ell = (off.sqr()[0] + off.sqr()[1] + off.sqr()[2]).sqrt()
    cams = tuple((np.asarray(c.R_wc), np.asarray(c.t_wc_m), c.intrinsics.ax_px, c.intrinsics.ay_px,
                  c.intrinsics.u0_px, c.intrinsics.v0_px, c.intrinsics.width_px, c.intrinsics.height_px)
                 for c in prob.rig.cameras)
    S = np.asarray(prob.signs if signs is None else signs, dtype=float)
    gain = Interval(-prob.gain * S) * prob.T
    T = Interval(prob.T)
    return LoopModel(prob.goal.p_m, M, Minv, ell, cams, prob.goal.s, gain, T * prob.speed, T * prob.rate, prob.L, S,
                     prob)


def _lin(row: NDArray, v: list[Dual], c: float = 0.0) -> Dual:
    out = v[0] * float(row[0]) + c
    for k in range(1, len(v)):
        out = out + v[k] * float(row[k])
    return out


def _errors(model: LoopModel, xi: list[Dual]) -> tuple[list[Dual], NDArray]:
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
        val = Interval(np.degrees(corners.min(axis=0)) - _ANGLE_PAD_DEG, np.degrees(corners.max(axis=0)) + _ANGLE_PAD_DEG)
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


def _step(model: LoopModel, xi: list[Dual], delta: list[Dual]) -> tuple[list[Dual], NDArray]:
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
    e, visible = _errors(model, old)
    law = [e[i] * model.gain[i] for i in range(5)]
    delta = _saturate(law[:3], model.cap_mm) + _saturate(law[3:], model.cap_deg)
    if path:
        delta = [d * Interval(0.0, 1.0) for d in delta]
    nxt, stepped = _step(model, now, delta)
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


# --- the float loop (a probe, not a proof) ------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class FloatRun:
    """The float loop from a start at rest: ``xi`` (K+1, 5) chart states, ``e`` (K+1, 5) errors (px, deg),
    ``dx`` (K, 5) the saturated steps (mm, deg), ``visible`` (K+1,) with :data:`MARGIN_PX`."""

    xi: NDArray
    e: NDArray
    dx: NDArray
    visible: NDArray


def chart_point(model: LoopModel, p_m: ArrayLike, R: ArrayLike) -> NDArray:
    """Float chart coordinates (n, 5) of tool points ``p_m`` (n, 3) (m) and orientations ``R`` (n, 3, 3)."""
    p, R = np.atleast_2d(np.asarray(p_m, dtype=float)), np.asarray(R, dtype=float).reshape(-1, 3, 3)
    off = model.prob.off / np.linalg.norm(model.prob.off)
    q = (R @ off) @ model.Minv.mid().T
    return np.column_stack([(p - model.p_star) * 1e3, q[:, 1] / q[:, 0], q[:, 2] / q[:, 0]])


def float_loop(config: Config, pose_mm_deg: ArrayLike | None = None, ticks: int | None = None, *,
               signs: ArrayLike | None = None) -> FloatRun:
    """Iterate the ideal loop in floats with the project's own features, ``saturate`` and Rodrigues step
    (the map F of this module, independently written): ``ticks`` (default: the tick budget) ticks from a
    start at rest at ``pose_mm_deg`` (default ``[scenario] initial_pose``)."""
    prob = make_problem(config, "sampled", 1)
    model = loop_model(prob, signs)
    pose = config.scenario.initial_pose if pose_mm_deg is None else pose_mm_deg
    p, R = pose_mm_deg_to_position_rotation(np.asarray(pose, dtype=float))
    ticks = _tick_budget(config) if ticks is None else int(ticks)
    KS = -prob.T * prob.gain * model.signs
    xs, es, dxs, vis = [], [], [], []
    for k in range(ticks + 1):
        res = features(prob.rig, p, R, prob.off, margin_px=MARGIN_PX)
        es.append(feature_error5(res.s, prob.goal.s)[0])
        vis.append(bool(res.valid[0]))
        xs.append(chart_point(model, p, R)[0])
        if k == ticks:
            break
        dx = saturate(KS * es[max(0, k - prob.L)], prob.T, prob.speed, prob.rate)
        dxs.append(dx)
        p = p + dx[:3] * 1e-3
        R = rotation_from_vector(np.radians([dx[3], 0.0, dx[4]])) @ R
    return FloatRun(np.array(xs), np.array(es), np.array(dxs).reshape(-1, 5), np.array(vis))


def _tick_budget(config: Config) -> int:
    return int(round(config.scenario.duration_s * config.controller.rate_hz))


# --- the core box -----------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class CoreBox:
    """A chart box ``[-half, half]`` (mm, mm, mm, w, w) proven inside Omega_c*: ``ratio`` an upper bound of
    ``||D e||∞ / c*`` on it, ``level`` c*, ``weights`` D."""

    half: NDArray
    ratio: float
    level: float
    weights: NDArray

    @property
    def radius_deg(self) -> NDArray:
        """The half-widths of the two direction coordinates as angles (deg)."""
        return np.degrees(np.arctan(self.half[3:]))


def _error_bound(model: LoopModel, half: NDArray) -> tuple[Interval, bool]:
    """``e`` (5,) over ``[-half, half]``: the mean-value form about the goal intersected with the natural
    enclosure; and whether the box is proven visible."""
    zero = Interval(np.zeros((1,)))
    e0, ok0 = _errors(model, [Dual(zero, None)] * 5)
    box = [Dual.var(Interval(-half[j:j + 1], half[j:j + 1]), j, 5) for j in range(5)]
    e, ok = _errors(model, box)
    out = []
    for i in range(5):
        mv = e0[i].v
        for j in range(5):
            mv = mv + e[i].g[:, j] * Interval(-half[j], half[j])
        out.append(Interval(np.maximum(mv.lo, e[i].v.lo), np.minimum(mv.hi, e[i].v.hi)))
    return Interval(np.concatenate([x.lo for x in out]), np.concatenate([x.hi for x in out])), bool(ok0[0] and ok[0])


def core_box(model: LoopModel, cert: Certificate) -> CoreBox | None:
    """The largest box (of a fixed shape, scaled down by 0.9 until proven) inside Omega_c* of ``cert``.

    Shape: the maximum-volume box in the linearised region ``|D J h| <= c*`` (``J = de/dxi`` at the goal).
    Proof: ``max_i d_i |e_i| <= c*`` on the box (:func:`_error_bound`) and the box proven visible; being
    connected and containing the goal, the box lies in the goal's component of ``{||D e||∞ <= c*}``.
    None when no scale down to ``1e-6`` is proven.
    """
    from scipy.optimize import minimize

    d, c = np.asarray(cert.weights, dtype=float), float(cert.level)
    if c <= 0:
        return None
    e, _ = _errors(model, [Dual.var(Interval(np.zeros(1)), j, 5) for j in range(5)])
    J = np.stack([x.g.mid()[0] for x in e])  # (5 errors, 5 chart coordinates)
    P = np.abs(d[:, None] * J) / c
    y0 = np.log(1.0 / (5.0 * np.maximum(P.max(axis=0), 1e-12)))
    res = minimize(lambda y: -np.sum(y), y0, jac=lambda y: -np.ones(5), method="SLSQP",
                   constraints=[{"type": "ineq", "fun": lambda y: 1.0 - P @ np.exp(y),
                                 "jac": lambda y: -P * np.exp(y)[None, :]}])
    h0 = np.exp(res.x if res.success else y0)
    t = 1.0
    while t > 1e-6:
        half = t * h0
        e, ok = _error_bound(model, half)
        ratio = float(np.max(Interval(d * 1.0) .__mul__(Interval(e.mag())).hi) / c) if ok else math.inf
        if ok and ratio <= 1.0:
            return CoreBox(half, float(np.nextafter(ratio, np.inf)), c, d)
        t *= 0.9
    return None


# --- propagation ------------------------------------------------------------------------------------------------

def _start_set(model: LoopModel, xi0: Interval, half: NDArray) -> Doubleton:
    """The start at rest ``{Phi(xi0, delta) : |delta| <= half}`` (half (5,) mm, deg) as one doubleton in
    R^{5(L+1)}: ``Phi(xi0, delta) ∈ [Phi(xi0, 0)] + [d Phi / d delta] delta`` (the mean-value form in delta)."""
    now = [Dual(xi0[j:j + 1], None) for j in range(5)]
    box = [Dual.var(Interval(-half[j:j + 1], half[j:j + 1]), j, 5) for j in range(5)]
    zero = [Dual(Interval(np.zeros(1)), None)] * 5
    c0 = _step(model, now, zero)[0]
    G = _step(model, now, box)[0]
    c0 = Interval(np.array([x.v.lo[0] for x in c0]), np.array([x.v.hi[0] for x in c0]))
    Glo, Ghi = np.stack([x.g.lo[0] for x in G]), np.stack([x.g.hi[0] for x in G])  # (5, 5)
    Gm = 0.5 * (Glo + Ghi)
    m = c0.mid()
    rest = c0 - m
    spread = Interval(Glo, Ghi) - Gm
    for j in range(5):
        rest = rest + spread[:, j] * Interval(-half[j], half[j])
    k = model.L + 1
    N = 5 * k
    return Doubleton(np.tile(m, k)[None], np.tile(Gm, (k, 1))[None], Interval(-half, half)[None], np.eye(N)[None],
                     Interval(np.tile(rest.lo, k)[None], np.tile(rest.hi, k)[None]))


@dataclass(frozen=True)
class _Outcome:
    landed_share: float
    ticks: int
    sets: int
    reason: str


def _propagate(model: LoopModel, half: NDArray, sets: Doubleton, share: float, budget: int, max_sets: int,
               split_width: float, progress: bool = False) -> _Outcome:
    """Propagate ``sets`` (carrying ``share`` of the start volume in all) until every one lands in the core
    box ``[-half, half]`` (its windows of ticks K - L..K and the steps between them), fails or exceeds a
    budget. Sets wider than ``split_width`` core half-widths (any coordinate of the hull) are split."""
    with np.errstate(all="ignore"):
        return _propagate_inner(model, half, sets, share, budget, max_sets, split_width, progress)


def _propagate_inner(model: LoopModel, half: NDArray, sets: Doubleton, share: float, budget: int, max_sets: int,
                     split_width: float, progress: bool) -> _Outcome:
    L = model.L
    scale = np.tile(half, L + 1)
    shares = np.full(sets.n, share / sets.n)
    run = np.zeros(sets.n, dtype=int)
    path_ok = np.ones(sets.n, dtype=bool)
    count, landed, K, reason = sets.n, 0.0, 0, ""
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=budget, desc="ticks", leave=False)
    tick = 0
    while sets.n:
        hull = sets.hull()
        inside = np.all(hull.within(-scale, scale), axis=1)
        run = np.where(inside, np.where(path_ok, run + 1, 1), 0)
        done = run >= L + 1
        if done.any():
            landed += float(shares[done].sum())
            K = tick
            keep = ~done
            sets, shares, run, hull, inside = sets.take(keep), shares[keep], run[keep], hull[keep], inside[keep]
            if not sets.n:
                break
        if tick >= budget:
            reason = reason or (f"tick budget: {sets.n} set(s) not in the core box after {budget} ticks "
                                f"([scenario] duration_s x [controller] rate_hz)")
            break
        both = Interval(np.concatenate([centres(sets).lo, hull.lo]), np.concatenate([centres(sets).hi, hull.hi]))
        y, J, visible, stepped = tick_enclosure(model, both, grad=True)
        n = sets.n
        good = visible[n:] & stepped[n:] & visible[:n] & stepped[:n]
        if not good.all():
            bad = ~good
            wide = np.max(hull.width() / scale, axis=1) > 1e-3
            if np.all(wide[bad]) and count + int(bad.sum()) <= max_sets:
                rows = np.flatnonzero(bad)
                halves = sets.take(rows).split(scale)
                keep = np.flatnonzero(good)
                sets = Doubleton.join([sets.take(keep), halves])
                shares = np.concatenate([shares[keep], np.tile(shares[rows] / 2, 2)])
                run = np.concatenate([run[keep], np.tile(run[rows], 2)])
                path_ok = np.concatenate([path_ok[keep], np.tile(path_ok[rows], 2)])
                count += len(rows)
                continue
            what = ("a marker may leave an image (margin %g px), go behind a camera or turn an angle error "
                    "past ±90°" % MARGIN_PX) if not (visible[n:] & visible[:n])[bad].all() else \
                "a step leaves the rotation series' range or the chart's hemisphere"
            reason = reason or f"visibility: at tick {tick} {what}"
            keep = good
            sets, shares, run, y, J = sets.take(keep), shares[keep], run[keep], y, J
            sel = np.concatenate([np.flatnonzero(keep), n + np.flatnonzero(keep)])
            y, J, inside, hull = y[sel], J[sel], inside[keep], hull[keep]
            n = sets.n
            if not n:
                break
        if L:
            path_ok = np.zeros(n, dtype=bool)
            if inside.any():
                pv, _, pvis, pst = tick_enclosure(model, hull[inside], grad=False, path=True)
                path_ok[inside] = np.all(pv[:, :5].within(-half, half), axis=1) & pvis & pst
        sets = lohner_step(sets, y[:n], J[n:])
        wide = np.max(sets.hull().width() / (2 * scale), axis=1) > split_width
        if wide.any():
            if count + int(wide.sum()) > max_sets:
                reason = reason or f"set budget: more than max_sets = {max_sets} sets"
                break
            rows = np.flatnonzero(wide)
            keep = np.flatnonzero(~wide)
            sets = Doubleton.join([sets.take(keep), sets.take(rows).split(scale)])
            shares = np.concatenate([shares[keep], np.tile(shares[rows] / 2, 2)])
            run = np.concatenate([run[keep], np.tile(run[rows], 2)])
            path_ok = np.concatenate([path_ok[keep], np.tile(path_ok[rows], 2)])
            count += len(rows)
        tick += 1
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return _Outcome(landed, K, count, reason)

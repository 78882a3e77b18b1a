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
within ±90°, the step small enough for the rotation series); otherwise the start is not proved. Ideal
execution, no noise, no joint limits.

Over a box of rigs (:mod:`bvs_theory.certificates.rigbox`) the rig parameters ``theta`` are constant
coordinates of the state, start parameters of the sets beside the start box, so the sets carry the
trajectories' dependence on the rig to first order exactly; the errors are taught on each rig and enclosed
through the goal (:func:`~bvs_theory.certificates.tickmap.errors_enclosure`); one tick's remainder is the
second-order Taylor form in the window with the rig at the set's centre plus the mean-value form in
``theta``. The core is then the robust verified core of the same box, and the landing box is proven inside
``Omega_c*(theta)`` for every rig of it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvs_theory.certificates.contraction import Certificate, certificate_key, certify, ticks_bound
from bvs_theory.certificates.problem import MARGIN_PX, Problem, make_problem, problem_on
from bvs_theory.certificates.rigbox import camera_constants, rig_model
from bvs_theory.certificates.sets import (
    Doubleton,
    Dual,
    Interval,
    centres,
    inverse_enclosure,
    lohner_step,
    matvec,
    quadratic_enclosure,
)
from bvs_theory.certificates.tickmap import (
    LoopModel,
    TickJet,
    errors_enclosure,
    step_enclosure,
    tick_enclosure,
    tick_jet,
)
from bvs_theory.certificates.uncertainty import RigDraw, RigUncertainty
from bvs_theory.config import Config, ConfigError
from bvs_theory.control.base import saturate
from bvs_theory.core.geometry import pose_mm_deg_to_position_rotation, rotation_from_vector
from bvs_theory.vision.features import feature_error5, features

__all__ = ["CoreBox", "FloatRun", "StartCertificate", "UNCERTAINTY_KEYS", "core_box", "float_loop", "chart_point",
           "certify_start", "LoopModel", "loop_model", "tick_enclosure"]

#: The rig-uncertainty half-widths a start certificate reports (all zero: the nominal rig).
UNCERTAINTY_KEYS = ("misalignment_deg", "centre_mm", "focal_pct", "principal_px", "marker_mm")


def loop_model(prob: Problem, signs: ArrayLike | None = None) -> LoopModel:
    """The loop of ``prob`` with the law's signs S (default: the probed ones, ``prob.signs``)."""
    d = prob.goal.d
    a = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    M = np.column_stack([d, a, np.cross(d, a)])
    Minv = inverse_enclosure(M)  # M is orthogonal up to rounding: M⁻¹ is Mᵀ plus a rigorous pad
    off = Interval(prob.off)
    ell = (off.sqr()[0] + off.sqr()[1] + off.sqr()[2]).sqrt()
    cams = camera_constants(prob.rig)
    S = np.asarray(prob.signs if signs is None else signs, dtype=float)
    gain = Interval(-prob.gain * S) * prob.T
    T = Interval(prob.T)
    return LoopModel(prob.goal.p_m, M, Minv, ell, cams, prob.goal.s, gain, T * prob.speed, T * prob.rate, prob.L, S,
                     prob)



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
               signs: ArrayLike | None = None, rig: RigDraw | None = None) -> FloatRun:
    """Iterate the ideal loop in floats with the project's own features, ``saturate`` and Rodrigues step
    (the map F of this module, independently written): ``ticks`` (default: the tick budget) ticks from a
    start at rest at ``pose_mm_deg`` (default ``[scenario] initial_pose``), on the stored rig or on ``rig``
    (a rig of a box, :func:`~bvs_theory.certificates.uncertainty.perturbed_rig`: the goal taught on it, the
    law's K, S, T, L unchanged; the chart stays the stored goal's)."""
    prob = make_problem(config, "sampled", 1)
    if rig is not None:
        prob = problem_on(prob, rig.rig, rig.off)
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
        dxs.append(dx := saturate(KS * es[max(0, k - prob.L)], prob.T, prob.speed, prob.rate))
        p = p + dx[:3] * 1e-3
        R = rotation_from_vector(np.radians([dx[3], 0.0, dx[4]])) @ R
    return FloatRun(np.array(xs), np.array(es), np.array(dxs).reshape(-1, 5), np.array(vis))


def _tick_budget(config: Config) -> int:  # [scenario] duration_s x [controller] rate_hz
    return round(config.scenario.duration_s * config.controller.rate_hz)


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
    e0, ok0 = errors_enclosure(model, [Dual(zero, None)] * 5)
    box = [Dual.var(Interval(-half[j:j + 1], half[j:j + 1]), j, 5) for j in range(5)]
    e, ok = errors_enclosure(model, box)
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
    e, _ = errors_enclosure(model, [Dual.var(Interval(np.zeros(1)), j, 5) for j in range(5)])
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
    R^{5(L+1)} (then the rig parameters, ``model.rig``, over their box: start parameters of the set):
    ``Phi(xi0, delta) ∈ [Phi(xi0, 0)] + [d Phi / d delta] delta`` (the mean-value form in delta)."""
    now = [Dual(xi0[j:j + 1], None) for j in range(5)]
    box = [Dual.var(Interval(-half[j:j + 1], half[j:j + 1]), j, 5) for j in range(5)]
    zero = [Dual(Interval(np.zeros(1)), None)] * 5
    c0 = step_enclosure(model, now, zero)[0]
    G = step_enclosure(model, now, box)[0]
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
    p = 0 if model.rig is None else model.rig.p
    C = np.zeros((N + p, 5 + p))
    C[:N, :5] = np.tile(Gm, (k, 1))
    C[N:, 5:] = np.eye(p)
    r0 = Interval(np.concatenate([-half, -model.rig.half]), np.concatenate([half, model.rig.half])) if p else \
        Interval(-half, half)
    zp = np.zeros(p)
    return Doubleton(np.concatenate([np.tile(m, k), zp])[None], C[None], r0[None], np.eye(N + p)[None],
                     Interval(np.concatenate([np.tile(rest.lo, k), zp])[None],
                              np.concatenate([np.tile(rest.hi, k), zp])[None]))


@dataclass(frozen=True)
class _Outcome:
    landed_share: float
    ticks: int
    sets: int
    reason: str
    growth: tuple[float, ...]


def _split_scale(model: LoopModel, half: NDArray) -> NDArray:
    """The units (N + p,) in which sets are measured and split: the core box per window coordinate; the rig
    parameters not at all (inf: a set is split along a rig parameter's generator by its image in the window)."""
    p = 0 if model.rig is None else model.rig.p
    return np.concatenate([np.tile(half, model.L + 1), np.full(p, np.inf)])


def _error_part(sets: Doubleton, scale: NDArray) -> NDArray:
    """The half-widths of ``B r`` (n,) in core half-widths (the largest coordinate): the part of a set the
    wrapping and the curvature make, apart from the start parameter's image ``C r0``."""
    return np.max(np.einsum("nij,nj->ni", np.abs(sets.B), 0.5 * sets.r.width()) / scale, axis=1)


def _halve(sets: Doubleton, rows: NDArray, halves: Doubleton, shares: NDArray, run: NDArray, path_ok: NDArray
           ) -> tuple[Doubleton, NDArray, NDArray, NDArray]:
    """``sets`` with the sets ``rows`` replaced by their ``halves`` (:meth:`Doubleton.split`), and the per-set
    bookkeeping alike: each half carries half the share and the same landing run and path flag."""
    keep = np.setdiff1d(np.arange(sets.n), rows)

    def twice(x: NDArray) -> NDArray:
        return np.concatenate([x[keep], np.tile(x[rows], 2)])

    return (Doubleton.join([sets.take(keep), halves]), np.concatenate([shares[keep], np.tile(shares[rows] / 2, 2)]),
            twice(run), twice(path_ok))


def _defect_parts(sets: Doubleton, jump: NDArray, hess: NDArray | None, second: NDArray, N: int,
                  half: NDArray) -> NDArray:
    """Each generator's part (n, p + N) of the one-tick defect bound, in core half-widths ``half`` (5,) (the largest
    of the first five rows): a set is split along the generator that makes most of it (the widest one may hardly
    reach across the saturation switch). ``jump`` (n, 5, N + p) bounds ``|[DF(hull)] - DF(c)|`` (the first-order
    defect), ``hess`` (n, 5, N + p, N + p) ``|[D²F(hull)]|`` (the second-order one, on the ``second`` rows, plus
    the rig parameters' columns of ``jump``)."""
    G, sides = sets.generators()
    extent = np.abs(G) * sides[:, None, :]  # (n, N + p, K): each generator's reach per coordinate
    parts = np.einsum("nij,njk->nik", jump, extent)
    if hess is not None:
        rig = jump.copy()
        rig[:, :, :N] = 0.0
        quad = 0.5 * np.einsum("nijl,nl,njk->nik", hess, extent.sum(-1), extent)
        quad += np.einsum("nij,njk->nik", rig, extent)
        parts = np.where(second[:, None, None], quad, parts)
    with np.errstate(all="ignore"):
        return np.nan_to_num(np.max(parts / half[None, :, None], axis=1), nan=np.inf)


def _propagate(model: LoopModel, half: NDArray, sets: Doubleton, share: float, budget: int, max_sets: int,
               split_width: float, progress: bool = False, order: int = 2) -> _Outcome:
    """Propagate ``sets`` (carrying ``share`` of the start volume in all) until every one lands in the core
    box ``[-half, half]`` (its windows of ticks K - L..K and the steps between them), fails or exceeds a
    budget. A set whose one-tick defect (the enclosure of ``F(x) - F(c) - DF(c) (x - c)`` over it: the Taylor
    remainder on one saturation branch, ``([DF(hull)] - [DF(c)]) (x - c)`` across the switch) exceeds
    ``split_width`` core half-widths in a coordinate is split along its widest generator before its tick."""
    with np.errstate(all="ignore"):
        return _propagate_inner(model, half, sets, share, budget, max_sets, split_width, progress, order)


def _rows(t: TickJet, rows: NDArray) -> TickJet:
    def take(x: Interval | None) -> Interval | None:
        return None if x is None else x[rows]

    return TickJet(t.value[rows], take(t.jac), take(t.hess), t.errors[rows], t.visible[rows], t.stepped[rows],
                   t.smooth[rows])


def _propagate_inner(model: LoopModel, half: NDArray, sets: Doubleton, share: float, budget: int, max_sets: int,
                     split_width: float, progress: bool, order: int) -> _Outcome:
    L = model.L
    N = 5 * (L + 1)
    p = 0 if model.rig is None else model.rig.p
    # the window's units; the rig parameters (constant coordinates) do not count in widths and splits, and
    # enter the Lohner sets' QR in their own units
    scale = _split_scale(model, half)
    units = np.concatenate([np.tile(half, L + 1), model.rig.half if p else np.zeros(0)])
    shares = np.full(sets.n, share / sets.n)
    run = np.zeros(sets.n, dtype=int)
    path_ok = np.ones(sets.n, dtype=bool)
    count, landed, K, reason = sets.n, 0.0, 0, ""
    growth: list[float] = []
    from tqdm import tqdm
    bar = tqdm(total=budget, desc="ticks", leave=False) if progress else None
    tick, fresh = 0, True
    while sets.n:
        hull = sets.hull()
        inside = np.all(hull[:, :N].within(-scale[:N], scale[:N]), axis=1)
        if fresh:  # once per tick (a split re-enters the loop on the same tick)
            run = np.where(inside, np.where(path_ok, run + 1, 1), 0)
        fresh = False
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
        c = centres(sets)
        tc = tick_jet(model, c, 1)
        th = tick_jet(model, hull, order, centre=c, centre_errors=tc.errors)
        n = sets.n
        good = tc.visible & tc.stepped & th.visible & th.stepped
        if not good.all():
            bad = ~good
            wide = np.max(hull.width() / scale, axis=1) > 1e-3
            if np.all(wide[bad]) and count + int(bad.sum()) <= max_sets:
                rows = np.flatnonzero(bad)
                sets, shares, run, path_ok = _halve(sets, rows, sets.take(rows).split(scale), shares, run, path_ok)
                count += len(rows)
                continue
            what = (f"a marker may leave an image (margin {MARGIN_PX:g} px), go behind a camera or turn an angle "
                    "error past ±90°") if not (tc.visible & th.visible)[bad].all() else \
                "a step leaves the rotation series' range or the chart's hemisphere"
            reason = reason or f"visibility: at tick {tick} {what}"
            keep = np.flatnonzero(good)
            sets, shares, run, inside, hull, c = (sets.take(keep), shares[keep], run[keep], inside[keep], hull[keep],
                                                  c[keep])
            tc, th = _rows(tc, keep), _rows(th, keep)
            n = sets.n
            if not n:
                break
        if L:
            path_ok = np.zeros(n, dtype=bool)
            if inside.any():
                pt = tick_jet(model, hull[inside], 0, path=True, centre=c[inside])
                path_ok[inside] = np.all(pt.value[:, :5].within(-half, half), axis=1) & pt.visible & pt.stepped
        jac, extra = th.jac, None
        jump = th.jac[:, :5] - tc.jac[:, :5]  # the first rows' [DF(hull)] - DF(c)
        second = np.zeros(n, dtype=bool)
        if order >= 2:
            quad = quadratic_enclosure(th.hess, hull - c)  # (n, 5): the Taylor remainder of the first five rows
            if p:  # and F(x, theta) - F(x, theta_c) - DF_theta(c) (theta - theta_c), by the mean value in theta
                quad = quad + matvec(jump[:, :, N:], (hull - c)[:, N:])
            second = th.smooth & np.all(np.isfinite(quad.lo) & np.isfinite(quad.hi), axis=1)
            m3 = second[:, None, None]
            jac = Interval(np.where(m3, tc.jac.lo, th.jac.lo), np.where(m3, tc.jac.hi, th.jac.hi))
            zl = np.zeros((n, N + p - 5))
            extra = Interval(np.concatenate([np.where(second[:, None], quad.lo, 0.0), zl], 1),
                             np.concatenate([np.where(second[:, None], quad.hi, 0.0), zl], 1))
        with np.errstate(all="ignore"):
            first = np.max(matvec(jump, hull - c).mag() / half, axis=1)
            defect = np.where(second, np.max(quad.mag() / half, axis=1) if order >= 2 else 0.0, first)
        wide = (defect > split_width) & (np.max(hull.width() / scale, axis=1) > 1e-3)
        if wide.any():
            if count + int(wide.sum()) > max_sets:
                reason = reason or f"set budget: more than max_sets = {max_sets} sets"
                break
            rows = np.flatnonzero(wide)
            hess = th.hess[rows].mag() if order >= 2 else None
            score = _defect_parts(sets.take(rows), jump[rows].mag(), hess, second[rows], N, half)
            sets, shares, run, path_ok = _halve(sets, rows, sets.take(rows).split(scale, score), shares, run, path_ok)
            count += len(rows)
            continue
        before = _error_part(sets, scale)
        sets = lohner_step(sets, tc.value, jac, extra, units)
        growth.append(float(np.median(_error_part(sets, scale) / np.maximum(before, 1e-300))))
        tick, fresh = tick + 1, True
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return _Outcome(landed, K, count, reason, tuple(growth))


# --- the certificate --------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False, kw_only=True)
class StartCertificate:
    """Whether every start at rest in a box reaches the verified core (and so converges).

    ``start_pose`` (6,) mm, deg; ``box_mm``, ``box_deg`` the half-widths; ``uncertainty`` the rig's
    half-widths (zeros: the nominal rig); ``core_level`` c*; ``core_radius_mm`` (3,) and ``core_radius_deg`` (2,)
    the core box's half-widths (chart coordinates; the direction ones as angles); ``ticks_bound`` the
    ticks until within tolerance (landing tick + the core's :func:`ticks_bound`; None when not proved);
    ``landing_tick`` the last set's landing tick; ``sets`` the sets propagated; ``proved_share`` the
    share (0-1) of the start box's volume proved; ``seconds`` wall time; ``growth`` the geometric mean over
    the ticks of the median (over the sets) factor by which a tick multiplies the error part ``B r`` of a
    set (a diagnostic, not in :meth:`to_dict`; NaN when nothing was propagated).
    """

    proved: bool
    reason: str
    start_pose: NDArray
    box_mm: float
    box_deg: float
    uncertainty: dict[str, float] = field(default_factory=lambda: dict.fromkeys(UNCERTAINTY_KEYS, 0.0))
    core_level: float
    core_radius_mm: NDArray
    core_radius_deg: NDArray
    ticks_bound: int | None
    landing_tick: int | None
    sets: int
    proved_share: float
    method: str = "verified"
    seconds: float
    growth: float = math.nan

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON types; every key always present."""
        return {"proved": bool(self.proved), "reason": self.reason, "start_pose": [float(x) for x in self.start_pose],
                "box_mm": float(self.box_mm), "box_deg": float(self.box_deg),
                "uncertainty": {k: float(self.uncertainty[k]) for k in UNCERTAINTY_KEYS},
                "core_level": float(self.core_level), "core_radius_mm": [float(x) for x in self.core_radius_mm],
                "core_radius_deg": [float(x) for x in self.core_radius_deg], "ticks_bound": self.ticks_bound,
                "landing_tick": self.landing_tick, "sets": int(self.sets), "proved_share": float(self.proved_share),
                "method": self.method, "seconds": float(self.seconds)}


def _check_half_width(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating) or not (
            math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


def certify_start(config: Config, *, pose_mm_deg: ArrayLike | None = None, box_mm: float = 0.0, box_deg: float = 0.0,
                  core: Certificate | None = None, max_sets: int = 4096, split_width: float = 0.5,
                  signs: ArrayLike | None = None, client: Any = None, progress: bool = False,
                  order: int = 2, uncertainty: RigUncertainty | None = None) -> StartCertificate:
    """Prove that every start at rest in a box reaches the verified core of ``config`` (docs/theory/robust.md).

    Parameters
    ----------
    config : Config
        Its ``[scenario]`` (``initial_pose``, ``desired_pose``, ``duration_s``: the tick budget is
        ``duration_s x rate_hz``), ``[controller]`` and ``[sensing]`` as :func:`certify` reads them.
    pose_mm_deg : array_like (6,), optional
        The start (mm, deg); default ``[scenario] initial_pose``.
    box_mm, box_deg : float
        Half-widths: every translation of p1 by ``|dX|, |dY|, |dZ| <= box_mm`` and rotation of the
        line about world x and z by ``<= box_deg`` each (the law's step axes); 0, 0: the point itself.
    core : Certificate, optional
        The verified core (default: ``certify(config, method="verified")``); one made for another config
        (another latency, say) makes the start not proved.
    max_sets : int
        The set budget (splits included). ``split_width``: a set whose one-tick defect (the part of its image
        beyond the linear map at its centre) exceeds this many core half-widths in a coordinate is split
        along its widest generator.
    signs : array_like (5,), optional
        The law's S if not the core's probed ones (a start with other signs is not proved: the core's
        theorem is for its S).
    client : dask.distributed.Client, optional
        Propagate the halves of the start box on its workers (``client.map``).
    progress : bool
        A tqdm bar over the ticks (serial runs).
    uncertainty : RigUncertainty, optional
        A box of rigs (default: the stored rig alone). The core must then be the robust verified core of
        the same box (default: ``certify(config, method="verified", uncertainty=uncertainty)``); a core of
        level 0 makes the start not proved. The rig parameters become constant coordinates of the sets
        (module docstring): the proof holds for every rig of the box.
    order : int
        2: the second-order Taylor form on sets away from the saturation switch (Jacobian at the centre,
        interval Hessian over the set); 1: the mean-value form with the Jacobian over the set everywhere.

    Raises
    ------
    ValueError
        A negative or non-finite half-width, a bad pose or budget (before any work); a sampled ``core``.
    """
    t0 = time.perf_counter()
    box_mm, box_deg = _check_half_width("box_mm", box_mm), _check_half_width("box_deg", box_deg)
    if isinstance(max_sets, bool) or not isinstance(max_sets, int | np.integer) or max_sets < 1:
        raise ValueError(f"max_sets must be an integer >= 1, got {max_sets!r}")
    if order not in (1, 2):
        raise ValueError(f"order must be 1 or 2, got {order!r}")
    if not (isinstance(split_width, int | float) and math.isfinite(split_width) and split_width > 0):
        raise ValueError(f"split_width must be a finite number > 0, got {split_width!r}")
    if config.scenario is None:
        raise ConfigError(f"{config.source}: section [scenario] is missing: the start certificate needs it")
    pose = np.asarray(config.scenario.initial_pose if pose_mm_deg is None else pose_mm_deg, dtype=float)
    if pose.shape != (6,) or not np.all(np.isfinite(pose)):
        raise ValueError(f"pose_mm_deg must be 6 finite numbers (X, Y, Z mm, psi, theta, phi deg), got {pose.tolist()}")
    unc = RigUncertainty() if uncertainty is None else uncertainty
    if not isinstance(unc, RigUncertainty):
        raise ValueError(f"uncertainty must be a RigUncertainty, got {type(unc).__name__}")
    if unc.marker_mm > 0:
        raise ValueError("uncertainty: marker_mm > 0 is not covered (the chart is the marker line's direction)")
    box_of_rigs = {k: float(np.max(np.asarray(v, dtype=float))) for k, v in unc.to_dict().items()}
    if core is not None and core.method != "verified":
        raise ValueError(f"core must be a verified certificate (method 'verified'), got {core.method!r}")
    prob = make_problem(config, "verified", 1)
    if core is None:
        core = certify(config, method="verified", uncertainty=unc)
    model = rig_model(loop_model(prob, signs), unc)

    def result(proved: bool, reason: str, cb: CoreBox | None = None, ticks: int | None = None, sets: int = 0,
               share: float = 0.0, growth: float = math.nan) -> StartCertificate:
        half = np.full(5, np.nan) if cb is None else cb.half
        bound = None
        if proved and cb is not None:
            rest = ticks_bound(core, cb.ratio)
            bound = None if rest is None else ticks + rest
        return StartCertificate(proved=proved and bound is not None, reason=reason if bound is not None or not proved
                                else "the core gives no tick bound", start_pose=pose, box_mm=box_mm, box_deg=box_deg,
                                core_level=float(core.level), core_radius_mm=half[:3],
                                core_radius_deg=np.degrees(np.arctan(half[3:])), ticks_bound=bound,
                                landing_tick=ticks if proved else None, sets=sets, proved_share=share,
                                seconds=time.perf_counter() - t0, growth=growth, uncertainty=box_of_rigs)

    if core.key != certificate_key(config, unc.to_dict()):
        why = (f"the core certificate is for a latency of {core.latency_ticks} ticks, this loop's is {prob.L}"
               if core.latency_ticks != prob.L else "the core certificate was made for another config")
        return result(False, why)
    if core.level <= 0:
        return result(False, f"no verified core: {core.reason or core.limit}")
    cb = core_box(model, core)
    if cb is None:
        return result(False, "no box around the goal is proven inside the verified core")
    p, R = pose_mm_deg_to_position_rotation(pose)
    with np.errstate(all="ignore"):
        xi0 = _chart_enclosure(model, p, R)
        sets = _start_set(model, xi0, np.array([box_mm] * 3 + [box_deg] * 2))
    budget = _tick_budget(config)
    if client is not None:
        workers = max(1, len(client.scheduler_info().get("workers", {})))
        pieces = [sets]
        while len(pieces) < workers and (box_mm > 0 or box_deg > 0):
            pieces = [sets.take(np.array([i])) for s in pieces for sets in [s.split(_split_scale(model, cb.half))]
                      for i in range(2)]
        futures = client.map(_propagate, [model] * len(pieces), [cb.half] * len(pieces), pieces,
                             [1.0 / len(pieces)] * len(pieces), [budget] * len(pieces),
                             [max(1, max_sets // len(pieces))] * len(pieces), [split_width] * len(pieces),
                             [False] * len(pieces), [order] * len(pieces), pure=False)
        outs = client.gather(futures)
    else:
        outs = [_propagate(model, cb.half, sets, 1.0, budget, max_sets, split_width, progress, order)]
    share = float(sum(o.landed_share for o in outs))
    reason = next((o.reason for o in outs if o.reason), "")
    count, ticks = sum(o.sets for o in outs), max(o.ticks for o in outs)
    if not reason and not np.array_equal(model.signs, core.signs):
        reason = (f"the law's S {model.signs.tolist()} differs from the core's {core.signs.tolist()}: the core does "
                  "not apply")
    if not reason and share < 1.0 - 1e-9:
        reason = f"only {share:.3g} of the start box landed"
    g = np.array([x for o in outs for x in o.growth if x > 0 and math.isfinite(x)])
    growth = float(np.exp(np.mean(np.log(g)))) if g.size else math.nan
    return result(not reason, reason, cb, ticks, count, min(share, 1.0), growth)


def _chart_enclosure(model: LoopModel, p: NDArray, R: NDArray) -> Interval:
    """The chart coordinates (5,) of the float tool point ``p`` (m) and orientation ``R`` as intervals."""
    nI = [Interval(R[j, 0]) * float(model.prob.off[0]) + Interval(R[j, 1]) * float(model.prob.off[1])
          + Interval(R[j, 2]) * float(model.prob.off[2]) for j in range(3)]
    q = [nI[0] * model.Minv[i, 0] + nI[1] * model.Minv[i, 1] + nI[2] * model.Minv[i, 2] for i in range(3)]
    dp = [(Interval(p[j]) - float(model.p_star[j])) * 1000.0 for j in range(3)]
    out = dp + [q[1] / q[0], q[2] / q[0]]
    return Interval(np.array([x.lo for x in out], dtype=float), np.array([x.hi for x in out], dtype=float))

"""Sampling of the region Omega_c for :mod:`bvs_theory.certificates.contraction` (docs/theory/certificate.md).

Rays from the goal, the level scan (the largest sampled level at which the condition holds),
saturation scales, the pointwise norm forms and the radii. States, units and frames as in
:mod:`bvs_theory.certificates.contraction`; everything here is an over-estimate of what holds on all of
Omega_c (it checks samples).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvs_theory.certificates.problem import MARGIN_PX, GoalState, Level
from bvs_theory.core.geometry import matrix_to_euler_xyz, rotation_from_vector
from bvs_theory.vision.camera import Rig
from bvs_theory.vision.features import PER_MM_DEG, SELECT5_NAMES, feature_error5, features, image_jacobian5

__all__ = ["RADIUS_POINTS", "RadiusPaths", "Samples", "apply_step", "unit_directions", "march", "join_marches",
           "alphas", "suprema", "level_scan", "norm_forms", "radii", "radius_dicts", "radius_paths",
           "suprema_at_levels"]

_AXIS_NAMES = ("X", "Y", "Z")
_FIRST_BLOCK = 256  # samples (in level order) whose X a scan computes first
_PROFILE_POINTS = 12  # levels c' <= c* at which q is kept (the tick bound of a start uses its own level)


def apply_step(goal: GoalState, delta: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Tool poses ``goal ⊕ delta`` for steps (N, 5) ``(X, Y, Z [mm], rot X, rot Z [deg])``: p1 translated,
    the tool rotated about world x / z at p1 (the law's own step). Returns ``p_m`` (N, 3), ``R`` (N, 3, 3)."""
    delta = np.atleast_2d(np.asarray(delta, dtype=float))
    w = np.zeros((delta.shape[0], 3))
    w[:, 0], w[:, 2] = np.radians(delta[:, 3]), np.radians(delta[:, 4])
    return goal.p_m + delta[:, :3] * 1e-3, rotation_from_vector(w) @ goal.R



@dataclass(frozen=True, eq=False)
class Samples:
    """States on rays from the goal: ``e`` (R, K, 5), ``X`` (R, K, 5, 5) = T Js K S (unweighted; NaN
    where not computed yet), ``ok`` (R, K) visible with margin and non-degenerate, ``pose`` (R, K, 6).

    ``X`` is computed lazily (:meth:`fill`): a level scan needs it only up to its first failing level,
    and most sampled states lie beyond it. ``p_m`` (R, K, 3), ``R`` (R, K, 3, 3) are the states,
    ``done`` (R, K) marks where ``X`` holds, ``jac`` maps states to X; ``X`` is C-contiguous, so
    ``X.reshape(-1, 25)`` is a view that sees what :meth:`fill` writes.
    """

    e: NDArray
    X: NDArray
    ok: NDArray
    pose: NDArray
    p_m: NDArray | None = None
    R: NDArray | None = None
    done: NDArray | None = None
    jac: Callable[[NDArray, NDArray], NDArray] | None = None

    def fill(self, flat: NDArray) -> None:
        """Compute ``X`` at the flat sample indices ``flat`` (into ``(R * K,)``) where not done yet."""
        if self.jac is None:
            return
        flat = np.asarray(flat, dtype=np.intp)
        todo = flat[~self.done.ravel()[flat]]
        if todo.size:
            self.X.reshape(-1, 5, 5)[todo] = self.jac(self.p_m.reshape(-1, 3)[todo], self.R.reshape(-1, 3, 3)[todo])
            self.done.reshape(-1)[todo] = True

    def fill_where(self, mask: NDArray) -> NDArray:
        """``X[mask]`` (n, 5, 5) after computing it there; ``mask`` (R, K) bool."""
        self.fill(np.flatnonzero(mask))
        return self.X[mask]

    def reordered(self, order: NDArray) -> Samples:
        """The same rays with their samples in ``order`` (K,)."""
        def take(x: NDArray | None) -> NDArray | None:
            return None if x is None else np.ascontiguousarray(x[:, order])

        return Samples(take(self.e), take(self.X), take(self.ok), take(self.pose), take(self.p_m), take(self.R),
                       take(self.done), self.jac)


def unit_directions(samples: int, rng: np.random.Generator) -> NDArray:
    """``samples`` points on the unit ∞-sphere of R^5: the 10 axis points and the 32 corners (the
    extreme points of the cube Omega_c is close to near the goal) first, then seeded uniform ones."""
    corners = np.array(np.meshgrid(*[[-1.0, 1.0]] * 5, indexing="ij")).reshape(5, -1).T
    fixed = np.concatenate([np.eye(5), -np.eye(5), corners])
    n_random = max(0, samples - len(fixed))
    u = rng.uniform(-1.0, 1.0, (n_random, 5))
    rows, face = np.arange(n_random), rng.integers(0, 5, n_random)
    u[rows, face] = np.where(u[rows, face] < 0, -1.0, 1.0)
    return np.concatenate([fixed, u])[:samples]


def march(rig: Rig, goal: GoalState, off: NDArray, steps: NDArray, K_S: NDArray, T: float) -> Samples:
    """Evaluate e at ``goal ⊕ steps`` (R, K, 5); X = T Js K S is left to :meth:`Samples.fill` (only visible
    states before a ray's first bad point are ever filled)."""
    R_, K_ = steps.shape[:2]
    p, Rm = apply_step(goal, steps.reshape(-1, 5))
    res = features(rig, p, Rm, off, margin_px=MARGIN_PX)
    ok = np.logical_and.accumulate(res.valid.reshape(R_, K_), axis=1)
    e = np.where(ok[..., None], feature_error5(res.s, goal.s).reshape(R_, K_, 5), np.nan)
    pose = np.concatenate([p * 1e3, np.degrees(matrix_to_euler_xyz(Rm))], axis=1).reshape(R_, K_, 6)

    def jac(p_m: NDArray, R: NDArray) -> NDArray:
        return T * (image_jacobian5(rig, p_m, R, off) * PER_MM_DEG) * K_S[None, None, :]

    return Samples(e, np.full((R_, K_, 5, 5), np.nan), ok, pose, p.reshape(R_, K_, 3), Rm.reshape(R_, K_, 3, 3),
                   np.zeros((R_, K_), bool), jac)


def join_marches(a: Samples, b: Samples) -> Samples:
    """Two marches of the same rays (and the same ``jac``), merged along each ray (``a``'s samples first)."""
    def cat(x: NDArray | None, y: NDArray | None) -> NDArray | None:
        return None if x is None else np.concatenate([x, y], axis=1)

    return Samples(cat(a.e, b.e), cat(a.X, b.X), cat(a.ok, b.ok), cat(a.pose, b.pose), cat(a.p_m, b.p_m),
                   cat(a.R, b.R), cat(a.done, b.done), a.jac)


def alphas(c: NDArray, d: NDArray, gain: NDArray, speed: float, rate: float) -> tuple[NDArray, NDArray]:
    """Saturation scales of the largest step inside Omega_c (``|e_i| <= c / d_i``): translation and
    rotation, each (n,); ``speed`` (mm/s) and ``rate`` (deg/s) against the step's ``K e`` (per second)."""
    c = np.asarray(c, dtype=float)
    with np.errstate(divide="ignore"):
        a_t = np.minimum(1.0, speed / (c * np.linalg.norm(gain[:3] / d[:3])))
        a_r = np.minimum(1.0, rate / (c * np.linalg.norm(gain[3:] / d[3:])))
    return a_t, a_r


def suprema(Xmax: NDArray, Xmin: NDArray, Xabs: NDArray, a_t: NDArray, a_r: NDArray, d: NDArray,
             L: int) -> tuple[NDArray, NDArray, NDArray]:
    """A, B (n, 5, 5) in z coordinates and q = ||A + L B B||∞ (n,) from the unweighted extremes.

    The diagonal of ``|I - X diag(alpha)|`` is convex in X_ii and in alpha_i: its supremum is at the
    extremes of X_ii and at the corners alpha in {alpha_min, 1}; off the diagonal ``|X_ij| alpha_j <=
    |X_ij|``, and ``|X diag(alpha)| <= |X|``.
    """
    scale = d[:, None] / d[None, :]
    B = Xabs * scale
    alpha = np.stack([a_t, a_t, a_t, a_r, a_r], axis=-1)  # (n, 5)
    dmax, dmin = np.diagonal(Xmax, axis1=-2, axis2=-1), np.diagonal(Xmin, axis1=-2, axis2=-1)
    diag = np.max(np.abs(np.stack([1 - dmax, 1 - dmin, 1 - alpha * dmax, 1 - alpha * dmin])), axis=0)
    A = B.copy()
    idx = np.arange(5)
    A[:, idx, idx] = diag
    q = np.max(np.sum(A + L * (B @ B), axis=-1), axis=-1)
    return A, B, q


def level_scan(e: NDArray, X: NDArray, ok: NDArray, pose: NDArray, d: NDArray, gain: NDArray, L: int,
               max_speed_mm_s: float, max_rate_deg_s: float, *, profile: bool = False,
               fill: Callable[[NDArray], None] | None = None, done: NDArray | None = None,
               level_hint: float | None = None) -> Level:
    """The sampled level for weights ``d``: the largest sampled level c such that every sample of
    Omega_c (level = running max of ``||D e||∞`` along its ray) meets ``q < 1``, no ray leaves the view
    (with the margin) below c, and ``c < 180 d_th`` (wrapped angle errors continuous).

    ``e`` (R, K, 5), ``X`` (R, K, 5, 5), ``ok`` (R, K), ``pose`` (R, K, 6) along rays in order;
    ``max_speed_mm_s``, ``max_rate_deg_s``: the saturation limits. ``profile``: also keep q at
    :data:`_PROFILE_POINTS` levels below c (:attr:`Level.profile`). ``fill``: computes X at flat sample
    indices (:meth:`Samples.fill`); given, X is filled only for the samples in level order up to a prefix
    whose suprema already fail (doubling from :data:`_FIRST_BLOCK`), else X must be complete; ``done``
    (R, K), where X is computed already (every kept sample done: no growth, the whole scan at once);
    ``level_hint``: a level near the expected c (the first prefix then reaches a little beyond it; the
    result does not depend on it).

    Every sample at level ``<= c`` (ties included) enters the suprema of level c; the first distinct sampled
    level with ``q >= 1`` ends the scan (q is nondecreasing in c: the suprema grow and the alphas fall;
    it is searched vectorised on every ``sqrt(n)``-th level, then within the bracket).
    """
    abs_e = np.abs(np.moveaxis(e, -1, 0))  # (5, R, K): the max over the features is 4 elementwise maxima
    z = np.where(ok, np.max(abs_e * d[:, None, None], axis=0), np.inf)
    lev = np.maximum.accumulate(z, axis=1)
    lev[:, 0] = np.where(ok[:, 0], lev[:, 0], 0.0)
    limits = [(180.0 * min(d[3], d[4]), "the wrapped angle errors reach 180 deg")]
    lost = ~ok.all(axis=1)
    if lost.any():  # a ray's first lost sample: Omega_c touches the edge of view below its predecessor's level
        first = np.argmin(ok, axis=1)
        prev = np.where(first > 0, lev[np.arange(len(first)), np.maximum(first - 1, 0)], 0.0)
        r = int(np.argmin(np.where(lost, prev, np.inf)))
        limits.append((float(prev[r]), f"a marker leaves an image (margin {MARGIN_PX:g} px) near pose "
                                       f"{_fmt(pose[r, first[r]])}"))
    valid = np.isfinite(lev) & ok
    c_cap = min(limits, key=lambda x: x[0])[0]
    keep = valid & (lev < c_cap)  # the samples strictly below the other limits
    flat = np.flatnonzero(keep)
    order = np.argsort(lev.ravel()[flat], kind="stable")
    idx = flat[order]
    sorted_levs = lev.ravel()[idx]
    consts = ((d[:, None] / d[None, :]).ravel(), L, max_speed_mm_s / float(np.linalg.norm(gain[:3] / d[:3])),
              max_rate_deg_s / float(np.linalg.norm(gain[3:] / d[3:])))
    # Samples [0, start) are known to pass (q < 1 at their last level, with the running extremes run_hi,
    # run_lo); the first failure, if any, lies in [start, end).
    start, end, run_hi, run_lo = 0, len(idx), None, None
    # the shortest level-ordered prefix (whole tie groups) whose q fails, unless every X is there already
    if fill is not None and len(idx) and not (done is not None and done.ravel()[idx].all()):
        k = _FIRST_BLOCK if level_hint is None else int(np.searchsorted(sorted_levs, 1.1 * level_hint, side="right"))
        k = max(1, min(len(idx), k))
        while True:
            k = int(np.searchsorted(sorted_levs, sorted_levs[k - 1], side="right"))
            fill(idx[start:k])
            block = X.reshape(-1, 25)[idx[start:k]]
            new_hi, new_lo = block.max(axis=0), block.min(axis=0)
            if run_hi is not None:
                new_hi, new_lo = np.maximum(new_hi, run_hi), np.minimum(new_lo, run_lo)
            q_k = _q_one(float(sorted_levs[k - 1]), new_hi, new_lo, *consts)
            if q_k >= 1.0 or k == len(idx):
                end = k
                break
            start, run_hi, run_lo = k, new_hi, new_lo
            k = min(len(idx), 2 * k)
        if profile:  # the profile needs every level below c: scan from the first sample
            start, run_hi, run_lo = 0, None, None
    seg, seg_levs = idx[start:end], sorted_levs[start:end]
    # The last sample of each distinct level: the suprema there cover every sample at level <= it (ties too).
    ends = np.flatnonzero(np.append(seg_levs[1:] != seg_levs[:-1], True)) if len(seg) else seg
    levs, where = seg_levs[ends], seg[ends]
    Xs = X.reshape(-1, 25)[seg]
    cum_max = np.maximum.accumulate(Xs, axis=0)[ends]
    cum_min = np.minimum.accumulate(Xs, axis=0)[ends]
    if run_hi is not None:  # the passing prefix enters as one level (its last), ahead of the segment
        cum_max = np.vstack([run_hi, np.maximum(cum_max, run_hi)])
        cum_min = np.vstack([run_lo, np.minimum(cum_min, run_lo)])
        levs, where = np.append(sorted_levs[start - 1], levs), np.append(idx[start - 1], where)
    n = len(levs)

    def suprema_at(j: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray]:
        return _suprema_at(levs[j], cum_max[j], cum_min[j], *consts)

    def at(j: int) -> tuple[NDArray, NDArray, float, float, float]:
        A, B, q, a_t, a_r = suprema_at(np.array([j]))
        return A[0], B[0], float(q[0]), float(a_t[0]), float(a_r[0])

    # q is nondecreasing in the level (the suprema grow, the alphas fall), so the first failing level ends
    # the scan: found on every step-th level, then on every level of the bracket (about 2 sqrt(n) levels).
    hi = -1
    if n:
        step = max(1, math.isqrt(n))
        coarse = np.unique(np.append(np.arange(step - 1, n, step), n - 1))
        fail = np.flatnonzero(suprema_at(coarse)[2] >= 1.0)
        if fail.size:
            f = int(fail[0])
            bracket = np.arange(0 if f == 0 else int(coarse[f - 1]) + 1, int(coarse[f]) + 1)
            hi = int(bracket[np.argmax(suprema_at(bracket)[2] >= 1.0)])
    if hi >= 0:
        lo = hi - 1
        A, B, q, _, _ = at(hi)
        row = int(np.argmax(np.sum(A + L * (B @ B), axis=-1)))
        col = int(np.argmax(A[row] + L * (B @ B)[row]))
        limits.append((float(levs[hi]), f"q = {q:.4f} >= 1 (row {SELECT5_NAMES[row]}, largest entry "
                                        f"{SELECT5_NAMES[col]}) at pose {_fmt(pose.reshape(-1, 6)[where[hi]])}"))
    else:
        lo = n - 1
    why = min(limits, key=lambda x: x[0])[1]
    if lo < 0:
        A, B, q, a_t, a_r = at(0) if n else (np.full((5, 5), np.nan),) * 2 + (math.nan, 1.0, 1.0)
        return Level(c=0.0, A=A, B=B, q=q, alpha_t=1.0, alpha_r=1.0, inside=np.zeros_like(ok), limit=why)
    A, B, q, a_t, a_r = at(lo)
    c = float(levs[lo])
    kept: list[tuple[float, float, float]] = []
    if profile:
        targets = np.geomspace(max(float(levs[0]), 1e-3 * c, 1e-12), c, _PROFILE_POINTS)
        js = np.unique(np.minimum(np.searchsorted(levs, targets, side="right") - 1, lo))
        js = js[js >= 0]
        _, _, qs, ats, ars = suprema_at(js)
        kept = [(float(levs[j]), float(qj), float(min(tj, rj))) for j, qj, tj, rj in zip(js, qs, ats, ars, strict=True)]
    return Level(c=c, A=A, B=B, q=q, alpha_t=a_t, alpha_r=a_r, inside=valid & (lev <= c), limit=why,
                 profile=tuple(kept))


def _q_one(level: float, hi: NDArray, lo: NDArray, scale: NDArray, L: int, speed_per_level: float,
           rate_per_level: float) -> float:
    """q of :func:`_suprema_at` at one level (the same arithmetic, without the stacking)."""
    a_t = min(1.0, speed_per_level / level) if level > 0 else 1.0
    a_r = min(1.0, rate_per_level / level) if level > 0 else 1.0
    B = (np.maximum(np.abs(hi), np.abs(lo)) * scale).reshape(5, 5)
    hi_d, lo_d = hi[::6], lo[::6]
    alpha = np.array([a_t, a_t, a_t, a_r, a_r])
    A = B.copy()
    A.flat[::6] = np.maximum(np.maximum(np.abs(1 - hi_d), np.abs(1 - lo_d)),
                             np.maximum(np.abs(1 - alpha * hi_d), np.abs(1 - alpha * lo_d)))
    return float(np.max((A + L * (B @ B)).sum(axis=1)))


def _suprema_at(levs: NDArray, hi: NDArray, lo: NDArray, scale: NDArray, L: int, speed_per_level: float,
                rate_per_level: float) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray]:
    """A, B (m, 5, 5), q, alpha_t, alpha_r (m,) at m levels from the unweighted extremes ``hi``, ``lo`` (m, 25)
    of X over the samples at or below each level; ``scale`` (25,) = ``d_i / d_j``; ``speed_per_level``,
    ``rate_per_level``: the saturation limits over the largest step per unit level (:func:`alphas`).

    The diagonal of ``|I - X diag(alpha)|`` is convex in X_ii and in alpha_i: its supremum is at the
    extremes of X_ii and at the corners alpha in {alpha_min, 1}; off the diagonal ``|X_ij| alpha_j <=
    |X_ij|``, and ``|X diag(alpha)| <= |X|``.
    """
    m = len(levs)
    pos = levs > 0
    c = np.where(pos, levs, 1.0)
    a_t = np.where(pos, np.minimum(1.0, speed_per_level / c), 1.0)
    a_r = np.where(pos, np.minimum(1.0, rate_per_level / c), 1.0)
    B = (np.maximum(np.abs(hi), np.abs(lo)) * scale).reshape(m, 5, 5)
    hi_d, lo_d = hi[:, ::6], lo[:, ::6]
    alpha = np.empty((m, 5))
    alpha[:, :3], alpha[:, 3:] = a_t[:, None], a_r[:, None]
    A = B.copy()
    A.reshape(m, 25)[:, ::6] = np.maximum(np.maximum(np.abs(1 - hi_d), np.abs(1 - lo_d)),
                                          np.maximum(np.abs(1 - alpha * hi_d), np.abs(1 - alpha * lo_d)))
    q = np.max((A + L * np.matmul(B, B)).sum(axis=-1), axis=-1) if m else np.zeros(0)
    return A, B, q, a_t, a_r


def suprema_at_levels(sam: Samples, d: NDArray, gain: NDArray, L: int, max_speed_mm_s: float,
                      max_rate_deg_s: float, levels: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray]:
    """A, B (m, 5, 5), q, alpha_t, alpha_r (m,) of the sampled Omega_c at each of ``levels`` (m,), increasing:
    the suprema over the samples at level ``<= c`` (a sample's level: the running max of ``||D e||∞`` along
    its ray, visible samples before a ray's first lost one), with the saturation of ``c``. Fills X there.

    A rig of an uncertainty box is checked at the box's level with it (its own scan may stop higher).
    """
    levels = np.asarray(levels, dtype=float)
    z = np.where(sam.ok, np.max(np.abs(sam.e) * d, axis=-1), np.inf)
    lev = np.maximum.accumulate(z, axis=1)
    keep = sam.ok & (lev <= levels[-1])
    flat = np.flatnonzero(keep)
    order = np.argsort(lev.ravel()[flat], kind="stable")
    idx = flat[order]
    sam.fill(idx)
    Xs = sam.X.reshape(-1, 25)[idx]
    if len(idx) == 0:
        Xs = np.zeros((1, 25))
        sorted_levs = np.zeros(1)
    else:
        sorted_levs = lev.ravel()[idx]
    cum_max, cum_min = np.maximum.accumulate(Xs, axis=0), np.minimum.accumulate(Xs, axis=0)
    j = np.maximum(np.searchsorted(sorted_levs, levels, side="right") - 1, 0)
    consts = ((d[:, None] / d[None, :]).ravel(), L, max_speed_mm_s / float(np.linalg.norm(gain[:3] / d[:3])),
              max_rate_deg_s / float(np.linalg.norm(gain[3:] / d[3:])))
    return _suprema_at(levels, cum_max[j], cum_min[j], *consts)


def _fmt(pose: NDArray) -> str:
    return "(" + ", ".join(f"{x:.1f}" for x in pose) + ") mm, deg"


def norm_forms(X: NDArray, d: NDArray, a_t: float, a_r: float) -> tuple[float, float]:
    """rho = sup ||I - M diag(alpha)||∞ over the samples X (n, 5, 5) and the 4 corners; mu = sup ||M||∞."""
    if X.shape[0] == 0:
        return math.nan, math.nan
    M = X * (d[:, None] / d[None, :])
    mu = float(np.max(np.sum(np.abs(M), axis=-1)))
    rho = 0.0
    for at in (a_t, 1.0):
        for ar in (a_r, 1.0):
            Ma = M * np.array([at, at, at, ar, ar])
            rho = max(rho, float(np.max(np.sum(np.abs(np.eye(5) - Ma), axis=-1))))
    return rho, mu


# --- radii ------------------------------------------------------------------------------------

_RADIUS_CAP_MM, _RADIUS_CAP_DEG, _RADIUS_POINTS = 1000.0, 90.0, 40
#: Grid steps of a radius path (to 2.5 x its linearised radius).
RADIUS_POINTS = _RADIUS_POINTS


def _radius(rig: Rig, goal: GoalState, off: NDArray, poses: NDArray, d: NDArray, c: float) -> NDArray:
    """Largest sampled r per path (P,) such that every point up to r is in Omega_c: ``poses`` is (P, K)
    tuples (p (P, K, 3), R (P, K, 3, 3)) at r = the grid; returns the index of the last inside point."""
    p, R = poses
    P_, K_ = p.shape[:2]
    res = features(rig, p.reshape(-1, 3), R.reshape(-1, 3, 3), off, margin_px=MARGIN_PX)
    z = np.max(np.abs(feature_error5(res.s, goal.s)) * d, axis=-1)
    inside = np.logical_and.accumulate((res.valid & (z <= c)).reshape(P_, K_), axis=1)
    return np.sum(inside, axis=1)  # points inside, from the first one on


@dataclass(frozen=True, eq=False)
class RadiusPaths:
    """The paths the radii are measured on: translations of p1 along ``dirs`` (P, 3) unit world vectors up to
    ``r_max_mm`` (P,), and rotations of the line about ``axes`` (Q, 3) unit world vectors at p1 up to
    ``r_max_deg`` (Q,) (the first four: +-world x, +-world z; then axes normal to d*), each on a grid of
    :data:`_RADIUS_POINTS` steps (2.5 x the linearised radius, capped)."""

    dirs: NDArray
    r_max_mm: NDArray
    axes: NDArray
    r_max_deg: NDArray


def radius_paths(rig: Rig, goal: GoalState, off: NDArray, d: NDArray, c: float, Js0: NDArray,
                 rng: np.random.Generator) -> RadiusPaths:
    """The seeded paths of :func:`radii` (the same in the sampled and the verified mode)."""
    dirs = rng.normal(size=(26, 3))
    dirs = np.concatenate([np.eye(3), -np.eye(3), dirs / np.linalg.norm(dirs, axis=1, keepdims=True)])
    lin = c / np.max(np.abs((d[:, None] * Js0[:, :3]) @ dirs.T), axis=0)
    r_mm = np.minimum(2.5 * lin, _RADIUS_CAP_MM)
    a = np.cross(goal.d, [1.0, 0.0, 0.0] if abs(goal.d[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(goal.d, a)
    phi = np.arange(24) * (2 * np.pi / 24) + rng.uniform(0, 2 * np.pi / 24)
    axes = np.concatenate([np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 0, 1.0], [0, 0, -1.0]]),
                           np.cos(phi)[:, None] * a + np.sin(phi)[:, None] * b])
    # Grid to 2.5x the linearised radius of each axis (slope of D e from a 1e-3 deg rotation).
    w = np.radians(1e-3) * axes
    res = features(rig, np.broadcast_to(goal.p_m, (len(axes), 3)), rotation_from_vector(w) @ goal.R, off)
    slope = np.max(np.abs(feature_error5(res.s, goal.s)) * d, axis=-1) / 1e-3  # per deg
    r_deg = np.minimum(2.5 * c / np.maximum(slope, 1e-12), _RADIUS_CAP_DEG)
    return RadiusPaths(dirs, r_mm, axes, r_deg)


def radius_dicts(r_mm: NDArray, r_deg: NDArray) -> tuple[dict[str, float], dict[str, float]]:
    """The radii's records from the radius per path (P,) mm and (Q,) deg of :class:`RadiusPaths`."""
    radius_mm = {"overall": float(r_mm.min()),
                 **{name: float(min(r_mm[i], r_mm[i + 3])) for i, name in enumerate(_AXIS_NAMES)}}
    radius_deg = {"overall": float(r_deg[4:].min()), "rot X": float(min(r_deg[0], r_deg[1])),
                  "rot Z": float(min(r_deg[2], r_deg[3]))}
    return radius_mm, radius_deg


def radii(rig: Rig, goal: GoalState, off: NDArray, d: NDArray, c: float, Js0: NDArray,
          rng: np.random.Generator) -> tuple[dict[str, float], dict[str, float]]:
    """Sampled radii (mm, deg) of Omega_c on the paths of :func:`radius_paths`: the last grid point before the
    first one outside (an over-estimate: the points between grid points are not checked)."""
    if c <= 0:
        return {"overall": 0.0, "X": 0.0, "Y": 0.0, "Z": 0.0}, {"overall": 0.0, "rot X": 0.0, "rot Z": 0.0}
    paths = radius_paths(rig, goal, off, d, c, Js0, rng)
    dirs, axes = paths.dirs, paths.axes
    grid = np.linspace(0.0, 1.0, _RADIUS_POINTS + 1)[None, :] * paths.r_max_mm[:, None]  # (P, K)
    p = goal.p_m + grid[..., None] * dirs[:, None, :] * 1e-3
    R = np.broadcast_to(goal.R, p.shape[:2] + (3, 3))
    n_in = _radius(rig, goal, off, (p, R), d, c)
    r_mm = np.where(n_in > 0, grid[np.arange(len(dirs)), np.maximum(n_in - 1, 0)], 0.0)
    grid = np.linspace(0.0, 1.0, _RADIUS_POINTS + 1)[None, :] * paths.r_max_deg[:, None]  # (P, K) deg
    w = np.radians(grid)[..., None] * axes[:, None, :]
    R = rotation_from_vector(w) @ goal.R
    p = np.broadcast_to(goal.p_m, R.shape[:2] + (3,))
    n_in = _radius(rig, goal, off, (p, R), d, c)
    r_deg = np.where(n_in > 0, grid[np.arange(len(axes)), np.maximum(n_in - 1, 0)], 0.0)
    return radius_dicts(r_mm, r_deg)

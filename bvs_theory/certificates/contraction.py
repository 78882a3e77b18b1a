"""Certified convergence region of the Cartesian-level DP law (docs/theory/certificate.md).

The law ``dx_k = -T K S e_{k-L}`` (then :func:`~bvs_theory.control.saturate`) in the
weighted error ``z = D e`` is ``z_{k+1} = z_k - M̄_k z_{k-L}`` with ``M(y) = T D Js(y) K S D⁻¹``.
If ``q = ||A + L B B||∞ < 1`` (or ``q = rho + L mu² < 1``), A and B the elementwise suprema of
``|I - M diag(alpha)|`` and ``|M|`` over ``Omega_c`` (the connected component of the goal in
``{||D e||∞ <= c}``) and over the saturation corners ``alpha``, every start at rest in
``Omega_c`` converges, the window maximum of ``||z||∞`` falling per ``2L+1`` ticks by the factor
``1 - alpha_min (1 - q)``.

Public API (stable; the sweeps, the proof notebook and the properties call it):

* :func:`certify` ``(config, *, method="sampled", samples=DEFAULT_SAMPLES, seed=0) -> Certificate``;
* :func:`assess` ``(cert, config, pose_mm_deg=None) -> Assessment``: is a start certified, its
  ratio ``||D e(y0)||∞ / c*`` and its tick bound; :func:`start_ratio` and :func:`ticks_bound`
  are its two parts;
* :func:`latency_ticks`, :func:`certificate_key` (the cache key of the inputs :func:`certify`
  reads), :func:`M_of`, :func:`perron_weights`, :func:`goal_state`.

State ``y = (p1, d)``: the tool point (m, world frame) and the unit direction of the marker line
p1 -> p2 (world frame); rotation about the line changes no feature. Steps and Jacobian columns are
``(X, Y, Z [mm], rot X, rot Z [deg])``: a translation of p1 and a rotation about world x / z at
p1, as the law commands them. Errors and the weights follow ``(u1, u2, v1, th1, th2)``
(px, px, px, deg, deg). The sampled mode is an *over-estimate* of c* (it checks samples of
Omega_c, not all of it); the verified mode (:mod:`bvs_theory.certificates.intervals`) is a lower bound.

The tick bound of a start uses q of the smallest profiled region containing it
(:attr:`Certificate.profile`): the nested Omega_c' (c' < c*) are certified too, with smaller q.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvs_theory.certificates.intervals import chart, goal_offsets, verified_level, verified_radii, verified_start
from bvs_theory.certificates.problem import (
    CERTIFICATE_METHODS,
    MARGIN_PX,
    GoalState,
    Level,
    Problem,
    certificate_key,
    goal_state,
    latency_ticks,
    make_problem,
    problem_on,
)
from bvs_theory.certificates.sampling import (
    Samples,
    apply_step,
    join_marches,
    level_scan,
    march,
    norm_forms,
    radii,
    suprema,
    suprema_at_levels,
    unit_directions,
)
from bvs_theory.certificates.uncertainty import RigUncertainty, draw_rigs, uncertainty_of
from bvs_theory.config import Config, ConfigError
from bvs_theory.core.geometry import cross3, pose_mm_deg_to_position_rotation, rotation_from_vector
from bvs_theory.vision.camera import Rig
from bvs_theory.vision.features import PER_MM_DEG, SELECT5_NAMES, feature_error5, features, image_jacobian5

__all__ = ["DEFAULT_SAMPLES", "DEFAULT_RIGS", "MARGIN_PX", "METHODS", "Certificate", "Assessment", "GoalState",
           "certify", "assess", "start_ratio", "ticks_bound", "latency_ticks", "certificate_key", "M_of",
           "perron_weights", "goal_state", "apply_step", "level_scan"]

#: Rays from the goal a sampled certificate marches by default.
DEFAULT_SAMPLES = 64
#: Seeded uniform rigs of an uncertainty box a sampled robust certificate checks (after the 16 misalignment
#: corners, :func:`~bvs_theory.certificates.uncertainty.draw_rigs`).
DEFAULT_RIGS = 16
METHODS = CERTIFICATE_METHODS
_LEVELS_COARSE = np.geomspace(0.05, 3000.0, 20)  # ray parameter t (~ level) of the first pass
_LEVELS_FINE = 24  # points of the second pass, linear up to 1.5 x the first pass's level
_PERRON_EPS = (1e-2, 0.1)  # Perron weights of P + eps rho E
#: At most this many steps of the weights' fixed point D -> Omega_c -> A, B -> D (it stops when the region
#: stops growing).
FIXED_POINT_ITERATIONS = 8
_POINT_SCALES = (0.3, 0.1)


@dataclass(frozen=True, eq=False, kw_only=True)
class Certificate:
    """The certificate of one config (docs/theory/certificate.md); every field is a ``--json`` key.

    Attributes
    ----------
    law : str
        ``"dp, cartesian"`` whatever the config's own method and level.
    weights : ndarray (5,)
        ``d_i`` (1/px, 1/px, 1/px, 1/deg, 1/deg) in the order u1, u2, v1, th1, th2; ``min_i d_i tol_i = 1``.
    A, B : ndarray (5, 5)
        Elementwise suprema of ``|I - M diag(alpha)|`` and ``|M|`` over Omega_c (z coordinates).
    rho, mu : float
        ``sup ||I - M diag(alpha)||∞`` and ``sup ||M||∞`` over Omega_c (pointwise norms).
    latency_ticks : int
        L, the age in control ticks of the error the law uses.
    condition : str
        ``"elementwise"`` (``q = ||A + L B B||∞``) or ``"norm"`` (``q = rho + L mu²``): the smaller.
    contraction : float
        q at the level (at the goal when there is no certificate).
    level : float
        c* in tolerances (0 if there is no certificate).
    method : str
        ``"sampled"`` (an over-estimate of c*) or ``"verified"`` (a lower bound).
    samples : int
        Rays from the goal that were marched.
    radius_mm, radius_deg : dict
        ``{"overall", "X", "Y", "Z"}`` (mm) and ``{"overall", "rot X", "rot Z"}`` (deg): the largest
        sampled translation of p1 / rotation of the line (about axes normal to it; per axis about
        world x, z) that stays in Omega_c. Capped at 1000 mm and 90 deg, on seeded paths to 2.5 x the
        linearised radius. Sampled: 41 points per path (an over-estimate). Verified: proven by boxes
        (80 pieces per path, every piece enclosed and proven inside the level set on every rig of the
        box, :func:`~bvs_theory.certificates.intervals.verified_radii`): a lower bound along each path.
    signs : ndarray (5,)
        S: signs of the diagonal of Js at the goal.
    alpha_min : float
        Smallest saturation scale of a step inside Omega_c (translation or rotation).
    reason : str or None
        Why there is no certificate (None when there is one).
    limit : str
        What bounded the level (the first violation found, with its pose).
    goal_pose_mm_deg : ndarray (6,)
    key : str
        :func:`certificate_key` of the config (and rig uncertainty) it was made for.
    uncertainty : dict
        The half-widths of the box of rigs covered (:meth:`RigUncertainty.to_dict`: ``misalignment_deg``,
        ``centre_mm``, ``focal_pct``, ``principal_px`` per camera, ``marker_mm``); all zero for the
        configured rig alone. With a box, every other field is the worst over its rigs: the smallest level,
        the bounds of the rig with the largest q at it, the smallest radii.
    rigs : int
        Rigs checked: 1 for the configured rig; the configured rig and the drawn ones for a box (sampled).
    profile : dict
        ``{"level", "contraction", "alpha_min"}``: lists, q and alpha_min of the nested regions
        Omega_c' for increasing levels c' <= c* (the last is c* itself). Omega_c' is certified with its
        own q; :func:`ticks_bound` uses the smallest profiled c' at or above a start's level.
    """

    law: str
    weights: NDArray[np.float64]
    A: NDArray[np.float64]
    B: NDArray[np.float64]
    rho: float
    mu: float
    latency_ticks: int
    condition: str
    contraction: float
    level: float
    method: str
    samples: int
    radius_mm: dict[str, float]
    radius_deg: dict[str, float]
    signs: NDArray[np.float64]
    alpha_min: float
    reason: str | None
    limit: str
    goal_pose_mm_deg: NDArray[np.float64]
    key: str
    profile: dict[str, list[float]]
    uncertainty: dict[str, Any] = dataclasses.field(default_factory=lambda: RigUncertainty().to_dict())
    rigs: int = 1

    @property
    def certified(self) -> bool:
        """A certificate exists (level > 0)."""
        return self.level > 0

    def to_dict(self) -> dict[str, Any]:
        """Every field as JSON-ready plain types (lists, floats, str, None); every key always present."""
        out: dict[str, Any] = {}
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if isinstance(value, np.ndarray):
                value = value.tolist()
            elif isinstance(value, dict):
                value = {k: (list(map(float, v)) if isinstance(v, list | tuple) else float(v))
                         for k, v in value.items()}
            elif isinstance(value, np.generic):
                value = value.item()
            out[name] = value
        return out


@dataclass(frozen=True, kw_only=True)
class Assessment:
    """Whether a start pose is certified: ``start_ratio = ||D e(y0)||∞ / c*`` (inf without a certificate
    or for a start not seen), ``start_certified``, ``ticks_bound`` (None unless certified) and ``reason``."""

    start_ratio: float
    start_certified: bool
    ticks_bound: int | None
    reason: str | None

    def to_dict(self) -> dict[str, Any]:
        return {"start_ratio": self.start_ratio, "start_certified": self.start_certified,
                "ticks_bound": self.ticks_bound, "start_reason": self.reason}


def _rotation_taking(a: NDArray, b: NDArray) -> NDArray:
    """Rotations (N, 3, 3) taking unit vectors ``a`` (3,) to ``b`` (N, 3) by the shortest arc."""
    axis = cross3(np.broadcast_to(a, b.shape), b)
    sin_a = np.linalg.norm(axis, axis=-1)
    cos_a = b @ a
    w = axis * (np.arctan2(sin_a, cos_a) / np.where(sin_a > 1e-15, sin_a, 1.0))[:, None]
    flip = (sin_a <= 1e-15) & (cos_a < 0)  # antiparallel: half a turn about any normal axis
    if flip.any():
        normal = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        w[flip] = np.pi * normal / np.linalg.norm(normal)
    return rotation_from_vector(w)


def M_of(rig: Rig, p1_m: ArrayLike, d: ArrayLike, p2_offset_m: ArrayLike, *, period_s: float,
         gain_per_s: ArrayLike, signs: ArrayLike, weights: ArrayLike) -> NDArray[np.float64]:
    """``M(y) = T D Js(y) K S D⁻¹`` of N states ``y = (p1, d)`` (docs/theory/certificate.md).

    Parameters
    ----------
    rig : Rig
    p1_m : array_like, shape (N, 3)
        Tool point, m, world frame.
    d : array_like, shape (N, 3)
        Unit direction p1 -> p2, world frame. The tool orientation used is the shortest rotation
        taking the tool-frame offset direction to ``d`` (rotation about the line changes no feature).
    p2_offset_m : array_like, shape (3,)
    period_s : float
        T = 1 / rate_hz.
    gain_per_s, signs, weights : array_like, shape (5,)
        K (mm/px/s, deg/deg/s), the diagonal of S, D (1/px, 1/deg).

    Returns
    -------
    M : ndarray, shape (N, 5, 5)
        Dimensionless; rows u1, u2, v1, th1, th2; columns X, Y, Z, rot X, rot Z.
    """
    off = np.asarray(p2_offset_m, dtype=float)
    p = np.atleast_2d(np.asarray(p1_m, dtype=float))
    dd = np.atleast_2d(np.asarray(d, dtype=float))
    R = _rotation_taking(off / np.linalg.norm(off), dd / np.linalg.norm(dd, axis=-1, keepdims=True))
    return _scaled(image_jacobian5(rig, p, R, off) * PER_MM_DEG, period_s, gain_per_s, signs, weights)


def _scaled(Js: NDArray, period_s: float, gain_per_s: ArrayLike, signs: ArrayLike, weights: ArrayLike) -> NDArray:
    w = np.asarray(weights, dtype=float)
    ks = np.asarray(gain_per_s, dtype=float) * np.asarray(signs, dtype=float)
    return period_s * (w[:, None] * Js) * (ks / w)[None, :]


def perron_weights(P: ArrayLike, tolerance: ArrayLike, eps: float = 1e-3) -> NDArray[np.float64]:
    """Weights D (5,) that make ``||D P D⁻¹||∞`` the Perron root of ``P + eps rho E`` (docs/theory/certificate.md).

    ``P`` (5, 5) >= 0 in unweighted coordinates (``P = A0 + L B0 B0``, A0 and B0 the suprema with
    D = I); E is the all-ones matrix in tolerance units (``z = e / tol``) and rho the Perron root of
    P there. ``eps > 0`` makes the matrix positive, so its Perron vector v > 0 exists and D = diag(1/v)
    attains ``||D (P + eps rho E) D⁻¹||∞ = its Perron root <= rho + 5 eps rho``: slightly off the
    infimum ``rho(P)``, which a block-triangular P does not attain; ``eps = inf`` gives ``D = 1/tol``.
    Normalised so that ``min_i d_i tol_i = 1``.
    """
    tol = np.asarray(tolerance, dtype=float)
    if np.isinf(eps):
        return 1.0 / tol
    Pt = np.asarray(P, dtype=float) * (tol[None, :] / tol[:, None])  # diag(1/tol) P diag(tol)
    rho = max(float(np.max(np.abs(np.linalg.eigvals(Pt)))), 1e-300)
    values, vectors = np.linalg.eig(Pt + eps * rho / 5.0)
    v = np.abs(vectors[:, int(np.argmax(values.real))].real)
    d = 1.0 / (np.maximum(v, 1e-300) * tol)
    return d / np.min(d * tol)


# --- certify ----------------------------------------------------------------------------------

def certify(config: Config, *, method: str = "sampled", samples: int = DEFAULT_SAMPLES, seed: int = 0,
            uncertainty: RigUncertainty | None = None, rigs: int = DEFAULT_RIGS,
            signs: ArrayLike | None = None, fixed_point: int = FIXED_POINT_ITERATIONS) -> Certificate:
    """Certify the Cartesian-level DP law of ``config`` (docs/theory/certificate.md).

    Reads the cameras (``config.rig()``), the markers, ``[scenario] desired_pose``, ``[controller]
    gain_per_s``, ``rate_hz``, ``tolerance``, ``max_speed_mm_s``, ``max_rate_deg_s`` and ``[sensing]
    frame_rate_hz``, ``latency_frames``; the config's own method and level are ignored (the law is
    ``"dp, cartesian"``). Same config, seed and samples: same certificate.

    Sampled mode: ``samples`` rays from the goal (the 10 axis directions and the 32 corners of the
    cube first, then seeded uniform ones) in linearised z-space, ``y = y* ⊕ t (D Js(y*))⁻¹ u`` with
    ``||u||∞ = 1``, marched on a geometric grid of t (0.05 to 3000) and then a linear one up to 1.5 x
    the level found on it; a sample's level is the running maximum of ``||D e||∞`` along its ray (the
    ray's points up to it are in the same component); c* is the largest sampled level below which
    every sample meets ``q < 1`` with the running suprema (and the saturation of that level), no ray
    has left the view with :data:`MARGIN_PX` and ``c < 180 d_th``. Cost: 2 marches of ``samples x 44``
    states (features; ``image_jacobian5`` only where a scan reaches, :meth:`Samples.fill`) and 9 level
    scans; about 0.1 s of CPU with the default 64 rays on a loaded 2-core machine
    (``benchmarks/bench_certificate.py``).

    Weights (the fixed point D -> Omega_c -> A, B -> D of docs/theory/certificate.md, iterated up to
    ``fixed_point`` steps): D0 = the Perron
    weights of the goal's ``|I - M| + L |M||M|``; its region is sampled; from that region's A0, B0,
    candidates :func:`perron_weights` of ``A0 + L B0 B0`` (eps in {1e-2, 0.1}) with the point
    weights scaled by 0.3 and 0.1 (four candidates; the unscaled ones and eps = inf, D = 1/tol, were
    dropped: they never won on the shipped configs and seven variants of them, see the commit log),
    scored on the same samples by the region's size ``sum_i
    log(c / (d_i tol_i))``; the best is sampled again on its own rays and accepted when its region (scored on
    its own rays) is larger and its level not lower; from it the next step starts, until a step is not
    accepted (on paper_exp the second step would trade level for region and is refused; on paper_sim it
    raises the level). **A sampled level over-estimates c*.**

    Verified mode: the sampled certificate's D, then :func:`bvs_theory.certificates.intervals.verified_level`
    (interval bounds over boxes covering Omega_c), a lower bound on c*; the radii, the profile (the levels
    verified on the way) and :func:`assess` of a start come from boxes too, never from samples.

    Robust (docs/theory/robust.md): ``uncertainty`` (default: the config's ``[uncertainty]``,
    :func:`~bvs_theory.certificates.uncertainty.uncertainty_of`) is a box of rigs. All zero: the
    configured rig alone, exactly the certificate above. Otherwise the weights D are chosen on the
    configured rig as above and kept, with K, S, T and L, on every rig of the box; the goal is re-taught on
    each. Sampled: the configured rig, the 16 misalignment corners and ``rigs`` seeded uniform rigs
    (:func:`~bvs_theory.certificates.uncertainty.draw_rigs`, seeded by ``seed``), each sampled on the
    same rays; c* = the smallest of their sampled levels (**an over-estimate** of the box's c*), A, B
    and q those of the rig with the largest q at c*, the radii the smallest at c*. Verified: the rig
    parameters enter the enclosures as interval variables with mean-value forms (docs/theory/robust.md);
    the level, q and the radii hold on every rig of the box (the marker offset is not covered).

    ``signs`` (5,) of +-1: the S the law uses when given (default: the signs of Js's diagonal at the goal
    on the configured rig, what the probing move finds); a wrong S is not certified.

    Raises
    ------
    ValueError
        Unknown ``method``, ``samples < 1``, ``rigs < 0``, ``signs`` not 5 values of +-1, rates not whole
        multiples.
    ConfigError
        No ``[scenario]``, or the goal is not visible in both cameras with :data:`MARGIN_PX` (on some rig
        of the box: names ``[uncertainty]``).
    """
    prob = make_problem(config, method, samples)
    unc = uncertainty_of(config) if uncertainty is None else uncertainty
    if not isinstance(unc, RigUncertainty):
        raise ValueError(f"uncertainty must be a RigUncertainty, got {type(unc).__name__}")
    if isinstance(rigs, bool) or not isinstance(rigs, int | np.integer) or rigs < 0:
        raise ValueError(f"rigs must be an integer >= 0, got {rigs!r}")
    prob = dataclasses.replace(prob, key=certificate_key(config, unc.to_dict()))
    if signs is not None:
        S = np.asarray(signs, dtype=float)
        if S.shape != (5,) or not np.all(np.abs(S) == 1):
            raise ValueError(f"signs must be 5 values of +1 or -1, got {np.asarray(signs).tolist()}")
        prob = dataclasses.replace(prob, signs=S)
    drawn = [] if unc.is_zero else draw_rigs(unc, prob.rig, prob.off, int(rigs), np.random.default_rng([seed, 1]))
    box = [problem_on(prob, r.rig, r.off) for r in drawn]  # the goal seen on every rig: before any work
    rng = np.random.default_rng(seed)
    K_S = prob.gain * prob.signs
    X0 = prob.T * prob.Js0 * K_S[None, :]
    absX = np.abs(X0)
    P0 = np.abs(np.eye(5) - X0) + prob.L * absX @ absX
    d = perron_weights(P0, prob.tol)
    u = unit_directions(samples, rng)
    sam, scan = _sample(prob, d, u)
    best = (_volume(scan, d, prob.tol), d, sam, scan)
    for _ in range(fixed_point):  # D -> Omega_c -> A, B -> D until the region stops growing
        d_new = _best_weights(sam, d, scan, prob)
        if d_new is None:
            break
        sam_new, scan_new = _sample(prob, d_new, u)  # Omega_c of the new weights, sampled on its own rays
        volume = _volume(scan_new, d_new, prob.tol)
        if volume <= best[0] + 1e-9 or scan_new.c < best[3].c:  # a larger region, never a lower level
            break
        best = (volume, d_new, sam_new, scan_new)
        d, sam, scan = d_new, sam_new, scan_new
    _, d, sam, scan = best  # the joined scan of _sample carries the profile already
    if box:
        return _robust(prob, box, d, u, sam, scan, method, samples, seed, unc)
    if method == "verified":

        ver = verified_level(prob, d, scan, sam)
        return _certificate(prob, d, ver, None, "verified", samples, rng)
    return _certificate(prob, d, scan, sam, "sampled", samples, rng)


def _robust(prob: Problem, box: list[Problem], d: NDArray, u: NDArray, sam: Samples, scan: Level, method: str,
            samples: int, seed: int, unc: RigUncertainty) -> Certificate:
    """The robust certificate over the configured rig ``prob`` and the rigs ``box`` (weights ``d``): sampled on
    each rig; verified over the whole box by interval parameters (:func:`verified_level`)."""
    if method == "verified" and unc.marker_mm > 0:
        raise ValueError("[uncertainty] marker_mm: a verified certificate does not cover an uncertain marker offset")
    if unc.marker_mm == 0 and not goal_offsets(prob, unc)[2]:
        raise ConfigError(f"[uncertainty] the box is too wide: [scenario] desired_pose is not proven visible in both "
                          f"cameras with a {MARGIN_PX:g} px margin on every rig of it")
    runs = [(prob, sam, scan)] + [(p, *_sample(p, d, u)) for p in box]
    c = min(r[2].c for r in runs)
    worst = min(runs, key=lambda r: r[2].c)
    if c <= 0:
        cert = _certificate(worst[0], d, worst[2], worst[1], "sampled", samples, np.random.default_rng(seed))
        return dataclasses.replace(cert, key=prob.key, uncertainty=unc.to_dict(), rigs=len(runs),
                                   signs=prob.signs.copy())
    levels = np.array([p[0] for p in worst[2].profile if p[0] < c] + [c])
    per_rig = [suprema_at_levels(s_, d, p.gain, p.L, p.speed, p.rate, levels) for p, s_, _ in runs]
    qs = np.max(np.stack([r[2] for r in per_rig]), axis=0)  # (m,): the worst rig at each level
    a_min = np.minimum(per_rig[0][3], per_rig[0][4])  # the saturation depends on the level, not the rig
    k = int(np.argmax([r[2][-1] for r in per_rig]))
    A, B, q, a_t, a_r = (x[-1] for x in per_rig[k])
    p_k, s_k, _ = runs[k]
    z = np.where(s_k.ok, np.max(np.abs(s_k.e) * d, axis=-1), np.inf)
    inside = s_k.ok & (np.maximum.accumulate(z, axis=1) <= c)
    lev = Level(c=float(c), A=A, B=B, q=float(q), alpha_t=float(a_t), alpha_r=float(a_r), inside=inside,
                limit=f"the worst of {len(runs)} rigs: {worst[2].limit}",
                profile=tuple((float(lv), float(qv), float(av)) for lv, qv, av in zip(levels, qs, a_min, strict=True)))
    if method == "verified":  # the level, its bounds and the radii proven on every rig of the box at once
        ver = verified_level(prob, d, lev, sam, uncertainty=unc)
        cert = _certificate(prob, d, ver, None, "verified", samples, np.random.default_rng(seed), unc)
        return dataclasses.replace(cert, key=prob.key, uncertainty=unc.to_dict(), rigs=len(runs),
                                   signs=prob.signs.copy())
    cert = _certificate(p_k, d, lev, s_k, "sampled", samples, np.random.default_rng(seed))
    radius_mm, radius_deg = dict(cert.radius_mm), dict(cert.radius_deg)
    for p, _, _ in runs:
        r_mm, r_deg = radii(p.rig, p.goal, p.off, d, c, p.Js0, np.random.default_rng(seed))
        radius_mm = {name: min(v, r_mm[name]) for name, v in radius_mm.items()}
        radius_deg = {name: min(v, r_deg[name]) for name, v in radius_deg.items()}
    return dataclasses.replace(cert, key=prob.key, uncertainty=unc.to_dict(), rigs=len(runs), radius_mm=radius_mm,
                               radius_deg=radius_deg, signs=prob.signs.copy())


def _scan(sam: Samples, d: NDArray, prob: Problem, profile: bool = False, level_hint: float | None = None) -> Level:
    return level_scan(sam.e, sam.X, sam.ok, sam.pose, d, prob.gain, prob.L, prob.speed, prob.rate, profile=profile,
                      fill=sam.fill, done=sam.done, level_hint=level_hint)


def _sample(prob: Problem, d: NDArray, u: NDArray) -> tuple[Samples, Level]:
    """March the rays ``u`` (R, 5) for weights ``d``: geometric in t, then linear up to 1.5 x the level."""
    K_S = prob.gain * prob.signs
    directions = np.linalg.solve(d[:, None] * prob.Js0, u.T).T  # (R, 5): mm, deg per unit of t
    sam = march(prob.rig, prob.goal, prob.off, directions[:, None, :] * _LEVELS_COARSE[None, :, None], K_S, prob.T)
    scan = _scan(sam, d, prob)
    t_fine = np.linspace(0.0, 1.5 * max(scan.c, _LEVELS_COARSE[0]), _LEVELS_FINE + 1)[1:]
    fine = march(prob.rig, prob.goal, prob.off, directions[:, None, :] * t_fine[None, :, None], K_S, prob.T)
    order = np.argsort(np.concatenate([_LEVELS_COARSE, t_fine]), kind="stable")
    sam = join_marches(sam, fine).reordered(order)
    return sam, _scan(sam, d, prob, profile=True, level_hint=scan.c if scan.c > 0 else None)


def _volume(lev: Level, w: NDArray, tol: NDArray) -> float:
    """log of the region's size in e-space, ``prod_i c / d_i`` in tolerances (-inf without a level)."""
    return -math.inf if lev.c <= 0 else 5 * math.log(lev.c) - float(np.sum(np.log(w * tol)))


def _best_weights(sam: Samples, d: NDArray, scan: Level, prob: Problem) -> NDArray | None:
    """One step of the fixed point D -> Omega_c -> A0, B0 -> D (docs/theory/certificate.md) on the samples of D.

    A0, B0: the suprema on the sampled Omega_c (at the goal alone without a level), unweighted.
    Candidates: :func:`perron_weights` of ``A0 + L B0 B0`` for each eps of :data:`_PERRON_EPS`, each
    also with the three point weights scaled by :data:`_POINT_SCALES` (u1, u2, v1 hardly move th1, th2:
    lighter point weights cost little in q and widen the region in position). Returns the candidate
    with the largest :func:`_volume` if it beats ``d``'s, else None.
    """
    if scan.c > 0:
        A0, B0 = scan.A * (d[None, :] / d[:, None]), scan.B * (d[None, :] / d[:, None])
    else:
        first = np.zeros_like(sam.ok)
        first[:, 0] = sam.ok[:, 0]
        X0 = sam.fill_where(first)
        A0, B0 = np.max(np.abs(np.eye(5) - X0), axis=0), np.max(np.abs(X0), axis=0)
    P0 = A0 + prob.L * B0 @ B0
    sam.fill(np.flatnonzero(sam.ok))  # the candidates reach most samples: compute the rest at once
    best, best_volume = None, _volume(scan, d, prob.tol)
    for eps in _PERRON_EPS:
        base = perron_weights(P0, prob.tol, eps)
        for scale in _POINT_SCALES:
            w = base * np.array([scale, scale, scale, 1.0, 1.0])
            w = w / np.min(w * prob.tol)
            vol = _volume(_scan(sam, w, prob), w, prob.tol)
            if vol > best_volume + 1e-9:
                best, best_volume = w, vol
    return best


def _certificate(prob: Problem, d: NDArray, lev: Any, sam: Samples | None, method: str, samples: int,
                 rng: np.random.Generator, uncertainty: RigUncertainty | None = None) -> Certificate:
    if lev.c > 0:
        X_in = sam.fill_where(lev.inside) if sam is not None else None
        rho, mu = (lev.rho, lev.mu) if X_in is None else norm_forms(X_in, d, lev.alpha_t, lev.alpha_r)
        q_norm = rho + prob.L * mu**2
        condition, q = ("norm", q_norm) if q_norm < lev.q else ("elementwise", lev.q)
        reason = None
    else:  # report the goal's own numbers
        X0 = (prob.T * prob.Js0 * (prob.gain * prob.signs)[None, :])[None]
        A, B, qg = suprema(X0, X0, np.abs(X0), np.ones(1), np.ones(1), d, prob.L)
        rho, mu = norm_forms(X0, d, 1.0, 1.0)
        condition, q = ("norm", rho + prob.L * mu**2) if rho + prob.L * mu**2 < qg[0] else ("elementwise", float(qg[0]))
        reason = f"no certified level: {lev.limit}" if q < 1 else (
            f"q = {q:.4f} >= 1 at the goal itself (row "
            f"{SELECT5_NAMES[int(np.argmax(np.sum(A[0] + prob.L * B[0] @ B[0], axis=-1)))]})")
        lev = Level(c=0.0, A=A[0], B=B[0], q=float(qg[0]), alpha_t=1.0, alpha_r=1.0, inside=np.zeros((1, 1), bool),
                    limit=lev.limit)
    if method == "verified":  # proven by boxes on every rig of the box
        radius_mm, radius_deg = verified_radii(prob, d, lev.c, rng, uncertainty=uncertainty)
    else:
        radius_mm, radius_deg = radii(prob.rig, prob.goal, prob.off, d, lev.c, prob.Js0, rng)
    profile = [p for p in lev.profile if p[0] < lev.c] + ([(lev.c, float(q), min(lev.alpha_t, lev.alpha_r))]
                                                          if lev.c > 0 else [])
    return Certificate(law="dp, cartesian", weights=d, A=lev.A, B=lev.B, rho=float(rho), mu=float(mu),
                       latency_ticks=prob.L, condition=condition, contraction=float(q), level=float(lev.c),
                       method=method, samples=int(samples), radius_mm=radius_mm, radius_deg=radius_deg,
                       signs=prob.signs.copy(), alpha_min=float(min(lev.alpha_t, lev.alpha_r)), reason=reason,
                       limit=lev.limit, goal_pose_mm_deg=prob.goal_pose.copy(), key=prob.key,
                       profile={"level": [p[0] for p in profile], "contraction": [p[1] for p in profile],
                                "alpha_min": [p[2] for p in profile]})


# --- starts -----------------------------------------------------------------------------------

_PATH_POINTS = 64


def ticks_bound(cert: Certificate, ratio: float) -> int | None:
    """Ticks until a certified start at ``ratio`` is within tolerance (docs/theory/certificate.md):
    ``(2L+1) ceil(log(ratio c*) / -log(1 - alpha_min (1 - q)))``, 0 when ``ratio c* <= 1`` (already
    within tolerance), None without a certificate or for ``ratio > 1`` (or not finite).

    q and alpha_min are those of the smallest profiled region Omega_c' with ``c' >= ratio c*``
    (:attr:`Certificate.profile`): a start at rest there stays in Omega_c', certified with its own q,
    never larger than the certificate's ``contraction``.
    """
    if cert.level <= 0 or not (math.isfinite(ratio) and 0 <= ratio <= 1):
        return None
    x = ratio * cert.level
    if x <= 1.0:
        return 0
    levels = cert.profile["level"] or [cert.level]
    j = min(int(np.searchsorted(levels, x * (1 - 1e-12), side="left")), len(levels) - 1)
    q = cert.profile["contraction"][j] if cert.profile["level"] else cert.contraction
    alpha = cert.profile["alpha_min"][j] if cert.profile["level"] else cert.alpha_min
    if q >= 1:
        return None
    factor = 1.0 - alpha * (1.0 - q)
    if factor <= 0:
        return 2 * cert.latency_ticks + 1
    return (2 * cert.latency_ticks + 1) * math.ceil(math.log(x) / -math.log(factor))


def start_ratio(cert: Certificate, config: Config, pose_mm_deg: ArrayLike) -> float:
    """``||D e(y0)||∞ / c*`` of a pose (mm, deg); inf without a certificate or for a pose not seen."""
    return _assess(cert, config, pose_mm_deg)[0]


def assess(cert: Certificate, config: Config, pose_mm_deg: ArrayLike | None = None) -> Assessment:
    """Is a start at rest at ``pose_mm_deg`` (default: ``[scenario] initial_pose``) certified?

    Certified when ``ratio = ||D e(y0)||∞ / c* <= 1``, the start is in Omega_c and the signs of Js's
    diagonal at the start are S. Sampled certificate: Omega_c checked on 64 points of the straight state
    path from the goal (p1 on the segment, the line direction on the great circle, every point seen with
    the margin and at level <= c*). Verified certificate: from boxes, on every rig of its box (the ratio an
    upper bound; the straight chart path from the goal cut into 64 pieces, each proven inside the level
    set and seen, :func:`~bvs_theory.certificates.intervals.verified_start`), so the tick bound is proven.
    ``config`` must be the one the certificate was made for (:func:`certificate_key`).
    """
    ratio, ok, why = _assess(cert, config, pose_mm_deg)
    return Assessment(start_ratio=ratio, start_certified=ok, ticks_bound=ticks_bound(cert, ratio) if ok else None,
                      reason=why)


def _assess(cert: Certificate, config: Config, pose_mm_deg: ArrayLike | None) -> tuple[float, bool, str | None]:
    if certificate_key(config, cert.uncertainty) != cert.key:
        raise ValueError("the certificate was made for another config (cameras, markers, goal, gains, rates "
                         "or limits differ): certify this config first")
    if pose_mm_deg is None:
        if config.scenario is None:
            raise ConfigError(f"{config.source}: section [scenario] is missing (initial_pose)")
        pose_mm_deg = config.scenario.initial_pose
    pose = np.asarray(pose_mm_deg, dtype=float)
    if pose.shape != (6,) or not np.all(np.isfinite(pose)):
        raise ValueError(f"a start pose is 6 finite numbers (X, Y, Z mm, psi, theta, phi deg), got {pose.tolist()}")
    goal = goal_state(config)
    rig, off = config.rig(), config.markers.p2_offset_m
    p0, R0 = pose_mm_deg_to_position_rotation(pose)
    d0 = R0 @ off / np.linalg.norm(off)
    t = np.linspace(0.0, 1.0, _PATH_POINTS + 1)
    axis = np.cross(goal.d, d0)
    angle = math.atan2(float(np.linalg.norm(axis)), float(goal.d @ d0))
    w = axis / max(float(np.linalg.norm(axis)), 1e-300) * angle
    p = goal.p_m + t[:, None] * (p0 - goal.p_m)
    R = rotation_from_vector(t[:, None] * w) @ goal.R
    R[-1] = R0
    res = features(rig, p, R, off, margin_px=MARGIN_PX)
    z = np.max(np.abs(feature_error5(res.s, goal.s)) * cert.weights, axis=-1)
    if not res.valid[-1]:
        return math.inf, False, "the start is not seen in both cameras with the margin"
    if cert.level <= 0:
        return math.inf, False, "no certificate"
    if cert.method == "verified":
        return _assess_verified(cert, config, pose, p0, R0)
    ratio = float(z[-1] / cert.level)
    if ratio > 1:
        return ratio, False, f"ratio {ratio:.3g} > 1"
    if not (res.valid.all() and np.all(z <= cert.level)):
        return ratio, False, "the straight path from the goal leaves Omega_c: not in its connected component"
    signs = np.sign(np.diagonal(image_jacobian5(rig, p0, R0, off)[0]))
    if not np.array_equal(signs, cert.signs):
        return ratio, False, f"the signs of Js's diagonal at the start {signs.tolist()} differ from S"
    return ratio, True, None


def _assess_verified(cert: Certificate, config: Config, pose: NDArray, p0: NDArray,
                     R0: NDArray) -> tuple[float, bool, str | None]:
    """A start against a verified certificate, from boxes (on every rig of its box): the ratio is an upper
    bound of ``||D e(y0)||∞ / c*``, and the straight chart path from the goal to the start is proven inside
    the level set piece by piece (:func:`~bvs_theory.certificates.intervals.verified_start`)."""
    prob = dataclasses.replace(make_problem(config, "verified", 1), signs=np.asarray(cert.signs, dtype=float))
    unc = RigUncertainty.from_dict(cert.uncertainty)
    off = config.markers.p2_offset_m
    if (R0 @ off / np.linalg.norm(off)) @ prob.goal.d <= 1e-6:
        return math.inf, False, "the start's line direction is not in the chart's hemisphere around the goal's"
    z, connected = verified_start(prob, cert.weights, cert.level, chart(prob, pose[None])[0], uncertainty=unc)
    ratio = z / cert.level
    if ratio > 1:
        return ratio, False, f"ratio {ratio:.3g} > 1 (an upper bound, from boxes)"
    if not connected:
        return ratio, False, "the chart path from the goal is not proven inside Omega_c by boxes"
    signs = np.sign(np.diagonal(image_jacobian5(config.rig(), p0, R0, off)[0]))
    if not np.array_equal(signs, cert.signs):
        return ratio, False, f"the signs of Js's diagonal at the start {signs.tolist()} differ from S"
    return ratio, True, None

"""Analyses of the paper's claims that need more than one run.

* :func:`fit_paper_extrinsics`: can *any* optical centre reproduce the feature values the
  paper prints (docs/theory/scenarios.md), with the project's camera conventions, intrinsics and tilts? A
  least-squares fit of each camera's centre to its printed (u, v) at the two poses of a
  scenario; a residual of a few px means "consistent", a large residual or a fit that puts
  the points behind the camera means the printed numbers contradict the conventions.
* :func:`pairing_along_path`: the true image Jacobian along a run, reduced to the numbers
  that decide whether "one feature per axis" (paper Figs. 7-8) holds: the paired
  sensitivities, the diagonal dominance of each row and the smallest singular value.
* :func:`estimator_diagnostics`: what an estimating KP law was fed (its frame pairs, their
  capture times, the innovation against the noise of a frame difference), checked against
  the noise-free truth the frames carry: how much of each feature change is noise, and
  whether that noise is correlated with the odometry change it is paired with.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvs_theory.core.geometry import pose_mm_deg_to_position_rotation
from bvs_theory.vision.camera import Camera, Intrinsics, camera1_rotation, camera2_rotation
from bvs_theory.vision.features import PER_MM_DEG, feature_error5, image_jacobian5

__all__ = ["PAPER_SCENARIOS", "PAPER_PRINTED", "ExtrinsicsFit", "fit_paper_extrinsics", "printed_error_checks",
           "PairingStats", "pairing_along_path", "estimator_diagnostics"]

#: docs/theory/scenarios.md: poses (mm, deg) and the features the paper prints for them (its own cameras).
PAPER_SCENARIOS = {
    "simulation": {
        "poses": ((242.8, -439.6, 368.7, 46.9, 36.0, 0.0), (680.3, -114.1, 269.5, 46.9, 89.2, 52.2)),
        "s": ((970.9, 178.9, -121.8, 961.0, 624.9, -36.1), (387.2, 522.3, 177.4, 527.1, 226.4, -96.6)),
    },
    "experiment": {
        "poses": ((257.7, -190.3, 406.0, -68.3, 35.3, 166.4), (333.4, -275.7, 408.6, -91.8, 35.5, 175.0)),
        "s": ((204.7, 257.1, 22.0, 790.4, 579.7, 66.6), (676.2, 442.8, -1.4, 422.6, 340.3, 88.3)),
    },
}
#: What the paper prints after each run (§Simulation and §Experiment text): final features
#: (u1, v1, th1, u2, v2, th2; px, deg), final pose (mm, xyz Euler deg) and the error vectors it
#: quotes for them; the initial and desired ones are :data:`bvs_theory.vision.analysis.PAPER_SCENARIOS`.
#: The experiment prints the same final feature vector for both methods.
PAPER_PRINTED: dict[tuple[str, str], dict[str, tuple[float, ...]]] = {
    ("sim", "dp"): {"final_s": (386.9, 522.2, 177.4, 527.8, 226.4, -96.7),
                    "final_pose": (680.6, -114.8, 269.0, 46.9, 89.5, 52.1),
                    "s_error": (-0.3, -0.1, 0.0, 0.7, 0.0, -0.1), "pose_error": (0.3, -0.7, -0.5, 0.0, 0.3, -0.1)},
    ("exp", "kp"): {"final_s": (676.1, 442.5, -1.3, 423.0, 339.8, 88.3),
                    "final_pose": (333.9, -276.0, 409.0, -92.3, 35.7, 174.1),
                    "s_error": (0.1, -0.3, -0.1, -0.4, 0.5, 0.0), "pose_error": (-0.5, 0.3, -0.4, 0.5, -0.2, 0.9)},
    ("exp", "dp"): {"final_s": (676.1, 442.5, -1.3, 423.0, 339.8, 88.3),
                    "final_pose": (333.4, -275.8, 409.0, -91.9, 35.4, 175.0),
                    "s_error": (0.3, 0.3, 0.2, 0.8, 0.4, 0.0), "pose_error": (0.0, -0.1, -0.4, 0.1, 0.1, 0.0)},
}


@dataclass(frozen=True)
class ExtrinsicsFit:
    """Best optical centre of one camera for one scenario's printed pixels.

    ``residual_px`` are the four (u, v) residuals at the two poses; ``depth_m`` the depths
    of the two points at the fit; ``consistent`` means all ``|residual|`` < ``tol_px`` with the
    points in front of the camera.
    """

    scenario: str
    camera: int
    position_mm: tuple[float, ...]
    residual_px: tuple[float, ...]
    depth_m: tuple[float, ...]
    consistent: bool
    reason: str


def fit_paper_extrinsics(scenario: str, camera: int, *, psi_deg: float | None = None,
                         tol_px: float = 15.0, restarts: int = 30, seed: int = 0) -> ExtrinsicsFit:
    """Fit camera ``camera`` (1 or 2)'s centre to the paper's printed pixels of ``scenario``.

    Intrinsics: the paper's (2560 px, (512, 384)); tilts: psi1 = -20 deg, psi2 = 60 deg unless
    ``psi_deg`` is given. Multi-start least squares (seeded); among fits with both points in
    front of the camera the best is returned, else the best overall.
    """
    if scenario not in PAPER_SCENARIOS:
        raise ValueError(f"scenario must be one of {sorted(PAPER_SCENARIOS)}, got {scenario!r}")
    if camera not in (1, 2):
        raise ValueError(f"camera must be 1 or 2, got {camera!r}")
    k = Intrinsics.from_sensor((1024, 768), (4.8, 3.6), 12.0)
    psi = np.radians(psi_deg if psi_deg is not None else (-20.0 if camera == 1 else 60.0))
    R_wc = camera1_rotation(psi) if camera == 1 else camera2_rotation(psi)
    data = PAPER_SCENARIOS[scenario]
    points = np.array([pose_mm_deg_to_position_rotation(pose)[0] for pose in data["poses"]])
    cols = [0, 1] if camera == 1 else [3, 4]
    target = np.array(data["s"])[:, cols]

    def residual(t: NDArray) -> NDArray:
        uv, _ = Camera(k, R_wc, t).project(points)
        return (uv - target).ravel()

    from scipy.optimize import least_squares  # here, not at import: a sweep worker never fits a camera

    rng = np.random.default_rng(seed)
    fits = [least_squares(residual, points.mean(0) + rng.normal(0.0, 2.0, 3)) for _ in range(restarts)]
    depths = [Camera(k, R_wc, f.x).project(points)[1] for f in fits]
    in_front = [i for i, d in enumerate(depths) if np.all(d > 0)]
    pool = in_front if in_front else range(len(fits))
    best = min(pool, key=lambda i: fits[i].cost)
    res = fits[best].fun
    ok = bool(np.all(depths[best] > 0) and np.all(np.abs(res) < tol_px))
    reason = _ordering_reason(camera, points, target) or (
        f"best fit residual {np.abs(res).max():.1f} px" + ("" if ok else f" > {tol_px} px or points behind"))
    return ExtrinsicsFit(scenario, camera, tuple(float(x) for x in np.round(fits[best].x * 1e3, 1)),
                         tuple(float(x) for x in np.round(res, 2)), tuple(float(x) for x in np.round(depths[best], 4)),
                         ok, reason)


def _ordering_reason(camera: int, points: NDArray, uv: NDArray) -> str:
    """The exact sign argument, without fitting (docs/theory/cameras.md, u0 = 512 px).

    Camera 1: ``sign(u1 - u0) = sign(Xw - x1)`` for every point in front of it; camera 2:
    ``sign(u2 - u0) = -sign(Yw - y2)``. Two points on opposite sides of u0 must therefore be
    ordered in Xw (resp. Yw) accordingly, whatever x1 (y2) and the depths are.
    """
    axis, sign, name = (0, 1.0, "X") if camera == 1 else (1, -1.0, "Y")
    side = np.sign(uv[:, 0] - 512.0) * sign  # sign of (coordinate - camera centre)
    if side[0] * side[1] >= 0:
        return ""
    hi, lo = (0, 1) if side[0] > 0 else (1, 0)
    if points[hi, axis] > points[lo, axis]:
        return ""
    return (f"impossible for any centre in front: u{camera} is {uv[0, 0]:.1f} then {uv[1, 0]:.1f} px (opposite "
            f"sides of u0 = 512) which needs {name}w = {points[hi, axis] * 1e3:.1f} mm > "
            f"{points[lo, axis] * 1e3:.1f} mm, but it is not")


def _vec(values: ArrayLike) -> str:
    return ", ".join(f"{float(v):.1f}" for v in np.asarray(values).ravel())


def printed_error_checks() -> list[tuple[str, bool, str]]:
    """Each error vector the paper quotes against the vectors it prints: (what, consistent, detail).

    Consistent means the quoted vector is final - desired, or desired - final, to the paper's
    rounding (0.05 per entry, plus 0.05 for the difference of two rounded numbers).
    """
    out = []
    for (scenario, method), printed in PAPER_PRINTED.items():
        name = {"sim": "simulation", "exp": "experiment"}[scenario]
        desired = {"s": PAPER_SCENARIOS[name]["s"][1], "pose": PAPER_SCENARIOS[name]["poses"][1]}
        for key in ("s", "pose"):
            quoted = np.array(printed[f"{key}_error"])
            diff = np.array(printed[f"final_{key}"]) - np.array(desired[key])
            ok = bool(np.allclose(quoted, diff, atol=0.1) or np.allclose(quoted, -diff, atol=0.1))
            what = f"{name} {method} {'feature' if key == 's' else 'pose'} error"
            out.append((what, ok, f"quoted ({_vec(quoted)}), final - desired ({_vec(diff)})"))
    return out


@dataclass(frozen=True, eq=False)
class PairingStats:
    """The paper's pairing along a path (arrays of shape (K,) or (K, 5)).

    Attributes
    ----------
    paired : (K, 5) diagonal of J5 in (px/mm, px/mm, px/mm, deg/deg, deg/deg):
        du1/dX, du2/dY, dv1/dZ, dth1/drotX, dth2/drotZ.
    dominance : (K, 5) ``|paired| / max |off-diagonal|`` of the same row (the row's own axis
        divided by its strongest other axis, in the same mm/deg units); < 1 means another
        axis moves that feature more than its own.
    sigma_min : (K,) smallest singular value of J5 (per mm / per deg).
    """

    paired: NDArray[np.float64]
    dominance: NDArray[np.float64]
    sigma_min: NDArray[np.float64]


def pairing_along_path(rig, pose_mm_deg: ArrayLike, p2_offset_m: ArrayLike) -> PairingStats:
    """:class:`PairingStats` of the true 5 x 5 image Jacobian at poses (K, 6) (mm, deg)."""
    p, R = pose_mm_deg_to_position_rotation(np.atleast_2d(np.asarray(pose_mm_deg, dtype=float)))
    J = image_jacobian5(rig, p, R, p2_offset_m) * PER_MM_DEG
    paired = np.diagonal(J, axis1=1, axis2=2)
    off = np.abs(J) * (1 - np.eye(5))
    with np.errstate(divide="ignore"):
        dominance = np.abs(paired) / off.max(axis=2)
    return PairingStats(paired, dominance, np.linalg.svd(J, compute_uv=False)[:, -1])


def estimator_diagnostics(pairs: Sequence[Any], noise_var: ArrayLike | None = None, rig: Any = None,
                          p2_offset_m: ArrayLike | None = None) -> dict[str, Any]:
    """Summary of the frame pairs an estimating KP law looked at (``law.pairs``).

    Parameters
    ----------
    pairs : sequence of :class:`~bvs_theory.control.kp.PairRecord`
    noise_var : array_like, shape (5,), optional
        The noise variance of a frame difference the law assumed (px^2, deg^2).
    rig, p2_offset_m : Rig and array_like (3,), optional
        The true cameras and marker offset (m): with them, ``pairing_residual`` checks that each
        odometry change ``dr`` is the motion between its two frames' capture times: the median over
        pairs of ``|ds_true - J_avg dr| / |ds_true|``, J_avg the mean of the true Jacobians at the two
        frames' odometry poses (second order in the step for a right pairing, order one for a pair
        off by a tick). NaN without them.

    Returns
    -------
    dict
        ``pairs``, ``updates``; ``span_s`` (min, max of the capture-time spans); ``pairing_residual``
        (above); ``innovation_rms``
        (per feature, px / deg); ``noise_rms`` (per feature: the rms of the measured minus the
        true feature change, i.e. the noise the pairs carried); ``assumed_noise_rms`` (sqrt of
        ``noise_var``); ``noise_odometry_correlation``: the mean cosine between a pair's noise and its
        true feature change ``ds_true`` (``J dr`` to first order, J the true Jacobian), over all pairs
        and over the used ones (``..._used``); 0 for noise
        that is independent of the motion. Lists of plain floats (NaN where there are no pairs).
    """
    n = len(pairs)
    nan5 = [math.nan] * 5
    if n == 0:
        return {"pairs": 0, "updates": 0, "span_s": [math.nan, math.nan], "pairing_residual": math.nan,
                "innovation_rms": nan5,
                "noise_rms": nan5, "assumed_noise_rms": nan5 if noise_var is None else np.sqrt(noise_var).tolist(),
                "noise_odometry_correlation": math.nan, "noise_odometry_correlation_used": math.nan}
    used = np.array([p.used for p in pairs])
    span = np.array([p.frame.t_s - p.ref.t_s for p in pairs])
    innovation = np.array([p.innovation for p in pairs])
    ds = np.array([p.ds for p in pairs])
    ds_true = feature_error5(np.array([p.frame.true_s for p in pairs]), np.array([p.ref.true_s for p in pairs]))
    noise = ds - ds_true
    with np.errstate(invalid="ignore", divide="ignore"):
        cosine = np.sum(noise * ds_true, axis=1) / (np.linalg.norm(noise, axis=1) * np.linalg.norm(ds_true, axis=1))
    finite = np.isfinite(cosine)

    def mean(mask: NDArray[np.bool_]) -> float:
        return float(np.mean(cosine[mask & finite])) if np.any(mask & finite) else math.nan

    def rms(a: NDArray[np.float64]) -> list[float]:
        return np.sqrt(np.nanmean(a * a, axis=0)).tolist()

    residual = math.nan
    if rig is not None and p2_offset_m is not None:
        ends = [np.array([getattr(p, end).pose_p_m for p in pairs]) for end in ("ref", "frame")]
        turns = [np.array([getattr(p, end).pose_R for p in pairs]) for end in ("ref", "frame")]
        J_avg = 0.5 * sum(image_jacobian5(rig, e, R, p2_offset_m) for e, R in zip(ends, turns, strict=True))
        miss = ds_true - np.einsum("nij,nj->ni", J_avg * PER_MM_DEG, np.array([p.dr for p in pairs]))
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = np.linalg.norm(miss, axis=1) / np.linalg.norm(ds_true, axis=1)
        moved = np.isfinite(ratio)
        residual = float(np.median(ratio[moved])) if moved.any() else math.nan
    return {"pairs": n, "updates": int(used.sum()), "span_s": [float(span.min()), float(span.max())],
            "pairing_residual": residual,
            "innovation_rms": rms(innovation), "noise_rms": rms(noise),
            "assumed_noise_rms": nan5 if noise_var is None else np.sqrt(np.asarray(noise_var, float)).tolist(),
            "noise_odometry_correlation": mean(np.ones(n, bool)), "noise_odometry_correlation_used": mean(used)}

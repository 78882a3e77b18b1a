"""The inputs of a convergence certificate, validated before any work, and its level record.

:func:`make_problem` turns a configuration into a :class:`Problem` (the rig, the goal state, DP's
gains and probed signs, the latency in ticks, the saturation, the tolerance); both the sampled
(:mod:`bvs_theory.certificates.sampling`) and the verified (:mod:`bvs_theory.certificates.intervals`) modes
work on it and return a :class:`Level`. The theorem is on docs/theory/certificate.md.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bvs_theory.certificates.uncertainty import uncertainty_of
from bvs_theory.config import Config, ConfigError
from bvs_theory.core.geometry import pose_mm_deg_to_position_rotation
from bvs_theory.vision.camera import Rig
from bvs_theory.vision.features import PER_MM_DEG, SELECT5_NAMES, features, image_jacobian5

__all__ = ["CERTIFICATE_METHODS", "MARGIN_PX", "GoalState", "Level", "Problem", "certificate_key", "goal_state",
           "latency_ticks", "make_problem", "problem_on", "taught_goal"]

#: The certificate's modes: samples of the region (an over-estimate) or interval enclosures (a lower bound).
CERTIFICATE_METHODS = ("sampled", "verified")


#: Omega_c must keep both markers this far inside both images (px).
MARGIN_PX = 5.0


@dataclass(frozen=True, eq=False)
class GoalState:
    """The goal of a config: ``p_m`` (3,), ``R`` (3, 3), ``d`` (3,) the unit line direction, ``s`` (6,)."""

    p_m: NDArray[np.float64]
    R: NDArray[np.float64]
    d: NDArray[np.float64]
    s: NDArray[np.float64]


@dataclass(frozen=True, eq=False, kw_only=True)
class Level:
    """A certified level and its bounds, sampled or verified.

    ``c`` the level; ``A``, ``B`` (5, 5) the weighted elementwise suprema of ``|I - M diag(alpha)|``
    and ``|M|``; ``q`` the elementwise form's contraction; ``alpha_t``, ``alpha_r`` the saturation's
    smallest scalings; ``limit`` what stops a larger level; ``profile`` ``(c', q, alpha_min)`` of the
    nested levels. Sampled: ``inside`` (R, K) the samples in Omega_c. Verified: ``rho``, ``mu`` the
    norm form's bounds and ``boxes`` the boxes that covered Omega_c.
    """

    c: float
    A: NDArray
    B: NDArray
    q: float
    alpha_t: float
    alpha_r: float
    limit: str
    profile: tuple[tuple[float, float, float], ...] = ()
    inside: NDArray | None = None
    rho: float = math.nan
    mu: float = math.nan
    boxes: int = 0


def latency_ticks(rate_hz: float, frame_rate_hz: float, latency_frames: int) -> int:
    """L = m latency_frames + m - 1, m = rate_hz / frame_rate_hz control ticks per frame (docs/theory/certificate.md).

    Raises
    ------
    ValueError
        The control rate is not a whole multiple (>= 1) of the frame rate: the age of the error
        then varies from tick to tick and no constant L describes it.
    """
    if not (rate_hz > 0 and frame_rate_hz > 0) or latency_frames < 0 or int(latency_frames) != latency_frames:
        raise ValueError(f"rates must be > 0 and latency_frames an integer >= 0, got {rate_hz}, {frame_rate_hz}, "
                         f"{latency_frames}")
    ratio = rate_hz / frame_rate_hz
    m = round(ratio)
    if m < 1 or abs(ratio - m) > 1e-9 * ratio:
        raise ValueError(f"[controller] rate_hz = {rate_hz:g} is not a whole multiple of [sensing] frame_rate_hz = "
                         f"{frame_rate_hz:g}: the certificate needs a constant latency in ticks")
    return int(m * latency_frames + m - 1)


def certificate_key(config: Config, uncertainty: dict | None = None) -> str:
    """A hash of exactly what :func:`certify` reads from ``config`` (cameras, markers, goal, DP gains,
    rates, latency, saturation, tolerance) and of the rig uncertainty it covers (``uncertainty``: the
    :meth:`~bvs_theory.certificates.uncertainty.RigUncertainty.to_dict` of the box; None: the config's
    ``[uncertainty]``; a box of zeros leaves the key of the configured rig alone): equal keys, equal
    certificates (for a given method, samples and seed). The sweeps cache certificates by it."""
    if uncertainty is None:
        uncertainty = uncertainty_of(config).to_dict()
    c, s = config.controller, config.sensing
    goal = None if config.scenario is None else list(config.scenario.desired_pose)
    inputs = {"camera1": repr(config.camera1), "camera2": repr(config.camera2),
              "p2": list(config.markers.p2_offset_mm), "goal": goal, "gain": list(c.gain_per_s),
              "rate": c.rate_hz, "frame_rate": s.frame_rate_hz, "latency": s.latency_frames,
              "speed": c.max_speed_mm_s, "rate_deg": c.max_rate_deg_s, "tol": list(c.tolerance), "margin": MARGIN_PX}
    if uncertainty is not None and any(np.any(np.asarray(v, dtype=float) != 0) for v in uncertainty.values()):
        inputs["uncertainty"] = {k: np.asarray(v, dtype=float).tolist() for k, v in sorted(uncertainty.items())}
    return hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()[:16]


def goal_state(config: Config) -> GoalState:
    """The goal of ``config`` as a state; :class:`ConfigError` if absent or not visible with :data:`MARGIN_PX`."""
    if config.scenario is None:
        raise ConfigError(f"{config.source}: section [scenario] is missing: the certificate needs desired_pose")
    p, R = pose_mm_deg_to_position_rotation(config.scenario.desired_pose)
    res = features(config.rig(), p, R, config.markers.p2_offset_m, margin_px=MARGIN_PX)
    if not res.valid[0]:
        detail = "; ".join(str(e["detail"]) for e in res.events(0)) or "too close to an image edge"
        raise ConfigError(f"[scenario] desired_pose is not visible in both cameras with a {MARGIN_PX:g} px margin: "
                          f"{detail}")
    off = config.markers.p2_offset_m
    return GoalState(p, R, R @ off / np.linalg.norm(off), res.s[0])


def taught_goal(rig: Rig, p_m: NDArray, R: NDArray, off: NDArray) -> GoalState | None:
    """The goal pose ``p_m`` (3,), ``R`` (3, 3) taught on ``rig`` with marker offset ``off`` (m): its features
    there; None if a marker is not in both images with :data:`MARGIN_PX` (or the segment degenerates)."""
    res = features(rig, p_m, R, off, margin_px=MARGIN_PX)
    if not res.valid[0]:
        return None
    return GoalState(p_m, R, R @ off / np.linalg.norm(off), res.s[0])


@dataclass(frozen=True, eq=False)
class Problem:
    """The validated inputs of a certificate: the rig, the goal, the marker offset ``off`` (m, tool
    frame), the period ``T`` (s), DP's gains, the probed signs, the tolerance, the latency ``L`` (ticks),
    the saturation limits, the image Jacobian at the goal and the inputs' hash."""

    rig: Rig
    goal: GoalState
    off: NDArray
    T: float
    gain: NDArray
    signs: NDArray
    tol: NDArray
    L: int
    speed: float  # mm/s
    rate: float  # deg/s
    Js0: NDArray  # (5, 5) at the goal, per mm / deg
    key: str
    goal_pose: NDArray  # (6,) mm, deg


def make_problem(config: Config, method: str, samples: int) -> Problem:
    """Validate before any work; :class:`ValueError` / :class:`ConfigError` with the bad input named."""
    if method not in CERTIFICATE_METHODS:
        raise ValueError(f"method must be one of {', '.join(CERTIFICATE_METHODS)}, got {method!r}")
    if isinstance(samples, bool) or not isinstance(samples, int | np.integer) or samples < 1:
        raise ValueError(f"samples must be an integer >= 1, got {samples!r}")
    c, s = config.controller, config.sensing
    L = latency_ticks(c.rate_hz, s.frame_rate_hz, s.latency_frames)
    goal = goal_state(config)
    off = config.markers.p2_offset_m
    rig = config.rig()
    Js0 = image_jacobian5(rig, goal.p_m, goal.R, off)[0] * PER_MM_DEG
    diag = np.diagonal(Js0)
    if np.any(diag == 0):
        name = SELECT5_NAMES[int(np.argmin(diag != 0))]
        raise ConfigError(f"[scenario] desired_pose: the paired sensitivity of {name} is exactly 0 there: no sign S")
    T = 1.0 / c.rate_hz
    return Problem(rig, goal, off, T, np.asarray(c.gain_per_s, float), np.sign(diag), np.asarray(c.tolerance, float),
                    L, c.max_speed_mm_s, c.max_rate_deg_s, Js0, certificate_key(config),
                    np.asarray(config.scenario.desired_pose, float))


def problem_on(prob: Problem, rig: Rig, off: NDArray, *, key: str | None = None) -> Problem:
    """``prob`` on another rig and marker offset (a rig of an uncertainty box): the goal re-taught there,
    its Jacobian at the goal recomputed; the law's K, S, T, L, limits and tolerance unchanged.

    Raises
    ------
    ConfigError
        The goal is not in both images of ``rig`` with :data:`MARGIN_PX` (names ``[uncertainty]``).
    """
    goal = taught_goal(rig, prob.goal.p_m, prob.goal.R, off)
    if goal is None:
        raise ConfigError(f"[uncertainty] the box is too wide: on some of its rigs [scenario] desired_pose is not "
                          f"visible in both cameras with a {MARGIN_PX:g} px margin")
    Js0 = image_jacobian5(rig, goal.p_m, goal.R, off)[0] * PER_MM_DEG
    return dataclasses.replace(prob, rig=rig, goal=goal, off=np.asarray(off, dtype=float), Js0=Js0,
                               key=prob.key if key is None else key)

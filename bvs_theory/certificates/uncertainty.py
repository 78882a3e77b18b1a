"""The box of rigs a robust certificate covers (docs/theory/robust.md).

A :class:`RigUncertainty` holds half-widths around the configured rig: per camera a misalignment
``delta`` (deg, each of the three rotation angles about the camera's own x, y, z axes), the optical
centre (mm, per world axis), the focal length (%, ax and ay scaled together) and the principal point
(px, u0 and v0); and the marker offset p2 (mm, per tool axis). A rig of the box has

* ``R_wc = R_wc0 exp([delta]x)`` (``delta`` (3,) rad in the camera's own frame, after the configured tilt
  and misalignment), ``t = t0 + dt``;
* ``ax = ax0 (1 + f)``, ``ay = ay0 (1 + f)``, ``(u0, v0) = (u00, v00) + dc``;
* ``p2_offset = p2_offset0 + dm`` (tool frame).

What the uncalibrated law uses stays fixed (K, S, T, L, the weights D); the goal's features are taught
on each rig, so the error vanishes at the goal on every rig.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bvs_theory.config import MAX_FOCAL_PCT, MAX_MISALIGNMENT_DEG, Config, ConfigError
from bvs_theory.core.geometry import rotation_from_vector
from bvs_theory.vision.camera import Camera, Intrinsics, Rig

__all__ = ["CameraTolerance", "RigUncertainty", "RigDraw", "uncertainty_of", "perturbed_rig", "draw_rigs",
           "FLAG_KEYS"]

#: The CLI flags' names and the ``[uncertainty]`` key each sets (for both cameras).
FLAG_KEYS = {"misalignment": "misalignment_deg", "centre": "centre_mm", "focal": "focal_pct",
             "principal": "principal_px", "marker": "marker_mm"}
_CAMERA_KEYS = ("misalignment_deg", "centre_mm", "focal_pct", "principal_px")
_LIMITS = {"misalignment_deg": MAX_MISALIGNMENT_DEG, "focal_pct": MAX_FOCAL_PCT}


def _check(key: str, value: float, where: str = "uncertainty") -> float:
    """A half-width: a finite number >= 0 and under its limit; ConfigError naming ``[where] key``."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise ConfigError(f"[{where}] {key} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or value < 0:
        raise ConfigError(f"[{where}] {key} must be a finite number >= 0, got {value!r}")
    if key in _LIMITS and value > _LIMITS[key]:
        raise ConfigError(f"[{where}] {key} must be <= {_LIMITS[key]:g}, got {value!r}")
    return value


@dataclass(frozen=True)
class CameraTolerance:
    """Half-widths of one camera: ``misalignment_deg`` (deg, per own axis), ``centre_mm`` (mm, per world
    axis), ``focal_pct`` (% of ax, ay), ``principal_px`` (px, u0 and v0)."""

    misalignment_deg: float = 0.0
    centre_mm: float = 0.0
    focal_pct: float = 0.0
    principal_px: float = 0.0

    def __post_init__(self) -> None:
        for key in _CAMERA_KEYS:
            object.__setattr__(self, key, _check(key, getattr(self, key)))

    @property
    def is_zero(self) -> bool:
        return all(getattr(self, k) == 0 for k in _CAMERA_KEYS)


@dataclass(frozen=True)
class RigUncertainty:
    """Half-widths of the box of rigs around the configured one (module docstring); all zero: the
    configured rig alone (a robust certificate is then exactly the nominal one)."""

    camera1: CameraTolerance = CameraTolerance()
    camera2: CameraTolerance = CameraTolerance()
    marker_mm: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "marker_mm", _check("marker_mm", self.marker_mm))

    @property
    def cameras(self) -> tuple[CameraTolerance, CameraTolerance]:
        return (self.camera1, self.camera2)

    @property
    def is_zero(self) -> bool:
        """No uncertainty: the configured rig alone."""
        return self.camera1.is_zero and self.camera2.is_zero and self.marker_mm == 0

    @classmethod
    def uniform(cls, misalignment_deg: float = 0.0, centre_mm: float = 0.0, focal_pct: float = 0.0,
                principal_px: float = 0.0, marker_mm: float = 0.0) -> RigUncertainty:
        """The same half-widths for both cameras."""
        cam = CameraTolerance(misalignment_deg, centre_mm, focal_pct, principal_px)
        return cls(cam, cam, marker_mm)

    def with_overrides(self, *, misalignment: float | None = None, centre: float | None = None,
                       focal: float | None = None, principal: float | None = None,
                       marker: float | None = None) -> RigUncertainty:
        """A copy with the given half-widths set for both cameras (the CLI's ``--misalignment DEG --centre MM
        --focal PCT --principal PX --marker MM``; None keeps the current value). ConfigError naming
        ``[uncertainty] key`` for a bad value."""
        given = {"misalignment": misalignment, "centre": centre, "focal": focal, "principal": principal}
        changes = {FLAG_KEYS[k]: _check(FLAG_KEYS[k], v) for k, v in given.items() if v is not None}
        cams = tuple(dataclasses.replace(c, **changes) for c in self.cameras)
        m = self.marker_mm if marker is None else _check("marker_mm", marker)
        return RigUncertainty(cams[0], cams[1], m)

    def to_dict(self) -> dict[str, Any]:
        """``{"misalignment_deg": [camera 1, camera 2], "centre_mm": [...], "focal_pct": [...],
        "principal_px": [...], "marker_mm": float}``: the JSON form of a certificate's ``uncertainty``."""
        out: dict[str, Any] = {k: [float(getattr(c, k)) for c in self.cameras] for k in _CAMERA_KEYS}
        out["marker_mm"] = float(self.marker_mm)
        return out

    @classmethod
    def from_dict(cls, table: dict[str, Any]) -> RigUncertainty:
        """The box of :meth:`to_dict` (a certificate's ``uncertainty``)."""
        cams = [CameraTolerance(**{k: float(table[k][i]) for k in _CAMERA_KEYS}) for i in (0, 1)]
        return cls(cams[0], cams[1], float(table.get("marker_mm", 0.0)))

    def half_widths(self) -> NDArray[np.float64]:
        """The box's half-widths in SI as one vector (21,): per camera ``delta`` (3, rad), ``dt`` (3, m),
        ``f`` (1, relative), ``dc`` (2, px); then ``dm`` (3, m)."""
        parts = []
        for c in self.cameras:
            parts += [np.full(3, math.radians(c.misalignment_deg)), np.full(3, c.centre_mm * 1e-3),
                      [c.focal_pct / 100.0], np.full(2, c.principal_px)]
        parts.append(np.full(3, self.marker_mm * 1e-3))
        return np.concatenate(parts).astype(float)


def uncertainty_of(config: Config, **flags: float | None) -> RigUncertainty:
    """The ``[uncertainty]`` box of ``config`` with the CLI's overrides ``flags`` (keys of
    :data:`FLAG_KEYS`: ``misalignment``, ``centre``, ``focal``, ``principal``, ``marker``; None: not given)."""
    unknown = sorted(set(flags) - set(FLAG_KEYS))
    if unknown:
        raise ValueError(f"unknown uncertainty flag {unknown[0]!r}; allowed: {', '.join(FLAG_KEYS)}")
    u = config.uncertainty
    cams = [CameraTolerance(**u.camera(i)) for i in (1, 2)]
    return RigUncertainty(cams[0], cams[1], u.marker_mm).with_overrides(**flags)


@dataclass(frozen=True, eq=False)
class RigDraw:
    """One rig of the box: ``theta`` (21,) the offsets in the layout of :meth:`RigUncertainty.half_widths`,
    ``rig`` the perturbed cameras, ``off`` (3,) the perturbed p2 offset (m, tool frame)."""

    theta: NDArray
    rig: Rig
    off: NDArray


def perturbed_rig(rig: Rig, off: NDArray, theta: NDArray) -> RigDraw:
    """The rig ``rig`` and marker offset ``off`` moved by ``theta`` (21,) (module docstring)."""
    theta = np.asarray(theta, dtype=float)
    cams = []
    for i, cam in enumerate(rig.cameras):
        t = theta[9 * i: 9 * i + 9]
        k = cam.intrinsics
        ki = Intrinsics(k.ax_px * (1 + t[6]), k.ay_px * (1 + t[6]), k.u0_px + t[7], k.v0_px + t[8], k.width_px,
                        k.height_px)
        cams.append(Camera(ki, cam.R_wc @ rotation_from_vector(t[:3]), cam.t_wc_m + t[3:6], cam.name))
    return RigDraw(theta, Rig(*cams), np.asarray(off, dtype=float) + theta[18:21])


def draw_rigs(unc: RigUncertainty, rig: Rig, off: NDArray, count: int, rng: np.random.Generator) -> list[RigDraw]:
    """Rigs of the box for a sampled robust certificate: the 16 corners of the misalignment cube with the
    two cameras' sign patterns equal or opposite (every other parameter at a seeded corner of its range),
    then ``count`` seeded uniform draws of the whole box. The corners come first; duplicates (a zero
    half-width) are dropped."""
    h = unc.half_widths()
    thetas = []
    for signs in itertools.product((-1.0, 1.0), repeat=3):
        for flip in (1.0, -1.0):
            theta = rng.choice((-1.0, 1.0), size=21) * h
            theta[0:3] = np.array(signs) * h[0:3]
            theta[9:12] = flip * np.array(signs) * h[9:12]
            thetas.append(theta)
    thetas += list(rng.uniform(-1.0, 1.0, (count, 21)) * h)
    unique: list[NDArray] = []
    for t in thetas:
        if not any(np.array_equal(t, u) for u in unique):
            unique.append(t)
    return [perturbed_rig(rig, off, t) for t in unique]

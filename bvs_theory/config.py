"""TOML configuration: frozen dataclasses with validation that names the bad key.

Schema (docs/theory/cameras.md, docs/theory/features.md; units in every key)::

    [camera]                 # defaults for both cameras
    resolution_px = [1024, 768]
    sensor_mm = [4.8, 3.6]
    focal_mm = 12.0
    # principal_point_px = [512, 384]     (default: image centre)
    # intrinsics_px = [ax, ay, u0, v0]    (instead of sensor_mm/focal_mm/principal_point_px)
    [camera1]                # may override any [camera] key
    position_mm = [x, y, z]
    psi_deg = -20.0
    misalignment_deg = [0, 0, 0]          # optional, about the camera's own x, y, z
    [camera2]
    position_mm = [x, y, z]
    psi_deg = 60.0
    [markers]
    p2_offset_mm = [0, 0, 80]             # p2 in the tool frame; p1 is the tool point
    [calibration.camera1]    # optional: the camera kp-nominal *believes* (same keys as
    position_mm = [x, y, z]  # [camera1], [camera] defaults apply); absent = exact
    [uncertainty]            # optional: half-widths of the rig set a certificate covers (default 0)
    misalignment_deg = 1.0   # about each camera's own x, y, z axes
    centre_mm = 5.0          # optical centre, per world axis
    focal_pct = 1.0          # ax and ay together
    principal_px = 0.0       # u0 and v0
    marker_mm = 0.0          # p2 offset, per tool axis
    [uncertainty.camera1]    # optional: the four camera keys for one camera

Every section is a frozen dataclass whose fields carry a :func:`spec` (kind, length,
sign, choices, unit). :func:`parse_section` checks a TOML table against it: unknown
keys, missing keys, wrong types or lengths, non-finite or out-of-range numbers all
raise :class:`ConfigError` naming ``[section] key``. Nothing is half-loaded.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bvs_theory.control import methods as _methods
from bvs_theory.control.dp import DEFAULT_TORQUE_KD, joint_damping
from bvs_theory.control.methods import LEVELS
from bvs_theory.vision.camera import Intrinsics, Rig, rig_of

__all__ = [
    "ConfigError",
    "spec",
    "parse_section",
    "CameraConfig",
    "MarkersConfig",
    "RobotConfig",
    "ScenarioConfig",
    "ControllerConfig",
    "SensingConfig",
    "CameraUncertaintyConfig",
    "UncertaintyConfig",
    "MAX_MISALIGNMENT_DEG",
    "MAX_FOCAL_PCT",
    "METHODS",  # noqa: F822 (module __getattr__: the registered methods, read when accessed)
    "LEVELS",
    "KP_TUNINGS",
    "DEFAULT_TORQUE_KD",
    "MAX_POSITION_MM",
    "check_position",
    "check_arm",
    "Config",
    "parse_config",
    "load_config",
    "read_toml",
    "schema",
]


class ConfigError(ValueError):
    """A configuration file or table is invalid; the message names the key."""


def spec(kind: str, *, length: int | str | None = None, sign: str | None = None,
         choices: tuple[str, ...] | Callable[[], tuple[str, ...]] | None = None, unit: str = "", doc: str = "",
         default: Any = dataclasses.MISSING) -> Any:
    """A dataclass field with validation metadata.

    Parameters
    ----------
    kind : {"float", "int", "str", "bool"}
        Type of the value (or of each element when ``length`` is given).
    length : int or "joints", optional
        The value is a list of exactly this many elements (stored as a tuple); ``"joints"``: one
        element per joint of the arm (``[robot] model``), checked by :func:`check_arm` for every
        configuration whatever the level, as soon as the arm is known.
    sign : {"positive", "nonnegative"}, optional
    choices : tuple of str or callable, optional
        The allowed strings, or a function returning them when a value is checked (a registry's
        names, e.g. :func:`bvs_theory.control.methods.method_names`).
    unit, doc : str
        For documentation and error messages.
    default
        Default value; no default means the key is required.
    """
    meta = {"kind": kind, "length": length, "sign": sign, "choices": choices, "unit": unit, "doc": doc}
    return field(default=default, metadata=meta)


def _check_scalar(value: Any, meta: Mapping[str, Any], where: str) -> Any:
    kind = meta["kind"]
    if kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{where} must be true or false, got {value!r}")
        return value
    if kind == "str":
        if not isinstance(value, str):
            raise ConfigError(f"{where} must be a string, got {value!r}")
        choices = _choices(meta)
        if choices and value not in choices:
            raise ConfigError(f"{where} must be one of {', '.join(choices)}; got {value!r}")
        return value
    ok_types = (int,) if kind == "int" else (int, float)
    if isinstance(value, bool) or not isinstance(value, ok_types):
        raise ConfigError(f"{where} must be {'an integer' if kind == 'int' else 'a number'}, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(f"{where} must be finite, got {value!r}")
    if meta["sign"] == "positive" and value <= 0:
        raise ConfigError(f"{where} must be > 0, got {value!r}")
    if meta["sign"] == "nonnegative" and value < 0:
        raise ConfigError(f"{where} must be >= 0, got {value!r}")
    return int(value) if kind == "int" else float(value)


def _choices(meta: Mapping[str, Any]) -> tuple[str, ...] | None:
    """The allowed strings of a field (calling a registry's function if the spec gave one)."""
    choices = meta["choices"]
    return tuple(choices()) if callable(choices) else choices


def _check_value(value: Any, meta: Mapping[str, Any], where: str) -> Any:
    length = meta["length"]
    if length is None:
        return _check_scalar(value, meta, where)
    if not isinstance(value, list | tuple):
        count = "values (one per joint of the arm)" if length == "joints" else f"{length} values"
        raise ConfigError(f"{where} must be a list of {count}, got {value!r}")
    if length == "joints":
        if not value:
            raise ConfigError(f"{where} must be a non-empty list")
    elif len(value) != length:
        raise ConfigError(f"{where} must have {length} values, got {len(value)}")
    return tuple(_check_scalar(v, meta, f"{where}[{i}]") for i, v in enumerate(value))


def _check_table(cls: type, table: Any, section: str) -> dict[str, Any]:
    """Type-check the keys of ``table`` against the :func:`spec` fields of ``cls``."""
    if not isinstance(table, Mapping):
        raise ConfigError(f"[{section}] must be a table, got {table!r}")
    fields = {f.name: f for f in dataclasses.fields(cls) if "kind" in f.metadata}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise ConfigError(f"[{section}] unknown key {unknown[0]!r}; allowed keys: {', '.join(fields)}")
    return {name: _check_value(value, fields[name].metadata, f"[{section}] {name}") for name, value in table.items()}


def _build(cls: type, values: Mapping[str, Any], section: str) -> Any:
    """Construct ``cls`` from checked values; missing keys and cross-field errors name the section."""
    for f in dataclasses.fields(cls):
        if "kind" in f.metadata and f.name not in values and f.default is dataclasses.MISSING:
            doc = f" ({f.metadata['doc']})" if f.metadata["doc"] else ""
            raise ConfigError(f"[{section}] {f.name} is missing{doc}")
    try:
        return cls(**values)
    except ConfigError:
        raise
    except ValueError as exc:  # cross-field checks in __post_init__
        raise ConfigError(f"[{section}] {exc}") from None


def parse_section(cls: type, table: Any, section: str) -> Any:
    """Validate a TOML table against the :func:`spec` fields of dataclass ``cls``."""
    return _build(cls, _check_table(cls, table, section), section)


@dataclass(frozen=True)
class CameraConfig:
    """One camera of the rig, after merging ``[camera]`` defaults with ``[cameraN]``."""

    position_mm: tuple[float, float, float] = spec("float", length=3, unit="mm", doc="optical centre in W")
    psi_deg: float = spec("float", unit="deg", doc="tilt about world x (camera 1) or y (camera 2)")
    resolution_px: tuple[int, int] = spec("int", length=2, sign="positive", unit="px",
                                          default=(1024, 768))
    sensor_mm: tuple[float, float] | None = spec("float", length=2, sign="positive", unit="mm", default=None)
    focal_mm: float | None = spec("float", sign="positive", unit="mm", default=None)
    principal_point_px: tuple[float, float] | None = spec("float", length=2, unit="px", default=None)
    intrinsics_px: tuple[float, float, float, float] | None = spec(
        "float", length=4, unit="px", doc="ax, ay, u0, v0", default=None)
    misalignment_deg: tuple[float, float, float] = spec("float", length=3, unit="deg", default=(0.0, 0.0, 0.0))

    def __post_init__(self) -> None:
        by_sensor = self.sensor_mm is not None or self.focal_mm is not None
        if self.intrinsics_px is not None:
            if by_sensor or self.principal_point_px is not None:
                raise ValueError("give either intrinsics_px or sensor_mm + focal_mm (+ principal_point_px), "
                                 "not both")
            ax, ay = self.intrinsics_px[:2]
            if ax <= 0 or ay <= 0:
                raise ValueError(f"intrinsics_px: ax and ay must be > 0, got {ax}, {ay}")
        elif self.sensor_mm is None or self.focal_mm is None:
            missing = "sensor_mm" if self.sensor_mm is None else "focal_mm"
            raise ValueError(f"{missing} is missing (or give intrinsics_px = [ax, ay, u0, v0])")

    def intrinsics(self) -> Intrinsics:
        """The camera's :class:`~bvs_theory.vision.camera.Intrinsics`."""
        if self.intrinsics_px is not None:
            return Intrinsics(*self.intrinsics_px, *self.resolution_px)
        assert self.sensor_mm is not None and self.focal_mm is not None
        return Intrinsics.from_sensor(self.resolution_px, self.sensor_mm, self.focal_mm, self.principal_point_px)


@dataclass(frozen=True)
class MarkersConfig:
    """The two marked points: p1 is the tool point, p2 is fixed in the tool frame."""

    p2_offset_mm: tuple[float, float, float] = spec("float", length=3, unit="mm", default=(0.0, 0.0, 80.0))

    def __post_init__(self) -> None:
        if np.linalg.norm(self.p2_offset_mm) == 0.0:
            raise ValueError("p2_offset_mm must not be zero: p1 and p2 would coincide")

    @property
    def p2_offset_m(self) -> np.ndarray:
        return np.asarray(self.p2_offset_mm) * 1e-3


@dataclass(frozen=True)
class RobotConfig:
    """``[robot]``: the simulated arm (see :func:`bvs_theory.arm.robot.load_robot`)."""

    model: str = spec("str", doc="puma560 or an example-robot-data arm (ur5, ur10, ...)", default="puma560")
    armature: bool = spec("bool", doc="rotor inertia G^2 Jm as Pinocchio armature", default=True)
    base_position_mm: tuple[float, float, float] = spec("float", length=3, unit="mm", default=(0.0, 0.0, 0.0))
    tool_offset_mm: tuple[float, float, float] = spec("float", length=3, unit="mm",
                                                      doc="tool point p1 in the flange frame",
                                                      default=(0.0, 0.0, 0.0))


@dataclass(frozen=True)
class ScenarioConfig:
    """``[scenario]``: start and goal poses (mm, deg; R = Rx(psi) Ry(theta) Rz(phi))."""

    initial_pose: tuple[float, ...] = spec("float", length=6, unit="mm, deg", doc="X Y Z psi theta phi")
    desired_pose: tuple[float, ...] = spec("float", length=6, unit="mm, deg",
                                           doc="s* = features of this pose")
    duration_s: float = spec("float", sign="positive", unit="s",
                             doc="a whole number of control periods (1 / [controller] rate_hz, or torque_rate_hz "
                                 "at the torque level)", default=20.0)

    def __post_init__(self) -> None:
        for name in ("initial_pose", "desired_pose"):
            check_position(getattr(self, name)[:3], name)


#: Joint damping of the torque level for a 6-joint arm (Puma560 sized), N m s/rad.
#: Largest tool position a pose may have, mm (1 km: beyond it the run is not a visual-servoing task and
#: float64 projections overflow long before the numbers mean anything).
MAX_POSITION_MM = 1e6
#: How the estimating KP laws are tuned (``[controller] kp_tuning``).
KP_TUNINGS = ("noise-aware", "fixed")


def __getattr__(name: str) -> Any:
    """``METHODS``: the names of the registered methods (:func:`bvs_theory.control.methods.method_names`), read
    when accessed so that a method registered after this import is included."""
    if name == "METHODS":
        return _methods.method_names()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def check_position(position_mm: Sequence[float], what: str) -> None:
    """Raise ValueError if a tool position (mm) lies farther than :data:`MAX_POSITION_MM` from the base."""
    position = [float(x) for x in position_mm]
    if max(abs(x) for x in position) > MAX_POSITION_MM:
        raise ValueError(f"{what} position {position} mm is farther than {MAX_POSITION_MM:g} mm from the base")


@dataclass(frozen=True)
class ControllerConfig:
    """``[controller]``: the servo law and its gains.

    Feature errors are in (px, px, px, deg, deg) for (u1, u2, v1, th1, th2); Cartesian
    commands in (mm, mm, mm, deg, deg) for (X, Y, Z, rot X, rot Z).
    """

    method: str = spec("str", choices=_methods.method_names, doc="a registered method (bvs_theory.control.methods)",
                       default="dp")
    level: str = spec("str", choices=LEVELS, default="cartesian")
    rate_hz: float = spec("float", sign="positive", unit="Hz",
                          doc="Cartesian level: the law's rate (a camera rate: one command per frame)", default=50.0)
    torque_rate_hz: float = spec("float", sign="positive", unit="Hz",
                                 doc="torque level: the rate of tau = g - Kd dq - J5^T Kp S e (zero-order hold); "
                                     "the vision error still changes at the frame rate", default=1000.0)
    execution: str = spec("str", choices=("line", "pose"),
                          doc="cartesian level: the arm executes only point + line, or the full pose", default="line")
    tolerance: tuple[float, ...] = spec("float", length=5, sign="positive", unit="px, px, px, deg, deg",
                                        default=(1.0, 1.0, 1.0, 1.0, 1.0))
    hold_s: float = spec("float", sign="nonnegative", unit="s",
                         doc="time all errors must stay under tolerance to count as converged", default=1.0)
    gain_per_s: tuple[float, ...] = spec("float", length=5, sign="positive", unit="mm/px/s, deg/deg/s",
                                         doc="DP cartesian gains K: dx = -T K S e", default=(0.5, 0.5, 0.5, 1.0, 1.0))
    kp_lambda_per_s: float = spec("float", sign="positive", unit="1/s",
                                  doc="KP gain: dx = -T lambda J^+ e", default=1.0)
    max_speed_mm_s: float = spec("float", sign="positive", unit="mm/s", default=250.0)
    max_rate_deg_s: float = spec("float", sign="positive", unit="deg/s", default=45.0)
    probe_step: tuple[float, ...] = spec("float", length=5, sign="positive", unit="mm, mm, mm, deg, deg",
                                         doc="start-up probing move per axis", default=(10.0, 10.0, 10.0, 5.0, 5.0))
    damping: float = spec("float", sign="nonnegative", doc="KP damped pseudo-inverse factor (relative to the "
                          "largest singular value)", default=1e-3)
    kalman_q: float = spec("float", sign="nonnegative", doc="KF process noise per entry of vec(J)", default=1e-4)
    kalman_r: float = spec("float", sign="positive", doc="KF measurement noise (px^2, deg^2)", default=0.1)
    kalman_p0: float = spec("float", sign="positive", doc="KF initial covariance per entry", default=1.0)
    broyden_alpha: float = spec("float", sign="positive", doc="Broyden step in (0, 1]", default=0.5)
    estimator_min_step: float = spec("float", sign="nonnegative", unit="mm or deg (norm)",
                                     doc="KP estimators skip moves smaller than this", default=0.5)
    kp_tuning: str = spec("str", choices=KP_TUNINGS,
                          doc="KP estimators: 'noise-aware' (r = kalman_r + the variance of a frame difference "
                              "under assumed_noise_px; a pair spans frames until its predicted feature change is "
                              "estimator_snr noise deviations) or 'fixed' (kalman_r as given, every consecutive "
                              "frame pair: the constant-noise tuning)", default="noise-aware")
    assumed_noise_px: float | None = spec("float", sign="nonnegative", unit="px",
                                          doc="pixel noise (sigma per coordinate) the noise-aware KP laws assume "
                                              "(default: [sensing] pixel_noise_px, with 1/sqrt(12) px added in "
                                              "quadrature when round_to_pixel)", default=None)
    estimator_snr: float = spec("float", sign="positive",
                                doc="noise-aware KP: least predicted feature change of a pair, in standard "
                                    "deviations of a frame difference's noise", default=3.0)
    torque_kp: tuple[float, ...] = spec("float", length=5, sign="nonnegative", unit="N/px, N m/deg",
                                        doc="DP torque-level Kp", default=(0.5, 0.5, 0.5, 0.2, 0.2))
    torque_kd: tuple[float, ...] | None = spec(
        "float", length="joints", sign="positive", unit="N m s/rad",
        doc=f"joint damping Kd, one per joint of the arm (default {DEFAULT_TORQUE_KD} for 6-joint arms)",
        default=None)
    integrator: str = spec("str", choices=("rk4", "RK45", "DOP853"), default="rk4")
    dt_s: float = spec("float", sign="positive", unit="s",
                       doc="largest RK4 step (the step used divides the control period: see rk4_step_s)",
                       default=1e-3)

    @property
    def control_rate_hz(self) -> float:
        """The control rate of the configured level: ``rate_hz`` (Cartesian) or ``torque_rate_hz`` (torque), Hz."""
        return self.torque_rate_hz if self.level == "torque" else self.rate_hz

    @property
    def rk4_step_s(self) -> float:
        """The RK4 step actually used: the largest divisor ``T / n`` of the control period
        (1 / :attr:`control_rate_hz`) not above ``dt_s``."""
        period = 1.0 / self.control_rate_hz
        return period / max(1, math.ceil(period / self.dt_s - 1e-9))

    def __post_init__(self) -> None:
        if self.broyden_alpha > 1:
            raise ValueError(f"broyden_alpha must be in (0, 1], got {self.broyden_alpha}")
        if self.level not in _methods.method(self.method).levels:
            raise ValueError(f"level = {self.level!r} is {_methods.level_support(self.level)}, "
                             f"got method {self.method!r}")


@dataclass(frozen=True)
class SensingConfig:
    """``[sensing]``: camera frame rate, latency, pixel noise."""

    frame_rate_hz: float = spec("float", sign="positive", unit="Hz", default=50.0)
    latency_frames: int = spec("int", sign="nonnegative", unit="frames", default=0)
    pixel_noise_px: float = spec("float", sign="nonnegative", unit="px", doc="Gaussian sigma per coordinate",
                                 default=0.0)
    round_to_pixel: bool = spec("bool", doc="round measured pixels to whole pixels", default=False)
    seed: int = spec("int", sign="nonnegative", default=0)


#: Largest misalignment half-width an ``[uncertainty]`` set may have (deg): beyond it the perturbed rig is
#: not a bi-axial rig any more.
MAX_MISALIGNMENT_DEG = 45.0
#: Largest focal-length half-width an ``[uncertainty]`` set may have (% of the configured ax, ay).
MAX_FOCAL_PCT = 50.0
_CAMERA_UNCERTAINTY_KEYS = ("misalignment_deg", "centre_mm", "focal_pct", "principal_px")


def _check_uncertainty_limits(values: Mapping[str, float | None]) -> None:
    """ValueError naming the key if a misalignment or focal half-width is over its limit."""
    for key, limit in (("misalignment_deg", MAX_MISALIGNMENT_DEG), ("focal_pct", MAX_FOCAL_PCT)):
        value = values.get(key)
        if value is not None and value > limit:
            raise ValueError(f"{key} must be <= {limit:g}, got {value!r}")


@dataclass(frozen=True)
class CameraUncertaintyConfig:
    """``[uncertainty.camera1]`` / ``[uncertainty.camera2]``: one camera's half-widths (None: ``[uncertainty]``'s)."""

    misalignment_deg: float | None = spec("float", sign="nonnegative", unit="deg",
                                          doc="about the camera's own x, y, z axes", default=None)
    centre_mm: float | None = spec("float", sign="nonnegative", unit="mm", doc="optical centre, per world axis",
                                   default=None)
    focal_pct: float | None = spec("float", sign="nonnegative", unit="%", doc="ax and ay together", default=None)
    principal_px: float | None = spec("float", sign="nonnegative", unit="px", doc="u0 and v0", default=None)

    def __post_init__(self) -> None:
        _check_uncertainty_limits(dataclasses.asdict(self))


@dataclass(frozen=True)
class UncertaintyConfig:
    """``[uncertainty]``: half-widths of the box of rigs a certificate covers (docs/theory/robust.md).

    Every rig of the box has the configured cameras perturbed by at most these amounts; the law's K, S,
    T, L and the weights D stay fixed and the goal's features are taught on each rig. ``camera1``,
    ``camera2``: the per-camera tables (``[uncertainty.cameraN]``), None when absent.
    """

    misalignment_deg: float = spec("float", sign="nonnegative", unit="deg",
                                   doc=f"about each camera's own x, y, z axes (<= {MAX_MISALIGNMENT_DEG:g})",
                                   default=0.0)
    centre_mm: float = spec("float", sign="nonnegative", unit="mm", doc="optical centres, per world axis",
                            default=0.0)
    focal_pct: float = spec("float", sign="nonnegative", unit="%",
                            doc=f"ax and ay of both cameras together (<= {MAX_FOCAL_PCT:g})", default=0.0)
    principal_px: float = spec("float", sign="nonnegative", unit="px", doc="u0 and v0 of both cameras",
                               default=0.0)
    marker_mm: float = spec("float", sign="nonnegative", unit="mm", doc="p2 offset, per tool axis", default=0.0)
    camera1: CameraUncertaintyConfig | None = None
    camera2: CameraUncertaintyConfig | None = None

    def __post_init__(self) -> None:
        _check_uncertainty_limits({k: getattr(self, k) for k in _CAMERA_UNCERTAINTY_KEYS})

    def camera(self, index: int) -> dict[str, float]:
        """The four half-widths of camera ``index`` (1 or 2): its own table's, else ``[uncertainty]``'s."""
        own = self.camera1 if index == 1 else self.camera2
        out = {}
        for key in _CAMERA_UNCERTAINTY_KEYS:
            value = None if own is None else getattr(own, key)
            out[key] = float(getattr(self, key) if value is None else value)
        return out


def _parse_uncertainty(table: Any) -> UncertaintyConfig:
    """``[uncertainty]`` with its optional ``camera1`` / ``camera2`` tables, every key checked."""
    if not isinstance(table, Mapping):
        raise ConfigError(f"[uncertainty] must be a table, got {table!r}")
    top = {k: v for k, v in table.items() if k not in ("camera1", "camera2")}
    cameras = {name: parse_section(CameraUncertaintyConfig, table[name], f"uncertainty.{name}")
               for name in ("camera1", "camera2") if name in table}
    return _build(UncertaintyConfig, {**_check_table(UncertaintyConfig, top, "uncertainty"), **cameras},
                  "uncertainty")


#: Sections every configuration may have: name -> dataclass (camera sections are special).
_SECTIONS: dict[str, type] = {"markers": MarkersConfig, "robot": RobotConfig, "scenario": ScenarioConfig,
                              "controller": ControllerConfig, "sensing": SensingConfig}


@dataclass(frozen=True)
class Config:
    """A validated configuration; ``raw`` is the TOML table it came from (for metadata)."""

    camera1: CameraConfig
    camera2: CameraConfig
    markers: MarkersConfig = field(default_factory=MarkersConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    scenario: ScenarioConfig | None = None
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    sensing: SensingConfig = field(default_factory=SensingConfig)
    source: str = "<dict>"
    raw: Mapping[str, Any] = field(default_factory=dict, repr=False, compare=False)
    #: ``[calibration]``: the cameras a calibrated law (kp-nominal) believes; None = exact.
    calibration: tuple[CameraConfig, CameraConfig] | None = None
    #: ``[uncertainty]``: the box of rigs a certificate covers (zero half-widths when absent).
    uncertainty: UncertaintyConfig = field(default_factory=UncertaintyConfig)

    def with_controller(self, **changes: Any) -> Config:
        """A copy with some ``[controller]`` keys changed (validated like the file)."""
        current = {k: v for k, v in dataclasses.asdict(self.controller).items() if v is not None}  # None = default
        table = {**current, **changes}
        raw = {**self.raw, "controller": {**self.raw.get("controller", {}), **changes}}
        controller = parse_section(ControllerConfig, table, "controller")
        return _cross_checks(dataclasses.replace(self, controller=controller, raw=raw))

    def rig(self) -> Rig:
        """The two cameras of the bi-axial configuration."""
        return rig_of(self.camera1, self.camera2)

    @property
    def law_noise_px(self) -> float:
        """The pixel noise (sigma per coordinate, px) the noise-aware KP laws assume: ``[controller]
        assumed_noise_px``, by default the sensor's ``pixel_noise_px`` with rounding's 1/sqrt(12) px
        added in quadrature when ``round_to_pixel`` (the variance of a uniform error on a pixel)."""
        if self.controller.assumed_noise_px is not None:
            return self.controller.assumed_noise_px
        rounding = 1.0 / 12.0 if self.sensing.round_to_pixel else 0.0
        return math.sqrt(self.sensing.pixel_noise_px**2 + rounding)

    def believed_rig(self) -> Rig:
        """The rig of ``[calibration]`` (what kp-nominal believes); the true rig when absent."""
        return self.rig() if self.calibration is None else rig_of(*self.calibration)


def _check_timing(config: Config) -> Config:
    """Cross-section checks: the run lasts a whole number of control periods."""
    if config.scenario is not None:
        c = config.controller
        key = "torque_rate_hz" if c.level == "torque" else "rate_hz"
        periods = config.scenario.duration_s * c.control_rate_hz
        if abs(periods - round(periods)) > 1e-6 * max(1.0, periods) or round(periods) < 1:
            raise ConfigError(f"[scenario] duration_s = {config.scenario.duration_s:g} s is not a whole number of "
                              f"control periods (1 / [controller] {key} = {1.0 / c.control_rate_hz:.6g} s)")
    return config


def _cross_checks(config: Config) -> Config:
    """The checks across sections, for every configuration: timing, then the arm-dependent keys."""
    return check_arm(_check_timing(config))


def _per_joint_keys(config: Config) -> list[tuple[str, str, tuple[Any, ...]]]:
    """``(section, key, value)`` of every per-joint key (``length="joints"``) the configuration gives."""
    keys = []
    for section in _SECTIONS:
        obj = getattr(config, section)
        if obj is None:
            continue
        for f in dataclasses.fields(obj):
            if f.metadata.get("length") == "joints" and getattr(obj, f.name) is not None:
                keys.append((section, f.name, getattr(obj, f.name)))
    return keys


def check_arm(config: Config, nv: int | None = None) -> Config:
    """Check the keys that depend on the arm against it, whatever the level; return ``config``.

    Every per-joint key given (``length="joints"`` in its :func:`spec`: ``[controller] torque_kd``)
    must have one value per joint of ``[robot] model``, even at a level that does not read it; at
    the torque level the joint damping must also exist for the arm (:func:`bvs_theory.control.dp.joint_damping`:
    the default is a 6-joint one). The arm is loaded only when one of these checks needs it
    (:func:`bvs_theory.arm.robot.joint_count`, once per model name).

    Parameters
    ----------
    config : Config
    nv : int, optional
        The arm's joint count when the caller has loaded it (default: from ``[robot] model``).

    Raises
    ------
    ConfigError
        A per-joint key has the wrong length, the torque level has no Kd for the arm, or the arm
        must be loaded and cannot be (the message names ``[section] key``).
    """
    given = _per_joint_keys(config)
    if not given and config.controller.level != "torque":
        return config
    arm = config.robot.model
    if nv is None:
        from bvs_theory.arm.robot import joint_count  # Pinocchio: loaded only when a check needs the arm

        try:
            nv = joint_count(arm)
        except (ValueError, KeyError, RuntimeError, OSError) as exc:
            raise ConfigError(f"[robot] model {arm!r} cannot be loaded: {exc}") from None
    for section, key, value in given:
        if len(value) != nv:
            raise ConfigError(f"[{section}] {key} has {len(value)} values, {arm} has {nv} joints")
    if config.controller.level == "torque":
        try:
            joint_damping(config.controller.torque_kd, nv, arm)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
    return config


def parse_config(table: Mapping[str, Any], source: str = "<dict>") -> Config:
    """Validate a configuration table (as parsed from TOML) into a :class:`Config`."""
    allowed = {"camera", "camera1", "camera2", "calibration", "uncertainty", *_SECTIONS}
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(f"{source}: unknown section [{unknown[0]}]; allowed: {', '.join(sorted(allowed))}")
    defaults = _check_table(CameraConfig, table.get("camera", {}), "camera")
    cameras = []
    for name in ("camera1", "camera2"):
        if name not in table:
            raise ConfigError(f"{source}: section [{name}] is missing")
        cameras.append(_camera(defaults, table[name], name))
    sections = {key: parse_section(cls, table[key], key) for key, cls in _SECTIONS.items() if key in table}
    calibration = _parse_calibration(table["calibration"], defaults, cameras) if "calibration" in table else None
    uncertainty = _parse_uncertainty(table["uncertainty"]) if "uncertainty" in table else UncertaintyConfig()
    return _cross_checks(Config(cameras[0], cameras[1], **sections, source=source, raw=dict(table),
                                calibration=calibration, uncertainty=uncertainty))


def _camera(defaults: Mapping[str, Any], table: Any, section: str) -> CameraConfig:
    """One camera table over the checked ``[camera]`` defaults."""
    return _build(CameraConfig, {**defaults, **_check_table(CameraConfig, table, section)}, section)


def _parse_calibration(table: Any, defaults: Mapping[str, Any],
                       cameras: list[CameraConfig]) -> tuple[CameraConfig, CameraConfig]:
    """``[calibration]``: tables ``camera1`` / ``camera2`` (keys of ``[cameraN]``, ``[camera]`` defaults
    apply); a camera left out is believed exactly as it is."""
    if not isinstance(table, Mapping):
        raise ConfigError(f"[calibration] must be a table of camera1 / camera2 tables, got {table!r}")
    unknown = sorted(set(table) - {"camera1", "camera2"})
    if unknown:
        raise ConfigError(f"[calibration] unknown key {unknown[0]!r}; allowed: camera1, camera2")
    believed = []
    for i, name in enumerate(("camera1", "camera2")):
        if name not in table:
            believed.append(cameras[i])
            continue
        believed.append(_camera(defaults, table[name], f"calibration.{name}"))
    return believed[0], believed[1]


def load_config(path: str | Path) -> Config:
    """Read and validate a TOML configuration file.

    Raises
    ------
    ConfigError
        The file is missing, is not UTF-8 TOML, or any key is invalid (the message names it).
    """
    return parse_config(read_toml(path), source=str(path))


def read_toml(path: str | Path) -> dict[str, Any]:
    """The table of a TOML file; :class:`ConfigError` naming the file if unreadable or not TOML."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a UTF-8 text file (byte {exc.start}: {exc.reason})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None


def schema() -> list[dict[str, Any]]:
    """Every configuration key: section, key, kind, length, unit, sign, choices, default, doc.

    ``[camera]`` shares the keys of ``[camera1]`` / ``[camera2]`` (as defaults for both).
    """
    rows = []
    cameras = "camera1 / camera2 (defaults in [camera]; also calibration.camera1 / .camera2)"
    tables = ((cameras, CameraConfig), *_SECTIONS.items(), ("uncertainty", UncertaintyConfig),
              ("uncertainty.camera1 / uncertainty.camera2 (default: [uncertainty]'s)", CameraUncertaintyConfig))
    for section, cls in tables:
        for f in dataclasses.fields(cls):
            if "kind" not in f.metadata:
                continue
            m = f.metadata
            default = None if f.default is dataclasses.MISSING else f.default
            rows.append({"section": section, "key": f.name, "kind": m["kind"], "length": m["length"],
                         "unit": m["unit"], "sign": m["sign"], "choices": _choices(m),
                         "required": f.default is dataclasses.MISSING, "default": default, "doc": m["doc"]})
    return rows

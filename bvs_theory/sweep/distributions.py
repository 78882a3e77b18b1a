"""The ``[random]`` distributions of a sweep spec: one registry entry per kind (parse, draw, row columns).

A :class:`DistributionKind` holds everything the sweep needs to know about one kind of
distribution; :data:`DISTRIBUTIONS` is the registry (add one with :func:`register_distribution`).
The shipped kinds are registered at the bottom of this module. The validation helpers that name
``[section] key`` in their errors are shared with :mod:`bvs_theory.sweep.spec`.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bvs_theory.config import (
    CameraConfig,
    Config,
    ConfigError,
    ControllerConfig,
    MarkersConfig,
    RobotConfig,
    ScenarioConfig,
    SensingConfig,
    parse_config,
)
from bvs_theory.core.geometry import matrix_to_euler_xyz, pose_mm_deg_to_position_rotation, rotation_from_vector
from bvs_theory.core.registry import Registry
from bvs_theory.core.tomlio import plain_value
from bvs_theory.sweep.aiming import aim_camera

__all__ = ["CAMERA_SECTIONS", "DISTRIBUTIONS", "Distribution", "DistributionKind", "DrawContext", "ParseContext",
           "apply_key", "base_value_of", "check_key", "distribution", "distribution_table", "key_stream_id",
           "parse_distribution", "parse_range", "register_distribution", "spec_error", "unregister_distribution",
           "validate_value"]


#: Keys of an ``aim`` table: required, and optional.
_AIM_REQUIRED, _AIM_OPTIONAL = ("offset_mm", "error_deg"), ("misalignment_deg", "target_mm")
CAMERA_SECTIONS = ("camera1", "camera2")
#: Sections a sweep may vary, and their dataclasses (for the key check).
_SECTION_CLASSES: dict[str, type] = {"camera1": CameraConfig, "camera2": CameraConfig, "markers": MarkersConfig,
                                     "robot": RobotConfig, "scenario": ScenarioConfig,
                                     "controller": ControllerConfig, "sensing": SensingConfig}
_FORBIDDEN = {"controller.method": "use [sweep] methods", "controller.level": "use [sweep] levels"}


@dataclass(frozen=True)
class Distribution:
    """A validated ``[random]`` entry: ``kind`` of :data:`DISTRIBUTIONS` and its parameter."""

    kind: str
    param: Any


@dataclass(frozen=True, eq=False)
class ParseContext:
    """What a distribution's ``parse`` sees of the ``[random]`` entry ``key = { KIND = param }``.

    Attributes
    ----------
    key : str
        ``section.key`` of the config.
    where : str
        Where errors point: ``[random] 'key' KIND``.
    base_value : Any
        The base config's value of ``key`` (after ``[fixed]``).
    base : Config
        The base config (after ``[fixed]``).
    base_table : Mapping
        Its table (as parsed TOML), for :meth:`validate`.
    """

    key: str
    where: str
    base_value: Any
    base: Config
    base_table: Mapping[str, Any]

    @property
    def name(self) -> str:
        """The key's name inside its section (``misalignment_deg`` for ``camera1.misalignment_deg``)."""
        return self.key.split(".")[1]

    @property
    def is_vector(self) -> bool:
        """The base value is a list (stored as a tuple)."""
        return isinstance(self.base_value, tuple)

    def fail(self, message: str) -> ConfigError:
        """A :class:`~bvs_theory.config.ConfigError` naming :attr:`where`."""
        return spec_error(self.where, message)

    def validate(self, value: Any) -> None:
        """Raise a :class:`~bvs_theory.config.ConfigError` unless ``key = value`` on the base config is valid."""
        validate_value(self.base_table, self.key, value, self.where)


@dataclass(frozen=True, eq=False)
class DrawContext:
    """What a distribution's ``draw`` sees.

    Attributes
    ----------
    key : str
        ``section.key`` of the config.
    base_value : Any
        The base config's value of ``key`` (after ``[fixed]``).
    base : Config
        The base config (after ``[fixed]``).
    drawn : Mapping
        ``key -> value`` of the grid cell and of the distributions drawn before this one
        (all the others, for a distribution with ``after_others``).
    """

    key: str
    base_value: Any
    base: Config
    drawn: Mapping[str, Any]


def _no_keys(key: str) -> tuple[str, ...]:
    return ()


@dataclass(frozen=True)
class DistributionKind:
    """One kind of ``[random]`` distribution: everything the sweep needs to know about it.

    Attributes
    ----------
    name : str
        What a spec writes: ``key = { NAME = parameter }``.
    applies_to : str
        Which keys it applies to (docs).
    doc : str
        What it draws (docs: the module's table).
    parse : callable
        ``parse(param, ctx: ParseContext) -> validated parameter``; raises a
        :class:`~bvs_theory.config.ConfigError` naming ``ctx.where`` (``ctx.fail``).
    draw : callable
        ``draw(rng, param, ctx: DrawContext) -> (values, drivers)``: ``key -> config value`` (the
        entry's key, and any of :attr:`also_sets`) and ``row column -> driving number``.
    columns : callable
        ``columns(key, param) -> row columns`` of the varied scalars it records (the key itself
        for a drawn scalar, else the driving numbers of ``draw``, in order).
    after_others : bool
        Drawn after every other distribution (it may read their values in ``ctx.drawn``).
    also_sets : callable
        ``also_sets(key) -> keys`` it sets besides ``key``: a spec may not give those elsewhere.
    also_sets_hint : str
        Appended to that error.
    """

    name: str
    applies_to: str
    doc: str
    parse: Callable[[Any, ParseContext], Any]
    draw: Callable[[np.random.Generator, Any, DrawContext], tuple[dict[str, Any], dict[str, float]]]
    columns: Callable[[str, Any], Sequence[str]]
    after_others: bool = False
    also_sets: Callable[[str], tuple[str, ...]] = field(default=_no_keys)
    also_sets_hint: str = ""


_DISTRIBUTIONS: Registry[DistributionKind] = Registry(
    "distribution", DistributionKind,
    lambda name: ValueError(f"unknown distribution {name!r}; allowed: {', '.join(_DISTRIBUTIONS.names())}"))
#: Every registered distribution by name, in registration order (a read-only view of the registry).
DISTRIBUTIONS: Mapping[str, DistributionKind] = _DISTRIBUTIONS.view


#: Add a :class:`DistributionKind` to :data:`DISTRIBUTIONS` (``register_distribution(entry, replace=False)``),
#: remove one by name (``unregister_distribution(name)``), look one up (``distribution(name)``; ValueError
#: listing the registered names).
register_distribution, unregister_distribution, distribution = (_DISTRIBUTIONS.register, _DISTRIBUTIONS.unregister,
                                                                _DISTRIBUTIONS.get)


def spec_error(where: str, message: str) -> ConfigError:
    return ConfigError(f"{where}: {message}")


def base_value_of(base: Config, key: str) -> Any:
    """The base config's value of ``section.key`` (camera keys after the [camera] defaults)."""
    section, name = key.split(".", 1)
    obj = getattr(base, section)
    if obj is None:  # [scenario] absent
        raise ConfigError(f"[random] {key!r}: the base config has no [{section}] section")
    return getattr(obj, name)


def check_key(key: Any, where: str) -> None:
    if not isinstance(key, str) or key.count(".") != 1:
        raise spec_error(where, f"key {key!r} must be 'section.key' of the config (e.g. 'sensing.pixel_noise_px')")
    if key in _FORBIDDEN:
        raise spec_error(where, f"key {key!r} cannot be swept here: {_FORBIDDEN[key]}")
    section, name = key.split(".")
    if section == "camera":
        raise spec_error(where, f"key {key!r}: vary camera1.{name} and camera2.{name} instead of [camera]")
    if section not in _SECTION_CLASSES:
        raise spec_error(where, f"key {key!r}: unknown section {section!r}; allowed: {', '.join(_SECTION_CLASSES)}")
    fields = [f.name for f in dataclasses.fields(_SECTION_CLASSES[section]) if "kind" in f.metadata]
    if name not in fields:
        raise spec_error(where, f"key {key!r}: [{section}] has no key {name!r}; allowed: {', '.join(fields)}")


def apply_key(table: dict[str, Any], key: str, value: Any) -> None:
    section, name = key.split(".")
    table.setdefault(section, {})[name] = value


def validate_value(base_table: Mapping[str, Any], key: str, value: Any, where: str) -> None:
    """Check that ``key = value`` on the base config is a valid config (the error names both)."""
    table = copy.deepcopy(dict(base_table))
    apply_key(table, key, plain_value(value))
    try:
        parse_config(table, source=where)
    except ConfigError as exc:
        raise spec_error(where, f"{key} = {value!r} gives an invalid config: {exc}") from None


def parse_range(value: Any, where: str, *, nonnegative: bool = False, positive: bool = False,
                within: tuple[float, float] | None = None) -> tuple[float, float]:
    """A spec's ``[lo, hi]``: two finite numbers, lo <= hi, optionally > 0, >= 0 or inside ``within``;
    a :class:`~bvs_theory.config.ConfigError` naming ``where`` otherwise (sweep and design specs)."""
    ok = (isinstance(value, list) and len(value) == 2
          and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in value))
    if not ok:
        raise spec_error(where, f"expected [lo, hi] (two finite numbers), got {value!r}")
    lo, hi = float(value[0]), float(value[1])
    if lo > hi:
        raise spec_error(where, f"lo > hi in {value!r}")
    if positive and lo <= 0:
        raise spec_error(where, f"values must be > 0, got {value!r}")
    if nonnegative and lo < 0:
        raise spec_error(where, f"values must be >= 0, got {value!r}")
    if within is not None and not (within[0] <= lo and hi <= within[1]):
        raise spec_error(where, f"values must lie in [{within[0]:g}, {within[1]:g}], got {value!r}")
    return lo, hi


def parse_distribution(key: str, entry: Any, base: Config, base_table: Mapping[str, Any]) -> Distribution:
    where = f"[random] {key!r}"
    if not isinstance(entry, Mapping) or len(entry) != 1:
        raise spec_error(where, f"expected {{ DISTRIBUTION = PARAMETER }} with one of {', '.join(DISTRIBUTIONS)}; "
                           f"got {entry!r}")
    (kind, param), = entry.items()
    if kind not in DISTRIBUTIONS:
        raise spec_error(where, f"unknown distribution {kind!r}; allowed: {', '.join(DISTRIBUTIONS)}")
    ctx = ParseContext(key=key, where=f"{where} {kind}", base_value=base_value_of(base, key), base=base,
                       base_table=base_table)
    return Distribution(kind, DISTRIBUTIONS[kind].parse(param, ctx))


def _parse_choice(param: Any, ctx: ParseContext) -> tuple[Any, ...]:
    if not isinstance(param, list) or not param:
        raise ctx.fail(f"expected a non-empty list of values, got {param!r}")
    for v in param:
        ctx.validate(v)
    return tuple(param)


def _parse_around_desired(param: Any, ctx: ParseContext) -> dict[str, tuple[float, float]]:
    if ctx.key != "scenario.initial_pose":
        raise ctx.fail("applies to scenario.initial_pose only")
    if not isinstance(param, Mapping) or set(param) != {"distance_mm", "rotation_deg"}:
        raise ctx.fail(f"expected {{ distance_mm = [lo, hi], rotation_deg = [lo, hi] }}, got {param!r}")
    return {k: parse_range(param[k], f"{ctx.where} {k}", nonnegative=True) for k in sorted(param)}


def _parse_direction(param: Any, ctx: ParseContext) -> float:
    if not (isinstance(param, int | float) and not isinstance(param, bool) and math.isfinite(param) and param > 0):
        raise ctx.fail(f"expected a radius > 0 (mm), got {param!r}")
    if not (ctx.is_vector and len(ctx.base_value) == 3 and ctx.name.endswith("_mm")):
        raise ctx.fail(f"applies to 3-vectors in mm (e.g. markers.p2_offset_mm), not {ctx.key}")
    return float(param)


def _parse_misalignment(param: Any, ctx: ParseContext) -> tuple[float, float]:
    if ctx.name != "misalignment_deg":
        raise ctx.fail(f"applies to camera1/camera2.misalignment_deg, not {ctx.key}")
    return parse_range(param, ctx.where, nonnegative=True)


def _parse_offset_mm(param: Any, ctx: ParseContext) -> tuple[float, float]:
    if not (ctx.is_vector and len(ctx.base_value) == 3 and ctx.name.endswith("_mm")):
        raise ctx.fail(f"applies to 3-vectors in mm (e.g. camera1.position_mm), not {ctx.key}")
    return parse_range(param, ctx.where, nonnegative=True)


def _parse_float_range(param: Any, ctx: ParseContext, *, scale: bool) -> tuple[float, float]:
    """``[lo, hi]`` of ``uniform`` (a float scalar) or ``scale`` (a float or float vector: ``lo > 0``);
    both ends must make a valid config."""
    lo, hi = parse_range(param, ctx.where, positive=scale)
    value, is_vector = ctx.base_value, ctx.is_vector
    if value is None or isinstance(value, bool | str) or (is_vector and not all(isinstance(v, float) for v in value)):
        raise ctx.fail(f"applies to float keys; {ctx.key} is {value!r} in the base config")
    if not scale and (is_vector or not isinstance(value, float)):
        raise ctx.fail(f"applies to float scalars; {ctx.key} is {value!r} (use choice for others)")
    ends = [[x * f for x in value] if is_vector else value * f for f in (lo, hi)] if scale else [lo, hi]
    for end in ends:
        ctx.validate(end)
    return lo, hi


def _parse_uniform(param: Any, ctx: ParseContext) -> tuple[float, float]:
    return _parse_float_range(param, ctx, scale=False)


def _parse_scale(param: Any, ctx: ParseContext) -> tuple[float, float]:
    return _parse_float_range(param, ctx, scale=True)


def _parse_aim_entry(param: Any, ctx: ParseContext) -> dict[str, Any]:
    return _parse_aim(ctx.key, param, ctx.where)


def _parse_aim(key: str, param: Any, where: str) -> dict[str, Any]:
    """The validated table of an ``aim`` distribution (see the module docstring)."""
    if key not in {f"{c}.position_mm" for c in CAMERA_SECTIONS}:
        raise spec_error(where, f"applies to camera1.position_mm or camera2.position_mm, not {key}")
    allowed = (*_AIM_REQUIRED, *_AIM_OPTIONAL)
    if not isinstance(param, Mapping):
        raise spec_error(where, f"expected {{ {' = ..., '.join(allowed)} = ... }}, got {param!r}")
    if unknown := sorted(set(param) - set(allowed)):
        raise spec_error(where, f"unknown key {unknown[0]!r}; allowed: {', '.join(allowed)}")
    if missing := [k for k in _AIM_REQUIRED if k not in param]:
        raise spec_error(where, f"{missing[0]} is missing")
    out: dict[str, Any] = {k: parse_range(param[k], f"{where} {k}", nonnegative=True) for k in _AIM_REQUIRED}
    out["misalignment_deg"] = (parse_range(param["misalignment_deg"], f"{where} misalignment_deg", nonnegative=True)
                               if "misalignment_deg" in param else None)
    target = param.get("target_mm")
    if target is not None and not (isinstance(target, list) and len(target) == 3 and all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in target)):
        raise spec_error(f"{where} target_mm", f"expected [x, y, z] (three finite numbers, mm), got {target!r}")
    out["target_mm"] = None if target is None else tuple(float(v) for v in target)
    return out


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def key_stream_id(key: str) -> int:
    return int.from_bytes(hashlib.sha256(key.encode()).digest()[:4], "little")


def _draw_choice(rng: np.random.Generator, param: tuple[Any, ...],
                 ctx: DrawContext) -> tuple[dict[str, Any], dict[str, float]]:
    return {ctx.key: param[int(rng.integers(len(param)))]}, {}


def _draw_uniform(rng: np.random.Generator, param: tuple[float, float],
                  ctx: DrawContext) -> tuple[dict[str, Any], dict[str, float]]:
    return {ctx.key: float(rng.uniform(*param))}, {}


def _draw_scale(rng: np.random.Generator, param: tuple[float, float],
                ctx: DrawContext) -> tuple[dict[str, Any], dict[str, float]]:
    factor = float(np.exp(rng.uniform(np.log(param[0]), np.log(param[1]))))
    base_value = ctx.base_value
    value = [v * factor for v in base_value] if isinstance(base_value, tuple) else base_value * factor
    return {ctx.key: value}, {f"{ctx.key}.scale": factor}


def _draw_offset_mm(rng: np.random.Generator, param: tuple[float, float],
                    ctx: DrawContext) -> tuple[dict[str, Any], dict[str, float]]:
    length = float(rng.uniform(*param))
    return {ctx.key: (np.asarray(ctx.base_value) + length * _unit(rng)).tolist()}, {f"{ctx.key}.offset_mm": length}


def _draw_direction(rng: np.random.Generator, param: float,
                    ctx: DrawContext) -> tuple[dict[str, Any], dict[str, float]]:
    v = param * _unit(rng)
    polar = float(np.degrees(np.arccos(np.clip(v[2] / param, -1.0, 1.0))))
    return {ctx.key: v.tolist()}, {f"{ctx.key}.polar_deg": polar}


def _draw_misalignment(rng: np.random.Generator, param: tuple[float, float],
                       ctx: DrawContext) -> tuple[dict[str, Any], dict[str, float]]:
    angle = float(rng.uniform(*param))
    R = rotation_from_vector(np.radians(angle) * _unit(rng))
    return {ctx.key: np.degrees(matrix_to_euler_xyz(R)).tolist()}, {f"{ctx.key}.angle_deg": angle}


def _draw_around_desired(rng: np.random.Generator, param: Mapping[str, tuple[float, float]],
                         ctx: DrawContext) -> tuple[dict[str, Any], dict[str, float]]:
    distance = float(rng.uniform(*param["distance_mm"]))
    rotation = float(rng.uniform(*param["rotation_deg"]))
    p, R = pose_mm_deg_to_position_rotation(ctx.base.scenario.desired_pose)
    p_start = p * 1e3 + distance * _unit(rng)
    R_start = rotation_from_vector(np.radians(rotation) * _unit(rng)) @ R
    return ({ctx.key: [*p_start.tolist(), *np.degrees(matrix_to_euler_xyz(R_start)).tolist()]},
            {f"{ctx.key}.distance_mm": distance, f"{ctx.key}.rotation_deg": rotation})


def _draw_aim_entry(rng: np.random.Generator, param: Mapping[str, Any],
                    ctx: DrawContext) -> tuple[dict[str, Any], dict[str, float]]:
    goal = ctx.drawn.get("scenario.desired_pose", ctx.base.scenario.desired_pose)
    return _draw_aim(rng, ctx.key, param, ctx.base_value, goal)


def _draw_aim(rng: np.random.Generator, key: str, param: Mapping[str, Any], base_position_mm: Sequence[float],
              goal_pose: Sequence[float]) -> tuple[dict[str, Any], dict[str, float]]:
    """One camera placed by aim: ``(key -> config value, row column -> drawn number)``.

    The offset is a uniform direction in the two off-plane coordinates times U(offset_mm); then
    :func:`aim_camera`; then ``E_aim E_mis`` (each exp(a [n]x), n uniform on the sphere) written as
    the misalignment's xyz angles.
    """
    camera = key.split(".")[0]
    free = (1, 2) if camera == "camera1" else (0, 2)
    length = float(rng.uniform(*param["offset_mm"]))
    phi = float(rng.uniform(0.0, 2.0 * math.pi))
    position = [float(v) for v in base_position_mm]
    position[free[0]] += length * math.cos(phi)
    position[free[1]] += length * math.sin(phi)
    target = param["target_mm"] if param["target_mm"] is not None else list(goal_pose[:3])
    position, psi = aim_camera(camera, target, position)
    error = float(rng.uniform(*param["error_deg"]))
    R = rotation_from_vector(np.radians(error) * _unit(rng))
    drivers = {f"{key}.offset_mm": length, f"{camera}.psi_deg": psi, f"{camera}.aim_error_deg": error}
    if param["misalignment_deg"] is not None:
        angle = float(rng.uniform(*param["misalignment_deg"]))
        R = R @ rotation_from_vector(np.radians(angle) * _unit(rng))
        drivers[f"{camera}.misalignment_deg.angle_deg"] = angle
    return ({key: position, f"{camera}.psi_deg": psi,
             f"{camera}.misalignment_deg": np.degrees(matrix_to_euler_xyz(R)).tolist()}, drivers)


# --- the shipped distributions ---------------------------------------------------------------

def _key_column(key: str, param: Any) -> tuple[str, ...]:
    return (key,)


def _choice_columns(key: str, param: tuple[Any, ...]) -> tuple[str, ...]:
    return () if isinstance(param[0], list | tuple) else (key,)  # a choice of vectors: no scalar


def _suffix_columns(*suffixes: str) -> Callable[[str, Any], tuple[str, ...]]:
    def columns(key: str, param: Any) -> tuple[str, ...]:
        return tuple(f"{key}.{s}" for s in suffixes)
    return columns


def _aim_columns(key: str, param: Mapping[str, Any]) -> tuple[str, ...]:
    camera = key.split(".")[0]
    return (f"{key}.offset_mm", f"{camera}.psi_deg", f"{camera}.aim_error_deg",
            *([f"{camera}.misalignment_deg.angle_deg"] * (param["misalignment_deg"] is not None)))


def _aim_also_sets(key: str) -> tuple[str, ...]:
    camera = key.split(".")[0]
    return (f"{camera}.psi_deg", f"{camera}.misalignment_deg")


for _entry in (
    DistributionKind("uniform", "float scalar", "uniform in [lo, hi]", _parse_uniform, _draw_uniform, _key_column),
    DistributionKind("choice", "any key", "one of the listed values, equally likely", _parse_choice, _draw_choice,
                     _choice_columns),
    DistributionKind("scale", "float (vector)", "base value times ``exp(U(log lo, log hi))`` (log-uniform), lo > 0",
                     _parse_scale, _draw_scale, _suffix_columns("scale")),
    DistributionKind("offset_mm", "3-vector (mm)", "base value + uniform random direction x U(lo, hi), lo >= 0",
                     _parse_offset_mm, _draw_offset_mm, _suffix_columns("offset_mm")),
    DistributionKind("direction", "3-vector (mm)", "uniform on the sphere of that radius (> 0); records the polar "
                     "angle from the z axis of its frame", _parse_direction, _draw_direction,
                     _suffix_columns("polar_deg")),
    DistributionKind("misalignment", "misalignment_deg", "rotation exp(a [n]x), n uniform on the sphere, "
                     "a ~ U(lo, hi) >= 0, written as its xyz angles (Rx Ry Rz = exp(a [n]x))",
                     _parse_misalignment, _draw_misalignment, _suffix_columns("angle_deg")),
    DistributionKind("around_desired", "initial_pose", "``{ distance_mm = [lo, hi], rotation_deg = [lo, hi] }``: "
                     "start = desired pose moved by d ~ U(distance_mm) along a random direction and rotated by "
                     "r ~ U(rotation_deg) about a random axis (world frame)", _parse_around_desired,
                     _draw_around_desired, _suffix_columns("distance_mm", "rotation_deg")),
    DistributionKind("aim", "cameraN.position_mm", "``{ offset_mm = [lo, hi], error_deg = [lo, hi], "
                     "misalignment_deg = [lo, hi] (optional), target_mm = [x, y, z] (optional) }``: camera placement "
                     "by aim (docs/theory/cameras.md, see **Aim**); sets position_mm, psi_deg and misalignment_deg",
                     _parse_aim_entry, _draw_aim_entry, _aim_columns, after_others=True, also_sets=_aim_also_sets,
                     also_sets_hint=" (give the misalignment as the aim's misalignment_deg)"),
):
    register_distribution(_entry)
del _entry


def distribution_table() -> str:
    """The module docstring's table of :data:`DISTRIBUTIONS` (reStructuredText)."""
    rows = [(f"``{d.name}``", d.applies_to, d.doc) for d in DISTRIBUTIONS.values()]
    widths = [max(len(r[i]) for r in rows) for i in range(2)]
    rule = f"{'=' * widths[0]}  {'=' * widths[1]}  {'=' * 40}"
    return "\n".join([rule, *(f"{a:<{widths[0]}}  {b:<{widths[1]}}  {c}" for a, b, c in rows), rule])


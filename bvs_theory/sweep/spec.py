"""Sweep specifications: a TOML file -> validated :class:`SweepSpec` -> one config per run id.

A spec names a base configuration and what to vary (THEORY §10)::

    [sweep]
    base = "paper_exp.toml"        # a shipped config name, or a path relative to the spec
    methods = ["dp", "kp-kalman"]  # any of bvs_theory.control.methods.METHODS
    levels = ["cartesian"]         # cartesian | torque
    samples = 10                   # random draws per grid cell
    seed = 0
    certificates = true            # optional: DP rows get their certificate columns (default true)
    [fixed]                        # optional: set for every run ("section.key" = value)
    "scenario.duration_s" = 8.0
    [grid]                         # full factorial, in the order written
    "sensing.latency_frames" = [0, 2]
    [random]                       # one value per draw
    "sensing.pixel_noise_px" = { uniform = [0.0, 1.0] }

Distributions (``lo, hi`` inclusive; angles in deg, lengths in mm), one entry each of
:data:`DISTRIBUTIONS` (add one with :func:`register_distribution`):

.. distributions-table

**Aim.** ``"camera1.position_mm" = { aim = { offset_mm = [lo, hi], error_deg = [lo, hi],
misalignment_deg = [lo, hi], target_mm = [x, y, z] } }`` (the last two optional; the target
defaults to p1 at the goal, ``scenario.desired_pose``). Camera 1's optical axis stays in the
plane x = x1 (its x axis is world x), camera 2's in y = y2. To aim at P: ``x1 = P_x``,
``psi1 = atan2(P_z - z1, P_y - y1)``; ``y2 = P_y``, ``psi2 = atan2(-(P_z - z2), P_x - x2)``.
The camera's rotation is ``R_tilt B E_aim E_mis`` and ``misalignment_deg`` holds the xyz angles of
``E_aim E_mis``; the row records ``cameraN.position_mm.offset_mm``, ``cameraN.aim_error_deg``
and ``cameraN.misalignment_deg.angle_deg``. The spec may not also set that camera's
``psi_deg`` or ``misalignment_deg``.

**Run ids.** ``N = cells x samples x methods x levels``; run id
``((cell * samples + sample) * len(methods) + method) * len(levels) + level``, the grid cells in
row-major order of the ``[grid]`` keys as written (the last key varies fastest). The
*draw* ``cell * samples + sample`` fixes every drawn value; all methods and levels of a draw
see the same cameras, markers, poses and noise seed (paired comparison). The random values
of sample ``j`` are drawn from ``numpy.random.SeedSequence(seed, spawn_key=(j,))``, the same for
every grid cell (common random numbers: two cells differ only in their grid values).
Unless the spec sets ``sensing.seed``, each draw gets its own noise seed from that stream.

**Calibration.** A run's ``[calibration]`` is the base config's (or, absent, its true cameras
before the draw): kp-nominal believes the base cameras while the sweep perturbs the true ones.

A run's config is therefore a pure function of (spec, run id): :func:`run_table`.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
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
    read_toml,
)
from bvs_theory.control.methods import LEVELS, level_support, method, method_names, methods_for_level
from bvs_theory.core.geometry import matrix_to_euler_xyz, pose_mm_deg_to_position_rotation, rotation_from_vector
from bvs_theory.core.registry import Registry
from bvs_theory.shipped import directory, find, listing, locate, names

__all__ = ["DISTRIBUTIONS", "SHIPPED_CONFIGS", "SHIPPED_SWEEPS", "Distribution", "DistributionKind", "ParseContext",
           "DrawContext", "register_distribution", "unregister_distribution", "distribution", "RunKey", "SweepSpec",
           "load_spec", "parse_spec", "run_key", "draw_values", "run_table", "run_config", "shipped_sweeps",
           "to_toml", "aim_camera", "parse_range"]

#: Where the shipped configurations and sweeps live (package data, :mod:`bvs_theory.shipped`).
SHIPPED_CONFIGS, SHIPPED_SWEEPS = directory("config"), directory("sweep")

#: Keys of an ``aim`` table: required, and optional.
_AIM_REQUIRED, _AIM_OPTIONAL = ("offset_mm", "error_deg"), ("misalignment_deg", "target_mm")
_CAMERA_SECTIONS = ("camera1", "camera2")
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
        return _fail(self.where, message)

    def validate(self, value: Any) -> None:
        """Raise a :class:`~bvs_theory.config.ConfigError` unless ``key = value`` on the base config is valid."""
        _validate_value(self.base_table, self.key, value, self.where)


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


def register_distribution(entry: DistributionKind, *, replace: bool = False) -> DistributionKind:
    """Add ``entry`` to :data:`DISTRIBUTIONS` and return it (ValueError if the name is taken and not ``replace``)."""
    return _DISTRIBUTIONS.register(entry, replace=replace)


def unregister_distribution(name: str) -> DistributionKind:
    """Remove the distribution ``name`` from :data:`DISTRIBUTIONS` and return its record."""
    return _DISTRIBUTIONS.unregister(name)


def distribution(name: str) -> DistributionKind:
    """The registered distribution ``name``; ValueError listing the registered names otherwise."""
    return _DISTRIBUTIONS.get(name)


@dataclass(frozen=True)
class RunKey:
    """Where a run id sits: grid cell, sample, draw (= cell * samples + sample), method, level."""

    run_id: int
    cell: int
    sample: int
    draw: int
    method: str
    level: str


@dataclass(frozen=True, eq=False)
class SweepSpec:
    """A validated sweep specification (see the module docstring).

    Attributes
    ----------
    name : str
        The spec file's stem (``calibration`` for ``calibration.toml``).
    table : dict
        The spec as parsed TOML (what its hash is computed from, with the base table).
    base_table : dict
        The base configuration as parsed TOML.
    methods, levels : tuple of str
    samples, seed : int
    fixed : tuple of (key, value)
    grid : tuple of (key, tuple of values)
    random : tuple of (key, Distribution)
    """

    name: str
    table: Mapping[str, Any]
    base_table: Mapping[str, Any]
    methods: tuple[str, ...]
    levels: tuple[str, ...]
    samples: int
    seed: int
    fixed: tuple[tuple[str, Any], ...]
    grid: tuple[tuple[str, tuple[Any, ...]], ...]
    random: tuple[tuple[str, Distribution], ...]
    #: Whether the DP rows get their certificate columns (``[sweep] certificates``, default true; a sampled
    #: certificate costs 60-75 ms per distinct rig, more than a run: false leaves them False / NaN).
    certificates: bool = True

    @property
    def n_cells(self) -> int:
        return math.prod(len(values) for _, values in self.grid)

    @property
    def n_draws(self) -> int:
        return self.n_cells * self.samples

    @property
    def n_runs(self) -> int:
        return self.n_draws * len(self.methods) * len(self.levels)

    @property
    def spec_hash(self) -> str:
        """SHA-256 of the spec and base tables (canonical JSON): a DIR belongs to one hash."""
        text = json.dumps({"spec": self.table, "base": self.base_table}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()

    def varied(self) -> list[str]:
        """Row columns of the varied scalars, in spec order: grid keys, then each draw's driver."""
        scalar_grid = [key for key, values in self.grid if not isinstance(values[0], list | tuple)]
        scalar_random = [column for key, d in self.random for column in distribution(d.kind).columns(key, d.param)]
        return scalar_grid + scalar_random

    def with_changes(self, *, samples: int | None = None, fixed: Mapping[str, Any] | None = None,
                     grid: Mapping[str, Sequence[Any]] | None = None) -> SweepSpec:
        """A reduced or altered copy (validated again), e.g. for the quick sweeps of ``bvs reproduce``."""
        table = copy.deepcopy(dict(self.table))
        if samples is not None:
            table["sweep"]["samples"] = samples
        if grid:
            table["grid"] = {**table.get("grid", {}), **{k: list(v) for k, v in grid.items()}}
        if fixed:
            table["fixed"] = {**table.get("fixed", {}), **fixed}
        return parse_spec(table, base_table=self.base_table, name=self.name)


def aim_camera(camera: str, target_mm: Sequence[float], position_mm: Sequence[float]) -> tuple[list[float], float]:
    """Place a camera of the bi-axial rig so that its optical axis passes through a target (THEORY §3).

    Parameters
    ----------
    camera : {"camera1", "camera2"}
    target_mm : sequence of 3 floats
        The target P in the world frame, mm.
    position_mm : sequence of 3 floats
        A centre whose two coordinates off the aim plane are kept (y, z for camera 1; x, z for
        camera 2), mm.

    Returns
    -------
    position_mm : list of 3 floats
        The centre with its in-plane coordinate set to the target's (``x1 = P_x``, ``y2 = P_y``), mm.
    psi_deg : float
        ``psi1 = atan2(P_z - z1, P_y - y1)`` or ``psi2 = atan2(-(P_z - z2), P_x - x2)``, deg.
    """
    P, t = [float(v) for v in target_mm], [float(v) for v in position_mm]
    if camera == "camera1":
        t[0] = P[0]
        psi = math.atan2(P[2] - t[2], P[1] - t[1])
    elif camera == "camera2":
        t[1] = P[1]
        psi = math.atan2(-(P[2] - t[2]), P[0] - t[0])
    else:
        raise ValueError(f"camera must be camera1 or camera2, got {camera!r}")
    return t, math.degrees(psi)


# --- validation ------------------------------------------------------------------------------

def _fail(where: str, message: str) -> ConfigError:
    return ConfigError(f"{where}: {message}")


def _base_value(base: Config, key: str) -> Any:
    """The base config's value of ``section.key`` (camera keys after the [camera] defaults)."""
    section, name = key.split(".", 1)
    obj = getattr(base, section)
    if obj is None:  # [scenario] absent
        raise ConfigError(f"[random] {key!r}: the base config has no [{section}] section")
    return getattr(obj, name)


def _check_key(key: Any, where: str) -> None:
    if not isinstance(key, str) or key.count(".") != 1:
        raise _fail(where, f"key {key!r} must be 'section.key' of the config (e.g. 'sensing.pixel_noise_px')")
    if key in _FORBIDDEN:
        raise _fail(where, f"key {key!r} cannot be swept here: {_FORBIDDEN[key]}")
    section, name = key.split(".")
    if section == "camera":
        raise _fail(where, f"key {key!r}: vary camera1.{name} and camera2.{name} instead of [camera]")
    if section not in _SECTION_CLASSES:
        raise _fail(where, f"key {key!r}: unknown section {section!r}; allowed: {', '.join(_SECTION_CLASSES)}")
    fields = [f.name for f in dataclasses.fields(_SECTION_CLASSES[section]) if "kind" in f.metadata]
    if name not in fields:
        raise _fail(where, f"key {key!r}: [{section}] has no key {name!r}; allowed: {', '.join(fields)}")


def _apply(table: dict[str, Any], key: str, value: Any) -> None:
    section, name = key.split(".")
    table.setdefault(section, {})[name] = value


def _validate_value(base_table: Mapping[str, Any], key: str, value: Any, where: str) -> None:
    """Check that ``key = value`` on the base config is a valid config (the error names both)."""
    table = copy.deepcopy(dict(base_table))
    _apply(table, key, _plain(value))
    try:
        parse_config(table, source=where)
    except ConfigError as exc:
        raise _fail(where, f"{key} = {value!r} gives an invalid config: {exc}") from None


def parse_range(value: Any, where: str, *, nonnegative: bool = False, positive: bool = False,
                within: tuple[float, float] | None = None) -> tuple[float, float]:
    """A spec's ``[lo, hi]``: two finite numbers, lo <= hi, optionally > 0, >= 0 or inside ``within``;
    a :class:`~bvs_theory.config.ConfigError` naming ``where`` otherwise (sweep and design specs)."""
    ok = (isinstance(value, list) and len(value) == 2
          and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in value))
    if not ok:
        raise _fail(where, f"expected [lo, hi] (two finite numbers), got {value!r}")
    lo, hi = float(value[0]), float(value[1])
    if lo > hi:
        raise _fail(where, f"lo > hi in {value!r}")
    if positive and lo <= 0:
        raise _fail(where, f"values must be > 0, got {value!r}")
    if nonnegative and lo < 0:
        raise _fail(where, f"values must be >= 0, got {value!r}")
    if within is not None and not (within[0] <= lo and hi <= within[1]):
        raise _fail(where, f"values must lie in [{within[0]:g}, {within[1]:g}], got {value!r}")
    return lo, hi


def _parse_distribution(key: str, entry: Any, base: Config, base_table: Mapping[str, Any]) -> Distribution:
    where = f"[random] {key!r}"
    if not isinstance(entry, Mapping) or len(entry) != 1:
        raise _fail(where, f"expected {{ DISTRIBUTION = PARAMETER }} with one of {', '.join(DISTRIBUTIONS)}; "
                           f"got {entry!r}")
    (kind, param), = entry.items()
    if kind not in DISTRIBUTIONS:
        raise _fail(where, f"unknown distribution {kind!r}; allowed: {', '.join(DISTRIBUTIONS)}")
    ctx = ParseContext(key=key, where=f"{where} {kind}", base_value=_base_value(base, key), base=base,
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
    if key not in {f"{c}.position_mm" for c in _CAMERA_SECTIONS}:
        raise _fail(where, f"applies to camera1.position_mm or camera2.position_mm, not {key}")
    allowed = (*_AIM_REQUIRED, *_AIM_OPTIONAL)
    if not isinstance(param, Mapping):
        raise _fail(where, f"expected {{ {' = ..., '.join(allowed)} = ... }}, got {param!r}")
    if unknown := sorted(set(param) - set(allowed)):
        raise _fail(where, f"unknown key {unknown[0]!r}; allowed: {', '.join(allowed)}")
    if missing := [k for k in _AIM_REQUIRED if k not in param]:
        raise _fail(where, f"{missing[0]} is missing")
    out: dict[str, Any] = {k: parse_range(param[k], f"{where} {k}", nonnegative=True) for k in _AIM_REQUIRED}
    out["misalignment_deg"] = (parse_range(param["misalignment_deg"], f"{where} misalignment_deg", nonnegative=True)
                               if "misalignment_deg" in param else None)
    target = param.get("target_mm")
    if target is not None and not (isinstance(target, list) and len(target) == 3 and all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in target)):
        raise _fail(f"{where} target_mm", f"expected [x, y, z] (three finite numbers, mm), got {target!r}")
    out["target_mm"] = None if target is None else tuple(float(v) for v in target)
    return out


def parse_spec(table: Mapping[str, Any], *, spec_dir: Path | None = None, base_table: Mapping[str, Any] | None = None,
               name: str = "sweep") -> SweepSpec:
    """Validate a sweep spec table (parsed TOML); every error is one :class:`ConfigError` line.

    ``base_table`` (the base config as parsed TOML) overrides ``[sweep] base`` (used when a
    sweep directory reloads its stored spec).
    """
    allowed = {"sweep", "fixed", "grid", "random"}
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(f"sweep spec: unknown section [{unknown[0]}]; allowed: {', '.join(sorted(allowed))}")
    if "sweep" not in table or not isinstance(table["sweep"], Mapping):
        raise ConfigError("sweep spec: section [sweep] is missing (base, methods, levels, samples, seed)")
    sw = table["sweep"]
    keys = {"base", "methods", "levels", "samples", "seed", "certificates"}
    if unknown := sorted(set(sw) - keys):
        raise ConfigError(f"[sweep] unknown key {unknown[0]!r}; allowed: {', '.join(sorted(keys))}")
    if missing := sorted(keys - set(sw) - {"levels", "seed", "certificates"}):
        raise ConfigError(f"[sweep] {missing[0]} is missing")
    for key, choices in (("methods", method_names()), ("levels", LEVELS)):
        values = sw.get(key, ["cartesian"])
        if not isinstance(values, list) or not values or len(set(values)) != len(values):
            raise ConfigError(f"[sweep] {key} must be a non-empty list without repeats, got {values!r}")
        for v in values:
            if v not in choices:
                raise ConfigError(f"[sweep] {key}: unknown {key[:-1]} {v!r}; allowed: {', '.join(choices)}")
    for key in ("samples", "seed"):
        v = sw.get(key, 0)
        if isinstance(v, bool) or not isinstance(v, int) or v < (1 if key == "samples" else 0):
            raise ConfigError(f"[sweep] {key} must be an integer >= {1 if key == 'samples' else 0}, got {v!r}")
    if not isinstance(sw.get("certificates", True), bool):
        raise ConfigError(f"[sweep] certificates must be true or false, got {sw['certificates']!r}")
    levels = sw.get("levels", ["cartesian"])
    for level in levels:
        if any(level not in method(m).levels for m in sw["methods"]):
            others = [lv for lv in levels if lv != level] or [lv for lv in LEVELS if lv != level]
            raise ConfigError(f"[sweep] levels: {level!r} is {level_support(level)}; give methods = "
                              f"{list(methods_for_level(level))!r} or levels = {others!r}")
    if base_table is None:
        base_table = _load_base(sw["base"], spec_dir)
    base = parse_config(base_table, source=f"[sweep] base {sw['base']!r}")
    if base.scenario is None:
        raise ConfigError(f"[sweep] base {sw['base']!r} has no [scenario] section")
    fixed = []
    for key, value in _table_of(table, "fixed").items():
        _check_key(key, "[fixed]")
        _validate_value(base_table, key, value, f"[fixed] {key!r}")
        fixed.append((key, value))
    base_fixed = copy.deepcopy(dict(base_table))
    for key, value in fixed:
        _apply(base_fixed, key, value)
    base = parse_config(base_fixed)
    grid, seen = [], {k for k, _ in fixed}
    for key, values in _table_of(table, "grid").items():
        _check_key(key, "[grid]")
        if not isinstance(values, list) or not values:
            raise ConfigError(f"[grid] {key!r}: expected a non-empty list of values, got {values!r}")
        for v in values:
            _validate_value(base_fixed, key, v, f"[grid] {key!r}")
        grid.append((key, tuple(values)))
    random = []
    for key, entry in _table_of(table, "random").items():
        _check_key(key, "[random]")
        random.append((key, _parse_distribution(key, entry, base, base_fixed)))
    for key in [k for k, _ in grid] + [k for k, _ in random]:
        if key in seen:
            raise ConfigError(f"sweep spec: key {key!r} is given twice (in [fixed], [grid] or [random])")
        seen.add(key)
    for key, d in random:
        kind = DISTRIBUTIONS[d.kind]
        for covered in kind.also_sets(key):
            if covered in seen:
                raise ConfigError(f"[random] {key!r} {d.kind}: sets {covered} itself; remove {covered!r} from "
                                  f"[fixed], [grid] and [random]{kind.also_sets_hint}")
    return SweepSpec(name=name, table=copy.deepcopy(dict(table)), base_table=copy.deepcopy(dict(base_table)),
                     methods=tuple(sw["methods"]), levels=tuple(sw.get("levels", ["cartesian"])),
                     samples=sw["samples"], seed=sw.get("seed", 0), fixed=tuple(fixed), grid=tuple(grid),
                     random=tuple(random), certificates=sw.get("certificates", True))


def _table_of(table: Mapping[str, Any], section: str) -> Mapping[str, Any]:
    value = table.get(section, {})
    if not isinstance(value, Mapping):
        raise ConfigError(f"sweep spec: [{section}] must be a table, got {value!r}")
    return value


def _load_base(base: Any, spec_dir: Path | None) -> dict[str, Any]:
    if not isinstance(base, str):
        raise ConfigError(f"[sweep] base must be a file name, got {base!r}")
    for path in ((spec_dir or Path.cwd()) / base, find("config", base)):
        if path is not None and path.is_file():
            try:
                return read_toml(path)
            except ConfigError as exc:
                raise ConfigError(f"[sweep] base {base!r}: {exc}") from None
    raise ConfigError(f"[sweep] base {base!r}: no such file beside the spec nor among the shipped configs "
                      f"({', '.join(names('config'))})")


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep spec file (a shipped sweep's name, ``calibration`` or ``calibration.toml``,
    also works from any directory; an existing path wins)."""
    path = locate("sweep", path)
    return parse_spec(read_toml(path), spec_dir=path.parent, name=path.stem)


def shipped_sweeps() -> dict[str, Path]:
    """Name -> path of every shipped sweep (``experiments/sweeps/*.toml``)."""
    return listing("sweep")


# --- run ids and draws -----------------------------------------------------------------------

def run_key(spec: SweepSpec, run_id: int) -> RunKey:
    """Decompose a run id (see the module docstring for the order)."""
    if not 0 <= run_id < spec.n_runs:
        raise ConfigError(f"run id {run_id} out of range: this sweep has runs 0..{spec.n_runs - 1}")
    rest, level = divmod(run_id, len(spec.levels))
    draw, method = divmod(rest, len(spec.methods))
    cell, sample = divmod(draw, spec.samples)
    return RunKey(run_id, cell, sample, draw, spec.methods[method], spec.levels[level])


def _cell_values(spec: SweepSpec, cell: int) -> list[tuple[str, Any]]:
    values = []
    for key, options in reversed(spec.grid):  # row-major: the last key varies fastest
        cell, i = divmod(cell, len(options))
        values.append((key, options[i]))
    return values[::-1]


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _plain(value: Any) -> Any:
    """NumPy scalars and arrays to Python floats and lists (for TOML and validation)."""
    if isinstance(value, np.ndarray | list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def draw_values(spec: SweepSpec, draw: int) -> tuple[dict[str, Any], dict[str, float]]:
    """The values of draw ``draw``: ``(key -> config value, row column -> drawn number)``.

    The row columns are one per scalar (``section.key``), one per vector component
    (``section.key[i]``) and the driving scalar of each distribution (e.g.
    ``camera1.misalignment_deg.angle_deg``, ``scenario.initial_pose.distance_mm``).
    """
    cell, sample = divmod(draw, spec.samples)
    base = _base_config(spec)
    values: dict[str, Any] = dict(_cell_values(spec, cell))
    drivers: dict[str, float] = {}
    rng = np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=(sample,)))
    # spec order, those drawn after the others last (aim: the goal it aims at may be drawn)
    order = sorted(spec.random, key=lambda entry: DISTRIBUTIONS[entry[1].kind].after_others)
    for key, d in order:
        # one child stream per key: adding a key to a spec leaves the other keys' draws unchanged
        sub = np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=(sample, _key_id(key))))
        ctx = DrawContext(key=key, base_value=_base_value(base, key), base=base, drawn=values)
        drawn, driver = DISTRIBUTIONS[d.kind].draw(sub, d.param, ctx)
        values.update(drawn)
        drivers.update(driver)
    if "sensing.seed" not in values and "sensing.seed" not in dict(spec.fixed):
        values["sensing.seed"] = int(rng.integers(0, 2**31 - 1))
    columns: dict[str, float] = {}
    for key, value in values.items():
        if isinstance(value, list | tuple):
            columns.update({f"{key}[{i}]": v for i, v in enumerate(value)})
        else:
            columns[key] = value
    columns.update(drivers)
    return values, columns


def _key_id(key: str) -> int:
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
                     "by aim (THEORY §3, see **Aim**); sets position_mm, psi_deg and misalignment_deg",
                     _parse_aim_entry, _draw_aim_entry, _aim_columns, after_others=True, also_sets=_aim_also_sets,
                     also_sets_hint=" (give the misalignment as the aim's misalignment_deg)"),
):
    register_distribution(_entry)
del _entry


def _distribution_table() -> str:
    """The module docstring's table of :data:`DISTRIBUTIONS` (reStructuredText)."""
    rows = [(f"``{d.name}``", d.applies_to, d.doc) for d in DISTRIBUTIONS.values()]
    widths = [max(len(r[i]) for r in rows) for i in range(2)]
    rule = f"{'=' * widths[0]}  {'=' * widths[1]}  {'=' * 40}"
    return "\n".join([rule, *(f"{a:<{widths[0]}}  {b:<{widths[1]}}  {c}" for a, b, c in rows), rule])


if __doc__:
    __doc__ = __doc__.replace(".. distributions-table", _distribution_table())


def _base_config(spec: SweepSpec) -> Config:
    """The base config with ``[fixed]`` applied, parsed once per spec object (every draw reads it)."""
    cached = spec.__dict__.get("_base_config")
    if cached is None:
        cached = parse_config(_fixed_table(spec))
        object.__setattr__(spec, "_base_config", cached)  # a cache on a frozen record: not a field
    return cached


def _fixed_table(spec: SweepSpec) -> dict[str, Any]:
    table = copy.deepcopy(dict(spec.base_table))
    for key, value in spec.fixed:
        _apply(table, key, value)
    return table


def run_table(spec: SweepSpec, run_id: int, values: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The complete config table of run ``run_id`` (method and level in ``[controller]``); ``values``: its draw's
    :func:`draw_values` (first item) if the caller has them (the runs of a draw share them)."""
    key = run_key(spec, run_id)
    table = _fixed_table(spec)
    if "calibration" not in table:  # a calibrated law believes the base cameras (THEORY §10)
        defaults = table.get("camera", {})
        table["calibration"] = {c: {**defaults, **copy.deepcopy(table[c])} for c in _CAMERA_SECTIONS}
    if values is None:
        values = draw_values(spec, key.draw)[0]
    for name, value in values.items():
        _apply(table, name, _plain(value))
    _apply(table, "controller.method", key.method)
    _apply(table, "controller.level", key.level)
    return table


def run_config(spec: SweepSpec, run_id: int, values: Mapping[str, Any] | None = None) -> Config:
    """The validated :class:`~bvs_theory.config.Config` of run ``run_id`` (``values``: as :func:`run_table`)."""
    return parse_config(run_table(spec, run_id, values), source=f"{spec.name} run {run_id}")


# --- TOML out --------------------------------------------------------------------------------

def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"cannot write {value!r} to TOML")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def _toml_key(key: str) -> str:
    return key if key.replace("_", "").replace("-", "").isalnum() else json.dumps(key)


def to_toml(table: Mapping[str, Any], header: Sequence[str] = ()) -> str:
    """A table of sections (scalars, lists, sub-tables, inline tables) as TOML text.

    ``tomllib.loads(to_toml(t)) == t`` for config and spec tables (floats written with ``repr``,
    exact; dotted keys quoted).
    """
    lines = [f"# {h}" for h in header]
    for section, body in table.items():
        scalars = {k: v for k, v in body.items() if not isinstance(v, Mapping)}
        lines += ["", f"[{section}]", *(f"{_toml_key(k)} = {_toml_value(_plain(v))}" for k, v in scalars.items())]
        for sub, sub_body in body.items():
            if isinstance(sub_body, Mapping):
                lines += ["", f"[{section}.{_toml_key(sub)}]",
                          *(f"{_toml_key(k)} = {_toml_value(_plain(v))}" for k, v in sub_body.items())]
    return "\n".join(lines).lstrip("\n") + "\n"


"""Sweep specifications: a TOML file -> validated :class:`SweepSpec` -> one config per run id.

A spec names a base configuration and what to vary (THEORY §10)::

    [sweep]
    base = "paper_exp.toml"        # a shipped config name, or a path relative to the spec
    methods = ["dp", "kp-kalman"]  # any of bvs_theory.config.METHODS
    levels = ["cartesian"]         # cartesian | torque
    samples = 10                   # random draws per grid cell
    seed = 0
    [fixed]                        # optional: set for every run ("section.key" = value)
    "scenario.duration_s" = 8.0
    [grid]                         # full factorial, in the order written
    "sensing.latency_frames" = [0, 2]
    [random]                       # one value per draw
    "sensing.pixel_noise_px" = { uniform = [0.0, 1.0] }

Distributions (``lo, hi`` inclusive; angles in deg, lengths in mm):

==================  =================  ======================================================
``uniform``         float scalar       uniform in [lo, hi]
``choice``          any key            one of the listed values, equally likely
``scale``           float (vector)     base value times ``exp(U(log lo, log hi))`` (log-uniform)
``offset_mm``       3-vector (mm)      base value + uniform random direction x U(lo, hi)
``direction``       3-vector (mm)      uniform on the sphere of that radius
``misalignment``    misalignment_deg   rotation exp(a [n]x), n uniform on the sphere, a ~ U(lo, hi),
                                       written as its xyz angles (Rx Ry Rz = exp(a [n]x))
``around_desired``  initial_pose       start = desired pose moved by d ~ U(distance_mm) along a
                                       random direction and rotated by r ~ U(rotation_deg) about
                                       a random axis (world frame)
``aim``             cameraN.           camera placement by aim (THEORY §3): the centre's two
                    position_mm        coordinates off the aim plane = base + a random direction
                                       in that plane x U(offset_mm); the in-plane coordinate and
                                       the tilt aim the optical axis at the target; then an aim
                                       error (angle ~ U(error_deg) about a random axis) and the
                                       misalignment (~ U(misalignment_deg), optional), both in
                                       the camera's own frame after the tilt; sets
                                       position_mm, psi_deg and misalignment_deg
==================  =================  ======================================================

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
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .config import (
    LEVELS,
    METHODS,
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
from .geometry import matrix_to_euler_xyz, pose_mm_deg_to_position_rotation, rotation_from_vector
from .shipped import directory, find, listing, locate, names

__all__ = ["DISTRIBUTIONS", "SHIPPED_CONFIGS", "SHIPPED_SWEEPS", "Distribution", "RunKey", "SweepSpec",
           "load_spec", "parse_spec", "run_key", "draw_values", "run_table", "run_config", "shipped_sweeps",
           "to_toml", "aim_camera", "parse_range"]

#: Where the shipped configurations and sweeps live (package data, :mod:`bvs_theory.shipped`).
SHIPPED_CONFIGS, SHIPPED_SWEEPS = directory("config"), directory("sweep")

#: Distribution name -> (what it applies to, description of its parameter).
DISTRIBUTIONS: dict[str, str] = {
    "uniform": "[lo, hi] for a float scalar",
    "choice": "[value, ...] for any key",
    "scale": "[lo, hi] > 0: base value times a log-uniform factor",
    "offset_mm": "[lo, hi] >= 0: base 3-vector plus a random direction of uniform length (mm)",
    "direction": "radius > 0: uniform on the sphere (mm)",
    "misalignment": "[lo, hi] >= 0 deg: random-axis rotation, for camera1/2.misalignment_deg",
    "around_desired": "{ distance_mm = [lo, hi], rotation_deg = [lo, hi] }, for scenario.initial_pose",
    "aim": "{ offset_mm = [lo, hi], error_deg = [lo, hi], misalignment_deg = [lo, hi] (optional), "
           "target_mm = [x, y, z] (optional, default p1 at the goal) }, for camera1/2.position_mm",
}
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
        scalar_random = [column for key, d in self.random
                         if not (d.kind == "choice" and isinstance(d.param[0], list | tuple))
                         for column in (_driver(key, d), *_extra_columns(key, d))]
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


def _driver(key: str, d: Distribution) -> str:
    """Row column of the (first) scalar that drives distribution ``d`` of ``key``.

    ``around_desired`` also records ``KEY.rotation_deg``; ``direction`` records the polar angle
    of the vector from the z axis of its frame (the tool's, for markers.p2_offset_mm).
    """
    return {"misalignment": f"{key}.angle_deg", "around_desired": f"{key}.distance_mm",
            "scale": f"{key}.scale", "offset_mm": f"{key}.offset_mm", "direction": f"{key}.polar_deg",
            "aim": f"{key}.offset_mm"}.get(d.kind, key)


def _extra_columns(key: str, d: Distribution) -> list[str]:
    """Row columns of the further scalars a distribution records (after :func:`_driver`'s)."""
    if d.kind == "around_desired":
        return [f"{key}.rotation_deg"]
    if d.kind == "aim":
        camera = key.split(".")[0]
        return [f"{camera}.psi_deg", f"{camera}.aim_error_deg",
                *([f"{camera}.misalignment_deg.angle_deg"] * (d.param["misalignment_deg"] is not None))]
    return []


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
    where = f"{where} {kind}"
    value = _base_value(base, key)
    is_vector = isinstance(value, tuple)
    name = key.split(".")[1]
    if kind == "choice":
        if not isinstance(param, list) or not param:
            raise _fail(where, f"expected a non-empty list of values, got {param!r}")
        for v in param:
            _validate_value(base_table, key, v, where)
        return Distribution(kind, tuple(param))
    if kind == "around_desired":
        if key != "scenario.initial_pose":
            raise _fail(where, "applies to scenario.initial_pose only")
        if not isinstance(param, Mapping) or set(param) != {"distance_mm", "rotation_deg"}:
            raise _fail(where, f"expected {{ distance_mm = [lo, hi], rotation_deg = [lo, hi] }}, got {param!r}")
        return Distribution(kind, {k: parse_range(param[k], f"{where} {k}", nonnegative=True) for k in sorted(param)})
    if kind == "aim":
        return Distribution(kind, _parse_aim(key, param, where))
    if kind == "direction":
        if not (isinstance(param, int | float) and not isinstance(param, bool) and math.isfinite(param)
                and param > 0):
            raise _fail(where, f"expected a radius > 0 (mm), got {param!r}")
        if not (is_vector and len(value) == 3 and name.endswith("_mm")):
            raise _fail(where, f"applies to 3-vectors in mm (e.g. markers.p2_offset_mm), not {key}")
        return Distribution(kind, float(param))
    if kind == "misalignment":
        if name != "misalignment_deg":
            raise _fail(where, f"applies to camera1/camera2.misalignment_deg, not {key}")
        return Distribution(kind, parse_range(param, where, nonnegative=True))
    if kind == "offset_mm":
        if not (is_vector and len(value) == 3 and name.endswith("_mm")):
            raise _fail(where, f"applies to 3-vectors in mm (e.g. camera1.position_mm), not {key}")
        return Distribution(kind, parse_range(param, where, nonnegative=True))
    lo, hi = parse_range(param, where, positive=kind == "scale")
    if value is None or isinstance(value, bool | str) or (is_vector and not all(isinstance(v, float) for v in value)):
        raise _fail(where, f"applies to float keys; {key} is {value!r} in the base config")
    if kind == "uniform" and (is_vector or not isinstance(value, float)):
        raise _fail(where, f"applies to float scalars; {key} is {value!r} (use choice for others)")
    if kind == "scale":
        ends = [[x * f for x in value] if is_vector else value * f for f in (lo, hi)]
    else:
        ends = [lo, hi]
    for end in ends:  # both ends must make a valid config
        _validate_value(base_table, key, end, where)
    return Distribution(kind, (lo, hi))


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
    keys = {"base", "methods", "levels", "samples", "seed"}
    if unknown := sorted(set(sw) - keys):
        raise ConfigError(f"[sweep] unknown key {unknown[0]!r}; allowed: {', '.join(sorted(keys))}")
    if missing := sorted(keys - set(sw) - {"levels", "seed"}):
        raise ConfigError(f"[sweep] {missing[0]} is missing")
    for key, choices in (("methods", METHODS), ("levels", LEVELS)):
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
    if "torque" in sw.get("levels", []) and set(sw["methods"]) != {"dp"}:
        raise ConfigError("[sweep] levels: 'torque' is implemented for method 'dp' only; give methods = ['dp'] "
                          "or levels = ['cartesian']")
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
        if d.kind == "aim":
            camera = key.split(".")[0]
            for covered in ("psi_deg", "misalignment_deg"):
                if f"{camera}.{covered}" in seen:
                    raise ConfigError(f"[random] {key!r} aim: sets {camera}.{covered} itself; remove "
                                      f"'{camera}.{covered}' from [fixed], [grid] and [random] (give the misalignment "
                                      f"as the aim's misalignment_deg)")
    return SweepSpec(name=name, table=copy.deepcopy(dict(table)), base_table=copy.deepcopy(dict(base_table)),
                     methods=tuple(sw["methods"]), levels=tuple(sw.get("levels", ["cartesian"])),
                     samples=sw["samples"], seed=sw.get("seed", 0), fixed=tuple(fixed), grid=tuple(grid),
                     random=tuple(random))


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
    base = parse_config(_fixed_table(spec))
    values: dict[str, Any] = dict(_cell_values(spec, cell))
    drivers: dict[str, float] = {}
    rng = np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=(sample,)))
    aims = []
    for key, d in spec.random:
        if d.kind == "aim":  # after the others: the goal it aims at may be drawn
            aims.append((key, d))
            continue
        # one child stream per key: adding a key to a spec leaves the other keys' draws unchanged
        sub = np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=(sample, _key_id(key))))
        values[key], driver = _draw(sub, d, _base_value(base, key), base)
        if driver is not None:
            drivers[_driver(key, d)] = driver[0]
            if d.kind == "around_desired":
                drivers[f"{key}.rotation_deg"] = driver[1]
    for key, d in aims:
        sub = np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=(sample, _key_id(key))))
        goal = values.get("scenario.desired_pose", base.scenario.desired_pose)
        placed, driver = _draw_aim(sub, key, d.param, _base_value(base, key), goal)
        values.update(placed)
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


def _draw(rng: np.random.Generator, d: Distribution, base_value: Any,
          base: Config) -> tuple[Any, tuple[float, ...] | None]:
    """One value of distribution ``d`` and its driving scalars (None if the value is one)."""
    if d.kind == "choice":
        return d.param[int(rng.integers(len(d.param)))], None
    if d.kind == "uniform":
        return float(rng.uniform(*d.param)), None
    if d.kind == "scale":
        factor = float(np.exp(rng.uniform(np.log(d.param[0]), np.log(d.param[1]))))
        value = [v * factor for v in base_value] if isinstance(base_value, tuple) else base_value * factor
        return value, (factor,)
    if d.kind == "offset_mm":
        length = float(rng.uniform(*d.param))
        return (np.asarray(base_value) + length * _unit(rng)).tolist(), (length,)
    if d.kind == "direction":
        v = d.param * _unit(rng)
        return v.tolist(), (float(np.degrees(np.arccos(np.clip(v[2] / d.param, -1.0, 1.0)))),)
    if d.kind == "misalignment":
        angle = float(rng.uniform(*d.param))
        R = rotation_from_vector(np.radians(angle) * _unit(rng))
        return np.degrees(matrix_to_euler_xyz(R)).tolist(), (angle,)
    assert d.kind == "around_desired"
    distance = float(rng.uniform(*d.param["distance_mm"]))
    rotation = float(rng.uniform(*d.param["rotation_deg"]))
    p, R = pose_mm_deg_to_position_rotation(base.scenario.desired_pose)
    p_start = p * 1e3 + distance * _unit(rng)
    R_start = rotation_from_vector(np.radians(rotation) * _unit(rng)) @ R
    return [*p_start.tolist(), *np.degrees(matrix_to_euler_xyz(R_start)).tolist()], (distance, rotation)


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


def _fixed_table(spec: SweepSpec) -> dict[str, Any]:
    table = copy.deepcopy(dict(spec.base_table))
    for key, value in spec.fixed:
        _apply(table, key, value)
    return table


def run_table(spec: SweepSpec, run_id: int) -> dict[str, Any]:
    """The complete config table of run ``run_id`` (method and level in ``[controller]``)."""
    key = run_key(spec, run_id)
    table = _fixed_table(spec)
    if "calibration" not in table:  # a calibrated law believes the base cameras (THEORY §10)
        defaults = table.get("camera", {})
        table["calibration"] = {c: {**defaults, **copy.deepcopy(table[c])} for c in _CAMERA_SECTIONS}
    values, _ = draw_values(spec, key.draw)
    for name, value in values.items():
        _apply(table, name, _plain(value))
    _apply(table, "controller.method", key.method)
    _apply(table, "controller.level", key.level)
    return table


def run_config(spec: SweepSpec, run_id: int) -> Config:
    """The validated :class:`~bvs_theory.config.Config` of run ``run_id``."""
    return parse_config(run_table(spec, run_id), source=f"{spec.name} run {run_id}")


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


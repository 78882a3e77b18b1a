"""Design specifications: a TOML file -> validated :class:`DesignSpec` -> candidate configs.

A design spec says which rig to start from, which task it must serve and what may change.
Every key, with its unit::

    [design]
    base = "paper_sim.toml"      # a shipped config name, or a path relative to the spec
    seed = 0                     # seeds the starts, the optimiser, the certificates, [robust]
    budget = 2000                # objective evaluations (popsize x parameters per generation)
    popsize = 10                 # optional: differential evolution's population per parameter
    certificate_samples = 64     # optional: rays of each candidate's sampled certificate

    [task]                       # the starts the rig must serve (sweep distributions)
    starts = 64                  # sampled starts the objective counts
    validate_starts = 200        # optional (default: starts): draws of the validation sweeps;
                                 # the first `starts` are the objective's, the rest held out
    initial_pose = { around_desired = { distance_mm = [0.0, 150.0], rotation_deg = [0.0, 30.0] } }
                                 # or { choice = [[X, Y, Z, psi, theta, phi], ...] } (mm, deg)

    [vary.camera1]               # and [vary.camera2]; every key optional (absent: the base's value)
    position_mm = [[x_lo, x_hi], [y_lo, y_hi], [z_lo, z_hi]]   # optical centre, a box in W, mm
    psi_from_aim_deg = [-3.0, 3.0]  # tilt relative to the one aiming the axis at p1 at the goal, deg
    # psi_deg = [-40.0, 0.0]        # or: the tilt itself, deg (not both)
    focal_mm = [8.0, 16.0]       # focal length, mm (needs sensor_mm + focal_mm in the base)

    [vary.markers]               # p2 in the tool frame: length and direction (polar from tool z)
    p2_length_mm = [60.0, 120.0]
    p2_polar_deg = [0.0, 90.0]
    p2_azimuth_deg = [-180.0, 180.0]

    [vary.controller]
    gain_per_s = [[0.5, 2.0], [0.5, 2.0], [0.5, 2.0], [1.0, 40.0], [1.0, 10.0]]  # DP gains K

    [constraints]                # all optional
    margin_px = 5.0              # goal and starts visible in both cameras with this margin, px
    visible_share = 1.0          # least share of the starts visible (1: every start), in [0, 1]
    min_distance_mm = 500.0      # each optical centre at least this far from p1 at the goal, mm
    resolution_mm_per_px = 1.0   # at the goal, the largest of 1/|du1/dX|, 1/|du2/dY|, 1/|dv1/dZ|

    [robust]                     # optional: the objective is the worst over misaligned rigs
    misalignment_deg = 2.0       # largest misalignment angle (random axis, per camera), deg
    samples = 4                  # misaligned rigs (seeded, the same for every candidate)

The bi-axial parallel configuration is kept by construction: only the centres, the tilts psi1,
psi2 (camera 1 about world x, camera 2 about world y), the focal lengths, p2 and the gains
change; camera 1's x axis stays world x and camera 2's world -y (docs/theory/cameras.md). A range with
``lo == hi`` fixes that value. Validation happens before any work, each error one
:class:`~bvs_theory.config.ConfigError` line naming ``[section] key``.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bvs_theory.certificates.contraction import MARGIN_PX
from bvs_theory.config import ConfigError, parse_config, read_toml
from bvs_theory.core.geometry import matrix_to_euler_xyz, rotation_from_vector
from bvs_theory.shipped import directory, find, listing, load_named, names
from bvs_theory.sweep.aiming import aim_camera
from bvs_theory.sweep.distributions import parse_range
from bvs_theory.sweep.spec import SweepSpec, draw_values, parse_spec

__all__ = ["SHIPPED_DESIGNS", "KEYS", "Parameter", "Constraints", "Robust", "DesignSpec", "parse_design",
           "load_design", "shipped_designs", "candidate_table", "base_parameters", "task_sweep"]

#: Where the shipped design specs live (package data, :mod:`bvs_theory.shipped`).
SHIPPED_DESIGNS = directory("design")
_CAMERAS = ("camera1", "camera2")
#: Every key of a design spec: section -> key -> what it is (the module docstring says more).
KEYS: dict[str, dict[str, str]] = {
    "design": {"base": "base config: a shipped config name or a path relative to the spec",
               "seed": "integer >= 0: seeds starts, optimiser, certificates and [robust]",
               "budget": "integer >= 1: objective evaluations",
               "popsize": "integer >= 2 (default 10): population per parameter",
               "certificate_samples": "integer >= 1 (default 64): rays of each certificate"},
    "task": {"starts": "integer >= 1: sampled starts the objective counts",
             "validate_starts": "integer >= starts (default starts): draws of the validation sweeps",
             "initial_pose": "{ around_desired = {...} } or { choice = [pose, ...] } (mm, deg)"},
    "vary.cameraN": {"position_mm": "[[lo, hi] x 3] mm: box of the optical centre",
                     "psi_from_aim_deg": "[lo, hi] deg: tilt minus the tilt aiming at p1 at the goal",
                     "psi_deg": "[lo, hi] deg: the tilt (instead of psi_from_aim_deg)",
                     "focal_mm": "[lo, hi] mm > 0: focal length"},
    "vary.markers": {"p2_length_mm": "[lo, hi] mm > 0", "p2_polar_deg": "[lo, hi] in [0, 180] deg from tool z",
                     "p2_azimuth_deg": "[lo, hi] deg about tool z from tool x"},
    "vary.controller": {"gain_per_s": "[[lo, hi] x 5] > 0: DP gains (mm/px/s x 3, deg/deg/s x 2)"},
    "constraints": {"margin_px": f"px >= 0 (default {MARGIN_PX:g})", "visible_share": "[0, 1] (default 1)",
                    "min_distance_mm": "mm >= 0 (default 0)", "resolution_mm_per_px": "mm/px > 0 (default 1)"},
    "robust": {"misalignment_deg": "deg > 0", "samples": "integer >= 1"},
}


@dataclass(frozen=True)
class Parameter:
    """One varied number: ``name`` (e.g. ``camera1.position_mm[2]``), bounds and its base value."""

    name: str
    lo: float
    hi: float
    base: float

    @property
    def free(self) -> bool:
        """Whether the optimiser moves it (``lo < hi``)."""
        return self.hi > self.lo


@dataclass(frozen=True)
class Constraints:
    """``[constraints]`` (see the module docstring; px, share, mm, mm/px)."""

    margin_px: float = MARGIN_PX
    visible_share: float = 1.0
    min_distance_mm: float = 0.0
    resolution_mm_per_px: float = 1.0


@dataclass(frozen=True)
class Robust:
    """``[robust]``: the worst over ``samples`` rigs misaligned by up to ``misalignment_deg`` (deg)."""

    misalignment_deg: float
    samples: int
    #: (samples, 2 cameras, 3) misalignments as xyz angles, deg (drawn once from the seed).
    angles_deg: tuple[tuple[tuple[float, float, float], ...], ...]


@dataclass(frozen=True, eq=False)
class DesignSpec:
    """A validated design spec (see the module docstring).

    Attributes
    ----------
    name : str
        The spec file's stem.
    table, base_table : dict
        The spec and the base config as parsed TOML (what :attr:`spec_hash` is computed from).
    base : str
        ``[design] base`` as written (a shipped name or a path).
    base_path : str
        Where the base config was read (for the validation sweeps).
    seed, budget, popsize, certificate_samples : int
    starts, validate_starts : int
    initial_pose : dict
        The ``[task] initial_pose`` distribution table.
    parameters : tuple of Parameter
        Every varied number, in a fixed order (cameras, markers, gains).
    tilt_mode : dict
        Camera -> ``"aim"`` (``psi_from_aim_deg``), ``"psi"`` (``psi_deg``) or ``"base"``.
    constraints : Constraints
    robust : Robust or None
    starts_mm_deg : ndarray (starts, 6)
        The objective's starts (mm, deg): the first draws of :func:`task_sweep`.
    """

    name: str
    table: Mapping[str, Any]
    base_table: Mapping[str, Any]
    base: str
    base_path: str
    seed: int
    budget: int
    popsize: int
    certificate_samples: int
    starts: int
    validate_starts: int
    initial_pose: Mapping[str, Any]
    parameters: tuple[Parameter, ...]
    tilt_mode: Mapping[str, str]
    constraints: Constraints
    robust: Robust | None
    starts_mm_deg: NDArray[np.float64]

    @property
    def free(self) -> tuple[Parameter, ...]:
        """The parameters the optimiser moves."""
        return tuple(p for p in self.parameters if p.free)

    @property
    def spec_hash(self) -> str:
        """SHA-256 of the spec and base tables (canonical JSON)."""
        text = json.dumps({"spec": self.table, "base": self.base_table}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()


def _fail(where: str, message: str) -> ConfigError:
    return ConfigError(f"{where}: {message}")


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _ranges(value: Any, n: int, where: str, *, positive: bool = False) -> list[tuple[float, float]]:
    if not (isinstance(value, list) and len(value) == n):
        raise _fail(where, f"expected {n} ranges [[lo, hi], ...], got {value!r}")
    return [parse_range(v, f"{where}[{i}]", positive=positive) for i, v in enumerate(value)]


def _integer(table: Mapping[str, Any], key: str, section: str, least: int, default: int | None = None) -> int:
    if key not in table:
        if default is None:
            raise ConfigError(f"[{section}] {key} is missing ({KEYS[section][key]})")
        return default
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, int) or v < least:
        raise ConfigError(f"[{section}] {key} must be an integer >= {least}, got {v!r}")
    return v


def _section(table: Mapping[str, Any], name: str, keys: Mapping[str, str], required: bool = False,
             prefix: str = "") -> Mapping[str, Any]:
    if name not in table:
        if required:
            raise ConfigError(f"design spec: section [{name}] is missing ({', '.join(keys)})")
        return {}
    body = table[name]
    if not isinstance(body, Mapping):
        raise ConfigError(f"design spec: [{prefix}{name}] must be a table, got {body!r}")
    if unknown := sorted(set(body) - set(keys)):
        raise ConfigError(f"[{prefix}{name}] unknown key {unknown[0]!r}; allowed: {', '.join(keys)}")
    return body


def _load_base(base: Any, spec_dir: Path | None) -> tuple[dict[str, Any], str]:
    if not isinstance(base, str):
        raise ConfigError(f"[design] base must be a file name, got {base!r}")
    for path in ((spec_dir or Path.cwd()) / base, find("config", base)):
        if path is not None and path.is_file():
            try:
                return read_toml(path), str(path.resolve())
            except ConfigError as exc:
                raise ConfigError(f"[design] base {base!r}: {exc}") from None
    raise ConfigError(f"[design] base {base!r}: no such file beside the spec nor among the shipped configs "
                      f"({', '.join(names('config'))})")


def task_sweep(spec: DesignSpec, base: str | None = None, samples: int | None = None) -> SweepSpec:
    """The sweep whose draws are the task's starts: DP, Cartesian level, ``[task] initial_pose``.

    Parameters
    ----------
    spec : DesignSpec
    base : str, optional
        The sweep's ``base`` (default: the design's base config, by its path).
    samples : int, optional
        Draws (default ``validate_starts``). Draw ``j`` is the same start whatever the base
        and the number of draws (one seeded stream per draw): the validation sweeps of the base
        and the designed rig see the objective's starts first.
    """
    return parse_spec(_task_table(spec.seed, spec.initial_pose, base or spec.base_path,
                                  samples or spec.validate_starts),
                      base_table=spec.base_table if base is None else None, name=f"{spec.name}-task",
                      spec_dir=Path(spec.base_path).parent)


def _task_table(seed: int, initial_pose: Mapping[str, Any], base: str, samples: int) -> dict[str, Any]:
    return {"sweep": {"base": base, "methods": ["dp"], "levels": ["cartesian"], "samples": samples, "seed": seed},
            "random": {"scenario.initial_pose": copy.deepcopy(dict(initial_pose))}}


def _camera_parameters(name: str, body: Mapping[str, Any], base: Any, goal_mm: NDArray) -> tuple[list[Parameter], str]:
    where = f"[vary.{name}]"
    if unknown := sorted(set(body) - set(KEYS["vary.cameraN"])):
        raise ConfigError(f"{where} unknown key {unknown[0]!r}; allowed: {', '.join(KEYS['vary.cameraN'])}")
    cam = getattr(base, name)
    out = []
    box = _ranges(body["position_mm"], 3, f"{where} position_mm") if "position_mm" in body else None
    for i in range(3):
        lo, hi = box[i] if box else (cam.position_mm[i],) * 2
        out.append(Parameter(f"{name}.position_mm[{i}]", lo, hi, cam.position_mm[i]))
    if "psi_deg" in body and "psi_from_aim_deg" in body:
        raise ConfigError(f"{where} give psi_deg or psi_from_aim_deg, not both")
    if "psi_from_aim_deg" in body:
        lo, hi = parse_range(body["psi_from_aim_deg"], f"{where} psi_from_aim_deg", within=(-90.0, 90.0))
        aim = aim_camera(name, goal_mm, cam.position_mm)[1]
        out.append(Parameter(f"{name}.psi_from_aim_deg", lo, hi, _wrap(cam.psi_deg - aim)))
        mode = "aim"
    else:
        lo, hi = parse_range(body["psi_deg"], f"{where} psi_deg") if "psi_deg" in body else (cam.psi_deg,) * 2
        out.append(Parameter(f"{name}.psi_deg", lo, hi, cam.psi_deg))
        mode = "psi" if "psi_deg" in body else "base"
    if "focal_mm" in body:
        if cam.focal_mm is None:
            raise ConfigError(f"{where} focal_mm: the base camera gives intrinsics_px, not sensor_mm + focal_mm")
        lo, hi = parse_range(body["focal_mm"], f"{where} focal_mm", positive=True)
        out.append(Parameter(f"{name}.focal_mm", lo, hi, cam.focal_mm))
    return out, mode


def _wrap(angle_deg: float) -> float:
    return (angle_deg + 180.0) % 360.0 - 180.0


def _marker_parameters(body: Mapping[str, Any], base: Any) -> list[Parameter]:
    off = np.asarray(base.markers.p2_offset_mm, float)
    length = float(np.linalg.norm(off))
    values = {"p2_length_mm": length, "p2_polar_deg": math.degrees(math.acos(np.clip(off[2] / length, -1.0, 1.0))),
              "p2_azimuth_deg": math.degrees(math.atan2(off[1], off[0]))}
    if not body:
        return []
    limits = {"p2_length_mm": None, "p2_polar_deg": (0.0, 180.0), "p2_azimuth_deg": (-360.0, 360.0)}
    out = []
    for key, value in values.items():
        lo, hi = (parse_range(body[key], f"[vary.markers] {key}", positive=key == "p2_length_mm", within=limits[key])
                  if key in body else (value, value))
        out.append(Parameter(f"markers.{key}", lo, hi, value))
    return out


def parse_design(table: Mapping[str, Any], *, spec_dir: Path | None = None, name: str = "design") -> DesignSpec:
    """Validate a design spec table (parsed TOML); every error is one :class:`ConfigError` line."""
    allowed = {"design", "task", "vary", "constraints", "robust"}
    if unknown := sorted(set(table) - allowed):
        raise ConfigError(f"design spec: unknown section [{unknown[0]}]; allowed: {', '.join(sorted(allowed))}")
    d = _section(table, "design", KEYS["design"], required=True)
    if "base" not in d:
        raise ConfigError(f"[design] base is missing ({KEYS['design']['base']})")
    base_table, base_path = _load_base(d["base"], spec_dir)
    base = parse_config(base_table, source=f"[design] base {d['base']!r}")
    if base.scenario is None:
        raise ConfigError(f"[design] base {d['base']!r} has no [scenario] section (the goal)")
    seed, budget = _integer(d, "seed", "design", 0, 0), _integer(d, "budget", "design", 1)
    popsize, cert_samples = _integer(d, "popsize", "design", 2, 10), _integer(d, "certificate_samples", "design", 1, 64)
    t = _section(table, "task", KEYS["task"], required=True)
    starts = _integer(t, "starts", "task", 1)
    validate_starts = _integer(t, "validate_starts", "task", starts, starts)
    if "initial_pose" not in t:
        raise ConfigError(f"[task] initial_pose is missing ({KEYS['task']['initial_pose']})")
    pose = t["initial_pose"]
    if not (isinstance(pose, Mapping) and len(pose) == 1 and next(iter(pose)) in ("around_desired", "choice")):
        raise ConfigError(f"[task] initial_pose: expected {{ around_desired = {{...}} }} or {{ choice = [...] }}, "
                          f"got {pose!r}")
    try:
        sweep = parse_spec(_task_table(seed, pose, base_path, validate_starts), base_table=base_table)
    except ConfigError as exc:
        raise ConfigError(f"[task] initial_pose: {exc}") from None
    starts_mm_deg = np.array([draw_values(sweep, j)[0]["scenario.initial_pose"] for j in range(starts)], float)
    vary = table.get("vary", {})
    if not isinstance(vary, Mapping):
        raise ConfigError(f"design spec: [vary] must be a table, got {vary!r}")
    if unknown := sorted(set(vary) - {*_CAMERAS, "markers", "controller"}):
        raise ConfigError(f"[vary] unknown section [vary.{unknown[0]}]; allowed: camera1, camera2, markers, "
                          "controller")
    goal_mm = np.asarray(base.scenario.desired_pose[:3], float)
    parameters: list[Parameter] = []
    tilt_mode = {}
    for cam in _CAMERAS:
        body = _section(vary, cam, KEYS["vary.cameraN"], prefix="vary.")
        found, tilt_mode[cam] = _camera_parameters(cam, body, base, goal_mm)
        parameters += found
    parameters += _marker_parameters(_section(vary, "markers", KEYS["vary.markers"], prefix="vary."), base)
    g = _section(vary, "controller", KEYS["vary.controller"], prefix="vary.")
    if "gain_per_s" in g:
        for i, (lo, hi) in enumerate(_ranges(g["gain_per_s"], 5, "[vary.controller] gain_per_s", positive=True)):
            parameters.append(Parameter(f"controller.gain_per_s[{i}]", lo, hi, base.controller.gain_per_s[i]))
    if not any(p.free for p in parameters):
        raise ConfigError("[vary] nothing varies: give at least one range with lo < hi")
    c = _section(table, "constraints", KEYS["constraints"])
    values = {}
    for key, check in (("margin_px", lambda v: v >= 0), ("visible_share", lambda v: 0 <= v <= 1),
                       ("min_distance_mm", lambda v: v >= 0), ("resolution_mm_per_px", lambda v: v > 0)):
        if key in c:
            if not (_number(c[key]) and check(c[key])):
                raise ConfigError(f"[constraints] {key} must be {KEYS['constraints'][key]}, got {c[key]!r}")
            values[key] = float(c[key])
    r = _section(table, "robust", KEYS["robust"])
    robust = None
    if r:
        if not (_number(r.get("misalignment_deg")) and r["misalignment_deg"] > 0):
            raise ConfigError(f"[robust] misalignment_deg must be a number > 0 (deg), got "
                              f"{r.get('misalignment_deg')!r}")
        n = _integer(r, "samples", "robust", 1)
        robust = Robust(float(r["misalignment_deg"]), n, _misalignments(seed, float(r["misalignment_deg"]), n))
    free = sum(p.free for p in parameters)
    if budget < popsize * free:
        raise ConfigError(f"[design] budget = {budget} is less than one generation: popsize ({popsize}) x free "
                          f"parameters ({free}) = {popsize * free}")
    return DesignSpec(name=name, table=copy.deepcopy(dict(table)), base_table=base_table, base=d["base"],
                      base_path=base_path, seed=seed, budget=budget, popsize=popsize, certificate_samples=cert_samples,
                      starts=starts, validate_starts=validate_starts, initial_pose=copy.deepcopy(dict(pose)),
                      parameters=tuple(parameters), tilt_mode=tilt_mode, constraints=Constraints(**values),
                      robust=robust, starts_mm_deg=starts_mm_deg)


def _misalignments(seed: int, largest_deg: float, n: int) -> tuple[tuple[tuple[float, float, float], ...], ...]:
    """``n`` pairs of misalignments (angle ~ U(0, largest) about a uniform axis), as xyz angles (deg)."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0x726F62,)))
    out = []
    for _ in range(n):
        pair = []
        for _ in _CAMERAS:
            axis = rng.normal(size=3)
            R = rotation_from_vector(np.radians(rng.uniform(0.0, largest_deg)) * axis / np.linalg.norm(axis))
            pair.append(tuple(float(v) for v in np.degrees(matrix_to_euler_xyz(R))))
        out.append(tuple(pair))
    return tuple(out)


def shipped_designs() -> dict[str, Path]:
    """Name -> path of every shipped design spec (``experiments/designs/*.toml``)."""
    return listing("design")


def load_design(path: str | Path) -> DesignSpec:
    """Read and validate a design spec file (a shipped design's name, ``simulation`` or ``simulation.toml``,
    also works from any directory; an existing path wins)."""
    return load_named("design", path, parse_design)


def base_parameters(spec: DesignSpec) -> NDArray[np.float64]:
    """The base config's values of the free parameters (the optimiser's first candidate)."""
    return np.array([p.base for p in spec.free])


def candidate_table(spec: DesignSpec, x: Any) -> tuple[dict[str, Any], dict[str, float]]:
    """The config table of free-parameter vector ``x``, and every varied value by name.

    Only the varied keys differ from the base table: ``cameraN.position_mm``, ``cameraN.psi_deg``
    (and ``focal_mm``), ``markers.p2_offset_mm``, ``controller.gain_per_s``. The tilts keep the
    bi-axial configuration (camera 1 about world x, camera 2 about world y): nothing else turns.
    """
    x = np.asarray(x, float)
    free = spec.free
    if x.shape != (len(free),):
        raise ValueError(f"expected {len(free)} free parameters, got shape {x.shape}")
    values = {p.name: p.lo for p in spec.parameters}
    values.update({p.name: float(v) for p, v in zip(free, x, strict=True)})
    table = copy.deepcopy(dict(spec.base_table))
    goal_mm = table["scenario"]["desired_pose"][:3]
    for cam in _CAMERAS:
        section = table.setdefault(cam, {})
        position = [values[f"{cam}.position_mm[{i}]"] for i in range(3)]
        if any(p.name.startswith(f"{cam}.position_mm") and (p.free or p.lo != p.base) for p in spec.parameters):
            section["position_mm"] = position
        if spec.tilt_mode[cam] == "aim":
            psi = _wrap(aim_camera(cam, goal_mm, position)[1] + values[f"{cam}.psi_from_aim_deg"])
            section["psi_deg"] = psi
            values[f"{cam}.psi_deg"] = psi
        elif spec.tilt_mode[cam] == "psi":
            section["psi_deg"] = values[f"{cam}.psi_deg"]
        if f"{cam}.focal_mm" in values:
            section["focal_mm"] = values[f"{cam}.focal_mm"]
    if "markers.p2_length_mm" in values:
        length, polar, azimuth = (values[f"markers.p2_{k}"] for k in ("length_mm", "polar_deg", "azimuth_deg"))
        th, ph = math.radians(polar), math.radians(azimuth)
        offset = [length * math.sin(th) * math.cos(ph), length * math.sin(th) * math.sin(ph), length * math.cos(th)]
        table.setdefault("markers", {})["p2_offset_mm"] = offset
    if any(p.name.startswith("controller.gain_per_s") for p in spec.parameters):
        table.setdefault("controller", {})["gain_per_s"] = [values[f"controller.gain_per_s[{i}]"] for i in range(5)]
    return table, values

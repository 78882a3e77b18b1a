"""Sweep specifications: a TOML file -> validated :class:`SweepSpec` -> one config per run id.

A spec names a base configuration and what to vary (docs/theory/sweeps.md)::

    [sweep]
    base = "paper_exp.toml"        # a shipped config name, or a path relative to the spec
    methods = ["dp", "kp-kalman"]  # any of bvs_theory.control.methods.METHODS
    levels = ["cartesian"]         # cartesian | torque
    samples = 10                   # random draws per grid cell
    seed = 0
    certificates = true            # optional: DP rows get their certificate columns (default true)
    proofs = false                 # optional: Cartesian DP rows get the start certificate (default false)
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
import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bvs_theory.config import (
    Config,
    ConfigError,
    parse_config,
    read_toml,
)
from bvs_theory.control.methods import LEVELS, level_support, method, method_names, methods_for_level
from bvs_theory.core.tomlio import plain_value
from bvs_theory.shipped import directory, find, listing, load_named, names
from bvs_theory.sweep.distributions import (
    CAMERA_SECTIONS,
    DISTRIBUTIONS,
    Distribution,
    DrawContext,
    apply_key,
    base_value_of,
    check_key,
    distribution,
    distribution_table,
    key_stream_id,
    parse_distribution,
    validate_value,
)

__all__ = ["SHIPPED_CONFIGS", "SHIPPED_SWEEPS", "RunKey", "SweepSpec", "load_spec", "parse_spec", "run_key",
           "draw_values", "run_table", "run_config", "shipped_sweeps"]

#: Where the shipped configurations and sweeps live (package data, :mod:`bvs_theory.shipped`).
SHIPPED_CONFIGS, SHIPPED_SWEEPS = directory("config"), directory("sweep")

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
    #: Whether the Cartesian-level DP rows get the trajectory certificate of their own start on their own rig
    #: (``[sweep] proofs``, default false: a verified core per distinct rig costs seconds).
    proofs: bool = False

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
                     grid: Mapping[str, Sequence[Any]] | None = None, proofs: bool | None = None) -> SweepSpec:
        """A reduced or altered copy (validated again), e.g. for the quick sweeps of ``bvs reproduce``."""
        table = copy.deepcopy(dict(self.table))
        if samples is not None:
            table["sweep"]["samples"] = samples
        if proofs is not None:
            table["sweep"]["proofs"] = proofs
        if grid:
            table["grid"] = {**table.get("grid", {}), **{k: list(v) for k, v in grid.items()}}
        if fixed:
            table["fixed"] = {**table.get("fixed", {}), **fixed}
        return parse_spec(table, base_table=self.base_table, name=self.name)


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
    keys = {"base", "methods", "levels", "samples", "seed", "certificates", "proofs"}
    if unknown := sorted(set(sw) - keys):
        raise ConfigError(f"[sweep] unknown key {unknown[0]!r}; allowed: {', '.join(sorted(keys))}")
    if missing := sorted(keys - set(sw) - {"levels", "seed", "certificates", "proofs"}):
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
    for flag, default in (("certificates", True), ("proofs", False)):
        if not isinstance(sw.get(flag, default), bool):
            raise ConfigError(f"[sweep] {flag} must be true or false, got {sw[flag]!r}")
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
        check_key(key, "[fixed]")
        validate_value(base_table, key, value, f"[fixed] {key!r}")
        fixed.append((key, value))
    base_fixed = copy.deepcopy(dict(base_table))
    for key, value in fixed:
        apply_key(base_fixed, key, value)
    base = parse_config(base_fixed)
    grid, seen = [], {k for k, _ in fixed}
    for key, values in _table_of(table, "grid").items():
        check_key(key, "[grid]")
        if not isinstance(values, list) or not values:
            raise ConfigError(f"[grid] {key!r}: expected a non-empty list of values, got {values!r}")
        for v in values:
            validate_value(base_fixed, key, v, f"[grid] {key!r}")
        grid.append((key, tuple(values)))
    random = []
    for key, entry in _table_of(table, "random").items():
        check_key(key, "[random]")
        random.append((key, parse_distribution(key, entry, base, base_fixed)))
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
                     random=tuple(random), certificates=sw.get("certificates", True),
                     proofs=sw.get("proofs", False))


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
    return load_named("sweep", path, parse_spec)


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
        sub = np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=(sample, key_stream_id(key))))
        ctx = DrawContext(key=key, base_value=base_value_of(base, key), base=base, drawn=values)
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
        apply_key(table, key, value)
    return table


def run_table(spec: SweepSpec, run_id: int, values: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The complete config table of run ``run_id`` (method and level in ``[controller]``); ``values``: its draw's
    :func:`draw_values` (first item) if the caller has them (the runs of a draw share them)."""
    key = run_key(spec, run_id)
    table = _fixed_table(spec)
    if "calibration" not in table:  # a calibrated law believes the base cameras (docs/theory/sweeps.md)
        defaults = table.get("camera", {})
        table["calibration"] = {c: {**defaults, **copy.deepcopy(table[c])} for c in CAMERA_SECTIONS}
    if values is None:
        values = draw_values(spec, key.draw)[0]
    for name, value in values.items():
        apply_key(table, name, plain_value(value))
    apply_key(table, "controller.method", key.method)
    apply_key(table, "controller.level", key.level)
    return table


def run_config(spec: SweepSpec, run_id: int, values: Mapping[str, Any] | None = None) -> Config:
    """The validated :class:`~bvs_theory.config.Config` of run ``run_id`` (``values``: as :func:`run_table`)."""
    return parse_config(run_table(spec, run_id, values), source=f"{spec.name} run {run_id}")




if __doc__:
    __doc__ = __doc__.replace(".. distributions-table", distribution_table())

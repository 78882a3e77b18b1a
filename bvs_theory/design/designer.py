"""The designer: design spec -> candidate rigs -> certificate objective -> SciPy optimiser (Dask map).

A candidate is ``parameters -> config -> certificate`` (docs/architecture.md: the designer knows configs, not
internals): :func:`~bvs_theory.design.spec.candidate_table` builds its config, the certificate
module certifies its Cartesian-level DP law (docs/theory/certificate.md), and :func:`count_starts` counts the
task's starts inside the certified region (:func:`bvs_theory.certificates.contraction.assess`, vectorised over
starts: the same straight-path, level and sign checks, one batch of features).

**Objective** (minimised): a feasible candidate scores ``-share + tie``, ``share`` the certified
share of the starts (with ``[robust]``: the smallest over the nominal and the misaligned rigs),
``tie = 0.4/N min(q, 2)/2 + 0.2/N / (1 + c*)`` < 1/N (N starts): equal shares are ranked by the
contraction q, then by the level c*. An infeasible one scores ``1 + violation`` (the goal not
visible with the margin, too few starts visible, a camera too close, the resolution bound
exceeded: each a relative shortfall), so the optimiser is led back into the feasible set. An
invisible start is never certified.

**Optimiser**: :func:`scipy.optimize.differential_evolution` (seeded; ``popsize x free
parameters`` candidates per generation, as many generations as the budget allows, no polishing,
the base rig in the first population when it lies in the bounds). Its ``workers=`` is a map-like
callable: in process, or over a Dask cluster (a ``LocalCluster`` of N processes, or a scheduler
address). Every evaluation passes through it, so the best candidate so far is known in this
process: interrupting (Ctrl-C) keeps it.

Files written by :func:`write_design` (temporary name, then renamed)::

    design.toml        the designed config (only the varied keys differ from the base)
    report.md, .json   base_config, before, after (certified_share, contraction, level, radius_mm,
                       radius_deg, parameters, ...), history, spec hash, timing
    rigs.png/.csv      the two rigs, the goal and the task's starts (certified or not)
    history.png/.csv   the best certified share per generation
    starts.csv         each start: pose, visible and certified under each rig
    validate/          base_rig.toml, designed_rig.toml: sweep specs over the task's starts, differing
                       only in base; with validate=True also their sweeps and paired.csv
"""

from __future__ import annotations

import copy
import json
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvs_theory.certificates.contraction import MARGIN_PX, Certificate, certify, goal_state
from bvs_theory.config import Config, ConfigError, parse_config
from bvs_theory.core.cluster import dask_client
from bvs_theory.core.files import write_atomic, write_text_atomic
from bvs_theory.core.geometry import (
    euler_xyz_to_matrix,
    matrix_to_euler_xyz,
    pose_mm_deg_to_position_rotation,
    rotation_from_vector,
)
from bvs_theory.core.tomlio import to_toml
from bvs_theory.core.version import provenance
from bvs_theory.design.spec import DesignSpec, base_parameters, candidate_table, task_sweep
from bvs_theory.engine.results import to_jsonable
from bvs_theory.shipped import directory
from bvs_theory.sweep.engine import run_sweep
from bvs_theory.sweep.maps import wilson_interval
from bvs_theory.sweep.spec import load_spec
from bvs_theory.vision.features import PER_MM_DEG, feature_error5, features, image_jacobian5

__all__ = ["StartCount", "Evaluation", "DesignResult", "count_starts", "evaluate_config", "Objective",
           "optimise", "run_design", "write_design", "validate_design", "DaskMap", "SerialMap"]

_PATH_POINTS = 64  # as bvs_theory.certificates.contraction.assess
_ROUND = 3  # decimals of the values written to design.toml (mm, deg, mm/px/s)


@dataclass(frozen=True, kw_only=True)
class StartCount:
    """Starts against one certificate: ``ratio = ||D e(y0)||∞ / c*`` (inf if not seen or no certificate),
    ``visible`` (both markers in both cameras with the certificate's margin) and ``certified``; (N,) each."""

    ratio: NDArray[np.float64]
    visible: NDArray[np.bool_]
    certified: NDArray[np.bool_]


def count_starts(cert: Certificate, config: Config, starts_mm_deg: ArrayLike) -> StartCount:
    """:func:`bvs_theory.certificates.contraction.assess` of N starts at once.

    A start is certified when it is seen with :data:`~bvs_theory.certificates.contraction.MARGIN_PX`, its ratio
    is <= 1, every one of 65 points of the straight state path from the goal (p1 on the segment,
    the line direction on the great circle) is seen with the margin at level <= c*, and the signs of
    Js's diagonal at the start are S.

    Parameters
    ----------
    cert : Certificate
        Made for ``config``.
    config : Config
    starts_mm_deg : array_like, shape (N, 6)
        Poses (X, Y, Z mm; psi, theta, phi deg).
    """
    poses = np.atleast_2d(np.asarray(starts_mm_deg, float))
    n = poses.shape[0]
    goal = goal_state(config)
    rig, off = config.rig(), config.markers.p2_offset_m
    p0, R0 = pose_mm_deg_to_position_rotation(poses)
    d0 = R0 @ off / np.linalg.norm(off)
    axis = np.cross(goal.d, d0)
    sin_a = np.linalg.norm(axis, axis=-1)
    w = axis / np.maximum(sin_a, 1e-300)[:, None] * np.arctan2(sin_a, d0 @ goal.d)[:, None]
    t = np.linspace(0.0, 1.0, _PATH_POINTS + 1)
    p = goal.p_m + t[None, :, None] * (p0 - goal.p_m)[:, None, :]
    R = rotation_from_vector(t[None, :, None] * w[:, None, :]) @ goal.R
    R[:, -1] = R0
    res = features(rig, p.reshape(-1, 3), R.reshape(-1, 3, 3), off, margin_px=MARGIN_PX)
    valid = res.valid.reshape(n, -1)
    z = np.full(valid.shape, np.inf)
    ok = res.valid
    z.reshape(-1)[ok] = np.max(np.abs(feature_error5(res.s[ok], goal.s)) * cert.weights, axis=-1)
    visible = valid[:, -1]
    ratio = np.full(n, np.inf)
    certified = np.zeros(n, bool)
    if cert.level > 0:
        ratio[visible] = z[visible, -1] / cert.level
        inside = visible & (ratio <= 1) & valid.all(axis=1) & np.all(z <= cert.level, axis=1)
        if inside.any():
            J = image_jacobian5(rig, p0[inside], R0[inside], off)
            same = np.all(np.sign(np.diagonal(J, axis1=1, axis2=2)) == cert.signs, axis=1)
            certified[np.flatnonzero(inside)[same]] = True
    return StartCount(ratio=ratio, visible=visible, certified=certified)


@dataclass(frozen=True, kw_only=True)
class Evaluation:
    """One candidate rig: its objective, constraints and certificate numbers.

    Attributes
    ----------
    objective : float
        What the optimiser minimises (module docstring).
    feasible : bool
    violations : dict
        Constraint -> relative shortfall (only those violated).
    reason : str or None
        Why infeasible, in words.
    certified_share, visible_share : float
        Shares of the task's starts (certified: the worst over [robust] rigs when given).
    nominal_share : float
        The certified share of the rig as built (no misalignment).
    contraction, level : float
        q and c* of the certificate the share came from (the worst rig's).
    radius_mm, radius_deg : dict
        The nominal certificate's radii (mm, deg).
    resolution_mm_per_px : float
        At the goal, the largest of ``1/|du1/dX|``, ``1/|du2/dY|``, ``1/|dv1/dZ|`` (mm/px).
    distance_mm : tuple of float
        Each optical centre's distance from p1 at the goal (mm).
    parameters : dict
        Every varied value by name.
    certified, visible : ndarray of bool or None
        Per start (nominal rig), when asked for.
    """

    objective: float
    feasible: bool
    violations: dict[str, float]
    reason: str | None
    certified_share: float
    visible_share: float
    nominal_share: float
    contraction: float
    level: float
    radius_mm: dict[str, float]
    radius_deg: dict[str, float]
    resolution_mm_per_px: float
    distance_mm: tuple[float, ...]
    parameters: dict[str, float]
    certified: NDArray[np.bool_] | None = field(default=None, repr=False)
    visible: NDArray[np.bool_] | None = field(default=None, repr=False)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: every field but the per-start arrays."""
        out = {k: getattr(self, k) for k in self.__dataclass_fields__ if k not in ("certified", "visible")}
        out["distance_mm"] = list(self.distance_mm)
        return out


def _infeasible(violations: dict[str, float], reason: str, parameters: dict[str, float], **known: Any) -> Evaluation:
    fields = {"certified_share": 0.0, "visible_share": 0.0, "nominal_share": 0.0, "contraction": math.inf,
              "level": 0.0, "radius_mm": {}, "radius_deg": {}, "resolution_mm_per_px": math.inf,
              "distance_mm": (), **known}
    return Evaluation(objective=1.0 + float(sum(violations.values())), feasible=False, violations=violations,
                      reason=reason, parameters=parameters, **fields)


def evaluate_config(spec: DesignSpec, config: Config, parameters: dict[str, float] | None = None, *,
                    detail: bool = False) -> Evaluation:
    """Score one candidate config against the spec's task and constraints (module docstring).

    Parameters
    ----------
    spec : DesignSpec
    config : Config
        The candidate (its goal is the base's).
    parameters : dict, optional
        Its varied values by name (for the record).
    detail : bool
        Keep the per-start ``certified`` and ``visible`` arrays.
    """
    parameters = dict(parameters or {})
    c = spec.constraints
    rig, off = config.rig(), config.markers.p2_offset_m
    p_goal, R_goal = pose_mm_deg_to_position_rotation(np.asarray(config.scenario.desired_pose, float))
    goal_seen = bool(features(rig, p_goal, R_goal, off, margin_px=max(c.margin_px, MARGIN_PX)).valid[0])
    p0, R0 = pose_mm_deg_to_position_rotation(spec.starts_mm_deg)
    seen = features(rig, p0, R0, off, margin_px=c.margin_px).valid
    visible_share = float(np.mean(seen))
    distance = tuple(float(np.linalg.norm(cam.t_wc_m - p_goal)) * 1e3 for cam in rig.cameras)
    violations: dict[str, float] = {}
    if not goal_seen:
        violations["goal_visible"] = 1.0
    if visible_share < c.visible_share - 1e-12:
        violations["visible_share"] = c.visible_share - visible_share
    if c.min_distance_mm > 0 and min(distance) < c.min_distance_mm:
        violations["min_distance_mm"] = (c.min_distance_mm - min(distance)) / c.min_distance_mm
    resolution = math.inf
    if goal_seen:
        J0 = np.abs(np.diagonal(image_jacobian5(rig, p_goal, R_goal, off)[0] * PER_MM_DEG))[:3]  # px/mm
        resolution = float(np.max(1.0 / np.maximum(J0, 1e-300)))
        if resolution > c.resolution_mm_per_px:
            violations["resolution_mm_per_px"] = min(resolution / c.resolution_mm_per_px - 1.0, 10.0)
    known = {"visible_share": visible_share, "distance_mm": distance, "resolution_mm_per_px": resolution}
    if violations:
        words = {"goal_visible": "the goal is not visible in both cameras with the margin",
                 "visible_share": f"{visible_share:.1%} of the starts visible (< {c.visible_share:.1%})",
                 "min_distance_mm": f"a camera {min(distance):.0f} mm from the goal (< {c.min_distance_mm:g})",
                 "resolution_mm_per_px": f"resolution {resolution:.3g} mm/px at the goal (> "
                                         f"{c.resolution_mm_per_px:g})"}
        return _infeasible(violations, "; ".join(words[k] for k in violations), parameters, **known)
    rigs = [config] + [_misaligned(config, angles) for angles in (spec.robust.angles_deg if spec.robust else ())]
    results: list[tuple[float, Certificate | None, Any]] = []
    for i, cfg in enumerate(rigs):
        try:
            cert = certify(cfg, samples=spec.certificate_samples, seed=spec.seed)
            counted = count_starts(cert, cfg, spec.starts_mm_deg)
        except (ConfigError, ValueError) as exc:  # e.g. the goal at an exact zero of a paired sensitivity
            if i == 0:
                return _infeasible({"certificate": 1.0}, f"no certificate: {exc}", parameters, **known)
            results.append((0.0, None, None))  # a misaligned rig that cannot be certified certifies nothing
            continue
        results.append((float(np.mean(counted.certified)), cert, counted))
    nominal_share, nominal, nominal_count = results[0]
    assert nominal is not None
    share, worst, _ = min(results, key=lambda r: r[0])
    cert = worst if worst is not None else nominal
    n = len(spec.starts_mm_deg)
    tie = 0.4 / n * min(cert.contraction, 2.0) / 2.0 + 0.2 / n / (1.0 + cert.level)
    return Evaluation(objective=-share + tie, feasible=True, violations={}, reason=None, certified_share=share,
                      nominal_share=nominal_share, contraction=float(cert.contraction), level=float(cert.level),
                      radius_mm=dict(nominal.radius_mm), radius_deg=dict(nominal.radius_deg),
                      parameters=parameters, certified=nominal_count.certified if detail else None,
                      visible=seen if detail else None, **known)


def _misaligned(config: Config, angles_deg: Sequence[Sequence[float]]) -> Config:
    """``config`` with each camera misaligned by ``angles_deg[i]`` (xyz angles, deg) after its own."""
    table = copy.deepcopy(dict(config.raw))
    for cam, angles in zip(("camera1", "camera2"), angles_deg, strict=True):
        own = getattr(config, cam).misalignment_deg
        R = euler_xyz_to_matrix(np.radians(own)) @ euler_xyz_to_matrix(np.radians(angles))
        table.setdefault(cam, {})["misalignment_deg"] = np.degrees(matrix_to_euler_xyz(R)).tolist()
    return parse_config(table, source=f"{config.source} (misaligned)")


class Objective:
    """The picklable objective ``x -> float`` of a spec (what Dask ships to its workers)."""

    def __init__(self, spec: DesignSpec) -> None:
        self.spec = spec

    def evaluate(self, x: ArrayLike, *, detail: bool = False) -> Evaluation:
        """The :class:`Evaluation` of free-parameter vector ``x``."""
        table, values = candidate_table(self.spec, x)
        try:
            config = parse_config(table, source="candidate")
        except ConfigError as exc:
            return _infeasible({"config": 1.0}, f"invalid config: {exc}", values)
        return evaluate_config(self.spec, config, values, detail=detail)

    def __call__(self, x: ArrayLike) -> float:
        return self.evaluate(x).objective


class SerialMap:
    """A map-like callable for ``differential_evolution(workers=...)``: in this process."""

    def __call__(self, func: Callable[[Any], float], iterable: Iterable[Any]) -> list[float]:
        return [func(x) for x in iterable]


class DaskMap:
    """A map-like callable over a Dask client (results gathered in order)."""

    def __init__(self, client: Any) -> None:
        self.client = client

    def __call__(self, func: Callable[[Any], float], iterable: Iterable[Any]) -> list[float]:
        futures = self.client.map(func, list(iterable), pure=False)
        return self.client.gather(futures)


class _Recorder:
    """Wraps a map-like: counts evaluations, keeps the best, records one history row per generation."""

    def __init__(self, mapper: Callable[..., list[float]], n_starts: int, bar: Any) -> None:
        self.mapper, self.n, self.bar = mapper, n_starts, bar
        self.best_x: NDArray | None = None
        self.best_f = math.inf
        self.evaluations = 0
        self.history: list[dict[str, Any]] = []

    def __call__(self, func: Callable[[Any], float], iterable: Iterable[Any]) -> list[float]:
        xs = [np.array(x, float) for x in iterable]
        fs = list(self.mapper(func, xs))
        for x, f in zip(xs, fs, strict=True):
            if f < self.best_f:
                self.best_f, self.best_x = float(f), x
        self.evaluations += len(xs)
        share = self.share(self.best_f)
        self.history.append({"generation": len(self.history), "evaluations": self.evaluations,
                             "best_objective": self.best_f, "best_certified_share": share,
                             "generation_best_share": self.share(min(fs)) if fs else 0.0})
        self.bar.update(len(xs))
        self.bar.set_postfix_str(f"best share {share:.1%}", refresh=False)
        return fs

    def share(self, f: float) -> float:
        """The certified share encoded in objective ``f`` (0 for an infeasible one)."""
        return 0.0 if f >= 1.0 else max(0.0, math.ceil(-f * self.n - 1e-9) / self.n)


@dataclass(frozen=True, kw_only=True)
class OptimiseResult:
    """What :func:`optimise` found: the best free-parameter vector, its objective, the history."""

    x: NDArray[np.float64] | None
    objective: float
    history: list[dict[str, Any]]
    evaluations: int
    interrupted: bool
    wall_s: float


def optimise(spec: DesignSpec, *, mapper: Callable[..., list[float]] | None = None, progress: bool = True,
             budget: int | None = None) -> OptimiseResult:
    """Differential evolution over the spec's free parameters (module docstring).

    Parameters
    ----------
    spec : DesignSpec
    mapper : map-like callable, optional
        ``mapper(func, iterable) -> list``; default :class:`SerialMap`.
    progress : bool
        tqdm bar of the evaluations.
    budget : int, optional
        Evaluations (default ``[design] budget``); at least one generation is run.
    """
    from scipy.optimize import differential_evolution
    from tqdm import tqdm

    free = spec.free
    per_generation = spec.popsize * len(free)
    generations = max(1, (budget or spec.budget) // per_generation)
    bounds = [(p.lo, p.hi) for p in free]
    x0 = base_parameters(spec)
    inside = all(p.lo <= v <= p.hi for p, v in zip(free, x0, strict=True))
    start = time.perf_counter()
    bar = tqdm(total=generations * per_generation, desc=f"design {spec.name}", unit="eval", disable=not progress)
    recorder = _Recorder(mapper or SerialMap(), len(spec.starts_mm_deg), bar)
    interrupted = False
    try:
        differential_evolution(Objective(spec), bounds, popsize=spec.popsize, maxiter=generations - 1,
                               init="latinhypercube", rng=np.random.default_rng(spec.seed), polish=False,
                               updating="deferred", workers=recorder, tol=0.0, x0=x0 if inside else None)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
    return OptimiseResult(x=recorder.best_x, objective=recorder.best_f, history=recorder.history,
                          evaluations=recorder.evaluations, interrupted=interrupted,
                          wall_s=time.perf_counter() - start)


@dataclass(frozen=True, kw_only=True)
class DesignResult:
    """What :func:`run_design` did: the report (as written to report.json) and the output directory."""

    out_dir: Path
    report: dict[str, Any]
    feasible: bool


def _rounded_table(spec: DesignSpec, x: ArrayLike) -> tuple[dict[str, Any], dict[str, float]]:
    """The candidate table with the varied values rounded to :data:`_ROUND` decimals."""
    table, values = candidate_table(spec, x)
    for section, body in table.items():
        base = spec.base_table.get(section, {})
        for key, value in list(body.items()):
            if value != base.get(key, None) and isinstance(value, float | list):
                body[key] = (round(value, _ROUND) if isinstance(value, float)
                             else [round(v, _ROUND) if isinstance(v, float) else v for v in value])
    return table, values


def _base_reference(spec: DesignSpec) -> str:
    """The base config as a sweep spec's ``base``: its shipped name, or its absolute path."""
    path = Path(spec.base_path)
    return path.name if path.parent == directory("config").resolve() else str(path)


def run_design(spec: DesignSpec, out_dir: str | Path, *, workers: int | None = None, scheduler: str | None = None,
               progress: bool = True, validate: bool = False, budget: int | None = None) -> DesignResult:
    """Optimise the rig of ``spec`` and write ``out_dir`` (module docstring).

    Parameters
    ----------
    spec : DesignSpec
    out_dir : path
        Created if needed.
    workers : int, optional
        Processes of a local Dask cluster (None or 0: in this process).
    scheduler : str, optional
        Address of an existing Dask scheduler instead.
    progress : bool
    validate : bool
        Also run the two validation sweeps and write the paired outcomes.
    budget : int, optional
        Evaluations instead of ``[design] budget``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with dask_client(workers or 0, scheduler) as client:
        result = optimise(spec, mapper=DaskMap(client) if client is not None else None, progress=progress,
                          budget=budget)
        return write_design(spec, out, result, validate=validate, client=client, progress=progress)


def _summary(ev: Evaluation) -> dict[str, Any]:
    keys = ("certified_share", "contraction", "level", "radius_mm", "radius_deg", "parameters", "feasible",
            "reason", "visible_share", "nominal_share", "resolution_mm_per_px", "distance_mm", "objective")
    d = ev.to_dict()
    return {k: d[k] for k in keys}


def write_design(spec: DesignSpec, out: Path, result: OptimiseResult, *, validate: bool = False, client: Any = None,
                 progress: bool = True) -> DesignResult:
    """Write design.toml (if a feasible design was found), the report, figures and validation specs."""
    base_cfg = parse_config(spec.base_table, source=spec.base)
    objective = Objective(spec)
    before_values = candidate_table(spec, base_parameters(spec))[1]
    before = evaluate_config(spec, base_cfg, before_values, detail=True)
    feasible = result.x is not None and result.objective < 1.0
    after = design_cfg = None
    if feasible:
        table, values = _rounded_table(spec, result.x)
        made = provenance()
        header = [f"bvs design {spec.name}: the designed rig; base {spec.base}",
                  f"spec hash {spec.spec_hash[:16]}; only the varied keys differ from the base config",
                  f"made by bvs_theory {made['bvs_theory_version']} (commit {made['git_commit'] or 'unknown'})"]
        write_text_atomic(out / "design.toml", to_toml(table, header))
        design_cfg = parse_config(table, source=str(out / "design.toml"))
        after = evaluate_config(spec, design_cfg, {k: round(v, _ROUND) for k, v in values.items()}, detail=True)
    elif result.x is not None:
        after = objective.evaluate(result.x)
    report: dict[str, Any] = {
        "base_config": spec.base, "spec": spec.name, "spec_hash": spec.spec_hash, "feasible": feasible,
        "before": _summary(before), "after": _summary(after) if after is not None else None,
        "history": result.history, "evaluations": result.evaluations, "interrupted": result.interrupted,
        "wall_s": result.wall_s, "starts": len(spec.starts_mm_deg), "free_parameters": [p.name for p in spec.free],
        **provenance(),
    }
    _write_validation_specs(spec, out)
    _write_figures(spec, out, base_cfg, design_cfg, before, after if feasible else None, result.history)
    if validate and feasible:
        report["validation"] = validate_design(spec, out, client=client, progress=progress)
    write_text_atomic(out / "report.json", json.dumps(_jsonable(report), indent=2) + "\n")
    write_text_atomic(out / "report.md", _markdown(spec, report))
    return DesignResult(out_dir=out, report=report, feasible=feasible)


def _jsonable(value: Any) -> Any:
    return to_jsonable(value)


def _validation_table(spec: DesignSpec, base: str) -> dict[str, Any]:
    """The validation sweep over the task's starts (:func:`~bvs_theory.design.spec.task_sweep`'s table)."""
    table = copy.deepcopy(dict(task_sweep(spec).table))
    table["sweep"]["base"] = base
    return table


def _write_validation_specs(spec: DesignSpec, out: Path) -> None:
    (out / "validate").mkdir(exist_ok=True)
    header = [f"validation sweep of bvs design {spec.name}: DP over the task's starts ({spec.validate_starts} draws, "
              f"seed {spec.seed}); the two specs differ only in base"]
    for name, base in (("base_rig", _base_reference(spec)), ("designed_rig", "../design.toml")):
        write_text_atomic(out / "validate" / f"{name}.toml", to_toml(_validation_table(spec, base), header))


def validate_design(spec: DesignSpec, out: Path, *, client: Any = None, progress: bool = True,
                    samples: int | None = None) -> dict[str, Any]:
    """Run both validation sweeps and write ``validate/paired.csv`` (one row per draw).

    A draw the rig cannot see (``invalid_setup``) counts as a failure of that rig. Returns the
    success counts, 95 % Wilson intervals, certified shares and status counts of both rigs.
    ``samples`` runs only the first draws (a reduced run, into ``validate/NAME_SAMPLES/`` and
    ``paired_SAMPLES.csv``).
    """
    import pandas as pd


    rows = {}
    for name in ("base_rig", "designed_rig"):
        sweep = load_spec(out / "validate" / f"{name}.toml")
        if samples is not None:
            sweep = sweep.with_changes(samples=samples)
        where = out / "validate" / (name if samples is None else f"{name}_{samples}")
        report = run_sweep(sweep, where, workers=0 if client is None else None, client=client, progress=progress)
        table = report.table.sort_values("draw").set_index("draw")
        cfg = parse_config(sweep.base_table, source=name)
        starts = np.array([table.loc[d, [f"scenario.initial_pose[{i}]" for i in range(6)]].to_numpy(float)
                           for d in table.index])
        cert = certify(cfg, samples=spec.certificate_samples, seed=spec.seed)
        certified = count_starts(cert, cfg, starts).certified
        rows[name] = pd.DataFrame({f"status_{name}": table["status"], f"success_{name}": table["success"].astype(bool),
                                   f"certified_{name}": certified}, index=table.index)
    paired = rows["base_rig"].join(rows["designed_rig"])
    paired.insert(0, "held_out", paired.index >= spec.starts)
    stem = "paired" if samples is None else f"paired_{samples}"
    write_atomic(out / "validate" / f"{stem}.csv", lambda tmp: paired.to_csv(tmp, index_label="draw"))
    summary = {"draws": len(paired)}
    for name in ("base_rig", "designed_rig"):
        k, n = int(paired[f"success_{name}"].sum()), len(paired)
        lo, hi = wilson_interval(k, n)
        summary[name] = {"success": k, "n": n, "rate": k / n, "wilson95": [float(lo), float(hi)],
                         "certified_share": float(paired[f"certified_{name}"].mean()),
                         "statuses": {str(s): int(c) for s, c in paired[f"status_{name}"].value_counts().items()},
                         "certified_but_failed": int((paired[f"certified_{name}"] & ~paired[f"success_{name}"]).sum())}
    summary["both"] = int((paired["success_base_rig"] & paired["success_designed_rig"]).sum())
    summary["only_designed"] = int((~paired["success_base_rig"] & paired["success_designed_rig"]).sum())
    summary["only_base"] = int((paired["success_base_rig"] & ~paired["success_designed_rig"]).sum())
    return summary


def _rig_rows(name: str, cfg: Config) -> list[dict[str, Any]]:
    rows = []
    for cam, c in zip(cfg.rig().cameras, (cfg.camera1, cfg.camera2), strict=True):
        rows.append({"rig": name, "camera": cam.name, **{f"{a}_mm": v * 1e3 for a, v in zip("xyz", cam.t_wc_m,
                                                                                              strict=True)},
                     **{f"axis_{a}": v for a, v in zip("xyz", cam.R_wc[:, 2], strict=True)}, "psi_deg": c.psi_deg})
    return rows


def _write_figures(spec: DesignSpec, out: Path, base_cfg: Config, design_cfg: Config | None, before: Evaluation,
                   after: Evaluation | None, history: list[dict[str, Any]]) -> None:
    import pandas as pd


    rigs = {"base rig": base_cfg} | ({"designed rig": design_cfg} if design_cfg is not None else {})
    certified = {"base rig": before.certified} | ({"designed rig": after.certified} if after is not None else {})
    goal = np.asarray(base_cfg.scenario.desired_pose[:3], float)
    starts = spec.starts_mm_deg
    rows = [r for name, cfg in rigs.items() for r in _rig_rows(name, cfg)]
    for name, frame in (("rigs", pd.DataFrame(rows)), ("history", pd.DataFrame(history))):
        write_atomic(out / f"{name}.csv", lambda tmp, frame=frame: frame.to_csv(tmp, index=False))
    table = pd.DataFrame(starts, columns=["X_mm", "Y_mm", "Z_mm", "psi_deg", "theta_deg", "phi_deg"])
    for name, ev in (("base", before), ("designed", after)):
        if ev is not None and ev.certified is not None:
            table[f"visible_{name}"], table[f"certified_{name}"] = ev.visible, ev.certified
    write_atomic(out / "starts.csv", lambda tmp: table.to_csv(tmp, index_label="start"))
    from bvs_theory.plots import plot_design_history, plot_design_rigs, save_figure  # matplotlib, for the figures only

    fig = plot_design_rigs({k: v.rig() for k, v in rigs.items()}, goal, starts[:, :3],
                           {k: v for k, v in certified.items() if v is not None})
    save_figure(fig, out / "rigs.png")
    save_figure(plot_design_history(history), out / "history.png")


def _fmt(ev: dict[str, Any] | None) -> list[str]:
    if ev is None:
        return ["(none)"]
    lines = [f"- certified share: **{ev['certified_share']:.1%}** (nominal rig {ev['nominal_share']:.1%}); visible "
             f"{ev['visible_share']:.1%}; feasible: {ev['feasible']}" + (f" ({ev['reason']})" if ev["reason"] else ""),
             f"- contraction q = {ev['contraction']:.4f}, level c* = {ev['level']:.4g} tolerances"]
    if ev["radius_mm"]:
        rm, rd = ev["radius_mm"], ev["radius_deg"]
        lines.append(f"- radius {rm['overall']:.3g} mm (X {rm['X']:.3g}, Y {rm['Y']:.3g}, Z {rm['Z']:.3g}), "
                     f"{rd['overall']:.3g} deg (rot X {rd['rot X']:.3g}, rot Z {rd['rot Z']:.3g})")
    lines.append(f"- resolution at the goal {ev['resolution_mm_per_px']:.3g} mm/px; camera distances "
                 + ", ".join(f"{d:.0f}" for d in ev["distance_mm"]) + " mm")
    lines.append("- parameters: " + ", ".join(f"{k} = {v:.4g}" for k, v in ev["parameters"].items()))
    return lines


def _markdown(spec: DesignSpec, report: dict[str, Any]) -> str:
    md = [f"# Design `{spec.name}`", "",
          f"Base config `{spec.base}`; {report['starts']} sampled starts ({json.dumps(spec.initial_pose)}); "
          f"{report['evaluations']} evaluations in {report['wall_s']:.1f} s"
          + (" (interrupted: the best so far)" if report["interrupted"] else "") + "; spec hash "
          f"`{spec.spec_hash[:16]}`. The certified share is the share of the starts inside the sampled certificate "
          "of the Cartesian-level DP law (docs/theory/certificate.md; a sampled level over-estimates c*).", ""]
    if not report["feasible"]:
        md += ["**No feasible design**: no candidate met the constraints"
               + (f" (the best: {report['after']['reason']})" if report["after"] else "") + ".", ""]
    md += ["## Before (the base rig)", *_fmt(report["before"]), "", "## After (design.toml)", *_fmt(report["after"]),
           "", "## Certified share by generation", "", "| generation | evaluations | best share |", "|---|---|---|"]
    md += [f"| {h['generation']} | {h['evaluations']} | {h['best_certified_share']:.1%} |" for h in report["history"]]
    v = report.get("validation")
    if v:
        md += ["", f"## Validation: DP on the same {v['draws']} draws (the first {report['starts']} are the "
               "objective's starts; invalid_setup counts as a failure)", "",
               "| rig | success | 95 % Wilson | certified | statuses |", "|---|---|---|---|---|"]
        for name in ("base_rig", "designed_rig"):
            r = v[name]
            md.append(f"| {name} | {r['success']}/{r['n']} ({r['rate']:.1%}) | {r['wilson95'][0]:.1%}-"
                      f"{r['wilson95'][1]:.1%} | {r['certified_share']:.1%} | "
                      + ", ".join(f"{s} {c}" for s, c in sorted(r["statuses"].items())) + " |")
        md += ["", f"Paired: both succeed {v['both']}, only the designed rig {v['only_designed']}, only the base rig "
               f"{v['only_base']} (validate/paired.csv)."]
    md += ["", "Files: design.toml, report.json, rigs.png/.csv, history.png/.csv, starts.csv, validate/."]
    return "\n".join(md) + "\n"

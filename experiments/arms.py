"""The experiment's task on several arms: where each arm stands, and how DP and KP do on it.

The method claims not to need the arm's model; the toolkit shows it by running the paper's
comparison experiment (docs/theory/scenarios.md: the same cameras, markers, start and goal poses, sensing) on
arms of other shapes. Each arm's configuration places its base so that the task lies well
inside its workspace (:func:`search_base`); the runs are those of
:data:`bvs_theory.experiments.runs.ARM_SCENARIOS` (DP and KP-Kalman at the Cartesian level on
every arm, DP at the torque level where the arm's gains are sized for it).

Writes ``table_arms.md`` (the table the README shows) and ``table_arms.csv``.

Placement criterion (:func:`search_base`): on a grid of base positions, the one whose
configurations along the straight path from start to goal (the start solved as
:func:`bvs_theory.engine.lifecycle.simulate` solves it) keep the largest smallest distance to a joint
limit, among those whose tool Jacobian keeps its smallest singular value at least
``sigma_floor`` (away from singularities) on the path.

Run alone: ``python -m bvs_theory.experiments.arms --out results/``.
"""

from __future__ import annotations

import csv
import itertools
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bvs_theory.arm.ik import IKError, inverse_kinematics
from bvs_theory.arm.robot import Robot, load_robot
from bvs_theory.core.geometry import pose_mm_deg_to_position_rotation, rotation_from_vector, rotation_vector
from bvs_theory.engine.lifecycle import robot_from_config
from bvs_theory.experiments.fig12_pose_errors import final_errors
from bvs_theory.experiments.runs import ARM_SCENARIOS, RUNS, RunCache, figure_cli, figure_main
from bvs_theory.experiments.table_accuracy import verdict

__all__ = ["STEM", "joint_limit_margin_deg", "search_base", "data", "markdown", "main"]

#: File stem of the table.
STEM = "table_arms"


def joint_limit_margin_deg(robot: Robot, poses_mm_deg: Sequence[Sequence[float]],
                           steps: int = 6) -> tuple[float, float]:
    """Smallest joint-limit margin (deg) and smallest Jacobian singular value along the poses.

    The first pose is solved from the default starts (as :func:`~bvs_theory.engine.lifecycle.simulate`
    solves the start), then the straight path to each next pose (position linear, rotation along
    the geodesic, ``steps`` intervals) is followed, each point warm-started at the previous
    solution. The margin is the smallest distance of any joint angle to its limit (deg); the
    singular value is the smallest of the 6 x nv world-aligned tool Jacobian (m/rad and
    rad/rad mixed: a distance-to-singularity indicator), 0 if the path jumps to another IK
    branch (a joint moving more than 30 deg between path points: a singularity crossed).
    Raises :class:`~bvs_theory.arm.ik.IKError` if a point is unreachable.
    """
    lo, hi = robot.angle_range()
    targets = [pose_mm_deg_to_position_rotation(pose) for pose in poses_mm_deg]
    path = [targets[0]]
    for (p0, R0), (p1, R1) in itertools.pairwise(targets):
        w = rotation_vector(R1 @ R0.T)
        path += [(p0 + s * (p1 - p0), rotation_from_vector(s * w) @ R0) for s in np.linspace(0, 1, steps + 1)[1:]]
    q, margin, sigma = None, np.inf, np.inf
    for p, R in path:
        q_prev, q = q, inverse_kinematics(robot, p, R, q)
        angles = robot.angles(q)
        margin = min(margin, float(np.degrees(np.min(np.minimum(angles - lo, hi - angles)))))
        sigma = min(sigma, float(np.linalg.svd(robot.tool_jacobian(q), compute_uv=False)[-1]))
        if q_prev is not None and np.degrees(np.abs(robot.angles(q) - robot.angles(q_prev)).max()) > 30.0:
            sigma = 0.0
    return margin, sigma


def search_base(model: str, poses_mm_deg: Sequence[Sequence[float]], grid_mm: Iterable[Sequence[float]], *,
                tool_offset_mm: Sequence[float] = (0.0, 0.0, 0.0), sigma_floor: float = 0.12) -> list[dict[str, Any]]:
    """Every base position of ``grid_mm`` with its margin and conditioning, best placement first.

    Returns rows ``{"base_position_mm", "margin_deg", "sigma_min", "eligible"}``; unreachable
    placements are left out. Best = largest ``margin_deg`` among ``sigma_min >= sigma_floor``
    (eligible rows first). Example (the grid of ``paper_exp.toml``'s comments)::

        search_base("denso_vs6556", poses, itertools.product(range(-200, 101, 100), range(-600, 201, 100),
                                                            range(-200, 1, 100)))
    """
    rows = []
    for base in grid_mm:
        robot = load_robot(model, base_placement=np.asarray(base, float) * 1e-3,
                           tool_offset_m=np.asarray(tool_offset_mm, float) * 1e-3)
        try:
            margin, sigma = joint_limit_margin_deg(robot, poses_mm_deg)
        except IKError:
            continue
        rows.append({"base_position_mm": tuple(float(x) for x in base), "margin_deg": margin, "sigma_min": sigma,
                     "eligible": sigma >= sigma_floor})
    return sorted(rows, key=lambda r: (not r["eligible"], -r["margin_deg"]))


def data(cache: RunCache) -> list[dict[str, Any]]:
    """One row per arm run (:data:`ARM_SCENARIOS`): arm, placement, margins, status, final errors."""
    rows, placed = [], {}  # per scenario (arm and poses): the robot and its placement margins
    for name, spec in RUNS.items():
        if spec.scenario not in ARM_SCENARIOS:
            continue
        cfg = cache.config(spec.scenario)
        if spec.scenario not in placed:
            robot = robot_from_config(cfg)
            placed[spec.scenario] = robot, *joint_limit_margin_deg(robot, [cfg.scenario.initial_pose,
                                                                             cfg.scenario.desired_pose])
        robot, margin, sigma = placed[spec.scenario]
        r = cache.get(name)
        v, fin = verdict(r), final_errors(r)
        e = np.abs(r.e[-1]) if r.e.size else np.full(5, np.nan)
        speed = np.abs(r.dq) / robot.max_joint_speed if r.dq.size else np.full((1, robot.nv), np.nan)
        rows.append({"run": name, "arm": cfg.robot.model, "dof": robot.nv, "method": spec.method, "level": spec.level,
                     "dynamics": "estimated" if cfg.robot.model == "denso_vs6556" else "published",
                     "base_position_mm": cfg.robot.base_position_mm, "margin_deg": margin, "sigma_min": sigma,
                     "status": r.status, "time_to_converge_s": r.time_to_converge_s,
                     "worst_px": float(np.max(e[:3])), "worst_deg": float(np.max(e[3:])),
                     "worst_position_mm": max(abs(fin[f"{a}_err_mm"]) for a in "XYZ"),
                     "line_direction_deg": fin["line_direction_err_deg"],
                     "peak_joint_speed_fraction": float(np.nanmax(speed)), "passed": v.passed, "verdict": v.text})
    return rows


def _f(x: Any, fmt: str = ".2f") -> str:
    return "—" if x is None or (isinstance(x, float) and not np.isfinite(x)) else format(x, fmt)


def markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The arms table (Markdown), one line per run."""
    out = ["| arm (DOF) | base (mm) | joint-limit margin | method, level | status | t (s) | worst px | worst deg "
           "| worst mm | line dir (deg) | peak joint speed / max | paper's bounds |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        arm = f"{r['arm']} ({r['dof']})" + (" *" if r["level"] == "torque" and r["dynamics"] == "estimated" else "")
        base = ", ".join(f"{x:g}" for x in r["base_position_mm"])
        out.append(f"| {arm} | ({base}) | {r['margin_deg']:.0f}°, σ {r['sigma_min']:.2f} | {r['method']}, "
                   f"{r['level']} | {r['status']} | {_f(r['time_to_converge_s'], '.1f')} | {_f(r['worst_px'])} | "
                   f"{_f(r['worst_deg'])} | {_f(r['worst_position_mm'])} | {_f(r['line_direction_deg'])} | "
                   f"{_f(r['peak_joint_speed_fraction'])} | {'met' if r['passed'] else 'not met'} |")
    out += ["", "Margin: smallest distance of a joint to its limit along the straight start-goal path "
            "(the placement criterion); σ: smallest singular value of the 6 x n tool Jacobian there. Peak joint "
            "speed as a fraction of the joint's maximum "
            "(the Cartesian execution never exceeds 1). * torque level on the Denso's estimated dynamics, not the "
            "real arm's."]
    return "\n".join(out) + "\n"


@figure_main
def main(out_dir: Path, cache: RunCache) -> list[Path]:
    """Write ``table_arms.md`` and ``table_arms.csv`` into ``out_dir``; return both paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = data(cache)
    md = out_dir / f"{STEM}.md"
    md.write_text(markdown(rows), encoding="utf-8")
    path = out_dir / f"{STEM}.csv"
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: " ".join(map(repr, v)) if isinstance(v, tuple) else v for k, v in row.items()})
    return [md, path]


if __name__ == "__main__":
    sys.exit(figure_cli(main, __doc__.splitlines()[0]))

"""Where p2 sits on the tool decides whether "one feature per axis" holds: a marker sweep.

The paper does not say where its second marker (the orange block) sits in the tool frame;
The project chooses the tool's approach axis. This module reruns the paper's simulation
(``paper_sim.toml``, its gains unchanged) with p2 80 mm along other tool directions and
reports, per placement, the pairing at the start and the goal (paired rotation
sensitivities d th1/d rotX, d th2/d rotZ in deg/deg: a sign change means the probed sign S
is wrong by the end; the smallest singular value of J5) and each method's outcome.

Writes ``marker_sweep.md`` and ``marker_sweep.csv`` (one row per placement and method).
Run alone: ``python -m bvs_theory.experiments.marker_sweep --out results/``.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Any

import numpy as np

from bvs_theory.config import Config, MarkersConfig
from bvs_theory.engine.batch import simulate_batch
from bvs_theory.experiments.runs import QUICK_DURATION_S, RunCache, figure_cli, figure_main, write_csv
from bvs_theory.vision.analysis import pairing_along_path

__all__ = ["OFFSETS_MM", "SWEEP_METHODS", "with_marker", "sweep", "markdown", "main"]

#: p2 in the tool frame (mm), by name; the first is the default (the approach axis).
OFFSETS_MM: dict[str, tuple[float, float, float]] = {
    "tool z (default)": (0.0, 0.0, 80.0),
    "tool x": (80.0, 0.0, 0.0),
    "tool y": (0.0, 80.0, 0.0),
    "tool (x+z)/sqrt2": (56.6, 0.0, 56.6),
    "tool (y+z)/sqrt2": (0.0, 56.6, 56.6),
}
#: The methods rerun for every placement (Cartesian level).
SWEEP_METHODS = ("dp", "kp-kalman", "kp-broyden", "kp-oracle")


def with_marker(config: Config, offset_mm: tuple[float, float, float]) -> Config:
    """``config`` with p2 at ``offset_mm`` in the tool frame (recorded in the raw table too)."""
    raw = {**config.raw, "markers": {"p2_offset_mm": list(offset_mm)}}
    return dataclasses.replace(config, markers=MarkersConfig(tuple(offset_mm)), raw=raw)


def sweep(config: Config, *, offsets: dict[str, tuple[float, float, float]] = OFFSETS_MM,
          methods: tuple[str, ...] = SWEEP_METHODS, progress: bool = False) -> list[dict[str, Any]]:
    """One row per (placement, method): pairing at start and goal, status and final errors.

    The runs go through the engine in lockstep (:func:`~bvs_theory.engine.batch.simulate_batch`, the last
    sample recorded: every column reads the end of the run).
    """
    jobs = [(name, method) for name in offsets for method in methods]
    configs = [with_marker(config, offsets[name]).with_controller(method=method) for name, method in jobs]
    results = simulate_batch(configs, progress=progress, record="final")
    rows = []
    for (name, method), cfg, res in zip(jobs, configs, results, strict=True):
        sc = cfg.scenario
        stats = pairing_along_path(cfg.rig(), [sc.initial_pose, sc.desired_pose], cfg.markers.p2_offset_m)
        s = res.summary()
        rows.append({
            "placement": name, "p2_offset_mm": offsets[name], "method": method, "status": res.status,
            "time_to_converge_s": res.time_to_converge_s,
            "dth1_drotX_start": float(stats.paired[0, 3]), "dth1_drotX_goal": float(stats.paired[1, 3]),
            "dth2_drotZ_start": float(stats.paired[0, 4]), "dth2_drotZ_goal": float(stats.paired[1, 4]),
            "sigma_min_goal": float(stats.sigma_min[1]),
            "max_feature_error": float(np.max(np.abs(res.e[-1]))) if res.e.size else float("nan"),
            "max_position_error_mm": float(np.max(np.abs(res.position_error_mm()[-1]))) if res.e.size
            else float("nan"),
            "line_direction_error_deg": s["final_line_direction_error_deg"],
            "message": res.message,
        })
    return rows


def _sign_flip(row: dict[str, Any]) -> str:
    flips = [k for k, a, b in (("th1/rotX", row["dth1_drotX_start"], row["dth1_drotX_goal"]),
                               ("th2/rotZ", row["dth2_drotZ_start"], row["dth2_drotZ_goal"])) if a * b < 0]
    return ", ".join(flips) if flips else "-"


def markdown(rows: list[dict[str, Any]], duration_s: float) -> str:
    """``marker_sweep.md``: the table, with the paper's bounds as the verdict."""
    out = ["# Marker placement sweep (paper_sim.toml, gains as shipped)", "",
           f"p2 80 mm from p1 along the given tool direction; {duration_s:g} s per run; Cartesian level. "
           "Sensitivities in deg/deg at the start -> goal; a sign flip means the sign S probed at the start is "
           "wrong at the goal. Verdict: converged within 1 px / 1 deg, 1 mm, line direction 1 deg.", "",
           "| p2 placement | method | d th1/d rotX | d th2/d rotZ | sign flip | sigma_min at goal | status | "
           "max feature err | max position err (mm) | line dir err (deg) | verdict |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ok = (r["status"] == "converged" and r["max_feature_error"] < 1 and r["max_position_error_mm"] < 1
              and r["line_direction_error_deg"] is not None and r["line_direction_error_deg"] < 1)
        line_err = r["line_direction_error_deg"]
        out.append(f"| {r['placement']} | {r['method']} | {r['dth1_drotX_start']:.3f} -> {r['dth1_drotX_goal']:.3f} | "
                   f"{r['dth2_drotZ_start']:.3f} -> {r['dth2_drotZ_goal']:.3f} | {_sign_flip(r)} | "
                   f"{r['sigma_min_goal']:.4f} | {r['status']} | {r['max_feature_error']:.2f} | "
                   f"{r['max_position_error_mm']:.2f} | {'-' if line_err is None else f'{line_err:.2f}'} | "
                   f"{'PASS' if ok else 'MISS'} |")
    return "\n".join(out) + "\n"


@figure_main
def main(out_dir: Path, cache: RunCache) -> list[Path]:
    """Run the sweep on the simulation scenario; write ``marker_sweep.md`` and ``.csv``."""
    config = cache.config("sim")
    offsets = OFFSETS_MM if not cache.quick else dict(list(OFFSETS_MM.items())[:2])
    rows = sweep(config, offsets=offsets)
    numeric = [k for k, v in rows[0].items() if isinstance(v, float | int) and not isinstance(v, bool)]
    columns: dict[str, Any] = {"placement_index": [list(offsets).index(r["placement"]) for r in rows],
                               "method_index": [SWEEP_METHODS.index(r["method"]) for r in rows],
                               "converged": [float(r["status"] == "converged") for r in rows]}
    columns.update({k: [np.nan if r[k] is None else r[k] for r in rows] for k in numeric})
    csv_path = write_csv(out_dir / "marker_sweep.csv", columns)
    md = out_dir / "marker_sweep.md"
    duration = config.scenario.duration_s if not cache.quick else QUICK_DURATION_S
    md.write_text(markdown(rows, duration) + "\nIndex keys: placements " +
                  ", ".join(f"{i} = {n}" for i, n in enumerate(offsets)) + "; methods " +
                  ", ".join(f"{i} = {m}" for i, m in enumerate(SWEEP_METHODS)) + ".\n")
    return [md, csv_path]


if __name__ == "__main__":
    sys.exit(figure_cli(main, __doc__.splitlines()[0]))

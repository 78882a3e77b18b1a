"""The accuracy table: every run's final errors beside the paper's numbers, with verdicts.

One row per run of :data:`bvs_theory.experiments.runs.RUNS` (simulation and experiment; DP
at the Cartesian and torque levels; KP with the Kalman, Broyden and oracle Jacobians):
status, time to converge, initial / desired / final features and poses, the final errors
(five feature errors, position X, Y, Z in mm, line-direction and full rotation error in
deg), the controller's cost per step, the paper's numbers (docs/theory/scenarios.md) where the paper has
them, and a verdict against the paper's headline bounds (:data:`BOUNDS`):

* image: the five controlled final errors within 1 px (u1, u2, v1) and 1 deg (th1, th2);
* position: every component of the final position error under 1 mm;
* line direction: final line-direction error under 1 deg.

The full rotation error includes the rotation about the marker line, which the cameras
cannot see and the controller does not command: it is reported, not judged. A run whose
status is not ``converged`` is shown with its status and message: it is a finding of the
reproduction, not an error of the toolkit.

Run alone: ``python -m bvs_theory.experiments.table_accuracy --out results/``.
"""

from __future__ import annotations

import csv
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bvs_theory.config import RobotConfig
from bvs_theory.engine.results import PAPER_BOUNDS, SimResult
from bvs_theory.experiments.fig11_feature_errors import feature_error_columns
from bvs_theory.experiments.fig12_pose_errors import final_errors
from bvs_theory.experiments.runs import RUNS, RunCache, figure_cli, figure_main
from bvs_theory.vision.features import FEATURE_NAMES, FEATURE_UNITS, SELECT5_NAMES

__all__ = ["STEM", "BOUNDS", "PAPER", "PAPER_NOTES", "Verdict", "verdict", "verdict_of_summary", "saved_number", "data",
           "markdown", "write_csv_table", "main"]

#: File stem of the Markdown table and its CSV.
STEM = "table_accuracy"
#: The paper's headline accuracy bounds.
BOUNDS: dict[str, float] = PAPER_BOUNDS
#: The paper's final errors (docs/theory/scenarios.md): (scenario, method) -> pose error (X, Y, Z mm; psi, theta,
#: phi deg, differences of xyz Euler angles as the paper prints them) and feature error
#: (u1, v1, th1, u2, v2, th2; px, deg), None where the paper gives none.
PAPER: dict[tuple[str, str], dict[str, tuple[float, ...] | None]] = {
    ("sim", "dp"): {"pose_error": (0.3, -0.7, -0.5, 0.0, 0.3, -0.1),
                    "feature_error": (-0.3, -0.1, 0.0, 0.7, 0.0, -0.1)},
    ("exp", "dp"): {"pose_error": (0.0, -0.1, -0.4, 0.1, 0.1, 0.0),
                    "feature_error": (-0.1, -0.3, 0.1, 0.4, -0.5, 0.0)},
    ("exp", "kp-kalman"): {"pose_error": (-0.5, 0.3, -0.4, 0.5, -0.2, 0.9), "feature_error": None},
}
#: Caveats on reading :data:`PAPER` beside this project's numbers.
PAPER_NOTES = (
    "The paper's pose errors are differences of xyz Euler angles; this project never subtracts Euler angles "
    "(theta* = 89.2 deg is next to the convention's singularity) and reports the line-direction and full "
    "rotation errors instead, so only the position columns compare one to one.",
    "Signs: the simulation's pose and feature errors are final - desired (checked against the §8 pose and "
    "feature table); the experiment's pose errors as quoted are desired - final: the §8 table gives "
    "final - desired = (0.5, -0.3, 0.4, -0.5, 0.2, -0.9) for KP and (0, -0.1, 0.4, -0.1, -0.1, 0) for DP, "
    "whose quoted error (0, -0.1, -0.4, 0.1, 0.1, 0) has every sign flipped except Y's (an inconsistency of "
    "the source). This project's errors are always final - desired.",
    "The paper's experiment feature error for DP is derived from its §8 table (final s - desired s); the paper "
    "gives no final features for KP. Its features come from its own (lost) camera extrinsics, so feature "
    "values differ from this project's; the errors and the bounds are what compare.",
    "The paper's simulation ran on a Puma560 (paper_sim.toml), its experiment on a Denso VS-6556, and so do "
    "these runs (paper_exp.toml: the specification's kinematics, joint limits and joint speeds; the Puma560 "
    "stand-in is paper_exp_puma.toml). The Denso's dynamics are estimated (solid links scaled to an assumed "
    "mass): `exp_dp_torque` is the torque-level law on that estimate, not the real arm's behaviour.",
)
_NAN6 = (float("nan"),) * 6


@dataclass(frozen=True)
class Verdict:
    """A run's final errors judged against :data:`BOUNDS`.

    Attributes
    ----------
    converged : bool
        ``status == "converged"``.
    image_ok, position_ok, line_direction_ok : bool or None
        Each bound met; None when the run has no samples.
    misses : tuple of str
        One entry per final error outside its bound, with the number (e.g. ``"u1 2 px"``).
    """

    converged: bool
    status: str
    image_ok: bool | None
    position_ok: bool | None
    line_direction_ok: bool | None
    misses: tuple[str, ...]

    @property
    def passed(self) -> bool:
        """Converged and every bound met."""
        return self.converged and bool(self.image_ok and self.position_ok and self.line_direction_ok)

    @property
    def text(self) -> str:
        """``PASS``, or what failed: the status (if not converged) and every missed bound."""
        if self.passed:
            return "PASS (all bounds met)"
        parts = [] if self.converged else [f"NOT CONVERGED ({self.status})"]
        parts.append("MISS: " + ", ".join(self.misses) if self.misses else "final errors within bounds")
        return "; ".join(parts)


def verdict(result: SimResult) -> Verdict:
    """Judge a run's final errors against :data:`BOUNDS` (see the module docstring)."""
    return verdict_of_summary(result.summary())


def verdict_of_summary(summary: Mapping[str, Any]) -> Verdict:
    """:func:`verdict` from a run's :meth:`~bvs_theory.engine.results.SimResult.summary` (e.g. read from its
    saved ``.json``): status, ``final_feature_error`` (5), ``final_position_error_mm`` (3) and
    ``final_line_direction_error_deg``."""
    status = summary["status"]
    converged = status == "converged"
    if summary.get("final_feature_error") is None:
        return Verdict(converged, status, None, None, None, ("no samples (the run stopped at start-up)",))
    misses = []
    for name, value in zip(SELECT5_NAMES, summary["final_feature_error"], strict=True):
        unit = "deg" if name.startswith("th") else "px"
        if not abs(saved_number(value)) <= BOUNDS[f"image_{unit}"]:
            misses.append(f"{name} {saved_number(value):.3g} {unit}")
    image_ok = not misses
    position_ok = True
    for axis, value in zip("XYZ", summary["final_position_error_mm"], strict=True):
        if not abs(saved_number(value)) < BOUNDS["position_mm"]:
            position_ok = False
            misses.append(f"{axis} {saved_number(value):.3g} mm")
    line = saved_number(summary["final_line_direction_error_deg"])
    line_ok = bool(abs(line) < BOUNDS["line_direction_deg"])
    if not line_ok:
        misses.append(f"line direction {line:.3g} deg")
    return Verdict(converged, status, image_ok, position_ok, line_ok, tuple(misses))


def saved_number(value: Any) -> float:
    """A saved number (None stands for NaN in the JSON files)."""
    return float("nan") if value is None else float(value)


def _spec(name: str, result: SimResult) -> tuple[str, str, str]:
    if name in RUNS:
        s = RUNS[name]
        return s.scenario, s.method, s.level
    return "?", str(result.metadata.get("method", "?")), str(result.metadata.get("level", "?"))


def _arm(result: SimResult) -> str:
    """The run's arm (``[robot] model`` of its configuration), "—" if the run carries no configuration."""
    config = result.metadata.get("config")
    if not config:
        return "—"
    return str(config.get("robot", {}).get("model", RobotConfig.model))


def _vec(a: Any, n: int = 6) -> tuple[float, ...]:
    arr = np.asarray(a, float).ravel()
    return tuple(float(x) for x in arr) if arr.size == n else (float("nan"),) * n


def data(results: Mapping[str, SimResult]) -> list[dict[str, Any]]:
    """One row per run (in the order given): every number of the table.

    Parameters
    ----------
    results : mapping of str to SimResult
        Runs keyed by run name (e.g. ``sim_dp``, ``exp_kp-kalman``, ``sim_dp_torque``).

    Returns
    -------
    list of dict
        Keys: ``run, arm, scenario, method, level, rate_hz, status, message, time_to_converge_s,
        duration_s, controller_us_per_step``; 6-vectors ``initial_s, desired_s, final_s,
        initial_pose, desired_pose, final_pose, final_s_err`` (s order, angles wrapped);
        ``final_e`` (5, in e order); ``final_position_err_mm`` (3), ``final_position_norm_mm``,
        ``final_line_direction_deg``, ``final_rotation_deg``; ``paper_pose_error``,
        ``paper_feature_error`` (6 or None); ``verdict`` (:class:`Verdict`).
    """
    rows = []
    for name, r in results.items():
        scenario, method, level = _spec(name, r)
        summ = r.summary()
        k = np.asarray(r.t_s).size
        fin = final_errors(r)
        ds = feature_error_columns(r)
        final_ds = tuple(float(ds[f"{n}_err_{u}"][-1]) if k else float("nan")
                         for n, u in zip(FEATURE_NAMES, FEATURE_UNITS, strict=True))
        paper = PAPER.get((scenario, method), {})
        rate = r.metadata.get("control_rate_hz", r.metadata.get("config", {}).get("controller", {}).get("rate_hz"))
        rows.append({
            "run": name, "arm": _arm(r), "scenario": scenario, "method": method, "level": level, "rate_hz": rate,
            "status": r.status, "message": r.message, "time_to_converge_s": r.time_to_converge_s,
            "duration_s": summ["duration_simulated_s"], "controller_us_per_step": summ["controller_us_per_step"],
            "initial_s": _vec(r.s_true[0]) if k else _NAN6, "desired_s": _vec(r.s_star),
            "final_s": _vec(r.s_true[-1]) if k else _NAN6,
            "initial_pose": _vec(r.pose_mm_deg[0]) if k else _NAN6, "desired_pose": _vec(r.desired_pose_mm_deg),
            "final_pose": _vec(r.pose_mm_deg[-1]) if k else _NAN6, "final_s_err": final_ds,
            "final_e": _vec(r.e[-1], 5) if k else (float("nan"),) * 5,
            "final_position_err_mm": tuple(fin[f"{a}_err_mm"] for a in "XYZ"),
            "final_position_norm_mm": fin["position_err_norm_mm"],
            "final_line_direction_deg": fin["line_direction_err_deg"], "final_rotation_deg": fin["rotation_err_deg"],
            "paper_pose_error": paper.get("pose_error"), "paper_feature_error": paper.get("feature_error"),
            "verdict": verdict(r),
        })
    return rows


def _f(x: Any, digits: int = 2) -> str:
    if x is None:
        return "—"
    if isinstance(x, tuple | list):
        return "(" + ", ".join(_f(v, digits) for v in x) + ")"
    x = float(x)
    return "nan" if not np.isfinite(x) else f"{x:.{digits}f}"


def _table(header: Sequence[str], body: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c).replace("|", "/") for c in row) + " |" for row in body]
    return lines


def markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    """The Markdown table (the module's "figure"): final errors and verdicts, the paper's numbers,
    features and poses, failed runs and controller cost."""
    b = BOUNDS
    out = ["# Accuracy of the reproduced runs (paper §8 beside)", "",
           f"Bounds (paper's headline claims): final image error within {b['image_px']:g} px / {b['image_deg']:g} deg "
           f"(the five controlled errors), position error under {b['position_mm']:g} mm per axis, line-direction "
           f"error under {b['line_direction_deg']:g} deg. Errors are final - desired; orientation errors are computed "
           "on rotation matrices. The full rotation error includes the rotation about the marker line, which is "
           "not observable and not controlled: reported, not judged.", "",
           "## Final errors and verdicts", ""]
    body = []
    for r in rows:
        e = r["final_e"]
        body.append([f"`{r['run']}`", r["arm"], r["level"], _f(r["rate_hz"], 0), f"**{r['status']}**",
                     _f(r["time_to_converge_s"]), *(_f(v) for v in e), *(_f(v) for v in r["final_position_err_mm"]),
                     _f(r["final_line_direction_deg"]), _f(r["final_rotation_deg"]),
                     _f(r["controller_us_per_step"], 1), r["verdict"].text])
    out += _table(["run", "arm", "level", "rate (Hz)", "status", "t converge (s)",
                   *(f"e {n} ({'deg' if n.startswith('th') else 'px'})" for n in SELECT5_NAMES),
                   "X err (mm)", "Y err (mm)", "Z err (mm)", "line dir err (deg)", "rotation err (deg)",
                   "controller (µs/step)", "verdict"], body)
    failed = [r for r in rows if r["status"] != "converged"]
    out += ["", "## Runs that did not converge", ""]
    if failed:
        out.append("These are findings of the reproduction (the toolkit ran them to their end), not errors:")
        out.append("")
        out += [f"- `{r['run']}`: **{r['status']}**: {r['message']}" for r in failed]
    else:
        out.append("None: every run converged.")
    out += ["", "## The paper's numbers (docs/theory/scenarios.md) beside this project's", ""]
    body = []
    for r in rows:
        if r["paper_pose_error"] is None and r["paper_feature_error"] is None:
            continue
        body.append([f"`{r['run']}`", _f(r["paper_pose_error"], 1), _f(r["final_position_err_mm"]),
                     f"{_f(r['final_line_direction_deg'])} / {_f(r['final_rotation_deg'])}",
                     _f(r["paper_feature_error"], 1), _f(r["final_s_err"])])
    out += _table(["run", "paper: pose error (mm, Euler deg)", "ours: position error (mm)",
                   "ours: line dir / rotation err (deg)", "paper: s - s* (u1, v1, th1, u2, v2, th2)",
                   "ours: s - s* (same order)"], body)
    out += ["", *(f"- {n}" for n in PAPER_NOTES)]
    out += ["", "## Controller cost per step (median wall time of the control law)", ""]
    body = []
    for scenario in dict.fromkeys(r["scenario"] for r in rows):
        cart = {r["method"]: r for r in rows if r["scenario"] == scenario and r["level"] == "cartesian"}
        dp = cart.get("dp", {}).get("controller_us_per_step")
        for m, r in cart.items():
            us = r["controller_us_per_step"]
            ratio = us / dp if us is not None and dp else None
            body.append([scenario, m, _f(us, 1), _f(ratio, 1)])
    out += _table(["scenario", "method (Cartesian)", "µs/step", "× DP"], body)
    out += ["", "## Initial, desired and final features and poses", "",
            "Features s = (u1, v1, th1, u2, v2, th2) in (px, px, deg, px, px, deg); poses (X, Y, Z, psi, theta, phi) "
            "in (mm, deg), R = Rx(psi) Ry(theta) Rz(phi), for display only.", ""]
    body = [[f"`{r['run']}`", _f(r["initial_s"], 1), _f(r["desired_s"], 1), _f(r["final_s"], 1),
             _f(r["initial_pose"], 1), _f(r["desired_pose"], 1), _f(r["final_pose"], 1)] for r in rows]
    out += _table(["run", "initial s", "s*", "final s", "initial pose", "desired pose", "final pose"], body)
    return "\n".join(out) + "\n"


def _csv_row(r: Mapping[str, Any]) -> dict[str, Any]:
    keys = ("run", "arm", "scenario", "method", "level", "rate_hz", "status", "message", "time_to_converge_s",
            "duration_s", "controller_us_per_step")
    row: dict[str, Any] = {k: r[k] for k in keys}
    s_cols = [f"{n}_{u}" for n, u in zip(FEATURE_NAMES, FEATURE_UNITS, strict=True)]
    pose_cols = ["X_mm", "Y_mm", "Z_mm", "psi_deg", "theta_deg", "phi_deg"]
    for key in ("initial_s", "desired_s", "final_s"):
        row.update({f"{key}_{c}": v for c, v in zip(s_cols, r[key], strict=True)})
    for key in ("initial_pose", "desired_pose", "final_pose"):
        row.update({f"{key}_{c}": v for c, v in zip(pose_cols, r[key], strict=True)})
    e_cols = [f"{n}_{'deg' if n.startswith('th') else 'px'}" for n in SELECT5_NAMES]
    row.update({f"final_e_{c}": v for c, v in zip(e_cols, r["final_e"], strict=True)})
    row.update({f"final_s_err_{c}": v for c, v in zip(s_cols, r["final_s_err"], strict=True)})
    row.update({f"final_{a}_err_mm": v for a, v in zip("XYZ", r["final_position_err_mm"], strict=True)})
    row.update({"final_position_norm_mm": r["final_position_norm_mm"],
                "final_line_direction_err_deg": r["final_line_direction_deg"],
                "final_rotation_err_deg": r["final_rotation_deg"]})
    for key, cols in (("paper_pose_error", pose_cols), ("paper_feature_error", s_cols)):
        vals = r[key] if r[key] is not None else (None,) * 6
        row.update({f"{key}_{c}": v for c, v in zip(cols, vals, strict=True)})
    v: Verdict = r["verdict"]
    row.update({"image_ok": v.image_ok, "position_ok": v.position_ok, "line_direction_ok": v.line_direction_ok,
                "passed": v.passed, "verdict": v.text})
    return row


def write_csv_table(path: Path, rows: Sequence[Mapping[str, Any]]) -> Path:
    """Write the table's rows as CSV (one row per run; empty cell = not available)."""
    flat = [_csv_row(r) for r in rows]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(flat[0]) if flat else ["run"])
        writer.writeheader()
        for row in flat:
            writer.writerow({k: "" if v is None else repr(v) if isinstance(v, float) else v for k, v in row.items()})
    return path


@figure_main
def main(out_dir: Path, cache: RunCache) -> list[Path]:
    """Run every run of :data:`RUNS` (through ``cache``) and write ``table_accuracy.md`` and ``.csv``."""
    rows = data({name: cache.get(name) for name in RUNS})
    md = out_dir / f"{STEM}.md"
    md.parent.mkdir(parents=True, exist_ok=True)
    md.write_text(markdown(rows), encoding="utf-8")
    return [md, write_csv_table(out_dir / f"{STEM}.csv", rows)]


if __name__ == "__main__":
    sys.exit(figure_cli(main, __doc__.splitlines()[0]))

"""Where the paper's theory breaks, with the evidence: ``findings.md`` and two figures.

Written by ``bvs reproduce`` beside the paper's figures:

* ``findings_pairing.png/.csv``: the true image Jacobian along the simulation's DP path
  (``sim_dp``): the paired rotation sensitivities d th1/d rotX and d th2/d rotZ (deg/deg) and
  the smallest singular value of the 5 x 5 Jacobian. "One feature per axis" (paper Figs. 7-8)
  needs the paired entries to dominate; at the paper's goal d th1/d rotX nearly vanishes.
* ``findings_lyapunov.png/.csv``: dV/dt along the experiment's torque-level DP run
  (``exp_dp_torque``): measured (finite differences of V), the exact expression and the
  paper's -dq^T Kd dq (eq. 34).
* ``findings_jacobian.png/.csv``: how far each KP estimate is from the true image Jacobian
  along its run (relative Frobenius error, in the mm/deg units the estimators work in).
* ``findings.json``: every number of ``findings.md`` as data (:func:`evidence`; read by the claims ledger).
* ``findings.md``: the numbers: the paper's printed features against the project's cameras
  (:func:`bvs_theory.vision.analysis.fit_paper_extrinsics`), the pairing at the start and the goal,
  why ``sim_dp_torque`` and ``sim_kp-broyden`` fail, how far V-dot is from the paper's, and
  why the fixed-tuned KP-Kalman did better with latency than without (:mod:`.kp_noise`).

Run alone: ``python -m bvs_theory.experiments.findings --out results/``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bvs_theory.config import ControllerConfig
from bvs_theory.core.files import write_text_atomic
from bvs_theory.core.geometry import pose_mm_deg_to_position_rotation
from bvs_theory.engine.batch import simulate
from bvs_theory.engine.results import SimResult, to_jsonable
from bvs_theory.experiments import kp_noise
from bvs_theory.experiments.runs import TORQUE_RATE_HZ, RunCache, figure_cli, figure_main, write_figure
from bvs_theory.vision.analysis import PAPER_SCENARIOS, fit_paper_extrinsics, pairing_along_path
from bvs_theory.vision.features import PER_MM_DEG, image_jacobian5

__all__ = ["TORQUE_GAIN_SCAN", "pairing_data", "lyapunov_data", "jacobian_error_data", "torque_gain_scan",
           "paper_consistency", "kp_noise_evidence", "standalone_parts", "evidence", "markdown", "write", "main"]

#: Torque-level Kp (N/px x 3, N m/deg x 2) tried on the simulation beside the shipped one, with
#: the simulated duration (s): weaker rotation gains against the wrist wind-up.
TORQUE_GAIN_SCAN: tuple[tuple[tuple[float, ...], float], ...] = (
    ((0.1, 0.1, 0.1, 0.2, 0.2), 20.0),
    ((0.2, 0.2, 0.2, 0.05, 0.05), 30.0),
)


def pairing_data(result: SimResult, rig, p2_offset_m: NDArray) -> dict[str, NDArray[np.float64]]:
    """Paired sensitivities (px/mm, deg/deg) and sigma_min of the true J5 along ``result``'s path."""
    stats = pairing_along_path(rig, result.pose_mm_deg, p2_offset_m)
    names = ("du1_dX_px_per_mm", "du2_dY_px_per_mm", "dv1_dZ_px_per_mm", "dth1_drotX_deg_per_deg",
             "dth2_drotZ_deg_per_deg")
    out = {"t_s": result.t_s}
    out.update({name: stats.paired[:, i] for i, name in enumerate(names)})
    out["th1_dominance"] = stats.dominance[:, 3]
    out["sigma_min"] = stats.sigma_min
    return out


def lyapunov_data(result: SimResult) -> dict[str, NDArray[np.float64]]:
    """V and the three dV/dt series of a torque-level run (units of V per s)."""
    return {"t_s": result.t_s, "V": result.V, "vdot_measured": result.vdot_measured,
            "vdot_theory": result.vdot_theory, "vdot_paper": result.vdot_paper}


def jacobian_error_data(cache: RunCache, scenario: str,
                        methods: tuple[str, ...] = ("kp-kalman", "kp-broyden")) -> dict[str, NDArray[np.float64]]:
    """Relative error ||J_hat - J|| / ||J|| (Frobenius, mm/deg units) of each KP estimate along its run."""
    cfg = cache.config(scenario)
    out: dict[str, NDArray[np.float64]] = {}
    for method in methods:
        r = cache.get(f"{scenario}_{method}")
        p, R = pose_mm_deg_to_position_rotation(r.pose_mm_deg)
        J = image_jacobian5(cfg.rig(), p, R, cfg.markers.p2_offset_m) * PER_MM_DEG
        out[f"{method}_t_s"] = r.t_s
        out[f"{method}_relative_error"] = (np.linalg.norm(r.J_hat - J, axis=(1, 2))
                                           / np.linalg.norm(J, axis=(1, 2)))
    return out


def torque_gain_scan(cache: RunCache) -> list[dict[str, Any]]:
    """The simulation's torque-level DP with the gains of :data:`TORQUE_GAIN_SCAN` (quick: 2 s runs)."""
    base = cache.config("sim").with_controller(level="torque", torque_rate_hz=TORQUE_RATE_HZ)
    rows = []
    for kp, duration in TORQUE_GAIN_SCAN:
        duration = min(duration, base.scenario.duration_s) if cache.quick else duration
        cfg = dataclasses.replace(base, scenario=dataclasses.replace(base.scenario, duration_s=duration))
        r = simulate(cfg.with_controller(torque_kp=kp))
        q6 = np.degrees(r.q[:, 5])
        rows.append({"torque_kp": kp, "duration_s": duration, "status": r.status, "message": r.message,
                     "final_e": r.e[-1].tolist(), "q6_min_deg": float(q6.min()), "q6_max_deg": float(q6.max())})
    return rows


def _jacobian_row_error(cache: RunCache, name: str) -> dict[str, Any]:
    """The estimated vs true th1 row of J at the end of a KP run."""
    r = cache.get(name)
    cfg = cache.config(name.split("_")[0])
    p, R = pose_mm_deg_to_position_rotation(r.pose_mm_deg[-1])
    J_true = image_jacobian5(cfg.rig(), p, R, cfg.markers.p2_offset_m)[0] * PER_MM_DEG
    return {"run": name, "status": r.status, "message": r.message, "th1_row_estimated": r.J_hat[-1, 3].tolist(),
            "th1_row_true": J_true[3].tolist(), "final_th1_error_deg": float(r.e[-1, 3])}


def paper_consistency() -> list[Any]:
    """:func:`~bvs_theory.vision.analysis.fit_paper_extrinsics` of each paper scenario and camera."""
    return [fit_paper_extrinsics(s, c) for s in PAPER_SCENARIOS for c in (1, 2)]


def kp_noise_evidence(quick: bool = False) -> dict[str, Any]:
    """:func:`.kp_noise.evidence` with the draws of :func:`evidence` (one when ``quick``)."""
    return kp_noise.evidence(draws=1 if quick else 3)


def standalone_parts(quick: bool = False) -> dict[str, Callable[[], Any]]:
    """The parts of :func:`evidence` that read no run of the cache, by key: each a call with no
    argument (they may be computed elsewhere, e.g. on other processes, and passed as ``parts``)."""
    return {"paper_consistency": paper_consistency,
            "torque_gain_scan": functools.partial(_torque_gain_scan_alone, quick),
            "kp_noise": functools.partial(kp_noise_evidence, quick)}


def _torque_gain_scan_alone(quick: bool) -> list[dict[str, Any]]:
    return torque_gain_scan(RunCache(quick=quick))


def evidence(cache: RunCache, parts: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Every number of ``findings.md``, computed from the runs in ``cache`` (pure).

    ``parts``: values of :func:`standalone_parts` computed already, by key (the others are computed here).
    """
    here: dict[str, Callable[[], Any]] = {"paper_consistency": paper_consistency,
                                          "torque_gain_scan": lambda: torque_gain_scan(cache),
                                          "kp_noise": lambda: kp_noise_evidence(cache.quick)}

    def part(key: str) -> Any:
        return parts[key] if parts is not None and key in parts else here[key]()

    sim = cache.config("sim")
    out: dict[str, Any] = {"paper_consistency": part("paper_consistency")}
    start, goal = sim.scenario.initial_pose, sim.scenario.desired_pose
    stats = pairing_along_path(sim.rig(), [start, goal], sim.markers.p2_offset_m)
    _, R_goal = pose_mm_deg_to_position_rotation(goal)
    line = R_goal @ (sim.markers.p2_offset_m / np.linalg.norm(sim.markers.p2_offset_m))
    out["pairing"] = {"dth1_drotX": stats.paired[:, 3].tolist(), "dth2_drotZ": stats.paired[:, 4].tolist(),
                      "sigma_min": stats.sigma_min.tolist(),
                      "goal_line_angle_to_world_x_deg": float(np.degrees(np.arccos(abs(line[0]))))}
    out["torque_gain_scan"] = part("torque_gain_scan")
    torque = cache.get("sim_dp_torque")
    robot_q6 = np.degrees(torque.q[:, 5])
    out["sim_dp_torque"] = {"status": torque.status, "message": torque.message,
                            "q6_start_deg": float(robot_q6[0]), "q6_end_deg": float(robot_q6[-1]),
                            "final_th1_error_deg": float(torque.e[-1, 3]) if torque.e.size else None,
                            "final_rotation_error_deg": float(torque.rotation_error_deg()[-1])}
    out["sim_kp_broyden"] = _jacobian_row_error(cache, "sim_kp-broyden")
    out["sim_kp_kalman"] = _jacobian_row_error(cache, "sim_kp-kalman")
    out["jacobian_error"] = {}
    for sc in ("sim", "exp"):
        data = jacobian_error_data(cache, sc)
        for method in ("kp-kalman", "kp-broyden"):
            err = data[f"{method}_relative_error"]
            finite = err[np.isfinite(err)]
            out["jacobian_error"][f"{sc}_{method}"] = {"status": cache.get(f"{sc}_{method}").status,
                                                       "start": float(finite[0]), "end": float(finite[-1]),
                                                       "max": float(finite.max())}
    out["kp_noise"] = part("kp_noise")
    lyap = cache.get("exp_dp_torque")
    inner = slice(5, -5)  # central differences need neighbours; before the first frame e is undefined
    series = np.stack([lyap.vdot_measured[inner], lyap.vdot_theory[inner], lyap.vdot_paper[inner]])
    measured, theory, paper = series[:, np.all(np.isfinite(series), axis=0)]
    out["lyapunov"] = {"run": "exp_dp_torque", "arm": cache.config("exp").robot.model, "samples": int(measured.size),
                       "fraction_vdot_positive": float(np.mean(measured > 0)),
                       "max_vdot_measured": float(np.max(measured)),
                       "max_abs_measured_minus_theory": float(np.max(np.abs(measured - theory))),
                       "max_abs_measured_minus_paper": float(np.max(np.abs(measured - paper))),
                       "max_abs_measured": float(np.max(np.abs(measured)))}
    return out


def markdown(ev: dict[str, Any], kalman_r: float = ControllerConfig.kalman_r) -> str:
    """``findings.md`` from :func:`evidence` (``kalman_r``: the fixed KP-Kalman's r, for section 6)."""
    lines = ["# Findings: where the paper's argument holds and where it breaks", ""]
    lines += ["## 1. The paper's printed features against the project's cameras", "",
              "Least-squares fit of each camera's optical centre to the printed (u, v) at the two poses of "
              "a scenario (intrinsics and tilts as printed):", "",
              "| scenario | camera | consistent | reason | fitted centre (mm) |", "|---|---|---|---|---|"]
    for f in ev["paper_consistency"]:
        centre = ", ".join(f"{x:.0f}" for x in f.position_mm) if f.consistent else "-"
        lines.append(f"| {f.scenario} | {f.camera} | {'yes' if f.consistent else '**no**'} | {f.reason} | "
                     f"{centre} |")
    p = ev["pairing"]
    lines += ["", "## 2. One feature per axis collapses at the simulation's goal", "",
              f"At the desired pose the marker line is {p['goal_line_angle_to_world_x_deg']:.2f} deg from world "
              f"x, so rotation about world x hardly moves th1: d th1/d rotX = {p['dth1_drotX'][0]:.3f} deg/deg "
              f"at the start and {p['dth1_drotX'][1]:.4f} at the goal; the smallest singular value of the "
              f"5 x 5 image Jacobian falls from {p['sigma_min'][0]:.3f} to {p['sigma_min'][1]:.4f} "
              "(see findings_pairing.png).", ""]
    t = ev["sim_dp_torque"]
    lines += ["## 3. Why the torque-level DP fails on the simulation", "",
              f"Status **{t['status']}**: {t['message']}. The wrist roll q6 went from {t['q6_start_deg']:.1f} "
              f"to {t['q6_end_deg']:.1f} deg: near the goal the rot X moment of J5^T Kp S e acts about "
              "an axis nearly parallel to the marker line, which the cameras cannot see, so the th1 error "
              f"(still {t['final_th1_error_deg']:.1f} deg) keeps winding the wrist until the joint limit "
              f"(full rotation error {t['final_rotation_error_deg']:.0f} deg). Other gains (Kp in N/px x 3, "
              "N m/deg x 2):", "", "| Kp | simulated (s) | status | final e (px, px, px, deg, deg) | q6 range (deg) |",
              "|---|---|---|---|---|"]
    for g in ev["torque_gain_scan"]:
        e = ", ".join(f"{x:.2f}" for x in g["final_e"])
        lines.append(f"| {g['torque_kp']} | {g['duration_s']:g} | {g['status']} | ({e}) | "
                     f"{g['q6_min_deg']:.0f} to {g['q6_max_deg']:.0f} |")
    lines += ["", "A rotation gain of 0.05 N m/deg keeps the wrist inside its limits within the time shown but "
              "leaves the angle errors above the paper's 1 deg; with the shipped 0.2 N m/deg the wrist winds "
              "into its limit whatever the translation gain above.", ""]
    fmt = lambda row: "(" + ", ".join(f"{x:.3f}" for x in row) + ")"  # noqa: E731
    lines += ["## 4. The estimated Jacobians at the end of the simulation", "",
              "The th1 row of the estimate each KP law used last, against the true row at the same pose "
              "(columns X, Y, Z in deg/mm, rot X, rot Z in deg/deg):", "",
              "| run | status | final th1 error (deg) | estimated th1 row | true th1 row | largest error |",
              "|---|---|---|---|---|---|"]
    for key in ("sim_kp_broyden", "sim_kp_kalman"):
        b = ev[key]
        err = np.abs(np.subtract(b["th1_row_estimated"], b["th1_row_true"]))
        lines.append(f"| `{b['run']}` | {b['status']} | {b['final_th1_error_deg']:.2f} | "
                     f"{fmt(b['th1_row_estimated'])} | {fmt(b['th1_row_true'])} | {err.max():.3f} |")
    lines.append("")
    lines += ["How far the KP estimates are from the true image Jacobian along their runs (relative "
              "Frobenius error, mm/deg units; findings_jacobian.png): the probed start is close, the online "
              "estimates then drift away from the truth, and the loops converge anyway where they converge. "
              "(A synthetic check, not a proof of the cause, `tests/test_controllers.py::"
              "test_estimates_drift_without_excitation`: from the exact J, 150 nearly parallel moves with "
              "0.42 px noise per feature change leave the same Kalman filter accurate along the moves (< 20 % "
              "error over 20 seeds) and more than 20 % off across them.)", "",
              "| run | status | error at start | at end | max |", "|---|---|---|---|---|"]
    for name, j in ev["jacobian_error"].items():
        lines.append(f"| `{name}` | {j['status']} | {j['start']:.3f} | {j['end']:.3f} | {j['max']:.3f} |")
    lines.append("")
    ly = ev["lyapunov"]
    lines += ["## 5. The Lyapunov step (paper eq. 34)", "",
              f"Along `{ly['run']}` ({ly['samples']} samples) the measured dV/dt is positive in "
              f"{100 * ly['fraction_vdot_positive']:.1f} % of the samples (max {ly['max_vdot_measured']:.3g}), "
              "although the paper's -dq^T Kd dq is never positive. It matches the exact expression "
              f"(max |difference| {ly['max_abs_measured_minus_theory']:.3g}) and not the paper's (max "
              f"|difference| {ly['max_abs_measured_minus_paper']:.3g}, against max |dV/dt| "
              f"{ly['max_abs_measured']:.3g}); see findings_lyapunov.png. The run is on the "
              f"{ly['arm']} model; the Denso VS-6556's dynamics are estimated (the identity checked here holds "
              "for any rigid-body model, the numbers are not the real arm's).", ""]
    if "kp_noise" in ev:
        lines += kp_noise.markdown_lines(ev["kp_noise"], kalman_r)
    return "\n".join(lines)


def write(out_dir: Path, cache: RunCache, parts: Mapping[str, Any] | None = None) -> list[Path]:
    """Write ``findings.md``, ``findings.json`` and the figures (PNG + CSV) into ``out_dir``; return the paths.

    ``parts``: as in :func:`evidence`.
    """
    from bvs_theory import plots

    out_dir = Path(out_dir)
    sim = cache.config("sim")
    pairing = pairing_data(cache.get("sim_dp"), sim.rig(), sim.markers.p2_offset_m)
    lyap = lyapunov_data(cache.get("exp_dp_torque"))
    jac = {f"{sc}_{k}": v for sc in ("sim", "exp") for k, v in jacobian_error_data(cache, sc).items()}
    paths = [*write_figure(out_dir, "findings_pairing", pairing, plots.plot_pairing(pairing)),
             *write_figure(out_dir, "findings_lyapunov", lyap, plots.plot_vdot(lyap)),
             *write_figure(out_dir, "findings_jacobian", jac, plots.plot_jacobian_error(jac))]
    ev = evidence(cache, parts)
    md = write_text_atomic(out_dir / "findings.md", markdown(ev))
    saved = {**ev, "paper_consistency": [dataclasses.asdict(f) for f in ev["paper_consistency"]]}
    js = write_text_atomic(out_dir / "findings.json", json.dumps(to_jsonable(saved), indent=2) + "\n")
    return [*paths, md, js]


@figure_main
def main(out_dir: Path, cache: RunCache) -> list[Path]:
    """Write ``findings.md`` and the two figures (PNG + CSV) into ``out_dir``; return the paths."""
    return write(out_dir, cache)


if __name__ == "__main__":
    sys.exit(figure_cli(main, __doc__.splitlines()[0]))

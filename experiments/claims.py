"""The claims ledger: every claim of the paper, its verdict and its evidence (``claims.md`` / ``.json``).

Each row (:class:`bvs_theory.prove.claims.Claim`) is computed from what the toolkit wrote into a
results directory (the ``--out`` of ``bvs reproduce``, default ``results``), never typed in:

* ``proofs/proofs.json``: ``bvs prove``'s results (``bvs reproduce`` writes them; or
  ``bvs prove --out DIR/proofs``); the rows ``P1``..``P4``, ``lyapunov`` and ``pairing`` take
  the prover's verdict (proved -> holds, proved under a condition -> holds under a condition,
  refuted -> fails, inconclusive -> open);
* ``runs/<name>.json``: the reproduce runs (status and final errors, judged against the paper's
  bounds by :func:`bvs_theory.experiments.table_accuracy.verdict_of_summary`);
* ``findings.json``: the paper's printed numbers against the toolkit's cameras, and dV/dt measured;
* ``fig07_feature_tracks.csv`` / ``fig08_feature_tracks.csv``: the single-axis feature tracks;
* ``sweeps/<name>/results.parquet`` (or ``results.csv``), the shipped sweeps of ``bvs sweep``
  (``bvs reproduce --sweeps``): success rates per method and level with 95 % Wilson intervals,
  ``invalid_setup`` rows left out and counted; the verdict by :func:`bvs_theory.prove.claims.sweep_verdict`
  (holds; holds under a condition found on the even draws and confirmed on the odd ones, the
  certificate or one threshold on one drawn value, for >= 100 runs all successful; else fails);
* the row ``certified-region``: ``bvs prove certificate``'s verdict (proof id ``certificate``), and
  every sweep's certified DP draws against docs/theory/certificate.md's prediction
  (:func:`bvs_theory.sweep.maps.certificate_check`: no law failure; arm failures counted apart).

Evidence that is missing (or runs shortened by ``--quick``) makes the row ``open`` with the
command that would produce it. Run alone: ``python -m bvs_theory.experiments.claims --results DIR``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bvs_theory.core.version import provenance
from bvs_theory.experiments.fig07_08_feature_tracks import PAIRED, dominance
from bvs_theory.experiments.runs import read_csv
from bvs_theory.experiments.table_accuracy import saved_number, verdict_of_summary
from bvs_theory.prove.claims import (
    CONDITIONAL,
    FAILS,
    HOLDS,
    NOT_REPRODUCIBLE,
    OPEN,
    Claim,
    SuccessRate,
    markdown,
    read_sweep,
    success_rates,
    sweep_verdict,
    to_json,
    verdict_of_proof,
)
from bvs_theory.sweep.maps import (
    TUNED_METHODS,
    TUNING_KEY,
    certificate_check,
    proof_check,
    rated,
    row_budgets,
    split_tunings,
    success_vs,
)
from bvs_theory.vision.analysis import printed_error_checks

__all__ = ["STEM", "SWEEP_NAMES", "Evidence", "load_evidence", "ledger", "write", "main"]

#: File stem of the ledger (``claims.md``, ``claims.json``).
STEM = "claims"
#: The shipped sweeps of ``bvs sweep`` (``experiments/sweeps/<name>.toml``), stored by
#: ``bvs reproduce --sweeps`` in ``<results>/sweeps/<name>/results.parquet``.
SWEEP_NAMES = ("calibration", "basin", "sensing", "markers", "gains", "certified", "proved")
_SCENARIO_NAMES = {"sim": "simulation", "exp": "experiment"}


@dataclass(frozen=True)
class Evidence:
    """Everything the ledger reads, as loaded from a results directory (absent pieces empty or None).

    Attributes
    ----------
    results_dir : Path
    proofs : mapping of proof id to dict
        ``bvs prove``'s JSON results by id.
    runs : mapping of run name to dict
        The saved ``runs/<name>.json`` (keys ``status``, ``message``, ``summary``, ``metadata``).
    findings : dict or None
        ``findings.json``.
    tracks : mapping of str to ndarray, or None
        The columns of ``fig07_feature_tracks.csv`` and ``fig08_feature_tracks.csv``.
    sweeps : mapping of sweep name to list of dict
        Rows of each sweep found (``run_id``, ``method``, ``level``, ``status``, ``success``, ...).
    starts : mapping of scenario to dict
        ``start_proofs.json``: the start certificate of each shipped start (empty if absent).
    robust : list of dict
        ``robust_proofs.json``: the robust cores (and start certificates) of the calibration family.
    """

    results_dir: Path
    proofs: Mapping[str, Mapping[str, Any]]
    runs: Mapping[str, Mapping[str, Any]]
    findings: Mapping[str, Any] | None
    tracks: Mapping[str, np.ndarray] | None
    sweeps: Mapping[str, Sequence[Mapping[str, Any]]]
    starts: Mapping[str, Mapping[str, Any]] = dataclasses.field(default_factory=dict)
    robust: Sequence[Mapping[str, Any]] = ()

    @property
    def quick(self) -> bool:
        """Whether the runs were shortened (``bvs reproduce --quick``): then they are no evidence."""
        return any(bool(r.get("metadata", {}).get("quick")) for r in self.runs.values())


def load_evidence(results_dir: Path) -> Evidence:
    """Read every output the ledger uses from ``results_dir`` (what is absent stays empty)."""
    from bvs_theory.proofs.run_all import RESULTS_JSON, load_results_json

    d = Path(results_dir)
    proofs_file = d / "proofs" / RESULTS_JSON
    proofs = {p["id"]: p for p in load_results_json(proofs_file)} if proofs_file.is_file() else {}
    runs = {p.stem: json.loads(p.read_text()) for p in sorted((d / "runs").glob("*.json"))}

    def optional_json(name: str, default: Any) -> Any:
        return json.loads((d / name).read_text()) if (d / name).is_file() else default

    findings = optional_json("findings.json", None)
    track_files = [d / "fig07_feature_tracks.csv", d / "fig08_feature_tracks.csv"]
    tracks = ({k: v for f in track_files for k, v in read_csv(f).items()}
              if all(f.is_file() for f in track_files) else None)
    sweeps = {name: _split_tunings(rows) for name in SWEEP_NAMES
              if (rows := read_sweep(d / "sweeps" / name)) is not None}
    starts = optional_json("start_proofs.json", {})
    robust = optional_json("robust_proofs.json", [])
    return Evidence(results_dir=d, proofs=proofs, runs=runs, findings=findings, tracks=tracks, sweeps=sweeps,
                    starts=starts, robust=robust)


def _split_tunings(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows with the KP laws' fixed tuning as methods of their own (:func:`~bvs_theory.sweep.maps.split_tunings`)."""
    if not rows or TUNING_KEY not in rows[0]:
        return rows
    import pandas as pd

    return split_tunings(pd.DataFrame(rows)).to_dict("records")


# --- evidence in words --------------------------------------------------------------------------

def _run_text(name: str, run: Mapping[str, Any]) -> str:
    """``sim_dp converged 6.8 s; e max 0.41 px / 0.16 deg, position 0.45 mm, line 0.16 deg``."""
    s = run["summary"]
    ttc = s.get("time_to_converge_s")
    status = s["status"] + (f" {ttc:.1f} s" if ttc is not None and s["status"] == "converged" else
                            f" at {saved_number(s.get('duration_simulated_s')):.1f} s")
    e = s.get("final_feature_error")
    if e is None:
        return f"{name} {status}"
    e = np.abs(np.array([saved_number(x) for x in e]))
    pos = np.max(np.abs([saved_number(x) for x in s["final_position_error_mm"]]))
    return (f"{name} {status}; e max {e[:3].max():.2f} px / {e[3:].max():.2f} deg, position {pos:.2f} mm, "
            f"line {saved_number(s['final_line_direction_error_deg']):.2f} deg")


def _robot(ev: Evidence, name: str) -> str:
    return str(ev.runs[name].get("metadata", {}).get("config", {}).get("robot", {}).get("model", "?"))


# --- the rows -------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Spec:
    id: str
    claim: str
    where: str


def _open(spec: _Spec, missing: str, command: str, alternative: str = "") -> Claim:
    also = f" (or `{alternative}`)" if alternative else ""
    return Claim(id=spec.id, claim=spec.claim, where=spec.where, verdict=OPEN, condition=None,
                 evidence=f"not produced yet: {missing}; run `{command}`{also}", command=command)


def _need_runs(ev: Evidence, spec: _Spec, names: Sequence[str]) -> Claim | None:
    """``open`` when a run is missing or the runs are quick; None when they are usable."""
    command = f"bvs reproduce --out {ev.results_dir}"
    missing = [n for n in names if n not in ev.runs]
    if missing:
        return _open(spec, f"runs {', '.join(missing)} in {ev.results_dir / 'runs'}", command)
    if ev.quick:
        return _open(spec, f"the runs in {ev.results_dir / 'runs'} are --quick (capped at a few seconds), "
                           "not the paper's runs", command)
    return None


def _proof_row(ev: Evidence, spec: _Spec, extra: Callable[[Mapping[str, Any]], str] | None = None) -> Claim:
    """The row of a claim ``bvs prove`` decides (``spec.id`` is the proof id; the claim and where are the
    proof's own once it ran)."""
    proof_id = spec.id
    command = f"bvs prove {proof_id} --out {ev.results_dir / 'proofs'}"
    proof = ev.proofs.get(proof_id)
    if proof is None:
        return _open(spec, f"bvs prove's result for {proof_id} ({ev.results_dir / 'proofs' / 'proofs.json'})",
                     command)
    verdict = verdict_of_proof(proof)
    ce = proof.get("counterexample")
    parts = [f"bvs prove {proof_id}: {proof['verdict']}"]
    if ce and ce.get("text"):
        parts.append(f"counterexample to the unconditional claim: {ce['text']}")
    if extra is not None:
        parts.append(extra(proof))
    notebook = ev.results_dir / "proofs" / f"{proof_id}.ipynb"
    parts.append(f"derivation: proofs/{proof_id}.md" + (f", notebook proofs/{notebook.name}" if notebook.is_file()
                                                         else f" (executed notebook: {command})"))
    return Claim(id=proof_id, claim=proof["claim"], where=proof.get("paper_equation") or spec.where, verdict=verdict,
                 condition=proof.get("condition") if verdict == CONDITIONAL else None,
                 evidence="; ".join(p for p in parts if p), command=command)


def _metrics(proof: Mapping[str, Any], *prefixes: str, fmt: str = ".3g") -> str:
    """``name = value`` of the proof's metrics whose name starts with one of ``prefixes``."""
    found = [(k, v) for k, v in proof.get("metrics", {}).items() if k.startswith(prefixes) and v is not None]
    return "; ".join(f"{k} = {v:{fmt}}" for k, v in found)


def _p3_tilt(ev: Evidence) -> Claim:
    spec = _Spec("P3-tilt", "P3 holds for camera-1 tilts 0 <= psi1 <= 20 deg, by the small-tilt approximation",
                 "Property 3, eqs. 16-19")
    proof = ev.proofs.get("P3")
    command = f"bvs prove P3 --out {ev.results_dir / 'proofs'}"
    metrics = (proof or {}).get("metrics", {})
    crit_key = next((k for k in metrics if k.startswith("critical |psi1|")), None)
    err_a = next((v for k, v in metrics.items() if k.startswith("eq. 19a max |relative error|, 0 <= psi1")), None)
    err_b = next((v for k, v in metrics.items() if k.startswith("eq. 19b")), None)
    if proof is None or crit_key is None or err_a is None:
        return _open(spec, "bvs prove's P3 result with its metrics", command)
    crit = float(metrics[crit_key])
    exact = verdict_of_proof(proof)
    evidence = (f"bvs prove P3 ({proof['verdict']}): inside the paper's image the exact condition Y_w > y_1 holds "
                f"for |psi1| < {crit:.1f} deg, so the 20 deg limit is not what makes P3 hold; the approximation "
                f"itself is off by up to {100 * err_a:.1f} % (eq. 19a)"
                + (f" and {100 * err_b:.1f} % (eq. 19b, cos psi1 = 1)" if err_b is not None else "")
                + " over 0-20 deg; derivation proofs/P3.md")
    verdict = HOLDS if exact in (HOLDS, CONDITIONAL) and crit >= 20.0 else FAILS
    return Claim(id=spec.id, claim=spec.claim, where=spec.where, verdict=verdict, condition=None,
                 evidence=evidence, command=command)


def _pairing(ev: Evidence) -> Claim:
    def extra(_: Mapping[str, Any]) -> str:
        parts = []
        if ev.tracks is not None:
            dom = dominance(dict(ev.tracks))
            weak = [f"{PAIRED[m]} for {m} {d:.2f}" for m, d in dom.items() if d < 1]
            parts.append("Figs. 7-8 tracks from the simulation's start (fig07/fig08_feature_tracks.csv): dominance "
                         "(paired range / largest other range) " + ", ".join(f"{m} {d:.2f}" for m, d in dom.items())
                         + (f"; below 1: {', '.join(weak)}" if weak else ""))
        if "markers" in ev.sweeps:  # where p2 sits decides the pairing (marker_sweep.md has five placements)
            parts.append("markers sweep (p2 over the sphere of tool directions): "
                         + "; ".join(r.text for r in success_rates(ev.sweeps["markers"])))
        return "; ".join(parts)
    return _proof_row(ev, _Spec("pairing", "one feature per axis: each of u1, u2, v1, th1, th2 moves with its own "
                                           "axis only (the image Jacobian is diagonal)", "Figs. 7-8"), extra)


def _reaches_goal(ev: Evidence, scenario: str) -> Claim:
    name = _SCENARIO_NAMES[scenario]
    spec = _Spec(f"{scenario}-dp", f"the decoupled controller (DP) brings the tool to the goal in the {name}",
                 "§Simulation, Figs. 11-13" if scenario == "sim" else "§Experiment, Figs. 15-20")
    cart, torque = f"{scenario}_dp", f"{scenario}_dp_torque"
    if (pending := _need_runs(ev, spec, [cart, torque])) is not None:
        return pending
    ok = {n: ev.runs[n]["summary"]["status"] == "converged" for n in (cart, torque)}
    evidence = (f"{_run_text(cart, ev.runs[cart])} (Cartesian level); {_run_text(torque, ev.runs[torque])} "
                f"(torque law eq. 28, 1 kHz); arm: {_robot(ev, cart)}; files runs/{cart}.json, runs/{torque}.json"
                + _start_text(ev, scenario))
    if all(ok.values()):
        verdict, condition = HOLDS, None
    elif ok[cart] or ok[torque]:
        good, bad = (cart, torque) if ok[cart] else (torque, cart)
        verdict = CONDITIONAL
        condition = (f"at the {'Cartesian' if good == cart else 'torque'} level only "
                     f"({bad}: {ev.runs[bad]['summary']['status']})")
    else:
        verdict, condition = FAILS, None
    return Claim(id=spec.id, claim=spec.claim, where=spec.where, verdict=verdict, condition=condition,
                 evidence=evidence, command=f"bvs reproduce --out {ev.results_dir}")


def _start_text(ev: Evidence, scenario: str) -> str:
    """The start certificate of a shipped start in words ("" without ``start_proofs.json``)."""
    r = ev.starts.get(scenario)
    metrics = ev.proofs.get("certificate", {}).get("metrics", {})
    if r is None and scenario == "exp" and "paper_exp.toml shipped start: proved (1 = yes)" in metrics:
        proved = metrics["paper_exp.toml shipped start: proved (1 = yes)"] == 1
        if not proved:
            return "; trajectory certificate of the shipped start (bvs prove certificate): not proved"
        return ("; trajectory certificate of the shipped start (the point start, the configured rig; ideal Cartesian "
                "loop, no noise, no joint limits; bvs prove certificate): proved, it reaches the verified core (c* "
                f"{metrics.get('paper_exp.toml, verified: level c* (tolerances)', float('nan')):.4g}) within "
                f"{metrics.get('paper_exp.toml shipped start: landing tick', float('nan')):.0f} ticks")
    if r is None:
        return ""
    box = f"the point start +- {r['box_mm']:g} mm / {r['box_deg']:g} deg"
    rigs = ("the configured rig" if not any(np.any(np.asarray(v) > 0) for v in r["uncertainty"].values())
            else "every rig within " + ", ".join(f"{k} {v}" for k, v in r["uncertainty"].items()))
    if r["proved"]:
        return (f"; trajectory certificate of the shipped start ({box}, {rigs}; ideal Cartesian loop, no noise, no "
                f"joint limits): proved, it reaches the verified core (c* {r['core_level']:.4g}) within "
                f"{r['landing_tick']} ticks (start_proofs.json)")
    return (f"; trajectory certificate of the shipped start ({box}, {rigs}): not proved: {r['reason']} "
            "(start_proofs.json)")


def _runs_against_bounds(ev: Evidence, spec: _Spec, required: Sequence[str], optional: Sequence[str]) -> Claim:
    """holds: every run meets the bounds; under a condition: the required ones do; fails: one required misses."""
    present = [n for n in optional if n in ev.runs]
    if (pending := _need_runs(ev, spec, required)) is not None:
        return pending
    verdicts = {n: verdict_of_summary(ev.runs[n]["summary"]) for n in [*required, *present]}
    failed = [n for n, v in verdicts.items() if not v.passed]
    evidence = "; ".join(f"{_run_text(n, ev.runs[n])}: {verdicts[n].text}" for n in verdicts)
    if not failed:
        verdict, condition = HOLDS, None
    elif not set(failed) & set(required):
        verdict = CONDITIONAL
        condition = f"met by {', '.join(n for n in verdicts if n not in failed)}; missed by {', '.join(failed)}"
    else:
        verdict, condition = FAILS, None
    return Claim(id=spec.id, claim=spec.claim, where=spec.where, verdict=verdict, condition=condition,
                 evidence=evidence + " (table_accuracy.md)", command=f"bvs reproduce --out {ev.results_dir}")


def _dp_vs_kp(ev: Evidence) -> Claim:
    spec = _Spec("dp-vs-kp", "DP is as accurate as the image-Jacobian method (KP)", "§Experiment, Figs. 15-19")
    pairs = [("exp_dp", "exp_kp-kalman"), ("exp_dp", "exp_kp-broyden"), ("sim_dp", "sim_kp-kalman"),
             ("sim_dp", "sim_kp-broyden")]
    if (pending := _need_runs(ev, spec, ["exp_dp", "exp_kp-kalman"])) is not None:
        return pending
    pairs = [(a, b) for a, b in pairs if a in ev.runs and b in ev.runs]
    parts, worse = [], []
    for dp, kp in pairs:
        vd, vk = (verdict_of_summary(ev.runs[n]["summary"]) for n in (dp, kp))
        parts.append(f"{dp} {'meets' if vd.passed else 'misses'} the bounds, {kp} "
                     f"{'meets' if vk.passed else 'misses'} them")
        if vk.passed and not vd.passed:
            worse.append(kp)
    evidence = "; ".join(parts) + f". Final errors: {_run_text('exp_dp', ev.runs['exp_dp'])}; " \
                                  f"{_run_text('exp_kp-kalman', ev.runs['exp_kp-kalman'])} (table_accuracy.md)"
    verdict = FAILS if "exp_kp-kalman" in worse else CONDITIONAL if worse else HOLDS
    condition = f"not against {', '.join(worse)}" if verdict == CONDITIONAL else None
    sensing = ev.sweeps.get("sensing") or []
    if sensing and "sensing.pixel_noise_px" in sensing[0]:
        rates, worse_from = _noise_rates(sensing)
        evidence += ". Under noise and latency (the sensing sweep): " + rates
        if worse_from is not None and verdict != FAILS:
            verdict = CONDITIONAL
            condition = "; ".join(filter(None, [condition, f"pixel noise below {worse_from:g} px (from there DP's "
                                                             "success interval lies below a noise-aware KP law's)"]))
    return Claim(id=spec.id, claim=spec.claim, where=spec.where, verdict=verdict, condition=condition,
                 evidence=evidence, command=f"bvs reproduce --out {ev.results_dir}")


def _noise_rates(rows: Sequence[Mapping[str, Any]]) -> tuple[str, float | None]:
    """Per pixel noise of a sensing sweep: each method's success (95 % Wilson interval), the best first;
    and the smallest noise at which DP's interval lies wholly below that of an estimating KP law of the
    noise-aware tuning (None if nowhere)."""
    import pandas as pd

    parts, worse_from = [], None
    for noise, g in success_vs(pd.DataFrame(rows), "sensing.pixel_noise_px").groupby("bin", sort=True):
        ranked = g.sort_values(["rate", "wilson_lo"], ascending=False)
        parts.append(f"{noise:g} px: " + ", ".join(f"{r.method} {r.successes}/{r.n} ({100 * r.wilson_lo:.0f}-"
                                                    f"{100 * r.wilson_hi:.0f} %)" for r in ranked.itertuples()))
        dp, kp = g[g["method"] == "dp"], g[g["method"].isin(TUNED_METHODS)]
        if worse_from is None and len(dp) and len(kp) and float(dp["wilson_hi"].max()) < float(kp["wilson_lo"].max()):
            worse_from = float(noise)
    text = "; ".join(parts) + " (KP laws noise-aware unless marked fixed; sweeps/sensing/summary.md has latency)"
    return text, worse_from


def _no_jacobian(ev: Evidence) -> Claim:
    spec = _Spec("no-jacobian", "DP needs no image Jacobian, no estimate of it and no inverse, and so costs less "
                                "per control step", "Abstract; §Experiment")
    names = ["sim_dp", "exp_dp", "exp_kp-kalman", "exp_kp-broyden", "exp_kp-oracle"]
    if (pending := _need_runs(ev, spec, names)) is not None:
        return pending
    cost = {n: saved_number(ev.runs[n]["summary"].get("controller_us_per_step")) for n in names}
    converged = [n for n in ("sim_dp", "exp_dp") if ev.runs[n]["summary"]["status"] == "converged"]
    ratios = {n: cost[n] / cost["exp_dp"] for n in names[2:]}
    cheaper = all(r > 1 for r in ratios.values())
    evidence = (f"DP converged without a Jacobian in {', '.join(converged) or 'no run'} (it probes the signs S "
                f"only); median cost of the law per step (exp runs): DP {cost['exp_dp']:.0f} us, "
                + ", ".join(f"{n.split('_')[1]} {cost[n]:.0f} us (x{ratios[n]:.1f})" for n in names[2:])
                + "; runs/*.json, table_accuracy.md")
    verdict = (HOLDS if len(converged) == 2 and cheaper else CONDITIONAL if converged and cheaper else FAILS)
    condition = f"converged only in {converged[0]}" if verdict == CONDITIONAL else None
    return Claim(id=spec.id, claim=spec.claim, where=spec.where, verdict=verdict, condition=condition,
                 evidence=evidence, command=f"bvs reproduce --out {ev.results_dir}")


def _lyapunov(ev: Evidence) -> Claim:
    """The prover's verdict on eq. 34, unless a torque-level run of the paper's system measured dV/dt > 0 by
    more than the measurement's distance from the exact expression: then the claim fails for that system."""
    ly = None if ev.quick else (ev.findings or {}).get("lyapunov")

    def extra(_: Mapping[str, Any]) -> str:
        if not ly:
            return ""
        return (f"measured along {ly['run']}: dV/dt > 0 in {100 * ly['fraction_vdot_positive']:.1f} % of "
                f"{ly['samples']} samples (max {ly['max_vdot_measured']:.3g}); it matches the exact expression to "
                f"{ly['max_abs_measured_minus_theory']:.3g}, the paper's to {ly['max_abs_measured_minus_paper']:.3g} "
                f"(findings.json)")
    row = _proof_row(ev, _Spec("lyapunov", "V-dot = -qdot^T Kd qdot <= 0 along (27)-(28) for V of (29)",
                               "eqs. 29-34"), extra)
    if ly and row.verdict in (HOLDS, CONDITIONAL) and ly["max_vdot_measured"] > ly["max_abs_measured_minus_theory"]:
        return dataclasses.replace(row, verdict=FAILS, condition=None,
                                   evidence=f"fails for the paper's system: V increases along {ly['run']} (below), and "
                                            f"the prover's condition ({row.condition}) is not met. " + row.evidence)
    return row


def _no_robot_model(ev: Evidence) -> Claim:
    spec = _Spec("no-robot-model", "DP needs no model of the robot", "Abstract; §Controller design, eq. 25")
    names = ["sim_dp", "exp_dp"]
    if (pending := _need_runs(ev, spec, names)) is not None:
        return pending
    converged = [n for n in names if ev.runs[n]["summary"]["status"] == "converged"]
    evidence = ("; ".join(_run_text(n, ev.runs[n]) for n in names) + ": the Cartesian law eq. 25 sends dx to the "
                "arm's own controller (here the toolkit's inverse kinematics of the true arm, "
                f"{_robot(ev, 'exp_dp')}); the torque law eq. 28, tau = g(q) - Kd qdot - J5(q)^T Kp S e, "
                "computes g(q) and J5(q)")
    verdict = CONDITIONAL if converged else FAILS
    condition = ("at the Cartesian level, with an arm controller that executes Cartesian moves; the torque law "
                 "(eq. 28) needs g(q) and J5(q)") if converged else None
    return Claim(id=spec.id, claim=spec.claim, where=spec.where, verdict=verdict, condition=condition,
                 evidence=evidence, command=f"bvs reproduce --out {ev.results_dir}")


def _paper_numbers(ev: Evidence) -> Claim:
    spec = _Spec("paper-numbers", "the printed features and pose errors follow from the stated camera "
                                  "configuration and poses", "§Simulation; §Experiment")
    fits = (ev.findings or {}).get("paper_consistency")
    if not fits:
        return _open(spec, f"findings.json in {ev.results_dir}", f"bvs reproduce --out {ev.results_dir}")
    bad_fits = [f for f in fits if not f["consistent"]]
    checks = printed_error_checks()
    bad_errors = [f"{what}: {detail}" for what, ok, detail in checks if not ok]
    parts = [f"{f['scenario']} camera {f['camera']}: {'fits' if f['consistent'] else 'no fit'} ({f['reason']})"
             for f in fits]
    evidence = ("least-squares fit of each camera's centre to the printed pixels (findings.json): " + "; ".join(parts)
                + f". Quoted error vectors against the printed final and desired vectors: "
                  f"{len(checks) - len(bad_errors)} of {len(checks)} are final - desired or its negative"
                + ("; not: " + "; ".join(bad_errors) if bad_errors else ""))
    verdict = NOT_REPRODUCIBLE if bad_fits or bad_errors else HOLDS
    return Claim(id=spec.id, claim=spec.claim, where=spec.where, verdict=verdict, condition=None,
                 evidence=evidence, command=f"bvs reproduce --out {ev.results_dir}")


# --- sweep-backed rows --------------------------------------------------------------------------

def _sweep_row(ev: Evidence, spec: _Spec, sweep: str, method: str, contrast: str, *,
               prefer_certificate: bool = False) -> Claim:
    """From a sweep's rows, by :func:`bvs_theory.prove.claims.sweep_verdict`: holds if every valid run of
    ``method`` succeeded; under a condition (the certificate, or one threshold on one drawn value, found
    on the even draws and confirmed on the odd ones, for >= 100 runs all successful); else fails."""
    command = f"bvs sweep run experiments/sweeps/{sweep}.toml --out {ev.results_dir / 'sweeps' / sweep}"
    rows = ev.sweeps.get(sweep)
    if rows is None:
        return _open(spec, f"the {sweep} sweep ({ev.results_dir / 'sweeps' / sweep / 'results.parquet'})",
                     command, f"bvs reproduce --sweeps --out {ev.results_dir}")
    rates = success_rates(rows)
    judged = sweep_verdict(rows, method, prefer_certificate=prefer_certificate)
    if judged is None:
        return _open(spec, f"valid {method} runs in the {sweep} sweep", command)

    def show(r: SuccessRate) -> str:
        more = f", first failure run {r.first_failure}" if r.first_failure is not None else ""
        counts = ", ".join(f"{k} {v}" for k, v in r.statuses)
        return f"{r.text} ({counts}{more})"

    invalid, errors = sum(r.invalid for r in rates), sum(r.errors for r in rates)
    evidence = (f"{sweep} sweep, {len(rows)} rows ({invalid} invalid_setup"
                + (f", {errors} error (an exception in the toolkit: see their message)" if errors else "")
                + ", left out): "
                + "; ".join(show(r) for r in rates) + f". Verdict rule: {judged.evidence}. {contrast} Rerun a row: "
                f"bvs sweep show {ev.results_dir / 'sweeps' / sweep} RUN_ID")
    return Claim(id=spec.id, claim=spec.claim, where=spec.where, verdict=judged.verdict, condition=judged.condition,
                 evidence=evidence, command=command)


def _certified_region(ev: Evidence) -> Claim:
    """The proof's verdict on docs/theory/certificate.md's certificate, checked on the sweeps' certified draws."""
    spec = _Spec("certified-region", "DP at the Cartesian level converges from every start at rest inside the "
                                     "certified region Omega_c* (docs/theory/certificate.md)",
                                     "docs/theory/certificate.md (not in the paper)")
    # proof id "certificate" (proofs/certificate.py, `bvs prove certificate`); the row's own id is spec.id
    row = dataclasses.replace(_proof_row(ev, dataclasses.replace(spec, id="certificate")), id=spec.id)
    checks = []
    bad: list[str] = []
    import pandas as pd

    for name, rows in ev.sweeps.items():
        table = pd.DataFrame(list(rows))
        if "certified" not in table or not table["certified"].astype(bool).any():
            continue
        directory = ev.results_dir / "sweeps" / name
        ids = table.loc[table["certified"].astype(bool) & (table["method"] == "dp"), "run_id"].tolist()
        budgets = row_budgets(directory, ids) if (directory / "sweep.json").is_file() else None
        check = certificate_check(table, budgets)
        law = len(check.counterexamples)
        checks.append(f"{name}: {check.certified} certified DP runs, {check.eligible} noise-free within their tick "
                      f"bound's budget: {check.converged} converged, arm failures "
                      + ", ".join(f"{k} {v}" for k, v in check.arm_failures.items()) + f", law failures {law}"
                      + (f" (run_id {', '.join(map(str, check.counterexamples[:10]))})" if law else ""))
        bad += [f"{name} run {i}" for i in check.counterexamples]
    sweeps = ("; the sweeps' certified draws: " + "; ".join(checks)) if checks else \
        "; no sweep with certified draws yet (bvs sweep run experiments/sweeps/certified.toml)"
    for name, rows in ev.sweeps.items():  # proved from the start ([sweep] proofs): the share and the prediction
        table = pd.DataFrame(list(rows))
        if "proved" not in table:
            continue
        directory = ev.results_dir / "sweeps" / name
        ids = table.loc[table["proved"].astype(bool), "run_id"].tolist()
        check = proof_check(table, row_budgets(directory, ids) if (directory / "sweep.json").is_file() else None)
        dp = rated(table)
        dp = dp[(dp["method"] == "dp") & (dp["level"] == "cartesian")]
        sweeps += (f"; proved from the start ({name} sweep): {check.proved} of {len(dp)} task starts "
                   f"({100 * check.proved / max(len(dp), 1):.3g} %); " + check.sentence())
        bad += [f"{name} run {i}" for i in check.law_failures]
    core = ev.starts.get("exp")
    if core is not None:
        sweeps += (f"; the experiment's verified core: c* {core['core_level']:.4g}, box +-"
                   + ", ".join(f"{x:.3g}" for x in core["core_radius_mm"]) + " mm, +-"
                   + ", ".join(f"{x:.3g}" for x in core["core_radius_deg"]) + " deg (start_proofs.json)")
    if bad:
        return dataclasses.replace(row, verdict=FAILS, condition=None,
                                   evidence=f"certified draws that did not converge: {', '.join(bad[:10])}. "
                                            + row.evidence + sweeps)
    return dataclasses.replace(row, evidence=row.evidence + sweeps)


def _global_stability(ev: Evidence) -> Claim:
    spec = _Spec("global-stability", "the servo loop (27)-(28) is globally asymptotically stable: DP converges "
                                     "from any start", "Abstract; §Stability analysis, eqs. 29-34; Conclusion")
    hint = ""
    if "sim_dp_torque" in ev.runs and not ev.quick:
        hint = f"Beside it: {_run_text('sim_dp_torque', ev.runs['sim_dp_torque'])} from the paper's own start."
    return _sweep_row(ev, spec, "basin", "dp", hint, prefer_certificate=True)


def _uncalibrated(ev: Evidence) -> Claim:
    spec = _Spec("uncalibrated", "no intrinsic or extrinsic camera parameter is needed", "Abstract; Introduction")
    row = _sweep_row(ev, spec, "calibration", "dp",
                     "kp-nominal is the calibrated baseline that believes the unperturbed cameras.")
    if not ev.robust:
        return row
    texts, proved = [], []
    for r in ev.robust:
        box = f"{r['delta_deg']:g} deg / {5 * r['delta_deg']:g} mm / {r['delta_deg']:g} %"
        start = r.get("start")
        if start is not None:
            texts.append(f"{box}: robust core c* {r['core_level']:.4g}, the shipped start "
                         + ("proved" if start["proved"] else f"not proved ({start['reason']})"))
            if start["proved"]:
                proved.append(r)
        elif r["core_level"] > 0:
            texts.append(f"{box}: robust {r.get('core_method', 'verified')} core c* {r['core_level']:.4g} "
                         f"({r['core_radius_mm']:.3g} mm, {r['core_radius_deg']:.3g} deg; no start certificate)")
        else:
            texts.append(f"{box}: no robust core ({r.get('reason') or 'level 0'})")
    evidence = (row.evidence + "; robust certificates of the experiment over the calibration family (misalignment "
                "delta, centres 5 delta mm, focal lengths delta %; robust_proofs.json): " + "; ".join(texts))
    if not proved:
        return dataclasses.replace(row, evidence=evidence)
    largest = max(proved, key=lambda r: r["delta_deg"])
    condition = (f"the cameras within {largest['delta_deg']:g} deg of misalignment, {5 * largest['delta_deg']:g} mm "
                 f"of centre and {largest['delta_deg']:g} % of focal length of the configured ones: the experiment's "
                 "start is proved to converge on every such rig (ideal Cartesian loop, no noise, no joint limits)")
    return dataclasses.replace(row, verdict=CONDITIONAL, condition=condition, evidence=evidence)


def _sensing(ev: Evidence) -> Claim:
    spec = _Spec("sensing", "DP works with a real camera's pixel noise and frame latency",
                 "§Experiment (the real platform)")
    return _sweep_row(ev, spec, "sensing", "dp", "")


def ledger(ev: Evidence) -> list[Claim]:
    """Every claim of the paper, its verdict and evidence, from the outputs in ``ev``."""
    return [
        _proof_row(ev, _Spec("P1", "u1 strictly monotone in X_w", "Property 1, eqs. 8-10"),
                   lambda p: _metrics(p, "u1 vs X: all 27", fmt=".0f")),
        _proof_row(ev, _Spec("P2", "u2 strictly monotone in Y_w", "Property 2, eqs. 11-13"),
                   lambda p: _metrics(p, "u2 vs Y: all 27", fmt=".0f")),
        _proof_row(ev, _Spec("P3", "v1 strictly monotone in Z_w", "Property 3, eqs. 14-19")),
        _p3_tilt(ev),
        _proof_row(ev, _Spec("P4", "the image angle of the marker line piecewise monotone in its angle to z and x",
                             "Property 4, eqs. 20-24"),
                   lambda p: _metrics(p, "perspective boundary shift", fmt=".1f")),
        _pairing(ev),
        _reaches_goal(ev, "sim"),
        _reaches_goal(ev, "exp"),
        _runs_against_bounds(ev, _Spec("accuracy-dp", "DP ends within 1 px / 1 deg in the image and 1 mm / 1 deg "
                                                      "in pose", "§Simulation; §Experiment"),
                             ["sim_dp", "exp_dp"], ["sim_dp_torque", "exp_dp_torque"]),
        _runs_against_bounds(ev, _Spec("accuracy-kp", "KP (the image-Jacobian method) ends within 1 px / 1 deg "
                                                      "and 1 mm / 1 deg", "§Experiment"),
                             ["exp_kp-kalman"], ["exp_kp-broyden", "sim_kp-kalman", "sim_kp-broyden"]),
        _dp_vs_kp(ev),
        _no_jacobian(ev),
        _lyapunov(ev),
        _global_stability(ev),
        _certified_region(ev),
        _uncalibrated(ev),
        _no_robot_model(ev),
        _sensing(ev),
        _paper_numbers(ev),
    ]


_INTRO = ("Verdicts: holds | holds under a condition | fails | not reproducible (the paper's numbers do not follow "
          "from what it states) | open (evidence not produced yet: the row names the command). Each is computed "
          "from the toolkit's outputs in this directory (proofs/proofs.json, runs/*.json, findings.json, the "
          "Figs. 7-8 CSVs, sweeps/*/results.parquet), by `bvs claims`; none is typed in. Accuracy bounds: the "
          "five feature errors within 1 px / 1 deg, position error under 1 mm per axis, line direction under 1 deg.")


def write(claims: Sequence[Claim], out_dir: Path) -> list[Path]:
    """Write ``claims.md`` and ``claims.json`` (``{"bvs_theory_version", "git_commit", "claims": [...]}``) into
    ``out_dir``, both stamped with the version and git commit that made them; return both paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    md, js = out_dir / f"{STEM}.md", out_dir / f"{STEM}.json"
    made = provenance()
    stamp = f"Made by bvs_theory {made['bvs_theory_version']} (git commit {made['git_commit'] or 'unknown'})."
    md.write_text(markdown(claims, intro=f"{_INTRO}\n\n{stamp}"), encoding="utf-8")
    js.write_text(json.dumps({**made, "claims": to_json(claims)}, indent=2) + "\n", encoding="utf-8")
    return [md, js]


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m bvs_theory.experiments.claims [--results DIR] [--out DIR]``: print and write the ledger."""
    from bvs_theory.prove.claims import format_table

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=Path("results"), help="bvs reproduce's --out directory")
    parser.add_argument("--out", type=Path, help="write claims.md and claims.json here")
    args = parser.parse_args(argv)
    claims = ledger(load_evidence(args.results))
    print(format_table(claims))
    if args.out:
        write(claims, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The claims ledger: verdicts follow their evidence, every row has evidence or a command, Wilson intervals."""

from __future__ import annotations

import copy
import dataclasses
import json
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.optimize import brentq

from bvs_theory.cli import main
from bvs_theory.core.version import __version__
from bvs_theory.experiments import claims as L
from bvs_theory.proofs import run_all
from bvs_theory.prove.claims import (
    COLUMNS,
    CONDITIONAL,
    FAILS,
    HOLDS,
    NOT_REPRODUCIBLE,
    OPEN,
    Claim,
    read_sweep,
    success_rates,
    to_json,
    wilson_interval,
)

# --- Wilson intervals ------------------------------------------------------------------------------


@pytest.mark.parametrize(("k", "n", "low", "high"), [
    # Newcombe 1998, Stat. Med. 17:857, Table II, method 3 (score interval without continuity correction)
    (81, 263, 0.2553, 0.3662), (15, 148, 0.0624, 0.1605), (0, 20, 0.0, 0.1611), (1, 29, 0.0061, 0.1718),
])
def test_wilson_reference_values(k, n, low, high):
    lo, hi = wilson_interval(k, n)
    assert (round(lo, 4), round(hi, 4)) == (low, high)


@given(st.integers(1, 400).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
def test_wilson_is_the_score_test_inversion(kn):
    """Cross-check: the ends are the p where |k/n - p| = z sqrt(p (1 - p) / n) (root finding, not the formula)."""
    k, n = kn
    z = 1.959963984540054
    lo, hi = wilson_interval(k, n)
    phat = k / n

    def gap(p):
        return abs(phat - p) - z * math.sqrt(p * (1 - p) / n)

    expected_lo = 0.0 if k == 0 else brentq(gap, 1e-15, phat - 1e-12, xtol=1e-14)
    expected_hi = 1.0 if k == n else brentq(gap, phat + 1e-12, 1 - 1e-15, xtol=1e-14)
    assert lo == pytest.approx(expected_lo, abs=1e-9) and hi == pytest.approx(expected_hi, abs=1e-9)
    assert wilson_interval(n - k, n) == pytest.approx((1 - hi, 1 - lo), abs=1e-12)  # symmetry


def test_wilson_rejects_bad_counts():
    assert wilson_interval(0, 0) == (0.0, 1.0)
    for k, n in ((3, 2), (-1, 4)):
        with pytest.raises(ValueError, match="successes"):
            wilson_interval(k, n)


def test_success_rates_leave_invalid_setups_out():
    rows = [{"run_id": i, "method": "dp", "level": "cartesian", "status": s, "success": ok}
            for i, (s, ok) in enumerate([("converged", True), ("invalid_setup", False), ("timeout", False),
                                         ("converged", True), ("error", False)])]
    (rate,) = success_rates(rows)
    assert (rate.successes, rate.n, rate.invalid, rate.errors, rate.first_failure) == (2, 3, 1, 1, 2)
    assert dict(rate.statuses) == {"converged": 2, "timeout": 1}


def test_claim_rows_validate():
    with pytest.raises(ValueError, match="verdict"):
        Claim("x", "c", "w", "true", None, "e", "cmd")
    with pytest.raises(ValueError, match="needs the condition"):
        Claim("x", "c", "w", CONDITIONAL, None, "e", "cmd")
    with pytest.raises(ValueError, match="must not be empty"):
        Claim("x", "c", "w", HOLDS, None, " ", "cmd")


# --- a fake results directory --------------------------------------------------------------------

def _proof(pid, verdict, condition=None, metrics=None):
    return {"id": pid, "claim": f"claim {pid}", "verdict": verdict, "condition": condition, "delta": None,
            "paper_equation": f"eq. of {pid}", "assumptions": [], "closed_form": "", "seconds": 0.1,
            "counterexample": None, "findings": [], "metrics": metrics or {}}


def _run(status="converged", e=0.3, pos_mm=0.2, line_deg=0.1, us=10.0):
    summary = {"status": status, "message": "", "time_to_converge_s": 5.0 if status == "converged" else None,
               "duration_simulated_s": 20.0, "final_feature_error": [e, -e, e, e / 2, -e / 2],
               "final_position_error_mm": [pos_mm, -pos_mm, pos_mm], "final_line_direction_error_deg": line_deg,
               "controller_us_per_step": us}
    return {"status": status, "message": "", "summary": summary,
            "metadata": {"quick": False, "config": {"robot": {"model": "some_arm"}}}}


P3_METRICS = {"critical |psi1| (deg) keeping Y_w > y_1 over the paper image": 81.5,
              "eq. 19a max |relative error|, 0 <= psi1 <= 20 deg, whole image, derivative": 0.058,
              "eq. 19b (cos psi1 = 1) max |relative error|, derivative": 0.126}
RUN_NAMES = ["sim_dp", "sim_kp-kalman", "sim_kp-broyden", "sim_kp-oracle", "sim_dp_torque", "exp_dp",
             "exp_kp-kalman", "exp_kp-broyden", "exp_kp-oracle", "exp_dp_torque"]


@pytest.fixture
def evidence(tmp_path):
    proofs = {"P1": _proof("P1", "proved"), "P2": _proof("P2", "proved"),
              "P3": _proof("P3", "proved under a condition", "Y_w != y_1", P3_METRICS),
              "P4": _proof("P4", "proved under a condition", "cos(phi) != 0"),
              "lyapunov": _proof("lyapunov", "proved under a condition", "S Js = I"),
              "pairing": _proof("pairing", "refuted")}
    runs = {name: _run(us=100.0 if "kp" in name else 10.0) for name in RUN_NAMES}
    fits = [{"scenario": s, "camera": c, "consistent": True, "reason": "best fit residual 2 px",
             "position_mm": [0, 0, 0], "residual_px": [0] * 4, "depth_m": [1, 1]}
            for s in ("simulation", "experiment") for c in (1, 2)]
    findings = {"paper_consistency": fits,
                "lyapunov": {"run": "exp_dp_torque", "samples": 100, "fraction_vdot_positive": 0.0,
                             "max_vdot_measured": -1.0, "max_abs_measured_minus_theory": 5.0,
                             "max_abs_measured_minus_paper": 6.0, "max_abs_measured": 50.0}}
    return L.Evidence(results_dir=tmp_path, proofs=proofs, runs=runs, findings=findings, tracks=None, sweeps={})


def _rows(ev):
    return {c.id: c for c in L.ledger(ev)}


def _with(ev, **changes):
    return dataclasses.replace(ev, **changes)


def test_proof_verdicts_follow_the_proofs(evidence):
    rows = _rows(evidence)
    assert (rows["P1"].verdict, rows["P3"].verdict, rows["pairing"].verdict) == (HOLDS, CONDITIONAL, FAILS)
    assert rows["P3"].condition == "Y_w != y_1" and rows["P1"].claim == "claim P1"
    proofs = {**evidence.proofs, "P1": _proof("P1", "refuted"), "P2": _proof("P2", "inconclusive")}
    rows = _rows(_with(evidence, proofs=proofs))
    assert rows["P1"].verdict == FAILS and rows["P2"].verdict == OPEN
    proofs = {k: v for k, v in evidence.proofs.items() if k != "P4"}
    p4 = _rows(_with(evidence, proofs=proofs))["P4"]
    assert p4.verdict == OPEN and f"bvs prove P4 --out {evidence.results_dir / 'proofs'}" in p4.evidence


def test_p3_tilt_follows_the_critical_tilt(evidence):
    assert _rows(evidence)["P3-tilt"].verdict == HOLDS
    p3 = copy.deepcopy(evidence.proofs["P3"])
    p3["metrics"]["critical |psi1| (deg) keeping Y_w > y_1 over the paper image"] = 15.0
    assert _rows(_with(evidence, proofs={**evidence.proofs, "P3": p3}))["P3-tilt"].verdict == FAILS


def test_p3_tilt_reads_the_real_proofs_metrics(evidence):
    """The metric names the ledger reads are the ones the P3 proof writes."""
    (p3,) = run_all.results_to_json(run_all.run_proofs(["P3"]))
    row = _rows(_with(evidence, proofs={**evidence.proofs, "P3": p3}))["P3-tilt"]
    assert row.verdict == HOLDS and "81.5 deg" in row.evidence and "5.8 %" in row.evidence


def test_run_verdicts_follow_the_runs(evidence):
    rows = _rows(evidence)
    assert all(rows[k].verdict == HOLDS for k in ("sim-dp", "exp-dp", "accuracy-dp", "accuracy-kp", "dp-vs-kp",
                                                  "no-jacobian"))
    assert rows["no-robot-model"].verdict == CONDITIONAL and "some_arm" in rows["no-robot-model"].evidence
    runs = {**evidence.runs, "sim_dp_torque": _run("joint_limit", e=5.0, pos_mm=4.0, line_deg=17.0)}
    rows = _rows(_with(evidence, runs=runs))
    assert rows["sim-dp"].verdict == CONDITIONAL and "sim_dp_torque: joint_limit" in rows["sim-dp"].condition
    assert rows["accuracy-dp"].verdict == CONDITIONAL and "missed by sim_dp_torque" in rows["accuracy-dp"].condition
    runs["sim_dp"] = _run("timeout", e=3.0)
    rows = _rows(_with(evidence, runs=runs))
    assert rows["sim-dp"].verdict == FAILS and rows["accuracy-dp"].verdict == FAILS
    assert rows["no-jacobian"].verdict == CONDITIONAL  # converged in the experiment only


def test_accuracy_bounds_are_the_papers(evidence):
    runs = {**evidence.runs, "exp_kp-kalman": _run(pos_mm=1.5)}  # 1.5 mm > the paper's 1 mm
    rows = _rows(_with(evidence, runs=runs))
    assert rows["accuracy-kp"].verdict == FAILS and "X 1.5 mm" in rows["accuracy-kp"].evidence
    assert rows["dp-vs-kp"].verdict == HOLDS  # DP is the better one here
    runs = {**evidence.runs, "exp_dp": _run(line_deg=1.2)}
    rows = _rows(_with(evidence, runs=runs))
    assert rows["dp-vs-kp"].verdict == FAILS and rows["accuracy-dp"].verdict == FAILS


def test_dp_cost_decides_the_no_jacobian_claim(evidence):
    runs = {**evidence.runs, "exp_dp": _run(us=500.0)}
    assert _rows(_with(evidence, runs=runs))["no-jacobian"].verdict == FAILS


def test_quick_or_missing_runs_are_open(evidence):
    quick = {k: {**v, "metadata": {**v["metadata"], "quick": True}} for k, v in evidence.runs.items()}
    rows = _rows(_with(evidence, runs=quick))
    assert rows["sim-dp"].verdict == OPEN and "--quick" in rows["sim-dp"].evidence
    assert rows["P1"].verdict == HOLDS  # proofs do not depend on the runs
    rows = _rows(_with(evidence, runs={}))
    assert rows["exp-dp"].verdict == OPEN and f"bvs reproduce --out {evidence.results_dir}" in rows["exp-dp"].evidence


def test_lyapunov_fails_when_v_increases_beyond_the_measurement_error(evidence):
    assert _rows(evidence)["lyapunov"].verdict == CONDITIONAL  # the prover's verdict
    ly = {**evidence.findings["lyapunov"], "fraction_vdot_positive": 0.4, "max_vdot_measured": 40.0}
    row = _rows(_with(evidence, findings={**evidence.findings, "lyapunov": ly}))["lyapunov"]
    assert row.verdict == FAILS and "40 % of 100 samples" in row.evidence.replace("40.0", "40")
    ly["max_vdot_measured"] = 4.0  # positive, but within the measurement's distance from the exact V-dot
    row = _rows(_with(evidence, findings={**evidence.findings, "lyapunov": ly}))["lyapunov"]
    assert row.verdict == CONDITIONAL


def test_paper_numbers(evidence, monkeypatch):
    assert _rows(evidence)["paper-numbers"].verdict == NOT_REPRODUCIBLE  # the printed error vectors
    from bvs_theory.vision import analysis

    printed = copy.deepcopy(analysis.PAPER_PRINTED)
    printed[("exp", "kp")]["s_error"] = (-0.1, -0.3, 0.1, 0.4, -0.5, 0.0)  # final - desired, as printed
    printed[("exp", "dp")]["s_error"] = (0.1, 0.3, -0.1, -0.4, 0.5, 0.0)  # desired - final
    printed[("exp", "dp")]["pose_error"] = (0.0, -0.1, 0.4, -0.1, -0.1, 0.0)
    monkeypatch.setattr(analysis, "PAPER_PRINTED", printed)
    assert _rows(evidence)["paper-numbers"].verdict == HOLDS
    fits = copy.deepcopy(evidence.findings["paper_consistency"])
    fits[0].update(consistent=False, reason="u1 crosses u0 the wrong way")
    row = _rows(_with(evidence, findings={**evidence.findings, "paper_consistency": fits}))["paper-numbers"]
    assert row.verdict == NOT_REPRODUCIBLE and "crosses u0 the wrong way" in row.evidence


def test_pairing_tracks_enter_the_evidence(evidence):
    offsets = np.linspace(-1, 1, 5)
    tracks = {}
    for move, paired in L.PAIRED.items():
        tracks[f"{move}_offset"] = offsets
        for f in ("u1", "v1", "th1", "u2", "v2", "th2"):
            tracks[f"{move}_{f}"] = offsets * (10.0 if f == paired else 1.0)
    tracks["rotZ_th1"] = offsets * 20.0  # th1 moves more than th2 under rot Z
    row = _rows(_with(evidence, tracks=tracks))["pairing"]
    assert "rotZ 0.50" in row.evidence and "below 1: th2 for rotZ 0.50" in row.evidence


# --- sweeps -------------------------------------------------------------------------------------

def _sweep_rows(n=40, failures=(), invalid=(), levels=("cartesian", "torque"), methods=("dp", "kp-kalman")):
    rows, run_id = [], 0
    for i in range(n):
        for method in methods:
            for level in levels:
                status = "invalid_setup" if i in invalid else "timeout" if (method, level, i) in failures \
                    else "converged"
                rows.append({"run_id": run_id, "draw": i, "method": method, "level": level, "status": status,
                             "success": status == "converged", "time_to_converge_s": 1.0, "max_feature_error": 0.1,
                             "final_position_error_mm": 0.1, "final_line_direction_error_deg": 0.1, "wall_s": 0.1,
                             "message": "", "scenario.initial_pose[0]": 1.0})
                run_id += 1
    return rows


def _write_parquet(results_dir, name, rows):
    pd = pytest.importorskip("pandas")
    path = results_dir / "sweeps" / name / "results.parquet"
    path.parent.mkdir(parents=True)
    pd.DataFrame(rows).to_parquet(path)
    return path


def test_sweep_claims_are_open_until_the_sweep_ran(evidence):
    rows = _rows(evidence)
    for cid, sweep in (("global-stability", "basin"), ("uncalibrated", "calibration"), ("sensing", "sensing")):
        assert rows[cid].verdict == OPEN
        assert f"bvs sweep run experiments/sweeps/{sweep}.toml" in rows[cid].evidence
        assert "bvs reproduce --sweeps" in rows[cid].evidence


def test_sweep_verdicts_follow_a_fake_parquet(tmp_path, evidence):
    ev = _with(evidence, results_dir=tmp_path)
    _write_parquet(tmp_path, "basin", _sweep_rows(invalid={3}))
    row = _rows(_with(ev, sweeps=L.load_evidence(tmp_path).sweeps))["global-stability"]
    lo, hi = wilson_interval(39, 39)
    assert row.verdict == HOLDS and f"dp (torque) 39/39 = 100.0 % [{100 * lo:.1f}, {100 * hi:.1f}] %" in row.evidence
    assert "4 invalid_setup" in row.evidence  # one draw, 2 methods x 2 levels


def test_one_failed_torque_run_makes_global_stability_fail(tmp_path, evidence):
    rows = _sweep_rows(failures={("dp", "torque", 7)}, invalid={3})
    _write_parquet(tmp_path, "basin", rows)
    ev = L.load_evidence(tmp_path)
    row = _rows(_with(evidence, results_dir=tmp_path, sweeps=ev.sweeps))["global-stability"]
    failed_id = next(r["run_id"] for r in rows if r["status"] == "timeout")
    assert row.verdict == FAILS and "dp (torque) 38/39" in row.evidence
    assert f"first failure run {failed_id}" in row.evidence


def test_a_failure_at_the_other_level_is_no_longer_a_condition(tmp_path, evidence):
    """The verdict rule: a level is not one of the candidate conditions (the certificate or a
    threshold on a drawn value); 40 draws are too few for any condition."""
    _write_parquet(tmp_path, "calibration", _sweep_rows(failures={("dp", "torque", 1)}))
    ev = L.load_evidence(tmp_path)
    row = _rows(_with(evidence, results_dir=tmp_path, sweeps=ev.sweeps))["uncalibrated"]
    assert row.verdict == FAILS and "Verdict rule: dp: 79/80" in row.evidence


def test_a_threshold_condition_found_on_even_draws_and_confirmed_on_odd(tmp_path, evidence):
    rows = _sweep_rows(n=300, levels=("cartesian",), methods=("dp",))
    for r in rows:  # noise drawn on a 0.1 px grid; DP fails above 1.5 px
        r["sensing.pixel_noise_px"] = (r["draw"] * 7 % 31) / 10
        if r["sensing.pixel_noise_px"] > 1.5:
            r.update(status="timeout", success=False)
    _write_parquet(tmp_path, "sensing", rows)
    row = _rows(_with(evidence, results_dir=tmp_path, sweeps=L.load_evidence(tmp_path).sweeps))["sensing"]
    assert row.verdict == CONDITIONAL and row.condition.startswith("sensing.pixel_noise_px <= 1.5 ")
    assert "confirmed on the odd ones" in row.condition and "outside 0/" in row.evidence


def test_certified_region_is_open_without_the_proof_and_fails_on_a_certified_failure(tmp_path, evidence):
    row = _rows(evidence)["certified-region"]
    assert row.verdict == OPEN and "bvs prove certificate" in row.command
    rows = _sweep_rows(n=20, levels=("cartesian",), methods=("dp",))
    for r in rows:
        r.update(certified=r["draw"] < 10, certificate_ratio=0.5, certified_ticks=10.0)
    rows[3].update(status="timeout", success=False)  # a certified draw that did not converge
    rows[4].update(status="joint_limit", success=False)  # the arm's failure: counted apart
    path = _write_parquet(tmp_path, "certified", rows)
    row = _rows(_with(evidence, results_dir=tmp_path, sweeps=L.load_evidence(tmp_path).sweeps))["certified-region"]
    assert row.verdict == OPEN and "10 certified DP runs, 0 noise-free" in row.evidence  # no stored spec: no budgets
    from bvs_theory.sweep.engine import SweepStore
    from bvs_theory.sweep.spec import parse_spec

    spec = parse_spec({"sweep": {"base": "paper_exp.toml", "methods": ["dp"], "levels": ["cartesian"],
                                 "samples": 20, "seed": 0},
                       "fixed": {"scenario.duration_s": 3.0, "controller.hold_s": 0.2, "sensing.pixel_noise_px": 0.0}})
    store = SweepStore(tmp_path / "store")
    store.open(spec)
    # 90 ticks of budget, a 6-tick hold: a 10-tick bound fits
    (path.parent / "sweep.json").write_text(store.meta_path.read_text())
    row = _rows(_with(evidence, results_dir=tmp_path, sweeps=L.load_evidence(tmp_path).sweeps))["certified-region"]
    assert row.verdict == FAILS and f"certified run {rows[3]['run_id']}" in row.evidence
    assert "10 certified DP runs, 10 noise-free" in row.evidence and "joint_limit 1" in row.evidence
    assert "converged 8" not in row.evidence and "8 converged" in row.evidence


def test_invalid_setups_do_not_count_as_failures(tmp_path, evidence):
    rows = _sweep_rows()
    for r in rows[:8]:
        r.update(status="invalid_setup", success=False)
    _write_parquet(tmp_path, "sensing", rows)
    row = _rows(_with(evidence, results_dir=tmp_path, sweeps=L.load_evidence(tmp_path).sweeps))["sensing"]
    assert row.verdict == HOLDS


def test_markers_sweep_enters_the_pairing_evidence(tmp_path, evidence):
    _write_parquet(tmp_path, "markers", _sweep_rows(n=10, failures={("dp", "cartesian", 4)}, levels=("cartesian",)))
    row = _rows(_with(evidence, results_dir=tmp_path, sweeps=L.load_evidence(tmp_path).sweeps))["pairing"]
    assert row.verdict == FAILS  # the proof decides; the sweep is evidence beside it
    assert "markers sweep" in row.evidence and "dp (cartesian) 9/10 = 90.0 %" in row.evidence


def test_sweep_csv_reads_like_the_parquet(tmp_path):
    rows = _sweep_rows(n=5, failures={("dp", "cartesian", 2)})
    path = _write_parquet(tmp_path, "gains", rows)
    from_parquet = read_sweep(path.parent)
    path.unlink()
    import pandas as pd

    pd.DataFrame(rows).to_csv(path.parent / "results.csv", index=False)
    from_csv = read_sweep(path.parent)
    key = ("run_id", "method", "level", "status", "success")
    assert [tuple(r[k] for k in key) for r in from_csv] == [tuple(r[k] for k in key) for r in from_parquet]
    (path.parent / "results.csv").write_text("run_id,method\n1,dp\n")
    with pytest.raises(ValueError, match="missing columns"):
        read_sweep(path.parent)


# --- every row, the files and the command ----------------------------------------------------------

def _empty(tmp_path):
    return L.Evidence(results_dir=tmp_path, proofs={}, runs={}, findings=None, tracks=None, sweeps={})


@pytest.mark.parametrize("which", ["full", "empty"])
def test_every_row_has_evidence_or_open_with_a_command(which, evidence, tmp_path):
    ev = evidence if which == "full" else _empty(tmp_path)
    claims = L.ledger(ev)
    assert len({c.id for c in claims}) == len(claims) >= 18
    for c in claims:
        assert c.command.startswith("bvs ")  # (verdict and evidence: Claim checks them itself)
        if c.verdict == OPEN:
            assert "not produced yet" in c.evidence and f"`{c.command}`" in c.evidence
    if which == "empty":
        assert {c.verdict for c in claims} == {OPEN}
    ids = {c.id for c in claims}
    assert {"P1", "P2", "P3", "P4", "lyapunov", "pairing", "global-stability", "uncalibrated"} <= ids


def _write_results(ev, out):
    (out / "proofs").mkdir(parents=True)
    (out / "proofs" / run_all.RESULTS_JSON).write_text(json.dumps(list(ev.proofs.values())))
    (out / "runs").mkdir()
    for name, run in ev.runs.items():
        (out / "runs" / f"{name}.json").write_text(json.dumps(run))
    (out / "findings.json").write_text(json.dumps(ev.findings))


def test_files_and_cli_read_back_the_same_ledger(evidence, tmp_path, capsys):
    out = tmp_path / "results"
    _write_results(evidence, out)
    expected = to_json(L.ledger(_with(evidence, results_dir=out)))
    assert to_json(L.ledger(L.load_evidence(out))) == expected
    assert main(["claims", "--results", str(out), "--json", "--out", str(tmp_path / "ledger")]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == expected and all(list(row) == [*COLUMNS, "command"] for row in printed)
    stored = json.loads((tmp_path / "ledger" / "claims.json").read_text())
    assert stored["claims"] == expected
    assert stored["bvs_theory_version"] == __version__ and "git_commit" in stored
    md = (tmp_path / "ledger" / "claims.md").read_text()
    assert md.count("\n| ") == 1 + len(expected)  # header + one line per claim
    assert main(["claims", "--results", str(out)]) == 0
    table = capsys.readouterr().out
    assert table.splitlines()[0].split() == list(COLUMNS)
    assert f"{len(expected)} claims:" in table


def test_cli_user_errors(tmp_path, capsys):
    (tmp_path / "proofs").mkdir()
    (tmp_path / "proofs" / run_all.RESULTS_JSON).write_text('{"not": "a list"}')
    assert main(["claims", "--results", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot read the evidence" in err
    assert main(["claims", "--results", str(tmp_path / "absent")]) == 0
    out, err = capsys.readouterr()
    assert "every claim is open" in err and "19 open" in out


def _start(proved: bool, reason: str = "", **uncertainty: float) -> dict:
    keys = ("misalignment_deg", "centre_mm", "focal_pct", "principal_px", "marker_mm")
    return {"proved": proved, "reason": reason, "start_pose": [0.0] * 6, "box_mm": 0.0, "box_deg": 0.0,
            "uncertainty": {k: uncertainty.get(k, 0.0) for k in keys}, "core_level": 13.7,
            "core_radius_mm": [6.3, 7.8, 5.6], "core_radius_deg": [0.25, 0.51], "ticks_bound": 100 if proved else None,
            "landing_tick": 64 if proved else None, "sets": 1, "proved_share": float(proved), "method": "verified",
            "seconds": 1.0}


def test_the_shipped_starts_proof_is_cited_by_the_reach_rows_and_the_core_by_the_region(evidence):
    rows = _rows(_with(evidence, starts={"exp": _start(True), "sim": _start(False, "tick budget")}))
    assert "trajectory certificate of the shipped start" in rows["exp-dp"].evidence
    assert "proved, it reaches the verified core (c* 13.7) within 64 ticks" in rows["exp-dp"].evidence
    assert "not proved: tick budget" in rows["sim-dp"].evidence
    assert "the experiment's verified core: c* 13.7" in rows["certified-region"].evidence
    assert "trajectory certificate" not in _rows(evidence)["exp-dp"].evidence  # without the file: nothing claimed


def test_uncalibrated_gets_the_largest_proved_calibration_box_as_its_condition(tmp_path, evidence):
    _write_parquet(tmp_path, "calibration", _sweep_rows(failures={("dp", "cartesian", 1)}))
    ev = _with(evidence, results_dir=tmp_path, sweeps=L.load_evidence(tmp_path).sweeps)
    assert _rows(ev)["uncalibrated"].verdict == FAILS

    def family(proved):
        return [{"delta_deg": d, "uncertainty": {}, "core_level": 10.0 / d, "core_radius_mm": 5.0,
                 "core_radius_deg": 0.5, "start": _start(p, "" if p else "visibility", misalignment_deg=d)}
                for d, p in zip((0.5, 1.0, 2.0, 5.0), proved, strict=True)]

    row = _rows(_with(ev, robust=family((True, True, False, False))))["uncalibrated"]
    assert row.verdict == CONDITIONAL and row.condition.startswith("the cameras within 1 deg of misalignment, 5 mm")
    assert "2 deg / 10 mm / 2 %: robust core c* 5, the shipped start not proved (visibility)" in row.evidence
    assert _rows(_with(ev, robust=family((False,) * 4)))["uncalibrated"].verdict == FAILS


def test_a_proved_start_that_fails_by_the_law_fails_the_region(tmp_path, evidence):
    rows = _sweep_rows(n=12, levels=("cartesian",), methods=("dp",))
    for r in rows:
        r.update(proved=True, proof_reason="", proved_ticks=50.0)
    rows[2].update(status="timeout", success=False)
    _write_parquet(tmp_path, "proved", rows)
    proof = {"certificate": _proof("certificate", "proved under a condition", "q < 1")}
    row = _rows(_with(evidence, results_dir=tmp_path, proofs={**evidence.proofs, **proof},
                      sweeps=L.load_evidence(tmp_path).sweeps))["certified-region"]
    assert row.verdict == FAILS and f"proved run {rows[2]['run_id']}" in row.evidence
    assert "proved from the start (proved sweep): 12 of 12 task starts" in row.evidence


def test_without_start_proofs_the_experiments_start_is_cited_from_the_certificate_proof(evidence):
    metrics = {"paper_exp.toml shipped start: proved (1 = yes)": 1.0,
               "paper_exp.toml shipped start: landing tick": 64.0,
               "paper_exp.toml, verified: level c* (tolerances)": 13.7}
    proof = {**_proof("certificate", "proved under a condition", "q < 1"), "metrics": metrics}
    row = _rows(_with(evidence, proofs={**evidence.proofs, "certificate": proof}))["exp-dp"]
    assert "(c* 13.7) within 64 ticks" in row.evidence and "bvs prove certificate" in row.evidence

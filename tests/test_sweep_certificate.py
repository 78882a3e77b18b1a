"""Certified sweep rows, the certificate maps and the ledger's verdict rule for sweep rows."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from bvs_theory.certificates.contraction import assess, certify
from bvs_theory.config import load_config
from bvs_theory.experiments import CONFIGS
from bvs_theory.prove.claims import CONDITIONAL, FAILS, HOLDS, MIN_CONDITION_DRAWS, sweep_verdict
from bvs_theory.sweep.engine import NOT_CERTIFIED, ROW_COLUMNS, certificate_columns, run_chunk, run_sweep
from bvs_theory.sweep.maps import ARM_FAILURES, certificate_check, row_budgets, success_vs_ratio, write_maps
from bvs_theory.sweep.spec import load_spec, parse_spec, run_config, shipped_sweeps

#: Small noise-free starts around the experiment's goal with drawn camera misalignments (each draw its
#: own certificate), DP and one KP law, plus a grid over the control rate (60 Hz: 2 ticks per frame;
#: 45 Hz: not a whole multiple of 30 frames/s, which the certificate refuses).
SPEC = {
    "sweep": {"base": "paper_exp.toml", "methods": ["dp", "kp-broyden"], "levels": ["cartesian"], "samples": 3,
              "seed": 11},
    "fixed": {"scenario.duration_s": 3.0, "controller.hold_s": 0.2, "sensing.pixel_noise_px": 0.0},
    "grid": {"controller.rate_hz": [30.0, 45.0]},
    "random": {"scenario.initial_pose": {"around_desired": {"distance_mm": [1.0, 6.0], "rotation_deg": [0.1, 0.6]}},
               "camera1.misalignment_deg": {"misalignment": [0.5, 1.5]}},
}


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    spec = parse_spec(SPEC)
    report = run_sweep(spec, tmp_path_factory.mktemp("cert") / "s", workers=0, progress=False)
    return spec, report


def test_row_columns_carry_the_certificate(swept):
    _, report = swept
    table = report.table
    assert list(table.columns[:len(ROW_COLUMNS)]) == list(ROW_COLUMNS)
    others = table[table["method"] != "dp"]
    assert not others["certified"].any() and others["certificate_ratio"].isna().all()
    assert others["certified_ticks"].isna().all()
    dp = table[table["method"] == "dp"]
    assert dp.loc[dp["certified"], "certified_ticks"].notna().all()
    assert dp.loc[~dp["certified"], "certified_ticks"].isna().all()


def test_certified_rows_match_the_certificate_of_their_own_config(swept):
    """Cross-check: each DP row against assess(certify(row config), row config), recomputed here."""
    spec, report = swept
    dp = report.table[(report.table["method"] == "dp") & (report.table["status"] != "invalid_setup")]
    checked = 0
    for row in dp.itertuples():
        cfg = run_config(spec, int(row.run_id))
        if cfg.controller.rate_hz == 45.0:  # refused: the rate is not a whole multiple of the frame rate
            assert not row.certified and math.isnan(row.certificate_ratio) and math.isnan(row.certified_ticks)
            continue
        verdict = assess(certify(cfg), cfg)
        assert row.certified == verdict.start_certified
        assert row.certificate_ratio == pytest.approx(verdict.start_ratio, rel=1e-12)
        if verdict.start_certified:
            assert row.certified_ticks == verdict.ticks_bound
        checked += 1
    assert checked >= 3 and dp["certified"].any() and not dp["certified"].all()


def test_rows_are_certified_from_their_own_config_not_the_base(swept):
    """The planted fault (a row certified from the base config) changes these numbers: the drawn
    misalignment moves every row's ratio away from what the base config's certificate says."""
    spec, report = swept
    base = load_config(CONFIGS / "paper_exp.toml")
    base_cert = certify(base)
    dp = report.table[(report.table["method"] == "dp") & report.table["certificate_ratio"].notna()]
    assert len(dp)
    for row in dp.itertuples():
        cfg = run_config(spec, int(row.run_id))
        from_base = assess(base_cert, base, cfg.scenario.initial_pose)
        assert row.certificate_ratio != pytest.approx(from_base.start_ratio, rel=1e-6)


def test_refused_and_impossible_configs_are_not_certified(swept):
    spec, _ = swept
    cfg = run_config(spec, 6)  # rate 45 Hz at 30 frames/s
    assert cfg.controller.rate_hz == 45.0
    assert certificate_columns(cfg) == {"certified": False, "certificate_ratio": pytest.approx(math.nan, nan_ok=True),
                                        "certified_ticks": pytest.approx(math.nan, nan_ok=True)}
    far = parse_spec({**SPEC, "random": {"scenario.initial_pose": {"around_desired": {
        "distance_mm": [5000.0, 6000.0], "rotation_deg": [1.0, 2.0]}}}})
    far = parse_spec({k: v for k, v in far.table.items() if k != "grid"})
    rows = run_chunk(far, [0, 1])
    assert all(r["status"] == "invalid_setup" and r["certified"] is False for r in rows)
    assert set(NOT_CERTIFIED) <= set(rows[0])


def test_maps_write_success_against_the_ratio_and_the_prediction(swept):
    _, report = swept
    paths = write_maps(report.out_dir, report.table, ["scenario.initial_pose.distance_mm"], name="cert")
    names = {p.name for p in paths}
    assert {"map_success_vs_certificate_ratio.csv", "map_success_vs_certificate_ratio.png"} <= names
    ratio = pd.read_csv(report.out_dir / "map_success_vs_certificate_ratio.csv")
    dp = report.table[(report.table["method"] == "dp") & report.table["certificate_ratio"].notna()]
    assert ratio["n"].sum() == len(dp) and set(ratio["label"]) <= {"< 1", "1-2", "2-4", "> 4"}
    assert ratio.loc[ratio["label"] == "< 1", "certified"].sum() == dp["certified"].sum()
    text = (report.out_dir / "summary.md").read_text()
    assert "Prediction (docs/theory/certificate.md)" in text and "Success vs the certificate ratio" in text


def _table(status, certified, ticks, noise=0.0):
    n = len(status)
    return pd.DataFrame({"run_id": np.arange(n), "draw": np.arange(n), "method": "dp", "level": "cartesian",
                         "status": status, "success": [s == "converged" for s in status], "certified": certified,
                         "certificate_ratio": 0.5, "certified_ticks": ticks}), \
        pd.DataFrame({"pixel_noise_px": noise, "budget_ticks": 300.0, "hold_ticks": 15.0},
                     index=pd.Index(np.arange(n), name="run_id"))


def test_prediction_check_counts_arm_failures_apart_and_names_counterexamples():
    status = ["converged", "joint_limit", "timeout", "timeout", "ik_failed", "timeout"]
    certified = [True, True, True, True, True, False]
    ticks = [100.0, 100.0, 100.0, 290.0, 100.0, math.nan]  # run 3: bound + hold beyond 300 ticks
    table, budgets = _table(status, certified, ticks)
    check = certificate_check(table, budgets)
    assert (check.certified, check.eligible, check.converged, check.not_eligible) == (5, 4, 1, 1)
    assert check.arm_failures == {"joint_limit": 1, "ik_failed": 1} and set(ARM_FAILURES) == set(check.arm_failures)
    assert check.counterexamples == [2] and not check.holds
    assert "run_id 2" in check.sentence() and "FAILS" in check.sentence()
    budgets["pixel_noise_px"] = 0.5  # noisy draws are not what the theorem speaks of
    assert certificate_check(table, budgets).eligible == 0


def test_success_vs_ratio_bins():
    table = pd.DataFrame({"run_id": range(5), "method": "dp", "level": "cartesian",
                          "status": ["converged"] * 4 + ["timeout"], "success": [True] * 4 + [False],
                          "certified": [True, False, False, False, False],
                          "certificate_ratio": [0.4, 1.0, 1.5, 3.0, math.inf]})
    out = success_vs_ratio(table).set_index("label")
    assert out.loc["< 1", "n"] == 2 and out.loc["1-2", "n"] == 1 and out.loc["2-4", "n"] == 1
    assert out.loc["> 4", "n"] == 1 and out.loc["> 4", "rate"] == 0.0


# --- the verdict rule -----------------------------------------------------------------------------

def _rows(n, fail, seed=0, certified=None):
    """n draws of DP; ``fail(draw, value)`` decides failures; a drawn value in {0, 0.1, ..., 3}."""
    rng = np.random.default_rng(seed)
    value = rng.integers(0, 31, n) / 10
    rows = []
    for i in range(n):
        bad = fail(i, value[i])
        rows.append({"run_id": i, "draw": i, "method": "dp", "level": "cartesian",
                     "status": "timeout" if bad else "converged", "success": not bad,
                     "sensing.pixel_noise_px": float(value[i]),
                     "certified": bool(certified(i, value[i])) if certified else False})
    return rows


def test_verdict_holds_when_every_run_succeeded():
    assert sweep_verdict(_rows(50, lambda i, v: False), "dp").verdict == HOLDS


def test_threshold_found_on_even_and_confirmed_on_odd():
    rows = _rows(400, lambda i, v: v > 2.0)
    out = sweep_verdict(rows, "dp")
    assert out.verdict == CONDITIONAL and out.condition.startswith("sensing.pixel_noise_px <= ")
    threshold = float(out.condition.split("<= ")[1].split(" ")[0])
    assert threshold == 2.0  # the largest value below the first failing one on the even draws
    assert out.inside[0] == out.inside[1] >= MIN_CONDITION_DRAWS and out.outside[0] < out.outside[1]
    assert "inside" in out.evidence and "outside" in out.evidence


def test_fewer_than_100_draws_is_not_enough():
    rows = _rows(120, lambda i, v: v > 2.0)
    out = sweep_verdict(rows, "dp")
    assert out.verdict == FAILS and "not enough" in out.evidence


def test_a_threshold_found_on_even_that_fails_on_odd_gives_fails():
    """Failures above 2 on every draw, and on odd draws also at small values: the threshold the even half
    suggests is refuted by the odd half (a rule that searched all draws would find a smaller one)."""
    rows = _rows(400, lambda i, v: v > 2.0 or (i % 2 == 1 and v < 0.3 and i % 5 == 0))
    out = sweep_verdict(rows, "dp")
    assert out.verdict == FAILS and "not confirmed" in out.evidence and "odd (confirming) half" in out.evidence


def test_the_certificate_is_a_condition_and_preferred_when_asked():
    # Failures scattered over the whole range (no threshold), none among the certified draws.
    rows = _rows(500, lambda i, v: i % 7 == 3 and i % 4 != 0, certified=lambda i, v: i % 4 == 0)
    out = sweep_verdict(rows, "dp", prefer_certificate=True)
    assert out.verdict == CONDITIONAL and "certificate" in out.condition
    assert out.inside == (125, 125)
    # A certified draw that fails on the odd half refutes the certificate candidate.
    rows[25].update(status="timeout", success=False, certified=True)
    assert "certificate" not in (sweep_verdict(rows, "dp", prefer_certificate=True).condition or "")


def test_the_shipped_certified_sweep_is_noise_free_around_the_experiment_goal():
    spec = load_spec(shipped_sweeps()["certified"])
    assert spec.n_runs >= 2000 and spec.methods[0] == "dp"
    cfg = run_config(spec, 0)
    assert cfg.sensing.pixel_noise_px == 0.0
    assert list(cfg.scenario.desired_pose) == list(run_config(spec, 1).scenario.desired_pose)
    budgets = row_budgets  # the prediction check reads each run's duration and hold from the stored spec
    assert callable(budgets)

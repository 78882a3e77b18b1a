"""bvs_theory.experiments.reproduce and the accuracy table: files, cache, verdicts from numbers."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from bvs_theory.engine.results import SimResult
from bvs_theory.experiments import fig11_feature_errors, fig12_pose_errors, runs, table_accuracy
from bvs_theory.experiments.reproduce import ReproduceReport, expected_files, reproduce
from bvs_theory.experiments.runs import RUNS, RunCache, read_csv

DESIRED = np.array([680.3, -114.1, 269.5, 46.9, 89.2, 52.2])
S_STAR = np.array([764.7, 460.0, -0.3, 298.4, 225.0, -86.5])


def fake_result(e_final=(0.0, 0.0, 0.0, 0.0, 0.0), dpos_mm=(0.0, 0.0, 0.0), status="converged",
                message="all errors under tolerance for 1.0 s", k=3) -> SimResult:
    """A fabricated run of k samples ending at ``desired + dpos`` with final error ``e_final``."""
    t = np.linspace(0.0, 1.0, k)
    pose = np.tile(DESIRED, (k, 1))
    pose[:, :3] += np.linspace(10.0, 0.0, k)[:, None]
    pose[-1, :3] = DESIRED[:3] + np.asarray(dpos_mm)
    e = np.tile(np.linspace(50.0, 0.0, k)[:, None], (1, 5))
    e[-1] = e_final
    s = np.tile(S_STAR, (k, 1))
    s[:, [0, 3, 1, 2, 5]] += e  # s - s* in s order, consistent with e = (u1, u2, v1, th1, th2)
    z = np.zeros((k, 6))
    nan = np.full(k, np.nan)
    given = dict(t_s=t, q=z, dq=z, tau_Nm=np.full((k, 6), np.nan), pose_mm_deg=pose, s_true=s, s_measured=s,
                 e=e, e_measured=e, dx_cmd=np.zeros((k, 5)), V=nan, vdot_measured=nan, vdot_paper=nan,
                 vdot_theory=nan, controller_us=np.full(k, 12.0), s_star=S_STAR, desired_pose_mm_deg=DESIRED,
                 signs=np.ones(5), J0=np.eye(5), status=status, message=message,
                 time_to_converge_s=0.5 if status == "converged" else None,
                 metadata={"method": "dp", "level": "cartesian", "p2_offset_mm": [0.0, 0.0, 80.0]})
    # any other (newer) time series of SimResult: NaN, unused here
    for f in dataclasses.fields(SimResult):
        if f.name not in given and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            given[f.name] = np.full(k, np.nan)
    return SimResult(**given)


# --- verdicts come from the numbers -----------------------------------------------------------

def test_verdict_pass():
    v = table_accuracy.verdict(fake_result(e_final=(0.4, -0.9, 0.2, 0.5, -0.3), dpos_mm=(0.2, -0.3, 0.1)))
    assert v.passed and v.image_ok and v.position_ok and v.line_direction_ok
    assert v.text.startswith("PASS")


def test_verdict_two_pixel_error_misses_the_bound():
    v = table_accuracy.verdict(fake_result(e_final=(2.0, 0.0, 0.0, 0.0, 0.0)))
    assert not v.passed and v.image_ok is False and v.position_ok
    assert "MISS" in v.text and "u1 2 px" in v.text
    v = table_accuracy.verdict(fake_result(e_final=(0.0, 0.0, 0.0, 0.0, -1.5)))
    assert v.image_ok is False and "th2 -1.5 deg" in v.text


def test_verdict_position_and_status():
    v = table_accuracy.verdict(fake_result(dpos_mm=(0.0, 1.2, 0.0)))
    assert v.image_ok and v.position_ok is False and "Y 1.2 mm" in v.text
    v = table_accuracy.verdict(fake_result(status="timeout", message="not converged within 20.0 s"))
    assert not v.passed and v.image_ok and "NOT CONVERGED (timeout)" in v.text
    assert "within bounds" in v.text
    empty = fake_result().replace(t_s=np.zeros(0), e=np.zeros((0, 5)), pose_mm_deg=np.zeros((0, 6)),
                                  s_true=np.zeros((0, 6)), status="ik_failed", message="start-up: unreachable")
    v = table_accuracy.verdict(empty)
    assert v.image_ok is None and not v.passed and "ik_failed" in v.text



def test_verdict_line_direction():
    """The marker line is the tool's z axis: theta + 1.5 deg turns it by 1.5 deg (Rx Ry(theta + d) Rz z
    = Rx Ry(theta) (sin d, 0, cos d)), a miss; phi + 5 deg turns the tool about the line, unseen: a pass."""
    base = fake_result()
    tilted, rolled = base.pose_mm_deg.copy(), base.pose_mm_deg.copy()
    tilted[-1, 4] += 1.5
    rolled[-1, 5] += 5.0
    v = table_accuracy.verdict(base.replace(pose_mm_deg=tilted))
    assert v.image_ok and v.position_ok and v.line_direction_ok is False and not v.passed
    assert "line direction 1.5 deg" in v.text
    assert table_accuracy.verdict(base.replace(pose_mm_deg=rolled)).passed
    # Fig. 12's orientation errors of the same poses: the full rotation error sees both turns.
    tilt_cols = fig12_pose_errors.pose_error_columns(base.replace(pose_mm_deg=tilted))
    roll_cols = fig12_pose_errors.pose_error_columns(base.replace(pose_mm_deg=rolled))
    assert tilt_cols["line_direction_err_deg"][-1] == pytest.approx(1.5)
    assert tilt_cols["rotation_err_deg"][-1] == pytest.approx(1.5)
    assert roll_cols["line_direction_err_deg"][-1] == pytest.approx(0.0, abs=1e-9)
    assert roll_cols["rotation_err_deg"][-1] == pytest.approx(5.0)
    # The other xyz triple of the desired rotation, (psi + 180, 180 - theta, phi + 180): no error at all
    # (docs/theory/conventions.md: errors on rotation matrices, never by subtracting Euler angles).
    twin = base.pose_mm_deg.copy()
    psi, theta, phi = DESIRED[3:]
    twin[-1, 3:] = (psi + 180.0 - 360.0, 180.0 - theta, phi + 180.0 - 360.0)
    twin_cols = fig12_pose_errors.pose_error_columns(base.replace(pose_mm_deg=twin))
    assert twin_cols["rotation_err_deg"][-1] == pytest.approx(0.0, abs=1e-6)
    assert twin_cols["line_direction_err_deg"][-1] == pytest.approx(0.0, abs=1e-6)
    assert table_accuracy.verdict(base.replace(pose_mm_deg=twin)).passed

def test_table_has_one_row_per_run_and_reports_failures(tmp_path):
    results = {"sim_dp": fake_result(e_final=(2.0, 0, 0, 0, 0)),
               "exp_kp-kalman": fake_result(),
               "exp_dp": fake_result(status="joint_limit", message="q[5] outside the limits at t = 5.4 s")}
    rows = table_accuracy.data(results)
    md = table_accuracy.markdown(rows)
    main_table = md.split("## Final errors and verdicts")[1].split("##")[0]
    body = [line for line in main_table.splitlines() if line.startswith("| `")]
    assert [line.split("`")[1] for line in body] == list(results)
    assert "MISS: u1 2 px" in body[0] and "PASS" in body[1] and "**joint_limit**" in body[2]
    failed = md.split("## Runs that did not converge")[1].split("##")[0]
    assert "`exp_dp`: **joint_limit**: q[5] outside the limits at t = 5.4 s" in failed and "not errors" in failed
    assert "(0.3, -0.7, -0.5, 0.0, 0.3, -0.1)" in md  # the paper's sim DP pose error beside ours
    path = table_accuracy.write_csv_table(tmp_path / "t.csv", rows)
    lines = path.read_text().splitlines()
    assert len(lines) == 1 + len(results)
    header = lines[0].split(",")
    assert {"final_e_u1_px", "final_X_err_mm", "final_line_direction_err_deg", "controller_us_per_step",
            "paper_pose_error_X_mm", "verdict", "status", "message"} <= set(header)


def test_paper_numbers_match_theory_table():
    """Simulation errors are final - desired; the experiment's are desired - final (DP's Y excepted)."""
    sim_final, sim_des = np.array([680.6, -114.8, 269.0, 46.9, 89.5, 52.1]), DESIRED
    np.testing.assert_allclose(table_accuracy.PAPER[("sim", "dp")]["pose_error"], sim_final - sim_des, atol=1e-9)
    s_final = np.array([386.9, 522.2, 177.4, 527.8, 226.4, -96.7])
    s_des = np.array([387.2, 522.3, 177.4, 527.1, 226.4, -96.6])
    np.testing.assert_allclose(table_accuracy.PAPER[("sim", "dp")]["feature_error"], s_final - s_des, atol=1e-9)
    exp_des = np.array([333.4, -275.7, 408.6, -91.8, 35.5, 175.0])
    dp, kp = np.array([333.4, -275.8, 409.0, -91.9, 35.4, 175.0]), np.array([333.9, -276.0, 409.0, -92.3, 35.7, 174.1])
    np.testing.assert_allclose(table_accuracy.PAPER[("exp", "kp-kalman")]["pose_error"], exp_des - kp, atol=1e-9)
    quoted = np.array(table_accuracy.PAPER[("exp", "dp")]["pose_error"])
    expected = exp_des - dp
    expected[1] = -expected[1]  # the quoted DP Y error has the other sign (see PAPER_NOTES)
    np.testing.assert_allclose(quoted, expected, atol=1e-9)
    assert any("Y" in note and "sign" in note for note in table_accuracy.PAPER_NOTES)
    s_exp_final = np.array([676.1, 442.5, -1.3, 423.0, 339.8, 88.3])
    s_exp_des = np.array([676.2, 442.8, -1.4, 422.6, 340.3, 88.3])
    np.testing.assert_allclose(table_accuracy.PAPER[("exp", "dp")]["feature_error"], s_exp_final - s_exp_des,
                               atol=1e-9)


# --- the cache: no simulation runs twice -------------------------------------------------------

def test_cache_simulates_each_run_once(tmp_path, monkeypatch):
    calls = []

    def fake_simulate(config, **kwargs):
        calls.append((config.source, config.controller.method, config.controller.level))
        return fake_result()

    monkeypatch.setattr(runs, "simulate", fake_simulate)
    cache = RunCache(tmp_path)
    fig11_feature_errors.main(tmp_path, cache=cache)
    fig12_pose_errors.main(tmp_path, cache=cache)
    assert len(calls) == 1 and calls[0][1:] == ("dp", "cartesian")
    assert (tmp_path / "runs" / "sim_dp.npz").is_file() and len(cache.saved) == 2
    with pytest.raises(KeyError, match="unknown run"):
        cache.get("sim_nope")


def test_prefetch_runs_the_missing_runs_in_one_batch(tmp_path, monkeypatch):
    batches = []

    def fake_batch(configs, **kwargs):
        batches.append([(c.controller.method, c.controller.level) for c in configs])
        return [fake_result() for _ in configs]

    monkeypatch.setattr(runs, "simulate_batch", fake_batch)
    monkeypatch.setattr(runs, "simulate", lambda *a, **k: pytest.fail("a prefetched run simulated again"))
    cache = RunCache(tmp_path)
    cache.prefetch(["sim_dp", "exp_kp-kalman", "sim_dp"])
    cache.prefetch(["sim_dp"])  # already there: no batch
    assert batches == [[("dp", "cartesian"), ("kp-kalman", "cartesian")]]
    assert cache.get("exp_kp-kalman").status == fake_result().status


def test_quick_caps_the_duration():
    cfg = RunCache(quick=True).config("sim")
    assert cfg.scenario.duration_s == runs.QUICK_DURATION_S
    assert cfg.raw["scenario"]["duration_s"] == runs.QUICK_DURATION_S
    assert RunCache().config("sim").scenario.duration_s == 20.0


# --- the whole thing ---------------------------------------------------------------------------

@pytest.mark.slow
def test_reproduce_quick_writes_every_file(tmp_path, capsys):
    report = reproduce(tmp_path, quick=True, progress=False)
    assert isinstance(report, ReproduceReport) and report.quick
    with pytest.raises(AttributeError):
        report.wall_time_s = 0.0  # frozen
    assert set(report.summaries) == set(RUNS) and set(report.verdicts) == set(RUNS)
    assert set(report.paths) == set(expected_files(tmp_path))
    for path in expected_files(tmp_path):
        assert path.is_file() and path.stat().st_size > 0, path
        if path.suffix == ".png":
            assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        elif path.suffix == ".csv" and path.parent == tmp_path and not path.name.startswith("table"):
            table = read_csv(path)
            assert table and all(np.issubdtype(v.dtype, np.floating) for v in table.values())
    md = (tmp_path / "table_accuracy.md").read_text()
    main_table = md.split("## Final errors and verdicts")[1].split("##")[0]
    assert sum(line.startswith("| `") for line in main_table.splitlines()) == len(RUNS)
    assert len((tmp_path / "table_accuracy.csv").read_text().splitlines()) == 1 + len(RUNS)
    # quick runs stop at 2 s: they are reported as not converged, with status and message
    for name, summary in report.summaries.items():
        if summary["status"] != "converged":
            assert f"`{name}`: **{summary['status']}**: {summary['message']}" in md
            assert name in report.failed_runs
    # traceability: the saved run reproduces the figure's CSV
    saved = SimResult.load(tmp_path / "runs" / "sim_dp")
    csv = read_csv(tmp_path / "fig11_feature_errors.csv")
    np.testing.assert_array_equal(csv["u1_err_px"][: saved.t_s.size], saved.e[:, 0])
    meta = json.loads((tmp_path / "runs" / "sim_dp.json").read_text())
    assert meta["metadata"]["run_name"] == "sim_dp" and meta["metadata"]["quick"] is True
    out = capsys.readouterr().out
    assert str(tmp_path) in out and "table_accuracy.md" in out
    # the claims ledger: the proofs decide their rows; quick runs are no evidence, so their rows are open
    from bvs_theory.cli import main as bvs

    verdicts = {c.id: c.verdict for c in report.claims}
    assert verdicts["P1"] == "holds" and verdicts["pairing"] == "fails"
    assert verdicts["sim-dp"] == verdicts["global-stability"] == "open"
    assert bvs(["claims", "--results", str(tmp_path)]) == 0
    table = capsys.readouterr().out
    assert table.startswith("id") and f"{len(report.claims)} claims:" in table and "--quick" in table

"""The findings report: its numbers come from the runs and the analyses, its CSVs are what is plotted."""

import json

import numpy as np
import pytest

from bvs_theory.experiments import findings
from bvs_theory.experiments.runs import RunCache, read_csv
from bvs_theory.vision.analysis import pairing_along_path


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("findings")
    cache = RunCache(out, quick=True)
    return out, cache, findings.main(out, cache=cache)


def test_files_and_sections(written):
    out, _, paths = written
    assert {p.name for p in paths} == {"findings_pairing.png", "findings_pairing.csv", "findings_lyapunov.png",
                                       "findings_lyapunov.csv", "findings_jacobian.png", "findings_jacobian.csv",
                                       "findings.md", "findings.json"}
    assert all(p.stat().st_size > 0 for p in paths)
    text = (out / "findings.md").read_text()
    for heading in ("## 1.", "## 2.", "## 3.", "## 4.", "## 5."):
        assert heading in text
    assert "nan" not in text.lower()
    saved = json.loads((out / "findings.json").read_text())  # the same numbers as data
    assert saved["lyapunov"]["samples"] > 0 and f"{saved['lyapunov']['samples']} samples" in text
    rows = [row for row in text.splitlines() if row.startswith(("| simulation |", "| experiment |"))]
    assert [f["consistent"] for f in saved["paper_consistency"]] == ["| **no** |" not in row for row in rows]


def test_pairing_csv_is_the_analysis_along_the_run(written):
    out, cache, _ = written
    csv = read_csv(out / "findings_pairing.csv")
    run = cache.get("sim_dp")
    cfg = cache.config("sim")
    stats = pairing_along_path(cfg.rig(), run.pose_mm_deg, cfg.markers.p2_offset_m)
    assert np.array_equal(csv["t_s"], run.t_s)
    assert np.array_equal(csv["dth1_drotX_deg_per_deg"], stats.paired[:, 3])
    assert np.array_equal(csv["sigma_min"], stats.sigma_min)


def test_plotted_lines_are_the_csv_columns(written):
    out, cache, _ = written
    from bvs_theory import plots

    for stem, data_fn, plot_fn in (
        ("findings_pairing", lambda: findings.pairing_data(cache.get("sim_dp"), cache.config("sim").rig(),
                                                           cache.config("sim").markers.p2_offset_m),
         plots.plot_pairing),
        ("findings_lyapunov", lambda: findings.lyapunov_data(cache.get("exp_dp_torque")), plots.plot_vdot),
        ("findings_jacobian", lambda: {f"{sc}_{k}": v for sc in ("sim", "exp")
                                       for k, v in findings.jacobian_error_data(cache, sc).items()},
         plots.plot_jacobian_error),
    ):
        csv = read_csv(out / f"{stem}.csv")
        fig = plot_fn(data_fn())
        lines = [line for ax in fig.axes for line in ax.lines if line.get_gid()]
        assert lines
        for line in lines:  # CSV columns of unequal length are padded with NaN
            y, column = np.asarray(line.get_ydata()), csv[line.get_gid()]
            assert np.array_equal(y, column[: y.size], equal_nan=True) and np.isnan(column[y.size:]).all()


def test_evidence_numbers_come_from_the_runs(written):
    _, cache, _ = written
    ev = findings.evidence(cache)
    torque = cache.get("sim_dp_torque")
    assert ev["sim_dp_torque"]["status"] == torque.status
    assert ev["sim_dp_torque"]["q6_end_deg"] == pytest.approx(np.degrees(torque.q[-1, 5]))
    assert ev["pairing"]["goal_line_angle_to_world_x_deg"] == pytest.approx(0.80, abs=0.01)
    assert [f.consistent for f in ev["paper_consistency"]] == [False, True, True, False]
    assert [g["torque_kp"] for g in ev["torque_gain_scan"]] == [kp for kp, _ in findings.TORQUE_GAIN_SCAN]
    ly = ev["lyapunov"]
    run = cache.get("exp_dp_torque")
    # the five samples at each end are left out (one-sided differences there)
    vdot_measured, vdot_theory, vdot_paper = run.vdot_measured[5:-5], run.vdot_theory[5:-5], run.vdot_paper[5:-5]
    finite = np.isfinite(vdot_measured) & np.isfinite(vdot_theory) & np.isfinite(vdot_paper)
    measured = vdot_measured[finite]
    assert ly["samples"] == measured.size
    assert ly["fraction_vdot_positive"] == pytest.approx(np.count_nonzero(measured > 0) / measured.size)
    assert ly["max_vdot_measured"] == pytest.approx(measured.max())
    # The finding: dV/dt > 0 somewhere, while the paper's -dq^T Kd dq <= 0 everywhere, so the paper's
    # expression misses by at least the largest positive value.
    assert ly["fraction_vdot_positive"] > 0 and np.all(vdot_paper[finite] <= 0)
    assert ly["max_abs_measured_minus_paper"] >= ly["max_vdot_measured"]
    assert ly["max_abs_measured_minus_theory"] < 0.05 * ly["max_abs_measured"]


def test_jacobian_error_is_zero_for_the_oracle(written):
    """Cross-check: the oracle's J_hat is the true Jacobian at the frame's pose, so without latency its
    'estimate error' must vanish (with latency it is the lag of one frame)."""
    _, cache, _ = written
    data = findings.jacobian_error_data(cache, "sim", methods=("kp-oracle",))  # no latency in sim
    err = data["kp-oracle_relative_error"]
    # 1e-8, not 0: the recorded pose passes through xyz Euler angles, ill-conditioned at theta = 89 deg.
    assert np.nanmax(err) < 1e-8 and np.isfinite(err[1:]).all()

"""The sweep engine on Dask: determinism, resume after a kill, error rows, show, maps."""

from __future__ import annotations

import copy
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from bvs_theory.cli import main
from bvs_theory.config import load_config
from bvs_theory.core.tomlio import to_toml
from bvs_theory.engine.batch import simulate
from bvs_theory.sweep.engine import SweepError, load_results, result_row, run_chunk, run_sweep
from bvs_theory.sweep.maps import paired_outcomes, success_vs, wilson_interval, write_maps
from bvs_theory.sweep.spec import parse_spec

SPEC = {
    "sweep": {"base": "paper_exp.toml", "methods": ["dp", "kp-broyden"], "levels": ["cartesian"], "samples": 3,
              "seed": 3},
    "fixed": {"scenario.duration_s": 2.5, "controller.hold_s": 0.2},
    "grid": {"sensing.latency_frames": [0, 1]},
    "random": {"scenario.initial_pose": {"around_desired": {"distance_mm": [3, 15], "rotation_deg": [0.5, 2]}},
               "sensing.pixel_noise_px": {"uniform": [0.0, 0.5]}},
}


def _rows(table: pd.DataFrame) -> pd.DataFrame:
    return table.drop(columns="wall_s").reset_index(drop=True)


@pytest.fixture(scope="module")
def client():
    """One 2-worker LocalCluster for the module (a start costs seconds)."""
    from dask.distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as c:
        yield c


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    return run_sweep(parse_spec(SPEC), tmp_path_factory.mktemp("serial") / "s", workers=0, progress=False)


def test_serial_rows_are_complete_and_deterministic(serial, tmp_path):
    table = serial.table
    assert table["run_id"].tolist() == list(range(12))
    assert set(table["status"]) <= {"converged", "timeout"} and table["success"].any()
    again = run_sweep(parse_spec(copy.deepcopy(SPEC)), tmp_path / "again", workers=0, progress=False, chunk_size=5)
    pd.testing.assert_frame_equal(_rows(again.table), _rows(table))
    for column in ("scenario.initial_pose[0]", "scenario.initial_pose.distance_mm", "sensing.pixel_noise_px",
                   "sensing.latency_frames", "sensing.seed"):
        assert column in table.columns
    # paired: both methods of a draw share every drawn value
    drawn = [c for c in table.columns if "." in c]
    assert (table.groupby("draw")[drawn].nunique() == 1).all().all()


def test_two_worker_dask_run_gives_the_serial_rows(serial, client, tmp_path):
    report = run_sweep(parse_spec(SPEC), tmp_path / "dask", client=client, progress=False, chunk_size=2)
    assert report.ran == 12 and report.skipped == 0
    pd.testing.assert_frame_equal(_rows(report.table), _rows(serial.table))
    assert len(client.scheduler_info()["workers"]) == 2
    stored = pd.read_parquet(tmp_path / "dask" / "results.parquet")
    pd.testing.assert_frame_equal(_rows(stored), _rows(serial.table))
    assert len(pd.read_csv(tmp_path / "dask" / "results.csv")) == 12


def test_maps_drawn_by_the_workers_are_the_maps_drawn_here(serial, client, tmp_path):
    """write_maps with the cluster's client: the same files (the workers write the PNGs), the same CSVs."""
    here, there = tmp_path / "here", tmp_path / "there"
    here.mkdir(), there.mkdir()
    varied = parse_spec(SPEC).varied()
    local = write_maps(here, serial.table, varied, name="toy")
    remote = write_maps(there, serial.table, varied, name="toy", client=client)
    assert sorted(p.name for p in local) == sorted(p.name for p in remote)
    pngs = [p for p in remote if p.suffix == ".png"]
    assert len(pngs) >= 3 and all(p.is_file() and p.stat().st_size > 10_000 for p in pngs)
    for path in local:
        if path.suffix in (".csv", ".md"):
            assert (there / path.name).read_text() == path.read_text()


def test_resume_after_kill_equals_an_uninterrupted_sweep(serial, tmp_path):
    """SIGKILL a ``bvs sweep run`` half-way, run the same command again: same rows, none twice."""
    spec = dict(copy.deepcopy(SPEC), sweep={**SPEC["sweep"], "samples": 6})  # 24 runs, chunks of 8
    spec["fixed"]["scenario.duration_s"] = 4.0
    path = tmp_path / "spec.toml"
    path.write_text(to_toml(spec))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "bvs_theory.cli", "sweep", "run", str(path), "--out", str(out), "--workers", "0",
           "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while not list((out / "chunks").glob("rows-*.parquet")) and time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read().decode()
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    partial = pd.concat([pd.read_parquet(p) for p in (out / "chunks").glob("rows-*.parquet")])
    assert 0 < len(partial) < 24 and not (out / "results.parquet").exists()
    assert subprocess.run(cmd, capture_output=True).returncode == 0
    resumed = pd.read_parquet(out / "results.parquet")
    assert resumed["run_id"].tolist() == list(range(24))  # sorted, each once
    fresh = run_sweep(parse_spec(spec, spec_dir=tmp_path), tmp_path / "fresh", workers=0, progress=False)
    pd.testing.assert_frame_equal(_rows(resumed), _rows(fresh.table))


def test_resume_skips_stored_runs_and_refuses_another_spec(serial):
    again = run_sweep(parse_spec(SPEC), serial.out_dir, workers=0, progress=False)
    assert (again.skipped, again.ran) == (12, 0)
    other = parse_spec(dict(copy.deepcopy(SPEC), sweep={**SPEC["sweep"], "seed": 4}))
    with pytest.raises(SweepError, match="holds another sweep"):
        run_sweep(other, serial.out_dir, workers=0, progress=False)


def test_a_run_that_raises_becomes_an_error_row(monkeypatch):
    """A law that raises inside the chunk's lockstep batch: the batch's runs are run on their own, and only
    the runs of that law become error rows."""
    from bvs_theory.control import kp

    spec = parse_spec(SPEC)

    def planted(cls, *args, **kwargs):
        raise FloatingPointError("planted failure")

    monkeypatch.setattr(kp.BroydenLaw, "stack", classmethod(planted))
    rows = run_chunk(spec, [0, 1, 2, 3])
    assert [r["status"] for r in rows][1::2] == ["error", "error"]
    assert rows[1]["message"].startswith("FloatingPointError: planted failure") and rows[1]["success"] is False
    assert [r["status"] for r in rows][0::2] != ["error", "error"]


def test_impossible_draws_are_invalid_setup():
    far = dict(copy.deepcopy(SPEC), random={"scenario.initial_pose": {
        "around_desired": {"distance_mm": [3000, 3000], "rotation_deg": [0, 1]}}})
    rows = run_chunk(parse_spec(far), [0, 1])
    assert [r["status"] for r in rows] == ["invalid_setup"] * 2
    assert "initial_pose not visible" in rows[0]["message"]


def test_show_prints_a_config_that_simulate_reproduces(serial, tmp_path, capsys):
    row = serial.table.iloc[5]
    assert main(["sweep", "show", str(serial.out_dir), "5"]) == 0
    path = tmp_path / "run5.toml"
    path.write_text(capsys.readouterr().out)
    cfg = load_config(path)
    assert (cfg.controller.method, cfg.controller.level) == (row["method"], row["level"])
    again = result_row(simulate(cfg))
    assert again["status"] == row["status"]
    # The row came from a lockstep batch (batched kinematics and solves: round-off apart from serial)
    for key in ("max_feature_error", "final_position_error_mm", "final_line_direction_error_deg"):
        assert again[key] == pytest.approx(row[key], abs=1e-9)
    assert again["time_to_converge_s"] == row["time_to_converge_s"] or np.isnan(row["time_to_converge_s"])


def test_show_and_plot_errors_exit_2(serial, tmp_path, capsys):
    assert main(["sweep", "show", str(serial.out_dir), "99"]) == 2
    assert "run id 99 out of range" in capsys.readouterr().err
    assert main(["sweep", "plot", str(tmp_path)]) == 2
    assert "not a sweep directory" in capsys.readouterr().err


# --- maps ------------------------------------------------------------------------------------

def test_wilson_interval_matches_newcombe_1998():
    """Newcombe (1998), Stat. Med. 17:857-872, Table II, method 3 (Wilson 1927 score interval)."""
    k, n = np.array([81, 15, 0, 1]), np.array([263, 148, 20, 29])
    lo, hi = wilson_interval(k, n)
    np.testing.assert_allclose(lo, [0.2553, 0.0624, 0.0, 0.0061], atol=5e-5)
    np.testing.assert_allclose(hi, [0.3662, 0.1605, 0.1611, 0.1718], atol=5e-5)
    assert np.isnan(wilson_interval(0, 0)[0])


def test_maps_count_paired_outcomes_and_exclude_invalid_runs(tmp_path):
    rows = []
    for draw, (dp, kp) in enumerate([(True, True), (True, False), (False, True), (False, False), (True, False)]):
        rows += [{"run_id": 2 * draw, "draw": draw, "method": "dp", "level": "cartesian", "status": "converged",
                  "success": dp, "time_to_converge_s": 1.0 + draw, "x": float(draw)},
                 {"run_id": 2 * draw + 1, "draw": draw, "method": "kp-kalman", "level": "cartesian",
                  "status": "converged", "success": kp, "time_to_converge_s": 2.0, "x": float(draw)}]
    rows.append({"run_id": 10, "draw": 5, "method": "dp", "level": "cartesian", "status": "invalid_setup",
                 "success": False, "time_to_converge_s": np.nan, "x": 9.0})
    table = pd.DataFrame(rows)
    paired = paired_outcomes(table).iloc[0]
    assert (paired["draws"], paired["both"], paired["reference_only"], paired["other_only"],
            paired["neither"]) == (5, 1, 2, 1, 1)
    by_x = success_vs(table, "x")
    assert by_x["n"].sum() == 10  # the invalid row is not rated
    files = write_maps(tmp_path, table, ["x"], name="toy")
    assert "exclude `invalid_setup` (1 runs: impossible draws)" in (tmp_path / "summary.md").read_text()
    assert {p.suffix for p in files} == {".csv", ".png", ".md"}


def test_loading_reads_the_merge_unless_a_chunk_is_newer(serial):
    out = serial.out_dir
    merged = out / "results.parquet"
    before = merged.stat().st_mtime_ns
    assert len(load_results(out)) == 12 and merged.stat().st_mtime_ns == before  # read, not written again
    chunk = sorted((out / "chunks").glob("rows-*.parquet"))[0]
    os.utime(chunk, ns=(before + 10**9, before + 10**9))  # a chunk stored after the merge
    assert len(load_results(out)) == 12 and merged.stat().st_mtime_ns > before  # merged again


def test_plot_redraws_the_maps_from_stored_rows(serial, capsys):
    assert main(["sweep", "plot", str(serial.out_dir)]) == 0
    out = serial.out_dir
    assert (out / "summary.md").is_file() and (out / "map_paired.png").is_file()
    heat = pd.read_csv(out / "map_heatmap.csv")
    assert set(heat["method"]) == {"dp", "kp-broyden"}
    assert len(load_results(out)) == 12


def test_reproduce_stores_full_sweeps_where_the_claims_ledger_reads_them(tmp_path, monkeypatch):
    """``bvs reproduce --sweeps`` writes ``<out>/sweeps/<name>/results.parquet`` (shrunk here to stay fast)."""
    from bvs_theory.experiments import convergence_maps
    from bvs_theory.sweep.spec import load_spec

    monkeypatch.setattr(convergence_maps, "load_spec", lambda path: convergence_maps.reduced(load_spec(path),
                                                                                           quick=True))
    dirs = convergence_maps.run_shipped(tmp_path, full=True, workers=0, names=["gains"])
    assert dirs == {"gains": tmp_path / "sweeps" / "gains"}
    table = pd.read_parquet(tmp_path / "sweeps" / "gains" / "results.parquet")
    for column in ("run_id", "method", "level", "status", "success", "time_to_converge_s", "max_feature_error",
                   "final_position_error_mm", "final_line_direction_error_deg", "wall_s", "message",
                   "sensing.latency_frames", "controller.gain_per_s.scale", "controller.gain_per_s[0]"):
        assert column in table.columns
    assert "## gains" in (tmp_path / "convergence_maps.md").read_text()


@pytest.mark.slow
def test_run_on_an_existing_scheduler(serial, tmp_path):
    """``--scheduler ADDRESS``: a cluster started apart with ``dask scheduler`` / ``dask worker``."""
    import json
    import shutil

    dask_cli = shutil.which("dask", path=os.path.dirname(sys.executable))
    file = tmp_path / "scheduler.json"
    scheduler = subprocess.Popen([dask_cli, "scheduler", "--port", "0", "--no-dashboard", "--scheduler-file",
                                  str(file)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    worker = None
    try:
        deadline = time.monotonic() + 60
        while not file.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        worker = subprocess.Popen([dask_cli, "worker", "--scheduler-file", str(file), "--nthreads", "1",
                                   "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        spec = tmp_path / "spec.toml"
        spec.write_text(to_toml(SPEC))
        assert main(["sweep", "run", str(spec), "--out", str(tmp_path / "out"), "--scheduler",
                     json.loads(file.read_text())["address"], "--quiet"]) == 0
        pd.testing.assert_frame_equal(_rows(load_results(tmp_path / "out")), _rows(serial.table))
    finally:
        for proc in (worker, scheduler):
            if proc is not None:
                proc.terminate()
                proc.wait(timeout=30)


def test_log_uniform_scale_factors_are_binned_in_log():
    factors = np.geomspace(0.1, 10.0, 60)
    table = pd.DataFrame({"run_id": range(60), "draw": range(60), "method": "dp", "level": "cartesian",
                          "status": "converged", "success": factors > 1, "g.scale": factors, "g": factors})
    log_bins = success_vs(table, "g.scale", bins=4)
    np.testing.assert_allclose(log_bins["bin_lo"], [0.1, 10 ** -0.5, 1.0, 10 ** 0.5])
    assert log_bins["n"].tolist() == [15, 15, 15, 15] and log_bins["rate"].tolist() == [0, 0, 1, 1]
    linear = np.histogram(factors, bins=np.linspace(0.1, 10.0, 5))[0]  # equal widths in linear
    assert success_vs(table, "g", bins=4)["n"].tolist() == linear.tolist()


def test_torque_level_runs_of_a_chunk_go_through_one_lockstep_batch(monkeypatch):
    """The chunk's torque-level runs are one simulate_batch call, and each row equals serial simulate's."""
    import bvs_theory.sweep.engine as sweep_engine
    from bvs_theory.sweep.spec import run_config

    torque = dict(copy.deepcopy(SPEC), fixed={"scenario.duration_s": 0.5, "controller.hold_s": 0.1,
                                              "controller.rate_hz": 1000.0})
    torque["sweep"] = {**torque["sweep"], "methods": ["dp"], "levels": ["torque"]}
    spec = parse_spec(torque)
    calls = []
    real = sweep_engine.simulate_batch

    def spy(configs, **kw):
        calls.append(len(configs))
        return real(configs, **kw)

    monkeypatch.setattr(sweep_engine, "simulate_batch", spy)
    ids = [0, 1, 2]
    rows = run_chunk(spec, ids)
    assert calls == [3]
    for run_id, row in zip(ids, rows, strict=True):
        expected = result_row(simulate(run_config(spec, run_id)))
        assert row["status"] == expected["status"] and row["message"] == expected["message"]
        for key in ("max_feature_error", "final_position_error_mm", "final_line_direction_error_deg"):
            assert row[key] == pytest.approx(expected[key], rel=1e-9, abs=1e-9), key


@pytest.mark.slow
def test_proofs_put_each_dp_start_certificate_in_its_row(monkeypatch):
    """``[sweep] proofs``: the Cartesian DP rows get the start certificate of their own config, the others the
    not-proved columns; a spec without it has no such columns."""
    import bvs_theory.sweep.engine as sweep_engine
    from bvs_theory.certificates.trajectory import certify_start
    from bvs_theory.sweep.spec import run_config

    table = copy.deepcopy(SPEC)
    table["sweep"] = {**table["sweep"], "samples": 1, "proofs": True, "certificates": False}
    table["fixed"] = {**table["fixed"], "sensing.pixel_noise_px": 0.0}
    table["grid"] = {"sensing.latency_frames": [1]}
    table["random"] = {k: v for k, v in table["random"].items() if k != "sensing.pixel_noise_px"}
    spec = parse_spec(table)
    calls = []
    real = sweep_engine.certify_start
    monkeypatch.setattr(sweep_engine, "certify_start", lambda config, **kw: calls.append(1) or real(config, **kw))
    rows = run_chunk(spec, list(range(spec.n_runs)))
    dp = [r for r in rows if r["method"] == "dp"]
    other = [r for r in rows if r["method"] != "dp"]
    assert len(calls) == len(dp) == 1 and other
    expected = certify_start(run_config(spec, dp[0]["run_id"]))
    assert dp[0]["proved"] == expected.proved and dp[0]["proof_reason"] == expected.reason
    assert dp[0]["proved"] and dp[0]["proof_reason"] == "" and dp[0]["proved_ticks"] == expected.ticks_bound
    assert all(r["proved"] is False and np.isnan(r["proved_ticks"]) for r in other)
    without = parse_spec(copy.deepcopy(SPEC))
    assert "proved" not in run_chunk(without, [0])[0]


def test_the_proof_check_counts_law_failures_apart_from_the_arms():
    from bvs_theory.sweep.maps import proof_check

    rows = pd.DataFrame({
        "run_id": [0, 1, 2, 3, 4, 5], "method": ["dp"] * 5 + ["kp-kalman"], "level": ["cartesian"] * 6,
        "status": ["converged", "joint_limit", "timeout", "converged", "timeout", "timeout"],
        "success": [True, False, False, False, False, False],
        "proved": [True, True, True, True, False, True],
    })
    check = proof_check(rows, None)
    assert (check.proved, check.noise_free, check.successes, check.converged_outside_bounds) == (4, 4, 1, 1)
    assert check.arm_failures["joint_limit"] == 1 and check.law_failures == [2]  # 4: not proved, 5: not DP
    assert "FAILS" in check.sentence()
    noisy = pd.DataFrame({"pixel_noise_px": [0.0, 0.0, 0.5, 0.0]}, index=[0, 1, 2, 3])
    assert proof_check(rows, noisy).law_failures == [] and "holds" in proof_check(rows, noisy).sentence()
    assert proof_check(rows.drop(columns="proved"), None) is None

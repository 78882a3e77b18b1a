"""The marker sweep: its rows come from the analysis and the runs of the swapped configurations."""

import numpy as np
import pytest

from bvs_theory.experiments import marker_sweep
from bvs_theory.experiments.runs import RunCache, read_csv
from bvs_theory.vision.analysis import pairing_along_path


def test_with_marker_changes_only_the_marker(paper_config):
    cfg = marker_sweep.with_marker(paper_config, (80.0, 0.0, 0.0))
    assert cfg.markers.p2_offset_mm == (80.0, 0.0, 0.0) and cfg.raw["markers"]["p2_offset_mm"] == [80.0, 0.0, 0.0]
    assert cfg.camera1 == paper_config.camera1 and cfg.camera2 == paper_config.camera2


@pytest.mark.slow
def test_quick_sweep_files_and_numbers(tmp_path):
    cache = RunCache(tmp_path, quick=True)
    md, csv = marker_sweep.main(tmp_path, cache=cache)
    data = read_csv(csv)
    n = 2 * len(marker_sweep.SWEEP_METHODS)
    assert len(data["converged"]) == n and md.read_text().count("| tool") == n
    cfg = marker_sweep.with_marker(cache.config("sim"), marker_sweep.OFFSETS_MM["tool x"])
    stats = pairing_along_path(cfg.rig(), [cfg.scenario.initial_pose, cfg.scenario.desired_pose],
                               cfg.markers.p2_offset_m)
    rows = data["placement_index"] == 1
    assert np.all(data["dth1_drotX_start"][rows] == stats.paired[0, 3])
    assert np.all(data["sigma_min_goal"][rows] == stats.sigma_min[1])
    # Finding: with p2 on the tool x axis the paired sensitivity changes sign along the path.
    assert stats.paired[0, 3] * stats.paired[1, 3] < 0

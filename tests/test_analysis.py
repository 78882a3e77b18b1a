"""Analyses of the paper's printed numbers and of its feature pairing."""

import numpy as np
import pytest

from bvs_theory.core.geometry import pose_mm_deg_to_position_rotation
from bvs_theory.vision import analysis
from bvs_theory.vision.analysis import PAPER_SCENARIOS, fit_paper_extrinsics, pairing_along_path
from bvs_theory.vision.camera import Camera, Intrinsics, camera2_rotation


def test_fit_recovers_a_known_camera(monkeypatch):
    """Cross-check: pixels synthesised by the camera model are fitted back to the true centre."""
    k = Intrinsics.from_sensor((1024, 768), (4.8, 3.6), 12.0)
    t = np.array([-0.6, -0.3, 2.2])
    poses = PAPER_SCENARIOS["simulation"]["poses"]
    pts = np.array([pose_mm_deg_to_position_rotation(p)[0] for p in poses])
    uv, _ = Camera(k, camera2_rotation(np.radians(60)), t).project(pts)
    s = np.zeros((2, 6))
    s[:, 3:5] = uv
    monkeypatch.setitem(analysis.PAPER_SCENARIOS, "synthetic", {"poses": poses, "s": s})
    fit = fit_paper_extrinsics("synthetic", 2)
    assert fit.consistent and max(abs(r) for r in fit.residual_px) < 1e-3
    # Two points give 4 equations for 3 unknowns: the centre is determined.
    assert fit.position_mm == pytest.approx(t * 1e3, abs=0.5)


def test_paper_numbers_contradict_the_conventions_for_two_cameras():
    """Finding: sign(u1 - u0) = sign(Xw - x1) rules out the printed simulation u1 values, and
    sign(u2 - u0) = -sign(Yw - y2) the printed experiment u2 values, for any camera centre."""
    sim1 = fit_paper_extrinsics("simulation", 1)
    exp2 = fit_paper_extrinsics("experiment", 2)
    assert not sim1.consistent and "impossible" in sim1.reason
    assert not exp2.consistent and "impossible" in exp2.reason
    # The other two are reproducible to a few px: the text's numbers are not all wrong.
    assert fit_paper_extrinsics("simulation", 2).consistent
    assert fit_paper_extrinsics("experiment", 1).consistent


def test_bad_arguments():
    with pytest.raises(ValueError, match="scenario"):
        fit_paper_extrinsics("nope", 1)
    with pytest.raises(ValueError, match="camera"):
        fit_paper_extrinsics("simulation", 3)


def test_pairing_collapses_at_the_paper_goal(paper_config):
    """Finding: at the simulation's desired pose the marker line is 0.8 deg from world x, so
    rot X hardly moves th1 and the 5 x 5 image Jacobian is nearly singular."""
    start, goal = PAPER_SCENARIOS["simulation"]["poses"]
    stats = pairing_along_path(paper_config.rig(), [start, goal], paper_config.markers.p2_offset_m)
    assert stats.paired[0, 3] > 1.0 and abs(stats.paired[1, 3]) < 0.02  # dth1/drotX, deg/deg
    assert stats.sigma_min[0] > 0.5 and stats.sigma_min[1] < 0.02
    assert stats.dominance[1, 3] < 0.1  # th1 responds more to another axis than to rot X
    # Translations keep their pairing: du1/dX > 0, du2/dY < 0 (P1, P2), each dominating its row.
    assert np.all(stats.paired[:, 0] > 0) and np.all(stats.paired[:, 1] < 0)
    assert np.all(stats.dominance[:, :2] > 5)

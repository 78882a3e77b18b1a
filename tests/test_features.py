"""Image features, their error and their image Jacobian (docs/theory/features.md, docs/theory/properties.md)."""

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from strategies import PAPER_INTRINSICS, finite, misaligned_rig, rotation_matrix, workspace_pose_mm_deg

from bvs_theory.core.geometry import pose_mm_deg_to_position_rotation, skew, wrap_deg
from bvs_theory.vision.camera import bi_axial_rig
from bvs_theory.vision.features import (
    feature_error5,
    feature_rates,
    features,
    features_of_pose,
    image_jacobian,
    image_jacobian5,
    marker_points,
    select5,
)

OFFSET = np.array([0.0, 0.0, 0.08])
PAPER_POSES = np.array([[242.8, -439.6, 368.7, 46.9, 36.0, 0.0], [680.3, -114.1, 269.5, 46.9, 89.2, 52.2],
                        [257.7, -190.3, 406.0, -68.3, 35.3, 166.4], [333.4, -275.7, 408.6, -91.8, 35.5, 175.0]])


def test_paper_poses_visible_in_both_cameras(paper_config, paper_rig):
    # experiments/configs/paper.toml promises every docs/theory/scenarios.md pose visible with 150 px margin.
    res = features_of_pose(paper_rig, PAPER_POSES, paper_config.markers.p2_offset_m, margin_px=150)
    assert res.visible.all() and res.valid.all()


def test_features_by_hand():
    # Orthogonal configuration (psi = 0), camera 1 at the origin, camera 2 at (-2, 0, 0).
    rig = bi_axial_rig(PAPER_INTRINSICS, (0, 0, 0), (-2.0, 0, 0), 0.0, 0.0)
    res = features(rig, [0.0, 2.0, 0.0], np.eye(3), OFFSET)
    u1, v1, th1, u2, v2, th2 = res.s[0]
    # p1 on camera 1's axis; p2 0.08 m above it: v decreases (image-down = -z), th1 = -90 deg.
    assert (u1, v1, th1) == pytest.approx((512, 384, -90))
    # Camera 2: Xc2 = -Yw = -2, Zc2 = Xw + 2 = 2: u2 = 2560 * (-1) + 512 = -2048 (outside).
    assert (u2, v2, th2) == pytest.approx((-2048, 384, -90))
    assert res.visible[0].tolist() == [True, False]
    assert [e["kind"] for e in res.events(0)] == ["outside_image"]


def test_marker_points():
    R = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    p1, p2 = marker_points([1, 2, 3], R, [0.1, 0, 0])
    assert np.allclose(p1, [1, 2, 3]) and np.allclose(p2, [1, 2.1, 3])


def test_batch_equals_loop(paper_rig):
    poses = np.random.default_rng(1).uniform([200, -450, 250, -180, -90, -180], [700, -100, 450, 180, 90, 180],
                                             (20, 6))
    batch = features_of_pose(paper_rig, poses, OFFSET).s
    for i, pose in enumerate(poses):
        assert np.allclose(features_of_pose(paper_rig, pose, OFFSET).s[0], batch[i], equal_nan=True)


def test_behind_camera_gives_null_features_and_event(paper_rig):
    res = features_of_pose(paper_rig, [480, -2100, 1020, 0, 0, 0], OFFSET)  # behind camera 1
    assert np.isnan(res.s[0, :3]).all() and np.isfinite(res.s[0, 3:]).all()
    assert res.events(0)[0]["kind"] == "behind_camera" and res.events(0)[0]["camera"] == 1


def test_segment_angle_is_in_the_half_open_interval():
    """docs/theory/features.md: th in (-180, 180]; a segment pointing to -u gives +180 even when dv is -0.0."""
    from bvs_theory.vision.features import features_from_pixels

    uv = np.zeros((2, 2, 2, 2))
    uv[0, 0, 1] = (-5.0, -0.0)
    uv[1, 0, 1] = (0.0, -5.0)
    s, _ = features_from_pixels(uv, np.ones((2, 2), dtype=bool))
    assert s[0, 2] == 180.0 and s[1, 2] == -90.0


def test_degenerate_line_is_an_event():
    # p2 straight behind p1 along camera 1's optical axis (world +y at psi1 = 0).
    rig = bi_axial_rig(PAPER_INTRINSICS, (0, 0, 0), (-2, 0, 0), 0.0, 0.0)
    R_axis_along_y = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]])  # tool z -> world y
    res = features(rig, [0.0, 2.0, 0.0], R_axis_along_y, OFFSET)
    assert np.isnan(res.s[0, 2]) and res.degenerate[0, 0]
    assert "degenerate_line" in [e["kind"] for e in res.events(0)]
    assert not res.valid[0]


def test_feature_error_wraps_angles():
    s_star = np.array([387.2, 522.3, 177.4, 527.1, 226.4, -96.6])  # paper's desired s (docs/theory/scenarios.md)
    s = np.array([386.9, 522.2, -179.0, 527.8, 226.4, 175.0])
    e = feature_error5(s, s_star)
    assert e == pytest.approx([-0.3, 0.7, -0.1, 3.6, -88.4])
    assert select5(s_star).tolist() == [387.2, 527.1, 522.3, 177.4, -96.6]


def test_feature_error_of_half_a_turn_is_plus_180_and_leaves_its_inputs_alone():
    """docs/theory/features.md: angle errors in (-180, 180]; an error of exactly -180 deg is +180. The wrap is
    done in place on the error, never on the features it was computed from."""
    s = np.array([[0.0, 0.0, -90.0, 0.0, 0.0, 180.0], [0.0, 0.0, 90.0, 0.0, 0.0, -90.0]])
    s_star = np.array([0.0, 0.0, 90.0, 0.0, 0.0, 0.0])
    s_before, star_before = s.copy(), s_star.copy()
    e = feature_error5(s, s_star)
    np.testing.assert_array_equal(e[:, 3:], [[180.0, 180.0], [0.0, -90.0]])
    np.testing.assert_array_equal(s, s_before)
    np.testing.assert_array_equal(s_star, star_before)
    np.testing.assert_array_equal(feature_error5(s[0], s_star), e[0])  # one pose as a (6,) vector


@given(finite(-720, 720), finite(-720, 720))
def test_angle_error_is_the_short_way_round(a, b):
    e = feature_error5([0, 0, a, 0, 0, b], [0, 0, b, 0, 0, a])[3:]
    assert np.all(np.abs(e) <= 180)
    assert np.allclose(np.cos(np.radians(e)), np.cos(np.radians([a - b, b - a])), atol=1e-9)


@st.composite
def rig_and_pose(draw):
    """Ideal rigs with any tilts in +-60 deg around the paper's, poses in the paper's workspace."""
    psi1 = math.radians(draw(finite(-60, 20)))
    psi2 = math.radians(draw(finite(20, 80)))
    rig = bi_axial_rig(PAPER_INTRINSICS, (0.48, -2.0, 1.02), (-0.62, -0.31, 2.23), psi1, psi2)
    return rig, draw(workspace_pose_mm_deg())


@given(rig_and_pose(), finite(-300, 300))
def test_property1_u1_increases_with_xw(rig_pose, dx_mm):
    """docs/theory/properties.md P1: du1 = ax dXw / Zc1 with Zc1 > 0, so sign(du1) = sign(dXw)."""
    rig, pose = rig_pose
    assume(abs(dx_mm) > 1e-3)
    moved = pose + [dx_mm, 0, 0, 0, 0, 0]
    res = features_of_pose(rig, np.stack([pose, moved]), OFFSET)
    assume(res.in_front[:, 0].all())
    assert np.sign(res.s[1, 0] - res.s[0, 0]) == np.sign(dx_mm)


@given(rig_and_pose(), finite(-300, 300))
def test_property2_u2_decreases_with_yw(rig_pose, dy_mm):
    """docs/theory/properties.md P2: du2 = -ax dYw / Zc2, so sign(du2) = -sign(dYw)."""
    rig, pose = rig_pose
    assume(abs(dy_mm) > 1e-3)
    moved = pose + [0, dy_mm, 0, 0, 0, 0]
    res = features_of_pose(rig, np.stack([pose, moved]), OFFSET)
    assume(res.in_front[:, 1].all())
    assert np.sign(res.s[1, 3] - res.s[0, 3]) == -np.sign(dy_mm)


def _rotate(R, w, eps):
    """exp(eps [w]x) R by Rodrigues' formula (w a 3-vector, not necessarily unit)."""
    theta = np.linalg.norm(w) * eps
    if theta == 0:
        return R
    K = skew(w / np.linalg.norm(w))
    return (np.eye(3) + np.sin(theta) * K + (1 - np.cos(theta)) * K @ K) @ R


@given(misaligned_rig(), workspace_pose_mm_deg(), rotation_matrix())
def test_jacobian_matches_central_differences(rig, pose, R):
    p, _ = pose_mm_deg_to_position_rotation(pose)
    res = features(rig, p, R, OFFSET)
    assume(res.in_front.all() and not res.degenerate.any())
    # Keep the segment at least 5 px long so that the angle's derivative is well conditioned.
    lengths = np.linalg.norm(res.uv_px[0, :, 1] - res.uv_px[0, :, 0], axis=-1)
    assume(lengths.min() > 5)
    J = image_jacobian(rig, p, R, OFFSET)[0]
    h = 1e-6
    for k in range(6):
        twist = np.eye(6)[k]
        plus = features(rig, p + h * twist[:3], _rotate(R, twist[3:], h), OFFSET).s[0]
        minus = features(rig, p - h * twist[:3], _rotate(R, twist[3:], -h), OFFSET).s[0]
        diff = plus - minus
        diff[[2, 5]] = wrap_deg(diff[[2, 5]])
        fd = diff / (2 * h)
        scale = np.maximum(1.0, np.abs(J[:, k]))
        assert np.all(np.abs(fd - J[:, k]) / scale < 1e-4), (k, fd, J[:, k])


@given(misaligned_rig(), workspace_pose_mm_deg(), rotation_matrix(),
       st.lists(finite(-1.0, 1.0), min_size=6, max_size=6))
def test_feature_rates_are_the_jacobian_times_the_twist(rig, pose, R, twist):
    """Two computations of ds/dt: the projection-matrix derivative of feature_rates against the
    point Jacobians (intrinsics and world2cam) that image_jacobian assembles."""
    p, _ = pose_mm_deg_to_position_rotation(pose)
    res = features(rig, p, R, OFFSET)
    assume(res.in_front.all() and not res.degenerate.any())
    J = image_jacobian(rig, p, R, OFFSET)[0]
    rates = feature_rates(rig, p, R, OFFSET, twist)[0]
    np.testing.assert_allclose(rates, J @ twist, rtol=1e-9, atol=1e-9 * np.abs(J).max())


def test_jacobian5_is_the_selected_block(paper_rig):
    p, R = pose_mm_deg_to_position_rotation(PAPER_POSES[1])
    J = image_jacobian(paper_rig, p, R, OFFSET)[0]
    J5 = image_jacobian5(paper_rig, p, R, OFFSET)[0]
    assert J5.shape == (5, 5)
    assert J5[0, 0] == J[0, 0] and J5[1, 1] == J[3, 1] and J5[2, 2] == J[1, 2]
    assert J5[3, 3] == J[2, 3] and J5[4, 4] == J[5, 5] and J5[4, 3] == J[5, 3]
    # P1-P2 in Jacobian form: du1/dX = ax/Zc1 > 0, du2/dY = -ax/Zc2 < 0.
    res = features(paper_rig, p, R, OFFSET)
    assert J5[0, 0] == pytest.approx(2560 / res.depth_m[0, 0, 0])
    assert J5[1, 1] == pytest.approx(-2560 / res.depth_m[0, 1, 0])


# --- visibility pieces that each must be able to fail on their own -------------------
# Orthogonal configuration (psi = 0): camera 1 at the origin looks along world +y (image-down
# = -z); camera 2 at (-2, 2, 0) looks along world +x, its x axis along -y (docs/theory/cameras.md), so a
# point (0, 2, 0) is on both optical axes, 2 m from each lens.
ORTHO = bi_axial_rig(PAPER_INTRINSICS, (0, 0, 0), (-2.0, 2.0, 0.0), 0.0, 0.0)


def test_p2_behind_a_camera_makes_its_features_undefined():
    # p1 5 cm in front of camera 1, p2 8 cm further along world -y: 3 cm behind the lens.
    R_tool_z_to_minus_y = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]])  # third column (0, -1, 0)
    res = features(ORTHO, [0.0, 0.05, 0.0], R_tool_z_to_minus_y, OFFSET)
    assert res.depth_m[0, 0] == pytest.approx([0.05, -0.03])
    assert not res.in_front[0, 0] and res.in_front[0, 1]
    assert np.isnan(res.s[0, :3]).all() and np.isfinite(res.s[0, 3:]).all()
    assert [e["kind"] for e in res.events(0) if e["camera"] == 1] == ["behind_camera"]
    assert not res.valid[0]


def test_degenerate_line_in_a_visible_pose_is_not_valid():
    # p2 = p1 + 8 cm along world +y: along camera 1's line of sight, seen sideways by camera 2.
    R_tool_z_to_plus_y = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0.0]])  # third column (0, 1, 0)
    res = features(ORTHO, [0.0, 2.0, 0.0], R_tool_z_to_plus_y, OFFSET)
    assert res.visible[0].tolist() == [True, True]  # both markers inside both images
    # camera 2: p2 has Xc2 = -0.08 m at Zc2 = 2 m -> u2(p2) = 512 - 2560 * 0.04 = 409.6 px
    assert res.uv_px[0, 1, 1] == pytest.approx([409.6, 384.0])
    assert res.degenerate[0].tolist() == [True, False]
    assert not res.valid[0]
    assert [e["kind"] for e in res.events(0)] == ["degenerate_line"]


def test_features_of_pose_passes_the_margin_on():
    # p1 = (0.38, 2, 0): u1 = 2560 * 0.38 / 2 + 512 = 998.4 px, 25.6 px from camera 1's right edge.
    pose = [380.0, 2000.0, 0.0, 0.0, 0.0, 0.0]
    assert features_of_pose(ORTHO, pose, OFFSET).in_image[0].tolist() == [True, True]
    assert features_of_pose(ORTHO, pose, OFFSET, margin_px=30.0).in_image[0].tolist() == [False, True]
    assert features_of_pose(ORTHO, pose, OFFSET, margin_px=20.0).in_image[0].tolist() == [True, True]

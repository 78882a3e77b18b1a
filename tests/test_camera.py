"""Camera model and bi-axial configuration (docs/theory/cameras.md, paper eqs. 1-7)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import PAPER_INTRINSICS, finite, misaligned_rig

from bvs_theory.vision.camera import (
    Camera,
    Intrinsics,
    bi_axial_rig,
    cam2pixel,
    camera1_rotation,
    camera2_rotation,
    world2cam,
)


def test_paper_intrinsics():
    # docs/theory/cameras.md: 1024 x 768 px, 4.8 x 3.6 mm, f = 12 mm -> ax = ay = 2560 px, (u0, v0) = (512, 384).
    k = Intrinsics.from_sensor((1024, 768), (4.8, 3.6), 12.0)
    assert (k.ax_px, k.ay_px, k.u0_px, k.v0_px) == pytest.approx((2560, 2560, 512, 384))
    assert (k.width_px, k.height_px) == (1024, 768)


def test_intrinsics_reject_bad_values():
    with pytest.raises(ValueError, match="ax_px and ay_px must be > 0"):
        Intrinsics(0.0, 1.0, 0, 0, 10, 10)
    with pytest.raises(ValueError, match="> 0"):
        Intrinsics.from_sensor((1024, 768), (4.8, 3.6), -1.0)


def test_hand_computed_projections():
    k = PAPER_INTRINSICS
    # Camera 1, psi1 = 0, at the origin, looks along +y; image-down = -z.
    c1 = Camera(k, camera1_rotation(0.0), (0, 0, 0))
    uv, z = c1.project([0.1, 2.0, 0.05])
    # Xc = 0.1, Yc = -0.05, Zc = 2 -> u = 2560*0.05 + 512 = 640, v = -2560*0.025 + 384 = 320.
    assert uv == pytest.approx([640.0, 320.0])
    assert z == pytest.approx(2.0)
    # Camera 2, psi2 = 60 deg, at the origin; P = (1, 0.1, -1):
    # Xc = -0.1, Yc = -sin60 - (-1) cos60... = -0.8660 + 0.5 = -0.3660, Zc = cos60 + sin60 = 1.3660.
    c2 = Camera(k, camera2_rotation(math.radians(60)), (0, 0, 0))
    uv, z = c2.project([1.0, 0.1, -1.0])
    zc = 0.5 + math.sqrt(3) / 2
    assert z == pytest.approx(zc)
    assert uv == pytest.approx([2560 * -0.1 / zc + 512, 2560 * (0.5 - math.sqrt(3) / 2) / zc + 384])


def test_tilt_signs_of_theory():
    # psi1 < 0 makes camera 1 look down; psi2 > 0 makes camera 2 look down (docs/theory/cameras.md).
    assert camera1_rotation(math.radians(-20))[2, 2] < 0
    assert camera2_rotation(math.radians(60))[2, 2] < 0
    # Camera 1's x axis is world x; camera 2's is -world y, for any tilt.
    assert np.allclose(camera1_rotation(0.7)[:, 0], [1, 0, 0])
    assert np.allclose(camera2_rotation(0.7)[:, 0], [0, -1, 0])


@given(finite(-1.2, 1.2), finite(-1.2, 1.2), st.lists(finite(-3, 3), min_size=9, max_size=9))
def test_camera_coordinates_match_theory_closed_forms(psi1, psi2, v):
    """docs/theory/cameras.md: Xc1 = Xw - x1, Zc1 = (Yw - y1) cos psi1 + (Zw - z1) sin psi1;
    Xc2 = -(Yw - y2), Zc2 = (Xw - x2) cos psi2 - (Zw - z2) sin psi2."""
    P, t1, t2 = np.array(v[:3]), np.array(v[3:6]), np.array(v[6:])
    rig = bi_axial_rig(PAPER_INTRINSICS, t1, t2, psi1, psi2)
    Pc1 = rig.camera1.world2cam(P)
    Pc2 = rig.camera2.world2cam(P)
    d1, d2 = P - t1, P - t2
    assert Pc1[0] == pytest.approx(d1[0], abs=1e-12)
    assert Pc1[2] == pytest.approx(d1[1] * math.cos(psi1) + d1[2] * math.sin(psi1), abs=1e-12)
    assert Pc2[0] == pytest.approx(-d2[1], abs=1e-12)
    assert Pc2[2] == pytest.approx(d2[0] * math.cos(psi2) - d2[2] * math.sin(psi2), abs=1e-12)


@given(misaligned_rig(), st.lists(finite(-1, 1), min_size=3, max_size=3))
def test_projection_matrix_agrees_with_structured_projection(rig, v):
    """Camera.project (homogeneous, through K [R^T | -R^T t]) = cam2pixel(world2cam(P)) (eqs. 3, 7)."""
    P = np.array([0.45, -0.3, 0.35]) + np.array(v) * 0.3
    for cam in rig.cameras:
        uv, z = cam.project(P)
        Pc = world2cam(P, cam.R_wc, cam.t_wc_m)
        assert z == pytest.approx(Pc[2], rel=1e-12)
        assert uv == pytest.approx(cam2pixel(Pc, cam.intrinsics), rel=1e-9, abs=1e-9)


def test_projection_is_vectorised():
    rig = bi_axial_rig(PAPER_INTRINSICS, (0.48, -2, 1.02), (-0.62, -0.31, 2.23), -0.35, 1.05)
    P = np.random.default_rng(0).normal(0.4, 0.2, (7, 3))
    uv, z = rig.camera1.project(P)
    assert uv.shape == (7, 2) and z.shape == (7,)
    for i in range(7):
        assert np.allclose(rig.camera1.project(P[i])[0], uv[i])


def test_misalignment_is_applied_about_the_camera_axes():
    # A roll c about the camera's own z axis rotates the image about the principal point.
    k = PAPER_INTRINSICS
    c = math.radians(10)
    ideal = Camera(k, camera1_rotation(0.0), (0, 0, 0))
    rolled = Camera(k, camera1_rotation(0.0, (0, 0, c)), (0, 0, 0))
    P = np.array([0.1, 2.0, 0.05])
    d_ideal = ideal.project(P)[0] - [512, 384]
    d_rolled = rolled.project(P)[0] - [512, 384]
    # Pc' = Rz(c)^T Pc: the image point turns by -c.
    expected = np.array([[math.cos(c), math.sin(c)], [-math.sin(c), math.cos(c)]]) @ d_ideal
    assert d_rolled == pytest.approx(expected)


def test_visibility_front_and_margin():
    cam = Camera(PAPER_INTRINSICS, camera1_rotation(0.0), (0, 0, 0))
    assert cam.visible([0.0, 2.0, 0.0])  # principal point
    assert not cam.visible([0.0, -2.0, 0.0])  # behind
    # u = 2560 * 0.38 / 2 + 512 = 998.4: inside, but not with a 30 px margin.
    assert cam.visible([0.38, 2.0, 0.0])
    assert not cam.visible([0.38, 2.0, 0.0], margin_px=30)


def test_camera_rejects_non_rotation():
    with pytest.raises(ValueError, match="not a rotation"):
        Camera(PAPER_INTRINSICS, np.diag([1.0, 1.0, -1.0]), (0, 0, 0))
    with pytest.raises(ValueError, match="finite"):
        Camera(PAPER_INTRINSICS, np.eye(3), (0, np.nan, 0))


@pytest.mark.parametrize(("P", "uv"), [
    # camera 1 at the origin, psi1 = 0, Zc = 2 m: 0.28 m off axis is 2560 * 0.14 = 358.4 px off centre
    ((0.0, 2.0, 0.28), (512.0, 25.6)),    # top edge (image-down = -z)
    ((0.0, 2.0, -0.28), (512.0, 742.4)),  # bottom edge
    ((-0.38, 2.0, 0.0), (25.6, 384.0)),   # left edge
    ((0.38, 2.0, 0.0), (998.4, 384.0)),   # right edge
])
def test_margin_applies_on_every_side(P, uv):
    """Each point is 25.6 px inside one border: visible with a 20 px margin, not with 30 px."""
    cam = Camera(PAPER_INTRINSICS, camera1_rotation(0.0), (0, 0, 0))
    assert cam.project(P)[0] == pytest.approx(uv)
    assert cam.visible(P) and cam.visible(P, margin_px=20.0)
    assert not cam.visible(P, margin_px=30.0)


def test_a_point_on_the_lens_plane_is_in_no_image():
    """Zc = 0 gives inf or NaN pixels (0/0); neither is inside an image (margin 0 or not), in a
    Camera and in a Rig, and the NaN of one coordinate is not lost in the test of both."""
    cam = Camera(PAPER_INTRINSICS, camera1_rotation(0.0), (0, 0, 0))
    on_plane = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])  # Pc = (0, 0, 0) and (0.1, 0, 0): Zc = 0
    uv, depth = cam.project(on_plane)
    assert depth.tolist() == [0.0, 0.0]
    assert np.isnan(uv[0]).all() and uv[1, 0] == np.inf and np.isnan(uv[1, 1])
    for margin in (0.0, 10.0):
        assert not cam.in_image(uv, margin).any()
        # a NaN u with a valid v (and the reverse) is outside
        assert cam.in_image([[np.nan, 300.0], [300.0, np.nan], [300.0, 300.0]], margin).tolist() == [False, False, True]
    rig = bi_axial_rig(PAPER_INTRINSICS, (0.0, 0.0, 0.0), (-2.0, 0.0, 0.0), 0.0, 0.0)
    uv_rig, depth_rig = rig.project(np.array([[0.1, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    assert depth_rig[:, 0].tolist() == [0.0, 0.0]  # camera 1's lens plane
    assert not rig.in_image(uv_rig)[:, 0].any()

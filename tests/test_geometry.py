"""Rotations, xyz Euler angles and poses (docs/theory/conventions.md)."""

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from strategies import euler_deg, finite, rotation_matrix

from bvs_theory.core.geometry import (
    Rx,
    Ry,
    Rz,
    cross3,
    direction_error_rad,
    euler_xyz_to_matrix,
    matrix_to_euler_xyz,
    pose_to_transform,
    rotation_error_rad,
    skew,
    transform_to_pose,
    wrap_deg,
)


def test_elementary_rotations_textbook():
    # Right-handed rotations by 90 deg (e.g. Siciliano et al., Robotics, eq. 2.6-2.8).
    assert np.allclose(Rx(np.pi / 2) @ [0, 1, 0], [0, 0, 1])
    assert np.allclose(Ry(np.pi / 2) @ [0, 0, 1], [1, 0, 0])
    assert np.allclose(Rz(np.pi / 2) @ [1, 0, 0], [0, 1, 0])
    assert Rx([0.1, 0.2]).shape == (2, 3, 3)


def test_euler_order_is_x_then_y_then_z():
    a, b, c = 0.3, -0.4, 1.1
    assert np.allclose(euler_xyz_to_matrix([a, b, c]), Rx(a) @ Ry(b) @ Rz(c))
    assert not np.allclose(euler_xyz_to_matrix([a, b, c]), Rz(c) @ Ry(b) @ Rx(a))


@given(euler_deg())
def test_euler_round_trip_on_matrices(e_deg):
    R = euler_xyz_to_matrix(np.radians(e_deg))
    back = euler_xyz_to_matrix(matrix_to_euler_xyz(R))
    assert np.allclose(back, R, atol=1e-9)


@given(euler_deg())
def test_euler_angles_recovered_away_from_singularity(e_deg):
    psi, theta, phi = e_deg
    assume(abs(abs(theta) - 90) >= 1 and abs(abs(psi) - 180) >= 1e-6 and abs(abs(phi) - 180) >= 1e-6)
    assert np.allclose(np.degrees(matrix_to_euler_xyz(euler_xyz_to_matrix(np.radians(e_deg)))), e_deg, atol=1e-6)


def test_singular_euler_gives_a_valid_decomposition():
    R = euler_xyz_to_matrix(np.radians([30.0, 90.0, 20.0]))
    e = matrix_to_euler_xyz(R)
    assert e[2] == 0.0
    assert np.allclose(euler_xyz_to_matrix(e), R, atol=1e-12)


@given(euler_deg(), finite(-1000, 1000))
def test_pose_transform_round_trip(e_deg, x_mm):
    pose = np.array([x_mm, -x_mm / 2, 300.0, *e_deg])
    T = pose_to_transform(pose)
    assert np.allclose(T[:3, 3], pose[:3] / 1000)
    assert np.allclose(pose_to_transform(transform_to_pose(T)), T, atol=1e-12)


@given(rotation_matrix(), finite(-np.pi, np.pi))
def test_rotation_error_is_the_relative_angle(R, angle):
    axis = R[:, 0]
    # Rodrigues' rotation by `angle` about `axis`: the relative angle is |angle|.
    K = skew(axis)
    Q = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
    assert rotation_error_rad(R, Q @ R) == pytest.approx(abs(angle), abs=1e-7)


def test_rotation_error_near_euler_singularity_is_small():
    # The paper's desired orientation (theta = 89.2 deg) against 91 deg: 1.8 deg apart,
    # although psi and phi decompose very differently on each side of the singularity.
    Ra = euler_xyz_to_matrix(np.radians([46.9, 89.2, 52.2]))
    Rb = euler_xyz_to_matrix(np.radians([46.9, 91.0, 52.2]))
    assert np.degrees(rotation_error_rad(Ra, Rb)) == pytest.approx(1.8, abs=1e-9)


def test_direction_error():
    assert direction_error_rad([1, 0, 0], [0, 2, 0]) == pytest.approx(np.pi / 2)
    assert direction_error_rad([1, 0, 0], [-1, 0, 0]) == pytest.approx(np.pi)


@given(finite(-1e4, 1e4))
def test_wrap_deg_range_and_equivalence(a):
    w = wrap_deg(a)
    assert -180 < w <= 180
    assert np.isclose(np.cos(np.radians(w)), np.cos(np.radians(a)), atol=1e-9)


def test_wrap_deg_across_the_cut():
    # The paper's run goes from th1 = -121.8 deg to 177.4 deg: the wrapped error is 60.8 deg.
    assert wrap_deg(-121.8 - 177.4) == pytest.approx(60.8)
    assert wrap_deg(180.0) == 180.0
    assert wrap_deg(-180.0) == 180.0


def test_wrap_deg_in_place_keeps_the_half_open_interval():
    """``out=``: the same numbers written into the given array (here the input itself), and the
    interval (-180, 180] of docs/theory/features.md on both of its sides."""
    a = np.array([180.0, -180.0, 540.0, -540.0, 0.0, -0.0, 359.0, -359.0, -121.8 - 177.4, np.nan])
    expected = wrap_deg(a.copy())
    out = wrap_deg(a, out=a)
    assert out is a
    np.testing.assert_array_equal(a, expected)
    np.testing.assert_array_equal(a[:6], [180.0, 180.0, 180.0, 180.0, 0.0, 0.0])
    assert a[6] == pytest.approx(-1.0) and a[7] == pytest.approx(1.0) and a[8] == pytest.approx(60.8)
    assert np.isnan(a[9])


@given(rotation_matrix())
def test_rotation_vector_inverts_rodrigues(R):
    from bvs_theory.core.geometry import rotation_from_vector, rotation_vector

    w = rotation_vector(R)
    assert np.linalg.norm(w) <= np.pi + 1e-12
    assert np.allclose(rotation_from_vector(w), R, atol=1e-9)
    # Exactly pi (the case a naive vee(R - R^T) formula returns as zero).
    assert np.allclose(rotation_from_vector(rotation_vector(Rz(np.pi))), Rz(np.pi), atol=1e-12)
    assert np.allclose(rotation_from_vector(rotation_vector(Rx(np.pi - 1e-7) @ R @ R.T)), Rx(np.pi - 1e-7))
    # Small angles: w ~ vee(R - I).
    small = rotation_from_vector([1e-9, -2e-9, 3e-9])
    assert np.allclose(rotation_vector(small), [1e-9, -2e-9, 3e-9], rtol=1e-6, atol=1e-18)


def test_rotation_strategy_is_uniform_on_rotations():
    """The map behind strategies.rotation_matrix, fed uniform numbers, gives Haar-distributed
    rotations: the rotation angle a has CDF (a - sin a) / pi (uniform on SO(3)). The normalised
    cube sample it replaced fails the same test (a Kolmogorov-Smirnov check, 20000 draws each)."""
    from scipy import stats
    from strategies import quaternion_to_matrix, uniform_quaternion

    rng = np.random.default_rng(0)
    identity = np.eye(3)

    def angles(quaternions):
        R = np.array([quaternion_to_matrix(q) for q in quaternions])
        return rotation_error_rad(identity, R)

    def haar_cdf(a):
        return (a - np.sin(a)) / np.pi

    shoemake = angles([uniform_quaternion(*u) for u in rng.uniform(size=(20000, 3))])
    cube = angles(rng.uniform(-1.0, 1.0, size=(20000, 4)))
    assert stats.kstest(shoemake, haar_cdf).pvalue > 1e-3
    assert stats.kstest(cube, haar_cdf).pvalue < 1e-20


def test_rotations_agree_with_scipy():
    """Independent implementation (scipy.spatial.transform): intrinsic "XYZ" Euler angles are
    R = Rx(psi) Ry(theta) Rz(phi) (docs/theory/conventions.md); rotation vectors both ways, batched and single,
    including angles within 1e-3 of pi (the symmetric-part branch)."""
    from scipy.spatial.transform import Rotation

    from bvs_theory.core.geometry import rotation_from_vector, rotation_vector

    rng = np.random.default_rng(4)
    euler = rng.uniform([-np.pi, -np.pi / 2, -np.pi], [np.pi, np.pi / 2, np.pi], (200, 3))
    assert np.allclose(euler_xyz_to_matrix(euler), Rotation.from_euler("XYZ", euler).as_matrix(), atol=1e-12)
    axes = rng.normal(size=(300, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([rng.uniform(0, np.pi, 200), np.pi - rng.uniform(0, 1e-3, 100)])
    w = axes * angles[:, None]
    R = Rotation.from_rotvec(w).as_matrix()
    assert np.allclose(rotation_from_vector(w), R, atol=1e-12)
    batch = rotation_vector(R)
    assert np.allclose(batch, w, atol=1e-7)
    assert np.allclose([rotation_vector(r) for r in R], batch, atol=1e-9)


@given(finite(-1e3, 1e3))
def test_wrap_rad_range_and_equivalence(a):
    from bvs_theory.core.geometry import wrap_rad

    w = wrap_rad(a)
    assert -np.pi < w <= np.pi
    assert np.isclose(np.cos(w), np.cos(a), atol=1e-9) and np.isclose(np.sin(w), np.sin(a), atol=1e-9)
    assert wrap_rad(-np.pi) == np.pi and wrap_rad(np.pi) == np.pi


@given(st.lists(finite(-1e3, 1e3), min_size=6, max_size=6))
def test_cross3_is_numpy_cross_bit_for_bit(values):
    a, b = np.array(values[:3]), np.array(values[3:])
    np.testing.assert_array_equal(cross3(a, b), np.cross(a, b))
    stacked = np.stack([a, b, a + b])
    np.testing.assert_array_equal(cross3(stacked, stacked[::-1]), np.cross(stacked, stacked[::-1]))

"""The SymPy projection agrees with the NumPy camera code (so the two cannot drift apart)."""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest
import sympy as sp
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from bvs_theory.core.geometry import Rx, Ry, Rz, euler_xyz_to_matrix
from bvs_theory.prove import symbolic as S
from bvs_theory.vision.camera import camera1_rotation, camera2_rotation
from bvs_theory.vision.features import features

angle = st.floats(-math.pi, math.pi, allow_nan=False)
coord = st.floats(-3.0, 3.0, allow_nan=False)
tilt = st.floats(-1.4, 1.4, allow_nan=False)


def _num(M: sp.MatrixBase, subs: dict) -> np.ndarray:
    return np.array(M.subs(subs).evalf(), dtype=float)


@settings(max_examples=30)
@given(angle)
def test_elementary_rotations_match_geometry(a):
    t = sp.Symbol("t", real=True)
    for sym, num in ((S.rot_x, Rx), (S.rot_y, Ry), (S.rot_z, Rz)):
        np.testing.assert_allclose(_num(sym(t), {t: a}), num(a), atol=1e-12)


@settings(max_examples=30)
@given(angle, st.floats(-1.5, 1.5, allow_nan=False), angle)
def test_euler_xyz_matches_geometry(a, b, c):
    np.testing.assert_allclose(_num(S.euler_xyz(a, b, c), {}), euler_xyz_to_matrix([a, b, c]), atol=1e-12)


@settings(max_examples=30)
@given(tilt, tilt, st.tuples(*(st.floats(-0.2, 0.2, allow_nan=False),) * 3))
def test_camera_rotations_match_camera_module(psi1, psi2, mis):
    np.testing.assert_allclose(_num(S.camera_rotation(1), {S.psi_1: psi1}), camera1_rotation(psi1), atol=1e-12)
    np.testing.assert_allclose(_num(S.camera_rotation(2), {S.psi_2: psi2}), camera2_rotation(psi2), atol=1e-12)
    np.testing.assert_allclose(_num(S.camera_rotation(1, psi1, mis), {}), camera1_rotation(psi1, mis), atol=1e-12)
    np.testing.assert_allclose(_num(S.camera_rotation(2, psi2, mis), {}), camera2_rotation(psi2, mis), atol=1e-12)


def test_camera_coordinates_are_theory_section_3():
    c1, s1, c2, s2 = sp.cos(S.psi_1), sp.sin(S.psi_1), sp.cos(S.psi_2), sp.sin(S.psi_2)
    Pc1, Pc2 = S.camera_coordinates(1), S.camera_coordinates(2)
    expected1 = [S.X_w - S.x_1, s1 * (S.Y_w - S.y_1) - c1 * (S.Z_w - S.z_1),
                 c1 * (S.Y_w - S.y_1) + s1 * (S.Z_w - S.z_1)]
    expected2 = [-(S.Y_w - S.y_2), -s2 * (S.X_w - S.x_2) - c2 * (S.Z_w - S.z_2),
                 c2 * (S.X_w - S.x_2) - s2 * (S.Z_w - S.z_2)]
    for got, want in zip([*Pc1, *Pc2], expected1 + expected2, strict=True):
        assert sp.expand(got - want) == 0


def test_camera_argument_is_checked():
    with pytest.raises(ValueError, match="camera must be 1 or 2"):
        S.camera_rotation(3)
    with pytest.raises(ValueError, match="point feature"):
        S.feature("th1")
    with pytest.raises(ValueError, match="axis"):
        S.feature_difference("u1", "W")


def test_paper_values_match_paper_toml(paper_config):
    rig = paper_config.rig()
    k = rig.camera1.intrinsics
    v = S.PAPER_VALUES
    assert (v[S.a_x], v[S.a_y], v[S.u_0], v[S.v_0]) == (k.ax_px, k.ay_px, k.u0_px, k.v0_px)
    np.testing.assert_allclose([v[S.x_1], v[S.y_1], v[S.z_1]], rig.camera1.t_wc_m)
    np.testing.assert_allclose([v[S.x_2], v[S.y_2], v[S.z_2]], rig.camera2.t_wc_m)
    np.testing.assert_allclose(camera1_rotation(v[S.psi_1]), rig.camera1.R_wc, atol=1e-12)
    np.testing.assert_allclose(camera2_rotation(v[S.psi_2]), rig.camera2.R_wc, atol=1e-12)
    assert S.PAPER_IMAGE_SIZE_PX == (k.width_px, k.height_px)


def test_trig_reduce_decides_pythagoras():
    a, b = S.psi_1, S.psi_2
    assert S.is_identically_zero(sp.sin(a) ** 2 + sp.cos(a) ** 2 - 1)
    assert S.is_identically_zero(sp.sin(a + b) - sp.sin(a) * sp.cos(b) - sp.cos(a) * sp.sin(b))
    assert S.is_identically_zero(sp.sin(a) ** 4 - (1 - sp.cos(a) ** 2) ** 2)
    assert not S.is_identically_zero(sp.sin(a) ** 2 - sp.cos(a) ** 2)
    assert not S.is_identically_zero(sp.sin(a) * sp.cos(b) - sp.sin(b) * sp.cos(a))
    assert S.is_identically_zero((sp.sin(a) ** 2 + sp.cos(a) ** 2 - 1) / (S.X_w**2 + 1))


def test_feature_differences_have_the_theory_closed_forms():
    z1, z2 = S.previous_depth("u1"), S.previous_depth("u2")
    assert sp.simplify(S.feature_difference("u1", "X") - S.a_x * S.Delta / z1) == 0
    assert sp.simplify(S.feature_difference("u2", "Y") + S.a_x * S.Delta / z2) == 0
    z_after = S.current_depth("v1", "Z")
    assert S.is_identically_zero(S.feature_difference("v1", "Z") + S.a_y * S.Delta * (S.Y_w - S.y_1) / (z1 * z_after))


PAIRS = [(f, a) for f in ("u1", "v1", "u2", "v2") for a in ("X", "Y", "Z")]
_ORDER = [S.X_w, S.Y_w, S.Z_w, S.x_1, S.y_1, S.z_1, S.x_2, S.y_2, S.z_2, S.psi_1, S.psi_2, S.a_x, S.a_y, S.u_0, S.v_0,
          S.Delta]


@cache
def _difference_fn(name: str, axis: str):
    return sp.lambdify(_ORDER, S.feature_difference(name, axis))


def _theory_camera_coordinates(cam: int, P: np.ndarray, t: np.ndarray, psi: float) -> tuple[float, float, float]:
    """(Xc, Yc, Zc) of world point P from docs/theory/cameras.md written out by hand:
    camera 1: Xc = X - x1, Yc = sin psi1 (Y - y1) - cos psi1 (Z - z1),
              Zc = cos psi1 (Y - y1) + sin psi1 (Z - z1);
    camera 2: Xc = -(Y - y2), Yc = -sin psi2 (X - x2) - cos psi2 (Z - z2),
              Zc = cos psi2 (X - x2) - sin psi2 (Z - z2)."""
    dX, dY, dZ = (float(x) for x in P - t)
    c, s = math.cos(psi), math.sin(psi)
    if cam == 1:
        return dX, s * dY - c * dZ, c * dY + s * dZ
    return -dY, -s * dX - c * dZ, c * dX - s * dZ


@pytest.mark.parametrize(("name", "axis"), PAIRS)
@settings(max_examples=25)
@given(st.lists(coord, min_size=9, max_size=9), tilt, tilt, st.floats(500, 4000), st.floats(500, 4000),
       st.floats(-0.3, 0.3).filter(lambda d: abs(d) > 1e-4))
def test_closed_form_difference_matches_theory_projection(name, axis, xyz, psi1, psi2, ax, ay, step):
    """The SymPy difference and the NumPy one (``numeric_feature_difference``, camera.project) both
    equal the difference of the closed forms of docs/theory/properties.md, evaluated here without the library."""
    values = dict(zip([S.X_w, S.Y_w, S.Z_w, S.x_1, S.y_1, S.z_1, S.x_2, S.y_2, S.z_2], xyz, strict=True))
    values.update({S.psi_1: psi1, S.psi_2: psi2, S.a_x: ax, S.a_y: ay, S.u_0: 512.0, S.v_0: 384.0, S.Delta: step})
    cam = int(name[1])
    t = np.array(xyz[3:6] if cam == 1 else xyz[6:9])
    psi = psi1 if cam == 1 else psi2
    P0 = np.array(xyz[:3])
    P1 = P0 + step * np.eye(3)[S.AXES[axis]]
    before, after = _theory_camera_coordinates(cam, P0, t, psi), _theory_camera_coordinates(cam, P1, t, psi)
    assume(before[2] > 0.05 and after[2] > 0.05)
    # docs/theory/cameras.md eq. 3: u = ax Xc / Zc + u0, v = ay Yc / Zc + v0 (u0, v0 cancel in the difference)
    col, scale = (0, ax) if name[0] == "u" else (1, ay)
    expected = scale * (after[col] / after[2] - before[col] / before[2])
    assert _difference_fn(name, axis)(*[values[s] for s in _ORDER]) == pytest.approx(expected, rel=1e-9, abs=1e-9)
    assert S.numeric_feature_difference(name, axis, values) == pytest.approx(expected, rel=1e-9, abs=1e-9)


@settings(max_examples=40)
@given(st.tuples(st.floats(0.19, 0.73), st.floats(-0.49, -0.06), st.floats(0.22, 0.46)),
       st.tuples(angle, st.floats(-1.5, 1.5), angle), st.floats(0.02, 0.2))
def test_tangent_image_direction_gives_the_segment_angle(p, euler, length):
    """The angle of the segment p1 -> p2 equals atan2 of the tangent direction at p1 (P4, pairing)."""
    rig = S.rig_from_values({})
    R = euler_xyz_to_matrix(euler)
    offset = np.array([0.0, 0.0, length])
    res = features(rig, np.array(p), R, offset)
    assume(bool(np.all(res.in_front)) and not bool(np.any(res.degenerate)))
    n = R @ offset / length
    for cam, col in ((1, 2), (2, 5)):
        x, y = S.image_direction(cam, sp.Matrix(n))
        subs = {**S.PAPER_VALUES, S.X_w: p[0], S.Y_w: p[1], S.Z_w: p[2]}
        theta = math.degrees(math.atan2(float(y.subs(subs)), float(x.subs(subs))))
        diff = (theta - res.s[0, col] + 180.0) % 360.0 - 180.0
        assert abs(diff) < 1e-7


def test_rig_from_values_rejects_bad_intrinsics():
    with pytest.raises(ValueError, match="a_x, a_y > 0"):
        S.rig_from_values({S.a_x: -1.0})

"""Tests of bvs_theory.arm.robot: dynamics identities, Robotics Toolbox reference values,
kinematics, inverse kinematics and URDF export."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bvs_theory.arm.ik import IKError, inverse_kinematics, inverse_kinematics5
from bvs_theory.arm.robot import PUMA560_DH, Robot, joint_count, load_robot
from bvs_theory.arm.urdf import robot_to_urdf, urdf_text
from bvs_theory.core.geometry import (
    Rx,
    Rz,
    direction_error_rad,
    pose_mm_deg_to_position_rotation,
    rotation_error_rad,
)

REF = json.loads((Path(__file__).parent / "data" / "puma560_rtb_reference.json").read_text())
ROBOTS = {name: load_robot(name) for name in ("puma560", "denso_vs6556", "ur5", "kinova")}
PUMA = ROBOTS["puma560"]
#: The paper's poses (mm, deg), docs/theory/scenarios.md.
PAPER_POSES = {
    "sim_initial": (242.8, -439.6, 368.7, 46.9, 36.0, 0.0),
    "sim_desired": (680.3, -114.1, 269.5, 46.9, 89.2, 52.2),
    "exp_initial": (257.7, -190.3, 406.0, -68.3, 35.3, 166.4),
    "exp_desired": (333.4, -275.7, 408.6, -91.8, 35.5, 175.0),
}

unit6 = st.lists(st.floats(0.0, 1.0), min_size=6, max_size=6).map(np.array)
sym6 = st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6).map(np.array)


def config(robot, u):
    """Configuration from unit numbers u (nv,) in [0, 1]: inside the joint limits."""
    lo, hi = robot.angle_range()
    return robot.configuration(lo + (hi - lo) * np.asarray(u))


def dh_forward(q, d1=0.0):
    """Plain numpy product of A_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i) (no Pinocchio)."""
    T = np.eye(4)
    for i, (L, qi) in enumerate(zip(PUMA560_DH, q, strict=True)):
        A = np.eye(4)
        A[:3, :3] = Rz(qi) @ Rx(L.alpha)
        A[:3, 3] = Rz(qi) @ np.array([L.a, 0.0, L.d + (d1 if i == 0 else 0.0)])
        T = T @ A
    return T


# --- identities -------------------------------------------------------------------------
@pytest.mark.parametrize("name", ROBOTS)
@settings(max_examples=25, deadline=None)
@given(u=unit6, dq=sym6, ddq=sym6)
def test_dynamics_identities(name, u, dq, ddq):
    robot = ROBOTS[name]
    q, dq, ddq = config(robot, u), 2.0 * dq, 5.0 * ddq
    M, C, g = robot.mass_matrix(q), robot.coriolis_matrix(q, dq), robot.gravity(q)
    tau = robot.inverse_dynamics(q, dq, ddq)
    scale = 1.0 + np.abs(tau).max()
    # RNEA = M ddq + C dq + g, and nonLinearEffects = C dq + g
    np.testing.assert_allclose(tau, M @ ddq + C @ dq + g, atol=1e-10 * scale)
    np.testing.assert_allclose(robot.nonlinear_effects(q, dq), C @ dq + g, atol=1e-10 * scale)
    # ABA inverts RNEA
    np.testing.assert_allclose(robot.forward_dynamics(q, dq, tau), ddq, atol=1e-8 * (1 + np.abs(ddq).max()))
    # M symmetric positive definite
    np.testing.assert_array_equal(M, M.T)
    assert np.linalg.eigvalsh(M).min() > 1e-6
    # Mdot = C + C^T matches a central difference of M along dq; Mdot - 2C skew-symmetric
    eps = 1e-6
    M_fd = (robot.mass_matrix(pin.integrate(robot.model, q, eps * dq))
            - robot.mass_matrix(pin.integrate(robot.model, q, -eps * dq))) / (2 * eps)
    Mdot = robot.mass_matrix_dot(q, dq)
    np.testing.assert_allclose(Mdot, M_fd, atol=1e-6 * (1 + np.abs(M).max()))
    N = M_fd - 2 * C
    np.testing.assert_allclose(N + N.T, 0.0, atol=1e-6 * (1 + np.abs(M).max()))


@pytest.mark.parametrize("name", ROBOTS)
@settings(max_examples=15, deadline=None)
@given(u=unit6, dq=sym6)
def test_tool_jacobian_matches_finite_differences(name, u, dq):
    robot = ROBOTS[name]
    q, eps = config(robot, u), 1e-6
    (p1, R1), (p0, R0) = (robot.tool_pose(pin.integrate(robot.model, q, s * eps * dq)) for s in (1, -1))
    v = (p1 - p0) / (2 * eps)
    W = (R1 - R0) / (2 * eps) @ robot.tool_pose(q)[1].T  # [w]x
    w = np.array([W[2, 1], W[0, 2], W[1, 0]])
    J = robot.tool_jacobian(q)
    np.testing.assert_allclose(J @ dq, np.concatenate([v, w]), atol=1e-7)
    np.testing.assert_array_equal(robot.task_jacobian5(q), J[[0, 1, 2, 3, 5]])


# --- Robotics Toolbox reference ---------------------------------------------------------
@pytest.mark.parametrize("cfg", sorted(REF["configurations"]))
def test_puma560_matches_robotics_toolbox(cfg):
    c = {k: np.asarray(v) for k, v in REF["configurations"][cfg].items()}
    q, dq, ddq = c["q"], c["dq"], c["ddq"]
    np.testing.assert_allclose(PUMA.mass_matrix(q), c["M"], atol=1e-10)
    np.testing.assert_allclose(load_robot("puma560", armature=False).mass_matrix(q), c["M_no_armature"],
                               atol=1e-10)
    np.testing.assert_allclose(PUMA.gravity(q), c["g"], atol=1e-10)
    np.testing.assert_allclose(PUMA.coriolis_matrix(q, dq) @ dq, c["coriolis_dq"], atol=1e-10)
    np.testing.assert_allclose(PUMA.inverse_dynamics(q, dq, ddq), c["rne"], atol=1e-10)
    # friction on: viscous G^2 B + Coulomb |G| Tc (|dq| >> the tanh smoothing here)
    np.testing.assert_allclose(load_robot("puma560", friction=True).inverse_dynamics(q, dq, ddq),
                               c["rne_friction"], atol=1e-9)
    # forward kinematics: the toolbox's d1 pedestal is our base placement
    T = c["fkine"]
    pedestal = load_robot("puma560", base_placement=[0.0, 0.0, REF["d1_m"]])
    p, R = pedestal.tool_pose(q)
    np.testing.assert_allclose(p, T[:3, 3], atol=1e-12)
    np.testing.assert_allclose(R, T[:3, :3], atol=1e-12)
    np.testing.assert_allclose(PUMA.tool_pose(q)[0], T[:3, 3] - [0, 0, REF["d1_m"]], atol=1e-12)


def test_puma560_flange_at_qz_and_named_poses():
    p, R = PUMA.tool_pose(PUMA.named_poses["qz"])
    np.testing.assert_allclose(p, [0.4521, -0.15005, 0.4318], atol=1e-12)
    np.testing.assert_allclose(R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(np.rad2deg(PUMA.named_poses["qn"]), [0, 45, -180, 0, 45, 0])
    np.testing.assert_allclose(np.rad2deg(PUMA.upper), [160, 225, 45, 170, 100, 266])
    np.testing.assert_allclose(PUMA.model.armature, [0.784, 2.325, 0.577, 0.191, 0.171, 0.194], atol=1e-3)
    assert all(PUMA.within_limits(q) for q in PUMA.named_poses.values())


@settings(max_examples=30, deadline=None)
@given(u=unit6)
def test_puma560_forward_kinematics_is_the_dh_product(u):
    q = config(PUMA, u)
    p, R = PUMA.tool_pose(q)
    T = dh_forward(q)
    np.testing.assert_allclose(p, T[:3, 3], atol=1e-12)
    np.testing.assert_allclose(R, T[:3, :3], atol=1e-12)
    # tool offset: tool = flange * offset, in the flange frame
    offset = np.array([0.01, -0.02, 0.08])
    tool = load_robot("puma560", tool_offset_m=offset)
    np.testing.assert_allclose(tool.tool_pose(q)[0], T[:3, 3] + T[:3, :3] @ offset, atol=1e-12)


# --- inverse kinematics -----------------------------------------------------------------
@pytest.mark.parametrize("name", ROBOTS)
@settings(max_examples=12, deadline=None)
@given(u=unit6, u0=unit6)
def test_ik_round_trip(name, u, u0):
    robot = ROBOTS[name]
    p, R = robot.tool_pose(config(robot, u))
    q = inverse_kinematics(robot, p, R, q0=config(robot, u0))
    p2, R2 = robot.tool_pose(q)
    assert np.linalg.norm(p2 - p) < 1e-6
    assert rotation_error_rad(R2, R) < 1e-6
    assert robot.within_limits(q)


@settings(max_examples=12, deadline=None)
@given(u=unit6)
def test_ik5_round_trip(u):
    p, R = PUMA.tool_pose(config(PUMA, u))
    q = inverse_kinematics5(PUMA, p, R[:, 2])
    p2, R2 = PUMA.tool_pose(q)
    assert np.linalg.norm(p2 - p) < 1e-6
    assert direction_error_rad(R2[:, 2], R[:, 2]) < 1e-6
    assert PUMA.within_limits(q)


def test_ik_unreachable_pose_raises_clear_error():
    with pytest.raises(IKError, match=r"unreachable pose: residual .* mm / .* deg after \d+ iterations") as e:
        inverse_kinematics(PUMA, [3.0, 0.0, 0.0], np.eye(3))
    assert isinstance(e.value, ValueError) and e.value.reason == "unreachable"
    assert 2000.0 < e.value.residual_m * 1e3 < 3000.0
    with pytest.raises(ValueError, match="rotation"):
        inverse_kinematics(PUMA, [0.5, 0.0, 0.3], 2.0 * np.eye(3))


def test_ik_pose_outside_joint_limits_is_reported_as_such():
    q = PUMA.named_poses["qn"].copy()
    q[0] = np.deg2rad(90.0)
    p, R = PUMA.tool_pose(q)
    narrow = dataclasses.replace(PUMA, lower=PUMA.lower.copy(), upper=PUMA.upper.copy())
    narrow.lower[0], narrow.upper[0] = np.deg2rad(-10.0), np.deg2rad(10.0)
    assert np.linalg.norm(PUMA.tool_pose(inverse_kinematics(PUMA, p, R))[0] - p) < 1e-9
    with pytest.raises(IKError, match="outside the joint limits") as e:
        inverse_kinematics(narrow, p, R, restarts=6)
    assert e.value.reason == "joint_limit"


@pytest.mark.parametrize("pose", PAPER_POSES)
def test_paper_poses_are_reachable_by_the_puma560_flange(pose):
    p, R = pose_mm_deg_to_position_rotation(PAPER_POSES[pose])
    q = inverse_kinematics(PUMA, p, R)
    np.testing.assert_allclose(PUMA.tool_pose_mm_deg(q)[:3], PAPER_POSES[pose][:3], atol=1e-6)
    assert rotation_error_rad(PUMA.tool_pose(q)[1], R) < 1e-8
    assert PUMA.within_limits(q)


# --- URDF -------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["puma560", "denso_vs6556", "ur5", "kinova"])
def test_urdf_round_trip(name):
    robot = load_robot(name, base_placement=[0.1, -0.2, 0.3], tool_offset_m=[0.0, 0.01, 0.05])
    model = pin.buildModelFromXML(robot_to_urdf(robot))
    data = model.createData()
    assert (model.nq, model.nv) == (robot.nq, robot.nv)
    bare = load_robot(name, armature=False, base_placement=[0.1, -0.2, 0.3])
    rng = np.random.default_rng(7)
    fid = model.getFrameId("tool")
    for _ in range(5):
        q = robot.random_configuration(rng)
        dq, ddq = rng.normal(size=robot.nv), rng.normal(size=robot.nv)
        M = pin.crba(model, data, q)
        np.testing.assert_allclose(np.triu(M) + np.triu(M, 1).T, bare.mass_matrix(q), atol=1e-12)
        model.armature = robot.model.armature.copy()  # not in URDF: restored after loading
        np.testing.assert_allclose(pin.rnea(model, data, q, dq, ddq), robot.inverse_dynamics(q, dq, ddq),
                                   atol=1e-10)
        np.testing.assert_allclose(pin.computeGeneralizedGravity(model, data, q), robot.gravity(q), atol=1e-10)
        model.armature = np.zeros(robot.nv)
        pin.forwardKinematics(model, data, q)
        np.testing.assert_allclose(pin.updateFramePlacement(model, data, fid).homogeneous,
                                   robot.frame_placement(q).homogeneous, atol=1e-12)
    np.testing.assert_allclose(model.lowerPositionLimit, robot.model.lowerPositionLimit)
    np.testing.assert_allclose(model.upperPositionLimit, robot.model.upperPositionLimit)
    np.testing.assert_allclose(model.velocityLimit, robot.max_joint_speed)  # the joints' max speeds


def test_urdf_text_of_puma560():
    text = urdf_text("puma560")
    assert text.count('type="revolute"') == 6 and "armature" in text
    model = pin.buildModelFromXML(text)
    np.testing.assert_allclose(np.rad2deg(model.upperPositionLimit), [160, 225, 45, 170, 100, 266])


def test_within_limits_applies_the_margin_on_both_sides():
    lo, hi = PUMA.lower, PUMA.upper
    for side, q in (("lower", lo + 0.05), ("upper", hi - 0.05)):
        assert PUMA.within_limits(q), side
        assert PUMA.within_limits(q, margin=0.04), side
        assert not PUMA.within_limits(q, margin=0.06), side
    assert not PUMA.within_limits(lo - 1e-9) and not PUMA.within_limits(hi + 1e-9)


def test_a_robot_is_built_by_keyword_only():
    robot = load_robot("puma560")
    values = {f.name: getattr(robot, f.name) for f in dataclasses.fields(Robot)}
    with pytest.raises(TypeError):
        Robot(*values.values())
    assert Robot(**values).nv == robot.nv == joint_count("puma560") == 6

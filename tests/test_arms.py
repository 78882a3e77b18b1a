"""The paper's own arm (Denso VS-6556) and other arms in the loop.

Reference values are the Denso VS-6556 specification's, as typed in the issue that adds the arm:
the standard DH table, joint ranges and speeds, the q = 0 flange position (450, 0, 695) mm and
the 653 mm reach to the J5 centre.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from bvs_theory.arm.robot import load_robot
from bvs_theory.config import load_config
from bvs_theory.core.geometry import Rx, Rz, rotation_error_rad, rotation_from_vector
from bvs_theory.engine.batch import simulate
from bvs_theory.engine.lifecycle import CartesianStepError, cartesian_step, speed_limited_step
from bvs_theory.experiments import CONFIGS
from bvs_theory.experiments.table_accuracy import verdict

DENSO = load_robot("denso_vs6556")
H = np.pi / 2
#: The specification's table, typed independently of bvs_theory.arm.robot:
#: theta offset, d (m), a (m), alpha, limits (deg), max speed (deg/s).
SPEC = [(0.0, 0.335, 0.075, -H, (-170, 170), 262.5), (-H, 0.0, 0.270, 0.0, (-100, 135), 240.0),
        (0.0, 0.0, 0.090, -H, (-119, 166), 300.0), (0.0, 0.295, 0.0, H, (-190, 190), 300.0),
        (0.0, 0.0, 0.0, -H, (-120, 120), 300.0), (0.0, 0.080, 0.0, 0.0, (-360, 360), 480.0)]
ARM_CONFIGS = {"ur5": CONFIGS / "arms" / "ur5.toml", "panda": CONFIGS / "arms" / "panda.toml"}


def spec_forward(q, upto=6):
    """Plain numpy product A_1 ... A_upto, A_i = Rz(q_i + offset) Tz(d) Tx(a) Rx(alpha)."""
    T = np.eye(4)
    for (offset, d, a, alpha, _, _), qi in list(zip(SPEC, q, strict=True))[:upto]:
        A = np.eye(4)
        A[:3, :3] = Rz(qi + offset) @ Rx(alpha)
        A[:3, 3] = Rz(qi + offset) @ np.array([a, 0.0, d])
        T = T @ A
    return T


unit6 = st.lists(st.floats(0.0, 1.0), min_size=6, max_size=6).map(np.array)


def inside(u):
    lo, hi = DENSO.angle_range()
    return DENSO.configuration(lo + (hi - lo) * np.asarray(u))


# --- kinematics against the specification -------------------------------------------------
@settings(max_examples=40, deadline=None)
@given(u=unit6)
def test_denso_forward_kinematics_is_the_specification_dh_product(u):
    q = inside(u)
    T = spec_forward(q)
    p, R = DENSO.tool_pose(q)
    np.testing.assert_allclose(p, T[:3, 3], atol=1e-9)
    assert rotation_error_rad(R, T[:3, :3]) < 1e-9


def test_denso_flange_at_q0_and_reach():
    p, _ = DENSO.tool_pose(np.zeros(6))
    np.testing.assert_allclose(p * 1e3, [450.0, 0.0, 695.0], atol=1e-9)  # 75 + 295 + 80, 335 + 270 + 90
    # The J5 centre (frame {4} origin)'s largest distance from the J1 axis, over q2, q3 inside the limits:
    # the specification's 653 mm = a1 + a2 + sqrt(a3^2 + d4^2) = 653.4 mm.
    fid = DENSO.model.getFrameId("link4")

    def radius(q23):
        q = np.array([0.0, *q23, 0.0, 0.0, 0.0])
        return float(np.linalg.norm(DENSO.frame_placement(q, fid).translation[:2]))

    lo, hi = DENSO.angle_range()
    grid = [(a, b) for a in np.linspace(lo[1], hi[1], 61) for b in np.linspace(lo[2], hi[2], 61)]
    best = np.array(max(grid, key=radius))
    for step in (1e-2, 1e-3, 1e-4, 1e-5, 1e-6):  # refine the maximum by local pattern search
        for _ in range(50):
            moves = [best + step * np.array(d) for d in ((1, 0), (-1, 0), (0, 1), (0, -1))]
            cand = max(moves, key=radius)
            if radius(cand) <= radius(best):
                break
            best = cand
    expected = 0.075 + 0.270 + np.hypot(0.090, 0.295)  # 653.4 mm, the specification's reach of the J5 centre
    assert radius(best) == pytest.approx(expected, abs=1e-9)
    # ... and it is also the J5 centre of the independent DH product at that configuration
    np.testing.assert_allclose(spec_forward(np.array([0.0, *best, 0, 0, 0]), upto=4)[:3, 3],
                               DENSO.frame_placement(np.array([0.0, *best, 0, 0, 0]), fid).translation, atol=1e-12)


def test_denso_limits_speeds_and_estimated_dynamics():
    np.testing.assert_allclose(np.rad2deg(DENSO.lower), [s[4][0] for s in SPEC])
    np.testing.assert_allclose(np.rad2deg(DENSO.upper), [s[4][1] for s in SPEC])
    np.testing.assert_allclose(np.rad2deg(DENSO.max_joint_speed), [s[5] for s in SPEC])
    assert sum(Y.mass for Y in DENSO.model.inertias) == pytest.approx(30.0)  # the assumed moving mass
    from bvs_theory.arm import robot

    assert "ESTIMATED" in robot.__doc__ and "denso_vs6556" in robot.__doc__


def test_every_arm_has_finite_joint_speed_limits():
    for name in ("puma560", "denso_vs6556", "ur5", "panda"):
        robot = load_robot(name)
        v = robot.max_joint_speed
        assert v.shape == (robot.nv,) and np.all(np.isfinite(v)) and np.all(v > 0)
    assert load_robot("panda").nv == 7  # fingers locked


# --- the Cartesian execution within the joints' max speeds ----------------------------------
@settings(max_examples=40, deadline=None)
@given(u=unit6, direction=st.lists(st.floats(-1, 1), min_size=5, max_size=5).map(np.array),
       size=st.floats(0.1, 10.0))
def test_cartesian_execution_never_exceeds_a_joint_max_speed(u, direction, size):
    """Any command (up to 10 mm / 10 deg in one 1/30 s period, i.e. 300 mm/s, 300 deg/s) is executed
    within every joint's max speed, and a slowed command is the same command scaled down (not clipped)."""
    q, T = inside(u), 1.0 / 30.0
    assume(np.linalg.svd(DENSO.tool_jacobian(q), compute_uv=False)[-1] > 0.05)  # not at a singularity
    dx = size * direction / max(np.linalg.norm(direction), 1e-9)
    p, R = DENSO.tool_pose(q)
    q_next, R_next, scale = speed_limited_step(DENSO, q, p, R, dx, None, T)
    rate = np.abs(pin.difference(DENSO.model, q, q_next)) / T
    assert np.all(rate <= DENSO.max_joint_speed * (1 + 1e-12))
    assert 0.0 < scale <= 1.0
    # the executed pose is the commanded increment scaled by `scale` (same direction, not clipped per joint)
    R_cmd = rotation_from_vector(np.radians([scale * dx[3], 0.0, scale * dx[4]])) @ R
    p_next, R_exec = DENSO.tool_pose(q_next)
    np.testing.assert_allclose(p_next, p + scale * dx[:3] * 1e-3, atol=1e-7)
    assert rotation_error_rad(R_exec, R_cmd) < 1e-7
    np.testing.assert_allclose(R_next, R_cmd, atol=1e-12)


def test_a_fast_command_is_slowed_not_jumped():
    q = DENSO.configuration(np.radians([0, 30, 60, 0, 60, 0]))
    p, R = DENSO.tool_pose(q)
    dx, T = np.array([0.0, 0.0, 0.0, 30.0, 0.0]), 1.0 / 30.0  # 900 deg/s about world x
    unlimited = cartesian_step(DENSO, q, p, Rx(np.radians(30.0)) @ R, None)
    assert np.max(np.abs(pin.difference(DENSO.model, q, unlimited)) / T / DENSO.max_joint_speed) > 1.5
    q_next, _, scale = speed_limited_step(DENSO, q, p, R, dx, None, T)
    ratio = np.abs(pin.difference(DENSO.model, q, q_next)) / T / DENSO.max_joint_speed
    assert scale < 0.7 and 0.99 <= ratio.max() <= 1.0  # slowed to the fastest joint's limit, no further
    with pytest.raises(CartesianStepError, match="joint speed limits"):  # no room to slow down: said so
        speed_limited_step(DENSO, q, p, R, dx, None, T, tries=1)


# --- closed loops on the Denso and on other arms ---------------------------------------------
@pytest.fixture(scope="module")
def exp_denso():
    return load_config(CONFIGS / "paper_exp.toml")


def test_paper_exp_is_on_the_denso_with_the_placement_its_comments_claim(exp_denso):
    """The comments of paper_exp.toml: with the base at the origin J5 is ~9 deg from its limit at the
    start; at the shipped base every joint keeps >= 72 deg from its limits at both poses."""
    from bvs_theory.engine.lifecycle import robot_from_config
    from bvs_theory.experiments.arms import joint_limit_margin_deg

    assert exp_denso.robot.model == "denso_vs6556"
    poses = [exp_denso.scenario.initial_pose, exp_denso.scenario.desired_pose]
    margin, sigma = joint_limit_margin_deg(robot_from_config(exp_denso), poses)
    assert margin >= 72.0 and sigma >= 0.13
    at_origin, _ = joint_limit_margin_deg(load_robot("denso_vs6556"), poses)
    assert at_origin < 10.0


@pytest.mark.parametrize("method", ["dp", "kp-kalman"])
def test_paper_experiment_on_the_denso_reaches_the_paper_bounds(exp_denso, method):
    r = simulate(exp_denso, method=method)
    v = verdict(r)
    assert r.status == "converged" and v.passed, (r.message, v.text)
    rate = np.abs(r.dq) / DENSO.max_joint_speed
    assert rate.max() <= 1.0 + 1e-12


@pytest.mark.parametrize("arm", ARM_CONFIGS)
@pytest.mark.parametrize("method", ["dp", "kp-kalman"])
def test_other_arms_converge_at_the_cartesian_level(arm, method):
    cfg = load_config(ARM_CONFIGS[arm])
    assert cfg.robot.model == arm
    r = simulate(cfg, method=method)
    assert r.status == "converged" and verdict(r).passed, (r.message, verdict(r).text)


def test_ur5_converges_at_the_torque_level():
    cfg = load_config(ARM_CONFIGS["ur5"])
    r = simulate(cfg.with_controller(level="torque", rate_hz=1000.0))
    assert r.status == "converged" and verdict(r).passed, (r.message, verdict(r).text)


# --- command line ----------------------------------------------------------------------------
def test_cli_robot_info_and_urdf(capsys):
    import json

    from bvs_theory.cli import main

    assert main(["robot", "info", "denso_vs6556", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["dof"] == 6 and "ESTIMATED" in info["dynamics"]
    assert [j["max_speed_deg_s"] for j in info["joints"]] == pytest.approx([s[5] for s in SPEC])
    np.testing.assert_allclose([(j["lower_deg"], j["upper_deg"]) for j in info["joints"]], [s[4] for s in SPEC])
    np.testing.assert_allclose(info["flange_at_zero_mm"], [450.0, 0.0, 695.0], atol=1e-9)
    assert main(["robot", "info", "denso_vs6556"]) == 0
    assert "ESTIMATED" in capsys.readouterr().out
    assert main(["robot", "urdf", "denso_vs6556"]) == 0
    model = pin.buildModelFromXML(capsys.readouterr().out)
    np.testing.assert_allclose(model.velocityLimit, DENSO.max_joint_speed)
    assert main(["robot", "info", "no_such_arm"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no_such_arm" in err and "denso_vs6556" in err

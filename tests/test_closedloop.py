"""The closed loop: convergence, every status, Lyapunov bookkeeping, reproducibility."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from conftest import REPO
from hypothesis import given, settings
from strategies import finite

from bvs_theory.config import load_config, parse_config
from bvs_theory.control.dp import joint_damping
from bvs_theory.core.geometry import pose_mm_deg_to_position_rotation, rotation_from_vector, wrap_deg
from bvs_theory.core.version import __version__, git_commit
from bvs_theory.engine.batch import simulate
from bvs_theory.engine.results import STATUSES, SimResult, to_jsonable
from bvs_theory.vision.features import features, features_of_pose, image_jacobian5, select5

CONFIGS = REPO / "experiments" / "configs"


@pytest.fixture(scope="module")
def exp_config():
    return load_config(CONFIGS / "paper_exp.toml")


@pytest.fixture(scope="module")
def sim_config():
    return load_config(CONFIGS / "paper_sim.toml")


def near_goal(config, offset):
    """The experiment's goal as start, shifted by offset (mm, deg): theory/properties.md says DP converges there."""
    import dataclasses

    start = tuple(np.asarray(config.scenario.desired_pose) + np.asarray(offset))
    scenario = dataclasses.replace(config.scenario, initial_pose=start, duration_s=8.0)
    return dataclasses.replace(config, scenario=scenario)


@settings(max_examples=8, deadline=None)
@given(finite(-30, 30), finite(-30, 30), finite(-30, 30), finite(-8, 8), finite(-8, 8))
def test_dp_converges_from_poses_near_the_goal(exp_config, dx, dy, dz, dpsi, dtheta):
    res = simulate(near_goal(exp_config, [dx, dy, dz, dpsi, dtheta, 0.0]), method="dp")
    assert res.status == "converged", res.message
    assert np.all(np.abs(res.e[-1]) < exp_config.controller.tolerance)
    assert np.linalg.norm(res.position_error_mm()[-1]) < 1.0


@pytest.mark.slow
@settings(max_examples=3, deadline=None)
@given(finite(-20, 20), finite(-20, 20), finite(-20, 20), finite(-5, 5))
def test_dp_torque_level_converges_near_the_goal(exp_config, dx, dy, dz, dpsi):
    """Paper eq. 28 on the full dynamics, started near the experiment's goal (well conditioned there)."""
    cfg = near_goal(exp_config, [dx, dy, dz, dpsi, 0.0, 0.0]).with_controller(level="torque", rate_hz=1000.0)
    import dataclasses

    cfg = dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, duration_s=15.0))
    res = simulate(cfg)
    assert res.status == "converged", res.message
    assert np.linalg.norm(res.position_error_mm()[-1]) < 1.0


def test_paper_simulation_accuracy_dp(sim_config):
    """theory/scenarios.md headline: final image error within 1 px / 1 deg, position under 1 mm, line under 1 deg."""
    res = simulate(sim_config, method="dp")
    assert res.status == "converged", res.message
    assert np.all(np.abs(res.e[-1]) < 1.0)
    assert np.all(np.abs(res.position_error_mm()[-1]) < 1.0)
    assert res.line_direction_error_deg()[-1] < 1.0


def test_probing_signs_match_the_true_jacobian(sim_config):
    """The uncalibrated signs S equal the signs of the true paired sensitivities at the start."""
    res = simulate(sim_config.with_controller(), method="dp")
    p, R = pose_mm_deg_to_position_rotation(sim_config.scenario.initial_pose)
    J = image_jacobian5(sim_config.rig(), p, R, sim_config.markers.p2_offset_m)[0]
    assert res.signs.tolist() == np.sign(np.diag(J)).tolist()
    # u1 grows with X, u2 falls with Y (P1, P2 of docs/theory/properties.md), v1 falls with Z (image-down = -z).
    assert res.signs[:3].tolist() == [1.0, -1.0, -1.0]
    # The probed Jacobian is the one-sided difference (g(h) - g(0)) / h of the features g(t) along
    # each probe move t e_i (mm, deg). Its error is bounded by Taylor's theorem:
    # |(g(h) - g(0)) / h - g'(0)| <= h/2 max |g''| on [0, h] (g'' from second differences below).
    conv = np.array([1e-3, 1e-3, 1e-3, np.pi / 180, np.pi / 180])
    rig, offset = sim_config.rig(), sim_config.markers.p2_offset_m

    def g(axis, t):  # the five features after an increment t along one Cartesian axis (mm or deg)
        dx = np.zeros(5)
        dx[axis] = t
        Rt = rotation_from_vector(np.radians([dx[3], 0.0, dx[4]])) @ R  # about world x, z at the tool point
        return select5(features(rig, p + dx[:3] * 1e-3, Rt, offset).s[0])

    def diff(a, b):
        d = a - b
        d[3:] = wrap_deg(d[3:])
        return d

    for axis, h in enumerate(sim_config.controller.probe_step):
        secant = diff(g(axis, h), g(axis, 0.0)) / h
        # The arm executes the move to 1e-7 m / 1e-7 rad (closedloop._EXEC_TOL): < 1e-4 px/mm here.
        assert np.abs(res.J0[:, axis] - secant).max() < 1e-4
        d = h / 20
        g2 = np.max([np.abs(diff(diff(g(axis, t + d), g(axis, t)), diff(g(axis, t), g(axis, t - d)))) / d**2
                     for t in np.linspace(0.0, h, 11)], axis=0)
        bound = 1.1 * h / 2 * g2 + 1e-6  # 10 % for the grid's estimate of the maximum
        error = secant - J[:, axis] * conv[axis]
        assert np.all(np.abs(error) <= bound), (axis, error, bound)


def test_same_seed_same_numbers_other_seed_other_numbers(exp_config):
    a = simulate(exp_config, method="kp-kalman")
    b = simulate(exp_config, method="kp-kalman")
    assert np.array_equal(a.q, b.q) and np.array_equal(a.s_measured, b.s_measured, equal_nan=True)
    import dataclasses

    other = dataclasses.replace(exp_config, sensing=dataclasses.replace(exp_config.sensing, seed=1))
    c = simulate(other, method="kp-kalman")
    n = min(len(a.t_s), len(c.t_s))
    assert not np.allclose(a.s_measured[1:n], c.s_measured[1:n], equal_nan=True)


def test_status_timeout(exp_config):
    cfg = near_goal(exp_config, [150, 0, 0, 0, 0, 0])
    import dataclasses

    cfg = dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, duration_s=0.5))
    res = simulate(cfg, method="dp")
    assert res.status == "timeout" and res.t_s[-1] == pytest.approx(0.5)
    assert np.any(np.abs(res.e[-1]) >= np.asarray(cfg.controller.tolerance))  # still outside at the end


def test_status_feature_lost_when_a_marker_leaves_an_image(exp_config):
    """Camera 1 shifted so that the start is near its right border (u1 ~ 940 px, p2 at ~980 px).
    The goal is 250 mm nearer to camera 1 along Y: moving fast in Y (paired with u2) magnifies
    u1 - u0 before the slow X loop (paired with u1) pulls it back, and p2 leaves image 1."""
    goal = np.array(exp_config.scenario.desired_pose)
    start = goal + [60, 250, 0, 0, 0, 0]
    raw = {**exp_config.raw, "camera1": {**exp_config.raw["camera1"], "position_mm": [50.0, -2000.0, 1020.0]},
           "scenario": {"initial_pose": start.tolist(), "desired_pose": goal.tolist(), "duration_s": 5.0}}
    cfg = parse_config(raw).with_controller(gain_per_s=(0.05, 20.0, 1.0, 5.0, 2.0), max_speed_mm_s=2000.0)
    res = simulate(cfg, method="dp")
    assert res.status == "feature_lost", res.message
    assert "camera1" in res.message and 0 < res.t_s[-1] < 1.0
    # The recorded poses, reprojected: visible in both cameras until the last one, which camera 1 lost.
    last, before = (features_of_pose(cfg.rig(), res.pose_mm_deg[k], cfg.markers.p2_offset_m) for k in (-1, -2))
    assert before.visible[0].tolist() == [True, True] and last.visible[0].tolist() == [False, True]


def test_status_ik_failed_for_an_unreachable_start(exp_config):
    res = simulate(near_goal(exp_config, [0, -1500, 0, 0, 0, 0]), method="dp")
    assert res.status == "ik_failed" and "start-up" in res.message
    assert res.t_s.size == 0
    from bvs_theory.arm.ik import IKError, inverse_kinematics
    from bvs_theory.engine.lifecycle import robot_from_config

    start = near_goal(exp_config, [0, -1500, 0, 0, 0, 0]).scenario.initial_pose
    with pytest.raises(IKError):  # the start is out of the arm's reach
        inverse_kinematics(robot_from_config(exp_config), *pose_mm_deg_to_position_rotation(start))


def test_status_joint_limit_when_kp_spins_the_wrist(sim_config):
    """Finding (paper_sim.toml comments): with full-pose execution the KP law's rotation about
    world x, nearly the invisible marker line, winds the Puma's wrist into its limit."""
    res = simulate(sim_config.with_controller(execution="pose"), method="kp-oracle")
    assert res.status == "joint_limit", res.message
    # The wrist (joint 6) ends closer to its limit than the joint motion of one more period.
    from bvs_theory.engine.lifecycle import robot_from_config

    robot = robot_from_config(sim_config)
    room = np.minimum(res.q[-1] - robot.lower, robot.upper - res.q[-1])
    last_step = np.abs(res.q[-1] - res.q[-2])
    assert room[5] < last_step[5] and np.all(room[:5] > last_step[:5])


def test_status_diverged_with_absurd_torque_gains(exp_config):
    cfg = exp_config.with_controller(level="torque", rate_hz=1000.0, torque_kp=(1e5, 1e5, 1e5, 1e4, 1e4),
                                     torque_kd=(1e-3,) * 6)
    res = simulate(cfg)
    assert res.status in ("diverged", "joint_limit"), res.message
    cfg = exp_config.with_controller(level="torque", rate_hz=1000.0, torque_kp=(1e7,) * 5)
    res = simulate(cfg)
    assert res.status == "diverged"
    # The first frame (one 30 Hz period of latency) brings a torque a million times gravity's.
    assert np.abs(res.tau_Nm[-1]).max() > 1e6 * np.abs(res.tau_Nm[0]).max()
    assert res.t_s[-1] < 0.05


def test_every_status_is_named():
    assert set(STATUSES) == {"converged", "feature_lost", "ik_failed", "joint_limit", "diverged", "timeout"}


def test_torque_level_vdot_matches_the_exact_expression_not_the_paper(exp_config):
    """docs/theory/laws.md: the measured dV/dt equals -dq^T Kd dq + e^T S Kp (S Js - I) J5 dq; the paper's
    -dq^T Kd dq drops the second term, which is not small on this trajectory."""
    import dataclasses

    cfg = exp_config.with_controller(level="torque", rate_hz=1000.0)
    cfg = dataclasses.replace(cfg, sensing=dataclasses.replace(cfg.sensing, frame_rate_hz=1000.0, latency_frames=0,
                                                               pixel_noise_px=0.0),
                              scenario=dataclasses.replace(cfg.scenario, duration_s=1.0))
    res = simulate(cfg)
    inner = slice(5, -5)
    measured, theory, paper = res.vdot_measured[inner], res.vdot_theory[inner], res.vdot_paper[inner]
    scale = np.max(np.abs(measured))
    assert np.max(np.abs(measured - theory)) < 0.02 * scale
    assert np.max(np.abs(measured - paper)) > 0.2 * scale
    assert np.all(paper <= 0)
    # Cross-check with the proofs issue's expression (bvs_theory.proofs.lyapunov), computed
    # independently from the robot's M, Mdot, C, the true image Jacobian and the recorded run.
    from bvs_theory.engine.lifecycle import robot_from_config
    from bvs_theory.proofs.lyapunov import lyapunov_vdot_terms

    robot = robot_from_config(cfg)  # the config's arm (the Denso VS-6556, placed by its base)
    ks = range(5, len(res.t_s) - 5, 50)
    q, dq, e = res.q[list(ks)], res.dq[list(ks)], res.e[list(ks)]
    p, R = pose_mm_deg_to_position_rotation(res.pose_mm_deg[list(ks)])
    Js = image_jacobian5(cfg.rig(), p, R, cfg.markers.p2_offset_m)
    mats = [(robot.mass_matrix(a), robot.mass_matrix_dot(a, b), robot.coriolis_matrix(a, b), robot.task_jacobian5(a))
            for a, b in zip(q, dq, strict=True)]
    M, Mdot, C, J5 = (np.array([m[i] for m in mats]) for i in range(4))
    c = cfg.controller
    kd = np.diag(joint_damping(c.torque_kd, robot.nv, robot.name))
    paper_sym, dropped, total = lyapunov_vdot_terms(M, Mdot, C, kd, np.diag(c.torque_kp),
                                                    np.diag(res.signs), Js, J5, dq, e)
    assert np.allclose(paper_sym, res.vdot_paper[list(ks)])
    assert np.allclose(total, res.vdot_theory[list(ks)], rtol=1e-6, atol=1e-6 * scale)
    assert np.max(np.abs(dropped)) > 0.2 * scale


def test_torque_level_applies_paper_eq28(exp_config):
    """The simulator's lean hot path applies exactly controllers.dp_torque (paper eq. 28)."""
    import dataclasses

    from bvs_theory.control import dp_torque
    from bvs_theory.engine.lifecycle import robot_from_config

    cfg = exp_config.with_controller(level="torque", rate_hz=1000.0)
    cfg = dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, duration_s=0.3))
    res = simulate(cfg)
    robot = robot_from_config(cfg)  # the config's arm (the Denso VS-6556, placed by its base)
    c = cfg.controller
    for k in range(40, len(res.t_s) - 1, 37):  # after the first frame arrived (latency 1 frame)
        expected = dp_torque(robot.gravity(res.q[k]), res.dq[k], robot.task_jacobian5(res.q[k]), res.e_measured[k],
                             res.signs, c.torque_kp, joint_damping(c.torque_kd, robot.nv, robot.name))
        assert np.allclose(res.tau_Nm[k], expected, rtol=1e-12, atol=1e-9)


def test_result_save_load_round_trip(tmp_path, exp_config):
    res = simulate(near_goal(exp_config, [10, 0, 0, 0, 0, 0]), method="kp-broyden")
    npz, js = res.save(tmp_path / "run")
    back = SimResult.load(tmp_path / "run")
    assert npz.exists() and js.exists()
    assert np.array_equal(back.q, res.q) and np.array_equal(back.J_hat, res.J_hat, equal_nan=True)
    assert to_jsonable(back.summary()) == to_jsonable(res.summary())
    assert back.metadata["config"]["controller"]["method"] == "kp-broyden"  # the override is recorded
    assert back.metadata["bvs_theory_version"] == __version__ and back.metadata["git_commit"] == git_commit()
    assert json.loads(js.read_text())["git_commit"] == git_commit()  # the file itself says which code made it


def test_status_feature_lost_during_probing(exp_config):
    """A start whose probing move pushes a marker out of an image stops at start-up."""
    goal = np.array(exp_config.scenario.desired_pose)
    start = goal + [60, 250, 0, 0, 0, 0]
    raw = {**exp_config.raw, "camera1": {**exp_config.raw["camera1"], "position_mm": [25.0, -2000.0, 1020.0]},
           "scenario": {"initial_pose": start.tolist(), "desired_pose": goal.tolist(), "duration_s": 5.0}}
    cfg = parse_config(raw).with_controller(probe_step=(40.0, 10.0, 10.0, 5.0, 5.0))
    res = simulate(cfg, method="dp")
    assert res.status == "feature_lost" and "probing move" in res.message, res.message


def test_unreachable_goal_is_warned(exp_config):
    """A desired pose out of the arm's reach (but visible) is reported up front, not left to time out.
    The cameras are moved 2 m back along their optical axes so that a goal at X = 1.1 m is in view."""
    raw = {**exp_config.raw,
           "camera1": {**exp_config.raw["camera1"], "position_mm": [480.0, -3879.0, 1704.0]},
           "camera2": {**exp_config.raw["camera2"], "position_mm": [-1620.0, -310.0, 3962.0]},
           "scenario": {**exp_config.raw["scenario"], "desired_pose": [1100.0, -275.7, 408.6, -91.8, 35.5, 175.0],
                        "duration_s": 0.2}}
    res = simulate(parse_config(raw), method="dp")
    assert any("not reachable" in w for w in res.metadata["warnings"]), res.metadata["warnings"]


# --- the paper's KP baseline and the loop's bookkeeping, each able to fail -----------

def _final_errors(config, res):
    """Final position error (mm, per axis) and line-direction error (deg), from the arm's own FK."""
    from bvs_theory.core.geometry import direction_error_rad
    from bvs_theory.engine.lifecycle import robot_from_config

    p, R = robot_from_config(config).tool_pose(res.q[-1])
    p_star, R_star = pose_mm_deg_to_position_rotation(config.scenario.desired_pose)
    offset = config.markers.p2_offset_m
    return (p - p_star) * 1e3, np.degrees(direction_error_rad(R @ offset, R_star @ offset))


@pytest.mark.parametrize(("name", "method"), [("paper_exp", "kp-kalman"), ("paper_exp", "kp-broyden"),
                                              ("paper_exp", "kp-oracle"), ("paper_sim", "kp-kalman"),
                                              ("paper_sim", "kp-oracle")])
def test_kp_laws_reach_the_paper_bounds(name, method):
    """docs/theory/scenarios.md/§10: the image-Jacobian baseline ends within 1 px / 1 deg per feature, under 1 mm
    per axis and 1 deg of line direction, on the shipped scenarios (the README's KP rows; the
    simulation's KP-Broyden is the README's documented timeout and is not claimed here)."""
    config = load_config(CONFIGS / f"{name}.toml")
    res = simulate(config, method=method)
    assert res.status == "converged", res.message
    assert np.all(np.abs(res.e[-1]) <= 1.0), res.e[-1]
    position_mm, line_deg = _final_errors(config, res)
    assert np.all(np.abs(position_mm) < 1.0), position_mm
    assert line_deg < 1.0


@pytest.mark.parametrize("latency_frames", [0, 2])
def test_time_to_converge_is_the_last_entry_into_tolerance(exp_config, latency_frames):
    """Without latency: the last entry of the true error into tolerance. With a latency of L frames the
    controller sees that state L frame periods later, and the run converges from then on."""
    import dataclasses

    cfg = near_goal(exp_config, [20, -15, 10, 4, 0, 0])
    cfg = dataclasses.replace(cfg, sensing=dataclasses.replace(cfg.sensing, latency_frames=latency_frames))
    res = simulate(cfg, method="dp")
    assert res.status == "converged", res.message
    c = exp_config.controller
    inside = np.all(np.abs(res.e) < np.asarray(c.tolerance), axis=1)
    entry = np.flatnonzero(~inside)[-1] + 1  # the last entry into tolerance
    assert inside[entry:].all()
    delay_s = latency_frames / cfg.sensing.frame_rate_hz  # frame rate = control rate here
    assert cfg.sensing.frame_rate_hz == c.rate_hz
    assert res.time_to_converge_s == pytest.approx(res.t_s[entry] + delay_s, abs=1e-9)
    assert res.t_s[-1] - res.time_to_converge_s >= c.hold_s - 1e-9  # held for hold_s before stopping


def test_cartesian_level_records_the_joint_rate(exp_config):
    """dq[k] is the joint motion of the period that ended at t[k], per second (rad/s)."""
    res = simulate(near_goal(exp_config, [20, -15, 10, 4, 0, 0]), method="dp")
    assert res.t_s.size > 10
    rate = exp_config.controller.rate_hz
    np.testing.assert_allclose(res.dq[1:], np.diff(res.q, axis=0) * rate, rtol=1e-9, atol=1e-12)
    assert not res.dq[0].any()  # at rest after the probing
    assert np.abs(res.dq).max() > 1e-3  # a real motion (rad/s), not a rate scaled by T^2


def test_invisible_desired_pose_is_refused(exp_config):
    """A goal behind camera 1 (at y = -2 m) has no desired features: refused, not run."""
    from bvs_theory.config import ConfigError

    raw = {**exp_config.raw, "scenario": {**exp_config.raw["scenario"],
                                          "desired_pose": [333.4, -2100.0, 408.6, -91.8, 35.5, 175.0]}}
    with pytest.raises(ConfigError, match="desired"):
        simulate(parse_config(raw), method="dp")


def test_the_torque_law_runs_at_torque_rate_hz_whatever_rate_hz(exp_config):
    """The torque level holds tau for 1 / torque_rate_hz (default 1 kHz), not for the
    camera rate rate_hz (30 Hz here): the recorded samples are the torque ticks, and the camera rate
    changes nothing at that level; the error the law uses still changes only at the frame rate."""
    cfg = exp_config.with_controller(level="torque")
    cfg = dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, duration_s=0.2))
    fast, slow_camera = simulate(cfg), simulate(cfg.with_controller(rate_hz=10.0))
    assert np.diff(fast.t_s) == pytest.approx(np.full(fast.t_s.size - 1, 1e-3), abs=1e-12)
    assert np.array_equal(fast.q, slow_camera.q)
    changes = np.flatnonzero(np.any(np.diff(np.nan_to_num(fast.s_measured), axis=0) != 0, axis=1))
    assert changes.size <= math.ceil(0.2 * cfg.sensing.frame_rate_hz) + 1
    half = simulate(cfg.with_controller(torque_rate_hz=500.0))
    assert np.diff(half.t_s) == pytest.approx(np.full(half.t_s.size - 1, 2e-3), abs=1e-12)

"""Lockstep batches at the torque level: each run of a batch equals its ``simulate`` (the batch of one),
which is paper eq. 28 on :func:`~bvs_theory.arm.dynamics.simulate_dynamics`; the parts the batch is built
from (batched kinematics, stacked rigs, the column steppers) against their serial twins."""

from __future__ import annotations

import dataclasses
import importlib.util

import numpy as np
import pytest
from compare import assert_same_ending
from conftest import REPO
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import misaligned_rig

import bvs_theory.engine.batch as batch_module
from bvs_theory.arm.dynamics import (
    BatchRK4,
    SerialColumns,
    column_stepper,
    pd_gravity_controller,
    simulate_dynamics,
)
from bvs_theory.arm.kinematics import BatchKinematics, kinematics_of, kinetic_energy
from bvs_theory.arm.robot import load_robot
from bvs_theory.config import ConfigError, parse_config
from bvs_theory.control import dp_torque
from bvs_theory.engine.batch import simulate, simulate_batch
from bvs_theory.engine.lifecycle import robot_from_config, start_run
from bvs_theory.engine.results import SimResult
from bvs_theory.vision.camera import RigStack
from bvs_theory.vision.features import TWIST5, feature_error5, features

TORQUE = {"level": "torque", "rate_hz": 1000.0}
#: Series that must agree (controller_us is wall time).
SERIES = [f.name for f in dataclasses.fields(SimResult)
          if f.name not in ("status", "message", "time_to_converge_s", "failed_at_start", "metadata", "controller_us")]


@pytest.fixture(scope="module")
def exp_config():
    """The paper's experiment on the Puma560 (the cases below were found on it)."""
    return _bench_speed().puma_experiment()


def _scenario(cfg, **changes):
    return dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, **changes))


def _sensing(cfg, **changes):
    return dataclasses.replace(cfg, sensing=dataclasses.replace(cfg.sensing, **changes))


def mixed_batch(exp):
    """One run per way of ending, with different noise, seeds, latency, frame rates and gains."""
    goal = np.array(exp.scenario.desired_pose)
    converges = _sensing(_scenario(exp.with_controller(**TORQUE, hold_s=0.05, tolerance=(3.0,) * 5),
                                   initial_pose=tuple(goal + [5, -5, 5, 1, 0, 0]), duration_s=2.0),
                         pixel_noise_px=0.0, latency_frames=0)
    # The experiment's start has joint 5 near its limit: a soft wrist lets it through.
    joint_limit = _sensing(_scenario(exp.with_controller(**TORQUE, torque_kp=(5, 5, 5, 2.0, 2.0),
                                                         torque_kd=(2, 2, 1, 0.2, 0.2, 0.2)), duration_s=1.0),
                           frame_rate_hz=30.0, seed=3)
    # Camera 1 moved right (test_closedloop's feature_lost case); a strong Y gain drives p2 out of image 2.
    raw = {**exp.raw, "camera1": {**exp.raw["camera1"], "position_mm": [50.0, -2000.0, 1020.0]},
           "scenario": {"initial_pose": (goal + [60, 250, 0, 0, 0, 0]).tolist(), "desired_pose": goal.tolist(),
                        "duration_s": 1.0}}
    lost = _sensing(parse_config(raw).with_controller(**TORQUE, torque_kp=(0.05, 5.0, 0.5, 0.2, 0.2)),
                    pixel_noise_px=1.0, latency_frames=2, seed=4)
    diverges = _scenario(exp.with_controller(**TORQUE, torque_kp=(1e7,) * 5), duration_s=0.3)
    times_out = _sensing(_scenario(exp.with_controller(**TORQUE), duration_s=0.4), pixel_noise_px=0.5, seed=7,
                         frame_rate_hz=100.0, round_to_pixel=True)
    no_start = _scenario(exp.with_controller(**TORQUE), initial_pose=tuple(goal + [0, -1500, 0, 0, 0, 0]))
    return [converges, joint_limit, lost, diverges, times_out, no_start]


def assert_same_run(a: SimResult, b: SimResult) -> None:
    assert_same_ending(a, b)
    assert a.metadata["warnings"] == b.metadata["warnings"]
    # controller_us is wall time: only where it is NaN (no controller call: the last sample) must agree.
    np.testing.assert_array_equal(np.isnan(a.controller_us), np.isnan(b.controller_us))
    # A diverging run's last sample is the runaway state (|q| ~ 1e4 rad here): there the states agree
    # relatively, and its derived dV/dt series, which amplify round-off (1e-15 in the batched ABA) by
    # the run's 1e7 gains, only to a few digits.
    runaway = b.status == "diverged"
    np.testing.assert_allclose(a.q[:-1] if runaway else a.q, b.q[:-1] if runaway else b.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.q[-1:], b.q[-1:], rtol=1e-9 if runaway else 0, atol=0 if runaway else 1e-9)
    derived = ("vdot_theory", "vdot_measured") if runaway else ()
    for name in SERIES:
        if name in derived:
            continue
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        scale = max(1.0, float(np.nanmax(np.abs(y)))) if np.isfinite(y).any() else 1.0
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-7 * scale, equal_nan=True, err_msg=name)


def test_batch_equals_serial_on_a_mixed_batch(exp_config):
    configs = mixed_batch(exp_config)
    serial = [simulate(cfg) for cfg in configs]
    assert [r.status for r in serial] == ["converged", "joint_limit", "feature_lost", "diverged", "timeout",
                                          "ik_failed"]  # the batch covers every way a run ends
    for a, b in zip(simulate_batch(configs), serial, strict=True):
        assert_same_run(a, b)


def test_batch_of_one_equals_serial(exp_config):
    cfg = _sensing(_scenario(exp_config.with_controller(**TORQUE), duration_s=0.3), pixel_noise_px=0.3, seed=11)
    (one,) = simulate_batch([cfg])
    assert_same_run(one, simulate(cfg))


def test_a_batch_of_mixed_keys_runs_in_groups_each_run_as_serial(exp_config):
    """Configs that cannot share a lockstep (another tool, torque rate, RK4 step, level, integrator) are
    grouped by the batch itself; every result is its serial run's, the solve_ivp runs in a group too."""
    base = _scenario(exp_config.with_controller(**TORQUE), duration_s=0.1)
    other_tool = dataclasses.replace(base, robot=dataclasses.replace(base.robot, tool_offset_mm=(0.0, 0.0, 10.0)))
    others = [other_tool, base.with_controller(torque_rate_hz=500.0), base.with_controller(dt_s=5e-4),
              _scenario(base.with_controller(level="cartesian"), duration_s=0.2),
              base.with_controller(integrator="RK45")]
    assert len({batch_module.batch_key(c) for c in [base, *others]}) == 6
    rk45 = _sensing(others[-1], pixel_noise_px=0.5, seed=3)
    configs = [base, base, *others, rk45]
    for a, b in zip(simulate_batch(configs), [simulate(c) for c in configs], strict=True):
        assert_same_run(a, b)


def eq28_on_simulate_dynamics(cfg):
    """The torque-level run of ``cfg`` written out: its start-up (:func:`start_run`), then paper eq. 28,
    ``tau = g(q) - Kd dq - J5^T Kp S e`` with the error of the controller's latest frame (no torque from
    the error before the first), the camera taking its frames at the ticks it is due, on
    :func:`simulate_dynamics` for the whole duration (the run's own integrator). Returns the start and
    the :class:`DynamicsResult`."""
    import pinocchio as pin

    robot = robot_from_config(cfg)
    start = start_run(cfg, robot)
    c, sensor = cfg.controller, start.sensor
    kp = np.asarray(c.torque_kp, dtype=float)

    def controller(t, q, dq):
        if t >= sensor.wake_s:
            if sensor.due(t):
                sensor.capture(t, *robot.tool_pose(q))
            else:
                sensor.deliver(t)
        frame = sensor.latest
        e = np.zeros(5) if frame is None else feature_error5(frame.s, start.s_star)
        J5 = robot.tool_jacobian(q)[list(TWIST5)]
        return dp_torque(pin.computeGeneralizedGravity(robot.model, robot.data, q), dq, J5, e, start.probe.signs, kp,
                         start.kd)

    res = simulate_dynamics(robot, start.q0, np.zeros(robot.nv), controller, control_period_s=1.0 / c.torque_rate_hz,
                            duration_s=cfg.scenario.duration_s, method=c.integrator, dt_s=c.rk4_step_s)
    return start, res


@pytest.mark.parametrize("integrator, dt_s, diverges", [("rk4", 1e-3, False), ("rk4", 5e-4, True),
                                                        ("RK45", 1e-3, False)])
def test_the_torque_run_is_paper_eq28_on_simulate_dynamics(exp_config, integrator, dt_s, diverges):
    """``simulate`` at the torque level (the lockstep loop's batch of one) against the law written out on
    the serial simulator: the same samples, torques and ending (noise, latency 1; a run that times out, and
    one whose gains make it diverge)."""
    kp = (1e7,) * 5 if diverges else exp_config.controller.torque_kp
    cfg = _sensing(_scenario(exp_config.with_controller(**TORQUE, integrator=integrator, dt_s=dt_s, torque_kp=kp),
                             duration_s=0.3), pixel_noise_px=0.5, latency_frames=1, seed=13)
    run = simulate(cfg)
    start, res = eq28_on_simulate_dynamics(cfg)
    assert (run.status, res.status) == (("diverged", "diverged") if diverges else ("timeout", "completed"))
    if diverges:
        assert run.message == res.message
    np.testing.assert_allclose(run.t_s, res.t, rtol=0, atol=1e-12)
    upto = -1 if diverges else None  # the runaway state (|q| ~ 1e4 rad): relative round-off
    np.testing.assert_allclose(run.q[:upto], res.q[:upto], rtol=0, atol=1e-9)
    np.testing.assert_allclose(run.dq[:upto], res.dq[:upto], rtol=0, atol=1e-7)
    np.testing.assert_allclose(run.tau_Nm, res.tau, rtol=1e-9, atol=1e-7)
    assert np.linalg.norm(run.q[-1] - start.q0) > 1e-3  # the arm moved


@pytest.mark.parametrize("arm, friction, method", [("kinova", False, "rk4"), ("puma560", True, "rk4"),
                                                   ("puma560", False, "RK45"), ("kinova", False, "DOP853")])
def test_serial_columns_follow_each_columns_serial_trajectory(arm, friction, method):
    """SerialColumns (any arm: nq != nv, friction; any integrator) over 30 periods of PD-plus-gravity torques,
    one target per column, against simulate_dynamics run by run; a column that runs away keeps its state
    from before the period, its event the failing state, the others going on."""
    import pinocchio as pin

    robot = load_robot(arm, friction=friction)
    n, period, periods, lost = 3, 1e-3, 30, 4
    rng = np.random.default_rng(7)
    bounded = np.isfinite(robot.lower) & np.isfinite(robot.upper)
    q0 = np.array([robot.random_configuration(rng) for _ in range(n)])  # the bounded joints mid-range
    span = (robot.upper - robot.lower)[bounded]
    q0[:, bounded] = robot.lower[bounded] + span * rng.uniform(0.4, 0.6, (n, bounded.sum()))
    q_des = [pin.integrate(robot.model, q, rng.uniform(-0.3, 0.3, robot.nv)) for q in q0]
    gains = (1.0, 0.05) if arm == "kinova" else (100.0, 10.0)  # the Kinova's light wrist: soft gains at 1 kHz
    kp, kd = np.full(robot.nv, gains[0]), np.full(robot.nv, gains[1])
    stepper = column_stepper(robot, period, n, method=method, dt_s=period / 2)
    assert isinstance(stepper, SerialColumns)
    controllers = [pd_gravity_controller(robot, qd, kp, kd) for qd in q_des]
    Q, V = np.asfortranarray(q0.T), np.zeros((robot.nv, n), order="F")
    history = []
    for k in range(periods):
        tau = np.array([ctrl(k * period, Q[:, i], V[:, i]) for i, ctrl in enumerate(controllers)]).T
        if k == lost:
            tau[:, -1] = 1e12
        before = Q.copy()
        Q, V, events = stepper.step(k * period, Q, V, tau)
        if k == lost:
            assert list(events) == [n - 1] and events[n - 1].status == "diverged"
            np.testing.assert_array_equal(Q[:, -1], before[:, -1])
            Q, V, controllers = np.asfortranarray(Q[:, :-1]), np.asfortranarray(V[:, :-1]), controllers[:-1]
        else:
            assert not events
        history.append(Q.copy())
    for i in range(n - 1):
        res = simulate_dynamics(robot, q0[i], np.zeros(robot.nv), controllers[i], control_period_s=period,
                                duration_s=periods * period, method=method, dt_s=period / 2)
        np.testing.assert_allclose(np.array([h[:, i] for h in history]), res.q[1:], rtol=0, atol=1e-12)
        assert np.linalg.norm(res.q[-1] - q0[i]) > 1e-3  # the arm moved


def test_the_column_stepper_is_the_batched_rk4_where_it_applies():
    puma, kinova = load_robot("puma560"), load_robot("kinova")
    assert isinstance(column_stepper(puma, 1e-3, 2), BatchRK4)
    for robot, n, method in ((puma, 1, "rk4"), (kinova, 4, "rk4"), (load_robot("puma560", friction=True), 4, "rk4"),
                             (puma, 4, "RK45")):
        assert isinstance(column_stepper(robot, 1e-3, n, method=method), SerialColumns)
    with pytest.raises(ValueError, match="divide"):
        column_stepper(puma, 1e-3, 2, dt_s=3e-4)


def test_a_torque_batch_on_an_arm_with_continuous_joints_equals_its_runs(exp_config):
    """The lockstep loop on an arm with nq != nv (continuous joints as (cos, sin)): a batch of three runs of the
    experiment's poses on the Kinova equals each run alone (SerialColumns, the kinematics' general path)."""
    cfg = dataclasses.replace(exp_config, robot=dataclasses.replace(exp_config.robot, model="kinova"))
    cfg = _scenario(cfg.with_controller(**TORQUE, torque_kd=(2.0,) * 6), duration_s=0.2)
    configs = [_sensing(cfg, pixel_noise_px=0.3, seed=s) for s in range(3)]
    serial = [simulate(c) for c in configs]
    assert all(not r.failed_at_start for r in serial), [r.message for r in serial]
    assert robot_from_config(cfg).nq != robot_from_config(cfg).nv
    for a, b in zip(simulate_batch(configs), serial, strict=True):
        assert_same_run(a, b)


def test_a_batch_checks_every_config_before_any_work(exp_config, monkeypatch):
    def no_work(*args, **kwargs):
        raise AssertionError("work started before the batch was checked")

    monkeypatch.setattr(batch_module, "start_runs", no_work)
    base = _scenario(exp_config.with_controller(**TORQUE), duration_s=0.1)
    hidden_goal = _scenario(base, desired_pose=(3000.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ConfigError, match=r"config 1 .*desired_pose"):
        simulate_batch([base, hidden_goal])
    # A key the level does not read, of the wrong length (built around the parser, which refuses it too)
    wrong_kd = dataclasses.replace(base, controller=dataclasses.replace(base.controller, level="cartesian",
                                                                        torque_kd=(1.0,) * 5))
    with pytest.raises(ConfigError, match=r"config 1 .*torque_kd"):
        simulate_batch([base, wrong_kd])
    assert simulate_batch([]) == []


def test_a_batch_too_large_for_memory_runs_in_parts(exp_config, monkeypatch):
    cfg = _scenario(exp_config.with_controller(**TORQUE), duration_s=0.01)  # 11 samples, 43 floats each
    per_run = 8 * 43 * 11
    monkeypatch.setattr(batch_module, "_memory_limit_bytes", lambda: 3 * per_run)
    sizes = []
    real = batch_module.run_group
    monkeypatch.setattr(batch_module, "run_group", lambda configs, *a, **k: sizes.append(len(configs)) or
                        real(configs, *a, **k))
    assert len(simulate_batch([cfg] * 7)) == 7
    assert sizes == [3, 3, 1]
    with pytest.raises(ValueError, match="at most 3"):
        simulate_batch([cfg] * 4, max_batch=4)


def _bench_speed():
    spec = importlib.util.spec_from_file_location("bench_speed", REPO / "benchmarks" / "bench_speed.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_bare_loop_and_the_simulators_rk4_agree_on_a_pd_gravity_trajectory():
    """The benchmark's yardstick integrates the same dynamics as simulate_dynamics (qn -> qr, 0.3 s)."""
    robot = load_robot("puma560")
    q0, q_des = robot.named_poses["qn"], robot.named_poses["qr"]
    kp, kd = np.full(6, 100.0), np.array([20.0, 20.0, 10.0, 2.0, 2.0, 2.0])
    q, v = _bench_speed().bare_loop(robot, q0.copy(), np.zeros(6), kd, kp=kp, q_des=q_des, n_steps=300)
    res = simulate_dynamics(robot, q0, np.zeros(6), pd_gravity_controller(robot, q_des, kp, kd),
                            control_period_s=1e-3, duration_s=0.3, dt_s=1e-3)
    assert np.linalg.norm(res.q[-1] - q0) > 0.1  # the arm moved
    np.testing.assert_allclose(q, res.q[-1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(v, res.dq[-1], rtol=0, atol=1e-10)


@pytest.mark.parametrize("n_sub", [1, 3])
def test_batched_rk4_follows_each_columns_serial_trajectory(n_sub):
    """BatchRK4 over 40 periods of PD-plus-gravity torques, one target per column, against simulate_dynamics
    run by run: its buffers (a step's result is the next one's start) keep the columns apart, and a column
    that diverges keeps its state from before the period, the others going on. It diverges in period 5,
    when the state it falls back on is in the stepper's own buffers (which several steps per period
    write again)."""
    import pinocchio as pin

    robot = load_robot("puma560")
    n, period, periods = 4, 3e-3, 40
    rng = np.random.default_rng(2)
    q0 = robot.named_poses["qn"] + rng.uniform(-0.2, 0.2, (n, robot.nv))
    q_des = robot.named_poses["qr"] + rng.uniform(-0.2, 0.2, (n, robot.nv))
    kp, kd = np.full(6, 100.0), np.array([20.0, 20.0, 10.0, 2.0, 2.0, 2.0])
    kp_runs = np.repeat(kp[:, None], n, axis=1)
    lost = 5  # the period in which the last column runs away
    rk4 = BatchRK4(robot, n_sub, period / n_sub)
    Q, V = np.asfortranarray(q0.T), np.zeros((robot.nv, n), order="F")
    zeros = np.zeros_like(Q)
    history = []
    for k in range(periods):
        if k == lost:
            kp_runs[:, -1] = 1e9
        tau = pin.rneaInParallel(1, rk4.pool, Q, zeros[:, :Q.shape[1]], zeros[:, :Q.shape[1]])
        tau = tau.reshape(Q.shape) + kp_runs[:, :Q.shape[1]] * (q_des.T[:, :Q.shape[1]] - Q) - kd[:, None] * V
        before = Q.copy()
        Q, V, events = rk4.step(k * period, Q, V, tau)
        if k == lost:
            assert list(events) == [n - 1] and events[n - 1].status == "diverged"
            np.testing.assert_array_equal(Q[:, -1], before[:, -1])  # kept from before the period
            Q, V, kp_runs = np.asfortranarray(Q[:, :-1]), np.asfortranarray(V[:, :-1]), kp_runs[:, :-1]
        else:
            assert not events
        history.append(Q.copy())
    for i in range(n - 1):
        res = simulate_dynamics(robot, q0[i], np.zeros(6), pd_gravity_controller(robot, q_des[i], kp, kd),
                                control_period_s=period, duration_s=periods * period, dt_s=period / n_sub)
        np.testing.assert_allclose(np.array([h[:, i] for h in history]), res.q[1:], rtol=0, atol=1e-12)


@settings(max_examples=10, deadline=None)
@given(st.sampled_from(["puma560", "ur5", "kinova", "z1"]), st.integers(0, 2**32 - 1))
def test_batched_kinematics_equal_pinocchio(name, seed):
    """Tool pose and world-aligned Jacobian of 20 random configurations against Pinocchio's."""
    rng = np.random.default_rng(seed)
    robot = load_robot(name, tool_offset_m=rng.uniform(-0.1, 0.1, 3))
    q = np.array([robot.random_configuration(rng) for _ in range(20)])
    dq = rng.normal(size=(20, robot.nv))
    kin = BatchKinematics(robot)(q)
    for k in range(20):
        p, R = robot.tool_pose(q[k])
        J = robot.tool_jacobian(q[k])
        np.testing.assert_allclose(kin.p_m[k], p, atol=1e-12)
        np.testing.assert_allclose(kin.R[k], R, atol=1e-12)
        np.testing.assert_allclose(kin.jacobian[k], J, atol=1e-12)
        np.testing.assert_allclose(kin.twist(dq)[k], J @ dq[k], atol=1e-11)
        np.testing.assert_allclose(kinetic_energy(robot, q, dq)[k], robot.kinetic_energy(q[k], dq[k]), rtol=1e-12)


@settings(max_examples=10, deadline=None)
@given(st.sampled_from(["puma560", "ur5", "kinova", "z1"]), st.integers(0, 2**32 - 1), st.integers(1, 40))
def test_joint_torque_of_columns_equals_the_jacobians_transpose(name, seed, n):
    """The torque law's per-tick J^T w (runs as columns, no Jacobian built) against the batched Jacobian's and
    Pinocchio's, for any batch size; arms with (cos, sin) joints take the general path."""
    rng = np.random.default_rng(seed)
    robot = load_robot(name, tool_offset_m=rng.uniform(-0.1, 0.1, 3))
    q = np.array([robot.random_configuration(rng) for _ in range(n)])
    wrench = rng.normal(size=(n, 6))
    kinematics = BatchKinematics(robot)
    tau = kinematics.joint_torque(np.asfortranarray(q.T), wrench)
    assert tau.shape == (robot.nv, n)
    # The arm's kinematics: Pinocchio's Jacobian per column for a few, the batched path for more.
    np.testing.assert_allclose(kinematics_of(robot).joint_torque(np.asfortranarray(q.T), wrench), tau, rtol=0,
                               atol=1e-12)
    np.testing.assert_allclose(tau.T, kinematics(q).joint_torque(wrench), rtol=0, atol=1e-12)
    for k in range(min(n, 3)):
        np.testing.assert_allclose(tau[:, k], robot.tool_jacobian(q[k]).T @ wrench[k], rtol=0, atol=1e-12)


@settings(max_examples=20, deadline=None)
@given(st.lists(misaligned_rig(), min_size=2, max_size=4), st.integers(0, 2**32 - 1))
def test_features_on_a_stack_of_rigs_equal_each_rigs_own(rigs, seed):
    rng = np.random.default_rng(seed)
    n = len(rigs)
    p = rng.uniform([-0.2, -0.8, 0.0], [0.8, 0.2, 0.8], (n, 3))
    R = np.array([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(n)])
    R *= np.linalg.det(R)[:, None, None]  # proper rotations
    offsets = rng.uniform(-0.1, 0.1, (n, 3))
    stacked = features(RigStack(tuple(rigs)), p, R, offsets, margin_px=5.0)
    for i, rig in enumerate(rigs):
        own = features(rig, p[i], R[i], offsets[i], margin_px=5.0)
        for field in ("s", "uv_px", "depth_m", "in_front", "in_image", "degenerate"):
            np.testing.assert_allclose(getattr(stacked, field)[i], getattr(own, field)[0], rtol=1e-12, atol=1e-9,
                                       equal_nan=True, err_msg=field)


def test_batched_kinematics_leave_joints_off_the_tool_chain_at_zero():
    """A second branch (a joint on the base, after the arm's) moves nothing the tool carries: its
    Jacobian column is zero, the others are Pinocchio's."""
    import types

    import pinocchio as pin

    robot = load_robot("puma560")
    model = robot.model.copy()
    branch = model.addJoint(0, pin.JointModelRY(), pin.SE3(np.eye(3), np.array([0.3, 0.0, 0.1])), "branch")
    model.appendBodyToJoint(branch, pin.Inertia.Random(), pin.SE3.Identity())
    fid = model.getFrameId(model.frames[robot.tool_frame_id].name)
    arm = types.SimpleNamespace(model=model, nq=model.nq, nv=model.nv, name="puma560+branch", tool_frame_id=fid)
    data = model.createData()
    rng = np.random.default_rng(5)
    q = rng.uniform(-2, 2, (4, model.nq))
    kin = BatchKinematics(arm)(q)
    for k in range(4):
        J = pin.computeFrameJacobian(model, data, q[k], fid, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(kin.jacobian[k], J, atol=1e-12)
        np.testing.assert_allclose(kin.p_m[k], data.oMf[fid].translation, atol=1e-12)
    assert not kin.jacobian[:, :, model.joints[branch].idx_v].any()
    wrench = rng.normal(size=(4, 6))
    tau = BatchKinematics(arm).joint_torque(q.T, wrench)
    np.testing.assert_allclose(tau.T, kin.joint_torque(wrench), rtol=0, atol=1e-12)
    assert not tau[model.joints[branch].idx_v].any()


def test_tool_kinematics_falls_back_to_pinocchio_for_other_joints(monkeypatch):
    """An arm whose joints the batched kinematics does not know gets Pinocchio's numbers, at any batch size."""
    import bvs_theory.arm.kinematics as kinematics

    robot = load_robot("ur5")
    q = np.array([robot.random_configuration(np.random.default_rng(k)) for k in range(20)])
    fast = kinematics.ArmKinematics(robot)
    assert fast.batch is not None
    monkeypatch.setattr(kinematics, "_REVOLUTE_AXES", {})
    with pytest.raises(ValueError, match="revolute"):
        BatchKinematics(robot)
    slow = kinematics.ArmKinematics(robot)
    assert slow.batch is None
    for field in ("p_m", "R", "jacobian"):
        np.testing.assert_allclose(getattr(slow(q), field), getattr(fast(q), field), atol=1e-12)

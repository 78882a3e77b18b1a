"""The run engine at the Cartesian level: a lockstep batch equals its runs one by one.

``simulate`` is the batch of one; a batch of more than a few runs takes other paths (the NumPy
batched kinematics instead of Pinocchio's serial calls, stacked solves instead of ``lstsq`` and the
SVD), so batch against serial is a cross-check of two computations of the same runs: statuses
exactly, messages with their numbers and the convergence times to rounding level
(:mod:`compare`), states to round-off. Also: the batched arm execution
against its definition (uniform speed scaling), the stacked estimators against their one-run
updates, records on demand against full records.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from compare import assert_same_ending, same_message
from conftest import REPO
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import config_table

from bvs_theory.arm.execution import (
    cartesian_steps,
    command_targets,
    joint_difference,
    kinematics_of,
    speed_limited_steps,
)
from bvs_theory.config import METHODS, ConfigError, load_config, parse_config
from bvs_theory.control.estimators import BroydenJacobian, KalmanJacobian, damped_pinv, damped_pinv_apply
from bvs_theory.engine.batch import simulate, simulate_batch
from bvs_theory.engine.lifecycle import execution_line, robot_from_config, start_run, start_runs
from bvs_theory.engine.lockstep import LockstepRuns
from bvs_theory.engine.results import SimResult, Status

CONFIGS = REPO / "experiments" / "configs"
#: Series compared between a batch and its serial runs (controller_us is wall time).
SERIES = [f.name for f in dataclasses.fields(SimResult)
          if f.name not in ("status", "message", "time_to_converge_s", "failed_at_start", "metadata", "controller_us")]


def _scenario(cfg, **changes):
    return dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, **changes))


def _sensing(cfg, **changes):
    return dataclasses.replace(cfg, sensing=dataclasses.replace(cfg.sensing, **changes))


def assert_same_run(a: SimResult, b: SimResult) -> None:
    """Same ending (:func:`compare.assert_same_ending`); every series to 1e-9 relative."""
    assert_same_ending(a, b)
    assert a.metadata["warnings"] == b.metadata["warnings"]
    for name in SERIES:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        scale = max(1.0, float(np.nanmax(np.abs(y)))) if np.isfinite(y).any() else 1.0
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-9 * scale, equal_nan=True, err_msg=name)


@pytest.fixture(scope="module")
def exp():
    return load_config(CONFIGS / "paper_exp.toml")


def ways_of_ending(exp):
    """Experiment runs that end every way a Cartesian run can, with every method, noise, latency and seeds."""
    goal = np.array(exp.scenario.desired_pose)
    short = _scenario(exp, duration_s=6.0)
    converge = [_sensing(short.with_controller(method=m), pixel_noise_px=noise, latency_frames=lat, seed=seed)
                for m, noise, lat, seed in (("dp", 0.3, 1, 1), ("kp-kalman", 0.5, 1, 2), ("kp-kalman", 0.8, 0, 3),
                                            ("kp-broyden", 0.3, 1, 4), ("kp-broyden", 0.0, 2, 5),
                                            ("kp-oracle", 0.3, 1, 6), ("kp-nominal", 0.3, 0, 7))]
    pose_execution = _sensing(short.with_controller(method="kp-kalman", execution="pose"), seed=8)
    times_out = _scenario(exp.with_controller(method="kp-broyden"), duration_s=0.5)
    # Camera 1 moved right (test_closedloop's case): the fast Y loop drives p2 out of image 1.
    raw = {**exp.raw, "camera1": {**exp.raw["camera1"], "position_mm": [50.0, -2000.0, 1020.0]},
           "scenario": {"initial_pose": (goal + [60, 250, 0, 0, 0, 0]).tolist(), "desired_pose": goal.tolist(),
                        "duration_s": 5.0}}
    lost = parse_config(raw).with_controller(gain_per_s=(0.05, 20.0, 1.0, 5.0, 2.0), max_speed_mm_s=2000.0)
    lost_probing = dataclasses.replace(lost, camera1=dataclasses.replace(lost.camera1, position_mm=(25.0, -2000.0,
                                                                                                    1020.0)))
    lost_probing = lost_probing.with_controller(probe_step=(40.0, 10.0, 10.0, 5.0, 5.0))
    no_start = _scenario(exp, initial_pose=tuple(goal + [0, -1500, 0, 0, 0, 0]))
    return [*converge, pose_execution, times_out, lost, lost_probing, no_start]


def test_a_cartesian_batch_equals_its_runs_one_by_one(exp):
    configs = ways_of_ending(exp)
    serial = [simulate(cfg) for cfg in configs]
    assert [r.status for r in serial] == ["converged"] * 2 + ["timeout"] + ["converged"] * 5 + [
        "timeout", "feature_lost", "feature_lost", "ik_failed"]
    assert [r.failed_at_start for r in serial] == [False] * 10 + [True, True]
    batch = simulate_batch(configs)
    assert all(r.metadata["batch_size"] == 10 for r in batch[:10])  # one lockstep group of the 10 that start
    for a, b in zip(batch, serial, strict=True):
        assert_same_run(a, b)


def test_a_joint_limit_in_a_batch_of_another_arm():
    """The Puma560 turned fast about world x and z: its wrist leaves the joint limits in the batch as alone."""
    puma = load_config(CONFIGS / "paper_exp_puma.toml")
    fast = _scenario(puma.with_controller(max_rate_deg_s=360.0, gain_per_s=(1.0, 1.0, 1.0, 60.0, 60.0)), duration_s=3.0)
    configs = [fast] + [_sensing(_scenario(puma, duration_s=1.0), pixel_noise_px=0.5, seed=s) for s in range(8)]
    serial = [simulate(cfg) for cfg in configs]
    assert serial[0].status == "joint_limit" and "joint limits" in serial[0].message
    for a, b in zip(simulate_batch(configs), serial, strict=True):
        assert_same_run(a, b)


@st.composite
def cartesian_batch(draw, size: int = 10) -> list:
    """``size`` drawn Cartesian configs (the shared strategy) on one arm at one control rate, each its own
    method, cameras, markers, start, gains, latency, noise and duration."""
    tables = [draw(config_table(METHODS, levels=("cartesian",))) for _ in range(size)]
    first = tables[0]
    rate = first["controller"]["rate_hz"]
    for t in tables:
        periods = min(max(1, round(t["scenario"]["duration_s"] * t["controller"]["rate_hz"])), int(rate))
        t["robot"] = dict(first["robot"])
        t["controller"]["rate_hz"] = rate
        t["scenario"]["duration_s"] = periods / rate
    return tables


@settings(max_examples=4, deadline=None)
@given(cartesian_batch())
def test_batches_of_drawn_configs_equal_their_runs_one_by_one(tables):
    configs = []
    for table in tables:
        try:
            configs.append(parse_config(table))
        except ConfigError:  # a drawn config the parser refuses is not a run
            continue
    serial, kept = [], []
    for cfg in configs:
        try:
            serial.append(simulate(cfg))
            kept.append(cfg)
        except ConfigError:  # (goal not visible): refused by both paths alike
            with pytest.raises(ConfigError):
                simulate_batch([cfg])
    for a, b in zip(simulate_batch(kept), serial, strict=True):
        assert_same_run(a, b)


def test_records_on_demand_keep_the_ending_and_the_last_sample(exp):
    configs = ways_of_ending(exp)
    full, final = simulate_batch(configs), simulate_batch(configs, record="final")
    for a, b in zip(final, full, strict=True):
        assert_same_ending(a, b)
        assert a.t_s.size == min(b.t_s.size, 1)
        for name in ("t_s", "q", "e", "pose_mm_deg", "s_measured", "dx_cmd", "J_hat"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name)[-1:], rtol=0, atol=1e-9, equal_nan=True,
                                       err_msg=name)


def test_the_stop_rule_orders_a_step_event_the_camera_and_the_timeout(exp):
    """Both levels' stop rule on one tick that is every run's last: a step's event before a lost marker,
    a lost marker, a converged error (hold 0), a frame still outside tolerance and a run with no frame
    (timeout both); on a tick that is not the last only the camera's and the event's runs end."""
    cfg = _scenario(exp.with_controller(hold_s=0.0), duration_s=1.0)
    n = 5
    runs = LockstepRuns([cfg] * n, start_runs([cfg] * n, robot_from_config(cfg)))

    class Lost:
        def true_events(self):
            return "camera1: p2 outside the image"

    due, valid = np.array([True, True, True, True, False]), np.array([False, False, True, True, False])
    true_s = runs.s_star.copy()
    true_s[3, 0] += 50.0  # 50 px off in u1
    e_seen = np.zeros((n, 5))
    event = {0: (Status.DIVERGED, "t = 1.000 s: runaway")}
    for last, ends in ((np.ones(n, dtype=bool), [True] * n), (np.zeros(n, dtype=bool), [True] * 3 + [False] * 2)):
        runs.trackers = type(runs.trackers)(runs.trackers.tolerance, runs.trackers.hold_s)  # a fresh rule
        stop, reasons = runs.judge(1.0, np.arange(n), due, valid, [Lost(), Lost(), None, None, None], true_s, e_seen,
                                   last, first=dict(event))
        assert stop.tolist() == ends
        expected = [Status.DIVERGED, Status.FEATURE_LOST, Status.CONVERGED, Status.TIMEOUT, Status.TIMEOUT]
        assert {col: status for col, (status, _) in reasons.items()} == {
            col: status for col, status in enumerate(expected) if ends[col]}
        assert "p2 outside the image" in reasons[1][1] and reasons[0] == event[0]


def test_messages_compare_with_their_numbers_at_rounding_level():
    """Residuals at rounding level are the same message; another time, number or text is not."""
    assert same_message("t = 0.533 s: 3 Newton steps, residual 1.27e-13 mm", "t = 0.533 s: 3 Newton steps, "
                        "residual 3.93e-14 mm")
    assert not same_message("t = 0.533 s: residual 1e-13 mm", "t = 0.534 s: residual 1e-13 mm")
    assert not same_message("q[[4]] = [2.1] outside", "q[[3]] = [2.1] outside")
    assert not same_message("all errors under tolerance", "not converged within 6.0 s")


# --- the parts: batched against one at a time ----------------------------------------------------------

def test_batched_execution_scales_every_command_uniformly(exp):
    """Twelve commands from the experiment's start, some far beyond the joints' speeds: each executed
    pose is the commanded one with the whole increment scaled by one factor (the tool point at
    ``p + s dX``, the line turned by ``s`` times the rotation), no joint beyond its speed, the slowest
    joint at it when slowed; and each row equals the one-command execution."""
    robot = robot_from_config(exp)
    start = start_run(exp, robot)
    kin = kinematics_of(robot)
    rng = np.random.default_rng(3)
    n = 12
    q = np.repeat(start.q0[None], n, axis=0) + rng.normal(0, 0.02, (n, robot.nq))
    here = kin(q)
    dx = rng.normal(0, 1, (n, 5)) * np.where(np.arange(n) % 2, 1.0, 12.0)[:, None]  # even rows: too fast
    line = np.repeat(execution_line(exp)[None], n, axis=0)
    line[::3] = np.nan  # every third row: the full pose
    T = 1.0 / 30.0
    q_next, R_next, scale, failures, reached = speed_limited_steps(robot, kin, q, here.p_m, here.R, dx, line, T)
    assert failures == [None] * n
    ratio = np.max(np.abs(joint_difference(robot, q, q_next)) / (robot.max_joint_speed * T), axis=1)
    assert np.all(ratio <= 1.0 + 1e-12)
    slowed = scale < 1.0
    unscaled, _, _ = cartesian_steps(robot, kin, q, *command_targets(here.p_m, here.R, dx), line)
    too_fast = np.max(np.abs(joint_difference(robot, q, unscaled)) / (robot.max_joint_speed * T), axis=1) > 1.0
    assert too_fast.sum() >= 3 and not too_fast[1::2].any()  # the premise: several commands to slow down
    np.testing.assert_array_equal(slowed, too_fast)  # exactly those are slowed
    assert np.all(ratio[slowed] > 0.8)  # slowed to near the limit (0.99 / ratio per try), not far below it
    p_t, R_t = command_targets(here.p_m, here.R, scale[:, None] * dx)
    got = kin(q_next)
    np.testing.assert_allclose(got.p_m, p_t, atol=1e-7)
    np.testing.assert_allclose(R_next, R_t, atol=1e-15)
    for field in ("p_m", "R", "jacobian"):  # the kinematics handed back are those of q_next
        np.testing.assert_allclose(getattr(reached, field), getattr(got, field), atol=1e-12)
    warm = speed_limited_steps(robot, kin, q, here.p_m, here.R, dx, line, T, start=here)  # its own start given
    np.testing.assert_allclose(warm[0], q_next, atol=1e-12)
    for i in range(n):
        one = speed_limited_steps(robot, kin, q[i:i + 1], here.p_m[i:i + 1], here.R[i:i + 1], dx[i:i + 1],
                                  line[i:i + 1], T)
        np.testing.assert_allclose(one[0][0], q_next[i], atol=1e-9)
        assert one[2][0] == pytest.approx(scale[i], rel=1e-9)


def test_a_command_not_executed_fails_alone():
    """With one Newton step allowed, the commands that need more fail with their residual; the others pass."""
    exp = load_config(CONFIGS / "paper_exp.toml")
    robot = robot_from_config(exp)
    q0 = start_run(exp, robot).q0
    kin = kinematics_of(robot)
    n = 10
    q = np.repeat(q0[None], n, axis=0)
    here = kin(q)
    dx = np.zeros((n, 5))
    dx[1::2, 0] = 5.0  # odd rows move 5 mm; even rows stay (executed at once)
    p_t, R_t = command_targets(here.p_m, here.R, dx)
    _, failures, _ = cartesian_steps(robot, kin, q, p_t, R_t, np.full((n, 3), np.nan), max_iter=1)
    assert [f is None for f in failures] == [True, False] * 5
    assert all("Newton steps" in f for f in failures[1::2])


def test_stacked_estimator_updates_equal_their_one_run_updates():
    """Kalman and Broyden updates of eight estimates at once against each alone; one skipped (no motion)."""
    rng = np.random.default_rng(9)
    ds, dr = rng.normal(0, 3, (8, 5)), rng.normal(0, 2, (8, 5))
    dr[3] = 0.0
    kalman = [KalmanJacobian.start(np.eye(5) + rng.normal(0, 0.2, (5, 5)), 1.0, rng.uniform(1e-4, 1e-2),
                                   rng.uniform(0.05, 2.0, 5), min_step=1e-6) for _ in range(8)]
    broyden = [BroydenJacobian(np.eye(5) + rng.normal(0, 0.2, (5, 5)), rng.uniform(0.2, 1.0), 1e-6) for _ in range(8)]
    for estimates in (kalman, broyden):
        together = type(estimates[0]).update_many(estimates, ds, dr)
        assert together[3] is estimates[3]
        for i, est in enumerate(estimates):
            alone = est.update(ds[i], dr[i])
            np.testing.assert_allclose(together[i].J, alone.J, rtol=0, atol=1e-12)


def test_stacked_damped_inverse_equals_the_svd_formula():
    rng = np.random.default_rng(4)
    J = rng.normal(0, 1, (16, 5, 5))
    J[2, :, 4] = J[2, :, 3]  # a singular Jacobian: the damping bounds it
    e = rng.normal(0, 5, (16, 5))
    damping = rng.uniform(0.01, 0.3, 16)
    expected = np.array([damped_pinv(J[i], damping[i]) @ e[i] for i in range(16)])
    np.testing.assert_allclose(damped_pinv_apply(J, e, damping), expected, rtol=1e-9, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 1e-3))
def test_the_lines_plane_basis_is_orthonormal_and_normal_to_it(v):
    """The Newton step's two rows (Duff et al. 2017) for any direction, the poles z = +-1 included."""
    from bvs_theory.arm.execution import _plane_basis

    d = np.array([v, [0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [1.0, 0.0, -0.0]])
    d /= np.linalg.norm(d, axis=1)[:, None]
    B = _plane_basis(d)
    np.testing.assert_allclose(B @ np.swapaxes(B, 1, 2), np.broadcast_to(np.eye(2), (4, 2, 2)), atol=1e-14)
    np.testing.assert_allclose(np.einsum("mij,mj->mi", B, d), 0.0, atol=1e-14)


def test_a_stack_of_kp_laws_equals_each_law_stepped_alone():
    """Six KP laws (Kalman and Broyden, gated and not) fed their own frames for 12 ticks, a new frame on
    most ticks and the same one again on some: stepped as two stacks (rows in a shuffled order, one row
    left out on some ticks) they give each law's own increments and, written back, its own estimate,
    update count and pairs."""
    from bvs_theory.control.kp import BroydenLaw, KalmanLaw, PairGate
    from bvs_theory.vision.features import FeatureResult
    from bvs_theory.vision.sensing import Frame

    def laws(seed):
        rng = np.random.default_rng(seed)
        out = []
        for i in range(6):
            J0 = np.eye(5) + rng.normal(0, 0.2, (5, 5))
            gate = PairGate(J0, np.full(5, 0.5), 2.0) if i % 2 else None
            out.append(KalmanLaw(J0, 2.0, 0.05, p0=1.0, q=1e-3, r=0.3, gate=gate) if i < 3
                       else BroydenLaw(J0, 2.0, 0.05, alpha=0.5, gate=gate))
        return out

    alone, stacked = laws(5), laws(5)
    stacks = [(KalmanLaw.stack(stacked[:3]), 0), (BroydenLaw.stack(stacked[3:]), 3)]
    truth = FeatureResult(np.zeros((1, 6)), np.zeros((1, 2, 2, 2)), np.zeros((1, 2, 2)), np.ones((1, 2), bool),
                          np.ones((1, 2), bool), np.zeros((1, 2), bool))
    rng = np.random.default_rng(6)
    frames: list = [None] * 6
    for k in range(12):
        for i in range(6):
            if frames[i] is None or k % 4 != 1:  # on ticks 1, 5, 9 the laws see their last frame again
                frames[i] = Frame(k / 30, rng.normal(0, 50, 6), True, rng.normal(0, 0.01, 3), np.eye(3), truth)
        e = rng.normal(0, 5, (6, 5))
        for stack, first in stacks:
            rows = rng.permutation(3)[:2 if k % 5 == 3 else 3]  # a row left out: that run had no frame yet
            got = stack.step(rows, e[first + rows], [frames[first + r] for r in rows], 1 / 30)
            expected = [alone[first + r].step(e[first + r], frames[first + r], 1 / 30) for r in rows.tolist()]
            np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    for stack, _ in stacks:
        stack.finish()
    assert sum(law.updates for law in alone) >= 20  # the premise: the estimates moved
    for a, b in zip(alone, stacked, strict=True):
        assert a.updates == b.updates and len(a.pairs) == len(b.pairs)
        np.testing.assert_allclose(b.J, a.J, rtol=0, atol=1e-12)

"""Servo-law pieces: estimators, damped inverse, saturation, DP torque, sensing (issue 5)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import finite

from bvs_theory.config import SensingConfig
from bvs_theory.controllers import dp_torque, saturate
from bvs_theory.controllers.base import odometry_increment
from bvs_theory.estimators import BroydenJacobian, KalmanJacobian, damped_pinv, jacobian_from_probes
from bvs_theory.geometry import Rx, Rz
from bvs_theory.sensing import Sensor

seeds = st.integers(0, 2**32 - 1)


@settings(max_examples=20)
@given(seeds)
def test_estimators_recover_a_constant_jacobian(seed):
    """On a linear map ds = J dr with exciting moves, both estimators converge to J."""
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(5, 5))
    kalman = KalmanJacobian.start(np.eye(5), 1.0, 1e-6, 1e-3)
    broyden = BroydenJacobian(np.eye(5), alpha=1.0)
    for _ in range(300):
        dr = rng.normal(size=5)
        kalman, broyden = kalman.update(J @ dr, dr), broyden.update(J @ dr, dr)
    assert np.allclose(kalman.J, J, atol=1e-4)
    assert np.allclose(broyden.J, J, atol=1e-4)


def test_broyden_step_is_the_secant_condition():
    # With alpha = 1, the updated J maps the last move exactly to the last feature change.
    J = BroydenJacobian(np.eye(5), alpha=1.0).update(np.arange(5.0), np.ones(5)).J
    assert np.allclose(J @ np.ones(5), np.arange(5.0))


def test_estimators_skip_small_or_invalid_moves():
    k = KalmanJacobian.start(np.eye(5), 1.0, 1e-4, 0.1, min_step=0.5)
    assert k.update(np.ones(5), np.full(5, 0.1)) is k
    b = BroydenJacobian(np.eye(5), 0.5, min_step=0.0)
    assert b.update(np.full(5, np.nan), np.ones(5)) is b


def test_jacobian_from_probes_columns():
    ds = np.diag([2.0, 4.0, 6.0, 8.0, 10.0])
    assert np.allclose(jacobian_from_probes(ds, [1, 2, 3, 4, 5]), 2 * np.eye(5))


@given(st.lists(finite(-10, 10), min_size=25, max_size=25))
def test_damped_pinv(entries):
    J = np.array(entries).reshape(5, 5)
    if np.linalg.cond(J) < 1e8:  # both pseudo-inverses are well defined
        assert np.allclose(damped_pinv(J, 0.0), np.linalg.pinv(J), atol=1e-6, rtol=1e-6)
    # Damping bounds the gain: |J^+| <= 1 / (2 mu).
    mu = 0.1 * np.linalg.norm(J, 2)
    if mu > 1e-12:
        assert np.linalg.norm(damped_pinv(J, 0.1), 2) <= 1 / (2 * mu) + 1e-9


def test_saturate_keeps_direction_and_limits():
    dx = saturate([30.0, 40.0, 0.0, 3.0, 4.0], 0.02, 250.0, 45.0)
    assert np.linalg.norm(dx[:3]) == pytest.approx(5.0) and np.linalg.norm(dx[3:]) == pytest.approx(0.9)
    assert np.allclose(dx[:3] / np.linalg.norm(dx[:3]), [0.6, 0.8, 0.0])
    assert np.allclose(saturate([1, 0, 0, 0.1, 0], 0.02, 250.0, 45.0), [1, 0, 0, 0.1, 0])


def test_dp_torque_is_paper_eq28():
    rng = np.random.default_rng(0)
    g, dq, J5, e = rng.normal(size=6), rng.normal(size=6), rng.normal(size=(5, 6)), rng.normal(size=5)
    S, kp, kd = np.array([1, -1, -1, 1, -1.0]), np.arange(1.0, 6.0), np.full(6, 3.0)
    expected = g - np.diag(kd) @ dq - J5.T @ np.diag(kp) @ np.diag(S) @ e
    assert np.allclose(dp_torque(g, dq, J5, e, S, kp, kd), expected)


def test_odometry_increment_world_axes():
    R0 = Rz(0.3)
    dr = odometry_increment([0, 0, 0], R0, [0.001, 0, -0.002], Rx(np.radians(2.0)) @ R0)
    assert dr == pytest.approx([1.0, 0.0, -2.0, 2.0, 0.0])


def test_sensor_latency_rate_noise_and_rounding(paper_rig):
    p, R = np.array([0.45, -0.3, 0.35]), np.eye(3)
    sensor = Sensor(paper_rig, [0, 0, 0.08], SensingConfig(frame_rate_hz=10.0, latency_frames=2))
    taken = [sensor.capture(t, p, R) is not None for t in np.arange(0, 0.5, 0.05)]
    assert taken == [True, False] * 5  # 10 Hz frames at 20 Hz ticks
    sensor = Sensor(paper_rig, [0, 0, 0.08], SensingConfig(frame_rate_hz=10.0, latency_frames=2))
    arrivals = []
    for t in np.arange(0, 0.5, 0.05):
        sensor.capture(t, p, R)
        arrivals.append(None if sensor.latest is None else round(sensor.latest.t_s, 3))
    assert arrivals[:4] == [None, None, None, None] and arrivals[4] == 0.0 and arrivals[6] == 0.1
    noisy = Sensor(paper_rig, [0, 0, 0.08], SensingConfig(pixel_noise_px=0.5, seed=3))
    draws = np.array([noisy.measure(0.0, p, R).s for _ in range(2000)])
    truth = noisy.measure(0.0, p, R).truth.s[0]
    assert np.std(draws[:, 0]) == pytest.approx(0.5, rel=0.1)
    assert np.mean(draws[:, 0]) == pytest.approx(truth[0], abs=0.05)
    rounded = Sensor(paper_rig, [0, 0, 0.08], SensingConfig(round_to_pixel=True)).measure(0.0, p, R).s
    assert np.allclose(rounded[[0, 1, 3, 4]], np.round(rounded[[0, 1, 3, 4]]))


def test_estimates_drift_without_excitation():
    """Finding (findings.md, section 4): started at the exact J, 150 nearly parallel moves with
    0.42 px noise per feature change (two frames of 0.3 px) drive the Kalman estimate to 45 %
    relative error; Broyden's to 20 %. The loops converge anyway; the estimates are not the truth."""
    rng = np.random.default_rng(0)
    J = rng.normal(size=(5, 5))
    kalman = KalmanJacobian.start(J, 1.0, 1e-4, 0.1, min_step=0.5)
    broyden = BroydenJacobian(J.copy(), 0.5, 0.5)
    d = rng.normal(size=5)
    d /= np.linalg.norm(d)
    for _ in range(150):
        dr = d * rng.uniform(0.5, 3.0) + rng.normal(size=5) * 0.05
        ds = J @ dr + rng.normal(size=5) * 0.42
        kalman, broyden = kalman.update(ds, dr), broyden.update(ds, dr)
    rel = lambda A: np.linalg.norm(A - J) / np.linalg.norm(J)  # noqa: E731
    assert rel(kalman.J) == pytest.approx(0.455, abs=0.01)
    assert rel(broyden.J) == pytest.approx(0.197, abs=0.01)

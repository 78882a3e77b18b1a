"""Servo-law pieces: estimators, damped inverse, saturation, DP torque, sensing."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import finite

from bvs_theory.config import SensingConfig
from bvs_theory.control import dp_torque, saturate
from bvs_theory.control.base import odometry_increment
from bvs_theory.control.estimators import BroydenJacobian, KalmanJacobian, damped_pinv, jacobian_from_probes
from bvs_theory.core.geometry import Rx, Ry, Rz, wrap_deg
from bvs_theory.vision.sensing import Sensor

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
    """Finding (findings.md, section 4): started at the exact J, 150 nearly parallel moves
    dr = c d + 0.05 xi (c ~ U(0.5, 3), |d| = 1) with 0.42 px noise per feature change (two
    frames of 0.3 px) leave the estimates away from the truth. Checked over 20 seeds against
    what the estimators' formulas predict, not against a recorded number:

    * Kalman: along the excited direction d the filter averages the noise (error a few % of
      |J d|); across d only noise enters, through the 0.05 side components, and the estimate
      drifts far (compare 1e-4 with exciting moves, test_estimators_recover_a_constant_jacobian).
    * Broyden (alpha = 0.5): along d, E_{k+1} d = (1 - alpha) E_k d + alpha n_k / c_k, so each
      component settles at variance alpha sigma^2 E[1/c^2] / (2 - alpha), E[1/c^2] = (1/0.5 - 1/3)
      / 2.5 = 2/3: the error never shrinks below that noise floor."""
    sigma, alpha = 0.42, 0.5
    floor = np.sqrt(alpha * sigma**2 * (2 / 3) / (2 - alpha))  # per component, px/mm
    broyden_along, kalman_along, kalman_across = [], [], []
    for seed in range(20):
        rng = np.random.default_rng(seed)
        J = rng.normal(size=(5, 5))
        kalman = KalmanJacobian.start(J, 1.0, 1e-4, 0.1, min_step=0.5)
        broyden = BroydenJacobian(J.copy(), alpha, 0.5)
        d = rng.normal(size=5)
        d /= np.linalg.norm(d)
        for _ in range(150):
            dr = d * rng.uniform(0.5, 3.0) + rng.normal(size=5) * 0.05
            ds = J @ dr + rng.normal(size=5) * sigma
            kalman, broyden = kalman.update(ds, dr), broyden.update(ds, dr)
        across = np.eye(5) - np.outer(d, d)
        broyden_along.append(np.sum(((broyden.J - J) @ d) ** 2))
        kalman_along.append(np.linalg.norm((kalman.J - J) @ d) / np.linalg.norm(J @ d))
        kalman_across.append(np.linalg.norm((kalman.J - J) @ across) / np.linalg.norm(J @ across))
    assert max(kalman_along) < 0.2 and min(kalman_across) > 0.2
    # mean squared error along d: 5 floor^2 predicted; within a factor 2 either way over 20 seeds
    assert 0.5 < np.mean(broyden_along) / (5 * floor**2) < 2.0


# --- the laws against their formulas, computed by hand -------------------------------

def _frame(s5, p_m, R):
    """A Frame with the five controlled features placed in s = (u1, v1, th1, u2, v2, th2)."""
    from bvs_theory.vision.sensing import Frame

    s = np.full(6, np.nan)
    s[[0, 3, 1, 2, 5]] = s5
    return Frame(0.0, s, True, np.asarray(p_m, float), np.asarray(R, float), None)


def test_dp_law_is_paper_eq25_by_hand(paper_config):
    """Eq. 25: dx = -T K S e. K = (1, 2, 3, 4, 5), S = (+, -, -, +, -), e = (10, 10, -6, 2, -3), T = 0.1 s:
    dx = -0.1 * (10, -20, 18, 8, 15) = (-1, 2, -1.8, -0.8, -1.5) (mm, mm, mm, deg, deg)."""
    from bvs_theory.control import ProbeResult, make_law

    c = paper_config.with_controller(gain_per_s=(1.0, 2.0, 3.0, 4.0, 5.0)).controller
    probe = ProbeResult(np.array([1, -1, -1, 1, -1.0]), np.eye(5), np.ones(5))
    law = make_law("dp", probe, c)
    dx = law.step(np.array([10, 10, -6, 2, -3.0]), _frame(np.zeros(5), np.zeros(3), np.eye(3)), 0.1)
    assert dx == pytest.approx([-1.0, 2.0, -1.8, -0.8, -1.5], rel=1e-12)


def test_odometry_increment_reads_rotation_about_z_not_y():
    R0 = Rx(0.4) @ Rz(-1.1)
    # 3 deg about world z, then 2 deg about world x: small, so the rotation vector is ~(2, ., 3) deg.
    R1 = Rx(np.radians(2.0)) @ Rz(np.radians(3.0)) @ R0
    dr = odometry_increment([0.1, 0.2, 0.3], R0, [0.1, 0.2, 0.3], R1)
    assert dr[:3] == pytest.approx([0, 0, 0], abs=1e-12)
    # BCH: log(e^A e^B) = A + B + [A, B] / 2 + ...; the commutator lies along y, x and z move by O(angle^3)
    assert dr[3:] == pytest.approx([2.0, 3.0], abs=0.01)
    # A pure rotation about world y is invisible to (rot X, rot Z).
    assert odometry_increment([0, 0, 0], R0, [0, 0, 0], Ry(np.radians(5.0)) @ R0)[3:] == pytest.approx([0, 0],
                                                                                                       abs=1e-12)


def test_kalman_law_uses_q_and_r_as_configured(paper_config):
    """First Kalman update from P = p0 I (Qian & Su 2002; REFERENCES.md): with H = dr^T kron I,
    P' = (p0 + q) I, S = ((p0 + q) |dr|^2 + r) I and K = (p0 + q) H^T / ((p0 + q) |dr|^2 + r), so
    J' = J + g (ds - J dr) dr^T with g = (p0 + q) / ((p0 + q) |dr|^2 + r). With q != r,
    swapping them changes g: p0 = 1, q = 0.5, r = 4, |dr|^2 = 4 -> g = 1.5 / 10 = 0.15
    (swapped: 5 / 20.5)."""
    from bvs_theory.control import ProbeResult, make_law

    c = paper_config.with_controller(kalman_p0=1.0, kalman_q=0.5, kalman_r=4.0, estimator_min_step=0.0).controller
    law = make_law("kp-kalman", ProbeResult(np.ones(5), np.eye(5), np.ones(5)), c)
    s0, s1 = np.zeros(5), np.array([4.0, 1.0, 0, 0, 0])
    law.step(s0, _frame(s0, [0, 0, 0], np.eye(3)), 0.1)
    law.step(s1, _frame(s1, [0.002, 0, 0], np.eye(3)), 0.1)  # dr = (2 mm, 0, 0, 0, 0)
    assert law.updates == 1
    expected = np.eye(5)
    expected[:, 0] += 0.15 * (s1 - np.array([2.0, 0, 0, 0, 0])) * 2.0  # g (ds - J dr) dr^T, column 0
    assert law.J == pytest.approx(expected, abs=1e-12)


def test_broyden_update_by_hand_with_alpha():
    """Jägersand 1997: J' = J + alpha (ds - J dr) dr^T / (dr^T dr). J = I, dr = (2, 0, 0, 0, 0),
    ds = (4, 1, 0, 0, 0), alpha = 0.5: residual (2, 1, 0, 0, 0), column 0 gains 0.5 * (2, 1) * 2 / 4
    = (0.5, 0.25); the other columns are untouched."""
    J = BroydenJacobian(np.eye(5), alpha=0.5).update([4.0, 1.0, 0, 0, 0], [2.0, 0, 0, 0, 0]).J
    expected = np.eye(5)
    expected[0, 0], expected[1, 0] = 1.5, 0.25
    assert J == pytest.approx(expected, abs=1e-15)


def test_broyden_law_updates_with_the_configured_alpha(paper_config):
    from bvs_theory.control import ProbeResult, make_law

    c = paper_config.with_controller(broyden_alpha=0.5, estimator_min_step=0.0).controller
    law = make_law("kp-broyden", ProbeResult(np.ones(5), np.eye(5), np.ones(5)), c)
    s0, s1 = np.zeros(5), np.array([4.0, 1.0, 0, 0, 0])
    law.step(s0, _frame(s0, [0, 0, 0], np.eye(3)), 0.1)
    law.step(s1, _frame(s1, [0.002, 0, 0], np.eye(3)), 0.1)
    assert law.J[:2, 0] == pytest.approx([1.5, 0.25], abs=1e-12)


def test_jacobian_from_probes_is_not_transposed():
    # ds[i] is the feature change of the move along axis i: it becomes column i.
    ds = np.arange(25.0).reshape(5, 5)
    J = jacobian_from_probes(ds, [1.0, 2.0, 4.0, 5.0, 10.0])
    assert J[:, 1] == pytest.approx(ds[1] / 2.0) and J[3, 0] == pytest.approx(ds[0, 3])


def test_sensor_noise_reaches_every_pixel_and_both_markers(paper_rig):
    """Gaussian noise sigma per marker coordinate (sensing.py): each of u1, v1, u2, v2 has std sigma;
    the angle of the segment p1 -> p2 (length L px) carries the noise of both ends, whose
    difference has std sigma sqrt(2) across the segment: std(th) = sigma sqrt(2) / L rad (L >> sigma)."""
    p, R = np.array([0.45, -0.3, 0.35]), np.eye(3)
    sigma = 0.5
    noisy = Sensor(paper_rig, [0, 0, 0.08], SensingConfig(pixel_noise_px=sigma, seed=3))
    frames = [noisy.measure(0.0, p, R) for _ in range(4000)]
    draws = np.array([f.s for f in frames])
    truth = frames[0].truth
    for i in (0, 1, 3, 4):
        assert np.std(draws[:, i]) == pytest.approx(sigma, rel=0.1), i
        assert np.mean(draws[:, i]) == pytest.approx(truth.s[0, i], abs=0.05), i
    lengths = np.linalg.norm(truth.uv_px[0, :, 1] - truth.uv_px[0, :, 0], axis=-1)
    assert lengths.min() > 50 * sigma
    for cam, col in ((0, 2), (1, 5)):
        spread = np.std(wrap_deg(draws[:, col] - truth.s[0, col]))
        assert spread == pytest.approx(np.degrees(sigma * np.sqrt(2) / lengths[cam]), rel=0.1), cam


def test_sensor_reports_the_robot_setpoint_but_sees_the_true_pose(paper_rig):
    """With "line" execution the arm reports its setpoint orientation; the cameras see the truth."""
    from bvs_theory.vision.features import features

    p, R, R_reported = np.array([0.45, -0.3, 0.35]), np.eye(3), Rx(0.3)
    sensor = Sensor(paper_rig, [0, 0, 0.08], SensingConfig())
    frame = sensor.measure(0.0, p, R, R_reported)
    assert np.array_equal(frame.pose_R, R_reported) and np.array_equal(frame.pose_p_m, p)
    assert np.array_equal(frame.s, features(paper_rig, p, R, [0, 0, 0.08]).s[0])
    assert not np.allclose(frame.s, features(paper_rig, p, R_reported, [0, 0, 0.08]).s[0])


def test_damped_pinv_is_the_damped_least_squares_formula():
    """damped_pinv = J^T (J J^T + mu^2 I)^-1, mu = damping * sigma_max (its docstring), computed
    here by a linear solve instead of the SVD; by hand for J = diag(2, 1), damping 0.5: mu = 1,
    entries s / (s^2 + 1) = (0.4, 0.5)."""
    assert damped_pinv(np.diag([2.0, 1.0]), 0.5) == pytest.approx(np.diag([0.4, 0.5]), abs=1e-15)
    rng = np.random.default_rng(5)
    for _ in range(20):
        J = rng.normal(size=(5, 5))
        mu = 0.1 * np.linalg.norm(J, 2)
        expected = J.T @ np.linalg.solve(J @ J.T + mu**2 * np.eye(5), np.eye(5))
        assert np.allclose(damped_pinv(J, 0.1), expected, atol=1e-12)


def test_kalman_filter_equals_row_wise_recursive_least_squares():
    """With H = dr^T kron I and P0, Q isotropic, the covariance stays Sigma kron I, and the filter
    on vec(J) (25 states) is recursive least squares on J's rows with a 5 x 5 Sigma:
    Sigma += q I; g = Sigma dr / (dr^T Sigma dr + r); J += (ds - J dr) g^T; Sigma -= g dr^T Sigma.
    An independent implementation, compared over 30 updates with moves of every size."""
    rng = np.random.default_rng(6)
    p0, q, r = 2.0, 0.05, 0.3
    kalman = KalmanJacobian.start(np.eye(5), p0, q, r)
    J, Sigma = np.eye(5), p0 * np.eye(5)
    truth = rng.normal(size=(5, 5))
    for _ in range(30):
        dr = rng.normal(size=5) * rng.uniform(0.1, 3.0)
        ds = truth @ dr + rng.normal(size=5) * 0.2
        kalman = kalman.update(ds, dr)
        Sigma = Sigma + q * np.eye(5)
        g = Sigma @ dr / (dr @ Sigma @ dr + r)
        J = J + np.outer(ds - J @ dr, g)
        Sigma = Sigma - np.outer(g, dr) @ Sigma
        assert np.allclose(kalman.J, J, atol=1e-10)


@pytest.mark.parametrize(("tick_hz", "frame_hz"), [(50.0, 30.0), (20.0, 30.0), (1000.0, 30.0)])
def test_sensor_takes_a_frame_at_the_first_tick_after_each_frame_time(paper_rig, tick_hz, frame_hz):
    """sensing.py: frames at k / frame_rate, each taken at the first control tick at or after it;
    ticks slower than frames take one (the newest) per tick. Expected here from integer arithmetic:
    tick j takes a frame iff a frame time k / f lies in (t_{j-1}, t_j], i.e. floor(j f / r) > floor((j-1) f / r)."""
    import math

    p, R = np.array([0.45, -0.3, 0.35]), np.eye(3)
    sensor = Sensor(paper_rig, [0, 0, 0.08], SensingConfig(frame_rate_hz=frame_hz))
    n = int(tick_hz)  # one second of ticks
    taken = [sensor.capture(j / tick_hz, p, R) is not None for j in range(n)]
    expected = [j == 0 or math.floor(j * frame_hz / tick_hz + 1e-9) > math.floor((j - 1) * frame_hz / tick_hz + 1e-9)
                for j in range(n)]
    assert taken == expected
    assert sum(taken) == min(n, int(frame_hz))


def test_estimators_skip_moves_up_to_min_step_and_no_larger():
    """min_step is a norm of dr (mm or deg): |dr| = 0.45 is skipped with min_step 0.5, 0.6 is not."""
    small, large = np.array([0.45, 0, 0, 0, 0]), np.array([0.6, 0, 0, 0, 0])
    ds = np.array([3.0, 0, 0, 0, 0])
    for estimator in (KalmanJacobian.start(np.eye(5), 1.0, 1e-4, 0.1, min_step=0.5),
                      BroydenJacobian(np.eye(5), 0.5, min_step=0.5)):
        assert estimator.update(ds, small) is estimator
        assert not np.allclose(estimator.update(ds, large).J, np.eye(5))

"""Tests of bvs_theory.arm.dynamics: zero-order hold, integrators, energy, events."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from bvs_theory.arm.dynamics import DynamicsResult, pd_gravity_controller, simulate_dynamics
from bvs_theory.arm.robot import load_robot

PUMA = load_robot("puma560")
QN, QR = PUMA.named_poses["qn"], PUMA.named_poses["qr"]


def energy(robot, res):
    pairs = zip(res.q, res.dq, strict=True)
    return np.array([robot.kinetic_energy(q, v) + robot.potential_energy(q) for q, v in pairs])


def zero_torque(robot):
    return lambda t, q, dq: np.zeros(robot.nv)


def test_pd_gravity_reaches_its_target_with_rk4():
    res = simulate_dynamics(PUMA, QN, np.zeros(6), pd_gravity_controller(PUMA, QR, 100.0, 20.0),
                            control_period_s=1e-3, duration_s=5.0)
    assert res.status == "completed" and res.ok
    assert res.t.shape == (5001,) and res.q.shape == (5001, 6) and res.tau.shape == (5001, 6)
    np.testing.assert_allclose(np.diff(res.t), 1e-3, atol=1e-12)
    assert res.n_rhs == 4 * 5000
    assert np.abs(res.q[-1] - QR).max() < 1e-3 and np.abs(res.dq[-1]).max() < 1e-2
    assert np.abs(res.q[0] - QR).max() > 1.0


def test_controller_is_sampled_once_per_period_and_torque_is_held():
    calls = []
    base = pd_gravity_controller(PUMA, QR, 100.0, 20.0)

    def ctrl(t, q, dq):
        calls.append(t)
        return base(t, q, dq)

    res = simulate_dynamics(PUMA, QN, np.zeros(6), ctrl, control_period_s=0.01, duration_s=0.2, dt_s=1e-3)
    np.testing.assert_allclose(calls, np.arange(20) * 0.01, atol=1e-12)
    for k in range(20):  # tau[k] is the controller's output at the sampled state
        np.testing.assert_allclose(res.tau[k], base(res.t[k], res.q[k], res.dq[k]), atol=1e-12)
    np.testing.assert_array_equal(res.tau[-1], res.tau[-2])


def _direct_zoh_reference(robot, q0, ctrl, T, n):
    """Independent ZOH: solve_ivp on [kT, (k+1)T] with tau = ctrl(kT, x(kT)) held."""
    x = np.concatenate([q0, np.zeros(robot.nv)])
    out = [x]
    for k in range(n):
        tau = ctrl(k * T, x[:6], x[6:])
        sol = solve_ivp(lambda t, x, tau=tau: np.concatenate(
            [x[6:], pin.aba(robot.model, robot.data, x[:6], x[6:], tau)]),
            (k * T, (k + 1) * T), x, method="DOP853", rtol=1e-12, atol=1e-12)
        x = sol.y[:, -1]
        out.append(x)
    return np.array(out)


def test_zoh_matches_a_direct_piecewise_constant_solve_ivp():
    T, n = 0.01, 40
    ctrl = pd_gravity_controller(PUMA, QR, 100.0, 20.0)
    ref = _direct_zoh_reference(PUMA, QN, ctrl, T, n)
    rk4 = simulate_dynamics(PUMA, QN, np.zeros(6), ctrl, control_period_s=T, duration_s=n * T, dt_s=2.5e-4)
    ivp = simulate_dynamics(PUMA, QN, np.zeros(6), ctrl, control_period_s=T, duration_s=n * T,
                            method="DOP853", rtol=1e-11, atol=1e-12)
    for res in (rk4, ivp):
        assert res.status == "completed"
        np.testing.assert_allclose(res.q, ref[:, :6], atol=1e-8)
        np.testing.assert_allclose(res.dq, ref[:, 6:], atol=1e-7)
    # the hold matters: a continuously evaluated PD law gives a visibly different motion
    cont = solve_ivp(lambda t, x: np.concatenate([x[6:], pin.aba(PUMA.model, PUMA.data, x[:6], x[6:],
                                                                  ctrl(t, x[:6], x[6:]))]),
                     (0.0, n * T), np.concatenate([QN, np.zeros(6)]), method="DOP853", rtol=1e-10,
                     atol=1e-12, t_eval=rk4.t)
    assert np.abs(cont.y[:6].T - ref[:, :6]).max() > 1e-3


def test_rk4_is_fourth_order():
    ctrl = pd_gravity_controller(PUMA, QR, 100.0, 20.0)
    runs = [simulate_dynamics(PUMA, QN, np.zeros(6), ctrl, control_period_s=4e-3, duration_s=0.4, dt_s=dt)
            for dt in (4e-3, 2e-3, 2.5e-4)]
    e1, e2 = (np.abs(r.q[-1] - runs[2].q[-1]).max() for r in runs[:2])
    assert 10.0 < e1 / e2 < 24.0


def test_energy_is_conserved_without_torque_or_friction():
    """tau = 0, no friction, RK4 at 1 kHz (the servo settings): the Puma falls from qz."""
    res = simulate_dynamics(PUMA, PUMA.named_poses["qz"], np.zeros(6), zero_torque(PUMA),
                            control_period_s=1e-3, duration_s=5.0, check_limits=False)
    E = energy(PUMA, res)
    scale = max(PUMA.kinetic_energy(q, v) for q, v in zip(res.q, res.dq, strict=True))
    assert scale > 10.0  # a real motion (J)
    assert np.abs(E - E[0]).max() < 1e-6 * scale


def test_friction_dissipates_energy():
    """Friction on, no torque: energy only decreases, and the fixed-step RK4 (generic path) and the
    adaptive DOP853 path, which add the friction torque in separate code, give the same motion
    (the smoothed Coulomb term is stiff: RK4 needs 0.1 ms steps to agree to 1e-6 rad)."""
    robot = load_robot("puma560", friction=True)
    runs = [simulate_dynamics(robot, robot.named_poses["qz"], np.zeros(6), zero_torque(robot), control_period_s=1e-3,
                              duration_s=1.0, check_limits=False, method=method, dt_s=1e-4, rtol=1e-10, atol=1e-12)
            for method in ("rk4", "DOP853")]
    for res in runs:
        E = energy(robot, res)
        assert np.diff(E).max() < 1e-9 and E[0] - E[-1] > 1.0
    np.testing.assert_allclose(runs[0].q, runs[1].q, atol=1e-6)


def test_continuous_joints_nq_greater_than_nv():
    robot = load_robot("kinova")
    assert robot.nq == 9 and robot.nv == 6
    rng = np.random.default_rng(3)
    q0, qd = robot.random_configuration(rng), robot.random_configuration(rng)
    free = simulate_dynamics(robot, q0, np.zeros(6), zero_torque(robot), control_period_s=1e-3,
                             duration_s=0.5, dt_s=2.5e-4, check_limits=False)
    E = energy(robot, free)
    scale = max(robot.kinetic_energy(q, v) for q, v in zip(free.q, free.dq, strict=True))
    assert scale > 0.1 and np.abs(E - E[0]).max() < 1e-5 * scale
    cos_sin = [jm.idx_q for jm in robot.model.joints[1:] if jm.nq == 2]
    for i in cos_sin:
        np.testing.assert_allclose(np.hypot(free.q[:, i], free.q[:, i + 1]), 1.0, atol=1e-12)
    m = np.diag(robot.mass_matrix(q0))
    ctrl = pd_gravity_controller(robot, qd, 25.0 * m, 10.0 * m)
    a = simulate_dynamics(robot, q0, np.zeros(6), ctrl, control_period_s=1e-3, duration_s=1.0,
                          check_limits=False)
    b = simulate_dynamics(robot, q0, np.zeros(6), ctrl, control_period_s=1e-3, duration_s=1.0,
                          method="DOP853", rtol=1e-10, atol=1e-12, check_limits=False)
    assert a.status == b.status == "completed"
    np.testing.assert_allclose(a.q, b.q, atol=1e-7)
    assert np.abs(pin.difference(robot.model, a.q[-1], qd)).max() < 0.2 * np.abs(
        pin.difference(robot.model, q0, qd)).max()


@pytest.mark.parametrize("method", ["rk4", "RK45"])
def test_non_finite_torque_diverges_cleanly(method):
    def ctrl(t, q, dq):
        return PUMA.gravity(q) if t < 0.05 - 1e-9 else np.full(6, np.nan)

    res = simulate_dynamics(PUMA, QN, np.zeros(6), ctrl, control_period_s=1e-3, duration_s=0.2, method=method)
    assert res.status == "diverged" and not res.ok
    assert 0.05 <= res.t[-1] <= 0.051 + 1e-12
    assert len(res.t) == len(res.q) == len(res.dq) == len(res.tau) == 52
    assert np.isfinite(res.q[:-1]).all()


@pytest.mark.parametrize("method", ["rk4", "DOP853"])
def test_runaway_torque_diverges(method):
    res = simulate_dynamics(PUMA, QN, np.zeros(6), lambda t, q, dq: np.full(6, 1e9), control_period_s=1e-3,
                            duration_s=0.2, method=method)
    assert res.status == "diverged" and res.t[-1] <= 1e-3 + 1e-12


@pytest.mark.parametrize("method", ["rk4", "RK45"])
def test_leaving_the_joint_limits_stops_the_run(method):
    q0 = QR.copy()
    q0[0] = np.deg2rad(150.0)
    res = simulate_dynamics(PUMA, q0, np.array([2.0, 0, 0, 0, 0, 0]), pd_gravity_controller(PUMA, q0, 0.0, 0.0),
                            control_period_s=1e-3, duration_s=0.5, method=method)
    assert res.status == "joint_limit" and not res.ok
    limit = PUMA.upper[0]
    assert 0.08 < res.t[-1] < 0.095
    assert limit - 1e-9 <= res.q[-1, 0] <= limit + 2.0 * 1e-3  # located within one RK4 step (1 ms, 2 rad/s)
    if method == "RK45":
        assert abs(res.q[-1, 0] - limit) < 1e-8  # located by the event function
    assert (res.q[:-1, 0] <= limit).all()


def test_stop_callback():
    calls = []

    def ctrl(t, q, dq):
        calls.append(t)
        return PUMA.gravity(q)

    res = simulate_dynamics(PUMA, QN, np.zeros(6), ctrl, control_period_s=1e-3, duration_s=1.0,
                            stop=lambda t, q, dq: "reached" if t >= 0.1 - 1e-12 else None)
    assert res.status == "stopped:reached" and res.ok
    assert len(res.t) == 101 and res.t[-1] == pytest.approx(0.1) and len(calls) == 100


def test_bad_arguments_are_rejected():
    ctrl = pd_gravity_controller(PUMA, QR, 1.0, 1.0)
    with pytest.raises(ValueError, match="must divide"):
        simulate_dynamics(PUMA, QN, np.zeros(6), ctrl, control_period_s=1e-3, duration_s=1.0, dt_s=3e-4)
    with pytest.raises(ValueError, match="multiple"):
        simulate_dynamics(PUMA, QN, np.zeros(6), ctrl, control_period_s=1e-3, duration_s=1.0005)
    with pytest.raises(ValueError, match="outside the joint limits"):
        simulate_dynamics(PUMA, np.full(6, 4.0), np.zeros(6), ctrl, control_period_s=1e-3, duration_s=0.01)
    with pytest.raises(ValueError, match="controller returned shape"):
        simulate_dynamics(PUMA, QN, np.zeros(6), lambda t, q, dq: np.zeros(3), control_period_s=1e-3,
                          duration_s=0.01)


def test_a_dynamics_result_is_built_by_keyword_only():
    values = {"t": np.zeros(1), "q": np.zeros((1, 6)), "dq": np.zeros((1, 6)), "tau": np.zeros((1, 6)),
              "status": "completed", "message": "", "n_rhs": 0, "wall_time_s": 0.0}
    with pytest.raises(TypeError):
        DynamicsResult(*values.values())
    assert DynamicsResult(**values).ok

"""Decay of the Lyapunov function (the design card): Hypothesis properties.

Three families:

* the Cartesian-level DP law from certified starts (docs/theory/certificate.md): the window maximum of
  ``||D e||∞`` over 2L+1 consecutive ticks never increases and falls per window by at least the
  certified factor ``1 - alpha (1 - q)``, on rigs drawn near the experiment's, latency 0-2 frames;
* the torque level on a synthetic arm (Pinocchio's sample manipulator, tool-point features built
  in the test): with ``S Js = I`` the paper's ``V = ½ q̇ᵀ M q̇ + ½ eᵀ S Kp S e`` decays, and with
  decoupled monotone features the integral V of ``proofs/lyapunov.py`` decays;
* the real image Jacobian: Hypothesis keeps finding a state where the exact ``V̇`` is positive.

Bounds come from the certificate (its q and weights) and from the run's own records (the step
scale alpha), never from numbers copied from an output.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest
from conftest import REPO
from hypothesis import HealthCheck, Phase, assume, find, given, settings
from hypothesis import strategies as st
from strategies import finite, near_shipped_table, z_direction

from bvs_theory.certificates.contraction import assess, certify, goal_state
from bvs_theory.config import ConfigError, parse_config, read_toml
from bvs_theory.control.dp import joint_damping
from bvs_theory.core.geometry import matrix_to_euler_xyz, pose_mm_deg_to_position_rotation, rotation_from_vector
from bvs_theory.engine import lifecycle as closedloop
from bvs_theory.engine.batch import simulate
from bvs_theory.proofs.lyapunov import lyapunov_vdot_terms
from bvs_theory.vision.features import PER_MM_DEG, feature_error5, features, image_jacobian5

EXP_TOML = REPO / "experiments" / "configs" / "paper_exp.toml"
SIM_TOML = REPO / "experiments" / "configs" / "paper_sim.toml"
EXP_TABLE = read_toml(EXP_TOML)
#: Simulated seconds of a Cartesian run (the property holds on any prefix of a run).
RUN_S = 2.0
#: Relative slack of the float comparisons (features and Newton execution residuals, 1e-7 m).
SLACK = 1e-6


# --- the Cartesian level: certified starts ----------------------------------------------------

def _pose_in_z_space(cfg, cert, u, fraction):
    """The pose (mm, deg) ``y* ⊕ (D Js(y*))⁻¹ u t``, ``t = fraction c*``: linearised z-space from the goal."""
    goal = goal_state(cfg)
    Js = image_jacobian5(cfg.rig(), goal.p_m, goal.R, cfg.markers.p2_offset_m)[0] * PER_MM_DEG
    step = np.linalg.solve(cert.weights[:, None] * Js, u) * fraction * cert.level
    p = goal.p_m + step[:3] * 1e-3
    R = rotation_from_vector(np.radians([step[3], 0.0, step[4]])) @ goal.R
    return np.concatenate([p * 1e3, np.degrees(matrix_to_euler_xyz(R))])


def _slowed_arm(scale):
    """``closedloop.robot_from_config`` with every joint's maximum speed multiplied by ``scale``."""
    original = closedloop.robot_from_config

    def load(config):
        robot = original(config)
        model = robot.model.copy()
        model.velocityLimit = model.velocityLimit * scale
        return dataclasses.replace(robot, model=model, data=model.createData())

    return load


def _step_scales(result, cfg):
    """alpha_j of every executed step j (K - 1,): the saturation's scale (dx_cmd against the unsaturated
    ``-T K S e_used``, the smaller of its translation and rotation parts) times the joint-speed limit's
    (the executed translation of the tool point against dx_cmd's). 0 where the law had no frame yet."""
    c = cfg.controller
    unsat = -np.asarray(c.gain_per_s) * result.signs * result.e_measured / c.rate_hz
    dx = result.dx_cmd
    alpha = np.zeros(len(dx) - 1)
    moved = np.linalg.norm(np.diff(result.pose_mm_deg[:, :3], axis=0), axis=1)
    for j in range(len(alpha)):
        if not np.all(np.isfinite(unsat[j])):
            continue  # no frame: no step
        a_sat = 1.0
        for part in (slice(0, 3), slice(3, 5)):
            wanted = np.linalg.norm(unsat[j, part])
            if wanted > 0:
                a_sat = min(a_sat, np.linalg.norm(dx[j, part]) / wanted)
        commanded = np.linalg.norm(dx[j, :3])
        a_speed = min(1.0, moved[j] / commanded) if commanded > 1e-9 else 1.0
        alpha[j] = a_sat * a_speed
    return alpha


def _contraction_at(cert, level):
    """q of the smallest profiled region Omega_c' with c' >= level (theory/certificate.md: nested regions are certified
    with their own q); the certificate's q above the profile."""
    levels = np.asarray(cert.profile["level"])
    j = int(np.searchsorted(levels, level * (1 - 1e-12), side="left"))
    return cert.profile["contraction"][j] if j < levels.size else cert.contraction


def _windows(z, span):
    """W_k = max(z_{k-span+1}, ..., z_k), the history before tick 0 at rest (= z_0)."""
    padded = np.concatenate([np.full(span - 1, z[0]), z])
    return np.array([padded[k:k + span].max() for k in range(z.size)])


def _certified_run(data, *, speed_scales=(1.0,)):
    """Draw a rig near the experiment's, certify it, draw a certified start; run DP noise-free."""
    table = data.draw(near_shipped_table(EXP_TABLE), label="table")
    boost = data.draw(st.sampled_from((1.0, 6.0, 8.0)), label="translation gains boost")  # fast, latency-bound loops
    table["controller"]["gain_per_s"] = [g * (boost if i < 3 else 1.0)
                                         for i, g in enumerate(table["controller"]["gain_per_s"])]
    table["sensing"].update(pixel_noise_px=0.0, round_to_pixel=False)
    table["scenario"]["duration_s"] = RUN_S
    try:
        cfg = parse_config(table, source="drawn near paper_exp")
        cert = certify(cfg)
    except ConfigError:
        assume(False)  # the drawn goal left the view: no certificate to test
    assume(cert.certified)
    u = data.draw(z_direction(), label="z direction")
    fraction = data.draw(finite(0.2, 0.98), label="fraction of c*")
    pose = _pose_in_z_space(cfg, cert, u, fraction)
    verdict = assess(cert, cfg, pose)
    assume(verdict.start_certified)
    run_table = copy.deepcopy(table)
    run_table["scenario"]["initial_pose"] = pose.tolist()
    run_cfg = parse_config(run_table, source="drawn near paper_exp")
    scale = data.draw(st.sampled_from(speed_scales), label="joint speed scale")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(closedloop, "robot_from_config", _slowed_arm(scale))
        result = simulate(run_cfg)
    assume(result.t_s.size > 1)  # the arm could not start (IK of the start): not the law's business
    return run_cfg, cert, result


def _check_decay(run_cfg, cert, result):
    """The theorem of theory/certificate.md on one run's records: the window maximum W_k of ||D e||∞ over 2L+1 ticks
    never rises, and ``W_{k+2L+1} <= (1 - alpha (1 - q)) W_k`` with q of the region at level W_k and alpha
    the smallest step scale of steps k..k+2L."""
    L = cert.latency_ticks
    z = np.max(np.abs(result.e) * cert.weights, axis=1)
    W = _windows(z, 2 * L + 1)
    # The arm executes a command only to closedloop's residual (1e-7 m, 1e-7 rad): a step T K e below it is
    # not executed, so near the goal z stalls at ~ d_i tol_exec / (T K_i); check above 10 x that floor.
    c = run_cfg.controller
    tol_exec = np.array([1e-4, 1e-4, 1e-4, np.degrees(1e-7), np.degrees(1e-7)])  # mm, deg
    floor = 10.0 * float(np.max(cert.weights * tol_exec * c.rate_hz / np.asarray(c.gain_per_s)))
    rose = (W[1:] > W[:-1] * (1 + SLACK)) & (W[:-1] > floor)
    assert not rose.any(), f"window maximum rose at tick {np.argmax(rose)} (L = {L})"  # never increases
    # falls per window by 1 - alpha (1 - q), alpha the smallest step scale of the window's steps
    alpha = _step_scales(result, run_cfg)
    n = 2 * L + 1
    for k in range(z.size - n):
        if W[k] <= floor:
            break
        q = _contraction_at(cert, W[k])
        factor = 1.0 - float(np.min(alpha[k:k + n])) * (1.0 - q)
        assert W[k + n] <= factor * W[k] * (1 + SLACK) + 1e-12, (
            f"tick {k}: window maximum {W[k]:.6g} -> {W[k + n]:.6g}, above the certified {factor:.6g} x")
    assert result.status != "feature_lost", result.message  # a certified start stays in view (in Omega_c)
    assert np.array_equal(result.signs, cert.signs)  # the probe found the certificate's S


@settings(max_examples=12, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(data=st.data())
def test_window_maximum_decays_from_certified_starts(data):
    """From a start inside Omega_c* (a rig, markers, gains and latency 0-2 drawn near the experiment's),
    noise-free DP at the Cartesian level: the maximum of ||D e||∞ over 2L+1 consecutive ticks never
    increases and falls per window by at least 1 - alpha (1 - q), alpha from the run's own records."""
    _check_decay(*_certified_run(data))


@settings(max_examples=4, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(data=st.data())
def test_window_maximum_decays_when_the_joint_speed_limit_scales_the_steps(data):
    """The same with the arm's joint speeds cut (10^-4, 10^-5 of the specification's): the speed limit
    scales whole steps by alpha << 1, which the certificate's q does not cover; the factor
    1 - alpha (1 - q) does (docs/theory/certificate.md)."""
    run_cfg, cert, result = _certified_run(data, speed_scales=(1e-4, 1e-5))
    assume(np.min(_step_scales(result, run_cfg)[cert.latency_ticks:]) < 0.1)  # the limit did bind
    _check_decay(run_cfg, cert, result)


def test_a_window_of_2L_plus_1_ticks_is_needed_with_latency():
    """The experiment's rig, one frame of latency (L = 1), translation gains 8 x: from a certified start
    the maximum over L + 1 ticks rises (the delayed error overshoots), the one over 2L + 1 does not."""
    table = copy.deepcopy(EXP_TABLE)
    table["sensing"].update(pixel_noise_px=0.0, latency_frames=1)
    table["scenario"]["duration_s"] = RUN_S
    gains = table["controller"]["gain_per_s"]
    table["controller"]["gain_per_s"] = [8.0 * g if i < 3 else g for i, g in enumerate(gains)]
    cfg = parse_config(table, source="paper_exp, fast translation")
    cert = certify(cfg)
    table["scenario"]["initial_pose"] = _pose_in_z_space(cfg, cert, np.array([-1.0, 0.3, 0.2, 0.0, 0.0]), 0.9).tolist()
    run_cfg = parse_config(table, source="paper_exp, fast translation")
    assert cert.latency_ticks == 1 and assess(cert, run_cfg).start_certified
    result = simulate(run_cfg)
    z = np.max(np.abs(result.e) * cert.weights, axis=1)
    short = _windows(z, cert.latency_ticks + 1)
    assert np.any(short[1:] > short[:-1] * (1 + SLACK))
    _check_decay(run_cfg, cert, result)


# --- the torque level: a synthetic arm with decoupled features -----------------------------------

_ARM = pin.buildSampleModelManipulator()
_TOOL = _ARM.nframes - 1  # the last frame (the effector)


def _tool_point(data, q):
    pin.forwardKinematics(_ARM, data, q)
    pin.updateFramePlacement(_ARM, data, _TOOL)
    return data.oMf[_TOOL].translation.copy()


def _J3(data, q):
    """Rows (vx, vy, vz) of the tool point's world-aligned Jacobian: J5 of a position-only task."""
    return pin.computeFrameJacobian(_ARM, data, q, _TOOL, pin.LOCAL_WORLD_ALIGNED)[:3]


@dataclasses.dataclass(frozen=True)
class _Features:
    """Decoupled monotone features of the tool point: ``e_i = f_i(x_i) - f_i(x_i*)``, ``f_i(x) = sigma_i (a_i x
    + b_i (x - c_i)^3)`` with ``a_i > 0``, ``b_i >= 0`` (so ``sigma_i f_i' > 0``); ``b = 0`` gives
    ``e = S (x - x*)`` and ``S Js = I``."""

    sigma: np.ndarray
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    x_star: np.ndarray

    def f(self, x):
        return self.sigma * (self.a * x + self.b * (x - self.c) ** 3)

    def e(self, x):
        return self.f(x) - self.f(self.x_star)

    def potential(self, x):
        """``sum_i sigma_i k_i int_{x_i*}^{x_i} (f_i - f_i(x_i*))`` per unit k (closed form), shape (3,)."""
        def F(v):  # an antiderivative of f
            return self.sigma * (self.a * v * v / 2 + self.b * (v - self.c) ** 4 / 4)
        return self.sigma * (F(x) - F(self.x_star) - self.f(self.x_star) * (x - self.x_star))


def _torque_run(feats, kp, kd, q0, signs, duration_s=0.5, dt=1e-3):
    """RK4 of ``M q̈ + C q̇ + g = tau``, ``tau = g - Kd q̇ - J5ᵀ Kp S e`` (paper eqs. 27-28), the controller
    evaluated at every stage (no hold): returns the paper's V and the integral V at every step."""
    data = _ARM.createData()

    def accel(q, dq):
        x = _tool_point(data, q)
        tau = pin.computeGeneralizedGravity(_ARM, data, q) - kd * dq - _J3(data, q).T @ (kp * signs * feats.e(x))
        return pin.aba(_ARM, data, q, dq, tau)

    def energies(q, dq):
        kinetic = 0.5 * dq @ pin.crba(_ARM, data, q) @ dq
        x = _tool_point(data, q)
        e = feats.e(x)
        return kinetic + 0.5 * np.sum(kp * e * e), kinetic + np.sum(kp * feats.potential(x))

    q, dq = q0.copy(), np.zeros(_ARM.nv)
    out = [energies(q, dq)]
    for _ in range(round(duration_s / dt)):
        k1q, k1v = dq, accel(q, dq)
        k2q, k2v = dq + dt / 2 * k1v, accel(q + dt / 2 * k1q, dq + dt / 2 * k1v)
        k3q, k3v = dq + dt / 2 * k2v, accel(q + dt / 2 * k2q, dq + dt / 2 * k2v)
        k4q, k4v = dq + dt * k3v, accel(q + dt * k3q, dq + dt * k3v)
        q = q + dt / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
        dq = dq + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        out.append(energies(q, dq))
    return np.array(out)


@st.composite
def _torque_problem(draw, cubic):
    lo, hi = _ARM.lowerPositionLimit, _ARM.upperPositionLimit
    q0 = np.array([draw(finite(max(a, -2.0), min(b, 2.0))) for a, b in zip(lo, hi, strict=True)])
    x0 = _tool_point(_ARM.createData(), q0)
    x_star = x0 + np.array([draw(finite(-0.15, 0.15)) for _ in range(3)])
    sigma = np.array([draw(st.sampled_from((-1.0, 1.0))) for _ in range(3)])
    a = np.array([draw(finite(0.5, 2.0)) for _ in range(3)]) if cubic else np.ones(3)
    b = np.array([draw(finite(0.0, 30.0)) for _ in range(3)]) if cubic else np.zeros(3)
    c = x0 + np.array([draw(finite(-0.2, 0.2)) for _ in range(3)])
    kp = np.array([draw(finite(5.0, 60.0)) for _ in range(3)])
    kd = np.array([draw(finite(0.5, 5.0)) for _ in range(_ARM.nv)])
    return _Features(sigma, a, b, c, x_star), kp, kd, q0


def _non_increasing(V):
    """Largest rise of V between steps, relative to the start's V (RK4's error is far below 1e-9)."""
    return float(np.max(np.diff(V)) / V[0])


@settings(max_examples=8)
@given(problem=_torque_problem(cubic=False))
def test_paper_energy_decays_when_S_Js_is_I(problem):
    """Torque level, e = S (x - x*) on the tool point of Pinocchio's sample manipulator (S Js = I by
    construction, J5 its position rows): the paper's V = ½ q̇ᵀ M q̇ + ½ eᵀ S Kp S e never rises and falls."""
    feats, kp, kd, q0 = problem
    assume(np.max(np.abs(feats.e(_tool_point(_ARM.createData(), q0)))) > 0.02)
    V = _torque_run(feats, kp, kd, q0, feats.sigma)[:, 0]
    assert _non_increasing(V) <= 1e-9
    assert V[-1] < V[0]


@settings(max_examples=8)
@given(problem=_torque_problem(cubic=True))
def test_integral_energy_decays_for_decoupled_monotone_features(problem):
    """Torque level, e_i = f_i(x_i) - f_i(x_i*) with f_i monotone and nonlinear (S Js = diag|f_i'| != I): the
    integral V = ½ q̇ᵀ M q̇ + Σ k_i σ_i ∫ (f_i - f_i(x_i*)) of proofs/lyapunov.py never rises and falls."""
    feats, kp, kd, q0 = problem
    assume(np.max(np.abs(feats.e(_tool_point(_ARM.createData(), q0)))) > 0.02)
    V = _torque_run(feats, kp, kd, q0, feats.sigma)[:, 1]
    assert _non_increasing(V) <= 1e-9
    assert V[-1] < V[0]


# --- the real image Jacobian: the refutation ----------------------------------------------------

@pytest.mark.parametrize("path", [SIM_TOML, EXP_TOML], ids=["simulation", "experiment"])
def test_real_image_jacobian_admits_a_state_with_positive_vdot(path):
    """Hypothesis finds a state (pose within 150 mm / 30 deg of the goal, seen by both cameras, and a
    Cartesian rate x5 = J5 q̇, M = I, the shipped torque gains) where the exact V̇ = -q̇ᵀ Kd q̇ +
    eᵀ S Kp (S Js - I) J5 q̇ with the true image Jacobian is positive: the paper's eq. 34 is refuted."""
    cfg = parse_config(read_toml(path), source=str(path))
    rig, off, c = cfg.rig(), cfg.markers.p2_offset_m, cfg.controller
    goal = np.asarray(cfg.scenario.desired_pose)
    s_star = features(rig, *pose_mm_deg_to_position_rotation(goal), off).s
    kp = np.diag(np.asarray(c.torque_kp))
    kd = np.diag(np.asarray(joint_damping(c.torque_kd, 6, "denso_vs6556"))[:5])
    eye, zero = np.eye(5), np.zeros((5, 5))

    def vdot(state):
        offset, direction, speed = state
        p, R = pose_mm_deg_to_position_rotation(goal + offset)
        seen = features(rig, p, R, off)
        if not seen.valid[0]:
            return -math.inf
        Js = image_jacobian5(rig, p, R, off)[0] * PER_MM_DEG  # per mm, per deg; e in px, deg
        S = np.diag(np.sign(np.diag(Js)))
        e = feature_error5(seen.s, s_star)[0]
        x5 = speed * direction / max(np.linalg.norm(direction), 1e-12)  # mm/s, deg/s (J5 = I)
        return float(lyapunov_vdot_terms(eye, zero, zero, kd, kp, S, Js, eye, x5, e)[2])

    states = st.tuples(st.tuples(*[finite(-150, 150)] * 3, *[finite(-30, 30)] * 3).map(np.array),
                       st.tuples(*[finite(-1, 1)] * 5).map(np.array), finite(1e-4, 1.0))
    # the first state found is enough (no shrinking: the refutation needs one, not the simplest)
    found = find(states, lambda s: vdot(s) > 0, settings=settings(max_examples=2000, database=None,
                                                                  derandomize=True, phases=[Phase.generate]))
    assert vdot(found) > 0

"""The certificate of the Cartesian-level DP law (docs/theory/certificate.md): references, cross-checks, findings.

Numbers asserted here come from docs/theory/certificate.md (which names them: the Perron roots at the goals measured
with the project's ``image_jacobian5``) or from independent computations in the test (SciPy
minimisation, finite differences of the features, the law's own definitions), never from the
certificate's output.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math

import numpy as np
import pytest
from conftest import PAPER_TOML, REPO
from scipy.optimize import minimize

from bvs_theory.certificates.contraction import (
    MARGIN_PX,
    M_of,
    assess,
    certificate_key,
    certify,
    goal_state,
    latency_ticks,
    perron_weights,
    ticks_bound,
)
from bvs_theory.cli import main
from bvs_theory.config import ConfigError, load_config, parse_config, read_toml
from bvs_theory.core.geometry import matrix_to_euler_xyz, pose_mm_deg_to_position_rotation, rotation_from_vector
from bvs_theory.vision.features import PER_MM_DEG, feature_error5, features, image_jacobian5

EXP_TOML = REPO / "experiments" / "configs" / "paper_exp.toml"
SIM_TOML = REPO / "experiments" / "configs" / "paper_sim.toml"
ISSUE_KEYS = {"law", "weights", "A", "B", "rho", "mu", "latency_ticks", "condition", "contraction", "level", "method",
              "samples", "radius_mm", "radius_deg", "start_ratio", "start_certified", "ticks_bound", "reason"}


@pytest.fixture(scope="module")
def exp():
    cfg = load_config(EXP_TOML)
    return cfg, certify(cfg)


@pytest.fixture(scope="module")
def sim():
    cfg = load_config(SIM_TOML)
    return cfg, certify(cfg)


def _with(path, **sections):
    """The config of ``path`` with some keys changed: ``_with(p, controller={"max_rate_deg_s": 2})``."""
    table = copy.deepcopy(read_toml(path))
    for section, keys in sections.items():
        table.setdefault(section, {}).update(keys)
    return parse_config(table, source=str(path))


def _goal_X(cfg):
    """T Js K S at the goal (unweighted), from the project's image Jacobian, S from its diagonal."""
    p, R = pose_mm_deg_to_position_rotation(cfg.scenario.desired_pose)
    J = image_jacobian5(cfg.rig(), p, R, cfg.markers.p2_offset_m)[0] * PER_MM_DEG
    K = np.asarray(cfg.controller.gain_per_s)
    return J * (K * np.sign(np.diag(J)))[None, :] / cfg.controller.rate_hz


def _perron(P):
    return float(np.max(np.abs(np.linalg.eigvals(P))))


def _norm(D, P):
    return float(np.max(np.sum(np.abs(D[:, None] * P / D[None, :]), axis=1)))


def _inf_norm_scipy(P):
    """inf over D of ||D P D^-1||∞ by SciPy, independently of any Perron routine: the smooth epigraph
    form min t s.t. sum_j |P_ij| exp(y_j - y_i) <= t (y = log d, y_0 = 0), solved by SLSQP."""
    P = np.abs(P)

    def rows(v):
        y = np.concatenate([[0.0], v[:4]])
        return v[4] - np.sum(P * np.exp(y[None, :] - y[:, None]), axis=1)

    start = np.concatenate([np.zeros(4), [np.max(P.sum(axis=1))]])
    res = minimize(lambda v: v[4], start, method="SLSQP", constraints=[{"type": "ineq", "fun": rows}],
                   options={"ftol": 1e-12, "maxiter": 500})
    y = np.concatenate([[0.0], res.x[:4]])
    return _norm(np.exp(-y), P)  # the norm attained by the weights found (D = diag(exp(-y)))


# --- references --------------------------------------------------------------------------------

def test_perron_identity_against_scipy_minimisation():
    """inf_D ||D X D^-1||∞ = rho(|X|) (theory/certificate.md): SciPy's minimiser over log D reaches the Perron root,
    never goes below it, and perron_weights attains it (within its documented eps slack)."""
    rng = np.random.default_rng(17)
    for _ in range(6):
        X = rng.uniform(0.0, 1.0, (5, 5)) * (rng.uniform(size=(5, 5)) < 0.8) + 1e-3
        rho = _perron(X)
        best = _inf_norm_scipy(X)
        assert best >= rho * (1 - 1e-9)
        assert best == pytest.approx(rho, rel=1e-5)
        d = perron_weights(X, np.ones(5), eps=1e-6)
        assert rho * (1 - 1e-9) <= _norm(d, X) <= rho * (1 + 1e-5)
        assert np.min(d) == pytest.approx(1.0)  # min_i d_i tol_i = 1


def test_perron_weights_normalised_by_tolerance():
    X = np.random.default_rng(3).uniform(0.1, 1.0, (5, 5))
    tol = np.array([1.0, 2.0, 0.5, 1.5, 3.0])
    d = perron_weights(X, tol, eps=1e-3)
    assert np.min(d * tol) == pytest.approx(1.0)
    assert _norm(d, X) <= _perron(X) * (1 + 5e-3 + 1e-9)


@pytest.mark.parametrize(("rate", "frame", "latency", "L"), [(30, 30, 1, 1), (30, 30, 0, 0), (50, 50, 2, 2),
                                                              (60, 30, 0, 1), (60, 30, 1, 3), (90, 30, 2, 8)])
def test_latency_ticks_when_the_rate_is_a_multiple(rate, frame, latency, L):
    """L = m latency_frames + m - 1, m = rate / frame rate: a frame is used from its arrival until the next
    one arrives m ticks later (docs/theory/certificate.md)."""
    assert latency_ticks(rate, frame, latency) == L


@pytest.mark.parametrize(("rate", "frame"), [(45.0, 30.0), (30.0, 60.0)])
def test_latency_ticks_refuses_other_rates(rate, frame):
    with pytest.raises(ValueError, match="whole multiple"):
        latency_ticks(rate, frame, 1)


# --- cross-checks ------------------------------------------------------------------------------

def _fd_M(cfg, p, R, d, h=(1e-3, 1e-3, 1e-3, 1e-4, 1e-4)):
    """T D Js K S D^-1 from central differences of the features along the law's own steps (mm, deg)."""
    rig, off, c = cfg.rig(), cfg.markers.p2_offset_m, cfg.controller
    s0 = features(rig, p, R, off).s[0]
    J = np.empty((5, 5))
    for j in range(5):
        steps = []
        for sign in (1.0, -1.0):
            dx = np.zeros(5)
            dx[j] = sign * h[j]
            w = np.radians([dx[3], 0.0, dx[4]])
            steps.append(features(rig, p + dx[:3] * 1e-3, rotation_from_vector(w) @ R, off).s[0])
        J[:, j] = (feature_error5(steps[0], s0) - feature_error5(steps[1], s0)) / (2 * h[j])
    S = np.sign(np.diag(J))
    return c.gain_per_s, S, J * (np.asarray(c.gain_per_s) * S)[None, :] * (d[:, None] / d[None, :]) / c.rate_hz


def test_M_of_matches_finite_differences_of_the_features(exp):
    cfg, cert = exp
    rng = np.random.default_rng(5)
    goal = np.asarray(cfg.scenario.desired_pose)
    poses = [goal] + [goal + np.concatenate([rng.uniform(-30, 30, 3), rng.uniform(-8, 8, 3)]) for _ in range(4)]
    off = cfg.markers.p2_offset_m
    for pose in poses:
        p, R = pose_mm_deg_to_position_rotation(pose)
        gain, S, M_fd = _fd_M(cfg, p, R, cert.weights)
        line = R @ off / np.linalg.norm(off)
        M = M_of(cfg.rig(), p[None], line[None], off, period_s=1 / cfg.controller.rate_hz, gain_per_s=gain,
                 signs=S, weights=cert.weights)[0]
        assert M == pytest.approx(M_fd, rel=1e-5, abs=1e-8)


def test_rotation_about_the_line_changes_no_feature_and_no_jacobian(exp):
    """The state is (p1, d): turning the tool about its marker line moves neither marker (theory/certificate.md)."""
    cfg, _ = exp
    rig, off = cfg.rig(), cfg.markers.p2_offset_m
    p, R = pose_mm_deg_to_position_rotation(np.asarray(cfg.scenario.desired_pose) + [10, -5, 3, 4, -3, 6])
    line = R @ off / np.linalg.norm(off)
    for angle in (0.3, 1.7, -2.9):
        R2 = rotation_from_vector(angle * line) @ R
        assert features(rig, p, R2, off).s == pytest.approx(features(rig, p, R, off).s, abs=1e-9)
        assert image_jacobian5(rig, p, R2, off) == pytest.approx(image_jacobian5(rig, p, R, off), rel=1e-9,
                                                                 abs=1e-9)


def test_signs_are_those_of_the_feature_differences_at_the_goal(exp, sim):
    for cfg, cert in (exp, sim):
        p, R = pose_mm_deg_to_position_rotation(cfg.scenario.desired_pose)
        _, S, _ = _fd_M(cfg, p, R, np.ones(5))
        assert cert.signs.tolist() == S.tolist()


def test_interval_enclosures_contain_the_float_model(exp):
    """Rigour of the verified mode's building block: on random small chart boxes, the features and
    T Js K S of points inside each box (float model) lie inside the box's interval enclosure."""
    from bvs_theory.certificates.intervals import box_enclosures, chart
    from bvs_theory.certificates.problem import make_problem

    cfg, _ = exp
    prob = make_problem(cfg, "verified", 1)
    rng = np.random.default_rng(11)
    centre = np.asarray(cfg.scenario.desired_pose)
    xi = chart(prob, centre[None] + np.concatenate([rng.uniform(-20, 20, (8, 3)), rng.uniform(-5, 5, (8, 3))], 1))
    half = np.array([0.5, 0.5, 0.5, 2e-3, 2e-3])
    lo, hi = xi - half, xi + half
    with np.errstate(all="ignore"):
        bx = box_enclosures(prob, lo, hi)
    a, b = _basis(prob.goal.d)
    ell = np.linalg.norm(prob.off)
    for k in range(len(xi)):
        for t in rng.uniform(0, 1, (20, 5)):
            x = lo[k] + t * (hi[k] - lo[k])
            p1 = prob.goal.p_m + x[:3] * 1e-3
            n = prob.goal.d + x[3] * a + x[4] * b
            p2 = p1 + ell * n / np.linalg.norm(n)
            R = _taking(prob.off / ell, (p2 - p1) / ell)
            s = features(cfg.rig(), p1, R, prob.off).s[0]
            e = feature_error5(s, prob.goal.s)
            X = (image_jacobian5(cfg.rig(), p1, R, prob.off)[0] * PER_MM_DEG) * (prob.gain * prob.signs) * prob.T
            for i in range(5):
                assert bx.e[i].lo[k] <= e[i] <= bx.e[i].hi[k]
                for j in range(5):
                    assert bx.X[i][j].lo[k] - 1e-12 <= X[i, j] <= bx.X[i][j].hi[k] + 1e-12


def _mp_model(prob, x, mp):
    """e (5) and X = T Js K S (5, 5) at chart point ``x`` (5,) in 50-digit mpmath, written here from the
    camera model (pinhole, markers p1 and p2 = p1 + l n, th = atan2 of the segment), Js by mpmath
    differentiation along the law's steps; s* the float goal features the certificate uses."""
    a, b = _basis(prob.goal.d)
    M = mp.mpf
    ell = M(float(np.linalg.norm(prob.off)))
    d0 = [M(float(v)) for v in prob.goal.d]
    av, bv = [M(float(v)) for v in a], [M(float(v)) for v in b]

    def state(t):
        p1 = [M(float(prob.goal.p_m[k])) + M(float(x[k])) / 1000 + t[k] / 1000 for k in range(3)]
        n = [d0[k] + M(float(x[3])) * av[k] + M(float(x[4])) * bv[k] for k in range(3)]
        norm = mp.sqrt(sum(v * v for v in n))
        n = [v / norm for v in n]
        for axis, angle in ((0, t[3]), (2, t[4])):  # rotations about world x, z (deg) at p1
            c, s_ = mp.cos(mp.radians(angle)), mp.sin(mp.radians(angle))
            i, j = (1, 2) if axis == 0 else (0, 1)
            n[i], n[j] = c * n[i] - s_ * n[j], s_ * n[i] + c * n[j]
        return p1, [p1[k] + ell * n[k] for k in range(3)]

    def feats(t):
        p1, p2 = state(t)
        out = []
        for cam in prob.rig.cameras:
            R = [[M(float(v)) for v in row] for row in cam.R_wc]
            tc = [M(float(v)) for v in cam.t_wc_m]
            k = cam.intrinsics
            uv = []
            for P in (p1, p2):
                pc = [sum(R[r][m] * (P[r] - tc[r]) for r in range(3)) for m in range(3)]
                uv.append((M(k.ax_px) * pc[0] / pc[2] + M(k.u0_px), M(k.ay_px) * pc[1] / pc[2] + M(k.v0_px)))
            out.append((uv[0][0], uv[0][1], mp.degrees(mp.atan2(uv[1][1] - uv[0][1], uv[1][0] - uv[0][0]))))
        return out

    def err(t):
        (u1, v1, th1), (u2, _, th2) = feats(t)
        s = prob.goal.s
        wrap = lambda x: x - 360 * mp.floor((x + 180) / 360)  # noqa: E731
        return [u1 - M(float(s[0])), u2 - M(float(s[3])), v1 - M(float(s[1])), wrap(th1 - M(float(s[2]))),
                wrap(th2 - M(float(s[5])))]

    zero = [M(0)] * 5
    e = err(zero)
    X = [[None] * 5 for _ in range(5)]
    for j in range(5):
        col = mp.mpf(prob.T) * M(float(prob.gain[j] * prob.signs[j]))
        for i in range(5):
            X[i][j] = mp.diff(lambda h, i=i, j=j: err([h if m == j else M(0) for m in range(5)])[i], 0) * col
    return e, X


@pytest.mark.parametrize("form", ["natural", "mean-value"])
def test_interval_enclosures_contain_the_50_digit_model(exp, form):
    """Rigour against an independent 50-digit evaluation (mpmath): on random boxes of several sizes, e and
    T Js K S at points of each box (the corners' neighbourhood included) lie inside its enclosure, exactly."""
    mp = pytest.importorskip("mpmath")
    from bvs_theory.certificates.intervals import box_enclosures, chart
    from bvs_theory.certificates.problem import make_problem

    cfg, _ = exp
    prob = make_problem(cfg, "verified", 1)
    rng = np.random.default_rng(23)
    centre = np.asarray(cfg.scenario.desired_pose)
    xi = chart(prob, centre[None] + np.concatenate([rng.uniform(-15, 15, (6, 3)), rng.uniform(-3, 3, (6, 3))], 1))
    half = np.array([0.5, 0.5, 0.5, 2e-3, 2e-3]) * rng.uniform(0.1, 4.0, (6, 1))
    lo, hi = xi - half, xi + half
    with np.errstate(all="ignore"):
        bx = box_enclosures(prob, lo, hi, form=form)
    with mp.workdps(50):
        for k in range(len(xi)):
            for t in np.concatenate([rng.uniform(0, 1, (3, 5)), rng.integers(0, 2, (1, 5)).astype(float)]):
                e, X = _mp_model(prob, lo[k] + t * (hi[k] - lo[k]), mp)
                for i in range(5):
                    assert mp.mpf(bx.e[i].lo[k]) <= e[i] <= mp.mpf(bx.e[i].hi[k])
                    for j in range(5):
                        assert mp.mpf(bx.X[i][j].lo[k]) <= X[i][j] <= mp.mpf(bx.X[i][j].hi[k])


def test_mean_value_enclosures_are_sharper_than_natural_ones(exp):
    from bvs_theory.certificates.intervals import box_enclosures
    from bvs_theory.certificates.problem import make_problem

    prob = make_problem(exp[0], "verified", 1)
    rng = np.random.default_rng(4)
    lo = rng.uniform(-8, 8, (200, 5)) * np.array([1, 1, 1, 0.01, 0.01])
    hi = lo + np.array([0.5, 0.5, 0.5, 5e-4, 5e-4])
    with np.errstate(all="ignore"):
        nat, mvf = box_enclosures(prob, lo, hi, form="natural"), box_enclosures(prob, lo, hi, form="mean-value")
    width = lambda bx: np.array([[np.sum(x.hi - x.lo) for x in row] for row in bx.X])  # noqa: E731
    assert np.all(width(mvf) <= width(nat) * (1 + 1e-12)) and np.sum(width(mvf)) < 0.6 * np.sum(width(nat))
    e_w = lambda bx: np.array([np.sum(x.hi - x.lo) for x in bx.e])  # noqa: E731
    assert np.all(e_w(mvf) <= e_w(nat) * (1 + 1e-12))


def _basis(d):
    a = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    return a, np.cross(d, a)


def _taking(a, b):
    axis = np.cross(a, b)
    return rotation_from_vector(axis / np.linalg.norm(axis) * math.atan2(np.linalg.norm(axis), a @ b))


# --- the certificate's own consistency ---------------------------------------------------------

def test_reported_contraction_is_the_condition_on_the_reported_bounds(exp, sim):
    """q = ||A + L B B||∞ (elementwise) or rho + L mu² (norm), whichever is smaller, with the L reported."""
    for _, cert in (exp, sim):
        elem = float(np.max(np.sum(cert.A + cert.latency_ticks * cert.B @ cert.B, axis=1)))
        norm = cert.rho + cert.latency_ticks * cert.mu**2
        assert cert.contraction == pytest.approx(min(elem, norm), rel=1e-12)
        assert cert.condition == ("elementwise" if elem <= norm else "norm")
        assert cert.contraction < 1 and cert.level > 0


def test_same_config_same_certificate(exp):
    cfg, cert = exp
    again = certify(load_config(EXP_TOML))
    assert json.dumps(again.to_dict()) == json.dumps(cert.to_dict())
    assert certificate_key(cfg) == cert.key


def test_to_dict_has_every_key_as_plain_types(exp):
    cfg, cert = exp
    out = {**cert.to_dict(), **assess(cert, cfg).to_dict()}
    assert ISSUE_KEYS <= set(out)
    json.dumps(out)  # plain types only
    assert len(out["weights"]) == 5 and np.shape(out["A"]) == (5, 5) and np.shape(out["B"]) == (5, 5)
    assert set(out["radius_mm"]) == {"overall", "X", "Y", "Z"} and set(out["radius_deg"]) == {"overall", "rot X",
                                                                                                 "rot Z"}
    assert out["law"] == "dp, cartesian" and out["method"] == "sampled"
    assert min(w * t for w, t in zip(out["weights"], cfg.controller.tolerance, strict=True)) == pytest.approx(1.0)


# --- findings (docs/theory/certificate.md) ---------------------------------------------------------------------

def test_experiment_goal_perron_roots_as_theory_states(exp):
    """docs/theory/certificate.md: at the experiment's goal the Perron root of |I - X| + L |X||X| is 0.961 for L = 0 and
    0.973 for L = 1 (its shipped latency), while inf_D rho + mu² is 1.030 (the norm form fails there)."""
    cfg, cert = exp
    X = _goal_X(cfg)
    absX = np.abs(X)
    assert _perron(np.abs(np.eye(5) - X)) == pytest.approx(0.961, abs=1e-3)
    assert _perron(np.abs(np.eye(5) - X) + absX @ absX) == pytest.approx(0.973, abs=1e-3)
    best = minimize(lambda logd: _norm(np.exp(logd), np.eye(5) - X) + _norm(np.exp(logd), X) ** 2, np.zeros(5),
                    method="Nelder-Mead", options={"xatol": 1e-9, "fatol": 1e-12, "maxiter": 20000})
    assert best.fun == pytest.approx(1.030, abs=2e-3)
    assert cert.latency_ticks == 1


def test_experiment_certificate_is_positive_and_respects_the_perron_bound(exp):
    """A positive level; no weights beat the Perron root at the goal, so every q of the region (its
    smallest profiled level is next to the goal) is at least the 0.973 of docs/theory/certificate.md (L = 1)."""
    _, cert = exp
    assert cert.level > 1 and cert.radius_mm["overall"] > 1
    assert min(cert.profile["contraction"]) >= 0.9728
    assert cert.profile["level"][-1] == cert.level and cert.profile["contraction"][-1] == cert.contraction


def test_simulation_certificate_is_small_as_theory_predicts(exp, sim):
    """docs/theory/certificate.md: at the simulation's goal the pointwise value is 0.993 (rot X nearly
    invisible) and it exceeds 1 at a third of the poses only 5-10 mm and 1-2 deg away. A pose whose
    Perron root exceeds 1 is in no certified region (A >= |I - X(y)| there, and ||.||∞ >= the Perron
    root for every D), so the certified region stays inside that shell and is smaller than the
    experiment's."""
    cfg, cert = sim
    X = _goal_X(cfg)
    assert _perron(np.abs(np.eye(5) - X)) == pytest.approx(0.993, abs=1e-3)
    rng = np.random.default_rng(2)
    goal = np.asarray(cfg.scenario.desired_pose)
    rig, off, K = cfg.rig(), cfg.markers.p2_offset_m, np.asarray(cfg.controller.gain_per_s)
    bad = 0
    for _ in range(60):
        u = rng.normal(size=3)
        w = rng.normal(size=3)
        p, R = pose_mm_deg_to_position_rotation(goal)
        p = p + u / np.linalg.norm(u) * rng.uniform(5, 10) * 1e-3
        R = rotation_from_vector(w / np.linalg.norm(w) * np.radians(rng.uniform(1, 2))) @ R
        pose = np.concatenate([p * 1e3, np.degrees(matrix_to_euler_xyz(R))])
        J = image_jacobian5(rig, p, R, off)[0] * PER_MM_DEG
        Xp = J * (K * cert.signs)[None, :] / cfg.controller.rate_hz
        if _perron(np.abs(np.eye(5) - Xp)) > 1:
            bad += 1
            assert not assess(cert, cfg, pose).start_certified
    assert bad >= 10  # "a third of the poses"
    assert cert.radius_mm["overall"] < 5.0 and cert.level < exp[1].level


def test_certified_start_converges_in_the_simulated_loop(exp):
    """The theorem in use: a start inside the experiment's certificate, noise-free, converges with DP
    at the Cartesian level (the arm executes it; the joint limits are far, docs/theory/certificate.md's exclusions)."""
    from bvs_theory.engine.batch import simulate

    cfg, cert = exp
    goal = np.asarray(cfg.scenario.desired_pose)
    start = goal + np.array([0.4, -0.4, 0.4, 0.05, 0.05, 0.0]) * cert.radius_mm["overall"]
    run_cfg = _with(EXP_TOML, scenario={"initial_pose": start.tolist()}, sensing={"pixel_noise_px": 0.0})
    assert certificate_key(run_cfg) == cert.key
    verdict = assess(cert, run_cfg)
    assert verdict.start_certified, verdict.reason
    result = simulate(run_cfg)
    assert result.status == "converged", result.message
    z = np.max(np.abs(result.e) * cert.weights, axis=1)
    assert np.all(z <= cert.level * (1 + 1e-9))  # it never leaves Omega_c*


# --- planted faults have a test each -----------------------------------------------------------

def test_latency_term_decides_the_level():
    """One ray whose M = 1.5 I everywhere: ||A||∞ = 0.5 (enough without latency) but A + L B B has rows
    0.5 + 2.25 (the delayed term): certified to the last sample with L = 0, not at all with L = 1."""
    from bvs_theory.certificates.sampling import level_scan

    K = 4
    e = np.linspace(0.0, 3.0, K)[None, :, None] * np.ones((1, K, 5))
    X = np.broadcast_to(1.5 * np.eye(5), (1, K, 5, 5)).copy()
    ok = np.ones((1, K), bool)
    pose = np.zeros((1, K, 6))
    args = (e, X, ok, pose, np.ones(5), np.ones(5))
    assert level_scan(*args, 0, 1e9, 1e9).c == pytest.approx(3.0)
    with_latency = level_scan(*args, 1, 1e9, 1e9)
    assert with_latency.c == 0 and "q = 2.75" in with_latency.limit


def test_saturation_corners_enter_A():
    """With a rotation speed limit that binds inside the region, the rot rows of A carry |1 - alpha M_ii|:
    at least 1 - alpha_min M_ii(goal), from the law's own saturate (docs/theory/certificate.md)."""
    cfg = _with(EXP_TOML, controller={"max_rate_deg_s": 1.0})
    cert = certify(cfg)
    assert cert.level > 0 and cert.alpha_min < 1
    M = _goal_X(cfg) * (cert.weights[:, None] / cert.weights[None, :])
    c, d, K = cert.level, cert.weights, np.asarray(cfg.controller.gain_per_s)
    alpha_r = min(1.0, 1.0 / (c * np.linalg.norm(K[3:] / d[3:])))  # largest rot step |K e| in Omega_c vs 1 deg/s
    assert cert.alpha_min == pytest.approx(alpha_r, rel=1e-9)
    for i in (3, 4):
        assert cert.A[i, i] >= 1 - alpha_r * M[i, i] - 1e-12


def test_ticks_bound_formula(exp):
    _, cert = exp
    L = cert.latency_ticks
    assert ticks_bound(cert, 1.5) is None and ticks_bound(cert, math.inf) is None
    assert ticks_bound(cert, 0.5 / cert.level) == 0  # already within tolerance
    for ratio in (0.2, 0.7, 1.0):
        x = ratio * cert.level
        j = next(i for i, c in enumerate(cert.profile["level"]) if c >= x * (1 - 1e-12))
        q, a = cert.profile["contraction"][j], cert.profile["alpha_min"][j]
        assert ticks_bound(cert, ratio) == (2 * L + 1) * math.ceil(math.log(x) / -math.log(1 - a * (1 - q)))
    empty = dataclasses.replace(cert, level=0.0)
    assert ticks_bound(empty, 0.5) is None


# --- validation --------------------------------------------------------------------------------

def test_bad_inputs_are_refused_before_any_work(exp):
    cfg, cert = exp
    with pytest.raises(ValueError, match="method"):
        certify(cfg, method="exact")
    with pytest.raises(ValueError, match="samples"):
        certify(cfg, samples=0)
    with pytest.raises(ConfigError, match=r"\[scenario\]"):
        certify(load_config(PAPER_TOML))
    with pytest.raises(ConfigError, match="not visible"):
        certify(_with(EXP_TOML, scenario={"desired_pose": [333.4, -2500.0, 408.6, -91.8, 35.5, 175.0]}))
    with pytest.raises(ValueError, match="whole multiple"):
        certify(_with(EXP_TOML, controller={"rate_hz": 45.0}, scenario={"duration_s": 20.0}))
    with pytest.raises(ValueError, match="another config"):
        assess(cert, _with(EXP_TOML, controller={"gain_per_s": [1.0, 1.0, 1.0, 5.0, 3.0]}))
    assert goal_state(cfg).s.shape == (6,) and MARGIN_PX > 0


# --- verified mode -----------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("path", [EXP_TOML, SIM_TOML], ids=["experiment", "simulation"])
def test_verified_level_never_above_the_sampled_one(path):
    cfg = load_config(path)
    sampled, verified = certify(cfg), certify(cfg, method="verified")
    assert verified.method == "verified" and np.array_equal(verified.weights, sampled.weights)
    assert 0 < verified.level <= sampled.level
    assert verified.contraction < 1
    assert verified.radius_mm["overall"] <= sampled.radius_mm["overall"] + 1e-12


# --- bvs certify -------------------------------------------------------------------------------

def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_json_has_every_key_and_matches_the_library(capsys, exp):
    cfg, cert = exp
    code, out, err = _run(capsys, "certify", str(EXP_TOML), "--json")
    assert code == 0 and err == ""
    data = json.loads(out)
    assert ISSUE_KEYS <= set(data)
    assert data["level"] == pytest.approx(cert.level) and data["start_certified"] is False
    assert data["start_ratio"] == pytest.approx(assess(cert, cfg).start_ratio)


def test_cli_pose_by_shipped_name_and_text(capsys, exp):
    cfg, _ = exp
    pose = np.asarray(cfg.scenario.desired_pose) + [0.2, 0, 0, 0, 0, 0]
    code, out, _ = _run(capsys, "certify", "paper_exp", "--pose", *map(str, pose), "--json")
    data = json.loads(out)
    assert code == 0 and data["start_certified"] is True and data["ticks_bound"] is not None
    code, out, _ = _run(capsys, "certify", "paper_exp")
    assert code == 0 and "level c*" in out and "not certified" in out and "weights D" in out


@pytest.mark.parametrize(("argv", "message"), [
    (["certify", str(PAPER_TOML)], "[scenario]"),
    (["certify", str(EXP_TOML), "--samples", "0"], "must be >= 1"),
    (["certify", "nope.toml"], "cannot read"),
    (["certify", str(EXP_TOML), "--pose", "1", "2", "3", "4", "5", "nan"], "finite"),
])
def test_cli_errors_are_one_line_with_status_2(capsys, argv, message):
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    _, err = capsys.readouterr()
    assert code == 2 and err.count("\n") == 1 and message in err


def test_certificate_sits_below_the_engine():
    """docs/architecture.md: the certificate is next to analysis; it imports no engine, sweep or application module."""
    import subprocess
    import sys

    code = ("import sys, bvs_theory.certificates.contraction, bvs_theory.certificates.intervals; "
            "print(' '.join(sorted(m for m in sys.modules if m.startswith('bvs_theory'))))")
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert "bvs_theory.certificates.contraction" in loaded
    for forbidden in ("bvs_theory.engine.lifecycle", "bvs_theory.engine.batch", "bvs_theory.sweep.engine",
                      "bvs_theory.experiments", "bvs_theory.proofs", "bvs_theory.cli", "bvs_theory.arm.robot"):
        assert forbidden not in loaded


# --- the weights' fixed point, and what verified mode derives from boxes ------------------------------------

def test_fixed_point_iterated_never_lowers_the_level_and_stops():
    """D -> Omega_c -> A, B -> D iterated: each accepted step enlarges the region without lowering the level,
    so the level with more steps is never below the one-step level; on the simulation it rises."""
    for path, rises in ((EXP_TOML, False), (SIM_TOML, True)):
        cfg = load_config(path)
        one, many = certify(cfg, fixed_point=1), certify(cfg, fixed_point=8)
        assert many.level >= one.level
        assert (many.level > 1.1 * one.level) == rises
        assert certify(cfg).to_dict() == many.to_dict()  # the default iterates
        tol = np.asarray(cfg.controller.tolerance)
        volumes = [5 * math.log(c.level) - np.sum(np.log(c.weights * tol)) for c in (one, many)]
        assert volumes[1] >= volumes[0] - 1e-9


def _inside(cfg, cert_weights, level, p, R):
    """Is the state (p (N, 3), R (N, 3, 3)) visible with the margin and at ||D e||∞ <= level (features here)?"""
    goal = goal_state(cfg)
    res = features(cfg.rig(), p, R, cfg.markers.p2_offset_m, margin_px=MARGIN_PX)
    z = np.max(np.abs(feature_error5(res.s, goal.s)) * cert_weights, axis=-1)
    return res.valid & (z <= level)


def test_verified_radii_are_inside_the_level_set_and_below_the_sampled_ones(exp):
    """The radii proven by boxes: every point of the axis paths up to them is in {||D e||∞ <= c} and seen
    (checked here on 400 points per path), and none exceeds the sampled radius by more than its grid step."""
    from bvs_theory.certificates.intervals import verified_radii
    from bvs_theory.certificates.problem import make_problem

    cfg, cert = exp
    prob = make_problem(cfg, "verified", 1)
    c = 0.7 * cert.level
    r_mm, r_deg = verified_radii(prob, cert.weights, c, np.random.default_rng(0))
    from bvs_theory.certificates.sampling import radii

    s_mm, s_deg = radii(prob.rig, prob.goal, prob.off, cert.weights, c, prob.Js0, np.random.default_rng(0))
    assert 0 < r_mm["overall"] and 0 < r_deg["overall"]
    goal = goal_state(cfg)
    for k, name in enumerate(("X", "Y", "Z")):
        assert 0 < r_mm[name] <= s_mm[name] * (1 + 1 / 16)
        for sign in (1.0, -1.0):
            t = np.linspace(0.0, r_mm[name], 400)
            p = goal.p_m + sign * t[:, None] * np.eye(3)[k] * 1e-3
            assert _inside(cfg, cert.weights, c, p, np.broadcast_to(goal.R, (400, 3, 3))).all()
    for axis, name in ((0, "rot X"), (2, "rot Z")):
        assert 0 < r_deg[name] <= s_deg[name] * (1 + 1 / 16)
        for sign in (1.0, -1.0):
            w = np.radians(np.linspace(0.0, r_deg[name], 400))[:, None] * np.eye(3)[axis] * sign
            R = rotation_from_vector(w) @ goal.R
            assert _inside(cfg, cert.weights, c, np.broadcast_to(goal.p_m, (400, 3)), R).all()


def test_verified_assessment_of_a_start_comes_from_boxes(exp):
    """Against a verified certificate a start's ratio is an upper bound of the float one (never below it, a
    hair above) and a start is certified only when its ratio is <= 1; the tick bound follows the ratio."""
    cfg, cert = exp
    ver = dataclasses.replace(cert, method="verified", level=0.7 * cert.level)
    goal = np.asarray(cfg.scenario.desired_pose)
    for offset, certified in (([2.0, -1.0, 1.5, 0.1, 0.0, 0.05], True), ([40.0, 0, 0, 0, 0, 0], False)):
        start = goal + np.array(offset)
        a_v, a_s = assess(ver, cfg, start), assess(dataclasses.replace(ver, method="sampled"), cfg, start)
        assert a_s.start_ratio <= a_v.start_ratio <= a_s.start_ratio * (1 + 1e-6) + 1e-9
        assert a_v.start_certified == certified == (a_v.start_ratio <= 1)
        if certified:
            assert a_v.ticks_bound == ticks_bound(ver, a_v.start_ratio) and a_v.ticks_bound >= a_s.ticks_bound

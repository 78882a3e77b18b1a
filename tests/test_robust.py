"""The robust certificate over a box of rigs (docs/theory/robust.md): input, hypotheses, independent checks.

Numbers asserted here come from the law's own definitions recomputed in the test (the project's
``image_jacobian5`` and ``features`` on a rig built here), never from the certificate's output alone.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from conftest import REPO

from bvs_theory.certificates.contraction import certify
from bvs_theory.certificates.uncertainty import RigUncertainty, uncertainty_of
from bvs_theory.config import ConfigError, load_config, parse_config, read_toml, schema
from bvs_theory.core.geometry import pose_mm_deg_to_position_rotation, rotation_from_vector
from bvs_theory.vision.camera import Camera, Intrinsics, Rig
from bvs_theory.vision.features import PER_MM_DEG, feature_error5, features, image_jacobian5

EXP_TOML = REPO / "experiments" / "configs" / "paper_exp.toml"


def _table(**sections):
    table = copy.deepcopy(read_toml(EXP_TOML))
    for section, keys in sections.items():
        table.setdefault(section, {}).update(keys)
    return table


@pytest.fixture(scope="module")
def exp():
    cfg = load_config(EXP_TOML)
    return cfg, certify(cfg)


@pytest.fixture(scope="module")
def robust1(exp):
    cfg, _ = exp
    return certify(cfg, uncertainty=RigUncertainty.uniform(misalignment_deg=1.0))


def states_in_level_set(rig, p0, R0, off, s_star, d, level, directions, ts):
    """States ``(p_m, R)`` on straight paths from the goal (steps ``t * direction`` in mm, deg; the rotation
    coordinates scaled by 0.1), each path kept while its states are seen with the 5 px margin and inside
    ``{||D e||inf <= level}`` on ``rig`` (the goal's features ``s_star`` taught on it)."""
    for direction in directions:
        direction = direction * np.array([1.0, 1.0, 1.0, 0.1, 0.1]) / np.linalg.norm(direction)
        for t in ts:
            step = t * direction
            p = p0 + step[:3] * 1e-3
            R = rotation_from_vector(np.radians([step[3], 0.0, step[4]])) @ R0
            res = features(rig, p, R, off, margin_px=5.0)
            if not res.valid[0] or np.max(np.abs(feature_error5(res.s[0], s_star)) * d) > level:
                break
            yield p, R


# --- input ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(("table", "message"), [
    ({"misalignment_deg": -1.0}, r"\[uncertainty\] misalignment_deg must be >= 0"),
    ({"centre_mm": math.nan}, r"\[uncertainty\] centre_mm must be finite"),
    ({"misalignment_deg": 46.0}, r"\[uncertainty\] misalignment_deg must be <= 45"),
    ({"focal_pct": 51.0}, r"\[uncertainty\] focal_pct must be <= 50"),
    ({"principal": 1.0}, r"\[uncertainty\] unknown key 'principal'"),
    ({"camera1": {"focal_pct": 60.0}}, r"\[uncertainty.camera1\] focal_pct must be <= 50"),
    ({"camera2": {"marker_mm": 1.0}}, r"\[uncertainty.camera2\] unknown key 'marker_mm'"),
    ({"marker_mm": math.inf}, r"\[uncertainty\] marker_mm must be finite"),
])


def test_bad_uncertainty_is_refused_naming_the_key(table, message):
    with pytest.raises(ConfigError, match=message):
        parse_config(_table(uncertainty=table))


def test_uncertainty_section_per_camera_overrides_and_flags():
    cfg = parse_config(_table(uncertainty={"misalignment_deg": 1.0, "centre_mm": 5.0,
                                           "camera2": {"misalignment_deg": 2.0, "principal_px": 3.0}}))
    u = uncertainty_of(cfg)
    assert (u.camera1.misalignment_deg, u.camera2.misalignment_deg) == (1.0, 2.0)
    assert (u.camera1.centre_mm, u.camera2.centre_mm) == (5.0, 5.0)
    assert (u.camera1.principal_px, u.camera2.principal_px) == (0.0, 3.0)
    flagged = uncertainty_of(cfg, focal=1.0, marker=2.0, misalignment=0.5)
    assert flagged.camera2.misalignment_deg == 0.5 and flagged.camera1.focal_pct == 1.0 and flagged.marker_mm == 2.0
    assert flagged.camera2.principal_px == 3.0  # not given: kept
    with pytest.raises(ConfigError, match=r"\[uncertainty\] focal_pct"):
        u.with_overrides(focal=-1.0)
    with pytest.raises(ConfigError, match=r"\[uncertainty\] misalignment_deg"):
        uncertainty_of(cfg, misalignment=90.0)
    assert uncertainty_of(load_config(EXP_TOML)).is_zero


def test_schema_lists_the_uncertainty_keys():
    rows = {(r["section"].split(" ")[0], r["key"]) for r in schema()}
    for key in ("misalignment_deg", "centre_mm", "focal_pct", "principal_px", "marker_mm"):
        assert ("uncertainty", key) in rows
    assert ("uncertainty.camera1", "focal_pct") in rows


def test_a_box_where_the_goal_leaves_an_image_is_refused_before_any_work(exp):
    cfg, _ = exp
    with pytest.raises(ConfigError, match=r"\[uncertainty\].*not visible"):
        certify(cfg, uncertainty=RigUncertainty.uniform(centre_mm=200.0))
    with pytest.raises(ConfigError, match=r"\[uncertainty\].*not visible"):
        certify(parse_config(_table(uncertainty={"principal_px": 600.0})))


# --- the nominal case ------------------------------------------------------------------------------

def test_zero_uncertainty_gives_exactly_the_nominal_certificate(exp):
    cfg, nominal = exp
    zero = parse_config(_table(uncertainty={"misalignment_deg": 0.0, "camera1": {"focal_pct": 0.0}}))
    for cert in (certify(zero), certify(cfg, uncertainty=RigUncertainty())):
        a, b = cert.to_dict(), nominal.to_dict()
        assert a == b
    assert nominal.to_dict()["uncertainty"]["misalignment_deg"] == [0.0, 0.0] and nominal.rigs == 1


# --- the robust sampled level --------------------------------------------------------------------

def test_robust_level_below_nominal_and_decreasing_in_the_misalignment(exp, robust1):
    cfg, nominal = exp
    c3 = certify(cfg, uncertainty=RigUncertainty.uniform(misalignment_deg=3.0))
    assert 0 < c3.level < robust1.level < nominal.level
    assert robust1.rigs > 16 and robust1.to_dict()["uncertainty"]["misalignment_deg"] == [1.0, 1.0]
    assert c3.radius_mm["overall"] <= robust1.radius_mm["overall"] <= nominal.radius_mm["overall"]
    assert robust1.contraction < 1 and robust1.key != nominal.key


def test_robust_certificate_of_a_config_section_equals_the_argument(exp, robust1):
    cfg = parse_config(_table(uncertainty={"misalignment_deg": 1.0}))
    assert certify(cfg).to_dict() == robust1.to_dict()


def _rig_in_box(cfg, rng, delta_deg, centre_mm=0.0, focal_pct=0.0):
    """A rig of the box built here (not by the certificate's code): R = R0 exp([delta]x), t = t0 + dt, ax scaled."""
    cams = []
    for cam in cfg.rig().cameras:
        delta = np.radians(rng.uniform(-delta_deg, delta_deg, 3))
        k = cam.intrinsics
        f = 1 + rng.uniform(-focal_pct, focal_pct) / 100
        ki = Intrinsics(k.ax_px * f, k.ay_px * f, k.u0_px, k.v0_px, k.width_px, k.height_px)
        cams.append(Camera(ki, cam.R_wc @ rotation_from_vector(delta), cam.t_wc_m + rng.uniform(-1, 1, 3) * centre_mm
                           * 1e-3, cam.name))
    return Rig(*cams)


def test_drawn_rigs_satisfy_the_contraction_bound_at_sampled_states(exp):
    """On rigs drawn in the box (here), at states of Omega_c* (on that rig), the pointwise condition
    ||A(y) + L B(y) B(y)||∞ < 1 holds, with M = T D Js K S D^-1 from image_jacobian5."""
    cfg, _ = exp
    unc = RigUncertainty.uniform(misalignment_deg=1.0, centre_mm=5.0, focal_pct=1.0)
    cert = certify(cfg, uncertainty=unc)
    assert cert.certified
    rng = np.random.default_rng(5)
    d, L, off = cert.weights, cert.latency_ticks, cfg.markers.p2_offset_m
    KS = np.asarray(cfg.controller.gain_per_s) * cert.signs / cfg.controller.rate_hz
    p0, R0 = pose_mm_deg_to_position_rotation(cfg.scenario.desired_pose)
    checked = 0
    for _ in range(4):
        rig = _rig_in_box(cfg, rng, 1.0, 5.0, 1.0)
        s_star = features(rig, p0, R0, off).s[0]  # taught on this rig
        # states on straight paths from the goal, kept while inside the level set with the margin
        for p, R in states_in_level_set(rig, p0, R0, off, s_star, d, cert.level, rng.normal(size=(12, 5)),
                                        np.linspace(0.5, 30.0, 25)):
            M = KS * (d[:, None] * image_jacobian5(rig, p, R, off)[0] * PER_MM_DEG) / d[None, :]
            q = np.max(np.sum(np.abs(np.eye(5) - M) + L * np.abs(M) @ np.abs(M), axis=1))
            assert q < 1
            checked += 1
    assert checked > 100


# --- each hypothesis broken once: the verdict changes ------------------------------------------------

def test_a_rig_outside_the_box_is_not_covered(exp, robust1):
    """The 1 deg box's level does not hold on a rig misaligned by 5 deg: its own level is below it."""
    table = _table()
    for cam in ("camera1", "camera2"):
        table[cam]["misalignment_deg"] = [5.0, -5.0, 5.0]
    outside = certify(parse_config(table))
    assert outside.level < robust1.level


def test_the_wrong_signs_are_not_certified(exp):
    cfg, nominal = exp
    for k in range(5):
        flip = np.ones(5)
        flip[k] = -1
        assert not certify(cfg, signs=nominal.signs * flip).certified
    assert certify(cfg, signs=nominal.signs).to_dict() == nominal.to_dict()


def test_a_longer_latency_than_certified_breaks_the_certificate(exp):
    _, nominal = exp
    assert nominal.latency_ticks == 1 and nominal.certified
    longer = certify(parse_config(_table(sensing={"latency_frames": 3})))
    assert longer.latency_ticks == 3 and not longer.certified
    # the certified bounds with the longer delay: q = ||A + L' B B||∞ >= 1
    assert np.max(np.sum(nominal.A + 3 * nominal.B @ nominal.B, axis=1)) >= 1


# --- the verified robust certificate: enclosures over a box of rigs, soundness on drawn rigs -------------

BOX = RigUncertainty.uniform(misalignment_deg=1.0, centre_mm=5.0, focal_pct=1.0, principal_px=2.0)
SMALL_BOX = RigUncertainty.uniform(misalignment_deg=0.1, centre_mm=0.5, focal_pct=0.1)


def _theta_rig(cfg, theta):
    """The rig of parameters ``theta`` (21,) built here: per camera R = R0 exp([delta]x), t = t0 + dt,
    ax, ay scaled by 1 + f, u0, v0 + dc (docs/theory/robust.md)."""
    cams = []
    for i, cam in enumerate(cfg.rig().cameras):
        t = theta[9 * i: 9 * i + 9]
        k = cam.intrinsics
        ki = Intrinsics(k.ax_px * (1 + t[6]), k.ay_px * (1 + t[6]), k.u0_px + t[7], k.v0_px + t[8], k.width_px,
                        k.height_px)
        cams.append(Camera(ki, cam.R_wc @ rotation_from_vector(t[:3]), cam.t_wc_m + t[3:6], cam.name))
    return Rig(*cams)


def _chart_state(prob, x):
    """p1 (3,) and a tool rotation (3, 3) of chart point ``x`` (5,): p1 = p* + x[:3] mm, the line direction
    (d* + x3 a + x4 b) normalised, the tool rotated by the shortest arc to it."""
    d0 = prob.goal.d
    a = np.cross(d0, [1.0, 0.0, 0.0] if abs(d0[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(d0, a)
    n = d0 + x[3] * a + x[4] * b
    n /= np.linalg.norm(n)
    u = prob.off / np.linalg.norm(prob.off)
    axis = np.cross(u, n)
    R = rotation_from_vector(axis / np.linalg.norm(axis) * math.atan2(np.linalg.norm(axis), u @ n))
    return prob.goal.p_m + x[:3] * 1e-3, R


def test_robust_enclosures_contain_the_model_on_rigs_drawn_in_sub_boxes(exp):
    """Every rig of a sub-box of the rig parameters and every state of a chart box: e (against the goal taught
    on that rig) and T Js K S of image_jacobian5 on the rig built here lie in the enclosures, both forms,
    for the sub-box and for the whole box."""
    from bvs_theory.certificates.intervals import box_enclosures
    from bvs_theory.certificates.problem import make_problem
    from bvs_theory.certificates.rigbox import rig_parameters

    cfg, _ = exp
    prob = make_problem(cfg, "verified", 1)
    index, half = rig_parameters(BOX)
    assert len(index) == 18  # 9 per camera: 3 angles, 3 centre coordinates, focal, 2 principal point
    rng = np.random.default_rng(31)
    n = 6
    xi = rng.uniform(-1, 1, (n, 5)) * [8, 8, 8, 0.01, 0.01]
    hw = np.array([0.5, 0.5, 0.5, 1e-3, 1e-3]) * rng.uniform(0.2, 3, (n, 1))
    tc = rng.uniform(-0.5, 0.5, (n, len(half))) * half
    tw = rng.uniform(0.05, 0.5, (n, 1)) * half
    KS = prob.gain * prob.signs * prob.T
    p0, R0 = pose_mm_deg_to_position_rotation(cfg.scenario.desired_pose)
    for form in ("natural", "mean-value"):
        with np.errstate(all="ignore"):
            parts = [box_enclosures(prob, xi - hw, xi + hw, uncertainty=BOX, theta_lo=tc - tw, theta_hi=tc + tw,
                                    form=form), box_enclosures(prob, xi - hw, xi + hw, uncertainty=BOX, form=form)]
        for k in range(n):
            for _ in range(6):
                theta = np.zeros(21)
                theta[index] = tc[k] + rng.uniform(-1, 1, len(half)) * tw[k]
                rig = _theta_rig(cfg, theta)
                s_star = features(rig, p0, R0, prob.off).s[0]
                p1, R = _chart_state(prob, xi[k] + rng.uniform(-1, 1, 5) * hw[k])
                e = feature_error5(features(rig, p1, R, prob.off).s[0], s_star)
                X = image_jacobian5(rig, p1, R, prob.off)[0] * PER_MM_DEG * KS
                for bx in parts:
                    for i in range(5):
                        assert bx.e[i].lo[k] - 1e-9 <= e[i] <= bx.e[i].hi[k] + 1e-9
                        for j in range(5):
                            assert bx.X[i][j].lo[k] - 1e-12 <= X[i, j] <= bx.X[i][j].hi[k] + 1e-12


def _mp_rig_model(cfg, prob, x, theta, mp):
    """e (5) and X = T Js K S (5, 5) at chart point ``x`` (5,) on the rig of parameters ``theta`` (21,), in
    50-digit mpmath written here: exp([delta]x) by its series, the goal's features taught on the same rig,
    Js by mpmath differentiation along the law's steps."""
    M = mp.mpf
    a = np.cross(prob.goal.d, [1.0, 0.0, 0.0] if abs(prob.goal.d[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(prob.goal.d, a)
    ell = M(float(np.linalg.norm(prob.off)))
    d0, av, bv = ([M(float(v)) for v in w] for w in (prob.goal.d, a, b))
    cams = []
    for i, cam in enumerate(cfg.rig().cameras):
        t = [M(float(v)) for v in theta[9 * i: 9 * i + 9]]
        W = mp.matrix([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
        E, term = mp.eye(3), mp.eye(3)
        for m in range(1, 30):
            term = term * W / m
            E = E + term
        R = mp.matrix([[M(float(v)) for v in row] for row in cam.R_wc]) * E
        tc = [M(float(cam.t_wc_m[r])) + t[3 + r] for r in range(3)]
        k = cam.intrinsics
        cams.append((R, tc, M(k.ax_px) * (1 + t[6]), M(k.ay_px) * (1 + t[6]), M(k.u0_px) + t[7], M(k.v0_px) + t[8]))

    def feats(x_, step):
        p1 = [M(float(prob.goal.p_m[k])) + x_[k] / 1000 + step[k] / 1000 for k in range(3)]
        n = [d0[k] + x_[3] * av[k] + x_[4] * bv[k] for k in range(3)]
        norm = mp.sqrt(sum(v * v for v in n))
        n = [v / norm for v in n]
        for axis, angle in ((0, step[3]), (2, step[4])):
            c, s_ = mp.cos(mp.radians(angle)), mp.sin(mp.radians(angle))
            i, j = (1, 2) if axis == 0 else (0, 1)
            n[i], n[j] = c * n[i] - s_ * n[j], s_ * n[i] + c * n[j]
        p2 = [p1[k] + ell * n[k] for k in range(3)]
        out = []
        for R, tc, ax, ay, u0, v0 in cams:
            uv = []
            for P in (p1, p2):
                pc = [sum(R[r, m] * (P[r] - tc[r]) for r in range(3)) for m in range(3)]
                uv.append((ax * pc[0] / pc[2] + u0, ay * pc[1] / pc[2] + v0))
            out.append((uv[0][0], uv[0][1], mp.degrees(mp.atan2(uv[1][1] - uv[0][1], uv[1][0] - uv[0][0]))))
        return out

    zero5 = [M(0)] * 5
    (gu1, gv1, gt1), (gu2, _, gt2) = feats(zero5, zero5)  # the goal taught on this rig

    def err(step):
        (u1, v1, th1), (u2, _, th2) = feats([M(float(v)) for v in x], step)
        wrap = lambda y: y - 360 * mp.floor((y + 180) / 360)  # noqa: E731
        return [u1 - gu1, u2 - gu2, v1 - gv1, wrap(th1 - gt1), wrap(th2 - gt2)]

    e = err(zero5)
    X = [[None] * 5 for _ in range(5)]
    for j in range(5):
        col = M(prob.T) * M(float(prob.gain[j] * prob.signs[j]))
        for i in range(5):
            X[i][j] = mp.diff(lambda h, i=i, j=j: err([h if m == j else M(0) for m in range(5)])[i], 0) * col
    return e, X


def test_robust_enclosures_contain_the_50_digit_model_over_a_parameter_box(exp):
    """Rigour against an independent 50-digit evaluation over a box of rigs: e and T Js K S at states of
    chart boxes on rigs of sub-boxes of the rig parameters (corners included) lie inside the enclosures."""
    mp = pytest.importorskip("mpmath")
    from bvs_theory.certificates.intervals import box_enclosures
    from bvs_theory.certificates.problem import make_problem
    from bvs_theory.certificates.rigbox import rig_parameters

    cfg, _ = exp
    prob = make_problem(cfg, "verified", 1)
    index, half = rig_parameters(BOX)
    rng = np.random.default_rng(37)
    n = 3
    xi = rng.uniform(-1, 1, (n, 5)) * [10, 10, 10, 0.02, 0.02]
    hw = np.array([0.5, 0.5, 0.5, 2e-3, 2e-3]) * rng.uniform(0.2, 2.0, (n, 1))
    tc = rng.uniform(-0.5, 0.5, (n, len(half))) * half
    tw = rng.uniform(0.1, 0.5, (n, 1)) * half
    # and two point boxes on corner rigs of the box: there the enclosures are tight, the remainder of exp counts
    xi, hw = np.concatenate([xi, xi[:2]]), np.concatenate([hw, np.zeros((2, 5))])
    tc = np.concatenate([tc, rng.choice((-1.0, 1.0), (2, len(half))) * half])
    tw = np.concatenate([tw, np.zeros((2, len(half)))])
    n = len(xi)
    with np.errstate(all="ignore"):
        bx = box_enclosures(prob, xi - hw, xi + hw, uncertainty=BOX, theta_lo=tc - tw, theta_hi=tc + tw)
    assert max(float(np.max(x.hi[3:] - x.lo[3:])) for x in bx.e) < 1e-8  # tight on the point boxes
    with mp.workdps(50):
        for k in range(n):
            for corner in (False, True):
                u = rng.integers(0, 2, 5 + len(half)).astype(float) if corner else rng.uniform(0, 1, 5 + len(half))
                x = xi[k] - hw[k] + 2 * hw[k] * u[:5]
                theta = np.zeros(21)
                theta[index] = tc[k] - tw[k] + 2 * tw[k] * u[5:]
                e, X = _mp_rig_model(cfg, prob, x, theta, mp)
                for i in range(5):
                    assert mp.mpf(bx.e[i].lo[k]) <= e[i] <= mp.mpf(bx.e[i].hi[k])
                    for j in range(5):
                        assert mp.mpf(bx.X[i][j].lo[k]) <= X[i][j] <= mp.mpf(bx.X[i][j].hi[k])


@pytest.fixture(scope="module")
def verified_small(exp, robust_core_small):
    cfg, _ = exp
    assert RigUncertainty.from_dict(robust_core_small.uncertainty) == SMALL_BOX
    return robust_core_small, certify(cfg, uncertainty=SMALL_BOX)


@pytest.mark.slow
def test_verified_robust_certificate_holds_on_rigs_drawn_in_the_box(exp, verified_small):
    """Soundness of the verified robust core over 0.1 deg / 0.5 mm / 0.1 %: on rigs drawn in the box (built
    here), at states of its Omega_c (rays from the goal while ||D e||∞ <= c, seen with the margin; the goal
    taught on the rig), the pointwise condition with the saturation corners, computed from image_jacobian5,
    is at most the certified q; the proven radii hold on each rig; verified <= sampled."""
    cfg, _ = exp
    cert, sampled = verified_small
    assert cert.method == "verified" and 0 < cert.level <= sampled.level and cert.contraction < 1
    assert cert.radius_mm["overall"] <= sampled.radius_mm["overall"] * (1 + 1 / 16)
    rng = np.random.default_rng(41)
    d, L, off, c = cert.weights, cert.latency_ticks, cfg.markers.p2_offset_m, cert.level
    KS = np.asarray(cfg.controller.gain_per_s) * cert.signs / cfg.controller.rate_hz
    h = SMALL_BOX.half_widths()
    p0, R0 = pose_mm_deg_to_position_rotation(cfg.scenario.desired_pose)
    gain = np.asarray(cfg.controller.gain_per_s)  # the saturation's scales of the largest step in Omega_c
    a_t = min(1.0, cfg.controller.max_speed_mm_s / (c * np.linalg.norm(gain[:3] / d[:3])))
    a_r = min(1.0, cfg.controller.max_rate_deg_s / (c * np.linalg.norm(gain[3:] / d[3:])))
    checked = 0
    for corner in range(6):
        theta = (rng.choice((-1.0, 1.0), 21) if corner < 3 else rng.uniform(-1, 1, 21)) * h
        rig = _theta_rig(cfg, theta)
        s_star = features(rig, p0, R0, off).s[0]
        for p, R in states_in_level_set(rig, p0, R0, off, s_star, d, c, rng.normal(size=(10, 5)),
                                        np.linspace(0.2, 20.0, 30)):
            M = KS * (d[:, None] * image_jacobian5(rig, p, R, off)[0] * PER_MM_DEG) / d[None, :]
            for alpha in ([1.0] * 5, [a_t] * 3 + [a_r] * 2):
                Ma = M * np.asarray(alpha)
                q = np.max(np.sum(np.abs(np.eye(5) - Ma) + L * np.abs(M) @ np.abs(M), axis=1))
                assert q <= cert.contraction + 1e-12
            checked += 1
        for k in range(3):  # the proven radii along the world axes hold on this rig
            for sign in (1.0, -1.0):
                t = np.linspace(0.0, cert.radius_mm["XYZ"[k]], 100)
                res = features(rig, p0 + sign * t[:, None] * np.eye(3)[k] * 1e-3, np.broadcast_to(R0, (100, 3, 3)),
                               off, margin_px=5.0)
                assert res.valid.all() and np.all(np.max(np.abs(feature_error5(res.s, s_star)) * d, axis=1) <= c)
    assert checked > 100


def test_the_angle_rows_of_T_Js_K_S_are_enclosed_near_their_range_over_a_box_of_rigs(exp):
    """At the goal over the box of 1 deg / 5 mm / 1 % / 2 px: the enclosure of every entry of the angle rows of
    T Js K S (the rows that bind the contraction bound) is at most 3 times its range on rigs built here
    (image_jacobian5; 512 corners and 512 rigs drawn inside, so the range is under-stated and the ratio
    over-states the excess). The second-order form in the rig parameters gives 1.1-2.0 here; the first-order
    form alone gives 4-16, mostly from the roll about the optical axis and the focal change, of which these rows
    do not depend to first order (rows 3, 4; docs/theory/robust.md)."""
    from bvs_theory.certificates.intervals import box_enclosures
    from bvs_theory.certificates.problem import make_problem
    from bvs_theory.certificates.rigbox import rig_parameters

    cfg, _ = exp
    prob = make_problem(cfg, "verified", 1)
    index, half = rig_parameters(BOX)
    with np.errstate(all="ignore"):
        bx = box_enclosures(prob, np.full((1, 5), -1e-9), np.full((1, 5), 1e-9), uncertainty=BOX)
    rng = np.random.default_rng(41)
    draws = np.concatenate([rng.choice([-1.0, 1.0], (512, len(half))), rng.uniform(-1, 1, (512, len(half)))])
    KS = prob.gain * prob.signs * prob.T
    p0, R0 = pose_mm_deg_to_position_rotation(cfg.scenario.desired_pose)
    X = []
    for u in draws:
        theta = np.zeros(21)
        theta[index] = u * half
        X.append(image_jacobian5(_theta_rig(cfg, theta), p0, R0, prob.off)[0] * PER_MM_DEG * KS)
    X = np.array(X)
    sampled = X.max(axis=0) - X.min(axis=0)
    for i in (3, 4):
        for j in range(5):
            width = bx.X[i][j].hi[0] - bx.X[i][j].lo[0]
            assert width <= 3.0 * sampled[i, j], (i, j, width / sampled[i, j])


def test_robust_enclosures_contain_the_model_at_the_extreme_rigs_of_its_linearisation(exp):
    """Where an enclosure over a box of rigs is tight, its edge is near the rigs that extremise the model's
    linearisation in the rig parameters: the corners ``+-half sign(g)``, g the central-difference gradient of one
    error or entry of T Js K S on rigs built here. At those corners (both signs, so that the second-order term
    pushes one of them outwards) e and X lie in the enclosures, at chart points near the goal (e tiny: the
    second-order term of the chart Jacobian's Taylor form is then not hidden by the spread along the segment
    from the goal) and away from it."""
    from bvs_theory.certificates.intervals import box_enclosures
    from bvs_theory.certificates.problem import make_problem
    from bvs_theory.certificates.rigbox import rig_parameters

    cfg, _ = exp
    prob = make_problem(cfg, "verified", 1)
    index, half = rig_parameters(BOX)
    rng = np.random.default_rng(43)
    KS = prob.gain * prob.signs * prob.T
    p0, R0 = pose_mm_deg_to_position_rotation(cfg.scenario.desired_pose)
    scale = np.array([1.0, 1.0, 1.0, 1e-3, 1e-3])
    points = np.concatenate([rng.uniform(-1, 1, (2, 5)) * scale * 1e-2, rng.uniform(-1, 1, (2, 5)) * scale * 3])

    def model(x, u):
        theta = np.zeros(21)
        theta[index] = u * half
        rig = _theta_rig(cfg, theta)
        p1, R = _chart_state(prob, x)
        e = feature_error5(features(rig, p1, R, prob.off).s[0], features(rig, p0, R0, prob.off).s[0])
        return e, image_jacobian5(rig, p1, R, prob.off)[0] * PER_MM_DEG * KS

    with np.errstate(all="ignore"):
        bx = box_enclosures(prob, points, points, uncertainty=BOX)
    step = 1e-4
    for k, x in enumerate(points):
        grads = []
        for q in range(len(half)):
            u = np.zeros(len(half))
            u[q] = step
            (ep, Xp), (em, Xm) = model(x, u), model(x, -u)
            grads.append(np.concatenate([ep - em, (Xp - Xm)[3:].ravel()]))
        grads = np.array(grads).T  # (5 errors + 10 entries of the angle rows, p)
        for r, g in enumerate(grads):
            for sign in (1.0, -1.0):
                e, X = model(x, sign * np.sign(g))
                if r < 5:
                    assert bx.e[r].lo[k] - 1e-9 <= e[r] <= bx.e[r].hi[k] + 1e-9, (k, r, sign)
                else:
                    i, j = 3 + (r - 5) // 5, (r - 5) % 5
                    assert bx.X[i][j].lo[k] - 1e-12 <= X[i, j] <= bx.X[i][j].hi[k] + 1e-12, (k, i, j, sign)

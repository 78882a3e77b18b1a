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
        for direction in rng.normal(size=(12, 5)):
            direction *= np.array([1.0, 1.0, 1.0, 0.1, 0.1]) / np.linalg.norm(direction)
            for t in np.linspace(0.5, 30.0, 25):
                step = t * direction
                p = p0 + step[:3] * 1e-3
                R = rotation_from_vector(np.radians([step[3], 0.0, step[4]])) @ R0
                res = features(rig, p, R, off, margin_px=5.0)
                if not res.valid[0] or np.max(np.abs(feature_error5(res.s[0], s_star)) * d) > cert.level:
                    break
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

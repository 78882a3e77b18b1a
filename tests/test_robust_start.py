"""The start certificate over a box of rigs (docs/theory/robust.md): the tick map's enclosures with the rig
parameters as constant coordinates, checked against the float model on rigs drawn in the box.

The rigs are built by :func:`~bvs_theory.certificates.uncertainty.perturbed_rig` (the exact exponential of the
misalignment, Rodrigues' formula) and seen through the project's ``features``, an independent path from the
interval cameras of :mod:`bvs_theory.certificates.rigbox`.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import REPO
from hypothesis import given, settings
from strategies import rig_in_box

from bvs_theory.certificates import trajectory as tr
from bvs_theory.certificates.problem import make_problem
from bvs_theory.certificates.rigbox import rig_model, rig_parameters
from bvs_theory.certificates.sets import Dual, Interval
from bvs_theory.certificates.tickmap import errors_enclosure, tick_jet
from bvs_theory.certificates.uncertainty import RigUncertainty, perturbed_rig
from bvs_theory.config import load_config
from bvs_theory.core.geometry import pose_mm_deg_to_position_rotation, rotation_from_vector
from bvs_theory.vision.features import feature_error5, features

EXP_TOML = REPO / "experiments" / "configs" / "paper_exp.toml"
BOX = RigUncertainty.uniform(misalignment_deg=0.5, centre_mm=2.5, focal_pct=0.5, principal_px=1.0)
NEAR = np.array([318.0, -262.0, 405.0, -88.0, 35.5, 172.0])  # ~22 mm, ~4 deg from the goal, mm and deg


@pytest.fixture(scope="module")
def exp():
    return load_config(EXP_TOML)


@pytest.fixture(scope="module")
def models(exp):
    base = tr.loop_model(make_problem(exp, "verified", 1))
    return base, rig_model(base, BOX)


def _theta21(index, theta):
    out = np.zeros(21)
    out[index] = theta
    return out


def _chart_state(model, x):
    """A tool pose (p1 (3,) m, R (3, 3)) at chart point ``x`` (5,): p1 from the offsets, R the smallest rotation
    taking the marker offset's direction to the chart's line direction."""
    n = model.M @ np.array([1.0, x[3], x[4]])
    n /= np.linalg.norm(n)
    u = model.prob.off / np.linalg.norm(model.prob.off)
    axis = np.cross(u, n)
    R = rotation_from_vector(axis / np.linalg.norm(axis) * np.arctan2(np.linalg.norm(axis), u @ n))
    return model.p_star + x[:3] * 1e-3, R


def test_a_box_of_rigs_adds_its_parameters_as_constant_coordinates(models):
    base, robust = models
    index, half = rig_parameters(BOX)
    assert base.rig is None and robust.rig.p == len(index) == 18
    assert np.array_equal(robust.rig.half, half)
    x = Interval(np.zeros((1, 10 + 18)))
    t = tick_jet(robust, x, 1)
    assert t.value.shape == (1, 28) and t.jac.shape == (1, 28, 28)
    assert np.all(t.jac.lo[0, 10:, 10:] == np.eye(18)) and np.all(t.jac.hi[0, 10:, 10:] == np.eye(18))


def test_taught_errors_and_their_rig_derivatives_contain_the_float_model(exp, models):
    """On rigs drawn in sub-boxes of the rig parameters, at states of chart boxes near the start and near the
    goal: the error against the goal taught on that rig lies in the enclosure, and so do its central-difference
    derivatives in each rig parameter (their rounding, ~1e-6, far inside the enclosures' widths)."""
    _, robust = models
    index, half = rig_parameters(BOX)
    p = len(half)
    rng = np.random.default_rng(5)
    p0, R0 = pose_mm_deg_to_position_rotation(exp.scenario.desired_pose)
    centres = np.array([[-15.0, 13.0, -3.5, -0.05, -0.001], [2.0, -1.0, 0.5, 0.002, 0.003]])
    for xc in centres:
        hw = np.array([0.3, 0.3, 0.3, 5e-4, 5e-4])
        tc = rng.uniform(-0.5, 0.5, p) * half
        tw = 0.3 * half
        xi = [Dual.var(Interval(xc[j:j + 1] - hw[j], xc[j:j + 1] + hw[j]), j, 5 + p) for j in range(5)]
        theta = Interval((tc - tw)[None], (tc + tw)[None])
        with np.errstate(all="ignore"):
            e, ok = errors_enclosure(robust, xi, theta, first=5, m=5 + p, order=1)
        assert ok.all()

        def err(x, th):
            draw = perturbed_rig(robust.prob.rig, robust.prob.off, _theta21(index, th))
            s_star = features(draw.rig, p0, R0, draw.off).s[0]
            p1, R = _chart_state(robust, x)
            return feature_error5(features(draw.rig, p1, R, draw.off).s[0], s_star)

        for _ in range(4):
            x = xc + rng.uniform(-1, 1, 5) * hw
            th = tc + rng.uniform(-1, 1, p) * tw
            value = err(x, th)
            for i in range(5):
                assert e[i].v.lo[0] <= value[i] <= e[i].v.hi[0]
            for k in range(0, p, 3):
                h = np.zeros(p)
                h[k] = 1e-4 * half[k]
                slope = (err(x, th + h) - err(x, th - h)) / (2 * h[k])
                for i in range(5):
                    pad = 1e-5 * (1 + abs(slope[i]))
                    assert e[i].g.lo[0, 5 + k] - pad <= slope[i] <= e[i].g.hi[0, 5 + k] + pad


def test_one_tick_over_a_box_of_rigs_contains_the_float_tick_on_drawn_rigs(exp, models):
    """A start at rest near the goal: one tick of the float loop on rigs drawn in the box lies in the tick
    map's enclosure over the whole box (order 1 and, with the centre, order 2's value)."""
    _, robust = models
    index, half = rig_parameters(BOX)
    rng = np.random.default_rng(9)
    p1, R = pose_mm_deg_to_position_rotation(NEAR)
    xi0 = tr.chart_point(robust, p1, R)[0]
    window = np.concatenate([xi0, xi0])
    x = Interval(np.concatenate([window, -half])[None], np.concatenate([window, half])[None])
    c = Interval(np.concatenate([window, np.zeros(len(half))])[None])
    with np.errstate(all="ignore"):
        jets = [tick_jet(robust, x, 1), tick_jet(robust, x, 2, centre=c, centre_errors=tick_jet(robust, c, 1).errors)]
    for _ in range(6):
        theta = rng.choice((-1.0, 1.0), len(half)) * half * rng.uniform(0.5, 1.0)
        run = tr.float_loop(exp, NEAR, 1, rig=perturbed_rig(robust.prob.rig, robust.prob.off, _theta21(index, theta)))
        for jet in jets:
            assert np.all(jet.value.lo[0, :5] <= run.xi[1]) and np.all(run.xi[1] <= jet.value.hi[0, :5])
            assert np.all(jet.errors.lo[0] <= run.e[0]) and np.all(run.e[0] <= jet.errors.hi[0])


def test_taught_errors_on_corner_rigs_are_tight_and_contain_the_model(exp, models):
    """Point states on point rigs at corners of the box: the enclosures are tight (the exponential's tail is
    then all that counts) and contain the float model."""
    _, robust = models
    index, half = rig_parameters(BOX)
    rng = np.random.default_rng(13)
    p0, R0 = pose_mm_deg_to_position_rotation(exp.scenario.desired_pose)
    for _ in range(4):
        theta = rng.choice((-1.0, 1.0), len(half)) * half
        x = rng.uniform(-1, 1, 5) * [15, 15, 15, 0.03, 0.03]
        with np.errstate(all="ignore"):
            e, ok = errors_enclosure(robust, [Dual(Interval(x[j:j + 1]), None) for j in range(5)],
                                     Interval(theta[None]))
        assert ok.all()
        draw = perturbed_rig(robust.prob.rig, robust.prob.off, _theta21(index, theta))
        p1, R = _chart_state(robust, x)
        value = feature_error5(features(draw.rig, p1, R, draw.off).s[0], features(draw.rig, p0, R0, draw.off).s[0])
        for i in range(5):
            assert e[i].v.hi[0] - e[i].v.lo[0] < 0.02  # px, deg: the tail of exp([delta]x) (~r³/6)
            assert e[i].v.lo[0] - 1e-9 <= value[i] <= e[i].v.hi[0] + 1e-9


def test_the_interval_cameras_contain_the_drawn_rigs_cameras(models):
    """``R_wc0^T R_wc`` of rigs drawn in the box (corners and inside) lies in the enclosure of exp([delta]x),
    which is tight to the tail of the series; the centres and focal lengths likewise."""
    _, robust = models
    index, half = rig_parameters(BOX)
    rng = np.random.default_rng(17)
    for corner in (True, True, False, False):
        theta = (rng.choice((-1.0, 1.0), len(half)) if corner else rng.uniform(-1, 1, len(half))) * half
        cams = robust.rig.cameras(Interval(theta))
        draw = perturbed_rig(robust.prob.rig, robust.prob.off, _theta21(index, theta))
        for (R_pair, t, ax, _ay, u0, _v0, _W, _H), cam, cam0 in zip(cams, draw.rig.cameras, robust.prob.rig.cameras,
                                                                    strict=True):
            R0, P = R_pair
            exact = np.asarray(R0).T @ cam.R_wc
            for i in range(3):
                for j in range(3):
                    assert P[i][j].lo <= exact[i, j] <= P[i][j].hi and P[i][j].hi - P[i][j].lo < 3e-6
            assert all(t[k].lo <= cam.t_wc_m[k] <= t[k].hi for k in range(3))
            assert ax.lo <= cam.intrinsics.ax_px <= ax.hi and u0.lo <= cam.intrinsics.u0_px <= u0.hi
            assert np.allclose(R0, cam0.R_wc)


# --- the start on every rig of a box ------------------------------------------------------------------------------

SMALL = RigUncertainty.uniform(misalignment_deg=0.1, centre_mm=0.5, focal_pct=0.1)


@pytest.fixture(scope="module")
def small_start(exp, robust_core_small):
    assert RigUncertainty.from_dict(robust_core_small.uncertainty) == SMALL
    return tr.certify_start(exp, core=robust_core_small, uncertainty=SMALL)


@pytest.mark.slow
def test_the_shipped_start_is_proved_on_every_rig_of_the_small_box(small_start):
    cert = small_start
    assert cert.proved, cert.reason
    assert cert.to_dict()["uncertainty"] == {"misalignment_deg": 0.1, "centre_mm": 0.5, "focal_pct": 0.1,
                                             "principal_px": 0.0, "marker_mm": 0.0}


@pytest.mark.slow
@settings(max_examples=6, deadline=None)
@given(theta=rig_in_box(rig_parameters(SMALL)[1]))
def test_on_rigs_drawn_in_the_small_box_the_float_loop_lands_and_converges(exp, small_start, theta):
    """The float loop on a rig drawn in the proved box (corners and inside) is seen throughout, is in the core
    box at the landing tick and within tolerance at the tick bound."""
    cert = small_start
    index, _ = rig_parameters(SMALL)
    base = tr.loop_model(make_problem(exp, "verified", 1))
    box = np.concatenate([cert.core_radius_mm, np.tan(np.radians(cert.core_radius_deg))])
    run = tr.float_loop(exp, None, min(cert.ticks_bound, 1500),
                        rig=perturbed_rig(base.prob.rig, base.prob.off, _theta21(index, theta)))
    assert run.visible.all()
    assert np.all(np.abs(run.xi[cert.landing_tick]) <= box)
    assert np.all(np.abs(run.e[-1]) <= np.asarray(exp.controller.tolerance))


@pytest.mark.slow
def test_a_box_of_rigs_wider_than_where_it_holds_is_not_proved(exp, robust_core_small, small_start):
    """The same start and core machinery over 0.5 deg / 2.5 mm / 0.5 % (the small box's core relabelled for it:
    the propagation alone is what is tested): the sets outgrow a budget of 8 and the start is not proved
    (the small box's takes one set; this one 16, landing 53 ticks later)."""
    import dataclasses

    from bvs_theory.certificates.problem import certificate_key

    wide = RigUncertainty.uniform(misalignment_deg=0.5, centre_mm=2.5, focal_pct=0.5)
    core = dataclasses.replace(robust_core_small, key=certificate_key(exp, wide.to_dict()))
    cert = tr.certify_start(exp, core=core, uncertainty=wide, max_sets=8)
    assert small_start.proved and small_start.sets == 1 and not cert.proved and cert.ticks_bound is None
    assert cert.reason.startswith(("set budget", "visibility"))

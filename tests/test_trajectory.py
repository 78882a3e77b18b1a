"""The start certificate ("reach, then contract", docs/theory/robust.md): its map against the real loop and
against mpmath at 50 digits, and each hypothesis broken once changes the verdict."""

from __future__ import annotations

import copy
import math

import mpmath as mp
import numpy as np
import pytest
from conftest import REPO
from hypothesis import given, settings
from hypothesis import strategies as st

from bvs_theory.certificates import tickmap
from bvs_theory.certificates import trajectory as tr
from bvs_theory.certificates.contraction import certify
from bvs_theory.certificates.problem import make_problem
from bvs_theory.certificates.sets import Interval, quadratic_enclosure
from bvs_theory.config import load_config, parse_config, read_toml
from bvs_theory.core.geometry import matrix_to_euler_xyz, pose_mm_deg_to_position_rotation, rotation_from_vector
from bvs_theory.engine.batch import simulate

EXP_TOML = REPO / "experiments" / "configs" / "paper_exp.toml"
KEYS = {"proved", "reason", "start_pose", "box_mm", "box_deg", "uncertainty", "core_level", "core_radius_mm",
        "core_radius_deg", "ticks_bound", "landing_tick", "sets", "proved_share", "method", "seconds"}


def _with(**sections):
    table = copy.deepcopy(read_toml(EXP_TOML))
    for section, keys in sections.items():
        table.setdefault(section, {}).update(keys)
    return parse_config(table, source=str(EXP_TOML))


@pytest.fixture(scope="module")
def exp():
    return load_config(EXP_TOML)


@pytest.fixture(scope="module")
def model(exp):
    return tr.loop_model(make_problem(exp, "verified", 1))


@pytest.fixture(scope="module")
def core(exp):
    return certify(exp, method="verified")


# --- the map -----------------------------------------------------------------------------------------------------

def test_float_map_tracks_the_simulated_loop():
    """Noise-free, Cartesian, latency-matched: the simulation holds one tick for the first frame, then follows
    the float map to the arm's execution error (~1e-4 px)."""
    cfg = _with(sensing={"pixel_noise_px": 0.0}, controller={"level": "cartesian", "method": "dp"})
    run = simulate(cfg)
    f = tr.float_loop(cfg, ticks=len(run.e) - 1)
    k = len(run.e) - 1
    assert np.max(np.abs(run.e[1:] - f.e[:k])) < 1e-2


def test_interval_map_encloses_the_float_loop(exp, model):
    """Iterating the tick enclosure from the point start keeps the float loop inside (to its own rounding)."""
    run = tr.float_loop(exp, ticks=40)
    x = Interval(np.tile(run.xi[0], model.L + 1)[None])
    for k in range(40):
        y = tr.tick_enclosure(model, x, grad=False)[0]
        x = Interval(y.lo - 1e-9, y.hi + 1e-9)  # the float loop's own rounding drift
        assert np.all((x.lo[0, :5] <= run.xi[k + 1] + 1e-7) & (run.xi[k + 1] - 1e-7 <= x.hi[0, :5]))


def _mp_tick(model, x, as_float=True):
    """F at a window x (5 (L+1),) in 50-digit arithmetic, written from the definitions (not from the module);
    ``as_float=False``: the first five coordinates as mpf."""
    mp.mp.dps = 50
    L = model.L
    M = mp.matrix(model.M.tolist())
    Minv = M ** -1
    now = [v if isinstance(v, mp.mpf) else mp.mpf(float(v)) for v in x[:5]]
    old = [v if isinstance(v, mp.mpf) else mp.mpf(float(v)) for v in x[5 * L:5 * L + 5]]
    off = [mp.mpf(float(v)) for v in model.prob.off]
    ell = mp.sqrt(sum(v * v for v in off))

    def direction(w):
        nt = M * mp.matrix([1, w[0], w[1]])
        return nt / mp.norm(nt)

    p1 = [mp.mpf(float(model.p_star[j])) + old[j] / 1000 for j in range(3)]
    n = direction(old[3:])
    p2 = [p1[j] + ell * n[j] for j in range(3)]
    s = model.s_star
    e = [None] * 5
    for ci, (Rw, t, ax, ay, u0, v0, _W, _H) in enumerate(model.cams):
        R = mp.matrix(Rw.tolist())
        uv = []
        for P in (p1, p2):
            pc = R.T * mp.matrix([P[j] - mp.mpf(float(t[j])) for j in range(3)])
            uv.append((ax * pc[0] / pc[2] + u0, ay * pc[1] / pc[2] + v0))
        th = mp.degrees(mp.atan2(uv[1][1] - uv[0][1], uv[1][0] - uv[0][0]))
        if ci == 0:
            e[0], e[2], e[3] = uv[0][0] - s[0], uv[0][1] - s[1], th - s[2]
        else:
            e[1], e[4] = uv[0][0] - s[3], th - s[5]
    for i in (3, 4):
        e[i] = (e[i] + 180) % 360 - 180
    prob = model.prob
    v = [-mp.mpf(float(prob.T)) * float(prob.gain[i]) * float(model.signs[i]) * e[i] for i in range(5)]
    for lo, hi, limit in ((0, 3, prob.speed), (3, 5, prob.rate)):
        r = mp.sqrt(sum(v[i] ** 2 for i in range(lo, hi)))
        cap = mp.mpf(float(limit)) * mp.mpf(float(prob.T))
        if r > cap:
            v[lo:hi] = [v[i] * cap / r for i in range(lo, hi)]
    w = mp.matrix([mp.radians(v[3]), 0, mp.radians(v[4])])
    theta = mp.norm(w)
    nn = M * mp.matrix([1, now[3], now[4]])
    if theta > 0:
        k = w / theta
        kxn = mp.matrix([k[1] * nn[2] - k[2] * nn[1], k[2] * nn[0] - k[0] * nn[2], k[0] * nn[1] - k[1] * nn[0]])
        kn = sum(k[j] * nn[j] for j in range(3))
        nn = nn * mp.cos(theta) + kxn * mp.sin(theta) + k * kn * (1 - mp.cos(theta))
    q = Minv * nn
    top = [now[j] + v[j] for j in range(3)] + [q[1] / q[0], q[2] / q[0]]
    if not as_float:
        return top
    return [float(c) for c in top] + [float(c) for c in x[:5 * L]]


def test_enclosure_contains_mpmath_on_random_small_sets(exp, model):
    """Random small boxes of windows along the float loop (saturated and not): corners' and random points'
    50-digit image lies in the value enclosure of the box, and the 50-digit central difference of F at the
    box's centre lies in the Jacobian enclosure over the box."""
    rng = np.random.default_rng(7)
    run = tr.float_loop(exp, ticks=120)
    L = model.L
    scale = np.array([0.05, 0.05, 0.05, 2e-5, 2e-5] * (L + 1))
    for k in rng.choice(np.arange(L, 120), size=5, replace=False):
        centre = np.concatenate([run.xi[k - i] for i in range(L + 1)])
        half = scale * rng.uniform(0.2, 1.0, scale.shape)
        box = Interval((centre - half)[None], (centre + half)[None])
        y, J, visible, stepped = tr.tick_enclosure(model, box)
        assert visible[0] and stepped[0]
        points = [centre + half * rng.choice([-1.0, 1.0], centre.shape) for _ in range(3)]  # corners
        points += [centre + half * rng.uniform(-1, 1, centre.shape) for _ in range(3)]
        for pt in points:
            fx = np.array(_mp_tick(model, pt))
            assert np.all((y.lo[0] <= fx) & (fx <= y.hi[0])), (k, fx - y.lo[0], y.hi[0] - fx)
        h = half * 1e-6
        for j in range(centre.size):
            d = np.zeros_like(centre)
            d[j] = h[j]
            col = (np.array(_mp_tick(model, centre + d)) - np.array(_mp_tick(model, centre - d))) / (2 * h[j])
            slack = 1e-6 * (1 + np.abs(col))
            assert np.all((J.lo[0, :, j] - slack <= col) & (col <= J.hi[0, :, j] + slack)), (k, j)


def test_second_order_enclosures_contain_mpmath(exp, model):
    """Second order over random boxes along the float loop: the Hessian enclosure contains the 50-digit second
    differences at the centre (rows on one saturation branch), the Taylor remainder F(x) - F(c) - DF(c)(x - c)
    of random points lies in :func:`quadratic_enclosure`, and the values with the mean-value errors about the
    centre contain the 50-digit images."""
    rng = np.random.default_rng(11)
    run = tr.float_loop(exp, ticks=100)
    L = model.L
    N = 5 * (L + 1)
    scale = np.array([0.3, 0.3, 0.3, 2e-4, 2e-4] * (L + 1))
    checked = 0
    # tick L + 2: the rotation saturated (the scaled branch's own form); then three drawn at random
    for k in [L + 2, *rng.choice(np.arange(L + 3, 100), size=3, replace=False)]:
        centre = np.concatenate([run.xi[k - i] for i in range(L + 1)])
        half = scale * rng.uniform(0.3, 1.0, scale.shape)
        box = Interval((centre - half)[None], (centre + half)[None])
        c = Interval(centre[None])
        tc = tickmap.tick_jet(model, c, 2)
        th = tickmap.tick_jet(model, box, 2, centre=c, centre_errors=tc.errors)
        assert th.visible[0] and th.stepped[0]
        quad = quadratic_enclosure(th.hess, box - c)
        mpc = [mp.mpf(float(v)) for v in centre]
        f0 = _mp_tick(model, mpc, as_float=False)
        J = np.array(tc.jac.mid()[0, :5])
        for _ in range(4):
            pt = centre + half * rng.uniform(-1, 1, centre.shape)
            fx = np.array(_mp_tick(model, pt))
            assert np.all((th.value.lo[0] <= fx) & (fx <= th.value.hi[0]))
            if th.smooth[0]:
                mpt = [mp.mpf(float(v)) for v in pt]
                fxm = _mp_tick(model, mpt, as_float=False)
                for i in range(5):
                    lin = sum(mp.mpf(float(J[i, j])) * (mpt[j] - mpc[j]) for j in range(N))
                    rem = float(fxm[i] - f0[i] - lin)
                    jw = float(np.sum(tc.jac.width()[0, i] * np.abs(pt - centre)))  # the thin Jacobian's own width
                    assert quad.lo[0, i] - jw <= rem <= quad.hi[0, i] + jw, (k, i)
        if not th.smooth[0]:
            continue
        checked += 1
        h = [mp.mpf(float(v)) * mp.mpf("1e-6") for v in half]
        for a in range(N):
            for b in range(a, N):
                def at(sa, sb, a=a, b=b, mpc=mpc, h=h):
                    x = list(mpc)
                    x[a] += sa * h[a]
                    x[b] += sb * h[b]
                    return _mp_tick(model, x, as_float=False)

                pp, pm, mp_, mm = at(1, 1), at(1, -1), at(-1, 1), at(-1, -1)
                for i in range(5):
                    hij = float((pp[i] - pm[i] - mp_[i] + mm[i]) / (4 * h[a] * h[b]))
                    slack = 1e-6 * (1 + abs(hij))
                    assert th.hess.lo[0, i, a, b] - slack <= hij <= th.hess.hi[0, i, a, b] + slack, (k, i, a, b)
                    # at the centre itself the enclosure is thin: the derivative rules are checked exactly
                    assert tc.hess.lo[0, i, a, b] - slack <= hij <= tc.hess.hi[0, i, a, b] + slack, (k, i, a, b)
    assert checked >= 1


@pytest.mark.parametrize(("name", "value"), [("box_mm", -1.0), ("box_mm", math.nan), ("box_deg", math.inf),
                                              ("box_deg", -0.1)])
def test_bad_half_widths_raise_before_any_work(exp, monkeypatch, name, value):
    monkeypatch.setattr(tr, "certify", lambda *a, **k: pytest.fail("work was done"))
    with pytest.raises(ValueError, match=name):
        tr.certify_start(exp, **{name: value})


# --- the verdicts (the verified core takes ~20 s) --------------------------------------------------------------------

@pytest.mark.slow
def test_shipped_point_start_is_proved(exp, core):
    cert = tr.certify_start(exp, core=core)
    d = cert.to_dict()
    assert set(d) == KEYS
    assert d["proved"] and d["reason"] == "" and d["proved_share"] == 1.0 and d["method"] == "verified"
    assert 40 <= d["landing_tick"] <= 120 and d["ticks_bound"] >= d["landing_tick"]
    assert d["uncertainty"] == dict.fromkeys(tr.UNCERTAINTY_KEYS, 0.0)


@pytest.mark.slow
def test_start_outside_the_visible_set_is_not_proved(exp, core):
    pose = np.array(exp.scenario.initial_pose) + np.array([0.0, 0.0, 1500.0, 0.0, 0.0, 0.0])
    cert = tr.certify_start(exp, core=core, pose_mm_deg=pose)
    assert not cert.proved and cert.reason.startswith("visibility") and cert.ticks_bound is None


@pytest.mark.slow
def test_wrong_signs_are_not_proved(exp, core):
    signs = core.signs.copy()
    signs[0] = -signs[0]
    cert = tr.certify_start(exp, core=core, signs=signs)
    assert not cert.proved and cert.reason.startswith(("visibility", "tick budget"))


@pytest.mark.slow
def test_longer_latency_is_not_proved_with_the_core_of_another(core):
    cfg = _with(sensing={"latency_frames": 2})
    cert = tr.certify_start(cfg, core=core)
    assert not cert.proved and "latency of 1 ticks" in cert.reason


@pytest.mark.slow
def test_a_tick_budget_too_small_is_not_proved(core):
    cfg = _with(scenario={"duration_s": 1.0})
    cert = tr.certify_start(cfg, core=core)
    assert not cert.proved and cert.reason.startswith("tick budget") and "30 ticks" in cert.reason


BOX = (2.0, 0.4)  # mm, deg: proved with a few sets in a few seconds (second order)


@pytest.fixture(scope="module")
def small_box(exp, core):
    cert = tr.certify_start(exp, core=core, box_mm=BOX[0], box_deg=BOX[1])
    assert cert.proved, cert.reason
    return cert


@pytest.mark.slow
def test_the_first_order_form_does_not_prove_the_box_the_second_order_proves(exp, core, small_box):
    cert = tr.certify_start(exp, core=core, box_mm=BOX[0], box_deg=BOX[1], order=1, max_sets=256)
    assert not cert.proved and small_box.sets < 64 and small_box.growth < cert.growth


@pytest.mark.slow
@settings(max_examples=8, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=5, max_size=5))
def test_points_of_a_proved_box_converge_within_the_bound(exp, small_box, u):
    delta = np.array(u) * np.array([BOX[0]] * 3 + [BOX[1]] * 2)
    p, R = pose_mm_deg_to_position_rotation(np.array(exp.scenario.initial_pose))
    R = rotation_from_vector(np.radians([delta[3], 0.0, delta[4]])) @ R
    pose = np.concatenate([(p + delta[:3] * 1e-3) * 1e3, np.degrees(matrix_to_euler_xyz(R))])
    ticks = min(small_box.ticks_bound, 1500)
    run = tr.float_loop(exp, pose, ticks)
    assert run.visible.all()
    half = np.concatenate([small_box.core_radius_mm, np.tan(np.radians(small_box.core_radius_deg))])
    assert np.all(np.abs(run.xi[small_box.landing_tick]) <= half)
    assert np.all(np.abs(run.e[-1]) <= np.asarray(exp.controller.tolerance))


def test_an_uncertainty_box_without_a_robust_core_is_not_proved(exp, core):
    """A box of rigs wider than where the robust core holds (level 0) is not proved, and says so; the box is
    reported per key."""
    import dataclasses

    from bvs_theory.certificates.problem import certificate_key
    from bvs_theory.certificates.uncertainty import RigUncertainty

    unc = RigUncertainty.uniform(misalignment_deg=1.0, centre_mm=5.0, focal_pct=1.0)
    dead = dataclasses.replace(core, level=0.0, key=certificate_key(exp, unc.to_dict()), reason="q >= 1")
    cert = tr.certify_start(exp, core=dead, uncertainty=unc)
    assert not cert.proved and cert.reason.startswith("no verified core")
    assert cert.to_dict()["uncertainty"] == {"misalignment_deg": 1.0, "centre_mm": 5.0, "focal_pct": 1.0,
                                             "principal_px": 0.0, "marker_mm": 0.0}
    cert = tr.certify_start(exp, core=core, uncertainty=unc)  # the nominal core is not the robust one
    assert not cert.proved and "another config" in cert.reason



def test_the_second_order_defect_on_the_start_box_is_near_the_true_remainder(exp, model):
    """Over the experiment's 5 mm / 1 deg start box (the rotation saturated) the enclosure of one tick's Taylor
    remainder ``F(x) - F(c) - DF(c) (x - c)`` is within 30x of the largest remainder of the float loop's first
    tick from 200 starts drawn in the box (an independent map: the project's features, ``saturate`` and
    Rodrigues step). Enclosing the saturated branch as the product ``v * (cap / |v|)``, whose two factors'
    radial curvatures cancel, gives 140x in the rot X row."""
    rng = np.random.default_rng(3)
    L, N = model.L, 5 * (model.L + 1)
    p0, R0 = pose_mm_deg_to_position_rotation(np.array(exp.scenario.initial_pose))
    xi0 = tr._chart_enclosure(model, p0, R0)
    sets = tr._start_set(model, xi0, np.array([5.0] * 3 + [1.0] * 2))
    hull, c = sets.hull(), tr.centres(sets)
    tc = tickmap.tick_jet(model, c, 1)
    th = tickmap.tick_jet(model, hull, 2, centre=c, centre_errors=tc.errors)
    assert th.smooth[0] and tc.errors.lo[0, 3] < -1.0  # one branch: the rotation saturated on the whole box
    quad = quadratic_enclosure(th.hess, hull - c).mag()[0]
    largest = np.zeros(5)
    for _ in range(200):
        delta = rng.uniform(-1.0, 1.0, 5) * np.array([5.0] * 3 + [1.0] * 2)
        R = rotation_from_vector(np.radians([delta[3], 0.0, delta[4]])) @ R0
        pose = np.concatenate([(p0 + delta[:3] * 1e-3) * 1e3, np.degrees(matrix_to_euler_xyz(R))])
        run = tr.float_loop(exp, pose, 1)
        x = np.tile(run.xi[0], L + 1)
        rem = run.xi[1] - tc.value.mid()[0, :5] - tc.jac.mid()[0, :5, :N] @ (x - c.mid()[0, :N])
        largest = np.maximum(largest, np.abs(rem))
    assert np.all(quad[3:] <= 30.0 * largest[3:]), (quad, largest)

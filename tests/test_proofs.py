"""The prover says no to false claims, the proofs' results are computed, and the notebooks run."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from bvs_theory.core.geometry import euler_xyz_to_matrix
from bvs_theory.proofs import run_all
from bvs_theory.prove import prover as P
from bvs_theory.prove import symbolic as S
from bvs_theory.vision.camera import Intrinsics, bi_axial_rig
from bvs_theory.vision.features import features, image_jacobian5

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = ["p1_u1_vs_x", "p2_u2_vs_y", "p3_v1_vs_z", "p4_line_angle", "lyapunov", "pairing"]
FAST_NOTEBOOKS = {"p1_u1_vs_x", "p2_u2_vs_y", "lyapunov"}


def _numeric_delta(name: str, axis: str, point: dict[str, float]) -> float:
    """Δf from the NumPy camera code alone (independent of bvs_theory.prove.symbolic)."""
    v = {**{str(k): val for k, val in S.PAPER_VALUES.items()}, **point}
    k = Intrinsics(v["a_x"], v["a_y"], v["u_0"], v["v_0"], 1024, 768)
    rig = bi_axial_rig(k, [v["x_1"], v["y_1"], v["z_1"]], [v["x_2"], v["y_2"], v["z_2"]], v["psi_1"], v["psi_2"])
    cam = rig.cameras[int(name[1]) - 1]
    P0 = np.array([v.get("X_w", 0.0), v.get("Y_w", 0.0), v.get("Z_w", 0.0)])
    step = v.get("Delta", 0.01)
    P1 = P0 + step * np.eye(3)[S.AXES[axis]]
    assert cam.world2cam(P0)[2] > 0 and cam.world2cam(P1)[2] > 0  # the counterexample is a visible point
    col = 0 if name[0] == "u" else 1
    return float(cam.project(P1)[0][col] - cam.project(P0)[0][col]) / step


def _assert_direction_flips(finding: P.Finding, name: str, axis: str) -> None:
    assert finding.verdict == P.REFUTED
    ce = finding.counterexample
    assert ce is not None and len(ce.points) == 2
    a, b = (_numeric_delta(name, axis, p) for p in ce.points)
    assert a * b < 0, (a, b)  # the sign really flips, by the independent numeric projection
    assert np.sign(ce.values[0]) == np.sign(a) and np.sign(ce.values[1]) == np.sign(b)


# --- the engine on true and false claims -------------------------------------------------------

def test_p1_p2_are_proved_with_their_directions():
    f1, f2 = P.point_monotonicity("u1", "X"), P.point_monotonicity("u2", "Y")
    assert (f1.verdict, f1.sign) == (P.PROVED, 1)
    assert (f2.verdict, f2.sign) == (P.PROVED, -1)
    assert f1.samples > 100 and f2.samples > 100


def test_false_claim_u1_monotone_in_y_is_refuted():
    f = P.point_monotonicity("u1", "Y", claim="u1 monotone in Y_w for any pose")
    _assert_direction_flips(f, "u1", "Y")
    assert any(sp.simplify(u - (S.X_w - S.x_1)) == 0 or sp.simplify(u + (S.X_w - S.x_1)) == 0
               for u in f.undetermined)


def test_p3_without_its_condition_is_refuted():
    f = P.point_monotonicity("v1", "Z")
    _assert_direction_flips(f, "v1", "Z")
    assert [sp.factor(u) for u in f.undetermined] in ([S.Y_w - S.y_1], [S.y_1 - S.Y_w])


def test_p3_with_its_condition_is_proved_under_it():
    pos = P.point_monotonicity("v1", "Z", condition=[S.Y_w - S.y_1])
    neg = P.point_monotonicity("v1", "Z", condition=[S.y_1 - S.Y_w])
    assert (pos.verdict, pos.sign) == (P.CONDITIONAL, -1)
    assert (neg.verdict, neg.sign) == (P.CONDITIONAL, 1)


def test_dropping_an_assumption_is_refuted():
    no_visibility = P.point_monotonicity("u1", "X", drop=("Zc_prev", "Zc"))
    assert no_visibility.verdict == P.REFUTED
    f = P.point_monotonicity("u2", "Y", expected_sign=+1)
    assert f.verdict == P.REFUTED and f.sign == -1 and f.counterexample is not None
    with pytest.raises(ValueError, match="cannot drop"):
        P.point_monotonicity("u1", "X", drop=("nonsense",))


def test_engine_is_honest_when_it_cannot_decide():
    x = sp.Symbol("x", real=True)
    # x - 1 > 0 follows from x - 2 > 0, but the factor matcher cannot see it: inconclusive, never "proved".
    f = P.decide_sign("x - 1 > 0 given x - 2 > 0", x - 1, [x - 2], domain=P.Domain(((x, -5.0, 5.0),)))
    assert f.verdict == P.INCONCLUSIVE
    g = P.decide_sign("x**2 + 1 > 0", x**2 + 1, [], domain=P.Domain(((x, -5.0, 5.0),)))
    assert (g.verdict, g.sign) == (P.PROVED, 1)
    h = P.decide_sign("x (x - 1) one sign for x > 0", x * (x - 1), [x], domain=P.Domain(((x, -5.0, 5.0),)))
    assert h.verdict == P.REFUTED
    pts = [p["x"] for p in h.counterexample.points]
    assert (pts[0] * (pts[0] - 1)) * (pts[1] * (pts[1] - 1)) < 0


def test_decide_identity_proves_and_refutes():
    a = S.psi_1
    assert P.decide_identity("pythagoras", sp.sin(a) ** 2, 1 - sp.cos(a) ** 2).verdict == P.PROVED
    f = P.decide_identity("false", sp.sin(a) ** 2, sp.cos(a) ** 2)
    assert f.verdict == P.REFUTED
    p = f.counterexample.points[0]["psi_1"]
    assert abs(math.sin(p) ** 2 - math.cos(p) ** 2) > 1e-9
    g = P.decide_identity("under a condition", S.X_w * S.Y_w, S.X_w, substitute={S.Y_w: 1})
    assert g.verdict == P.CONDITIONAL


def test_combine():
    proved = P.Finding("c", P.PROVED, "")
    refuted = P.Finding("c", P.REFUTED, "")
    cond = P.Finding("c", P.CONDITIONAL, "")
    assert P.combine(proved)[0] == P.PROVED
    assert P.combine(refuted, [cond, cond])[0] == P.CONDITIONAL
    assert P.combine(refuted, [cond, refuted])[0] == P.REFUTED
    assert P.combine(refuted)[0] == P.REFUTED
    assert P.combine(P.Finding("c", P.INCONCLUSIVE, ""))[0] == P.INCONCLUSIVE



def test_engine_distrusts_a_symbolic_sign_the_samples_contradict():
    """The numeric double check: SymPy is told x > 0, the domain it is sampled on is [-1, 1]."""
    x = sp.Symbol("x", positive=True)
    f = P.decide_sign("x > 0", x, [], domain=P.Domain(((x, -1.0, 1.0),)))
    assert f.verdict == P.INCONCLUSIVE and f.sign == 1


def test_wrong_direction_is_refuted_with_a_point_of_the_other_sign():
    """P2 says u2 falls with Y_w; the claim "u2 rises" is refuted at a point where it falls."""
    ce = P.point_monotonicity("u2", "Y", expected_sign=+1).counterexample
    assert len(ce.points) == 1 and ce.values[0] < 0
    assert _numeric_delta("u2", "Y", ce.points[0]) < 0  # by the NumPy projection alone


def test_identity_refuted_by_a_small_but_real_difference():
    """x and x (1 + 1e-6) differ by 1e-6 |x|, far above rounding (1e-16) on [-3, 3]."""
    f = P.decide_identity("x = x (1 + 1e-6)", S.X_w, S.X_w * (1 + sp.Rational(1, 10**6)))
    assert f.verdict == P.REFUTED
    assert abs(f.counterexample.values[0]) == pytest.approx(1e-6 * abs(f.counterexample.points[0]["X_w"]))


def test_factor_signs_lists_even_factors_that_may_vanish():
    """(x - 1)^2 y > 0 needs x != 1: the even factor is reported, with or without a known sign."""
    x, y = sp.symbols("x y", real=True)
    assert P.factor_signs((x - 1) ** 2 * y, [y]) == (1, (x - 1,))
    sign, undetermined = P.factor_signs((x - 1) ** 2 * x * y, [y])
    assert sign is None and set(undetermined) == {x, x - 1}


# --- the exact conditions, checked with the numeric code only ----------------------------------

@settings(max_examples=60)
@given(st.lists(st.floats(-3, 3), min_size=3, max_size=3), st.lists(st.floats(-3, 3), min_size=3, max_size=3),
       st.floats(-1.4, 1.4), st.floats(-0.3, 0.3).filter(lambda d: abs(d) > 1e-3))
def test_p3_condition_predicts_the_numeric_direction(p, t1, psi1, step):
    rig = bi_axial_rig(Intrinsics(2560, 2560, 512, 384, 1024, 768), t1, [0, 0, 0], psi1, 0.0)
    P0 = np.array(p)
    P1 = P0 + [0, 0, step]
    cam = rig.camera1
    assume(cam.world2cam(P0)[2] > 1e-2 and cam.world2cam(P1)[2] > 1e-2 and abs(p[1] - t1[1]) > 1e-3)
    dv = cam.project(P1)[0][1] - cam.project(P0)[0][1]
    assert np.sign(dv) == -np.sign(step) * np.sign(p[1] - t1[1])


@settings(max_examples=40)
@given(st.tuples(st.floats(0.19, 0.73), st.floats(-0.49, -0.06), st.floats(0.22, 0.46)),
       st.floats(0.2, 2.9), st.floats(-math.pi, math.pi))
def test_p4_perspective_direction_predicts_numeric_theta(p, polar, azimuth):
    """sign dθ_i/dϕ = sign(Zc (p1 - t_i)·e_φ), checked by finite differences of bvs_theory.vision.features."""
    rig = S.rig_from_values({})
    h = 1e-5

    def theta(pol):
        n = np.array([math.sin(pol) * math.cos(azimuth), math.sin(pol) * math.sin(azimuth), math.cos(pol)])
        return features(rig, np.array(p), np.eye(3), 0.08 * n).s[0, [2, 5]]

    d = (theta(polar + h) - theta(polar - h) + 180.0) % 360.0 - 180.0
    e_phi = np.array([-math.sin(azimuth), math.cos(azimuth), 0.0])
    for i, cam in enumerate(rig.cameras):
        pred = (np.array(p) - cam.t_wc_m) @ e_phi
        assume(abs(pred) > 1e-3 and abs(d[i]) > 1e-9)
        assert np.sign(d[i]) == np.sign(pred)


# --- the pairing Jacobian vs the numeric image Jacobian ----------------------------------------

@settings(max_examples=25)
@given(st.tuples(st.floats(0.19, 0.73), st.floats(-0.49, -0.06), st.floats(0.22, 0.46)),
       st.tuples(st.floats(-3, 3), st.floats(-1.5, 1.5), st.floats(-3, 3)),
       st.tuples(st.floats(-0.1, 0.1), st.floats(-0.1, 0.1), st.floats(0.03, 0.1)),
       st.floats(-0.6, -0.1), st.floats(0.7, 1.3))
def test_symbolic_jacobian_matches_image_jacobian5(p, euler, offset, psi1, psi2):
    from bvs_theory.proofs.pairing import jacobian_function

    values = {S.psi_1: psi1, S.psi_2: psi2}
    rig = bi_axial_rig(Intrinsics(2560, 2560, 512, 384, 1024, 768), [0.48, -2.0, 1.02], [-0.62, -0.31, 2.23],
                       psi1, psi2)
    R = euler_xyz_to_matrix(euler)
    res = features(rig, np.array(p), R, np.array(offset))
    assume(bool(np.all(res.in_front)) and not bool(np.any(res.degenerate)))
    ref = image_jacobian5(rig, np.array(p), R, np.array(offset))[0]
    scale = np.abs(ref).max()
    for which in ("closed", "brute"):
        J = jacobian_function(which)(p, euler, offset, values)
        np.testing.assert_allclose(J, ref, atol=1e-8 * scale, rtol=1e-7)


def test_vanishing_pattern():
    from bvs_theory.proofs.pairing import vanishing_table

    table = {(f, c): kind for f, c, kind, _ in vanishing_table()}
    zeros = {k for k, v in table.items() if v == "identically 0"}
    assert zeros == {("u1", "omega_x"), ("u1", "omega_z"), ("u2", "omega_x"), ("u2", "omega_z"),
                     ("v1", "v_x"), ("v1", "omega_x"), ("v1", "omega_z")}
    assert table[("u1", "v_x")] == table[("u2", "v_y")] == "never 0"
    assert table[("v1", "v_z")] == table[("th1", "omega_x")] == "special poses"


# --- the Lyapunov helper ------------------------------------------------------------------------

def test_lyapunov_terms_agree_with_the_symbolic_vdot():
    from bvs_theory.proofs import lyapunov as L

    sys_ = L.generic_system()
    vdot = L._vdot(sys_)
    rng = np.random.default_rng(3)
    n, m = 3, 2
    C = rng.normal(size=(n, n))
    Kd = rng.normal(size=(n, n))
    Kd = Kd + Kd.T
    Kp = np.diag(rng.uniform(0.5, 2, m))
    Sm = np.diag([1.0, -1.0])
    Js, J5 = rng.normal(size=(m, m)), rng.normal(size=(m, n))
    qd, e = rng.normal(size=n), rng.normal(size=m)
    M = np.eye(n)
    subs = {}
    for key, val in (("C", C), ("Kd", Kd), ("Kp", Kp), ("S", Sm), ("Js", Js), ("J5", J5)):
        subs.update({s: float(v) for s, v in zip(sys_[key], val.reshape(-1), strict=True) if isinstance(s, sp.Symbol)})
    subs.update(dict(zip(sys_["qd"], qd, strict=True)) | dict(zip(sys_["e"], e, strict=True)))
    paper, dropped, total = L.lyapunov_vdot_terms(M, C + C.T, C, Kd, Kp, Sm, Js, J5, qd, e)
    assert float(vdot.subs(subs)) == pytest.approx(float(total), rel=1e-10)
    assert float(paper) == pytest.approx(-qd @ Kd @ qd)
    assert float(paper + dropped) == pytest.approx(float(total))  # (33) holds: no skew residual
    with pytest.raises(ValueError, match="Js must have shape"):
        L.lyapunov_vdot_terms(M, C + C.T, C, Kd, Kp, Sm, np.eye(3), J5, qd, e)


def test_lyapunov_total_is_the_measured_vdot_along_a_trajectory():
    """Integrate a toy closed loop (constant M, C = 0, coupled nonlinear features) and differentiate V."""
    from bvs_theory.proofs.lyapunov import lyapunov_vdot_terms

    M = np.array([[2.0, 0.3], [0.3, 1.0]])
    Kd, Kp, Sm, J5 = np.diag([1.5, 0.8]), np.diag([2.0, 1.0]), np.diag([1.0, -1.0]), np.array([[1.0, 0.2], [0.0, 1.0]])
    xs = np.array([0.1, -0.2])

    def feat(x):
        return np.array([np.sinh(x[0]) + 0.4 * x[1], -x[1] - 0.3 * x[0] ** 2])

    def jac(x):
        return np.array([[np.cosh(x[0]), 0.4], [-0.6 * x[0], -1.0]])

    def rhs(state):
        x, qd = state[:2], state[2:]
        e = feat(x) - feat(xs)
        qdd = np.linalg.solve(M, -Kd @ qd - J5.T @ Kp @ Sm @ e)
        return np.concatenate([J5 @ qd, qdd])

    def V(state):
        e = feat(state[:2]) - feat(xs)
        return 0.5 * state[2:] @ M @ state[2:] + 0.5 * e @ Sm @ Kp @ Sm @ e

    state, dt = np.array([0.6, 0.4, 0.0, 0.0]), 1e-3
    checked = 0
    for step in range(400):
        k1 = rhs(state)
        k2 = rhs(state + dt / 2 * k1)
        k3 = rhs(state + dt / 2 * k2)
        k4 = rhs(state + dt * k3)
        new = state + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if step % 50 == 25:
            mid = state + dt / 2 * k1  # compare the centred difference with the formula at the midpoint
            e = feat(mid[:2]) - feat(xs)
            z = np.zeros((2, 2))
            _, _, total = lyapunov_vdot_terms(M, z, z, Kd, Kp, Sm, jac(mid[:2]), J5, mid[2:], e)
            measured = (V(new) - V(state)) / dt
            assert measured == pytest.approx(float(total), rel=2e-3, abs=1e-6)
            checked += 1
        state = new
    assert checked == 8


# --- the proof results --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def fast_results():
    return {r.id: r for r in run_all.run_proofs(["P1", "P2", "P3", "lyapunov"])}


def test_fast_proof_verdicts(fast_results):
    r = fast_results
    assert r["P1"].verdict == P.PROVED and r["P2"].verdict == P.PROVED
    assert r["P3"].verdict == P.CONDITIONAL and "Y_w != y_1" in r["P3"].condition
    assert r["P3"].counterexample is not None
    assert r["lyapunov"].verdict == P.CONDITIONAL
    assert r["lyapunov"].counterexample.values[0] > 0  # Vdot > 0 with the real image Jacobian
    for res in r.values():
        assert res.report.startswith(f"# {res.id}:") and "$$" in res.report
        assert res.seconds > 0


def test_p3_approximation_error_numbers(fast_results):
    from bvs_theory.proofs.p3_v1_vs_z import approximation_error, critical_tilt_deg

    metrics = dict(fast_results["P3"].metrics)
    t, half = math.tan(math.radians(20)), 384 / 2560  # = S2 / (2 f) for the paper's sensor
    expected = 1 / (1 - t * half) - 1
    key = "eq. 19a max |relative error|, 0 <= psi1 <= 20 deg, whole image, derivative"
    assert metrics[key] == pytest.approx(expected, rel=1e-6)
    assert critical_tilt_deg(2560, 384, 768) == pytest.approx(math.degrees(math.atan(2560 / 384)))
    # independent check of the ratio with the NumPy projection: psi1 = 20 deg, a 5 mm step
    pt = {S.psi_1: math.radians(20), S.x_1: 0.0, S.y_1: 0.0, S.z_1: 0.0, S.X_w: 0.1, S.Y_w: 1.5, S.Z_w: 0.3,
          S.Delta: 0.005}
    rig = S.rig_from_values(pt)
    (uv, depth) = rig.camera1.project(np.array([0.1, 1.5, 0.3]))
    exact = S.numeric_feature_difference("v1", "Z", pt)
    approx = -2560 * math.cos(math.radians(20)) * 0.005 / depth
    assert approximation_error(20.0, uv[1], 0.005 / depth) == pytest.approx(approx / exact - 1, rel=1e-9)


def test_json_and_table_and_report(fast_results, tmp_path):
    results = list(fast_results.values())
    data = run_all.results_to_json(results)
    text = json.dumps(data)  # serialisable, no NaN
    assert "NaN" not in text
    by_id = {d["id"]: d for d in data}
    assert set(by_id["P1"]) >= {"id", "claim", "verdict", "condition", "delta"}
    assert by_id["lyapunov"]["delta"] is None
    for key, (name, axis) in (("P1", ("u1", "X")), ("P2", ("u2", "Y")), ("P3", ("v1", "Z"))):
        expr = sp.sympify(by_id[key]["delta"])
        assert S.is_identically_zero(expr - S.feature_difference(name, axis))
    table = run_all.format_table(results)
    for res in results:
        assert res.id in table and res.verdict.split()[0] in table
    paths = run_all.write_report(results, tmp_path / "reports")
    assert paths[0].name == "index.md" and all(p.exists() for p in paths)
    assert "proved under a condition" in paths[0].read_text()
    assert "\\Delta v_1" in (tmp_path / "reports" / "P3.md").read_text()


def test_unknown_proof_id():
    with pytest.raises(ValueError, match="unknown proof id"):
        run_all.run_proofs(["P9"])
    assert run_all.proof_ids() == ["P1", "P2", "P3", "P4", "lyapunov", "pairing", "certificate"]


@pytest.mark.slow
def test_all_proofs_within_budget():
    results = run_all.run_proofs()
    by_id = {r.id: r for r in results}
    assert [r.id for r in results] == run_all.proof_ids()
    assert by_id["P4"].verdict == P.CONDITIONAL
    assert by_id["pairing"].verdict == P.REFUTED
    assert sum(r.seconds for r in results) < 60.0
    p4 = dict(by_id["P4"].metrics)
    assert 0 < p4["perspective boundary shift, camera 1 image (deg)"] < 20
    assert all(f.verdict != P.INCONCLUSIVE for r in results for f in r.findings)


# --- the notebooks ------------------------------------------------------------------------------

@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebooks_are_jupytext_percent(name):
    import jupytext  # in the test extra: a missing one is an error, not a skip
    nb = jupytext.read(REPO / "proofs" / f"{name}.py", fmt="py:percent")
    kinds = [c.cell_type for c in nb.cells]
    assert "markdown" in kinds and kinds.count("code") >= 2


@pytest.mark.parametrize("name", [pytest.param(n, marks=() if n in FAST_NOTEBOOKS else pytest.mark.slow)
                                  for n in NOTEBOOKS])
def test_notebook_runs_as_a_script(name):
    out = subprocess.run([sys.executable, str(REPO / "proofs" / f"{name}.py")], capture_output=True, text=True,
                         timeout=120, cwd=REPO)
    assert out.returncode == 0, out.stderr
    last = out.stdout.strip().splitlines()[-1]
    assert any(v in last for v in ("proved", "refuted")), last


def test_executed_notebook_has_its_outputs(tmp_path):
    """``bvs prove --out`` writes each proof as an executed notebook: the derivation with its results."""
    import nbformat

    path = run_all.execute_notebook("P2", tmp_path / "P2.ipynb")
    nb = nbformat.read(str(path), as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.execution_count is not None for c in code)  # every cell ran, in a kernel
    shown = [o for c in code for o in c.outputs]
    markdown = [o["data"]["text/markdown"] for o in shown if o.get("output_type") == "display_data"]
    assert markdown and markdown[0].startswith("# P2:")  # the report, rendered as Markdown
    verdict_line = "".join(o.get("text", "") for o in shown if o.get("output_type") == "stream").strip()
    assert verdict_line.startswith("P2: proved")
    assert not [o for o in shown if o.get("output_type") == "error"]


def test_report_writes_results_json_that_loads_back(fast_results, tmp_path):
    results = [fast_results["P1"], fast_results["P3"]]
    paths = run_all.write_report(results, tmp_path)
    loaded = run_all.load_results_json(tmp_path / run_all.RESULTS_JSON)
    assert tmp_path / run_all.RESULTS_JSON in paths
    assert [(d["id"], d["verdict"], d["condition"]) for d in loaded] == [(r.id, r.verdict, r.condition)
                                                                       for r in results]
    run_all.write_report([fast_results["P2"]], tmp_path)  # a rerun of one proof keeps the others
    assert [d["id"] for d in run_all.load_results_json(tmp_path / run_all.RESULTS_JSON)] == ["P1", "P2", "P3"]
    assert "[P1](P1.md)" in (tmp_path / "index.md").read_text()
    (tmp_path / "bad.json").write_text('{"id": "P1"}')
    with pytest.raises(ValueError, match="not a list of proof results"):
        run_all.load_results_json(tmp_path / "bad.json")


def test_prove_help_names_every_proof():
    """`bvs prove --help` lists the ids by hand (importing the proofs would cost seconds at every start):
    it must name each registered proof."""
    from bvs_theory.cli import build_parser

    text = build_parser()._subparsers._group_actions[0].choices["prove"].format_help()
    assert all(pid in text for pid in run_all.proof_ids())

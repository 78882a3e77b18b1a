"""The certificate notebook (theory/certificate.md): its verdict, and checks that fail when the algebra is wrong."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from bvs_theory.proofs import certificate as C
from bvs_theory.proofs import run_all
from bvs_theory.prove import prover as P

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def result():
    (res,) = run_all.run_proofs(["certificate"])  # as `bvs prove certificate` runs it
    return res


def test_verdict_is_proved_under_the_stated_condition(result):
    assert result.id == "certificate" and result.verdict == P.CONDITIONAL
    assert result.condition == C.CONDITION
    for hypothesis in ("compact", "margin", "180", "ideal execution", "at rest", "||A + L B B||inf < 1"):
        assert hypothesis in result.condition
    assert result.counterexample is not None and result.counterexample.values[0] > 1  # the delayed loop grows
    assert result.report.startswith("# certificate:") and "$$" in result.report
    assert all(f.verdict != P.INCONCLUSIVE for f in result.findings)
    assert [f.verdict for f in result.findings].count(P.REFUTED) == 1  # only the unconditional claim
    data = run_all.results_to_json([result])
    assert "NaN" not in json.dumps(data) and data[0]["verdict"] == P.CONDITIONAL


def test_verified_level_is_positive_and_below_the_sampled_one(result):
    from bvs_theory.certificates.contraction import certify
    from bvs_theory.config import load_config
    from bvs_theory.experiments import CONFIGS

    m = dict(result.metrics)
    verified, sampled = m["paper_exp.toml, verified: level c* (tolerances)"], m["paper_exp.toml, sampled: level c* "
                                                                                 "(tolerances)"]
    assert 0 < verified <= sampled
    assert m["paper_exp.toml, verified: q (elementwise form)"] < 1
    # the notebook reports the library's sampled certificate of the shipped file, not another one
    direct = certify(load_config(CONFIGS / "paper_exp.toml"), method="sampled")
    assert sampled == direct.level and m["paper_exp.toml: latency L (ticks)"] == direct.latency_ticks


# --- the delay identity ---------------------------------------------------------------------------

def _drop_last(z, M, L):
    """The delay identity without its i = L term."""
    return z[0] + sum((M(-i) * z[-i - L] for i in range(1, L)), sp.S.Zero)


def _no_delay_recursion(z, M, L):
    """The recursion with the delayed sum dropped: (I - M_k) z_k."""
    return (1 - M(0)) * z[0]


@pytest.mark.parametrize("L", [1, 2, 3])
def test_delay_identity_fails_when_a_term_is_dropped(L):
    assert C.delay_identity(L).verdict == P.PROVED
    wrong = C.delay_identity(L, identity=_drop_last)
    assert wrong.verdict == P.REFUTED and wrong.counterexample.values[0] > 1e-6
    assert C.recursion_identity(L).verdict == P.PROVED
    assert C.recursion_identity(L, recursion=_no_delay_recursion).verdict == P.REFUTED


def test_delay_identity_fails_for_another_law():
    """A trajectory of z_{j+1} = z_j - M_j z_{j-L+1} (latency L - 1) does not satisfy the identity for L."""
    def short_step(z, j, L):
        return z[j] - C._m(j) * z[j - L + 1]

    assert C.delay_identity(2, step=short_step).verdict == P.REFUTED


def test_delay_identity_numerically():
    """Independent of SymPy: iterate z_{j+1} = z_j - M_j z_{j-L} with random matrices and compare."""
    rng = np.random.default_rng(7)
    for L in (1, 2, 4):
        M = {j: rng.normal(size=(4, 4)) for j in range(-L, 1)}
        z = {j: rng.normal(size=4) for j in range(-2 * L, -L + 1)}
        for j in range(-L, 1):
            z[j + 1] = z[j] - M[j] @ z[j - L]
        rhs = z[0] + sum(M[-i] @ z[-i - L] for i in range(1, L + 1))
        np.testing.assert_allclose(z[-L], rhs, rtol=1e-12, atol=1e-12)
        rec = (np.eye(4) - M[0]) @ z[0] - M[0] @ sum(M[-i] @ z[-i - L] for i in range(1, L + 1))
        np.testing.assert_allclose(z[1], rec, rtol=1e-12, atol=1e-12)


# --- the saturation corners -----------------------------------------------------------------------

def test_skipping_the_saturated_corners_misses_a_violation():
    """Fine unsaturated and at mid saturation, not where translation is cut: only a corner shows it."""
    M, at, ar = C.mixed_corner_case()
    skipped = [(1.0, 1.0), ((1 + at) / 2, (1 + ar) / 2)]
    assert C.saturation_q(M, 0, skipped) < 1 <= C.saturation_q(M, 0, C.corners(at, ar))
    f = C.corner_check(M, at, ar, checked=skipped)
    assert f.verdict == P.REFUTED and f.counterexample.points[0]["alpha_t"] == pytest.approx(at)
    assert C.corner_check(M, at, ar).verdict == P.PROVED
    # the row sum (norm form) peaks at the mixed corner only
    diagonal = [(1.0, 1.0), (at, ar)]
    assert C.saturation_rho(M, diagonal) < 1 <= C.saturation_rho(M, C.corners(at, ar))
    assert C.saturation_rho(M, [(at, 1.0)]) == C.saturation_rho(M, C.corners(at, ar))


def test_corners_bound_the_box_by_brute_force():
    """|I - M diag(alpha)| at random alphas in the box never exceeds its max over the four corners."""
    rng = np.random.default_rng(11)
    M = rng.normal(scale=0.8, size=(50, 5, 5))
    at_min, ar_min = 0.25, 0.4
    corner = np.max([np.abs(np.eye(5) - M * np.array([a, a, a, b, b])) for a, b in C.corners(at_min, ar_min)],
                    axis=0)
    for a, b in zip(rng.uniform(at_min, 1, 300), rng.uniform(ar_min, 1, 300), strict=True):
        assert np.all(np.abs(np.eye(5) - M * np.array([a, a, a, b, b])) <= corner + 1e-12)


# --- the window bound ------------------------------------------------------------------------------

def test_closed_loop_contracts_by_q_per_window():
    A, B = C._synthetic_box(2)
    q = float((A + 2 * B @ B).sum(axis=1).max())
    assert q < 1
    run = C.box_iteration(A, B, 2, ticks=200, seed=4)
    assert run["q"] == pytest.approx(q)
    assert run["tick_ratio"] <= 1 + 1e-12 and run["window_ratio"] <= 1 + 1e-12
    assert run["final_ratio"] <= q ** (200 // 5)


def test_triangle_certificate_rejects_a_false_inequality():
    """The nonnegative-coefficient certificate says no to |x| >= x + y (false for y > 0)."""
    x, y = sp.symbols("x y", nonnegative=True)
    assert C.nonnegative_polynomial(x + y - x, [x, y])
    assert not C.nonnegative_polynomial(sp.Abs(x) - x - y, [x, y])


def test_notebook_is_jupytext_percent():
    import jupytext

    nb = jupytext.read(REPO / "proofs" / "certificate.py", fmt="py:percent")
    kinds = [c.cell_type for c in nb.cells]
    assert "markdown" in kinds and kinds.count("code") >= 2

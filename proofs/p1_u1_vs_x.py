# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # P1: $u_1$ is strictly monotone in $X_w$ (paper Property 1, eqs. 8-10)
#
# Camera 1 has $R_{wc1} = R_x(\psi_1) B_1$ (THEORY §3), so for a world point $P'_w = (X_w, Y_w, Z_w)$
#
# $$X_{c1} = X_w - x_1,\quad Y_{c1} = \sin\psi_1 (Y_w - y_1) - \cos\psi_1 (Z_w - z_1),\quad
#   Z_{c1} = \cos\psi_1 (Y_w - y_1) + \sin\psi_1 (Z_w - z_1).$$
#
# $Z_{c1}$ does not contain $X_w$, so a move by $\Delta$ along $X_w$ changes only $X_{c1}$ and
#
# $$\Delta u_1 = u_1(P'_w + \Delta e_x) - u_1(P'_w) = \frac{a_x \Delta}{Z'_{c1}}\qquad\text{(paper eq. 9)}$$
#
# whose sign is that of $\Delta$ whenever $a_x > 0$ and $Z'_{c1} > 0$ (eq. 10). Below, SymPy derives
# the difference from the projection, the prover decides its sign from the factors and confirms it
# on sampled points, and the same prover is shown refuting two false variants.

# %%
from __future__ import annotations

import time

import sympy as sp

from bvs_theory.proofs.common import assemble, general_orientation, latex_block, show
from bvs_theory.prove import symbolic as S
from bvs_theory.prove.prover import ProofResult, combine, decide_identity, point_monotonicity

__all__ = ["ID", "prove"]

ID = "P1"
MODULE = "bvs_theory.proofs.p1_u1_vs_x"
CLAIM = "u1 strictly monotone in X_w, one direction (Zc1 > 0, a_x > 0)"
PAPER_EQUATION = "Property 1, eqs. 8-10"

# %% [markdown]
# ## The closed form and the paper's eq. 9


# %%
def closed_form() -> sp.Expr:
    """``Δu1(Δ X_w)`` (px) in THEORY's symbols."""
    return S.feature_difference("u1", "X")


# %% [markdown]
# ## The verdict, and what happens without the assumptions


# %%
def prove() -> ProofResult:
    """Derive ``Δu1(ΔX_w)``, decide its sign, and report (see the module text)."""
    t0 = time.perf_counter()
    delta = closed_form()
    depth = S.previous_depth("u1")
    f_eq9 = decide_identity("closed form = paper eq. 9, a_x Δ / Z'c1", delta, S.a_x * S.Delta / depth)
    f_main = point_monotonicity("u1", "X", claim=CLAIM)
    f_no_depth = point_monotonicity("u1", "X", drop=("Zc_prev", "Zc"),
                                    claim="the same without Zc1 > 0 (point may be behind camera 1)")
    f_no_ax = point_monotonicity("u1", "X", drop=("a",), claim="the same without a_x > 0")
    f_y = point_monotonicity("u1", "Y", claim="contrast (false claim): u1 monotone in Y_w for any pose")
    f_general, general_md, metrics = general_orientation("u1", "X")
    rate_y = sp.factor(sp.cancel(S.feature_difference("u1", "Y") / S.Delta))
    verdict, counterexample = combine(f_main)
    findings = (f_eq9, f_main, f_no_depth, f_no_ax, f_y, f_general)
    derivation = (
        "Symbols: $(X_w, Y_w, Z_w)$ is the previous point $P'_w$, the current one is $P'_w + \\Delta e_x$.\n\n"
        + latex_block("\\Delta u_1", delta.subs(S.depth_aliases("u1", "X")))
        + latex_block("Z'_{c1}", depth)
        + "The prover factors $\\Delta u_1/\\Delta$ and finds every factor's sign fixed by $a_x > 0$ and "
          "$Z'_{c1} > 0$: the sign is $+1$, so $u_1$ grows with $X_w$ for every tilt $\\psi_1$ and every "
          "camera position (the paper's eq. 10). Dropping either assumption the prover returns a "
          "counterexample, and it refutes the same claim for $Y_w$: there "
        + f"$\\Delta u_1/\\Delta = {sp.latex(rate_y.subs(S.depth_aliases('u1', 'Y')))}$, "
          "whose sign changes with $X_w - x_1$ (and $\\cos\\psi_1$).\n\n"
        + general_md
    )
    seconds = time.perf_counter() - t0
    assumptions = ("Z'c1 > 0 and Zc1 > 0 (point in front of camera 1 before and after)", "a_x > 0",
                   "ideal bi-axial camera 1 (R_wc1 = Rx(psi1) B1); misalignment treated separately")
    report = assemble(id=ID, title="u1 is strictly monotone in X_w", claim=CLAIM, paper_equation=PAPER_EQUATION,
                      verdict=verdict, condition=None, assumptions=assumptions, derivation=derivation,
                      findings=findings, metrics=metrics, seconds=seconds, module=MODULE,
                      counterexample=counterexample)
    return ProofResult(id=ID, claim=CLAIM, paper_equation=PAPER_EQUATION, assumptions=assumptions,
                       closed_form=f"\\Delta u_1 = {sp.latex(delta)}", verdict=verdict, condition=None,
                       counterexample=counterexample, seconds=seconds, report=report, delta=sp.srepr(delta),
                       findings=findings, metrics=tuple(metrics))


# %%
if __name__ == "__main__":
    show(prove())  # the report: Markdown in a notebook, text in a terminal

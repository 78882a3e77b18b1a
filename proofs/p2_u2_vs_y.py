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
# # P2: $u_2$ is strictly monotone in $Y_w$ (paper Property 2, eqs. 11-13)
#
# Camera 2 has $R_{wc2} = R_y(\psi_2) B_2$ (THEORY §3): its $x$ axis is world $-y$, so
#
# $$X_{c2} = -(Y_w - y_2),\quad Y_{c2} = -\sin\psi_2 (X_w - x_2) - \cos\psi_2 (Z_w - z_2),\quad
#   Z_{c2} = \cos\psi_2 (X_w - x_2) - \sin\psi_2 (Z_w - z_2).$$
#
# $Z_{c2}$ does not contain $Y_w$, so a move by $\Delta$ along $Y_w$ gives
#
# $$\Delta u_2 = -\frac{a_x \Delta}{Z'_{c2}}\qquad\text{(paper eq. 12, with THEORY's axes)}$$
#
# The minus sign is a matter of axes (camera 2's $u$ grows towards world $-y$); the paper's
# claim is only that the sign is fixed (eq. 13): $u_2$ *decreases* as $Y_w$ grows.

# %%
from __future__ import annotations

import time

import sympy as sp

from bvs_theory.proofs.common import assemble, general_orientation, latex_block, show
from bvs_theory.prove import symbolic as S
from bvs_theory.prove.prover import ProofResult, combine, decide_identity, point_monotonicity

__all__ = ["ID", "prove"]

ID = "P2"
MODULE = "bvs_theory.proofs.p2_u2_vs_y"
CLAIM = "u2 strictly monotone in Y_w, one direction (Zc2 > 0, a_x > 0)"
PAPER_EQUATION = "Property 2, eqs. 11-13"


# %%
def closed_form() -> sp.Expr:
    """``Δu2(Δ Y_w)`` (px) in THEORY's symbols."""
    return S.feature_difference("u2", "Y")


# %%
def prove() -> ProofResult:
    """Derive ``Δu2(ΔY_w)``, decide its sign, and report."""
    t0 = time.perf_counter()
    delta = closed_form()
    depth = S.previous_depth("u2")
    f_eq12 = decide_identity("closed form = paper eq. 12 (THEORY axes), -a_x Δ / Z'c2", delta,
                             -S.a_x * S.Delta / depth)
    f_main = point_monotonicity("u2", "Y", claim=CLAIM)
    f_sign = point_monotonicity("u2", "Y", expected_sign=+1,
                                claim="u2 increasing in Y_w (eq. 12 with the opposite sign)")
    f_no_depth = point_monotonicity("u2", "Y", drop=("Zc_prev", "Zc"),
                                    claim="the same without Zc2 > 0 (point may be behind camera 2)")
    f_x = point_monotonicity("u2", "X", claim="contrast (false claim): u2 monotone in X_w for any pose")
    f_general, general_md, metrics = general_orientation("u2", "Y")
    verdict, counterexample = combine(f_main)
    rate_x = sp.factor(sp.cancel(S.feature_difference("u2", "X") / S.Delta))
    findings = (f_eq12, f_main, f_sign, f_no_depth, f_x, f_general)
    direction = {-1: "decreasing", 1: "increasing"}.get(f_main.sign, "not of one direction")
    derivation = (
        "Symbols: $(X_w, Y_w, Z_w)$ is the previous point $P'_w$, the current one is $P'_w + \\Delta e_y$.\n\n"
        + latex_block("\\Delta u_2", delta.subs(S.depth_aliases("u2", "Y")))
        + latex_block("Z'_{c2}", depth)
        + f"The prover finds the sign of $\\Delta u_2/\\Delta$ fixed by $a_x > 0$, $Z'_{{c2}} > 0$: "
          f"$u_2$ is {direction} in $Y_w$ for every tilt $\\psi_2$ and camera position. Without $Z_{{c2}} > 0$ "
          "it is refuted, and for $X_w$ (a false claim) "
        + f"$\\Delta u_2/\\Delta = {sp.latex(rate_x.subs(S.depth_aliases('u2', 'X')))}$ changes sign with "
          "$Y_w - y_2$ and $\\cos\\psi_2$.\n\n"
        + general_md
    )
    seconds = time.perf_counter() - t0
    assumptions = ("Z'c2 > 0 and Zc2 > 0 (point in front of camera 2 before and after)", "a_x > 0",
                   "ideal bi-axial camera 2 (R_wc2 = Ry(psi2) B2); misalignment treated separately")
    report = assemble(id=ID, title="u2 is strictly monotone in Y_w", claim=CLAIM, paper_equation=PAPER_EQUATION,
                      verdict=verdict, condition=None, assumptions=assumptions, derivation=derivation,
                      findings=findings, metrics=metrics, seconds=seconds, module=MODULE,
                      counterexample=counterexample)
    return ProofResult(id=ID, claim=CLAIM, paper_equation=PAPER_EQUATION, assumptions=assumptions,
                       closed_form=f"\\Delta u_2 = {sp.latex(delta)}", verdict=verdict, condition=None,
                       counterexample=counterexample, seconds=seconds, report=report, delta=sp.srepr(delta),
                       findings=findings, metrics=tuple(metrics))


# %%
if __name__ == "__main__":
    show(prove())  # the report: Markdown in a notebook, text in a terminal

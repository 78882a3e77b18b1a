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
# Camera 1 has $R_{wc1} = R_x(\psi_1) B_1$ (docs/theory/cameras.md), so for a world point $P'_w = (X_w, Y_w, Z_w)$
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

from bvs_theory.proofs.common import axis_monotonicity, show
from bvs_theory.prove import symbolic as S
from bvs_theory.prove.prover import ProofResult, point_monotonicity

__all__ = ["ID", "prove"]

ID = "P1"
MODULE = "bvs_theory.proofs.p1_u1_vs_x"
CLAIM = "u1 strictly monotone in X_w, one direction (Zc1 > 0, a_x > 0)"
PAPER_EQUATION = "Property 1, eqs. 8-10"

# %% [markdown]
# ## The closed form and the paper's eq. 9, the verdict, and what happens without the assumptions


# %%
def prove() -> ProofResult:
    """Derive ``Δu1(ΔX_w)``, decide its sign, and report (see the module text)."""
    t0 = time.perf_counter()
    a = axis_monotonicity("u1", "X", "Y", claim=CLAIM, paper_form="paper eq. 9, a_x Δ / Z'c1", paper_gain=S.a_x)
    f_no_ax = point_monotonicity("u1", "X", drop=("a",), claim="the same without a_x > 0")
    derivation = (
        a.derivation
        + "The prover factors $\\Delta u_1/\\Delta$ and finds every factor's sign fixed by $a_x > 0$ and "
          "$Z'_{c1} > 0$: the sign is $+1$, so $u_1$ grows with $X_w$ for every tilt $\\psi_1$ and every "
          "camera position (the paper's eq. 10). Dropping either assumption the prover returns a "
          "counterexample, and it refutes the same claim for $Y_w$: there "
        + f"$\\Delta u_1/\\Delta = {sp.latex(a.contrast_rate)}$, "
          "whose sign changes with $X_w - x_1$ (and $\\cos\\psi_1$).\n\n"
        + a.general_md
    )
    return a.conclude(id=ID, title="u1 is strictly monotone in X_w", paper_equation=PAPER_EQUATION, module=MODULE,
                      started=t0, derivation=derivation,
                      findings=(a.identity, a.main, a.no_depth, f_no_ax, a.contrast, a.general))


# %%
if __name__ == "__main__":
    show(prove())  # the report: Markdown in a notebook, text in a terminal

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
# Camera 2 has $R_{wc2} = R_y(\psi_2) B_2$ (docs/theory/cameras.md): its $x$ axis is world $-y$, so
#
# $$X_{c2} = -(Y_w - y_2),\quad Y_{c2} = -\sin\psi_2 (X_w - x_2) - \cos\psi_2 (Z_w - z_2),\quad
#   Z_{c2} = \cos\psi_2 (X_w - x_2) - \sin\psi_2 (Z_w - z_2).$$
#
# $Z_{c2}$ does not contain $Y_w$, so a move by $\Delta$ along $Y_w$ gives
#
# $$\Delta u_2 = -\frac{a_x \Delta}{Z'_{c2}}\qquad\text{(paper eq. 12, with this project's axes)}$$
#
# The minus sign is a matter of axes (camera 2's $u$ grows towards world $-y$); the paper's
# claim is only that the sign is fixed (eq. 13): $u_2$ *decreases* as $Y_w$ grows.

# %%
from __future__ import annotations

import time

import sympy as sp

from bvs_theory.proofs.common import axis_monotonicity, show
from bvs_theory.prove import symbolic as S
from bvs_theory.prove.prover import ProofResult, point_monotonicity

__all__ = ["ID", "prove"]

ID = "P2"
MODULE = "bvs_theory.proofs.p2_u2_vs_y"
CLAIM = "u2 strictly monotone in Y_w, one direction (Zc2 > 0, a_x > 0)"
PAPER_EQUATION = "Property 2, eqs. 11-13"


# %%
def prove() -> ProofResult:
    """Derive ``Δu2(ΔY_w)``, decide its sign, and report."""
    t0 = time.perf_counter()
    a = axis_monotonicity("u2", "Y", "X", claim=CLAIM, paper_form="paper eq. 12 (this project's axes), -a_x Δ / Z'c2",
                          paper_gain=-S.a_x)
    f_sign = point_monotonicity("u2", "Y", expected_sign=+1,
                                claim="u2 increasing in Y_w (eq. 12 with the opposite sign)")
    direction = {-1: "decreasing", 1: "increasing"}.get(a.main.sign, "not of one direction")
    derivation = (
        a.derivation
        + f"The prover finds the sign of $\\Delta u_2/\\Delta$ fixed by $a_x > 0$, $Z'_{{c2}} > 0$: "
          f"$u_2$ is {direction} in $Y_w$ for every tilt $\\psi_2$ and camera position. Without $Z_{{c2}} > 0$ "
          "it is refuted, and for $X_w$ (a false claim) "
        + f"$\\Delta u_2/\\Delta = {sp.latex(a.contrast_rate)}$ changes sign with "
          "$Y_w - y_2$ and $\\cos\\psi_2$.\n\n"
        + a.general_md
    )
    return a.conclude(id=ID, title="u2 is strictly monotone in Y_w", paper_equation=PAPER_EQUATION, module=MODULE,
                      started=t0, derivation=derivation,
                      findings=(a.identity, a.main, f_sign, a.no_depth, a.contrast, a.general))


# %%
if __name__ == "__main__":
    show(prove())  # the report: Markdown in a notebook, text in a terminal

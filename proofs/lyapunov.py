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
# # The Lyapunov step (paper eqs. 27-34, reconstructed in docs/theory/laws.md)
#
# Dynamics $M\ddot q + C\dot q + g = \tau$ (27), controller $\tau = g - K_d\dot q - J_5^T K_p S e$ (28),
# energy $V = \tfrac12\dot q^T M\dot q + \tfrac12 e^T S K_p S e$ (29), $\dot M - 2C$ skew (33). Sign
# conventions: $e = s_5 - s_5^*$ (features minus their desired values), $S = \operatorname{diag}(\pm 1)$,
# $K_p = \operatorname{diag}(k_i) > 0$, $K_d = K_d^T > 0$, and the feature rates are
# $\dot e = J_s J_5\dot q$ with $J_s = \partial s_5/\partial x_5$ the image Jacobian with respect to the
# Cartesian rates $x_5 = (X, Y, Z, \text{rot}X, \text{rot}Z)$ and $J_5$ the geometric Jacobian rows
# mapping $\dot q$ to them. Multiplying the closed loop by $\dot q^T$ and using (33):
#
# $$\dot V = -\dot q^T K_d\dot q + e^T S K_p (S J_s - I) J_5\dot q.$$
#
# The paper's (34) $\dot V = -\dot q^T K_d\dot q$ drops the second term: it needs $S J_s = I$, features
# moving one for one (same units!) with their axes. Below, the identity is proved for a generic arm
# (3 joints, 2 features, every matrix symbolic), the dropped term is shown not to vanish, the repaired
# energy functions are given and proved, and a numeric counterexample with the real image Jacobian
# at the paper's initial pose has $\dot V > 0$.

# %%
from __future__ import annotations

import time
from dataclasses import replace
from functools import lru_cache

import numpy as np
import sympy as sp
from numpy.typing import ArrayLike, NDArray

from bvs_theory.core.geometry import pose_mm_deg_to_position_rotation
from bvs_theory.proofs.common import PAPER_P2_OFFSET_M, PAPER_POSES_MM_DEG, conclude, latex_block, show
from bvs_theory.prove import symbolic as S
from bvs_theory.prove.prover import (
    CONDITIONAL,
    PROVED,
    REFUTED,
    Counterexample,
    Domain,
    Finding,
    ProofResult,
    combine,
    decide_identity,
)
from bvs_theory.vision.features import feature_error5, features_of_pose, image_jacobian5

__all__ = ["ID", "prove", "lyapunov_vdot_terms", "generic_system"]

ID = "lyapunov"
MODULE = "bvs_theory.proofs.lyapunov"
CLAIM = "Vdot = -qdot^T Kd qdot <= 0 along (27)-(28) for V of (29): global asymptotic stability"
PAPER_EQUATION = "eqs. 27-34"
CONDITION = ("S Js = I (paper's V); Js = S D, D constant (weighted V); or each e_i depending on x_i only "
             "(integral V). The real Js meets none of them")


# %%
def lyapunov_vdot_terms(M: ArrayLike, Mdot: ArrayLike, C: ArrayLike, Kd: ArrayLike, Kp: ArrayLike, S: ArrayLike,
                        Js: ArrayLike, J5: ArrayLike, q_dot: ArrayLike, e: ArrayLike
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The terms of ``dV/dt`` for ``V = ½ q̇ᵀ M q̇ + ½ eᵀ S Kp S e`` along (27)-(28).

    Parameters
    ----------
    M, Mdot, C, Kd : array_like, shape (..., n, n)
        Inertia, its time derivative, Coriolis matrix, damping gain (joint units).
    Kp, S : array_like, shape (..., m, m)
        Stiffness gain and direction matrix ``diag(±1)``.
    Js : array_like, shape (..., m, m)
        Image Jacobian ``∂s5/∂x5`` (feature units per Cartesian unit, e.g. px/m, deg/rad).
    J5 : array_like, shape (..., m, n)
        Rows of the tool Jacobian mapping ``q̇`` to ``ẋ5``.
    q_dot : array_like, shape (..., n)
    e : array_like, shape (..., m)
        Feature error in the units of ``Js``'s rows.

    Returns
    -------
    paper : ndarray, shape (...)
        ``-q̇ᵀ Kd q̇`` (the paper's eq. 34).
    dropped : ndarray, shape (...)
        ``eᵀ S Kp (S Js - I) J5 q̇``.
    total : ndarray, shape (...)
        The exact ``V̇ = paper + dropped + q̇ᵀ(½ Ṁ - C) q̇`` (the last term is 0 when (33) holds).
        ``M`` only enters through ``Mdot``; it is checked for shape.
    """
    M, Md, C, Kd = (np.asarray(a, dtype=float) for a in (M, Mdot, C, Kd))
    Kp, Sm, Js, J5 = (np.asarray(a, dtype=float) for a in (Kp, S, Js, J5))
    qd, e = np.asarray(q_dot, dtype=float), np.asarray(e, dtype=float)
    n, m = qd.shape[-1], e.shape[-1]
    for name, a, shape in (("M", M, (n, n)), ("Mdot", Md, (n, n)), ("C", C, (n, n)), ("Kd", Kd, (n, n)),
                           ("Kp", Kp, (m, m)), ("S", Sm, (m, m)), ("Js", Js, (m, m)), ("J5", J5, (m, n))):
        if a.shape[-2:] != shape:
            raise ValueError(f"{name} must have shape (..., {shape[0]}, {shape[1]}), got {a.shape}")
    quad = lambda A, x, y: np.einsum("...i,...ij,...j->...", x, A, y)  # noqa: E731
    paper = -quad(Kd, qd, qd)
    A = Sm @ Kp @ (Sm @ Js - np.eye(m)) @ J5
    dropped = quad(A, e, qd)
    total = paper + dropped + quad(0.5 * Md - C, qd, qd)
    return paper, dropped, total


# %% [markdown]
# ## The generic arm


# %%
def _mat(name: str, rows: int, cols: int, symmetric: bool = False) -> sp.Matrix:
    def entry(i: int, j: int) -> sp.Symbol:
        a, b = (min(i, j), max(i, j)) if symmetric else (i, j)
        return sp.Symbol(f"{name}_{{{a + 1}{b + 1}}}", real=True)
    return sp.Matrix(rows, cols, entry)


@lru_cache(maxsize=1)
def generic_system(n: int = 3, m: int = 2) -> dict[str, sp.Matrix]:
    """Symbolic matrices of a generic n-joint arm with m features; ``Mdot = C + Cᵀ`` encodes (33)."""
    C = _mat("c", n, n)
    sig = sp.symbols(f"sigma_1:{m + 1}", real=True)
    return {
        "qd": sp.Matrix(sp.symbols(f"qdot_1:{n + 1}", real=True)),
        "e": sp.Matrix(sp.symbols(f"e_1:{m + 1}", real=True)),
        "M": _mat("m", n, n, True), "C": C, "Mdot": C + C.T, "Kd": _mat("d", n, n, True),
        "Kp": sp.diag(*sp.symbols(f"k_1:{m + 1}", positive=True)), "S": sp.diag(*sig),
        "Js": _mat("j", m, m), "J5": _mat("J", m, n), "g": sp.Matrix(sp.symbols(f"g_1:{n + 1}", real=True)),
    }


def _vdot(sys: dict[str, sp.Matrix], weight: sp.Matrix | None = None, e_dot: sp.Matrix | None = None) -> sp.Expr:
    """``V̇`` with ``V = ½q̇ᵀMq̇ + ½eᵀ W e`` (``W = S Kp S`` by default) along (27)-(28)."""
    qd, e, Kp, Sm = sys["qd"], sys["e"], sys["Kp"], sys["S"]
    tau = sys["g"] - sys["Kd"] * qd - sys["J5"].T * Kp * Sm * e
    M_qdd = tau - sys["C"] * qd - sys["g"]  # from (27)
    W = Sm * Kp * Sm if weight is None else weight
    e_dot = sys["Js"] * sys["J5"] * qd if e_dot is None else e_dot
    v = (qd.T * M_qdd + qd.T * sys["Mdot"] * qd / 2 + e.T * W * e_dot)[0, 0]
    return _unit_signs(sp.expand(v), sys)


def _unit_signs(expr: sp.Expr, sys: dict[str, sp.Matrix]) -> sp.Expr:
    """Use ``σ_i² = 1`` (S = diag(±1))."""
    for i in range(sys["S"].shape[0]):
        s = sys["S"][i, i]
        expr = sp.expand(expr.subs({s**2: 1, s**3: s}))
    return expr


def _integral_v(sys: dict[str, sp.Matrix]) -> Finding:
    """Decoupled monotone features: ``V = ½q̇ᵀMq̇ + Σ k_i σ_i ∫_{x_i*}^{x_i} (f_i(ξ) - f_i(x_i*)) dξ``."""
    t, xi = sp.symbols("t xi", real=True)
    m = sys["e"].shape[0]
    xs = [sp.Function(f"x_{i + 1}")(t) for i in range(m)]
    fs = [sp.Function(f"f_{i + 1}") for i in range(m)]
    xstar = sp.symbols(f"x^*_1:{m + 1}", real=True)
    potential = sum(sys["Kp"][i, i] * sys["S"][i, i] * sp.Integral(fs[i](xi) - fs[i](xstar[i]), (xi, xstar[i], xs[i]))
                    for i in range(m))
    x_dot = sys["J5"] * sys["qd"]
    dP = sp.diff(potential, t).doit().subs({sp.Derivative(xs[i], t): x_dot[i] for i in range(m)})
    e_of_x = {sys["e"][i]: fs[i](xs[i]) - fs[i](xstar[i]) for i in range(m)}
    kinetic = _vdot(sys, weight=sp.zeros(m, m))  # V̇ of ½q̇ᵀMq̇ alone, including the controller's e term
    lhs = sp.expand(kinetic.subs(e_of_x) + dP)
    rhs = -(sys["qd"].T * sys["Kd"] * sys["qd"])[0, 0]
    f = decide_identity("integral V: Vdot = -qdot^T Kd qdot when e_i = f_i(x_i) - f_i(x_i*) (decoupled)", lhs, rhs)
    return replace(f, verdict=CONDITIONAL if f.verdict == PROVED else f.verdict,
                   condition=("e_i = f_i(x_i) - f_i(x_i^*)",))


# %% [markdown]
# ## A counterexample with the real image Jacobian


# %%
def paper_counterexample(speed: float = 0.01) -> tuple[Counterexample, list[tuple[str, float]]]:
    """``V̇ > 0`` at the paper's simulated initial pose (paper cameras, ``J5 = I``, ``M = I``, ``Kd = Kp = I``).

    ``q̇`` has norm ``speed`` (m/s, rad/s) along ``(S Kp (S Js - I) J5)ᵀ e``; also reported: the same
    terms for ``q̇`` along the DP controller's own direction ``-S e``.
    """
    rig = S.rig_from_values({})
    init, goal = PAPER_POSES_MM_DEG["simulation initial"], PAPER_POSES_MM_DEG["simulation desired"]
    p, R = pose_mm_deg_to_position_rotation(np.array(init))
    Js = image_jacobian5(rig, p, R, PAPER_P2_OFFSET_M)[0]
    e = feature_error5(features_of_pose(rig, np.array(init), PAPER_P2_OFFSET_M).s,
                       features_of_pose(rig, np.array(goal), PAPER_P2_OFFSET_M).s)[0]
    Js = Js.copy()
    Js[3:] = np.radians(Js[3:])  # angle rows in rad/m, rad/rad; e's angles in rad to match
    e = e.copy()
    e[3:] = np.radians(e[3:])
    Sm = np.diag(np.sign(np.diag(Js)))
    eye, z = np.eye(5), np.zeros((5, 5))
    w = (Sm @ (Sm @ Js - eye)).T @ e
    qd = speed * w / np.linalg.norm(w)
    paper, dropped, total = lyapunov_vdot_terms(eye, z, z, eye, eye, Sm, Js, eye, qd, e)
    qd_dp = -speed * (Sm @ e) / np.linalg.norm(Sm @ e)
    _, dropped_dp, total_dp = lyapunov_vdot_terms(eye, z, z, eye, eye, Sm, Js, eye, qd_dp, e)
    text = (f"paper cameras, simulated initial pose, J5 = M = Kd = Kp = I, |qdot| = {speed} along the worst "
            f"direction: Vdot = {float(total):+.4g} > 0 although -qdot^T Kd qdot = {float(paper):+.4g}")
    ce = Counterexample(text, ({"speed": speed},), (float(total),))
    metrics = [("worst direction: -qdot^T Kd qdot", float(paper)), ("worst direction: dropped term", float(dropped)),
               ("worst direction: Vdot", float(total)), ("DP direction -S e: dropped term", float(dropped_dp)),
               ("DP direction -S e: Vdot", float(total_dp)),
               ("||S Js - I|| (Frobenius) at the paper's initial pose", float(np.linalg.norm(Sm @ Js - eye)))]
    return ce, metrics


def _symmetry_finding() -> Finding:
    """Is ``Kp S Js`` symmetric for the real translation block (needed for any potential-type V)?"""
    rows = [S.feature(f) for f in ("u1", "u2", "v1")]
    J = sp.Matrix([[sp.diff(r, v) for v in (S.X_w, S.Y_w, S.Z_w)] for r in rows])
    ks = sp.symbols("k_1:4", positive=True)
    A = sp.diag(*ks) * sp.diag(1, -1, -1) * J
    dom = Domain(tuple((s, -3.0, 3.0) for s in (S.X_w, S.Y_w, S.Z_w, S.x_1, S.y_1, S.z_1, S.x_2, S.y_2, S.z_2))
                 + tuple((k, 0.1, 2.0) for k in ks),
                 tuple((s, v) for s, v in S.PAPER_VALUES.items() if s in (S.a_x, S.a_y, S.psi_1, S.psi_2)))
    return decide_identity("Kp S Js symmetric (u1,u2,v1 x X,Y,Z; paper tilts): entry (u1, Z) = entry (v1, X)",
                           A[0, 2], A[2, 0], domain=dom)


# %%
def prove() -> ProofResult:
    """Derive ``V̇`` for a generic arm, name the dropped term, and give energy functions that work."""
    t0 = time.perf_counter()
    sys = generic_system()
    qd, e, Kp, Sm, Js, J5 = (sys[k] for k in ("qd", "e", "Kp", "S", "Js", "J5"))
    m = e.shape[0]
    vdot = _vdot(sys)
    paper = -(qd.T * sys["Kd"] * qd)[0, 0]
    dropped = _unit_signs(sp.expand((e.T * Sm * Kp * (Sm * Js - sp.eye(m)) * J5 * qd)[0, 0]), sys)
    Kd = sys["Kd"]
    fixed = {**{s: 1.0 for s in Sm.diagonal()}, **{s: 1.0 for s in Kd.diagonal()},  # S = I, Kd = I
             **{Kd[i, j]: 0.0 for i in range(Kd.shape[0]) for j in range(Kd.shape[1]) if i != j}}
    dom = Domain(tuple((s, 0.1, 2.0) if s in Kp.diagonal() else (s, -1.0, 1.0)
                       for s in sorted(vdot.free_symbols - set(fixed), key=sp.default_sort_key)),
                 tuple(fixed.items()))
    f_identity = decide_identity("Vdot = -qdot^T Kd qdot + e^T S Kp (S Js - I) J5 qdot (generic arm)", vdot,
                                 paper + dropped)
    f_paper = decide_identity(CLAIM + " (eq. 34)", vdot, paper, domain=dom)
    js_is_s = {Js[i, j]: Sm[i, j] for i in range(m) for j in range(m)}
    f_decoupled = decide_identity("paper's V when S Js = I", vdot, paper, substitute=js_is_s)
    d = sp.symbols(f"delta_1:{m + 1}", positive=True)
    D = sp.diag(*d)
    f_weighted = decide_identity("weighted V = 1/2 qdot^T M qdot + 1/2 e^T S Kp D^-1 S e, Js = S D (D const)",
                                 _vdot(sys, weight=Sm * Kp * D.inv() * Sm, e_dot=Sm * D * J5 * qd), paper)
    f_weighted = replace(f_weighted, condition=("J_s = S D",),
                         verdict=CONDITIONAL if f_weighted.verdict == PROVED else f_weighted.verdict)
    f_integral = _integral_v(sys)
    f_sym = _symmetry_finding()
    ce, metrics = paper_counterexample()
    f_numeric = Finding(claim="Vdot <= 0 with the real image Jacobian (paper cameras, initial pose)",
                        verdict=REFUTED if ce.values[0] > 0 else "inconclusive", expression="\\dot V",
                        counterexample=ce, samples=1)
    findings = (f_identity, f_paper, f_decoupled, f_weighted, f_integral, f_sym, f_numeric)
    verdict, _ = combine(f_paper, [f_decoupled, f_weighted, f_integral])
    counterexample = ce  # the real image Jacobian: Vdot > 0 (finding 2 has a generic-symbol one too)
    derivation = (
        "Generic arm: $n = 3$ joints, $m = 2$ features, $M = M^T$, $C$ arbitrary with $\\dot M = C + C^T$ "
        "(property 33), $K_d = K_d^T$, $K_p = \\operatorname{diag}(k_i)$, $S = \\operatorname{diag}(\\sigma_i)$ with "
        "$\\sigma_i^2 = 1$, $J_s$ ($2\\times 2$) and $J_5$ ($2\\times 3$) arbitrary. $M\\ddot q$ is replaced by "
        "$\\tau - C\\dot q - g$ (no inverse needed). SymPy expands\n\n"
        + latex_block("\\dot V", "\\dot q^T M\\ddot q + \\tfrac12\\dot q^T\\dot M\\dot q"
                                 " + e^T S K_p S\\,J_s J_5\\dot q")
        + "and proves it equal to $-\\dot q^T K_d\\dot q + e^T S K_p (S J_s - I) J_5\\dot q$. The dropped term, "
          "expanded, is\n\n"
        + latex_block("e^T S K_p (S J_s - I) J_5 \\dot q", dropped)
        + "It is linear in $\\dot q$, so for small $\\dot q$ along $(S K_p(SJ_s - I)J_5)^T e$ it beats the "
          "quadratic $-\\dot q^T K_d\\dot q$: $\\dot V > 0$ is possible whenever $S J_s \\neq I$, and $V$ is not a "
          "Lyapunov function. Note $S J_s = I$ also fixes units: $J_s$ is in px/m, $I$ is dimensionless.\n\n"
          "**What works.** (i) $S J_s = I$: the term vanishes (proved). (ii) $J_s = S D$, $D$ constant diagonal "
          "positive: $V = \\tfrac12\\dot q^T M\\dot q + \\tfrac12 e^T S K_p D^{-1} S e$ gives $\\dot V = -\\dot q^T K_d"
          "\\dot q$ (proved). (iii) Decoupled monotone features $e_i = f_i(x_i) - f_i(x_i^*)$ with "
          "$\\sigma_i f_i' > 0$:\n\n"
        + latex_block("V", "\\tfrac12\\dot q^T M\\dot q + \\sum_i k_i \\sigma_i\\int_{x_i^*}^{x_i}"
                           "\\big(f_i(\\xi) - f_i(x_i^*)\\big)\\,d\\xi")
        + "is positive definite (the integrand has the sign of $\\xi - x_i^*$) and $\\dot V = -\\dot q^T K_d\\dot q$ "
          "(proved, Leibniz rule). For a coupled map a potential with $\\nabla P = K_p S e$ exists only if "
          "$K_p S J_s$ is symmetric; for the paper's cameras it is not: $\\partial v_1/\\partial X_w \\equiv 0$ while "
          "$\\partial u_1/\\partial Z_w = -a_x\\sin\\psi_1 (X_w - x_1)/Z_{c1}^2$ (refuted below), and the position "
          "rows do not depend on rotations while $\\theta_i$ depend on translations. LaSalle then needs $J_5$ of "
          "full row rank (non-singular arm) and the features visible, which the paper assumes.\n"
    )
    assumptions = ("M = M^T > 0, Mdot - 2C skew (33)", "Kd = Kd^T > 0, Kp = diag(k_i) > 0, S = diag(+-1)",
                   "edot = Js J5 qdot (features are a function of the tool pose)")
    return conclude(id=ID, title="the Lyapunov step", claim=CLAIM, paper_equation=PAPER_EQUATION, module=MODULE,
                    started=t0, verdict=verdict, assumptions=assumptions,
                    closed_form="\\dot V = -\\dot q^T K_d\\dot q + e^T S K_p (S J_s - I) J_5\\dot q",
                    derivation=derivation, findings=findings, metrics=metrics,
                    condition=CONDITION if verdict == CONDITIONAL else None, stated_condition=CONDITION,
                    counterexample=counterexample)


# %%
if __name__ == "__main__":
    show(prove())  # the report: Markdown in a notebook, text in a terminal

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
# # The certificate theorem: where the Cartesian-level DP law provably converges (docs/theory/certificate.md)
#
# Setting (docs/theory/certificate.md): the law $\Delta x_k = -T K S e_{k-L}$ (eq. 25) per control tick, $L$ the age
# in ticks of the error it uses, ideal execution. In the weighted error $z = D e$ the mean value
# theorem along each step's path gives $z_{k+1} = z_k - \bar M_k z_{k-L}$, $\bar M_k$ the average of
# $M(y) = T D J_s(y) K S D^{-1}$ over the path of step $k$. Over $\Omega_c$ (the goal's connected
# component of $\{\|D e\|_\infty \le c\}$), $A$ and $B$ are the elementwise suprema of $|I - M|$ and
# $|M|$, $\rho = \sup\|I - M\|_\infty$, $\mu = \sup\|M\|_\infty$.
#
# **Theorem.** If $q = \|A + L B B\|_\infty < 1$ (or $q = \rho + L\mu^2 < 1$), every start at rest in
# $\Omega_c$ stays in $\Omega_c$ and the maximum of $\|z\|_\infty$ over $2L+1$ consecutive ticks falls by
# the factor $q$.
#
# Below: (1) the delay identity and the recursion, in the free (noncommutative) algebra for
# $L = 0..4$ and by telescoping for symbolic $L$; (2) the elementwise and convexity bounds on an
# average (the triangle inequality, every sign case, with nonnegative-coefficient certificates);
# (3) the window bound and the first-exit argument; (4) the saturation corners; (5) the ultimate
# bound under bounded measurement error; (6) numeric cross-checks and the certificate of the
# shipped experiment config, verified (interval arithmetic) and sampled.

# %%
from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np
import sympy as sp
from numpy.typing import ArrayLike, NDArray

from bvs_theory.proofs.common import conclude, latex_block, show
from bvs_theory.prove.prover import (
    CONDITIONAL,
    INCONCLUSIVE,
    PROVED,
    REFUTED,
    Counterexample,
    Domain,
    Finding,
    ProofResult,
    combine,
    decide_identity,
    decide_sign,
)

if TYPE_CHECKING:
    from bvs_theory.certificates.contraction import Certificate

__all__ = ["ID", "prove", "law_step", "noisy_step", "trajectory", "delay_rhs", "recursion_rhs",
           "noisy_recursion_rhs", "delay_identity", "recursion_identity", "delay_identity_symbolic_L",
           "nonnegative_polynomial", "triangle_inequality", "saturation_q", "saturation_rho", "corners",
           "corner_check", "mixed_corner_case",
           "box_iteration", "experiment_certificates"]

ID = "certificate"
MODULE = "bvs_theory.proofs.certificate"
CLAIM = ("every start at rest in Omega_c converges under the Cartesian-level DP law: the window maximum of "
         "||D e||inf falls by q = ||A + L B B||inf (or rho + L mu^2) per 2L+1 ticks")
PAPER_EQUATION = "eq. 25; docs/theory/certificate.md"
CONDITION = ("Omega_c (the goal's connected component of {||D e||inf <= c}) compact and inside the interior of "
             "the set where both markers are seen in both images with the margin; c < 180 d_theta for both angle "
             "weights (wrapped angle errors continuous on it); ideal execution at the Cartesian level (each "
             "commanded step, scaled by the saturation, executed exactly; no noise, no joint limits); start at "
             "rest in Omega_c; q = ||A + L B B||inf < 1 (or rho + L mu^2 < 1), A and B the elementwise suprema of "
             "|I - M diag(alpha)| and |M| over Omega_c and the four saturation corners")
#: Largest concrete latency the free-algebra identities are expanded for.
MAX_L = 4

# %% [markdown]
# ## 1. The delay identity and the recursion
#
# With $z_{j+1} - z_j = -\bar M_j z_{j-L}$ for every $j$, the telescoping sum
# $z_k - z_{k-L} = \sum_{j=k-L}^{k-1} (z_{j+1} - z_j)$ gives
# $z_{k-L} = z_k + \sum_{i=1}^{L} \bar M_{k-i} z_{k-i-L}$ ($j = k - i$), and substituting it in
# $z_{k+1} = z_k - \bar M_k z_{k-L}$ gives
# $z_{k+1} = (I - \bar M_k) z_k - \bar M_k \sum_{i=1}^{L} \bar M_{k-i} z_{k-i-L}$.
# A start at rest has $z_j = z_0$ for $j \le 0$: the same identities hold with $\bar M_j = 0$ for
# $j < 0$ (no motion before the start), and $0 \le B$.
#
# Checked twice: (a) for $L = 0, \dots, 4$ in the free algebra (noncommutative symbols: the proof uses
# only associativity and distributivity, so it holds for matrices of any size), the trajectory is
# expanded from its free history $z_{k-2L}, \dots, z_{k-L}$ and both sides are compared; (b) for a
# symbolic $L$, SymPy sums the telescoping series and re-indexes the sum.


# %%
def _z(j: int) -> sp.Symbol:
    return sp.Symbol("z_{k}" if j == 0 else f"z_{{k{j:+d}}}", commutative=False)


def _m(j: int) -> sp.Symbol:
    return sp.Symbol("\\bar M_{k}" if j == 0 else f"\\bar M_{{k{j:+d}}}", commutative=False)


def _nu(j: int) -> sp.Symbol:
    return sp.Symbol("\\nu_{k}" if j == 0 else f"\\nu_{{k{j:+d}}}", commutative=False)


#: ``step(z, j, L)``: ``z_{j+1}`` from the trajectory so far (``z`` keyed by tick relative to k).
Step = Callable[[dict[int, sp.Expr], int, int], sp.Expr]
#: ``rhs(z, M, L)``: a claimed expression, from the trajectory ``z`` and the averages ``M(j)``.
Rhs = Callable[[dict[int, sp.Expr], Callable[[int], sp.Symbol], int], sp.Expr]


def law_step(z: dict[int, sp.Expr], j: int, L: int) -> sp.Expr:
    """The law in z coordinates: ``z_{j+1} = z_j - M̄_j z_{j-L}``."""
    return z[j] - _m(j) * z[j - L]


def noisy_step(z: dict[int, sp.Expr], j: int, L: int) -> sp.Expr:
    """The law fed a measured error: ``z_{j+1} = z_j - M̄_j (z_{j-L} + ν_{j-L})``, ``ν = D n``."""
    return z[j] - _m(j) * (z[j - L] + _nu(j - L))


def trajectory(L: int, step: Step = law_step) -> dict[int, sp.Expr]:
    """``z_j`` for ``j = k-2L .. k+1`` (keys relative to k), expanded in the free history.

    Parameters
    ----------
    L : int
        Latency in ticks (>= 0).
    step : callable
        ``step(z, j, L) -> z_{j+1}``; default :func:`law_step`.

    Returns
    -------
    dict of int to sympy expression
        ``z_{k-2L}, ..., z_{k-L}`` are free noncommutative symbols; the later ones are the
        expansions of ``step``.
    """
    z: dict[int, sp.Expr] = {j: _z(j) for j in range(-2 * L, -L + 1)}
    for j in range(-L, 1):
        z[j + 1] = sp.expand(step(z, j, L))
    return z


def delay_rhs(z: dict[int, sp.Expr], M: Callable[[int], sp.Symbol], L: int) -> sp.Expr:
    """The delay identity's right side ``z_k + Σ_{i=1..L} M̄_{k-i} z_{k-i-L}``."""
    return z[0] + sum((M(-i) * z[-i - L] for i in range(1, L + 1)), sp.S.Zero)


def recursion_rhs(z: dict[int, sp.Expr], M: Callable[[int], sp.Symbol], L: int) -> sp.Expr:
    """The recursion's right side ``(I - M̄_k) z_k - M̄_k Σ_{i=1..L} M̄_{k-i} z_{k-i-L}``."""
    return (1 - M(0)) * z[0] - M(0) * sum((M(-i) * z[-i - L] for i in range(1, L + 1)), sp.S.Zero)


def noisy_recursion_rhs(z: dict[int, sp.Expr], M: Callable[[int], sp.Symbol], L: int) -> sp.Expr:
    """With noise: the recursion plus the current term ``-M̄_k ν_{k-L}`` and the delayed ones
    ``-M̄_k Σ_{i=1..L} M̄_{k-i} ν_{k-i-L}``."""
    delayed = sum((M(-i) * _nu(-i - L) for i in range(1, L + 1)), sp.S.Zero)
    return recursion_rhs(z, M, L) - M(0) * _nu(-L) - M(0) * delayed


def _evaluate(expr: sp.Expr, values: dict[sp.Symbol, NDArray]) -> NDArray:
    """An expanded free-algebra expression with matrices substituted for its symbols."""
    n = next(v for v in values.values() if np.ndim(v) == 2).shape[0]
    scalars = {s: v for s, v in values.items() if np.ndim(v) == 0}
    total = np.zeros((n, n))
    for term in sp.Add.make_args(sp.expand(expr)):
        c, nc = term.args_cnc()
        prod = np.eye(n) * float(sp.Mul(*c).subs(scalars))
        for f in nc:
            base, power = f.as_base_exp()
            prod = prod @ np.linalg.matrix_power(values[base], int(power))
        total = total + prod
    return total


def _free_identity(claim: str, lhs: sp.Expr, rhs: sp.Expr, seed: int = 0) -> Finding:
    """Decide ``lhs = rhs`` in the free algebra; refute with random 3 x 3 matrices for the symbols."""
    diff = sp.expand(lhs - rhs)
    expression = sp.latex(sp.Eq(lhs, rhs, evaluate=False))
    if diff == 0:
        return Finding(claim=claim, verdict=PROVED, expression=expression)
    rng = np.random.default_rng(seed)
    syms = sorted(diff.free_symbols, key=sp.default_sort_key)
    values = {s: (rng.uniform(0.1, 0.9) if s.is_commutative else rng.normal(size=(3, 3))) for s in syms}
    value = float(np.max(np.abs(_evaluate(diff, values))))
    ce = Counterexample(f"random 3 x 3 matrices (seed {seed}) for {len(syms)} symbols: max |lhs - rhs| = "
                        f"{value:.4g}", ({"seed": float(seed)},), (value,))
    return Finding(claim=claim, verdict=REFUTED if value > 1e-9 else INCONCLUSIVE, expression=expression,
                   counterexample=ce, samples=1)


def delay_identity(L: int, identity: Rhs = delay_rhs, step: Step = law_step) -> Finding:
    """Decide the delay identity ``z_{k-L} = identity(z, M̄, L)`` along the trajectory of ``step``.

    Parameters
    ----------
    L : int
    identity : callable
        The claimed right side; default :func:`delay_rhs` (the theorem's).
    step : callable
        The recursion the trajectory follows; default :func:`law_step`.

    Returns
    -------
    Finding
        "proved" if both sides expand to the same element of the free algebra, "refuted" with a
        random-matrix counterexample otherwise.
    """
    z = trajectory(L, step)
    return _free_identity(f"delay identity, L = {L}: z_(k-L) = z_k + sum_i Mbar_(k-i) z_(k-i-L)", z[-L],
                          identity(z, _m, L))


def recursion_identity(L: int, recursion: Rhs = recursion_rhs, step: Step = law_step) -> Finding:
    """Decide ``z_{k+1} = recursion(z, M̄, L)`` along the trajectory of ``step`` (see :func:`delay_identity`)."""
    z = trajectory(L, step)
    return _free_identity(f"recursion, L = {L}: z_(k+1) = (I - Mbar_k) z_k - Mbar_k sum_i Mbar_(k-i) z_(k-i-L)",
                          z[1], recursion(z, _m, L))


def delay_identity_symbolic_L() -> Finding:
    """The delay identity for a symbolic L: the telescoping sum and its re-indexing ``j = k - i``."""
    j, k, i = sp.symbols("j k i", integer=True)
    L = sp.Symbol("L", integer=True, nonnegative=True)
    z, M = sp.Function("z"), sp.Function("\\bar M")
    telescoped = sp.Sum(z(j + 1) - z(j), (j, k - L, k - 1)).doit()
    # z_{j+1} - z_j = -M̄_j z_{j-L} term by term: sum_j M̄_j z_{j-L} = z_{k-L} - z_k
    summed = sp.Sum(M(j) * z(j - L), (j, k - L, k - 1))
    reindexed = summed.change_index(j, -j + k, i)
    target = sp.Sum(M(k - i) * z(k - i - L), (i, 1, L))
    ok = sp.simplify(telescoped - (z(k) - z(k - L))) == 0 and reindexed == target
    return Finding(claim="delay identity for symbolic L: telescoping sum_{j=k-L}^{k-1} (z_{j+1} - z_j) = z_k - z_{k-L}"
                         " and re-indexing j = k - i",
                   verdict=PROVED if ok else INCONCLUSIVE,
                   expression=sp.latex(sp.Eq(z(k - L), z(k) + target, evaluate=False)))


# %% [markdown]
# ## 2. The elementwise and convexity bounds
#
# $\bar M = \int_0^1 M(y \oplus t\delta)\,dt$ is the limit of Riemann sums $\sum_s w_s M_s$ with
# $w_s \ge 0$, $\sum_s w_s = 1$, every $M_s$ at a point of the path (in $\Omega_c$); inequalities
# between finitely many entries survive the limit ($M$ is continuous on the compact $\Omega_c$). What is used:
#
# - the triangle inequality $|\sum_s w_s x_s| \le \sum_s w_s |x_s|$ for $w_s \ge 0$: proved here for three
#   terms in all $2^3$ sign patterns of $x$ and both signs of the sum, each case a polynomial with
#   nonnegative coefficients in nonnegative symbols (the same per-term algebra for any number of terms);
# - $(I - \bar M)_{ij} = \sum_s w_s (I - M_s)_{ij}$ because $\sum_s w_s = 1$; so
#   $|I - \bar M| \le \sum_s w_s |I - M_s| \le A$ and $|\bar M| \le B$ elementwise;
# - the row sums: $\sum_j |(I - \bar M)_{ij}| \le \sum_s w_s \sum_j |(I - M_s)_{ij}| \le \sum_s w_s \rho = \rho$
#   (exchange of finite sums; $\rho - \sum_s w_s r_s = \sum_s w_s (\rho - r_s) \ge 0$), so
#   $\|I - \bar M\|_\infty \le \rho$ and likewise $\|\bar M\|_\infty \le \mu$ (convexity of the norm).


# %%
def nonnegative_polynomial(expr: sp.Expr, symbols: Sequence[sp.Symbol]) -> bool:
    """Whether ``expr`` expands to a polynomial in ``symbols`` with every coefficient >= 0.

    Such a polynomial is >= 0 wherever every symbol is >= 0: a certificate of nonnegativity.
    """
    poly = sp.Poly(sp.expand(expr), *symbols)
    return all(c.is_number and c >= 0 for c in poly.coeffs())


def triangle_inequality(n: int = 3, n_samples: int = 2000, seed: int = 0) -> Finding:
    """``|Σ w_s x_s| <= Σ w_s |x_s|`` for ``w_s >= 0``: every sign case, then seeded samples."""
    w = sp.symbols(f"w_1:{n + 1}", nonnegative=True)
    a = sp.symbols(f"a_1:{n + 1}", nonnegative=True)
    cases = 0
    for sigma in itertools.product((1, -1), repeat=n):
        x = [s * ai for s, ai in zip(sigma, a, strict=True)]
        for tau in (1, -1):  # |sum| = tau * sum for the right tau: both cases cover it
            gap = sum(wi * sp.Abs(xi) for wi, xi in zip(w, x, strict=True)) - tau * sum(
                wi * xi for wi, xi in zip(w, x, strict=True))
            cases += nonnegative_polynomial(gap, [*w, *a])
    rng = np.random.default_rng(seed)
    ws, xs = rng.uniform(0, 1, (n_samples, n)), rng.normal(size=(n_samples, n))
    numeric = bool(np.all(np.abs(np.sum(ws * xs, 1)) <= np.sum(ws * np.abs(xs), 1) + 1e-12))
    ok = cases == 2 ** (n + 1) and numeric
    xsym = sp.symbols(f"x_1:{n + 1}", real=True)
    expr = sp.Le(sp.Abs(sum(wi * xi for wi, xi in zip(w, xsym, strict=True))),
                 sum(wi * sp.Abs(xi) for wi, xi in zip(w, xsym, strict=True)))
    return Finding(claim=f"triangle inequality |sum w_s x_s| <= sum w_s |x_s|, w_s >= 0 ({n} terms, "
                         f"{2 ** (n + 1)} sign cases with nonnegative coefficients)",
                   verdict=PROVED if ok else INCONCLUSIVE, expression=sp.latex(expr), samples=n_samples)


def _average_findings() -> list[Finding]:
    """``I - Σ w M_s = Σ w (I - M_s)`` when ``Σ w = 1``; the row-sum exchange; ``ρ - Σ w r_s >= 0``."""
    w1, w2 = sp.symbols("w_1 w_2", nonnegative=True)
    w3 = 1 - w1 - w2
    mats = [sp.Matrix(2, 2, lambda i, j, s=s: sp.Symbol(f"m^{{({s})}}_{{{i + 1}{j + 1}}}", real=True))
            for s in (1, 2, 3)]
    lhs = sp.eye(2) - (w1 * mats[0] + w2 * mats[1] + w3 * mats[2])
    rhs = w1 * (sp.eye(2) - mats[0]) + w2 * (sp.eye(2) - mats[1]) + w3 * (sp.eye(2) - mats[2])
    same = all(sp.expand(a - b) == 0 for a, b in zip(lhs, rhs, strict=True))
    f_avg = Finding(claim="(I - sum_s w_s M_s)_ij = sum_s w_s (I - M_s)_ij when sum_s w_s = 1 (2 x 2, 3 terms, "
                          "every entry)", verdict=PROVED if same else REFUTED,
                    expression=sp.latex(sp.Eq(lhs[0, 0], rhs[0, 0], evaluate=False)))
    x = sp.Matrix(3, 3, lambda s, jj: sp.Symbol(f"x_{{{s + 1}{jj + 1}}}", real=True))
    w = sp.symbols("w_1:4", nonnegative=True)
    rows = sum(sum(w[s] * sp.Abs(x[s, jj]) for s in range(3)) for jj in range(3))
    per_point = sum(w[s] * sum(sp.Abs(x[s, jj]) for jj in range(3)) for s in range(3))
    f_rows = decide_identity("row sum of sum_s w_s |X_s| = sum_s w_s (row sum of |X_s|) (exchange of finite sums)",
                             rows, per_point)
    g = sp.symbols("g_1:4", nonnegative=True)  # g_s = rho - r_s >= 0
    rho = sp.Symbol("rho", nonnegative=True)
    gap = rho - sum(w[s] * (rho - g[s]) for s in range(3))  # rho - sum_s w_s r_s
    exact = sp.expand((gap - sum(w[s] * g[s] for s in range(3))).subs(w[2], 1 - w[0] - w[1])) == 0
    ok = exact and nonnegative_polynomial(sum(w[s] * g[s] for s in range(3)), [*w, *g])
    r_s, w_s, s_ = sp.Symbol("r_s"), sp.Symbol("w_s"), sp.Symbol("s")
    f_rho = Finding(claim="rho - sum_s w_s r_s = sum_s w_s (rho - r_s) >= 0 when sum_s w_s = 1, r_s <= rho "
                          "(convexity of the norm)", verdict=PROVED if ok else INCONCLUSIVE,
                    expression=sp.latex(sp.Eq(rho - sp.Sum(w_s * r_s, (s_, 1, 3)),
                                              sp.Sum(w_s * (rho - r_s), (s_, 1, 3)), evaluate=False)))
    return [f_avg, f_rows, f_rho]


def _average_numeric(n_samples: int = 400, seed: int = 1) -> Finding:
    """Seeded random averages of 5 x 5 matrices: ``|I - M̄| <= max_s |I - M_s|`` and the two norm bounds."""
    rng = np.random.default_rng(seed)
    worst = -np.inf
    for _ in range(n_samples):
        Ms = rng.normal(scale=0.5, size=(7, 5, 5))
        w = rng.dirichlet(np.ones(7))
        Mbar = np.einsum("s,sij->ij", w, Ms)
        I = np.eye(5)
        gaps = [np.max(np.abs(I - Mbar) - np.max(np.abs(I - Ms), 0)), np.max(np.abs(Mbar) - np.max(np.abs(Ms), 0)),
                np.abs(I - Mbar).sum(1).max() - np.abs(I - Ms).sum(2).max(),
                np.abs(Mbar).sum(1).max() - np.abs(Ms).sum(2).max()]
        worst = max(worst, float(max(gaps)))
    return Finding(claim="numeric: |I - Mbar| <= A, |Mbar| <= B elementwise, ||I - Mbar|| <= rho, ||Mbar|| <= mu "
                         "for seeded random convex combinations of 7 matrices (5 x 5)",
                   verdict=PROVED if worst <= 1e-12 else REFUTED, expression=f"\\max\\text{{ excess}} = {worst:.3g}",
                   samples=n_samples)


# %% [markdown]
# ## 3. The window bound and the first exit
#
# With $W_k = \max_{k-2L \le j \le k} \|z_j\|_\infty$ and the recursion of §1, elementwise
# $|z_{k+1}| \le |I - \bar M_k|\,|z_k| + \sum_i |\bar M_k|\,|\bar M_{k-i}|\,|z_{k-i-L}|$ (triangle inequality,
# $|X y| \le |X||y|$), and $|\bar M_k||\bar M_{k-i}| \le B B$ because
# $BB - XY = (B - X)B + X(B - Y)$ with every factor $\ge 0$. So $|z_{k+1}| \le (A + L B B)\mathbf 1\,W_k$ and
# $\|z_{k+1}\|_\infty \le q W_k$; the norm form gives $(\rho + L\mu^2) W_k$ the same way. Each new value
# is at most $q$ times the window maximum, so the window maximum never increases and
# $W_{k+2L+1} \le q W_k$.
#
# **First exit.** Inside step $k$, $y(t) = y_k \oplus t\delta_k$ and $z(t) = z_k - t\bar M_k(t) z_{k-L}$ with
# $\bar M_k(t)$ the average over the partial path, so
# $z(t) = (1-t) z_k + t (z_k - \bar M_k(t) z_{k-L})$ and, while the partial path is in $\Omega_c$,
# $\|z(t)\|_\infty \le ((1-t) + t q) W_k \le W_k \le c$. Let $t^*$ be the first time the path leaves
# $\Omega_c$. A boundary point of $\Omega_c$ inside the interior of the visible set has $\|z\|_\infty = c$
# (a point with $\|z\| < c$ has a neighbourhood in the sublevel set, connected to it). If $t^* > 0$:
# $c = \|z(t^*)\| \le ((1 - t^*) + t^* q) W_k < W_k \le c$ since $q < 1$, a contradiction. If $t^* = 0$:
# for small $t > 0$, $\bar M_k(t) \to M(y_k)$, so $\|z(t)\| \le (1-t) W_k + t(qW_k + o(1)) < c$ and the path
# stays in the component: again no exit. $q < 1$ strictly closes the argument.


# %%
def _window_findings(L: int = 2, n: int = 2) -> list[Finding]:
    """The algebra of the window bound for n x n nonnegative A, B and concrete L."""
    A = sp.Matrix(n, n, lambda i, j: sp.Symbol(f"A_{{{i + 1}{j + 1}}}", nonnegative=True))
    B = sp.Matrix(n, n, lambda i, j: sp.Symbol(f"B_{{{i + 1}{j + 1}}}", nonnegative=True))
    W = sp.Symbol("W", nonnegative=True)
    # |z_j| = W - g_j entrywise, g_j >= 0 (|z_j| <= W); blocks j = 0 (current), 1..L (delayed)
    g = [sp.Matrix(n, 1, lambda i, _c, b=b: sp.Symbol(f"g^{{({b})}}_{{{i + 1}}}", nonnegative=True))
         for b in range(L + 1)]
    ones = sp.ones(n, 1)
    bound = A * (W * ones - g[0]) + sum((B * B * (W * ones - g[b]) for b in range(1, L + 1)), sp.zeros(n, 1))
    target = (A + L * B * B) * ones * W
    syms = [*A, *B, *(s for gb in g for s in gb)]
    ok = all(nonnegative_polynomial(target[i] - bound[i], syms) for i in range(n))
    f_bound = Finding(claim=f"window bound: A|z_k| + sum_i B B |z_(k-i-L)| <= (A + L B B) 1 W when |z_j| <= W "
                            f"(nonnegative coefficients; {n} x {n}, L = {L}), so ||z_(k+1)|| <= q W < W if q < 1",
                      verdict=CONDITIONAL if ok else INCONCLUSIVE, condition=("1 - q",),
                      expression=sp.latex(sp.Le(sp.Symbol("\\|z_{k+1}\\|_\\infty"),
                                                sp.Symbol("\\|A + L B B\\|_\\infty") * W)))
    X, Y, Bn = (sp.Symbol(s, commutative=False) for s in ("X", "Y", "B"))
    f_prod = _free_identity("B B - X Y = (B - X) B + X (B - Y): |Mbar_k||Mbar_(k-i)| <= B B for 0 <= X, Y <= B",
                            Bn * Bn - X * Y, (Bn - X) * Bn + X * (Bn - Y))
    rho, mu = sp.symbols("rho mu", nonnegative=True)
    h = sp.symbols(f"h_0:{L + 1}", nonnegative=True)
    norm_gap = (rho + L * mu ** 2) * W - (rho * (W - h[0]) + sum(mu ** 2 * (W - h[b]) for b in range(1, L + 1)))
    f_norm = Finding(claim=f"norm form: rho ||z_k|| + sum_i mu^2 ||z_(k-i-L)|| <= (rho + L mu^2) W (L = {L}), "
                           "< W if rho + L mu^2 < 1",
                     verdict=CONDITIONAL if nonnegative_polynomial(norm_gap, [rho, mu, *h]) else INCONCLUSIVE,
                     condition=("1 - \\rho - L\\mu^2",),
                     expression=sp.latex(sp.Le(sp.Symbol("\\|z_{k+1}\\|_\\infty"), (rho + L * mu ** 2) * W)))
    return [f_bound, f_prod, f_norm]


def _first_exit_findings() -> list[Finding]:
    """``z(t) = (1-t) z_k + t (z_k - M̄(t) z_{k-L})`` and ``((1-t) + t q) W < W`` for t > 0, q < 1."""
    t = sp.Symbol("t", nonnegative=True)
    zk, zl, Mt = (sp.Symbol(s, commutative=False) for s in ("z_k", "z_{k-L}", "\\bar M_k(t)"))
    f_path = _free_identity("inside a step: z_k - t Mbar(t) z_(k-L) = (1 - t) z_k + t (z_k - Mbar(t) z_(k-L))",
                            zk - t * Mt * zl, (1 - t) * zk + t * (zk - Mt * zl))
    ts, W, q = sp.symbols("t W q", real=True)
    dom = Domain(((ts, 0.0, 1.0), (W, 0.0, 5.0), (q, 0.0, 2.0)))
    f_exit = decide_sign("first exit: W - ((1 - t) + t q) W > 0 for 0 < t <= 1, W > 0, q < 1",
                         W - ((1 - ts) + ts * q) * W, [ts, W], condition=[1 - q], expected_sign=1, domain=dom)
    return [f_path, f_exit]


# %% [markdown]
# ## 4. The saturation corners
#
# The law's `saturate` scales translation and rotation separately: $M \to M\,\mathrm{diag}(\alpha_t,
# \alpha_t, \alpha_t, \alpha_r, \alpha_r)$. Entry $(i, j)$ of $|I - M\,\mathrm{diag}\,\alpha|$ is
# $|\delta_{ij} - m_{ij}\alpha_j|$, the absolute value of an affine function of $\alpha_j$: convex, since
# $c_0 + c_1(\lambda a + (1-\lambda) b) = \lambda(c_0 + c_1 a) + (1-\lambda)(c_0 + c_1 b)$ and the triangle
# inequality with weights $\lambda, 1 - \lambda$. A convex function on a segment is below its chord, so its
# maximum over an edge of the box $[\alpha_{t,\min}, 1]\times[\alpha_{r,\min}, 1]$ is at a vertex, and a
# point of the box lies on a segment between two edge points: the four corners give the supremum
# over the box. $|M\,\mathrm{diag}\,\alpha| \le |M|$ ($\alpha \le 1$), so $B$ is unchanged. Each entry of $A$
# depends on one $\alpha_j$, so its supremum is at $\alpha_j \in \{\alpha_{\min}, 1\}$; a *row sum* (the
# norm form's $\rho$) mixes $\alpha_t$ and $\alpha_r$ and, convex jointly, can peak at a mixed corner such as
# $(\alpha_{t,\min}, 1)$ only. A constructed case below: a slow translation axis coupled to a fast rotation is
# fine unsaturated and at mid saturation, and breaks $q < 1$ only where the translation is cut to
# $\alpha_{t,\min}$; its row sum exceeds 1 only at the mixed corner.
#
# A whole step scaled by one $\alpha \in (0, 1]$: $I - \alpha\bar M = (1 - \alpha) I + \alpha (I - \bar M)$, so
# $|I - \alpha\bar M| \le (1 - \alpha) I + \alpha A$, the delayed products are at most $\alpha B B$, and the
# per-window factor is $(1 - \alpha) + \alpha q = 1 - \alpha(1 - q)$ with $q$ at $\alpha = 1$. Since
# $1 - \alpha(1 - q) - q = (1 - \alpha)(1 - q) \ge 0$, the tick bound with $1 - \alpha_{\min}(1 - q)$ is never
# smaller than $q$ itself: conservative.


# %%
def corners(alpha_t_min: float, alpha_r_min: float) -> list[tuple[float, float]]:
    """The four corners of ``[alpha_t_min, 1] x [alpha_r_min, 1]``."""
    return [(a, b) for a in (alpha_t_min, 1.0) for b in (alpha_r_min, 1.0)]


def _scaled_abs(M: NDArray, alphas: Sequence[tuple[float, float]]) -> NDArray:
    """``|I - M diag(a_t, a_t, a_t, a_r, a_r)|`` of M (N, 5, 5) at each alpha: (len(alphas), N, 5, 5)."""
    al = np.array([[a, a, a, b, b] for a, b in alphas], dtype=float)
    return np.abs(np.eye(5)[None, None] - M[None] * al[:, None, None, :])


def saturation_q(M: ArrayLike, L: int, alphas: Sequence[tuple[float, float]]) -> float:
    """``q = ||A + L B B||∞`` with A the elementwise sup of ``|I - M diag(alpha)|`` over the samples ``M``
    (N, 5, 5) and the given ``alphas`` ``(alpha_t, alpha_r)``, and B that of ``|M|``."""
    M = np.atleast_3d(np.asarray(M, dtype=float)).reshape(-1, 5, 5)
    A = _scaled_abs(M, alphas).max(axis=(0, 1))
    B = np.abs(M).max(axis=0)
    return float(np.abs(A + L * B @ B).sum(axis=1).max())


def saturation_rho(M: ArrayLike, alphas: Sequence[tuple[float, float]]) -> float:
    """``rho = sup ||I - M diag(alpha)||∞`` (pointwise row sums) over the samples ``M`` and ``alphas``."""
    M = np.asarray(M, dtype=float).reshape(-1, 5, 5)
    return float(_scaled_abs(M, alphas).sum(axis=-1).max())


def corner_check(M: ArrayLike, alpha_t_min: float, alpha_r_min: float, *,
                 checked: Sequence[tuple[float, float]] | None = None, grid: int = 21) -> Finding:
    """Is the elementwise sup of ``|I - M diag(alpha)|`` over the box reached at the ``checked`` alphas?

    Parameters
    ----------
    M : array_like, shape (N, 5, 5)
        Sample matrices.
    alpha_t_min, alpha_r_min : float
        The box ``[alpha_t_min, 1] x [alpha_r_min, 1]``.
    checked : sequence of (alpha_t, alpha_r), optional
        Default the four :func:`corners`.
    grid : int
        Points per axis of the dense grid (corners included) the sup is compared with.

    Returns
    -------
    Finding
        "proved" when no grid point exceeds the sup over ``checked`` (1e-12), "refuted" with the
        grid point and entry that does.
    """
    M = np.asarray(M, dtype=float).reshape(-1, 5, 5)
    checked = corners(alpha_t_min, alpha_r_min) if checked is None else list(checked)
    at, ar = np.linspace(alpha_t_min, 1.0, grid), np.linspace(alpha_r_min, 1.0, grid)
    dense = [(a, b) for a in at for b in ar]
    A_checked = _scaled_abs(M, checked).max(axis=(0, 1))
    per_point = _scaled_abs(M, dense).max(axis=1)  # (G, 5, 5)
    excess = per_point - A_checked[None]
    worst = int(np.argmax(excess.reshape(len(dense), -1).max(axis=1)))
    value = float(excess[worst].max())
    claim = (f"saturation: sup over [{alpha_t_min:g}, 1] x [{alpha_r_min:g}, 1] of |I - M diag(alpha)| reached at "
             f"{len(checked)} checked alphas ({grid} x {grid} grid, {M.shape[0]} matrices)")
    expression = "\\max_{\\alpha\\in\\text{box}} |I - M\\,\\mathrm{diag}\\,\\alpha| = \\max_{\\text{corners}}"
    if value <= 1e-12:
        return Finding(claim=claim, verdict=PROVED, expression=expression, samples=len(dense) * M.shape[0])
    i, j = np.unravel_index(int(np.argmax(excess[worst])), (5, 5))
    a, b = dense[worst]
    ce = Counterexample(f"at alpha = ({a:.4g}, {b:.4g}) entry ({i + 1}, {j + 1}) exceeds the checked sup by "
                        f"{value:.4g}",
                        ({"alpha_t": a, "alpha_r": b},), (value,))
    return Finding(claim=claim, verdict=REFUTED, expression=expression, counterexample=ce,
                   samples=len(dense) * M.shape[0])


def mixed_corner_case() -> tuple[NDArray, float, float]:
    """A constructed M (1, 5, 5): fine unsaturated and at mid saturation, not where translation is cut.

    Row u1 has ``m_11 = 0.5`` (translation) and ``m_14 = 0.25`` (rotation), every other row is 0.5 on
    the diagonal; ``alpha_t_min = alpha_r_min = 0.2``. With L = 0: ``q`` over ``(1, 1)`` and the centre
    is 0.95, over the four corners 1.15 (``|1 - 0.5 alpha_t|`` peaks at ``alpha_t_min``); the row sum
    ``|1 - 0.5 alpha_t| + 0.25 alpha_r`` reaches 1.15 only at the mixed corner ``(alpha_t_min, 1)``.
    """
    M = 0.5 * np.eye(5)
    M[0, 3] = 0.25
    return M[None], 0.2, 0.2


def _convexity_findings() -> list[Finding]:
    """``|c0 + c1 alpha|`` is convex: the affine identity at a convex combination, the uniform-scale
    identity and the factor ``1 - alpha (1 - q)``."""
    c0, c1, a, b = sp.symbols("c_0 c_1 a b", real=True)
    lam = sp.Symbol("lambda", nonnegative=True)
    f_aff = decide_identity("convexity: c0 + c1 (lambda a + (1 - lambda) b) = lambda (c0 + c1 a) + (1 - lambda) "
                            "(c0 + c1 b)", c0 + c1 * (lam * a + (1 - lam) * b),
                            lam * (c0 + c1 * a) + (1 - lam) * (c0 + c1 * b))
    al = sp.Symbol("alpha", nonnegative=True)
    Mn = sp.Symbol("\\bar M", commutative=False)
    f_uni = _free_identity("one scale for the whole step: I - alpha Mbar = (1 - alpha) I + alpha (I - Mbar)",
                           1 - al * Mn, (1 - al) + al * (1 - Mn))
    alpha, q = sp.symbols("alpha q", real=True)
    dom = Domain(((alpha, 0.0, 1.0), (q, 0.0, 2.0)))
    f_factor = decide_sign("the factor 1 - alpha (1 - q) < 1 for 0 < alpha <= 1, q < 1", 1 - (1 - alpha * (1 - q)),
                           [alpha], condition=[1 - q], expected_sign=1, domain=dom)
    f_cons = decide_sign("the tick bound's factor is conservative: 1 - alpha (1 - q) - q = (1 - alpha)(1 - q) > 0",
                         1 - alpha * (1 - q) - q, [1 - alpha], condition=[1 - q], expected_sign=1, domain=dom)
    return [f_aff, f_uni, f_factor, f_cons]


def _corner_numeric(seed: int = 2) -> tuple[Finding, list[tuple[str, float]]]:
    """Corner sufficiency on seeded random matrices near a DP-like M, and the constructed mixed-corner case."""
    rng = np.random.default_rng(seed)
    M = np.diag([0.6, 0.5, 0.7, 1.4, 0.3])[None] + rng.normal(scale=0.3, size=(200, 5, 5))
    f = corner_check(M, 0.3, 0.15)
    Mx, at, ar = mixed_corner_case()
    centre = ((1 + at) / 2, (1 + ar) / 2)
    metrics = [("constructed case: q over the four corners (L = 0)", saturation_q(Mx, 0, corners(at, ar))),
               ("constructed case: q over (1, 1) and the centre only", saturation_q(Mx, 0, [(1.0, 1.0), centre])),
               ("constructed case: rho over the four corners", saturation_rho(Mx, corners(at, ar))),
               ("constructed case: rho over the diagonal corners (1, 1), (0.2, 0.2)",
                saturation_rho(Mx, [(1.0, 1.0), (at, ar)]))]
    return f, metrics


# %% [markdown]
# ## 5. The ultimate bound under bounded measurement error
#
# The law is fed $e + n$, $|n_i| \le \eta_i$; in $z$ coordinates $\nu = D n$, $|\nu| \le D\eta$. The step is
# $z_{j+1} = z_j - \bar M_j(z_{j-L} + \nu_{j-L})$, the delay identity picks up the delayed noise, and
# $z_{k+1} = (I - \bar M_k) z_k - \bar M_k\sum_i \bar M_{k-i} z_{k-i-L} - \bar M_k \nu_{k-L}
# - \bar M_k \sum_i \bar M_{k-i}\nu_{k-i-L}$ (the current term and the delayed terms; proved below in the
# free algebra). Hence, with $\bar\eta = \|D\eta\|_\infty$,
#
# - elementwise form: $\|z_{k+1}\| \le q W_k + b$, $b = \|(B + L B B) D\eta\|_\infty \le \|B(I + L B)\|_\infty\bar\eta$;
# - norm form: $\|z_{k+1}\| \le (\rho + L\mu^2) W_k + \mu(1 + L\mu)\bar\eta$.
#
# With $W^* = b / (1 - q)$: $qW + b - W^* = q(W - W^*)$, so above $W^*$ the window maximum never increases
# and its excess over $W^*$ falls by $q$ per window, and $\{W \le W^*\}$ is invariant: $\|z\|_\infty$ ends
# within $W^*$. For the two forms,
# $\|z\| \le \|(B + L BB) D\eta\|_\infty / (1 - \|A + L BB\|_\infty)$ and
# $\|z\| \le \mu(1 + L\mu)\|D\eta\|_\infty / (1 - \rho - L\mu^2)$. The region stays invariant if also
# $b \le (1 - q) c$ (then $qW + b \le c$ for $W \le c$); success needs $W^* < 1$ (one tolerance).


# %%
def _noise_findings(L: int = 2) -> list[Finding]:
    """The noisy recursion (free algebra) and the fixed point ``W* = b / (1 - q)`` of both forms."""
    z = trajectory(L, noisy_step)
    f_rec = _free_identity(f"noisy recursion, L = {L}: current term -Mbar_k nu_(k-L) and delayed terms "
                           "-Mbar_k sum_i Mbar_(k-i) nu_(k-i-L)", z[1], noisy_recursion_rhs(z, _m, L))
    W, b, q = sp.symbols("W b q", real=True)
    (w_star,) = sp.solve(sp.Eq(W, q * W + b), W)
    f_fix = decide_identity("ultimate bound: q W + b - W* = q (W - W*) for W* = b / (1 - q)", q * W + b - w_star,
                            q * (W - w_star))
    rho, mu, eta, Ls = sp.symbols("rho mu eta L", positive=True)
    norm_star = w_star.subs({b: (mu + Ls * mu ** 2) * eta, q: rho + Ls * mu ** 2})
    f_norm = decide_identity("norm form: W* = mu (1 + L mu) ||D eta|| / (1 - rho - L mu^2)", norm_star,
                             mu * (1 + Ls * mu) * eta / (1 - rho - Ls * mu ** 2))
    dom = Domain(((W, 0.0, 10.0), (b, 0.0, 1.0), (q, 0.0, 2.0)))
    f_dec = decide_sign("above W*, the next value is below W: W - (q W + b) > 0 when (1 - q) W > b", W - (q * W + b),
                        [(1 - q) * W - b], condition=[1 - q], expected_sign=1, domain=dom)
    return [f_rec, f_fix, f_norm, f_dec]


# %% [markdown]
# ## 6. Numeric cross-checks and the shipped experiment's certificate
#
# A noise-free closed loop $z_{k+1} = z_k - M_k z_{k-L}$ with seeded random $M_k$ drawn in the elementwise
# box ($|I - M_k| \le A$, $|M_k| \le B$) from rest: every tick must obey $\|z_{k+1}\| \le q W_k$ and every
# window $W_{k+2L+1} \le q W_k$. With noise $|\nu| \le \bar\eta$ the tail must stay within $W^*$. Then
# `bvs_theory.certificates.contraction.certify` on `experiments/configs/paper_exp.toml`: verified (interval bounds
# of $J_s$ over boxes covering $\Omega_c$: a lower bound on $c^*$) and sampled (an over-estimate).


# %%
def _box_sampler(A: NDArray, B: NDArray, rng: np.random.Generator) -> Callable[[], NDArray]:
    """Uniform draws of M with ``|I - M| <= A`` and ``|M| <= B`` elementwise (half at the box's vertices)."""
    eye = np.eye(A.shape[0])
    lo = np.maximum(eye - A, -B)
    hi = np.minimum(eye + A, B)
    if np.any(lo > hi + 1e-15):
        raise ValueError("the elementwise box |I - M| <= A, |M| <= B is empty")
    hi = np.maximum(hi, lo)

    def draw() -> NDArray:
        if rng.random() < 0.5:
            return np.where(rng.random(A.shape) < 0.5, lo, hi)
        return rng.uniform(lo, hi)
    return draw


def box_iteration(A: ArrayLike, B: ArrayLike, L: int, *, ticks: int = 300, eta: float = 0.0, seed: int = 0
                  ) -> dict[str, float]:
    """Iterate ``z_{k+1} = z_k - M_k (z_{k-L} + ν_{k-L})`` from rest with M_k drawn in the box of A, B.

    Parameters
    ----------
    A, B : array_like, shape (n, n)
        Nonnegative bounds; ``q = ||A + L B B||∞``.
    L : int
    ticks : int
    eta : float
        Noise bound ``||ν||∞ <= eta`` (uniform, seeded); 0: noise-free.
    seed : int

    Returns
    -------
    dict
        ``q``; ``tick_ratio`` = max over ticks of ``||z_{k+1}|| / (q W_k + b)`` and ``window_ratio`` =
        max of ``(W_{k+2L+1} - W*) / (q (W_k - W*))`` over windows with ``W_k > W*`` (both <= 1 as the
        theorem says), ``b = ||B + L B B||∞ eta``, ``w_star = b / (1 - q)``, ``tail`` = max ``||z||`` over
        the last third, ``final_ratio`` = ``||z_end|| / ||z_0||``.
    """
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    n = A.shape[0]
    P = A + L * B @ B
    q = float(P.sum(axis=1).max())
    b = float((B + L * B @ B).sum(axis=1).max()) * eta
    w_star = b / (1 - q) if q < 1 else math.inf
    rng = np.random.default_rng(seed)
    draw = _box_sampler(A, B, rng)
    z0 = rng.uniform(-1.0, 1.0, n)
    z = [z0.copy() for _ in range(L + 1)]  # z_{-L} .. z_0: at rest
    nu = [rng.uniform(-eta, eta, n) for _ in range(L + 1)]
    norms = [float(np.abs(z0).max())] * (2 * L + 1)  # ||z_j|| for j = -2L .. 0
    tick_ratio = 0.0
    for _ in range(ticks):
        W = max(norms[-(2 * L + 1):])
        new = z[-1] - draw() @ (z[-L - 1] + nu[-L - 1])
        tick_ratio = max(tick_ratio, float(np.abs(new).max()) / (q * W + b))
        z.append(new)
        nu.append(rng.uniform(-eta, eta, n))
        norms.append(float(np.abs(new).max()))
    windows = np.array([max(norms[k:k + 2 * L + 1]) for k in range(len(norms) - 2 * L)])
    span = 2 * L + 1
    excess = windows - w_star
    ratios = [excess[k + span] / (q * excess[k]) for k in range(len(windows) - span) if excess[k] > 1e-300]
    return {"q": q, "tick_ratio": tick_ratio, "window_ratio": float(max(ratios)) if ratios else 0.0,
            "b": b, "w_star": w_star, "tail": float(max(norms[-(ticks // 3):])),
            "final_ratio": norms[-1] / norms[2 * L]}


def _synthetic_box(L: int = 2) -> tuple[NDArray, NDArray]:
    """A 5 x 5 box with q < 1 at latency L: diagonal gains 0.12-0.25, couplings up to 0.003, spread 0.002."""
    rng = np.random.default_rng(5)
    M0 = np.diag([0.2, 0.15, 0.25, 0.12, 0.18]) + rng.uniform(-0.003, 0.003, (5, 5)) * (1 - np.eye(5))
    spread = 0.002
    A, B = np.abs(np.eye(5) - M0) + spread, np.abs(M0) + spread
    return A, B


def _scalar_delay_counterexample(m: float = 1.5, ticks: int = 60) -> Counterexample:
    """``z_{k+1} = z_k - m z_{k-1}`` (L = 1): ``|1 - m| < 1`` passes the L = 0 test, yet it diverges."""
    z = [1.0, 1.0]
    for _ in range(ticks):
        z.append(z[-1] - m * z[-2])
    radius = float(np.max(np.abs(np.roots([1.0, -1.0, m]))))
    text = (f"scalar loop z_(k+1) = z_k - {m:g} z_(k-1) (L = 1, M = {m:g} constant, |1 - M| = {abs(1 - m):g} < 1): "
            f"roots of l^2 - l + {m:g} have modulus {radius:.4g} > 1, |z_{ticks}| = {abs(z[-1]):.4g} from z_0 = 1; "
            f"q = |1 - M| + L M^2 = {abs(1 - m) + m * m:g} >= 1")
    return Counterexample(text, ({"M": m, "L": 1.0, "ticks": float(ticks)},), (abs(z[-1]),), (radius,))


@lru_cache(maxsize=1)
def experiment_certificates() -> tuple[Certificate, Certificate]:
    """``(verified, sampled)`` certificates of the shipped ``paper_exp.toml`` (verified takes 10-20 s)."""
    from bvs_theory.certificates.contraction import certify
    from bvs_theory.config import load_config
    from bvs_theory.experiments import CONFIGS

    cfg = load_config(CONFIGS / "paper_exp.toml")
    return certify(cfg, method="verified"), certify(cfg, method="sampled")


def _experiment(cert_v: Certificate, cert_s: Certificate) -> tuple[Finding, Finding, list[tuple[str, float]]]:
    """The shipped experiment's numbers, and the closed loop in its verified box."""
    metrics: list[tuple[str, float]] = []
    for name, c in (("verified", cert_v), ("sampled", cert_s)):
        metrics += [(f"paper_exp.toml, {name}: level c* (tolerances)", c.level),
                    (f"paper_exp.toml, {name}: q ({c.condition} form)", c.contraction),
                    (f"paper_exp.toml, {name}: rho", c.rho), (f"paper_exp.toml, {name}: mu", c.mu),
                    (f"paper_exp.toml, {name}: rho + L mu^2", c.rho + c.latency_ticks * c.mu ** 2),
                    (f"paper_exp.toml, {name}: radius (mm)", c.radius_mm["overall"]),
                    (f"paper_exp.toml, {name}: radius (deg)", c.radius_deg["overall"]),
                    (f"paper_exp.toml, {name}: alpha_min", c.alpha_min)]
    L = cert_v.latency_ticks
    metrics.append(("paper_exp.toml: latency L (ticks)", float(L)))
    ok = 0 < cert_v.level <= cert_s.level and cert_v.contraction < 1
    f_cert = Finding(claim=f"paper_exp.toml: the verified level is positive, at most the sampled one, with q < 1 "
                           f"(verified {cert_v.level:.4g}, sampled {cert_s.level:.4g} tolerances)",
                     verdict=CONDITIONAL if ok else REFUTED, condition=("1 - q",),
                     expression=f"0 < c^*_{{verified}} = {cert_v.level:.4g} \\le c^*_{{sampled}} = {cert_s.level:.4g}",
                     samples=cert_v.samples)
    A, B = np.asarray(cert_v.A), np.asarray(cert_v.B)
    run = box_iteration(A, B, L, ticks=600, seed=3)
    gain = float((B + L * B @ B).sum(axis=1).max()) / (1 - run["q"])
    metrics += [("paper_exp.toml verified box: q of the closed-loop check", run["q"]),
                ("paper_exp.toml verified box: max tick ratio ||z_(k+1)|| / (q W_k)", run["tick_ratio"]),
                ("paper_exp.toml verified box: max window ratio W_(k+2L+1) / (q W_k)", run["window_ratio"]),
                ("paper_exp.toml verified box: noise gain ||B + L B B|| / (1 - q), per tolerance of ||D eta||",
                 gain)]
    f_loop = Finding(claim="closed loop in the verified box of paper_exp.toml (600 ticks, seeded): every tick "
                           "||z_(k+1)|| <= q W_k and every window W_(k+2L+1) <= q W_k",
                     verdict=CONDITIONAL if run["tick_ratio"] <= 1 + 1e-12 and run["window_ratio"] <= 1 + 1e-12
                     and run["q"] < 1 else REFUTED, condition=("1 - q",),
                     expression=f"\\max \\|z_{{k+1}}\\|/(q W_k) = {run['tick_ratio']:.4g}", samples=600)
    return f_cert, f_loop, metrics


def _robust_and_start(cert_v: Certificate, cert_s: Certificate) -> tuple[list[Finding], list[tuple[str, float]]]:
    """The robust core of paper_exp.toml over a calibration box (sampled), and the trajectory certificate of its
    shipped start against the verified core (docs/theory/robust.md)."""
    from bvs_theory.certificates.contraction import certify
    from bvs_theory.certificates.trajectory import certify_start
    from bvs_theory.certificates.uncertainty import RigUncertainty
    from bvs_theory.config import load_config
    from bvs_theory.experiments import CONFIGS

    cfg = load_config(CONFIGS / "paper_exp.toml")
    box = RigUncertainty.uniform(misalignment_deg=1.0, centre_mm=5.0, focal_pct=1.0)
    robust = certify(cfg, method="sampled", uncertainty=box)
    start = certify_start(cfg, core=cert_v)
    f_robust = Finding(claim=f"paper_exp.toml on every drawn rig within 1 deg of misalignment, 5 mm of centre and 1 % "
                             f"of focal length ({robust.rigs} rigs, the goal taught on each, K, S, D fixed): the "
                             f"sampled level is positive and at most the nominal one ({robust.level:.4g} <= "
                             f"{cert_s.level:.4g})",
                       verdict=CONDITIONAL if 0 < robust.level <= cert_s.level else REFUTED, condition=("1 - q",),
                       expression=f"0 < c^*_{{robust}} = {robust.level:.4g} \\le c^*_{{nominal}} = {cert_s.level:.4g}",
                       samples=robust.samples * robust.rigs)
    f_start = Finding(claim="paper_exp.toml: from its shipped start at rest, the ideal Cartesian loop (latency and "
                            "saturation included; no noise, no joint limits) provably reaches the verified core "
                            f"(rigorous Lohner-set enclosures; {start.sets} set(s), landing at tick "
                            f"{start.landing_tick})" if start.proved else
                            "paper_exp.toml: the shipped start is not proved to reach the verified core: "
                            + start.reason,
                      verdict=CONDITIONAL if start.proved else INCONCLUSIVE,
                      expression=f"X_{{{start.landing_tick}}} \\subseteq C^{{L+1}},\\ C \\subseteq \\Omega_{{c^*}}",
                      condition=("every state of the latency window inside the core box C",), samples=start.sets)
    metrics = [("paper_exp.toml robust (1 deg, 5 mm, 1 %), sampled: level c*", robust.level),
               ("paper_exp.toml robust (1 deg, 5 mm, 1 %), sampled: radius (mm)", robust.radius_mm["overall"]),
               ("paper_exp.toml shipped start: proved (1 = yes)", float(start.proved)),
               ("paper_exp.toml shipped start: landing tick", float(start.landing_tick or math.nan))]
    return [f_robust, f_start], metrics


def _synthetic_checks() -> tuple[list[Finding], list[tuple[str, float]]]:
    """Noise-free and noisy closed loops in a synthetic box with q well below 1 (L = 2)."""
    A, B = _synthetic_box(2)
    clean = box_iteration(A, B, 2, ticks=300, seed=0)
    noisy = box_iteration(A, B, 2, ticks=900, eta=0.01, seed=1)
    windows = 300 // 5
    f_clean = Finding(claim=f"closed loop in a synthetic box (L = 2, q = {clean['q']:.3f}, 300 ticks, seeded): "
                            "||z_(k+1)|| <= q W_k every tick, W_(k+5) <= q W_k every window",
                      verdict=CONDITIONAL if clean["tick_ratio"] <= 1 + 1e-12 and clean["window_ratio"] <= 1 + 1e-12
                      and clean["q"] < 1 else REFUTED, condition=("1 - q",),
                      expression=f"\\|z_{{300}}\\|/\\|z_0\\| = {clean['final_ratio']:.3g} \\le q^{{{windows}}}",
                      samples=300)
    f_noisy = Finding(claim="noisy closed loop in the same box (|nu| <= 0.01, 900 ticks): the tail stays within "
                            "W* = ||B + L B B|| eta / (1 - q)",
                      verdict=CONDITIONAL if noisy["q"] < 1 and noisy["tail"] <= noisy["w_star"]
                      and noisy["tick_ratio"] <= 1 + 1e-12 else REFUTED, condition=("1 - q",),
                      expression=f"\\max_{{tail}}\\|z\\| = {noisy['tail']:.3g} \\le W^* = {noisy['w_star']:.3g}",
                      samples=900)
    metrics = [("synthetic box (L = 2): q", clean["q"]), ("synthetic box: max tick ratio", clean["tick_ratio"]),
               ("synthetic box: max window ratio", clean["window_ratio"]),
               ("synthetic box: ||z_300|| / ||z_0||", clean["final_ratio"]),
               ("synthetic box: q^(300/5)", clean["q"] ** windows),
               ("synthetic box, noise 0.01: W*", noisy["w_star"]),
               ("synthetic box, noise 0.01: tail max", noisy["tail"])]
    return [f_clean, f_noisy], metrics


# %%
def prove() -> ProofResult:
    """Prove the lemmas of the theorem (docs/theory/certificate.md), run the cross-checks and certify the shipped
    experiment."""
    t0 = time.perf_counter()
    f_delay = [delay_identity(L) for L in range(MAX_L + 1)]
    f_rec = [recursion_identity(L) for L in range(MAX_L + 1)]
    f_general = delay_identity_symbolic_L()
    f_tri = triangle_inequality()
    f_avg = _average_findings()
    f_avg_num = _average_numeric()
    f_window = _window_findings()
    f_exit = _first_exit_findings()
    f_convex = _convexity_findings()
    f_corner, corner_metrics = _corner_numeric()
    f_noise = _noise_findings()
    f_synth, synth_metrics = _synthetic_checks()
    cert_v, cert_s = experiment_certificates()
    f_cert, f_loop, exp_metrics = _experiment(cert_v, cert_s)
    f_beyond, beyond_metrics = _robust_and_start(cert_v, cert_s)
    ce = _scalar_delay_counterexample()
    f_uncond = Finding(claim="unconditional: the delayed DP loop converges whenever each axis alone is stable "
                             "without delay (|1 - M| < 1), with no condition on q",
                       verdict=REFUTED if ce.values[0] > 1e3 else INCONCLUSIVE,
                       expression="z_{k+1} = z_k - M z_{k-1},\\ M = 1.5", counterexample=ce, samples=1)
    lemmas = [*f_delay, *f_rec, f_general, f_tri, *f_avg, f_avg_num, f_window[1], f_exit[0], f_convex[0],
              f_convex[1], f_corner, f_noise[0], f_noise[1], f_noise[2]]
    conditional = [f_window[0], f_window[2], f_exit[1], f_convex[2], f_convex[3], f_noise[3], *f_synth]
    findings = (f_uncond, *lemmas, *conditional, f_loop, f_cert, *f_beyond)
    verdict, counterexample = combine(f_uncond, conditional)
    if not all(f.verdict == PROVED for f in lemmas) and verdict == CONDITIONAL:
        verdict = INCONCLUSIVE  # a lemma that fails leaves the theorem unproved
    metrics = [*exp_metrics, *beyond_metrics, *corner_metrics, *synth_metrics,
               ("scalar delay counterexample: |z_60| from z_0 = 1 (M = 1.5, L = 1)", ce.values[0])]
    L = cert_v.latency_ticks
    derivation = (
        "**1. Delay identity.** From $z_{j+1} - z_j = -\\bar M_j z_{j-L}$, SymPy sums the telescoping series for a "
        "symbolic $L$ (" + f_general.verdict + ") and, for $L = 0..4$, expands the trajectory from its free history "
        "in noncommutative symbols (" + ", ".join(f.verdict for f in f_delay) + "):\n\n"
        + latex_block("z_{k-L}", "z_k + \\sum_{i=1}^{L} \\bar M_{k-i} z_{k-i-L}")
        + "and so (" + ", ".join(f.verdict for f in f_rec) + ")\n\n"
        + latex_block("z_{k+1}", "(I - \\bar M_k) z_k - \\bar M_k \\sum_{i=1}^{L} \\bar M_{k-i} z_{k-i-L}")
        + "A start at rest is the case $\\bar M_j = 0$ for $j < 0$.\n\n"
        "**2. Averages.** $\\bar M$ is the path average of $M$ (a limit of convex combinations of values in "
        "$\\Omega_c$). The triangle inequality $|\\sum_s w_s x_s| \\le \\sum_s w_s |x_s|$ ($w_s \\ge 0$; every sign "
        "case a polynomial with nonnegative coefficients) and $(I - \\bar M)_{ij} = \\sum_s w_s (I - M_s)_{ij}$ "
        "(since $\\sum_s w_s = 1$) give $|I - \\bar M| \\le A$, $|\\bar M| \\le B$ elementwise; exchanging the "
        "finite sums of a row gives $\\|I - \\bar M\\|_\\infty \\le \\rho$ and $\\|\\bar M\\|_\\infty \\le \\mu$.\n\n"
        "**3. Window bound and first exit.** With $W_k = \\max_{k-2L\\le j\\le k}\\|z_j\\|_\\infty$ and "
        "$BB - XY = (B - X)B + X(B - Y)$,\n\n"
        + latex_block("\\|z_{k+1}\\|_\\infty", "\\le \\|A + L B B\\|_\\infty W_k = q W_k \\quad(\\text{or } "
                                               "(\\rho + L\\mu^2) W_k)")
        + "so $W_{k+2L+1} \\le q W_k$. Inside a step $z(t) = (1-t) z_k + t(z_k - \\bar M_k(t) z_{k-L})$, so "
          "$\\|z(t)\\|_\\infty \\le ((1-t) + tq) W_k < W_k \\le c$ for $t > 0$, $q < 1$: the path cannot reach the "
          "boundary of $\\Omega_c$, where $\\|z\\|_\\infty = c$ (first exit; for $t^* = 0$ by continuity of "
          "$\\bar M_k(t) \\to M(y_k)$).\n\n"
          "**4. Saturation.** $|\\delta_{ij} - m_{ij}\\alpha_j|$ is convex in $\\alpha$ (an affine map inside an "
          "absolute value): its supremum over $[\\alpha_{t,\\min}, 1]\\times[\\alpha_{r,\\min}, 1]$ is at one of the "
          "four corners, and $|M\\,\\mathrm{diag}\\,\\alpha| \\le |M|$. One scale $\\alpha$ for the whole step gives "
          "the factor $1 - \\alpha(1 - q)$ per window. Skipping corners misses violations: in the constructed "
          f"case $q = {corner_metrics[0][1]:.3g}$ over the four corners but {corner_metrics[1][1]:.3g} over "
          f"$(1, 1)$ and the centre; $\\rho = {corner_metrics[2][1]:.3g}$ over the four corners but "
          f"{corner_metrics[3][1]:.3g} over the diagonal ones (the mixed corner).\n\n"
          "**5. Bounded noise** $|n_i| \\le \\eta_i$ ($\\nu = D n$): the current term $-\\bar M_k\\nu_{k-L}$ and the "
          "delayed terms $-\\bar M_k\\sum_i\\bar M_{k-i}\\nu_{k-i-L}$ add $b$ per tick, and $\\|z\\|_\\infty$ ends "
          "within $W^* = b/(1 - q)$:\n\n"
        + latex_block("\\|z\\|_\\infty", "\\le \\frac{\\|(B + L B B) D\\eta\\|_\\infty}"
                                         "{1 - \\|A + L B B\\|_\\infty}\\quad\\text{and}\\quad \\|z\\|_\\infty "
                                         "\\le \\frac{\\mu(1 + L\\mu)\\,\\|D\\eta\\|_\\infty}{1 - \\rho - L\\mu^2}")
        + "(invariance of $\\Omega_c$ also needs $b \\le (1-q)c$; success needs $W^* < 1$).\n\n"
          "**6. Without the condition** the claim fails: " + ce.text + ". **The shipped experiment** "
          f"(`paper_exp.toml`, L = {L}): verified level $c^* = {cert_v.level:.4g}$ tolerances ($q = "
          f"{cert_v.contraction:.5g}$, {cert_v.condition} form; radius {cert_v.radius_mm['overall']:.3g} mm, "
          f"{cert_v.radius_deg['overall']:.3g}°), sampled {cert_s.level:.4g} ($q = {cert_s.contraction:.5g}$; "
          f"{cert_s.radius_mm['overall']:.3g} mm, {cert_s.radius_deg['overall']:.3g}°): verified ≤ sampled, as a "
          "lower and an over-estimate must be. Its $q$ is close to 1, so the certified decay is slow and the "
          "noise gain $1/(1-q)$ large.\n\n"
          "**7. Beyond the core.** *Robust:* the theorem holds on every rig of a box $\\Theta$ of camera parameters "
          "when $q(\\Omega_c(\\theta), \\theta) < 1$ for each $\\theta \\in \\Theta$, with $K$, $S$, $T$, "
          "$L$ and $D$ fixed and the goal's features taught on each rig ($e(y^*; \\theta) = 0$). *From a start:* "
          "the window bound of step 3 needs only $z_{k-2L}, \\dots, z_k$ in $\\Omega_c$, not a start at rest; "
          "so once rigorous enclosures of the ideal loop's tick map carry every state of a latency window into a "
          "box $C$ that is connected, contains the goal and has $\\|D e\\|_\\infty \\le c^*$ on all of it "
          "(hence $C \\subseteq \\Omega_{c^*}$), the loop converges. Over a box of rigs the same argument holds "
          "with $\\theta$ carried as constant coordinates of the enclosed state, $C \\subseteq "
          "\\Omega_{c^*}(\\theta)$ for every $\\theta$ and the robust core's theorem taking over. "
          + f_beyond[0].claim + "; "
          + f_beyond[1].claim + ".\n"
    )
    assumptions = ("z = D e, M(y) = T D Js(y) K S D^-1, Mbar_k the average of M over step k's path (mean value "
                   "theorem along a constant world twist)",
                   "A, B elementwise suprema of |I - M diag(alpha)| and |M| over Omega_c and the saturation corners; "
                   "rho, mu the suprema of the norms",
                   "L = m latency_frames + m - 1 control ticks, m = rate_hz / frame_rate_hz",
                   "from a start: ideal execution of each commanded step, no measurement noise, no joint limits or "
                   "reach; rotation about the marker line unobserved and uncommanded",
                   "robust: every rig in the box (misalignment about each camera's own axes, centre, focal length, "
                   "principal point), the same K, S, T, L and D, the goal taught on each rig")
    return conclude(id=ID, title="the certified region of the Cartesian-level DP law", claim=CLAIM,
                    paper_equation=PAPER_EQUATION, module=MODULE, started=t0, verdict=verdict, assumptions=assumptions,
                    closed_form="\\|z_{k+1}\\|_\\infty \\le \\|A + L B B\\|_\\infty \\max_{k-2L\\le j\\le k}"
                                "\\|z_j\\|_\\infty",
                    derivation=derivation, findings=findings, metrics=metrics,
                    condition=CONDITION if verdict == CONDITIONAL else None, stated_condition=CONDITION,
                    counterexample=counterexample)


# %%
if __name__ == "__main__":
    show(prove())  # the report: Markdown in a notebook, text in a terminal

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
# # The pairing of Figures 7-8: is it one feature per axis?
#
# The controller pairs $u_1 \to X$, $u_2 \to Y$, $v_1 \to Z$, $\theta_1 \to$ rot $X$, $\theta_2 \to$ rot $Z$.
# Here is the exact $5\times 5$ image Jacobian $J_s$ of $(u_1, u_2, v_1, \theta_1, \theta_2)$ with respect to
# the tool twist $(v_x, v_y, v_z, \omega_x, \omega_z)$ taken at $p_1$ on world axes ($p_1$ moves with $v$,
# $p_2 = p_1 + R\,o$ with $v + \omega\times(p_2 - p_1)$). It is built two ways: by brute force from the
# projection of both markers (tool orientation as xyz Euler angles, offset $o$ symbolic), and in
# closed form (point rows by differentiation; angle rows from the proved identities of P4 with the
# line direction $n = R o$). The two agree with each other and with
# `bvs_theory.vision.features.image_jacobian5`. Entries that vanish identically and entries that vanish
# only at special poses are read off the closed form.

# %%
from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from functools import lru_cache

import numpy as np
import sympy as sp
from numpy.typing import ArrayLike, NDArray

from bvs_theory.core.geometry import euler_xyz_to_matrix, pose_mm_deg_to_position_rotation
from bvs_theory.proofs.common import PAPER_P2_OFFSET_M, PAPER_POSES_MM_DEG, conclude, show
from bvs_theory.prove import symbolic as S
from bvs_theory.prove.prover import (
    PROVED,
    REFUTED,
    Counterexample,
    Finding,
    ProofResult,
    decide_identity,
    decide_sign,
    factor_signs,
)
from bvs_theory.vision.features import SELECT5_NAMES, image_jacobian5

__all__ = ["ID", "prove", "closed_form_jacobian", "brute_force_jacobian", "jacobian_function", "vanishing_table"]

ID = "pairing"
MODULE = "bvs_theory.proofs.pairing"
CLAIM = "one feature per axis: Js of (u1,u2,v1,th1,th2) w.r.t. (X,Y,Z,rotX,rotZ) is diagonal"
PAPER_EQUATION = "Figs. 7-8, eq. 25"
COLUMNS = ("v_x", "v_y", "v_z", "omega_x", "omega_z")
TOOL = sp.symbols("psi_t theta_t phi_t", real=True)
OFFSET = sp.ImmutableMatrix(sp.symbols("o_x o_y o_z", real=True))
N_VEC = sp.ImmutableMatrix(sp.symbols("n_x n_y n_z", real=True))
_E = [sp.Matrix([int(i == k) for i in range(3)]) for k in range(3)]
_TWIST = (_E[0], _E[1], _E[2], _E[0], _E[2])  # the axis of each column


# %%
@lru_cache(maxsize=1)
def closed_form_jacobian() -> tuple[sp.ImmutableMatrix, sp.ImmutableMatrix]:
    """Numerators and denominators of ``Js`` (rad for the angle rows), in terms of ``n = (n_x, n_y, n_z)``.

    Returns
    -------
    num, den : ImmutableMatrix, shape (5, 5)
        ``Js = num / den`` elementwise. Point rows: ``∂f/∂X_k``; rotation columns 0. Angle rows:
        ``a_x a_y (z_c·n) e_k·(n × r)`` (translation) and ``a_x a_y Zc r·(e_k|n|² - (e_k·n) n)``
        (rotation) over ``x² + y²`` of the tangent image direction.
    """
    num, den = sp.zeros(5, 5), sp.ones(5, 5)
    for row, name in enumerate(("u1", "u2", "v1")):
        for col in range(3):
            d = sp.factor(S.trig_reduce(sp.diff(S.feature(name), S.WORLD[col])))
            num[row, col], den[row, col] = sp.fraction(d)
    for row, cam in ((3, 1), (4, 2)):
        r = S.WORLD - S.camera_centre(cam)
        x, y = S.image_direction(cam, N_VEC)
        zc_n = S.camera_rotation(cam)[:, 2].dot(N_VEC)
        for col, e in enumerate(_TWIST):
            if col < 3:
                num[row, col] = S.a_x * S.a_y * zc_n * e.dot(N_VEC.cross(r))
            else:
                num[row, col] = S.a_x * S.a_y * S.depth(cam) * r.dot(e * N_VEC.dot(N_VEC) - e.dot(N_VEC) * N_VEC)
            den[row, col] = x**2 + y**2
    return sp.ImmutableMatrix(num), sp.ImmutableMatrix(den)


@lru_cache(maxsize=1)
def brute_force_jacobian() -> sp.ImmutableMatrix:
    """``Js`` (rad rows for angles) from the projection of both markers, unsimplified.

    Symbols: ``X_w, Y_w, Z_w`` (p1), tool Euler angles ``psi_t, theta_t, phi_t`` (``R = Rx Ry Rz``),
    offset ``o_x, o_y, o_z`` (tool frame), and the camera symbols.
    """
    p1 = sp.Matrix(S.WORLD)
    q = sp.Matrix(sp.symbols("q_x q_y q_z", real=True))  # stands for p2, substituted at the end
    d_p2 = S.euler_xyz(*TOOL) * OFFSET
    rows = []
    for name in ("u1", "u2", "v1"):
        f = S.feature(name)
        rows.append([sp.diff(f, S.WORLD[k]) for k in range(3)] + [0, 0])
    for cam in (1, 2):
        u1_, v1_ = S.pixel(S.camera_coordinates(cam, p1))
        u2_, v2_ = S.pixel(S.camera_coordinates(cam, q))
        a, b = u2_ - u1_, v2_ - v1_
        row = []
        for col, e in enumerate(_TWIST):
            dq = e if col < 3 else e.cross(q - p1)  # velocity of p2 for this unit twist
            dp = e if col < 3 else sp.zeros(3, 1)
            da = sum(sp.diff(a, p1[i]) * dp[i] + sp.diff(a, q[i]) * dq[i] for i in range(3))
            db = sum(sp.diff(b, p1[i]) * dp[i] + sp.diff(b, q[i]) * dq[i] for i in range(3))
            row.append((a * db - b * da) / (a**2 + b**2))
        rows.append(row)
    J = sp.Matrix(rows).subs({q[i]: p1[i] + d_p2[i] for i in range(3)})
    return sp.ImmutableMatrix(J)


def _args() -> list[sp.Symbol]:
    return [S.X_w, S.Y_w, S.Z_w, *TOOL, *OFFSET, S.x_1, S.y_1, S.z_1, S.x_2, S.y_2, S.z_2, S.psi_1, S.psi_2,
            S.a_x, S.a_y]


@lru_cache(maxsize=2)
def jacobian_function(which: str = "closed") -> Callable[..., NDArray[np.float64]]:
    """A NumPy function ``J(p1_m, euler_rad, offset_m, values=None) -> (5, 5)`` from the symbolic Jacobian.

    Parameters
    ----------
    which : {"closed", "brute"}
        Closed form (with ``n = R o``) or brute force.

    Returns
    -------
    callable
        ``p1_m`` (3,) in m, ``euler_rad`` (3,) xyz Euler angles, ``offset_m`` (3,) p2 in the tool
        frame, ``values`` camera symbols (default :data:`bvs_theory.prove.symbolic.PAPER_VALUES`); the
        result has rows (u1, u2, v1, th1, th2), columns (vx, vy, vz, wx, wz), in px/m, px/rad,
        deg/m, deg/rad like :func:`bvs_theory.vision.features.image_jacobian5`.
    """
    if which not in ("closed", "brute"):
        raise ValueError(f"which must be 'closed' or 'brute', got {which!r}")
    if which == "brute":
        fn = sp.lambdify(_args(), brute_force_jacobian(), modules="numpy")
    else:
        num, den = closed_form_jacobian()
        n_sub = dict(zip(N_VEC, S.euler_xyz(*TOOL) * OFFSET, strict=True))  # n = R o (not normalised)
        closed = num.subs(n_sub).multiply_elementwise(den.subs(n_sub).applyfunc(lambda x: 1 / x))
        fn = sp.lambdify(_args(), closed, modules="numpy")
    scale = np.array([1, 1, 1, 180 / np.pi, 180 / np.pi])[:, None]

    def evaluate(p1: ArrayLike, euler_rad: ArrayLike, offset_m: ArrayLike,
                 values: Mapping[sp.Symbol, float] | None = None) -> NDArray[np.float64]:
        v = {**S.PAPER_VALUES, **(values or {})}
        cams = [v[s] for s in (S.x_1, S.y_1, S.z_1, S.x_2, S.y_2, S.z_2, S.psi_1, S.psi_2, S.a_x, S.a_y)]
        return scale * np.array(fn(*np.asarray(p1, float), *np.asarray(euler_rad, float),
                                   *np.asarray(offset_m, float), *cams), dtype=float)

    return evaluate


def vanishing_table() -> list[tuple[str, str, str, str]]:
    """For each entry: (feature, twist column, "identically 0" / "special poses" / "never 0", factors)."""
    num, _ = closed_form_jacobian()
    positive = [S.a_x, S.a_y, S.depth(1), S.depth(2)]
    out = []
    for i, fname in enumerate(SELECT5_NAMES):
        for j, col in enumerate(COLUMNS):
            e = num[i, j]
            if S.is_identically_zero(e):
                out.append((fname, col, "identically 0", ""))
                continue
            sign, factors = factor_signs(e, positive)
            kind = "never 0" if sign is not None and not factors else "special poses"
            out.append((fname, col, kind, ", ".join(f"${sp.latex(f)} = 0$" for f in factors)))
    return out


# %%
def _numeric_check(n_random: int = 40, seed: int = 1) -> tuple[float, float]:
    """Largest relative difference of closed form and brute force vs ``image_jacobian5`` (paper rig)."""
    rig = S.rig_from_values({})
    rng = np.random.default_rng(seed)
    poses = [np.array(p) for p in PAPER_POSES_MM_DEG.values()]
    poses += [np.concatenate([rng.uniform([190, -490, 220], [730, -60, 460]), rng.uniform(-80, 80, 3)])
              for _ in range(n_random)]
    worst = [0.0, 0.0]
    for pose in poses:
        p, R = pose_mm_deg_to_position_rotation(pose)
        ref = image_jacobian5(rig, p, R, PAPER_P2_OFFSET_M)[0]
        eul = np.radians(pose[3:])
        assert np.allclose(euler_xyz_to_matrix(eul), R)
        for k, which in enumerate(("closed", "brute")):
            J = jacobian_function(which)(p, eul, PAPER_P2_OFFSET_M)
            worst[k] = max(worst[k], float(np.abs(J - ref).max() / np.abs(ref).max()))
    return worst[0], worst[1]


def _pose_metrics() -> tuple[list[tuple[str, float]], Counterexample]:
    rig = S.rig_from_values({})
    metrics, text, points, values = [], [], [], []
    for name, pose in PAPER_POSES_MM_DEG.items():
        p, R = pose_mm_deg_to_position_rotation(np.array(pose))
        J = image_jacobian5(rig, p, R, PAPER_P2_OFFSET_M)[0]
        d = np.abs(np.diag(J))
        ratio_v1 = abs(J[2, 1]) / d[2]
        ratio_th1 = abs(J[3, 4]) / d[3]
        ratio_th2 = abs(J[4, 3]) / d[4]
        A = np.diag(np.sign(np.diag(J))) @ J / d[None, :]  # S Js D^-1: normalised decoupled gains
        metrics += [(f"{name}: |J(v1, vy)| / |J(v1, vz)|", ratio_v1),
                    (f"{name}: |J(th1, wz)| / |J(th1, wx)|", ratio_th1),
                    (f"{name}: |J(th2, wx)| / |J(th2, wz)|", ratio_th2),
                    (f"{name}: min Re eig(S Js D^-1) (local stability of the paired controller)",
                     float(np.linalg.eigvals(A).real.min()))]
        text.append(f"{name}: J(th1, wx) = {J[3, 3]:.1f}, J(th1, wz) = {J[3, 4]:.1f} deg/rad")
        points.append(dict(zip(("X_mm", "Y_mm", "Z_mm", "psi_deg", "theta_deg", "phi_deg"), pose, strict=True)))
        values.append(float(ratio_th1))
    ce = Counterexample("the paper's poses (paper cameras, p2 80 mm on the tool z axis); value = |J(th1, wz)| / "
                        "|J(th1, wx)|, the off-diagonal over the diagonal entry of the th1 row; " + "; ".join(text),
                        tuple(points), tuple(values))
    return metrics, ce


# %%
def prove() -> ProofResult:
    """Closed-form 5 x 5 Jacobian, its zero pattern, and the verdict on "one feature per axis"."""
    t0 = time.perf_counter()
    num = closed_form_jacobian()[0]
    table = vanishing_table()
    off = [(i, j) for i in range(5) for j in range(5) if i != j]
    zero_findings = [decide_identity(f"J({SELECT5_NAMES[i]}, {COLUMNS[j]}) = 0", num[i, j], sp.Integer(0))
                     for i, j in off]
    refuted = [f for f in zero_findings if f.verdict == REFUTED]
    metrics, pose_ce = _pose_metrics()
    err_closed, err_brute = _numeric_check()
    f_main = Finding(claim=CLAIM, verdict=REFUTED if refuted else PROVED, expression="J_s",
                     counterexample=pose_ce if refuted else None, samples=len(off))
    proved_zero = [f for f in zero_findings if f.verdict == PROVED]
    f_block = Finding(claim="position rows independent of rotation at p1, v1 independent of X (7 zeros)",
                      verdict=PROVED if len(proved_zero) == 7 else REFUTED, expression="J_{ij} = 0",
                      samples=len(proved_zero))
    positive = [S.a_x, S.a_y, S.depth(1), S.depth(2)]
    f_diag = [decide_sign(f"diagonal J({SELECT5_NAMES[i]}, {COLUMNS[i]}) of one sign", num[i, i],
                          positive + ([sp.cos(S.psi_1), sp.cos(S.psi_2)] if i >= 3 else []))
              for i in range(5)]
    findings = (f_main, f_block, *f_diag, *refuted[:3])
    verdict = f_main.verdict
    rows = ["| feature | column | vanishes | where |", "|---|---|---|---|"]
    rows += [f"| ${sp.latex(sp.Symbol(a.replace('th', 'theta_')))}$ | ${sp.latex(sp.Symbol(b))}$ | {c} | {d} |"
             for a, b, c, d in table]
    derivation = (
        "Closed form (numerators; each entry is numerator / denominator, $r_i = p_1 - t_i$, $n = R\\,o$ the line "
        "direction, angle rows in rad):\n\n"
        f"$$J_s^{{\\text{{num}}}} = {sp.latex(num)}$$\n\n"
        "with denominators $Z_{ci}^2$ (point rows) and $x_i^2 + y_i^2$ (angle rows, the tangent image direction). "
        f"Numeric agreement with `image_jacobian5` at the four paper poses and 40 random poses: closed form "
        f"{err_closed:.1e}, brute force {err_brute:.1e} (largest difference / largest entry).\n\n"
        "Zero pattern (identically zero entries proved by SymPy; special poses are the zero sets of the factors "
        "whose sign the assumptions $a_x, a_y, Z_{ci} > 0$ leave open):\n\n" + "\n".join(rows) + "\n\n"
        "So $J_s$ is block lower-triangular: the point features never see rotations about $p_1$ and $v_1$ never "
        "sees $X$, but $u_1$ sees $Y, Z$ (unless $X_w = x_1$), $u_2$ sees $X, Z$ (unless $Y_w = y_2$), $v_1$ sees "
        "$Y$ (unless $Z_w = z_1$), and $\\theta_i$ see translations (unless $z_{ci}\\cdot n = 0$) and both "
        "rotations. $\\theta_1$'s own entry $r_1\\cdot(e_x - n_x n)$ is small when the line is nearly parallel to "
        "world $x$ (rotation about $X$ is then nearly a rotation about the line itself): at the paper's simulated "
        f"desired pose, with $p_2$ on the tool's $z$ axis, $\\theta_1$ responds {pose_ce.values[1]:.1f} times more to "
        "rot $Z$ than to rot $X$ (table below). 'One feature per axis' does not hold exactly anywhere in general; "
        "the pairing is a dominance heuristic whose quality depends on the pose.\n"
    )
    metrics = [("closed form vs image_jacobian5: max relative difference", err_closed),
               ("brute force vs image_jacobian5: max relative difference", err_brute), *metrics]
    assumptions = ("twist at p1 on world axes (as bvs_theory.vision.features)", "a_x, a_y > 0, both markers in front",
                   "generic tool orientation R (xyz Euler) and offset o")
    return conclude(id=ID, title="the pairing of Figures 7-8", claim=CLAIM, paper_equation=PAPER_EQUATION,
                    module=MODULE, started=t0, verdict=verdict, assumptions=assumptions,
                    closed_form=f"J_s^{{num}} = {sp.latex(num)}", derivation=derivation, findings=findings,
                    metrics=metrics, counterexample=f_main.counterexample)


# %%
if __name__ == "__main__":
    show(prove())  # the report: Markdown in a notebook, text in a terminal

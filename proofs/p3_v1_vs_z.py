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
# # P3: $v_1$ is monotone in $Z_w$ (paper Property 3, eqs. 14-19)
#
# With $Y_{c1} = \sin\psi_1 (Y_w - y_1) - \cos\psi_1 (Z_w - z_1)$ and
# $Z_{c1} = \cos\psi_1 (Y_w - y_1) + \sin\psi_1 (Z_w - z_1)$ *both* depend on $Z_w$, and the paper
# only reaches a fixed sign after a small-tilt approximation (eqs. 16-18, $0 \le \psi_1 \le 20°$).
# The exact difference needs no approximation: $\cos\psi_1 Z'_{c1} + \sin\psi_1 Y'_{c1} = Y_w - y_1$, so
#
# $$\Delta v_1 = -\frac{a_y\,\Delta\,(Y_w - y_1)}{Z'_{c1}\,Z_{c1}},\qquad
#   \frac{\partial v_1}{\partial Z_w} = -\frac{a_y (Y_w - y_1)}{Z_{c1}^2}$$
#
# for **any** tilt. $Y_w - y_1$ does not change along the move, so $v_1$ is strictly monotone on
# every vertical line with $Y_w \ne y_1$ (constant on the plane $Y_w = y_1$), decreasing on the
# half-space $Y_w > y_1$ and increasing on $Y_w < y_1$: one fixed direction only on a half-space.
# In image terms $Y_w - y_1 = Z'_{c1}(\cos\psi_1 + \sin\psi_1 (v'_1 - v_0)/a_y)$: the condition is that
# the pixel row is above the image of the vertical vanishing point, which for the paper's camera
# holds over the whole image as long as $|\psi_1| < \arctan(a_y / \max(v_0, R_2 - v_0)) = 81.5°$.

# %%
from __future__ import annotations

import math
import time
from functools import lru_cache

import numpy as np
import sympy as sp

from bvs_theory.core.geometry import pose_mm_deg_to_position_rotation
from bvs_theory.proofs.common import PAPER_POSES_MM_DEG, conclude, general_orientation, latex_block, show
from bvs_theory.prove import symbolic as S
from bvs_theory.prove.prover import Counterexample, ProofResult, combine, decide_identity, point_monotonicity

__all__ = ["ID", "prove", "approximation_error", "critical_tilt_deg"]

ID = "P3"
MODULE = "bvs_theory.proofs.p3_v1_vs_z"
CLAIM = "v1 strictly monotone in Z_w, one direction, any tilt (Zc1 > 0, a_y > 0)"
PAPER_EQUATION = "Property 3, eqs. 14-19"
CONDITION = ("Y_w != y_1 (direction -sign(Y_w - y_1)); Y_w > y_1 over the whole image of the paper "
             "camera for |psi1| < 81.5 deg")

# %% [markdown]
# ## The paper's approximation (eqs. 16-19, reconstructed)
#
# Eq. 16: $d_y = S_2/R_2$, so $a_y = f R_2/S_2$; eq. 17: $Y_{c1}/Z_{c1} = (v - v_0) S_2 / (R_2 f)$, small
# because "the numerator $f R_2$ is far greater than the denominator"; eq. 18: with $\psi_1$ and
# $\Delta$ small, $Z_{c1} \approx Z'_{c1}$. Dropping those two $\sin\psi_1$ terms gives (19)
# $\Delta v_1 \approx -a_y\cos\psi_1\,\Delta/Z'_{c1}$ (variant *a*), or $-a_y\Delta/Z'_{c1}$ with
# $\cos\psi_1 \approx 1$ too (variant *b*). Writing $\tilde y = Y'_{c1}/Z'_{c1} = (v'_1 - v_0)/a_y$,
# the exact ratio is
#
# $$\frac{\Delta v_1^{(a)}}{\Delta v_1} = \frac{\cos\psi_1\,Z_{c1}}{Y_w - y_1}
#   = \frac{1 + \sin\psi_1\,\Delta/Z'_{c1}}{1 + \tan\psi_1\,\tilde y},\qquad
#   \frac{\Delta v_1^{(b)}}{\Delta v_1} = \frac{1}{\cos\psi_1}\,\frac{\Delta v_1^{(a)}}{\Delta v_1}.$$


# %%
@lru_cache(maxsize=1)
def camera_frame_ratio() -> tuple[sp.Expr, sp.Symbol, sp.Symbol]:
    """``Δv1(a) / Δv1`` in terms of ``ỹ = Y'c1/Z'c1`` and ``ρ = Δ/Z'c1`` (exact, any tilt)."""
    Zp, Yp = sp.symbols("Z'_{c1} Y'_{c1}", positive=True)
    yt, rho = sp.Symbol("\\tilde{y}", real=True), sp.Symbol("rho", real=True)
    c, s = sp.cos(S.psi_1), sp.sin(S.psi_1)
    # Invert the camera frame: Y_w - y_1 = c Z'c + s Y'c, Z_w - z_1 = s Z'c - c Y'c.
    to_cam = {S.Y_w: S.y_1 + c * Zp + s * Yp, S.Z_w: S.z_1 + s * Zp - c * Yp}
    exact = S.feature_difference("v1", "Z").subs(to_cam)
    approx = -S.a_y * c * S.Delta / Zp
    ratio = S.trig_reduce(approx / exact).subs({Yp: yt * Zp, S.Delta: rho * Zp})
    return sp.simplify(ratio), yt, rho


def approximation_error(psi_deg: np.ndarray, v_px: np.ndarray, step_over_depth: np.ndarray | float = 0.0,
                        variant: str = "a") -> np.ndarray:
    """Relative error ``Δv1(approx)/Δv1 - 1`` of the paper's eq. 19 (paper camera: a_y, v_0).

    Parameters
    ----------
    psi_deg : array_like
        Tilt of camera 1 (deg).
    v_px : array_like
        Image row of the point before the move (px).
    step_over_depth : array_like or float
        ``Δ / Z'c1`` (0 for the derivative).
    variant : {"a", "b"}
        "a" keeps ``cos ψ1``; "b" also sets ``cos ψ1 = 1``.
    """
    if variant not in ("a", "b"):
        raise ValueError(f"variant must be 'a' or 'b', got {variant!r}")
    ratio_expr, yt, rho = camera_frame_ratio()
    if variant == "b":
        ratio_expr = ratio_expr / sp.cos(S.psi_1)
    fn = sp.lambdify((S.psi_1, yt, rho), ratio_expr, modules="numpy")
    y = (np.asarray(v_px, dtype=float) - S.PAPER_VALUES[S.v_0]) / S.PAPER_VALUES[S.a_y]
    return np.asarray(fn(np.radians(psi_deg), y, step_over_depth), dtype=float) - 1.0


def critical_tilt_deg(a_y: float, v_0: float, height_px: float) -> float:
    """Largest ``|ψ1|`` (deg) for which ``Y_w > y_1`` holds at every pixel row (both tilt signs)."""
    return math.degrees(min(math.atan2(a_y, height_px - v_0), math.atan2(a_y, v_0)))


def _steep_counterexample() -> Counterexample:
    """Two pixels inside the image of a steep camera (ψ1 = -85°) where Δv1 has opposite signs."""
    psi = math.radians(-85.0)
    values = {S.psi_1: psi, S.x_1: 0.0, S.y_1: 0.0, S.z_1: 2.0, S.Delta: 0.01}
    rig = S.rig_from_values(values)
    R, t = rig.camera1.R_wc, rig.camera1.t_wc_m
    k = rig.camera1.intrinsics
    points, vals, nums = [], [], []
    for v in (k.v0_px, 700.0):  # the image centre row, and a row below the vertical vanishing line
        ray = R @ np.array([0.0, (v - k.v0_px) / k.ay_px, 1.0])
        P = t + 1.0 * ray  # depth Zc = 1 m
        pt = {**values, S.X_w: P[0], S.Y_w: P[1], S.Z_w: P[2]}
        sym = float(S.feature_difference("v1", "Z").subs({**S.PAPER_VALUES, **pt}))
        points.append({str(s): round(float(x), 6) for s, x in pt.items()})
        vals.append(sym)
        nums.append(S.numeric_feature_difference("v1", "Z", pt))
    text = ("camera 1 tilted psi1 = -85 deg at (0, 0, 2) m, points at depth 1 m on the rows v = 384 and v = 700 "
            "px (both inside the 768-row image): a +10 mm move along Z_w changes v1 in opposite directions")
    return Counterexample(text, tuple(points), tuple(vals), tuple(nums))


def _paper_pose_errors() -> list[tuple[str, float]]:
    rig = S.rig_from_values({})
    out = []
    for name, pose in PAPER_POSES_MM_DEG.items():
        p, _ = pose_mm_deg_to_position_rotation(np.array(pose))
        uv, depth = rig.camera1.project(p)
        err = approximation_error(-20.0, uv[1], 0.0)
        err10 = approximation_error(-20.0, uv[1], 0.01 / depth)
        out += [(f"{name}: v1 = {uv[1]:.1f} px, eq. 19a relative error (derivative)", float(err)),
                (f"{name}: eq. 19a relative error, 10 mm step", float(err10))]
    return out


# %%
def prove() -> ProofResult:
    """Exact ``Δv1(ΔZ_w)``, its exact condition, and the error of the paper's approximation."""
    t0 = time.perf_counter()
    delta = S.feature_difference("v1", "Z")
    prev, cur = S.previous_depth("v1"), S.current_depth("v1", "Z")
    f_exact = decide_identity("Δv1 = -a_y Δ (Y_w - y_1) / (Z'c1 Zc1), any tilt", delta,
                              -S.a_y * S.Delta * (S.Y_w - S.y_1) / (prev * cur))
    dv_dz = sp.diff(S.feature("v1"), S.Z_w)
    f_deriv = decide_identity("dv1/dZ_w = -a_y (Y_w - y_1) / Zc1^2", dv_dz, -S.a_y * (S.Y_w - S.y_1) / prev**2)
    f_uncond = point_monotonicity("v1", "Z", claim=CLAIM)
    f_pos = point_monotonicity("v1", "Z", condition=(S.Y_w - S.y_1,), claim="the same on the half-space Y_w > y_1")
    f_neg = point_monotonicity("v1", "Z", condition=(S.y_1 - S.Y_w,), claim="the same on the half-space Y_w < y_1")
    f_paper = point_monotonicity("v1", "Z", expected_sign=-1,
                                 claim="paper eq. 19's direction (v1 decreasing in Z_w) for every visible point")
    v1 = S.feature("v1")
    f_image = decide_identity("Y_w - y_1 = Z'c1 (cos psi1 + sin psi1 (v1 - v0)/a_y)", S.Y_w - S.y_1,
                              prev * (sp.cos(S.psi_1) + sp.sin(S.psi_1) * (v1 - S.v_0) / S.a_y))
    f_general, general_md, metrics = general_orientation("v1", "Z")
    verdict, _ = combine(f_uncond, [f_pos, f_neg])
    ratio = camera_frame_ratio()[0]
    steep = _steep_counterexample()
    counterexample = steep if verdict != "proved" else None  # in-image; finding 3 has a sampled one too

    psi = np.linspace(0.0, 20.0, 201)[:, None, None]
    rows = np.linspace(0.0, S.PAPER_IMAGE_SIZE_PX[1], 193)[None, :, None]
    steps = np.linspace(-0.01, 0.01, 21)[None, None, :]
    err_a0, err_b0 = approximation_error(psi, rows, 0.0), approximation_error(psi, rows, 0.0, "b")
    err_a = approximation_error(psi, rows, steps)
    crit = critical_tilt_deg(S.PAPER_VALUES[S.a_y], S.PAPER_VALUES[S.v_0], S.PAPER_IMAGE_SIZE_PX[1])
    exact_px = S.PAPER_VALUES[S.a_y] * math.cos(math.radians(20)) * 0.01 / 1.9
    metrics = [
        ("critical |psi1| (deg) keeping Y_w > y_1 over the paper image", crit),
        ("eq. 19a max |relative error|, 0 <= psi1 <= 20 deg, whole image, derivative", float(np.abs(err_a0).max())),
        ("eq. 19a max |relative error|, same, steps |Δ| <= 1 % of depth", float(np.abs(err_a).max())),
        ("eq. 19b (cos psi1 = 1) max |relative error|, derivative", float(np.abs(err_b0).max())),
        ("eq. 19a error (px) of a 10 mm step at depth 1.9 m, worst row, psi1 = 20 deg",
         float(exact_px * np.abs(err_a0[-1]).max())),
        *[(f"eq. 19a max |relative error| over the image at |psi1| = {d} deg",
           float(np.abs(approximation_error(d, rows, 0.0)).max())) for d in (30, 45, 60, 80)],
        *_paper_pose_errors(),
        *metrics,
    ]
    findings = (f_exact, f_deriv, f_uncond, f_pos, f_neg, f_paper, f_image, f_general)
    aliases = S.depth_aliases("v1", "Z")
    derivation = (
        "Symbols: $(X_w, Y_w, Z_w)$ is the previous point, the current one is $P'_w + \\Delta e_z$.\n\n"
        + latex_block("\\Delta v_1", delta.subs(aliases))
        + latex_block("Z'_{c1}", prev) + latex_block("Z_{c1}", cur)
        + "$Y_w - y_1$ is the only factor whose sign the assumptions leave open, so the exact condition is "
          "$Y_w \\neq y_1$ with direction $-\\operatorname{sign}(Y_w - y_1)$; the prover proves each half-space "
          "and refutes the unconditional claim (and the paper's fixed direction) with points where the point is "
          "in front of the camera but below and behind it ($Y_w < y_1$).\n\n"
          "In image terms (identity proved below) $Y_w - y_1 = Z'_{c1}(\\cos\\psi_1 + \\sin\\psi_1 (v'_1 - v_0)/a_y)$: "
          "over the image rows $0 \\le v \\le R_2$ it stays positive iff "
          f"$|\\psi_1| < \\arctan(a_y/\\max(v_0, R_2 - v_0))$ = {crit:.2f}° for the paper's camera. So the paper's "
          "restriction $0 \\le \\psi_1 \\le 20°$ is not needed for monotonicity inside the image; a steep camera "
          "does break it inside the image (counterexample below).\n\n"
          "**The approximation.** Exact ratio of eq. 19a to the exact difference, with "
          "$\\tilde y = Y'_{c1}/Z'_{c1}$ and $\\rho = \\Delta/Z'_{c1}$:\n\n"
        + latex_block("\\frac{\\Delta v_1^{(a)}}{\\Delta v_1}", ratio)
        + "It is 1 only for $\\psi_1 = 0$ or $\\tilde y = \\rho\\cos\\psi_1$. Its sign is that of $Y_w - y_1$: the "
          "approximation has the wrong sign on the half-space $Y_w < y_1$. Over the paper's range "
          "$0 \\le \\psi_1 \\le 20°$ and the whole paper image ($|\\tilde y| \\le S_2/(2f) = 0.15$) the relative "
          f"error reaches {np.abs(err_a0).max():.2%} (variant a, derivative), {np.abs(err_a).max():.2%} with steps up "
          f"to 1 % of the depth, and {np.abs(err_b0).max():.2%} (variant b, $\\cos\\psi_1 \\approx 1$); it grows "
          "like $\\tan\\psi_1\\,\\tilde y$ (table below).\n\n"
        + "In-image counterexample for a steep camera:\n\n"
        + "\n".join(f"- pixel row {(384, 700)[i]}: point {p['X_w']:.3f}, {p['Y_w']:.3f}, "
                    f"{p['Z_w']:.3f} m, Δv1 = {steep.values[i]:+.3f} px (NumPy: {steep.numeric[i]:+.3f})"
                    for i, p in enumerate(steep.points))
        + "\n\n" + general_md
    )
    assumptions = ("Z'c1 > 0 and Zc1 > 0", "a_y > 0", "ideal camera 1, any tilt psi1 (no small-angle assumption)")
    return conclude(id=ID, title="v1 is monotone in Z_w (exact, any tilt)", claim=CLAIM,
                    paper_equation=PAPER_EQUATION, module=MODULE, started=t0, verdict=verdict,
                    assumptions=assumptions, closed_form=f"\\Delta v_1 = {sp.latex(delta.subs(aliases))}",
                    derivation=derivation, findings=findings, metrics=metrics,
                    condition=CONDITION if verdict != "refuted" else None, stated_condition=CONDITION,
                    counterexample=counterexample, delta=delta)


# %%
if __name__ == "__main__":
    show(prove())  # the report: Markdown in a notebook, text in a terminal

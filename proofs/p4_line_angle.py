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
# # P4: the image angle of the line is piecewise monotone (paper Property 4, eqs. 20-24)
#
# The paper writes the direction of the line $p_1p_2$ in spherical coordinates,
# $n(\phi, \varphi) = (\sin\varphi\cos\phi, \sin\varphi\sin\phi, \cos\varphi)$ ($\varphi$: angle to world
# $z$, $\phi$: azimuth), projects it onto the image plane and argues with $\theta = \arctan(a)$,
# $\arctan$ increasing, that $\theta$ is monotone in $\varphi$ on pieces set by the quadrant of
# $\phi$; "by homogeneity" the same holds for the angle to world $x$.
#
# **Orthographic (the paper's argument).** The image direction of $n$ is
# $(x, y) = (a_x d_x, a_y d_y)$, $d = R_{wc}^T n$, and $\theta = \operatorname{atan2}(y, x)$, so
# $d\theta/d\varphi = (x y' - y x')/(x^2 + y^2)$. SymPy gives the numerators exactly:
# camera 1 $a_x a_y\cos\psi_1\cos\phi$, camera 2 $-a_x a_y\cos\psi_2\sin\phi$. With $|\psi_i| < 90°$:
# $\theta_1$ increases with $\varphi$ for $\phi \in (-90°, 90°)$ (quadrants I, IV) and decreases for
# $\phi \in (90°, 270°)$; $\theta_2$ decreases for $\phi \in (0°, 180°)$ and increases for
# $\phi \in (180°, 360°)$; on the boundaries $\theta$ does not change at all.
#
# **Perspective.** The segment from $p_1$ to $p_2 = p_1 + L n$ (both in front) has the angle of the
# tangent $(a_x(Z_c d_x - X_c d_z), a_y(Z_c d_y - Y_c d_z))$ at $p_1$, and for a rotation of the line
# about $p_1$ with angular velocity $\omega$
#
# $$\dot\theta = \frac{a_x a_y Z_c\; r\cdot\big(\omega |n|^2 - (\omega\cdot n) n\big)}{x^2 + y^2},
#   \qquad r = p_1 - t_i,$$
#
# so $d\theta_i/d\varphi \propto Z_{ci}\, r\cdot e_\phi = Z_{ci}\,\rho_i \sin(\beta_i - \phi)$ with $\beta_i$ the
# azimuth of the viewing ray to $p_1$. The pieces survive, but their boundaries move from the
# optical axis' azimuth to the ray's, which depends on where the line is; and $\theta$ now also
# changes when the line translates, at a rate $\propto (z_c\cdot n)\,e_k\cdot(n\times r)$.

# %%
from __future__ import annotations

import time

import numpy as np
import sympy as sp

from bvs_theory.core.geometry import pose_mm_deg_to_position_rotation, wrap_deg
from bvs_theory.proofs.common import PAPER_P2_OFFSET_M, PAPER_POSES_MM_DEG, conclude, latex_block, show
from bvs_theory.prove import symbolic as S
from bvs_theory.prove.prover import CONDITIONAL, Finding, ProofResult, combine, decide_identity, decide_sign
from bvs_theory.vision.features import image_jacobian5

__all__ = ["ID", "prove", "rotation_rate_identity", "boundary_shift_deg"]

ID = "P4"
MODULE = "bvs_theory.proofs.p4_line_angle"
CLAIM = "theta_i piecewise monotone in the line's angle to z (and to x), pieces by azimuth quadrant"
PAPER_EQUATION = "Property 4, eqs. 20-24"

N_VEC = sp.ImmutableMatrix(sp.symbols("n_x n_y n_z", real=True))
OMEGA = sp.ImmutableMatrix(sp.symbols("omega_x omega_y omega_z", real=True))


# %%
def rotation_rate_identity(camera: int):
    """Prove ``x y' - y x' = a_x a_y Zc r·(ω|n|² - (ω·n)n)`` for ``n' = ω × n`` (generic n, ω)."""
    x, y = S.image_direction(camera, N_VEC)
    dn = OMEGA.cross(N_VEC)
    grad = lambda f: sp.Matrix([sp.diff(f, c) for c in N_VEC])  # noqa: E731
    lhs = sp.expand(x * grad(y).dot(dn) - y * grad(x).dot(dn))
    r = S.WORLD - S.camera_centre(camera)
    rhs = S.a_x * S.a_y * S.depth(camera) * r.dot(OMEGA * N_VEC.dot(N_VEC) - OMEGA.dot(N_VEC) * N_VEC)
    return decide_identity(f"camera {camera}: rotation rate of theta_{camera} about p1 (generic n, omega)", lhs, rhs)


def boundary_shift_deg(camera: int, grid: int = 33) -> float:
    """Largest shift (deg) of the perspective piece boundary from the orthographic one over the image.

    The boundary is the azimuth ``β`` of the viewing ray (mod 180°); orthographically it is that
    of the optical axis (90° for camera 1, 0° for camera 2). Paper cameras (:data:`PAPER_VALUES`).
    """
    rig = S.rig_from_values({})
    cam = rig.cameras[camera - 1]
    k = cam.intrinsics
    u, v = np.meshgrid(np.linspace(0, k.width_px, grid), np.linspace(0, k.height_px, grid))
    rays = np.stack([(u - k.u0_px) / k.ax_px, (v - k.v0_px) / k.ay_px, np.ones_like(u)], axis=-1) @ cam.R_wc.T
    beta = np.degrees(np.arctan2(rays[..., 1], rays[..., 0]))
    axis = 90.0 if camera == 1 else 0.0
    shift = wrap_deg(2.0 * (beta - axis)) / 2.0  # mod 180
    return float(np.abs(shift).max())


def _orthographic(camera: int, polar_axis: str, compact: sp.Expr, tilt_ok: sp.Expr,
                  pieces: list[tuple[sp.Expr, ...]]) -> list[Finding]:
    x, y = S.image_direction(camera, S.unit_direction(axis=polar_axis), None)
    num = S.angle_rate_numerator(x, y, S.varphi)  # d theta/d varphi = num / (x^2 + y^2)
    label = f"orthographic theta_{camera} vs angle to {polar_axis.lower()}"
    ident = decide_identity(f"{label}: numerator", num, compact)
    assume = [S.a_x, S.a_y, tilt_ok]
    everywhere = decide_sign(f"{label}: one direction for every azimuth", compact, assume)
    parts = [decide_sign(f"{label}: one direction on the piece " + ", ".join(f"{sp.sstr(c)} > 0" for c in piece),
                         compact, assume, condition=list(piece)) for piece in pieces]
    return [ident, everywhere, *parts]


def _perspective(camera: int):
    x, y = S.image_direction(camera, S.unit_direction())
    num = S.angle_rate_numerator(x, y, S.varphi)
    t = S.CAMERA_CENTRES[camera - 1]
    along = (S.Y_w - t[1]) * sp.cos(S.phi) - (S.X_w - t[0]) * sp.sin(S.phi)  # r . e_phi = rho sin(beta - phi)
    zc = S.depth(camera)
    compact = S.a_x * S.a_y * zc * along
    ident = decide_identity(f"perspective theta_{camera}: numerator = a_x a_y Zc r.e_phi", num, compact)
    assume = [S.a_x, S.a_y, zc]
    ortho_piece = sp.cos(S.phi) if camera == 1 else -sp.sin(S.phi)
    display = {zc: sp.Symbol(f"Z_{{c{camera}}}")}
    survives = decide_sign(f"perspective theta_{camera}: the orthographic piece {sp.sstr(ortho_piece)} > 0 still "
                           "gives one direction", compact, assume, condition=[ortho_piece], display=display)
    pieces = [decide_sign(f"perspective theta_{camera}: one direction where {s}r.e_phi > 0", compact, assume,
                          condition=[sgn * along], display=display) for s, sgn in (("", 1), ("-", -1))]
    return compact, [ident, survives, *pieces]


def _translation(camera: int):
    x, y = S.image_direction(camera, N_VEC)
    num = S.angle_rate_numerator(x, y, S.X_w)
    r = S.WORLD - S.camera_centre(camera)
    zc_n = S.camera_rotation(camera)[:, 2].dot(N_VEC)
    compact = S.a_x * S.a_y * zc_n * sp.Matrix([1, 0, 0]).dot(N_VEC.cross(r))
    ident = decide_identity(f"theta_{camera} under translation along X_w: numerator", num, compact)
    still = decide_identity(f"theta_{camera} independent of the line's position (orthographic claim)", num,
                            sp.Integer(0))
    return compact, [ident, still]


def _translation_sensitivity() -> list[tuple[str, float]]:
    rig = S.rig_from_values({})
    out = []
    for name, pose in PAPER_POSES_MM_DEG.items():
        p, R = pose_mm_deg_to_position_rotation(np.array(pose))
        J = image_jacobian5(rig, p, R, PAPER_P2_OFFSET_M)[0]
        out.append((f"{name}: max |d theta_i / d translation| (deg per 10 mm)", float(np.abs(J[3:, :3]).max() / 100)))
    return out


# %%
def prove() -> ProofResult:
    """Orthographic pieces (exact intervals) and what survives under perspective."""
    t0 = time.perf_counter()
    c1, c2 = sp.cos(S.psi_1), sp.cos(S.psi_2)
    cp, sph = sp.cos(S.phi), sp.sin(S.phi)
    s2 = sp.sin(S.psi_2)
    o1 = _orthographic(1, "Z", S.a_x * S.a_y * c1 * cp, c1, [(cp,), (-cp,)])
    o2 = _orthographic(2, "Z", -S.a_x * S.a_y * c2 * sph, c2, [(sph,), (-sph,)])
    oh = _orthographic(1, "X", -S.a_x * S.a_y * sp.cos(S.phi + S.psi_1), c1,
                       [(sp.cos(S.phi + S.psi_1),), (-sp.cos(S.phi + S.psi_1),)])
    oh2 = _orthographic(2, "X", -S.a_x * S.a_y * s2 * sph, c2, [(s2, sph), (s2, -sph)])
    master = [rotation_rate_identity(1), rotation_rate_identity(2)]
    p1c, persp1 = _perspective(1)
    p2c, persp2 = _perspective(2)
    t1c, trans1 = _translation(1)
    findings = (*o1, *o2, *oh, *oh2, *master, *persp1, *persp2, *trans1)
    conditional = [*o1[2:], *o2[2:], *oh[2:], *oh2[2:], *persp1[2:], *persp2[2:]]
    verdict, counterexample = combine(o1[1], conditional)
    shift1, shift2 = boundary_shift_deg(1), boundary_shift_deg(2)
    condition = (f"orthographic: cos(phi) != 0 (cam 1), sin(phi) != 0 (cam 2); perspective: sin(beta_i - phi) != 0, "
                 f"beta_i = azimuth of the ray to p1 (boundary shifts up to {shift1:.1f} / {shift2:.1f} deg)")
    tan_theta = sp.simplify((sp.Symbol("y") / sp.Symbol("x")).subs(
        {sp.Symbol("x"): S.image_direction(1, S.unit_direction(), None)[0],
         sp.Symbol("y"): S.image_direction(1, S.unit_direction(), None)[1]}).subs(S.psi_1, 0))
    derivation = (
        "**Orthographic, camera 1 (the paper's eqs. 21-24).** For $\\psi_1 = 0$:\n\n"
        + latex_block("a = \\tan\\theta_1", tan_theta)
        + latex_block("\\frac{da}{d\\varphi}", sp.simplify(sp.diff(tan_theta, S.varphi)))
        + "so $\\theta_1 = \\arctan a$ (on each half-plane of $x$) is monotone with the sign of $\\cos\\phi$. "
          "For any tilt the atan2 numerator is (identity proved)\n\n"
        + latex_block("x y' - y x'", S.a_x * S.a_y * c1 * cp)
        + "The prover refutes one direction for every azimuth and proves each piece: increasing on "
          "$\\cos\\phi > 0$, decreasing on $\\cos\\phi < 0$ (given $\\cos\\psi_1 > 0$). Camera 2: "
        + f"${sp.latex(-S.a_x * S.a_y * c2 * sph)}$, pieces $\\sin\\phi \\gtrless 0$.\n\n"
        "**Homogeneity (angle to world $x$).** With $n = (\\cos\\varphi, \\sin\\varphi\\sin\\phi, "
        "\\sin\\varphi\\cos\\phi)$ ($\\phi$ from $z$ towards $y$), camera 1 gives "
        f"${sp.latex(-S.a_x * S.a_y * sp.cos(S.phi + S.psi_1))}$: piecewise monotone, pieces set by the quadrant of "
        "$\\phi + \\psi_1$ (not of $\\phi$ unless $\\psi_1 = 0$). Camera 2 gives "
        f"${sp.latex(-S.a_x * S.a_y * sp.sin(S.psi_2) * sph)}$: it vanishes identically for the orthogonal "
        "configuration $\\psi_2 = 0$ (camera 2 cannot see the angle to $x$ at all there); for $\\psi_2 = 60°$ it "
        "is monotone with pieces $\\sin\\phi \\gtrless 0$ (given $\\sin\\psi_2 > 0$).\n\n"
        "**Perspective.** The master identity (both cameras, generic $n$ and $\\omega$) is proved below. For the "
        "polar angle it gives (identity proved)\n\n"
        + latex_block("x y' - y x'\\;(\\text{camera 1})", p1c.subs(S.depth(1), sp.Symbol("Z_{c1}")))
        + latex_block("x y' - y x'\\;(\\text{camera 2})", p2c.subs(S.depth(2), sp.Symbol("Z_{c2}")))
        + "$(Y_w - y_i)\\cos\\phi - (X_w - x_i)\\sin\\phi = \\rho_i\\sin(\\beta_i - \\phi)$. The orthographic "
          "pieces are refuted under perspective (a counterexample with $\\cos\\phi > 0$ and the opposite "
          "direction exists); the pieces $\\sin(\\beta_i - \\phi) \\gtrless 0$ are proved. Over the paper's images "
          f"the boundary moves by up to {shift1:.1f}° (camera 1) and {shift2:.1f}° (camera 2) from the orthographic "
          "one: within that band of azimuths the orthographic rule gives the wrong direction.\n\n"
          "**Position dependence.** Under translation along $X_w$ (identity proved)\n\n"
        + latex_block("x y' - y x'", t1c)
        + "which is zero only when the line is parallel to the image plane ($z_c\\cdot n = 0$) or for special "
          "positions: the orthographic claim that $\\theta$ depends on the direction only is refuted.\n"
    )
    metrics = [("perspective boundary shift, camera 1 image (deg)", shift1),
               ("perspective boundary shift, camera 2 image (deg)", shift2),
               *_translation_sensitivity()]
    assumptions = ("|psi_i| < 90 deg (cos psi_i > 0, upright cameras)", "a_x, a_y > 0",
                   "theta is followed continuously (unwrapped); the wrapped value jumps at +-180 deg",
                   "perspective: both markers in front (Zc > 0); segment not degenerate (x^2 + y^2 > 0)")
    return conclude(id=ID, title="the line angle is piecewise monotone", claim=CLAIM, paper_equation=PAPER_EQUATION,
                    module=MODULE, started=t0, verdict=verdict, assumptions=assumptions,
                    closed_form="\\frac{d\\theta_1}{d\\varphi} = \\frac{a_x a_y Z_{c1}\\,(p_1 - t_1)\\cdot e_\\phi}"
                                "{x^2 + y^2}",
                    derivation=derivation, findings=findings, metrics=metrics,
                    condition=condition if verdict == CONDITIONAL else None, counterexample=counterexample)


# %%
if __name__ == "__main__":
    show(prove())  # the report: Markdown in a notebook, text in a terminal

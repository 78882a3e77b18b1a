"""Shared pieces of the proof notebooks: Markdown rendering and field-of-view checks.

Not a notebook itself. Everything here is pure: it renders :class:`~bvs_theory.prove.prover.Finding`
objects to Markdown + LaTeX and evaluates half-space conditions over an image.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import sympy as sp
from numpy.typing import ArrayLike

from bvs_theory.prove.prover import Counterexample, Finding, ProofResult
from bvs_theory.vision.camera import Intrinsics

__all__ = ["latex_block", "counterexample_md", "findings_md", "metrics_md", "assemble", "show",
           "halfspace_over_image", "general_orientation", "PAPER_INTRINSICS", "PAPER_POSES_MM_DEG",
           "PAPER_P2_OFFSET_M"]

PAPER_INTRINSICS = Intrinsics.from_sensor((1024, 768), (4.8, 3.6), 12.0)
#: Findings' expressions longer than this (LaTeX characters) are not repeated in the report.
_MAX_LATEX = 900


def latex_block(lhs: str, expr: sp.Expr | str) -> str:
    """A display-math line ``$$lhs = expr$$``."""
    body = expr if isinstance(expr, str) else sp.latex(expr)
    return f"$$\n{lhs} = {body}\n$$\n"


def counterexample_md(ce: Counterexample | None) -> str:
    """Markdown table of a counterexample's points, values and numeric confirmation."""
    if ce is None:
        return ""
    names = sorted({k for p in ce.points for k in p})
    head = "| point | " + " | ".join(f"${sp.latex(sp.Symbol(n))}$" for n in names) + " | value | numeric |"
    rows = [head, "|" + "---|" * (len(names) + 3)]
    for i, p in enumerate(ce.points):
        num = "" if ce.numeric is None else f"{ce.numeric[i]:.6g}"
        rows.append(f"| {chr(65 + i)} | " + " | ".join(f"{p[n]:.6g}" if n in p else "" for n in names)
                    + f" | {ce.values[i]:.6g} | {num} |")
    note = ("" if ce.numeric is None else
            "\n\n*numeric*: the same quantity computed by the NumPy camera code (`bvs_theory.vision.camera`).")
    return f"Counterexample: {ce.text}.\n\n" + "\n".join(rows) + note + "\n"


def findings_md(findings: Sequence[Finding]) -> str:
    """Summary table and details of the findings of a proof."""
    out = ["| # | claim | verdict | sign | feasible samples |", "|---|---|---|---|---|"]
    for i, f in enumerate(findings, 1):
        sign = "" if f.sign is None else f"{f.sign:+d}"
        out.append(f"| {i} | {f.claim} | **{f.verdict}** | {sign} | {f.samples} |")
    out.append("")
    for i, f in enumerate(findings, 1):
        out.append(f"**{i}. {f.claim}** — *{f.verdict}*.\n")
        shown = f.expression if len(f.expression) <= _MAX_LATEX else "\\text{(long; see the derivation)}"
        out.append(f"Decided expression: ${shown}$.\n")
        if f.assumptions:
            out.append("Assumptions (each $> 0$): " + ", ".join(f"${a}$" for a in f.assumptions) + ".\n")
        if f.condition:
            out.append("Condition (each $> 0$): " + ", ".join(f"${c}$" for c in f.condition) + ".\n")
        if f.undetermined:
            out.append("Factors whose sign the assumptions do not fix: "
                       + ", ".join(f"${sp.latex(u)}$" for u in f.undetermined) + ".\n")
        if f.counterexample is not None:
            out.append(counterexample_md(f.counterexample))
    return "\n".join(out) + "\n"


def metrics_md(metrics: Sequence[tuple[str, float]]) -> str:
    """Two-column Markdown table of named numbers."""
    if not metrics:
        return ""
    return "\n".join(["| quantity | value |", "|---|---|", *(f"| {k} | {v:.6g} |" for k, v in metrics)]) + "\n"


def assemble(*, id: str, title: str, claim: str, paper_equation: str, verdict: str, condition: str | None,
             assumptions: Sequence[str], derivation: str, findings: Sequence[Finding],
             metrics: Sequence[tuple[str, float]], seconds: float, module: str,
             counterexample: Counterexample | None = None) -> str:
    """The Markdown report of one proof (readable without running anything)."""
    parts = [
        f"# {id}: {title}\n",
        f"**Claim** ({paper_equation}): {claim}\n",
        f"**Verdict: {verdict}.**" + (f" Condition: {condition}." if condition else "") + "\n",
        "**Assumptions**\n\n" + "\n".join(f"- {a}" for a in assumptions) + "\n",
        "## Derivation\n\n" + derivation,
        "## Findings (computed, not typed in)\n\n" + findings_md(findings),
    ]
    if counterexample is not None:
        parts.append("## Counterexample to the unconditional claim\n\n" + counterexample_md(counterexample))
    if metrics:
        parts.append("## Numbers\n\n" + metrics_md(metrics))
    parts.append(f"*Computed by `{module}.prove()` in {seconds:.2f} s.*\n")
    return "\n".join(parts)


def show(result: ProofResult) -> None:
    """Show a proof's report (rendered Markdown in a notebook, text in a terminal) and its verdict line."""
    try:
        from IPython import get_ipython

        shell = get_ipython()
    except ImportError:  # a plain interpreter without IPython
        shell = None
    if shell is not None:
        from IPython.display import Markdown, display

        display(Markdown(result.report))
    else:
        print(result.report)
    print(f"{result.id}: {result.verdict} ({result.seconds:.2f} s)")


def halfspace_over_image(R_wc: ArrayLike, normal_w: ArrayLike, intrinsics: Intrinsics = PAPER_INTRINSICS
                         ) -> tuple[bool, float]:
    """Whether every pixel's viewing ray lies on the positive side of a plane through the centre.

    A point ``P = t + Zc R_wc (x̃, ỹ, 1)`` (``x̃ = (u - u0)/ax``, ``ỹ = (v - v0)/ay``) has
    ``(P - t)·m = Zc (R_wc^T m)·(x̃, ỹ, 1)``: linear in the pixel, so it has one sign over
    the image iff it has that sign at the four corners.

    Parameters
    ----------
    R_wc : array_like, shape (3, 3)
    normal_w : array_like, shape (3,)
        Plane normal ``m`` in the world frame.
    intrinsics : Intrinsics

    Returns
    -------
    holds : bool
        ``(R_wc^T m)·(x̃, ỹ, 1) > 0`` at every corner.
    margin : float
        The smallest corner value divided by ``|m|`` (cosine-like, dimensionless).
    """
    k = intrinsics
    m_c = np.asarray(R_wc, dtype=float).T @ np.asarray(normal_w, dtype=float)
    corners = [((u - k.u0_px) / k.ax_px, (v - k.v0_px) / k.ay_px, 1.0)
               for u in (0.0, k.width_px) for v in (0.0, k.height_px)]
    values = np.array(corners) @ m_c / np.linalg.norm(m_c)
    return bool(np.all(values > 0)), float(values.min())


def _generic_frame() -> tuple[sp.Matrix, sp.Matrix, sp.Matrix]:
    cols = [sp.Matrix([sp.Symbol(f"{c}_{{c,{i}}}", real=True) for i in "xyz"]) for c in "xyz"]
    return cols[0], cols[1], cols[2]


def general_orientation(name: str, axis: str) -> tuple[Finding, str, list[tuple[str, float]]]:
    """The derivative of a point feature for *any* camera orientation, and its sign condition.

    With camera axes ``x_c, y_c, z_c`` (generic vectors) and ``r = P - t``,
    ``d(a·r / z·r)/dX_k = r·(e_k × (z × a)) / (z·r)²`` (a polynomial identity, proved here);
    for a right-handed orthonormal frame ``z × x_c = y_c`` and ``z × y_c = -x_c``, so
    ``du/dX_k = a_x r·(e_k × y_c)/Zc²`` and ``dv/dX_k = -a_y r·(e_k × x_c)/Zc²``. Because
    ``e_k·(e_k × w) = 0`` the numerator is constant along the move, and the finite difference
    is ``Δf = Δ · (same numerator) / (Z'c Zc)``: the feature is monotone in ``X_k`` exactly on
    each side of the plane through the optical centre with normal ``m``.

    Returns
    -------
    finding : Finding
        The identity (verdict "proved" or not).
    markdown : str
    metrics : list of (str, float)
        For the paper's camera, aligned and misaligned by up to ±5° about its own axes:
        whether the half-space contains the whole image, and the worst margin.
    """
    from bvs_theory.prove.prover import decide_identity
    from bvs_theory.prove.symbolic import AXES, CAMERA_CENTRES, PAPER_VALUES, TILTS, X_w, Y_w, Z_w
    from bvs_theory.vision.camera import camera1_rotation, camera2_rotation

    xc, yc, zc = _generic_frame()
    cam = int(name[1])
    t = sp.Matrix(CAMERA_CENTRES[cam - 1])
    r = sp.Matrix([X_w, Y_w, Z_w]) - t
    a_vec = xc if name[0] == "u" else yc
    k = AXES[axis]
    e_k = sp.Matrix([int(i == k) for i in range(3)])
    lhs = sp.diff(a_vec.dot(r) / zc.dot(r), [X_w, Y_w, Z_w][k])
    rhs = r.dot(e_k.cross(zc.cross(a_vec))) / zc.dot(r) ** 2
    finding = decide_identity(f"any camera orientation: d({'Xc' if name[0] == 'u' else 'Yc'}/Zc)/d{axis}_w "
                              "= r·(e_k × (z_c × a_c))/Zc²", lhs, rhs)
    rotation = camera1_rotation if cam == 1 else camera2_rotation
    psi = PAPER_VALUES[TILTS[cam - 1]]
    grid = np.radians([-5.0, 0.0, 5.0])
    worst, all_hold, aligned = np.inf, True, (False, 0.0)
    for a in grid:
        for b in grid:
            for c in grid:
                R = rotation(psi, (a, b, c))
                col = R[:, 1] if name[0] == "u" else -R[:, 0]  # sign: du ∝ +e_k×y_c, dv ∝ -e_k×x_c
                holds, margin = halfspace_over_image(R, np.cross(np.eye(3)[k], col))
                holds_neg, margin_neg = halfspace_over_image(R, -np.cross(np.eye(3)[k], col))
                ok, m = (holds, margin) if holds or not holds_neg else (holds_neg, margin_neg)
                all_hold &= ok
                worst = min(worst, m)
                if a == b == c == 0.0:
                    aligned = (ok, m)
    sym = "u" if name[0] == "u" else "v"
    vec, sgn = ("y_c", "") if sym == "u" else ("x_c", "-")
    md = (
        f"**Any camera orientation (misaligned cameras included).** For generic camera axes $x_c, y_c, z_c$ and "
        f"$r = P'_w - t_{cam}$, the polynomial identity $\\partial_k (a_c\\cdot r / z_c\\cdot r) = "
        f"r\\cdot(e_k\\times(z_c\\times a_c))/(z_c\\cdot r)^2$ is *{finding.verdict}* by SymPy; with "
        f"$z_c \\times x_c = y_c$, $z_c \\times y_c = -x_c$ (right-handed frame):\n\n"
        f"$$\\frac{{\\partial {sym}_{cam}}}{{\\partial {axis}_w}} = {sgn}a \\frac{{r \\cdot (e_{axis.lower()} "
        f"\\times {vec})}}{{Z_c^2}},\\qquad \\Delta {sym}_{cam} = {sgn}a\\,\\Delta\\,"
        f"\\frac{{r \\cdot (e_{axis.lower()} \\times {vec})}}{{Z'_c Z_c}}$$\n\n"
        "(the numerator does not change along the move). The direction is fixed exactly on each side of the "
        "plane through the optical centre with normal $m = e_k \\times " + vec + "$. Over the paper's image "
        "the sign of $r\\cdot m$ is that of $(R_{wc}^T m)\\cdot(\\tilde x, \\tilde y, 1)$, linear in the pixel, "
        "so it is checked at the four image corners.\n"
    )
    metrics = [(f"{name} vs {axis}: paper camera, aligned: half-space contains the whole image (1 = yes)",
                float(aligned[0])),
               (f"{name} vs {axis}: aligned: worst corner margin", aligned[1]),
               (f"{name} vs {axis}: all 27 misalignments in {{-5, 0, 5}}^3 deg keep one direction over the image "
                "(1 = yes)", float(all_hold)),
               (f"{name} vs {axis}: misaligned: worst corner margin", float(worst))]
    return finding, md, metrics


#: The paper's poses (THEORY §8): (X, Y, Z mm, psi, theta, phi deg), R = Rx(psi) Ry(theta) Rz(phi).
PAPER_POSES_MM_DEG: dict[str, tuple[float, ...]] = {
    "simulation initial": (242.8, -439.6, 368.7, 46.9, 36.0, 0.0),
    "simulation desired": (680.3, -114.1, 269.5, 46.9, 89.2, 52.2),
    "experiment initial": (257.7, -190.3, 406.0, -68.3, 35.3, 166.4),
    "experiment desired": (333.4, -275.7, 408.6, -91.8, 35.5, 175.0),
}
#: p2 in the tool frame (m), as in experiments/configs/paper.toml.
PAPER_P2_OFFSET_M = (0.0, 0.0, 0.08)

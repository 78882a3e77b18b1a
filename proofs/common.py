"""Shared pieces of the proof notebooks: Markdown rendering, results, point-feature findings, field-of-view checks.

Not a notebook itself. Everything here is pure: it renders :class:`~bvs_theory.prove.prover.Finding`
objects to Markdown + LaTeX, assembles a proof's :class:`~bvs_theory.prove.prover.ProofResult`,
decides the findings shared by the one-axis monotonicity proofs and evaluates half-space
conditions over an image.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import sympy as sp
from numpy.typing import ArrayLike

from bvs_theory.prove import symbolic as S
from bvs_theory.prove.prover import (
    Counterexample,
    Finding,
    ProofResult,
    combine,
    decide_identity,
    point_monotonicity,
)
from bvs_theory.vision.camera import Intrinsics

__all__ = ["latex_block", "counterexample_md", "findings_md", "metrics_md", "assemble", "conclude", "show",
           "AxisMonotonicity", "axis_monotonicity", "halfspace_over_image", "general_orientation",
           "PAPER_INTRINSICS", "PAPER_POSES_MM_DEG", "PAPER_P2_OFFSET_M"]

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


def conclude(*, id: str, title: str, claim: str, paper_equation: str, module: str, started: float, verdict: str,
             assumptions: Sequence[str], closed_form: str, derivation: str, findings: Sequence[Finding],
             metrics: Sequence[tuple[str, float]], condition: str | None = None,
             stated_condition: str | None = None, counterexample: Counterexample | None = None,
             delta: sp.Expr | None = None) -> ProofResult:
    """The result of one proof, with its Markdown report (:func:`assemble`).

    Parameters
    ----------
    id, title, claim, paper_equation, module : str
        As in :func:`assemble`.
    started : float
        ``time.perf_counter()`` when the proof began; the result's ``seconds`` is the time since.
    verdict : str
    assumptions : sequence of str
    closed_form : str
        LaTeX of the key closed form.
    derivation : str
        Markdown of the report's derivation section.
    findings : sequence of Finding
    metrics : sequence of (str, float)
    condition : str or None
        The condition stored in the result (None if the claim is unconditional or false).
    stated_condition : str or None
        The condition the report states; None: ``condition``.
    counterexample : Counterexample or None
        A counterexample to the unconditional claim.
    delta : sympy.Expr or None
        The closed-form feature difference, stored as its ``sympy.srepr``.

    Returns
    -------
    ProofResult
    """
    seconds = time.perf_counter() - started
    assumptions = tuple(assumptions)
    report = assemble(id=id, title=title, claim=claim, paper_equation=paper_equation, verdict=verdict,
                      condition=condition if stated_condition is None else stated_condition,
                      assumptions=assumptions, derivation=derivation, findings=findings, metrics=metrics,
                      seconds=seconds, module=module, counterexample=counterexample)
    return ProofResult(id=id, claim=claim, paper_equation=paper_equation, assumptions=assumptions,
                       closed_form=closed_form, verdict=verdict, condition=condition, counterexample=counterexample,
                       seconds=seconds, report=report, delta=None if delta is None else sp.srepr(delta),
                       findings=tuple(findings), metrics=tuple(metrics))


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


@dataclass(frozen=True)
class AxisMonotonicity:
    """The findings shared by the proofs that a point feature is monotone along one world axis.

    Attributes
    ----------
    symbol : str
        LaTeX of the feature difference, e.g. ``\\Delta u_1``.
    delta : sympy.Expr
        The closed-form feature difference ``Δf`` for a move ``Δ`` along the axis.
    depth : sympy.Expr
        The depth ``Z'c`` of the point before the move.
    identity : Finding
        ``delta`` equals the paper's closed form.
    main : Finding
        The claim, under the paper's assumptions (magnification and both depths ``> 0``).
    no_depth : Finding
        The same claim without the depths ``> 0``.
    contrast : Finding
        The same claim along the contrast axis (a false claim).
    contrast_rate : sympy.Expr
        ``Δf/Δ`` along the contrast axis, factored, in the depth aliases.
    general : Finding
        The identity of :func:`general_orientation` (any camera orientation).
    general_md : str
        Its Markdown.
    metrics : list of (str, float)
        Its metrics.
    verdict : str
        The verdict of ``main``.
    counterexample : Counterexample or None
        A counterexample to ``main``.
    derivation : str
        Markdown opening the derivation: the symbols, ``delta`` and ``depth``.
    assumptions : tuple of str
        The assumptions of ``main``, as the report lists them.
    """

    symbol: str
    delta: sp.Expr
    depth: sp.Expr
    identity: Finding
    main: Finding
    no_depth: Finding
    contrast: Finding
    contrast_rate: sp.Expr
    general: Finding
    general_md: str
    metrics: list[tuple[str, float]]
    verdict: str
    counterexample: Counterexample | None
    derivation: str
    assumptions: tuple[str, ...]

    def conclude(self, *, id: str, title: str, paper_equation: str, module: str, started: float, derivation: str,
                 findings: Sequence[Finding]) -> ProofResult:
        """The result of the proof of ``main``'s claim (:func:`conclude`), its closed form ``delta``.

        Parameters
        ----------
        id, title, paper_equation, module : str
            As in :func:`assemble`.
        started : float
            ``time.perf_counter()`` when the proof began.
        derivation : str
            The whole derivation section (starting with :attr:`derivation`).
        findings : sequence of Finding
            The findings of the report, in its order.

        Returns
        -------
        ProofResult
        """
        return conclude(id=id, title=title, claim=self.main.claim, paper_equation=paper_equation, module=module,
                        started=started, verdict=self.verdict, assumptions=self.assumptions,
                        closed_form=f"{self.symbol} = {sp.latex(self.delta)}", derivation=derivation,
                        findings=findings, metrics=self.metrics, counterexample=self.counterexample, delta=self.delta)


def axis_monotonicity(name: str, axis: str, contrast_axis: str, *, claim: str, paper_form: str,
                      paper_gain: sp.Expr) -> AxisMonotonicity:
    """Decide "point feature ``name`` is strictly monotone in world ``axis``" and its contrasts.

    The camera ``i`` of ``name`` (``"u1"``, ``"u2"``...) is ideal bi-axial (``R_wc1 = Rx(ψ1) B1``,
    ``R_wc2 = Ry(ψ2) B2``).

    Parameters
    ----------
    name : str
        A point feature of :func:`bvs_theory.prove.symbolic.feature_difference`.
    axis, contrast_axis : {"X", "Y", "Z"}
        The world axis of the claim, and the one where the same claim is false.
    claim : str
        The main finding's claim.
    paper_form : str
        The paper's closed form, as its identity finding names it.
    paper_gain : sympy.Expr
        The paper's closed form is ``paper_gain Δ / Z'c``.

    Returns
    -------
    AxisMonotonicity
    """
    cam = name[1]
    symbol = f"\\Delta {name[0]}_{cam}"
    delta = S.feature_difference(name, axis)
    depth = S.previous_depth(name)
    identity = decide_identity(f"closed form = {paper_form}", delta, paper_gain * S.Delta / depth)
    main = point_monotonicity(name, axis, claim=claim)
    no_depth = point_monotonicity(name, axis, drop=("Zc_prev", "Zc"),
                                  claim=f"the same without Zc{cam} > 0 (point may be behind camera {cam})")
    contrast = point_monotonicity(name, contrast_axis,
                                  claim=f"contrast (false claim): {name} monotone in {contrast_axis}_w for any pose")
    general, general_md, metrics = general_orientation(name, axis)
    rate = sp.factor(sp.cancel(S.feature_difference(name, contrast_axis) / S.Delta))
    verdict, counterexample = combine(main)
    derivation = (
        "Symbols: $(X_w, Y_w, Z_w)$ is the previous point $P'_w$, the current one is "
        f"$P'_w + \\Delta e_{axis.lower()}$.\n\n"
        + latex_block(symbol, delta.subs(S.depth_aliases(name, axis)))
        + latex_block(f"Z'_{{c{cam}}}", depth)
    )
    rotation = {"1": "Rx", "2": "Ry"}[cam]
    assumptions = (f"Z'c{cam} > 0 and Zc{cam} > 0 (point in front of camera {cam} before and after)",
                   f"a_{'x' if name[0] == 'u' else 'y'} > 0",
                   f"ideal bi-axial camera {cam} (R_wc{cam} = {rotation}(psi{cam}) B{cam}); misalignment treated "
                   "separately")
    return AxisMonotonicity(symbol=symbol, delta=delta, depth=depth, identity=identity, main=main, no_depth=no_depth,
                            contrast=contrast, contrast_rate=rate.subs(S.depth_aliases(name, contrast_axis)),
                            general=general, general_md=general_md, metrics=metrics, verdict=verdict,
                            counterexample=counterexample, derivation=derivation, assumptions=assumptions)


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


#: The paper's poses (docs/theory/scenarios.md): (X, Y, Z mm, psi, theta, phi deg), R = Rx(psi) Ry(theta) Rz(phi).
PAPER_POSES_MM_DEG: dict[str, tuple[float, ...]] = {
    "simulation initial": (242.8, -439.6, 368.7, 46.9, 36.0, 0.0),
    "simulation desired": (680.3, -114.1, 269.5, 46.9, 89.2, 52.2),
    "experiment initial": (257.7, -190.3, 406.0, -68.3, 35.3, 166.4),
    "experiment desired": (333.4, -275.7, 408.6, -91.8, 35.5, 175.0),
}
#: p2 in the tool frame (m), as in experiments/configs/paper.toml.
PAPER_P2_OFFSET_M = (0.0, 0.0, 0.08)

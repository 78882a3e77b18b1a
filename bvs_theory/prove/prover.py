"""The verdict engine of the symbolic proofs: sign-definiteness and identities, checked twice.

A *sign claim* says that an expression (a feature difference divided by the step, a
rate ``dθ/dϕ``...) has one fixed sign wherever its assumptions hold (each assumption and
each condition is an expression required to be ``> 0``). :func:`decide_sign` decides it:

1. symbolically: the expression is factored; each factor is matched against the
   assumptions and conditions (up to a constant), or decided by SymPy's assumptions
   (``is_positive``/``is_negative``); factors left over are *undetermined*;
2. numerically: a seeded sample of the domain, filtered by the assumptions and the
   conditions, is evaluated (lambdify). A determined sign must hold at every sample
   (otherwise the verdict is "inconclusive": the engine does not trust itself); with
   undetermined factors, two feasible samples of opposite sign are a counterexample.

An *identity claim* (:func:`decide_identity`) says two expressions are equal; it is decided
by :func:`bvs_theory.prove.symbolic.is_identically_zero` and refuted by a sample where they differ.

Verdicts are never typed in: "proved" (no condition), "proved under a condition" (with a
condition), "refuted" (with a counterexample), "inconclusive" (neither).

The library does not depend on its notebooks: the runner that imports them, renders their
results and executes them as Jupyter notebooks is :mod:`bvs_theory.proofs.run_all`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import sympy as sp

from bvs_theory.prove import symbolic as S

__all__ = [
    "PROVED", "CONDITIONAL", "REFUTED", "INCONCLUSIVE", "VERDICTS",
    "Domain", "default_domain", "Counterexample", "Finding", "ProofResult",
    "factor_signs", "decide_sign", "decide_identity", "combine", "point_monotonicity",
]

PROVED = "proved"
CONDITIONAL = "proved under a condition"
REFUTED = "refuted"
INCONCLUSIVE = "inconclusive"
VERDICTS = (PROVED, CONDITIONAL, REFUTED, INCONCLUSIVE)

#: Sampling ranges (SI units) of the project's symbols; anything else defaults to [-1, 1].
_RANGES: dict[str, tuple[float, float]] = {
    **{str(s): (-3.0, 3.0) for s in (S.X_w, S.Y_w, S.Z_w, S.x_1, S.y_1, S.z_1, S.x_2, S.y_2, S.z_2)},
    "psi_1": (-math.pi / 2, math.pi / 2), "psi_2": (-math.pi / 2, math.pi / 2),  # upright cameras
    "a_x": (-5000.0, 5000.0), "a_y": (-5000.0, 5000.0), "u_0": (0.0, 1024.0), "v_0": (0.0, 768.0),
    "Delta": (-0.5, 0.5), "varphi": (0.0, math.pi), "phi": (-math.pi, math.pi),
}


@dataclass(frozen=True)
class Domain:
    """A box of parameter values: ``ranges`` are sampled uniformly, ``fixed`` are held.

    Attributes
    ----------
    ranges : tuple of (Symbol, low, high)
    fixed : tuple of (Symbol, value)
    """

    ranges: tuple[tuple[sp.Symbol, float, float], ...]
    fixed: tuple[tuple[sp.Symbol, float], ...] = ()

    @property
    def symbols(self) -> tuple[sp.Symbol, ...]:
        return tuple(r[0] for r in self.ranges) + tuple(f[0] for f in self.fixed)

    def sample(self, n: int, seed: int = 0) -> dict[sp.Symbol, np.ndarray]:
        """``n`` points, as one array of shape (n,) per symbol (seeded, reproducible)."""
        rng = np.random.default_rng(seed)
        out = {s: rng.uniform(lo, hi, n) for s, lo, hi in self.ranges}
        out.update({s: np.full(n, float(v)) for s, v in self.fixed})
        return out


def default_domain(symbols: Sequence[sp.Symbol], fixed: Mapping[sp.Symbol, float] | None = None) -> Domain:
    """The default box (:data:`_RANGES`) over ``symbols``, minus those held ``fixed``."""
    fixed = dict(fixed or {})
    ordered = sorted(set(symbols) - set(fixed), key=sp.default_sort_key)
    ranges = tuple((s, *_RANGES.get(str(s), (-1.0, 1.0))) for s in ordered)
    return Domain(ranges, tuple(fixed.items()))


@dataclass(frozen=True)
class Counterexample:
    """Concrete points that refute a claim.

    Attributes
    ----------
    text : str
        What the points show, in words.
    points : tuple of dict
        Values (SI units, px) of every symbol, keyed by symbol name.
    values : tuple of float
        The claim's expression at each point (from the symbolic closed form).
    numeric : tuple of float or None
        The same quantity from the independent NumPy code, when available.
    """

    text: str
    points: tuple[dict[str, float], ...]
    values: tuple[float, ...]
    numeric: tuple[float, ...] | None = None

    def to_dict(self) -> dict[str, object]:
        return {"text": self.text, "points": [dict(p) for p in self.points], "values": list(self.values),
                "numeric": None if self.numeric is None else list(self.numeric)}


@dataclass(frozen=True)
class Finding:
    """The verdict on one sign or identity claim.

    Attributes
    ----------
    claim : str
    verdict : str
        One of :data:`VERDICTS`.
    expression : str
        LaTeX of the expression whose sign (or vanishing) was decided.
    assumptions, condition : tuple of str
        LaTeX of the expressions assumed ``> 0`` (condition: the claim's extra hypothesis).
    sign : int or None
        The proved sign (+1 or -1) of the expression.
    undetermined : tuple of sympy expressions
        Factors whose sign the assumptions do not fix (the candidate conditions).
    counterexample : Counterexample or None
    samples : int
        Feasible sample points checked.
    """

    claim: str
    verdict: str
    expression: str
    assumptions: tuple[str, ...] = ()
    condition: tuple[str, ...] = ()
    sign: int | None = None
    undetermined: tuple[sp.Expr, ...] = ()
    counterexample: Counterexample | None = None
    samples: int = 0

    def to_dict(self) -> dict[str, object]:
        return {"claim": self.claim, "verdict": self.verdict, "expression": self.expression,
                "assumptions": list(self.assumptions), "condition": list(self.condition), "sign": self.sign,
                "undetermined": [sp.latex(u) for u in self.undetermined], "samples": self.samples,
                "counterexample": None if self.counterexample is None else self.counterexample.to_dict()}


@dataclass(frozen=True)
class ProofResult:
    """The structured result of one proof notebook.

    Attributes
    ----------
    id : str
        "P1".."P4", "lyapunov" or "pairing".
    claim : str
        One line: what the paper claims.
    paper_equation : str
        The paper's equations (or figures) the claim comes from.
    assumptions : tuple of str
    closed_form : str
        LaTeX of the key closed form.
    verdict : str
        One of :data:`VERDICTS`, from :func:`combine` of the findings.
    condition : str or None
        One line: the condition under which the claim holds (None if unconditional or false).
    counterexample : Counterexample or None
        A counterexample to the unconditional claim, if any.
    seconds : float
        Wall time of ``prove()``.
    report : str
        Markdown with LaTeX (``$...$``, ``$$...$$``): the derivation, readable on its own.
    delta : str or None
        For P1-P3: ``sympy.srepr`` of the closed-form feature difference.
    findings : tuple of Finding
    metrics : tuple of (str, float)
        Named numbers (errors, margins...) quoted in the report.
    """

    id: str
    claim: str
    paper_equation: str
    assumptions: tuple[str, ...]
    closed_form: str
    verdict: str
    condition: str | None
    counterexample: Counterexample | None
    seconds: float
    report: str
    delta: str | None = None
    findings: tuple[Finding, ...] = ()
    metrics: tuple[tuple[str, float], ...] = field(default=())


def _factor_sign(f: sp.Expr, known: Sequence[sp.Expr]) -> int | None:
    if f.is_positive:
        return 1
    if f.is_negative:
        return -1
    for p in known:
        ratio = sp.cancel(f / p)
        if ratio.is_number and ratio != 0:
            return 1 if ratio > 0 else -1
    return None


def factor_signs(expr: sp.Expr, known_positive: Sequence[sp.Expr]) -> tuple[int | None, tuple[sp.Expr, ...]]:
    """Sign of ``expr`` from its factors, given expressions known to be ``> 0``.

    Returns
    -------
    sign : int or None
        +1 or -1 if every factor's sign is known (0 if ``expr`` is identically 0), else None.
    undetermined : tuple of sympy expressions
        The factors of unknown sign (odd multiplicity), or of even multiplicity that may
        vanish (then the sign is known but not strict: they are listed too).
    """
    expr = sp.factor(sp.cancel(sp.together(expr)))
    if expr == 0:
        return 0, ()
    sign, undetermined, strict_only = 1, [], []
    for part in sp.fraction(expr):
        coeff, factors = sp.factor_list(part)
        sign *= 1 if coeff > 0 else -1
        for f, k in factors:
            s = _factor_sign(f, known_positive)
            if s is not None:
                sign *= s**k
            elif k % 2 == 0:
                strict_only.append(f)
            else:
                undetermined.append(f)
    if undetermined:
        return None, tuple(undetermined + strict_only)
    return sign, tuple(strict_only)


def _lambdify(exprs: Sequence[sp.Expr], symbols: Sequence[sp.Symbol]) -> Callable[..., list[np.ndarray]]:
    fn = sp.lambdify(list(symbols), list(exprs), modules="numpy")
    return lambda values: [np.broadcast_to(np.asarray(r, dtype=float), values[symbols[0]].shape)
                           for r in fn(*(values[s] for s in symbols))]


def _point(values: Mapping[sp.Symbol, np.ndarray], i: int) -> dict[sp.Symbol, float]:
    return {s: float(v[i]) for s, v in values.items()}


def _rounded(values: Mapping[sp.Symbol, np.ndarray], i: int,
             evaluate: Callable[..., list[np.ndarray]]) -> dict[sp.Symbol, float]:
    """Sample ``i`` rounded to 4 decimals if that keeps every assumption and the sign, else as is."""
    exact = _point(values, i)
    short = {s: round(v, 4) for s, v in exact.items()}
    a = evaluate({s: np.array([v]) for s, v in exact.items()})
    b = evaluate({s: np.array([v]) for s, v in short.items()})
    keeps = all(x[0] > 0 for x in b[1:]) and np.sign(a[0][0]) == np.sign(b[0][0])
    return short if keeps else exact


def _named(point: Mapping[sp.Symbol, float]) -> dict[str, float]:
    return {str(s): v for s, v in sorted(point.items(), key=lambda kv: str(kv[0]))}


def _numeric_values(numeric: Callable[[Mapping[sp.Symbol, float]], float] | None,
                    points: Sequence[Mapping[sp.Symbol, float]]) -> tuple[float, ...] | None:
    if numeric is None:
        return None
    return tuple(float(numeric(p)) for p in points)


def decide_sign(claim: str, expr: sp.Expr, assumptions: Sequence[sp.Expr], *,
                condition: Sequence[sp.Expr] = (), expected_sign: int | None = None,
                domain: Domain | None = None, numeric: Callable[[Mapping[sp.Symbol, float]], float] | None = None,
                n_samples: int = 4000, seed: int = 0, display: Mapping[sp.Expr, sp.Expr] | None = None) -> Finding:
    """Decide "``expr`` has one fixed sign wherever every assumption and condition is > 0".

    Parameters
    ----------
    claim : str
        The claim in words (for the report).
    expr : sympy expression
        E.g. ``Δf / Δ`` for a monotonicity claim (sign(Δf) = σ sign(Δ)).
    assumptions, condition : sequences of sympy expressions
        Each required to be ``> 0``. A non-empty condition turns "proved" into
        "proved under a condition".
    expected_sign : {+1, -1}, optional
        Also require this particular sign.
    domain : Domain, optional
        Where to sample; default :func:`default_domain` over the free symbols.
    numeric : callable, optional
        The same quantity from independent numeric code, evaluated at counterexample points.
    n_samples, seed : int
        Sample size and seed of the numeric check.
    display : mapping, optional
        Substitutions used only for the LaTeX of the finding (e.g. a depth -> ``Z_{c1}``).

    Returns
    -------
    Finding
    """
    known = [*assumptions, *condition]
    sign, undetermined = factor_signs(expr, known)
    free = set(expr.free_symbols).union(*(a.free_symbols for a in known))
    domain = domain or default_domain(sorted(free, key=sp.default_sort_key))
    symbols = domain.symbols
    evaluate = _lambdify([expr, *known], symbols)
    values = domain.sample(n_samples, seed)
    evaluated = evaluate(values)
    with np.errstate(invalid="ignore"):
        feasible = np.all([k > 0 for k in evaluated[1:]], axis=0) if known else np.ones(n_samples, bool)
    q = evaluated[0][feasible]
    idx = np.flatnonzero(feasible)
    show = (lambda e: sp.latex(e.subs(display))) if display else sp.latex
    common = dict(claim=claim, expression=show(expr), assumptions=tuple(show(a) for a in assumptions),
                  condition=tuple(show(c) for c in condition), undetermined=undetermined, samples=int(q.size))
    if q.size == 0:
        return Finding(verdict=INCONCLUSIVE, **common)

    def counterexample(indices: Sequence[int], text: str) -> Counterexample:
        points = [_rounded(values, int(i), evaluate) for i in indices]
        vals = tuple(float(evaluate({s: np.array([p[s]]) for s in symbols})[0][0]) for p in points)
        return Counterexample(text, tuple(_named(p) for p in points), vals, _numeric_values(numeric, points))

    pos, neg = idx[q > 0], idx[q < 0]
    if sign is not None and sign != 0 and (expected_sign is None or expected_sign == sign):
        violating = neg if sign > 0 else pos
        if violating.size:  # the symbolic sign is contradicted: do not trust it
            return Finding(verdict=INCONCLUSIVE, sign=sign, **common)
        return Finding(verdict=CONDITIONAL if condition else PROVED, sign=sign, **common)
    if sign == 0 or (sign is not None and expected_sign is not None):
        bad = idx[:1] if sign == 0 else (neg if expected_sign > 0 else pos)[:1]
        text = (f"the expression is identically 0, not of sign {expected_sign:+d}" if sign == 0
                else f"the expression has the sign {sign:+d} everywhere, not {expected_sign:+d}")
        return Finding(verdict=REFUTED, sign=sign, counterexample=counterexample(bad, text), **common)
    if pos.size and neg.size:
        ce = counterexample([pos[0], neg[0]], "")
        text = (f"two points satisfying every assumption{' and the condition' if condition else ''} "
                f"where the expression has opposite signs ({ce.values[0]:+.4g} and {ce.values[1]:+.4g}): "
                "the direction is not fixed")
        return Finding(verdict=REFUTED, counterexample=Counterexample(text, ce.points, ce.values, ce.numeric),
                       **common)
    return Finding(verdict=INCONCLUSIVE, **common)


def decide_identity(claim: str, lhs: sp.Expr, rhs: sp.Expr, *, substitute: Mapping[sp.Expr, sp.Expr] | None = None,
                    domain: Domain | None = None, n_samples: int = 200, seed: int = 0) -> Finding:
    """Decide ``lhs ≡ rhs`` symbolically; refute with a sampled point where they differ.

    Parameters
    ----------
    claim : str
    lhs, rhs : sympy expressions
    substitute : mapping, optional
        A condition given as substitutions (e.g. ``Js -> S``) applied to both sides first; a
        proof under it is "proved under a condition".
    domain : Domain, optional
        Where to look for a counterexample (default box over the free symbols).
    n_samples, seed : int
    """
    condition = ()
    if substitute:
        lhs, rhs = sp.sympify(lhs).subs(substitute), sp.sympify(rhs).subs(substitute)
        condition = tuple(sp.latex(sp.Eq(k, v, evaluate=False)) for k, v in substitute.items())
    diff = lhs - rhs
    common = dict(claim=claim, expression=sp.latex(sp.Eq(lhs, rhs, evaluate=False)), condition=condition)
    if S.is_identically_zero(diff):
        return Finding(verdict=CONDITIONAL if condition else PROVED, **common)
    domain = domain or default_domain(sorted(diff.free_symbols, key=sp.default_sort_key))
    values = domain.sample(n_samples, seed)
    d = _lambdify([diff], domain.symbols)(values)[0]
    with np.errstate(invalid="ignore"):
        scale = 1.0 + np.abs(_lambdify([lhs], domain.symbols)(values)[0])
        bad = np.flatnonzero(np.abs(d) > 1e-9 * scale)
    if bad.size == 0:
        return Finding(verdict=INCONCLUSIVE, samples=n_samples, **common)
    p = _point(values, int(bad[0]))
    ce = Counterexample(f"lhs - rhs = {d[bad[0]]:+.4g} at this point", (_named(p),), (float(d[bad[0]]),))
    return Finding(verdict=REFUTED, counterexample=ce, samples=n_samples, **common)


def combine(unconditional: Finding, conditional: Sequence[Finding] = ()) -> tuple[str, Counterexample | None]:
    """Overall verdict of a claim from its unconditional and conditional findings.

    "proved" if the unconditional finding is; "proved under a condition" if it is refuted
    but every conditional finding is proved under its condition; "refuted" if it is refuted
    and no conditional version survives; otherwise "inconclusive". The counterexample is
    the unconditional one.
    """
    if unconditional.verdict == PROVED:
        return PROVED, None
    if unconditional.verdict == REFUTED:
        if conditional and all(f.verdict == CONDITIONAL for f in conditional):
            return CONDITIONAL, unconditional.counterexample
        return REFUTED, unconditional.counterexample
    return INCONCLUSIVE, unconditional.counterexample


def point_monotonicity(name: str, axis: str, *, condition: Sequence[sp.Expr] = (),
                       drop: Sequence[str] = (), claim: str | None = None, expected_sign: int | None = None,
                       n_samples: int = 4000, seed: int = 0) -> Finding:
    """Decide "point feature ``name`` is strictly monotone in world ``axis``, one direction".

    The expression decided is the closed-form ``Δf/Δ`` of
    :func:`bvs_theory.prove.symbolic.feature_difference`; the assumptions are the paper's
    (``a > 0`` for the feature's magnification, ``Z'c > 0`` and ``Zc > 0``) minus any named
    in ``drop`` (``"a"``, ``"Zc_prev"``, ``"Zc"``), plus ``condition``; ``expected_sign`` also
    requires a particular direction (+1: increasing). Counterexamples are
    confirmed with the NumPy projection (:func:`bvs_theory.prove.symbolic.numeric_feature_difference`).
    """
    rate = sp.factor(sp.cancel(S.feature_difference(name, axis) / S.Delta))
    scale = S.a_x if name[0] == "u" else S.a_y
    named = {"a": scale, "Zc_prev": S.previous_depth(name), "Zc": S.current_depth(name, axis)}
    display = S.depth_aliases(name, axis)
    unknown = set(drop) - set(named)
    if unknown:
        raise ValueError(f"cannot drop {sorted(unknown)}; choose from {sorted(named)}")
    assumptions = [e for k, e in named.items() if k not in drop]

    def numeric(point: Mapping[sp.Symbol, float]) -> float:
        p = {S.Delta: 0.01, **point}  # a rate free of Delta holds for any step
        if p.get(S.a_x, 1.0) <= 0 or p.get(S.a_y, 1.0) <= 0:
            return float("nan")  # Intrinsics rejects non-positive magnifications
        return S.numeric_feature_difference(name, axis, p) / p[S.Delta]

    claim = claim or f"{name} strictly monotone in {axis}_w with one direction"
    return decide_sign(claim, rate, assumptions, condition=condition, expected_sign=expected_sign,
                       numeric=numeric, n_samples=n_samples, seed=seed, display=display)

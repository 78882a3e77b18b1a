"""Claims and verdicts: the rows of the claims ledger, success rates with Wilson intervals, rendering.

A :class:`Claim` is one statement of the paper with where the paper makes it, the toolkit's
verdict (:data:`VERDICTS`), the condition under which it holds, and the evidence: the numbers
and the command or file they come from. A verdict is computed from the toolkit's outputs
(the ledger that fills these rows from ``bvs prove`` and ``bvs reproduce`` outputs is
:mod:`bvs_theory.experiments.claims`); a claim whose evidence has not been produced is
``open`` and names the command that would produce it.

Verdicts:

* ``holds``: the evidence supports the claim as the paper states it;
* ``holds under a condition``: only under the stated condition (the paper's statement is too broad);
* ``fails``: the evidence contradicts the claim (a counterexample, a failed run, a failure rate);
* ``not reproducible``: the paper's own numbers cannot be obtained from what it states;
* ``open``: no evidence yet (the command that produces it is given).
"""

from __future__ import annotations

import csv
import textwrap
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from statistics import NormalDist
from typing import Any

from bvs_theory.sweep import maps as sweep_maps

__all__ = [
    "HOLDS", "CONDITIONAL", "FAILS", "NOT_REPRODUCIBLE", "OPEN", "VERDICTS", "COLUMNS", "PROOF_VERDICTS",
    "Claim", "SuccessRate", "wilson_interval", "success_rates", "read_sweep", "verdict_of_proof", "text_table",
    "MIN_CONDITION_DRAWS", "SweepVerdict", "sweep_verdict",
    "format_table", "markdown", "to_json",
]

HOLDS = "holds"
CONDITIONAL = "holds under a condition"
FAILS = "fails"
NOT_REPRODUCIBLE = "not reproducible"
OPEN = "open"
VERDICTS = (HOLDS, CONDITIONAL, FAILS, NOT_REPRODUCIBLE, OPEN)
#: The ledger's columns, in order (JSON keys; ``command`` is the extra key that reruns the evidence).
COLUMNS = ("id", "claim", "where", "verdict", "condition", "evidence")
#: The prover's verdicts (:data:`bvs_theory.prove.prover.VERDICTS`) as ledger verdicts.
PROOF_VERDICTS: dict[str, str] = {"proved": HOLDS, "proved under a condition": CONDITIONAL, "refuted": FAILS,
                                  "inconclusive": OPEN}


@dataclass(frozen=True)
class Claim:
    """One row of the claims ledger.

    Attributes
    ----------
    id : str
        Short name; for the claims ``bvs prove`` decides, its proof id (``P1``..``P4``,
        ``lyapunov``, ``pairing``).
    claim : str
        The claim, in the toolkit's words.
    where : str
        Where the paper makes it (section, equation, figure).
    verdict : str
        One of :data:`VERDICTS`.
    condition : str or None
        The condition under which the claim holds (``holds under a condition``), else None.
    evidence : str
        The numbers and the file or command they come from; for ``open``, what is missing.
    command : str
        The command that produces (or reruns) the evidence.
    """

    id: str
    claim: str
    where: str
    verdict: str
    condition: str | None
    evidence: str
    command: str

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"claim {self.id}: verdict must be one of {VERDICTS}, got {self.verdict!r}")
        if not self.evidence.strip() or not self.command.strip():
            raise ValueError(f"claim {self.id}: evidence and command must not be empty")
        if self.verdict == CONDITIONAL and not self.condition:
            raise ValueError(f"claim {self.id}: 'holds under a condition' needs the condition")

    def to_dict(self) -> dict[str, Any]:
        """The row as a JSON-ready dict: the keys of :data:`COLUMNS`, then ``command``."""
        return asdict(self)


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (Wilson 1927, J. Am. Stat. Assoc. 22:209).

    Parameters
    ----------
    successes, n : int
        Successes out of ``n`` trials (0 <= successes <= n).
    confidence : float
        Two-sided level, e.g. 0.95 (z = 1.95996).

    Returns
    -------
    (low, high) : floats in [0, 1]; (0, 1) when ``n == 0`` (no information).
    """
    if n < 0 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n, got successes={successes}, n={n}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if n == 0:
        return 0.0, 1.0
    lo, hi = sweep_maps.wilson_interval(successes, n, NormalDist().inv_cdf(0.5 + confidence / 2))
    return float(lo), float(hi)


@dataclass(frozen=True)
class SuccessRate:
    """Successes of one method at one level in a sweep (``invalid_setup`` and ``error`` rows left out, counted).

    Attributes
    ----------
    method, level : str
    successes, n : int
        Successful runs out of ``n`` valid ones.
    invalid : int
        Rows with status ``invalid_setup`` (an impossible draw, not a failure of the method).
    errors : int
        Rows with status ``error`` (an exception in the toolkit, not a result of the method).
    statuses : tuple of (str, int)
        Count per status of the valid runs.
    first_failure : int or None
        The ``run_id`` of the first valid run that failed (``bvs sweep show DIR RUN_ID``).
    """

    method: str
    level: str
    successes: int
    n: int
    invalid: int
    errors: int
    statuses: tuple[tuple[str, int], ...]
    first_failure: int | None

    @property
    def rate(self) -> float:
        return self.successes / self.n if self.n else float("nan")

    @property
    def interval(self) -> tuple[float, float]:
        """95 % Wilson interval of :attr:`rate`."""
        return wilson_interval(self.successes, self.n)

    @property
    def text(self) -> str:
        """E.g. ``dp (cartesian) 180/200 = 90.0 % [85.1, 93.4] %``."""
        lo, hi = self.interval
        rate = f"{100 * self.rate:.1f} %" if self.n else "n/a"
        return f"{self.method} ({self.level}) {self.successes}/{self.n} = {rate} [{100 * lo:.1f}, {100 * hi:.1f}] %"


def success_rates(rows: Iterable[Mapping[str, Any]]) -> list[SuccessRate]:
    """Success rate per (method, level) of sweep rows (the columns of ``bvs sweep``'s results).

    Parameters
    ----------
    rows : iterable of mappings
        Each with ``run_id``, ``method``, ``level``, ``status`` and ``success`` (bool).
        Rows with status ``invalid_setup`` or ``error`` are counted, not judged.

    Returns
    -------
    list of SuccessRate, in order of first appearance of each (method, level).
    """
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for row in rows:
        groups.setdefault((str(row["method"]), str(row["level"])), []).append(row)
    out = []
    for (method, level), members in groups.items():
        valid = sorted((r for r in members if r["status"] not in ("invalid_setup", "error")),
                       key=lambda r: int(r["run_id"]))
        counts: dict[str, int] = {}
        for r in valid:
            counts[str(r["status"])] = counts.get(str(r["status"]), 0) + 1
        failed = [int(r["run_id"]) for r in valid if not bool(r["success"])]
        out.append(SuccessRate(method=method, level=level, successes=len(valid) - len(failed), n=len(valid),
                               invalid=sum(r["status"] == "invalid_setup" for r in members),
                               errors=sum(r["status"] == "error" for r in members),
                               statuses=tuple(sorted(counts.items())), first_failure=failed[0] if failed else None))
    return out


#: A condition found on the sweep's rows must hold for at least this many valid draws, all successful.
MIN_CONDITION_DRAWS = 100


@dataclass(frozen=True, kw_only=True)
class SweepVerdict:
    """The ledger's verdict on one method's sweep rows (:func:`sweep_verdict`).

    Attributes
    ----------
    verdict : str
        ``holds``, ``holds under a condition`` or ``fails``.
    condition : str or None
        The condition, in words, for ``holds under a condition``.
    evidence : str
        Overall rate; the condition tried (found on the even draws, checked on the odd ones) with the
        success rates inside and outside it.
    inside, outside : tuple of int
        ``(successes, n)`` of the valid runs inside and outside the condition (``(0, 0)`` without one).
    """

    verdict: str
    condition: str | None
    evidence: str
    inside: tuple[int, int] = (0, 0)
    outside: tuple[int, int] = (0, 0)


def _rate_text(k: int, n: int) -> str:
    if not n:
        return "0/0"
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} = {100 * k / n:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}] %"


def _threshold(values: Any, success: Any) -> tuple[float, str, int] | None:
    """The one-sided threshold on ``values`` keeping the most rows, all successful: ``(t, "<=" or ">=", kept)``."""
    import numpy as np

    v, ok = np.asarray(values, float), np.asarray(success, bool)
    finite = np.isfinite(v)
    v, ok = v[finite], ok[finite]
    best = None
    for side in ("<=", ">="):
        w = v if side == "<=" else -v
        bad = w[~ok]
        limit = np.min(bad) if bad.size else np.inf
        keep = w < limit
        if not keep.any():
            continue
        t = float(np.max(w[keep]))
        kept = int(keep.sum())
        if best is None or kept > best[2]:
            best = (t if side == "<=" else -t, side, kept)
    return best


def sweep_verdict(rows: Sequence[Mapping[str, Any]], method: str, *, min_draws: int = MIN_CONDITION_DRAWS,
                  prefer_certificate: bool = False) -> SweepVerdict | None:
    """The verdict rule for a sweep-backed claim about ``method``, None without valid runs.

    ``holds`` if every valid run (not ``invalid_setup`` nor ``error``) succeeded. Otherwise ``holds under
    a condition`` when a condition holds for at least ``min_draws`` valid runs, all successful, *found*
    on the even draw ids and *confirmed* on the odd ones. The candidates: the certificate (``certified``
    true: a start inside the sampled certificate of the row's own config) and one threshold on one drawn
    numeric column (a column named ``section.key``, varied): on the even half, per column and side
    (``<=`` or ``>=``), the threshold keeping the most draws with no failure; the best column is kept and
    then checked on the odd half (no second try there). Of the confirmed candidates the one holding for
    more runs is stated (the certificate first when ``prefer_certificate``). Otherwise ``fails`` with the
    rate. The evidence gives the success rates inside and outside the tried condition.
    """
    import numpy as np
    import pandas as pd

    t = pd.DataFrame(list(rows))
    t = t[(t["method"].astype(str) == method) & ~t["status"].isin(("invalid_setup", "error"))]
    if t.empty:
        return None
    success = t["success"].map(_bool).to_numpy(bool)
    k, n = int(success.sum()), len(t)
    overall = f"{method}: {_rate_text(k, n)} of the valid runs succeeded"
    if k == n:
        return SweepVerdict(verdict=HOLDS, condition=None, evidence=overall + " (every one)", inside=(k, n))
    draw = t["draw"].to_numpy(int) if "draw" in t else t["run_id"].to_numpy(int)
    even = draw % 2 == 0
    candidates: list[tuple[str, np.ndarray, str]] = []  # (condition, mask over t, how it was found)
    if "certified" in t and t["certified"].map(_bool).any():
        mask = t["certified"].map(_bool).to_numpy(bool)
        candidates.append(("the start is inside the sampled certificate of the run's own config "
                           "(docs/theory/certificate.md; "
                           "`certified`)", mask, "the certificate"))
    numeric = [c for c in t.columns if "." in c and pd.api.types.is_numeric_dtype(t[c])
               and not pd.api.types.is_bool_dtype(t[c]) and t[c].nunique() > 1]
    best = None
    for column in numeric:
        found = _threshold(t.loc[even, column], success[even])
        if found is not None and (best is None or found[2] > best[1][2]):
            best = (column, found)
    if best is not None:
        column, (thr, side, kept) = best
        values = t[column].to_numpy(float)
        mask = values <= thr if side == "<=" else values >= thr
        candidates.append((f"{column} {side} {thr:.4g}", mask, f"the threshold keeping the most even draws ({kept}) "
                                                              "with no failure"))
    tried, confirmed = [], []
    for condition, mask, how in candidates:
        ke, ne = int(success[mask & even].sum()), int((mask & even).sum())
        ko, no = int(success[mask & ~even].sum()), int((mask & ~even).sum())
        inside = (int(success[mask].sum()), int(mask.sum()))
        outside = (int(success[~mask].sum()), int((~mask).sum()))
        ok = ne > 0 and ke == ne and ko == no and inside[1] >= min_draws
        why = ("" if ok else f" - not enough: fewer than {min_draws} runs inside"
               if ke == ne and ko == no else " - not confirmed: failures inside on the "
               + ("even (finding) half" if ke < ne else "odd (confirming) half"))
        tried.append(f"{condition} ({how}; even draws {ke}/{ne}, odd draws {ko}/{no}; inside "
                     f"{_rate_text(*inside)}, outside {_rate_text(*outside)}){why}")
        if ok:
            confirmed.append((condition, inside, outside, how == "the certificate"))
    evidence = overall + ("; conditions tried: " + "; ".join(tried) if tried else "; no condition to try")
    if confirmed:
        certificate = [c for c in confirmed if c[3]]
        condition, inside, outside, _ = (certificate[0] if prefer_certificate and certificate
                                         else max(confirmed, key=lambda c: c[1][1]))
        return SweepVerdict(verdict=CONDITIONAL, condition=f"{condition} (found on the even draws, confirmed on the "
                            f"odd ones; {inside[1]} runs, all successful)", evidence=evidence, inside=inside,
                            outside=outside)
    return SweepVerdict(verdict=FAILS, condition=None, evidence=evidence, inside=(k, n))


def _bool(value: Any) -> bool:
    if isinstance(value, str):
        if value.strip().lower() not in ("true", "false", "1", "0"):
            raise ValueError(f"not a boolean: {value!r}")
        return value.strip().lower() in ("true", "1")
    return bool(value)


def read_sweep(sweep_dir: Path) -> list[dict[str, Any]] | None:
    """The rows of a sweep directory: ``results.parquet``, else ``results.csv``; None if neither.

    Raises
    ------
    ValueError
        A file without the columns ``run_id, method, level, status, success``.
    """
    sweep_dir = Path(sweep_dir)
    parquet, table = sweep_dir / "results.parquet", sweep_dir / "results.csv"
    rows: list[dict[str, Any]] | None = None
    if parquet.is_file():
        import pandas as pd

        rows = pd.read_parquet(parquet).to_dict("records")
        source = parquet
    elif table.is_file():
        with table.open(newline="") as fh:
            rows = list(csv.DictReader(fh))
        source = table
    if rows is None:
        return None
    needed = {"run_id", "method", "level", "status", "success"}
    missing = needed - set(rows[0]) if rows else set()
    if missing:
        raise ValueError(f"{source}: missing columns {sorted(missing)}")
    for r in rows:
        r["run_id"], r["success"] = int(r["run_id"]), _bool(r["success"])
    return rows


def verdict_of_proof(proof: Mapping[str, Any]) -> str:
    """The ledger verdict of a ``bvs prove`` result (a :func:`bvs_theory.proofs.run_all.results_to_json` dict)."""
    try:
        return PROOF_VERDICTS[proof["verdict"]]
    except KeyError:
        raise ValueError(f"proof {proof.get('id')!r}: unknown verdict {proof.get('verdict')!r}") from None


def text_table(head: Sequence[str], rows: Sequence[Sequence[str]], widths: Sequence[int]) -> str:
    """A plain-text table, long cells wrapped to the column widths."""
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True)).rstrip(),
             "  ".join("-" * w for w in widths)]
    for row in rows:
        cells = [textwrap.wrap(str(c), w) or [""] for c, w in zip(row, widths, strict=True)]
        for k in range(max(len(c) for c in cells)):
            lines.append("  ".join((c[k] if k < len(c) else "").ljust(w)
                                   for c, w in zip(cells, widths, strict=True)).rstrip())
    return "\n".join(lines)


def format_table(claims: Sequence[Claim]) -> str:
    """The ledger as a plain-text table (what ``bvs claims`` prints), with a count per verdict."""
    rows = [[c.id, c.claim, c.where, c.verdict, c.condition or "-", c.evidence] for c in claims]
    table = text_table(COLUMNS, rows, (14, 34, 18, 13, 30, 60))
    counts = ", ".join(f"{sum(c.verdict == v for c in claims)} {v}" for v in VERDICTS)
    return f"{table}\n{len(claims)} claims: {counts}"


def _cell(text: str | None) -> str:
    return "-" if not text else text.replace("|", "\\|").replace("\n", " ")


def markdown(claims: Sequence[Claim], *, title: str = "# Claims ledger: the paper's claims and their verdicts",
             intro: str = "") -> str:
    """``claims.md``: the table (id, claim, where, verdict, condition, evidence) and each row's command."""
    lines = [title, ""] + ([intro, ""] if intro else [])
    lines += ["| id | claim | where | verdict | condition | evidence |", "|---|---|---|---|---|---|"]
    lines += [f"| {c.id} | {_cell(c.claim)} | {_cell(c.where)} | **{c.verdict}** | {_cell(c.condition)} | "
              f"{_cell(c.evidence)} |" for c in claims]
    lines += ["", "Commands that produce (or rerun) each row's evidence:", ""]
    lines += [f"- {c.id}: `{c.command}`" for c in claims]
    return "\n".join(lines) + "\n"


def to_json(claims: Sequence[Claim]) -> list[dict[str, Any]]:
    """The ledger as a JSON-ready list (keys :data:`COLUMNS` and ``command``)."""
    return [c.to_dict() for c in claims]

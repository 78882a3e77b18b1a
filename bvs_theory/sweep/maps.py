"""Convergence maps from a sweep's rows: success rates with Wilson intervals, paired outcomes.

Pure functions on the row table (:mod:`bvs_theory.sweep.engine`); :func:`write_maps` writes the
CSVs, the PNGs (through :mod:`bvs_theory.plots`) and ``summary.md`` into the sweep directory.

Success rates count only runs that could start: ``invalid_setup`` rows (the draw was
impossible) and ``error`` rows (the software failed) are left out and counted apart.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from bvs_theory.sweep.engine import SweepStore
from bvs_theory.sweep.spec import run_config

__all__ = ["Z95", "EXCLUDED", "TUNING_KEY", "TUNED_METHODS", "split_tunings", "wilson_interval", "rated",
           "success_vs", "success_heatmap", "paired_outcomes",
           "method_summary", "RATIO_BINS", "ARM_FAILURES", "success_vs_ratio", "row_budgets", "CertificateCheck",
           "certificate_check", "ProofCheck", "proof_check", "write_maps"]

#: Two-sided 95 % normal quantile (Phi^-1(0.975)).
Z95 = 1.959963984540054
#: Statuses left out of success rates.
EXCLUDED = ("invalid_setup", "error")
#: A varied column with at most this many distinct values is grouped by value, else binned.
_MAX_LEVELS = 8


def wilson_interval(successes: ArrayLike, n: ArrayLike, z: float = Z95) -> tuple[NDArray, NDArray]:
    """Wilson score interval (Wilson 1927) for a binomial proportion, elementwise.

    ``(p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)`` with ``p = k/n``;
    ``(nan, nan)`` where ``n = 0``.
    """
    k, n = np.asarray(successes, float), np.asarray(n, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = k / n
        denom = 1 + z * z / n
        centre = (p + z * z / (2 * n)) / denom
        half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    lo = np.where(k == 0, 0.0, centre - half)  # exact ends (the formula leaves ~1e-17 by rounding)
    hi = np.where(k == n, 1.0, centre + half)
    empty = n == 0
    return np.where(empty, np.nan, np.clip(lo, 0, 1)), np.where(empty, np.nan, np.clip(hi, 0, 1))


#: The grid key of the estimating KP laws' tuning, and the methods that read it.
TUNING_KEY = "controller.kp_tuning"
TUNED_METHODS = ("kp-kalman", "kp-broyden")


def split_tunings(table: pd.DataFrame) -> pd.DataFrame:
    """The rows of a sweep that varies ``[controller] kp_tuning``, one method per law and tuning.

    An estimating KP law's rows of the ``fixed`` tuning become the method ``"<method> (fixed)"``,
    with the draw id of the same draw in the ``noise-aware`` cell (every drawn column but the
    tuning equal), so paired outcomes pair them with DP on that draw. The other methods do not
    read the tuning: their rows of the ``fixed`` cells repeat the same runs and are dropped, so that
    no run counts twice. A table without the column is returned as it is.
    """
    if TUNING_KEY not in table.columns or table[TUNING_KEY].nunique() < 2:
        return table
    fixed = table[TUNING_KEY] == "fixed"
    tuned = table["method"].isin(TUNED_METHODS)
    out = table[~fixed | tuned].copy()
    moved = (out[TUNING_KEY] == "fixed") & out["method"].isin(TUNED_METHODS)
    drawn = [c for c in table.columns if "." in c and c != TUNING_KEY]
    if drawn:
        partner = (table.loc[~fixed, [*drawn, "draw"]].drop_duplicates(drawn)
                   .set_index(drawn)["draw"])
        keys = pd.MultiIndex.from_frame(out.loc[moved, drawn]) if len(drawn) > 1 else out.loc[moved, drawn[0]]
        out.loc[moved, "draw"] = partner.reindex(keys).to_numpy()
    out.loc[moved, "method"] = out.loc[moved, "method"] + " (fixed)"
    return out


def rated(table: pd.DataFrame) -> pd.DataFrame:
    """The rows that count in success rates (not ``invalid_setup`` nor ``error``)."""
    return table[~table["status"].isin(EXCLUDED)]


def _rates(grouped: pd.core.groupby.DataFrameGroupBy) -> pd.DataFrame:
    out = grouped["success"].agg(n="size", successes="sum").reset_index()
    out["successes"] = out["successes"].astype(int)
    out["rate"] = out["successes"] / out["n"]
    out["wilson_lo"], out["wilson_hi"] = wilson_interval(out["successes"], out["n"])
    return out


def _binned(values: pd.Series, bins: int, log: bool = False) -> tuple[pd.Series, pd.Series, pd.Series]:
    """(bin centre, lo, hi) of each value: its own value for a few levels, else equal-width bins
    (equal in log for ``log``, e.g. the log-uniform ``.scale`` factors; centre = geometric mean)."""
    distinct = np.unique(values.dropna())
    if distinct.size <= _MAX_LEVELS:
        return values.astype(float), values.astype(float), values.astype(float)
    edges = (np.geomspace if log else np.linspace)(distinct[0], distinct[-1], bins + 1)
    index = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, bins - 1)
    lo, hi = edges[index], edges[index + 1]
    centre = np.sqrt(lo * hi) if log else (lo + hi) / 2
    return tuple(pd.Series(v, index=values.index) for v in (centre, lo, hi))


def _is_log(column: str) -> bool:
    return column.endswith(".scale")


def success_vs(table: pd.DataFrame, column: str, bins: int = 6) -> pd.DataFrame:
    """Success rate per method and level against ``column`` (binned when it has many values).

    Columns: method, level, bin (centre), bin_lo, bin_hi, n, successes, rate, wilson_lo, wilson_hi,
    invalid_setup (runs of that bin left out as impossible draws).
    """
    t = table.dropna(subset=[column])
    binned = _binned(t[column].astype(float), bins, _is_log(column))
    t = t.assign(**dict(zip(("bin", "bin_lo", "bin_hi"), binned, strict=True)))
    keys = ["method", "level", "bin", "bin_lo", "bin_hi"]
    rates = _rates(rated(t).groupby(keys))
    invalid = (t["status"] == "invalid_setup").groupby([t[k] for k in keys]).sum().rename("invalid_setup")
    return rates.merge(invalid.reset_index(), on=keys, how="left")


def success_heatmap(table: pd.DataFrame, x: str, y: str, bins: int = 6) -> pd.DataFrame:
    """Success rate per method and level over bins of two columns (``x_bin``, ``y_bin``)."""
    t = rated(table).dropna(subset=[x, y])
    t = t.assign(x_bin=_binned(t[x].astype(float), bins, _is_log(x))[0],
                 y_bin=_binned(t[y].astype(float), bins, _is_log(y))[0])
    return _rates(t.groupby(["method", "level", "x_bin", "y_bin"]))


def paired_outcomes(table: pd.DataFrame, reference: str = "dp") -> pd.DataFrame:
    """Per level and other method: draws where both, only ``reference``, only the other, or neither succeed.

    Only draws where both runs could start count (the paired comparison of docs/theory/sweeps.md).
    """
    t = rated(table)
    rows = []
    for level, at_level in t.groupby("level"):
        wide = at_level.pivot(index="draw", columns="method", values="success")
        if reference not in wide:
            continue
        for other in [m for m in wide.columns if m != reference]:
            pair = wide[[reference, other]].dropna().astype(bool)
            a, b = pair[reference], pair[other]
            rows.append({"level": level, "reference": reference, "other": other, "draws": len(pair),
                         "both": int((a & b).sum()), "reference_only": int((a & ~b).sum()),
                         "other_only": int((~a & b).sum()), "neither": int((~a & ~b).sum())})
    return pd.DataFrame(rows, columns=["level", "reference", "other", "draws", "both", "reference_only",
                                       "other_only", "neither"])


def method_summary(table: pd.DataFrame) -> pd.DataFrame:
    """Per method and level: runs, statuses, success rate with its Wilson interval, median time."""
    rows = []
    for (method, level), g in table.groupby(["method", "level"], sort=False):
        r = rated(g)
        k, n = int(r["success"].sum()), len(r)
        lo, hi = wilson_interval(k, n)
        ttc = r.loc[r["success"].astype(bool), "time_to_converge_s"]
        rows.append({"method": method, "level": level, "runs": len(g), "rated": n, "successes": k,
                     "rate": k / n if n else math.nan, "wilson_lo": float(lo), "wilson_hi": float(hi),
                     "median_time_to_converge_s": float(ttc.median()) if len(ttc) else math.nan,
                     "invalid_setup": int((g["status"] == "invalid_setup").sum()),
                     "error": int((g["status"] == "error").sum()),
                     **{f"status_{s}": int(c) for s, c in r["status"].value_counts().items()}})
    return pd.DataFrame(rows).fillna({c: 0 for c in pd.DataFrame(rows).columns if c.startswith("status_")})


#: Bins of the certificate ratio ``||D e(y0)||∞ / c*`` (the last is open: it holds ``inf``, no certificate).
RATIO_BINS = (0.0, 1.0, 2.0, 4.0, math.inf)
_RATIO_LABELS = ("< 1", "1-2", "2-4", "> 4")
_RATIO_CENTRES = (0.5, 1.5, 3.0, 6.0)  # where the plot puts each bin
#: Statuses that are the arm's failure, not the law's: the certificate leaves them out (docs/theory/certificate.md).
ARM_FAILURES = ("joint_limit", "ik_failed")


def success_vs_ratio(table: pd.DataFrame) -> pd.DataFrame:
    """DP's success rate against the certificate ratio of its start, in :data:`RATIO_BINS`.

    Rated DP rows with a ratio (``certificate_ratio`` not NaN; ``inf``, no certificate or a start not
    seen, falls in the last bin). Columns: method, level, bin (plot position), bin_lo, bin_hi, label, n,
    successes, rate, wilson_lo, wilson_hi, certified (rows of the bin with ``certified`` true).
    """
    cols = ["method", "level", "bin", "bin_lo", "bin_hi", "label", "n", "successes", "rate", "wilson_lo",
            "wilson_hi", "certified"]
    if "certificate_ratio" not in table.columns:
        return pd.DataFrame(columns=cols)
    t = rated(table)
    t = t[(t["method"] == "dp") & t["certificate_ratio"].notna()]
    if t.empty:
        return pd.DataFrame(columns=cols)
    ratio = t["certificate_ratio"].astype(float).to_numpy()
    index = np.clip(np.searchsorted(RATIO_BINS, ratio, side="right") - 1, 0, len(_RATIO_LABELS) - 1)
    index = np.where(ratio == 1.0, 0, index)  # ratio 1 is on the region's boundary: inside
    t = t.assign(bin=np.take(_RATIO_CENTRES, index), bin_lo=np.take(RATIO_BINS[:-1], index),
                 bin_hi=np.take(RATIO_BINS[1:], index), label=np.take(_RATIO_LABELS, index),
                 certified=t["certified"].astype(bool))
    keys = ["method", "level", "bin", "bin_lo", "bin_hi", "label"]
    out = _rates(t.groupby(keys))
    certified = t.groupby(keys)["certified"].sum().astype(int).rename("certified").reset_index()
    return out.merge(certified, on=keys, how="left")[cols]


def row_budgets(directory: str | Path, run_ids: Sequence[int]) -> pd.DataFrame:
    """Per run (index run_id): ``pixel_noise_px``, ``budget_ticks`` (duration x rate) and ``hold_ticks``
    (hold x rate) of its own config, rebuilt from the sweep directory's stored spec."""
    spec = SweepStore(directory).spec()
    rows = []
    for run_id in run_ids:
        cfg = run_config(spec, int(run_id))
        rate = cfg.controller.rate_hz
        rows.append({"run_id": int(run_id), "pixel_noise_px": float(cfg.sensing.pixel_noise_px),
                     "budget_ticks": float(cfg.scenario.duration_s * rate),
                     "hold_ticks": float(math.ceil(cfg.controller.hold_s * rate - 1e-9))})
    return pd.DataFrame(rows, columns=["run_id", "pixel_noise_px", "budget_ticks", "hold_ticks"]).set_index("run_id")


@dataclass(frozen=True, kw_only=True)
class CertificateCheck:
    """docs/theory/certificate.md's prediction on a sweep's rows: every certified noise-free draw whose tick bound plus
    the hold fits its time budget converges, unless the arm fails.

    Attributes
    ----------
    certified : int
        DP rows at the Cartesian level (the certified law) with ``certified`` true (rated).
    eligible : int
        Of those, noise-free (pixel noise 0) with ``certified_ticks + hold <= duration x rate``.
    converged : int
        Eligible rows with status ``converged``.
    arm_failures : dict
        Eligible rows per status of :data:`ARM_FAILURES` (not a refutation).
    counterexamples : list of int
        run_id of every other eligible row (a refutation of the theorem, or of the sampled level).
    not_eligible : int
        Certified rows left out (noisy, or a tick bound beyond the budget).
    """

    certified: int
    eligible: int
    converged: int
    arm_failures: dict[str, int]
    counterexamples: list[int]
    not_eligible: int

    @property
    def holds(self) -> bool:
        """No counterexample (vacuous when nothing is eligible)."""
        return not self.counterexamples

    def sentence(self) -> str:
        """The check in so many words, with its counts."""
        arm = sum(self.arm_failures.values())
        arm_text = ", ".join(f"{s} {n}" for s, n in self.arm_failures.items() if n) or "none"
        head = (f"Prediction (docs/theory/certificate.md): every certified noise-free draw whose tick bound plus the "
                f"hold fits its "
                f"time budget converges, unless the arm fails. {self.certified} DP runs are certified; "
                f"{self.eligible} are noise-free with the bound within the budget ({self.not_eligible} left out); "
                f"of these {self.converged} converged, {arm} failed by the arm ({arm_text}: not a refutation)")
        if not self.eligible:
            return head + ": nothing to check (vacuous)."
        if self.holds:
            return head + f" and none failed otherwise: the prediction holds on all {self.eligible}."
        ids = ", ".join(str(i) for i in self.counterexamples[:20])
        more = f" (and {len(self.counterexamples) - 20} more)" if len(self.counterexamples) > 20 else ""
        return head + f"; {len(self.counterexamples)} did not converge: the prediction FAILS (run_id {ids}{more})."


def certificate_check(table: pd.DataFrame, budgets: pd.DataFrame | None) -> CertificateCheck:
    """:class:`CertificateCheck` of ``table``'s rows; ``budgets`` from :func:`row_budgets` (None: every
    certified row is taken as noise-free and within its budget only if the table's columns say so)."""
    if "certified" not in table.columns:
        return CertificateCheck(certified=0, eligible=0, converged=0, arm_failures={s: 0 for s in ARM_FAILURES},
                                counterexamples=[], not_eligible=0)
    t = rated(table)
    t = t[(t["method"] == "dp") & (t["level"] == "cartesian") & t["certified"].astype(bool)]
    if budgets is None or t.empty:
        fits = pd.Series(budgets is not None, index=t.index)
    else:
        b = budgets.reindex(t["run_id"].to_numpy())
        fits = pd.Series((b["pixel_noise_px"].to_numpy() == 0)
                         & (t["certified_ticks"].to_numpy(float) + b["hold_ticks"].to_numpy()
                            <= b["budget_ticks"].to_numpy()), index=t.index)
    e = t[fits]
    arm = {s: int((e["status"] == s).sum()) for s in ARM_FAILURES}
    bad = e[(e["status"] != "converged") & ~e["status"].isin(ARM_FAILURES)]
    return CertificateCheck(certified=len(t), eligible=len(e), converged=int((e["status"] == "converged").sum()),
                            arm_failures=arm, counterexamples=[int(i) for i in bad["run_id"]],
                            not_eligible=len(t) - len(e))


@dataclass(frozen=True, kw_only=True)
class ProofCheck:
    """The trajectory certificate's prediction on a sweep's rows (``[sweep] proofs``): every proved
    noise-free Cartesian DP run converges, unless the arm fails (docs/theory/robust.md).

    Attributes
    ----------
    proved : int
        Rated Cartesian DP rows with ``proved`` true.
    noise_free : int
        Of those, run without pixel noise (the proof's setting); the others are left out.
    successes : int
        Noise-free proved rows that succeeded (converged within the paper's bounds).
    converged_outside_bounds : int
        Converged (within the run's tolerance) but outside the paper's bounds at the end.
    arm_failures : dict
        Noise-free proved rows per status of :data:`ARM_FAILURES` (the arm's failure, not the law's).
    law_failures : list of int
        run_id of every other noise-free proved row: a failure of the law the proof rules out.
    """

    proved: int
    noise_free: int
    successes: int
    converged_outside_bounds: int
    arm_failures: dict[str, int]
    law_failures: list[int]

    def sentence(self) -> str:
        """The check in so many words, with its counts."""
        arm = ", ".join(f"{s} {n}" for s, n in self.arm_failures.items() if n) or "none"
        text = (f"Prediction (docs/theory/robust.md): every proved noise-free DP start converges unless the arm "
                f"fails. {self.proved} DP runs are proved from their start, {self.noise_free} of them noise-free: "
                f"{self.successes} succeeded, {self.converged_outside_bounds} converged outside the paper's bounds, "
                f"arm failures: {arm}; law failures: {len(self.law_failures)}")
        if self.law_failures:
            ids = ", ".join(str(i) for i in self.law_failures[:20])
            return text + f" (run_id {ids}): the prediction FAILS."
        return text + (": the prediction holds." if self.noise_free else ": nothing to check (vacuous).")


def proof_check(table: pd.DataFrame, budgets: pd.DataFrame | None) -> ProofCheck | None:
    """:class:`ProofCheck` of ``table``'s rows (None without a ``proved`` column); ``budgets`` from
    :func:`row_budgets` (its ``pixel_noise_px``; None: every proved row taken as noise-free)."""
    if "proved" not in table.columns:
        return None
    t = rated(table)
    t = t[(t["method"] == "dp") & (t["level"] == "cartesian") & t["proved"].astype(bool)]
    quiet = (np.ones(len(t), dtype=bool) if budgets is None or t.empty
             else budgets.reindex(t["run_id"].to_numpy())["pixel_noise_px"].to_numpy() == 0)
    e = t[quiet]
    converged = e["status"] == "converged"
    success = e["success"].astype(bool)
    arm = {s: int((e["status"] == s).sum()) for s in ARM_FAILURES}
    bad = e[~converged & ~e["status"].isin(ARM_FAILURES)]
    return ProofCheck(proved=len(t), noise_free=len(e), successes=int(success.sum()),
                      converged_outside_bounds=int((converged & ~success).sum()), arm_failures=arm,
                      law_failures=[int(i) for i in bad["run_id"]])


def _slug(column: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", column).strip("_")


def _markdown(frame: pd.DataFrame, floats: str = "{:.3g}") -> str:
    cols = list(frame.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, row in frame.iterrows():
        cells = [floats.format(v) if isinstance(v, float) else str(v) for v in row]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_maps(directory: str | Path, table: pd.DataFrame, varied: Sequence[str], *, name: str = "sweep",
               bins: int = 6, client: Any = None) -> list[Path]:
    """Write every map (PNG + CSV of the plotted numbers) and ``summary.md`` into ``directory``.

    ``client``: a Dask client whose workers see this disk (the sweep's local cluster, still open): they
    draw the figures, one task each; without one they are drawn here, one after the other.
    """
    out = Path(directory)
    paths: list[Path] = []
    figures = _Figures(client)
    table = split_tunings(table)  # the tunings of the KP laws as methods of their own
    varied = [c for c in varied if c in table.columns and table[c].nunique() > 1 and c != TUNING_KEY]
    summary = method_summary(table)
    paired = paired_outcomes(table)
    summary.to_csv(out / "summary_methods.csv", index=False)
    paired.to_csv(out / "map_paired.csv", index=False)
    paths += [out / "summary_methods.csv", out / "map_paired.csv"]
    if len(paired):
        figures.draw("plot_sweep_paired", (paired,), out / "map_paired.png")
    sections = []
    for column in varied:
        data = success_vs(table, column, bins)
        stem = out / f"map_success_vs_{_slug(column)}"
        data.to_csv(stem.with_suffix(".csv"), index=False)
        paths.append(stem.with_suffix(".csv"))
        if len(data):  # no rated run at all (every draw impossible): the CSV says so, no figure
            figures.draw("plot_sweep_success", (data, column), stem.with_suffix(".png"))
        sections.append((column, data))
    if len(varied) >= 2:
        x, y = varied[:2]
        heat = success_heatmap(table, x, y, bins)
        heat.to_csv(out / "map_heatmap.csv", index=False)
        paths.append(out / "map_heatmap.csv")
        if len(heat):
            figures.draw("plot_sweep_heatmap", (heat, x, y), out / "map_heatmap.png")
    ratio = success_vs_ratio(table)
    check = None
    if len(ratio):
        ratio.to_csv(out / "map_success_vs_certificate_ratio.csv", index=False)
        paths.append(out / "map_success_vs_certificate_ratio.csv")
        figures.draw("plot_sweep_success", (ratio, "certificate_ratio"), out / "map_success_vs_certificate_ratio.png")
        certified_ids = table.loc[(table["method"] == "dp") & table["certified"].astype(bool), "run_id"]
        budgets = None
        if (out / "sweep.json").is_file():
            budgets = row_budgets(out, certified_ids.tolist())
        check = certificate_check(table, budgets)
    proofs = None
    if "proved" in table.columns:
        proved_ids = table.loc[table["proved"].astype(bool), "run_id"]
        proofs = proof_check(table, row_budgets(out, proved_ids.tolist()) if (out / "sweep.json").is_file() else None)
    counts = table["status"].value_counts()
    md = [f"# Sweep `{name}`: where each method works", "",
          f"{len(table)} runs; statuses: " + ", ".join(f"{s} {c}" for s, c in counts.items()) + ".",
          f"Success = converged and the paper's bounds at the end (|e| <= 1 px / 1 deg, position < 1 mm "
          f"per axis, line direction < 1 deg). Rates exclude `invalid_setup` "
          f"({int(counts.get('invalid_setup', 0))} runs: impossible draws) and `error` "
          f"({int(counts.get('error', 0))} runs); intervals are 95 % Wilson score intervals.", "",
          "## Per method", "",
          _markdown(summary[["method", "level", "runs", "rated", "successes", "rate", "wilson_lo", "wilson_hi",
                             "median_time_to_converge_s", "invalid_setup", "error"]]), ""]
    if len(paired):
        md += ["## Paired outcomes (same draw)", "", _markdown(paired), ""]
    for column, data in sections:
        md += [f"## Success rate vs `{column}`", "",
               _markdown(data[["method", "level", "bin_lo", "bin_hi", "n", "rate", "wilson_lo", "wilson_hi",
                               "invalid_setup"]]), ""]
    if check is not None:
        md += ["## Success vs the certificate ratio (DP)", "",
               "The ratio is ||D e(y0)||∞ / c* of the start for the sampled certificate of the row's own config "
               "(docs/theory/certificate.md; `inf`, no certificate, is in `> 4`); `certified` counts the starts "
               "inside it.", "",
               _markdown(ratio[["method", "level", "label", "n", "successes", "rate", "wilson_lo", "wilson_hi",
                                "certified"]]), "",
               check.sentence() if budgets is not None else
               check.sentence() + " (No stored spec: the time budgets are unknown, nothing is checked.)", ""]
    if proofs is not None:
        md += ["## Proved from the start (DP)", "",
               "`proved`: the trajectory certificate of the row's own start on its own rig (the ideal Cartesian "
               "loop, no noise, no joint limits) reaches the verified core; `proof_reason` says why not.", "",
               proofs.sentence(), ""]
    (out / "summary.md").write_text("\n".join(md))
    paths.append(out / "summary.md")
    return paths + figures.paths()


class _Figures:
    """The figures of :func:`write_maps`: drawn here as they come, or each a task on ``client``'s workers,
    submitted as soon as its numbers are ready (the next ones are computed while the workers draw)."""

    def __init__(self, client: Any) -> None:
        self.client, self.done = client, []

    def draw(self, plot: str, args: tuple[Any, ...], path: Path) -> None:
        self.done.append(_draw(plot, args, path) if self.client is None else
                         self.client.submit(_draw, plot, args, path, pure=False))

    def paths(self) -> list[Path]:
        return self.done if self.client is None else self.client.gather(self.done)


def _draw(plot: str, args: tuple[Any, ...], path: Path) -> Path:
    """``plots.<plot>(*args)`` saved as the PNG ``path`` (one task of :func:`write_maps`, or called here)."""
    from bvs_theory import plots  # matplotlib: loaded where a figure is drawn, never by the maps' numbers

    return plots.save_figure(getattr(plots, plot)(*args), path)

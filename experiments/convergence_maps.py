"""The shipped sweeps (``experiments/sweeps/*.toml``) and their convergence maps.

``bvs reproduce --sweeps`` runs each at full size on Dask into ``<out>/sweeps/<name>/``
(``results.parquet`` / ``.csv``, the maps, ``summary.md``); plain ``bvs reproduce`` runs the
reduced versions of :data:`REDUCED` in-process into ``<out>/sweeps_reduced/<name>/`` (a few
draws each, every grid key cut to its two ends: a smoke test of the whole chain, not a map).
Both write ``convergence_maps.md`` (one table per sweep: success rate per method with its
95 % Wilson interval, the invalid share, the median time to converge).

Run alone: ``python -m bvs_theory.experiments.convergence_maps --out results/ [--full] [--workers N]``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bvs_theory.core.files import write_text_atomic
from bvs_theory.experiments.runs import QUICK_DURATION_S
from bvs_theory.sweep.engine import run_sweep
from bvs_theory.sweep.maps import method_summary, paired_outcomes, rated, write_maps
from bvs_theory.sweep.spec import SweepSpec, load_spec, shipped_sweeps

__all__ = ["REDUCED", "EXTRA_MAPS", "reduced", "run_shipped", "run_one", "write_markdown", "markdown", "main"]

#: Draws per grid cell of each reduced sweep (plain ``bvs reproduce``; under ~3 s each).
REDUCED = {"calibration": 6, "basin": 6, "sensing": 1, "markers": 3, "gains": 3, "certified": 3, "proved": 3}
#: Row columns mapped beside a sweep's varied values.
EXTRA_MAPS = {"markers": ["pairing_min_dominance_goal"]}


def reduced(spec: SweepSpec, *, quick: bool = False) -> SweepSpec:
    """``spec`` with :data:`REDUCED` draws, each grid key cut to its first and last values, and no start
    certificates (a verified core costs seconds: the full sweep has them)."""
    grid = {key: [values[0], values[-1]] for key, values in spec.grid if len(values) > 2}
    fixed = {"scenario.duration_s": QUICK_DURATION_S} if quick else None
    return spec.with_changes(samples=REDUCED.get(spec.name, 2), grid=grid, fixed=fixed, proofs=False)


def run_shipped(out_dir: Path, *, full: bool = False, quick: bool = False, workers: int | None = None,
                progress: bool = False, names: Sequence[str] | None = None, client: Any = None) -> dict[str, Path]:
    """Run every shipped sweep (full size, or :func:`reduced`) and draw its maps; name -> directory.

    ``client``: an open Dask client for the full sweeps' chunks and figures (instead of ``workers``).
    """
    dirs = {name: run_one(name, out_dir, full=full, quick=quick, workers=workers, progress=progress, client=client)
            for name in shipped_sweeps() if names is None or name in names}
    write_markdown(out_dir, dirs, full=full)
    return dirs


def run_one(name: str, out_dir: Path, *, full: bool = False, quick: bool = False, workers: int | None = None,
            progress: bool = False, client: Any = None) -> Path:
    """Run the shipped sweep ``name`` (full size on Dask, or :func:`reduced` in this process) into
    ``out_dir/sweeps/<name>/`` (``sweeps_reduced/`` if reduced) and draw its maps; return the directory."""
    path = shipped_sweeps()[name]
    spec = load_spec(path)
    if not full:
        spec = reduced(spec, quick=quick)
    target = Path(out_dir) / ("sweeps" if full else "sweeps_reduced") / name
    report = run_sweep(spec, target, workers=workers if full else 0, progress=progress,
                       spec_text=path.read_text(encoding="utf-8") if full else None,
                       client=client if full else None)
    write_maps(target, report.table, [*spec.varied(), *EXTRA_MAPS.get(name, [])], name=name,
               client=client if full else None)
    return target


def write_markdown(out_dir: Path, dirs: dict[str, Path], *, full: bool) -> Path:
    """Write ``out_dir/convergence_maps.md`` (:func:`markdown`; to a temporary name, then renamed)."""
    return write_text_atomic(Path(out_dir) / "convergence_maps.md", markdown(dirs, full=full))


def markdown(dirs: dict[str, Path], *, full: bool) -> str:
    """One success table per sweep (from each directory's ``results.parquet``)."""
    import pandas as pd

    size = "full size" if full else "reduced (smoke test: a few draws, not a map)"
    lines = [f"# Convergence maps ({size})", "",
             "Success = converged and the paper's bounds at the end; rates exclude impossible draws "
             "(`invalid_setup`); 95 % Wilson intervals. Maps and tables per sweep in its directory.", ""]
    for name, directory in dirs.items():
        table = pd.read_parquet(directory / "results.parquet")
        summary = method_summary(table)
        lines += [f"## {name} ({len(table)} runs, `{directory.name}/summary.md`)", "",
                  "| method | level | rated | success rate [95 % CI] | invalid_setup | median time (s) |",
                  "|---|---|---|---|---|---|"]
        for r in summary.itertuples():
            lines.append(f"| {r.method} | {r.level} | {r.rated} | {r.rate:.2f} [{r.wilson_lo:.2f}, {r.wilson_hi:.2f}] "
                         f"| {r.invalid_setup} | {r.median_time_to_converge_s:.2f} |")
        lines.append("")
        for p in paired_outcomes(table).itertuples():
            lines.append(f"- same draw, {p.level}: only DP succeeds on {p.reference_only}, only {p.other} on "
                         f"{p.other_only}, both on {p.both}, neither on {p.neither} of {p.draws}.")
        if "pairing_sign_changes" in table and table["pairing_sign_changes"].nunique() > 1:
            by = rated(table).groupby(["method", "pairing_sign_changes"])["success"].agg(["mean", "size"])
            for (method, changes), r in by.iterrows():
                lines.append(f"- {method}: {r['mean']:.2f} success over {int(r['size'])} runs whose paired "
                             f"sensitivities change sign {int(changes)} times between start and goal.")
        lines.append("")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results"))
    parser.add_argument("--full", action="store_true", help="full-size sweeps on Dask (default: reduced)")
    parser.add_argument("--workers", type=int, help="Dask workers for --full (default: the machine's cores)")
    args = parser.parse_args(argv)
    dirs = run_shipped(args.out, full=args.full, workers=args.workers, progress=True)
    print("\n".join(f"{name}: {d}" for name, d in dirs.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())

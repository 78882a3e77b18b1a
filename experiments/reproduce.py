"""``bvs reproduce``: run the paper's simulation and comparison, write every figure and the table.

:func:`reproduce` simulates each run of :data:`bvs_theory.experiments.runs.RUNS` once (a
shared :class:`~bvs_theory.experiments.runs.RunCache`, with a tqdm bar over the runs), saves
every :class:`~bvs_theory.engine.results.SimResult` under ``out_dir/runs/`` and writes, into
``out_dir``, one PNG and one CSV (header row with units) per paper figure, and the accuracy
table as Markdown and CSV:

===================================  ===================================================
``fig07/08_feature_tracks``          Figs. 7-8: features for single-axis moves (px, deg)
``fig11_feature_errors``             Fig. 11, simulation, DP: feature errors (px, deg)
``fig12_pose_errors``                Fig. 12, simulation, DP: pose errors (mm, deg)
``fig13_path_3d``                    Fig. 13, simulation, DP: 3-D path and cameras (mm)
``fig15_camera1_point_errors``       Fig. 15, experiment (Denso): u1, v1 errors, all methods (px)
``fig16_camera1_angle_error``        Fig. 16, experiment: th1 error (deg)
``fig17_camera2_point_errors``       Fig. 17, experiment: u2, v2 errors (px)
``fig18_camera2_angle_error``        Fig. 18, experiment: th2 error (deg)
``fig19_compare_pose_errors``        Fig. 19, experiment: position norm (mm), line direction (deg)
``fig20_compare_paths_3d``           Fig. 20, experiment: 3-D paths (mm)
``certified_region``                 where DP provably works: ||D e|| / c* on slices through the goals
``table_accuracy.md`` / ``.csv``     final errors vs the paper's numbers, verdicts, cost
``findings.md`` (+ 2 figures)        where the theory breaks, with the numbers
``marker_sweep.md`` / ``.csv``       outcome of every method for five p2 placements
``table_arms.md`` / ``.csv``         the experiment's task on the Denso, Puma560, UR5, Panda
``runs/<name>.npz`` / ``.json``      every run (time series; status, summary, config)
``proofs/``                          ``bvs prove``'s reports and ``proofs.json``
``claims.md`` / ``claims.json``      the claims ledger: every claim, verdict, evidence
``convergence_maps.md``              success rates of the shipped sweeps (reduced; with
                                     ``--sweeps`` full size in ``sweeps/<name>/``)
``designs/<name>/``                  with ``--sweeps``: each shipped rig design (``bvs design``) and
                                     its paired validation sweeps
===================================  ===================================================

Run alone: ``python -m bvs_theory.experiments.reproduce --out results/ [--quick]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from tqdm import tqdm

from bvs_theory.design.designer import run_design
from bvs_theory.design.spec import load_design, shipped_designs
from bvs_theory.experiments import (
    arms,
    certified_region,
    convergence_maps,
    fig07_08_feature_tracks,
    fig11_feature_errors,
    fig12_pose_errors,
    fig13_path_3d,
    fig15_18_compare_features,
    fig19_compare_pose,
    fig20_compare_paths,
    findings,
    marker_sweep,
    table_accuracy,
)
from bvs_theory.experiments import claims as ledger
from bvs_theory.experiments.runs import QUICK_DURATION_S, RUNS, RunCache
from bvs_theory.proofs import run_all
from bvs_theory.prove.claims import Claim

__all__ = ["ReproduceReport", "FIGURE_MODULES", "expected_files", "reproduce", "main"]

#: Every writer, in order: module name -> its ``main(out_dir, *, cache, quick)``.
FIGURE_MODULES: dict[str, Callable[..., list[Path]]] = {
    "fig07_08_feature_tracks": fig07_08_feature_tracks.main,
    "fig11_feature_errors": fig11_feature_errors.main,
    "fig12_pose_errors": fig12_pose_errors.main,
    "fig13_path_3d": fig13_path_3d.main,
    "fig15_18_compare_features": fig15_18_compare_features.main,
    "fig19_compare_pose": fig19_compare_pose.main,
    "fig20_compare_paths": fig20_compare_paths.main,
    "certified_region": certified_region.main,
    "table_accuracy": table_accuracy.main,
    "findings": findings.main,
    "marker_sweep": marker_sweep.main,
    "arms": arms.main,
}


@dataclass(frozen=True)
class ReproduceReport:
    """What :func:`reproduce` did.

    Attributes
    ----------
    out_dir : Path
    figures : tuple of Path
        The PNG and CSV files of the figures and the table files, in writing order.
    runs : tuple of Path
        The saved runs (``runs/<name>.npz`` and ``.json``).
    claims : tuple of Claim
        The claims ledger written to ``claims.md`` / ``claims.json`` (after the proofs, in ``proofs/``).
    summaries : mapping of str to dict
        :meth:`~bvs_theory.engine.results.SimResult.summary` of each run, by run name.
    verdicts : mapping of str to str
        The accuracy table's verdict of each run.
    wall_time_s : float
        Total wall time of :func:`reproduce`.
    quick : bool
        Whether the runs were shortened.
    """

    out_dir: Path
    figures: tuple[Path, ...]
    runs: tuple[Path, ...]
    claims: tuple[Claim, ...]
    summaries: Mapping[str, Mapping[str, Any]]
    verdicts: Mapping[str, str]
    wall_time_s: float
    quick: bool
    #: The shipped sweeps' directories, by name (reduced, or full size with ``sweeps=True``).
    sweeps: Mapping[str, Path] = field(default_factory=dict)

    @property
    def paths(self) -> tuple[Path, ...]:
        """Every file written."""
        return self.figures + self.runs

    @property
    def failed_runs(self) -> dict[str, str]:
        """Runs whose status is not ``converged``: name -> ``status: message``."""
        return {k: f"{s['status']}: {s['message']}" for k, s in self.summaries.items() if s["status"] != "converged"}


def expected_files(out_dir: Path) -> list[Path]:
    """Every file :func:`reproduce` writes into ``out_dir`` (figures, table, runs)."""
    out_dir = Path(out_dir)
    stems = ["fig07_feature_tracks", "fig08_feature_tracks", fig11_feature_errors.STEM, fig12_pose_errors.STEM,
             fig13_path_3d.STEM, *fig15_18_compare_features.STEMS.values(), fig19_compare_pose.STEM,
             fig20_compare_paths.STEM, certified_region.STEM]
    files = [out_dir / f"{s}.{ext}" for s in stems for ext in ("png", "csv")]
    files += [out_dir / f"{table_accuracy.STEM}.md", out_dir / f"{table_accuracy.STEM}.csv"]
    files += [out_dir / f"findings_{s}.{ext}" for s in ("pairing", "lyapunov", "jacobian") for ext in ("png", "csv")]
    files += [out_dir / "findings.md", out_dir / "findings.json", out_dir / "marker_sweep.md",
              out_dir / "marker_sweep.csv"]
    files += [out_dir / "proofs" / f"{name}.md" for name in ("index", *run_all.proof_ids())]
    files += [out_dir / "proofs" / run_all.RESULTS_JSON, out_dir / f"{ledger.STEM}.md", out_dir / f"{ledger.STEM}.json"]
    files += [out_dir / f"{arms.STEM}.md", out_dir / f"{arms.STEM}.csv"]
    files += [out_dir / "convergence_maps.md"]
    files += [out_dir / "runs" / f"{name}.{ext}" for name in RUNS for ext in ("npz", "json")]
    return files


def reproduce(out_dir: Path, *, progress: bool = True, quick: bool = False, sweeps: bool = False,
              workers: int | None = None) -> ReproduceReport:
    """Run the paper's simulation and comparison; write every figure (PNG + CSV) and the table.

    Parameters
    ----------
    out_dir : Path
        Output directory (created).
    progress : bool
        Show a tqdm bar over the runs and the figures.
    quick : bool
        Cap every run at :data:`~bvs_theory.experiments.runs.QUICK_DURATION_S` simulated seconds
        (for tests: the figures and the table are complete, the runs are not).
    sweeps : bool
        Run the shipped sweeps at full size on Dask into ``out_dir/sweeps/<name>/`` (minutes);
        otherwise their reduced versions into ``out_dir/sweeps_reduced/<name>/`` (seconds).
    workers : int, optional
        Dask workers of the full sweeps (default: the machine's cores).

    Returns
    -------
    ReproduceReport
    """
    start = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cache = RunCache(out_dir, quick=quick)
    cartesian = [name for name, spec in RUNS.items() if spec.level == "cartesian"]
    with tqdm(total=len(RUNS), desc="reproduce: runs", unit="run", disable=not progress) as bar:
        bar.set_postfix_str(f"{len(cartesian)} Cartesian runs in lockstep")
        cache.prefetch(cartesian)  # one batch per arm and rate
        bar.update(len(cartesian))
        for name in [name for name in RUNS if name not in cartesian]:
            bar.set_postfix_str(name)
            result = cache.get(name)
            bar.set_postfix_str(f"{name}: {result.status}")
            bar.update()
    figures: list[Path] = []
    for writer in tqdm(FIGURE_MODULES.values(), desc="reproduce: figures", unit="fig", disable=not progress):
        figures += writer(out_dir, cache=cache)
    sweep_dirs = convergence_maps.run_shipped(out_dir, full=sweeps, quick=quick, workers=workers,
                                              progress=progress and sweeps)
    figures.append(out_dir / "convergence_maps.md")
    if sweeps:  # the shipped rig designs and their paired validation sweeps (minutes each)
        for name, path in shipped_designs().items():
            run_design(load_design(path), out_dir / "designs" / name, workers=workers, progress=progress,
                       validate=True)
            figures.append(out_dir / "designs" / name / "report.md")
    figures += run_all.write_report(run_all.run_proofs(progress=progress), out_dir / "proofs")
    claims = tuple(ledger.ledger(ledger.load_evidence(out_dir)))
    figures += ledger.write(claims, out_dir)
    results = cache.results()
    rows = table_accuracy.data(results)
    report = ReproduceReport(
        out_dir=out_dir, figures=tuple(figures), runs=tuple(cache.saved), claims=claims,
        summaries=MappingProxyType({k: r.summary() for k, r in results.items()}),
        verdicts=MappingProxyType({row["run"]: row["verdict"].text for row in rows}),
        wall_time_s=time.perf_counter() - start, quick=quick, sweeps=MappingProxyType(sweep_dirs))
    _print_report(report)
    return report


def _print_report(report: ReproduceReport) -> None:
    mode = f" (quick: runs capped at {QUICK_DURATION_S:g} s)" if report.quick else ""
    print(f"bvs reproduce{mode}: {len(report.figures)} figure/table files and {len(report.runs)} run files "
          f"in {report.out_dir} ({report.wall_time_s:.1f} s)")
    print(f"  table: {report.out_dir / (table_accuracy.STEM + '.md')}")
    counts = ", ".join(f"{n} {v}" for v, n in Counter(c.verdict for c in report.claims).items())
    print(f"  claims: {report.out_dir / (ledger.STEM + '.md')} ({len(report.claims)} claims: {counts}; "
          f"`bvs claims --results {report.out_dir}` prints them)")
    for name, s in report.summaries.items():
        print(f"  {name:<20} {s['status']:<12} {report.verdicts[name]}")
    if report.sweeps:
        print(f"  sweeps: {report.out_dir / 'convergence_maps.md'} ({', '.join(report.sweeps)})")


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m bvs_theory.experiments.reproduce --out DIR [--quick] [--no-progress]``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results"), help="output directory (default: results)")
    parser.add_argument("--quick", action="store_true", help=f"cap runs at {QUICK_DURATION_S:g} s simulated")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    reproduce(args.out, progress=not args.no_progress, quick=args.quick)
    return 0


if __name__ == "__main__":
    sys.exit(main())

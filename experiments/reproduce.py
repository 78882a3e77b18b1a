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
``start_proofs.md`` / ``.json``      with ``--sweeps``: the shipped starts proved to reach the verified
                                     core, and ``robust_proofs.json`` (a calibration family)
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
import os
import sys
import threading
import time
import uuid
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
    start_proofs,
    table_accuracy,
)
from bvs_theory.experiments import claims as ledger
from bvs_theory.experiments.runs import QUICK_DURATION_S, RUNS, RunCache
from bvs_theory.proofs import run_all
from bvs_theory.prove.claims import Claim
from bvs_theory.sweep.engine import dask_client
from bvs_theory.sweep.spec import shipped_sweeps

__all__ = ["ReproduceReport", "FIGURE_MODULES", "STANDALONE_WRITERS", "expected_files", "reproduce", "main"]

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


#: Writers of :data:`FIGURE_MODULES` that read no run: with Dask workers, each is a task of its own
#: (with a :class:`~bvs_theory.experiments.runs.RunCache` of its own) while this process simulates.
STANDALONE_WRITERS = ("marker_sweep",)

#: Rough seconds of each task on one core: the longest are handed out first.
_COST_S = {"writer:marker_sweep": 2.0, "sweep:calibration": 1.8, "sweep:basin": 1.2,
           "sweep:markers": 1.0,
           "sweep:gains": 0.8, "sweep:sensing": 0.8, "sweep:certified": 0.8, "proof:pairing": 2.2,
           "proof:certificate": 15.0, "proof:P4": 1.3, "findings:paper_consistency": 1.5,
           "findings:kp_noise": 1.1, "findings:torque_gain_scan": 0.6}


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
        Dask worker processes (default: the machine's cores but one, at least one). They run the
        proofs, the reduced sweeps, the writers of :data:`STANDALONE_WRITERS` and the parts of the
        findings that read no run while this process simulates the runs and writes the other
        figures, then takes the tasks left. With ``sweeps``, the full sweeps' and designs' own
        clusters (default: the machine's cores). ``0``: everything in this process, one after the
        other. The files are the same either way.

    Returns
    -------
    ReproduceReport
    """
    start = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    n_workers = max((os.cpu_count() or 1) - 1, 1) if workers is None else workers
    with dask_client(n_workers) as client:
        tasks = _Tasks(client, n_workers, out_dir, quick=quick, sweeps=sweeps)
        cache = RunCache(out_dir, quick=quick)
        _simulate_runs(cache, progress)
        figures = _write_figures(cache, tasks, progress)
        if sweeps:  # on a cluster of their own (``workers`` processes, default the machine's cores)
            sweep_dirs = convergence_maps.run_shipped(out_dir, full=True, quick=quick, workers=workers,
                                                      progress=progress)
        else:
            sweep_dirs = {name: tasks.result(f"sweep:{name}") for name in shipped_sweeps()}
            convergence_maps.write_markdown(out_dir, sweep_dirs, full=False)
        figures.append(out_dir / "convergence_maps.md")
        if sweeps:  # both shipped starts proved to the verified core; the experiment on a calibration family
            figures += start_proofs.main(out_dir) + start_proofs.robust_family(out_dir, verified=True)
        if sweeps:  # the shipped rig designs and their paired validation sweeps (minutes each)
            for name, path in shipped_designs().items():
                run_design(load_design(path), out_dir / "designs" / name, workers=workers, progress=progress,
                           validate=True)
                figures.append(out_dir / "designs" / name / "report.md")
        figures += run_all.write_report(tasks.proofs(progress), out_dir / "proofs")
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


def _simulate_runs(cache: RunCache, progress: bool) -> None:
    """Every run of :data:`RUNS` into ``cache`` (the Cartesian ones in one batch), with a tqdm bar."""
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


def _write_figures(cache: RunCache, tasks: _Tasks, progress: bool) -> list[Path]:
    """Every writer of :data:`FIGURE_MODULES`; the paths in the table's order.

    The writers that need the runs go first, here; the findings take the parts computed by the
    tasks; then this process takes its share of the tasks (:meth:`_Tasks.drain`); the standalone
    writers' files come from their tasks.
    """
    written: dict[str, list[Path]] = {}
    here = [name for name in FIGURE_MODULES if name not in tasks.writers and name != "findings"]
    with tqdm(total=len(FIGURE_MODULES), desc="reproduce: figures", unit="fig", disable=not progress) as bar:
        for name in [*here, "findings", *tasks.writers]:
            bar.set_postfix_str(name)
            if name == "findings":
                written[name] = findings.write(cache.out_dir, cache, tasks.findings_parts())
                tasks.drain(progress)  # this process's own work is done: it takes its share of the tasks
            elif name in tasks.writers:
                written[name] = tasks.result(f"writer:{name}")
            else:
                written[name] = FIGURE_MODULES[name](cache.out_dir, cache=cache)
            bar.update()
    return [path for name in FIGURE_MODULES for path in written[name]]


class _Tasks:
    """The stages that read no run, shared between ``client``'s workers and this process.

    One queue, longest first (:data:`_COST_S`): each worker holds at most two of its tasks at a
    time (the next one is handed out as one ends), and this process takes the rest once its own
    work is done (:meth:`drain`), so no core waits while a task is left. Without a client each
    stage is computed here when its result is asked for (the serial order).
    """

    def __init__(self, client: Any, n_workers: int, out_dir: Path, *, quick: bool, sweeps: bool) -> None:
        self.client = client
        calls: dict[str, tuple[Callable[..., Any], tuple[Any, ...]]] = {}
        self.writers = STANDALONE_WRITERS if client is not None else ()
        for name in self.writers:
            calls[f"writer:{name}"] = (_standalone_writer, (name, out_dir, quick))
        if client is not None:
            for key in findings.standalone_parts(quick):
                calls[f"findings:{key}"] = (_findings_part, (key, quick))
        if not sweeps:
            for name in shipped_sweeps():
                calls[f"sweep:{name}"] = (_reduced_sweep, (name, out_dir, quick))
        for key in run_all.proof_ids():
            calls[f"proof:{key}"] = (run_all.run_proof, (key,))
        self.calls = calls
        self._queue = sorted(calls, key=lambda k: -_COST_S.get(k, 0.5)) if client is not None else []
        self._futures: dict[str, Any] = {}
        self._done_here: dict[str, Any] = {}
        self._lock = threading.Lock()
        for _ in range(2 * n_workers if client is not None else 0):
            self._hand_out()

    def _hand_out(self, _: Any = None) -> None:
        """Submit the next queued task to the workers (also the callback of each submitted task)."""
        with self._lock:
            if not self._queue:
                return
            key = self._queue.pop(0)
            fn, args = self.calls[key]
            future = self.client.submit(fn, *args, key=f"reproduce-{key}-{uuid.uuid4().hex[:8]}", pure=False)
            self._futures[key] = future
        future.add_done_callback(self._hand_out)

    def _take(self, key: str | None = None) -> str | None:
        """Remove ``key`` (default: the first) from the queue, to be computed here; None if not queued."""
        with self._lock:
            if key is None:
                return self._queue.pop(0) if self._queue else None
            if key in self._queue:
                self._queue.remove(key)
                return key
            return None

    def _compute_here(self, key: str) -> Any:
        fn, args = self.calls[key]
        self._done_here[key] = fn(*args)
        return self._done_here[key]

    def drain(self, progress: bool) -> None:
        """Compute the queued tasks here while the workers end theirs; wait for them (a tqdm bar)."""
        if self.client is None:
            return
        with tqdm(total=len(self.calls), desc="reproduce: proofs, sweeps", unit="task", disable=not progress) as bar:
            while (key := self._take()) is not None:
                bar.set_postfix_str(key)
                self._compute_here(key)
                bar.n = len(self._done_here) + sum(f.done() for f in list(self._futures.values()))
                bar.refresh()
            bar.set_postfix_str("waiting for the workers")
            for future in list(self._futures.values()):
                future.result()
                bar.n = len(self._done_here) + sum(f.done() for f in list(self._futures.values()))
                bar.refresh()
            bar.set_postfix_str("")

    def result(self, key: str) -> Any:
        """The task ``key``'s result (computed here if no worker has it, else waited for)."""
        if key in self._done_here:
            return self._done_here[key]
        if self.client is None or self._take(key) is not None:
            return self._compute_here(key) if self.client is not None else self.calls[key][0](*self.calls[key][1])
        with self._lock:
            future = self._futures[key]
        return future.result()

    def findings_parts(self) -> dict[str, Any] | None:
        """The parts of the findings computed as tasks (None without: the findings compute them)."""
        keys = [k for k in self.calls if k.startswith("findings:")]
        return {k.split(":", 1)[1]: self.result(k) for k in keys} if keys else None

    def proofs(self, progress: bool) -> list[Any]:
        """Every proof's result in report order (progress lines on stderr as in :func:`run_all.run_proofs`)."""
        ids = run_all.proof_ids()
        if self.client is None:
            return run_all.run_proofs(progress=progress)
        results = [self.result(f"proof:{key}") for key in ids]
        if progress:
            for i, result in enumerate(results, 1):
                print(run_all.progress_line(i, len(ids), result), file=sys.stderr, flush=True)
        return results


def _standalone_writer(name: str, out_dir: Path, quick: bool) -> list[Path]:
    return FIGURE_MODULES[name](out_dir, quick=quick)


def _findings_part(key: str, quick: bool) -> Any:
    return findings.standalone_parts(quick)[key]()


def _reduced_sweep(name: str, out_dir: Path, quick: bool) -> Path:
    return convergence_maps.run_one(name, out_dir, quick=quick)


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
    parser.add_argument("--workers", type=int, metavar="N",
                        help="Dask worker processes (default: the machine's cores; 0: in-process, serial)")
    args = parser.parse_args(argv)
    reproduce(args.out, progress=not args.no_progress, quick=args.quick, workers=args.workers)
    return 0


if __name__ == "__main__":
    sys.exit(main())

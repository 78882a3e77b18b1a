"""The closed-loop runs behind the paper's figures and table, a cache, and CSV I/O.

Every figure module asks a :class:`RunCache` for the runs it needs by name (see
:data:`RUNS`); the cache simulates each run once, saves it with
:meth:`bvs_theory.engine.results.SimResult.save` under ``out_dir/runs/<name>`` (so every figure's
data can be traced back to the run and its configuration) and hands the same
:class:`~bvs_theory.engine.results.SimResult` to every later caller. ``reproduce`` shares one
cache between all figures, so no simulation runs twice.

Run names are ``<scenario>_<method>`` (Cartesian level) or ``<scenario>_<method>_torque``:
scenario ``sim`` is ``paper_sim.toml`` (the paper's simulation on the Puma560, Figs. 11-13) and
``exp`` is ``paper_exp.toml`` (the comparison experiment on the Denso VS-6556, Figs. 15-20: 30 Hz,
one frame of latency, 0.3 px noise); ``exp_puma``, ``ur5`` and ``panda`` are the same task on
other arms (:data:`ARM_SCENARIOS`). Torque-level runs use a 1 kHz control rate.

CSV files written by :func:`write_csv` have one header row whose names carry the unit
(``t_s``, ``u1_px``, ``th1_deg``, the project's ``x_mm`` habit), columns of unequal length
padded with ``nan``, and every number written with :func:`repr` (shortest exact round trip),
so the file holds exactly the numbers the figure plots.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import inspect
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvs_theory.config import Config, load_config
from bvs_theory.engine.batch import simulate, simulate_batch
from bvs_theory.engine.results import SimResult
from bvs_theory.experiments import CONFIGS

__all__ = [
    "ARM_SCENARIOS",
    "SCENARIOS",
    "METHOD_ORDER",
    "COMPARISON_SCENARIO",
    "QUICK_DURATION_S",
    "TORQUE_RATE_HZ",
    "RunSpec",
    "RUNS",
    "RunCache",
    "scenario_results",
    "comparison_results",
    "write_csv",
    "read_csv",
    "write_figure",
    "write_plotted",
    "FigureMain",
    "figure_main",
    "figure_cli",
]

#: The experiment's task on each arm (:mod:`bvs_theory.experiments.arms`): scenario -> configuration.
ARM_SCENARIOS: dict[str, Path] = {"exp": CONFIGS / "paper_exp.toml", "exp_puma": CONFIGS / "paper_exp_puma.toml",
                                  "ur5": CONFIGS / "arms" / "ur5.toml", "panda": CONFIGS / "arms" / "panda.toml"}
#: Scenario name -> shipped configuration file.
SCENARIOS: dict[str, Path] = {"sim": CONFIGS / "paper_sim.toml", **ARM_SCENARIOS}
#: Order of the methods in comparison figures and the table (DP, the paper's method, first).
METHOD_ORDER = ("dp", "kp-kalman", "kp-broyden", "kp-oracle")
#: The scenario of the KP vs DP comparison (Figs. 15-20).
COMPARISON_SCENARIO = "exp"
#: Simulated duration of every run in ``quick`` mode (tests), s.
QUICK_DURATION_S = 2.0
#: Control rate of the torque-level runs, Hz.
TORQUE_RATE_HZ = 1000.0


@dataclass(frozen=True)
class RunSpec:
    """One closed-loop run: scenario, method and level."""

    scenario: str
    method: str
    level: str = "cartesian"

    @property
    def name(self) -> str:
        """``<scenario>_<method>`` plus ``_torque`` at the torque level."""
        return f"{self.scenario}_{self.method}" + ("_torque" if self.level == "torque" else "")


#: Every run of ``reproduce``, by name: the four methods on both scenarios at the Cartesian
#: level, and DP at the torque level (1 kHz) on both; then the experiment's task on the other
#: arms (DP and KP-Kalman at the Cartesian level; DP at the torque level on the UR5).
RUNS: dict[str, RunSpec] = {
    spec.name: spec
    for spec in [
        *(RunSpec("sim", m) for m in METHOD_ORDER),
        RunSpec("sim", "dp", "torque"),
        *(RunSpec("exp", m) for m in METHOD_ORDER),
        RunSpec("exp", "dp", "torque"),
        *(RunSpec(arm, m) for arm in ("exp_puma", "ur5", "panda") for m in ("dp", "kp-kalman")),
        RunSpec("ur5", "dp", "torque"),
    ]
}


class RunCache:
    """Simulate each named run at most once; optionally save it under ``out_dir/runs``.

    Parameters
    ----------
    out_dir : Path, optional
        Where to save the runs (``out_dir/runs/<name>.npz`` + ``.json``); nothing is saved if None.
    quick : bool
        Cap every run's simulated duration at :data:`QUICK_DURATION_S` (for tests).
    """

    def __init__(self, out_dir: Path | None = None, *, quick: bool = False) -> None:
        self.out_dir = None if out_dir is None else Path(out_dir)
        self.quick = quick
        self._results: dict[str, SimResult] = {}
        self._configs: dict[str, Config] = {}
        #: Files written by :meth:`get`, in order.
        self.saved: list[Path] = []

    def config(self, scenario: str) -> Config:
        """The scenario's configuration (duration capped in quick mode)."""
        if scenario not in self._configs:
            if scenario not in SCENARIOS:
                raise KeyError(f"unknown scenario {scenario!r}; known: {', '.join(SCENARIOS)}")
            cfg = load_config(SCENARIOS[scenario])
            if self.quick and cfg.scenario is not None:
                duration = min(cfg.scenario.duration_s, QUICK_DURATION_S)
                raw = {**cfg.raw, "scenario": {**cfg.raw.get("scenario", {}), "duration_s": duration}}
                cfg = dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, duration_s=duration),
                                          raw=raw)
            self._configs[scenario] = cfg
        return self._configs[scenario]

    def __contains__(self, name: object) -> bool:
        return name in self._results

    def _run_config(self, name: str) -> Config:
        if name not in RUNS:
            raise KeyError(f"unknown run {name!r}; known: {', '.join(RUNS)}")
        spec = RUNS[name]
        cfg = self.config(spec.scenario).with_controller(method=spec.method, level=spec.level)
        return cfg.with_controller(torque_rate_hz=TORQUE_RATE_HZ) if spec.level == "torque" else cfg

    def _keep(self, name: str, result: SimResult) -> SimResult:
        result = result.replace(metadata={**result.metadata, "run_name": name, "quick": self.quick})
        if self.out_dir is not None:
            self.saved.extend(result.save(self.out_dir / "runs" / name))
        self._results[name] = result
        return result

    def get(self, name: str) -> SimResult:
        """The run ``name`` (a key of :data:`RUNS`), simulated on first request."""
        if name in self._results:
            return self._results[name]
        return self._keep(name, simulate(self._run_config(name)))

    def prefetch(self, names: Iterable[str]) -> None:
        """Simulate the runs ``names`` not yet simulated in one :func:`~bvs_theory.engine.batch.simulate_batch`
        (the runs of one arm and rate advance in lockstep; each equals its own ``simulate``)."""
        todo = [name for name in dict.fromkeys(names) if name not in self._results]
        if not todo:
            return
        for name, result in zip(todo, simulate_batch([self._run_config(name) for name in todo]), strict=True):
            self._keep(name, result)

    def results(self) -> dict[str, SimResult]:
        """Every run simulated so far, by name."""
        return dict(self._results)


def scenario_results(cache: RunCache, scenario: str, methods: Iterable[str] = METHOD_ORDER,
                     level: str = "cartesian") -> dict[str, SimResult]:
    """The runs of one scenario and level, keyed by method (in the order given)."""
    return {m: cache.get(RunSpec(scenario, m, level).name) for m in methods}


def comparison_results(cache: RunCache) -> dict[str, SimResult]:
    """The runs of the KP vs DP comparison (Figs. 15-20): :data:`COMPARISON_SCENARIO`, every :data:`METHOD_ORDER`.

    Parameters
    ----------
    cache : RunCache

    Returns
    -------
    dict of str to SimResult
        Cartesian-level runs keyed by method, in :data:`METHOD_ORDER`.
    """
    return scenario_results(cache, COMPARISON_SCENARIO, METHOD_ORDER)


def _cell(x: float) -> str:
    return repr(float(x)) if np.isfinite(x) else "nan"


def write_csv(path: Path, columns: Mapping[str, ArrayLike]) -> Path:
    """Write named 1-D columns (unequal lengths padded with ``nan``) to ``path``.

    Parameters
    ----------
    path : Path
        Output file; parent directories are created.
    columns : mapping of str to array_like
        Header name (with unit, e.g. ``"t_s"``) -> 1-D values (scalars count as length 1).

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in columns.items()}
    for k, a in arrays.items():
        if a.ndim != 1:
            raise ValueError(f"column {k!r} must be 1-D, got shape {a.shape}")
    n = max((a.size for a in arrays.values()), default=0)
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(arrays)
        for i in range(n):
            writer.writerow([_cell(a[i]) if i < a.size else "nan" for a in arrays.values()])
    return path


def write_figure(out_dir: Path, stem: str, columns: Mapping[str, ArrayLike], figure: Any) -> list[Path]:
    """Write ``stem.png`` (the matplotlib ``figure``) and ``stem.csv`` (its ``columns``); return both paths."""
    from bvs_theory import plots

    csv_path = write_csv(Path(out_dir) / f"{stem}.csv", columns)
    return [plots.save_figure(figure, Path(out_dir) / f"{stem}.png"), csv_path]


def write_plotted(out_dir: Path, stem: str, data: Callable[..., Mapping[str, ArrayLike]], plot: Callable[..., Any],
                  *args: Any) -> list[Path]:
    """:func:`write_figure` of ``plot(*args)`` with its numbers ``data(*args)``; return both paths.

    Parameters
    ----------
    out_dir : Path
    stem : str
        File stem of the PNG and CSV.
    data : callable (*args) -> mapping of str to array_like
        A figure module's ``data``: the columns of the CSV.
    plot : callable (*args) -> Figure
        The module's ``plot``, drawing those columns.
    *args
        The arguments of both.

    Returns
    -------
    list of Path
        ``stem.png`` and ``stem.csv``.
    """
    return write_figure(out_dir, stem, data(*args), plot(*args))


class FigureMain(Protocol):
    """The ``main`` of a figure or table module: write its files into ``out_dir``, return their paths."""

    def __call__(self, out_dir: Path, *, cache: RunCache | None = None, quick: bool = False) -> list[Path]: ...


_MAIN_PARAMETERS = """Parameters
----------
out_dir : Path
cache : RunCache, optional
    Shared runs (``reproduce`` passes its own); a new one saving into ``out_dir`` if None.
quick : bool
    Shorter runs (only used when ``cache`` is None)."""


def figure_main(write: Callable[[Path, RunCache], list[Path]]) -> FigureMain:
    """Decorator: a module's ``main(out_dir, *, cache=None, quick=False)`` from its ``write(out_dir, cache)``.

    The part every figure and table module shares: ``out_dir`` as a :class:`~pathlib.Path`, and the
    shared :class:`RunCache` (``reproduce`` passes one), or a new one saving its runs into ``out_dir``
    (:data:`QUICK_DURATION_S` runs with ``quick``). ``write`` draws and writes the module's own files
    (:func:`write_figure`, :func:`write_csv`, Markdown) and returns their paths, in order. The
    returned ``main`` keeps ``write``'s name and docstring, with the parameters appended.

    Parameters
    ----------
    write : callable (out_dir: Path, cache: RunCache) -> list of Path

    Returns
    -------
    FigureMain
    """
    def main(out_dir: Path, *, cache: RunCache | None = None, quick: bool = False) -> list[Path]:
        out_dir = Path(out_dir)
        return write(out_dir, cache if cache is not None else RunCache(out_dir, quick=quick))

    main.__module__, main.__name__, main.__qualname__ = write.__module__, write.__name__, write.__qualname__
    main.__doc__ = inspect.cleandoc(write.__doc__ or "") + "\n\n" + _MAIN_PARAMETERS
    return main


def read_csv(path: Path) -> dict[str, NDArray[np.float64]]:
    """Read a file written by :func:`write_csv`: header name -> column (padding kept as NaN)."""
    with Path(path).open(newline="") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    return {name: np.array([float(r[j]) for r in body]) for j, name in enumerate(header)}


def figure_cli(main: FigureMain, description: str, argv: Sequence[str] | None = None) -> int:
    """Command line of a figure module: ``python -m bvs_theory.experiments.<module> --out DIR [--quick]``."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--out", type=Path, default=Path("results"), help="output directory (default: results)")
    parser.add_argument("--quick", action="store_true", help=f"cap runs at {QUICK_DURATION_S} s simulated")
    args = parser.parse_args(argv)
    paths = main(args.out, quick=args.quick)
    for p in paths:
        print(p)
    return 0

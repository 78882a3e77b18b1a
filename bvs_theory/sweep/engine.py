"""The sweep engine: spec -> chunks of runs -> Dask -> rows stored as they arrive -> one table.

A run is ``config -> simulate -> row`` (docs/architecture.md: the sweep knows configs, not the loop's
internals). :func:`run_chunk` is the one task function: it builds each run's config from
``(spec, run id)`` (:func:`bvs_theory.sweep.spec.run_config`), simulates and returns rows.
:func:`run_sweep` ships chunks of run ids to a Dask ``LocalCluster`` (``workers`` processes,
one thread each) or an existing scheduler, and stores each chunk's rows when it completes.

Storage under ``DIR`` (data, not pickles)::

    sweep.json              spec hash, spec and base tables, run count, version
    spec.toml               the spec as given
    chunks/rows-*.parquet   one file per completed chunk (written to a temporary name, renamed)
    results.parquet / .csv  all rows, sorted by run_id (written at the end of every run_sweep)

Resuming: the run ids in ``chunks/`` are done; the rest are run; no run is stored twice.
A DIR whose ``sweep.json`` holds another spec hash is refused.

Row schema (:data:`ROW_COLUMNS`, then every drawn value, see
:func:`bvs_theory.sweep.spec.draw_values`): ``run_id, draw, method, level, status, success,
time_to_converge_s, max_feature_error, final_position_error_mm, final_line_direction_error_deg,
wall_s, message, certified, certificate_ratio, certified_ticks``; for runs that start, the analytic
pairing (:func:`pairing_columns`).
``certified`` (bool), ``certificate_ratio`` (``||D e(y0)||∞ / c*``, float) and ``certified_ticks``
(the tick bound, float; NaN unless certified) are the sampled certificate of the DP law at the
Cartesian level (:mod:`bvs_theory.certificates.contraction`) made from the row's own config (its cameras,
markers, goal, gains, rates and latency as drawn) and assessed at its start: on DP rows only
(every level: the certificate is of the Cartesian law whatever the row's level); other methods,
``invalid_setup`` rows and configs the certificate refuses (e.g. a control rate that is not a
whole multiple of the frame rate) get False, NaN, NaN, as every row of a spec with
``[sweep] certificates = false`` (not computed: a certificate costs more than a run). One certificate per distinct
:func:`~bvs_theory.certificates.contraction.certificate_key`, cached per worker process.
With ``[sweep] proofs = true`` every row also has ``proved`` (bool), ``proof_reason`` (why not, "" when
proved) and ``proved_ticks`` (the tick bound; NaN unless proved): the trajectory certificate
(:func:`bvs_theory.certificates.trajectory.certify_start`) of the row's own start on its own rig, on the
Cartesian-level DP rows only (:func:`proof_columns`).
``status`` is one of :data:`SWEEP_STATUSES`: a closed-loop status,
``invalid_setup`` (start or goal not visible, start unreachable or not probeable: the draw,
not the method, is at fault) or ``error`` (an unexpected exception; ``message`` holds it).
"""

from __future__ import annotations

import json
import math
import time
import traceback
import uuid
from collections import Counter, OrderedDict
from collections.abc import Callable, Sequence
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from tqdm import tqdm

from bvs_theory.certificates.contraction import assess, certificate_key, certify
from bvs_theory.certificates.trajectory import certify_start
from bvs_theory.config import Config, ConfigError
from bvs_theory.core.cluster import dask_client, worker_count
from bvs_theory.core.files import write_atomic, write_text_atomic
from bvs_theory.core.tomlio import to_toml
from bvs_theory.core.version import provenance
from bvs_theory.engine.batch import simulate, simulate_batch
from bvs_theory.engine.results import PAPER_BOUNDS, STATUSES, SimResult
from bvs_theory.sweep.spec import SweepSpec, draw_values, parse_spec, run_config, run_key
from bvs_theory.vision.analysis import pairing_along_path
from bvs_theory.vision.features import features_of_pose

if TYPE_CHECKING:  # pandas is imported where tables are read or written: a Dask worker runs chunks without it
    import pandas as pd

__all__ = ["ROW_COLUMNS", "SWEEP_STATUSES", "SweepError", "SweepReport", "SweepStore", "setup_problem",
           "pairing_columns", "certificate_columns", "NOT_CERTIFIED", "proof_columns", "NOT_PROVED",
           "simulate_configs", "result_row", "run_chunk", "run_sweep", "load_results", "chunk_ids"]

#: Every status a sweep row can have.
SWEEP_STATUSES = (*STATUSES, "invalid_setup", "error")
#: The fixed columns of a row, in order (drawn values follow).
ROW_COLUMNS = ("run_id", "draw", "method", "level", "status", "success", "time_to_converge_s", "max_feature_error",
               "final_position_error_mm", "final_line_direction_error_deg", "wall_s", "message", "certified",
               "certificate_ratio", "certified_ticks")
#: Certificates kept per worker process (:func:`certificate_columns`), keyed by ``certificate_key``.
CERTIFICATE_CACHE_SIZE = 256
_CERTIFICATES: OrderedDict[str, Any] = OrderedDict()
#: Verified cores kept per worker process (:func:`proof_columns`), keyed by ``certificate_key``.
_CORES: OrderedDict[str, Any] = OrderedDict()


class SweepError(RuntimeError):
    """The sweep directory cannot be used (another spec, corrupt files) or runs were lost."""


# --- one run -> one row ----------------------------------------------------------------------

def setup_problem(config: Config) -> str | None:
    """Why a run's setup is impossible (start or goal not visible in both cameras), or None.

    Reachability and probing of the start are found by :func:`~bvs_theory.engine.lifecycle.simulate`
    itself (a start-up failure); :func:`result_row` maps those to ``invalid_setup`` too.
    """
    rig, offset = config.rig(), config.markers.p2_offset_m
    for name in ("desired_pose", "initial_pose"):
        f = features_of_pose(rig, getattr(config.scenario, name), offset)
        if not f.valid[0]:
            return f"{name} not visible: " + "; ".join(e["detail"] for e in f.events(0))
    return None


def pairing_columns(config: Config) -> dict[str, float]:
    """The analytic pairing of the true image Jacobian at start and goal (:mod:`bvs_theory.vision.analysis`).

    ``pairing_min_dominance_start`` / ``_goal``: the smallest ``|paired| / max |off-diagonal|``
    over the five rows (< 1: another axis moves some feature more than its own);
    ``pairing_sign_changes``: paired sensitivities whose sign differs between start and goal
    (the probed S is then wrong for that axis near the goal).
    """
    sc = config.scenario
    stats = pairing_along_path(config.rig(), [sc.initial_pose, sc.desired_pose], config.markers.p2_offset_m)
    dominance = stats.dominance.min(axis=1)
    changes = int(np.sum(np.sign(stats.paired[0]) != np.sign(stats.paired[1])))
    return {"pairing_min_dominance_start": float(dominance[0]), "pairing_min_dominance_goal": float(dominance[1]),
            "pairing_sign_changes": changes}


#: The certificate columns of a row that is not certified (another method, a refused config, no setup).
NOT_CERTIFIED: dict[str, Any] = {"certified": False, "certificate_ratio": math.nan, "certified_ticks": math.nan}


def certificate_columns(config: Config) -> dict[str, Any]:
    """``certified``, ``certificate_ratio``, ``certified_ticks`` of a run's own config (module docstring).

    The sampled certificate (:func:`bvs_theory.certificates.contraction.certify`, default samples, seed 0) of
    ``config`` itself, cached by :func:`~bvs_theory.certificates.contraction.certificate_key` (at most
    :data:`CERTIFICATE_CACHE_SIZE` per process, least recently used dropped), assessed at
    ``[scenario] initial_pose``. A config the certificate refuses (``ValueError``, ``ConfigError``,
    a singular Jacobian at the goal) gives :data:`NOT_CERTIFIED`; the ratio is kept when the start is
    seen but not certified (``inf`` without a certificate).
    """
    try:
        cert = _cached(_CERTIFICATES, certificate_key(config), lambda: certify(config))
        verdict = assess(cert, config)
    except (ValueError, ConfigError, np.linalg.LinAlgError):  # refused inputs (another exception: an error row)
        return dict(NOT_CERTIFIED)
    ticks = verdict.ticks_bound
    return {"certified": bool(verdict.start_certified), "certificate_ratio": float(verdict.start_ratio),
            "certified_ticks": float(ticks) if verdict.start_certified and ticks is not None else math.nan}


def _cached(cache: OrderedDict[str, Any], key: str, make: Callable[[], Any]) -> Any:
    """``cache[key]``, made by ``make()`` on a miss; at most :data:`CERTIFICATE_CACHE_SIZE` kept, the least
    recently used dropped."""
    value = cache.get(key)
    if value is None:
        value = cache[key] = make()
        while len(cache) > CERTIFICATE_CACHE_SIZE:
            cache.popitem(last=False)
    else:
        cache.move_to_end(key)
    return value


#: The proof columns of a row the start certificate was not asked for or could not be made for.
NOT_PROVED: dict[str, Any] = {"proved": False, "proof_reason": "", "proved_ticks": math.nan}


def proof_columns(config: Config) -> dict[str, Any]:
    """``proved``, ``proof_reason``, ``proved_ticks`` of a run's own start on its own rig (``[sweep] proofs``).

    The trajectory certificate (:func:`bvs_theory.certificates.trajectory.certify_start`, point start,
    noise-free: the ideal Cartesian loop) of ``config``'s ``[scenario] initial_pose``, against the verified
    core of ``config`` (cached like :func:`certificate_columns`'s certificates, by
    :func:`~bvs_theory.certificates.contraction.certificate_key`). A config either refuses gives
    ``proved`` False with the refusal as the reason.
    """
    try:
        core = _cached(_CORES, certificate_key(config), lambda: certify(config, method="verified"))
        proof = certify_start(config, core=core)
    except (ValueError, ConfigError, np.linalg.LinAlgError) as exc:
        return {**NOT_PROVED, "proof_reason": f"{type(exc).__name__}: {exc}"}
    return {"proved": bool(proof.proved), "proof_reason": proof.reason,
            "proved_ticks": float(proof.ticks_bound) if proof.proved and proof.ticks_bound is not None else math.nan}


def _simulate_serial(config: Config) -> tuple[SimResult | BaseException, float]:
    """One run on its own (a config whose group the batch could not run): its result or its exception."""
    start = time.perf_counter()
    try:
        result: SimResult | BaseException = simulate(config, record="final")
    except Exception as exc:  # every failure becomes a row, the sweep goes on
        exc.add_note(traceback.format_exc(limit=-3))
        result = exc
    return result, time.perf_counter() - start


def simulate_configs(configs: Sequence[Config]) -> list[tuple[SimResult | BaseException, float]]:
    """Simulate every config: ``(result, wall time in s)`` per config, in order; a run that raises
    gives its exception in place of a result.

    The single place a chunk's configs become results: one :func:`bvs_theory.engine.batch.simulate_batch`
    of all of them (each lockstep group of the chunk advances together; the rows need only the
    last sample and the convergence time, ``record="final"``), the wall time of each run its
    chunk's per run. A config the batch refuses (a :class:`ConfigError` of its own) gets its error,
    and if a batch raises anything else, each of its runs is run on its own, with its own error row.
    """
    start = time.perf_counter()
    try:
        results = simulate_batch(configs, record="final", on_error="return")
    except Exception:  # an unexpected failure inside a group: every run on its own, with its own row
        return [_simulate_serial(config) for config in configs]
    share = (time.perf_counter() - start) / max(len(configs), 1)
    return [(result, share) for result in results]


def _nan_row(status: str, message: str) -> dict[str, Any]:
    return {"status": status, "success": False, "time_to_converge_s": np.nan, "max_feature_error": np.nan,
            "final_position_error_mm": np.nan, "final_line_direction_error_deg": np.nan, "message": message}


def result_row(result: SimResult | BaseException) -> dict[str, Any]:
    """The outcome columns of one run (see the module docstring)."""
    if isinstance(result, ConfigError):  # the loop's own start-up validation: the draw cannot run
        return _nan_row("invalid_setup", str(result))
    if isinstance(result, BaseException):
        return _nan_row("error", f"{type(result).__name__}: {result}")
    if result.failed_at_start:  # the start cannot be reached or probed: the draw, not the method, is at fault
        return _nan_row("invalid_setup", result.message)
    e = np.abs(result.e[-1])
    pos = float(np.max(np.abs(result.position_error_mm()[-1])))
    line = float(result.line_direction_error_deg()[-1])
    bound_e = np.array([PAPER_BOUNDS["image_px"]] * 3 + [PAPER_BOUNDS["image_deg"]] * 2)  # u1 u2 v1 th1 th2
    success = bool(result.status == "converged" and np.all(e <= bound_e) and pos < PAPER_BOUNDS["position_mm"]
                   and line < PAPER_BOUNDS["line_direction_deg"])
    ttc = result.time_to_converge_s
    return {"status": result.status, "success": success, "time_to_converge_s": np.nan if ttc is None else float(ttc),
            "max_feature_error": float(np.max(e)), "final_position_error_mm": pos,
            "final_line_direction_error_deg": line, "message": result.message}


def run_chunk(spec: SweepSpec, run_ids: Sequence[int]) -> list[dict[str, Any]]:
    """The Dask task: rows of runs ``run_ids`` of ``spec``, in order (never raises for one run)."""
    rows: list[dict[str, Any] | None] = []
    configs, slots, drawn = [], [], {}
    for run_id in run_ids:
        key = run_key(spec, run_id)
        if key.draw not in drawn:
            drawn[key.draw] = draw_values(spec, key.draw)  # (config values, row columns), shared by the draw's runs
        head = {"run_id": int(run_id), "draw": key.draw, "method": key.method, "level": key.level}
        try:
            config = run_config(spec, run_id, drawn[key.draw][0])
            problem = setup_problem(config)
            pairing = pairing_columns(config) if problem is None else {}
            dp = problem is None and key.method == "dp"
            cert = certificate_columns(config) if dp and spec.certificates else dict(NOT_CERTIFIED)
            if spec.proofs:
                cert.update(proof_columns(config) if dp and key.level == "cartesian" else NOT_PROVED)
        except Exception as exc:  # a drawn config that cannot be built or analysed
            row = _nan_row("invalid_setup" if isinstance(exc, ConfigError) else "error", f"{type(exc).__name__}: {exc}")
            rows.append({**head, **row, "wall_s": 0.0, **NOT_CERTIFIED, **(NOT_PROVED if spec.proofs else {}),
                         **drawn[key.draw][1]})
            continue
        if problem is not None:
            rows.append({**head, **_nan_row("invalid_setup", problem), "wall_s": 0.0, **NOT_CERTIFIED,
                         **(NOT_PROVED if spec.proofs else {}), **drawn[key.draw][1]})
            continue
        rows.append(None)
        configs.append(config)
        slots.append((len(rows) - 1, {**head, **pairing}, key.draw, cert))
    for (slot, head, draw, cert), (result, wall) in zip(slots, simulate_configs(configs), strict=True):
        row = {**head, **result_row(result), "wall_s": wall, **cert, **drawn[draw][1]}
        if row["status"] == "invalid_setup":  # the loop's own start-up refused the draw
            row.update(NOT_CERTIFIED)
            if spec.proofs:
                row.update(NOT_PROVED)
        rows[slot] = row
    return [_ordered(r) for r in rows if r is not None]


def _ordered(row: dict[str, Any]) -> dict[str, Any]:
    return {**{c: row[c] for c in ROW_COLUMNS}, **{k: v for k, v in row.items() if k not in ROW_COLUMNS}}


# --- storage ---------------------------------------------------------------------------------

class SweepStore:
    """The files of one sweep directory (see the module docstring)."""

    def __init__(self, directory: str | Path) -> None:
        self.dir = Path(directory)
        self.chunks = self.dir / "chunks"

    @property
    def meta_path(self) -> Path:
        return self.dir / "sweep.json"

    def open(self, spec: SweepSpec, spec_text: str | None = None) -> None:
        """Create the directory for ``spec``, or check that it already belongs to it."""
        if self.meta_path.is_file():
            stored = json.loads(self.meta_path.read_text())
            if stored["spec_hash"] != spec.spec_hash:
                raise SweepError(f"{self.dir} holds another sweep ({stored['name']}, spec hash "
                                 f"{stored['spec_hash'][:12]}, this spec {spec.spec_hash[:12]}): use another --out")
            return
        if self.dir.exists() and any(self.dir.iterdir()):
            raise SweepError(f"{self.dir} exists and is not a sweep directory (no sweep.json): use another --out")
        self.chunks.mkdir(parents=True, exist_ok=True)
        meta = {"name": spec.name, "spec_hash": spec.spec_hash, "n_runs": spec.n_runs, "spec": spec.table,
                "base": spec.base_table, **provenance()}
        text = spec_text if spec_text is not None else to_toml(spec.table)
        write_text_atomic(self.dir / "spec.toml", text)
        write_text_atomic(self.meta_path, json.dumps(meta, indent=2, default=str))

    def spec(self) -> SweepSpec:
        """The stored spec (rebuilt from ``sweep.json``, independent of the original files)."""
        if not self.meta_path.is_file():
            raise SweepError(f"{self.dir} is not a sweep directory (no sweep.json)")
        meta = json.loads(self.meta_path.read_text())
        return parse_spec(meta["spec"], base_table=meta["base"], name=meta["name"])

    def chunk_files(self) -> list[Path]:
        return sorted(self.chunks.glob("rows-*.parquet")) if self.chunks.is_dir() else []

    def stored_ids(self) -> set[int]:
        """Run ids already stored; raises if any is stored twice."""
        import pandas as pd

        ids: list[int] = []
        for path in self.chunk_files():
            ids += pd.read_parquet(path, columns=["run_id"])["run_id"].tolist()
        counts = Counter(ids)
        twice = [i for i, n in counts.items() if n > 1]
        if twice:
            raise SweepError(f"{self.dir}: run {twice[0]} is stored twice (corrupt chunk files)")
        return set(ids)

    def write_chunk(self, rows: Sequence[dict[str, Any]]) -> Path:
        """Store one completed chunk's rows atomically."""
        import pandas as pd

        first = min(r["run_id"] for r in rows)
        path = self.chunks / f"rows-{first:08d}-{len(rows):04d}-{uuid.uuid4().hex[:8]}.parquet"
        frame = pd.DataFrame(list(rows))
        write_atomic(path, lambda p: frame.to_parquet(p, index=False))
        return path

    def merge(self) -> pd.DataFrame:
        """All stored rows, sorted by run id, written to ``results.parquet`` and ``results.csv``."""
        import pandas as pd

        frames = [pd.read_parquet(p) for p in self.chunk_files()]
        table = (pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=list(ROW_COLUMNS)))
        table = table.sort_values("run_id", kind="stable").reset_index(drop=True)
        if table["run_id"].duplicated().any():
            raise SweepError(f"{self.dir}: a run is stored twice (corrupt chunk files)")
        write_atomic(self.dir / "results.parquet", lambda p: table.to_parquet(p, index=False))
        write_atomic(self.dir / "results.csv", lambda p: table.to_csv(p, index=False))
        return table


def load_results(directory: str | Path) -> pd.DataFrame:
    """The rows of a sweep directory: ``results.parquet`` when no chunk is newer than it (the merge of
    the last :func:`run_sweep`), else merged again from the chunks (and the merge written)."""
    import pandas as pd

    store = SweepStore(directory)
    path = store.dir / "results.parquet"
    if path.is_file() and all(c.stat().st_mtime <= path.stat().st_mtime for c in store.chunk_files()):
        return pd.read_parquet(path)
    if not store.meta_path.is_file():
        raise SweepError(f"{store.dir} is not a sweep directory (no sweep.json)")
    return store.merge()


# --- the engine ------------------------------------------------------------------------------

@dataclass(frozen=True)
class SweepReport:
    """What :func:`run_sweep` did: runs in the spec, skipped (already stored), run now, statuses."""

    out_dir: Path
    n_runs: int
    skipped: int
    ran: int
    status_counts: dict[str, int]
    wall_time_s: float
    table: pd.DataFrame


def chunk_ids(ids: Sequence[int], chunk_size: int) -> list[list[int]]:
    """Consecutive runs in chunks of ``chunk_size`` (a draw's methods and levels stay together)."""
    ids = sorted(ids)
    return [ids[i:i + chunk_size] for i in range(0, len(ids), chunk_size)]


#: The most runs per chunk: a chunk is one lockstep batch per group of runs that can share one. Its
#: per-tick calls are paid until its last run ends, so larger batches amortise them better (1200
#: experiment runs on 2 workers: 16.6 s in chunks of 300, 20.1 s of 200, 22.2 s of 100); fewer when a
#: sweep is small, so that every worker has two chunks.
MAX_CHUNK_RUNS = 512


def _default_chunk_size(n: int, workers: int) -> int:
    """As large as balancing allows (two chunks per worker, the last one no smaller than the rest), at most
    :data:`MAX_CHUNK_RUNS`."""
    return int(np.clip(-(-n // max(2 * workers, 1)), 1, MAX_CHUNK_RUNS))


def run_sweep(spec: SweepSpec, out_dir: str | Path, *, workers: int | None = None, scheduler: str | None = None,
              client: Any = None, chunk_size: int | None = None, progress: bool = True,
              spec_text: str | None = None) -> SweepReport:
    """Run (or resume) a sweep into ``out_dir``.

    Parameters
    ----------
    spec : SweepSpec
    out_dir : path
        The sweep directory (created; resumed if it holds this spec; refused if another).
    workers : int, optional
        Worker processes of a local Dask cluster (default: the machine's cores). ``0`` runs
        the chunks in this process without Dask (the serial reference).
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:port``) instead of a local cluster.
    client : dask.distributed.Client, optional
        An open client to use (and leave open), instead of ``workers`` / ``scheduler``.
    chunk_size : int, optional
        Runs per task (default: two tasks per worker, at most :data:`MAX_CHUNK_RUNS`).
    progress : bool
        tqdm bar: runs done, rate, ETA, counts per status.

    Raises
    ------
    SweepError
        Another spec's directory, or tasks that failed (the rows stored so far are kept;
        the same call resumes).
    """
    start = time.perf_counter()
    store = SweepStore(out_dir)
    store.open(spec, spec_text)
    done = store.stored_ids()
    todo = [i for i in range(spec.n_runs) if i not in done]
    n_workers = worker_count(workers)
    chunks = chunk_ids(todo, chunk_size or _default_chunk_size(len(todo), max(n_workers, 1)))
    counts: Counter[str] = Counter()
    bar = tqdm(total=spec.n_runs, initial=len(done), desc=f"sweep {spec.name}", unit="run", disable=not progress,
               smoothing=0.05)

    def store_rows(rows: list[dict[str, Any]]) -> None:
        store.write_chunk(rows)
        counts.update(r["status"] for r in rows)
        bar.update(len(rows))
        bar.set_postfix_str(" ".join(f"{k}={v}" for k, v in sorted(counts.items())), refresh=False)

    failures: list[str] = []
    try:
        if chunks and client is None and scheduler is None and n_workers == 0:
            for ids in chunks:
                store_rows(run_chunk(spec, ids))
        elif chunks:
            failures = _run_on_dask(spec, chunks, store_rows, n_workers, scheduler, client)
    finally:
        bar.close()
    table = store.merge()
    if failures:
        raise SweepError(f"{len(failures)} chunks failed ({failures[0]}); {len(table)} of {spec.n_runs} runs stored "
                         f"in {store.dir}: run the same command again to retry the rest")
    return SweepReport(out_dir=store.dir, n_runs=spec.n_runs, skipped=len(done), ran=sum(counts.values()),
                       status_counts=dict(counts), wall_time_s=time.perf_counter() - start, table=table)


def _run_on_dask(spec: SweepSpec, chunks: list[list[int]], store_rows: Callable[[list[dict[str, Any]]], None],
                 n_workers: int, scheduler: str | None, client: Any = None) -> list[str]:
    """Submit every chunk, store each as it completes; returns the failed chunks' messages."""
    from dask.distributed import as_completed

    failures = []
    with nullcontext(client) if client is not None else dask_client(n_workers, scheduler) as client:
        spec_future = client.scatter(spec, broadcast=True)
        futures = client.map(run_chunk, [spec_future] * len(chunks), chunks, pure=False)
        first_id = {f.key: ids[0] for f, ids in zip(futures, chunks, strict=True)}
        for future in as_completed(futures):
            if future.status == "error":
                failures.append(f"chunk from run {first_id[future.key]}: {future.exception()!r}")
                continue
            store_rows(future.result())
            future.release()
    return failures

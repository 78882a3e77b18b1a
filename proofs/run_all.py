"""Run the proof notebooks and render their results (the functions behind ``bvs prove``).

The library does not depend on its notebooks: :mod:`bvs_theory.prove.prover` (the verdict engine)
never imports this runner; ``bvs prove`` and ``bvs reproduce`` do. :func:`write_report` writes
each derivation as Markdown, the results as ``proofs.json`` (read back by
:func:`load_results_json`, e.g. by the claims ledger) and, with ``notebooks=True``, each
notebook executed (``<id>.ipynb`` with its outputs, via jupytext and nbclient). As a script::

    python proofs/run_all.py [ID ...] [--out DIR] [--json] [--no-notebooks]
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bvs_theory.core.files import write_text_atomic
from bvs_theory.prove.claims import text_table
from bvs_theory.prove.prover import ProofResult

__all__ = ["PROOFS", "RESULTS_JSON", "proof_ids", "run_proofs", "run_proof", "progress_line", "format_table",
           "results_to_json", "load_results_json", "notebook_path", "execute_notebook", "write_report", "main"]

#: Proof id -> module of bvs_theory.proofs, in report order.
PROOFS: dict[str, str] = {
    "P1": "p1_u1_vs_x",
    "P2": "p2_u2_vs_y",
    "P3": "p3_v1_vs_z",
    "P4": "p4_line_angle",
    "lyapunov": "lyapunov",
    "pairing": "pairing",
    "certificate": "certificate",
}

#: File name of the proofs' results (:func:`results_to_json`) in a report directory.
RESULTS_JSON = "proofs.json"
#: Seconds one notebook cell may run before nbclient gives up.
CELL_TIMEOUT_S = 600


def proof_ids() -> list[str]:
    """The valid proof ids, in report order."""
    return list(PROOFS)


def _normalise(ids: Sequence[str] | None) -> list[str]:
    if ids is None or len(ids) == 0:
        return proof_ids()
    by_lower = {k.lower(): k for k in PROOFS}
    out: list[str] = []
    for raw in ids:
        key = by_lower.get(str(raw).strip().lower())
        if key is None:
            raise ValueError(f"unknown proof id {raw!r}; choose from {', '.join(PROOFS)}")
        if key not in out:
            out.append(key)
    return out


def run_proofs(ids: list[str] | None = None, progress: bool = False) -> list[ProofResult]:
    """Run the proofs ``ids`` (default all, case-insensitive) and return their results in order.

    Parameters
    ----------
    ids : list of str, optional
        Any of "P1", "P2", "P3", "P4", "lyapunov", "pairing", "certificate".
    progress : bool
        Print one line per proof on stderr.

    Raises
    ------
    ValueError
        An unknown id (the message lists the valid ones).
    """
    selected = _normalise(ids)
    results = []
    for i, key in enumerate(selected, 1):
        if progress:
            print(f"[{i}/{len(selected)}] {key} ...", end="", file=sys.stderr, flush=True)
        result = run_proof(key)
        if progress:
            print(f" {result.verdict} ({result.seconds:.1f} s)", file=sys.stderr, flush=True)
        results.append(result)
    return results


def run_proof(proof_id: str) -> ProofResult:
    """Run the one proof ``proof_id`` (case-insensitive) and return its result."""
    key = _normalise([proof_id])[0]
    return importlib.import_module(f"bvs_theory.proofs.{PROOFS[key]}").prove()


def progress_line(i: int, n: int, result: ProofResult) -> str:
    """The progress line of :func:`run_proofs` for the ``i``-th of ``n`` proofs, once it is done."""
    return f"[{i}/{n}] {result.id} ... {result.verdict} ({result.seconds:.1f} s)"


def format_table(results: Sequence[ProofResult]) -> str:
    """Plain-text table: id, claim, paper equation, verdict, condition, seconds (long cells wrapped)."""
    rows = [[r.id, r.claim, r.paper_equation, r.verdict, r.condition or "-", f"{r.seconds:.2f}"] for r in results]
    table = text_table(("id", "claim", "paper equation", "verdict", "condition", "s"), rows, (8, 44, 22, 24, 52, 6))
    return f"{table}\n{len(results)} proofs, {sum(r.seconds for r in results):.1f} s"


def _clean(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def results_to_json(results: Sequence[ProofResult]) -> list[dict]:
    """JSON-ready dicts: ``id, claim, verdict, condition, delta`` (srepr or None) and the details.

    Extra keys: ``paper_equation``, ``assumptions``, ``closed_form`` (LaTeX), ``seconds``,
    ``counterexample``, ``findings``, ``metrics``. Non-finite numbers become None.
    """
    out = []
    for r in results:
        out.append(_clean({
            "id": r.id, "claim": r.claim, "verdict": r.verdict, "condition": r.condition, "delta": r.delta,
            "paper_equation": r.paper_equation, "assumptions": list(r.assumptions), "closed_form": r.closed_form,
            "seconds": r.seconds,
            "counterexample": None if r.counterexample is None else r.counterexample.to_dict(),
            "findings": [f.to_dict() for f in r.findings], "metrics": dict(r.metrics),
        }))
    return out


def load_results_json(path: Path) -> list[dict]:
    """Read ``proofs.json`` written by :func:`write_report` (a list of :func:`results_to_json` dicts)."""
    data = json.loads(Path(path).read_text(encoding="utf-8"))
    if not isinstance(data, list) or not all(isinstance(d, dict) and "id" in d and "verdict" in d for d in data):
        raise ValueError(f"{path}: not a list of proof results with 'id' and 'verdict'")
    return data


def notebook_path(proof_id: str) -> Path:
    """The jupytext percent script of the proof ``proof_id`` (``proofs/<module>.py``)."""
    return Path(__file__).resolve().parent / f"{PROOFS[_normalise([proof_id])[0]]}.py"


def execute_notebook(proof_id: str, out_path: Path, *, timeout_s: int = CELL_TIMEOUT_S) -> Path:
    """Execute the proof ``proof_id`` as a Jupyter notebook and save it with its outputs.

    The percent script is read with jupytext, run top to bottom in a fresh ``python3`` kernel
    (nbclient; the kernel's working directory is ``out_path``'s folder) and written as
    ``out_path`` (``.ipynb``). A cell that raises makes this raise
    (``nbclient.exceptions.CellExecutionError``): a notebook is never saved half-run.
    """
    import jupytext
    import nbformat
    from nbclient import NotebookClient

    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    nb = jupytext.read(notebook_path(proof_id), fmt="py:percent")
    # the kernel's own start-up notices (e.g. on its localhost transport) are not the proof's output
    client = NotebookClient(nb, timeout=timeout_s, kernel_name="python3",
                            extra_arguments=["--IPKernelApp.log_level=ERROR"],
                            resources={"metadata": {"path": str(out_path.parent)}})
    client.execute()
    nbformat.write(nb, str(out_path))
    return out_path


def write_report(results: Sequence[ProofResult], out_dir: Path, *, notebooks: bool = False,
                 progress: bool = False) -> list[Path]:
    """Write ``index.md`` (summary table), ``<id>.md`` per proof and ``proofs.json`` under ``out_dir``;
    with ``notebooks``, also ``<id>.ipynb`` (each proof executed, see :func:`execute_notebook`).

    ``proofs.json`` and ``index.md`` keep the proofs of an earlier call that ``results`` does not
    rerun (``bvs prove P3 --out DIR`` updates P3 only).

    Returns the paths, ``index.md`` first.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    json_path = out_dir / RESULTS_JSON
    merged = {d["id"]: d for d in (load_results_json(json_path) if json_path.is_file() else [])}
    merged.update({d["id"]: d for d in results_to_json(results)})  # a rerun of some proofs keeps the others
    merged_list = [merged[k] for k in proof_ids() if k in merged]
    write_text_atomic(json_path, json.dumps(merged_list, indent=2) + "\n")
    paths = []
    for r in results:
        path = out_dir / f"{r.id}.md"
        write_text_atomic(path, r.report)
        paths.append(path)
    paths.append(json_path)
    index = ["# Symbolic proofs of the paper's claims", "",
             "Each claim's verdict is computed (SymPy factor signs under the stated assumptions, confirmed on "
             "sampled points; counterexamples checked with the NumPy camera code), never typed in.", "",
             "| id | claim | paper | verdict | condition | s |", "|---|---|---|---|---|---|"]
    for d in merged_list:
        notebook = f" ([notebook]({d['id']}.ipynb))" if notebooks or (out_dir / f"{d['id']}.ipynb").is_file() else ""
        index.append(f"| [{d['id']}]({d['id']}.md){notebook} | {d['claim']} | {d['paper_equation']} | "
                     f"**{d['verdict']}** | {d['condition'] or '-'} | {d['seconds']:.2f} |")
    index.append("")
    index.append(f"Total: {sum(d['seconds'] for d in merged_list):.1f} s.")
    index_path = out_dir / "index.md"
    write_text_atomic(index_path, "\n".join(index) + "\n")
    for i, r in enumerate(results if notebooks else (), 1):
        if progress:
            print(f"[{i}/{len(results)}] notebook {r.id} ...", end="", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        paths.append(execute_notebook(r.id, out_dir / f"{r.id}.ipynb"))
        if progress:
            print(f" executed ({time.perf_counter() - t0:.1f} s)", file=sys.stderr, flush=True)
    return [index_path, *paths]


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry: run, print the table (or JSON), optionally write the reports."""
    parser = argparse.ArgumentParser(description="Run the symbolic proofs of the bi-axial servoing paper.")
    parser.add_argument("ids", nargs="*", help=f"proof ids ({', '.join(PROOFS)}); default all")
    parser.add_argument("--out", type=Path, help="write Markdown reports to this directory")
    parser.add_argument("--json", action="store_true", help="print JSON instead of the table")
    parser.add_argument("--no-notebooks", action="store_true", help="with --out: no executed .ipynb")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    try:
        results = run_proofs(args.ids or None, progress=not args.json)
    except ValueError as exc:
        print(f"run_all: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(results_to_json(results), indent=2))
    else:
        print(format_table(results))
        print(f"wall time {time.perf_counter() - t0:.1f} s")
    if args.out:
        for path in write_report(results, args.out, notebooks=not args.no_notebooks, progress=not args.json):
            print(path, file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

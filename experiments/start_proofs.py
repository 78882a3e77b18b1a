"""Proved from the start: the trajectory certificates of the paper's two shipped starts (docs/theory/robust.md).

For the experiment (``paper_exp.toml``) and the simulation (``paper_sim.toml``): the verified core of the
Cartesian-level DP law (:func:`bvs_theory.certificates.contraction.certify`, ``method="verified"``) and
the start certificate of ``[scenario] initial_pose`` against it
(:func:`bvs_theory.certificates.trajectory.certify_start`, the point start at rest, the configured rig):
whether the ideal Cartesian loop provably reaches the core, and so converges. Written as
``start_proofs.json`` (one :meth:`StartCertificate.to_dict` per scenario, under its name) and
``start_proofs.md``.

With :func:`robust_family` (``bvs reproduce --sweeps``), the experiment on every rig of a family of
calibration boxes (misalignment δ, centres 5 δ mm, focal lengths δ %, for δ in :data:`FAMILY_DEG`):
``robust_proofs.json``, the robust core's level and radii per box and the start certificate of the shipped
start on every rig of it. In ascending δ: verified cores and start certificates until the first box whose
start is not proved (a larger box contains it), sampled cores beyond (``--robust``: sampled cores only).

Run alone: ``python -m bvs_theory.experiments.start_proofs --out results/``.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bvs_theory.certificates.contraction import certify
from bvs_theory.certificates.trajectory import certify_start
from bvs_theory.certificates.uncertainty import RigUncertainty
from bvs_theory.config import ConfigError, load_config
from bvs_theory.core.files import write_text_atomic
from bvs_theory.experiments import CONFIGS

__all__ = ["STEM", "ROBUST_STEM", "SCENARIOS", "FAMILY_DEG", "FAMILY_MAX_SETS",
           "data", "family_box", "robust_data", "markdown", "main",
           "robust_family", "cli"]

#: File stems: ``start_proofs.json`` / ``.md`` and ``robust_proofs.json``.
STEM, ROBUST_STEM = "start_proofs", "robust_proofs"
#: Scenario -> shipped configuration.
SCENARIOS: dict[str, Path] = {"exp": CONFIGS / "paper_exp.toml", "sim": CONFIGS / "paper_sim.toml"}
#: Misalignments (deg) of the calibration family; centres 5 x as many mm, focal lengths as many %.
FAMILY_DEG = (0.1, 0.5, 1.0, 2.0, 5.0)
#: The set budget of a family box's start certificate.
FAMILY_MAX_SETS = 512


def data(scenarios: Sequence[str] = tuple(SCENARIOS)) -> dict[str, dict[str, Any]]:
    """Scenario -> the start certificate's dictionary (:meth:`StartCertificate.to_dict`) of its shipped start."""
    out = {}
    for name in scenarios:
        config = load_config(SCENARIOS[name])
        out[name] = certify_start(config, core=certify(config, method="verified")).to_dict()
    return out


def family_box(delta_deg: float) -> RigUncertainty:
    """The calibration box of the family at misalignment ``delta_deg``: centres 5 δ mm, focal lengths δ %."""
    return RigUncertainty.uniform(misalignment_deg=delta_deg, centre_mm=5.0 * delta_deg, focal_pct=delta_deg)


def robust_data(scenario: str = "exp", family: Sequence[float] = FAMILY_DEG, *,
                verified: bool = False) -> list[dict[str, Any]]:
    """Per box of the family (ascending δ): its half-widths and the robust core on every rig of it (sampled;
    ``verified``: verified, minutes per box, and from a core of positive level the start certificate of the
    shipped start on every rig of the box, until the first box whose start is not proved; sampled beyond)."""
    config = load_config(SCENARIOS[scenario])
    rows = []
    proving = verified
    for delta in sorted(family):
        box = family_box(delta)
        method = "verified" if proving else "sampled"
        row: dict[str, Any] = {"delta_deg": delta, "uncertainty": box.to_dict(), "core_method": method,
                               "core_level": 0.0, "core_radius_mm": 0.0, "core_radius_deg": 0.0, "reason": "",
                               "start": None}
        try:
            core = certify(config, method=method, uncertainty=box)
        except ConfigError as exc:  # a box on some rig of which the goal is not seen: no core
            rows.append({**row, "reason": str(exc)})
            proving = False
            continue
        row.update(core_level=core.level, core_radius_mm=core.radius_mm["overall"],
                   core_radius_deg=core.radius_deg["overall"], reason=core.reason or "")
        if proving:
            start = certify_start(config, core=core, uncertainty=box, max_sets=FAMILY_MAX_SETS)
            row["start"] = start.to_dict()
            proving = start.proved
        rows.append(row)
    return rows


def markdown(results: dict[str, dict[str, Any]]) -> str:
    """``start_proofs.md``: one line per scenario."""
    lines = ["# Proved from the start", "",
             "The trajectory certificate of each shipped start (the point, at rest, on the configured rig): the ideal "
             "Cartesian loop with the law's latency and saturation provably reaches the verified core, and so "
             "converges. Hypotheses: ideal execution of each commanded step, no measurement noise, no joint limits.",
             "", "| scenario | proved | reason | core level c* | reaches the core (ticks) | sets | seconds |",
             "|---|---|---|---|---|---|---|"]
    for name, r in results.items():
        landing = "-" if r["landing_tick"] is None else str(r["landing_tick"])
        lines.append(f"| {name} | {'yes' if r['proved'] else 'no'} | {r['reason'] or '-'} | {r['core_level']:.4g} | "
                     f"{landing} | {r['sets']} | {r['seconds']:.3g} |")
    return "\n".join(lines) + "\n"


def main(out_dir: Path, *, cache: Any = None, quick: bool = False) -> list[Path]:
    """Write ``start_proofs.json`` and ``.md`` into ``out_dir`` (``quick``: the experiment only; ``cache`` is
    not read: the certificates read no run)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    results = data(("exp",) if quick else tuple(SCENARIOS))
    js, md = out_dir / f"{STEM}.json", out_dir / f"{STEM}.md"
    write_text_atomic(js, json.dumps(results, indent=2) + "\n")
    write_text_atomic(md, markdown(results))
    return [md, js]


def robust_family(out_dir: Path, *, verified: bool = False) -> list[Path]:
    """Write ``robust_proofs.json`` (:func:`robust_data` of the experiment) into ``out_dir``."""
    path = Path(out_dir) / f"{ROBUST_STEM}.json"
    write_text_atomic(path, json.dumps(robust_data(verified=verified), indent=2) + "\n")
    return [path]


def cli(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results"))
    parser.add_argument("--robust", action="store_true", help="also the calibration family (sampled cores)")
    parser.add_argument("--robust-verified", action="store_true",
                        help="the calibration family with verified cores and start certificates (minutes per box)")
    args = parser.parse_args(argv)
    paths = main(args.out)
    if args.robust or args.robust_verified:
        paths += robust_family(args.out, verified=args.robust_verified)
    print("\n".join(map(str, paths)))
    return 0


if __name__ == "__main__":
    raise SystemExit(cli())

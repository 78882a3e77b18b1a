"""The ``bvs`` command line.

Every sub-command is a pair ``(add_arguments, run)``; heavy modules (Pinocchio,
SymPy, matplotlib) are imported inside ``run`` so that ``bvs --help`` stays fast.
User errors (a bad configuration, bad numbers, an output path that cannot be written, a goal
no camera sees) exit with status 2 and one line on stderr, from one place (:func:`main`);
a bug in the toolkit still shows its traceback. A run that was started ends with exit
status 0 whatever its status: an unreachable start is the status ``ik_failed`` (as in
``--json``), a result of the run, not an input error.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from bvs_theory.core.version import __version__

__all__ = ["main", "build_parser", "UserError", "finite_float", "output_dir", "workers_count", "config_path"]


class UserError(Exception):
    """An error in what the user asked for; reported on one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        # A value such as -1e9 or -.5 is a number, not a flag (argparse's own matcher knows only -5 and -0.5).
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def error(self, message: str) -> NoReturn:  # one line, status 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def _actions(sub: Any) -> Callable[[str, str], argparse.ArgumentParser]:
    """``action(name, text)``: a sub-command's action whose help and description are ``text``."""
    return lambda name, text: sub.add_parser(name, help=text, description=text)


#: Negative numbers as command-line values: integers, decimals and scientific notation.
_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


def finite_float(text: str) -> float:
    """argparse type: a finite number (``nan`` and ``inf`` are refused)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not np.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def _int_at_least(text: str, low: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"must be >= {low}, got {value}")
    return value


def workers_count(text: str) -> int:
    """argparse type of ``--workers``: an integer >= 0 (0: in-process, no Dask)."""
    return _int_at_least(text, 0)


def output_dir(path: str) -> Path:
    """Create ``path`` as a directory and check that it can be written, before any work.

    Raises
    ------
    UserError
        ``path`` is an existing file, or cannot be created or written.
    """
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {path}: exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        raise UserError(f"--out {path}: cannot write there: {exc.strerror or exc}") from None
    return out


def config_path(text: str) -> str:
    """A config file, or a shipped config's name, from any directory; an existing path wins.

    ``paper_exp``, ``paper_exp.toml``, ``arms/ur5`` and ``arms/ur5.toml`` name the shipped
    ``experiments/configs/...`` files (:func:`bvs_theory.shipped.locate`).

    Raises
    ------
    ConfigError
        Neither a file nor a shipped config; the message names the shipped configs.
    """
    from bvs_theory.shipped import locate

    path = locate("config", text)
    return text if path == Path(text) else str(path)


def print_json(value: Any) -> None:
    """Print ``value`` as JSON on stdout (NaN and inf become null)."""
    from bvs_theory.engine.results import to_jsonable

    print(json.dumps(to_jsonable(value), indent=2))


# --- bvs features -------------------------------------------------------------------------

def _add_features(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", required=True, help="TOML configuration (cameras and markers), or a shipped config's "
                                                   "name (e.g. paper_exp.toml)")
    p.add_argument("--pose", required=True, nargs=6, type=finite_float,
                   metavar=("X", "Y", "Z", "PSI", "THETA", "PHI"),
                   help="tool pose: position of p1 (mm) and xyz Euler angles R = Rx(psi) Ry(theta) Rz(phi) (deg)")
    p.add_argument("--margin", type=finite_float, default=0.0, help="image margin for the in_image test (px, >= 0)")
    p.add_argument("--json", action="store_true", help="print JSON on stdout")


def _run_features(args: argparse.Namespace) -> int:
    from bvs_theory.config import check_position, load_config
    from bvs_theory.vision.features import FEATURE_NAMES, FEATURE_UNITS, features_of_pose

    pose = np.asarray(args.pose)
    try:
        check_position(pose[:3], "--pose")
    except ValueError as exc:
        raise UserError(str(exc)) from None
    if args.margin < 0:
        raise UserError(f"--margin must be >= 0, got {args.margin:g}")
    cfg = load_config(config_path(args.config))
    res = features_of_pose(cfg.rig(), pose, cfg.markers.p2_offset_m, margin_px=args.margin)
    out = {
        "s": res.s[0],
        "visible": res.visible[0],
        "in_image": res.in_image[0],
        "depth_mm": res.depth_m[0, :, 0] * 1e3,
        "events": res.events(0),
    }
    if args.json:
        print_json(out)
        return 0
    print(f"pose (mm, deg; R = Rx Ry Rz): {' '.join(f'{x:g}' for x in pose)}")
    for name, unit, value in zip(FEATURE_NAMES, FEATURE_UNITS, res.s[0], strict=True):
        print(f"  {name:>3} = {value:10.3f} {unit}")
    for cam in range(2):
        print(f"  camera{cam + 1}: visible={bool(res.visible[0, cam])} depth={res.depth_m[0, cam, 0] * 1e3:.1f} mm")
    for event in out["events"]:
        print(f"  event: {event['detail']}")
    return 0


# --- bvs simulate -------------------------------------------------------------------------

def _add_simulate(p: argparse.ArgumentParser) -> None:
    from bvs_theory.control.methods import LEVELS, method_names

    p.add_argument("config", help="TOML configuration with [scenario], or a shipped config's name (e.g. "
                                  "paper_sim.toml, arms/ur5.toml)")
    p.add_argument("--method", choices=method_names(), help="override [controller] method")
    p.add_argument("--level", choices=LEVELS, help="override [controller] level")
    p.add_argument("--rate", type=finite_float, metavar="HZ",
                   help="override the control rate of the run's level: [controller] rate_hz, or torque_rate_hz at the "
                        "torque level")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    p.add_argument("--out", metavar="DIR", help="save the run (run.npz + run.json) in DIR")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _run_simulate(args: argparse.Namespace) -> int:
    from bvs_theory.config import load_config
    from bvs_theory.engine.batch import simulate

    out = output_dir(args.out) if args.out else None
    cfg = load_config(config_path(args.config))
    if args.rate is not None:
        torque = (args.level or cfg.controller.level) == "torque"
        cfg = cfg.with_controller(**{"torque_rate_hz" if torque else "rate_hz": args.rate})
    result = simulate(cfg, method=args.method, level=args.level, progress=not (args.quiet or args.json))
    summary = result.summary()
    if out is not None:
        npz, _ = result.save(out / "run")
        summary["saved"] = str(npz)
    if args.json:
        print_json(summary)
    else:
        _print_summary(summary)
    return 0


def _print_summary(summary: dict[str, Any]) -> None:
    def fmt(values: Any) -> str:
        return "n/a" if values is None else "(" + ", ".join(f"{v:.3f}" for v in values) + ")"

    def num(value: float | None, unit: str, digits: int = 3) -> str:
        return "n/a" if value is None else f"{value:.{digits}f} {unit}"

    print(f"{summary['method']} ({summary['level']}): {summary['status']} - {summary['message']}")
    ttc = summary["time_to_converge_s"]
    print(f"  time to converge      : {'n/a' if ttc is None else f'{ttc:.2f} s'}")
    print(f"  final feature error   : {fmt(summary['final_feature_error'])} px, px, px, deg, deg (u1 u2 v1 th1 th2)")
    print(f"  final position error  : {fmt(summary['final_position_error_mm'])} mm")
    print(f"  final line direction  : {num(summary['final_line_direction_error_deg'], 'deg')}")
    print(f"  final rotation error  : {num(summary['final_rotation_error_deg'], 'deg')} (about the line: uncontrolled)")
    print(f"  controller cost       : {num(summary['controller_us_per_step'], 'us/step', 1)} (median)")
    for warning in summary["warnings"]:
        print(f"  warning: {warning}")
    if "saved" in summary:
        print(f"  saved                 : {summary['saved']}")


# --- bvs config ------------------------------------------------------------------------------

def _add_config(p: argparse.ArgumentParser) -> None:
    p.add_argument("--check", metavar="FILE", help="validate FILE (or a shipped config's name, e.g. paper_exp.toml) "
                                                   "and say what it holds (or name the bad key)")
    p.add_argument("--json", action="store_true", help="print the schema (with --check: the verdict) as JSON")


def _run_config(args: argparse.Namespace) -> int:
    from bvs_theory.config import load_config, schema

    if args.check:
        cfg = load_config(config_path(args.check))
        parts = ["camera1", "camera2", "markers", "robot", "controller", "sensing"]
        parts += ["scenario"] if cfg.scenario is not None else []
        if args.json:
            print_json({"file": args.check, "source": cfg.source, "valid": True, "sections": parts})
        else:
            print(f"{args.check}: valid ({', '.join(parts)})")
        return 0
    rows = schema()
    if args.json:
        print_json(rows)
        return 0
    section = None
    for r in rows:
        if r["section"] != section:
            section = r["section"]
            print(f"[{section}]")
        kind = r["kind"] + (f" x {r['length']}" if r["length"] else "")
        sign = {"positive": "> 0", "nonnegative": ">= 0"}.get(r["sign"] or "", "")
        extra = ", ".join(x for x in (r["unit"], sign, " | ".join(r["choices"] or ())) if x)
        default = "required" if r["required"] else f"default {r['default']!r}"
        notes = "; ".join(x for x in (extra, r["doc"]) if x)
        print(f"  {r['key']:<20} {kind:<10} {default:<38} {notes}")
    return 0


# --- bvs robot urdf --------------------------------------------------------------------------

def _add_robot(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="robot_command", metavar="ACTION", required=True, parser_class=_Parser)
    urdf = _actions(sub)("urdf", "print the URDF of a robot model (e.g. bvs robot urdf puma560 > puma560.urdf)")
    urdf.add_argument("name", help="puma560, denso_vs6556 or an example-robot-data arm (ur5, panda, ...)")
    info = _actions(sub)("info", "joints, limits, max speeds, masses and the source of a robot model")
    info.add_argument("name", help="puma560, denso_vs6556 or an example-robot-data arm (ur5, panda, ...)")
    info.add_argument("--json", action="store_true", help="print JSON on stdout")


def _run_robot(args: argparse.Namespace) -> int:
    if args.robot_command == "info":
        return _run_robot_info(args)
    from bvs_theory.arm.urdf import urdf_text

    try:
        text = urdf_text(args.name)
    except (ValueError, KeyError, RuntimeError, OSError) as exc:
        raise UserError(f"cannot export robot {args.name!r}: {exc}") from None
    sys.stdout.write(text if text.endswith("\n") else text + "\n")
    return 0


def _run_robot_info(args: argparse.Namespace) -> int:
    from bvs_theory.arm.robot import load_robot, robot_info

    try:
        info = robot_info(load_robot(args.name))
    except (ValueError, KeyError, RuntimeError, OSError) as exc:
        raise UserError(f"cannot load robot {args.name!r} (built in: puma560, denso_vs6556): {exc}") from None
    if args.json:
        print_json(info)
        return 0
    print(f"{info['name']}: {info['dof']} joints; dynamics {info['dynamics']}")
    print(f"  source: {info['source']}")
    print(f"  {'joint':<14} {'lower (deg)':>11} {'upper (deg)':>11} {'max speed (deg/s)':>18} {'link mass (kg)':>15}")
    for j in info["joints"]:
        print(f"  {j['name']:<14} {j['lower_deg']:>11.1f} {j['upper_deg']:>11.1f} {j['max_speed_deg_s']:>18.1f} "
              f"{j['link_mass_kg']:>15.3f}")
    print(f"  total moving mass {info['total_mass_kg']:.2f} kg; flange at q = 0: "
          f"({', '.join(f'{x:.1f}' for x in info['flange_at_zero_mm'])}) mm")
    return 0


# --- bvs prove -------------------------------------------------------------------------------

def _add_prove(p: argparse.ArgumentParser) -> None:
    p.add_argument("ids", nargs="*", metavar="ID",
                   help="proofs to run (P1 P2 P3 P4 lyapunov pairing certificate; default all)")
    p.add_argument("--json", action="store_true", help="print a JSON list of {id, claim, verdict, condition, delta}")
    p.add_argument("--out", metavar="DIR", help="write into DIR each derivation as Markdown + LaTeX and as an "
                                                "executed notebook (.ipynb), and the results as proofs.json")
    p.add_argument("--no-notebooks", action="store_true", help="with --out: skip the executed notebooks")


def _run_prove(args: argparse.Namespace) -> int:
    from bvs_theory.proofs.run_all import format_table, results_to_json, run_proofs, write_report

    out = output_dir(args.out) if args.out else None
    try:
        results = run_proofs(args.ids or None, progress=not args.json)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    if args.json:
        print_json(results_to_json(results))
    else:
        print(format_table(results))
    if out is not None:
        paths = write_report(results, out, notebooks=not args.no_notebooks, progress=not args.json)
        print(f"report: {paths[0]}", file=sys.stderr if args.json else sys.stdout)
    return 0


# --- bvs reproduce ---------------------------------------------------------------------------

#: Where ``bvs reproduce`` writes by default, and so where ``bvs claims`` reads.
RESULTS_DIR = "results"


def _add_reproduce(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default=RESULTS_DIR, metavar="DIR", help=f"output directory (default: {RESULTS_DIR})")
    p.add_argument("--quick", action="store_true", help="every run stopped at 2 s (a smoke test, not the paper)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--sweeps", action="store_true",
                   help="also run the shipped sweeps at full size on Dask into DIR/sweeps/<name>/ (minutes)")
    p.add_argument("--workers", type=workers_count, metavar="N",
                   help="Dask workers for --sweeps (default: the machine's cores; 0: in-process, no Dask)")


def _run_reproduce(args: argparse.Namespace) -> int:
    from bvs_theory.experiments.reproduce import reproduce

    report = reproduce(output_dir(args.out), progress=not args.quiet, quick=args.quick, sweeps=args.sweeps,
                       workers=args.workers)
    if args.quiet:  # with progress, reproduce prints its own summary
        print(f"wrote {len(report.paths)} files to {report.out_dir} in {report.wall_time_s:.1f} s")
    return 0


# --- bvs claims ------------------------------------------------------------------------------

def _add_claims(p: argparse.ArgumentParser) -> None:
    p.add_argument("--results", default=RESULTS_DIR, metavar="DIR",
                   help=f"the outputs of bvs reproduce (its --out; default: {RESULTS_DIR})")
    p.add_argument("--json", action="store_true", help="print the ledger as JSON (id, claim, where, verdict, "
                                                       "condition, evidence, command)")
    p.add_argument("--out", metavar="DIR", help="write claims.md and claims.json into DIR")


def _run_claims(args: argparse.Namespace) -> int:
    from bvs_theory.experiments.claims import ledger, load_evidence, write
    from bvs_theory.prove.claims import format_table, to_json

    results = Path(args.results)
    out = output_dir(args.out) if args.out else None
    if not results.is_dir():
        print(f"bvs claims: warning: no directory {results}: every claim is open (run `bvs reproduce --out "
              f"{results}`)", file=sys.stderr)
    try:
        claims = ledger(load_evidence(results))
    except (ValueError, KeyError, OSError) as exc:  # a damaged or foreign file in the results directory
        raise UserError(f"cannot read the evidence in {results}: {exc}") from None
    if args.json:
        print_json(to_json(claims))
    else:
        print(format_table(claims))
    if out is not None:
        paths = write(claims, out)
        print(f"wrote {', '.join(str(p) for p in paths)}", file=sys.stderr if args.json else sys.stdout)
    return 0


# --- bvs sweep -------------------------------------------------------------------------------


def _add_sweep(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="sweep_command", metavar="ACTION", required=True, parser_class=_Parser)
    action = _actions(sub)
    run = action("run", "run (or resume) a sweep into DIR on Dask, then draw its maps and summary.md")
    run.add_argument("spec", help="sweep spec TOML, or a shipped sweep's name (with or without .toml; see "
                                  "`bvs sweep list`)")
    run.add_argument("--out", required=True, metavar="DIR", help="sweep directory (resumed if it holds this spec)")
    where = run.add_mutually_exclusive_group()
    where.add_argument("--workers", type=workers_count, metavar="N",
                       help="worker processes of a local Dask cluster (default: the machine's cores; 0: no Dask)")
    where.add_argument("--scheduler", metavar="ADDRESS", help="existing Dask scheduler, e.g. tcp://host:8786")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    show = action("show", "print one run's complete config as TOML (`bvs simulate` reproduces it)")
    show.add_argument("dir", metavar="DIR")
    show.add_argument("run_id", type=int, metavar="RUN_ID")
    plot = action("plot", "redraw the maps and summary.md from the stored rows")
    plot.add_argument("dir", metavar="DIR")
    action("list", "name the shipped sweeps, their run counts, methods and varied keys")


def _run_sweep(args: argparse.Namespace) -> int:
    from bvs_theory.core.cluster import dask_client
    from bvs_theory.core.tomlio import to_toml
    from bvs_theory.sweep.engine import SweepError, SweepStore, load_results, run_sweep
    from bvs_theory.sweep.maps import write_maps
    from bvs_theory.sweep.spec import load_spec, run_key, run_table, shipped_sweeps

    try:
        if args.sweep_command == "list":
            for name, path in shipped_sweeps().items():
                spec = load_spec(path)
                print(f"{name:<12} {spec.n_runs:>6} runs  {', '.join(spec.methods)} ({', '.join(spec.levels)})  "
                      f"varies {', '.join(spec.varied())}")
            return 0
        if args.sweep_command == "run":
            spec = load_spec(args.spec)
            output_dir(args.out)
            path = Path(args.spec)
            text = path.read_text(encoding="utf-8") if path.is_file() else None
            try:
                with dask_client(args.workers, args.scheduler) as client:  # the runs, then the figures
                    report = run_sweep(spec, args.out, workers=args.workers, client=client, progress=not args.quiet,
                                       spec_text=text)
                    # a remote cluster's workers may not see this disk: the figures are then drawn here
                    files = write_maps(args.out, report.table, spec.varied(), name=spec.name,
                                       client=client if args.scheduler is None else None)
            except KeyboardInterrupt:
                stored = len(SweepStore(args.out).stored_ids())
                print(f"bvs sweep: interrupted; {stored} of {spec.n_runs} runs stored in {args.out}: "
                      "run the same command to resume", file=sys.stderr)
                return 130
            counts = ", ".join(f"{k} {v}" for k, v in sorted(report.table["status"].value_counts().items()))
            print(f"sweep {spec.name}: {len(report.table)}/{report.n_runs} runs stored in {report.out_dir} "
                  f"({report.skipped} resumed, {report.ran} run in {report.wall_time_s:.1f} s); {counts}")
            print(f"  maps: {len(files)} files, summary: {Path(args.out) / 'summary.md'}")
            return 0
        store = SweepStore(args.dir)
        spec = store.spec()
        if args.sweep_command == "show":
            key = run_key(spec, args.run_id)
            header = [f"sweep {spec.name}, run {key.run_id} (draw {key.draw}: cell {key.cell}, sample {key.sample}); "
                      f"method {key.method}, level {key.level}",
                      f"spec hash {spec.spec_hash[:16]}; reproduce with: bvs simulate THIS_FILE"]
            sys.stdout.write(to_toml(run_table(spec, args.run_id), header))
            return 0
        table = load_results(args.dir)
        files = write_maps(args.dir, table, spec.varied(), name=spec.name)
        print(f"sweep {spec.name}: {len(table)} rows; wrote {len(files)} files into {args.dir}")
        return 0
    except SweepError as exc:
        raise UserError(str(exc)) from None


# --- bvs certify -----------------------------------------------------------------------------

def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    return _int_at_least(text, 1)


def _add_certify(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", help="TOML configuration with [scenario], or a shipped config's name (e.g. paper_exp, "
                                  "arms/ur5.toml)")
    p.add_argument("--json", action="store_true", help="print every key of the certificate as JSON")
    p.add_argument("--verified", action="store_true",
                   help="bound the image Jacobian over boxes covering the region (interval arithmetic; a lower "
                        "bound on the level, seconds) instead of sampling it (an over-estimate)")
    p.add_argument("--samples", type=positive_int, metavar="N", help="rays from the goal (default: 64)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sampled rays (default 0)")
    p.add_argument("--pose", nargs=6, type=finite_float, metavar=("X", "Y", "Z", "PSI", "THETA", "PHI"),
                   help="start pose to assess (mm, xyz Euler deg; default: [scenario] initial_pose)")
    start = p.add_argument_group("from a start", "prove that the ideal Cartesian loop reaches the verified core from "
                                 "every start at rest in a box (docs/theory/robust.md)")
    start.add_argument("--start", action="store_true",
                       help="the trajectory certificate of the start (--pose, default [scenario] initial_pose)")
    start.add_argument("--box", nargs=2, type=finite_float, metavar=("MM", "DEG"), default=(0.0, 0.0),
                       help="half-widths of the start box: MM per translation axis, DEG for the marker line's "
                            "direction (default 0 0: the point itself)")
    where = start.add_mutually_exclusive_group()
    where.add_argument("--workers", type=workers_count, metavar="N",
                       help="propagate the start box's sets on a local Dask cluster of N processes (default: here)")
    where.add_argument("--scheduler", metavar="ADDRESS", help="existing Dask scheduler, e.g. tcp://host:8786")
    rigs = p.add_argument_group("calibration tolerances", "certify every rig within these half-widths of the "
                                "configured one (they override the config's [uncertainty] section; "
                                "docs/theory/robust.md)")
    for flag, metavar, text in UNCERTAINTY_FLAGS:
        rigs.add_argument(f"--{flag}", type=finite_float, metavar=metavar, help=text)


#: The calibration tolerances of ``bvs certify``: flag, metavar, help.
UNCERTAINTY_FLAGS = (
    ("misalignment", "DEG", "misalignment of each camera about its own axes, +-DEG (at most 45)"),
    ("centre", "MM", "each camera's optical centre, +-MM per axis"),
    ("focal", "PCT", "each camera's focal length, +-PCT %% (at most 50)"),
    ("principal", "PX", "each camera's principal point, +-PX per axis"),
    ("marker", "MM", "the marker p2's offset on the tool, +-MM per axis"),
)


def _run_certify(args: argparse.Namespace) -> int:
    from bvs_theory.certificates.contraction import DEFAULT_SAMPLES, assess, certify
    from bvs_theory.certificates.uncertainty import uncertainty_of
    from bvs_theory.config import check_position, load_config

    if args.pose is not None:
        try:
            check_position(args.pose[:3], "--pose")
        except ValueError as exc:
            raise UserError(str(exc)) from None
    cfg = load_config(config_path(args.config))
    uncertainty = uncertainty_of(cfg)
    for flag, *_ in UNCERTAINTY_FLAGS:
        try:
            uncertainty = uncertainty.with_overrides(**{flag: getattr(args, flag)})
        except ValueError as exc:
            raise UserError(f"--{flag}: {exc}") from None
    if args.start:
        return _run_start_certificate(args, cfg, uncertainty)
    if args.box != (0.0, 0.0) or args.workers is not None or args.scheduler is not None:
        raise UserError("--box, --workers and --scheduler go with --start")
    try:
        cert = certify(cfg, method="verified" if args.verified else "sampled",
                       samples=args.samples or DEFAULT_SAMPLES, seed=args.seed, uncertainty=uncertainty)
        start = assess(cert, cfg, args.pose)
    except ValueError as exc:  # ConfigError is one: main reports both on one line
        raise UserError(str(exc)) from None
    out = {**cert.to_dict(), **start.to_dict()}
    if args.json:
        print_json(out)
        return 0
    _print_certificate(out, cfg, args.pose)
    return 0


def _run_start_certificate(args: argparse.Namespace, cfg: Any, uncertainty: Any) -> int:
    """``bvs certify CONFIG --start``: the verified core, then the sets from the start box to it."""
    from bvs_theory.certificates.contraction import certify
    from bvs_theory.certificates.trajectory import certify_start
    from bvs_theory.core.cluster import dask_client

    box_mm, box_deg = args.box
    for name, value in (("--box MM", box_mm), ("--box DEG", box_deg)):
        if value < 0:
            raise UserError(f"{name}: a half-width must be >= 0, got {value:g}")
    box = None if uncertainty.is_zero else uncertainty
    try:
        core = certify(cfg, method="verified", uncertainty=box)
        with dask_client(args.workers or 0, args.scheduler) as client:
            proof = certify_start(cfg, pose_mm_deg=args.pose, box_mm=box_mm, box_deg=box_deg, core=core,
                                  client=client, uncertainty=box)
    except ValueError as exc:  # ConfigError is one
        raise UserError(str(exc)) from None
    out = proof.to_dict()
    if args.json:
        print_json(out)
        return 0
    where = "--pose" if args.pose is not None else "[scenario] initial_pose"
    pose = " ".join(f"{x:g}" for x in out["start_pose"])
    verdict = "PROVED" if out["proved"] else f"not proved: {out['reason']}"
    print(f"start certificate of {cfg.source}: {verdict}")
    print(f"  start       : {where} ({pose}) +- {box_mm:g} mm per axis, +- {box_deg:g} deg of the line")
    print(f"  core        : verified level c* {out['core_level']:.4g}; box +-"
          f"{', '.join(f'{r:.3g}' for r in out['core_radius_mm'])} mm, +-"
          f"{', '.join(f'{r:.3g}' for r in out['core_radius_deg'])} deg")
    if out["proved"]:
        print(f"  reaches it  : within {out['landing_tick']} ticks; within tolerance after at most "
              f"{out['ticks_bound']} ticks ({out['ticks_bound'] / cfg.controller.rate_hz:.4g} s)")
    print(f"  sets        : {out['sets']} propagated; {100 * out['proved_share']:.3g} % of the box proved "
          f"({out['seconds']:.3g} s)")
    print("  hypotheses  : ideal execution of each commanded step, no measurement noise, no joint limits")
    return 0


def _print_certificate(c: dict[str, Any], cfg: Any, pose: Sequence[float] | None) -> None:
    from bvs_theory.vision.features import SELECT5_NAMES

    def nums(values: Any, digits: int = 3) -> str:
        return ", ".join(f"{v:.{digits}g}" for v in values)

    units = ("px", "px", "px", "deg", "deg")
    own = f"{cfg.controller.method}, {cfg.controller.level}"
    print(f"certificate of {cfg.source}: law {c['law']} (the config's own: {own})")
    what = ("rays from the goal: the level is an over-estimate" if c["method"] == "sampled"
            else "rays size the boxes; interval bounds over boxes covering the region: a lower bound")
    print(f"  method      : {c['method']} ({c['samples']} {what})")
    print("  weights D   : " + "  ".join(f"{n} {w:.4g}/{u}" for n, w, u in zip(SELECT5_NAMES, c["weights"], units,
                                                                               strict=True))
          + "  (min_i d_i tol_i = 1)")
    print(f"  signs S     : {nums(c['signs'], 1)}")
    print(f"  latency L   : {c['latency_ticks']} control tick(s)")
    u = c["uncertainty"]
    if any(np.any(np.asarray(v) > 0) for v in u.values()):
        cams = "; ".join(f"{k} +-{nums(np.atleast_1d(v))}" for k, v in u.items() if np.any(np.asarray(v) > 0))
        print(f"  rigs        : every rig within {cams} (camera 1, camera 2); {c['rigs']} drawn")
    print(f"  condition   : {c['condition']}, q = {c['contraction']:.5f} (rho {c['rho']:.4f}, mu {c['mu']:.4f}; "
          f"saturation alpha_min {c['alpha_min']:.3g})")
    if c["level"] > 0:
        rm, rd = c["radius_mm"], c["radius_deg"]
        print(f"  level c*    : {c['level']:.4g} tolerances (||D e||inf <= c*)")
        print(f"  radius      : {rm['overall']:.3g} mm (X {rm['X']:.3g}, Y {rm['Y']:.3g}, Z {rm['Z']:.3g}); "
              f"{rd['overall']:.3g} deg (about world x {rd['rot X']:.3g}, z {rd['rot Z']:.3g})")
        print(f"  limited by  : {c['limit']}")
    else:
        print(f"  level c*    : 0 (no certificate): {c['reason']}")
    where = "--pose" if pose is not None else "[scenario] initial_pose"
    ratio = c["start_ratio"]
    ratio_text = "n/a" if not np.isfinite(ratio) else f"{ratio:.4g}"
    if c["start_certified"]:
        print(f"  start       : {where}: inside (ratio {ratio_text}); within tolerance after at most "
              f"{c['ticks_bound']} ticks ({c['ticks_bound'] / cfg.controller.rate_hz:.3g} s)")
    else:
        print(f"  start       : {where}: not certified (ratio {ratio_text}: {c['start_reason']})")


# --- bvs design ------------------------------------------------------------------------------

def _add_design(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", help="design spec TOML, or a shipped design's name (experiment, simulation; with or "
                                "without .toml)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (design.toml, report.md/.json, "
                                                               "figures, validate/)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=workers_count, metavar="N",
                       help="evaluate candidates on a local Dask cluster of N processes (default / 0: in process)")
    where.add_argument("--scheduler", metavar="ADDRESS", help="existing Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--budget", type=positive_int, metavar="N", help="objective evaluations (default: [design] budget)")
    p.add_argument("--validate", action="store_true",
                   help="also run the two validation sweeps (base rig, designed rig) and write the paired outcomes")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _run_design(args: argparse.Namespace) -> int:
    from bvs_theory.design.designer import run_design
    from bvs_theory.design.spec import load_design

    spec = load_design(args.spec)  # validated before any work
    output_dir(args.out)
    result = run_design(spec, args.out, workers=args.workers, scheduler=args.scheduler, progress=not args.quiet,
                        validate=args.validate, budget=args.budget)
    r = result.report
    before = r["before"]["certified_share"]
    if r["interrupted"]:
        print(f"bvs design: interrupted after {r['evaluations']} evaluations; the best design so far is kept",
              file=sys.stderr)
    if not result.feasible:
        reason = r["after"]["reason"] if r["after"] else "no candidate evaluated"
        print(f"design {spec.name}: no feasible design in {r['evaluations']} evaluations (the best: {reason}); "
              f"report: {Path(args.out) / 'report.md'}", file=sys.stderr)
        return 1
    after = r["after"]
    print(f"design {spec.name}: certified share {before:.1%} -> {after['certified_share']:.1%} of {r['starts']} "
          f"starts (q {after['contraction']:.4f}, level {after['level']:.4g}); {r['evaluations']} evaluations in "
          f"{r['wall_s']:.1f} s")
    print(f"  design: {Path(args.out) / 'design.toml'}, report: {Path(args.out) / 'report.md'}")
    if "validation" in r:
        v = r["validation"]
        print("  validation (DP success on the same draws): " + ", ".join(
            f"{name} {v[name]['success']}/{v[name]['n']}" for name in ("base_rig", "designed_rig")))
    return 130 if r["interrupted"] else 0


Command = tuple[str, str, Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int]]


def _commands() -> list[Command]:
    return [
        ("features", "features s = (u1, v1, th1, u2, v2, th2) of one tool pose", _add_features, _run_features),
        ("simulate", "servo the simulated arm from the two cameras (DP or KP)", _add_simulate, _run_simulate),
        ("config", "list every configuration key (units, defaults) or --check a file", _add_config, _run_config),
        ("prove", "SymPy proofs of Properties 1-4, the Lyapunov step, the pairing and DP's certified region",
         _add_prove, _run_prove),
        ("robot", "robot models: export a URDF, or show joints, limits, speeds, masses", _add_robot, _run_robot),
        ("reproduce", "run the paper's simulation and comparison; write figures, CSVs, table", _add_reproduce,
         _run_reproduce),
        ("claims", "the claims ledger: every claim of the paper, its verdict and evidence", _add_claims,
         _run_claims),
        ("sweep", "where the method works: run sweeps of many configs on Dask, show runs, draw maps", _add_sweep,
         _run_sweep),
        ("certify", "the region where the Cartesian-level DP law provably converges "
                    "(docs/theory/certificate.md)", _add_certify,
         _run_certify),
        ("design", "place the cameras, p2 and the gains so that DP is certified over a task's starts", _add_design,
         _run_design),
    ]


def build_parser() -> argparse.ArgumentParser:
    """The ``bvs`` argument parser with all sub-commands."""
    parser = _Parser(prog="bvs", description="Uncalibrated visual servoing with a two-camera bi-axial "
                                             "parallel vision configuration: reproduce, prove, stress-test.")
    parser.add_argument("--version", action="version", version=f"bvs_theory {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, help_text, add, run in _commands():
        p = sub.add_parser(name, help=help_text, description=help_text)
        add(p)
        p.set_defaults(run=run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``bvs`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "run", None) is None:
        parser.print_help()
        return 2
    from bvs_theory.config import ConfigError
    from bvs_theory.core.cluster import ClusterError

    try:
        return args.run(args)
    except (UserError, ConfigError, ClusterError) as exc:
        action = getattr(args, "sweep_command", None) or getattr(args, "robot_command", None)
        print(f"bvs {args.command}{' ' + action if action else ''}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())

"""bvs design: spec validation, the certified-share objective, the optimiser, the outputs."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest
from conftest import assert_one_line_error, merged_table, refused_on_the_command_line

from bvs_theory.certificates.contraction import assess, certify
from bvs_theory.cli import main
from bvs_theory.config import load_config, parse_config
from bvs_theory.core.tomlio import to_toml
from bvs_theory.design.designer import (
    DaskMap,
    Objective,
    SerialMap,
    count_starts,
    evaluate_config,
    optimise,
    run_design,
)
from bvs_theory.design.spec import candidate_table, load_design, parse_design, shipped_designs, task_sweep
from bvs_theory.sweep.spec import draw_values, load_spec

SAMPLES = 16  # certificate rays: small for speed; the CLI recount passes the same --samples

SPEC = {
    "design": {"base": "paper_exp.toml", "seed": 3, "budget": 32, "popsize": 4, "certificate_samples": SAMPLES},
    "task": {"starts": 12, "validate_starts": 14,
             "initial_pose": {"around_desired": {"distance_mm": [0.0, 60.0], "rotation_deg": [0.0, 8.0]}}},
    "vary": {"camera1": {"position_mm": [[380.0, 580.0], [-2300.0, -1700.0], [1020.0, 1020.0]],
                         "psi_from_aim_deg": [-2.0, 2.0]}},
    "constraints": {"min_distance_mm": 500.0},
}


def _spec(**changes):
    """SPEC with ``section={key: value}`` merged in (:func:`conftest.merged_table`)."""
    return merged_table(SPEC, **changes)


BAD = {
    "unknown section": (_spec(extra={"a": 1}), r"unknown section \[extra\]"),
    "no [task]": (_spec(task=None), r"section \[task\] is missing"),
    "missing budget": (_spec(design={"budget": None}), r"\[design\] budget is missing"),
    "unknown key": (_spec(design={"budgets": 3}), r"\[design\] unknown key 'budgets'"),
    "bad starts": (_spec(task={"starts": 0}), r"\[task\] starts must be an integer >= 1"),
    "few validate_starts": (_spec(task={"validate_starts": 5}), r"\[task\] validate_starts must be an integer >= 12"),
    "bad distribution": (_spec(task={"initial_pose": {"uniform": [0, 1]}}), r"\[task\] initial_pose: expected"),
    "bad around_desired": (_spec(task={"initial_pose": {"around_desired": {"distance_mm": [5, 1],
                                                                           "rotation_deg": [0, 1]}}}),
                           r"\[task\] initial_pose: .*distance_mm: lo > hi"),
    "box not 3 ranges": (_spec(vary={"camera1": {"position_mm": [[0, 1]]}}),
                         r"\[vary.camera1\] position_mm: expected 3 ranges"),
    "both tilts": (_spec(vary={"camera1": {"psi_deg": [-30, -10], "psi_from_aim_deg": [-1, 1]}}),
                   r"\[vary.camera1\] give psi_deg or psi_from_aim_deg, not both"),
    "rotation about z": (_spec(vary={"camera1": {"misalignment_deg": [0, 5]}}),
                         r"\[vary.camera1\] unknown key 'misalignment_deg'"),
    "bad gain": (_spec(vary={"controller": {"gain_per_s": [[0, 1]] * 5}}),
                 r"\[vary.controller\] gain_per_s\[0\]: values must be > 0"),
    "bad share": (_spec(constraints={"visible_share": 1.5}), r"\[constraints\] visible_share must be"),
    "nothing varies": (_spec(vary={"camera1": {"position_mm": [[480, 480], [-2000, -2000], [1020, 1020]],
                                               "psi_from_aim_deg": [0, 0]}}), r"\[vary\] nothing varies"),
    "budget under a generation": (_spec(design={"budget": 5}), r"\[design\] budget = 5 is less than one generation"),
    "missing base": (_spec(design={"base": "nope.toml"}), r"\[design\] base 'nope.toml': no such file"),
}


@pytest.mark.parametrize("kind", list(BAD))
def test_bad_design_spec_is_one_error_naming_it(kind):
    assert_one_line_error(parse_design, *BAD[kind])


def test_bad_design_spec_on_the_command_line_exits_2_before_any_work(tmp_path, capsys):
    assert "not both" in refused_on_the_command_line(tmp_path, capsys, BAD["both tilts"][0], ["design"])


def test_shipped_designs_validate_and_keep_the_base_sensing():
    names = shipped_designs()
    assert set(names) == {"experiment", "simulation"}
    for name in names:
        spec = load_design(name)
        assert spec.initial_pose == {"around_desired": {"distance_mm": [0.0, 150.0], "rotation_deg": [0.0, 30.0]}}
        table = candidate_table(spec, [p.hi for p in spec.free])[0]
        for section in ("sensing", "scenario"):
            assert table[section] == spec.base_table[section]
        for key in ("rate_hz", "tolerance"):
            assert table["controller"][key] == spec.base_table["controller"][key]


def test_the_task_starts_are_the_validation_sweeps_first_draws():
    spec = parse_design(SPEC)
    sweep = task_sweep(spec)
    assert sweep.n_draws == 14
    for j in range(spec.starts):
        np.testing.assert_array_equal(draw_values(sweep, j)[0]["scenario.initial_pose"], spec.starts_mm_deg[j])


def test_candidates_keep_the_bi_axial_configuration():
    """Camera 1's x axis stays world x and camera 2's world -y, for any candidate (docs/theory/cameras.md)."""
    spec = load_design("simulation")
    rng = np.random.default_rng(0)
    for _ in range(20):
        x = [rng.uniform(p.lo, p.hi) for p in spec.free]
        table, values = candidate_table(spec, x)
        rig = parse_config(table).rig()
        np.testing.assert_allclose(rig.camera1.R_wc[:, 0], [1.0, 0.0, 0.0], atol=1e-12)
        np.testing.assert_allclose(rig.camera2.R_wc[:, 0], [0.0, -1.0, 0.0], atol=1e-12)
        # the tilt aims the axis within psi_from_aim_deg of p1 at the goal, in the camera's plane
        goal = np.asarray(table["scenario"]["desired_pose"][:3]) * 1e-3
        ray = goal - rig.camera1.t_wc_m
        angle = np.degrees(np.arctan2(ray[2], ray[1]) - np.arctan2(*rig.camera1.R_wc[[2, 1], 2]))
        assert angle == pytest.approx(-values["camera1.psi_from_aim_deg"], abs=1e-9)


def _recount(config, starts, samples, seed):
    cert = certify(config, samples=samples, seed=seed)
    return cert, np.array([assess(cert, config, s).start_certified for s in starts])


def test_count_starts_is_assess_and_never_certifies_an_invisible_start():
    goal = [333.4, -275.7, 408.6, -91.8, 35.5, 175.0]  # paper_exp's; starts near it, and some out of view
    near = [[g + d for g, d in zip(goal, delta, strict=True)] for delta in (
        [2, 0, 0, 0, 0, 0], [0, -3, 1, 0, 0, 0], [1, 1, -2, 0.3, 0, 0], [0, 0, 0, 0, 0.5, 0], [5, 4, 0, 0, 0, 0.5],
        [8, 0, 0, 0, 0, 0], [0, 0, 30, 3, 0, 0])]
    far = [[goal[0] + 700, *goal[1:]], [goal[0], goal[1], goal[2] - 650, *goal[3:]]]
    spec = parse_design(_spec(task={"initial_pose": {"choice": near + far}, "starts": 40, "validate_starts": 40}))
    cfg = parse_config(spec.base_table)
    cert, by_assess = _recount(cfg, spec.starts_mm_deg, SAMPLES, spec.seed)
    counted = count_starts(cert, cfg, spec.starts_mm_deg)
    assert 0 < counted.visible.sum() < len(counted.visible)  # the test needs both kinds of start
    assert by_assess.any()  # and some certified ones
    np.testing.assert_array_equal(counted.certified, by_assess)
    assert not counted.certified[~counted.visible].any()
    ev = evaluate_config(spec, cfg)  # the visibility constraint (every start) fails: infeasible
    assert not ev.feasible and "visible_share" in ev.violations
    relaxed = parse_design(_spec(constraints={"visible_share": 0.0}, task=spec.table["task"]))
    ev = evaluate_config(relaxed, cfg)
    assert ev.feasible and ev.certified_share == pytest.approx(by_assess.mean())


@pytest.fixture(scope="module")
def designed(tmp_path_factory):
    out = tmp_path_factory.mktemp("design")
    spec_path = out / "spec.toml"
    spec_path.write_text(to_toml(SPEC))
    assert main(["design", str(spec_path), "--out", str(out / "run"), "--quiet"]) == 0
    return load_design(spec_path), out / "run"


def test_report_share_equals_a_recount_through_certify_and_assess(designed, capsys):
    spec, run = designed
    report = json.loads((run / "report.json").read_text())
    assert set(report) >= {"base_config", "before", "after", "history"}
    for side in ("before", "after"):
        assert set(report[side]) >= {"certified_share", "contraction", "level", "radius_mm", "radius_deg",
                                     "parameters"}
    cfg = load_config(run / "design.toml")
    cert, by_assess = _recount(cfg, spec.starts_mm_deg, SAMPLES, spec.seed)
    assert report["after"]["certified_share"] == pytest.approx(by_assess.mean())
    assert report["after"]["contraction"] == pytest.approx(cert.contraction)
    assert report["after"]["level"] == pytest.approx(cert.level)
    base = parse_config(spec.base_table)
    assert report["before"]["certified_share"] == pytest.approx(_recount(base, spec.starts_mm_deg, SAMPLES,
                                                                         spec.seed)[1].mean())
    # and through the command line, for a sample of the starts
    for j in (0, 5, 11):
        pose = [str(v) for v in spec.starts_mm_deg[j]]
        assert main(["certify", str(run / "design.toml"), "--samples", str(SAMPLES), "--seed", str(spec.seed),
                     "--json", "--pose", *pose]) == 0
        assert json.loads(capsys.readouterr().out)["start_certified"] == bool(by_assess[j])


def test_designed_config_passes_the_check_and_reproduces_its_report(designed, capsys):
    spec, run = designed
    assert main(["config", "--check", str(run / "design.toml")]) == 0
    capsys.readouterr()
    report = json.loads((run / "report.json").read_text())
    ev = evaluate_config(spec, load_config(run / "design.toml"))
    assert ev.certified_share == report["after"]["certified_share"]
    assert ev.objective == pytest.approx(report["after"]["objective"])
    assert report["after"]["objective"] <= report["before"]["objective"]  # the base rig is in the first population
    # only the varied keys differ from the base config
    table = tomllib.loads((run / "design.toml").read_text())
    diff = {(s, k) for s in table for k in table[s] if table[s][k] != spec.base_table.get(s, {}).get(k)}
    assert diff <= {("camera1", "position_mm"), ("camera1", "psi_deg")}
    assert table["camera1"]["position_mm"][2] == 1020.0  # fixed by lo == hi


def test_validation_specs_differ_only_in_base_and_sweep_the_task(designed):
    spec, run = designed
    base, designed_rig = (tomllib.loads((run / "validate" / f"{n}.toml").read_text()) for n in ("base_rig",
                                                                                                 "designed_rig"))
    assert base["sweep"].pop("base") == "paper_exp.toml" and designed_rig["sweep"].pop("base") == "../design.toml"
    assert base == designed_rig
    sweep = load_spec(run / "validate" / "designed_rig.toml")
    assert sweep.methods == ("dp",) and sweep.n_draws == spec.validate_starts
    np.testing.assert_array_equal(draw_values(sweep, 3)[0]["scenario.initial_pose"], spec.starts_mm_deg[3])
    for name in ("rigs.png", "rigs.csv", "history.png", "history.csv", "starts.csv", "report.md"):
        assert (run / name).stat().st_size > 0


def test_infeasible_spec_ends_with_a_no_feasible_design_report(tmp_path, capsys):
    # camera 1 may only look up (psi in [40, 60] deg): the goal below it is never in its image
    table = _spec(vary={"camera1": {"position_mm": SPEC["vary"]["camera1"]["position_mm"], "psi_deg": [40.0, 60.0]}})
    path = tmp_path / "up.toml"
    path.write_text(to_toml(table))
    assert main(["design", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "no feasible design" in err and "goal is not visible" in err and "Traceback" not in err
    assert "**No feasible design**" in (tmp_path / "out" / "report.md").read_text()
    assert not (tmp_path / "out" / "design.toml").exists()


class _FakeClient:
    """Client.map / gather in process, results in a scrambled completion order (gather restores it)."""

    def map(self, func, xs, pure=False):
        return [(i, func(x)) for i, x in enumerate(xs)][::-1]

    def gather(self, futures):
        return [f for _, f in sorted(futures)]


def test_dask_map_and_serial_map_find_the_same_design():
    spec = parse_design(_spec(design={"budget": 16}))
    a = optimise(spec, mapper=SerialMap(), progress=False)
    b = optimise(spec, mapper=DaskMap(_FakeClient()), progress=False)
    assert a.evaluations == b.evaluations == spec.popsize * len(spec.free) == 12  # one generation
    np.testing.assert_array_equal(a.x, b.x)
    assert a.history == b.history


def test_interrupting_keeps_the_best_design_so_far():
    spec = parse_design(SPEC)

    class Interrupting(SerialMap):
        calls = 0

        def __call__(self, func, iterable):
            self.calls += 1
            if self.calls == 2:
                raise KeyboardInterrupt
            return super().__call__(func, iterable)

    result = optimise(spec, mapper=Interrupting(), progress=False)
    assert result.interrupted and result.evaluations == spec.popsize * len(spec.free) and len(result.history) == 1
    assert Objective(spec)(result.x) == result.objective


def test_robust_share_is_the_worst_over_misaligned_rigs():
    spec = parse_design(_spec(robust={"misalignment_deg": 3.0, "samples": 2}))
    nominal = parse_design(SPEC)
    cfg = parse_config(spec.base_table)
    robust, plain = evaluate_config(spec, cfg), evaluate_config(nominal, cfg)
    assert robust.nominal_share == plain.certified_share
    assert robust.certified_share <= plain.certified_share


def test_run_design_in_process_matches_the_cli(designed, tmp_path):
    spec, run = designed
    again = run_design(spec, tmp_path / "again", progress=False)
    assert (tmp_path / "again" / "design.toml").read_text() == (run / "design.toml").read_text()
    assert again.report["after"]["certified_share"] == json.loads((run / "report.json").read_text())["after"][
        "certified_share"]

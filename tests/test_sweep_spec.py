"""Sweep specs: validation (one test per kind of bad input), run ids, draws, TOML out."""

from __future__ import annotations

import copy
import tomllib

import numpy as np
import pytest
from conftest import assert_one_line_error, merged_table, refused_on_the_command_line

from bvs_theory.cli import main
from bvs_theory.config import ConfigError, parse_config
from bvs_theory.core.geometry import euler_xyz_to_matrix, pose_mm_deg_to_position_rotation, rotation_error_rad
from bvs_theory.core.tomlio import to_toml
from bvs_theory.sweep.spec import draw_values, load_spec, parse_spec, run_config, run_key, run_table, shipped_sweeps

SPEC = {
    "sweep": {"base": "paper_exp.toml", "methods": ["dp", "kp-kalman", "kp-nominal"], "levels": ["cartesian"],
              "samples": 3, "seed": 7},
    "fixed": {"scenario.duration_s": 1.5},
    "grid": {"sensing.latency_frames": [0, 2]},
    "random": {
        "camera1.misalignment_deg": {"misalignment": [1.0, 4.0]},
        "sensing.pixel_noise_px": {"uniform": [0.0, 1.0]},
        "markers.p2_offset_mm": {"direction": 80.0},
        "scenario.initial_pose": {"around_desired": {"distance_mm": [50, 200], "rotation_deg": [5, 30]}},
        "controller.gain_per_s": {"scale": [0.25, 4.0]},
        "camera2.position_mm": {"offset_mm": [0, 300]},
        "controller.hold_s": {"choice": [0.5, 1.0]},
    },
}


def _spec(**changes):
    """SPEC with ``section={key: value}`` merged in (:func:`conftest.merged_table`)."""
    return merged_table(SPEC, **changes)


BAD = {
    "unknown section": (_spec(extra={"a": 1}), r"unknown section \[extra\]"),
    "no [sweep]": (_spec(sweep=None), r"section \[sweep\] is missing"),
    "unknown [sweep] key": (_spec(sweep={"sample": 3}), r"\[sweep\] unknown key 'sample'"),
    "missing [sweep] key": (_spec(sweep={"samples": None}), r"\[sweep\] samples is missing"),
    "unknown method": (_spec(sweep={"methods": ["dp", "kp-magic"]}), r"unknown method 'kp-magic'"),
    "unknown level": (_spec(sweep={"levels": ["joint"]}), r"unknown level 'joint'"),
    "torque with KP": (_spec(sweep={"levels": ["torque"]}), r"'torque' is implemented for method 'dp' only"),
    "bad samples": (_spec(sweep={"samples": 0}), r"\[sweep\] samples must be an integer >= 1, got 0"),
    "proofs not a bool": (_spec(sweep={"proofs": "yes"}), r"\[sweep\] proofs must be true or false, got 'yes'"),
    "certificates not a bool": (_spec(sweep={"certificates": 1}), r"\[sweep\] certificates must be true or false"),
    "missing base": (_spec(sweep={"base": "nope.toml"}), r"base 'nope.toml': no such file"),
    "key without section": (_spec(grid={"latency_frames": [0]}), r"\[grid\]: key 'latency_frames' must be"),
    "unknown key section": (_spec(grid={"optics.focal_mm": [1.0]}), r"unknown section 'optics'"),
    "unknown key": (_spec(grid={"sensing.latency": [0]}), r"\[sensing\] has no key 'latency'"),
    "swept method": (_spec(grid={"controller.method": ["dp"]}), r"use \[sweep\] methods"),
    "bad grid value": (_spec(grid={"sensing.pixel_noise_px": [0.5, -1.0]}),
                       r"\[grid\] 'sensing.pixel_noise_px'.*= -1.0.*pixel_noise_px must be >= 0"),
    "bad fixed value": (_spec(fixed={"scenario.duration_s": 0.0}), r"\[fixed\].*duration_s must be > 0"),
    "unknown distribution": (_spec(random={"sensing.pixel_noise_px": {"normal": [0, 1]}}),
                             r"'sensing.pixel_noise_px': unknown distribution 'normal'"),
    "bad parameter": (_spec(random={"sensing.pixel_noise_px": {"uniform": [1.0, 0.0]}}),
                      r"'sensing.pixel_noise_px' uniform: lo > hi"),
    "parameter out of range": (_spec(random={"sensing.pixel_noise_px": {"uniform": [-1.0, 1.0]}}),
                               r"uniform: sensing.pixel_noise_px = -1.0 gives an invalid config"),
    "distribution on the wrong key": (_spec(random={"camera1.position_mm": {"misalignment": [0, 4]}}),
                                      r"misalignment: applies to camera1/camera2.misalignment_deg"),
    "uniform on a vector": (_spec(random={"markers.p2_offset_mm": {"uniform": [0, 4]}}),
                            r"uniform: applies to float scalars"),
    "key twice": (_spec(grid={"sensing.pixel_noise_px": [0.1]}), r"'sensing.pixel_noise_px' is given twice"),
    "two distributions": (_spec(random={"sensing.pixel_noise_px": {"uniform": [0, 1], "choice": [1]}}),
                          r"expected \{ DISTRIBUTION = PARAMETER \}"),
}


@pytest.mark.parametrize("kind", list(BAD))
def test_bad_spec_is_one_error_naming_it(kind):
    assert_one_line_error(parse_spec, *BAD[kind])


def test_bad_spec_on_the_command_line_exits_2_with_one_line(tmp_path, capsys):
    err = refused_on_the_command_line(tmp_path, capsys, BAD["unknown distribution"][0], ["sweep", "run"],
                                      "--workers", "0")  # validated before any work
    assert "unknown distribution 'normal'" in err


def test_run_ids_enumerate_every_cell_sample_method_level_once():
    spec = parse_spec(SPEC)
    assert spec.n_runs == 2 * 3 * 3 * 1
    keys = [run_key(spec, i) for i in range(spec.n_runs)]
    combos = {(k.cell, k.sample, k.method, k.level) for k in keys}
    assert len(combos) == spec.n_runs
    # the documented order: run id = ((cell * samples + sample) * methods + method) * levels + level
    for k in keys:
        m = spec.methods.index(k.method)
        assert k.run_id == ((k.cell * spec.samples + k.sample) * len(spec.methods) + m) * 1
    with pytest.raises(ConfigError, match="run id 18 out of range"):
        run_key(spec, 18)


def test_config_is_a_pure_function_of_spec_and_run_id():
    a, b = parse_spec(SPEC), parse_spec(copy.deepcopy(SPEC))
    assert a.spec_hash == b.spec_hash
    assert [run_table(a, i) for i in range(a.n_runs)] == [run_table(b, i) for i in range(b.n_runs)]
    assert parse_spec(_spec(sweep={"seed": 8})).spec_hash != a.spec_hash
    assert run_table(parse_spec(_spec(sweep={"seed": 8})), 0) != run_table(a, 0)


def test_paired_draw_is_identical_across_methods():
    spec = parse_spec(SPEC)
    by_draw = {}
    for i in range(spec.n_runs):
        table = run_table(spec, i)
        controller = table["controller"]
        assert (controller.pop("method"), controller.pop("level")) == (run_key(spec, i).method, "cartesian")
        by_draw.setdefault(run_key(spec, i).draw, []).append(table)
    for tables in by_draw.values():
        assert len(tables) == 3 and all(t == tables[0] for t in tables)
    firsts = [t[0] for t in by_draw.values()]
    assert all(firsts[i] != firsts[j] for i in range(len(firsts)) for j in range(i))


def test_grid_cells_share_the_random_draws():
    spec = parse_spec(SPEC)
    cell0, cell1 = run_table(spec, run_id=0), run_table(spec, run_id=3 * 3)  # sample 0 of cells 0 and 1
    assert cell0["sensing"].pop("latency_frames") == 0 and cell1["sensing"].pop("latency_frames") == 2
    assert cell0 == cell1


def test_drawn_values_match_their_driving_scalars():
    spec = parse_spec(SPEC)
    base = parse_config(spec.base_table)
    for draw in range(spec.n_draws):
        values, columns = draw_values(spec, draw)
        R = euler_xyz_to_matrix(np.radians(values["camera1.misalignment_deg"]))
        angle = np.degrees(rotation_error_rad(R, np.eye(3)))
        assert angle == pytest.approx(columns["camera1.misalignment_deg.angle_deg"], abs=1e-9)
        assert 1.0 <= angle <= 4.0
        assert np.linalg.norm(values["markers.p2_offset_mm"]) == pytest.approx(80.0)
        p, R0 = pose_mm_deg_to_position_rotation(values["scenario.initial_pose"])
        p_star, R_star = pose_mm_deg_to_position_rotation(base.scenario.desired_pose)
        assert np.linalg.norm(p - p_star) * 1e3 == pytest.approx(columns["scenario.initial_pose.distance_mm"])
        assert np.degrees(rotation_error_rad(R0, R_star)) == pytest.approx(
            columns["scenario.initial_pose.rotation_deg"])
        offset = np.linalg.norm(np.subtract(values["camera2.position_mm"], base.camera2.position_mm))
        assert offset == pytest.approx(columns["camera2.position_mm.offset_mm"]) and offset <= 300
        scale = columns["controller.gain_per_s.scale"]
        assert 0.25 <= scale <= 4.0
        assert values["controller.gain_per_s"] == pytest.approx(np.multiply(base.controller.gain_per_s, scale))


def test_calibration_is_the_base_cameras_and_run_configs_validate():
    spec = parse_spec(SPEC)
    cfg = run_config(spec, 4)
    assert cfg.controller.method == "kp-kalman" and cfg.scenario.duration_s == 1.5
    assert cfg.calibration[1].position_mm == (-620.0, -310.0, 2230.0)  # base camera 2
    assert cfg.camera2.position_mm != cfg.calibration[1].position_mm  # the true one is drawn


def test_to_toml_round_trips_spec_and_run_tables():
    spec = parse_spec(SPEC)
    for table in (SPEC, run_table(spec, 5)):
        assert tomllib.loads(to_toml(table)) == table


def test_shipped_sweeps_validate_with_at_least_2000_runs_or_200_proofs():
    from bvs_theory.experiments.claims import SWEEP_NAMES

    names = shipped_sweeps()
    assert set(names) == set(SWEEP_NAMES)  # every shipped sweep is read by the claims ledger, and only those
    for path in names.values():
        spec = load_spec(path)
        assert spec.n_runs >= (200 if spec.proofs else 2000), spec.name  # a start certificate costs ~1 s
        run_config(spec, spec.n_runs - 1)


def test_sweep_list_names_the_shipped_sweeps(capsys):
    assert main(["sweep", "list"]) == 0
    out = capsys.readouterr().out
    for name in ("calibration", "basin", "sensing", "markers", "gains", "certified"):
        assert name in out
    assert "10000 runs" in out  # calibration: 4 methods x 2500 draws (the 10^4)


# --- camera placement by aim --------------------------------------------------------

def _aim_spec(error=(0.0, 0.0), misalignment=None, target=None):
    aim = {"offset_mm": [0.0, 300.0], "error_deg": list(error)}
    if misalignment is not None:
        aim["misalignment_deg"] = list(misalignment)
    if target is not None:
        aim["target_mm"] = list(target)
    return {"sweep": {"base": "paper_exp.toml", "methods": ["dp"], "samples": 12, "seed": 3},
            "random": {"camera1.position_mm": {"aim": aim}, "camera2.position_mm": {"aim": copy.deepcopy(aim)}}}


def _axis_miss_deg(cfg, target_mm):
    """Angle (deg) between each camera's optical axis and the ray from its centre to the target."""
    out = []
    for camera in cfg.rig().cameras:
        ray = np.asarray(target_mm) * 1e-3 - camera.t_wc_m
        cos = float(camera.R_wc[:, 2] @ ray / np.linalg.norm(ray))
        out.append(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
    return out


def test_aim_puts_the_target_on_the_optical_axis_before_the_aim_error():
    spec = parse_spec(_aim_spec())
    goal = parse_config(spec.base_table).scenario.desired_pose[:3]
    for draw in range(spec.n_draws):
        cfg = run_config(spec, draw)
        for camera in cfg.rig().cameras:  # the sine of the miss, computed without arccos's loss near 0
            ray = np.asarray(goal) * 1e-3 - camera.t_wc_m
            assert np.linalg.norm(np.cross(camera.R_wc[:, 2], ray / np.linalg.norm(ray))) < 1e-9
            assert camera.R_wc[:, 2] @ ray > 0  # in front, not behind
        # the bi-axial constraint: camera 1's x axis is world x, camera 2's is world -y
        np.testing.assert_allclose(cfg.rig().camera1.R_wc[:, 0], [1, 0, 0], atol=1e-12)
        np.testing.assert_allclose(cfg.rig().camera2.R_wc[:, 0], [0, -1, 0], atol=1e-12)
        base = parse_config(spec.base_table)
        # the off-plane coordinates moved by the drawn offset, the in-plane one is the target's
        _, columns = draw_values(spec, draw)
        for i, (free, plane) in enumerate((((1, 2), 0), ((0, 2), 1))):
            cam = (cfg.camera1, cfg.camera2)[i]
            moved = np.subtract(cam.position_mm, (base.camera1, base.camera2)[i].position_mm)[list(free)]
            assert np.linalg.norm(moved) == pytest.approx(columns[f"camera{i + 1}.position_mm.offset_mm"])
            assert cam.position_mm[plane] == pytest.approx(goal[plane])


def test_aim_error_and_misalignment_rotate_the_axis_by_at_most_their_angles():
    spec = parse_spec(_aim_spec(error=(1.0, 3.0), misalignment=(0.0, 2.0), target=(300.0, -250.0, 380.0)))
    assert {"camera1.aim_error_deg", "camera2.misalignment_deg.angle_deg"} <= set(spec.varied())
    for draw in range(spec.n_draws):
        values, columns = draw_values(spec, draw)
        cfg = run_config(spec, draw)
        for i, miss in enumerate(_axis_miss_deg(cfg, (300.0, -250.0, 380.0))):
            error = columns[f"camera{i + 1}.aim_error_deg"]
            angle = columns[f"camera{i + 1}.misalignment_deg.angle_deg"]
            assert 1.0 <= error <= 3.0 and 0.0 <= angle <= 2.0
            assert miss <= error + angle + 1e-9
            R = euler_xyz_to_matrix(np.radians(values[f"camera{i + 1}.misalignment_deg"]))
            assert np.degrees(rotation_error_rad(R, np.eye(3))) <= error + angle + 1e-9


def test_aim_refuses_what_it_cannot_do():
    with pytest.raises(ConfigError, match=r"aim: applies to camera1.position_mm or camera2.position_mm"):
        parse_spec({**_aim_spec(), "random": {"markers.p2_offset_mm": {"aim": {"offset_mm": [0, 1],
                                                                                "error_deg": [0, 1]}}}})
    table = _aim_spec()
    table["random"]["camera1.psi_deg"] = {"uniform": [-30.0, -10.0]}
    with pytest.raises(ConfigError, match=r"sets camera1.psi_deg itself"):
        parse_spec(table)
    table = _aim_spec()
    table["random"]["camera2.position_mm"]["aim"].pop("error_deg")
    with pytest.raises(ConfigError, match=r"'camera2.position_mm' aim: error_deg is missing"):
        parse_spec(table)


def test_shipped_calibration_sweep_aims_its_cameras():
    spec = load_spec("calibration")
    kinds = dict(spec.random)
    assert kinds["camera1.position_mm"].kind == kinds["camera2.position_mm"].kind == "aim"
    assert kinds["camera1.position_mm"].param["error_deg"] == (0.0, 3.0)


def test_a_spec_keeps_its_name_with_an_aim():
    assert load_spec("calibration").name == "calibration"

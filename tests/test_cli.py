"""The `bvs` command line: JSON output, version, and one-line user errors with status 2."""

import json
import subprocess
import sys

import pytest
from conftest import PAPER_TOML

from bvs_theory import __version__
from bvs_theory.cli import main
from bvs_theory.config import load_config
from bvs_theory.vision.features import features_of_pose


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_features_json_matches_library(capsys):
    pose = [242.8, -439.6, 368.7, 46.9, 36.0, 0.0]
    code, out, err = run(capsys, "features", "--config", str(PAPER_TOML), "--pose", *map(str, pose), "--json")
    assert code == 0 and err == ""
    data = json.loads(out)
    assert set(data) == {"s", "visible", "in_image", "depth_mm", "events"}
    cfg = load_config(PAPER_TOML)
    expected = features_of_pose(cfg.rig(), pose, cfg.markers.p2_offset_m)
    assert data["s"] == pytest.approx(expected.s[0].tolist())
    assert data["visible"] == [True, True] and data["events"] == []
    assert data["depth_mm"] == pytest.approx((expected.depth_m[0, :, 0] * 1000).tolist())


def test_features_behind_camera_gives_null(capsys):
    code, out, _ = run(capsys, "features", "--config", str(PAPER_TOML), "--pose", "480", "-2100", "1020",
                       "0", "0", "0", "--json")
    data = json.loads(out)
    assert code == 0
    assert data["s"][:3] == [None, None, None] and None not in data["s"][3:]
    assert data["visible"][0] is False and data["events"][0]["kind"] == "behind_camera"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["features", "--config", "nope.toml", "--pose", "1", "2", "3", "4", "5", "6"], "nope.toml: cannot read"),
        (["features", "--config", str(PAPER_TOML), "--pose", "1", "2"], "--pose: expected 6 arguments"),
        (["features", "--config", str(PAPER_TOML), "--pose", "1", "2", "3", "4", "5", "x"], "not a number"),
        (["features", "--config", str(PAPER_TOML), "--pose", "1", "2", "3", "4", "5", "nan"], "finite"),
    ],
)
def test_user_errors_exit_2_with_one_line(capsys, argv, message):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    _, err = capsys.readouterr()
    assert code == 2
    assert err.count("\n") == 1 and message in err and "Traceback" not in err


def test_console_script_version_and_help():
    out = subprocess.run([sys.executable, "-m", "bvs_theory.cli", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and __version__ in out.stdout
    out = subprocess.run([sys.executable, "-m", "bvs_theory.cli", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "features" in out.stdout


def test_bad_config_from_subprocess_has_no_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[camera1]\npsi_deg = 'x'\n")
    out = subprocess.run([sys.executable, "-m", "bvs_theory.cli", "features", "--config", str(bad), "--pose",
                          "1", "2", "3", "4", "5", "6"], capture_output=True, text=True)
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0 and "psi_deg" in out.stderr and "Traceback" not in out.stderr


def test_config_schema_lists_every_key(capsys):
    import dataclasses

    from bvs_theory import config as C

    code, out, _ = run(capsys, "config", "--json")
    rows = json.loads(out)
    assert code == 0
    for cls in (C.CameraConfig, C.MarkersConfig, C.RobotConfig, C.ScenarioConfig, C.ControllerConfig,
                C.SensingConfig):
        names = {f.name for f in dataclasses.fields(cls) if "kind" in f.metadata}
        assert names <= {r["key"] for r in rows}, cls
    tol = next(r for r in rows if r["key"] == "tolerance")
    assert tol["length"] == 5 and tol["unit"] == "px, px, px, deg, deg" and tol["default"] == [1.0] * 5


def test_config_check(capsys, tmp_path):
    code, out, _ = run(capsys, "config", "--check", str(PAPER_TOML))
    assert code == 0 and "valid" in out
    bad = tmp_path / "bad.toml"
    bad.write_text(PAPER_TOML.read_text().replace("psi_deg = -20.0", "psi_deg = -20.0\nzoom = 3"))
    code, _, err = run(capsys, "config", "--check", str(bad))
    assert code == 2 and "[camera1] unknown key 'zoom'" in err


def test_features_margin_option_is_applied(capsys):
    """`bvs features --margin M`: a marker d px from its nearest border is inside for M < d, not M > d."""
    pose = [242.8, -439.6, 368.7, 46.9, 36.0, 0.0]
    cfg = load_config(PAPER_TOML)
    res = features_of_pose(cfg.rig(), pose, cfg.markers.p2_offset_m)
    sizes = [(c.intrinsics.width_px, c.intrinsics.height_px) for c in cfg.rig().cameras]
    uv = res.uv_px[0]  # (camera, point, (u, v))
    d = min(min(uv[i, j, 0], w - uv[i, j, 0], uv[i, j, 1], h - uv[i, j, 1])
            for i, (w, h) in enumerate(sizes) for j in range(2))
    assert d > 2
    argv = ["features", "--config", str(PAPER_TOML), "--pose", *map(str, pose), "--json", "--margin"]
    inside = json.loads(run(capsys, *argv, str(d - 1))[1])
    outside = json.loads(run(capsys, *argv, str(d + 1))[1])
    assert inside["visible"] == [True, True] and False in outside["visible"]


# --- shipped configs, sweeps and designs by name, from any directory -------------------------

@pytest.mark.parametrize("name", ["paper_exp.toml", "paper_exp", "arms/ur5.toml", "arms/panda"])
def test_config_check_finds_a_shipped_config_from_any_directory(capsys, tmp_path, monkeypatch, name):
    monkeypatch.chdir(tmp_path)
    code, out, err = run(capsys, "config", "--check", name)
    assert code == 0 and err == "" and out.startswith(f"{name}: valid")


def test_simulate_features_and_certify_take_a_shipped_name(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, _ = run(capsys, "simulate", "arms/ur5.toml", "--json", "--quiet")
    assert code == 0 and json.loads(out)["method"] == "dp"
    pose = ["242.8", "-439.6", "368.7", "46.9", "36.0", "0.0"]
    code, out, _ = run(capsys, "features", "--config", "paper.toml", "--pose", *pose, "--json")
    assert code == 0 and json.loads(out)["visible"] == [True, True]
    code, out, _ = run(capsys, "certify", "paper_exp.toml", "--samples", "8", "--json")
    assert code == 0 and json.loads(out)["samples"] == 8


def test_an_existing_path_wins_over_a_shipped_name(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "paper_exp.toml").write_text("[camera1]\npsi_deg = 'x'\n")
    code, _, err = run(capsys, "config", "--check", "paper_exp.toml")
    assert code == 2 and "psi_deg" in err  # the local file, not the shipped one


@pytest.mark.parametrize(
    ("argv", "shipped"),
    [
        (["config", "--check", "nope.toml"], ["paper_exp.toml", "arms/ur5.toml"]),
        (["simulate", "nope.toml"], ["paper_sim.toml", "arms/panda.toml"]),
        (["certify", "nope"], ["paper_exp.toml"]),
        (["features", "--config", "nope.toml", "--pose", "1", "2", "3", "4", "5", "6"], ["paper.toml"]),
        (["sweep", "run", "nope.toml", "--out", "out"], ["calibration.toml", "basin.toml"]),
        (["design", "nope", "--out", "out"], ["experiment.toml", "simulation.toml"]),
    ],
)
def test_neither_a_file_nor_shipped_names_the_choices(capsys, tmp_path, monkeypatch, argv, shipped):
    monkeypatch.chdir(tmp_path)
    code, _, err = run(capsys, *argv)
    assert code == 2 and err.count("\n") == 1 and "cannot read" in err
    assert all(name in err for name in shipped), err
    assert not (tmp_path / "out").exists()  # refused before any work


def test_shipped_sweeps_and_designs_load_by_name_with_or_without_toml(tmp_path, monkeypatch):
    from bvs_theory.design.spec import load_design
    from bvs_theory.sweep.spec import load_spec

    monkeypatch.chdir(tmp_path)
    assert load_spec("calibration.toml").table == load_spec("calibration").table
    assert load_design("experiment.toml").name == load_design("experiment").name == "experiment"


@pytest.mark.parametrize("value", ["-1e3", "-1E+3", "-1000.", "-.5e4"])
def test_negative_numbers_in_any_notation_are_values_not_flags(capsys, value):
    code, out, err = run(capsys, "features", "--config", str(PAPER_TOML), "--pose", value, "0", "0", "0", "0", "0")
    assert code == 0 and err == ""
    assert f"pose (mm, deg; R = Rx Ry Rz): {float(value):g} 0 0 0 0 0" in out


def test_a_position_too_far_is_refused_by_name_not_as_a_missing_argument(capsys):
    try:
        code = main(["features", "--config", str(PAPER_TOML), "--pose", "-1e9", "0", "0", "0", "0", "0"])
    except SystemExit as exc:
        code = exc.code
    _, err = capsys.readouterr()
    assert code == 2 and "--pose" in err and "expected 6 arguments" not in err


def test_config_check_json_is_json(capsys):
    code, out, _ = run(capsys, "config", "--check", "paper_exp", "--json")
    data = json.loads(out)
    assert code == 0 and data["valid"] is True and "scenario" in data["sections"]


def test_sweep_actions_are_described_and_their_errors_name_the_action(capsys, tmp_path):
    for action in ("run", "show", "plot", "list"):
        with pytest.raises(SystemExit):
            main(["sweep", action, "--help"])
        out, _ = capsys.readouterr()
        assert out.split("\n\n")[1].strip()  # a description under the usage
    code, _, err = run(capsys, "sweep", "plot", str(tmp_path / "nothing"))
    assert code == 2 and err.startswith("bvs sweep plot: error:")


def test_calibration_tolerance_flags_reach_the_certificate_and_are_checked_by_name(capsys):
    code, out, _ = run(capsys, "certify", "paper_exp", "--misalignment", "1", "--centre", "5", "--json")
    robust = json.loads(out)
    assert code == 0 and robust["uncertainty"]["misalignment_deg"] == [1.0, 1.0]
    code, out, _ = run(capsys, "certify", "paper_exp", "--json")
    nominal = json.loads(out)
    assert nominal["uncertainty"]["misalignment_deg"] == [0.0, 0.0] and robust["level"] < nominal["level"]
    for flag, value in (("--misalignment", "46"), ("--focal", "51"), ("--centre", "-1")):
        code, _, err = run(capsys, "certify", "paper_exp", flag, value)
        assert code == 2 and err.startswith(f"bvs certify: error: {flag}:") and err.count("\n") == 1


START_KEYS = {"proved", "reason", "start_pose", "box_mm", "box_deg", "uncertainty", "core_level", "core_radius_mm",
              "core_radius_deg", "ticks_bound", "sets", "proved_share", "method", "seconds"}


@pytest.mark.slow
def test_start_certificate_json_has_every_key_and_exits_0(capsys):
    code, out, _ = run(capsys, "certify", "paper_exp", "--start", "--json")
    data = json.loads(out)
    assert code == 0 and START_KEYS <= set(data) and data["method"] == "verified"
    assert data["proved"] is True and data["reason"] == "" and data["proved_share"] == 1.0
    assert data["start_pose"] == [257.7, -190.3, 406.0, -68.3, 35.3, 166.4]  # [scenario] initial_pose of paper_exp


@pytest.mark.parametrize(("argv", "message"), [
    (["--start", "--box", "-1", "0"], "--box MM: a half-width must be >= 0"),
    (["--start", "--box", "0", "-2"], "--box DEG: a half-width must be >= 0"),
    (["--box", "1", "1"], "go with --start"),
    (["--workers", "2"], "go with --start"),
])
def test_start_certificate_input_is_checked_before_any_work(capsys, argv, message):
    code, _, err = run(capsys, "certify", "paper_exp", *argv)
    assert code == 2 and message in err and err.count("\n") == 1

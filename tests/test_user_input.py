"""Inputs a new user may give end in exit status 2 and one stderr line, never a traceback.

Also the behaviours chosen where an input is legal but used to crash: a control period the
RK4 step does not divide (the step is rounded down to a divisor), an unreachable start (a run
with status ``ik_failed``, exit 0, text and JSON agreeing), and a latency longer than the hold
time (no convergence before the controller has seen a frame).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import PAPER_TOML, REPO
from hypothesis import given
from strategies import finite

from bvs_theory.cli import main
from bvs_theory.config import ConfigError, ControllerConfig, load_config
from bvs_theory.control.dp import joint_damping
from bvs_theory.engine import lifecycle as closedloop
from bvs_theory.engine.batch import simulate

CONFIGS = REPO / "experiments" / "configs"
EXP = CONFIGS / "paper_exp.toml"
POSE = ["300", "-250", "400", "0", "0", "0"]


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code: int, err: str, *fragments: str) -> None:
    assert code == 2
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in err, err


def edited(tmp_path, source, name, *replacements: tuple[str, str]):
    """A copy of a shipped config with text replacements (each must apply)."""
    text = source.read_text()
    for old, new in replacements:
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture
def not_utf8(tmp_path):
    path = tmp_path / "b.toml"
    path.write_bytes(b"\xff")
    return path


@pytest.mark.parametrize("command", [["simulate"], ["features", "--pose", *POSE, "--config"], ["config", "--check"]])
def test_a_config_that_is_not_utf8_is_one_line(capsys, not_utf8, command):
    assert_one_line_error(*run_cli(capsys, *command, not_utf8)[::2], "not a UTF-8 text file")


@pytest.mark.parametrize("command", [["simulate", EXP, "--quiet"], ["prove", "P1"], ["reproduce", "--quiet"],
                                     ["claims"], ["sweep", "run", "gains", "--workers", "0", "--quiet"]])
@pytest.mark.parametrize("where", ["/proc/x", "file"])
def test_an_out_dir_that_cannot_be_written_is_refused_before_any_work(capsys, tmp_path, monkeypatch, command, where):
    target = tmp_path / "existing.txt" if where == "file" else where
    if where == "file":
        target.write_text("keep me")
    # Any work before the check would reach one of these: make them fail loudly.
    monkeypatch.setattr(closedloop, "inverse_kinematics", lambda *a, **k: pytest.fail("work before the --out check"))
    code, _, err = run_cli(capsys, *command, "--out", target)
    assert_one_line_error(code, err, "--out")
    if where == "file":
        assert target.read_text() == "keep me"


@pytest.mark.parametrize("command", [["reproduce", "--sweeps"], ["sweep", "run", "gains", "--out", "x"]])
def test_a_negative_worker_count_is_refused(capsys, command):
    assert_one_line_error(*run_cli(capsys, *command, "--workers", "-1")[::2], "--workers: must be >= 0")


@pytest.mark.parametrize(("extra", "fragment"), [
    (["--margin", "nan"], "--margin: must be finite"),
    (["--margin", "-1"], "--margin must be >= 0"),
    (["--pose", "1e308", "0", "0", "0", "0", "0"], "farther than"),
])
def test_bad_numbers_for_features(capsys, extra, fragment):
    argv = ["features", "--config", PAPER_TOML, *(extra if extra[0] == "--pose" else ["--pose", *POSE, *extra])]
    assert_one_line_error(*run_cli(capsys, *argv)[::2], fragment)


def test_a_pose_far_away_in_a_config_is_refused(capsys, tmp_path):
    path = edited(tmp_path, EXP, "far.toml", ("initial_pose = [257.7,", "initial_pose = [1e308,"))
    assert_one_line_error(*run_cli(capsys, "config", "--check", path)[::2], "[scenario]", "initial_pose")


@pytest.mark.parametrize("command", [["config", "--check"], ["simulate"]])
def test_a_duration_that_is_not_whole_control_periods_is_refused(capsys, tmp_path, command):
    path = edited(tmp_path, EXP, "dur.toml", ("duration_s = 20.0", "duration_s = 20.01"))
    assert_one_line_error(*run_cli(capsys, *command, path)[::2], "[scenario] duration_s", "control periods")


@given(finite(0.5, 2000.0), finite(1e-5, 1e-2))
def test_the_rk4_step_divides_the_control_period_and_never_exceeds_dt(rate_hz, dt_s):
    step = ControllerConfig(rate_hz=rate_hz, dt_s=dt_s).rk4_step_s
    n = (1.0 / rate_hz) / step
    assert abs(n - round(n)) < 1e-9 * n and round(n) >= 1
    assert step <= dt_s * (1 + 1e-12)
    assert round(n) == 1 or (1.0 / rate_hz) / (round(n) - 1) > dt_s  # the largest such step


@pytest.mark.parametrize("rate", ["30", "333"])
def test_torque_level_runs_at_rates_the_step_does_not_divide(capsys, tmp_path, rate):
    """paper_exp at 30 Hz and --rate 333 used to crash after the probing (1 ms does not divide 1/30 s, 1/333 s)."""
    path = edited(tmp_path, EXP, "short.toml", ("duration_s = 20.0", "duration_s = 3.0"))
    code, out, err = run_cli(capsys, "simulate", path, "--level", "torque", "--rate", rate, "--json")
    assert code == 0, err
    summary = json.loads(out)
    assert summary["level"] == "torque"
    if summary["status"] == "timeout":  # the whole duration was simulated, to its last sample
        assert summary["duration_simulated_s"] == pytest.approx(3.0, abs=1e-9)


def test_a_free_floating_robot_is_refused(capsys, tmp_path):
    path = edited(tmp_path, EXP, "anymal.toml", ('model = "denso_vs6556"', 'model = "anymal"'))
    assert_one_line_error(*run_cli(capsys, "simulate", path)[::2], "free-floating base")


def test_torque_kd_is_sized_from_the_arm_and_checked_before_any_work(tmp_path, monkeypatch):
    path = edited(tmp_path, EXP, "ur5.toml", ('model = "denso_vs6556"', 'model = "ur5"'),
                  ('level = "cartesian"', 'level = "torque"\ntorque_kd = [20.0, 20.0]'))
    monkeypatch.setattr(closedloop, "inverse_kinematics", lambda *a, **k: pytest.fail("IK before validation"))
    with pytest.raises(ConfigError, match=r"torque_kd has 2 values, ur5 has 6 joints"):
        simulate(load_config(path))


PUMA = CONFIGS / "paper_exp_puma.toml"  # the 6-joint Puma560 at the Cartesian level


@pytest.mark.parametrize("command", ["config --check", "simulate"])
def test_a_per_joint_key_of_the_wrong_length_is_refused_at_a_level_that_does_not_read_it(
        capsys, tmp_path, monkeypatch, command):
    """torque_kd of 5 values for the 6-joint Puma560 at the Cartesian level is an error,
    in ``bvs config --check`` as in ``bvs simulate``, before any work."""
    path = edited(tmp_path, PUMA, "kd5.toml", ('level = "cartesian"', f'level = "cartesian"\ntorque_kd = {[1.0] * 5}'))
    monkeypatch.setattr(closedloop, "inverse_kinematics", lambda *a, **k: pytest.fail("IK before validation"))
    code, out, err = run_cli(capsys, *command.split(), path)
    assert_one_line_error(code, err, "[controller] torque_kd has 5 values, puma560 has 6 joints")
    assert out == ""


def test_a_per_joint_key_of_the_right_length_is_valid_at_any_level(capsys, tmp_path):
    path = edited(tmp_path, PUMA, "kd6.toml", ('level = "cartesian"', f'level = "cartesian"\ntorque_kd = {[1.0] * 6}'))
    code, out, _ = run_cli(capsys, "config", "--check", path)
    assert code == 0 and "valid" in out
    cfg = load_config(path)
    assert joint_damping(cfg.with_controller(level="torque").controller.torque_kd, 6, "puma560").tolist() == [1.0] * 6
    with pytest.raises(ConfigError, match=r"torque_kd has 7 values, puma560 has 6 joints"):
        cfg.with_controller(torque_kd=[1.0] * 7)  # a changed config is checked against its arm too


def test_the_torque_level_needs_a_kd_for_the_arm_in_config_check(capsys, tmp_path):
    """A 7-joint arm needs torque_kd at the torque level (the default is a 6-joint one): ``bvs config
    --check`` says so; at the Cartesian level the key is not needed."""
    arm = CONFIGS / "arms" / "panda.toml"
    code, out, _ = run_cli(capsys, "config", "--check", arm)
    assert code == 0 and "valid" in out
    text = arm.read_text()
    assert 'level = "cartesian"' in text and "torque_kd" not in text
    path = edited(tmp_path, arm, "panda_torque.toml", ('level = "cartesian"', 'level = "torque"'))
    assert_one_line_error(*run_cli(capsys, "config", "--check", path)[::2],
                          "[controller] torque_kd is required for panda (7 joints)")


def test_an_unreachable_start_is_a_run_with_status_ik_failed_in_text_and_json(capsys, tmp_path):
    path = edited(tmp_path, EXP, "far.toml",
                  ("initial_pose = [257.7, -190.3, 406.0,", "initial_pose = [2000.0, 0.0, 400.0,"))
    code, out, err = run_cli(capsys, "simulate", path, "--quiet")
    assert code == 0 and err == ""
    assert "ik_failed" in out and "n/a" in out and "None" not in out
    code, out, _ = run_cli(capsys, "simulate", path, "--json")
    assert code == 0 and json.loads(out)["status"] == "ik_failed"


def test_no_convergence_before_the_controller_has_a_frame(tmp_path):
    """Start at the goal with 40 frames of latency (1.33 s at 30 Hz) and a 0.1 s hold: the true error is
    inside from t = 0, but the run may only converge once the controller has seen it."""
    path = edited(tmp_path, EXP, "late.toml",
                  ("initial_pose = [257.7, -190.3, 406.0, -68.3, 35.3, 166.4]",
                   "initial_pose = [333.4, -275.7, 408.6, -91.8, 35.5, 175.0]"),
                  ("latency_frames = 1", "latency_frames = 40"), ("[controller]", "[controller]\nhold_s = 0.1"))
    cfg = load_config(path)
    first_frame_s = 40 / cfg.sensing.frame_rate_hz
    for level, rate in (("cartesian", None), ("torque", 1000.0)):
        run_cfg = cfg.with_controller(level=level, **({"rate_hz": rate} if rate else {}))
        res = simulate(run_cfg)
        assert res.status == "converged", res.message
        assert res.time_to_converge_s >= first_frame_s - 1e-9
        assert res.t_s[-1] >= first_frame_s + cfg.controller.hold_s - 1e-9
        assert res.summary()["controller_us_per_step"] is not None


def test_converged_since_counts_from_the_controller_seeing_the_goal():
    t = np.arange(6) * 0.1
    tol = np.ones(5)
    e_true = np.zeros((6, 5))
    e_true[0] = 2.0  # outside at t = 0 only
    assert closedloop.converged_since(t, e_true, 0.3, tol) == pytest.approx(0.3)  # seen at 0.3 s
    assert closedloop.converged_since(t, e_true, 0.1, tol) == pytest.approx(0.1)
    assert closedloop.converged_since(t, e_true, np.nan, tol) is None  # never seen
    e_true[-1] = 2.0  # outside at the end: not converged
    assert closedloop.converged_since(t, e_true, 0.1, tol) is None


def test_pixel_noise_does_not_keep_a_run_at_the_goal_from_converging(tmp_path):
    """With 2 px noise per coordinate the controller's measured error is never all under 1 px, but a
    run held at the goal (true error under tolerance) still converges: noise is not error."""
    path = edited(tmp_path, EXP, "noisy.toml",
                  ("initial_pose = [257.7, -190.3, 406.0, -68.3, 35.3, 166.4]",
                   "initial_pose = [333.4, -275.7, 408.6, -91.8, 35.5, 175.0]"),
                  ("pixel_noise_px = 0.3", "pixel_noise_px = 2.0"), ("[controller]", "[controller]\nhold_s = 0.5"))
    res = simulate(load_config(path).with_controller(method="kp-nominal"))
    measured_inside = np.all(np.abs(res.e_measured) < res.metadata["tolerance"], axis=1)
    assert not measured_inside.any()  # the premise: the controller never measures convergence
    assert res.status == "converged", res.message
    assert np.all(np.abs(res.e[-1]) < res.metadata["tolerance"])

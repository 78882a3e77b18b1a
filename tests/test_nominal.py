"""``kp-nominal``: the calibrated image-Jacobian law on the cameras the user believes."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from conftest import REPO

from bvs_theory.config import ConfigError, parse_config
from bvs_theory.engine.batch import simulate

EXP_TOML = REPO / "experiments" / "configs" / "paper_exp.toml"


def _table(**calibration):
    table = tomllib.loads(EXP_TOML.read_text())
    table["scenario"]["duration_s"] = 2.0
    if calibration:
        table["calibration"] = calibration
    return table


def test_nominal_equals_oracle_when_calibration_is_exact():
    exact = {"camera1": dict(_table()["camera1"]), "camera2": dict(_table()["camera2"])}
    oracle = simulate(parse_config(_table()), method="kp-oracle")
    for table in (_table(), _table(**exact)):  # absent, and given equal to the true cameras
        nominal = simulate(parse_config(table), method="kp-nominal")
        assert nominal.t_s.size == oracle.t_s.size > 10
        np.testing.assert_array_equal(nominal.q, oracle.q)
        np.testing.assert_array_equal(nominal.J_hat, oracle.J_hat)


def test_nominal_differs_when_the_believed_camera_is_wrong():
    believed = {**_table()["camera1"], "position_mm": [680.0, -2000.0, 1020.0], "misalignment_deg": [3.0, 0, 0]}
    cfg = parse_config(_table(camera1=believed))
    nominal, oracle = simulate(cfg, method="kp-nominal"), simulate(cfg, method="kp-oracle")
    n = min(nominal.t_s.size, oracle.t_s.size)
    assert np.max(np.abs(nominal.J_hat[1:n] - oracle.J_hat[1:n])) > 1e-3
    assert np.max(np.abs(nominal.q[:n] - oracle.q[:n])) > 1e-4
    # the true cameras (what is simulated) are unchanged by [calibration]
    assert cfg.rig().camera1.t_wc_m.tolist() == pytest.approx([0.48, -2.0, 1.02])
    assert cfg.believed_rig().camera1.t_wc_m.tolist() == pytest.approx([0.68, -2.0, 1.02])


def test_calibration_errors_name_the_key():
    with pytest.raises(ConfigError, match=r"calibration.camera1.*unknown key 'focal'"):
        parse_config(_table(camera1={"position_mm": [0, 0, 0], "psi_deg": 0.0, "focal": 1.0}))
    with pytest.raises(ConfigError, match=r"\[calibration\] unknown key 'camera3'"):
        parse_config(_table(camera3={}))
    with pytest.raises(ConfigError, match=r"calibration.camera2\] psi_deg is missing"):
        parse_config(_table(camera2={"position_mm": [0, 0, 0]}))

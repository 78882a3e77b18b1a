"""TOML configuration: validation names the bad key; the paper config loads (docs/theory/cameras.md)."""

import math

import numpy as np
import pytest

from bvs_theory.config import ConfigError, load_config, parse_config

BASE = """
[camera]
resolution_px = [1024, 768]
sensor_mm = [4.8, 3.6]
focal_mm = 12.0
[camera1]
position_mm = [480.0, -2000.0, 1020.0]
psi_deg = -20.0
[camera2]
position_mm = [-620.0, -310.0, 2230.0]
psi_deg = 60.0
[markers]
p2_offset_mm = [0.0, 0.0, 80.0]
"""


def write(tmp_path, text):
    path = tmp_path / "c.toml"
    path.write_text(text)
    return path


def test_paper_config_loads(paper_config):
    k = paper_config.camera1.intrinsics()
    assert (k.ax_px, k.ay_px, k.u0_px, k.v0_px) == pytest.approx((2560, 2560, 512, 384))
    rig = paper_config.rig()
    assert np.allclose(rig.camera1.t_wc_m, [0.48, -2.0, 1.02])
    assert math.degrees(math.atan2(rig.camera1.R_wc[2, 2], rig.camera1.R_wc[1, 2])) == pytest.approx(-20)
    assert np.allclose(paper_config.markers.p2_offset_m, [0, 0, 0.08])


def test_camera_section_overrides_defaults(tmp_path):
    cfg = load_config(write(tmp_path, BASE.replace("psi_deg = 60.0", "psi_deg = 60.0\nfocal_mm = 6.0")))
    assert cfg.camera1.focal_mm == 12.0 and cfg.camera2.focal_mm == 6.0


def test_intrinsics_px_alternative(tmp_path):
    text = BASE.replace("sensor_mm = [4.8, 3.6]\nfocal_mm = 12.0", "intrinsics_px = [2000, 2100, 500, 400]")
    k = load_config(write(tmp_path, text)).camera2.intrinsics()
    assert (k.ax_px, k.ay_px, k.u0_px, k.v0_px) == (2000, 2100, 500, 400)


def test_misalignment(tmp_path):
    cfg = load_config(write(tmp_path, BASE.replace("psi_deg = -20.0", "psi_deg = -20.0\nmisalignment_deg = [1, 2, 3]")))
    assert cfg.camera1.misalignment_deg == (1.0, 2.0, 3.0)
    assert not np.allclose(cfg.rig().camera1.R_wc, load_config(write(tmp_path, BASE)).rig().camera1.R_wc)


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("psi_deg = -20.0", "psi_deg = -20.0\nzoom = 2", r"\[camera1\] unknown key 'zoom'"),
        ("focal_mm = 12.0", "focal_mm = 12.0\nfocal_length = 3", r"\[camera\] unknown key 'focal_length'"),
        ("[markers]", "[marker]", r"unknown section \[marker\]"),
        ("psi_deg = -20.0", 'psi_deg = "-20"', r"\[camera1\] psi_deg must be a number"),
        ("psi_deg = 60.0", "psi_deg = true", r"\[camera2\] psi_deg must be a number"),
        ("[1024, 768]", "[1024.5, 768]", r"\[camera\] resolution_px\[0\] must be an integer"),
        ("position_mm = [480.0, -2000.0, 1020.0]", "position_mm = [480.0, -2000.0]",
         r"\[camera1\] position_mm must have 3 values, got 2"),
        ("position_mm = [480.0, -2000.0, 1020.0]", "position_mm = 480.0", r"position_mm must be a list of 3"),
        ("psi_deg = -20.0", "psi_deg = nan", r"\[camera1\] psi_deg must be finite"),
        ("position_mm = [-620.0, -310.0, 2230.0]", "position_mm = [-620.0, inf, 2230.0]",
         r"\[camera2\] position_mm\[1\] must be finite"),
        ("focal_mm = 12.0", "focal_mm = 0.0", r"\[camera\] focal_mm must be > 0"),
        ("sensor_mm = [4.8, 3.6]", "sensor_mm = [4.8, -3.6]", r"\[camera\] sensor_mm\[1\] must be > 0"),
        ("resolution_px = [1024, 768]", "resolution_px = [0, 768]", r"resolution_px\[0\] must be > 0"),
        ("[0.0, 0.0, 80.0]", "[0.0, 0.0, 0.0]", r"\[markers\] p2_offset_mm must not be zero"),
        ("psi_deg = 60.0", "", r"\[camera2\] psi_deg is missing"),
        ("focal_mm = 12.0", "", r"\[camera1\] focal_mm is missing"),
        ("sensor_mm = [4.8, 3.6]", "sensor_mm = [4.8, 3.6]\nintrinsics_px = [1, 1, 0, 0]", r"not both"),
    ],
)
def test_bad_values_name_the_key(tmp_path, old, new, message):
    assert old in BASE
    with pytest.raises(ConfigError, match=message):
        load_config(write(tmp_path, BASE.replace(old, new, 1)))


def test_missing_camera_section(tmp_path):
    text = BASE[: BASE.index("[camera2]")] + BASE[BASE.index("[markers]"):]
    with pytest.raises(ConfigError, match=r"section \[camera2\] is missing"):
        load_config(write(tmp_path, text))


def test_not_toml(tmp_path):
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(write(tmp_path, "[camera\nfocal_mm = 12"))


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "nope.toml")


def test_section_must_be_a_table():
    with pytest.raises(ConfigError, match=r"\[camera1\] must be a table"):
        parse_config({"camera1": 3, "camera2": {}})

"""The figure of the certified region: the CSV is what is plotted, the ratios agree with
:func:`bvs_theory.certificates.contraction.assess` on the same poses, and the level set 1 sits where the certificate's
radii say."""

from __future__ import annotations

import time

import numpy as np
import pytest

from bvs_theory.certificates.contraction import assess, certify
from bvs_theory.config import load_config
from bvs_theory.core.geometry import matrix_to_euler_xyz, pose_mm_deg_to_position_rotation, rotation_from_vector
from bvs_theory.experiments import certified_region as cr
from bvs_theory.experiments.runs import read_csv


@pytest.fixture(scope="module")
def columns():
    return cr.data()


@pytest.fixture(scope="module")
def certs():
    out = {}
    for name, path in cr.SCENARIOS.items():
        cfg = load_config(path)
        out[name] = (cfg, certify(cfg))
    return out


def test_data_is_fast_and_complete(columns):
    start = time.perf_counter()
    again = cr.data()
    assert time.perf_counter() - start < 5.0
    for name in cr.SCENARIOS:
        for key in ("xy", "rot"):
            ratio = columns[f"{name}_{key}_ratio"]
            assert ratio.shape == (cr.GRID * cr.GRID,)
            assert np.array_equal(ratio, again[f"{name}_{key}_ratio"], equal_nan=True)  # seeded: same numbers
            assert np.nanmin(ratio) < 1 < np.nanmax(ratio)  # the level set 1 crosses every panel


def test_ratios_agree_with_assess_on_the_same_poses(columns, certs):
    """Independent path: the grid's poses as (mm, deg) poses through assess's own feature evaluation."""
    rng = np.random.default_rng(7)
    for name, (cfg, cert) in certs.items():
        goal = np.asarray(cfg.scenario.desired_pose)
        p_star, R_star = pose_mm_deg_to_position_rotation(goal)
        x, y = columns[f"{name}_xy_X_mm"], columns[f"{name}_xy_Y_mm"]
        a, b = columns[f"{name}_rot_rotX_deg"], columns[f"{name}_rot_rotZ_deg"]
        for i, j in rng.integers(0, cr.GRID, (6, 2)):
            pose = goal + np.array([x[j], y[i], 0.0, 0.0, 0.0, 0.0])
            value = columns[f"{name}_xy_ratio"][i * cr.GRID + j]
            if np.isfinite(value):
                assert assess(cert, cfg, pose).start_ratio == pytest.approx(value, rel=1e-9, abs=1e-12)
            R = rotation_from_vector(np.radians([a[j], 0.0, b[i]])) @ R_star
            pose = np.concatenate([p_star * 1e3, np.degrees(matrix_to_euler_xyz(R))])
            value = columns[f"{name}_rot_ratio"][i * cr.GRID + j]
            if np.isfinite(value):
                assert assess(cert, cfg, pose).start_ratio == pytest.approx(value, rel=1e-6, abs=1e-9)


def test_level_set_sits_at_the_certified_radii(columns, certs):
    """On the slice's axes through the goal (the middle row and column), every grid point within the
    certificate's per-axis radius is inside (ratio <= 1), and the panel reaches points outside."""
    mid = cr.GRID // 2
    for name, (_, cert) in certs.items():
        for key, xa, ya, rx, ry in (("xy", "X_mm", "Y_mm", cert.radius_mm["X"], cert.radius_mm["Y"]),
                                    ("rot", "rotX_deg", "rotZ_deg", cert.radius_deg["rot X"],
                                     cert.radius_deg["rot Z"])):
            ratio = columns[f"{name}_{key}_ratio"].reshape(cr.GRID, cr.GRID)
            x, y = columns[f"{name}_{key}_{xa}"], columns[f"{name}_{key}_{ya}"]
            assert x[mid] == 0 and y[mid] == 0 and ratio[mid, mid] == 0
            assert np.all(ratio[mid, np.abs(x) <= rx * (1 - 1e-9)] <= 1 + 1e-9)
            assert np.all(ratio[np.abs(y) <= ry * (1 - 1e-9), mid] <= 1 + 1e-9)
            assert np.nanmax(ratio[mid]) > 1 and np.nanmax(ratio[:, mid]) > 1


def test_csv_is_what_is_plotted(tmp_path, columns):
    paths = cr.main(tmp_path)
    assert [p.name for p in paths] == [f"{cr.STEM}.png", f"{cr.STEM}.csv"]
    written = read_csv(tmp_path / f"{cr.STEM}.csv")
    for key, value in columns.items():
        assert np.array_equal(written[key][: value.size], value, equal_nan=True)
    fig = cr.plot(columns)
    meshes = {c.get_gid(): c for ax in fig.axes for c in ax.collections if c.get_gid()}
    assert set(meshes) == {f"{n}_{k}_ratio" for n in cr.SCENARIOS for k in ("xy", "rot")}
    for gid, mesh in meshes.items():
        ratio = columns[gid]
        shown = np.ma.filled(mesh.get_array().astype(float), np.nan).ravel()
        finite = np.isfinite(ratio)
        assert np.array_equal(np.isfinite(shown), finite)
        assert np.allclose(shown[finite], np.maximum(ratio[finite], 0.05), rtol=0, atol=0)

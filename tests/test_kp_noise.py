"""The estimating KP laws under pixel noise: the pairing of feature and odometry changes,
the noise model of a frame difference, the noise-aware tuning against the fixed one."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import REPO
from hypothesis import given
from hypothesis import strategies as st
from scipy.stats import binomtest
from strategies import finite

from bvs_theory.config import ConfigError, parse_config, read_toml
from bvs_theory.control import PairGate, ProbeResult, frame_difference_variance, make_law
from bvs_theory.engine.batch import simulate
from bvs_theory.sweep.spec import draw_values, load_spec, run_config
from bvs_theory.vision.features import feature_error5, features_from_pixels

EXP_TOML = REPO / "experiments" / "configs" / "paper_exp.toml"
SENSING = REPO / "experiments" / "sweeps" / "sensing.toml"


def _exp(*, method: str = "kp-kalman", noise_px: float = 2.0, latency: int = 0, duration_s: float = 3.0,
         **controller) -> object:
    table = read_toml(EXP_TOML)
    table["scenario"]["duration_s"] = duration_s
    table["controller"].update(method=method, **controller)
    table["sensing"].update(pixel_noise_px=noise_px, latency_frames=latency)
    return parse_config(table, source="test")


# --- the noise model --------------------------------------------------------------------------------

def test_frame_difference_variance_against_monte_carlo_of_the_feature_pipeline():
    """Cross-check: the closed form against the variance of the features computed by
    features_from_pixels from noisy pixels of two frames (a segment of 60 px and one of 140 px)."""
    rng = np.random.default_rng(7)
    sigma, n = 1.5, 40_000
    uv = np.zeros((1, 2, 2, 2))
    uv[0, 0, 1] = (60.0 * np.cos(0.3), 60.0 * np.sin(0.3))  # camera 1: p2 60 px from p1
    uv[0, 1, 1] = (-140.0, 10.0)  # camera 2: about 140 px, near the angle cut at 180 deg
    uv += 500.0
    frames = [features_from_pixels(uv + rng.normal(0, sigma, (n, 2, 2, 2)), np.ones((n, 2), bool))[0]
              for _ in range(2)]
    measured = np.var(feature_error5(frames[1], frames[0]), axis=0)
    length = np.linalg.norm(uv[0, :, 1] - uv[0, :, 0], axis=-1)
    assert measured == pytest.approx(frame_difference_variance(sigma, length), rel=0.05)


def test_noise_aware_r_follows_the_assumed_noise(paper_config):
    """Doubling the assumed noise quadruples the noise part of the Kalman filter's r, per feature."""
    probe = ProbeResult(np.ones(5), np.eye(5), np.ones(5), np.array([80.0, 120.0]))
    c = paper_config.controller
    r1, r2 = (make_law("kp-kalman", probe, c, noise_px=s).estimator.r - c.kalman_r for s in (0.8, 1.6))
    assert np.all(r1 > 0)
    assert r2 == pytest.approx(4.0 * r1, rel=1e-12)
    fixed = make_law("kp-kalman", probe, paper_config.with_controller(kp_tuning="fixed").controller, noise_px=1.6)
    assert fixed.estimator.r == c.kalman_r and fixed.gate is None  # the previous tuning stays reachable


def test_no_assumed_noise_gives_the_fixed_law(paper_config):
    probe = ProbeResult(np.ones(5), np.eye(5), np.ones(5))  # no segment measured: not needed without noise
    law = make_law("kp-kalman", probe, paper_config.controller, noise_px=0.0)
    assert law.gate is None and law.estimator.r == paper_config.controller.kalman_r
    with pytest.raises(ValueError, match="segment length"):
        make_law("kp-broyden", probe, paper_config.controller, noise_px=1.0)


def test_assumed_noise_defaults_to_the_sensor_with_rounding_in_quadrature():
    table = read_toml(EXP_TOML)
    table["sensing"].update(pixel_noise_px=0.5, round_to_pixel=True)
    assert parse_config(table).law_noise_px == pytest.approx(math.sqrt(0.25 + 1 / 12), rel=1e-12)
    table["controller"]["assumed_noise_px"] = 2.0  # a sweep can draw the two apart
    assert parse_config(table).law_noise_px == 2.0
    table["controller"]["assumed_noise_px"] = -1.0
    with pytest.raises(ConfigError, match="assumed_noise_px"):
        parse_config(table)
    table["controller"]["assumed_noise_px"] = 1.0
    table["controller"]["kp_tuning"] = "tuned"
    with pytest.raises(ConfigError, match="kp_tuning"):
        parse_config(table)


@given(dr=st.lists(finite(-5, 5), min_size=5, max_size=5), scale=finite(1.0, 10.0),
       var=st.lists(finite(0.0, 10.0), min_size=5, max_size=5))
def test_pair_gate_is_monotone_along_a_move(dr, scale, var):
    """A longer move in the same direction predicts a larger change: a pair the gate lets through
    stays informative when its odometry change is scaled up."""
    gate = PairGate(np.arange(1.0, 26.0).reshape(5, 5) / 10, np.array(var), 3.0)
    if gate.informative(np.array(dr)):
        assert gate.informative(scale * np.array(dr))


# --- the pairing ------------------------------------------------------------------------------------

@pytest.mark.parametrize("latency", [0, 1])
def test_odometry_change_is_the_motion_between_the_capture_times(latency):
    """Every pair's dr is the robot's motion between its two frames' capture times: the true feature
    change equals the true Jacobian times dr to second order (median relative residual ~1e-5 here;
    a frame paired with the next tick's odometry leaves a residual of order one), and each pair of the
    fixed tuning spans exactly one frame period at every latency (no frame reused, none skipped)."""
    r = simulate(_exp(latency=latency, kp_tuning="fixed", duration_s=2.0))
    d = r.metadata["estimator"]
    assert d["pairs"] > 30
    assert d["span_s"] == pytest.approx([1 / 30, 1 / 30], abs=1e-9)
    assert d["pairing_residual"] < 1e-2


# --- the tuned law against the fixed one -----------------------------------------------------------

def _draws(spec, **grid):
    """The draw ids of the first sample of every cell whose grid values include ``grid``."""
    out = []
    for cell in range(spec.n_cells):
        values, _ = draw_values(spec, cell * spec.samples)
        if all(values[k.replace("__", ".")] == v for k, v in grid.items()):
            out.append(cell * spec.samples)
    return out


def _run_id(spec, draw: int, method: str) -> int:
    return (draw * len(spec.methods) + spec.methods.index(method)) * len(spec.levels)


@pytest.mark.slow
def test_noise_aware_kalman_beats_the_fixed_one_on_paired_draws():
    """On 8 seeded draws of the shipped sensing sweep at 2 px and latency 0 (docs/theory/sweeps.md draws), the
    noise-aware Kalman law succeeds more often than the fixed one: an exact one-sided sign test on
    the discordant pairs (McNemar), p < 0.05."""
    spec = load_spec(SENSING)
    (first,) = _draws(spec, sensing__pixel_noise_px=2.0, sensing__latency_frames=0,
                      controller__kp_tuning="noise-aware")
    tuned_only = fixed_only = 0
    for sample in range(8):
        config = run_config(spec, _run_id(spec, first + sample, "kp-kalman"))
        ok = [simulate(config.with_controller(kp_tuning=t)).status == "converged" for t in ("noise-aware", "fixed")]
        tuned_only += ok[0] and not ok[1]
        fixed_only += ok[1] and not ok[0]
    assert binomtest(tuned_only, tuned_only + fixed_only, alternative="greater").pvalue < 0.05


def test_sensing_sweep_pairs_the_tunings():
    """The shipped sensing sweep grids over kp_tuning; a sample is the same draw in every cell (start
    and noise seed), so the tuned and fixed runs of a draw are paired."""
    spec = load_spec(SENSING)
    seen = {}
    for tuning in ("noise-aware", "fixed"):
        (first,) = _draws(spec, sensing__pixel_noise_px=2.0, sensing__latency_frames=0, controller__kp_tuning=tuning)
        config = run_config(spec, _run_id(spec, first + 3, "kp-kalman"))
        assert config.controller.kp_tuning == tuning
        seen[tuning] = (config.scenario.initial_pose, config.sensing.seed)
    assert seen["noise-aware"] == seen["fixed"]


def test_frames_carry_the_measured_pixels():
    """The noise-aware laws read the segment length from the measured pixels (the tracker's output),
    which differ from the truth by the noise."""
    from bvs_theory.vision.sensing import Sensor

    config = _exp(noise_px=1.0)
    sensor = Sensor(config.rig(), config.markers.p2_offset_m, dataclasses.replace(config.sensing, seed=5))
    from bvs_theory.core.geometry import pose_mm_deg_to_position_rotation

    frame = sensor.measure(0.0, *pose_mm_deg_to_position_rotation(config.scenario.desired_pose))
    s, _ = features_from_pixels(frame.uv_px[None], np.ones((1, 2), bool))
    assert s[0] == pytest.approx(frame.s, abs=1e-12)
    assert not np.allclose(frame.uv_px, frame.truth.uv_px[0])


# --- the tunings in the maps and the ledger -------------------------------------------------------

def _tuning_rows(dp_fails_at: float | None) -> list[dict]:
    """Synthetic sensing rows: 2 noise levels x 2 tunings x 30 samples, DP and KP-Kalman; DP fails every
    draw at ``dp_fails_at`` px, the fixed KP-Kalman every draw, the noise-aware one none."""
    rows, run_id = [], 0
    for cell, (noise, tuning) in enumerate([(n, t) for n in (1.0, 3.0) for t in ("noise-aware", "fixed")]):
        for sample in range(30):
            for method in ("dp", "kp-kalman"):
                ok = not ((method == "dp" and noise == dp_fails_at) or (method == "kp-kalman" and tuning == "fixed"))
                rows.append({"run_id": run_id, "draw": cell * 30 + sample, "method": method, "level": "cartesian",
                             "status": "converged" if ok else "timeout", "success": ok,
                             "sensing.pixel_noise_px": noise, "controller.kp_tuning": tuning,
                             "sensing.seed": 1000 + sample})
                run_id += 1
    return rows


def test_split_tunings_pairs_the_fixed_law_with_dp_on_the_same_draw():
    import pandas as pd

    from bvs_theory.sweep.maps import paired_outcomes, split_tunings

    table = split_tunings(pd.DataFrame(_tuning_rows(None)))
    assert sorted(table["method"].unique()) == ["dp", "kp-kalman", "kp-kalman (fixed)"]
    assert (table["method"] == "dp").sum() == 60  # DP's rows of the fixed cells repeat its runs: dropped
    fixed = table[table["method"] == "kp-kalman (fixed)"]
    assert set(fixed["draw"]) <= set(table.loc[table["method"] == "dp", "draw"])
    paired = paired_outcomes(table).set_index("other")
    assert paired.loc["kp-kalman (fixed)", "draws"] == 60 and paired.loc["kp-kalman (fixed)", "reference_only"] == 60


def test_dp_vs_kp_condition_is_the_noise_where_dp_falls_below_the_tuned_kp():
    from bvs_theory.experiments.claims import _noise_rates, _split_tunings

    text, worse_from = _noise_rates(_split_tunings(_tuning_rows(3.0)))
    assert worse_from == 3.0 and "3 px: kp-kalman 30/30" in text
    assert _noise_rates(_split_tunings(_tuning_rows(None)))[1] is None  # DP as good as the tuned KP everywhere

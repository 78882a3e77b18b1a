"""The camera part of a lockstep batch (bvs_theory.engine.batch) against the serial sensing:
the batched measurement (:func:`bvs_theory.vision.sensing.measured_features`) against each run's own
Sensor and the noise model written out by hand, row selection of a RigStack, and the batch's
vectorised convergence rule (``closedloop.Trackers``) against the rule written out for one run."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import misaligned_rig
from test_batch import TORQUE, _bench_speed, _scenario, _sensing, assert_same_run

from bvs_theory.config import SensingConfig
from bvs_theory.engine.batch import simulate, simulate_batch
from bvs_theory.engine.lifecycle import Trackers
from bvs_theory.vision.camera import RigStack
from bvs_theory.vision.features import FeatureResult, features, features_from_pixels
from bvs_theory.vision.sensing import Sensor, measured_features

#: One sensor per way of measuring: noise + rounding + latency, noise at another frame rate,
#: rounding alone, an ideal camera with latency, and a second sensor with the first one's seed
#: (its own generator: the same draws as the first, never shared with it).
SENSING = (SensingConfig(frame_rate_hz=50.0, latency_frames=2, pixel_noise_px=0.8, round_to_pixel=True, seed=1),
           SensingConfig(frame_rate_hz=100.0, latency_frames=1, pixel_noise_px=0.5, seed=2),
           SensingConfig(frame_rate_hz=30.0, round_to_pixel=True, seed=3),
           SensingConfig(frame_rate_hz=50.0, latency_frames=3, seed=4),
           SensingConfig(frame_rate_hz=50.0, latency_frames=1, pixel_noise_px=2.0, round_to_pixel=True, seed=1))
FIELDS = [f.name for f in dataclasses.fields(FeatureResult)]


class ReferenceTracker:
    """The convergence rule of one run, written out with scalars: the
    hold starts no earlier than the first time the controller's latest frame was taken under tolerance."""

    def __init__(self, tolerance: np.ndarray, hold_s: float) -> None:
        self.tolerance, self.hold_s = tolerance, hold_s
        self.since: float | None = None
        self.seen_s = math.nan

    def update(self, t: float, e: np.ndarray, e_seen: np.ndarray | None) -> bool:
        if math.isnan(self.seen_s) and e_seen is not None and np.all(np.abs(e_seen) < self.tolerance):
            self.seen_s = t
            self.since = None
        inside = bool(np.all(np.abs(e) < self.tolerance))
        if not inside:
            self.since = None
        elif self.since is None:
            self.since = t
        return t >= self.seen_s and inside and t - self.since >= self.hold_s - 1e-12


def stacked(results: list[FeatureResult]) -> FeatureResult:
    """One FeatureResult whose row i is ``results[i]`` (each of one pose)."""
    return FeatureResult(*(np.concatenate([getattr(r, name) for r in results]) for name in FIELDS))


def measured_by_hand(rng: np.random.Generator, config: SensingConfig, truth: FeatureResult) -> np.ndarray:
    """The sensing module's noise model, step by step (one pose): the true pixels plus Gaussian noise of
    pixel_noise_px drawn with the pixels' shape (1, 2, 2, 2), rounded if asked, then the features."""
    uv = truth.uv_px.copy()
    if config.pixel_noise_px > 0:
        uv = uv + rng.normal(0.0, config.pixel_noise_px, uv.shape)
    if config.round_to_pixel:
        uv = np.round(uv)
    return features_from_pixels(uv, truth.in_front)[0][0]


def assert_same_frame(a, b) -> None:
    assert (a.t_s, a.valid) == (b.t_s, b.valid)
    for name in ("s", "pose_p_m", "pose_R"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(a.truth, name), getattr(b.truth, name), err_msg=name)


def test_batched_measurement_gives_each_sensor_its_serial_frames(paper_rig):
    """Sensors driven as the batch drives them (the true features of the runs due a frame stacked, one
    measured_features call for them, capture with the result; deliver alone on the other ticks) take and
    deliver the very frames of twin sensors (same configs and seeds) driven as the serial loop drives
    them (capture at every tick), and their measured features are the noise model's by hand. Ticks at
    200 Hz over 0.3 s: the frame rates make the set of sensors due a frame change from tick to tick."""
    rng = np.random.default_rng(7)
    n = len(SENSING)
    offsets = rng.uniform([-0.02, -0.02, 0.06], [0.02, 0.02, 0.1], (n, 3))
    batch = [Sensor(paper_rig, offsets[i], cfg) for i, cfg in enumerate(SENSING)]
    serial = [Sensor(paper_rig, offsets[i], cfg) for i, cfg in enumerate(SENSING)]
    by_hand = [np.random.default_rng(cfg.seed) for cfg in SENSING]
    noisy_frames = 0
    for k in range(60):
        t = k * 0.005
        p = np.array([0.45, -0.3, 0.35]) + rng.uniform(-0.02, 0.02, (n, 3))
        R = np.broadcast_to(np.eye(3), (n, 3, 3))
        due = [i for i in range(n) if batch[i].due(t)]
        truth = [features(paper_rig, p[i], R[i], offsets[i]) for i in due]
        s, valid, _ = measured_features([batch[i] for i in due], stacked(truth)) if due else (None, None, None)
        for j, i in enumerate(due):
            taken = batch[i].capture(t, p[i], R[i], truth=truth[j], measured=(s[j], bool(valid[j])))
            assert_same_frame(taken, serial[i].capture(t, p[i], R[i]))
            np.testing.assert_array_equal(taken.s, measured_by_hand(by_hand[i], SENSING[i], truth[j]))
            noisy_frames += not np.array_equal(taken.s, truth[j].s[0])
        for i in set(range(n)) - set(due):
            batch[i].deliver(t)
            assert serial[i].capture(t, p[i], R[i]) is None
        for a, b in zip(batch, serial, strict=True):
            assert (a.latest is None) == (b.latest is None)
            if a.latest is not None:
                assert_same_frame(a.latest, b.latest)
    assert all(b.latest is not None for b in batch) and noisy_frames > 30  # the latency and the noise were met


@settings(max_examples=20, deadline=None)
@given(st.lists(misaligned_rig(), min_size=3, max_size=5), st.data())
def test_rows_taken_from_a_rig_stack_are_a_stack_of_those_rigs(rigs, data):
    index = np.array(data.draw(st.lists(st.integers(0, len(rigs) - 1), min_size=1, max_size=6)))
    rng = np.random.default_rng(index.size)
    p = rng.uniform([-0.2, -0.8, 0.0], [0.8, 0.2, 0.8], (index.size, 3))
    R = np.broadcast_to(np.eye(3), (index.size, 3, 3))
    offsets = rng.uniform(-0.1, 0.1, (index.size, 3))
    taken = features(RigStack(tuple(rigs)).take(index), p, R, offsets, margin_px=5.0)
    built = features(RigStack(tuple(rigs[i] for i in index)), p, R, offsets, margin_px=5.0)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(taken, name), getattr(built, name), err_msg=name)


@settings(max_examples=50, deadline=None)
@given(st.integers(2, 5), st.integers(0, 2**32 - 1))
def test_batch_trackers_follow_the_serial_trackers_rule(n, seed):
    """Random true and seen errors around the tolerance (some NaN, some runs without a frame yet), a random
    subset of runs judged at each 20 ms frame: the batch's trackers agree with one ReferenceTracker per run on
    every verdict, on when the controller first saw the goal and on when the hold started."""
    rng = np.random.default_rng(seed)
    tolerance = rng.uniform(0.5, 2.0, (n, 5))
    hold_s = rng.choice([0.0, 0.04, 0.1], n)
    serial = [ReferenceTracker(tolerance[i], float(hold_s[i])) for i in range(n)]
    batch = Trackers(tolerance, hold_s)
    first_frame = rng.integers(0, 10, n)
    converged = np.zeros(n, dtype=bool)
    for k in range(70):
        t = k * 0.02
        settle = k >= 60  # the last 10 frames: every run judged, inside the tolerance, so each converges
        runs = np.arange(n) if settle else np.flatnonzero(rng.random(n) < 0.7)
        # mostly inside, near, or outside the tolerance
        scale = np.full((n, 1), 0.3) if settle else rng.choice([0.3, 0.9, 1.5], (runs.size, 1))
        e = tolerance[runs] * scale * rng.uniform(-1.1, 1.1, (runs.size, 5))
        seen_scale = np.full((n, 1), 0.3) if settle else rng.choice([0.3, 1.5], (runs.size, 1))
        e_seen = tolerance[runs] * seen_scale * rng.uniform(-1, 1, (runs.size, 5))
        if not settle:
            e[rng.random(e.shape) < 0.02] = np.nan
        e_seen[k < first_frame[runs]] = np.nan  # the controller has no frame yet
        got = batch.update(runs, t, e, e_seen)
        for j, r in enumerate(runs):
            seen = None if k < first_frame[r] else e_seen[j]
            assert got[j] == serial[r].update(t, e[j], seen), (k, r)
            converged[r] |= bool(got[j])
        for r in range(n):
            assert np.array_equal(batch.seen_s[r], serial[r].seen_s, equal_nan=True)
            assert np.array_equal(batch.since[r], np.nan if serial[r].since is None else serial[r].since,
                                  equal_nan=True)
    assert converged.all()  # the rule was exercised up to convergence in every run


def test_a_noisy_batch_at_the_goal_converges_as_its_serial_runs():
    """Two torque-level runs held at the goal with 2 px noise and latency 1 and 3 frames: the controllers
    never measure an error all under the 1 px tolerance, yet the runs converge (the tracker judges the
    seen frames' true error, not their measurement), in the batch exactly as in serial."""
    exp = _bench_speed().puma_experiment()
    configs = [_sensing(_scenario(exp.with_controller(**TORQUE, hold_s=0.1), initial_pose=exp.scenario.desired_pose,
                                  duration_s=0.6), pixel_noise_px=2.0, latency_frames=latency, seed=seed)
               for latency, seed in ((1, 5), (3, 6))]
    serial = [simulate(cfg) for cfg in configs]
    for res in serial:
        assert res.status == "converged", res.message
        assert not np.all(np.abs(res.e_measured) < res.metadata["tolerance"], axis=1).any()  # the premise
    for a, b in zip(simulate_batch(configs), serial, strict=True):
        assert_same_run(a, b)


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.01, 5.0), st.lists(st.sampled_from([(1, 2, 2, 2), (3,), (700,)]),
                                                                  min_size=1, max_size=200))
def test_pixel_noise_is_numpys_normal_call_after_call(seed, sigma, shapes):
    """A sensor hands out its noise from standard normals drawn ahead in blocks: the same numbers, bit
    for bit, as ``Generator.normal(0, sigma, shape)`` called with each shape in turn (blocks crossed,
    a draw larger than a block)."""
    sensor = Sensor(None, np.zeros(3), dataclasses.replace(SensingConfig(), pixel_noise_px=sigma, seed=seed))
    reference = np.random.default_rng(seed)
    for shape in shapes:
        np.testing.assert_array_equal(sensor.pixel_noise(shape), reference.normal(0.0, sigma, shape))

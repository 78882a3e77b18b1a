"""Camera sensing for the closed loop: frame rate, latency, pixel noise, rounding.

Frames are taken at ``t_k = k / frame_rate_hz``. The simulator calls
:meth:`Sensor.capture` at its control ticks; a frame is taken at the first tick at or
after each ``t_k`` (exact when the control rate is a multiple of the frame rate).
A frame becomes available ``latency_frames`` frame periods after it was taken.
Measured pixels are the true pixels of both markers plus Gaussian noise of standard
deviation ``pixel_noise_px`` per coordinate (seeded), optionally rounded to whole
pixels; the features are then computed from the measured pixels, as a real tracker
would. Each frame also records the robot's own pose at capture time (its odometry),
which the Jacobian estimators pair with feature changes.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from bvs_theory.vision.camera import Rig
from bvs_theory.vision.features import FeatureResult, features, features_from_pixels

__all__ = ["SensingSettings", "Frame", "Sensor", "measured_features"]


class SensingSettings(Protocol):
    """The ``[sensing]`` keys a sensor reads (:class:`bvs_theory.config.SensingConfig`)."""

    frame_rate_hz: float
    latency_frames: int
    pixel_noise_px: float
    round_to_pixel: bool
    seed: int

#: Tolerance of the frame and delivery times, s (ticks are float multiples of the control period).
_EPS_S = 1e-12
#: Standard normals a sensor draws at once for its pixel noise (64 frames of 2 cameras x 2 markers x (u, v)).
_NORMALS_BLOCK = 512


@dataclass(frozen=True, eq=False)
class Frame:
    """One measurement of both cameras.

    Attributes
    ----------
    t_s : float
        Capture time, s.
    s : ndarray, shape (6,)
        Measured ``(u1, v1, th1, u2, v2, th2)`` (px, deg); NaN where undefined.
    valid : bool
        Both markers visible in both images and no degenerate segment (true geometry).
    pose_p_m : ndarray, shape (3,)
        The robot's own (odometry) tool position at capture, m.
    pose_R : ndarray, shape (3, 3)
        The robot's own (reported) tool orientation at capture.
    truth : FeatureResult
        The noise-free features at capture (for analysis only; controllers must not use it): row
        ``truth_row`` of it (a batch's frames share the result of all its runs).
    uv_px : ndarray, shape (2, 2, 2), or None
        The measured pixels ``[camera, point (p1, p2), (u, v)]`` the features were computed from
        (what a tracker reports); None when the frame was measured by a batch, which keeps only ``s``.
    truth_row : int
        This frame's row of ``truth``.
    """

    t_s: float
    s: NDArray[np.float64]
    valid: bool
    pose_p_m: NDArray[np.float64]
    pose_R: NDArray[np.float64]
    truth: FeatureResult
    uv_px: NDArray[np.float64] | None = None
    truth_row: int = 0

    @property
    def true_s(self) -> NDArray[np.float64]:
        """The noise-free features at capture (6,) (px, deg)."""
        return self.truth.s[self.truth_row]

    def true_events(self) -> list[dict[str, object]]:
        """:meth:`FeatureResult.events` of the pose at capture (why a feature was lost)."""
        return self.truth.events(self.truth_row)


class Sensor:
    """The two cameras as a sampled, delayed, noisy sensor (one per simulation run)."""

    def __init__(self, rig: Rig, p2_offset_m: NDArray[np.float64], config: SensingSettings) -> None:
        self.rig = rig
        self.p2_offset_m = np.asarray(p2_offset_m, dtype=float)
        self.config = config
        self._rng = np.random.default_rng(config.seed)
        self._normals, self._next_normal = np.zeros(0), 0  # standard normals drawn ahead (pixel_noise)
        self._period = 1.0 / config.frame_rate_hz
        self._delay = config.latency_frames * self._period
        self._next_frame = 0
        self._pending: deque[Frame] = deque()
        self._latest: Frame | None = None
        #: Time of the next frame, s (``k / frame_rate_hz``).
        self.next_frame_s = 0.0
        #: Time at which the oldest queued frame becomes available, s (inf: none queued).
        self.next_delivery_s = math.inf
        #: No frame is due and none arrives before this time, s: hot loops call :meth:`capture`
        #: (or :meth:`deliver`) only from then on (it is a little early, never late).
        self.wake_s = -2 * _EPS_S

    def pixel_noise(self, shape: tuple[int, ...]) -> NDArray[np.float64]:
        """Gaussian noise of standard deviation ``pixel_noise_px`` (px), drawn from the sensor's generator.

        The standard normals are drawn in blocks and handed out in order: the same numbers, bit for bit,
        as ``normal(0, sigma, shape)`` call after call (``sigma * z``), for a fraction of the calls.
        """
        size = math.prod(shape)
        if self._next_normal + size > self._normals.size:
            rest = self._normals[self._next_normal:]
            self._normals = np.concatenate([rest, self._rng.standard_normal(max(_NORMALS_BLOCK, size))])
            self._next_normal = 0
        z = self._normals[self._next_normal:self._next_normal + size]
        self._next_normal += size
        return self.config.pixel_noise_px * z.reshape(shape)

    def measure(self, t_s: float, p_m: NDArray, R: NDArray, R_reported: NDArray | None = None, *,
                truth: FeatureResult | None = None, truth_row: int = 0,
                measured: tuple[NDArray[np.float64], bool] | None = None) -> Frame:
        """Take one frame now (noise drawn from the sensor's generator), without queueing it.

        ``R_reported`` is the orientation the robot reports (its setpoint) if it differs from
        the true ``R`` by a rotation about the marker line (``execution = "line"``). ``truth``:
        the noise-free features of this pose (row ``truth_row``), if the caller computed them already
        (a batch computes those of all its runs at once). ``measured``: this frame's measured
        features ``s`` (6,) and its validity, as :func:`measured_features` gives them of
        ``truth`` (a batch measures all its runs at once; the noise is then already drawn).
        """
        if truth is None:
            truth, truth_row = features(self.rig, p_m, R, self.p2_offset_m), 0
        uv = None
        if measured is None:
            s, valid, uv_all = measured_features([self], truth.take(truth_row) if truth_row else truth)
            measured, uv = (s[0], bool(valid[0])), uv_all[0]
        R_odo = R if R_reported is None else R_reported
        return Frame(t_s, measured[0], measured[1], np.array(p_m, dtype=float), np.array(R_odo, dtype=float), truth,
                     uv, truth_row)

    def due(self, t_s: float) -> bool:
        """Whether a frame is to be taken at time ``t_s`` (s)."""
        return t_s >= self.next_frame_s - _EPS_S

    def deliver(self, t_s: float) -> None:
        """Make the frames whose latency has elapsed at ``t_s`` available as :attr:`latest`."""
        while self.next_delivery_s <= t_s + _EPS_S:
            self._latest = self._pending.popleft()
            self.next_delivery_s = self._pending[0].t_s + self._delay if self._pending else math.inf
        self.wake_s = min(self.next_frame_s, self.next_delivery_s) - 2 * _EPS_S

    def capture(self, t_s: float, p_m: NDArray, R: NDArray, R_reported: NDArray | None = None, *,
                truth: FeatureResult | None = None, truth_row: int = 0,
                measured: tuple[NDArray[np.float64], bool] | None = None) -> Frame | None:
        """Called at a control tick with the true tool pose; takes a frame when one is due.

        Returns the frame taken now (or None), so that the simulator can check visibility.
        Callers that need to save the pose computation can call :meth:`due` first and
        :meth:`deliver` alone on ticks without a frame (or nothing before :attr:`wake_s`).
        ``truth``, ``truth_row``, ``measured``: as in :meth:`measure`.
        """
        taken = None
        if self.due(t_s):
            taken = self.measure(t_s, p_m, R, R_reported, truth=truth, truth_row=truth_row, measured=measured)
            self._pending.append(taken)
            if len(self._pending) == 1:
                self.next_delivery_s = taken.t_s + self._delay
            self._next_frame = math.floor(t_s / self._period + 1e-9) + 1
            self.next_frame_s = self._next_frame * self._period
        self.deliver(t_s)
        return taken

    @property
    def latest(self) -> Frame | None:
        """The newest frame available to the controller (None before the first one arrives)."""
        return self._latest


def measured_features(sensors: Sequence[Sensor], truth: FeatureResult
                      ) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.float64]]:
    """What N sensors measure of their true features (a frame of each): ``s``, validity and pixels.

    Row i is sensor i's measurement of ``truth`` row i: the features of the true pixels plus
    its :meth:`Sensor.pixel_noise` (if ``pixel_noise_px`` > 0; drawn with the shape of one
    pose's pixels, (1, 2, 2, 2)), rounded to whole pixels if ``round_to_pixel``. A frame is
    valid when the truth is (both markers visible in both images, no degenerate segment) and
    the measured segments are not degenerate either. The serial :meth:`Sensor.measure` is this
    function for one sensor; a batch calls it for all its runs due a frame (the noise of each
    run from its own generator, one :func:`~bvs_theory.vision.features.features_from_pixels` call).

    Parameters
    ----------
    sensors : sequence of N Sensor
    truth : FeatureResult
        The noise-free features, one row per sensor.

    Returns
    -------
    s : ndarray, shape (N, 6)
        Measured ``(u1, v1, th1, u2, v2, th2)`` (px, deg); NaN where undefined.
    valid : ndarray of bool, shape (N,)
    uv_px : ndarray, shape (N, 2, 2, 2)
        The measured pixels (``truth.uv_px`` itself for ideal cameras: do not write to it).
    """
    noisy = [i for i, sensor in enumerate(sensors) if sensor.config.pixel_noise_px > 0]
    rounded = [i for i, sensor in enumerate(sensors) if sensor.config.round_to_pixel]
    if not (noisy or rounded):  # ideal cameras measure the truth
        return truth.s, truth.valid, truth.uv_px
    uv = truth.uv_px.copy()
    if noisy:
        one = (1, *uv.shape[1:])
        noise = [sensors[i].pixel_noise(one) for i in noisy]
        uv[_rows(noisy, len(sensors))] += noise[0] if len(noise) == 1 else np.concatenate(noise)
    if rounded:
        rows = _rows(rounded, len(sensors))
        uv[rows] = np.round(uv[rows])
    s, degenerate = features_from_pixels(uv, truth.in_front)
    return s, truth.valid & ~(degenerate[:, 0] | degenerate[:, 1]), uv


def _rows(index: list[int], n: int) -> list[int] | slice:
    """The rows ``index`` of an array of ``n`` as an indexer: all of them as a slice (a view, no
    gather and scatter; a serial sensor and a batch whose cameras all add noise take this path)."""
    return slice(None) if len(index) == n else index

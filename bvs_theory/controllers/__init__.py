"""Servo laws: the paper's decoupled controller ("DP") and image-Jacobian baselines ("KP").

Every law sees only what an uncalibrated system sees: the measured features (a
:class:`~bvs_theory.sensing.Frame`), the desired features and the robot's own
odometry; only ``kp-oracle`` (the true cameras: the calibrated reference) and ``kp-nominal``
(the cameras the user believes, ``[calibration]``: the classical calibrated law) read a camera model.
Units: feature errors ``e = (u1, u2, v1, th1, th2)`` in (px, px, px, deg, deg);
Cartesian increments ``dx = (X, Y, Z, rot X, rot Z)`` in (mm, mm, mm, deg, deg),
rotations about the world axes at the tool point.
"""

from __future__ import annotations

import numpy as np

from .base import CartesianLaw, ProbeResult, frame_increment, saturate
from .dp import DecoupledLaw, dp_torque, dp_torque_from_wrench, dp_wrench
from .kp import BroydenLaw, KalmanLaw, OracleLaw, PairGate, frame_difference_variance

__all__ = [
    "CartesianLaw",
    "ProbeResult",
    "frame_increment",
    "saturate",
    "DecoupledLaw",
    "dp_torque",
    "dp_torque_from_wrench",
    "dp_wrench",
    "KalmanLaw",
    "BroydenLaw",
    "OracleLaw",
    "PairGate",
    "frame_difference_variance",
    "make_law",
]


def make_law(method: str, probe: ProbeResult, controller_config, *, rig=None, p2_offset_m=None,
             believed_rig=None, noise_px: float = 0.0) -> CartesianLaw:
    """The Cartesian-level law named ``method`` (``dp``, ``kp-kalman``, ``kp-broyden``, ``kp-oracle``,
    ``kp-nominal``).

    ``rig`` is the true camera rig (kp-oracle); ``believed_rig`` the calibrated one (kp-nominal:
    the classical calibrated image-Jacobian law, the same formula on the cameras the user believes).
    ``noise_px``: the pixel noise the noise-aware estimating laws assume
    (:attr:`bvs_theory.config.Config.law_noise_px`); the fixed tuning ignores it.
    """
    c = controller_config
    if method == "dp":
        return DecoupledLaw(probe.signs, c.gain_per_s)
    if method in ("kp-kalman", "kp-broyden"):
        gate, var = None, np.zeros(5)
        if c.kp_tuning == "noise-aware" and noise_px > 0:  # no noise assumed: the fixed law exactly
            var = frame_difference_variance(noise_px, probe.segment_px)
            gate = PairGate(np.asarray(probe.J0, dtype=float), var, c.estimator_snr)
        if method == "kp-kalman":
            return KalmanLaw(probe.J0, c.kp_lambda_per_s, c.damping, p0=c.kalman_p0, q=c.kalman_q,
                             r=c.kalman_r + var if gate is not None else c.kalman_r,
                             min_step=c.estimator_min_step, gate=gate)
        return BroydenLaw(probe.J0, c.kp_lambda_per_s, c.damping, alpha=c.broyden_alpha,
                          min_step=c.estimator_min_step, gate=gate)
    if method == "kp-oracle":
        if rig is None or p2_offset_m is None:
            raise ValueError("kp-oracle needs the true camera rig and marker offset")
        return OracleLaw(rig, p2_offset_m, c.kp_lambda_per_s, c.damping)
    if method == "kp-nominal":
        if believed_rig is None or p2_offset_m is None:
            raise ValueError("kp-nominal needs the calibrated (believed) camera rig and marker offset")
        return OracleLaw(believed_rig, p2_offset_m, c.kp_lambda_per_s, c.damping)
    raise ValueError(f"unknown method {method!r}; choose dp, kp-kalman, kp-broyden, kp-oracle or kp-nominal")

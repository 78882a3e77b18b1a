"""Servo laws: the paper's decoupled controller ("DP") and image-Jacobian baselines ("KP").

Every law sees only what an uncalibrated system sees: the measured features (a
:class:`~bvs_theory.vision.sensing.Frame`), the desired features and the robot's own
odometry; only ``kp-oracle`` (the true cameras: the calibrated reference) and ``kp-nominal``
(the cameras the user believes, ``[calibration]``: the classical calibrated law) read a camera model.
Units: feature errors ``e = (u1, u2, v1, th1, th2)`` in (px, px, px, deg, deg);
Cartesian increments ``dx = (X, Y, Z, rot X, rot Z)`` in (mm, mm, mm, deg, deg),
rotations about the world axes at the tool point.
"""

from __future__ import annotations

from bvs_theory.control.base import CartesianLaw, ProbeResult, frame_increment, saturate
from bvs_theory.control.dp import DecoupledLaw, dp_torque, dp_torque_from_wrench, dp_wrench
from bvs_theory.control.kp import BroydenLaw, KalmanLaw, OracleLaw, PairGate, frame_difference_variance
from bvs_theory.control.methods import make_law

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

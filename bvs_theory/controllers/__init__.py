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

from typing import TYPE_CHECKING, Any

from ..methods import method as lookup_method
from .base import CartesianLaw, ProbeResult, frame_increment, saturate
from .dp import DecoupledLaw, dp_torque, dp_torque_from_wrench, dp_wrench
from .kp import BroydenLaw, KalmanLaw, OracleLaw, PairGate, frame_difference_variance

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from ..camera import Rig
    from ..config import ControllerConfig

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


def make_law(method: str, probe: ProbeResult, controller_config: ControllerConfig, *, rig: Rig | None = None,
             p2_offset_m: NDArray[Any] | None = None, believed_rig: Rig | None = None,
             noise_px: float = 0.0) -> CartesianLaw:
    """The Cartesian-level law of the registered method ``method`` (:data:`bvs_theory.methods.METHODS`:
    ``dp``, ``kp-kalman``, ``kp-broyden``, ``kp-oracle``, ``kp-nominal`` and any registered later).

    Parameters
    ----------
    method : str
        A registered method's name.
    probe : ProbeResult
        The start-up probing's result.
    controller_config : ControllerConfig
        ``[controller]``.
    rig : Rig, optional
        The true camera rig (kp-oracle).
    p2_offset_m : (3,) array, optional
        Marker p2 in the tool frame, m (kp-oracle, kp-nominal).
    believed_rig : Rig, optional
        The calibrated rig (kp-nominal: the classical calibrated image-Jacobian law, the same
        formula on the cameras the user believes).
    noise_px : float
        The pixel noise the noise-aware estimating laws assume
        (:attr:`bvs_theory.config.Config.law_noise_px`); the fixed tuning ignores it.

    Raises
    ------
    bvs_theory.methods.UnknownMethodError
        ``method`` is not registered (a ValueError listing the registered names).
    """
    return lookup_method(method).law(probe, controller_config, rig=rig, p2_offset_m=p2_offset_m,
                                     believed_rig=believed_rig, noise_px=noise_px)

"""Aiming a camera of the bi-axial rig at a target (docs/theory/cameras.md).

Camera 1's optical axis stays in the plane x = x1 (its x axis is world x), camera 2's in y = y2;
aiming sets the in-plane coordinate of the centre and the tilt psi. Used by the sweeps' ``aim``
distribution and by the rig designer.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["aim_camera"]


def aim_camera(camera: str, target_mm: Sequence[float], position_mm: Sequence[float]) -> tuple[list[float], float]:
    """Place a camera of the bi-axial rig so that its optical axis passes through a target (docs/theory/cameras.md).

    Parameters
    ----------
    camera : {"camera1", "camera2"}
    target_mm : sequence of 3 floats
        The target P in the world frame, mm.
    position_mm : sequence of 3 floats
        A centre whose two coordinates off the aim plane are kept (y, z for camera 1; x, z for
        camera 2), mm.

    Returns
    -------
    position_mm : list of 3 floats
        The centre with its in-plane coordinate set to the target's (``x1 = P_x``, ``y2 = P_y``), mm.
    psi_deg : float
        ``psi1 = atan2(P_z - z1, P_y - y1)`` or ``psi2 = atan2(-(P_z - z2), P_x - x2)``, deg.
    """
    P, t = [float(v) for v in target_mm], [float(v) for v in position_mm]
    if camera == "camera1":
        t[0] = P[0]
        psi = math.atan2(P[2] - t[2], P[1] - t[1])
    elif camera == "camera2":
        t[1] = P[1]
        psi = math.atan2(-(P[2] - t[2]), P[0] - t[0])
    else:
        raise ValueError(f"camera must be camera1 or camera2, got {camera!r}")
    return t, math.degrees(psi)

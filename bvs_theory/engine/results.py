"""Results of a closed-loop run: a frozen dataclass that saves to ``.npz`` + ``.json``.

The ``.npz`` holds the time series; the ``.json`` beside it holds the status, the
summary numbers, the configuration (as parsed TOML), the method and level, and the
``bvs_theory`` version that produced it, so every figure's data can be traced back.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bvs_theory.core.geometry import direction_error_rad, pose_mm_deg_to_position_rotation, rotation_error_rad
from bvs_theory.core.version import provenance

__all__ = ["STATUSES", "PAPER_BOUNDS", "SimResult", "Status", "to_jsonable"]

#: The paper's headline accuracy bounds (docs/theory/scenarios.md, docs/theory/sweeps.md): each controlled image
#: error ``|e| <= 1`` px or
#: 1 deg, position error < 1 mm per axis, line-direction error < 1 deg (the table's verdict and a
#: sweep's ``success`` both judge by these).
PAPER_BOUNDS = {"image_px": 1.0, "image_deg": 1.0, "position_mm": 1.0, "line_direction_deg": 1.0}


class Status(StrEnum):
    """How a run ended: one typed set (plain strings in CSV and JSON)."""

    CONVERGED = "converged"  #: every error under tolerance for the hold time
    FEATURE_LOST = "feature_lost"  #: a marker left an image or the line degenerated
    IK_FAILED = "ik_failed"  #: the start, or a Cartesian command, could not be solved by the arm
    JOINT_LIMIT = "joint_limit"  #: a command or the dynamics left the joint limits
    DIVERGED = "diverged"  #: the dynamics blew up (non-finite or runaway state)
    TIMEOUT = "timeout"  #: not converged within the scenario's duration


#: Every status a run can end with.
STATUSES = tuple(str(s) for s in Status)

_ARRAYS = ("t_s", "q", "dq", "tau_Nm", "pose_mm_deg", "s_true", "s_measured", "e", "e_measured", "dx_cmd",
           "V", "vdot_measured", "vdot_paper", "vdot_theory", "controller_us", "J_hat", "s_star", "desired_pose_mm_deg",
           "signs", "J0")


def to_jsonable(value: Any) -> Any:
    """Replace NaN/inf by None and NumPy types by Python ones, recursively."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [to_jsonable(v) for v in (value.tolist() if isinstance(value, np.ndarray) else value)]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


@dataclass(frozen=True, eq=False, kw_only=True)
class SimResult:
    """Time series of one closed-loop run, sampled at the control ticks (K samples).

    Built by keyword only (many fields share a shape: a swap by position would raise nothing).

    Attributes
    ----------
    t_s : (K,) s.   q : (K, nq).   dq : (K, nv) rad/s (at the Cartesian level: dq/T of the step).
    tau_Nm : (K, nv) joint torques (NaN at the Cartesian level).
    pose_mm_deg : (K, 6) true tool pose (mm, deg; R = Rx Ry Rz).
    s_true : (K, 6) noise-free features; s_measured : (K, 6) the frame the controller used.
    e : (K, 5) true error (u1, u2, v1, th1, th2), px and deg; e_measured : (K, 5) the controller's.
    dx_cmd : (K, 5) Cartesian command (mm, deg) per period (NaN at the torque level).
    V : (K,) the paper's energy function (docs/theory/laws.md; torque level, else NaN).
    vdot_measured : (K,) dV/dt of the recorded V (central differences).
    vdot_paper : (K,) the paper's claim -dq^T Kd dq.   vdot_theory : (K,) the exact expression
        -dq^T Kd dq + e^T S Kp (S Js - I) J5 dq with the true image Jacobian Js.
    controller_us : (K,) wall time of the control law per step, microseconds.
    J_hat : (K, 5, 5) the Jacobian the law used (px or deg per mm or deg; NaN for DP).
    s_star : (6,) desired features.   desired_pose_mm_deg : (6,).
    signs : (5,) S found by probing.   J0 : (5, 5) probed Jacobian (px or deg per mm or deg).
    status : one of :data:`STATUSES`.   message : detail.
    failed_at_start : the run ended in its start-up (IK of the start, probing): no samples.
    time_to_converge_s : first time after which all errors stayed under tolerance (None if never).
    metadata : method, level, tolerance, config table, version, wall time, warnings.
    """

    t_s: NDArray[np.float64]
    q: NDArray[np.float64]
    dq: NDArray[np.float64]
    tau_Nm: NDArray[np.float64]
    pose_mm_deg: NDArray[np.float64]
    s_true: NDArray[np.float64]
    s_measured: NDArray[np.float64]
    e: NDArray[np.float64]
    e_measured: NDArray[np.float64]
    dx_cmd: NDArray[np.float64]
    V: NDArray[np.float64]
    vdot_measured: NDArray[np.float64]
    vdot_paper: NDArray[np.float64]
    vdot_theory: NDArray[np.float64]
    controller_us: NDArray[np.float64]
    J_hat: NDArray[np.float64]
    s_star: NDArray[np.float64]
    desired_pose_mm_deg: NDArray[np.float64]
    signs: NDArray[np.float64]
    J0: NDArray[np.float64]
    status: str
    message: str
    time_to_converge_s: float | None
    failed_at_start: bool = False
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")
        object.__setattr__(self, "status", str(self.status))  # a Status member: its plain string

    # --- errors at the end of the run ------------------------------------------------------
    def position_error_mm(self) -> NDArray[np.float64]:
        """(K, 3) tool-point position minus desired, mm."""
        return self.pose_mm_deg[:, :3] - self.desired_pose_mm_deg[:3]

    def line_direction_error_deg(self, p2_offset_mm: Any = None) -> NDArray[np.float64]:
        """(K,) angle between the marker line p1p2 and its desired direction, deg."""
        offset = np.asarray(p2_offset_mm if p2_offset_mm is not None else self.metadata["p2_offset_mm"], float)
        _, R = pose_mm_deg_to_position_rotation(self.pose_mm_deg)
        _, R_star = pose_mm_deg_to_position_rotation(self.desired_pose_mm_deg)
        return np.degrees(direction_error_rad(R @ offset, R_star @ offset))

    def rotation_error_deg(self) -> NDArray[np.float64]:
        """(K,) full orientation error (includes the unobservable rotation about the line), deg."""
        _, R = pose_mm_deg_to_position_rotation(self.pose_mm_deg)
        _, R_star = pose_mm_deg_to_position_rotation(self.desired_pose_mm_deg)
        return np.degrees(rotation_error_rad(R, R_star))

    def summary(self) -> dict[str, Any]:
        """The numbers ``bvs simulate --json`` prints."""
        last = -1
        return {
            "status": self.status,
            "message": self.message,
            "failed_at_start": self.failed_at_start,
            "method": self.metadata.get("method"),
            "level": self.metadata.get("level"),
            "time_to_converge_s": self.time_to_converge_s,
            "duration_simulated_s": float(self.t_s[last]) if self.t_s.size else 0.0,
            "final_feature_error": self.e[last].tolist() if self.e.size else None,
            "final_feature_error_units": ["px", "px", "px", "deg", "deg"],
            "final_position_error_mm": self.position_error_mm()[last].tolist() if self.t_s.size else None,
            "final_line_direction_error_deg": float(self.line_direction_error_deg()[last]) if self.t_s.size else None,
            "final_rotation_error_deg": float(self.rotation_error_deg()[last]) if self.t_s.size else None,
            "final_pose_mm_deg": self.pose_mm_deg[last].tolist() if self.t_s.size else None,
            "final_s": self.s_true[last].tolist() if self.t_s.size else None,
            "s_star": self.s_star.tolist(),
            "signs": self.signs.tolist(),
            "controller_us_per_step": (float(np.nanmedian(self.controller_us))
                                       if np.isfinite(self.controller_us).any() else None),
            "wall_time_s": self.metadata.get("wall_time_s"),
            "warnings": self.metadata.get("warnings", []),
        }

    # --- I/O -----------------------------------------------------------------------------
    def save(self, path: str | Path) -> tuple[Path, Path]:
        """Write ``path.npz`` (arrays) and ``path.json`` (status, summary, metadata, and the version and git
        commit that made it)."""
        base = Path(path)
        base.parent.mkdir(parents=True, exist_ok=True)
        npz, js = base.with_suffix(".npz"), base.with_suffix(".json")
        np.savez_compressed(npz, **{name: getattr(self, name) for name in _ARRAYS})
        meta = {**provenance(), "status": self.status, "message": self.message,
                "time_to_converge_s": self.time_to_converge_s, "failed_at_start": self.failed_at_start,
                "summary": self.summary(),
                "metadata": self.metadata}
        js.write_text(json.dumps(to_jsonable(meta), indent=2))
        return npz, js

    @classmethod
    def load(cls, path: str | Path) -> SimResult:
        """Read a result written by :meth:`save` (either file name, or the common stem)."""
        base = Path(path)
        npz, js = base.with_suffix(".npz"), base.with_suffix(".json")
        meta = json.loads(js.read_text())
        with np.load(npz) as data:
            arrays = {name: data[name] for name in _ARRAYS}
        return cls(**arrays, status=meta["status"], message=meta["message"],
                   time_to_converge_s=meta["time_to_converge_s"], failed_at_start=meta.get("failed_at_start", False),
                   metadata=meta["metadata"])

    def replace(self, **changes: Any) -> SimResult:
        return dataclasses.replace(self, **changes)

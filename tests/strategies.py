"""Hypothesis strategies shared by the test modules (poses, rotations, rigs)."""

from __future__ import annotations

import copy

import numpy as np
from hypothesis import strategies as st

from bvs_theory.control.methods import methods_for_level
from bvs_theory.core.geometry import rotation_from_vector
from bvs_theory.vision.camera import Intrinsics, bi_axial_rig

__all__ = ["finite", "euler_deg", "workspace_pose_mm_deg", "quaternion_to_matrix", "uniform_quaternion",
           "rotation_matrix", "misaligned_rig", "config_table", "near_shipped_table", "z_direction",
           "rig_in_box", "PAPER_INTRINSICS", "ARM_DOF"]

PAPER_INTRINSICS = Intrinsics.from_sensor((1024, 768), (4.8, 3.6), 12.0)


def finite(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def euler_deg() -> st.SearchStrategy[tuple[float, float, float]]:
    """Any orientation: psi, phi in [-180, 180], theta in [-90, 90] (deg)."""
    return st.tuples(finite(-180, 180), finite(-90, 90), finite(-180, 180))


@st.composite
def rig_in_box(draw, half: np.ndarray) -> np.ndarray:
    """Rig-parameter offsets (p,) in the box ``[-half, half]``: each one at a corner of its range or inside."""
    u = draw(st.lists(st.one_of(st.sampled_from([-1.0, 1.0]), finite(-1.0, 1.0)), min_size=len(half),
                      max_size=len(half)))
    return np.asarray(u) * np.asarray(half)


@st.composite
def workspace_pose_mm_deg(draw) -> np.ndarray:
    """Poses (mm, deg) in the box spanned by the paper's scenarios (docs/theory/scenarios.md), 50 mm wider."""
    xyz = [draw(finite(lo, hi)) for lo, hi in ((190, 730), (-490, -60), (220, 460))]
    return np.array([*xyz, *draw(euler_deg())])


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion ``(w, x, y, z)`` (normalised here)."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def uniform_quaternion(u1: float, u2: float, u3: float) -> np.ndarray:
    """Unit quaternion from three numbers in [0, 1] (Shoemake, "Uniform random rotations",
    Graphics Gems III, 1992): uniform (Haar) on SO(3) when u1, u2, u3 are uniform on [0, 1].
    (A normalised sample of the cube [-1, 1]^4 is not: it favours the cube's corners;
    tests/test_geometry.py measures the difference.)"""
    a, b = np.sqrt(1.0 - u1), np.sqrt(u1)
    return np.array([a * np.sin(2 * np.pi * u2), a * np.cos(2 * np.pi * u2),
                     b * np.sin(2 * np.pi * u3), b * np.cos(2 * np.pi * u3)])


@st.composite
def rotation_matrix(draw) -> np.ndarray:
    """A rotation from :func:`uniform_quaternion` of three drawn numbers in [0, 1]: uniform on
    SO(3) for uniform draws (Hypothesis's own draws favour simple values and edges, by design)."""
    return quaternion_to_matrix(uniform_quaternion(*(draw(finite(0.0, 1.0)) for _ in range(3))))


@st.composite
def misaligned_rig(draw, max_misalignment_deg: float = 3.0):
    """The paper's rig with tilts perturbed by up to 5 deg and misalignments up to the bound."""
    mis = [np.radians([draw(finite(-max_misalignment_deg, max_misalignment_deg)) for _ in range(3)])
           for _ in range(2)]
    psi1 = np.radians(-20 + draw(finite(-5, 5)))
    psi2 = np.radians(60 + draw(finite(-5, 5)))
    return bi_axial_rig(PAPER_INTRINSICS, (0.48, -2.0, 1.02), (-0.62, -0.31, 2.23), psi1, psi2, *mis)


#: Paper-like camera centres (mm) the drawn rigs are perturbed around (experiments/configs/paper.toml).
_CAMERA_CENTRES_MM = ((480.0, -2000.0, 1020.0), (-620.0, -310.0, 2230.0))
#: Goals drawn from: the paper's two desired poses (docs/theory/scenarios.md).
_GOALS_MM_DEG = ((680.3, -114.1, 269.5, 46.9, 89.2, 52.2), (333.4, -275.7, 408.6, -91.8, 35.5, 175.0))


#: Joints of the arms config_table draws (Kd has one gain per joint; tests/test_config_property.py checks
#: these against bvs_theory.arm.robot.joint_count).
ARM_DOF = {"puma560": 6, "denso_vs6556": 6, "ur5": 6, "panda": 7}


@st.composite
def config_table(draw, methods: tuple[str, ...], levels: tuple[str, ...] = ("cartesian", "torque"),
                 arms: tuple[str, ...] = ("puma560", "denso_vs6556", "ur5", "panda")) -> dict:
    """A configuration table (as parsed TOML) over the whole valid range of every key.

    Cameras (centre offsets up to 150 mm, tilts within 10 deg of the paper's, misalignment up to
    5 deg, focal length 8-16 mm: wider rigs lose the goal from view, which only exercises one
    refusal), markers (any direction, 10-200 mm), arm, start within 150 mm / 30 deg of one of the
    paper's goals, method (one of ``methods`` that runs at the level drawn), level, rates, gains,
    latency, noise, rounding and seed; ``torque_kd`` (one gain per joint of the arm) where the
    torque level needs it and, at either level, half the time otherwise (the key is checked
    against the arm whatever the level). Runs are short (a whole number of control periods, at
    most 1 s) so that a property test can run many.
    """
    level = draw(st.sampled_from(levels))
    method = draw(st.sampled_from([m for m in methods if m in methods_for_level(level)]))
    rate = draw(st.sampled_from((200.0, 333.0, 500.0, 1000.0) if level == "torque" else (10.0, 30.0, 50.0, 100.0)))
    periods = draw(st.integers(1, int(rate)))
    goal = np.array(draw(st.sampled_from(_GOALS_MM_DEG)))
    start = goal + np.array([*(draw(finite(-150, 150)) for _ in range(3)), *(draw(finite(-30, 30)) for _ in range(3))])
    direction = np.array([draw(finite(-1, 1)) for _ in range(3)])
    if np.linalg.norm(direction) < 1e-3:
        direction = np.array([0.0, 0.0, 1.0])
    cameras = {}
    for i, (centre, psi) in enumerate(zip(_CAMERA_CENTRES_MM, (-20.0, 60.0), strict=True)):
        cameras[f"camera{i + 1}"] = {
            "position_mm": [c + draw(finite(-150, 150)) for c in centre],
            "psi_deg": psi + draw(finite(-10, 10)),
            "misalignment_deg": [draw(finite(-5, 5)) for _ in range(3)],
            "focal_mm": draw(finite(8.0, 16.0)),
        }
    gains = [draw(finite(0.05, 10.0)) for _ in range(3)] + [draw(finite(0.05, 50.0)) for _ in range(2)]
    # the drawn rate is the control rate of the level (torque_rate_hz at the torque level), so that the
    # duration is a whole number of control periods
    controller = {"method": method, "level": level, "torque_rate_hz" if level == "torque" else "rate_hz": rate,
                  "gain_per_s": gains,
                  "hold_s": draw(finite(0.0, 0.5)), "kp_lambda_per_s": draw(finite(0.05, 10.0)),
                  "torque_kp": [draw(finite(0.0, 2.0)) for _ in range(5)]}
    arm = draw(st.sampled_from(arms))
    if (level == "torque" and ARM_DOF[arm] != 6) or draw(st.booleans()):  # the default Kd is a 6-joint one
        controller["torque_kd"] = [draw(finite(0.5, 20.0)) for _ in range(ARM_DOF[arm])]
    return {
        "camera": {"resolution_px": [1024, 768], "sensor_mm": [4.8, 3.6], "focal_mm": 12.0},
        **cameras,
        "markers": {"p2_offset_mm": (direction / np.linalg.norm(direction) * draw(finite(10, 200))).tolist()},
        "robot": {"model": arm},
        "scenario": {"initial_pose": start.tolist(), "desired_pose": goal.tolist(), "duration_s": periods / rate},
        "controller": controller,
        "sensing": {"frame_rate_hz": draw(st.sampled_from((10.0, 25.0, 30.0, 50.0))),
                    "latency_frames": draw(st.integers(0, 5)), "pixel_noise_px": draw(finite(0.0, 3.0)),
                    "round_to_pixel": draw(st.booleans()), "seed": draw(st.integers(0, 2**31 - 1))},
    }


@st.composite
def near_shipped_table(draw, base: dict, *, max_offset_mm: float = 20.0, max_tilt_deg: float = 2.0,
                       max_misalignment_deg: float = 1.0, max_marker_deg: float = 8.0,
                       latency_frames: tuple[int, int] = (0, 2), gain_factor: tuple[float, float] = (0.5, 4.0)) -> dict:
    """A shipped configuration table (as parsed TOML) with its rig, markers, latency and DP gains perturbed.

    Small changes around ``base`` (e.g. ``read_toml(paper_exp.toml)``, not modified): each camera
    centre moved by up to ``max_offset_mm`` per axis, its tilt ``psi_deg`` by up to ``max_tilt_deg``,
    a misalignment of up to ``max_misalignment_deg`` about each axis; the marker offset p2 turned by
    up to ``max_marker_deg`` (about a drawn axis) and scaled by 0.8-1.25; ``latency_frames`` drawn in
    the closed range; each DP gain multiplied by a factor in ``gain_factor``. Noise, start and
    duration are left to the caller.
    """
    table = copy.deepcopy(base)
    for name in ("camera1", "camera2"):
        cam = table[name]
        cam["position_mm"] = [c + draw(finite(-max_offset_mm, max_offset_mm)) for c in cam["position_mm"]]
        cam["psi_deg"] = cam["psi_deg"] + draw(finite(-max_tilt_deg, max_tilt_deg))
        cam["misalignment_deg"] = [draw(finite(-max_misalignment_deg, max_misalignment_deg)) for _ in range(3)]
    axis = np.array([draw(finite(-1, 1)) for _ in range(3)])
    p2 = np.asarray(table["markers"]["p2_offset_mm"], dtype=float)
    if np.linalg.norm(axis) > 1e-3:
        w = axis / np.linalg.norm(axis) * np.radians(draw(finite(-max_marker_deg, max_marker_deg)))
        p2 = rotation_from_vector(w) @ p2
    table["markers"]["p2_offset_mm"] = (p2 * draw(finite(0.8, 1.25))).tolist()
    table["sensing"]["latency_frames"] = draw(st.integers(*latency_frames))
    table["controller"]["gain_per_s"] = [g * draw(finite(*gain_factor)) for g in table["controller"]["gain_per_s"]]
    return table


@st.composite
def z_direction(draw, n: int = 5) -> np.ndarray:
    """A direction of unit max-norm in R^n (the weighted-error space z = D e of docs/theory/certificate.md): one entry
    is +-1 (which one and its sign drawn), the others in [-1, 1]."""
    u = np.array([draw(finite(-1, 1)) for _ in range(n)])
    u[draw(st.integers(0, n - 1))] = draw(st.sampled_from((-1.0, 1.0)))
    return u

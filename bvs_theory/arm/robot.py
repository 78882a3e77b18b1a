"""Robot models, rigid-body dynamics, inverse kinematics and URDF export (Pinocchio).

Models
------
* ``"puma560"``: built in code from the classical parameters of P. Corke and
  B. Armstrong-Helouvry, "A search for consensus among model parameters reported for the
  PUMA 560 robot", Proc. IEEE ICRA 1994, pp. 1608-1613 (the "8/95" set of the Robotics
  Toolbox, MATLAB ``mdl_puma560`` / Python ``rtb.models.DH.Puma560``). Standard DH,
  ``A_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``; masses, centres of mass and inertias in link
  frame {i}; rotor inertia ``G^2 Jm`` as Pinocchio ``model.armature``. The world origin is
  the shoulder (``d1 = 0``, MATLAB model); a pedestal is a ``base_placement``.
* ``"denso_vs6556"``: the paper's experiment arm, built in code from the Denso VS-6556
  specification (standard DH table :data:`DENSO_VS6556_KINEMATICS`: arm lengths, joint ranges and
  maximum joint speeds). Its dynamics are **ESTIMATED**, not published: every link a uniform solid
  cylinder (:func:`_cylinder_links`) scaled to an assumed 30 kg moving mass, and the Puma560's
  rotor inertia as armature. Torque-level results on it are not the real arm's.
* Any arm of ``example_robot_data`` by name (``"ur5"``, ``"ur10"``, ``"kinova"``, ...). Continuous
  joints are stored as (cos, sin), so ``nq`` may exceed ``nv``: configurations are combined
  with :func:`pinocchio.integrate` / :func:`pinocchio.difference`, never added. A gripper's
  finger joints are locked closed (``"panda"``: 7 arm joints; its flange is ``panda_link8``).

Every model's maximum joint speeds (rad/s) are Pinocchio's ``model.velocityLimit``
(:attr:`Robot.max_joint_speed`): the specification's for the Denso, the URDF's for the
example-robot-data arms, and a stated choice for the Puma560 (:data:`PUMA560_QD_MAX_DEG_S`).

Frames: world W (z up, gravity (0, 0, -9.81) m/s^2). Every :class:`Robot` has a frame
``"flange"`` and a frame ``"tool"`` = flange * tool offset, whose origin is the visual
feature point p1 and whose z axis is the tool's approach axis (p2 lies on it). Default tool
offset: none, the tool point is the flange (= the Puma's wrist centre). With it and ``d1 = 0``
all four poses of the paper (docs/theory/scenarios.md) are reachable inside the joint limits (so they
stay with a tool offset of up to 0.2 m along the approach axis; 0.3 m is not). Units are SI.

``Robot.data`` is Pinocchio's mutable scratch space: every method overwrites it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache, cached_property
from types import MappingProxyType
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from bvs_theory.core.geometry import transform_to_pose

__all__ = [
    "REVOLUTE_JOINTS",
    "DENSO_VS6556_DH",
    "DENSO_VS6556_KINEMATICS",
    "DENSO_VS6556_NAMED_POSES_DEG",
    "PUMA560_DH",
    "PUMA560_NAMED_POSES_DEG",
    "PUMA560_QD_MAX_DEG_S",
    "DHLink",
    "Friction",
    "Robot",
    "joint_count",
    "load_robot",
    "robot_info",
]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class DHLink:
    """One standard-DH link with its dynamic parameters (SI; ``com``/``inertia`` in frame {i}).

    ``A_i = Rz(q_i + offset) Tz(d) Tx(a) Rx(alpha)``. ``inertia`` holds (Ixx, Iyy, Izz) about the
    centre of mass (products 0), or (Ixx, Iyy, Izz, Ixy, Iyz, Ixz) as in the Robotics Toolbox;
    ``Jm`` is the motor-side rotor inertia (kg m^2), ``G`` the gear ratio, ``B`` the motor viscous
    friction (N m s/rad), ``Tc`` the motor Coulomb friction (N m) for (dq > 0, dq < 0);
    ``qd_max_deg_s`` the joint's maximum speed (deg/s; Pinocchio's ``velocityLimit``, rad/s).
    """

    d: float
    a: float
    alpha: float
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, ...]
    Jm: float
    G: float
    qlim_deg: tuple[float, float]
    B: float
    Tc: tuple[float, float]
    offset: float = 0.0
    qd_max_deg_s: float = np.inf


_H = np.pi / 2
#: Corke & Armstrong-Helouvry (1994) Puma560 table, as in the Robotics Toolbox (d1 = 0).
PUMA560_DH: tuple[DHLink, ...] = (
    DHLink(0.0, 0.0, _H, 0.0, (0, 0, 0), (0, 0.35, 0), 200e-6, -62.6111, (-160, 160),
           1.48e-3, (0.395, -0.435)),
    DHLink(0.0, 0.4318, 0.0, 17.4, (-0.3638, 0.006, 0.2275), (0.13, 0.524, 0.539), 200e-6,
           107.815, (-45, 225), 0.817e-3, (0.126, -0.071)),
    DHLink(0.15005, 0.0203, -_H, 4.8, (-0.0203, -0.0141, 0.070), (0.066, 0.086, 0.0125), 200e-6,
           -53.7063, (-225, 45), 1.38e-3, (0.132, -0.105)),
    DHLink(0.4318, 0.0, _H, 0.82, (0, 0.019, 0), (1.8e-3, 1.3e-3, 1.8e-3), 33e-6, 76.0364,
           (-110, 170), 71.2e-6, (11.2e-3, -16.9e-3)),
    DHLink(0.0, 0.0, -_H, 0.34, (0, 0, 0), (0.3e-3, 0.4e-3, 0.3e-3), 33e-6, 71.923, (-100, 100),
           82.6e-6, (9.26e-3, -14.5e-3)),
    DHLink(0.0, 0.0, 0.0, 0.09, (0, 0, 0.032), (0.15e-3, 0.15e-3, 0.04e-3), 33e-6, 76.686,
           (-266, 266), 36.7e-6, (3.96e-3, -10.5e-3)),
)
#: Puma560 joint speed limits (deg/s), our choice: the Robotics Toolbox publishes none (its DH
#: model has no ``qdlim``, its URDF writes ``velocity="0"``). Chosen: the Denso VS-6556's, an arm of
#: the same size and layout (262.5, 240, 300, 300, 300, 480), with J1 rounded down to 250.
PUMA560_QD_MAX_DEG_S = (250.0, 240.0, 300.0, 300.0, 300.0, 480.0)
PUMA560_DH = tuple(dataclasses.replace(L, qd_max_deg_s=v) for L, v in zip(PUMA560_DH, PUMA560_QD_MAX_DEG_S,
                                                                           strict=True))


def _cylinder_links(kinematics: tuple[tuple[float, float, float, float, tuple[float, float], float], ...],
                    radii_m: tuple[float, ...], total_mass_kg: float,
                    armature: tuple[float, ...]) -> tuple[DHLink, ...]:
    """DH links whose dynamics are solid cylinders scaled to a total mass (an estimate).

    Link i is a uniform solid cylinder of radius ``radii_m[i]`` along the segment from joint i's
    origin to frame {i}'s origin, i.e. from ``(-a, -d sin(alpha), -d cos(alpha))`` to 0 in frame {i}
    (length sqrt(a^2 + d^2), at least 2 r: a wrist link is a squat cylinder along its frame's
    z axis). One density for all links, chosen so that the masses sum to ``total_mass_kg``.
    The rotor inertia (``Jm G^2``, joint side) is passed in as ``armature``: Jm = armature, G = 1.
    """
    shapes = []  # (axis, centre, length, radius, volume) of each link's cylinder in frame {i}
    for (_, d, a, alpha, _, _), r in zip(kinematics, radii_m, strict=True):
        start = np.array([-a, -d * np.sin(alpha), -d * np.cos(alpha)])
        length = float(np.linalg.norm(start))
        if length > 2 * r:
            shapes.append((start / length, start / 2, length, r, np.pi * r * r * length))
        else:
            shapes.append((np.array([0.0, 0.0, 1.0]), np.zeros(3), 2 * r, r, 2 * np.pi * r**3))
    rho = total_mass_kg / sum(shape[-1] for shape in shapes)
    links = []
    for (offset, d, a, alpha, qlim, qd), (axis, centre, length, r, vol), arm in zip(
            kinematics, shapes, armature, strict=True):
        m = rho * vol
        i_axial, i_trans = 0.5 * m * r * r, m * (3 * r * r + length * length) / 12
        inertia = i_trans * np.eye(3) + (i_axial - i_trans) * np.outer(axis, axis)
        six = (*np.diag(inertia), inertia[0, 1], inertia[1, 2], inertia[0, 2])
        links.append(DHLink(d, a, alpha, m, tuple(centre), tuple(float(x) for x in six), arm, 1.0, qlim, 0.0,
                            (0.0, 0.0), offset, qd))
    return tuple(links)


#: Denso VS-6556 kinematics (standard DH; theta offset, d, a, alpha; m, rad), joint limits (deg)
#: and maximum joint speeds (deg/s) from the VS-6556 specification (arm lengths a2 = 270 mm,
#: d4 = 295 mm, J1 offset a1 = 75 mm, J3 offset a3 = 90 mm; d1 = 335 mm and d6 = 80 mm read off
#: its dimension drawing).
DENSO_VS6556_KINEMATICS = (
    (0.0, 0.335, 0.075, -_H, (-170.0, 170.0), 262.5),
    (-_H, 0.0, 0.270, 0.0, (-100.0, 135.0), 240.0),
    (0.0, 0.0, 0.090, -_H, (-119.0, 166.0), 300.0),
    (0.0, 0.295, 0.0, _H, (-190.0, 190.0), 300.0),
    (0.0, 0.0, 0.0, -_H, (-120.0, 120.0), 300.0),
    (0.0, 0.080, 0.0, 0.0, (-360.0, 360.0), 480.0),
)
#: Assumed total mass of the six moving links (kg): Denso's total arm mass was not found in the
#: sources available to this project (the base casting does not move and is excluded).
DENSO_VS6556_MOVING_MASS_KG = 30.0
#: Estimated cylinder radii of the links (m), from the arm's drawn proportions.
DENSO_VS6556_LINK_RADII_M = (0.07, 0.06, 0.055, 0.045, 0.04, 0.03)
#: Estimated rotor inertia on the joint side (kg m^2): the Puma560's G^2 Jm (an arm of the same class);
#: Denso publishes no motor or gear data.
DENSO_VS6556_ARMATURE = (0.784, 2.325, 0.577, 0.191, 0.171, 0.194)
#: Denso VS-6556: kinematics, limits and speeds from the specification; dynamics ESTIMATED
#: (:func:`_cylinder_links` scaled to :data:`DENSO_VS6556_MOVING_MASS_KG`), not the real arm's.
DENSO_VS6556_DH: tuple[DHLink, ...] = _cylinder_links(DENSO_VS6556_KINEMATICS, DENSO_VS6556_LINK_RADII_M,
                                                      DENSO_VS6556_MOVING_MASS_KG, DENSO_VS6556_ARMATURE)
#: Named Puma560 poses of the Robotics Toolbox (deg).
PUMA560_NAMED_POSES_DEG: Mapping[str, tuple[float, ...]] = {
    "qz": (0, 0, 0, 0, 0, 0), "qr": (0, 90, -90, 0, 0, 0),
    "qs": (0, 0, -90, 0, 0, 0), "qn": (0, 45, -180, 0, 45, 0),
}
#: Named Denso VS-6556 poses (deg): qz = 0 (the DH zero: upper arm vertical, forearm horizontal).
DENSO_VS6556_NAMED_POSES_DEG: Mapping[str, tuple[float, ...]] = {"qz": (0, 0, 0, 0, 0, 0),
                                                                 "qn": (0, 30, 60, 0, 60, 0)}
#: Arms built here from a DH table: name -> (table, named poses in deg).
_DH_ARMS = {"puma560": (PUMA560_DH, PUMA560_NAMED_POSES_DEG),
            "denso_vs6556": (DENSO_VS6556_DH, DENSO_VS6556_NAMED_POSES_DEG)}
_ERD_TOOL_FRAMES = {"panda": "panda_link8", "ur3": "tool0", "ur5": "tool0", "ur10": "tool0",
                    "kinova": "j2s6s200_end_effector", "bravo7_no_ee": "end_effector_ball"}
#: Rows (vx, vy, vz, wx, wz) of the world-aligned tool Jacobian: J5 of docs/theory/laws.md.
_TASK5_ROWS = np.array([0, 1, 2, 3, 5])
#: Pinocchio joint models that rotate about one axis.
REVOLUTE_JOINTS = {"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned"}


@dataclass(frozen=True, eq=False)
class Friction:
    """Joint-side viscous + Coulomb friction, ``tau_f = -b dq - c(dq) tanh(dq / eps)``.

    Attributes: ``viscous`` b (nv,) N m s/rad; ``coulomb_pos`` / ``coulomb_neg`` (nv,) N m, the
    Coulomb level for dq > 0 (>= 0) and dq < 0 (<= 0), toolbox sign convention;
    ``smoothing_rad_s`` eps regularises the sign so that the ODE stays Lipschitz.
    """

    viscous: Array
    coulomb_pos: Array
    coulomb_neg: Array
    smoothing_rad_s: float = 1e-3

    def torque(self, dq: Array) -> Array:
        """Friction torque (nv,) N m acting on the joints at joint rates ``dq`` (nv,) rad/s."""
        level = np.where(dq >= 0.0, self.coulomb_pos, -self.coulomb_neg)
        return -self.viscous * dq - level * np.tanh(dq / self.smoothing_rad_s)


@dataclass(frozen=True, eq=False, kw_only=True)
class Robot:
    """A Pinocchio model with its scratch data, tool frame, joint limits and named poses.

    ``data`` is Pinocchio's *mutable* scratch space, overwritten by every method: a Robot is
    not thread-safe (use ``dataclasses.replace(robot, data=robot.model.createData())`` for a
    per-thread copy). Configurations ``q`` have shape (nq,), rates/torques shape (nv,).
    ``lower`` / ``upper`` (nq,) bound the configuration coordinates (rad or m), +-inf for
    unbounded ones (continuous joints). ``friction`` (None = off) is added by
    :meth:`forward_dynamics`, :meth:`inverse_dynamics` and the simulator, nowhere else.
    ``wrist_flip`` = DOF indices (i4, i5, i6) of a roll-pitch-roll wrist for which
    ``(q4 + pi, -q5, q6 + pi)`` gives the same tool pose (Puma: (3, 4, 5)), used by the IK.
    Built by keyword only (``Robot(name=..., model=..., ...)``).
    """

    name: str
    model: pin.Model
    data: pin.Data
    tool_frame_id: int
    flange_frame_id: int
    lower: Array
    upper: Array
    named_poses: Mapping[str, Array]
    friction: Friction | None = None
    wrist_flip: tuple[int, int, int] | None = None

    @property
    def nq(self) -> int:
        """Size of a configuration vector."""
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        """Number of degrees of freedom (size of dq, ddq, tau)."""
        return int(self.model.nv)

    @property
    def max_joint_speed(self) -> Array:
        """Maximum speed of each DOF (nv,), rad/s (Pinocchio's ``velocityLimit``; inf if none)."""
        return self.model.velocityLimit.copy()

    def neutral(self) -> Array:
        """Neutral configuration (nq,) of Pinocchio (all joint angles 0)."""
        return pin.neutral(self.model)

    def angle_range(self) -> tuple[Array, Array]:
        """Per-DOF angle range (nv,) of the joint angles, rad; +-pi for continuous joints."""
        lo, hi = np.full(self.nv, -np.pi), np.full(self.nv, np.pi)
        for jm in self.model.joints[1:]:
            if jm.nq == jm.nv:
                sl_q, sl_v = slice(jm.idx_q, jm.idx_q + jm.nq), slice(jm.idx_v, jm.idx_v + jm.nv)
                lo[sl_v] = np.where(np.isfinite(self.lower[sl_q]), self.lower[sl_q], -np.pi)
                hi[sl_v] = np.where(np.isfinite(self.upper[sl_q]), self.upper[sl_q], np.pi)
        return lo, hi

    def configuration(self, angles: ArrayLike) -> Array:
        """Configuration q (nq,) with joint angles ``angles`` (nv,) rad from the neutral one."""
        return pin.integrate(self.model, self.neutral(), np.asarray(angles, dtype=float))

    def angles(self, q: ArrayLike) -> Array:
        """Joint angles (nv,) rad of configuration ``q`` (nq,), inverse of :meth:`configuration`."""
        return pin.difference(self.model, self.neutral(), np.asarray(q, dtype=float))

    def random_configuration(self, rng: np.random.Generator) -> Array:
        """Configuration (nq,) drawn uniformly in :meth:`angle_range` (inside the joint limits)."""
        return self.configuration(rng.uniform(*self.angle_range()))

    def within_limits(self, q: ArrayLike, margin: float = 0.0) -> bool:
        """True if ``lower + margin <= q <= upper - margin`` for every bounded coordinate."""
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self.lower + margin) and np.all(q <= self.upper - margin))

    # --- dynamics -------------------------------------------------------------------------
    def mass_matrix(self, q: ArrayLike) -> Array:
        """Joint-space inertia M(q) (nv, nv), kg m^2, armature included, symmetrised."""
        M = pin.crba(self.model, self.data, np.asarray(q, dtype=float)).copy()
        lower = self._strict_lower
        M[lower] = M.T[lower]  # crba fills the upper triangle
        return M

    @cached_property
    def _strict_lower(self) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        return np.tril_indices(self.nv, -1)

    def coriolis_matrix(self, q: ArrayLike, dq: ArrayLike) -> Array:
        """Coriolis matrix C(q, dq) (nv, nv) of Pinocchio (Christoffel form), N m s/rad."""
        return pin.computeCoriolisMatrix(self.model, self.data, _f(q), _f(dq)).copy()

    def mass_matrix_dot(self, q: ArrayLike, dq: ArrayLike) -> Array:
        """dM/dt along dq, = C + C^T (nv, nv), kg m^2/s."""
        C = self.coriolis_matrix(q, dq)
        return C + C.T

    def gravity(self, q: ArrayLike) -> Array:
        """Generalised gravity torque g(q) (nv,), N m."""
        return pin.computeGeneralizedGravity(self.model, self.data, _f(q)).copy()

    def nonlinear_effects(self, q: ArrayLike, dq: ArrayLike) -> Array:
        """C(q, dq) dq + g(q) (nv,), N m (no friction)."""
        return pin.nonLinearEffects(self.model, self.data, _f(q), _f(dq)).copy()

    def friction_torque(self, dq: ArrayLike) -> Array:
        """Friction torque (nv,) N m acting at rates ``dq``; zeros if friction is off."""
        dq = _f(dq)
        return np.zeros_like(dq) if self.friction is None else self.friction.torque(dq)

    def forward_dynamics(self, q: ArrayLike, dq: ArrayLike, tau: ArrayLike) -> Array:
        """Joint accelerations ddq (nv,) rad/s^2 under motor torque ``tau`` (nv,) N m (ABA)."""
        q, dq = _f(q), _f(dq)
        return pin.aba(self.model, self.data, q, dq, _f(tau) + self.friction_torque(dq)).copy()

    def inverse_dynamics(self, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike) -> Array:
        """Motor torque (nv,) N m giving accelerations ``ddq`` (RNEA minus friction)."""
        q, dq = _f(q), _f(dq)
        return pin.rnea(self.model, self.data, q, dq, _f(ddq)) - self.friction_torque(dq)

    def kinetic_energy(self, q: ArrayLike, dq: ArrayLike) -> float:
        """0.5 dq^T M(q) dq, J (rotor inertia included)."""
        dq = _f(dq)
        return 0.5 * float(dq @ self.mass_matrix(q) @ dq)

    def potential_energy(self, q: ArrayLike) -> float:
        """Gravitational potential energy, J (zero at world z = 0)."""
        return float(pin.computePotentialEnergy(self.model, self.data, _f(q)))

    # --- kinematics -----------------------------------------------------------------------
    def frame_placement(self, q: ArrayLike, frame_id: int | None = None) -> pin.SE3:
        """World placement (copy) of a frame (default: the tool frame)."""
        fid = self.tool_frame_id if frame_id is None else frame_id
        pin.forwardKinematics(self.model, self.data, _f(q))
        return pin.SE3(pin.updateFramePlacement(self.model, self.data, fid))

    def tool_pose(self, q: ArrayLike) -> tuple[Array, Array]:
        """Tool point position p (3,) m and tool rotation R (3, 3) (axes as columns) in W."""
        M = self.frame_placement(q)
        return M.translation.copy(), M.rotation.copy()

    def tool_pose_mm_deg(self, q: ArrayLike) -> Array:
        """Tool pose (X, Y, Z mm, psi, theta, phi deg), R = Rx(psi) Ry(theta) Rz(phi); (6,)."""
        return transform_to_pose(self.frame_placement(q).homogeneous)

    def tool_jacobian(self, q: ArrayLike) -> Array:
        """Geometric Jacobian (6, nv) of the tool point, world-aligned, rows vx vy vz wx wy wz."""
        return pin.computeFrameJacobian(self.model, self.data, _f(q), self.tool_frame_id,
                                        pin.LOCAL_WORLD_ALIGNED).copy()

    def task_jacobian5(self, q: ArrayLike) -> Array:
        """Rows (vx, vy, vz, wx, wz) (5, nv) of :meth:`tool_jacobian`: J5 of docs/theory/laws.md."""
        return self.tool_jacobian(q)[_TASK5_ROWS]


def _f(x: ArrayLike) -> Array:
    return np.asarray(x, dtype=float)


def _se3(T: ArrayLike | pin.SE3 | None) -> pin.SE3:
    if T is None:
        return pin.SE3.Identity()
    if isinstance(T, pin.SE3):
        return pin.SE3(T)
    T = np.asarray(T, dtype=float)
    if T.shape == (3,):
        return pin.SE3(np.eye(3), T)
    if T.shape != (4, 4):
        raise ValueError(f"expected a translation (3,) or a 4 x 4 transform in m, got shape {T.shape}")
    return pin.SE3(T)


def _dh(d: float, a: float, alpha: float, theta: float = 0.0) -> pin.SE3:
    """Rz(theta) Tz(d) Tx(a) Rx(alpha): placement of frame {i} in the joint-i frame."""
    c, s = np.cos(alpha), np.sin(alpha)
    ct, st = np.cos(theta), np.sin(theta)
    Rz = np.array([[ct, -st, 0.0], [st, ct, 0.0], [0.0, 0.0, 1.0]])
    return pin.SE3(Rz @ np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]]), Rz @ np.array([a, 0.0, d]))


def _inertia_matrix(values: tuple[float, ...]) -> Array:
    """3 x 3 inertia from (Ixx, Iyy, Izz) or (Ixx, Iyy, Izz, Ixy, Iyz, Ixz)."""
    ixx, iyy, izz, ixy, iyz, ixz = (*values, 0.0, 0.0, 0.0)[:6]
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def _build_dh(name: str, table: tuple[DHLink, ...], base: pin.SE3) -> tuple[pin.Model, int]:
    """A serial revolute arm from a standard-DH table; frame "flange" = frame {n}."""
    model = pin.Model()
    model.name = name
    parent, placement, frame = 0, base, 0
    inf = np.array([np.inf])
    for i, L in enumerate(table, start=1):
        lo, hi = np.deg2rad(L.qlim_deg)
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i}", inf,
                             np.array([np.deg2rad(L.qd_max_deg_s)]), np.array([lo]), np.array([hi]))
        frame = model.addJointFrame(jid, frame)
        body = _dh(L.d, L.a, L.alpha, L.offset)
        model.appendBodyToJoint(jid, pin.Inertia(L.mass, np.array(L.com, dtype=float),
                                                 _inertia_matrix(L.inertia)), body)
        frame = model.addBodyFrame(f"link{i}", jid, body, frame)
        parent, placement = jid, body
    model.armature = np.array([L.G**2 * L.Jm for L in table])
    return model, model.addFrame(pin.Frame("flange", parent, frame, placement, pin.FrameType.OP_FRAME))


def _load_erd(name: str, base: pin.SE3) -> tuple[pin.Model, int]:
    import example_robot_data

    model = example_robot_data.load(name).model.copy()
    fingers = [model.getJointId(n) for n in model.names if "finger" in n]
    if fingers:  # a gripper's fingers (Panda: 2 prismatic joints) are locked closed: the arm alone
        model = pin.buildReducedModel(model, fingers, pin.neutral(model))
    for j in range(1, model.njoints):
        if model.parents[j] == 0:
            model.jointPlacements[j] = base * model.jointPlacements[j]
    for k, fr in enumerate(model.frames):
        if fr.parentJoint == 0 and k > 0:
            fr.placement = base * fr.placement
            model.frames[k] = fr
    src = _ERD_TOOL_FRAMES.get(name)
    if src is not None and model.existFrame(src):
        src_frame = model.frames[model.getFrameId(src)]
        placement, jid = src_frame.placement, src_frame.parentJoint
    else:
        jid, placement = model.njoints - 1, pin.SE3.Identity()
    return model, model.addFrame(pin.Frame("flange", jid, 0, placement, pin.FrameType.OP_FRAME))


#: Where each model's numbers come from (``bvs robot info``).
_SOURCES = {
    "puma560": ("Corke & Armstrong-Helouvry 1994 (Robotics Toolbox 8/95 set); joint speeds: this project's "
                "choice (PUMA560_QD_MAX_DEG_S), the toolbox publishes none", "published (Corke & Armstrong-Helouvry)"),
    "denso_vs6556": ("Denso VS-6556 specification: DH lengths, joint ranges, max joint speeds",
                     "ESTIMATED (solid cylinders scaled to an assumed 30 kg moving mass; Puma560 rotor inertia): "
                     "not the real arm's"),
}


def robot_info(robot: Robot) -> dict[str, Any]:
    """What ``bvs robot info`` prints: joints with limits (deg), max speeds (deg/s), link masses (kg),
    total moving mass, the flange position at q = 0 (mm, world frame) and the sources."""
    m = robot.model
    lo, hi = robot.angle_range()
    source, dynamics = _SOURCES.get(robot.name, ("example-robot-data URDF (kinematics, limits, speeds, "
                                                 "dynamics)", "published (example-robot-data URDF)"))
    joints = []
    for j in range(1, m.njoints):
        iv = m.joints[j].idx_v
        speed = float(np.degrees(m.velocityLimit[iv]))
        joints.append({"name": m.names[j], "lower_deg": float(np.degrees(lo[iv])),
                       "upper_deg": float(np.degrees(hi[iv])), "max_speed_deg_s": speed,
                       "link_mass_kg": float(m.inertias[j].mass)})
    flange = robot.frame_placement(robot.neutral(), robot.flange_frame_id).translation * 1e3
    return {"name": robot.name, "dof": robot.nv, "source": source, "dynamics": dynamics, "joints": joints,
            "total_mass_kg": float(sum(Y.mass for Y in m.inertias)), "flange_at_zero_mm": flange.tolist()}


def load_robot(name: str, *, armature: bool | ArrayLike = True,
               base_placement: ArrayLike | pin.SE3 | None = None,
               tool_offset_m: ArrayLike | pin.SE3 | None = None,
               friction: bool | Friction = False) -> Robot:
    """Load ``"puma560"``, ``"denso_vs6556"`` or an ``example_robot_data`` arm as a :class:`Robot`.

    Parameters
    ----------
    name : str
        ``"puma560"``, ``"denso_vs6556"`` (dynamics estimated) or an example-robot-data name
        (``"ur5"``, ``"ur10"``, ``"panda"``, ``"kinova"``, ...).
    armature : bool or array_like (nv,)
        True: the model's rotor inertia (Puma: G^2 Jm of the source; Denso: the Puma's;
        example-robot-data models: their own, usually 0); False: none; an array: these values, kg m^2.
    base_placement : (4, 4) array, (3,) translation or pinocchio.SE3, optional
        Placement of the robot base in the world, m (e.g. a pedestal ``(0, 0, 0.67183)``).
    tool_offset_m : (3,) translation or (4, 4) transform in the flange frame, optional
        Tool point p1 relative to the flange, m. Default: the flange itself.
    friction : bool or Friction
        Off by default. True: the toolbox's viscous ``G^2 B`` + Coulomb ``|G| Tc`` for the
        Puma, ``model.damping`` / ``model.friction`` otherwise.
    """
    base = _se3(base_placement)
    if name.lower() in _DH_ARMS:
        table, poses = _DH_ARMS[name.lower()]
        model, flange = _build_dh(name.lower(), table, base)
        named = {k: np.deg2rad(np.array(v, dtype=float)) for k, v in poses.items()}
        fr = Friction(np.array([L.G**2 * L.B for L in table]), np.array([abs(L.G) * L.Tc[0] for L in table]),
                      np.array([abs(L.G) * L.Tc[1] for L in table]))
    else:
        model, flange = _load_erd(name, base)
        named = {e.key(): np.array(e.data(), dtype=float) for e in model.referenceConfigurations}
        fr = Friction(model.damping.copy(), model.friction.copy(), -model.friction.copy())
    if armature is False:
        model.armature = np.zeros(model.nv)
    elif armature is not True:
        model.armature = np.broadcast_to(_f(armature), (model.nv,)).copy()
    fl = model.frames[flange]
    tool = model.addFrame(pin.Frame("tool", fl.parentJoint, flange, fl.placement * _se3(tool_offset_m),
                                    pin.FrameType.OP_FRAME))
    lower, upper = model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
    for jm in model.joints[1:]:
        if jm.nq != jm.nv:  # continuous joint stored as (cos, sin): unbounded
            lower[jm.idx_q:jm.idx_q + jm.nq], upper[jm.idx_q:jm.idx_q + jm.nq] = -np.inf, np.inf
    lower[np.abs(lower) > 1e10], upper[np.abs(upper) > 1e10] = -np.inf, np.inf
    named.setdefault("neutral", pin.neutral(model))
    for a in (lower, upper, *named.values()):
        a.flags.writeable = False  # a frozen Robot: limits and named poses are read-only
    fric = friction if isinstance(friction, Friction) else (fr if friction else None)
    flip = (3, 4, 5) if name.lower() in _DH_ARMS else None  # both have a Puma-like spherical wrist
    return Robot(name=name.lower(), model=model, data=model.createData(), tool_frame_id=tool, flange_frame_id=flange,
                 lower=lower, upper=upper, named_poses=MappingProxyType(named), friction=fric, wrist_flip=flip)


@cache
def joint_count(name: str) -> int:
    """Joints (``nv``) of the arm :func:`load_robot` builds for ``name`` (loaded once per name).

    What the arm-dependent configuration keys (one value per joint, e.g. ``[controller] torque_kd``)
    are checked against; base placement, tool offset and armature do not change it.

    Raises
    ------
    ValueError, KeyError, RuntimeError, OSError
        As :func:`load_robot` does for a model it cannot load.
    """
    return load_robot(name).nv

"""The tool's forward kinematics and Jacobian for many configurations at once (NumPy).

:class:`~bvs_theory.arm.robot.Robot` answers one configuration per Pinocchio call (about 1-3 us
of Python overhead each). Post-processing a 10 s run at 1 kHz, or advancing 64 runs in
lockstep, needs the tool pose and the world-aligned Jacobian of thousands of configurations
per call: :class:`BatchKinematics` computes them with a handful of NumPy operations per joint,
from the same ``pin.Model`` (joint placements, axes, tool frame). It equals Pinocchio's
``framesForwardKinematics`` / ``computeFrameJacobian(..., LOCAL_WORLD_ALIGNED)`` to round-off
(a test holds it against them).

Supported joints: revolute about a joint-frame axis, bounded (``JointModelRX/RY/RZ``, angle q)
or unbounded (``JointModelRUBX/RUBY/RUBZ``, stored as ``(cos q, sin q)``): every arm
:func:`~bvs_theory.arm.robot.load_robot` loads today. Other joints raise ``ValueError``
(:func:`tool_kinematics` then falls back to Pinocchio, one configuration at a time).

Frames: world W; a joint's placement ``oMi = oMparent * jointPlacement * Rot_axis(q)``; the
tool frame is ``oMi[parent] * frame.placement``. Jacobian columns of revolute joint j with
world axis ``a_j`` through ``o_j``: ``(a_j x (p_tool - o_j), a_j)``; zero for joints that do
not move the tool.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from bvs_theory.arm.robot import Robot
from bvs_theory.core.geometry import cross3, skew

__all__ = ["ArmKinematics", "BatchKinematics", "ToolKinematics", "kinematics_of", "kinetic_energy", "tool_kinematics"]

#: Joints whose configuration is a plain vector (``pin.integrate`` is ``q + v``, ``pin.difference`` ``q1 - q0``).
_EUCLIDEAN_JOINTS = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned",
                     "JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned")

Array = NDArray[np.float64]
#: Configurations per block of :class:`BatchKinematics` (its temporaries stay in cache: 256 is
#: ~1.3 us per configuration on the Puma560 here, 4096 in one block ~2.9 us).
_BLOCK = 256
#: Pinocchio joint short names -> (rotation axis index, unbounded (cos, sin) storage).
_REVOLUTE_AXES = {"JointModelRX": (0, False), "JointModelRY": (1, False), "JointModelRZ": (2, False),
                  "JointModelRUBX": (0, True), "JointModelRUBY": (1, True), "JointModelRUBZ": (2, True)}


@dataclass(frozen=True, eq=False)
class ToolKinematics:
    """Tool pose and Jacobian of N configurations.

    Attributes
    ----------
    p_m : ndarray, shape (N, 3)
        Tool point in W, m.
    R : ndarray, shape (N, 3, 3)
        Tool orientation (axes as columns).
    jacobian : ndarray, shape (N, 6, nv)
        World-aligned geometric Jacobian of the tool point, rows (vx, vy, vz, wx, wy, wz),
        as :meth:`Robot.tool_jacobian` (m/rad, rad/rad).
    """

    p_m: Array
    R: Array
    jacobian: Array

    def twist(self, dq: Array) -> Array:
        """Tool twist ``J dq`` (N, 6) (m/s, rad/s) for joint rates ``dq`` (N, nv) rad/s."""
        return np.einsum("nij,nj->ni", self.jacobian, dq)

    def joint_torque(self, wrench: Array) -> Array:
        """``J^T wrench`` (N, nv) N m of a wrench (N, 6) (N, N m) on the twist's axes at the tool point."""
        return np.einsum("nij,ni->nj", self.jacobian, wrench)


class BatchKinematics:
    """Forward kinematics of a :class:`Robot`'s tool frame, vectorised over configurations.

    Each joint's transform from its parent, ``jointPlacement * Rot_axis(q)``, is affine in
    ``(cos q, sin q)``: ``L(q) = L0 + cos q L1 + sin q L2`` with constant 4 x 4 matrices, so
    the transforms of all joints and configurations are built by three products, and the
    chain ``oMi = oMparent L_i`` is one stacked 4 x 4 ``matmul`` per joint.

    Parameters
    ----------
    robot : Robot
        Its ``model`` is read once (joint placements and axes, the tool frame); nothing of it
        is modified and ``robot.data`` is not used.

    Raises
    ------
    ValueError
        The model has a joint that is not revolute about a joint-frame axis.
    """

    def __init__(self, robot: Robot) -> None:
        model = robot.model
        self.nv, nj = robot.nv, model.njoints - 1
        L = np.zeros((3, nj, 4, 4))  # L0, L1, L2 of each joint
        axes, parents, iq, unbounded, iv = [], [], [], [], []
        for j in range(1, model.njoints):
            jm = model.joints[j]
            kind = _REVOLUTE_AXES.get(jm.shortname())
            if kind is None:
                raise ValueError(f"{robot.name}: joint {model.names[j]!r} is a {jm.shortname()}; batched kinematics "
                                 f"supports revolute joints about a joint axis ({', '.join(_REVOLUTE_AXES)})")
            axis, ub = kind
            e = np.eye(3)[axis]
            M = model.jointPlacements[j]
            # Rot_axis(q) = e e^T + cos q (I - e e^T) + sin q [e]x
            for m, R_q in enumerate((np.outer(e, e), np.eye(3) - np.outer(e, e), skew(e))):
                L[m, j - 1, :3, :3] = M.rotation @ R_q
            L[0, j - 1, :3, 3], L[0, j - 1, 3, 3] = M.translation, 1.0
            axes.append(axis)
            parents.append(int(model.parents[j]))
            iq.append(jm.idx_q)
            unbounded.append(ub)
            iv.append(jm.idx_v)
        self._nj = nj
        self._L0, self._L1, self._L2 = L[:, :, None]  # (nj, 1, 4, 4): broadcast over configurations
        self._parents, self._axes = tuple(parents), np.array(axes)
        # cos q and sin q of every joint: columns of Q (angles) or stored (cos, sin) pairs.
        iq, ub = np.array(iq), np.array(unbounded, dtype=bool)
        self._cos_angle, self._cos_stored, self._sin_stored = iq[~ub], iq[ub], iq[ub] + 1
        self._bounded, self._unbounded = np.flatnonzero(~ub), np.flatnonzero(ub)
        self._all_bounded = bool(np.array_equal(iq, np.arange(robot.nq)) and not ub.any())
        self._iv = np.array(iv)
        tool = model.frames[robot.tool_frame_id]
        self._tool_joint = int(tool.parentJoint)
        self._tool = tool.placement.homogeneous.copy()
        chain, j = [], self._tool_joint
        while j > 0:
            chain.append(j - 1)
            j = parents[j - 1]
        self._moving = np.array(sorted(chain), dtype=np.intp)  # the joints (0-based) that move the tool
        self._every_joint_moves = bool(np.array_equal(self._iv[self._moving], np.arange(self.nv)))
        # joint_torque's constants. Each chain joint's world rotation is kept with its columns in the order
        # (u, w, axis), (u, w, axis) cyclic, and its origin as a fourth column (n, 3, 4): Rot_axis(q) mixes u and w
        # as one complex product, (R_u + i R_w) = exp(-i q) (A_u + i A_w), A = R_parent M_rotation, while the pair
        # (axis + i origin) is multiplied by 1. The parent's column order is folded into the constant 4 x 4
        # [[M_rotation P, M_translation], [0, 1]] (its rows permuted): one product gives A and the origin.
        order = {j: np.roll(np.arange(3), -(axes[j] + 1)) for j in self._moving.tolist()}  # (u, w, axis)
        self._chain = []
        for j in self._moving.tolist():
            placement, parent = model.jointPlacements[j + 1], parents[j]
            K = np.eye(4)
            K[:3, :3], K[:3, 3] = placement.rotation[:, order[j]], placement.translation
            back = np.arange(3) if parent == 0 else order[parent - 1]  # the parent's stored columns
            self._chain.append((j, parent, np.ascontiguousarray(K[np.r_[back, 3]])))
        self._scratch: tuple | None = None  # joint_torque's arrays for the latest batch size
        self._tool_h = (np.r_[tool.placement.translation[order[self._tool_joint - 1]], 1.0] if chain
                        else np.r_[0.0, 0.0, 0.0, 1.0])

    def __call__(self, q: Array) -> ToolKinematics:
        """Tool pose and Jacobian of configurations ``q`` (N, nq) (or (nq,): N = 1)."""
        Q = np.atleast_2d(np.asarray(q, dtype=float))
        if Q.shape[0] <= _BLOCK:
            return self._block(Q)
        blocks = [self._block(Q[i:i + _BLOCK]) for i in range(0, Q.shape[0], _BLOCK)]
        return ToolKinematics(*(np.concatenate([getattr(b, f) for b in blocks]) for f in ("p_m", "R", "jacobian")))

    def _block(self, Q: Array) -> ToolKinematics:
        n = Q.shape[0]
        if self._all_bounded:  # angles are the columns of Q
            c, s = np.cos(Q.T), np.sin(Q.T)
        else:
            c, s = np.empty((self._nj, n)), np.empty((self._nj, n))
            c[self._bounded], s[self._bounded] = np.cos(Q[:, self._cos_angle].T), np.sin(Q[:, self._cos_angle].T)
            c[self._unbounded], s[self._unbounded] = Q[:, self._cos_stored].T, Q[:, self._sin_stored].T
        L = c[:, :, None, None] * self._L1  # (nj, n, 4, 4): L0 + cos q L1 + sin q L2, in place
        L += self._L0
        L += s[:, :, None, None] * self._L2
        T = np.empty((self._nj + 1, n, 4, 4))  # T[j]: world transform of joint j (0: the universe)
        T[0] = np.eye(4)
        for j, parent in enumerate(self._parents, start=1):
            np.matmul(T[parent], L[j - 1], out=T[j])
        tool = T[self._tool_joint] @ self._tool
        p, R = tool[:, :3, 3], tool[:, :3, :3]
        moving = self._moving + 1  # the joints that move the tool, in T
        a = T[moving, :, :3, self._axes[self._moving]]  # (joints, n, 3): world axes of the joints
        columns = np.concatenate([cross3(a, p - T[moving, :, :3, 3]), a], axis=2)  # (joints, n, 6)
        if self._every_joint_moves:
            J = columns.transpose(1, 2, 0)  # (n, 6, nv), a view
        else:
            J = np.zeros((n, 6, self.nv))
            J[:, :, self._iv[self._moving]] = columns.transpose(1, 2, 0)
        return ToolKinematics(np.ascontiguousarray(p), np.ascontiguousarray(R), J)

    def _torque_scratch(self, n: int) -> tuple:
        """:meth:`joint_torque`'s arrays for ``n`` runs and its steps down the chain, made once per batch size.

        ``factor`` (nv, n, 3, 2): per joint and run the factors (exp(-i q), 1) of each row's complex pairs
        (u + i w, axis + i origin); ``H`` (joints, n, 3, 4): per chain joint and run its world rotation
        (columns u, w, axis) and origin; ``A`` (3 n, 4) the product with the parent's. Per joint the step
        (the parent's H as (3 n, 4) or None at the base, the constant, the pairs to rotate, their factors,
        the joint's pairs in H), all views made here, not per tick.
        """
        if self._scratch is not None and self._scratch[0] == n:
            return self._scratch[1]
        factor = np.empty((self.nv, n, 3, 2), dtype=complex)
        factor[..., 1] = 1.0
        H, A = np.empty((len(self._chain), n, 3, 4)), np.empty((3 * n, 4))
        steps, slot = [], {}
        for k, (j, parent, K) in enumerate(self._chain):
            if parent == 0:  # the placement alone: constant, broadcast over runs
                steps.append((None, None, K[None, :3].view(complex), factor[j], H[k].view(complex)))
            else:
                steps.append((H[slot[parent]].reshape(3 * n, 4), K, A.reshape(n, 3, 4).view(complex), factor[j],
                              H[k].view(complex)))
            slot[j + 1] = k
        arrays = (factor.real[..., 0], factor.imag[..., 0], H, A, steps, H[slot[self._tool_joint]].reshape(3 * n, 4))
        self._scratch = (n, arrays)
        return arrays

    def joint_torque(self, q: Array, wrench: Array) -> Array:
        """``J(q)^T wrench`` (nv, n) N m of configurations as columns ``q`` (nq, n) and wrenches (n, 6) (N, N m)
        on the twist's axes at the tool point: :meth:`ToolKinematics.joint_torque` of ``self(q.T)``, to round-off.

        Only what the torque needs (the joints' world axes and origins, the tool point), in two NumPy
        calls per joint (a product with the parent's transform, a complex product for the joint's
        rotation): the torque-level law's per-tick term, where a batch needs neither the tool's
        rotation nor the Jacobian. Column j of the Jacobian is ``(a_j x (p - o_j), a_j)``, so
        ``tau_j = a_j . ((p - o_j) x f + m)``. Its arrays are kept between calls of the same batch size
        (:meth:`_torque_scratch`): one instance per thread.
        """
        q = np.asarray(q, dtype=float)
        wrench = np.asarray(wrench, dtype=float)
        if not self._all_bounded:  # (cos, sin) storage: the general path
            return self(q.T).joint_torque(wrench).T
        n, k_joints = q.shape[1], len(self._chain)
        if not k_joints:
            return np.zeros((self.nv, n), order="F")
        cos, minus_sin, H, A, steps, tool = self._torque_scratch(n)
        cos[...] = np.cos(q)[..., None]
        np.negative(np.sin(q)[..., None], out=minus_sin)
        for flat, K, pairs, factor, out in steps:  # down the chain
            if flat is not None:
                np.matmul(flat, K, out=A)  # [R_parent M_rotation P, R_parent t + o_parent], (3 n, 4)
            np.multiply(pairs, factor, out=out)
        p = tool @ self._tool_h  # (3 n,): the tool point of each run
        d = p.reshape(n, 3) - H[..., 3]  # (joints, n, 3): from each joint's origin to the tool point
        f = wrench[:, :3]
        moment = cross3(d, f)  # (p - o_j) x f + m
        moment += wrench[:, 3:]
        tau = np.einsum("knc,knc->nk", H[..., 2], moment).T  # (joints, n), Fortran order as Pinocchio's arrays
        if self._every_joint_moves:
            return tau
        out = np.zeros((self.nv, n), order="F")
        out[self._iv[self._moving]] = tau
        return out


class ArmKinematics:
    """Tool kinematics of M configurations (M, nq): Pinocchio one configuration at a time for a few
    (about 5 us each, against tens of NumPy calls for :class:`BatchKinematics`), the batched NumPy
    kinematics for more (about 1.3 us each at 256), and Pinocchio always for an arm it does not support.
    The two agree to round-off (tests/test_robot.py). One per arm: :func:`kinematics_of`."""

    #: Up to this many configurations, Pinocchio's serial calls are the faster.
    SMALL = 8

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        try:
            self.batch: BatchKinematics | None = BatchKinematics(robot)
        except ValueError:
            self.batch = None
        model = robot.model
        #: The configuration is a plain vector: ``pin.integrate`` is ``q + v``, ``pin.difference`` ``q1 - q0``.
        self.euclidean = model.nq == model.nv and all(jm.shortname() in _EUCLIDEAN_JOINTS for jm in model.joints[1:])

    def __call__(self, q: Array) -> ToolKinematics:
        q = np.atleast_2d(np.asarray(q, dtype=float))
        if self.batch is not None and q.shape[0] > self.SMALL:
            return self.batch(q)
        robot = self.robot
        model, data, fid, lwa = robot.model, robot.data, robot.tool_frame_id, pin.LOCAL_WORLD_ALIGNED
        m = q.shape[0]
        p, R, J = np.empty((m, 3)), np.empty((m, 3, 3)), np.empty((m, 6, robot.nv))
        for i in range(m):
            J[i] = pin.computeFrameJacobian(model, data, q[i], fid, lwa)  # forward kinematics included
            placement = pin.updateFramePlacement(model, data, fid)
            p[i], R[i] = placement.translation, placement.rotation
        return ToolKinematics(p, R, J)

    def joint_torque(self, q: Array, wrench: Array) -> Array:
        """``J(q)^T wrench`` (nv, n) N m of configurations as columns ``q`` (nq, n) and wrenches (n, 6) (N, N m)
        on the twist's axes at the tool point: Pinocchio's ``computeFrameJacobian`` per column for a few
        (or an arm the batched kinematics does not support), :meth:`BatchKinematics.joint_torque` for more."""
        n = q.shape[1]
        if self.batch is not None and n > self.SMALL:
            return self.batch.joint_torque(q, wrench)
        robot = self.robot
        model, data, fid, lwa = robot.model, robot.data, robot.tool_frame_id, pin.LOCAL_WORLD_ALIGNED
        jacobian = pin.computeFrameJacobian
        if n == 1:  # one run (simulate): no loop
            return wrench[0].dot(jacobian(model, data, q[:, 0], fid, lwa))[:, None]
        tau = np.empty((robot.nv, n), order="F")
        for i in range(n):
            tau[:, i] = wrench[i].dot(jacobian(model, data, q[:, i], fid, lwa))
        return tau


_KINEMATICS: weakref.WeakKeyDictionary[Robot, ArmKinematics] = weakref.WeakKeyDictionary()


def kinematics_of(robot: Robot) -> ArmKinematics:
    """The tool kinematics of ``robot``'s configurations (M, nq) -> :class:`ToolKinematics` (one per arm, cached)."""
    kin = _KINEMATICS.get(robot)
    if kin is None:
        kin = _KINEMATICS[robot] = ArmKinematics(robot)
    return kin


def tool_kinematics(robot: Robot, q: Array) -> ToolKinematics:
    """Tool pose and Jacobian of configurations ``q`` (N, nq) (:func:`kinematics_of` the arm)."""
    return kinematics_of(robot)(np.asarray(q, dtype=float).reshape(-1, robot.nq))


def kinetic_energy(robot: Robot, q: Array, dq: Array) -> Array:
    """``0.5 dq^T M(q) dq`` (K,) J of K states ``q`` (K, nq), ``dq`` (K, nv), rotor inertia included.

    ``M dq`` is the RNEA of a gravity-free copy of the model at zero velocity and acceleration
    ``dq``, for all states in one ``pinocchio.rneaInParallel`` call.
    """
    model = robot.model.copy()
    model.gravity = pin.Motion.Zero()
    q, dq = np.asarray(q, dtype=float).reshape(-1, robot.nq), np.asarray(dq, dtype=float).reshape(-1, robot.nv)
    if not q.shape[0]:
        return np.zeros(0)
    m_dq = pin.rneaInParallel(1, pin.ModelPool(model, 2), np.asfortranarray(q.T), np.zeros(dq.T.shape, order="F"),
                              np.asfortranarray(dq.T))
    return 0.5 * np.einsum("kj,jk->k", dq, m_dq.reshape(robot.nv, -1))  # (nv,) when K = 1

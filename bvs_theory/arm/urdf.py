"""URDF export of a :class:`~bvs_theory.arm.robot.Robot` (``bvs robot urdf puma560 > puma560.urdf``).

The file holds the kinematics, inertias, joint limits and the flange and tool frames; any
URDF tool (Pinocchio's ``buildModelFromXML`` among them) loads it back with the same
dynamics. Rotor inertia (Pinocchio's ``armature``) has no URDF element: it is written in an
XML comment and must be restored after loading.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from bvs_theory.arm.robot import Robot, load_robot

__all__ = ["robot_to_urdf", "urdf_text"]


_URDF_AXES = {"X": "1 0 0", "Y": "0 1 0", "Z": "0 0 1"}


def _num(*xs: float) -> str:
    """Shortest round-trip decimal form of floats (``-0`` written as ``0``)."""
    return " ".join(repr(float(x) + 0.0) for x in xs)


def _origin(M: pin.SE3) -> str:
    return f'<origin xyz="{_num(*M.translation)}" rpy="{_num(*pin.rpy.matrixToRpy(M.rotation))}"/>'


def robot_to_urdf(robot: Robot) -> str:
    """URDF (string) of the robot's kinematics, inertias, limits, flange and tool frames.

    Supports revolute (RX/RY/RZ/unaligned), continuous (RUBX/Y/Z) and prismatic (PX/PY/PZ)
    joints in a tree. No geometry. Rotor inertia (``model.armature``) has no URDF element: it
    is written in an XML comment and must be restored after loading, e.g.
    ``model = pinocchio.buildModelFromXML(text); model.armature = robot.model.armature``.
    Infinite effort / velocity limits are written as 1e6 (URDF needs numbers).
    """
    m = robot.model
    link = ["base_link"]
    for j in range(1, m.njoints):  # name of the joint's body frame if it is the joint frame
        body = [f.name for f in m.frames if f.type == pin.FrameType.BODY and f.parentJoint == j
                and f.placement.isIdentity()]
        ok = body and body[0] not in (*link, "flange", "tool")
        link.append(body[0] if ok else f"{m.names[j]}_link")
    armature = _num(*m.armature)
    out = ['<?xml version="1.0"?>', f'<robot name="{robot.name}">',
           "  <!-- exported by bvs_theory.arm.urdf.robot_to_urdf; units SI -->",
           f"  <!-- armature (rotor inertia, kg m^2), not representable in URDF: {armature} -->",
           '  <link name="base_link"/>']
    for j in range(1, m.njoints):
        jm, Y = m.joints[j], m.inertias[j]
        short = jm.shortname().removeprefix("JointModel")
        if short == "RevoluteUnaligned":
            kind, axis = "revolute", _num(*jm.axis)
        elif short[:-1] in ("R", "RUB", "P"):
            kind = {"R": "revolute", "RUB": "continuous", "P": "prismatic"}[short[:-1]]
            axis = _URDF_AXES[short[-1]]
        else:
            raise ValueError(f"robot_to_urdf: joint type {jm.shortname()} is not supported")
        I = Y.inertia
        out += [f'  <link name="{link[j]}">', "    <inertial>",
                f'      <origin xyz="{_num(*Y.lever)}" rpy="0 0 0"/>', f'      <mass value="{_num(Y.mass)}"/>',
                f'      <inertia ixx="{_num(I[0, 0])}" ixy="{_num(I[0, 1])}" ixz="{_num(I[0, 2])}" '
                f'iyy="{_num(I[1, 1])}" iyz="{_num(I[1, 2])}" izz="{_num(I[2, 2])}"/>',
                "    </inertial>", "  </link>",
                f'  <joint name="{m.names[j]}" type="{kind}">', f"    {_origin(m.jointPlacements[j])}",
                f'    <parent link="{link[m.parents[j]]}"/>', f'    <child link="{link[j]}"/>',
                f'    <axis xyz="{axis}"/>']
        eff = m.effortLimit[jm.idx_v] if np.isfinite(m.effortLimit[jm.idx_v]) else 1e6
        vel = m.velocityLimit[jm.idx_v] if np.isfinite(m.velocityLimit[jm.idx_v]) else 1e6
        bounds = "" if kind == "continuous" else (
            f'lower="{_num(m.lowerPositionLimit[jm.idx_q])}" upper="{_num(m.upperPositionLimit[jm.idx_q])}" ')
        out += [f'    <limit {bounds}effort="{_num(eff)}" velocity="{_num(vel)}"/>', "  </joint>"]
    for fid in (robot.flange_frame_id, robot.tool_frame_id):
        fr = m.frames[fid]
        out += [f'  <link name="{fr.name}"/>', f'  <joint name="{fr.name}_joint" type="fixed">',
                f"    {_origin(fr.placement)}", f'    <parent link="{link[fr.parentJoint]}"/>',
                f'    <child link="{fr.name}"/>', "  </joint>"]
    return "\n".join([*out, "</robot>", ""])


def urdf_text(name: str, **load_kwargs: object) -> str:
    """URDF of ``load_robot(name, **load_kwargs)`` (for ``bvs robot urdf puma560``)."""
    return robot_to_urdf(load_robot(name, **load_kwargs))  # type: ignore[arg-type]

"""KUKA LBR iiwa 14 R820 from KUKA's published geometry.

Datasheet (KUKA LBR iiwa 7 R800 / 14 R820 specification): base → axis 2 0.360 m,
axis 2 → axis 4 0.420 m, axis 4 → axis 6 0.400 m, axis 6 → flange 0.126 m (reach 820 mm
at the wrist point); axis ranges ±170°, ±120°, ±170°, ±120°, ±170°, ±120°, ±175°;
maximum speeds 85, 85, 100, 75, 130, 135, 135 °/s.

The paper's Table 1 (340/740/400/126/126 mm) contradicts this datasheet; labarm follows the
datasheet (see docs/kinematics.md).

Joint frames are placed as in the widely used iiwa description (the one that ships with
pybullet as ``kuka_iiwa/model.urdf``): the same axis signs (A4 turns about −y at home),
so q means the same thing in labarm, that URDF, and KUKA's controller.

KUKA publishes no acceleration or jerk limits; labarm assumes the conservative values below
(used by trajectory timing and the servo loop) and says so in the docs.
"""

from __future__ import annotations

import math

import numpy as np

from labarm.errors import InputError
from labarm.robot import Capsule, JointSpec, RobotModel, chain_model
from labarm.robots.grippers import GRIPPERS, gripper_capsules, hand_e_capsules
from labarm.robots.hand_e import HAND_E_STROKE_M, hand_e_transform

__all__ = ["iiwa14", "IIWA14_VELOCITY_LIMITS_DEG_S", "IIWA14_LIMITS_DEG"]

D_BASE_A2 = 0.360
D_A2_A4 = 0.420
D_A4_A6 = 0.400
D_A6_FLANGE = 0.126

IIWA14_LIMITS_DEG = (170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 175.0)
IIWA14_VELOCITY_LIMITS_DEG_S = (85.0, 85.0, 100.0, 75.0, 130.0, 135.0, 135.0)
IIWA14_ACCEL_LIMITS_RAD_S2 = (3.0, 3.0, 3.5, 3.5, 5.0, 5.0, 5.0)  # assumed, not published
IIWA14_JERK_LIMITS_RAD_S3 = (15.0, 15.0, 17.5, 17.5, 25.0, 25.0, 25.0)  # assumed, not published

_PI = math.pi
# (xyz in parent joint frame, rpy) of each joint frame; axis is local z for all seven.
# Splits of the datasheet distances: 0.1575 + 0.2025 = 0.360, 0.2045 + 0.2155 = 0.420,
# 0.1845 + 0.2155 = 0.400, 0.081 + 0.045 = 0.126.
_FRAMES = (
    ((0.0, 0.0, 0.1575), (0.0, 0.0, 0.0)),
    ((0.0, 0.0, D_BASE_A2 - 0.1575), (_PI / 2, 0.0, _PI)),
    ((0.0, 0.2045, 0.0), (_PI / 2, 0.0, _PI)),
    ((0.0, 0.0, D_A2_A4 - 0.2045), (_PI / 2, 0.0, 0.0)),
    ((0.0, 0.1845, 0.0), (-_PI / 2, _PI, 0.0)),
    ((0.0, 0.0, D_A4_A6 - 0.1845), (_PI / 2, 0.0, 0.0)),
    ((0.0, 0.081, 0.0), (-_PI / 2, _PI, 0.0)),
)
_LINK7_TO_FLANGE = D_A6_FLANGE - 0.081  # 0.045 m

# Link capsules in each joint frame (after the joint), radii from the outline drawings.
_CAPSULES = (
    Capsule(0, (0.0, 0.0, 0.03), (0.0, 0.0, 0.12), 0.09, "link0"),
    Capsule(1, (0.0, 0.0, 0.0), (0.0, -0.03, 0.16), 0.075, "link1"),
    Capsule(2, (0.0, 0.0, 0.0), (0.0, 0.07, 0.04), 0.075, "link2"),
    Capsule(3, (0.0, 0.0, 0.0), (0.0, 0.03, 0.17), 0.07, "link3"),
    Capsule(4, (0.0, 0.0, 0.0), (0.0, 0.07, 0.03), 0.07, "link4"),
    Capsule(5, (0.0, 0.0, 0.0), (0.0, 0.02, 0.13), 0.065, "link5"),
    Capsule(6, (0.0, 0.0, -0.01), (0.0, 0.04, 0.0), 0.065, "link6"),
    Capsule(7, (0.0, 0.0, 0.0), (0.0, 0.0, 0.035), 0.05, "link7"),
)


def iiwa14(tool: str | None = None) -> RobotModel:
    """The KUKA LBR iiwa 14 R820 as a :class:`RobotModel`.

    Args:
        tool: None (end effector = media flange), "hand_e" (Robotiq Hand-E, TCP between
            the fingertips, 146 mm from the flange) or another gripper of
            :data:`labarm.robots.GRIPPERS` ("robotiq_2f140": 140 mm stroke, for plates).
    """
    joints = []
    for i, ((xyz, rpy), lim, vel, acc, jerk) in enumerate(
        zip(_FRAMES, IIWA14_LIMITS_DEG, IIWA14_VELOCITY_LIMITS_DEG_S, IIWA14_ACCEL_LIMITS_RAD_S2, IIWA14_JERK_LIMITS_RAD_S3)
    ):
        joints.append(
            JointSpec(
                name=f"iiwa_joint_{i + 1}",
                type="revolute",
                xyz=xyz,
                rpy=rpy,
                axis=(0.0, 0.0, 1.0),
                lower=-math.radians(lim),
                upper=math.radians(lim),
                velocity=math.radians(vel),
                acceleration=acc,
                jerk=jerk,
            )
        )
    T_l7_flange = np.eye(4)
    T_l7_flange[2, 3] = _LINK7_TO_FLANGE
    model = chain_model("kuka_iiwa14_r820", joints, T_last_flange=T_l7_flange, capsules=_CAPSULES, base_link="iiwa_link_0", tip_link="iiwa_flange")
    if tool is None:
        return model
    if tool == "hand_e":
        return model.with_tool(hand_e_transform(), name="robotiq_hand_e", capsules=hand_e_capsules(model.dof + 1), stroke_m=HAND_E_STROKE_M)

    if tool in GRIPPERS:
        g = GRIPPERS[tool]
        T = np.eye(4)
        T[2, 3] = g.tcp_z_m
        return model.with_tool(T, name=g.name, capsules=gripper_capsules(g, model.dof + 1), stroke_m=g.stroke_m)
    raise InputError(f"tool: expected None or one of {sorted(GRIPPERS)}, got {tool!r}")

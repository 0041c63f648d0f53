"""Concrete robot models: the KUKA LBR iiwa 14 R820 and the Robotiq Hand-E tool."""

from pathlib import Path

from labarm.robots.grippers import GRIPPERS, GripperSpec, gripper, gripper_capsules, hand_e_capsules
from labarm.robots.hand_e import HAND_E_STROKE_M, HAND_E_TCP_Z_M, hand_e_transform
from labarm.robots.iiwa14 import iiwa14

# pybullet's kuka_iiwa/model.urdf, verbatim: the independent description tests compare iiwa14() with
IIWA_REFERENCE_URDF: Path = Path(__file__).resolve().parent / "urdf" / "kuka_iiwa.urdf"

__all__ = ["GRIPPERS", "GripperSpec", "gripper", "gripper_capsules", "iiwa14", "IIWA_REFERENCE_URDF", "hand_e_transform", "hand_e_capsules", "HAND_E_TCP_Z_M", "HAND_E_STROKE_M"]

"""Concrete robot models: the KUKA LBR iiwa 14 R820 and the Robotiq Hand-E tool."""

from labarm.robots.hand_e import HAND_E_STROKE_M, HAND_E_TCP_Z_M, hand_e_capsules, hand_e_transform
from labarm.robots.iiwa14 import iiwa14

__all__ = ["iiwa14", "hand_e_transform", "hand_e_capsules", "HAND_E_TCP_Z_M", "HAND_E_STROKE_M"]

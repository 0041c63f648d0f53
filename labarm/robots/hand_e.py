"""Robotiq Hand-E parallel gripper as a tool at the flange.

Dimensions from Robotiq's published Hand-E data (instruction manual, mechanical
specifications): body 111 mm high above the ISO 9409-1-50-4-M6 coupling incl. the coupling,
standard fingers, TCP 146 mm from the coupling face on the gripper axis (between the
fingertips), stroke 0–50 mm (25 mm per finger), 1.0 kg. Its collision capsules are
:func:`labarm.robots.grippers.hand_e_capsules` (the gripper specs build on these figures).
The TCP frame keeps the flange orientation: z along the approach direction (out of the
flange), fingers closing along y.
"""

from __future__ import annotations

import numpy as np

__all__ = ["HAND_E_TCP_Z_M", "HAND_E_STROKE_M", "HAND_E_BODY_Z_M", "HAND_E_MASS_KG", "hand_e_transform"]

HAND_E_TCP_Z_M = 0.146  # flange → TCP between the fingertips, along the flange z axis
HAND_E_BODY_Z_M = 0.111  # flange → finger base (top of the body incl. coupling)
HAND_E_STROKE_M = 0.050  # total finger opening
HAND_E_MASS_KG = 1.0


def hand_e_transform() -> np.ndarray:
    """T_flange_tcp of the Hand-E (4, 4)."""
    T = np.eye(4)
    T[2, 3] = HAND_E_TCP_Z_M
    return T

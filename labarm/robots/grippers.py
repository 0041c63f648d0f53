"""Parallel grippers a scenario can put on the flange (``robot.gripper``), as data.

Each :class:`GripperSpec` holds the published figures the model needs: stroke, the TCP and the
finger-base distance from the coupling face, mass, grip force and closing speed, and the
fingertip pad; :func:`gripper_capsules` gives its collision capsules (open fingers) in the
flange frame. The TCP frame keeps the flange orientation: z along the approach direction
(out of the flange), fingers closing along y.

* ``hand_e`` — Robotiq Hand-E (instruction manual, mechanical specifications): stroke
  0–50 mm, TCP 146 mm from the coupling face, body 111 mm high incl. the coupling, 1.0 kg,
  20–185 N, up to 150 mm/s. It takes bottles and vials (≤ 45 mm across) but not a
  microplate's 85.48 mm.
* ``robotiq_2f140`` — Robotiq 2F-140 (2F-85/2F-140 instruction manual, §6.1 specifications):
  stroke 0–140 mm, grip force 10–125 N, closing speed 30–250 mm/s, 1.0 kg. Modelled as a
  parallel-jaw gripper in its parallel (fingertip) grip: the real fingertips ride a four-bar
  linkage whose circular path raises them by a few millimetres as they close (Robotiq's
  vertical-motion note); the model keeps them at the open fingertips' height, TCP 205 mm
  from the coupling face (between the fingertip pads), body 140 mm. It spans a plate's short
  side (85.48 mm) from above, fingers on the long sides.
"""

from __future__ import annotations

from dataclasses import dataclass

from labarm.errors import InputError
from labarm.robot import Capsule
from labarm.robots.hand_e import HAND_E_BODY_Z_M, HAND_E_MASS_KG, HAND_E_STROKE_M, HAND_E_TCP_Z_M

__all__ = ["GripperSpec", "GRIPPERS", "HAND_E", "ROBOTIQ_2F140", "gripper", "gripper_capsules", "hand_e_capsules"]


@dataclass(frozen=True)
class GripperSpec:
    """A parallel gripper: ``stroke_m`` (full opening), ``tcp_z_m`` (coupling face → TCP between
    the fingertips), ``body_z_m`` (coupling face → finger base), ``mass_kg``, ``force_max_n``
    (grip force of the pair), ``speed_max_m_s`` (closing speed of the pair), ``pad_m``
    (x width, y thickness, z length of one fingertip pad), ``body_radius_m`` of its collision
    capsule, ``source`` (where the figures come from), ``pad_below_tcp_m`` (how far the pads
    reach beyond the TCP along the approach)."""

    name: str
    stroke_m: float
    tcp_z_m: float
    body_z_m: float
    mass_kg: float
    force_max_n: float
    speed_max_m_s: float
    pad_m: tuple[float, float, float]
    body_radius_m: float
    source: str
    pad_below_tcp_m: float = 0.010

    @property
    def pad_center_z_m(self) -> float:
        """Pad centre along the flange z (the pad ends ``pad_below_tcp_m`` below the TCP)."""
        return self.tcp_z_m + self.pad_below_tcp_m - self.pad_m[2] / 2


HAND_E = GripperSpec("robotiq_hand_e", HAND_E_STROKE_M, HAND_E_TCP_Z_M, HAND_E_BODY_Z_M, HAND_E_MASS_KG, 185.0, 0.150, (0.020, 0.008, 0.045), 0.045,
                     "Robotiq Hand-E instruction manual, mechanical specifications")
ROBOTIQ_2F140 = GripperSpec("robotiq_2f140", 0.140, 0.205, 0.140, 1.0, 125.0, 0.250, (0.027, 0.008, 0.040), 0.055,
                            "Robotiq 2F-85/2F-140 instruction manual, §6.1 (parallel grip; TCP at the open fingertips)", 0.004)

# scenario name → spec
GRIPPERS: dict[str, GripperSpec] = {"hand_e": HAND_E, "robotiq_2f140": ROBOTIQ_2F140}


def gripper(name: str) -> GripperSpec:
    """The spec of a gripper by its scenario name or model name (``hand_e`` / ``robotiq_hand_e``)."""
    for key, g in GRIPPERS.items():
        if name in (key, g.name):
            return g

    raise InputError(f"gripper: unknown {name!r}; known: {sorted(GRIPPERS)}")


def gripper_capsules(g: GripperSpec, flange_frame: int) -> tuple[Capsule, ...]:
    """Collision capsules of the body and the open fingers in the flange frame: per finger two
    capsules side by side covering its pad (width × thickness, from the finger base to the pad's
    end), so an object as wide as the stroke less a few millimetres passes between them."""
    px, py, _ = g.pad_m
    r = py / 2 + 0.0015
    y = g.stroke_m / 2 + py / 2
    tip = g.tcp_z_m + g.pad_below_tcp_m - r  # the capsule ends where the pads do
    caps = [Capsule(flange_frame, (0.0, 0.0, 0.015), (0.0, 0.0, g.body_z_m - g.body_radius_m + 0.01), g.body_radius_m, "tool_body")]
    for side, sgn in (("left", 1.0), ("right", -1.0)):
        for k, x in enumerate((px / 2 - r, r - px / 2)):
            caps.append(Capsule(flange_frame, (x, sgn * y, g.body_z_m), (x, sgn * y, tip), r, f"tool_finger_{side}_{k}"))
    return tuple(caps)


def hand_e_capsules(flange_frame: int) -> tuple[Capsule, ...]:
    """Collision capsules of the Hand-E body and (open) fingers in the flange frame: two per
    finger, side by side over its 20 × 8 mm pad, from the finger base to the pad's end 10 mm
    beyond the TCP (:func:`gripper_capsules` of :data:`HAND_E`) — a 45 mm bottle passes between
    the open fingers (50 mm)."""
    return gripper_capsules(HAND_E, flange_frame)

"""MuJoCo simulation of the lab (the only labarm package that imports ``mujoco``).

>>> from labarm.sim import LabSim
>>> sim = LabSim()                        # default scenario, iiwa14 + Hand-E
>>> sim.step(sim.q, gripper_width_m=0.05, duration_s=0.01)
>>> rgb, depth = sim.render("scene")      # (480, 640, 3) uint8, (480, 640) float32 m

See ``docs/sim.md``.
"""

from labarm.scenario import Circular, Linear, RandomWalk
from labarm.sim._backend import GL_BACKEND, choose_gl_backend
from labarm.sim.mjcf import IIWA14_GAINS, IIWA14_INERTIALS, IIWA14_TORQUE_LIMITS_NM, SceneXML, ServoGains, build_scene_xml
from labarm.sim.world import Contact, LabSim

__all__ = [
    "LabSim",
    "Contact",
    "Linear",
    "Circular",
    "RandomWalk",
    "build_scene_xml",
    "SceneXML",
    "ServoGains",
    "IIWA14_GAINS",
    "IIWA14_INERTIALS",
    "IIWA14_TORQUE_LIMITS_NM",
    "GL_BACKEND",
    "choose_gl_backend",
]

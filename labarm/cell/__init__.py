"""The Cell: robot + cameras with mounts + world model + clock, over the control Protocols.

Skills (:mod:`labarm.skills`) act on a :class:`Cell` and touch hardware only through its
Protocols, so the same task runs on :class:`SimCell` (MuJoCo) or a ROS 2 / real cell.
"""

from labarm.cell.cell import Cell, CellCamera, CommandState, CommandTap
from labarm.cell.world import GraspSpec, ObjectBelief, ObjectSpec, PlanarPerception, Station, WorldModel, world_from_scenario

__all__ = [
    "Cell",
    "CellCamera",
    "CommandState",
    "CommandTap",
    "GraspSpec",
    "ObjectBelief",
    "ObjectSpec",
    "PlanarPerception",
    "Station",
    "WorldModel",
    "world_from_scenario",
    "SimCell",
    "SimTruth",
    "SimRobot",
    "SimCamera",
    "VisionPoseSource",
]


def __getattr__(name: str):
    # the simulated cell imports labarm.sim (MuJoCo) only when asked for
    if name in ("SimCell", "SimTruth", "SimRobot", "SimCamera", "VisionPoseSource"):
        from labarm.cell import sim

        return getattr(sim, name)
    raise AttributeError(f"module 'labarm.cell' has no attribute {name!r}")

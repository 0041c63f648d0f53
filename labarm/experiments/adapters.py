"""The MuJoCo adapters of the control Protocols — moved to :mod:`labarm.cell.sim`.

This module re-exports them so existing imports (``labarm.experiments.runner``) keep working.
"""

from labarm.cell.sim import SimCamera, SimRobot, VisionPoseSource

__all__ = ["SimRobot", "SimCamera", "VisionPoseSource"]

"""The MuJoCo world (``labarm.sim.LabSim``) as the control loop's Protocols.

``labarm.control`` never imports the simulator; these thin adapters live in experiments:

* :class:`SimRobot` — ``read()`` from the simulated encoders, ``command()`` steps physics
  for one control period holding the set-point, ``set_gripper()``;
* :class:`SimCamera` — ``capture()`` renders RGB-D; optional frame dropping and occlusion
  (robustness scenarios) and a frame hook (the demo's video);
* :class:`VisionPoseSource` — a ``labarm.vision`` tracker/estimator as a PoseSource.

Ground truth (object poses) is never given to the controller: the adapters only expose what
a real camera and a real arm would (images, joint encoders); the runner reads truth from the
simulator separately for evaluation.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from labarm.control.protocols import CameraFrame, JointState

__all__ = ["SimRobot", "SimCamera", "VisionPoseSource"]


class SimRobot:
    """Implements :class:`labarm.control.Robot` on a ``LabSim``."""

    def __init__(self, sim, on_step: Callable[[], None] | None = None) -> None:
        self.sim = sim
        self.model = sim.robot
        self._grip = float(sim.gripper_width_m)
        self.on_step = on_step

    def read(self) -> JointState:
        return JointState(np.array(self.sim.q, float), np.array(self.sim.qd, float), float(self.sim.time_s))

    def command(self, q_cmd, qd_cmd, duration_s: float) -> None:
        self.sim.step(np.asarray(q_cmd, float), qd_cmd=np.asarray(qd_cmd, float), gripper_width_m=self._grip, duration_s=float(duration_s))
        if self.on_step is not None:
            self.on_step()

    def set_gripper(self, width_m: float) -> None:
        self._grip = float(width_m)

    @property
    def gripper_width_m(self) -> float:
        return float(self.sim.gripper_width_m)


class SimCamera:
    """Implements :class:`labarm.control.Camera` for one camera of a ``LabSim``.

    Args:
        drop: ``drop(t_s) → bool``: this frame is lost (USB hiccup); None = never.
        occlude: ``occlude(t_s) → bool``: the lens is covered (the frame is black); None = never.
        on_frame: called with every delivered :class:`CameraFrame` (video, logging).
    """

    def __init__(self, sim, name: str, drop=None, occlude=None, on_frame=None) -> None:
        self.sim = sim
        self.name = name
        self.drop = drop
        self.occlude = occlude
        self.on_frame = on_frame
        self.intrinsics = sim.intrinsics(name)

    def capture(self) -> CameraFrame | None:
        t = float(self.sim.time_s)
        if self.drop is not None and self.drop(t):
            return None
        rgb, depth = self.sim.render(self.name)
        if self.occlude is not None and self.occlude(t):
            rgb = np.zeros_like(rgb)
            depth = np.zeros_like(depth)
        frame = CameraFrame(rgb, depth, t, self.name)
        if self.on_frame is not None:
            self.on_frame(frame)
        return frame


class VisionPoseSource:
    """A ``labarm.vision`` PlanarTracker (or PlanarPoseEstimator) as a PoseSource."""

    def __init__(self, tracker) -> None:
        self.tracker = tracker
        self.last = None

    def update(self, frame: CameraFrame):
        if hasattr(self.tracker, "update"):
            r = self.tracker.update(frame.rgb, frame.depth_m, frame.t_s)
        else:
            r = self.tracker.estimate(frame.rgb, frame.depth_m)
        self.last = r
        return r

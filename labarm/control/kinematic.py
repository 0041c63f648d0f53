"""A kinematic arm: follows position set-points exactly (a legitimate plant model).

Use it to dry-run a controller without physics: each ``command(q_cmd, qd_cmd, dt)`` moves
the joints to ``q_cmd`` (clipped to the limits, as a real drive would refuse to go
further), records ``qd = (q_cmd − q)/dt`` as the measured velocity and advances the clock.
"""

from __future__ import annotations

import math

import numpy as np

from labarm._validate import check_q
from labarm.control.protocols import JointState
from labarm.errors import InputError
from labarm.robot import RobotModel

__all__ = ["KinematicRobot"]


class KinematicRobot:
    """Implements :class:`labarm.control.Robot` for ``model`` starting at ``q0`` (n,)."""

    def __init__(self, model: RobotModel, q0, t0_s: float = 0.0, gripper_width_m: float = 0.05) -> None:
        self.model = model
        self._q = check_q("q0", q0, model.dof).copy()
        self._qd = np.zeros(model.dof)
        self._t = float(t0_s)
        self._grip = float(gripper_width_m)
        self.n_limit_hits = 0  # set-points the drive had to clip

    def read(self) -> JointState:
        return JointState(self._q.copy(), self._qd.copy(), self._t)

    def command(self, q_cmd, qd_cmd, duration_s: float) -> None:
        q_cmd = check_q("q_cmd", q_cmd, self.model.dof)
        check_q("qd_cmd", qd_cmd, self.model.dof)
        if not (math.isfinite(duration_s) and duration_s > 0):
            raise InputError(f"duration_s: expected a finite value > 0, got {duration_s}")
        q_new = np.clip(q_cmd, self.model.q_lower, self.model.q_upper)
        if np.any(q_new != q_cmd):
            self.n_limit_hits += 1
        self._qd = (q_new - self._q) / duration_s
        self._q = q_new
        self._t += duration_s

    def set_gripper(self, width_m: float) -> None:
        self._grip = float(np.clip(width_m, 0.0, max(self.model.tool_stroke_m, 0.05)))

    @property
    def gripper_width_m(self) -> float:
        return self._grip

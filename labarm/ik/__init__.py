"""Inverse kinematics: the paper's damped least squares and its comparisons (§3.5, §4).

Flat API::

    from labarm import ik
    res = ik.solve(robot, T_target, q0=None, method="dls", **options)      # IKResult
    batch = ik.solve_batch(robot, T_targets, q0=None, method="dls")       # IKBatchResult
    qd = ik.differential_step(robot, q, twist, dt_s)                       # (n,) rad/s

Methods: "dls" (eq. 44, paper damping), "pinv", "transpose", "sdls", "adaptive".
"""

from labarm.ik.common import DAMPING_MODES, METHODS, IKOptions
from labarm.ik.differential import DifferentialInfo, differential_step, differential_step_info
from labarm.ik.dls import adaptive_damping, dls_step, paper_damping
from labarm.ik.nullspace import joint_limit_gradient, nullspace_projector, rest_posture_velocity
from labarm.ik.pinv import pinv_step
from labarm.ik.result import REASONS, IKBatchResult, IKResult
from labarm.ik.sdls import sdls_step
from labarm.ik.solve import solve, solve_batch
from labarm.ik.transpose import transpose_step

__all__ = [
    "solve",
    "solve_batch",
    "differential_step",
    "differential_step_info",
    "DifferentialInfo",
    "IKResult",
    "IKBatchResult",
    "IKOptions",
    "METHODS",
    "DAMPING_MODES",
    "REASONS",
    "dls_step",
    "paper_damping",
    "adaptive_damping",
    "pinv_step",
    "transpose_step",
    "sdls_step",
    "nullspace_projector",
    "joint_limit_gradient",
    "rest_posture_velocity",
]

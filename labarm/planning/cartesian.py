"""Cartesian straight-line motion through IK — the last centimetres of an approach.

The end effector moves on the straight line from its current pose to ``T_goal`` (position
linearly, orientation along the geodesic, i.e. :func:`labarm.lie.interpolate`), sampled so
that consecutive poses are at most ``step_m`` and ``step_rad`` apart. Each pose is solved by
the paper's DLS IK seeded with the previous configuration; a waypoint is accepted when IK
converges, the joint step stays below ``max_joint_step_rad`` (no flips between IK
branches), and the joint-space segment to it is collision-free.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from labarm import kinematics, lie
from labarm._validate import check_rigid
from labarm.collision import CollisionChecker
from labarm.errors import InputError
from labarm.planning.problem import PlanResult, PlanStatus
from labarm.planning.space import JointSpace
from labarm.planning.validity import MotionValidator
from labarm.robot import RobotModel

__all__ = ["CartesianOptions", "plan_cartesian"]


@dataclass(frozen=True)
class CartesianOptions:
    """step_rad: largest rotation between waypoints [0.02 rad]; max_joint_step_rad: largest
    joint change between waypoints [0.15]; tol_pos_m / tol_rot_rad: IK tolerances
    [1e-4 m, 1e-3 rad]; resolution_rad: motion check [0.01]; max_deviation_m: largest TCP
    distance from the line at the midpoint of each joint-space segment [0.002]."""

    step_rad: float = 0.02
    max_joint_step_rad: float = 0.15
    tol_pos_m: float = 1e-4
    tol_rot_rad: float = 1e-3
    resolution_rad: float = 0.01
    max_deviation_m: float = 0.002


def plan_cartesian(
    robot: RobotModel,
    checker: CollisionChecker,
    q_start,
    T_goal,
    step_m: float = 0.005,
    **options,
) -> PlanResult:
    """Joint path (K, n) moving the end effector on a straight line to ``T_goal`` (T_base_ee).

    Returns EXACT with the full line; APPROXIMATE with the valid prefix when IK fails, a
    joint jump or a collision stops the line (``reason`` says where, as a fraction of the
    line); INVALID_START when q_start is invalid.
    """
    from labarm import ik

    t0 = time.perf_counter()
    if not isinstance(checker, CollisionChecker):
        raise InputError(f"checker: expected a CollisionChecker, got {type(checker).__name__}")
    known = set(CartesianOptions.__dataclass_fields__)
    if set(options) - known:
        raise InputError(f"unknown option(s) {sorted(set(options) - known)}; known: {sorted(known)}")
    opt = CartesianOptions(**options)
    if not (math.isfinite(step_m) and step_m > 0):
        raise InputError(f"step_m: expected a positive distance in m, got {step_m!r}")
    space = JointSpace(robot)
    q0 = space.check("q_start", q_start)
    T_goal = check_rigid("T_goal", T_goal)
    if T_goal.shape != (4, 4):
        raise InputError(f"T_goal: expected one (4, 4) pose, got {T_goal.shape}")
    n = robot.dof
    if not checker.is_valid(q0):
        return PlanResult(PlanStatus.INVALID_START, np.zeros((0, n)), "start configuration is outside the limits or in collision", time_s=time.perf_counter() - t0)
    T0 = kinematics.fk(robot, q0)
    dist = float(np.linalg.norm(T_goal[:3, 3] - T0[:3, 3]))
    ang = float(lie.rotation_distance(T0[:3, :3], T_goal[:3, :3]))
    m = max(1, int(math.ceil(max(dist / step_m, ang / opt.step_rad))))
    mv = MotionValidator(checker, opt.resolution_rad)
    path = [q0]
    q = q0
    p0, p1 = T0[:3, 3], T_goal[:3, 3]
    for k in range(1, m + 1):
        s = k / m
        T_k = lie.make_transform(lie.interpolate(T0, T_goal, s)[:3, :3], p0 + s * (p1 - p0))
        res = ik.solve(robot, T_k, q0=q, method="dls", tol_position_m=opt.tol_pos_m, tol_rotation_rad=opt.tol_rot_rad, restarts=0)
        why = None
        if not res.success:
            why = f"IK did not converge at {s:.0%} of the line ({res.reason})"
        elif np.linalg.norm(res.q - q) > opt.max_joint_step_rad:
            why = f"IK jumped {np.linalg.norm(res.q - q):.3f} rad at {s:.0%} of the line (branch change or singularity)"
        elif not mv.check_motion(q, res.q):
            why = f"collision at {s:.0%} of the line"
        else:
            mid = kinematics.fk(robot, 0.5 * (q + res.q))[:3, 3]
            s_mid = s - 0.5 / m
            dev = float(np.linalg.norm(mid - (p0 + s_mid * (p1 - p0))))
            if dev > opt.max_deviation_m:
                why = f"the joint step at {s:.0%} leaves the line by {dev * 1e3:.1f} mm"
        if why is not None:
            P = np.array(path)
            return PlanResult(PlanStatus.APPROXIMATE, P, why, time_s=time.perf_counter() - t0, stats=dict(waypoints=m, reached_fraction=(k - 1) / m))
        q = res.q
        path.append(q)
    return PlanResult(PlanStatus.EXACT, np.array(path), f"straight line of {dist * 1e3:.1f} mm / {math.degrees(ang):.1f}° in {m} steps",
                      time_to_first_s=time.perf_counter() - t0, time_s=time.perf_counter() - t0, goal_index=0,
                      stats=dict(waypoints=m, reached_fraction=1.0))

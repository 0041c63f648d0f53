"""``move_to``, ``approach``, ``home``: RRT* in the world model + jerk-limited timing, played
from the cell's command state (brought to rest first)."""

from __future__ import annotations

import time

import numpy as np

from labarm import metrics
from labarm._validate import check_int
from labarm.control import follow_trajectory
from labarm.errors import InputError
from labarm.outcome import Status
from labarm.planning import PlanStatus, plan_rrt_star, resolve_goals, shortcut
from labarm.skills._common import check_pose, positive, run_skill
from labarm.skills.results import MoveResult
from labarm.trajectory import rest_to_rest, time_parameterize

__all__ = ["move_to", "approach", "home", "best_goal", "time_path", "MOVE_LIMIT_SCALE", "PLAN_ITERATIONS", "PLAN_GUARD_S"]

# the paper's joint jerk and snap (max sample differences) with a margin, as the demo's approach
_PAPER = metrics.PAPER_VALUES["joint_motion"]
_J_PAPER, _S_PAPER = np.radians(_PAPER["jerk"]) * 0.7, np.radians(_PAPER["snap"]) * 0.7
# moves other than the approach: this fraction of the velocity/acceleration/jerk limits (a held
# object rides along; the old demo swung at 0.4)
MOVE_LIMIT_SCALE = 0.5
# a start that touches the collision model deeper than this is refused (not jiggled free) [m]
START_PENETRATION_M = 0.002
# the skills plan by counts, not seconds (RRT* iterations, shortcut/optimization rounds), so a
# seed gives the same motion on a quiet machine and a loaded one; the demo's hardest move (the
# approach) converges in about 1,000 iterations. The wall clock only guards against a hang.
PLAN_ITERATIONS = 1500
PLAN_GUARD_S = 30.0
SHORTCUT_ROUNDS = 300


def _plan(model, checker, q_start, goal, rng: np.random.Generator, *, iterations: int = PLAN_ITERATIONS, guard_s: float = PLAN_GUARD_S):
    """RRT* as the skills run it: :func:`labarm.planning.plan_rrt_star` with
    ``budget="iterations"`` (``iterations`` tree iterations, shortening and local optimization
    by rounds), deterministic for a given ``rng``; ``guard_s`` of wall clock stops a hang."""
    return plan_rrt_star(model, checker, q_start, goal, time_budget_s=guard_s, rng=rng, budget="iterations", max_iterations=iterations)


def time_path(model, path, dt_s: float, *, checker=None, rng: np.random.Generator | None = None, scale: float = 1.0, paper_bounds: bool = False):
    """Time a valid (K, n) joint path for playing from rest to rest.

    ``paper_bounds`` (the approach): :func:`labarm.trajectory.rest_to_rest` per segment within
    ``scale`` × the limits and the paper's jerk/snap table (stops at every waypoint). Otherwise
    one trajectory that does not stop at the waypoints: the path shortcut
    (:func:`labarm.planning.shortcut`, with ``checker``), then
    :func:`labarm.trajectory.time_parameterize` "blend" (jerk-limited Ruckig segments with
    pass-through velocities at the corners, re-checked against ``checker``) within ``scale`` ×
    :data:`MOVE_LIMIT_SCALE` × the velocity, acceleration and jerk limits; every sample is
    collision-checked, and when one collides the rest-to-rest timing of the (shortcut) path is
    used instead (its samples stay on the checked straight segments)."""
    P = np.asarray(path, float)
    if paper_bounds:
        return rest_to_rest(model, P, dt_s, scale=scale, sample_jerk_max=_J_PAPER, sample_snap_max=_S_PAPER)
    if checker is not None and len(P) > 2:
        # by rounds (an ample wall-clock guard): the same path and rng give the same result
        P = shortcut(P, checker, rng if rng is not None else np.random.default_rng(0), time_budget_s=PLAN_GUARD_S, max_rounds=SHORTCUT_ROUNDS)
    s = scale * MOVE_LIMIT_SCALE
    traj = time_parameterize(model, P, dt_s, method="blend", scale=s, checker=checker)
    if checker is not None and not bool(np.all(checker.is_valid(traj.q))):
        return rest_to_rest(model, P, dt_s, scale=s)
    return traj


def best_goal(model, goals: np.ndarray, q_start) -> np.ndarray:
    """Among goal configurations (K, n), the one farthest from the joint limits (normalised),
    ties broken by closeness to ``q_start`` (tracking and grasping need room to move)."""
    span = model.q_upper - model.q_lower
    margin = np.min(np.minimum(goals - model.q_lower, model.q_upper - goals) / span, axis=1)
    score = margin - 0.02 * np.linalg.norm(goals - q_start, axis=1)
    return goals[int(np.argmax(score))].copy()


def _target(cell, target):
    """(goal for the planner, q_goal or None, T_base_tcp_goal or None) from a pose name, an
    (n,) configuration or a (4, 4) tool pose."""
    if isinstance(target, str):
        q = cell.world.pose(target)
        return q, q, None
    a = np.asarray(target, float) if not isinstance(target, str) else None
    if a is not None and a.shape == (4, 4):
        T = check_pose("target", a)
        return T, None, T
    if a is not None and a.shape == (cell.model.dof,):
        q = cell.check_q("target", a)
        return q, q, None
    raise InputError(f"target: expected a pose name (one of {sorted(cell.world.poses)}), a ({cell.model.dof},) joint configuration or a (4, 4) tool pose T_base_tcp; got {type(target).__name__} {getattr(a, 'shape', '')}")


def move_to(cell, target, *, plan_iterations: int = PLAN_ITERATIONS, plan_budget_s: float = PLAN_GUARD_S, speed_scale: float = 1.0, exclude=(), rng: np.random.Generator | None = None, settle_s: float = 0.5,
            n_ik: int = 24, local_seeds: int = 0) -> MoveResult:
    """Move to ``target``: a named pose, a joint configuration (n,) [rad] or a tool pose
    T_base_tcp (4, 4).

    Goal configurations by :func:`labarm.planning.resolve_goals` (pose: ``n_ik`` DLS IK seeds
    from the current set-point, ``local_seeds`` of them near it, the rest random; the
    collision-free one farthest from the joint limits is taken), a path by RRT* in the world
    model's collision scene (the held object attached, ``exclude`` objects left out) grown
    ``plan_iterations`` iterations, shortened and optimised by rounds — deterministic for a
    given ``rng``, whatever the machine's load; ``plan_budget_s`` of wall clock only guards
    against a hang (when it does not reach the preferred goal: once more with 3× the
    iterations, then to any of the goal configurations), timed as one trajectory that does not stop at the waypoints
    (:func:`time_path`: shortcut + jerk-limited blends within ``speed_scale`` ×
    :data:`MOVE_LIMIT_SCALE` × the limits, collision-checked), played, then held ``settle_s``.

    FAILED when no goal configuration exists or the planner does not reach it; ERROR /
    INTERRUPTED from the robot."""
    goal, q_goal, T_goal = _target(cell, target)
    budget = _budget(plan_iterations, plan_budget_s)
    positive("speed_scale", speed_scale, hi=1.0)
    rng = _rng(rng)
    args = dict(target=target if isinstance(target, str) else np.asarray(target, float), plan_iterations=plan_iterations, plan_budget_s=plan_budget_s, speed_scale=speed_scale, exclude=list(exclude))
    local_seeds = check_int("local_seeds", local_seeds, 0, n_ik)
    return run_skill(cell, "move_to", args, MoveResult, lambda: _move(cell, goal, T_goal, budget, speed_scale, exclude, rng, settle_s, n_ik, local_seeds=local_seeds))


def _free_start(checker, q0: np.ndarray) -> np.ndarray | None:
    """The valid configuration nearest to ``q0`` (max-norm) among deterministic random
    jiggles of growing size (0.002–0.02 rad, 24 each), or None."""
    rng = np.random.default_rng(20261215)
    model = checker.robot
    for sigma in (0.002, 0.005, 0.01, 0.02):
        Q = model.clip(q0 + rng.uniform(-sigma, sigma, size=(24, len(q0))))
        ok = np.asarray(checker.is_valid(Q), bool)
        if ok.any():
            Q = Q[ok]
            return Q[int(np.argmin(np.max(np.abs(Q - q0), axis=1)))].copy()
    return None


def _move(cell, goal, T_goal, budget, speed_scale, exclude, rng, settle_s, n_ik, *, local_seeds=0, paper_bounds=False) -> MoveResult:
    q0 = cell.brake_to_rest()
    q_plan = q0  # where the plan starts (q0, or the nearest free configuration)
    checker = cell.world.checker(exclude)
    if not checker.is_valid(q0):
        # where the arm is (e.g. after tracking, which is not planned) may lie inside the
        # objects' (or the static scene's) safety padding without touching them: then this move
        # is planned with both at their true size, so that the arm can leave; a start that collides with
        # the true geometry is refused
        bare = cell.world.checker(exclude, object_pad_m=0.0, static_pad_m=0.0)
        if bare.is_valid(q0):
            cell.say(f"the start is inside the objects' {cell.world.object_pad_m * 1e3:.0f} mm / the static scene's {cell.world.static_pad_m * 1e3:.0f} mm safety padding (clearance {checker.clearance(q0) * 1e3:.1f} mm): planning this move with both at their true size")
        else:
            # touching by a hair (a servo's end posture; the capsules are the model's, not the
            # robot's surface): leave to the nearest free configuration first, as MoveIt's
            # FixStartStateCollision does; deeper than START_PENETRATION_M is refused
            depth = -float(bare.clearance(q0))
            q_free = _free_start(bare, q0) if depth <= START_PENETRATION_M else None
            if q_free is None:
                return MoveResult(Status.FAILED, f"the start configuration is in collision in the world model (clearance {-depth * 1e3:.2f} mm; pass exclude= for the object being handled)", T_base_tcp_goal=T_goal)
            cell.say(f"the start touches the model by {depth * 1e3:.3f} mm: leaving {np.max(np.abs(q_free - q0)):.4f} rad to the nearest free configuration first")
            q_plan = q_free
        checker = bare
    model = checker.robot  # with the held object's capsules
    w0 = time.perf_counter()
    goals = resolve_goals(model, checker, goal, rng, n_ik=n_ik, q_seed=q0, local_seeds=local_seeds)
    if len(goals.q) == 0:
        return MoveResult(Status.FAILED, f"no goal configuration: {goals.reason}", T_base_tcp_goal=T_goal,
                          plan_status=PlanStatus.INVALID_GOAL.value)
    q_goal = best_goal(cell.model, goals.q, q0)
    iters, guard_s = budget
    plan = _plan(model, checker, q_plan, q_goal, rng, iterations=iters, guard_s=guard_s)
    if not plan.ok:  # a hard query: the preferred goal once more with 3× the iterations
        # before settling for another arm configuration
        cell.say(f"RRT* did not reach the preferred goal in {iters} iterations ({plan.planner_status.value}); once more with {3 * iters}")
        plan = _plan(model, checker, q_plan, q_goal, rng, iterations=3 * iters, guard_s=guard_s)
    if not plan.ok and len(goals.q) > 1:  # the preferred goal unreached: any of them will do
        cell.say(f"RRT* did not reach the preferred goal ({plan.planner_status.value}); planning to all {len(goals.q)} goal configurations")
        plan = _plan(model, checker, q_plan, goals.q, rng, iterations=iters, guard_s=guard_s)
        if plan.ok:
            q_goal = np.asarray(plan.path[-1], float).copy()
    wall = time.perf_counter() - w0
    figures = dict(q_goal=q_goal, T_base_tcp_goal=T_goal, plan_status=plan.planner_status.value, waypoints=int(len(plan.path)), path_length_rad=float(plan.length_rad), plan_wall_s=wall)
    if not plan.ok:
        return MoveResult(Status.FAILED, f"RRT* did not reach the goal: {plan.planner_status.value} ({plan.reason})", **figures)
    path = plan.path if q_plan is q0 else np.vstack([q0, plan.path])  # the way out first
    traj = time_path(cell.model, path, cell.control_dt_s, checker=checker, rng=rng, scale=speed_scale, paper_bounds=paper_bounds)
    cell.say(f"RRT*: {len(plan.path)} waypoints, {plan.length_rad:.2f} rad; {traj.duration_s:.1f} s")
    tr = follow_trajectory(cell.robot, traj, cell.control_dt_s, recorder=cell.record, phase=cell.skill)
    if not tr.ok:
        return MoveResult(Status.from_loop(tr.status), f"trajectory: {tr.reason}", duration_s=traj.duration_s, **figures)
    cell.hold(settle_s)
    err = float(np.max(np.abs(cell.robot.read().q - q_goal)))
    return MoveResult(Status.SUCCEEDED, f"at the goal ({plan.planner_status.value} path, {traj.duration_s:.1f} s)", duration_s=float(traj.duration_s), final_error_rad=err, **figures)


def approach(cell, obj: str, pose=None, *, standoff_m: float | None = None, plan_iterations: int = PLAN_ITERATIONS, plan_budget_s: float = PLAN_GUARD_S, rng: np.random.Generator | None = None) -> MoveResult:
    """Move to the object's viewing pose — the wrist camera face to face with it at the
    stand-off (the demo's 15 cm; ``standoff_m`` overrides) — from ``pose`` (a
    :class:`~labarm.skills.LocateResult` / T_base_obj (4, 4)) or the world model's belief.

    As :func:`move_to`, except: the IK seeds are all near the current configuration (the
    tracking that follows needs the arm's present branch), and the path is timed rest to rest
    per segment within the paper's jerk/snap table (the paper's approach)."""
    spec = cell.world.object(obj)
    if spec.T_obj_view is None:
        raise InputError(f"obj: {obj!r} has no viewing pose (no perception spec); objects with one: {sorted(k for k, o in cell.world.objects.items() if o.T_obj_view is not None)}")
    T_base_obj = _pose_of(cell, obj, pose)
    if T_base_obj is None:
        return MoveResult(Status.FAILED, f"no belief where {obj!r} is: locate it first")
    T_view = np.array(spec.T_obj_view, float)
    if standoff_m is not None:
        T_view[:3, 3] = T_view[:3, :3] @ np.array([0.0, 0.0, -positive("standoff_m", standoff_m)])
    budget = _budget(plan_iterations, plan_budget_s)
    T_goal = T_base_obj @ T_view
    args = dict(obj=obj, T_base_obj=T_base_obj, standoff_m=standoff_m, plan_iterations=plan_iterations, plan_budget_s=plan_budget_s)
    return run_skill(cell, "approach", args, MoveResult, lambda: _move(cell, T_goal, T_goal, budget, 1.0, (), _rng(rng), 0.5, 24, local_seeds=23, paper_bounds=True))


def _pose_of(cell, obj: str, pose) -> np.ndarray | None:
    if pose is None:
        b = cell.world.belief(obj)
        return None if b is None or b.T_base_obj is None else b.T_base_obj
    if hasattr(pose, "T_base_obj"):
        return None if pose.T_base_obj is None else np.asarray(pose.T_base_obj, float)
    return check_pose("pose", pose)


def home(cell, *, plan_iterations: int = PLAN_ITERATIONS, plan_budget_s: float = PLAN_GUARD_S, rng: np.random.Generator | None = None) -> MoveResult:
    """Move to the named pose "home" (as :func:`move_to`)."""
    q = cell.world.pose("home")
    budget = _budget(plan_iterations, plan_budget_s)
    return run_skill(cell, "home", dict(plan_iterations=plan_iterations, plan_budget_s=plan_budget_s), MoveResult, lambda: _move(cell, q, None, budget, 1.0, (), _rng(rng), 0.5, 24))


def _budget(plan_iterations, plan_budget_s) -> tuple[int, float]:
    """(RRT* iterations, wall-clock guard [s]), checked."""
    return check_int("plan_iterations", plan_iterations, 1, 1_000_000), positive("plan_budget_s", plan_budget_s)


def _rng(rng) -> np.random.Generator:
    if rng is not None and not isinstance(rng, np.random.Generator):
        raise InputError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
    return rng if rng is not None else np.random.default_rng(0)

"""Motion planning in joint space: RRT*, shortcutting, Cartesian straight lines.

Flat API::

    from labarm.planning import plan_rrt_star, plan_cartesian, shortcut, PlanResult, PlanStatus
    res = plan_rrt_star(robot, checker, q_start, goal, time_budget_s=1.0, rng=np.random.default_rng(0))
    res.status, res.path (K, n), res.reason, res.length_rad, res.time_to_first_s, res.stats
"""

from labarm.planning.problem import GoalSet, PlanResult, PlanStatus, resolve_goals
from labarm.planning.rrt_star import RRTStarOptions, plan_rrt_star
from labarm.planning.shortcut import reduce_vertices
from labarm.planning.shortcut import shortcut as _shortcut
from labarm.planning.space import JointSpace, path_length
from labarm.planning.validity import MotionValidator, dense_check, displacement_bounds


def shortcut(path, checker_or_validator, rng, time_budget_s: float = 0.1, resolution_rad: float = 0.01, **options):
    """Shorten a valid (K, n) path (see :func:`labarm.planning.shortcut.shortcut`).

    ``checker_or_validator`` is a :class:`~labarm.collision.CollisionChecker` (a certified
    motion validator at ``resolution_rad`` is built on it) or a :class:`MotionValidator`."""
    mv = checker_or_validator if isinstance(checker_or_validator, MotionValidator) else MotionValidator(checker_or_validator, resolution_rad)
    return _shortcut(path, mv, rng, time_budget_s=time_budget_s, **options)


__all__ = [
    "plan_rrt_star",
    "RRTStarOptions",
    "plan_cartesian",
    "CartesianOptions",
    "shortcut",
    "reduce_vertices",
    "PlanResult",
    "PlanStatus",
    "GoalSet",
    "resolve_goals",
    "JointSpace",
    "path_length",
    "MotionValidator",
    "dense_check",
    "displacement_bounds",
]

from labarm.planning.cartesian import CartesianOptions, plan_cartesian  # noqa: E402

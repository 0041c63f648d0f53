"""labarm.outcome: one status convention for every result."""

import dataclasses

import pytest

from labarm.errors import InputError
from labarm.outcome import Outcome, Status
from labarm.skills import GraspResult, LiftResult, LocateResult, MoveResult, PlaceResult, TrackResult


def test_ok_only_when_succeeded():
    assert Outcome(Status.SUCCEEDED).ok
    for s in Status:
        assert Outcome(s, "why").ok is (s is Status.SUCCEEDED)


def test_status_values_and_loop_mapping():
    assert [s.value for s in Status] == ["succeeded", "failed", "refused", "interrupted", "error"]
    assert Status.from_loop("completed") is Status.SUCCEEDED
    assert Status.from_loop("interrupted") is Status.INTERRUPTED
    assert Status.from_loop("robot_error") is Status.ERROR


def test_outcome_is_frozen_and_checked():
    o = Outcome(Status.FAILED, "not found")
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.status = Status.SUCCEEDED
    with pytest.raises(InputError, match="status: expected a labarm.outcome.Status"):
        Outcome("succeeded")
    with pytest.raises(InputError, match="reason: expected a str"):
        Outcome(Status.FAILED, 3)
    # the messages name the result's own class and what was given
    with pytest.raises(InputError) as e:
        MoveResult("succeeded")
    assert str(e.value) == "MoveResult.status: expected a labarm.outcome.Status, got 'succeeded'"
    with pytest.raises(InputError) as e:
        LocateResult(Status.FAILED, 3)
    assert str(e.value) == "LocateResult.reason: expected a str, got int"


@pytest.mark.parametrize("cls", [LocateResult, MoveResult, TrackResult, GraspResult, LiftResult, PlaceResult])
def test_every_skill_result_is_an_outcome_buildable_from_status_and_reason(cls):
    r = cls(Status.REFUSED, "stale pose")
    assert isinstance(r, Outcome) and not r.ok and r.reason == "stale pose"
    assert cls(Status.SUCCEEDED).ok


def test_ik_and_plan_results_follow_the_convention():
    """The library's results below the skills say status / reason / ok too: a solved IK and
    an exact plan are SUCCEEDED, an unreachable target and an infeasible query FAILED."""
    import numpy as np

    from labarm import ik, lie
    from labarm.collision import CollisionChecker, Scene
    from labarm.planning import PlanResult, PlanStatus, plan_rrt_star
    from labarm.robots import iiwa14

    robot = iiwa14("hand_e")
    q = np.array([0.3, 0.5, -0.2, -1.2, 0.1, 0.8, 0.0])
    from labarm.kinematics import fk

    near = ik.solve(robot, fk(robot, q), q0=q + 0.05)
    far = ik.solve(robot, lie.make_transform(np.eye(3), [3.0, 0.0, 0.5]), q0=q)
    assert near.ok and near.status is Status.SUCCEEDED and near.reason == "converged"
    assert not far.ok and far.status is Status.FAILED and far.reason in ("local_minimum", "time_budget", "max_iterations")

    ch = CollisionChecker(robot, Scene(()))
    plan = plan_rrt_star(robot, ch, q, q + 0.3, time_budget_s=1.0, rng=np.random.default_rng(0))
    assert plan.ok and plan.status is Status.SUCCEEDED and plan.planner_status is PlanStatus.EXACT
    bad = plan_rrt_star(robot, ch, q, np.full(7, 9.0), time_budget_s=1.0, rng=np.random.default_rng(0))
    assert not bad.ok and bad.status is Status.FAILED and bad.planner_status is PlanStatus.INVALID_GOAL and "limits" in bad.reason
    with pytest.raises(InputError, match="planner_status: expected a PlanStatus"):
        PlanResult("exact", np.zeros((0, 7)), "")

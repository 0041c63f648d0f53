"""labarm.planning.problem.resolve_goals: local IK seeds keep the goal on the arm's current
configuration (IK branch); global seeds find the other branches (issue 12, item 5)."""

from __future__ import annotations

import numpy as np
import pytest

from labarm import kinematics
from labarm.collision import CollisionChecker, Scene
from labarm.errors import InputError
from labarm.planning import resolve_goals

Q_START = np.array([0.3, 0.7, -0.2, -1.3, 0.4, 0.9, 0.1])


@pytest.fixture(scope="module")
def setup():
    from labarm.robots import iiwa14

    robot = iiwa14("hand_e")
    return robot, CollisionChecker(robot, Scene(()))


def _branch(q):
    # the iiwa's configuration signs: shoulder (q2), elbow (q4), wrist (q6)
    return tuple(np.sign(q[[1, 3, 5]]).astype(int))


def test_local_seeds_stay_on_the_current_branch(setup):
    robot, checker = setup
    T_goal = kinematics.fk(robot, Q_START + np.array([0.05, -0.04, 0.03, 0.06, -0.05, 0.04, 0.02]))
    loc = resolve_goals(robot, checker, T_goal, np.random.default_rng(0), n_ik=24, q_seed=Q_START, local_seeds=23)
    glob = resolve_goals(robot, checker, T_goal, np.random.default_rng(0), n_ik=24, q_seed=Q_START)
    for gs in (loc, glob):
        assert len(gs.q) >= 2
        for q in gs.q:  # every goal reaches the pose (FK, independent of the IK's own residual)
            T = kinematics.fk(robot, q)
            assert np.linalg.norm(T[:3, 3] - T_goal[:3, 3]) < 1e-5
            assert np.linalg.norm(T[:3, :3] - T_goal[:3, :3]) < 1e-4
            assert bool(robot.within_limits(q))
    # locally seeded: all on the start's branch and near it (σ = 0.6 rad per joint)
    assert {_branch(q) for q in loc.q} == {_branch(Q_START)}
    assert np.max(np.linalg.norm(loc.q - Q_START, axis=1)) < 2.0
    # globally seeded: other branches appear (what made the demo's approach land elsewhere)
    assert len({_branch(q) for q in glob.q}) > 1
    assert np.max(np.linalg.norm(glob.q - Q_START, axis=1)) > np.max(np.linalg.norm(loc.q - Q_START, axis=1))


def test_local_seeds_are_drawn_around_q_seed_and_clipped(setup):
    robot, checker = setup
    q_edge = robot.q_upper - 0.01  # at the limits: the seeds are clipped into them
    T_goal = kinematics.fk(robot, Q_START)
    gs = resolve_goals(robot, checker, T_goal, np.random.default_rng(3), n_ik=8, q_seed=q_edge, local_seeds=7, local_sigma_rad=0.05)
    assert all(bool(robot.within_limits(q)) for q in gs.q)
    # n_ik caps the seeds: local_seeds beyond n_ik - 1 is the same as n_ik - 1
    a = resolve_goals(robot, checker, T_goal, np.random.default_rng(5), n_ik=6, q_seed=Q_START, local_seeds=5)
    b = resolve_goals(robot, checker, T_goal, np.random.default_rng(5), n_ik=6, q_seed=Q_START, local_seeds=100)
    np.testing.assert_array_equal(a.q, b.q)


@pytest.mark.parametrize("kw, message", [
    (dict(local_seeds=3), r"local_seeds: needs q_seed"),
    (dict(local_seeds=-1, q_seed=Q_START), r"local_seeds: expected an integer in 0 … 4096"),
    (dict(local_seeds=2, q_seed=Q_START, local_sigma_rad=0.0), r"local_sigma_rad: expected a finite number > 0 \[rad\], got 0.0"),
    (dict(local_seeds=2, q_seed=Q_START, local_sigma_rad=float("nan")), r"local_sigma_rad: expected a finite number > 0"),
])
def test_local_seed_arguments_are_checked(setup, kw, message):
    robot, checker = setup
    with pytest.raises(InputError, match=message):
        resolve_goals(robot, checker, kinematics.fk(robot, Q_START), np.random.default_rng(0), **kw)

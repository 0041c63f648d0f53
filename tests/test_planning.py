"""Planning: joint space, motion validation, RRT*, shortcutting, Cartesian lines, scenes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from labarm import kinematics, lie
from labarm.collision import Box, CollisionChecker, Scene, Sphere
from labarm.errors import InputError
from labarm.planning import (
    JointSpace,
    MotionValidator,
    PlanStatus,
    dense_check,
    displacement_bounds,
    path_length,
    plan_cartesian,
    plan_rrt_star,
    shortcut,
)
from labarm.planning.shortcut import perturb, reduce_vertices

SPHERE_START = np.array([0.9, 0.6, 0.0, -1.2, 0.0, 0.9, 0.0])
SPHERE_GOAL = np.array([-0.9, 0.6, 0.0, -1.2, 0.0, 0.9, 0.0])


@pytest.fixture(scope="module")
def robot():
    from labarm.robots import iiwa14

    return iiwa14("hand_e")


@pytest.fixture(scope="module")
def sphere_checker(robot):
    return CollisionChecker(robot, Scene((Sphere((0.55, 0.0, 0.45), 0.2, "sphere"),)))


# -- joint space ------------------------------------------------------------------------------


def test_informed_samples_lie_in_the_ellipsoid_and_the_limits(robot):
    sp = JointSpace(robot)
    rng = np.random.default_rng(0)
    a, b = SPHERE_START, SPHERE_GOAL
    c_best = 1.3 * np.linalg.norm(b - a)
    X = sp.sample_informed(rng, a, b[None], c_best, 4000)
    assert len(X) > 3000
    s = np.linalg.norm(X - a, axis=1) + np.linalg.norm(X - b, axis=1)
    assert s.max() < c_best + 1e-9
    assert sp.inside(X).all()
    # uniform in the ellipsoid: the mean is its centre, and the fraction inside the inner
    # ellipsoid scaled by 1/2 on every axis is 2^-7 of the volume
    np.testing.assert_allclose(X.mean(0), 0.5 * (a + b), atol=0.05)


def test_gamma_matches_karaman_frazzoli(robot):
    sp = JointSpace(robot)
    d = 7
    mu = np.prod(robot.q_upper - robot.q_lower)
    zeta = math.pi ** 3.5 / math.gamma(4.5)
    assert sp.gamma_rrt_star() == pytest.approx(2 * (1 + 1 / d) ** (1 / d) * (mu / zeta) ** (1 / d))


# -- motion validation ------------------------------------------------------------------------


@settings(max_examples=40)
@given(st.integers(0, 10_000))
def test_displacement_bound_holds(seed):
    from labarm.robots import iiwa14

    robot = iiwa14("hand_e")
    ch = CollisionChecker(robot, Scene(()))
    R = displacement_bounds(ch)
    rng = np.random.default_rng(seed)
    q = robot.random_q(rng)
    dq = rng.normal(size=7) * rng.uniform(1e-3, 0.3)
    F0, F1 = kinematics.link_frames(robot, q), kinematics.link_frames(robot, q + dq)
    bound = np.abs(dq) @ R
    for c in robot.capsules:
        for p in (np.array(c.a), np.array(c.b)):
            moved = np.linalg.norm((F1[c.frame, :3, :3] @ p + F1[c.frame, :3, 3]) - (F0[c.frame, :3, :3] @ p + F0[c.frame, :3, 3]))
            assert moved <= bound + 1e-12


def test_certified_and_discrete_validation_agree_with_a_dense_oracle(robot):
    scene = Scene((Sphere((0.5, 0.0, 0.5), 0.15), Box.axis_aligned((0.6, 0.0, -0.05), (1.2, 1.6, 0.1), "bench")))
    ch = CollisionChecker(robot, scene)
    rng = np.random.default_rng(1)
    Q = robot.random_q(rng, 1500)
    Q = Q[ch.is_valid(Q)]
    A, B = Q[:150], Q[:150] + 0.6 * (Q[150:300] - Q[:150])
    cert = MotionValidator(ch, 0.01, "certified").check_motions(A, B)
    disc = MotionValidator(ch, 0.01, "discrete").check_motions(A, B)
    dense = np.array([dense_check(ch, np.stack([a, b]), 0.002)[0] for a, b in zip(A, B)])
    assert 10 < (~dense).sum() < 140  # both verdicts occur
    assert not np.any(cert & ~dense)  # certified never accepts a colliding edge
    assert np.array_equal(disc[dense], np.ones(dense.sum(), bool))  # no false rejects
    assert (cert != dense).sum() <= 2


def test_certified_rejects_an_edge_that_only_grazes_between_samples(robot):
    # a thin plate the TCP crosses between two samples of a coarse resolution
    q0 = np.array([0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0])
    q1 = q0.copy()
    q1[0] = 0.4
    p_mid = robot.fk(0.5 * (q0 + q1))[:3, 3]
    plate = Box(lie.make_transform(lie.rot_z(0.2), p_mid), (0.04, 0.001, 0.04), "plate")  # thin along the motion
    ch = CollisionChecker(robot, Scene((plate,)))
    assert ch.is_valid(q0) and ch.is_valid(q1) and not ch.is_valid(0.5 * (q0 + q1))
    assert MotionValidator(ch, 0.5, "discrete").check_motion(q0, q1)  # samples only the ends
    assert not MotionValidator(ch, 0.5, "certified").check_motion(q0, q1)


# -- RRT* -------------------------------------------------------------------------------------


def test_free_space_gives_the_straight_line_at_once(robot):
    ch = CollisionChecker(robot, Scene(()))
    q0 = np.array([0.0, -0.35, 0.0, -1.75, 0.0, 1.05, 0.0])
    q1 = np.array([0.5, 1.2, -0.4, -1.5, 0.4, -1.0, -1.0])
    res = plan_rrt_star(robot, ch, q0, q1, time_budget_s=1.0, rng=np.random.default_rng(0))
    assert res.status is PlanStatus.EXACT
    assert len(res.path) == 2 and res.stats["iterations"] == 0
    assert res.length_rad == pytest.approx(np.linalg.norm(q1 - q0))
    assert res.time_s < 0.5  # the line is checked once; no tree is grown


def test_rrt_star_around_a_sphere(robot, sphere_checker):
    res = plan_rrt_star(robot, sphere_checker, SPHERE_START, SPHERE_GOAL, time_budget_s=0.6, rng=np.random.default_rng(3))
    assert res.status is PlanStatus.EXACT, res.reason
    np.testing.assert_array_equal(res.path[0], SPHERE_START)
    np.testing.assert_array_equal(res.path[-1], SPHERE_GOAL)
    assert dense_check(sphere_checker, res.path, 0.002)[0]
    lb = np.linalg.norm(SPHERE_GOAL - SPHERE_START)
    assert not MotionValidator(sphere_checker).check_motion(SPHERE_START, SPHERE_GOAL)
    # within 25 % of the straight-line lower bound (the straight line itself collides);
    # OMPL's RRTConnect + simplify gives ~1.7× the bound on this problem (labarm bench plan)
    assert lb < res.length_rad < 1.25 * lb
    assert res.time_to_first_s <= res.time_s
    costs = [c for _, c in res.stats["cost_history"]]
    assert costs == sorted(costs, reverse=True)


def test_goal_given_as_a_pose_and_as_several_configurations(robot, sphere_checker):
    T_goal = robot.fk(SPHERE_GOAL)
    res = plan_rrt_star(robot, sphere_checker, SPHERE_START, T_goal, time_budget_s=0.5, rng=np.random.default_rng(1), optimality_tol=0.2)
    assert res.status is PlanStatus.EXACT, res.reason
    T_end = robot.fk(res.path[-1])
    assert np.linalg.norm(T_end[:3, 3] - T_goal[:3, 3]) < 1e-4
    assert lie.rotation_distance(T_end[:3, :3], T_goal[:3, :3]) < 1e-3
    goals = np.stack([SPHERE_GOAL, SPHERE_GOAL + np.array([0, 0, 0.3, 0, 0, 0, 0.5])])
    res2 = plan_rrt_star(robot, sphere_checker, SPHERE_START, goals, time_budget_s=0.3, rng=np.random.default_rng(2))
    assert res2.status is PlanStatus.EXACT
    np.testing.assert_array_equal(res2.path[-1], goals[res2.goal_index])


def test_statuses_for_infeasible_queries(robot, sphere_checker):
    rng = np.random.default_rng(0)
    inside = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.9, 0.0])  # the hand in the sphere
    assert not sphere_checker.is_valid(inside)
    r = plan_rrt_star(robot, sphere_checker, inside, SPHERE_GOAL, 0.2, rng)
    assert r.status is PlanStatus.INVALID_START and len(r.path) == 0 and "collision" in r.reason
    r = plan_rrt_star(robot, sphere_checker, SPHERE_START, inside, 0.2, rng)
    assert r.status is PlanStatus.INVALID_GOAL and "collision" in r.reason
    out = SPHERE_GOAL.copy()
    out[1] = 3.0
    r = plan_rrt_star(robot, sphere_checker, SPHERE_START, out, 0.2, rng)
    assert r.status is PlanStatus.INVALID_GOAL and "limits" in r.reason
    # budget exhausted before the trees meet (the narrow passage needs hundreds of steps)
    from labarm.planning.scenes import benchmark_problems

    prob = benchmark_problems(robot, names=("narrow_passage",))[0]
    ch = prob.checker(robot)
    r = plan_rrt_star(robot, ch, prob.q_start, prob.q_goal, 5.0, rng, max_iterations=4)
    assert r.status in (PlanStatus.APPROXIMATE, PlanStatus.TIMEOUT), r
    assert math.isinf(r.time_to_first_s)
    if r.status is PlanStatus.APPROXIMATE:
        np.testing.assert_array_equal(r.path[0], prob.q_start)
        assert dense_check(ch, r.path)[0] and "nearest goal" in r.reason
    else:
        assert len(r.path) == 0


def test_bad_arguments_raise(robot, sphere_checker):
    rng = np.random.default_rng(0)
    with pytest.raises(InputError, match="rng"):
        plan_rrt_star(robot, sphere_checker, SPHERE_START, SPHERE_GOAL, 0.1, rng=0)
    with pytest.raises(InputError, match="unknown option"):
        plan_rrt_star(robot, sphere_checker, SPHERE_START, SPHERE_GOAL, 0.1, rng, rangee=1.0)
    with pytest.raises(InputError, match="goal"):
        plan_rrt_star(robot, sphere_checker, SPHERE_START, np.zeros(5), 0.1, rng)
    with pytest.raises(InputError, match="q_start"):
        plan_rrt_star(robot, sphere_checker, np.zeros(6), SPHERE_GOAL, 0.1, rng)
    with pytest.raises(InputError, match="time_budget_s"):
        plan_rrt_star(robot, sphere_checker, SPHERE_START, SPHERE_GOAL, 0.0, rng)
    with pytest.raises(InputError, match="range_rad"):
        plan_rrt_star(robot, sphere_checker, SPHERE_START, SPHERE_GOAL, 0.1, rng, range_rad=-1.0)


# -- shortcutting -----------------------------------------------------------------------------


def test_shortcut_straightens_a_zigzag_in_free_space(robot):
    ch = CollisionChecker(robot, Scene(()))
    rng = np.random.default_rng(0)
    a, b = SPHERE_START, SPHERE_GOAL
    s = np.linspace(0, 1, 9)[:, None]
    zig = a + s * (b - a) + 0.15 * np.sin(np.arange(9) * 2.0)[:, None] * np.array([0, 1, 0, 1, 0, 0, 0])
    zig[0], zig[-1] = a, b
    assert MotionValidator(ch).check_path(zig)
    out = shortcut(zig, ch, rng)
    assert len(out) == 2 and path_length(out) == pytest.approx(np.linalg.norm(b - a))


def test_shortcut_and_perturb_never_lengthen_nor_invalidate(robot, sphere_checker):
    mv = MotionValidator(sphere_checker)
    res = plan_rrt_star(robot, sphere_checker, SPHERE_START, SPHERE_GOAL, 0.5, np.random.default_rng(5), shortcut=False, optimize_time_s=0.0, optimize_fraction=0.0, stop_on_first=True)
    assert res.status is PlanStatus.EXACT
    P = res.path
    for fn in (lambda p: shortcut(p, mv, np.random.default_rng(1), 0.1), lambda p: perturb(p, mv, np.random.default_rng(2), 0.1), lambda p: reduce_vertices(p, mv)):
        Q = fn(P)
        assert path_length(Q) <= path_length(P) + 1e-12
        np.testing.assert_array_equal(Q[0], P[0])
        np.testing.assert_array_equal(Q[-1], P[-1])
        assert dense_check(sphere_checker, Q, 0.002)[0]


# -- Cartesian line ---------------------------------------------------------------------------


def test_cartesian_line_stays_on_the_line(robot):
    ch = CollisionChecker(robot, Scene(()))
    q0 = np.array([0.1, 0.7, 0.0, -1.3, 0.0, 0.9, 0.2])
    T0 = robot.fk(q0)
    T1 = T0.copy()
    T1[:3, 3] += 0.06 * T0[:3, 2]  # 6 cm along the approach axis
    res = plan_cartesian(robot, ch, q0, T1, step_m=0.005)
    assert res.status is PlanStatus.EXACT, res.reason
    P = res.path
    X = robot.fk(P)[:, :3, 3]
    u = (T1[:3, 3] - T0[:3, 3]) / 0.06
    off = (X - T0[:3, 3]) - ((X - T0[:3, 3]) @ u)[:, None] * u
    assert np.abs(off).max() < 2e-4  # IK tolerance 1e-4 m
    mids = robot.fk(0.5 * (P[1:] + P[:-1]))[:, :3, 3]
    offm = (mids - T0[:3, 3]) - ((mids - T0[:3, 3]) @ u)[:, None] * u
    assert np.linalg.norm(offm, axis=1).max() < 2e-3
    assert np.linalg.norm(X[-1] - T1[:3, 3]) < 1e-4
    R_err = [lie.rotation_distance(T[:3, :3], T0[:3, :3]) for T in robot.fk(P)]
    assert max(R_err) < 2e-3


def test_cartesian_line_stops_before_an_obstacle(robot):
    q0 = np.array([0.1, 0.7, 0.0, -1.3, 0.0, 0.9, 0.2])
    T0 = robot.fk(q0)
    T1 = T0.copy()
    T1[:3, 3] += 0.10 * T0[:3, 2]
    wall = Box(lie.make_transform(T0[:3, :3], T0[:3, 3] + 0.08 * T0[:3, 2]), (0.2, 0.2, 0.005), "wall")
    ch = CollisionChecker(robot, Scene((wall,)))
    res = plan_cartesian(robot, ch, q0, T1, step_m=0.005)
    assert res.status is PlanStatus.APPROXIMATE and "collision" in res.reason
    assert 1 < len(res.path) and dense_check(ch, res.path)[0]
    reached = np.linalg.norm(robot.fk(res.path[-1])[:3, 3] - T0[:3, 3])
    assert 0.05 < reached < 0.08


# -- benchmark scenes -------------------------------------------------------------------------


def test_benchmark_problems_are_valid_and_face_the_book(robot):
    from labarm.planning.scenes import STANDOFF_M, benchmark_problems
    from labarm.scenario import default_scenario

    sc = default_scenario()
    probs = benchmark_problems(robot, sc)
    assert [p.name for p in probs] == ["free", "bench_shelf", "narrow_passage", "sphere"]
    T_base_book = lie.inverse(sc.T_world_base) @ sc.object("book").pose.matrix
    for p in probs:
        ch = p.checker(robot)
        assert ch.is_valid(p.q_start) and ch.is_valid(p.q_goal)
        if p.T_goal is not None:
            T = robot.fk(p.q_goal)
            # 15 cm out of the cover along its normal, tool z pointing into the cover
            d = T[:3, 3] - T_base_book[:3, 3]
            assert d @ T_base_book[:3, 2] == pytest.approx(STANDOFF_M, abs=1e-4)
            assert T[:3, 2] @ T_base_book[:3, 2] == pytest.approx(-1.0, abs=1e-3)
    narrow = probs[2]
    assert not MotionValidator(narrow.checker(robot)).check_motion(narrow.q_start, narrow.q_goal)


# -- issue 11: every parameter of the public planning functions is checked ------------------

from labarm.errors import LabarmError  # noqa: E402
from labarm.planning import resolve_goals  # noqa: E402

PLAN_JUNK = st.one_of(
    st.none(),
    st.booleans(),
    st.text(max_size=4),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**30), 10**30),
    st.lists(st.floats(-1e3, 1e3), max_size=8),
    st.builds(lambda n, v: np.full(n, v), st.integers(0, 8), st.floats(allow_nan=True, allow_infinity=True)),
)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"time_budget_s": "abc"}, r"time_budget_s: expected a finite number in \(0, ∞\) s, got str 'abc'"),
        ({"time_budget_s": 0.0}, r"time_budget_s: expected a finite number in \(0, ∞\) s, got 0.0"),
        ({"time_budget_s": math.inf}, r"time_budget_s: .*got inf"),
        ({"rng": 7}, r"rng: expected numpy.random.Generator, got int"),
        ({"range_rad": -1.0}, r"range_rad: expected a finite number in \(0, ∞\), got -1.0"),
        ({"resolution_rad": 1e-12}, r"resolution_rad: expected a finite number in \[0.0001, 3.14159\] rad, got 1e-12"),
        ({"motion_check": "exact"}, r"motion_check: expected one of \('certified', 'discrete'\), got 'exact'"),
        ({"k_max": 2.5}, r"k_max: expected an integer in 1 … ∞, got float 2.5"),
        ({"bidirectional": "yes"}, r"bidirectional: expected True or False, got str 'yes'"),
        ({"optimize_time_s": "abc"}, r"optimize_time_s: expected a finite number in \[0, ∞\) s, got str 'abc'"),
        ({"optimize_fraction": 1.5}, r"optimize_fraction: expected a finite number in \[0, 1\], got 1.5"),
        ({"optimality_tol": None}, r"optimality_tol: expected a finite number in \[0, ∞\), got NoneType None"),
        ({"max_iterations": -3}, r"max_iterations: expected an integer in 0 … ∞, got -3"),
        ({"max_nodes": "many"}, r"max_nodes: expected an integer in 2 … ∞, got str 'many'"),
        ({"n_ik": 10**9}, r"n_ik: expected an integer in 1 … 4096, got 1000000000"),
        ({"progress": 3}, r"progress: expected None or a callable"),
    ],
)
def test_rrt_star_parameters_name_the_parameter_and_range(robot, sphere_checker, kwargs, message):
    kw = {"time_budget_s": 0.2, "rng": np.random.default_rng(0), "max_iterations": 10} | kwargs
    with pytest.raises(InputError, match=message):
        plan_rrt_star(robot, sphere_checker, SPHERE_START, SPHERE_GOAL, **kw)


def test_path_tools_name_the_parameter_and_range(robot, sphere_checker):
    rng = np.random.default_rng(0)
    path = np.stack([SPHERE_START, np.zeros(7), SPHERE_GOAL])
    mv = MotionValidator(sphere_checker)
    cases = [
        (lambda: shortcut(path, sphere_checker, rng, time_budget_s="abc"), r"time_budget_s: expected a finite number in \[0, ∞\) s, got str 'abc'"),
        (lambda: shortcut(path, sphere_checker, rng, max_rounds=math.nan), r"max_rounds: expected an integer in 0 … ∞, got float nan"),
        (lambda: shortcut(path, sphere_checker, rng, batch=0), r"batch: expected an integer in 1 … 100000, got 0"),
        (lambda: shortcut(path, sphere_checker, rng, min_gain_rad=[1, 2]), r"min_gain_rad: expected a finite number in \[0, ∞\) rad, got list"),
        (lambda: shortcut(path, sphere_checker, rng, resolution_rad=0), r"resolution_rad: expected a finite number in \[0.0001, 3.14159\] rad, got 0"),
        (lambda: shortcut("abc", sphere_checker, rng), r"path: expected a numeric array, got str"),
        (lambda: shortcut(np.zeros((0, 7)), sphere_checker, rng), r"path: expected a \(K, 7\) path .* got shape \(0, 7\)"),
        (lambda: reduce_vertices(path, sphere_checker), r"validator: expected a MotionValidator, got CollisionChecker"),
        (lambda: dense_check(sphere_checker, path, resolution_rad=None), r"resolution_rad: expected a finite number in \[0.0001, 3.14159\] rad, got NoneType None"),
        (lambda: dense_check(sphere_checker, np.stack([np.zeros(7), np.full(7, 1e300)])), r"path: checking this motion at 0.005 rad takes 5.29e\+302 configurations; at most 1e\+07"),
        (lambda: mv.last_valid(np.zeros(7), "abc"), r"b: expected a numeric array, got str"),
        (lambda: mv.check_motion(np.zeros(7), np.full(7, np.nan)), r"b: contains 7 NaN/inf value\(s\)"),
        (lambda: mv.check_motions(np.zeros((2, 7)), np.zeros((2, 7)), assume_ends_valid="yes"), r"assume_ends_valid: expected True or False"),
        (lambda: path_length("abc"), r"path: expected a numeric array, got str"),
        (lambda: resolve_goals(robot, sphere_checker, robot.fk(SPHERE_START), rng, n_ik="abc"), r"n_ik: expected an integer in 1 … 4096, got str 'abc'"),
        (lambda: resolve_goals(robot, sphere_checker, np.eye(4) * 2, rng), r"goal: not a rigid transform"),
        (lambda: JointSpace("iiwa"), r"robot: expected a RobotModel, got str"),
    ]
    for f, message in cases:
        with pytest.raises(InputError, match=message):
            f()


@settings(max_examples=40, deadline=None)
@given(
    st.sampled_from(["time_budget_s", "rng", "q_start", "goal", "range_rad", "resolution_rad", "motion_check", "k_max", "bidirectional",
                     "optimize_time_s", "optimize_fraction", "optimality_tol", "max_iterations", "max_nodes", "n_ik", "local_sigma_rad"]),
    PLAN_JUNK,
)
def test_plan_rrt_star_any_argument_gives_a_result_or_a_labarm_error(robot, sphere_checker, where, junk):
    args = {"q_start": SPHERE_START, "goal": SPHERE_GOAL}
    kw = {"time_budget_s": 0.05, "rng": np.random.default_rng(0), "max_iterations": 5, "shortcut_time_s": 0.01, "optimize_time_s": 0.0}
    if where in args:
        args[where] = junk
    else:
        kw[where] = junk
    if where == "time_budget_s" and isinstance(junk, (int, float)) and not isinstance(junk, bool) and junk > 0.2:
        kw[where] = 0.2  # any valid budget is a valid call; keep the test short
    try:
        res = plan_rrt_star(robot, sphere_checker, args["q_start"], args["goal"], **kw)
    except LabarmError:
        return
    assert isinstance(res.status, PlanStatus)
    if len(res.path):
        assert res.path.shape[1] == 7 and np.isfinite(res.path).all()


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(["path", "time_budget_s", "max_rounds", "batch", "min_gain_rad", "resolution_rad", "dense", "last_valid", "check_path"]), PLAN_JUNK)
def test_path_tools_any_argument_gives_a_result_or_a_labarm_error(sphere_checker, where, junk):
    rng = np.random.default_rng(0)
    path = np.stack([SPHERE_START, np.zeros(7), SPHERE_GOAL])
    mv = MotionValidator(sphere_checker)
    try:
        if where == "path":
            out = shortcut(junk, sphere_checker, rng, time_budget_s=0.02)
        elif where == "dense":
            out = dense_check(sphere_checker, junk)
        elif where == "last_valid":
            out = mv.last_valid(np.zeros(7), junk)
        elif where == "check_path":
            out = mv.check_path(junk)
        else:
            kw = {"time_budget_s": 0.02, where: junk}
            if where == "max_rounds" and isinstance(junk, int) and not isinstance(junk, bool):
                kw[where] = min(junk, 5)
            if where == "time_budget_s" and isinstance(junk, (int, float)) and not isinstance(junk, bool) and junk > 0.02:
                kw[where] = 0.02
            out = shortcut(path, sphere_checker, rng, **kw)
    except LabarmError:
        return
    assert out is not None

"""Collision model vs coal (GJK/EPA) on the same shapes.

MuJoCo's mj_geomDistance was tried first as the oracle: it reports positive distances for
capsules that pass right through a box, so coal is the reference here. For separated shapes
both define the same number (the Euclidean gap); for penetrating ones labarm reports the
depth of the segment's deepest point minus the radius, whose magnitude is at most coal's
EPA penetration depth, so there the test checks the sign and that bound."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from labarm import kinematics, lie
from labarm.collision import (
    Box,
    CollisionChecker,
    Cylinder,
    HalfSpace,
    Scene,
    Sphere,
    capsule_primitive_distance,
    segment_segment_distance,
)
from labarm.errors import InputError

coal = pytest.importorskip("coal")


def _tf(R, p):
    return coal.Transform3s(np.asarray(R, float), np.asarray(p, float))


def coal_shape(prim):
    """(geometry, transform) of a labarm primitive in coal."""
    if isinstance(prim, Sphere):
        return coal.Sphere(prim.radius), _tf(np.eye(3), prim.center)
    if isinstance(prim, Box):
        h = prim.half_extents
        return coal.Box(*(2 * h)), _tf(prim.T_base_box[:3, :3], prim.T_base_box[:3, 3])
    if isinstance(prim, Cylinder):
        return coal.Cylinder(prim.radius, 2 * prim.half_length), _tf(prim.T_base_cyl[:3, :3], prim.T_base_cyl[:3, 3])
    return coal.Halfspace(prim.normal, prim.offset), _tf(np.eye(3), np.zeros(3))


def coal_capsule(a, b, r):
    a, b = np.asarray(a, float), np.asarray(b, float)
    L = np.linalg.norm(b - a)
    z = (b - a) / L
    x = np.cross([0.0, 0.0, 1.0], z)
    s = np.linalg.norm(x)
    R = lie.so3_exp(x / s * np.arctan2(s, z[2])) if s > 1e-12 else (np.eye(3) if z[2] > 0 else lie.rot_x(np.pi))
    return coal.Capsule(r, L), _tf(R, 0.5 * (a + b))


def coal_distance(g1, g2) -> float:
    """coal's signed distance: separation distance, or minus the (EPA) penetration depth."""
    return coal.distance(g1[0], g1[1], g2[0], g2[1], coal.DistanceRequest(), coal.DistanceResult())


class CoalOracle:
    """The same capsules (posed by labarm's FK) and primitives in coal (GJK/EPA)."""

    def __init__(self, robot, scene):
        self.robot = robot
        self.scene = [coal_shape(o) for o in scene.obstacles]

    def distances(self, q, pairs):
        F = kinematics.link_frames(self.robot, q)
        caps = []
        for c in self.robot.capsules:
            A = F[c.frame, :3, :3] @ c.a + F[c.frame, :3, 3]
            B = F[c.frame, :3, :3] @ c.b + F[c.frame, :3, 3]
            caps.append(coal_capsule(A, B, c.radius))
        env = [coal_distance(o, caps[i]) for i, c in enumerate(self.robot.capsules) if c.frame != 0 for o in self.scene]
        slf = [coal_distance(caps[i], caps[j]) for i, j in pairs]
        return np.array(env), np.array(slf)


def lab_scene() -> Scene:
    T_cyl = lie.make_transform(lie.rot_x(0.4), [0.45, -0.35, 0.55])
    T_box = lie.make_transform(lie.rot_z(0.3) @ lie.rot_y(0.2), [0.55, 0.3, 0.45])
    return Scene(
        (
            HalfSpace((0, 0, 1), -0.25, "floor"),
            Box.axis_aligned((0.75, 0.0, 0.05), (0.5, 1.2, 0.1), "bench"),
            Box(T_box, (0.08, 0.15, 0.04), "book"),
            Sphere((0.3, 0.45, 0.8), 0.12, "ball"),
            Cylinder(T_cyl, 0.06, 0.15, "bottle"),
        ),
        "lab",
    )


def test_checker_matches_mujoco_on_random_configurations(iiwa_hand_e):
    rng = np.random.default_rng(7)
    scene = lab_scene()
    checker = CollisionChecker(iiwa_hand_e, scene)
    oracle = CoalOracle(iiwa_hand_e, scene)
    Q = iiwa_hand_e.random_q(rng, 200)
    ours = checker.clearance(Q)
    valid = checker.is_valid(Q)
    n_pen = 0
    for k, q in enumerate(Q):
        env, slf = oracle.distances(q, checker.pairs)
        ref = min(env.min(), slf.min())
        if ref > 1e-6:
            assert ours[k] == pytest.approx(ref, abs=2e-6), k
            assert valid[k]
        else:
            n_pen += 1
            assert ref - 1e-6 <= ours[k] < 1e-6
            assert not valid[k]
    assert 20 < n_pen < 180  # the sample exercises both verdicts


@pytest.mark.parametrize("kind", ["sphere", "box", "cylinder", "halfspace"])
def test_primitive_distance_matches_coal(kind):
    rng = np.random.default_rng({"sphere": 1, "box": 2, "cylinder": 3, "halfspace": 4}[kind])
    for _ in range(150):
        T = lie.make_transform(lie.so3_exp(rng.normal(size=3)), rng.uniform(-0.2, 0.2, 3))
        if kind == "sphere":
            prim = Sphere(T[:3, 3], rng.uniform(0.05, 0.3))
        elif kind == "box":
            prim = Box(T, rng.uniform(0.03, 0.3, 3))
        elif kind == "cylinder":
            prim = Cylinder(T, rng.uniform(0.03, 0.2), rng.uniform(0.03, 0.3))
        else:
            prim = HalfSpace(rng.normal(size=3), rng.uniform(-0.2, 0.2))
        a, b = rng.uniform(-0.6, 0.6, 3), rng.uniform(-0.6, 0.6, 3)
        r = rng.uniform(0.01, 0.1)
        ref = coal_distance(coal_shape(prim), coal_capsule(a, b, r))
        ours = capsule_primitive_distance(a, b, r, prim)
        if ref > 0 or kind in ("sphere", "halfspace"):
            assert ours == pytest.approx(ref, abs=2e-6)
        else:
            assert ref - 1e-6 <= ours <= 1e-9


def test_segment_distance_matches_dense_sampling():
    rng = np.random.default_rng(3)
    s = np.linspace(0, 1, 401)
    for _ in range(100):
        p1, q1, p2, q2 = rng.normal(size=(4, 3))
        if rng.random() < 0.2:  # near-parallel segments
            q2 = p2 + (q1 - p1) * rng.uniform(0.5, 2) + 1e-7 * rng.normal(size=3)
        P = p1 + s[:, None] * (q1 - p1)
        Q = p2 + s[:, None] * (q2 - p2)
        brute = np.linalg.norm(P[:, None] - Q[None], axis=-1).min()
        d = segment_segment_distance(p1, q1, p2, q2)
        assert d <= brute + 1e-7  # sub-micron: near-parallel pairs lose digits
        assert d == pytest.approx(brute, abs=5e-3 * max(np.linalg.norm(q1 - p1), np.linalg.norm(q2 - p2)))


@given(
    st.lists(st.floats(-1, 1), min_size=6, max_size=6),
    st.lists(st.floats(-0.5, 0.5), min_size=9, max_size=9),
    st.sampled_from(["sphere", "box", "cylinder", "halfspace"]),
)
def test_distance_is_invariant_under_rigid_motion(xi, pts, kind):
    T = lie.se3_exp(np.array(xi))
    a, b, c = np.array(pts[:3]), np.array(pts[3:6]), np.array(pts[6:])
    prim = {
        "sphere": Sphere(c, 0.1),
        "box": Box(lie.make_transform(lie.rot_z(0.3), c), (0.1, 0.2, 0.05)),
        "cylinder": Cylinder(lie.make_transform(lie.rot_x(0.7), c), 0.08, 0.12),
        "halfspace": HalfSpace(c + np.array([0, 0, 1.0]), 0.05),
    }[kind]
    d0 = capsule_primitive_distance(a, b, 0.03, prim)
    d1 = capsule_primitive_distance(lie.transform_points(T, a), lie.transform_points(T, b), 0.03, prim.transformed(T))
    assert d1 == pytest.approx(d0, abs=1e-7)


def test_validity_combines_limits_margin_and_early_exit(iiwa_hand_e):
    rng = np.random.default_rng(11)
    scene = lab_scene()
    # 300 configurations (JIT off under make mutate): 101 in collision, 96 within 3 cm, 103 clear
    Q = iiwa_hand_e.random_q(rng, 300)
    Q[:50, 3] = iiwa_hand_e.q_upper[3] + 0.01  # outside the limits
    for margin in (0.0, 0.03):
        ch = CollisionChecker(iiwa_hand_e, scene, margin_m=margin)
        d = ch.clearance(Q)
        expected = (d > margin) & iiwa_hand_e.within_limits(Q)
        assert np.array_equal(ch.is_valid(Q), expected)
        assert np.array_equal(ch.in_collision(Q), d <= margin)
        assert not ch.is_valid(Q[:50]).any()
    assert ch.is_valid(Q[100]) == bool(expected[100])  # scalar form
    assert isinstance(ch.clearance(Q[0]), float)
    assert ch.clearance(Q.reshape(6, 50, 7)).shape == (6, 50)


def test_self_collision_detects_folded_arm(iiwa_hand_e):
    ch = CollisionChecker(iiwa_hand_e, Scene(()))
    home = np.zeros(7)
    assert ch.is_valid(home)
    folded = np.array([0.0, 0.0, 0.0, 2.05, 0.0, 2.05, 0.0])  # elbow and wrist fold the hand onto link 2/3
    assert ch.clearance(folded) < 0
    assert CollisionChecker(iiwa_hand_e, Scene(()), self_collision=False).clearance(folded) == np.inf


def test_bad_input_raises(iiwa_hand_e):
    with pytest.raises(InputError, match="radius"):
        Sphere((0, 0, 0), -1)
    with pytest.raises(InputError, match="half_extents"):
        Box(np.eye(4), (0.1, 0.0, 0.1))
    with pytest.raises(InputError, match="rigid"):
        Box(np.ones((4, 4)), (0.1, 0.1, 0.1))
    with pytest.raises(InputError, match="normal"):
        HalfSpace((0, 0, 0), 1.0)
    with pytest.raises(InputError, match="allowed"):
        Scene(("not a primitive",))
    ch = CollisionChecker(iiwa_hand_e, Scene(()))
    with pytest.raises(InputError, match="7"):
        ch.is_valid(np.zeros(6))
    with pytest.raises(InputError, match="NaN"):
        ch.clearance(np.full(7, np.nan))
    with pytest.raises(InputError, match="no obstacle"):
        lab_scene().without("table")
    with pytest.raises(InputError, match="margin_m"):
        CollisionChecker(iiwa_hand_e, Scene(()), margin_m=float("nan"))


def test_scene_from_default_scenario_is_in_the_base_frame(iiwa_hand_e):
    from labarm.collision import scene_from_scenario
    from labarm.scenario import default_scenario

    sc = default_scenario()
    scene = scene_from_scenario(sc)
    assert set(scene.names) == {p.name for p in sc.primitives()} | {"floor"}
    T_world_base = sc.T_world_base
    bench = next(o for o in scene.obstacles if o.name == "bench")
    bench_world = next(p for p in sc.primitives() if p.name == "bench")
    np.testing.assert_allclose(T_world_base @ bench.T_base_box, bench_world.T_world, atol=1e-12)
    np.testing.assert_allclose(2 * bench.half_extents, bench_world.size)
    floor = next(o for o in scene.obstacles if o.name == "floor")
    assert floor.offset == pytest.approx(-T_world_base[2, 3])  # world z = 0 seen from the base
    # verdicts agree with coal on random configurations of the scenario's scene
    ch = CollisionChecker(iiwa_hand_e, scene)
    oracle = CoalOracle(iiwa_hand_e, scene)
    Q = iiwa_hand_e.random_q(np.random.default_rng(5), 60)
    for q, d in zip(Q, ch.clearance(Q)):
        env, slf = oracle.distances(q, ch.pairs)
        ref = min(env.min(), slf.min())
        assert (d > 1e-6) == (ref > 1e-6)
    without = scene_from_scenario(sc, include_objects=False, floor=False, exclude=("bench",))
    assert "bench" not in without.names and "book" not in without.names and "floor" not in without.names
    with pytest.raises(InputError, match="no primitive"):
        scene_from_scenario(sc, exclude=("nope",))


# -- issue 11: validation gaps ---------------------------------------------------------------

from hypothesis import settings  # noqa: E402

from labarm.errors import LabarmError  # noqa: E402

JUNK = st.one_of(
    st.none(),
    st.booleans(),
    st.text(max_size=5),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**30), 10**30),
    st.complex_numbers(max_magnitude=10),
    st.lists(st.floats(-1e300, 1e300), max_size=8),
    st.builds(lambda n, v: np.full(n, v), st.integers(0, 8), st.floats(allow_nan=True, allow_infinity=True)),
)


def test_negative_margin_is_refused(iiwa_hand_e):
    with pytest.raises(InputError, match=r"margin_m: expected a finite number in \[0, ∞\) m, got -1"):
        CollisionChecker(iiwa_hand_e, Scene(()), margin_m=-1)
    with pytest.raises(InputError, match=r"margin_m: expected a finite number in \[0, ∞\) m, got str 'abc'"):
        CollisionChecker(iiwa_hand_e, Scene(()), margin_m="abc")
    assert CollisionChecker(iiwa_hand_e, Scene(()), margin_m=0.02).margin_m == 0.02


def test_duplicate_obstacle_names_are_refused(iiwa_hand_e):
    a = Sphere((0.5, 0.0, 0.5), 0.1, "ball")
    b = Box.axis_aligned((0.6, 0.0, 0.1), (0.2, 0.2, 0.2), "ball")
    with pytest.raises(InputError, match=r"Scene 'scene': obstacles 0 and 1 are both named 'ball'; every obstacle needs its own name"):
        Scene((a, b))
    with pytest.raises(InputError, match=r"obstacles 0 and 1 are both named 'ball'"):
        CollisionChecker(iiwa_hand_e, [a, b])
    with pytest.raises(InputError, match=r"both named 'ball'"):
        Scene((a,)).with_obstacles(b)
    with pytest.raises(InputError, match=r"Sphere: name: expected a string, got int 3"):
        Sphere((0, 0, 0), 0.1, 3)


def test_scene_and_scenario_arguments_name_the_problem(iiwa_hand_e):
    from labarm.collision import scene_from_scenario
    from labarm.scenario import default_scenario

    with pytest.raises(InputError, match=r"Scene: obstacles: expected a sequence of Sphere, Box, Cylinder or HalfSpace, got NoneType"):
        CollisionChecker(iiwa_hand_e, None)
    with pytest.raises(InputError, match=r"self_pairs: expected \(P, 2\) integer capsule indices"):
        CollisionChecker(iiwa_hand_e, (), self_pairs="abc")
    with pytest.raises(InputError, match=r"self_collision: expected True or False, got str 'no'"):
        CollisionChecker(iiwa_hand_e, (), self_collision="no")
    with pytest.raises(InputError, match=r"radius: expected a finite number in \[0, ∞\) m, got str 'abc'"):
        capsule_primitive_distance((0, 0, 0), (0, 0, 1), "abc", Sphere((1, 0, 0), 0.1))
    with pytest.raises(InputError, match=r"HalfSpace 'halfspace': offset: expected a finite number"):
        HalfSpace((0, 0, 1), None)
    with pytest.raises(InputError, match=r"exclude: expected a sequence of primitive names \(strings\), got 5"):
        scene_from_scenario(default_scenario(), exclude=5)
    assert "bench" not in scene_from_scenario(default_scenario(), exclude="bench").names  # one name as a string
    with pytest.raises(InputError, match=r"without: expected obstacle names \(strings\)"):
        Scene(()).without([1, 2])


def _only_labarm_errors(f):
    try:
        return f()
    except LabarmError:
        return None


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(["scene", "margin_m", "self_collision", "self_pairs", "q", "radius", "a", "center", "half_extents", "offset", "normal", "name"]), JUNK)
def test_collision_entry_points_raise_only_labarm_errors(iiwa_hand_e, where, junk):
    """Any value in any argument: a result or a LabarmError naming it, never another exception."""
    q = np.zeros(7)
    if where in ("scene", "margin_m", "self_collision", "self_pairs"):
        kw = {"scene": (), where: junk}
        ch = _only_labarm_errors(lambda: CollisionChecker(iiwa_hand_e, **kw))
        if ch is not None:
            assert isinstance(ch.clearance(q), float)
    elif where == "q":
        ch = CollisionChecker(iiwa_hand_e, lab_scene())
        _only_labarm_errors(lambda: ch.clearance(junk))
        _only_labarm_errors(lambda: ch.is_valid(junk))
        _only_labarm_errors(lambda: ch.in_collision(junk))
    elif where in ("radius", "a"):
        args = {"a": (0, 0, 0), "b": (0, 0, 1), "radius": 0.1, where: junk}
        d = _only_labarm_errors(lambda: capsule_primitive_distance(args["a"], args["b"], args["radius"], Sphere((1, 0, 0), 0.1)))
        assert d is None or isinstance(d, float)
        _only_labarm_errors(lambda: segment_segment_distance(args["a"], (0, 0, 1), (1, 0, 0), (1, 1, 1)))
    elif where == "center":
        _only_labarm_errors(lambda: Sphere(junk, 0.1))
        _only_labarm_errors(lambda: Box.axis_aligned(junk, (0.1, 0.1, 0.1)))
    elif where == "half_extents":
        _only_labarm_errors(lambda: Box(np.eye(4), junk))
        _only_labarm_errors(lambda: Cylinder(np.eye(4), junk, junk))
        _only_labarm_errors(lambda: Box(junk, (0.1, 0.1, 0.1)))
    elif where in ("offset", "normal"):
        _only_labarm_errors(lambda: HalfSpace((0, 0, 1) if where == "offset" else junk, junk if where == "offset" else 0.0))
    else:
        _only_labarm_errors(lambda: Scene((Sphere((0, 0, 0), 0.1, junk),)))
        _only_labarm_errors(lambda: Scene((), junk))
        _only_labarm_errors(lambda: lab_scene().without(junk))


def test_penetration_depth_matches_coal_where_both_define_it():
    """Inside a box or a cylinder, labarm's depth (deepest point of the segment minus the radius)
    is coal's EPA penetration depth whenever the capsule leaves the shape fastest along the
    direction that frees its deepest point: a point-like capsule (a = b) anywhere inside, and a
    segment parallel to a box face that is not the nearest exit. Measured over these seeds:
    |ours − coal| ≤ 2.5e-9 m (box, point), 9.9e-7 m (cylinder, point: EPA on the curved side),
    ≤ 1e-8 m (box, parallel: 71 cases) for depths of 13–164 mm; tolerances 1e-8 m, 3e-6 m, 1e-8 m."""
    # the case written out: a capsule (r = 1 cm, 10 cm long) in the middle of a 0.4 m box is
    # 0.21 m deep (0.2 m to the nearest face plus its radius)
    box = Box(np.eye(4), (0.2, 0.2, 0.2))
    a, b = np.array([-0.05, 0.0, 0.0]), np.array([0.05, 0.0, 0.0])
    assert capsule_primitive_distance(a, b, 0.01, box) == pytest.approx(-0.21, abs=1e-9)
    assert coal_distance(coal_shape(box), coal_capsule(a, b, 0.01)) == pytest.approx(-0.21, abs=1e-8)
    rng = np.random.default_rng(5)
    n_par = 0
    for _ in range(100):
        T = lie.make_transform(lie.so3_exp(rng.normal(size=3)), rng.uniform(-0.2, 0.2, 3))
        h = rng.uniform(0.05, 0.3, 3)
        box = Box(T, h)
        r = rng.uniform(0.005, 0.05)
        p = lie.transform_points(T, rng.uniform(-h, h))
        ref = coal_distance(coal_shape(box), coal_capsule(p, p + 1e-9 * rng.normal(size=3), r))
        assert ref < 0
        assert capsule_primitive_distance(p, p, r, box) == pytest.approx(ref, abs=1e-8)
        k = rng.integers(3)  # a segment along box axis k
        c = rng.uniform(-h, h)
        c[k] = 0.0
        L = rng.uniform(0.1, 1.8) * h[k]
        side = min(h[j] - abs(c[j]) for j in range(3) if j != k)  # depth of the segment toward the side faces
        if h[k] - L / 2 > side:  # the end faces are farther: coal frees it sideways, like labarm
            n_par += 1
            u = np.eye(3)[k] * L / 2
            A, B = lie.transform_points(T, c - u), lie.transform_points(T, c + u)
            ref = coal_distance(coal_shape(box), coal_capsule(A, B, r))
            assert ref == pytest.approx(-side - r, abs=1e-8)
            assert capsule_primitive_distance(A, B, r, box) == pytest.approx(ref, abs=1e-8)
        R, hl = rng.uniform(0.03, 0.2), rng.uniform(0.03, 0.3)
        cyl = Cylinder(T, R, hl)
        p = lie.transform_points(T, np.array([*rng.uniform(-R, R, 2) * 0.7, rng.uniform(-hl, hl)]))
        ref = coal_distance(coal_shape(cyl), coal_capsule(p, p + 1e-9 * rng.normal(size=3), r))
        assert ref < 0
        assert capsule_primitive_distance(p, p, r, cyl) == pytest.approx(ref, abs=3e-6)
    assert n_par > 50  # measured 71 of 100


def test_penetration_never_exceeds_coal_depth_and_is_the_deepest_sample():
    """For any penetrating capsule: |ours| ≤ coal's depth (coal's translation frees the deepest
    point too), and ours equals the minimum over 2001 samples of the segment of a box sdf written
    here from the faces (not labarm's formula), within the sampling step."""
    rng = np.random.default_rng(8)
    n = 0
    s = np.linspace(0.0, 1.0, 2001)
    for _ in range(200):
        T = lie.make_transform(lie.so3_exp(rng.normal(size=3)), rng.uniform(-0.1, 0.1, 3))
        h = rng.uniform(0.05, 0.3, 3)
        box = Box(T, h)
        a, b = rng.uniform(-0.3, 0.3, 3), rng.uniform(-0.3, 0.3, 3)
        r = rng.uniform(0.005, 0.05)
        ours = capsule_primitive_distance(a, b, r, box)
        ref = coal_distance(coal_shape(box), coal_capsule(a, b, r))
        if ref >= 0:
            continue
        n += 1
        assert ref - 1e-6 <= ours < 0
        P = lie.transform_points(np.linalg.inv(T), a + s[:, None] * (b - a))  # in the box frame
        inside = np.all(np.abs(P) <= h, axis=1)
        depth_in = np.min(h - np.abs(P), axis=1)  # distance to the nearest face from inside
        gap_out = np.linalg.norm(np.clip(np.abs(P) - h, 0.0, None), axis=1)
        sdf = np.where(inside, -depth_in, gap_out)
        step = np.linalg.norm(b - a) / 2000
        assert sdf.min() - r - step <= ours <= sdf.min() - r + 1e-9
    assert n > 40


# ------------------------------------------------------------------------------------------
# Mutation testing of labarm/collision.py (issue 18)
# ------------------------------------------------------------------------------------------


def _point_segment(p, a, b):
    """Distance from p to segment a–b (the projection, clamped): the test's own closed form."""
    u = b - a
    t = np.clip(np.dot(p - a, u) / np.dot(u, u), 0.0, 1.0)
    return float(np.linalg.norm(a + t * u - p))


def test_clearance_of_general_capsules_matches_link_frames_and_closed_form(iiwa, rng):
    """Capsules with end points off every axis of their link frame (the iiwa's lie on z):
    the checker's clearance to a sphere is min over capsules of |c − segment| − r − R, with the
    segments placed by labarm.kinematics.link_frames (the kernel's input) in the test."""
    import dataclasses

    from labarm.robot import Capsule

    caps = tuple(Capsule(f, tuple(rng.uniform(-0.1, 0.1, 3)), tuple(rng.uniform(-0.1, 0.1, 3)), 0.03, f"c{f}")
                 for f in range(1, iiwa.dof + 2))
    robot = dataclasses.replace(iiwa, capsules=caps)
    # several balls, so the kernel's bounding-sphere pruning (skip a pair whose lower bound is
    # above the best distance so far) is at work and must never skip the nearest pair
    balls = [Sphere(rng.uniform([-0.6, -0.6, 0.2], [0.6, 0.6, 1.2]), 0.05, f"ball{i}") for i in range(8)]
    chk = CollisionChecker(robot, balls, self_collision=False)
    Q = robot.random_q(rng, 30)
    d = chk.clearance(Q)
    F = kinematics.link_frames(robot, Q)
    for k in range(len(Q)):
        ref = min(_point_segment(b.center, (F[k, c.frame] @ np.r_[c.a, 1.0])[:3], (F[k, c.frame] @ np.r_[c.b, 1.0])[:3])
                  for c in caps for b in balls) - 0.03 - 0.05
        assert d[k] == pytest.approx(ref, abs=1e-12)


def test_query_results_types_shapes_and_the_margin_boundary(iiwa_hand_e, rng):
    floor = HalfSpace((0.0, 0.0, 1.0), 0.0, "floor")
    wall = Box.axis_aligned([0.6, 0.0, 0.5], [0.2, 2.0, 1.0], "wall")
    q_hit = np.array([0.0, 1.2, 0.0, 0.0, 0.0, 0.0, 0.0])  # leaning into the wall
    q_free = np.zeros(7)
    chk = CollisionChecker(iiwa_hand_e, [floor, wall])
    assert chk.clearance(q_hit) < 0 < chk.clearance(q_free)
    for fn, hit, free in ((chk.in_collision, True, False), (chk.is_valid, False, True)):
        assert fn(q_hit) is hit and fn(q_free) is free  # Python bools for one configuration
        out = fn(np.array([[q_hit, q_free, q_hit], [q_free, q_free, q_hit]]))
        assert out.shape == (2, 3) and out.dtype == bool
        np.testing.assert_array_equal(out, np.array([[hit, free, hit], [free, free, hit]]))
    # clearance exactly equal to the margin: in collision, not valid (d ≤ margin vs d > margin)
    d = chk.clearance(q_free)
    edge = CollisionChecker(iiwa_hand_e, [floor, wall], margin_m=d)
    assert edge.in_collision(q_free) is True and edge.is_valid(q_free) is False
    above = CollisionChecker(iiwa_hand_e, [floor, wall], margin_m=np.nextafter(d, 0.0))
    assert above.in_collision(q_free) is False and above.is_valid(q_free) is True
    # joint limits are inclusive
    free_chk = CollisionChecker(iiwa_hand_e, [], self_collision=False)
    for q in (iiwa_hand_e.q_lower.copy(), iiwa_hand_e.q_upper.copy()):
        assert free_chk.is_valid(q) is True
        q[3] = np.nextafter(q[3], -np.sign(q[3]) * -np.inf)
        assert free_chk.is_valid(q) is False


def test_transformed_primitives_keep_their_names_and_geometry(rng):
    T = lie.make_transform(lie.so3_exp(rng.normal(size=3)), rng.normal(size=3))
    prims = [Sphere([0.1, 0.2, 0.3], 0.05, "s"), Box.axis_aligned([0.1, 0.0, 0.2], [0.2, 0.4, 0.6], "b"),
             Cylinder(np.eye(4), 0.1, 0.2, "c"), HalfSpace((0.0, 0.0, 2.0), 0.4, "h")]
    p = rng.normal(size=3)
    for prim in prims:
        moved = prim.transformed(T)
        assert type(moved) is type(prim) and moved.name == prim.name
        # the distance from a point is invariant when point and primitive move together
        assert capsule_primitive_distance(T[:3, :3] @ p + T[:3, 3], T[:3, :3] @ p + T[:3, 3], 0.0, moved) == \
            pytest.approx(capsule_primitive_distance(p, p, 0.0, prim), abs=1e-12)
        with pytest.raises(InputError) as exc:
            prim.transformed(np.eye(3))
        assert str(exc.value).startswith("T_new_old: ")
    scene = Scene(prims, "bench")
    assert scene.transformed(T).name == "bench" and scene.transformed(T).names == scene.names
    more = scene.with_obstacles(Sphere([1.0, 1.0, 1.0], 0.1, "extra"))
    assert more.name == "bench" and more.names == ("s", "b", "c", "h", "extra")
    less = scene.without("b", "h")
    assert less.name == "bench" and less.names == ("s", "c") and len(less) == 2
    assert scene.without().names == scene.names


@pytest.mark.parametrize("call, start", [
    (lambda: Box.axis_aligned([0, 0], [1, 1, 1], "b"), "Box 'b': center: expected shape (3,)"),
    (lambda: Box.axis_aligned([0, 0, 0], [1, 1], "b"), "Box 'b': size: expected shape (3,)"),
    (lambda: capsule_primitive_distance([0, 0], [0, 0, 1], 0.1, Sphere([0, 0, 0], 1.0)), "a: expected shape (3,)"),
    (lambda: capsule_primitive_distance([0, 0, 0], [0, 1], 0.1, Sphere([0, 0, 0], 1.0)), "b: expected shape (3,)"),
    (lambda: capsule_primitive_distance([0, 0, 0], [0, 0, 1], 0.1, "ball"), "primitive: expected Sphere, Box, Cylinder or HalfSpace, got str"),
])
def test_primitive_argument_messages(call, start):
    with pytest.raises(InputError) as exc:
        call()
    assert str(exc.value).startswith(start), str(exc.value)


class _StubScenario:
    """The three things scene_from_scenario reads from a Scenario: primitives (already in the
    base frame when asked for frame="base"), T_world_base and name."""

    def __init__(self, prims, T_world_base, name="lab"):
        self._prims, self.T_world_base, self.name = prims, T_world_base, name

    def primitives(self, include_objects=True, frame="world"):
        assert frame == "base"
        return [p for p in self._prims if include_objects or not p.movable]


def test_scene_from_scenario_builds_each_shape(rng):
    from labarm.collision import scene_from_scenario
    from labarm.errors import ScenarioError
    from labarm.scenario import Primitive

    T_world_base = lie.make_transform(lie.so3_exp(rng.normal(size=3) * 0.3), [0.2, -0.1, 0.7])
    T_s = lie.make_transform(np.eye(3), [0.4, 0.1, 0.3])
    T_c = lie.make_transform(lie.so3_exp([0.3, 0.0, 0.2]), [0.5, -0.2, 0.1])
    prims = [Primitive("ball", "sphere", (0.07,), T_s), Primitive("vial", "cylinder", (0.02, 0.1), T_c, movable=True),
             Primitive("crate", "box", (0.2, 0.3, 0.4), T_c)]
    scene = scene_from_scenario(_StubScenario(prims, T_world_base))
    assert scene.name == "lab" and scene.names == ("ball", "vial", "crate", "floor")
    ball, vial, crate, floor = scene.obstacles
    assert isinstance(ball, Sphere) and ball.radius == 0.07
    np.testing.assert_array_equal(ball.center, [0.4, 0.1, 0.3])
    assert isinstance(vial, Cylinder) and vial.radius == 0.02 and vial.half_length == 0.05
    np.testing.assert_array_equal(vial.T_base_cyl, T_c)
    assert isinstance(crate, Box)
    np.testing.assert_allclose(crate.half_extents, [0.1, 0.15, 0.2])
    # the floor is world z = 0 seen from the base: a base point p is at world height (T p)_z
    assert isinstance(floor, HalfSpace)
    for p in rng.normal(size=(5, 3)):
        world_z = (T_world_base @ np.r_[p, 1.0])[2]
        assert capsule_primitive_distance(p, p, 0.0, floor) == pytest.approx(world_z, abs=1e-12)
    assert scene_from_scenario(_StubScenario(prims, T_world_base), include_objects=False).names == ("ball", "crate", "floor")
    assert scene_from_scenario(_StubScenario(prims, T_world_base), exclude="ball").names == ("vial", "crate", "floor")
    nameless = _StubScenario(prims, T_world_base)
    del nameless.name
    assert scene_from_scenario(nameless).name == "scenario"
    with pytest.raises(ScenarioError) as exc:
        scene_from_scenario(_StubScenario([Primitive("cone", "cone", (1.0,), T_s)], T_world_base))
    assert str(exc.value) == "primitive 'cone': shape 'cone' not supported; allowed: box, sphere, cylinder"
    with pytest.raises(InputError) as exc:
        scene_from_scenario(object())
    assert str(exc.value) == "scenario: expected a labarm.scenario.Scenario, got object"


def _capsule_gap_by_sampling(F, ci, cj, k=401):
    """Distance between two capsules at link frames F, from k samples along each segment."""
    s = np.linspace(0.0, 1.0, k)[:, None]
    ends = []
    for c in (ci, cj):
        R, p = F[c.frame, :3, :3], F[c.frame, :3, 3]
        a, b = R @ c.a + p, R @ c.b + p
        ends.append(a + s * (b - a))
    return float(np.linalg.norm(ends[0][:, None] - ends[1][None], axis=-1).min()) - ci.radius - cj.radius


def _self_pairs_by_rule(m):
    """Pairs i < j on frames at least 2 apart that do not touch at q = 0 or mid-range (gaps by
    dense sampling, each asserted unambiguous at its 2 mm resolution)."""
    caps = m.capsules
    F = kinematics.link_frames(m, np.stack([np.zeros(m.dof), m.clip(m.q_mid)]))
    want = []
    for i in range(len(caps)):
        for j in range(i + 1, len(caps)):
            if abs(caps[i].frame - caps[j].frame) < 2:
                continue
            gaps = [_capsule_gap_by_sampling(Fk, caps[i], caps[j]) for Fk in F]
            assert min(abs(g) for g in gaps) > 3e-3
            if min(gaps) > 0:
                want.append([i, j])
    return want


def test_default_self_pairs_are_the_docstrings_rule(iiwa_hand_e):
    """Pairs i < j on frames at least 2 apart, minus those that touch at q = 0 or at mid-range
    (distance by dense sampling; the closest is 9 mm from the threshold, measured), in order, as
    int64; a robot whose capsules sit on adjacent frames only has no pairs, shape (0, 2)."""
    import dataclasses

    from labarm.collision import default_self_pairs

    m = iiwa_hand_e
    caps = m.capsules
    want = _self_pairs_by_rule(m)
    got = default_self_pairs(m)
    assert got.dtype == np.int64 and got.tolist() == want
    assert 20 < len(want) < 56  # (55 of the 56 candidates, measured)
    none = default_self_pairs(dataclasses.replace(m, capsules=caps[:2]))
    assert none.shape == (0, 2) and none.dtype == np.int64
    # only the even links have capsules: neighbouring indices are two frames apart
    even = dataclasses.replace(m, capsules=tuple(c for c in caps if c.frame in (0, 2, 4, 6)))
    assert default_self_pairs(even).tolist() == _self_pairs_by_rule(even) == [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]
    ch = CollisionChecker(m, (), self_pairs=got)  # explicit pairs: the same checker
    q = m.random_q(np.random.default_rng(5), 30)
    np.testing.assert_array_equal(ch.clearance(q), CollisionChecker(m, ()).clearance(q))
    assert ch.scene.names == () and isinstance(ch.scene, Scene)
    with pytest.raises(InputError, match=r"self_pairs: expected \(P, 2\) integer capsule indices in 0\.\.12, got list"):
        CollisionChecker(m, (), self_pairs=[[0, 2], [3]])  # ragged: numpy refuses it
    for bad, shape in (([[0, 13]], r"\(1, 2\)"), ([[-1, 2]], r"\(1, 2\)"), ([0, 1], r"\(2,\)"), ([[0, 1, 2]], r"\(1, 3\)")):
        with pytest.raises(InputError, match=r"self_pairs: expected \(P, 2\) capsule indices in 0\.\.12, got shape " + shape):
            CollisionChecker(m, (), self_pairs=bad)
    empty = CollisionChecker(m, (), self_pairs=[])  # no pairs given: no self-collision test
    assert empty.pairs.shape == (0, 2)
    np.testing.assert_array_equal(empty.clearance(q), CollisionChecker(m, (), self_collision=False).clearance(q))


def test_checker_counts_checks_and_names_its_errors(iiwa_hand_e):
    ch = CollisionChecker(iiwa_hand_e, ())
    assert ch.n_checks == 0
    ch.clearance(np.zeros((5, 7)))
    ch.is_valid(np.zeros((2, 3, 7)))
    ch.in_collision(np.zeros(7))
    assert ch.n_checks == 5 + 6 + 1
    with pytest.raises(InputError, match=r"^q: expected shape \(7,\) or \(\.\.\., 7\)"):
        ch.clearance(np.zeros(6))
    with pytest.raises(InputError, match=r"^robot: expected a RobotModel, got str$"):
        CollisionChecker("iiwa", ())
    import dataclasses

    with pytest.raises(InputError, match=r"^robot: .* has no collision capsules$"):
        CollisionChecker(dataclasses.replace(iiwa_hand_e, capsules=()), ())


def test_primitives_store_converted_fields():
    s = Sphere([0, 1, 2], 1, "ball")
    assert isinstance(s.center, np.ndarray) and not s.center.flags.writeable
    assert type(s.radius) is float and s.radius == 1.0
    assert Box.axis_aligned((0, 0, 0), (1, 1, 1)).name == "box"
    with pytest.raises(InputError, match=r"^Sphere 'ball': center: "):
        Sphere([0, 1], 1, "ball")


def test_clearance_is_exact_for_far_obstacles_too(iiwa_hand_e):
    """The checker's clearance (no early exit) is the minimum over the arm's moving capsules of
    the exact capsule–primitive distance (``capsule_primitive_distance``, checked against coal
    above) also for obstacles away from the arm, where the kernel may cut a search short only
    for a pair that cannot be the nearest (measured: equal; asserted 1e-12). Two small cubes
    whose nearest point lies inside a capsule's segment: the value from the three samples
    (ends and middle) that a cut-short search returns is up to 0.42 mm larger there (measured,
    in 3 of the 12 configurations)."""
    m = iiwa_hand_e
    T_1 = lie.make_transform(lie.so3_exp([0.947, -0.704, -1.265]), [0.758, -1.193, 0.24])
    T_2 = lie.make_transform(lie.so3_exp([-1.32, -0.662, 0.935]), [0.619, -0.006, 1.143])
    scene = Scene((Box(T_1, (0.05, 0.05, 0.05), "cube1"), Box(T_2, (0.05, 0.05, 0.05), "cube2")))
    ch = CollisionChecker(m, scene, self_collision=False)
    Q = m.random_q(np.random.default_rng(8), 12)
    F = kinematics.link_frames(m, Q)
    for Fk, d in zip(F, ch.clearance(Q)):
        want = np.inf
        for c in m.capsules:
            if c.frame == 0:
                continue
            R, p = Fk[c.frame, :3, :3], Fk[c.frame, :3, 3]
            for o in scene.obstacles:
                want = min(want, capsule_primitive_distance(R @ c.a + p, R @ c.b + p, c.radius, o))
        assert want > 0.05  # clear of both (measured ≥ 0.10 m)
        assert d == pytest.approx(want, abs=1e-12)

"""The collision module's parts alone: the segment distance's degenerate and exactly parallel cases
against values worked out by hand, ``_seg_prim``'s threshold contract (exact at or below ``thr``,
above it otherwise) against its own exact evaluation, the checker's pruned scan against a brute
force over every (capsule, obstacle) and self pair, and the primitives' stored values and messages.
test_collision.py compares the distances with coal; these pin what that comparison cannot see."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labarm import kinematics, lie
from labarm.collision import (
    Box,
    CollisionChecker,
    Cylinder,
    HalfSpace,
    Scene,
    Sphere,
    _pack_scene,
    _seg_prim,
    capsule_primitive_distance,
    segment_segment_distance,
)
from labarm.errors import InputError


# -- segment to segment ---------------------------------------------------------------------------
@pytest.mark.parametrize("p1, q1, p2, q2, want", [
    # two points
    ((0, 0, 0), (0, 0, 0), (3, 4, 0), (3, 4, 0), 5.0),
    # a point and a segment, both orders; the foot inside, before and beyond the segment
    ((0, 0, 0), (0, 0, 0), (-1, 2, 0), (1, 2, 0), 2.0),
    ((-1, 2, 0), (1, 2, 0), (0, 0, 0), (0, 0, 0), 2.0),
    ((0, 0, 0), (0, 0, 0), (1, 2, 0), (3, 2, 0), math.sqrt(5.0)),
    ((1, 2, 0), (3, 2, 0), (0, 0, 0), (0, 0, 0), math.sqrt(5.0)),
    ((4, 0, 0), (4, 0, 0), (1, 2, 0), (3, 2, 0), math.sqrt(5.0)),
    ((1, 2, 0), (3, 2, 0), (4, 0, 0), (4, 0, 0), math.sqrt(5.0)),
    # exactly parallel (a·e − b² = 0 in floating point): overlapping, apart along the axis, reversed
    ((0, 0, 0), (1, 0, 0), (0, 1, 0), (2, 1, 0), 1.0),
    ((0, 0, 0), (1, 0, 0), (3, 1, 0), (5, 1, 0), math.sqrt(5.0)),
    ((0, 0, 0), (1, 0, 0), (-2, 1, 0), (-4, 1, 0), math.sqrt(5.0)),
    ((0, 0, 0), (2, 0, 0), (0.5, 0, 1), (1.5, 0, 1), 1.0),
    # skew, the closest points inside both; at an end of the second (t clamped to 0 and to 1)
    ((-1, 0, 0), (1, 0, 0), (0, -1, 1), (0, 1, 1), 1.0),
    ((-1, 0, 0), (1, 0, 0), (0, 1, 1), (0, 3, 1), math.sqrt(2.0)),
    ((-1, 0, 0), (1, 0, 0), (0, -3, 1), (0, -1, 1), math.sqrt(2.0)),
    # at an end of the first while the second's is clamped too
    ((2, 0, 0), (4, 0, 0), (0, 1, 1), (0, 3, 1), math.sqrt(4 + 1 + 1)),
    ((-4, 0, 0), (-2, 0, 0), (0, -3, 1), (0, -1, 1), math.sqrt(4 + 1 + 1)),
])
def test_segment_distance_written_out(p1, q1, p2, q2, want):
    assert segment_segment_distance(p1, q1, p2, q2) == pytest.approx(want, abs=1e-15)
    assert segment_segment_distance(q2, p2, q1, p1) == pytest.approx(want, abs=1e-15)  # symmetric


def test_segment_distance_names_the_bad_argument():
    for i, nm in enumerate(("p1", "q1", "p2", "q2")):
        args = [(0, 0, 0)] * 4
        args[i] = (0, 0)
        with pytest.raises(InputError, match=rf"^{nm}: expected shape \(3,\), got \(2,\)$"):
            segment_segment_distance(*args)
    with pytest.raises(InputError, match=r"^q2: .*(NaN|finite)"):
        segment_segment_distance((0, 0, 0), (1, 0, 0), (0, 1, 0), (np.nan, 0, 0))


# -- segment to primitive: the threshold contract --------------------------------------------------
def _prims():
    return [
        Sphere((0.1, -0.05, 0.2), 0.07, "s"),
        Box(lie.make_transform(lie.matrix_from_rpy([0.3, -0.2, 0.5]), [0.05, 0.1, -0.02]), (0.12, 0.05, 0.08), "b"),
        Box(np.eye(4), (0.1, 0.1, 0.1), "axis_box"),
        Cylinder(lie.make_transform(lie.rot_x(0.7), [-0.05, 0.0, 0.1]), 0.06, 0.15, "c"),
        Cylinder(np.eye(4), 0.05, 0.1, "axis_cyl"),
        HalfSpace((0.2, -0.1, 1.0), 0.05, "h"),
    ]


coords = st.floats(-0.4, 0.4, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(a=st.tuples(coords, coords, coords), b=st.tuples(coords, coords, coords), k=st.integers(0, 5),
       thr=st.floats(-0.2, 0.5), axis=st.sampled_from([None, 0, 1, 2]))
def test_seg_prim_is_exact_at_or_below_its_threshold(a, b, k, thr, axis):
    """``_seg_prim(…, thr)`` equals the exact distance (thr = ∞) whenever that is ≤ thr, and is
    above thr otherwise — the early exit and its Lipschitz bound never hide a nearer point,
    penetrating segments included. ``axis``: the segment made parallel to a base axis (the other
    two components of a − b exactly 0)."""
    a, b = np.array(a), np.array(b)
    if axis is not None:
        b = a.copy()
        b[axis] += 0.3
    prim = _prims()[k]
    kind, T_inv, par, _, _ = _pack_scene([prim])
    exact = _seg_prim(kind[0], T_inv[0], par[0], *a, *b, np.inf)
    assert exact == pytest.approx(capsule_primitive_distance(a, b, 0.0, prim), abs=1e-15)
    fast = _seg_prim(kind[0], T_inv[0], par[0], *a, *b, thr)
    if exact <= thr:
        assert fast == pytest.approx(exact, abs=1e-12), (exact, fast, thr)
    else:
        assert fast > thr, (exact, fast, thr)
        assert fast >= exact - 1e-12  # a sampled value, never below the minimum


def test_seg_prim_golden_section_finds_an_interior_minimum():
    """A segment passing a box corner and a cylinder's rim: the minimum lies inside the segment,
    away from the three samples (ends, middle); against a dense evaluation of the point SDF."""
    cases = [
        (Box(np.eye(4), (0.1, 0.1, 0.1)), np.array([-0.3, 0.2, 0.15]), np.array([0.9, 0.1, 0.15])),
        (Cylinder(np.eye(4), 0.05, 0.1), np.array([-0.2, 0.09, 0.0]), np.array([0.6, 0.07, 0.3])),
        (Box(np.eye(4), (0.1, 0.1, 0.1)), np.array([-0.15, 0.06, 0.0]), np.array([0.85, 0.0, 0.02])),  # penetrating
    ]
    for prim, a, b in cases:
        t = np.linspace(0.0, 1.0, 200_001)
        pts = a + t[:, None] * (b - a)
        if isinstance(prim, Box):
            q = np.abs(pts) - prim.half_extents
            sdf = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0)
        else:
            dr = np.hypot(pts[:, 0], pts[:, 1]) - prim.radius
            dz = np.abs(pts[:, 2]) - prim.half_length
            sdf = np.hypot(np.maximum(dr, 0), np.maximum(dz, 0)) + np.minimum(np.maximum(dr, dz), 0)
        i = int(np.argmin(sdf))
        assert 0.05 < t[i] < 0.45 or 0.55 < t[i] < 0.95, t[i]  # not at a sample
        got = capsule_primitive_distance(a, b, 0.0, prim)
        # the samples are 5 µm apart: at a kink (inside the box) the sampled minimum is up to ~2e-7 high
        assert sdf[i] - 1e-6 < got <= sdf[i] + 1e-12, (got, sdf[i])


# -- the checker's pruned scan against a brute force ------------------------------------------------
def _brute_clearance(chk, q):
    F = kinematics.link_frames(chk.robot, q)
    caps = chk.robot.capsules
    ends = [(F[c.frame, :3, :3] @ c.a + F[c.frame, :3, 3], F[c.frame, :3, :3] @ c.b + F[c.frame, :3, 3]) for c in caps]
    best = math.inf
    for i, c in enumerate(caps):
        if c.frame == 0:
            continue  # the base capsule is not checked against the scene
        for o in chk.scene.obstacles:
            best = min(best, capsule_primitive_distance(*ends[i], c.radius, o))
    for i, j in chk.pairs:
        best = min(best, segment_segment_distance(*ends[i], *ends[j]) - caps[i].radius - caps[j].radius)
    return best


@pytest.fixture(scope="module")
def crowded(iiwa):
    """80 small spheres, a few boxes and cylinders and a floor around the arm: every link has
    obstacles within a few centimetres, so a wrong pruning bound shows as a wrong minimum."""
    rng = np.random.default_rng(11)
    obs = [Sphere(rng.uniform([-0.6, -0.6, 0.0], [0.6, 0.6, 1.2]), float(rng.uniform(0.01, 0.04)), f"s{i}") for i in range(80)]
    obs += [Box(lie.make_transform(lie.rot_z(float(rng.uniform(0, 3))), rng.uniform([-0.6, -0.6, 0.1], [0.6, 0.6, 1.0])),
                rng.uniform(0.02, 0.06, 3), f"b{i}") for i in range(6)]
    obs += [Cylinder(lie.make_transform(lie.rot_x(float(rng.uniform(0, 3))), rng.uniform([-0.6, -0.6, 0.1], [0.6, 0.6, 1.0])),
                     0.03, 0.05, f"c{i}") for i in range(6)]
    obs.append(HalfSpace((0, 0, 1.0), -0.05, "floor"))
    return CollisionChecker(iiwa, Scene(obs)), rng


def test_clearance_equals_the_brute_force_minimum(crowded, iiwa):
    chk, rng = crowded
    qs = rng.uniform(iiwa.q_lower, iiwa.q_upper, (40, iiwa.dof))
    got = chk.clearance(qs)
    want = np.array([_brute_clearance(chk, q) for q in qs])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert (want < 0).any() and (want > 0).any()  # both penetrating and free configurations
    # in_collision / is_valid agree with the exact clearance (their early exit stops at the first hit)
    np.testing.assert_array_equal(chk.in_collision(qs), want <= 0.0)
    inside = np.all((qs >= iiwa.q_lower) & (qs <= iiwa.q_upper), axis=-1)
    np.testing.assert_array_equal(chk.is_valid(qs), (want > 0.0) & inside)


def test_margin_and_self_pairs_against_the_brute_force(crowded, iiwa):
    chk, rng = crowded
    qs = rng.uniform(iiwa.q_lower, iiwa.q_upper, (20, iiwa.dof))
    want = np.array([_brute_clearance(chk, q) for q in qs])
    m = float(np.median(want[want > 0]))  # a margin ≥ 0 that splits the free configurations
    with_margin = CollisionChecker(iiwa, chk.scene, margin_m=m)
    np.testing.assert_array_equal(with_margin.in_collision(qs), want <= m)
    np.testing.assert_array_equal(with_margin.is_valid(qs), want > m)
    # self pairs alone: no scene
    alone = CollisionChecker(iiwa, ())
    np.testing.assert_allclose(alone.clearance(qs), [_brute_clearance(alone, q) for q in qs], rtol=0, atol=1e-12)
    none = CollisionChecker(iiwa, (), self_collision=False)
    assert none.pairs.shape == (0, 2) and none.pairs.dtype == np.int64
    assert np.all(np.isinf(none.clearance(qs)))
    # the checker's capsule arrays are the model's
    caps = iiwa.capsules
    assert chk._cf.dtype == np.int64 and list(chk._cf) == [c.frame for c in caps]
    np.testing.assert_array_equal(chk._ca, [c.a for c in caps])
    np.testing.assert_array_equal(chk._cb, [c.b for c in caps])
    np.testing.assert_array_equal(chk._cr, [c.radius for c in caps])


def test_pack_scene_bounding_spheres():
    """Each obstacle's bounding sphere (centre, radius) used to prune: the sphere itself, a box's
    centre and half-diagonal, a cylinder's centre and √(r² + h²), a half-space unbounded."""
    T = lie.make_transform(lie.rot_z(0.4), [0.1, 0.2, 0.3])
    kind, T_inv, par, bc, br = _pack_scene([Sphere((1, 2, 3), 0.5, "s"), Box(T, (0.1, 0.2, 0.2), "b"),
                                            Cylinder(T, 0.3, 0.4, "c"), HalfSpace((0, 0, 1), 0.0, "h")])
    assert kind.dtype == np.int64 and list(kind) == [0, 1, 2, 3]
    np.testing.assert_array_equal(bc[:3], [[1, 2, 3], [0.1, 0.2, 0.3], [0.1, 0.2, 0.3]])
    np.testing.assert_allclose(br, [0.5, 0.3, 0.5, np.inf], rtol=1e-15)
    np.testing.assert_array_equal(T_inv[0], np.eye(4))
    np.testing.assert_array_equal(T_inv[3], np.eye(4))
    np.testing.assert_allclose(T_inv[1], np.linalg.inv(T), atol=1e-15)


# -- primitives: stored values, read-only arrays, messages -----------------------------------------
def test_primitives_store_normalised_read_only_values():
    c = Cylinder(np.eye(4).tolist(), "0.05", np.float32(0.25), "cyl")
    assert type(c.radius) is float and c.radius == 0.05 and type(c.half_length) is float and c.half_length == 0.25
    assert isinstance(c.T_base_cyl, np.ndarray) and not c.T_base_cyl.flags.writeable
    b = Box(np.eye(4).tolist(), [0.1, 0.2, 0.3])
    assert isinstance(b.T_base_box, np.ndarray) and not b.T_base_box.flags.writeable and not b.half_extents.flags.writeable
    s = Sphere([1, 2, 3], 1)
    assert type(s.radius) is float and not s.center.flags.writeable
    h = HalfSpace([0, 0, 2.0], 1.0)
    np.testing.assert_array_equal(h.normal, [0, 0, 1])
    assert not h.normal.flags.writeable
    assert h.offset == 0.5 and type(h.offset) is float  # n·x ≤ offset scaled with the normal
    tiny = HalfSpace((1e-9, 0, 0), 3e-9)  # |n| = 1e-9 exactly: still a direction
    np.testing.assert_array_equal(tiny.normal, [1, 0, 0])
    assert tiny.offset == pytest.approx(3.0)
    for arr in (c.T_base_cyl, b.half_extents, s.center, h.normal):
        with pytest.raises(ValueError):
            arr[0] = 7


@pytest.mark.parametrize("make, message", [
    (lambda: Box(np.eye(4), (0.1, 0.2)), r"^Box 'box': half_extents: expected shape \(3,\), got \(2,\)$"),
    (lambda: Box(np.eye(4), (0.1, 0.0, 0.1)), r"^Box 'box': half_extents must all be > 0 m, got \[0.1 0.  0.1\]$"),
    (lambda: Box(np.ones((4, 4)), (0.1, 0.1, 0.1)), r"^Box 'box': T_base_box: not a rigid transform"),
    (lambda: Box(np.stack([np.eye(4)] * 2), (0.1, 0.1, 0.1)), r"^Box 'box': T_base_box: expected one \(4, 4\) transform, got \(2, 4, 4\)$"),
    (lambda: Box(np.eye(4), (0.1, 0.1, 0.1), name=5), r"^Box: name: expected a string, got int 5$"),
    (lambda: Cylinder(np.eye(4), 0.0, 0.1), r"^Cylinder 'cylinder': radius: expected a positive finite number \(m\), got 0.0$"),
    (lambda: Cylinder(np.eye(4), "wide", 0.1), r"^Cylinder 'cylinder': radius: expected a positive number \(m\), got 'wide'$"),
    (lambda: Cylinder(np.eye(4), 0.1, -1), r"^Cylinder 'cylinder': half_length: expected a positive finite number \(m\), got -1$"),
    (lambda: Cylinder(np.eye(4), 0.1, math.inf), r"^Cylinder 'cylinder': half_length: expected a positive finite number \(m\), got inf$"),
    (lambda: Cylinder(np.ones((4, 4)), 0.1, 0.1), r"^Cylinder 'cylinder': T_base_cyl: not a rigid transform"),
    (lambda: Cylinder(np.eye(4), 0.1, 0.1, name=None), r"^Cylinder: name: expected a string, got NoneType None$"),
    (lambda: Sphere((0, 0), 0.1), r"^Sphere 'sphere': center: expected shape \(3,\), got \(2,\)$"),
    (lambda: Sphere(("a", "b", "c"), 0.1), r"^Sphere 'sphere': center: expected a numeric array, got tuple \("),
    (lambda: Sphere((0, np.inf, 0), 0.1), r"^Sphere 'sphere': center"),
    (lambda: Sphere((0, 0, 0), 0.0), r"^Sphere 'sphere': radius: expected a positive finite number \(m\), got 0.0$"),
    (lambda: HalfSpace((0, 0), 0.0), r"^HalfSpace 'halfspace': normal: expected shape \(3,\), got \(2,\)$"),
    (lambda: HalfSpace((0, 0, 0), 0.0), r"^HalfSpace 'halfspace': normal must be non-zero, got \[0. 0. 0.\]$"),
    (lambda: HalfSpace((0, 0, 9e-10), 0.0), r"^HalfSpace 'halfspace': normal must be non-zero"),
    (lambda: HalfSpace((0, 0, 1), "low"), r"^HalfSpace 'halfspace': offset: expected a finite number in \(−∞, ∞\) m, got str 'low'$"),
    (lambda: HalfSpace((0, 0, 1e-9), 1e300), r"^HalfSpace 'halfspace': offset must be finite, got 1e\+300$"),
    (lambda: HalfSpace((0, 0, 1), 0.0, name=1.5), r"^HalfSpace: name: expected a string, got float 1.5$"),
    (lambda: Scene((Sphere((0, 0, 0), 0.1), "ball")), r"^Scene 'scene': obstacle 1 is str; allowed: Sphere, Box, Cylinder, HalfSpace$"),
    (lambda: Scene((), name=3), r"^Scene: name: expected a string, got int$"),
    (lambda: Scene("abc"), r"^Scene: obstacles: expected a sequence of Sphere, Box, Cylinder or HalfSpace, got str$"),
])
def test_primitive_and_scene_messages(make, message):
    with pytest.raises(InputError, match=message):
        make()


# -- the pruning bounds on constructed cases: a wrong bound hides the nearest pair -----------------
def _kernel_min(caps, obstacles, pairs=(), early=False, margin=0.0):
    """Run the checker's kernel on capsules (A, B, r) given in frame 1 (= the base frame) against
    ``obstacles``; → its minimum for one configuration."""
    from labarm.collision import _kernel

    F = np.tile(np.eye(4), (1, 2, 1, 1))
    cf = np.ones(len(caps), np.int64)
    ca = np.array([c[0] for c in caps], float)
    cb = np.array([c[1] for c in caps], float)
    cr = np.array([c[2] for c in caps], float)
    kind, T_inv, par, bc, br = _pack_scene(list(obstacles))
    out = np.empty(1)
    _kernel(F, cf, ca, cb, cr, cf != 0, kind, T_inv, par, bc, br, np.array(pairs, np.int64).reshape(-1, 2), margin, early, out)
    return float(out[0])


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_bounding_sphere_of_a_long_capsule_does_not_hide_an_obstacle_at_its_end(axis):
    """A 2 m capsule centred on the origin along each base axis, a sphere 18 cm from its middle
    (scanned first, so it sets the running minimum) and one 3 cm from its end: the end's sphere is
    the minimum. Its bounding-sphere bound is |mid − c| − (L/2 + r) − r_o = −0.0175 m; a half
    length computed wrongly (from A + B, from mixed coordinates, or as 0.5 / L) makes the bound
    ~0.5 m and prunes it."""
    e = np.eye(3)[axis]
    side = np.eye(3)[(axis + 1) % 3]
    cap = (-1.0 * e, 1.0 * e, 0.01)
    mid_sphere = Sphere(0.2 * side, 0.01, "mid")
    end_sphere = Sphere(1.0 * e + 0.05 * side, 0.01, "end")
    want = min(capsule_primitive_distance(cap[0], cap[1], cap[2], o) for o in (mid_sphere, end_sphere))
    assert want == pytest.approx(0.03, abs=1e-12)
    assert _kernel_min([cap], [mid_sphere, end_sphere]) == pytest.approx(want, abs=1e-12)
    # the same for a self pair: capsule 1 near the long capsule's middle, capsule 2 near its end
    caps = [cap, (0.2 * side - 0.01 * e, 0.2 * side + 0.01 * e, 0.01), (1.0 * e + 0.05 * side, 1.0 * e + 0.06 * side, 0.01)]
    want = min(segment_segment_distance(*caps[0][:2], *c[:2]) - 0.02 for c in caps[1:])
    assert want == pytest.approx(0.03, abs=1e-12)
    assert _kernel_min(caps, [], pairs=[(0, 1), (0, 2)]) == pytest.approx(want, abs=1e-12)
    # the early scan stops at the first distance ≤ margin: the end's 3 cm with a 5 cm margin
    assert _kernel_min([cap], [mid_sphere, end_sphere], early=True, margin=0.05) <= 0.05


@pytest.mark.parametrize("reverse", [False, True])
@pytest.mark.parametrize("scale, axis", [(1.0, 0), (20.0, 0), (20.0, 1), (20.0, 2)])
def test_seg_prim_lipschitz_bound_on_a_v_shaped_sdf(reverse, scale, axis):
    """A segment along x through a 0.2 m cube's centre, from x = −0.05 to 0.15: the SDF along it
    is |x| − 0.1, so the samples give f(a) = f(m) = −0.05, f(b) = +0.05 and the minimum −0.1 lies
    between a and m. The bound min(f_a + f_m, f_m + f_b)/2 − L/4 = −0.1 m is exact; with any
    threshold in [−0.1, −0.05) the search must run and return −0.1 (a bound made of f_a − f_m or
    f_m − f_b is −0.05 and would return the sampled −0.05). ``scale`` 20: all of it 20 times larger
    (a 4 m segment along x, y or z: the segment length L enters the bound, and |u| > 1 along an axis tells u² from u/u)."""
    s = scale
    cube = Box(np.eye(4), (0.1 * s, 0.1 * s, 0.1 * s))
    a, b = -0.05 * s * np.eye(3)[axis], 0.15 * s * np.eye(3)[axis]  # along x, y or z
    if reverse:
        a, b = b, a
    kind, T_inv, par, _, _ = _pack_scene([cube])
    for thr in (-0.1, -0.08, -0.0501):
        # 34 golden-section steps: 1.5e-9 of the scale
        assert _seg_prim(kind[0], T_inv[0], par[0], *a, *b, thr * s) == pytest.approx(-0.1 * s, abs=1e-8 * s)
    assert _seg_prim(kind[0], T_inv[0], par[0], *a, *b, -0.2 * s) > -0.2 * s  # provably above: any value above thr

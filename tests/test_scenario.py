"""Scenario files: the default scene's geometry, the loader's errors, motions, textures."""

from __future__ import annotations

import copy
import math
import tomllib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import least_squares

from labarm import kinematics, lie
from labarm.errors import ScenarioError
from labarm.robots import HAND_E_STROKE_M
from labarm.scenario import (
    DEFAULT_SCENARIO_PATH,
    Circular,
    Linear,
    Pose,
    RandomWalk,
    default_scenario,
    load_scenario,
    look_at,
    motion_pose,
    scenario_from_dict,
)


@pytest.fixture(scope="module")
def sc():
    return default_scenario()


@pytest.fixture(scope="module")
def raw():
    return tomllib.loads(DEFAULT_SCENARIO_PATH.read_text())


# -- the default scene ----------------------------------------------------------------------


def test_default_scene_contents(sc):
    assert sc.object_names == ("book", "reagent_bottle", "microplate")
    assert sc.camera_names == ("scene", "wrist")
    book = sc.object("book")
    w, h, t = book.size
    assert (w, h) == (0.15, 0.21) and t < HAND_E_STROKE_M and book.mass_kg <= 0.5
    bottle = sc.object("reagent_bottle")
    assert 2 * bottle.size[0] < HAND_E_STROKE_M  # graspable across its diameter
    names = [p.name for p in sc.primitives()]
    assert {"pedestal", "bench", "shelf_board_low", "book"} <= set(names)


def test_book_stands_on_bench_facing_robot(sc):
    T = sc.object("book").T_world_obj
    b = sc.bench
    # bottom edge of the cover (y = −h/2) rests on the bench top
    assert T[2, 3] - 0.105 == pytest.approx(b.height, abs=1e-9)
    # z out of the cover points toward the robot base axis, y up, x right as the robot sees it
    to_base = sc.T_world_base[:3, 3] - T[:3, 3]
    assert T[:3, 2] @ to_base / np.linalg.norm(to_base) > 0.95
    np.testing.assert_allclose(T[:3, 1], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(T[:3, 0], [0, -1, 0], atol=1e-12)
    # nothing overhead: no obstacle within 0.35 m above the book's top edge
    top = T[:3, 3] + T[:3, 1] * 0.105
    for p in sc.primitives(include_objects=False):
        if p.name.startswith("shelf") or p.name == "flask":
            c = p.T_world[:3, 3]
            assert np.hypot(*(c[:2] - top[:2])) > 0.3


def test_scene_camera_is_d435_like(sc):
    c = sc.camera("scene")
    assert (c.width, c.height, c.fx, c.fy) == (640, 480, 615.0, 615.0)
    assert c.fov_deg[1] == pytest.approx(42.6, abs=0.2)
    assert (c.depth_min_m, c.depth_max_m) == (0.1, 10.0)
    # the cover centre projects inside the image
    p = lie.inverse(c.pose.matrix) @ np.append(sc.object("book").T_world_obj[:3, 3], 1.0)
    u, v = (c.K @ p[:3])[:2] / p[2]
    assert p[2] > 0 and 0 < u < 640 and 0 < v < 480


def _ik_margin(robot, T_base_tcp, seed_deg):
    def res(q):
        T = kinematics.fk(robot, q)
        return np.concatenate([T_base_tcp[:3, 3] - T[:3, 3], lie.so3_log(T_base_tcp[:3, :3] @ T[:3, :3].T)])

    s = least_squares(res, np.radians(seed_deg), bounds=(robot.q_lower, robot.q_upper), xtol=1e-15, ftol=1e-15, gtol=1e-15)
    assert np.abs(s.fun).max() < 1e-7
    return math.degrees(np.min(np.minimum(s.x - robot.q_lower, robot.q_upper - s.x)))


def test_book_face_and_top_grasp_reachable_away_from_limits(sc, iiwa_hand_e):
    """The demo's poses: TCP facing the cover from 15 cm, and 10 cm above the top edge pointing
    down with the fingers across the thickness — both ≥ 20° inside every joint limit (the
    optimum over the redundancy is 23° face-on, elbow A4 near −97°, and 39° from the top)."""
    T_base_obj = lie.inverse(sc.T_world_base) @ sc.object("book").T_world_obj
    R_face = T_base_obj[:3, :3] @ lie.rot_x(math.pi) @ lie.rot_z(math.pi)  # z into the cover
    T_face = lie.make_transform(R_face, T_base_obj[:3, 3] + 0.15 * T_base_obj[:3, 2])
    np.testing.assert_allclose(T_face[:3, 2], -T_base_obj[:3, 2], atol=1e-12)
    assert _ik_margin(iiwa_hand_e, T_face, [0, 87, 0, -96, 0, -93, 0]) >= 20.0
    top = T_base_obj[:3, 3] + 0.105 * T_base_obj[:3, 1] - 0.015 * T_base_obj[:3, 2]
    R_down = np.column_stack([[0, 1, 0], [1, 0, 0], [0, 0, -1]])  # fingers close along world x = thickness
    assert _ik_margin(iiwa_hand_e, lie.make_transform(R_down, top + [0, 0, 0.10]), [0, 69, 0, -30, 0, 81, 0]) >= 20.0


def test_primitives_base_frame(sc):
    world = sc.primitives()
    base = sc.primitives(frame="base")
    for a, b in zip(world, base):
        np.testing.assert_allclose(sc.T_world_base @ b.T_world, a.T_world, atol=1e-12)
    with pytest.raises(ScenarioError, match="frame"):
        sc.primitives(frame="camera")


# -- round trip and errors ------------------------------------------------------------------


def test_yaml_equals_toml(tmp_path, raw, sc):
    import yaml

    p = tmp_path / "scene.yaml"
    p.write_text(yaml.safe_dump(raw))
    y = load_scenario(p)
    assert y.object_names == sc.object_names
    for a, b in zip(y.objects, sc.objects):
        np.testing.assert_allclose(a.T_world_obj, b.T_world_obj, atol=1e-12)
        assert a.size == b.size and a.mass_kg == b.mass_kg
    np.testing.assert_allclose(y.camera("scene").pose.matrix, sc.camera("scene").pose.matrix, atol=1e-12)
    assert y.robot.home_q == pytest.approx(sc.robot.home_q)


def _set(path, value):
    def f(d):
        cur = d
        for k in path[:-1]:
            cur = cur[k]
        cur[path[-1]] = value
        return d

    return f


def _delete(path):
    def f(d):
        cur = d
        for k in path[:-1]:
            cur = cur[k]
        del cur[path[-1]]
        return d

    return f


BAD = [
    (_set(("colour",), 1), "colour: unknown key"),
    (_set(("objects", 0, "colr"), [1, 0, 0, 1]), r"objects\[0\]\.colr: unknown key"),
    (_set(("objects", 0, "size"), [0.15, -0.21, 0.03]), r"objects\[0\]\.size: .*> 0"),
    (_set(("objects", 1, "size"), [0.02, 0.1, 0.3]), r"objects\[1\]\.size: expected a list of 2"),
    (_set(("objects", 0, "texture"), "no/such/cover.png"), r"objects\[0\]\.texture: texture file .* does not exist"),
    (_set(("objects", 0, "texture"), "builtin:nope"), r"objects\[0\]\.texture: unknown built-in texture 'nope'"),
    (_set(("objects", 0, "shape"), "cone"), r"objects\[0\]\.shape: 'cone' is not allowed"),
    (_set(("objects", 0, "mass_kg"), 0), r"objects\[0\]\.mass_kg: must be > 0"),
    (_set(("objects", 0, "rgba"), [1, 2, 0, 1]), r"objects\[0\]\.rgba: .*\[0, 1\]"),
    (_set(("objects", 0, "quat_wxyz"), [1, 0, 0, 0]), r"objects\[0\]: give at most one orientation"),
    (_set(("objects", 1, "name"), "book"), r"objects\[1\]\.name: duplicate name 'book'"),
    (_set(("objects", 0, "motion"), {"type": "zigzag"}), r"objects\[0\]\.motion\.type: 'zigzag'"),
    (_set(("objects", 0, "motion"), {"type": "circular", "radius_m": 0.05}), r"objects\[0\]\.motion\.period_s: required"),
    (_delete(("objects", 0, "xyz")), r"objects\[0\]\.xyz: required"),
    (_set(("obstacles", 0, "size"), [0.3, 0.0, 0.6]), r"obstacles\[0\]\.size: .*> 0"),
    (_set(("cameras", 0, "fx"), -615.0), r"cameras\[0\]\.fx: must be > 0"),
    (_set(("cameras", 0, "mount"), "ceiling"), r"cameras\[0\]\.mount: 'ceiling'"),
    (_set(("cameras", 0, "look_at"), [0.15, -0.40, 2.0]), r"cameras\[0\]: look_at: the viewing direction is parallel"),
    (_set(("cameras", 0, "depth_max_m"), 0.05), r"cameras\[0\]\.depth_max_m: must exceed"),
    (_set(("cameras", 1, "look_at"), [0, 0, 1]), r"cameras\[1\]: .*at most one orientation|cameras\[1\]\.look_at: unknown key"),
    (_set(("robot", "pedestal", "size"), [0.8, "wide", 0.45]), r"robot\.pedestal\.size: expected a list of 3 finite numbers"),
    (_set(("robot", "home_q_deg"), []), r"robot\.home_q_deg"),
    (_set(("physics", "timestep_s"), 0.05), r"physics\.timestep_s: .*too coarse"),
    (_set(("bench", "height"), -0.8), r"bench\.height: must be > 0"),
    (_set(("lights",), {"name": "x"}), r"lights: expected a list of tables"),
]


@pytest.mark.parametrize("mutate, message", BAD, ids=[m for _, m in BAD])
def test_bad_scenarios_name_the_field(raw, mutate, message, tmp_path):
    d = mutate(copy.deepcopy(raw))
    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict(d, base_dir=tmp_path)


def test_bad_files(tmp_path):
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario(tmp_path / "missing.toml")
    p = tmp_path / "x.json"
    p.write_text("{}")
    with pytest.raises(ScenarioError, match="expected .toml, .yaml or .yml"):
        load_scenario(p)
    p = tmp_path / "broken.toml"
    p.write_text("name = 'a\n[[objects]\n")
    with pytest.raises(ScenarioError, match="broken.toml: TOML syntax error"):
        load_scenario(p)
    p = tmp_path / "broken.yaml"
    p.write_text("objects: [ {name: a\n")
    with pytest.raises(ScenarioError, match="YAML syntax error"):
        load_scenario(p)
    p = tmp_path / "neg.yaml"
    p.write_text("objects:\n  - {name: a, shape: box, size: [0.1, 0.1, -0.01], xyz: [0, 0, 1]}\n")
    with pytest.raises(ScenarioError, match=r"neg.yaml: objects\[0\]\.size"):
        load_scenario(p)


def test_texture_file_relative_to_scenario(tmp_path):
    import cv2

    img = np.zeros((20, 30, 3), np.uint8)
    img[:, :15] = (255, 0, 0)  # left half blue in BGR → RGB (0, 0, 255)
    (tmp_path / "tex").mkdir()
    cv2.imwrite(str(tmp_path / "tex" / "a.png"), img)
    p = tmp_path / "s.toml"
    p.write_text('[[objects]]\nname = "card"\nsize = [0.1, 0.07, 0.002]\nxyz = [0.5, 0.0, 1.0]\ntexture = "tex/a.png"\n')
    s = load_scenario(p)
    rgb = s.object("card").texture.image()
    assert rgb.shape == (20, 30, 3) and tuple(rgb[0, 0]) == (0, 0, 255) and tuple(rgb[0, 20]) == (0, 0, 0)


def test_array_texture_and_minimal_scenario():
    arr = np.full((8, 8), 200, np.uint8)
    s = scenario_from_dict({"objects": [{"name": "tile", "size": [0.1, 0.1, 0.01], "xyz": [0.6, 0, 0.9], "texture": arr}]})
    assert s.object("tile").texture.image().shape == (8, 8, 3)
    with pytest.raises(ScenarioError, match="uint8"):
        scenario_from_dict({"objects": [{"name": "t", "size": [0.1, 0.1, 0.01], "xyz": [0, 0, 1], "texture": arr.astype(float)}]})


# -- poses and motions ------------------------------------------------------------------------

angles = st.floats(-math.pi, math.pi, allow_nan=False)
coords = st.floats(-2, 2, allow_nan=False)


@given(st.tuples(coords, coords, coords), st.tuples(angles, angles, angles))
def test_pose_matches_lie(xyz, rpy):
    T = Pose.from_xyz_rpy(xyz, rpy).matrix
    np.testing.assert_allclose(T[:3, :3], lie.matrix_from_rpy(np.array(rpy)), atol=1e-12)
    np.testing.assert_allclose(Pose.from_matrix(T).matrix, T, atol=1e-12)


@given(st.tuples(coords, coords, coords), st.tuples(coords, coords, coords))
def test_look_at_optical_frame(eye, target):
    eye, target = np.array(eye), np.array(target)
    d = target - eye
    if np.linalg.norm(d) < 1e-3 or np.linalg.norm(np.cross(d / np.linalg.norm(d), [0, 0, 1])) < 1e-3:
        with pytest.raises(ScenarioError):
            look_at(eye, target)
        return
    T = look_at(eye, target)
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 2], d / np.linalg.norm(d), atol=1e-12)
    assert R[2, 1] <= 1e-12  # image y (down) never points up
    assert abs(R[2, 0]) < 1e-12  # image x is horizontal


def test_linear_motion():
    m = Linear((0.0, 0.02, -0.01), duration_s=2.0)
    T0 = default_scenario().object("book").T_world_obj
    np.testing.assert_allclose(motion_pose(m, T0, 1.0)[:3, 3] - T0[:3, 3], [0, 0.02, -0.01], atol=1e-15)
    np.testing.assert_allclose(motion_pose(m, T0, 5.0)[:3, 3] - T0[:3, 3], [0, 0.04, -0.02], atol=1e-15)
    bf = Linear((0.1, 0, 0), duration_s=1.0, back_and_forth=True)
    assert bf.offset(1.5)[0][0] == pytest.approx(0.05) and bf.offset(2.0)[0][0] == pytest.approx(0.0)


@given(st.floats(0, 20), st.floats(0.01, 0.2), st.floats(0.5, 10))
def test_circular_motion_on_circle(t, radius, period):
    m = Circular(radius_m=radius, period_s=period, axis=(1.0, 0.0, 0.0))
    dp, R = m.offset(t)
    centre = np.array([0.0, -radius, 0.0])  # u = axis × z = −y; centre at −r·u... see offset
    u = np.cross([1.0, 0, 0], [0, 0, 1.0])
    centre = -radius * u
    assert np.linalg.norm(dp - centre) == pytest.approx(radius, abs=1e-12)
    assert abs(dp[0]) < 1e-15  # stays in the plane normal to the axis
    np.testing.assert_allclose(m.offset(t + period)[0], dp, atol=1e-9)
    np.testing.assert_allclose(m.offset(0.0)[0], 0.0, atol=1e-15)


def test_random_walk_bounded_deterministic_continuous():
    a, b = RandomWalk(speed_mps=0.05, bound_m=0.04, seed=3), RandomWalk(speed_mps=0.05, bound_m=0.04, seed=3)
    c = RandomWalk(speed_mps=0.05, bound_m=0.04, rng=np.random.default_rng(4))
    ts = np.linspace(0, 60, 3001)
    pa = np.array([a.offset(t)[0] for t in ts])
    pb = np.array([b.offset(t)[0] for t in ts])
    pc = np.array([c.offset(t)[0] for t in ts])
    np.testing.assert_array_equal(pa, pb)
    assert np.abs(pa - pc).max() > 1e-3
    assert np.abs(pa).max() <= 0.04 + 1e-12
    assert np.all(pa[:, 0] == 0)  # axes mask (0, 1, 1)
    step = np.linalg.norm(np.diff(pa, axis=0), axis=1).max() / (ts[1] - ts[0])
    assert step < 1.0  # continuous (piecewise linear), no jumps
    assert np.std(pa[:, 1]) > 1e-3  # it does move


def test_callable_motion_is_absolute():
    T = np.eye(4)
    assert motion_pose(lambda t: lie.make_transform(None, np.array([t, 0, 0])), T, 0.3)[0, 3] == 0.3
    with pytest.raises(ScenarioError, match="motion"):
        motion_pose("left", T, 0.0)


# -- textures -----------------------------------------------------------------------------------


def test_builtin_textures_deterministic_and_feature_rich():
    import cv2
    from skimage import data as skdata

    from labarm.data import BUILTIN_TEXTURES, builtin_texture

    cover = builtin_texture("book_cover")
    assert cover.shape == (700, 500, 3) and cover.dtype == np.uint8
    assert not cover.flags.writeable  # the cached array cannot be changed by a caller
    # its content, from the cover's layout (not from the generator): navy margins, the title
    # band's colour, the astronaut photograph at rows 170–550 × columns 30–470, the coffee photo
    # at 565–685 × 30–200 and the white barcode strip at 570–680 × 220–470
    assert tuple(cover[690, 5]) == (28, 46, 92) and tuple(cover[300, 10]) == (28, 46, 92)
    assert tuple(cover[5, 5]) == (236, 200, 64) and tuple(cover[140, 490]) == (236, 200, 64)
    astro = cv2.resize(skdata.astronaut(), (440, 380), interpolation=cv2.INTER_AREA)
    np.testing.assert_array_equal(cover[175:545, 35:465], astro[5:375, 5:435])
    coffee = cv2.resize(skdata.coffee(), (170, 120), interpolation=cv2.INTER_AREA)
    np.testing.assert_array_equal(cover[565:685, 30:200], coffee)
    strip = cover[570:680, 220:470]
    assert (strip[:5] == 250).all() and 0.1 < (strip == 15).mean() < 0.5  # white, with dark bars (measured 0.18)
    assert cover.shape[0] / cover.shape[1] == pytest.approx(0.21 / 0.15)
    kps = cv2.SIFT_create().detect(cv2.cvtColor(cover, cv2.COLOR_RGB2GRAY), None)
    assert len(kps) > 800
    for name in BUILTIN_TEXTURES:
        assert builtin_texture(name).ndim == 3
    with pytest.raises(ScenarioError, match="available"):
        builtin_texture("moon")


# -- issue 11: validation gaps ---------------------------------------------------------------

VALIDATION = [
    # home posture against the arm's joint limits and joint count
    (_set(("robot", "home_q_deg"), [0.0, 500.0, 0.0, -76.0, 0.0, 72.0, 0.0]),
     r"robot\.home_q_deg\[1\]: 500° is outside the limits of joint 1 \(iiwa_joint_2\) of kuka_iiwa14_r820; allowed: -120 … 120°"),
    (_set(("robot", "home_q_deg"), [0.0, 16.0, 0.0]), r"robot\.home_q_deg: expected 7 values \(one per joint of kuka_iiwa14_r820\), got 3"),
    # cameras: what MuJoCo and the renderer can take
    (_set(("cameras", 0, "width"), 100000), r"cameras\[0\]\.width: 100000 is too large; allowed: 1 … 8192"),
    (_set(("cameras", 0, "height"), 9000), r"cameras\[0\]\.height: 9000 is too large; allowed: 1 … 8192"),
    (_set(("cameras", 0, "fx"), 1e-3), r"cameras\[0\]\.fx: 0\.001 px gives a field of view outside 1° … 170° .*allowed: 27\.9.* … 3666\d.* px"),
    (_set(("cameras", 0, "fy"), 1e9), r"cameras\[0\]\.fy: .*field of view outside 1° … 170° over the image height of 480 px"),
    (_set(("cameras", 0, "cx"), 1e6), r"cameras\[0\]\.cx: 1000000.0 px is outside the image; allowed: 0 … 640 px"),
    (_set(("cameras", 0, "depth_min_m"), 1e-9), r"cameras\[0\]\.depth_min_m: 1e-09 m is out of range; allowed: 0\.001 … 60 m"),
    (_set(("cameras", 0, "depth_max_m"), 500.0), r"cameras\[0\]\.depth_max_m: 500.0 m is out of range; allowed: 0\.001 … 60 m"),
    # names: unique per kind, identifiers, not the scene's own parts
    (_set(("obstacles", 1, "name"), "shelf_side_left"), r"obstacles\[1\]\.name: duplicate name 'shelf_side_left'"),
    (_set(("obstacles", 0, "name"), "book"), r"obstacles\[0\]\.name: duplicate name 'book'"),
    (_set(("cameras", 1, "name"), "scene"), r"cameras\[1\]\.name: duplicate camera name 'scene'"),
    (_set(("lights", 1, "name"), "sun"), r"lights\[1\]\.name: duplicate light name 'sun'"),
    (_set(("obstacles", 0, "name"), "bench"), r"obstacles\[0\]\.name: 'bench' is reserved"),
    (_set(("objects", 0, "name"), "robot_link1"), r"objects\[0\]\.name: 'robot_link1' is reserved"),
    (_set(("objects", 0, "name"), 'a"b'), r"objects\[0\]\.name: 'a\"b' is not allowed; expected 1–64 letters"),
]


@pytest.mark.parametrize("mutate, message", VALIDATION, ids=[m for _, m in VALIDATION])
def test_values_the_simulator_cannot_take_name_the_field(raw, mutate, message, tmp_path):
    d = mutate(copy.deepcopy(raw))
    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict(d, base_dir=tmp_path)


def test_home_posture_is_checked_against_the_given_robot(raw, tmp_path):
    from labarm.robot import RobotModel

    d = _set(("robot", "home_q_deg"), [0.0, 16.0, 0.0])(copy.deepcopy(raw))
    arm = _planar_arm(3)
    sc = scenario_from_dict(d, base_dir=tmp_path, robot=arm)  # 3 values fit a 3-joint arm
    assert sc.robot.home_q == pytest.approx(np.radians([0.0, 16.0, 0.0]))
    with pytest.raises(ScenarioError, match=r"robot: expected a labarm RobotModel .* got str"):
        scenario_from_dict(d, base_dir=tmp_path, robot="iiwa")
    assert isinstance(arm, RobotModel)


def _planar_arm(n: int):
    from labarm.robot import JointSpec, chain_model

    joints = [JointSpec(f"j{i}", "revolute", (0.3 if i else 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), -2.0, 2.0, 1.0) for i in range(n)]
    return chain_model("planar", joints, lie.make_transform(None, np.array([0.3, 0.0, 0.0])))


def test_non_utf8_scenario_file(tmp_path):
    p = tmp_path / "latin1.toml"
    p.write_bytes('name = "Küche"\n'.encode("latin-1"))
    with pytest.raises(ScenarioError, match=r"scenario: .*latin1\.toml is not UTF-8 text \(byte 0xfc at offset 9\)"):
        load_scenario(p)


def test_three_value_home_q_file_is_a_scenario_error(raw, tmp_path):
    """The demo loads the file first: a ScenarioError there is `labarm demo`'s exit 2."""
    import yaml

    d = _set(("robot", "home_q"), [0.0, 0.3, 0.1])(copy.deepcopy(raw))
    del d["robot"]["home_q_deg"]
    p = tmp_path / "three.yaml"
    p.write_text(yaml.safe_dump(d))
    with pytest.raises(ScenarioError, match=r"scenario three\.yaml: robot\.home_q: expected 7 values \(one per joint of kuka_iiwa14_r820\), got 3"):
        load_scenario(p)


def _leaf_paths(d, prefix=()):
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _leaf_paths(v, prefix + (k,))
    elif isinstance(d, list) and d and isinstance(d[0], dict):
        for i, v in enumerate(d):
            yield from _leaf_paths(v, prefix + (i,))
    else:
        yield prefix


_RAW = tomllib.loads(DEFAULT_SCENARIO_PATH.read_text())
_LEAVES = sorted(_leaf_paths(_RAW), key=str)
_JUNK = st.one_of(
    st.none(),
    st.booleans(),
    st.text(max_size=6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**30), 10**30),
    st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-(10**20), 10**20), st.text(max_size=2)), max_size=8),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(_LEAVES), _JUNK)
def test_any_value_in_any_field_gives_a_scenario_or_a_scenario_error(path, junk):
    """Every field of the shipped scene replaced by any value: a Scenario, or a ScenarioError
    naming that field — never a TypeError, OverflowError or KeyError."""
    d = _set(path, junk)(copy.deepcopy(_RAW))
    try:
        sc = scenario_from_dict(d)
    except ScenarioError as exc:
        head = str(path[0])
        assert head in str(exc) or "name" in str(exc), (path, str(exc))
        return
    assert isinstance(sc.name, str) and sc.primitives()


def test_random_walk_horizon_is_bounded(raw, tmp_path):
    d = _set(("objects", 0, "motion"), {"type": "random_walk", "horizon_s": 1e300})(copy.deepcopy(raw))
    with pytest.raises(ScenarioError, match=r"objects\[0\]\.motion\.horizon_s: 1e\+300 s at rate_hz 2 is 2e\+300 knots; allowed: rate_hz × horizon_s ≤ 1e\+06"):
        scenario_from_dict(d, base_dir=tmp_path)
    d = _set(("objects", 0, "motion"), {"type": "random_walk", "seed": -1})(copy.deepcopy(raw))
    with pytest.raises(ScenarioError, match=r"objects\[0\]\.motion\.seed: must be ≥ 0, got -1"):
        scenario_from_dict(d, base_dir=tmp_path)


def test_huge_integer_is_a_scenario_error(raw, tmp_path):
    d = _set(("bench", "body_rgba"), None)(copy.deepcopy(raw))
    with pytest.raises(ScenarioError, match=r"bench\.body_rgba: expected a list of 4 finite numbers, got None"):
        scenario_from_dict(d, base_dir=tmp_path)
    d = _set(("bench", "height"), 10**400)(copy.deepcopy(raw))
    with pytest.raises(ScenarioError, match=r"bench\.height: expected a finite number, got 1000"):
        scenario_from_dict(d, base_dir=tmp_path)


# -- scenario: stations and named poses ------------------------------------------------------
def _raw():
    import tomllib

    from labarm.scenario import DEFAULT_SCENARIO_PATH

    return tomllib.loads(DEFAULT_SCENARIO_PATH.read_text())


def test_scenario_stations_and_poses_parse():
    s = default_scenario()
    st = s.station("drop_zone")
    assert st.pose.xyz == (0.695, -0.13, 0.80) and st.size == (0.10, 0.18) and st.clearance_m == 0.35
    d = _raw()
    d["poses"] = [{"name": "observe", "q_deg": [0, 0, 0, -90, 0, 60, 0]}]
    s2 = scenario_from_dict(d)
    assert s2.pose("observe").q == pytest.approx(np.radians([0, 0, 0, -90, 0, 60, 0]))
    with pytest.raises(ScenarioError, match=r"station 'x' not in the scenario; stations: \['drop_zone'\]"):
        s.station("x")


@pytest.mark.parametrize("change, message", [
    (lambda d: d["stations"].append(dict(d["stations"][0])), r"stations\[1\]\.name: duplicate station name 'drop_zone'"),
    (lambda d: d["stations"][0].update(size=[0.1]), r"stations\[0\]\.size: expected a list of 2 finite numbers"),
    (lambda d: d["stations"][0].update(height=1.0), r"stations\[0\]\.height: unknown key"),
    (lambda d: d.update(poses=[{"name": "a", "q_deg": [0] * 7}, {"name": "a", "q_deg": [0] * 7}]), r"poses\[1\]\.name: duplicate pose name 'a'"),
    (lambda d: d.update(poses=[{"name": "home", "q_deg": [0] * 7}]), r"poses\[0\]\.name: 'home' is reserved"),
    (lambda d: d.update(poses=[{"name": "p", "q_deg": [0] * 6}]), r"poses\[0\]\.q_deg: expected 7 values"),
    (lambda d: d.update(poses=[{"name": "p", "q_deg": [0, 200, 0, 0, 0, 0, 0]}]), r"poses\[0\]\.q_deg\[1\]: 200° is outside the limits"),
    (lambda d: d.update(poses=[{"name": "p"}]), r"poses\[0\]\.q_deg: required"),
])
def test_scenario_station_and_pose_errors_name_the_field(change, message):
    d = _raw()
    change(d)
    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict(d)


def test_linear_motion_with_speed_ramps():
    # back and forth along y at 5 cm/s, 2.1 s legs with 0.5 s minimum-jerk ramps: each leg
    # covers v·(duration − ramp) = 8 cm, starts and ends at rest, no jump in speed anywhere
    m = Linear((0.0, 0.05, 0.0), duration_s=2.1, start_s=1.0, back_and_forth=True, ramp_s=0.5)
    dt = 1e-3
    t = np.arange(0.0, 1.0 + 4 * 2.1 + 0.5, dt)
    y = np.array([m.offset(float(x))[0][1] for x in t])
    v = np.diff(y) / dt
    a = np.diff(v) / dt
    assert y[t <= 1.0] == pytest.approx(0.0, abs=1e-15)
    for k in range(5):  # at rest at every reversal, alternately at 0 and at 8 cm
        i = int(round((1.0 + k * 2.1) / dt))
        assert y[i] == pytest.approx(0.08 if k % 2 else 0.0, abs=1e-9)
        assert abs(v[i]) < 1e-4
    assert np.max(np.abs(v)) == pytest.approx(0.05, rel=1e-3)  # cruises at the asked speed
    assert np.max(np.abs(a)) == pytest.approx(1.875 * 0.05 / 0.5, rel=1e-2)  # min-jerk ramp's peak, not a spike
    # the integral of the speed profile by independent quadrature: x(τ) = v ∫ σ(u/r) du
    from scipy.integrate import quad

    def sigma(u):
        z = min(max(u / 0.5, 0.0), 1.0)
        return z ** 3 * (10 - 15 * z + 6 * z * z)

    assert m.offset(1.3)[0][1] == pytest.approx(0.05 * quad(sigma, 0.0, 0.3)[0], rel=1e-9)
    assert Linear((0.1, 0, 0), duration_s=1.0, ramp_s=0.0).offset(0.5)[0][0] == pytest.approx(0.05)  # no ramp: constant velocity
    with pytest.raises(ScenarioError, match=r"Linear\.ramp_s: .*duration_s >= 2"):
        Linear((0.1, 0, 0), duration_s=0.8, ramp_s=0.5)
    with pytest.raises(ScenarioError, match=r"Linear\.ramp_s: expected a finite number >= 0"):
        Linear((0.1, 0, 0), ramp_s=-1.0)


def test_linear_ramp_errors_name_the_field():
    d = _raw()
    d["objects"][0]["motion"] = {"type": "linear", "velocity_mps": [0, 0.05, 0], "duration_s": 0.6, "ramp_s": 0.5}
    with pytest.raises(ScenarioError, match=r"objects\[0\]\.motion\.ramp_s: ramps of 0\.5 s .* need duration_s >= 1 s"):
        scenario_from_dict(d)
    d["objects"][0]["motion"]["duration_s"] = 2.0
    m = scenario_from_dict(d).objects[0].motion
    assert m.ramp_s == 0.5 and m.offset(2.0)[0][1] == pytest.approx(0.05 * 1.5)


# -- labware: markers, racks, nests, the gripper, extends (issue 13) ------------------------------


def _labware_raw() -> dict:
    from labarm.scenario import _extend

    p = DEFAULT_SCENARIO_PATH.parent / "labware.toml"
    return _extend(tomllib.loads(p.read_text()), p, ())


def test_labware_scenario_racks_slots_and_nest():
    s = load_scenario(DEFAULT_SCENARIO_PATH.parent / "labware.toml")
    assert s.name == "labware" and s.robot.gripper == "hand_e" and s.camera_names == ("scene", "wrist")  # the rest from default.toml
    assert {"bottle_rack_A1", "bottle_rack_A2", "vial_rack_a_A1", "vial_rack_b_A3", "reader_nest", "drop_zone"} <= {st.name for st in s.stations}
    rack = next(r for r in s.racks if r.name == "bottle_rack")
    # turned −90° about z: the rack's x runs along world −y; pocket floor on the 5 mm floor plate
    a1, a2 = s.station("bottle_rack_A1"), s.station("bottle_rack_A2")
    assert a1.pose.xyz == pytest.approx((0.655, -0.42 + 0.028, 0.805)) and a2.pose.xyz == pytest.approx((0.655, -0.42 - 0.028, 0.805))
    assert (a1.kind, a1.parent, a1.tolerance_m, a1.tolerance_deg, a1.size) == ("slot", "bottle_rack", 0.003, 2.0, (0.052, 0.052))
    # the walls leave each pocket 52 mm free: the boxes' inner faces 26 mm from a slot centre
    T_rack_slot = lie.inverse(rack.pose.matrix) @ a1.pose.matrix
    walls = [(sz, lie.inverse(rack.pose.matrix) @ T) for n, sz, T in rack.boxes() if "_wall_x" in n]
    gaps = sorted(abs(T[0, 3] - T_rack_slot[0, 3]) - sz[0] / 2 for sz, T in walls)
    assert gaps[:2] == pytest.approx([0.026, 0.026])
    nest = s.station("reader_nest")
    assert nest.kind == "nest" and nest.pose.xyz == pytest.approx((0.68, 0.42, 0.806))
    prims = {p.name for p in s.primitives()}
    assert {"bottle_rack_floor", "bottle_rack_wall_x0", "reader_nest_seat", "reader_nest_post7"} <= prims
    wide = load_scenario(DEFAULT_SCENARIO_PATH.parent / "labware_wide.toml")
    assert wide.robot.gripper == "robotiq_2f140" and wide.robot.gripper_width_m == 0.14 and wide.object_names == s.object_names


def test_a_moved_fixture_takes_its_slots_and_the_bench_top_overhangs_as_declared():
    s = load_scenario(DEFAULT_SCENARIO_PATH.parent / "labware.toml")
    rack = s.fixture("vial_rack_b")
    assert [m.id for m in rack.markers] == [10, 11] and rack.layout_pose is None
    T = lie.make_transform(lie.rot_z(math.radians(-80.0)), np.array([0.68, -0.10, 0.80]))
    moved = s.with_fixture("vial_rack_b", pose=Pose.from_matrix(T), layout_pose=rack.pose)
    for name in rack.slot_names():  # every slot keeps its place in the rack
        T_rack_slot = lie.inverse(rack.pose.matrix) @ s.station(name).pose.matrix
        assert moved.station(name).pose.matrix == pytest.approx(T @ T_rack_slot, abs=1e-12)
    assert moved.station("vial_rack_a_A1").pose.matrix == pytest.approx(s.station("vial_rack_a_A1").pose.matrix)
    assert moved.fixture("vial_rack_b").layout_pose == rack.pose and s.fixture("vial_rack_b").pose == rack.pose  # a copy
    with pytest.raises(ScenarioError, match="fixture 'nope' not in the scenario"):
        s.fixture("nope")
    # the bench top overhangs the cabinet by overhang_m (default 1 cm): a primitive of its own
    top = next(p for p in s.primitives() if p.name == "bench_top")
    b = s.bench
    assert top.size == pytest.approx((b.size[0] + 0.02, b.size[1] + 0.02, b.top_thickness)) and top.T_world[2, 3] == pytest.approx(b.height - b.top_thickness / 2)
    raw = _labware_raw()
    raw["bench"]["overhang_m"] = 0.0
    assert "bench_top" not in {p.name for p in scenario_from_dict(raw).primitives()}
    raw["bench"]["overhang_m"] = -0.01
    with pytest.raises(ScenarioError, match=r"bench\.overhang_m"):
        scenario_from_dict(raw)


def test_object_markers_parse_in_the_object_frame():
    d = _labware_raw()
    d["objects"].append(dict(name="tag_plate", kind="fiducial", shape="box", size=[0.08, 0.08, 0.004], xyz=[0.8, -0.1, 0.804],
                             markers=[dict(id=3, size_m=0.05, xyz=[0.0, 0.01, 0.0], rpy_deg=[0, 0, 90])], marker_dictionary="DICT_4X4_50"))
    o = scenario_from_dict(d).object("tag_plate")
    (m,) = o.markers
    assert (m.id, m.size_m, o.marker_dictionary) == (3, 0.05, "DICT_4X4_50")
    assert m.pose.matrix == pytest.approx(lie.make_transform(lie.rot_z(math.pi / 2), np.array([0.0, 0.01, 0.0])))


def _rack(d):
    return next(r for r in d["racks"] if r["name"] == "bottle_rack")


@pytest.mark.parametrize("change, message", [
    (lambda d: d["objects"][0].update(markers=[{"id": 600, "size_m": 0.03}]), r"objects\[0\]\.markers\[0\]\.id: 600 does not exist in DICT_APRILTAG_36h11; allowed: 0 … 586"),
    (lambda d: d["objects"][0].update(markers=[{"id": 1, "size_m": 0.03}, {"id": 1, "size_m": 0.02}]), r"objects\[0\]\.markers\[1\]\.id: duplicate marker id 1"),
    (lambda d: d["objects"][0].update(markers=[{"id": 1, "size_m": -0.03}]), r"objects\[0\]\.markers\[0\]\.size_m: must be > 0"),
    (lambda d: d["objects"][0].update(markers=[{"id": 1}]), r"objects\[0\]\.markers\[0\]\.size_m: required"),
    (lambda d: d["objects"][0].update(markers=[{"id": 1, "size_m": 0.03, "colour": 1}]), r"objects\[0\]\.markers\[0\]\.colour: unknown key"),
    (lambda d: d["objects"][0].update(marker_dictionary="DICT_NOPE"), r"objects\[0\]\.marker_dictionary: 'DICT_NOPE' is not allowed"),
    (lambda d: _rack(d).update(pitch_m=[0.05, 0.05]), r"racks\[0\]\.pitch_m: the x pitch 0.05 m leaves no wall between pockets of 0.052 m"),
    (lambda d: _rack(d).update(rows=0), r"racks\[0\]\.rows: must be > 0"),
    (lambda d: _rack(d).pop("pocket_m"), r"racks\[0\]\.pocket_m: required"),
    (lambda d: _rack(d).update(tolerance_mm=0), r"racks\[0\]\.tolerance_mm: must be > 0"),
    (lambda d: d["stations"].append(dict(name="bottle_rack_A1", xyz=[0.7, 0, 0.8])), r"racks\[0\]\.name: its station 'bottle_rack_A1' is also a station's name"),
    (lambda d: d["racks"].append(dict(_rack(d))), r"racks\[3\]\.name: duplicate rack name 'bottle_rack'"),
    (lambda d: d["nests"][0].update(arm_m=0.05), r"nests\[0\]\.arm_m: corner locators of 0.05 m meet across"),
    (lambda d: d["nests"][0].update(pocket_m=[0.1]), r"nests\[0\]\.pocket_m: expected a list of 2 finite numbers"),
    (lambda d: d["robot"].update(gripper="magnet"), r"robot\.gripper: 'magnet' is not allowed; expected one of \['hand_e', 'robotiq_2f140'\]"),
    (lambda d: d["robot"].update(gripper_width_m=0.1), r"robot\.gripper_width_m: 0.1 m is wider than the hand_e's stroke; allowed: 0 … 0.05 m"),
])
def test_labware_declarations_name_the_field(change, message):
    d = _labware_raw()
    change(d)
    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict(d)


def test_extends_errors(tmp_path):
    (tmp_path / "a.toml").write_text('extends = "b.toml"\nname = "a"\n')
    (tmp_path / "b.toml").write_text('extends = "a.toml"\nname = "b"\n')
    with pytest.raises(ScenarioError, match=r"scenario a.toml: extends: 'a.toml' extends itself"):
        load_scenario(tmp_path / "a.toml")
    (tmp_path / "c.toml").write_text('extends = "nowhere"\n')
    with pytest.raises(ScenarioError, match=r"extends: no shipped scenario or file 'nowhere'"):
        load_scenario(tmp_path / "c.toml")
    (tmp_path / "d.toml").write_text('extends = "default"\nname = "d"\n[bench]\nheight = 0.9\n')
    s = load_scenario(tmp_path / "d.toml")
    assert s.bench.height == 0.9 and s.bench.size == default_scenario().bench.size and s.object_names == default_scenario().object_names  # tables merge key by key

"""labarm.sim.world: LabSim (and the MJCF it builds) against independent oracles: labarm's PoE
kinematics, MuJoCo ray casting, OpenCV projection/warping, and physics checks (grasp,
tracking, carried and released objects)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import least_squares

mujoco = pytest.importorskip("mujoco")

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from labarm import kinematics, lie  # noqa: E402
from labarm.errors import InputError  # noqa: E402
from labarm.robots import HAND_E_STROKE_M, iiwa14  # noqa: E402
from labarm.scenario import CameraSpec, Circular, Linear, Obstacle, Pose, RandomWalk, SceneObject, default_scenario, look_at  # noqa: E402
from labarm.sim import LabSim  # noqa: E402

DT = 0.002


@pytest.fixture(scope="module")
def sim():
    s = LabSim()
    yield s
    s.close()


def _ik(robot, T_base_tcp, seed):
    """Test-local IK (scipy Levenberg–Marquardt on the PoE pose error), independent of labarm.ik."""

    def res(q):
        T = kinematics.fk(robot, q)
        e = np.concatenate([T_base_tcp[:3, 3] - T[:3, 3], lie.so3_log(T_base_tcp[:3, :3] @ T[:3, :3].T)])
        return np.concatenate([e, 1e-6 * (q - seed)])  # the small pull selects the branch near the seed

    seed = np.asarray(seed, float)
    s = least_squares(res, seed, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=4000)
    assert np.abs(s.fun[:6]).max() < 1e-8
    assert robot.within_limits(s.x)
    return s.x


def _min_jerk(sim, qa, qb, T, width=None):
    N = int(round(T / DT))
    for i in range(N):
        s = (i + 1) / N
        s3 = 10 * s**3 - 15 * s**4 + 6 * s**5
        ds = (30 * s**2 - 60 * s**3 + 30 * s**4) / T
        sim.step(qa + (qb - qa) * s3, (qb - qa) * ds, gripper_width_m=width, duration_s=DT)


# -- kinematics: one source of truth -----------------------------------------------------------


def test_flange_and_tcp_equal_robot_fk(sim, rng):
    r = sim.robot
    T_base_world = lie.inverse(sim.T_world_base)
    # measured over these 40 configurations: max |ΔT| 1.3e-15 (flange), 1.4e-15 (TCP); tolerance 1e-14
    for q in r.random_q(rng, 40):
        sim.reset(q)
        np.testing.assert_allclose(T_base_world @ sim.T_world_flange(), kinematics.fk(r, q, frame="flange"), rtol=0, atol=1e-14)
        np.testing.assert_allclose(T_base_world @ sim.T_world_tcp(), kinematics.fk(r, q), rtol=0, atol=1e-14)
        np.testing.assert_allclose(sim.q, q, atol=0)
    sim.reset()


def test_other_models_build_consistently(rng):
    """The MJCF tree comes from the RobotModel: a bare iiwa and a URDF-loaded chain agree too."""
    from labarm.robot import load_urdf

    urdf = """<robot name="rp"><link name="a"/><link name="b"/><link name="c"/><link name="d"/>
      <joint name="j1" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0 0 0.3" rpy="0.2 0 0"/>
        <axis xyz="0 1 1"/><limit lower="-2" upper="2" velocity="1"/></joint>
      <joint name="j2" type="prismatic"><parent link="b"/><child link="c"/><origin xyz="0.1 0 0.2" rpy="0 0.3 0.1"/>
        <axis xyz="1 0 0"/><limit lower="-0.2" upper="0.3" velocity="0.5"/></joint>
      <joint name="j3" type="fixed"><parent link="c"/><child link="d"/><origin xyz="0 0.05 0.1" rpy="0 0 0.4"/></joint>
    </robot>"""
    sc = default_scenario().replace(objects=(), cameras=())
    for robot in (iiwa14(), load_urdf(urdf)):
        s = LabSim(sc.replace(robot=sc.robot.__class__(base=sc.robot.base)), robot=robot)
        for q in robot.random_q(rng, 10):
            s.reset(q)
            np.testing.assert_allclose(lie.inverse(s.T_world_base) @ s.T_world_flange(), kinematics.fk(robot, q, frame="flange"), rtol=0, atol=1e-14)
        assert s.gripper_width_m == 0.0
        q_hold = s.q
        s.step(q_hold, duration_s=0.2)  # no gripper: the whole period in one mj_step call
        assert s.time_s == pytest.approx(0.2) and np.abs(s.q - q_hold).max() < 5e-3


# -- cameras: depth, projection, texture orientation --------------------------------------------


def _wall_scene(distance_m: float, cam: CameraSpec):
    """A large wall facing a camera on the x axis at a known distance."""
    sc = default_scenario()
    wall = Obstacle("wall", "box", (0.02, 6.0, 6.0), Pose((2.0 + 0.01, 5.0, 2.0)), (0.7, 0.7, 0.7, 1.0))
    T = look_at([2.0 - distance_m, 5.0, 2.0], [2.0, 5.0, 2.0])  # 5 m to the side of the robot
    cam = CameraSpec(cam.name, "world", Pose.from_matrix(T), cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy, 0.1, 10.0)
    return sc.replace(obstacles=(wall,), cameras=(cam,), objects=(), bench=None)


@pytest.mark.parametrize("distance_m", [0.45, 1.234, 3.3])
def test_depth_of_plane_matches_geometry(distance_m):
    cam = CameraSpec("c", "world", Pose(), 160, 120, 150.0, 150.0, 79.5, 59.5)
    s = LabSim(_wall_scene(distance_m, cam), robot=iiwa14())
    rgb, depth = s.render("c")
    assert rgb.shape == (120, 160, 3) and rgb.dtype == np.uint8
    assert depth.shape == (120, 160) and depth.dtype == np.float32
    # z-depth of a fronto-parallel plane is the same at every pixel
    np.testing.assert_allclose(depth, distance_m, atol=2e-4 * distance_m + 1e-5)
    s.close()


def test_depth_matches_ray_casting_in_default_scene(sim, rng):
    rgb, depth = sim.render("scene")
    K = sim.intrinsics("scene").K
    T = sim.T_world_cam("scene")
    errs = []
    for _ in range(300):
        u, v = int(rng.integers(0, 640)), int(rng.integers(0, 480))
        ray = np.linalg.solve(K, [u, v, 1.0])
        d = T[:3, :3] @ ray
        n = np.linalg.norm(d)
        gid = np.zeros(1, np.int32)
        dist = mujoco.mj_ray(sim.model, sim.data, T[:3, 3], d / n, None, 1, -1, gid)
        if dist > 0 and depth[v, u] > 0:
            errs.append(depth[v, u] - dist / n)  # z-depth = range · (ray · z) with ray z = 1
    errs = np.abs(errs)
    assert len(errs) > 250
    # measured: median 0.096 µm, p95 1.4 µm, max 0.15 mm (an edge pixel) over 274 hits; tolerance
    # 3× on the median; the p95 (edge pixels straddle two surfaces, and the module's sim may be
    # left elsewhere by the tests before) at 20 µm
    assert np.median(errs) < 0.3e-6 and np.percentile(errs, 95) < 2e-5


def test_depth_noise_and_quantisation():
    """σ = k z² noise (here k = 0.004 → 4.9 mm at 1.1 m) and 1 mm z16-style quantisation."""
    cam = CameraSpec("c", "world", Pose(), 160, 120, 150.0, 150.0, 79.5, 59.5, 0.1, 10.0, depth_noise_k=0.004, depth_unit_m=0.001)
    sc = _wall_scene(1.1, cam)
    s = LabSim(sc.replace(cameras=(dataclasses.replace(sc.cameras[0], depth_noise_k=0.004, depth_unit_m=0.001),)), robot=iiwa14(), rng=np.random.default_rng(7))
    _, d1 = s.render("c")
    _, d2 = s.render("c")
    assert np.std(d1 - 1.1) == pytest.approx(0.004 * 1.1**2, rel=0.05)
    assert abs(np.mean(d1) - 1.1) < 3e-4
    np.testing.assert_allclose(d1 / 0.001, np.round(d1 / 0.001), atol=1e-3)  # multiples of 1 mm
    assert np.abs(d1 - d2).max() > 0  # fresh noise every frame
    s2 = LabSim(s.scenario, robot=iiwa14(), rng=np.random.default_rng(7))
    np.testing.assert_array_equal(s2.render("c")[1], d1)  # same Generator seed, same frame
    with pytest.raises(InputError, match="rng"):
        LabSim(s.scenario, robot=iiwa14(), rng=7)


def test_depth_invalid_outside_range():
    cam = CameraSpec("c", "world", Pose(), 80, 60, 75.0, 75.0, 39.5, 29.5)
    sc = _wall_scene(0.05, cam)  # closer than depth_min_m = 0.1
    s = LabSim(sc, robot=iiwa14())
    _, depth = s.render("c")
    assert np.all(depth == 0.0)
    s.close()


def test_projection_matches_render():
    """Red dots at known points land where the exposed intrinsics project them, including an
    off-centre principal point and fx ≠ fy."""
    from scipy import ndimage

    sc = default_scenario()
    cam = CameraSpec("t", "world", Pose.from_matrix(look_at([0.2, 0.3, 1.4], [0.8, 0.0, 0.9])), 320, 240, 300.0, 260.0, 140.3, 131.7)
    pts = [(0.8, 0.1, 0.95), (0.7, -0.1, 1.0), (0.9, 0.05, 1.1), (0.75, 0.25, 0.85)]
    dots = tuple(Obstacle(f"dot{i}", "sphere", (0.012,), Pose(p), (1, 0, 0, 1)) for i, p in enumerate(pts))
    s = LabSim(sc.replace(cameras=(cam,), obstacles=dots, objects=(), lights=()), robot=iiwa14())
    rgb, _ = s.render("t")
    intr = s.intrinsics("t")
    from labarm.vision import Intrinsics

    assert isinstance(intr, Intrinsics) and (intr.fx, intr.fy, intr.cx, intr.cy) == (300.0, 260.0, 140.3, 131.7)
    red = (rgb[:, :, 0] > 60) & (rgb[:, :, 1] < 40) & (rgb[:, :, 2] < 40)
    lab, nl = ndimage.label(red)
    centres = np.array(ndimage.center_of_mass(red, lab, range(1, nl + 1)))[:, ::-1]  # (u, v)
    assert nl == len(pts)
    T_cam_world = lie.inverse(s.T_world_cam("t"))
    for p in pts:
        pc = lie.transform_points(T_cam_world, np.array(p))
        uv = (intr.K @ pc)[:2] / pc[2]
        err = np.min(np.linalg.norm(centres - uv, axis=1))
        assert err < 0.3, (p, uv, err)  # blob centroid of a tessellated sphere
    s.close()


def test_texture_orientation_and_object_frame(sim):
    """A camera 0.4 m in front of the cover: warping the texture with the homography of the
    projected cover corners (object frame: x right, y up) reproduces the rendered image."""
    import cv2

    book = sim.T_world_obj("book")
    w, h = sim.object_face_size("book")
    eye = book[:3, 3] + 0.4 * book[:3, 2] + 0.05 * book[:3, 0]
    T = look_at(eye, book[:3, 3] + 0.01 * book[:3, 1], up=book[:3, 1])
    cam = CameraSpec("front", "world", Pose.from_matrix(T), 320, 320, 400.0, 400.0, 159.5, 159.5)
    sc = sim.scenario.replace(cameras=(cam,))
    s = LabSim(sc)
    rgb, _ = s.render("front")
    tex = s.object_texture("book")
    corners_obj = np.array([[-w / 2, h / 2, 0], [w / 2, h / 2, 0], [w / 2, -h / 2, 0], [-w / 2, -h / 2, 0]])  # TL TR BR BL
    pc = lie.transform_points(lie.inverse(s.T_world_cam("front")) @ book, corners_obj)
    uv = (s.intrinsics("front").K @ pc.T).T
    uv = uv[:, :2] / uv[:, 2:]
    H, W = tex.shape[:2]
    src = np.array([[0, 0], [W, 0], [W, H], [0, H]], np.float32) - 0.5
    Hm = cv2.getPerspectiveTransform(src, (uv - 0.0).astype(np.float32))
    warped = cv2.warpPerspective(tex, Hm, (320, 320), flags=cv2.INTER_AREA)
    mask = cv2.warpPerspective(np.ones((H, W), np.uint8), Hm, (320, 320)) > 0
    mask = cv2.erode(mask.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    a = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)[mask].astype(float)
    b = cv2.cvtColor(warped, cv2.COLOR_RGB2GRAY)[mask].astype(float)
    ncc = np.corrcoef(a, b)[0, 1]
    flipped = cv2.cvtColor(cv2.warpPerspective(tex[::-1], Hm, (320, 320)), cv2.COLOR_RGB2GRAY)[mask].astype(float)
    assert mask.sum() > 5000
    assert ncc > 0.9 and np.corrcoef(a, flipped)[0, 1] < 0.5
    s.close()


def test_camera_poses(sim, rng):
    np.testing.assert_allclose(sim.T_world_cam("scene"), sim.scenario.camera("scene").pose.matrix, atol=1e-9)
    for q in sim.robot.random_q(rng, 5):
        sim.reset(q)
        np.testing.assert_allclose(sim.T_world_cam("wrist"), sim.T_world_flange() @ sim.T_flange_cam("wrist"), atol=1e-9)
    sim.reset()
    # the wrist camera looks along the TCP z axis, toed in 10° toward it
    z_cam, T_tcp = sim.T_world_cam("wrist")[:3, 2], sim.T_world_tcp()
    assert math.degrees(math.acos(z_cam @ T_tcp[:3, 2])) == pytest.approx(10.0, abs=1e-6)
    assert z_cam @ T_tcp[:3, 0] < 0  # tilted toward the TCP axis (the camera sits at +x)
    with pytest.raises(InputError, match="mounted on the world"):
        sim.T_flange_cam("scene")
    with pytest.raises(InputError, match=r"cameras: \['scene', 'wrist'\]"):
        sim.render("ceiling")


def test_wrist_camera_sees_cover_not_fingers(sim):
    """Face-on at 15 cm: the whole cover is in the wrist image and the fingers are not."""
    r = sim.robot
    T_base_obj = lie.inverse(sim.T_world_base) @ sim.T_world_obj("book")
    R = T_base_obj[:3, :3] @ lie.rot_x(math.pi) @ lie.rot_z(math.pi)
    q = _ik(r, lie.make_transform(R, T_base_obj[:3, 3] + 0.15 * T_base_obj[:3, 2]), np.radians([0, 87, 0, -96, 0, -93, 0]))
    sim.reset(q)
    rgb, depth = sim.render("wrist")
    w, h = sim.object_face_size("book")
    corners = np.array([[sx * w / 2, sy * h / 2, 0.0] for sx in (-1, 1) for sy in (-1, 1)])
    pc = lie.transform_points(lie.inverse(sim.T_world_cam("wrist")) @ sim.T_world_obj("book"), corners)
    uv = (sim.intrinsics("wrist").K @ pc.T).T
    uv = uv[:, :2] / uv[:, 2:]
    assert np.all((uv > 5) & (uv < [635, 475]))
    # depth at the cover centre = distance along the optical axis
    c = lie.transform_points(lie.inverse(sim.T_world_cam("wrist")) @ sim.T_world_obj("book"), np.zeros(3))
    u, v = ((sim.intrinsics("wrist").K @ c)[:2] / c[2]).round().astype(int)
    assert depth[v, u] == pytest.approx(c[2], abs=2e-3)
    # no part of the robot in view: rays through a grid of pixels hit no robot geom first
    K_inv = np.linalg.inv(sim.intrinsics("wrist").K)
    T = sim.T_world_cam("wrist")
    hits = set()
    gid = np.zeros(1, np.int32)
    for width in (HAND_E_STROKE_M, 0.0):  # fingers open and closed
        sim.step(q, gripper_width_m=width, duration_s=0.5)
        T = sim.T_world_cam("wrist")
        for u in range(0, 640, 10):
            for v in range(0, 480, 10):
                d = T[:3, :3] @ (K_inv @ [u, v, 1.0])
                if mujoco.mj_ray(sim.model, sim.data, T[:3, 3], d / np.linalg.norm(d), None, 1, -1, gid) >= 0:
                    hits.add(mujoco.mj_id2name(sim.model, mujoco.mjtObj.mjOBJ_GEOM, int(gid[0])) or "")
    assert hits and not [h for h in hits if h.startswith("robot_") or h.startswith("hand_e")], hits
    assert "obj_book_face" in hits
    sim.reset()


# -- physics ----------------------------------------------------------------------------------------


def test_time_is_simulated_and_fixed_rate(sim):
    sim.reset()
    assert sim.time_s == 0.0 and sim.physics_dt_s == DT
    sim.step(duration_s=0.01)
    assert sim.time_s == pytest.approx(0.01, abs=1e-12)
    sim.step(duration_s=0.0031)  # rounded to whole physics steps
    assert sim.time_s == pytest.approx(0.014, abs=1e-12)
    sim.step()
    assert sim.time_s == pytest.approx(0.016, abs=1e-12)


def test_rest_no_collision_and_book_on_bench(sim):
    sim.reset()
    T0 = sim.T_world_obj("book")
    sim.step(sim.q_home, duration_s=0.5)
    assert sim.robot_contacts() == []
    np.testing.assert_allclose(sim.q, sim.q_home, atol=1e-4)
    np.testing.assert_allclose(sim.T_world_obj("book")[:3, 3], T0[:3, 3], atol=1e-3)
    pairs = {frozenset((c.geom1, c.geom2)) for c in sim.contacts()}
    assert frozenset(("bench_top", "obj_book_body")) in pairs
    book_force = sum(c.force_n for c in sim.contacts() if {"bench_top", "obj_book_body"} == {c.geom1, c.geom2})
    assert book_force == pytest.approx(0.45 * 9.81, rel=0.05)


def test_reference_is_velocity_limited(sim):
    sim.reset()
    q0 = sim.q
    target = q0 + 1.0
    sim.step(target, duration_s=0.01)
    np.testing.assert_allclose(sim.q_ref - q0, sim.robot.qd_max * 0.01, rtol=1e-12)
    sim.reset()


def test_joint_tracking_error_bound():
    """Sinusoids on all seven joints (up to 0.79 rad/s) with velocity feed-forward at 500 Hz:
    the measured joints stay within 0.6° of the command (RMS < 0.1°)."""
    s = LabSim(default_scenario().replace(objects=(), cameras=()))
    q0 = s.q_home.copy()
    A = np.array([0.3, 0.25, 0.3, 0.25, 0.4, 0.4, 0.5])
    w = 2 * math.pi / 4.0
    errs = []
    for i in range(1500):
        t = (i + 1) * DT
        s.step(q0 + A * np.sin(w * t), A * w * np.cos(w * t), duration_s=DT)
        errs.append(s.q - (q0 + A * np.sin(w * t)))
    errs = np.degrees(np.abs(errs))
    assert errs.max() < 0.6 and np.sqrt(np.mean(errs**2)) < 0.1
    assert np.abs(s.qd).max() <= np.max(s.robot.qd_max)


def test_hand_e_closes_lifts_and_holds_40mm_object():
    cube = SceneObject("cube40", "box", (0.04, 0.04, 0.04), Pose((0.68, 0.0, 0.84)), mass_kg=0.2, rgba=(0.2, 0.6, 0.9, 1.0))
    s = LabSim(default_scenario().replace(objects=(cube,), cameras=()))
    r = s.robot
    Tb_inv = lie.inverse(s.T_world_base)
    R = np.column_stack([[-1, 0, 0], [0, 1, 0], [0, 0, -1]])  # TCP z down, fingers close along world y
    q_grasp = _ik(r, Tb_inv @ lie.make_transform(R, [0.68, 0.0, 0.82]), np.radians([0, 40, 0, -80, 0, 60, 0]))
    q_up = _ik(r, Tb_inv @ lie.make_transform(R, [0.68, 0.0, 0.92]), q_grasp)
    s.reset(q_up, gripper_width_m=HAND_E_STROKE_M)
    _min_jerk(s, q_up, q_up, 0.2, HAND_E_STROKE_M)
    _min_jerk(s, q_up, q_grasp, 1.0)
    z0 = s.T_world_obj("cube40")[2, 3]
    s.step(q_grasp, gripper_width_m=0.0, duration_s=0.6)
    assert s.gripper_width_m == pytest.approx(0.040, abs=1.5e-3)  # soft contacts squeeze < 1 mm per side
    _min_jerk(s, q_grasp, q_up, 1.0)
    assert s.T_world_obj("cube40")[2, 3] - z0 == pytest.approx(0.10, abs=3e-3)
    T_rel0 = lie.inverse(s.T_world_tcp()) @ s.T_world_obj("cube40")
    s.step(q_up, gripper_width_m=0.0, duration_s=2.0)
    T_rel1 = lie.inverse(s.T_world_tcp()) @ s.T_world_obj("cube40")
    assert np.linalg.norm(T_rel1[:3, 3] - T_rel0[:3, 3]) < 1e-3  # no slip over 2 s
    assert s.T_world_obj("cube40")[2, 3] - z0 == pytest.approx(0.10, abs=3e-3)
    pads = {c.geom2 if c.geom1 == "obj_cube40_body" else c.geom1 for c in s.contacts() if "obj_cube40_body" in (c.geom1, c.geom2)}
    assert pads == {"robot_finger_left_pad", "robot_finger_right_pad"}
    # opening drops it back onto the bench
    s.step(q_up, gripper_width_m=HAND_E_STROKE_M, duration_s=1.0)
    assert s.T_world_obj("cube40")[2, 3] == pytest.approx(z0, abs=2e-3)
    assert s.warnings() == {}


def test_hold_release_and_scripted_motions():
    s = LabSim(default_scenario().replace(cameras=()))
    T0 = s.T_world_obj("book")
    lifted = T0.copy()
    lifted[2, 3] += 0.05
    s.hold_object("book", lifted)
    s.step(duration_s=0.5)
    np.testing.assert_allclose(s.T_world_obj("book")[:3, 3], lifted[:3, 3], atol=2e-3)  # held against gravity
    s.release_object("book")
    s.step(duration_s=0.6)
    assert s.T_world_obj("book")[2, 3] < lifted[2, 3] - 0.03  # fell
    # linear motion from where it is now
    s.reset()
    start = s.T_world_obj("book")
    s.set_motion("book", Linear((0.0, 0.05, 0.02)))
    s.step(duration_s=1.0)
    np.testing.assert_allclose(s.T_world_obj("book")[:3, 3] - start[:3, 3], [0.0, 0.05, 0.02], atol=3e-3)
    # callable (absolute) motion: a slow yaw about the cover's y axis
    s.reset()

    def turn(t):
        return start @ lie.make_transform(lie.rot_y(0.2 * t), np.array([0.0, 0.0, 0.0])) @ lie.make_transform(None, np.array([0.0, 0.1 * t, 0.0]))

    s.set_motion("book", turn)
    s.step(duration_s=1.0)
    np.testing.assert_allclose(s.T_world_obj("book"), turn(1.0), atol=4e-3)
    s.set_motion("book", Circular(radius_m=0.03, period_s=2.0))
    s.step(duration_s=2.0)
    np.testing.assert_allclose(s.T_world_obj("book")[:3, 3], turn(1.0)[:3, 3] + [0, 0, 0], atol=4e-3)  # full period
    s.set_motion("book", RandomWalk(speed_mps=0.03, bound_m=0.02, seed=1))
    s.step(duration_s=1.0)
    assert np.linalg.norm(s.T_world_obj("book")[:3, 3] - turn(1.0)[:3, 3]) < 0.02 * math.sqrt(3) + 4e-3
    with pytest.raises(InputError, match="objects"):
        s.hold_object("globe")
    with pytest.raises(InputError, match="motion"):
        s.set_motion("book", 3.0)


def test_scenario_motion_starts_at_reset():
    sc = default_scenario().replace(cameras=())
    sc = sc.with_object("book", motion=Linear((0.0, -0.04, 0.0)))
    s = LabSim(sc)
    p0 = s.T_world_obj("book")[:3, 3].copy()
    s.step(duration_s=0.5)
    np.testing.assert_allclose(s.T_world_obj("book")[:3, 3] - p0, [0.0, -0.02, 0.0], atol=2e-3)
    s.reset()
    np.testing.assert_allclose(s.T_world_obj("book")[:3, 3], p0, atol=1e-9)


def test_bad_inputs(sim):
    with pytest.raises(InputError, match=r"q_cmd: expected shape \(7,\)"):
        sim.step(np.zeros(6))
    with pytest.raises(InputError, match="NaN"):
        sim.step(np.full(7, np.nan))
    with pytest.raises(InputError, match="duration_s"):
        sim.step(duration_s=-1.0)
    q_ref = sim.q_ref
    with pytest.raises(InputError, match="gripper_width_m"):
        sim.step(sim.q + 0.1, gripper_width_m=float("inf"))
    with pytest.raises(InputError, match="gripper_width_m"):
        sim.step(gripper_width_m="wide")
    np.testing.assert_array_equal(sim.q_ref, q_ref)  # a rejected command changes nothing
    with pytest.raises(InputError, match="scenario"):
        LabSim(scenario=42)
    with pytest.raises(InputError, match="robot"):
        LabSim(robot="iiwa")


def _ik_chain(robot, R, points, q):
    """IK along a Cartesian path, each solve seeded with the previous one (one branch)."""
    for p in points:
        q = _ik(robot, lie.make_transform(R, p), q)
    return q


def test_hand_e_lifts_the_book_from_its_top_edge():
    """The demo's grasp: from above onto the standing book's top edge, fingers across its
    30 mm thickness; the book comes off the bench with the hand and stays level."""
    s = LabSim(default_scenario().replace(cameras=()))
    r = s.robot
    T_base_obj = lie.inverse(s.T_world_base) @ s.T_world_obj("book")
    top = T_base_obj[:3, 3] + 0.105 * T_base_obj[:3, 1] - 0.015 * T_base_obj[:3, 2]  # middle of the top edge
    R = np.column_stack([[0, 1, 0], [1, 0, 0], [0, 0, -1]])  # z down, fingers close along world x
    q_pre = _ik(r, lie.make_transform(R, top + [0, 0, 0.10]), np.radians([0, 69, 0, -30, 0, 81, 0]))
    down = [top + [0, 0, z] for z in np.linspace(0.10, -0.025, 12)[1:]]
    q_grasp = _ik_chain(r, R, down, q_pre)
    q_lift = _ik_chain(r, R, [top + [0, 0, z] for z in np.linspace(-0.025, 0.05, 8)[1:]], q_grasp)
    s.reset(q_pre, gripper_width_m=HAND_E_STROKE_M)
    z0 = s.T_world_obj("book")[2, 3]
    R0 = s.T_world_obj("book")[:3, :3]
    _min_jerk(s, q_pre, q_grasp, 1.5, HAND_E_STROKE_M)
    assert s.robot_contacts() == []  # fingers straddle the book without touching it
    s.step(q_grasp, gripper_width_m=0.0, duration_s=0.6)
    assert s.gripper_width_m == pytest.approx(0.030, abs=1.5e-3)
    _min_jerk(s, q_grasp, q_lift, 1.5)
    s.step(q_lift, duration_s=1.0)
    T = s.T_world_obj("book")
    assert T[2, 3] - z0 == pytest.approx(0.075, abs=4e-3)
    assert math.degrees(lie.rotation_angle(R0.T @ T[:3, :3])) < 2.0
    assert s.warnings() == {}


def test_shipped_tracking_scenario_moves_the_book_on_a_circle():
    from labarm.scenario import DEFAULT_SCENARIO_PATH, load_scenario

    sc = load_scenario(DEFAULT_SCENARIO_PATH.parent / "tracking.yaml")
    s = LabSim(sc.replace(cameras=()))
    p0 = s.T_world_obj("book")[:3, 3].copy()
    pts = []
    for _ in range(6):
        s.step(duration_s=1.0)
        pts.append(s.T_world_obj("book")[:3, 3] - p0)
    pts = np.array(pts)
    centre = np.array([0.0, 0.04, 0.0])  # Circular about world x starts at offset 0, centre at r·(y)
    assert np.abs(pts[:, 0]).max() < 2e-3
    np.testing.assert_allclose(np.linalg.norm(pts - centre, axis=1), 0.04, atol=3e-3)
    assert pts[2, 2] < -0.02  # going down on the way round (bench is 5.5 cm below: no contact)
    assert not any("bench" in c.geom1 + c.geom2 for c in s.contacts())


def test_sift_finds_the_book_in_the_scene_camera(sim):
    """OpenCV as the oracle: SIFT + FLANN + RANSAC homography from the cover texture to the
    rendered scene image puts the cover corners within 1.5 px of their ground-truth projection."""
    import cv2

    sim.reset()
    rgb, depth = sim.render("scene")
    tex = sim.object_texture("book")
    sift = cv2.SIFT_create()
    k1, d1 = sift.detectAndCompute(cv2.cvtColor(tex, cv2.COLOR_RGB2GRAY), None)
    k2, d2 = sift.detectAndCompute(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), None)
    pairs = cv2.FlannBasedMatcher(dict(algorithm=1, trees=5), dict(checks=64)).knnMatch(d1, d2, k=2)
    good = [m for m, n in (p for p in pairs if len(p) == 2) if m.distance < 0.75 * n.distance]
    assert len(good) >= 25
    src = np.float32([k1[m.queryIdx].pt for m in good])
    dst = np.float32([k2[m.trainIdx].pt for m in good])
    H, inl = cv2.findHomography(src, dst, cv2.USAC_MAGSAC, 2.0)
    assert H is not None and inl.sum() >= 20
    h_px, w_px = tex.shape[:2]
    quad = cv2.perspectiveTransform(np.float32([[-0.5, -0.5], [w_px - 0.5, -0.5], [w_px - 0.5, h_px - 0.5], [-0.5, h_px - 0.5]])[None], H)[0]
    w, h = sim.object_face_size("book")
    corners = np.array([[-w / 2, h / 2, 0], [w / 2, h / 2, 0], [w / 2, -h / 2, 0], [-w / 2, -h / 2, 0]])
    pc = lie.transform_points(lie.inverse(sim.T_world_cam("scene")) @ sim.T_world_obj("book"), corners)
    uv = (sim.intrinsics("scene").K @ pc.T).T
    uv = uv[:, :2] / uv[:, 2:]
    assert np.linalg.norm(quad - uv, axis=1).max() < 1.5
    # and the depth under the cover centre is the cover's distance
    c = lie.transform_points(lie.inverse(sim.T_world_cam("scene")) @ sim.T_world_obj("book"), np.zeros(3))
    u, v = np.round((sim.intrinsics("scene").K @ c)[:2] / c[2]).astype(int)
    assert depth[v, u] == pytest.approx(c[2], abs=3e-3)


def test_overview_picture(sim):
    img = sim.render_view(320, 240)
    assert img.shape == (240, 320, 3) and img.std() > 10
    with pytest.raises(InputError, match="offscreen"):
        sim.render_view(4000, 3000)


def test_hand_e_lifts_the_reagent_bottle():
    """From above across the 45 mm diameter at the cap end; lifted 10 cm."""
    s = LabSim(default_scenario().replace(cameras=()))
    r = s.robot
    T_base_obj = lie.inverse(s.T_world_base) @ s.T_world_obj("reagent_bottle")
    top = T_base_obj[:3, 3] - 0.0225 * T_base_obj[:3, 2] + 0.06 * T_base_obj[:3, 1]  # axis at the top face
    R = np.column_stack([[-1, 0, 0], [0, 1, 0], [0, 0, -1]])
    q_pre = _ik(r, lie.make_transform(R, top + [0, 0, 0.10]), np.radians([0, 60, 0, -50, 0, 70, 0]))
    q_grasp = _ik_chain(r, R, [top + [0, 0, z] for z in np.linspace(0.10, -0.02, 12)[1:]], q_pre)
    q_lift = _ik_chain(r, R, [top + [0, 0, z] for z in np.linspace(-0.02, 0.08, 8)[1:]], q_grasp)
    s.reset(q_pre, gripper_width_m=HAND_E_STROKE_M)
    z0 = s.T_world_obj("reagent_bottle")[2, 3]
    _min_jerk(s, q_pre, q_grasp, 1.5, HAND_E_STROKE_M)
    assert s.robot_contacts() == []
    s.step(q_grasp, gripper_width_m=0.0, duration_s=0.6)
    assert s.gripper_width_m == pytest.approx(0.045, abs=1.5e-3)
    _min_jerk(s, q_grasp, q_lift, 1.5)
    s.step(q_lift, duration_s=1.0)
    assert s.T_world_obj("reagent_bottle")[2, 3] - z0 == pytest.approx(0.10, abs=4e-3)


def test_long_random_walk_stays_healthy():
    """30 s of a random-walk book beside an arm swinging through its range: no MuJoCo
    warnings, finite state, the book within the walk's bounds."""
    sc = default_scenario().replace(cameras=())
    s = LabSim(sc.with_object("book", motion=RandomWalk(speed_mps=0.05, bound_m=0.03, seed=2)))
    p0 = sc.object("book").T_world_obj[:3, 3]
    q0 = s.q_home.copy()
    for i in range(300):
        t = 0.1 * (i + 1)
        s.step(q0 + 0.4 * np.sin(0.5 * t + np.arange(7)), duration_s=0.1)
        assert np.all(np.isfinite(s.q))
        assert np.abs(s.T_world_obj("book")[:3, 3] - p0).max() < 0.03 * 1.0 + 5e-3
    assert s.warnings() == {}
    assert s.time_s == pytest.approx(30.0)


def test_warnings_report_divergence():
    s = LabSim(default_scenario().replace(cameras=(), objects=()))
    s.data.qvel[0] = np.nan  # a corrupted state MuJoCo must flag and reset
    s.step(duration_s=0.01)
    assert "BADQVEL" in s.warnings() or "BADQACC" in s.warnings()
    s.reset()
    assert s.warnings() == {}

_f = st.floats(-1.0, 1.0, allow_nan=False)
_ang = st.floats(-math.pi, math.pi, allow_nan=False)
_joint = st.tuples(st.sampled_from(["revolute", "prismatic"]), st.tuples(_f, _f, _f), st.tuples(_ang, _ang, _ang), st.tuples(_f, _f, _f).filter(lambda a: np.linalg.norm(a) > 0.1))


@settings(max_examples=15)
@given(st.lists(_joint, min_size=1, max_size=6), st.integers(0, 2**31 - 1))
def test_random_chains_build_with_the_same_kinematics(joints, seed):
    """Any serial chain (random joint origins, axes and types): MuJoCo's flange = PoE FK."""
    from labarm.robot import JointSpec, chain_model

    specs = [
        JointSpec(f"j{i}", t, tuple(0.3 * np.array(xyz)), rpy, axis, -2.0 if t == "revolute" else -0.3, 2.0 if t == "revolute" else 0.3, 1.0)
        for i, (t, xyz, rpy, axis) in enumerate(joints)
    ]
    robot = chain_model("random", specs, T_last_flange=lie.make_transform(lie.rot_x(0.3), np.array([0.0, 0.05, 0.1])))
    sc = default_scenario().replace(objects=(), cameras=(), obstacles=(), bench=None)
    sc = sc.replace(robot=dataclasses.replace(sc.robot, home_q=()))  # home = mid-range of this arm
    s = LabSim(sc, robot=robot)
    rng = np.random.default_rng(seed)
    for q in robot.random_q(rng, 5):
        s.reset(q)
        np.testing.assert_allclose(lie.inverse(s.T_world_base) @ s.T_world_flange(), kinematics.fk(robot, q, frame="flange"), rtol=0, atol=3e-14)  # docs/sim.md: 6e-15 worst over 150 chains


# -- issue 11: what the scenario checks cannot foresee is still a LabarmError ----------------


def test_mujoco_build_error_becomes_a_scenario_error():
    """A scene built in code bypasses the loader's name checks: two obstacles of one name are
    MuJoCo's 'repeated name' error at build, reported as a ScenarioError with the reason."""
    from labarm.errors import ScenarioError

    box = Obstacle("crate", "box", (0.1, 0.1, 0.1), Pose((0.5, 0.5, 0.05)))
    sc = default_scenario().replace(obstacles=(box, dataclasses.replace(box, pose=Pose((0.5, -0.5, 0.05)))))
    with pytest.raises(ScenarioError, match=r"scenario 'default': MuJoCo cannot build the scene: .*repeated name 'crate'"):
        LabSim(sc)


def test_home_q_of_the_wrong_length_is_a_scenario_error():
    from labarm.errors import ScenarioError

    sc = default_scenario()
    sc = sc.replace(robot=dataclasses.replace(sc.robot, home_q=(0.0, 0.3, 0.1)))
    with pytest.raises(ScenarioError, match=r"robot\.home_q: expected 7 values \(one per joint of kuka_iiwa14_r820\), got 3"):
        LabSim(sc)
    sc = sc.replace(robot=dataclasses.replace(sc.robot, home_q=(0.0, math.radians(500), 0.0, 0.0, 0.0, 0.0, 0.0)))
    with pytest.raises(ScenarioError, match=r"robot\.home_q\[1\]: 8\.72665 rad is outside the limits of joint 1 \(iiwa_joint_2\)"):
        LabSim(sc)


def test_camera_the_renderer_cannot_take_is_an_input_error():
    """A camera built in code with a 100000 px wide image: MuJoCo's FatalError on the
    offscreen buffer becomes an InputError with the reason and the supported size."""
    sc = default_scenario()
    cams = tuple(dataclasses.replace(c, width=100000, cx=49999.5) if c.name == "scene" else c for c in sc.cameras)
    s = LabSim(sc.replace(cameras=cams))
    with pytest.raises(InputError, match=r"render 100000 × 480 px: MuJoCo's renderer cannot take it \(.*\); image sizes up to 8192 px"):
        s.render("scene")
    s.close()


def test_textures_are_printed_with_square_texels():
    """A texture whose texels are not square on its face (the built-in reagent label: 720 × 300 px
    on 75 × 70 mm, 9.6 and 4.3 texels/mm) is resampled so that they are: the renderer's mipmap
    level follows the denser axis and would blur the sparser one 2.2× more. Square ones within 5 %
    are left as they are, the same array."""
    from labarm.data import builtin_texture
    from labarm.sim.mjcf import _square_texels

    lab = builtin_texture("reagent_label")
    out = _square_texels(lab, 0.075, 0.07)
    assert out.shape == (672, 720, 3) and out.dtype == np.uint8
    assert abs(out.shape[1] / 0.075 - out.shape[0] / 0.07) / (out.shape[1] / 0.075) < 0.005
    # the content is the label's, stretched: its rows' mean profile resampled back matches
    import cv2

    back = cv2.resize(out, (720, 300), interpolation=cv2.INTER_AREA)
    assert np.abs(back.astype(float) - lab.astype(float)).mean() < 4.0
    wide = _square_texels(lab, 0.30, 0.07)  # across sparser than along the height: columns are added
    assert wide.shape == (300, round(0.30 * 300 / 0.07), 3)
    same = np.zeros((500, 700, 3), np.uint8)
    assert _square_texels(same, 0.21, 0.15) is same and _square_texels(same, 0.21 * 1.04, 0.15) is same

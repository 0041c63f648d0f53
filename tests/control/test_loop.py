"""labarm.control.loop: closed-loop tests on a kinematic arm with a projective camera model, and
the loop's survival of robot and camera failures.

Plant: :class:`KinematicRobot` (follows set-points exactly). Sensor: a pinhole wrist camera
(its pose from the arm's own FK and the T_flange_cam calibration) that projects the four
corners of a moving planar target, adds Gaussian pixel noise, drops frames or is occluded
on request; the pose source recovers T_cam_obj from those corners with OpenCV's IPPE PnP.
So every pose the controller sees went through a real projection and a real estimator;
ground truth is used only for the assertions.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from labarm import kinematics, lie
from labarm.control import (
    HOLDING,
    TRACKING,
    CameraFrame,
    CameraMount,
    KinematicRobot,
    PBVSServo,
    PoseMeasurement,
    ServoConfig,
    run_servo,
)
from labarm.errors import InputError
from labarm.outcome import Status

Q0 = np.array([0.0, 0.25, 0.0, -1.85, 0.0, -0.5292036732051034, 0.0])  # TCP horizontal, facing +x
K = np.array([[200.0, 0.0, 160.0], [0.0, 200.0, 120.0], [0.0, 0.0, 1.0]])
W_PX, H_PX = 320, 240
SIZE_M = (0.15, 0.21)
T_OBJ_TCP = lie.make_transform(lie.rot_x(math.pi), np.array([0.0, 0.0, 0.15]))  # 15 cm in front, facing
# wrist camera 5 cm off the tool axis, 6 cm out from the flange, aimed at the point 15 cm beyond the TCP
T_FLANGE_CAM = lie.make_transform(lie.rot_x(-math.atan2(0.05, 0.146 + 0.15 - 0.06)), np.array([0.0, -0.05, 0.06]))


def corners_obj(size_m=SIZE_M) -> np.ndarray:
    w, h = size_m
    return np.array([[-w / 2, h / 2, 0.0], [w / 2, h / 2, 0.0], [w / 2, -h / 2, 0.0], [-w / 2, -h / 2, 0.0]])


class ProjectiveCamera:
    """Projects the target's corners through K from the wrist camera pose at capture time."""

    name = "wrist"

    def __init__(self, robot, mount, target, rng, noise_px=0.3, drop=None, occluded=None):
        self.robot, self.mount, self.target, self.rng = robot, mount, target, rng
        self.noise_px, self.drop, self.occluded = noise_px, drop, occluded

    def capture(self):
        st = self.robot.read()
        t = st.t_s
        if self.drop is not None and self.drop(t, self.rng):
            return None
        T_cam_obj = lie.inverse(self.mount.T_base_cam(self.robot.model, st.q)) @ self.target(t)
        P = lie.transform_points(T_cam_obj, corners_obj())
        corners = None
        if np.all(P[:, 2] > 0.05) and not (self.occluded is not None and self.occluded(t)):
            uv = (P @ K.T)[:, :2] / P[:, 2:3]
            uv = uv + self.rng.normal(0.0, self.noise_px, uv.shape)
            if np.all((uv >= 0) & (uv < [W_PX, H_PX])):
                corners = uv
        return CameraFrame(None, None, t, self.name, {"corners_px": corners})


class PnPPoseSource:
    """Planar pose from four corner pixels (OpenCV IPPE), the estimator's last stage."""

    def __init__(self, fail_at=None):
        self.fail_at = fail_at
        self.calls = 0

    def update(self, frame):
        self.calls += 1
        if self.fail_at is not None and self.calls in self.fail_at:
            raise RuntimeError("simulated estimator crash")
        uv = frame.extras.get("corners_px")
        if uv is None:
            return PoseMeasurement(False, reason="target not visible")
        ok, rvec, tvec = cv2.solvePnP(corners_obj(), uv.astype(np.float64), K, None, flags=cv2.SOLVEPNP_IPPE)
        if not ok:
            return PoseMeasurement(False, reason="PnP failed")
        R, _ = cv2.Rodrigues(rvec)
        return PoseMeasurement(True, lie.make_transform(R, tvec.ravel()), 1.0)


def moving_target(T0, velocity_m_s, t_start, t_stop, ramp_s=0.5):
    """T0 translated with speed profile: smooth ramp up to ``velocity_m_s`` then constant, stop at t_stop."""
    v = np.asarray(velocity_m_s, float)

    def dist(t):  # integral of a velocity that ramps over ramp_s (smoothstep) and is constant after
        def s_int(x):  # ∫0^x smoothstep(u/ramp) du
            if x <= 0:
                return 0.0
            if x >= ramp_s:
                return ramp_s / 2 + (x - ramp_s)
            u = x / ramp_s
            return ramp_s * (u ** 3 - u ** 4 / 2)

        return s_int(t - t_start) - s_int(t - t_stop)

    def T(t):
        out = T0.copy()
        out[:3, 3] = T0[:3, 3] + v * dist(t)
        return out

    return T


def setup(iiwa_hand_e, target, rng, **cam_kw):
    robot = KinematicRobot(iiwa_hand_e, Q0)
    mount = CameraMount("flange", T_FLANGE_CAM)
    cam = ProjectiveCamera(robot, mount, target, rng, **cam_kw)
    servo = PBVSServo(iiwa_hand_e, T_OBJ_TCP, ServoConfig())
    return robot, mount, cam, servo


class Log(list):
    def __call__(self, ev):
        self.append(dict(ev))


def tracking_errors(model, log, target):
    ctl = [e for e in log if e["kind"] == "control"]
    t = np.array([e["t"] for e in ctl])
    q = np.array([e["q"] for e in ctl])
    p_tcp = kinematics.fk(model, q)[:, :3, 3]
    p_des = np.array([(target(ti) @ T_OBJ_TCP)[:3, 3] for ti in t])
    return t, q, np.array([e["qd_cmd"] for e in ctl]), np.linalg.norm(p_tcp - p_des, axis=1), ctl


def check_feasible(model, q, qd, dt):
    assert np.all(q >= model.q_lower) and np.all(q <= model.q_upper)
    assert np.all(np.abs(qd) <= model.qd_max * (1 + 1e-9))
    qdd = np.diff(qd, axis=0) / dt
    assert np.all(np.abs(qdd) <= model.qdd_max * (1 + 1e-6))


def test_tracks_book_moving_at_5cm_s(iiwa_hand_e, rng):
    T0 = kinematics.fk(iiwa_hand_e, Q0) @ lie.inverse(T_OBJ_TCP)
    target = moving_target(T0, [0.0, 0.05, 0.0], t_start=1.0, t_stop=5.0)  # stops at 5.5 s
    robot, mount, cam, servo = setup(iiwa_hand_e, target, rng)
    log = Log()
    res = run_servo(robot, cam, mount, PnPPoseSource(), servo, 7.0, recorder=log)
    assert res.status is Status.SUCCEEDED and res.ok and res.n_errors == 0
    assert res.n_accepted == res.n_frames == 105
    t, q, qd, err, _ = tracking_errors(iiwa_hand_e, log, target)
    moving = (t > 1.0) & (t < 5.5)
    rmse = float(np.sqrt(np.mean(err[moving] ** 2)))
    assert rmse <= 0.005, rmse
    # after the target stops only the estimation noise remains (0.3 px → ~1° on 4 corners)
    assert np.sqrt(np.mean(err[t > 6.5] ** 2)) < 0.004
    check_feasible(iiwa_hand_e, q, qd, 0.01)
    # the target moved 0.2 m: the arm followed (not a trivially passing test)
    assert np.ptp(kinematics.fk(iiwa_hand_e, q)[:, 1, 3]) > 0.18


def test_occlusion_one_second_holds_then_reacquires(iiwa_hand_e, rng):
    T0 = kinematics.fk(iiwa_hand_e, Q0) @ lie.inverse(T_OBJ_TCP)
    target = moving_target(T0, [0.0, 0.05, 0.0], t_start=0.5, t_stop=6.0)
    occl = lambda t: 2.0 <= t < 3.0  # noqa: E731
    robot, mount, cam, servo = setup(iiwa_hand_e, target, rng, occluded=occl)
    log = Log()
    res = run_servo(robot, cam, mount, PnPPoseSource(), servo, 6.0, recorder=log)
    assert res.status is Status.SUCCEEDED and res.ok
    states = [(tt, s) for tt, s, _ in res.transitions]
    assert [s for _, s in states] == [TRACKING, HOLDING, TRACKING]
    t_hold, t_back = states[1][0], states[2][0]
    assert 2.0 < t_hold < 2.0 + 0.3 + 0.1  # watchdog timeout 0.3 s
    assert 3.0 <= t_back < 3.3
    t, q, qd, err, ctl = tracking_errors(iiwa_hand_e, log, target)
    check_feasible(iiwa_hand_e, q, qd, 0.01)
    # held still during the occlusion (after decelerating)
    hold = (t > t_hold + 0.5) & (t < 3.0)
    assert np.abs(qd[hold]).max() < 1e-9
    # caught up again after re-acquisition
    assert err[t > 5.0].max() < 0.005


def test_dropped_frames_and_crashing_estimator(iiwa_hand_e, rng):
    T0 = kinematics.fk(iiwa_hand_e, Q0) @ lie.inverse(T_OBJ_TCP)
    target = moving_target(T0, [0.0, -0.05, 0.02], t_start=0.5, t_stop=4.0)
    drop = lambda t, g: g.random() < 0.3  # noqa: E731
    robot, mount, cam, servo = setup(iiwa_hand_e, target, rng, drop=drop)
    log = Log()
    res = run_servo(robot, cam, mount, PnPPoseSource(fail_at={5, 17, 18}), servo, 6.0, recorder=log)
    assert res.status is Status.SUCCEEDED and res.ok
    assert res.n_dropped > 10 and res.n_errors == 3
    t, q, qd, err, _ = tracking_errors(iiwa_hand_e, log, target)
    check_feasible(iiwa_hand_e, q, qd, 0.01)
    assert np.sqrt(np.mean(err[(t > 1.0) & (t < 4.0)] ** 2)) < 0.008
    # five frames in a row are lost at 3.5 s: the watchdog holds, then re-acquires and catches up
    assert np.sqrt(np.mean(err[t > 5.5] ** 2)) < 0.005


def test_target_out_of_reach_stops_smoothly(iiwa_hand_e, rng):
    T0 = kinematics.fk(iiwa_hand_e, Q0) @ lie.inverse(T_OBJ_TCP)
    target = moving_target(T0, [0.0, 0.0, 0.15], t_start=0.5, t_stop=10.0)  # rises 1.4 m: far out of reach
    robot, mount, cam, servo = setup(iiwa_hand_e, target, rng)
    log = Log()
    res = run_servo(robot, cam, mount, PnPPoseSource(), servo, 10.0, recorder=log)
    assert res.status is Status.SUCCEEDED and res.ok and res.n_errors == 0
    t, q, qd, err, _ = tracking_errors(iiwa_hand_e, log, target)
    check_feasible(iiwa_hand_e, q, qd, 0.01)
    assert robot.n_limit_hits == 0
    margin = ServoConfig().joint_margin_rad
    assert np.all(q >= iiwa_hand_e.q_lower + 0.5 * margin - 1e-12) and np.all(q <= iiwa_hand_e.q_upper - 0.5 * margin + 1e-12)
    assert err[-1] > 0.3  # the target really was out of reach
    # the arm came to rest at the boundary
    assert np.abs(qd[t > 9.0]).max() < 0.02

Q0 = np.array([0.0, 0.25, 0.0, -1.85, 0.0, -0.5292036732051034, 0.0])


class _StaticCamera:
    name = "cam"

    def __init__(self, robot, exc=None):
        self.robot, self.exc = robot, exc

    def capture(self):
        if self.exc is not None:
            raise self.exc
        return CameraFrame(None, None, self.robot.read().t_s, self.name)


class _StaticPose:
    def __init__(self, T_cam_obj):
        self.T = T_cam_obj

    def update(self, frame):
        return PoseMeasurement(True, self.T)


class _BrokenRobot(KinematicRobot):
    def command(self, q_cmd, qd_cmd, duration_s):
        if self.read().t_s > 0.5:
            raise ConnectionError("drive fault")
        super().command(q_cmd, qd_cmd, duration_s)


def _servo_setup(model, robot_cls=KinematicRobot):
    robot = robot_cls(model, Q0)
    T_obj_tcp = lie.make_transform(lie.rot_x(math.pi), np.array([0, 0, 0.15]))
    T_base_obj = kinematics.fk(model, Q0) @ lie.inverse(T_obj_tcp)
    T_base_obj[:3, 3] += [0.0, 0.03, 0.0]
    mount = CameraMount("fixed", np.eye(4))
    return robot, mount, _StaticPose(T_base_obj), PBVSServo(model, T_obj_tcp), T_base_obj, T_obj_tcp


def test_loop_converges_on_a_static_target_to_sub_micrometre(iiwa_hand_e):
    robot, mount, src, servo, T_base_obj, T_obj_tcp = _servo_setup(iiwa_hand_e)
    res = run_servo(robot, _StaticCamera(robot), mount, src, servo, 4.0)
    assert res.status is Status.SUCCEEDED and res.ok
    e = lie.pose_error(kinematics.fk(iiwa_hand_e, robot.read().q), T_base_obj @ T_obj_tcp)
    assert np.linalg.norm(e[:3]) < 1e-6 and np.linalg.norm(e[3:]) < 1e-5


def test_loop_survives_robot_and_camera_failures(iiwa_hand_e):
    robot, mount, src, servo, *_ = _servo_setup(iiwa_hand_e, _BrokenRobot)
    res = run_servo(robot, _StaticCamera(robot), mount, src, servo, 2.0)
    assert res.status is Status.ERROR and not res.ok and "drive fault" in res.reason and res.t_end_s == pytest.approx(0.50)
    robot, mount, src, servo, *_ = _servo_setup(iiwa_hand_e)
    res = run_servo(robot, _StaticCamera(robot, OSError("usb unplugged")), mount, src, servo, 1.0)
    assert res.status is Status.SUCCEEDED and res.ok and res.n_frames == 0 and res.n_dropped == 15 and res.n_errors == 15
    np.testing.assert_array_equal(robot.read().q, Q0)  # never saw a pose: did not move
    res = run_servo(robot, _StaticCamera(robot, KeyboardInterrupt()), mount, src, servo, 1.0)
    assert res.status is Status.INTERRUPTED and res.reason == "KeyboardInterrupt"  # no signal name known
    res = run_servo(robot, _StaticCamera(robot, KeyboardInterrupt("SIGTERM")), mount, src, servo, 1.0)
    assert res.status is Status.INTERRUPTED and res.reason == "SIGTERM"  # the handler's name is carried
    with pytest.raises(InputError, match="duration_s"):
        run_servo(robot, _StaticCamera(robot), mount, src, servo, float("nan"))


class _RecordingRobot(KinematicRobot):
    """A KinematicRobot that keeps every state it reached (the "true" joint history)."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.states = [(self._t, self._q.copy())]

    def command(self, q_cmd, qd_cmd, duration_s):
        super().command(q_cmd, qd_cmd, duration_s)
        self.states.append((self._t, self._q.copy()))


class _LateCamera(ProjectiveCamera):
    """A wrist camera whose frames arrive ``age_s`` after they were taken (a ROS camera): each
    frame shows the target and the arm as they were ``age_s`` ago and carries that stamp."""

    def __init__(self, robot, mount, target, rng, age_s):
        super().__init__(robot, mount, target, rng, noise_px=0.0)
        self.age_s = age_s

    def capture(self):
        t_now = self.robot.read().t_s
        t_img, q_img = min(self.robot.states, key=lambda s: abs(s[0] - (t_now - self.age_s)))
        if t_img < t_now - self.age_s - 1e-6:
            return None  # the run is younger than the camera's delay
        T_cam_obj = lie.inverse(self.mount.T_base_cam(self.robot.model, q_img)) @ self.target(t_img)
        uv = (lie.transform_points(T_cam_obj, corners_obj()) @ K.T)
        return CameraFrame(None, None, t_img, self.name, {"corners_px": uv[:, :2] / uv[:, 2:3]})


def test_a_late_frame_is_carried_to_the_base_with_the_joints_at_its_stamp(iiwa_hand_e, rng):
    """A frame stamped 60 ms before it arrives, from a moving wrist camera: its pose in the base
    is the target's at the stamp (the joints read then), not shifted by the arm's motion since."""
    T0 = kinematics.fk(iiwa_hand_e, Q0) @ lie.inverse(T_OBJ_TCP)
    target = moving_target(T0, [0.0, 0.10, 0.0], t_start=0.2, t_stop=3.0)
    robot = _RecordingRobot(iiwa_hand_e, Q0)
    mount = CameraMount("flange", T_FLANGE_CAM)
    cam = _LateCamera(robot, mount, target, rng, age_s=0.06)
    log = Log()
    res = run_servo(robot, cam, mount, PnPPoseSource(), PBVSServo(iiwa_hand_e, T_OBJ_TCP, ServoConfig()), 2.5, recorder=log)
    assert res.status is Status.SUCCEEDED and res.n_accepted > 25
    frames = [e for e in log if e["kind"] == "frame" and e.get("T_base_obj_meas") is not None]
    states = dict((round(t, 6), q) for t, q in robot.states)
    err_stamp, err_arrival = [], []
    for e in frames:
        truth = target(e["t_capture"])[:3, 3]
        err_stamp.append(np.linalg.norm(e["T_base_obj_meas"][:3, 3] - truth))
        np.testing.assert_allclose(e["q_capture"], states[round(e["t_capture"], 6)], atol=1e-12)
        # what pairing the frame with the joints at its arrival would have given
        q_arrival = states[round(e["t_capture"] + 0.06, 6)]
        T_arrival = mount.T_base_cam(iiwa_hand_e, q_arrival) @ e["T_cam_obj"]
        err_arrival.append(np.linalg.norm(T_arrival[:3, 3] - truth))
    # measured over 38 frames: ≤ 4e-11 m at the stamp (noise-free corners, IPPE); at arrival up to
    # 10 mm while the arm follows the 10 cm/s target (asserted: 1 µm, and > 3 mm so the case is real)
    assert max(err_stamp) < 1e-6, max(err_stamp)
    assert max(err_arrival) > 3e-3, max(err_arrival)

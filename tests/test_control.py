"""Unit tests of labarm.control: servo law, joint guards, target filter, watchdog, loop failures."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labarm import lie
from labarm.control import (
    HOLDING,
    SEARCHING,
    TRACKING,
    CameraFrame,
    CameraMount,
    KinematicRobot,
    PBVSServo,
    PoseMeasurement,
    ServoConfig,
    TargetFilter,
    TargetFilterConfig,
    Watchdog,
    WatchdogConfig,
    limit_joint_velocity,
    pbvs_twist,
    point_twist,
    run_servo,
    saturate_twist,
    smooth_joint_velocity,
)
from labarm.errors import InputError

Q0 = np.array([0.0, 0.25, 0.0, -1.85, 0.0, -0.5292036732051034, 0.0])


def random_pose(rng, scale=0.5):
    return lie.make_transform(lie.so3_exp(rng.normal(size=3)), rng.normal(size=3) * scale)


def test_point_twist_matches_finite_differences(rng):
    for _ in range(10):
        T = random_pose(rng)
        V = rng.normal(size=6)
        p_body = rng.normal(size=3) * 0.3  # a point fixed on the body (body coordinates)
        # body moves with spatial velocity (v of its origin, ω) in base axes: p(t) = p0 + v t, R(t) = exp(ω t) R0
        h = 1e-6

        def point(t):
            R = lie.so3_exp(V[3:] * t) @ T[:3, :3]
            return T[:3, 3] + V[:3] * t + R @ p_body

        fd = (point(h) - point(-h)) / (2 * h)
        got = point_twist(V, T[:3, 3], point(0.0))
        np.testing.assert_allclose(got[:3], fd, atol=1e-7)
        np.testing.assert_array_equal(got[3:], V[3:])


def test_pbvs_twist_closes_the_error_exponentially(rng):
    """Integrating V = K e on a free body makes e decay as exp(−K t) (position and rotation)."""
    kp_v, kp_w = 3.0, 2.0
    T_des = random_pose(rng)
    T = T_des @ lie.make_transform(lie.so3_exp(np.array([0.3, -0.2, 0.1])), np.array([0.05, -0.02, 0.03]))
    e0 = lie.pose_error(T, T_des)
    dt = 1e-3
    for _ in range(500):  # 0.5 s
        V, _ = pbvs_twist(T, T_des, np.zeros(6), kp_v, kp_w)
        T = lie.make_transform(lie.so3_exp(V[3:] * dt) @ T[:3, :3], T[:3, 3] + V[:3] * dt)
    e = lie.pose_error(T, T_des)
    np.testing.assert_allclose(np.linalg.norm(e[:3]) / np.linalg.norm(e0[:3]), (1 - kp_v * dt) ** 500, rtol=1e-9)  # explicit Euler of ė = −K e
    np.testing.assert_allclose(np.linalg.norm(e[3:]) / np.linalg.norm(e0[3:]), (1 - kp_w * dt) ** 500, rtol=1e-9)
    V, e = pbvs_twist(T_des, T_des, np.arange(6.0), kp_v, kp_w)
    np.testing.assert_allclose(V, np.arange(6.0), atol=1e-12)


@given(st.lists(st.floats(-10, 10), min_size=6, max_size=6), st.floats(0.01, 2), st.floats(0.01, 2))
def test_saturate_twist_bounds_and_direction(v, vmax, wmax):
    V = np.array(v)
    S = saturate_twist(V, vmax, wmax)
    assert np.linalg.norm(S[:3]) <= vmax * (1 + 1e-12) and np.linalg.norm(S[3:]) <= wmax * (1 + 1e-12)
    for a, b in ((S[:3], V[:3]), (S[3:], V[3:])):
        if np.linalg.norm(b) > 0:
            assert np.allclose(np.cross(a, b), 0, atol=1e-9) and a @ b >= 0


@settings(max_examples=40)
@given(st.integers(0, 2**31 - 1))
def test_limit_joint_velocity_is_feasible(seed):
    from labarm.robots import iiwa14

    r = iiwa14("hand_e")
    g = np.random.default_rng(seed)
    q = r.random_q(g) * 0.999
    qd_prev = g.uniform(-0.5, 0.5, 7) * r.qd_max
    qd_des = g.normal(size=7) * 3
    dt = 0.01
    qd = limit_joint_velocity(r, q, qd_des, qd_prev, dt)
    assert np.all(np.abs(qd) <= 0.9 * r.qd_max * (1 + 1e-9))
    assert np.all(np.abs(qd - qd_prev) <= 0.9 * r.qdd_max * dt * (1 + 1e-9))


def test_braking_never_crosses_the_margin(iiwa_hand_e, rng):
    """Push every joint toward its limit at full speed: it stops before limit − margin."""
    r = iiwa_hand_e
    margin = math.radians(2.0)
    for sign in (1.0, -1.0):
        q = r.q_mid.copy()
        qd = np.zeros(7)
        qs = []
        for _ in range(1500):
            qd_new = limit_joint_velocity(r, q, sign * 10 * r.qd_max, qd, 0.01, margin_rad=margin)
            assert np.all(np.abs(qd_new - qd) <= 0.9 * r.qdd_max * 0.01 * (1 + 1e-9))
            qd = qd_new
            q = q + qd * 0.01
            qs.append(q)
        qs = np.array(qs)
        assert np.all(qs <= r.q_upper - margin + 1e-3) and np.all(qs >= r.q_lower + margin - 1e-3)
        lim = r.q_upper if sign > 0 else r.q_lower
        np.testing.assert_allclose(q, lim - sign * margin, atol=0.01)  # it did get there
        assert np.abs(qd).max() < 0.05


def test_smooth_joint_velocity_first_order_response():
    qd, qdd = np.zeros(2), np.zeros(2)
    tau, dt = 0.05, 0.001
    for _ in range(50):  # one time constant
        qd, qdd = smooth_joint_velocity(np.array([1.0, -0.5]), qd, qdd, dt, tau, np.array([100.0, 100.0]))
    np.testing.assert_allclose(qd, np.array([1.0, -0.5]) * (1 - math.exp(-1)), rtol=0.02)
    # the jerk cap limits the change of acceleration
    qd, qdd = smooth_joint_velocity(np.array([1.0]), np.zeros(1), np.zeros(1), 0.01, 0.05, np.array([10.0]), np.array([20.0]))
    np.testing.assert_allclose(qdd, [0.2])


def test_target_filter_tracks_constant_velocity_without_lag(rng):
    f = TargetFilter()
    v = np.array([0.05, -0.02, 0.01])
    w = np.array([0.0, 0.0, 0.2])
    T0 = random_pose(rng)
    truth = lambda t: lie.make_transform(lie.so3_exp(w * t) @ T0[:3, :3], T0[:3, 3] + v * t)  # noqa: E731
    for k in range(200):
        assert f.update(truth(k / 15), k / 15)
    T, tw = f.predict(200 / 15 + 0.05)
    np.testing.assert_allclose(T[:3, 3], truth(200 / 15 + 0.05)[:3, 3], atol=1e-6)
    assert lie.rotation_distance(T[:3, :3], truth(200 / 15 + 0.05)[:3, :3]) < 1e-4
    np.testing.assert_allclose(tw, np.concatenate([v, w]), atol=1e-4)


def test_target_filter_gates_outliers_and_restarts_on_a_real_jump(rng):
    f = TargetFilter(TargetFilterConfig(gate_m=0.03))
    T0 = random_pose(rng)
    for k in range(10):
        f.update(T0, k * 0.1)
    far = T0.copy()
    far[:3, 3] += [0.2, 0, 0]
    assert not f.update(far, 1.0)  # a single far measurement is an outlier
    assert f.update(T0, 1.1)  # the track continues where it was
    assert f.n_rejected == 1
    assert not f.update(far, 1.2)
    assert f.update(far, 1.3)  # two consistent far ones: the target did move; restart there
    np.testing.assert_allclose(f.predict(1.3 + f.config.blend_s)[0][:3, 3], far[:3, 3])  # after the blend
    with pytest.raises(InputError, match="alpha"):
        TargetFilterConfig(alpha=0.0)
    with pytest.raises(InputError, match="predict"):
        TargetFilter().predict(0.0)


def test_watchdog_states():
    wd = Watchdog(WatchdogConfig(timeout_s=0.3, reacquire_frames=2, ramp_s=0.2))
    assert wd.tick(0.0) == 0.0 and wd.state == SEARCHING
    wd.on_pose(0.0, True)
    assert wd.tick(0.01) == 0.0 and wd.state == SEARCHING  # one frame is not enough
    wd.on_pose(0.07, True)
    assert wd.tick(0.07) == 0.0 and wd.state == TRACKING
    assert wd.tick(0.17) == pytest.approx(0.5)  # smoothstep midway through the ramp
    assert wd.tick(0.27) == 1.0
    wd.on_pose(0.30, False)
    assert wd.tick(0.37) == 1.0 and wd.state == TRACKING  # 0.30 s since the last pose: not yet
    assert wd.tick(0.38) == 0.0 and wd.state == HOLDING
    wd.on_pose(0.80, True)
    wd.on_pose(0.87, True)
    assert wd.tick(0.87) == 0.0 and wd.state == TRACKING
    assert [s for _, s, _ in wd.transitions] == [TRACKING, HOLDING, TRACKING]
    with pytest.raises(InputError, match="timeout_s"):
        WatchdogConfig(timeout_s=0)


@pytest.mark.parametrize("latency_s, rides_out", [(0.0, 3), (0.075, 2), (0.15, 1)])
def test_watchdog_rides_out_floor_of_timeout_minus_latency_lost_frames(latency_s, rides_out):
    """docs/control.md: at 15 frames/s the 0.3 s timeout, counted from the capture time, rides out
    ⌊(0.3 s − L)·15⌋ − 1 lost frames in a row — the pose's true age decides, latency included."""
    fps, dt = 15.0, 0.01

    def holds_after(lost: int) -> bool:
        wd = Watchdog(WatchdogConfig(timeout_s=0.3, reacquire_frames=2, ramp_s=0.0))
        captures = [k / fps for k in range(40)]
        dropped = set(range(20, 20 + lost))
        arrivals = sorted((tc + latency_s, tc) for k, tc in enumerate(captures) if k not in dropped)
        held = False
        for i in range(int(captures[-1] / dt)):
            t = i * dt
            while arrivals and arrivals[0][0] <= t + 1e-9:
                wd.on_pose(arrivals.pop(0)[1], True)
            wd.tick(t)
            held |= t > 1.0 and wd.state == HOLDING
        return held

    assert rides_out == math.floor((0.3 - latency_s) * fps + 1e-9) - 1
    assert not holds_after(rides_out)
    assert holds_after(rides_out + 1)


def test_servo_config_rejects_bad_values():
    with pytest.raises(InputError, match="kp_lin_1_s"):
        ServoConfig(kp_lin_1_s=-1.0)
    with pytest.raises(InputError, match="qd_fraction"):
        ServoConfig(qd_fraction=1.5)
    with pytest.raises(InputError, match="T_obj_tcp"):
        from labarm.robots import iiwa14

        PBVSServo(iiwa14("hand_e"), np.eye(3))


def test_camera_mount_frames(iiwa_hand_e, rng):
    T = random_pose(rng, 0.1)
    q = iiwa_hand_e.random_q(rng)
    np.testing.assert_allclose(CameraMount("flange", T).T_base_cam(iiwa_hand_e, q), iiwa_hand_e.fk(q, frame="flange") @ T, atol=1e-12)
    np.testing.assert_array_equal(CameraMount("fixed", T).T_base_cam(iiwa_hand_e, q), T)
    with pytest.raises(InputError, match="kind"):
        CameraMount("hand", T)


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
    T_base_obj = model.fk(Q0) @ lie.inverse(T_obj_tcp)
    T_base_obj[:3, 3] += [0.0, 0.03, 0.0]
    mount = CameraMount("fixed", np.eye(4))
    return robot, mount, _StaticPose(T_base_obj), PBVSServo(model, T_obj_tcp), T_base_obj, T_obj_tcp


def test_loop_converges_on_a_static_target_to_sub_micrometre(iiwa_hand_e):
    robot, mount, src, servo, T_base_obj, T_obj_tcp = _servo_setup(iiwa_hand_e)
    res = run_servo(robot, _StaticCamera(robot), mount, src, servo, 4.0)
    assert res.status == "completed"
    e = lie.pose_error(iiwa_hand_e.fk(robot.read().q), T_base_obj @ T_obj_tcp)
    assert np.linalg.norm(e[:3]) < 1e-6 and np.linalg.norm(e[3:]) < 1e-5


def test_loop_survives_robot_and_camera_failures(iiwa_hand_e):
    robot, mount, src, servo, *_ = _servo_setup(iiwa_hand_e, _BrokenRobot)
    res = run_servo(robot, _StaticCamera(robot), mount, src, servo, 2.0)
    assert res.status == "robot_error" and "drive fault" in res.reason and res.t_end_s == pytest.approx(0.50)
    robot, mount, src, servo, *_ = _servo_setup(iiwa_hand_e)
    res = run_servo(robot, _StaticCamera(robot, OSError("usb unplugged")), mount, src, servo, 1.0)
    assert res.status == "completed" and res.n_frames == 0 and res.n_dropped == 15 and res.n_errors == 15
    np.testing.assert_array_equal(robot.read().q, Q0)  # never saw a pose: did not move
    res = run_servo(robot, _StaticCamera(robot, KeyboardInterrupt()), mount, src, servo, 1.0)
    assert res.status == "interrupted" and res.reason == "KeyboardInterrupt"  # no signal name known
    res = run_servo(robot, _StaticCamera(robot, KeyboardInterrupt("SIGTERM")), mount, src, servo, 1.0)
    assert res.status == "interrupted" and res.reason == "SIGTERM"  # the handler's name is carried
    with pytest.raises(InputError, match="duration_s"):
        run_servo(robot, _StaticCamera(robot), mount, src, servo, float("nan"))


def test_target_filter_follows_constant_acceleration(rng):
    """alpha-beta-gamma: a constantly accelerating target is predicted without steady lag."""
    f = TargetFilter(TargetFilterConfig(blend_s=0.0, max_speed_m_s=10.0))
    a = np.array([0.2, -0.1, 0.05])
    T0 = random_pose(rng)
    truth = lambda t: lie.make_transform(T0[:3, :3], T0[:3, 3] + 0.5 * a * t * t)  # noqa: E731
    for k in range(300):
        f.update(truth(k / 15), k / 15)
    t = 299 / 15 + 0.05
    T, tw = f.predict(t)
    np.testing.assert_allclose(T[:3, 3], truth(t)[:3, 3], atol=1e-6)
    np.testing.assert_allclose(tw[:3], a * t, atol=1e-5)
    f0 = TargetFilter(TargetFilterConfig(gamma=0.0, blend_s=0.0, max_speed_m_s=10.0))
    for k in range(300):
        f0.update(truth(k / 15), k / 15)
    assert np.linalg.norm(f0.predict(t)[0][:3, 3] - truth(t)[:3, 3]) > 1e-3  # the alpha-beta filter lags


def test_target_filter_blend_makes_the_prediction_continuous(rng):
    f = TargetFilter(TargetFilterConfig(blend_s=0.1, gamma=0.0))
    T0 = random_pose(rng)
    f.update(T0, 0.0)
    T1 = T0.copy()
    T1[:3, 3] += [0.01, 0.0, 0.0]
    before = f.predict(0.2)[0]
    assert f.update(T1, 0.1, t_now=0.2)
    np.testing.assert_allclose(f.predict(0.2)[0], before, atol=1e-12)  # no jump when applied
    mid = f.predict(0.25)[0][:3, 3]
    after = f.predict(0.3 + 1e-9)[0][:3, 3]
    assert before[0, 3] < mid[0] < after[0]
    T_end, _ = f.predict(0.3 + 1e-9)
    np.testing.assert_allclose(T_end[:3, 3], f._predict_state(f._p, f._R, f._v, f._w, f._a, f._t, 0.3 + 1e-9, 0.5, 0.25)[0], atol=1e-12)


# ---- jerk-limited command streams (issue 11, item 2) ------------------------------------


def _fd(q, dt):
    v = np.diff(q, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    return v, a, np.diff(a, axis=0) / dt


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_jerk_limited_velocity_keeps_every_finite_difference_within_the_limits(seed):
    from labarm.control.limits import jerk_limited_velocity

    rng = np.random.default_rng(seed)
    V, A, J, dt = np.array([1.5, 3.0]), np.array([3.0, 8.0]), np.array([15.0, 25.0]), 0.01
    v, a, q = np.zeros(2), np.zeros(2), [np.zeros(2)]
    for _ in range(300):  # wild targets: steps beyond the velocity limit, reversals
        v, a = jerk_limited_velocity(rng.uniform(-3, 3, 2) * (rng.random() < 0.1) + v * (rng.random() < 0.9), v, a, dt, V, A, J)
        q.append(q[-1] + v * dt)
    vf, af, jf = _fd(np.array(q), dt)
    assert np.all(np.abs(vf) <= V * (1 + 1e-9)) and np.all(np.abs(af) <= A * (1 + 1e-9)) and np.all(np.abs(jf) <= J * (1 + 1e-6))


def test_jerk_limited_velocity_passes_feasible_commands_and_reaches_a_step_without_overshoot():
    from labarm.control.limits import jerk_limited_velocity

    dt, V, A, J = 0.01, np.array([3.0]), np.array([5.0]), np.array([25.0])
    # a feasible command passes through exactly
    v, a = jerk_limited_velocity([0.102], [0.1], [0.1], dt, V, A, J)
    assert v[0] == 0.102 and a[0] == pytest.approx(0.2)
    # a step 0 → 1 rad/s: time-optimal jerk-limited (ramp 0.2 s at 25 rad/s³ to 5 rad/s², …)
    v, a, vs = np.zeros(1), np.zeros(1), []
    for _ in range(100):
        v, a = jerk_limited_velocity([1.0], v, a, dt, V, A, J)
        vs.append(v[0])
    vs = np.array(vs)
    k = int(np.argmax(vs >= 1.0 - 1e-12))
    # the last step onto the target passes through (feasible), so the acceleration it leaves
    # winds down over a few samples: a small, bounded overshoot (< a·h/J with h = J·dt)
    assert 1.0 <= vs.max() <= 1.0 + 0.01
    assert abs(vs[-1] - 1.0) < 1e-12 and 0.3 <= k * dt <= 0.45  # continuous optimum: 2·√(1/25) = 0.4 s


def test_servo_brake_from_full_motion_reaches_rest_within_the_jerk_limit(iiwa_hand_e):
    model = iiwa_hand_e
    servo = PBVSServo(model, np.eye(4))
    q = np.array([0.2, 0.5, 0.1, -1.3, 0.3, 1.0, 0.2])
    qd0 = 0.5 * model.qd_max * np.array([1, -1, 1, 1, -1, 1, -1])
    qdd0 = 0.5 * model.qdd_max * np.array([1, 1, -1, 1, 1, -1, 1])  # accelerating, mid-move
    servo.reset(qd0=qd0, qdd0=qdd0, q_rest=q)
    qs = [q - 2 * qd0 * 0.01 + qdd0 * 1e-4, q - qd0 * 0.01, q]  # the stream before the hand-over: last v = qd0, a = qdd0
    for _ in range(300):
        stp = servo.brake(qs[-1], 0.01)
        qs.append(stp.q_next)
    v, a, j = _fd(np.array(qs), 0.01)
    assert np.all(np.abs(v) <= model.qd_max * (1 + 1e-9))
    assert np.all(np.abs(a[1:]) <= model.qdd_max * (1 + 1e-9))
    assert np.all(np.abs(j[1:]) <= model.qddd_max * (1 + 1e-6))
    assert np.abs(v[-50:]).max() == 0.0  # at rest in finite time (not asymptotically)
    assert np.abs(j[1:]).max() > 0.5 * model.qddd_max.min()  # it did use the jerk it has


def test_reach_limit_is_an_elbow_band_of_the_srs_arm(iiwa_hand_e):
    # the shoulder → wrist distance of the iiwa depends on the elbow alone: at the band's
    # edges it is exactly fraction·reach whatever the other joints do, inside it is more
    from labarm.control import ReachLimit

    model = iiwa_hand_e
    rl = ReachLimit.from_robot(model, 0.95)
    i, phi, w = rl.elbow
    assert i == 3 and abs(phi) < 1e-9
    # law of cosines with the datasheet's 420 mm (shoulder → elbow) and 400 mm (elbow → wrist)
    assert w == pytest.approx(math.acos(((0.95 * 0.82) ** 2 - 0.42 ** 2 - 0.40 ** 2) / (2 * 0.42 * 0.40)), abs=1e-9)
    rng = np.random.default_rng(3)
    for x, expect in ((-w, 0.95), (w, 0.95), (0.5 * w, None), (1.5 * w, None)):
        q = model.clip(rng.uniform(-2.0, 2.0, 7))
        q[3] = phi + x
        F = model.link_frames(q)
        r = np.linalg.norm(F[6, :3, 3] - F[2, :3, 3]) / rl.reach_m  # joint 6 origin − joint 2 origin
        if expect is not None:
            assert r == pytest.approx(expect, abs=1e-12)
        else:
            assert (r > 0.95) == (abs(x) < w)


def test_servo_brakes_the_elbow_before_the_reach_boundary(iiwa_hand_e):
    # a target far beyond reach along the arm: the elbow stretches, stops at the band's edge
    # (jerk-limited, from full speed) and never enters it; without the band it would overshoot
    model = iiwa_hand_e
    q0 = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.9, 0.0])
    T_goal = model.fk(q0)
    T_goal[:3, 3] += 0.8 * (T_goal[:3, 3] - np.array([0.0, 0.0, 0.36])) / np.linalg.norm(T_goal[:3, 3] - np.array([0.0, 0.0, 0.36]))
    servo = PBVSServo(model, np.eye(4), ServoConfig())
    i, phi, w = servo.reach.elbow
    q, qs = q0.copy(), [q0.copy()]
    servo.reset(q_rest=q0)
    for _ in range(400):
        stp = servo.step(q, T_goal, np.zeros(6), 0.01)
        q = stp.q_next
        qs.append(q)
    qs = np.array(qs)
    assert np.all(np.abs(qs[:, i] - phi) >= w - 1e-3)  # never inside the band (1 mrad)
    assert abs(abs(qs[-1, i] - phi) - w) < 0.02  # it did go to the boundary
    assert np.abs(np.diff(qs[-50:], axis=0)).max() / 0.01 < 0.05  # and rests there
    v, a, j = _fd(qs, 0.01)
    assert np.all(np.abs(j[1:]) <= model.qddd_max * (1 + 1e-6))

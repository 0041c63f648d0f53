"""labarm.control.servo: the servo law (point twist, PBVS, saturation), joint guards (velocity
limit, braking, smoothing, the reach limit), ServoConfig checks, braking within the jerk limit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labarm import kinematics, lie
from labarm.control import (
    PBVSServo,
    ServoConfig,
    limit_joint_velocity,
    pbvs_twist,
    point_twist,
    saturate_twist,
    smooth_joint_velocity,
)
from labarm.errors import InputError


def random_pose(rng, scale=0.5):
    return lie.make_transform(lie.so3_exp(rng.normal(size=3)), rng.normal(size=3) * scale)


def test_point_twist_matches_finite_differences(rng):
    for _ in range(10):
        T = random_pose(rng)
        V = rng.normal(size=6)
        p_body = rng.normal(size=3) * 0.3  # a point fixed on the body (body coordinates)
        # body moves with spatial velocity (v of its origin, ω) in base axes: p(t) = p0 + v t, R(t) = exp(ω t) R0
        h = 1e-6

        def point(t, V=V, T=T, p_body=p_body):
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


def test_servo_config_rejects_bad_values():
    with pytest.raises(InputError, match="kp_lin_1_s"):
        ServoConfig(kp_lin_1_s=-1.0)
    with pytest.raises(InputError, match="qd_fraction"):
        ServoConfig(qd_fraction=1.5)
    with pytest.raises(InputError, match="T_obj_tcp"):
        from labarm.robots import iiwa14

        PBVSServo(iiwa14("hand_e"), np.eye(3))


# ---- jerk-limited command streams (issue 11, item 2) ------------------------------------


def _fd(q, dt):
    v = np.diff(q, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    return v, a, np.diff(a, axis=0) / dt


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
        F = kinematics.link_frames(model, q)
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
    T_goal = kinematics.fk(model, q0)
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


def test_lift_accel_cap_reaches_the_acceleration_limits(iiwa_hand_e):
    """A 5 cm step of the target: without ``lift_accel_cap`` no joint accelerates beyond ≈ 27 %
    of its limit (the limiter's no-overshoot rule on the filter's next sample); with it the
    stream uses more than half of the limit, converges as fast or faster, and stays within the
    velocity, acceleration and jerk limits (finite differences of the commanded positions)."""
    from labarm import lie
    from labarm.control import PBVSServo, ServoConfig

    r = iiwa_hand_e
    q0 = np.array([0.0, 0.25, 0.0, -1.85, 0.0, -0.5292036732051034, 0.0])
    T_obj_tcp = lie.make_transform(lie.rot_x(math.pi), np.array([0.0, 0.0, 0.15]))
    T_obj = kinematics.fk(r, q0) @ lie.inverse(T_obj_tcp)
    T_obj[:3, 3] += [0.0, 0.05, 0.0]
    out = {}
    for lift in (False, True):
        servo = PBVSServo(r, T_obj_tcp, ServoConfig(lift_accel_cap=lift, reference_hz=0.0))
        q, qs = q0.copy(), [q0.copy()]
        for _ in range(300):
            q = servo.step(q, T_obj, np.zeros(6), 0.01).q_next
            qs.append(q)
        qs = np.array(qs)
        v = np.diff(qs, axis=0) / 0.01
        a = np.diff(v, axis=0) / 0.01
        j = np.diff(a, axis=0) / 0.01
        assert np.all(np.abs(v) <= 0.9 * r.qd_max * (1 + 1e-9)) and np.all(np.abs(a) <= 0.9 * r.qdd_max * (1 + 1e-6))
        assert np.all(np.abs(j) <= 0.95 * r.qddd_max * (1 + 1e-6))
        err = np.linalg.norm(kinematics.fk(r, qs)[:, :3, 3] - (T_obj @ T_obj_tcp)[:3, 3], axis=1)
        out[lift] = (float(np.max(np.abs(a) / r.qdd_max)), int(np.argmax(err < 0.005)))
    assert out[False][0] < 0.3 and out[True][0] > 0.5, out
    assert out[True][1] <= out[False][1], out


def test_point_acceleration_matches_finite_differences(rng):
    """a_point = a + ω × (ω × r) for a body with constant ω: second differences of the point's path."""
    from labarm.control.servo import point_acceleration

    w, a, r0 = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3) * 0.2
    def point(t):  # origin at a·t²/2, the point turned about it by exp(ω t)
        return 0.5 * a * t * t + lie.so3_exp(w * t) @ r0
    h = 1e-4
    fd = (point(h) - 2 * point(0.0) + point(-h)) / (h * h)
    np.testing.assert_allclose(point_acceleration(a, np.concatenate([np.zeros(3), w]), np.zeros(3), r0), fd, atol=1e-5)


def test_accel_feedforward_removes_the_velocity_filter_lag(iiwa_hand_e):
    """A target swinging ±3 cm along y (period 2 s: 9.4 cm/s, 0.30 m/s² peak) with its true pose,
    velocity and acceleration: behind the 100 ms velocity filter of ``for_tracking`` the tool
    is up to 6.7 mm off (measured, after the first second); with ``accel_feedforward`` (the
    filter gets v + τ·a) 1.7 mm (asserted < 2.5 mm and < 0.4× the error without). Both
    streams stay within the velocity, acceleration and jerk limits (finite differences)."""
    r = iiwa_hand_e
    q0 = np.array([0.0, 0.25, 0.0, -1.85, 0.0, -0.5292036732051034, 0.0])
    T_obj_tcp = lie.make_transform(lie.rot_x(math.pi), np.array([0.0, 0.0, 0.15]))
    T0 = kinematics.fk(r, q0) @ lie.inverse(T_obj_tcp)
    A, om = 0.03, math.pi
    def target(t):
        T = T0.copy()
        T[1, 3] += A * math.sin(om * t)
        return T, np.array([0.0, A * om * math.cos(om * t), 0, 0, 0, 0]), np.array([0.0, -A * om * om * math.sin(om * t), 0.0])
    out = {}
    for aff in (False, True):
        servo = PBVSServo(r, T_obj_tcp, ServoConfig.for_tracking(accel_feedforward=aff))
        q, qs, err = q0.copy(), [q0.copy()], []
        for k in range(300):
            t = (k + 1) * 0.01
            T, tw, acc = target(t)
            q = servo.step(q, T, tw, 0.01, accel_obj=acc).q_next
            qs.append(q)
            err.append(float(np.linalg.norm(kinematics.fk(r, q)[:3, 3] - (target(t)[0] @ T_obj_tcp)[:3, 3])))
        v, a, j = _fd(np.array(qs), 0.01)
        assert np.all(np.abs(v) <= 0.9 * r.qd_max * (1 + 1e-9)) and np.all(np.abs(a) <= 0.9 * r.qdd_max * (1 + 1e-6))
        assert np.all(np.abs(j) <= 0.95 * r.qddd_max * (1 + 1e-6))
        out[aff] = max(err[100:])
    assert out[True] < 2.5e-3 and out[True] < 0.4 * out[False], out

"""Message conversions against numpy ground truth (in-process, no discovery)."""

from __future__ import annotations

import numpy as np
import pytest

from labarm.errors import InputError
from labarm.ros import convert
from labarm.ros.config import RosConfig, config_from_dict


@pytest.fixture
def rng():
    return np.random.default_rng(7)


@pytest.mark.parametrize("enc", ["rgb8", "bgr8"])
def test_colour_round_trip_and_channel_order(enc, rng):
    rgb = rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)
    msg = convert.image_from_rgb(rgb, 12.5, "cam", enc)
    assert (msg.encoding, msg.width, msg.height, msg.step) == (enc, 7, 5, 21)
    raw = np.frombuffer(bytes(msg.data), np.uint8).reshape(5, 7, 3)
    np.testing.assert_array_equal(raw, rgb if enc == "rgb8" else rgb[:, :, ::-1])
    np.testing.assert_array_equal(convert.rgb_from_image(msg), rgb)
    assert convert.from_time(msg.header.stamp) == pytest.approx(12.5, abs=1e-9)


def test_16uc1_is_millimetres_with_zero_for_no_data(rng):
    d = rng.uniform(0.2, 3.0, (4, 6)).astype(np.float32)
    d[0, 0], d[1, 1], d[2, 2] = np.nan, 0.0, 70.0  # no data, no data, beyond 65.535 m
    msg = convert.image_from_depth(d, 1.0, "cam", "16UC1")
    mm = np.frombuffer(bytes(msg.data), "<u2").reshape(4, 6)
    assert mm[0, 0] == mm[1, 1] == mm[2, 2] == 0
    assert mm[3, 3] == round(float(d[3, 3]) * 1000)
    back = convert.depth_from_image(msg)
    ok = mm > 0
    assert np.abs(back[ok] - d[ok]).max() <= 0.0005 + 1e-6  # half a millimetre of rounding
    assert back.dtype == np.float32 and (back[~ok] == 0).all()


def test_32fc1_is_exact_metres_and_padded_big_endian_rows_read(rng):
    d = rng.uniform(0.2, 3.0, (3, 5)).astype(np.float32)
    msg = convert.image_from_depth(d, 0.0, "cam", "32FC1")
    np.testing.assert_array_equal(convert.depth_from_image(msg), d)
    # a driver's big-endian rows with 4 bytes of padding
    msg.is_bigendian, msg.step = 1, 5 * 4 + 4
    rows = [d[i].astype(">f4").tobytes() + b"\0" * 4 for i in range(3)]
    msg.data = b"".join(rows)
    np.testing.assert_array_equal(convert.depth_from_image(msg), d)


def test_bad_encodings_are_refused():
    msg = convert.image_from_rgb(np.zeros((2, 2, 3), np.uint8), 0.0, "c")
    with pytest.raises(InputError, match="16UC1"):
        convert.depth_from_image(msg)
    msg.encoding = "mono8"
    with pytest.raises(InputError, match="rgb8"):
        convert.rgb_from_image(msg)


def test_joint_state_by_name_in_any_order(rng):
    names = [f"joint_a{i}" for i in range(1, 8)]
    q, qd = rng.normal(size=7), rng.normal(size=7)
    perm = rng.permutation(7)
    msg = convert.joint_state_msg([names[i] for i in perm] + ["gripper_finger_joint"], [*q[perm], 0.01], [*qd[perm], 0.0], 3.25)
    q2, qd2, t = convert.joint_state_arrays(msg, names)
    np.testing.assert_array_equal(q2, q)
    np.testing.assert_array_equal(qd2, qd)
    assert t == pytest.approx(3.25)
    with pytest.raises(InputError, match="joint_a9"):
        convert.joint_state_arrays(msg, [*names[:6], "joint_a9"])


def test_commands_round_trip(rng):
    names = [f"A{i}" for i in range(1, 8)]
    q, qd = rng.normal(size=7), rng.normal(size=7)
    q2, qd2, dur = convert.positions_from_command(convert.position_command(q), names)
    np.testing.assert_array_equal(q2, q)
    assert qd2 is None and dur is None
    traj = convert.trajectory_command(names, q, qd, 0.01)
    traj.joint_names = list(reversed(traj.joint_names))  # a controller matches by name
    traj.points[0].positions = list(reversed(traj.points[0].positions))
    traj.points[0].velocities = list(reversed(traj.points[0].velocities))
    q3, qd3, dur3 = convert.positions_from_command(traj, names)
    np.testing.assert_array_equal(q3, q)
    np.testing.assert_array_equal(qd3, qd)
    assert dur3 == pytest.approx(0.01)


def test_pose_quaternion_order_and_round_trip(rng):
    from labarm import lie

    T = lie.se3_exp(rng.normal(size=6))
    p = convert.pose_msg(T)
    np.testing.assert_allclose(convert.T_from_pose(p), T, atol=1e-12)
    Rz = np.eye(4)
    Rz[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]  # 90° about z: ROS (x, y, z, w) = (0, 0, √½, √½)
    o = convert.pose_msg(Rz).orientation
    np.testing.assert_allclose([o.x, o.y, o.z, o.w], [0, 0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-12)


def test_camera_info_round_trip():
    from labarm.vision import Intrinsics

    intr = Intrinsics(fx=615.0, fy=610.0, cx=319.5, cy=239.5, width=640, height=480)
    back = convert.intrinsics_from_info(convert.camera_info_msg(intr, 0.0, "cam"))
    assert (back.fx, back.fy, back.cx, back.cy, back.width, back.height) == (615.0, 610.0, 319.5, 239.5, 640, 480)


def test_config_defaults_and_errors_name_the_field():
    c = RosConfig()
    assert (c.joint_state_topic, c.command_topic, c.camera("scene").depth_topic) == ("/joint_states", "/forward_position_controller/commands", "/scene/aligned_depth_to_color/image_raw")
    t = config_from_dict({"command": {"mode": "trajectory"}, "cameras": {"wrist": {"max_age_s": 0.5}}})
    assert t.command_topic == "/joint_trajectory_controller/joint_trajectory" and t.camera("wrist").max_age_s == 0.5
    with pytest.raises(InputError, match=r"config\.command\.mode.*position"):
        config_from_dict({"command": {"mode": "velocity"}})
    with pytest.raises(InputError, match=r"config\.cameras\.scene\.image_topic"):
        config_from_dict({"cameras": {"scene": {"image_topic": "no_slash"}}})
    with pytest.raises(InputError, match=r"unknown field.*'jointstates'"):
        config_from_dict({"jointstates": {}})
    with pytest.raises(InputError, match="lost_joint_state_s"):
        config_from_dict({"stale_joint_state_s": 0.5, "lost_joint_state_s": 0.2})


def test_localhost_only_unless_opted_in():
    from labarm.ros import localhost_only

    env = {}
    assert localhost_only(env) and env == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_LOCALHOST_ONLY": "1"}
    env = {"LABARM_ROS_WIDE_DISCOVERY": "1"}
    assert not localhost_only(env) and "ROS_LOCALHOST_ONLY" not in env

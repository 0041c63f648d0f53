"""ROS 2 messages ⇄ numpy, with the conventions of the drivers.

* ``sensor_msgs/Image``: colour ``rgb8`` / ``bgr8`` ⇄ (H, W, 3) uint8 **RGB**; depth ``16UC1``
  (millimetres, 0 = no data, as realsense2_camera publishes aligned depth) or ``32FC1``
  (metres) ⇄ (H, W) float32 metres. Row padding (``step``) and big-endian data are read.
* ``sensor_msgs/JointState`` ⇄ (q, qd, t) in a given joint order (matched by name).
* ``sensor_msgs/CameraInfo`` ⇄ :class:`labarm.vision.Intrinsics` (plumb_bob, zero distortion).
* ``std_msgs/Float64MultiArray`` (forward position controller) and
  ``trajectory_msgs/JointTrajectory`` (one point ``duration_s`` ahead) from a set-point.
* ``geometry_msgs/Pose`` ⇄ (4, 4); ROS quaternions are (x, y, z, w), labarm's (w, x, y, z).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Pose
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from labarm import lie
from labarm.errors import InputError

__all__ = ["COLOR_ENCODINGS", "DEPTH_ENCODINGS", "to_time", "from_time", "image_from_rgb", "rgb_from_image", "image_from_depth", "depth_from_image",
           "joint_state_msg", "joint_state_arrays", "camera_info_msg", "intrinsics_from_info", "position_command", "trajectory_command",
           "positions_from_command", "pose_msg", "T_from_pose"]

COLOR_ENCODINGS = ("rgb8", "bgr8")
DEPTH_ENCODINGS = ("16UC1", "32FC1")
MM_PER_M = 1000.0


def to_time(t_s: float) -> Time:
    ns = int(round(float(t_s) * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def from_time(t: Time) -> float:
    return float(t.sec) + 1e-9 * float(t.nanosec)


def _header(msg, t_s: float, frame_id: str):
    msg.header.stamp = to_time(t_s)
    msg.header.frame_id = frame_id
    return msg


def image_from_rgb(rgb: np.ndarray, t_s: float, frame_id: str, encoding: str = "rgb8") -> Image:
    """(H, W, 3) uint8 RGB → Image in ``encoding`` (rgb8 or bgr8)."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise InputError(f"rgb: expected an (H, W, 3) uint8 array, got {rgb.shape} {rgb.dtype}")
    if encoding not in COLOR_ENCODINGS:
        raise InputError(f"encoding: expected one of {list(COLOR_ENCODINGS)}, got {encoding!r}")
    px = rgb if encoding == "rgb8" else rgb[:, :, ::-1]
    h, w = rgb.shape[:2]
    return _header(Image(height=h, width=w, encoding=encoding, is_bigendian=0, step=3 * w, data=np.ascontiguousarray(px).tobytes()), t_s, frame_id)


def _rows(msg: Image, dtype: np.dtype, channels: int) -> np.ndarray:
    dt = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    row = msg.width * channels * dt.itemsize
    if msg.step < row or len(msg.data) < msg.step * msg.height:
        raise InputError(f"Image: {msg.width}x{msg.height} {msg.encoding} needs step >= {row} and {row * msg.height} bytes, got step {msg.step}, {len(msg.data)} bytes")
    buf = np.frombuffer(bytes(msg.data), np.uint8)[: msg.step * msg.height].reshape(msg.height, msg.step)[:, :row]
    return np.ascontiguousarray(buf).view(dt).reshape(msg.height, msg.width, channels).astype(dt.newbyteorder("="))


def rgb_from_image(msg: Image) -> np.ndarray:
    """Image (rgb8 or bgr8) → (H, W, 3) uint8 RGB."""
    if msg.encoding not in COLOR_ENCODINGS:
        raise InputError(f"Image.encoding: expected one of {list(COLOR_ENCODINGS)} for colour, got {msg.encoding!r}")
    px = _rows(msg, np.uint8, 3)
    return px if msg.encoding == "rgb8" else np.ascontiguousarray(px[:, :, ::-1])


def image_from_depth(depth_m: np.ndarray, t_s: float, frame_id: str, encoding: str = "16UC1") -> Image:
    """(H, W) metres → Image: 16UC1 millimetres (rounded; non-finite, ≤ 0 or beyond 65.535 m → 0)
    or 32FC1 metres."""
    d = np.asarray(depth_m, dtype=np.float64)
    if d.ndim != 2:
        raise InputError(f"depth_m: expected an (H, W) array, got shape {d.shape}")
    h, w = d.shape
    if encoding == "16UC1":
        mm = np.where(np.isfinite(d) & (d > 0), np.round(d * MM_PER_M), 0.0)
        px = np.where(mm <= 65535, mm, 0).astype("<u2")
        step = 2 * w
    elif encoding == "32FC1":
        px = d.astype("<f4")
        step = 4 * w
    else:
        raise InputError(f"encoding: expected one of {list(DEPTH_ENCODINGS)}, got {encoding!r}")
    return _header(Image(height=h, width=w, encoding=encoding, is_bigendian=0, step=step, data=px.tobytes()), t_s, frame_id)


def depth_from_image(msg: Image) -> np.ndarray:
    """Image (16UC1 mm or 32FC1 m) → (H, W) float32 metres (16UC1's 0 stays 0: no data)."""
    if msg.encoding == "16UC1":
        return (_rows(msg, np.uint16, 1)[:, :, 0].astype(np.float32) / np.float32(MM_PER_M)).astype(np.float32)
    if msg.encoding == "32FC1":
        return _rows(msg, np.float32, 1)[:, :, 0].astype(np.float32)
    raise InputError(f"Image.encoding: expected one of {list(DEPTH_ENCODINGS)} for depth, got {msg.encoding!r}")


def joint_state_msg(names: Sequence[str], q, qd, t_s: float, effort=None) -> JointState:
    msg = JointState(name=list(names), position=[float(x) for x in q], velocity=[float(x) for x in qd], effort=[] if effort is None else [float(x) for x in effort])
    msg.header.stamp = to_time(t_s)
    return msg


def joint_state_arrays(msg: JointState, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray, float]:
    """(q, qd, t_s) of ``names`` in that order; a missing joint is an error naming it (velocity
    0 when the message has none, as some drivers send)."""
    index = {n: i for i, n in enumerate(msg.name)}
    missing = [n for n in names if n not in index]
    if missing:
        raise InputError(f"JointState: joint(s) {missing} not in the message; it has {list(msg.name)}")
    idx = [index[n] for n in names]
    q = np.array([msg.position[i] for i in idx], float)
    qd = np.array([msg.velocity[i] for i in idx], float) if len(msg.velocity) == len(msg.name) else np.zeros(len(names))
    return q, qd, from_time(msg.header.stamp)


def camera_info_msg(intr, t_s: float, frame_id: str) -> CameraInfo:
    m = CameraInfo(width=int(intr.width), height=int(intr.height), distortion_model="plumb_bob", d=[0.0] * 5)
    m.k = [float(intr.fx), 0.0, float(intr.cx), 0.0, float(intr.fy), float(intr.cy), 0.0, 0.0, 1.0]
    m.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    m.p = [float(intr.fx), 0.0, float(intr.cx), 0.0, 0.0, float(intr.fy), float(intr.cy), 0.0, 0.0, 0.0, 1.0, 0.0]
    return _header(m, t_s, frame_id)


def intrinsics_from_info(msg: CameraInfo):
    """CameraInfo → :class:`labarm.vision.Intrinsics` (K; the images are assumed rectified)."""
    from labarm.vision import Intrinsics

    k = list(msg.k)
    return Intrinsics(fx=k[0], fy=k[4], cx=k[2], cy=k[5], width=int(msg.width), height=int(msg.height))


def position_command(q) -> Float64MultiArray:
    q = np.asarray(q, float)
    m = Float64MultiArray(data=[float(x) for x in q])
    m.layout.dim = [MultiArrayDimension(label="joints", size=int(q.size), stride=int(q.size))]
    return m


def trajectory_command(names: Sequence[str], q, qd, duration_s: float) -> JointTrajectory:
    """One point reached ``duration_s`` after the controller receives it (stamp 0 = now)."""
    ns = int(round(float(duration_s) * 1e9))
    pt = JointTrajectoryPoint(positions=[float(x) for x in q], velocities=[float(x) for x in qd], time_from_start=Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000))
    return JointTrajectory(joint_names=list(names), points=[pt])


def positions_from_command(msg, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray | None, float | None]:
    """(q, qd or None, duration_s or None) from a Float64MultiArray or the last point of a JointTrajectory."""
    n = len(names)
    if isinstance(msg, Float64MultiArray):
        if len(msg.data) != n:
            raise InputError(f"Float64MultiArray: expected {n} positions, got {len(msg.data)}")
        return np.array(msg.data, float), None, None
    if not msg.points:
        raise InputError("JointTrajectory: no points")
    index = {j: i for i, j in enumerate(msg.joint_names)}
    missing = [j for j in names if j not in index]
    if missing:
        raise InputError(f"JointTrajectory: joint(s) {missing} missing; it has {list(msg.joint_names)}")
    pt = msg.points[-1]
    idx = [index[j] for j in names]
    q = np.array([pt.positions[i] for i in idx], float)
    qd = np.array([pt.velocities[i] for i in idx], float) if len(pt.velocities) == len(msg.joint_names) else None
    return q, qd, float(pt.time_from_start.sec) + 1e-9 * pt.time_from_start.nanosec


def pose_msg(T: np.ndarray) -> Pose:
    """(4, 4) → geometry_msgs/Pose (quaternion reordered to ROS's x, y, z, w)."""
    T = np.asarray(T, float)
    w, x, y, z = lie.quat_from_matrix(T[:3, :3])  # (w, x, y, z)
    p = Pose()
    p.position.x, p.position.y, p.position.z = (float(v) for v in T[:3, 3])
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = float(x), float(y), float(z), float(w)
    return p


def T_from_pose(p: Pose) -> np.ndarray:
    """geometry_msgs/Pose → (4, 4)."""
    T = np.eye(4)
    T[:3, :3] = lie.matrix_from_quat(np.array([p.orientation.w, p.orientation.x, p.orientation.y, p.orientation.z], float))
    T[:3, 3] = (p.position.x, p.position.y, p.position.z)
    return T

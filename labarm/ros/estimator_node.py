"""``labarm ros estimator``: labarm's pose estimator behind a camera's topics.

Subscribes to one RGB-D camera as realsense2_camera publishes it (colour ``rgb8``/``bgr8``,
aligned depth ``16UC1`` mm or ``32FC1`` m, ``CameraInfo``); for every colour frame with its
depth it runs :class:`labarm.vision.PlanarTracker` (the estimator of the object's perception
spec in the scenario, as ``Cell.estimator`` builds it) for each configured object and publishes

* ``geometry_msgs/PoseStamped`` on ``/labarm/<object>/pose`` — T_cam_obj in the camera's
  optical frame (the image's ``header``: its stamp and ``frame_id``);
* ``visualization_msgs/MarkerArray`` on ``/labarm/estimator/markers`` — per object its axes
  (x red, y green, z blue, 5 cm), the detected outline (the printed face at the pose) and
  the camera frustum, for RViz (DELETE of an object's markers when it is not found);
* ``std_msgs/String`` JSON on ``/labarm/estimator/status`` — per frame what happened: the
  objects found (confidence, vision time) or why the frame was refused.

A frame is **refused with its reason** (logged, in the status) when it is stale (older than
the camera's ``max_age_s`` on the node's clock: ``/clock`` when something publishes it, else
the system clock), when no depth image lies within ``max_sync_s`` of it (unsynchronised),
when its encoding or size is wrong, or when no CameraInfo came yet. Nothing a frame holds
stops the node: an exception in one frame is logged and the next frame is processed.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence

import numpy as np

from labarm.ros import convert, localhost_only
from labarm.ros.config import RosConfig
from labarm.ros.node import process_node, qos

__all__ = ["STATUS_TOPIC", "MARKER_TOPIC", "pose_topic", "frame_refusal", "nearest_depth", "frustum_points", "outline_points", "run_estimator_node"]

STATUS_TOPIC = "/labarm/estimator/status"
MARKER_TOPIC = "/labarm/estimator/markers"


def pose_topic(obj: str) -> str:
    """Where the estimator publishes ``obj``'s PoseStamped."""
    return f"/labarm/{obj}/pose"


def frame_refusal(encoding: str, width: int, height: int, t_frame_s: float, t_now_s: float, max_age_s: float, intrinsics=None) -> str:
    """Why a colour frame cannot be used ("" when it can): wrong encoding, a size other than
    the CameraInfo's, older than ``max_age_s`` [s] on the node's clock."""
    if encoding not in convert.COLOR_ENCODINGS:
        return f"colour encoding {encoding!r} not supported (expected one of {list(convert.COLOR_ENCODINGS)})"
    if intrinsics is None:
        return "no CameraInfo yet"
    if (width, height) != (intrinsics.width, intrinsics.height):
        return f"frame {width}x{height} but CameraInfo says {intrinsics.width}x{intrinsics.height}"
    age = t_now_s - t_frame_s
    if age > max_age_s:
        return f"stale: the frame is {age:.2f} s old (limit {max_age_s:g} s)"
    return ""


def nearest_depth(t_frame_s: float, depths: Sequence[tuple[float, object]], max_sync_s: float) -> tuple[object | None, str]:
    """(depth message, "") of the depth image nearest in time to the colour frame, or
    (None, reason) when there is none within ``max_sync_s`` [s] (unsynchronised)."""
    if not depths:
        return None, "no aligned depth image yet"
    td, msg = min(depths, key=lambda d: abs(d[0] - t_frame_s))
    dt = abs(td - t_frame_s)
    if dt > max_sync_s:
        return None, f"unsynchronised: the nearest depth image is {dt * 1e3:.0f} ms from the colour frame (limit {max_sync_s * 1e3:g} ms)"
    return msg, ""


def frustum_points(intr, depth_m: float = 0.3) -> np.ndarray:
    """(16, 3) LINE_LIST points of the camera's view pyramid to ``depth_m`` (optical frame)."""
    w, h = intr.width, intr.height
    corners = [((u - intr.cx) / intr.fx * depth_m, (v - intr.cy) / intr.fy * depth_m, depth_m) for u, v in ((-0.5, -0.5), (w - 0.5, -0.5), (w - 0.5, h - 0.5), (-0.5, h - 0.5))]
    pts = []
    for i, c in enumerate(corners):
        pts += [(0.0, 0.0, 0.0), c, c, corners[(i + 1) % 4]]
    return np.array(pts, float)


def outline_points(T_cam_obj, face_size_m) -> np.ndarray:
    """(5, 3) closed LINE_STRIP of the printed face (width × height about the object origin,
    in its x-y plane) at the pose, in the camera frame."""
    hw, hh = 0.5 * face_size_m[0], 0.5 * face_size_m[1]
    P = np.array([[-hw, hh, 0, 1], [hw, hh, 0, 1], [hw, -hh, 0, 1], [-hw, -hh, 0, 1], [-hw, hh, 0, 1]], float)
    return (np.asarray(T_cam_obj, float) @ P.T).T[:, :3]


def _markers(MarkerArray, Marker, Point, header, obj: str, idx: int, T_cam_obj, face_size_m, intr, found: bool):
    def mk(ns, mid, kind, rgba, width=0.004):
        m = Marker(header=header, ns=ns, id=mid, type=kind, action=Marker.ADD if found or ns == "frustum" else Marker.DELETE)
        m.pose.orientation.w = 1.0
        m.scale.x = width
        m.color.r, m.color.g, m.color.b, m.color.a = rgba
        return m

    arr = MarkerArray()
    axes = mk(f"{obj}/axes", idx, Marker.LINE_LIST, (1.0, 1.0, 1.0, 1.0))
    outline = mk(f"{obj}/outline", idx, Marker.LINE_STRIP, (1.0, 0.8, 0.0, 1.0))
    if found:
        T = np.asarray(T_cam_obj, float)
        o = T[:3, 3]
        for k, col in enumerate(((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))):
            axes.points += [Point(x=float(o[0]), y=float(o[1]), z=float(o[2])), Point(**dict(zip("xyz", map(float, o + 0.05 * T[:3, k]))))]
            from std_msgs.msg import ColorRGBA

            axes.colors += [ColorRGBA(r=col[0], g=col[1], b=col[2], a=1.0)] * 2
        outline.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in outline_points(T, face_size_m)]
    arr.markers += [axes, outline]
    if idx == 0:
        fr = mk("frustum", 0, Marker.LINE_LIST, (0.6, 0.6, 0.6, 1.0), 0.002)
        fr.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in frustum_points(intr)]
        arr.markers.append(fr)
    return arr


def run_estimator_node(config: RosConfig, scenario=None, *, camera: str = "scene", objects: Sequence[str] = ("book",), max_sync_s: float = 0.02,
                       duration_s: float | None = None, say=None) -> int:
    """Run the node until SIGINT/SIGTERM (or ``duration_s`` of wall time); returns 0."""
    localhost_only()
    import rclpy
    from geometry_msgs.msg import Point, PoseStamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import CameraInfo, Image
    from std_msgs.msg import String
    from visualization_msgs.msg import Marker, MarkerArray

    from labarm import vision
    from labarm.cell.world import world_from_scenario
    from labarm.errors import InputError
    from labarm.robots import iiwa14
    from labarm.scenario import Scenario, default_scenario, load_scenario

    scn = default_scenario() if scenario is None else scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    world = world_from_scenario(scn, iiwa14("hand_e"))
    if camera not in scn.camera_names:
        raise InputError(f"--camera: unknown {camera!r}; the scenario {scn.name!r} has {list(scn.camera_names)}")
    specs = {}
    for o in objects:
        if o not in world.objects:
            raise InputError(f"--object: unknown {o!r}; the scenario {scn.name!r} has {sorted(world.objects)}")
        spec = world.object(o)
        if spec.perception is None:
            raise InputError(f"--object: {o!r} has no perception spec (it cannot be seen); objects with one: {sorted(k for k, v in world.objects.items() if v.perception is not None)}")
        specs[o] = spec.perception
    topics = config.camera(camera)

    with process_node("labarm_estimator") as node:
        log = node.get_logger()
        st = {"rgb": None, "depths": [], "info": None, "intr": None, "clock": None, "trackers": {}, "frames": 0, "refused": 0, "found": 0, "last_reason": "", "last_log": 0.0}
        status_pub = node.create_publisher(String, STATUS_TOPIC, qos("reliable", 20))
        marker_pub = node.create_publisher(MarkerArray, MARKER_TOPIC, qos("reliable", 5))
        pose_pubs = {o: node.create_publisher(PoseStamped, pose_topic(o), qos("reliable", 10)) for o in objects}

        def now_s() -> float:
            return st["clock"] if st["clock"] is not None else time.time()

        def refuse(t_frame: float, reason: str) -> None:
            st["refused"] += 1
            status_pub.publish(String(data=json.dumps({"t": t_frame, "camera": camera, "refused": reason, "frames": st["frames"], "refused_total": st["refused"]})))
            w = time.monotonic()
            if reason != st["last_reason"] or w - st["last_log"] > 2.0:  # the same reason at most every 2 s
                log.warning(f"frame at t = {t_frame:.3f} s refused: {reason}")
                st["last_reason"], st["last_log"] = reason, w

        def on_clock(msg) -> None:
            st["clock"] = convert.from_time(msg.clock)

        def on_info(msg) -> None:
            try:
                intr = convert.intrinsics_from_info(msg)
            except Exception as exc:  # noqa: BLE001 - a bad CameraInfo is logged, not fatal
                log.warning(f"CameraInfo ignored: {exc}")
                return
            if st["intr"] is None or (intr.fx, intr.fy, intr.cx, intr.cy, intr.width, intr.height) != (st["intr"].fx, st["intr"].fy, st["intr"].cx, st["intr"].cy, st["intr"].width, st["intr"].height):
                st["intr"] = intr
                st["trackers"] = {o: vision.PlanarTracker(vision.PlanarPoseEstimator(p.template, p.face_size_m, intr, name=o), filter=False) for o, p in specs.items()}

        def on_rgb(msg) -> None:
            t = convert.from_time(msg.header.stamp)
            why = frame_refusal(msg.encoding, msg.width, msg.height, t, now_s(), topics.max_age_s, st["intr"])
            if why:
                refuse(t, why)
                return
            st["rgb"] = msg  # the newest usable frame; an older one not processed yet is superseded

        def on_depth(msg) -> None:
            st["depths"] = [*st["depths"][-5:], (convert.from_time(msg.header.stamp), msg)]

        node.create_subscription(Clock, config.clock_topic, on_clock, qos("reliable", 10))
        node.create_subscription(CameraInfo, topics.info_topic, on_info, qos(topics.qos, 2))
        node.create_subscription(Image, topics.image_topic, on_rgb, qos(topics.qos, 2))
        node.create_subscription(Image, topics.depth_topic, on_depth, qos(topics.qos, 4))

        def process(msg) -> None:
            t = convert.from_time(msg.header.stamp)
            dmsg, why = nearest_depth(t, st["depths"], max_sync_s)
            if dmsg is None:
                refuse(t, why)
                return
            rgb, depth = convert.rgb_from_image(msg), convert.depth_from_image(dmsg)
            if depth.shape != rgb.shape[:2]:
                refuse(t, f"depth {depth.shape[1]}x{depth.shape[0]} is not aligned to the colour frame {rgb.shape[1]}x{rgb.shape[0]}")
                return
            st["frames"] += 1
            out = {}
            for i, (o, tracker) in enumerate(st["trackers"].items()):
                w0 = time.perf_counter()
                est = tracker.update(rgb, depth, t)
                vis_s = time.perf_counter() - w0
                ok = bool(est.found and est.T_cam_obj is not None and np.isfinite(est.T_cam_obj).all())
                out[o] = {"found": ok, "confidence": float(est.confidence) if ok else 0.0, "reason": est.reason, "vision_s": vis_s}
                if ok:
                    st["found"] += 1
                    ps = PoseStamped(header=msg.header, pose=convert.pose_msg(est.T_cam_obj))
                    pose_pubs[o].publish(ps)
                marker_pub.publish(_markers(MarkerArray, Marker, Point, msg.header, o, i, est.T_cam_obj if ok else None, specs[o].face_size_m, st["intr"], ok))
            status_pub.publish(String(data=json.dumps({"t": t, "camera": camera, "objects": out, "frames": st["frames"], "refused_total": st["refused"]})))

        if say:
            say(f"estimator node up: camera {camera!r} ({topics.image_topic}, {topics.depth_topic}), objects {list(objects)} → {[pose_topic(o) for o in objects]}")
        wall0 = time.monotonic()
        try:
            while rclpy.ok() and (duration_s is None or time.monotonic() - wall0 < duration_s):
                rclpy.spin_once(node, timeout_sec=0.02)
                msg = st["rgb"]
                if msg is None:
                    continue
                t = convert.from_time(msg.header.stamp)
                if not any(abs(td - t) <= max_sync_s for td, _ in st["depths"]) and now_s() - t < max_sync_s + 0.05:
                    continue  # its depth may still be on the way
                st["rgb"] = None
                try:
                    process(msg)
                except Exception as exc:  # noqa: BLE001 - one bad frame never kills the node
                    refuse(t, f"{type(exc).__name__}: {exc}")
        finally:
            if say:
                say(f"estimator node down: {st['frames']} frames, {st['found']} poses, {st['refused']} refused")
    return 0


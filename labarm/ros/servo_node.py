"""``labarm ros servo``: PBVS on a pose topic — labarm.control's servo, target filter and watchdog as a node.

Consumes ``geometry_msgs/PoseStamped`` of one object (``/labarm/<object>/pose`` from the
estimator node, in a camera's optical frame or in the base frame) and ``sensor_msgs/JointState``;
publishes position set-points (``std_msgs/Float64MultiArray`` or a one-point
``trajectory_msgs/JointTrajectory``, by configuration) that servo the tool to the object's
viewing pose (``T_obj_view`` of the scenario's world model, 15 cm face to face):
T_base_tcp* = T_base_obj · T_obj_view.

* One control cycle per joint state at least ``control_dt_s`` after the previous cycle (the
  robot's clock: the joint state's stamp); the set-point stream is
  :class:`labarm.control.PBVSServo`'s, so its finite differences at ``control_dt_s`` stay
  within the model's velocity, acceleration and jerk limits (× the servo's fractions).
* A pose in a camera frame (``frame_id`` of a configured camera) is carried to the base with
  the scenario's mount: T_base_cam (fixed) or fk(q at the pose's stamp) · T_flange_cam (wrist).
* **Stale pose** (none accepted for the watchdog's ``timeout_s``, 0.3 s): the watchdog holds —
  the servo brakes to rest within the limits — and says so; it re-acquires with its ramp.
* **Stale joint state** (none for ``stale_joint_state_s``, 0.1 s, MoveIt Servo's command
  timeout): the stream brakes to rest within the limits without waiting for the robot (the
  braking set-points need no measurement), then nothing more is sent (the controller holds the
  last set-point) until joint states return; both are said ("… holding", "… resuming").

Every state change is logged and published as ``std_msgs/String`` JSON on
``/labarm/servo/status`` (``state``, ``reason``, ``t``, ``commands``).
"""

from __future__ import annotations

import json
import time
from collections import deque

import numpy as np

from labarm.ros import convert, localhost_only
from labarm.ros.config import RosConfig
from labarm.ros.node import process_node, qos

__all__ = ["STATUS_TOPIC", "run_servo_node", "T_base_obj_from_pose"]

STATUS_TOPIC = "/labarm/servo/status"


def T_base_obj_from_pose(T_frame_obj, frame_id: str, base_frame: str, frames: dict, model, q_at) -> np.ndarray:
    """T_base_obj (4, 4) of a pose given in ``frame_id``: the base frame itself, or a camera's
    optical frame (``frames``: frame_id → CameraMount; ``q_at()`` the joints at the pose's stamp
    for a wrist camera). An unknown frame is an InputError naming the known ones."""
    from labarm.errors import InputError

    if frame_id == base_frame:
        return np.asarray(T_frame_obj, float)
    if frame_id not in frames:
        raise InputError(f"pose frame_id {frame_id!r} unknown; expected {base_frame!r} or a camera frame {sorted(frames)}")
    return frames[frame_id].T_base_cam(model, q_at()) @ np.asarray(T_frame_obj, float)


def run_servo_node(config: RosConfig, scenario=None, *, obj: str = "book", pose_topic: str | None = None, control_dt_s: float = 0.01, servo=None, watchdog=None,
                   horizon_s: float = 0.5, duration_s: float | None = None, say=None) -> int:
    """Run the node until SIGINT/SIGTERM (or ``duration_s`` of wall time); returns 0."""
    localhost_only()
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState as JointStateMsg
    from std_msgs.msg import Float64MultiArray, String
    from trajectory_msgs.msg import JointTrajectory

    from labarm.cell.world import world_from_scenario
    from labarm.control import TRACKING, PBVSServo, ServoConfig, TargetFilter, Watchdog, WatchdogConfig
    from labarm.errors import InputError
    from labarm.robots import iiwa14
    from labarm.ros.cell import mounts_from_scenario
    from labarm.ros.estimator_node import pose_topic as default_pose_topic
    from labarm.scenario import Scenario, default_scenario, load_scenario

    scn = default_scenario() if scenario is None else scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    model = iiwa14("hand_e")
    world = world_from_scenario(scn, model)
    if obj not in world.objects:
        raise InputError(f"--object: unknown {obj!r}; the scenario {scn.name!r} has {sorted(world.objects)}")
    spec = world.object(obj)
    if spec.T_obj_view is None:
        raise InputError(f"--object: {obj!r} has no viewing pose (no perception spec)")
    mounts = mounts_from_scenario(scn)
    frames = {config.camera(n).frame_id: m for n, m in mounts.items()}
    topic = pose_topic or default_pose_topic(obj)
    servo_cfg, wd_cfg = servo or ServoConfig(), watchdog or WatchdogConfig()
    pbvs = PBVSServo(model, spec.T_obj_view, servo_cfg)
    names = list(config.joint_names)

    with process_node("labarm_servo") as node:
        log = node.get_logger()
        cmd_pub = node.create_publisher(Float64MultiArray if config.command_mode == "position" else JointTrajectory, config.command_topic, qos(config.command_qos, 10))
        status_pub = node.create_publisher(String, STATUS_TOPIC, qos("reliable", 20))
        s = {"js": None, "js_wall": 0.0, "seq": 0, "done": 0, "q_cmd": None, "t_cycle": -np.inf, "hist": deque(maxlen=300), "wd": Watchdog(wd_cfg), "filt": TargetFilter(),
             "n_wd": 0, "stale": False, "lost": False, "commands": 0, "state": "waiting", "poses": 0, "refused": 0}

        def tell(state: str, reason: str, t: float, level: str = "info") -> None:
            s["state"] = state
            status_pub.publish(String(data=json.dumps({"t": t, "state": state, "reason": reason, "commands": s["commands"], "poses": s["poses"]})))
            text = f"{state}: {reason}"
            if level == "error":  # one call site per severity (rclpy refuses to change it at one site)
                log.error(text)
            elif level == "warning":
                log.warning(text)
            else:
                log.info(text)
            if say:
                say(f"t = {t:.2f} s {state}: {reason}")

        def on_js(msg) -> None:
            try:
                q, qd, t = convert.joint_state_arrays(msg, names)
            except Exception:  # noqa: BLE001 - another robot's joint states
                return
            s["js"], s["js_wall"] = (q, qd, t), time.monotonic()
            s["seq"] += 1
            s["hist"].append((t, q))

        def q_at(t: float) -> np.ndarray:
            h = s["hist"]
            return min(h, key=lambda x: abs(x[0] - t))[1]

        def on_pose(msg) -> None:
            if s["js"] is None:
                return
            t_cap, t_now = convert.from_time(msg.header.stamp), s["js"][2]
            try:
                T = T_base_obj_from_pose(convert.T_from_pose(msg.pose), msg.header.frame_id, config.base_frame, frames, model, lambda: q_at(t_cap))
                accepted = s["filt"].update(T, t_cap, t_now=t_now)
            except Exception as exc:  # noqa: BLE001 - a bad pose is refused, not fatal
                s["refused"] += 1
                log.warning(f"pose refused: {exc}")
                accepted = False
            s["poses"] += 1
            s["wd"].on_pose(t_cap, bool(accepted))

        def send(q) -> None:
            if config.command_mode == "position":
                cmd_pub.publish(convert.position_command(q))
            else:
                cmd_pub.publish(convert.trajectory_command(names, q, pbvs.qd_prev, control_dt_s))
            s["commands"] += 1

        node.create_subscription(JointStateMsg, config.joint_state_topic, on_js, qos(config.joint_state_qos, 10))
        node.create_subscription(PoseStamped, topic, on_pose, qos("reliable", 10))
        if say:
            say(f"servo node up: {obj!r} from {topic}, joint states {config.joint_state_topic}, commands {config.command_topic} ({config.command_mode}), dt {control_dt_s:g} s")
        wall0 = time.monotonic()
        try:
            while rclpy.ok() and (duration_s is None or time.monotonic() - wall0 < duration_s):
                rclpy.spin_once(node, timeout_sec=0.002)
                if s["js"] is None:
                    continue
                q, _, t = s["js"]
                if s["q_cmd"] is None:  # the stream starts at rest at the measured joints
                    s["q_cmd"] = q.copy()
                    pbvs.reset(q_rest=q)
                    tell("searching", f"joint states on {config.joint_state_topic}: waiting for poses on {topic}", t)
                age = time.monotonic() - s["js_wall"]
                if age > config.stale_joint_state_s:
                    if not s["stale"]:
                        s["stale"] = True
                        tell("holding", f"no fresh joint state on {config.joint_state_topic} for {age:.2f} s (limit {config.stale_joint_state_s:g} s): braking to rest, holding", t, "warning")
                    if age > config.lost_joint_state_s and not s["lost"]:
                        s["lost"] = True
                        tell("holding", f"robot lost: no joint state on {config.joint_state_topic} for {config.lost_joint_state_s:g} s; waiting for it", t, "error")
                    at_rest = np.abs(pbvs.qd_prev).max() < 1e-9 and np.abs(pbvs.qdd_prev).max() < 1e-7
                    if not at_rest and time.monotonic() - s.get("brake_wall", 0.0) >= control_dt_s:  # brake open-loop at the control period
                        s["brake_wall"] = time.monotonic()
                        step = pbvs.brake(s["q_cmd"], control_dt_s)
                        s["q_cmd"] = step.q_next
                        send(step.q_next)
                    continue
                if s["stale"]:
                    s["stale"] = s["lost"] = False  # the stream is at rest; the watchdog and the target's track go on
                    tell(s["wd"].state, "fresh joint state again: resuming", t)
                if s["seq"] == s["done"] or t < s["t_cycle"] + control_dt_s - 1e-6:
                    continue
                s["done"], s["t_cycle"] = s["seq"], t
                wd, filt = s["wd"], s["filt"]
                weight = wd.tick(t)
                for tt, state, why in wd.transitions[s["n_wd"]:]:
                    tell(state, f"pose: {why}", tt, "warning" if state != TRACKING else "info")
                s["n_wd"] = len(wd.transitions)
                try:
                    if wd.state == TRACKING and filt.initialized:
                        T_pred, tw = filt.predict(t + control_dt_s, horizon_s)
                        step = pbvs.step(s["q_cmd"], T_pred, tw, control_dt_s, weight)
                    else:
                        step = pbvs.brake(s["q_cmd"], control_dt_s)
                except Exception as exc:  # noqa: BLE001 - a failing step brakes
                    log.warning(f"servo step failed ({type(exc).__name__}: {exc}): braking")
                    step = pbvs.brake(s["q_cmd"], control_dt_s)
                s["q_cmd"] = step.q_next
                send(step.q_next)
        finally:
            if say:
                say(f"servo node down: {s['commands']} commands, {s['poses']} poses ({s['refused']} refused)")
    return 0

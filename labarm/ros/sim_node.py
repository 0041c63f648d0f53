"""``labarm ros sim``: LabSim behind the topics of a real cell, paced by the wall clock.

Publishes ``/clock`` and ``sensor_msgs/JointState`` every control period (the 7 arm joints and
the gripper joint, whose position × ``width_per_position`` is the opening), colour + aligned depth
``sensor_msgs/Image`` and ``CameraInfo`` per camera at ``fps``; listens to the position
commands (``Float64MultiArray``, whose finite differences give the velocity reference, as a
joint position controller derives it; or ``JointTrajectory`` with its velocities, as configured) and the gripper width
(``std_msgs/Float64``). Without a new command the last set-point is held (ros2_control's forward
controller). ``lockstep``: physics advances one control period per command received (the
joint state, ``/clock`` and the last frames are re-sent meanwhile), so a client that cannot
keep the control rate on a loaded machine still sees the timing of a real-time one (the
figures then measure the algorithms over ROS 2, not the machine's load). Simulation only (:mod:`labarm.ros.truth`): ground truth on ``/labarm_sim/truth``
every step and the scene's hand on ``/labarm_sim/object_motion`` (a task's ``motion``), so a
task on a RosCell is verified like on a SimCell. Test hooks: ``/labarm_sim/pause_joint_states``
(``std_srvs/SetBool``: stop publishing joint states while physics runs on, a driver hiccup);
``truth`` writes ground truth (t, q, T_base_tcp, objects) as JSON lines every 0.05 s.
"""

from __future__ import annotations

import json
import time

import numpy as np

from labarm.ros import convert, localhost_only
from labarm.ros.config import RosConfig
from labarm.ros.node import process_node, qos

__all__ = ["run_sim_node"]


def run_sim_node(config: RosConfig, scenario=None, *, quick: bool = False, rate: float = 1.0, fps: float = 15.0, color_encoding: str = "rgb8",
                 depth_encoding: str = "16UC1", truth_path=None, duration_s: float | None = None, lockstep: bool = False, say=None) -> int:
    localhost_only()
    import rclpy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import CameraInfo, Image, JointState
    from std_msgs.msg import Float64, Float64MultiArray, String
    from std_srvs.srv import SetBool
    from trajectory_msgs.msg import JointTrajectory

    from labarm import lie
    from labarm.cell.sim import SimTruth, scaled_scenario
    from labarm.ros.truth import MOTION_TOPIC, TRUTH_TOPIC, motion_from_dict, truth_record
    from labarm.scenario import Scenario, default_scenario, load_scenario
    from labarm.sim import LabSim

    scn = default_scenario() if scenario is None else scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    scn = scaled_scenario(scn, 0.5 if quick else 1.0)
    sim = LabSim(scn)
    sim_truth = SimTruth(sim)
    motions: dict[str, str] = {}
    n = sim.robot.dof
    dt = 0.01
    state = {"q": np.array(sim.q, float), "qd": None, "qd_until": -1.0, "width": float(sim.gripper_width_m), "pause": False, "commands": 0}

    with process_node("labarm_sim") as node:
        names = list(config.joint_names)

        def on_command(msg) -> None:
            try:
                q, qd, dur = convert.positions_from_command(msg, names)
            except Exception as exc:  # noqa: BLE001 - a bad message is logged, not fatal
                node.get_logger().warning(f"command ignored: {exc}")
                return
            t_now, q_prev, t_prev = sim.time_s, state["q"], state.get("t_cmd", -1.0)
            state["q"], state["commands"], state["t_cmd"] = q, state["commands"] + 1, t_now
            if qd is not None and dur is not None:  # a trajectory point: its velocity until it is due
                state["qd"], state["qd_until"] = qd, t_now + dur
            elif 0.0 <= t_now - t_prev <= 5 * dt:
                # a forward position controller's stream: the velocity reference is the set-points'
                # finite difference over the control period (one period per command in lockstep)
                state["qd"], state["qd_until"] = (q - q_prev) / max(t_now - t_prev, dt), t_now + 1.5 * dt
            else:
                state["qd"], state["qd_until"] = None, -1.0

        def on_gripper(msg) -> None:
            state["width"] = float(msg.data)

        def on_motion(msg) -> None:
            try:
                d = json.loads(msg.data)
                name, motion = d["object"], motion_from_dict(d.get("motion"))
                if name not in sim.object_names:
                    raise ValueError(f"unknown object {name!r}; known: {list(sim.object_names)}")
                if motion is None:
                    sim.release_object(name)
                    motions.pop(name, None)
                else:
                    sim.set_motion(name, motion)
                    motions[name] = type(motion).__name__
            except Exception as exc:  # noqa: BLE001 - a bad stage direction is logged, not fatal
                node.get_logger().warning(f"object motion ignored: {exc}")

        def on_pause(req, resp):
            state["pause"] = bool(req.data)
            resp.success, resp.message = True, f"joint states {'paused' if req.data else 'resumed'} at t = {sim.time_s:.3f} s"
            return resp

        node.create_subscription(Float64MultiArray if config.command_mode == "position" else JointTrajectory, config.command_topic, on_command, qos(config.command_qos, 10))
        node.create_subscription(Float64, config.gripper_command_topic, on_gripper, qos("reliable", 10))
        node.create_service(SetBool, "/labarm_sim/pause_joint_states", on_pause)
        node.create_subscription(String, config.sim_motion_topic or MOTION_TOPIC, on_motion, qos("reliable", 10))
        truth_pub = node.create_publisher(String, config.sim_truth_topic or TRUTH_TOPIC, qos("reliable", 20))
        js_pub = node.create_publisher(JointState, config.joint_state_topic, qos("reliable", 10))
        clock_pub = node.create_publisher(Clock, config.clock_topic, qos("reliable", 10))
        cams = []
        for spec in scn.cameras:
            t = config.camera(spec.name)
            latched = qos("reliable", 1)
            cams.append((spec.name, t, node.create_publisher(Image, t.image_topic, qos("reliable", 2)), node.create_publisher(Image, t.depth_topic, qos("reliable", 2)),
                         node.create_publisher(CameraInfo, t.info_topic, latched), sim.intrinsics(spec.name)))
        T_base_world = lie.inverse(np.asarray(sim.T_world_base, float))
        truth = open(truth_path, "w") if truth_path else None  # noqa: SIM115 - closed in finally
        grip_names = [*names, config.gripper_joint]
        wall0, next_frame, next_truth, frames = time.monotonic(), 0.0, 0.0, 0
        if say:
            say(f"sim node up: {len(names)} joints on {config.joint_state_topic}, commands on {config.command_topic} ({config.command_mode}), cameras {[c[0] for c in cams]}, {'lockstep (one control period per command)' if lockstep else f'rate {rate:g}x'}")
        def publish_state(t: float) -> None:
            clock_pub.publish(Clock(clock=convert.to_time(t)))
            rec = truth_record(sim, sim_truth, t, motions)
            rec["frames_t"] = state.get("frames_t")  # the newest frames sent: a RosCell waits for them (they may be larger than this message and late)
            truth_pub.publish(String(data=json.dumps(rec)))
            if not state["pause"]:
                pos = [*sim.q, sim.gripper_width_m / config.gripper_width_per_position]
                js_pub.publish(convert.joint_state_msg(grip_names, pos, [*sim.qd, 0.0], t))

        last_frames: list = []

        def publish_frames(t: float) -> None:
            state["frames_t"] = t
            last_frames.clear()
            for name, tp, pub_rgb, pub_depth, pub_info, intr in cams:
                rgb, depth = sim.render(name)
                msgs = (convert.image_from_rgb(rgb, t, tp.frame_id, color_encoding), convert.image_from_depth(depth, t, tp.frame_id, depth_encoding), convert.camera_info_msg(intr, t, tp.frame_id))
                last_frames.append(((pub_rgb, pub_depth, pub_info), msgs))
                for pub, m in zip((pub_rgb, pub_depth, pub_info), msgs):
                    pub.publish(m)

        try:
            if lockstep:  # the state at t = 0 before the first command
                publish_state(sim.time_s)
                publish_frames(sim.time_s)
                next_frame = 1.0 / fps
            stepped = 0
            while rclpy.ok():
                t = sim.time_s
                if duration_s is not None and t >= duration_s:
                    break
                if lockstep:  # one control period per command; meanwhile the same state again every 10 ms (wall), the frames every 0.2 s
                    w_last, w_frames = time.monotonic(), time.monotonic()
                    while rclpy.ok() and state["commands"] <= stepped:
                        rclpy.spin_once(node, timeout_sec=0.01)
                        if state["commands"] > stepped:
                            break
                        if time.monotonic() - w_last >= 0.01:
                            w_last = time.monotonic()
                            publish_state(t)
                        if time.monotonic() - w_frames >= 0.2:
                            w_frames = time.monotonic()
                            for pubs, msgs in last_frames:
                                for pub, m in zip(pubs, msgs):
                                    pub.publish(m)
                    stepped = state["commands"]
                qd = state["qd"] if state["qd"] is not None and t < state["qd_until"] else np.zeros(n)
                sim.step(state["q"], qd_cmd=qd, gripper_width_m=state["width"], duration_s=dt)
                t = sim.time_s
                if t + 1e-9 >= next_frame:  # the frames of t before the joint state of t: a client that got the state finds the frame of that instant
                    next_frame += 1.0 / fps
                    publish_frames(t)
                    frames += 1
                publish_state(t)
                if truth is not None and t + 1e-9 >= next_truth:
                    next_truth += 0.05
                    objs = {o: (T_base_world @ sim.T_world_obj(o)).tolist() for o in sim.object_names}
                    truth.write(json.dumps({"t": t, "q": list(map(float, sim.q)), "T_base_tcp": (T_base_world @ sim.T_world_tcp()).tolist(), "objects": objs,
                                            "commands": state["commands"], "paused": state["pause"]}) + "\n")
                    truth.flush()
                if lockstep:
                    rclpy.spin_once(node, timeout_sec=0.0)
                    continue
                wait = wall0 + t / rate - time.monotonic()
                rclpy.spin_once(node, timeout_sec=max(0.0, wait))
                while wall0 + t / rate - time.monotonic() > 0:
                    rclpy.spin_once(node, timeout_sec=max(0.0, wall0 + t / rate - time.monotonic()))
        finally:
            if truth is not None:
                truth.close()
    return 0

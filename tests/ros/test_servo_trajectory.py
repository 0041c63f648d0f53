"""The servo node in trajectory-controller mode, as real processes beside the sim node.

A cell whose arm takes ``trajectory_msgs/JointTrajectory`` (ros2_control's
joint_trajectory_controller) instead of a forward position controller: the same YAML
``command.mode: trajectory`` configures the sim node and the servo node. The servo must bring
the tool to a target pose, each command one point due one control period after it is received,
its positions a stream within the model's limits and its velocities those of that stream.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from .conftest import SimProcess, wait_until
from .test_nodes import Node

DT_S = 0.01  # the servo's control period (labarm ros servo --dt)


class TrajectoryListener:
    """The test's node: every JointTrajectory command and the sim node's ground truth."""

    def __init__(self, topic: str) -> None:
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from trajectory_msgs.msg import JointTrajectory

        from labarm.ros.node import BackgroundNode, qos
        from labarm.ros.truth import TRUTH_TOPIC

        self.bg = BackgroundNode("labarm_test_trajectory_listener")
        self.lock = threading.Lock()
        self.points: list[tuple[list[str], np.ndarray, np.ndarray, float]] = []
        self.js = None
        self.truth = None
        n = self.bg.node
        n.create_subscription(JointTrajectory, topic, self._on_cmd, qos("reliable", 1000))
        n.create_subscription(JointState, "/joint_states", lambda m: setattr(self, "js", m), qos("sensor_data", 10))
        n.create_subscription(String, TRUTH_TOPIC, lambda m: setattr(self, "truth", m.data), qos("reliable", 5))

    def _on_cmd(self, m) -> None:
        p = m.points[-1]
        row = (list(m.joint_names), np.array(p.positions, float), np.array(p.velocities, float), p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec, len(m.points))
        with self.lock:
            self.points.append(row)

    def tcp(self) -> np.ndarray:
        import json

        return np.array(json.loads(self.truth)["T_base_tcp"], float)


@pytest.fixture(scope="module")
def trajectory_stack(tmp_path_factory):
    from labarm.ros.config import COMMAND_TOPICS

    tmp = tmp_path_factory.mktemp("trajectory")
    cfg = tmp / "cell.yaml"
    cfg.write_text("command:\n  mode: trajectory\n")
    sim = SimProcess(tmp, "--config", str(cfg))
    servo = None
    listener = None
    try:
        listener = TrajectoryListener(COMMAND_TOPICS["trajectory"])
        wait_until(lambda: listener.js is not None and listener.truth is not None, 60, "the sim node's joint states and ground truth")
        servo = Node(tmp, "servo", "--config", str(cfg), "--object", "book", "--dt", str(DT_S))
        yield servo, listener
    finally:
        if listener is not None:
            listener.bg.close()
        if servo is not None:
            servo.close()
        sim.close()


def test_servo_in_trajectory_mode_reaches_the_target_with_a_consistent_point_stream(trajectory_stack):
    from geometry_msgs.msg import PoseStamped

    from labarm import lie, metrics
    from labarm.cell.world import world_from_scenario
    from labarm.robots import iiwa14
    from labarm.ros.config import DEFAULT_JOINTS
    from labarm.ros.convert import from_time, pose_msg, to_time
    from labarm.ros.node import qos
    from labarm.scenario import default_scenario

    servo, ls = trajectory_stack
    model = iiwa14("hand_e")
    T_view = world_from_scenario(default_scenario(), model).object("book").T_obj_view
    T_goal = ls.tcp()
    T_goal[:3, 3] += (-0.03, 0.05, 0.02)
    T_target = T_goal @ lie.inverse(T_view)  # an "object" whose viewing pose is the goal
    pub = ls.bg.node.create_publisher(PoseStamped, "/labarm/book/pose", qos("reliable", 10))
    run = {"on": True}

    def send() -> None:
        while run["on"]:
            m = PoseStamped(pose=pose_msg(T_target))
            m.header.frame_id = "base_link"
            m.header.stamp = to_time(from_time(ls.js.header.stamp))
            pub.publish(m)
            time.sleep(1 / 15)

    th = threading.Thread(target=send, daemon=True)
    th.start()
    try:
        wait_until(lambda: np.linalg.norm(ls.tcp()[:3, 3] - T_goal[:3, 3]) < 0.002, 60, f"the tool at the goal (servo log: {servo.text()[-800:]})")
    finally:
        run["on"] = False
        th.join(timeout=2)
    assert "(trajectory)" in servo.text()  # the node says which controller it commands
    with ls.lock:
        rows = list(ls.points)
    assert len(rows) > 100, len(rows)
    names, q, qd, due, npts = zip(*rows, strict=True)
    assert all(n == list(DEFAULT_JOINTS) for n in names)
    assert set(npts) == {1}
    assert np.allclose(due, DT_S, atol=1e-9)  # each point due one control period after receipt
    q, qd = np.array(q), np.array(qd)
    lim = metrics.command_limits(np.arange(len(q)) * DT_S, q, model.q_lower, model.q_upper, model.qd_max, model.qdd_max, model.qddd_max)
    assert lim["ok"], lim
    assert lim["max_velocity_fraction"] > 0.01  # it moved
    # a point's velocity is the stream's: the backward difference of its positions over the period
    # (measured: 0.0 over 169 points, peak 0.18 rad/s; asserted: 1e-6 of the peak — a velocity one
    # period late would be off by qdd·dt)
    fd = np.diff(q, axis=0) / DT_S
    err = np.abs(qd[1:] - fd)
    assert err.max() < 1e-6 * max(1.0, np.abs(fd).max()), err.max()

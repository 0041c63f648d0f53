"""One rclpy context + node spun in a background thread: the plumbing of RosCell and the tests."""

from __future__ import annotations

import atexit
import threading

from labarm.ros import localhost_only

__all__ = ["BackgroundNode", "qos"]


def qos(name: str, depth: int = 10):
    """A QoS profile by its config name: ``sensor_data`` (best effort: matches reliable and
    best-effort publishers), ``reliable`` (what ros2_control's command subscribers need),
    ``system_default``."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data, qos_profile_system_default

    if name == "sensor_data":
        return QoSProfile(depth=max(depth, 1), reliability=qos_profile_sensor_data.reliability, durability=qos_profile_sensor_data.durability, history=qos_profile_sensor_data.history)
    if name == "reliable":
        return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
    return qos_profile_system_default


class BackgroundNode:
    """``rclpy`` in its own Context, a node named ``name``, an executor thread; ``close()`` ends all."""

    def __init__(self, name: str) -> None:
        localhost_only()
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name=f"{name}-spin", daemon=True)
        self._thread.start()
        atexit.register(self.close)  # a spinning executor thread at interpreter exit aborts the process

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        try:
            while self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except (ExternalShutdownException, RuntimeError):
            pass

    def close(self) -> None:
        atexit.unregister(self.close)
        if self.context.ok():
            self.context.try_shutdown()
        self._thread.join(timeout=2.0)
        try:
            self.node.destroy_node()
        except Exception:  # noqa: BLE001 - already gone with its context
            pass

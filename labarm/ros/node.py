"""One rclpy context + node spun in a background thread: the plumbing of RosCell and the tests."""

from __future__ import annotations

import atexit
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from labarm.ros import localhost_only

__all__ = ["BackgroundNode", "process_node", "qos"]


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


def _sigterm(*_) -> None:
    raise KeyboardInterrupt("SIGTERM")


@contextmanager
def process_node(name: str) -> Iterator:
    """The node of a ``labarm ros <node>`` process: loopback only, rclpy initialised without its
    signal handlers, SIGTERM ending the node like Ctrl-C (a KeyboardInterrupt the ``with`` block
    ends on, quietly); on the way out the SIGTERM handler is restored, the node destroyed and
    rclpy shut down. The block's own ``finally`` (its "node down" line) runs before that."""
    localhost_only()
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    previous = signal.signal(signal.SIGTERM, _sigterm)
    node = None
    try:
        node = rclpy.create_node(name)
        yield node
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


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

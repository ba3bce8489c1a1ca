"""An in-test rclpy node that publishes inputs and collects what the graph publishes."""

from __future__ import annotations

import time
from collections import defaultdict
from typing import Any

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy

from dsposer_ros.ros.conversions import to_stamp

RELIABLE = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)


class Probe:
    def __init__(self, context: Any, name: str = "probe") -> None:
        self.node = rclpy.create_node(name, context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.pubs: dict[str, Any] = {}
        self.received: dict[str, list[Any]] = defaultdict(list)
        self.collected: list[str] = []
        self.wanted: set[str] = set()

    def publisher(self, msg_type: Any, topic: str) -> Any:
        self.pubs[topic] = self.node.create_publisher(msg_type, topic, RELIABLE)
        return self.pubs[topic]

    def collect(self, msg_type: Any, topic: str, wait: bool = True) -> list[Any]:
        """Subscribe and keep what arrives; `wait`: wait_for_subscribers also waits for it."""
        self.collected.append(topic)
        if wait:
            self.wanted.add(topic)
        self.node.create_subscription(
            msg_type, topic, lambda m, t=topic: self.received[t].append(m), RELIABLE
        )
        return self.received[topic]

    def spin_until(self, predicate: Any, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return bool(predicate())

    def spin_for(self, seconds: float) -> None:
        self.spin_until(lambda: False, seconds)

    def wait_for_subscribers(self, timeout_s: float = 20.0) -> bool:
        """Until the graph subscribes to every input and publishes every collected topic
        (volatile topics lose what is sent before both ends have matched)."""
        ok = self.spin_until(
            lambda: all(p.get_subscription_count() > 0 for p in self.pubs.values())
            and all(self.node.count_publishers(t) > 0 for t in self.collected if t in self.wanted),
            timeout_s,
        )
        self.spin_for(0.3)  # matching completes on both sides a moment apart
        return ok

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


def stamped(msg: Any, ns: int, frame_id: str = "world") -> Any:
    msg.header.stamp = to_stamp(ns)
    msg.header.frame_id = frame_id
    return msg


def diagnostics_of(messages: list[Any], name: str) -> list[Any]:
    """Every DiagnosticStatus of the named node, oldest first."""
    return [s for m in messages for s in m.status if s.name == name]


def level(status: Any) -> int:
    return status.level[0] if isinstance(status.level, bytes) else int(status.level)


def values(status: Any) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}

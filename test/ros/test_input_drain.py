"""A drained input is emptied each time the executor hands over one of its messages, so a fast
head stream is not taken at the rate of a slow callback beside it (rclpy takes one message per
reader per wait); and the time messages waited in a reader shows on /diagnostics."""

from __future__ import annotations

import time

import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import String

from dsposer_ros.ros.diagnostics import DiagnosticsReporter
from dsposer_ros.ros.inputs import subscribe_input
from dsposer_ros.ros.qos import chain_qos, sensor_qos


@pytest.mark.parametrize("drain", [True, False])
def test_queued_head_poses_are_taken_together_behind_a_slow_input(rclpy_context, drain) -> None:
    import rclpy

    node = rclpy.create_node("drain_under_test", context=rclpy_context)
    sender = rclpy.create_node("drain_sender", context=rclpy_context)
    diagnostics = DiagnosticsReporter(node)
    order: list[str] = []
    after: list[int] = []
    keep = [
        subscribe_input(node, PoseStamped, "/hmd/pose", lambda m: order.append("head"),
                        sensor_qos(100), diagnostics, sensor=True, drain=drain,
                        after=lambda: after.append(len(order))),
        subscribe_input(node, String, "/slow", lambda m: order.append("slow"), chain_qos(10),
                        diagnostics),
    ]  # fmt: skip
    heads = sender.create_publisher(PoseStamped, "/hmd/pose", 100)
    slow = sender.create_publisher(String, "/slow", 10)
    deadline = time.monotonic() + 10
    while (heads.get_subscription_count() < 1 or slow.get_subscription_count() < 1) and (
        time.monotonic() < deadline
    ):
        time.sleep(0.05)
    # Everything is queued before the node spins: as when it was busy in an inference.
    for _ in range(3):
        slow.publish(String(data="window"))
    for i in range(30):
        msg = PoseStamped()
        msg.header.stamp.nanosec = i
        heads.publish(msg)
    time.sleep(1.0)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    deadline = time.monotonic() + 10
    while len(order) < 33 and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.1)
    executor.shutdown()
    assert order.count("head") == 30 and order.count("slow") == 3, order
    second_slow = [i for i, what in enumerate(order) if what == "slow"][1]
    heads_before = order[:second_slow].count("head")
    if drain:
        assert heads_before == 30, order  # the whole queue in the first turn
        assert after[0] == order.index("head") + 30  # `after` once the queue was handled
    else:
        assert heads_before <= 2, order  # one per turn: the queue waits behind each window
    reader = dict((kv.key, kv.value) for kv in diagnostics.status().values)
    assert reader["reader delay (ms) /hmd/pose"].startswith("p50 ")
    assert float(reader["reader delay (ms) /hmd/pose"].split()[1]) > 500  # queued for ~1 s
    del keep
    sender.destroy_node()
    node.destroy_node()

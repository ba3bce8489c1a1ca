"""The live imputation node, in this process so that the test decides when it runs: input that
waited in its readers while it was busy yields one window, the newest, not one per frame."""

from __future__ import annotations

import time

from dsposer_msgs.msg import HandObservations, ImputedHandTrajectory
from geometry_msgs.msg import PoseStamped
from helpers.imputation_inputs import BASE_NS, PERIOD_NS, hands_msg, head_msg
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from dsposer_ros.nodes.imputation import ImputationNode
from dsposer_ros.resources import find_resource


def test_frames_that_waited_in_the_readers_get_one_window(rclpy_context) -> None:
    import rclpy

    params = {"model_dir": str(find_resource("models/hand_imputer")), "stride": 1,
              "min_frames": 1, "retry_configure_s": 0.5,
              # merging on, catch-up itself never (so only the waiting input can leave a window out)
              "catch_up_lag_s": 1000.0}  # fmt: skip
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    node = ImputationNode(context=rclpy_context, parameter_overrides=overrides)
    probe = rclpy.create_node("merge_probe", context=rclpy_context)
    heads = probe.create_publisher(PoseStamped, "/hmd/pose", 100)
    hands = probe.create_publisher(HandObservations, "/hands/observations", 50)
    ends: list[int] = []
    probe.create_subscription(
        ImputedHandTrajectory, "/hands/imputed",
        lambda m: ends.append((m.stamps[-1].sec * 10**9 + m.stamps[-1].nanosec - BASE_NS)
                              // PERIOD_NS), 50,
    )  # fmt: skip
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    executor.add_node(probe)

    def spin_until(done, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not done() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        return done()

    def send(i: int) -> None:
        heads.publish(head_msg(i))
        hands.publish(hands_msg(i, (i % 10 < 3, i % 7 == 0)))

    try:
        assert spin_until(lambda: node.imputer is not None and heads.get_subscription_count() > 0
                          and hands.get_subscription_count() > 0, 30)  # fmt: skip
        for i in range(10):  # the node keeps up: a window for every frame
            send(i)
            assert spin_until(lambda i=i: i in ends, 10), ends
        assert ends == list(range(10))
        for i in range(10, 25):  # sent while the node does not run (busy in an inference)
            send(i)
        time.sleep(0.5)  # all of it in the readers
        assert spin_until(lambda: 24 in ends, 10), ends
        spin_until(lambda: False, 0.3)
        assert ends[10:] == [24], ends  # frames 10-23 are in frame 24's window
        skipped = node.diagnostics.skips["window superseded by frames that were waiting"]
        assert skipped == 14
        stamps = node.sliding.arrays()[0]
        assert list((stamps - BASE_NS) // PERIOD_NS) == list(range(25))
    finally:
        executor.shutdown()
        probe.destroy_node()
        node.destroy_node()

"""`dsposer check-input`: listen to a headset stream for a while and say what it looks like.

Subscribes best effort (which matches reliable and best-effort publishers alike) to a head
PoseStamped topic and, optionally, a HandObservations topic or one PoseStamped topic per hand;
the analysis is signals/input_check.py. Exit status 0: the declared convention fits; 1: it does
not (the report says which one would); 2: too little arrived to tell.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import rclpy
from dsposer_msgs.msg import HandObservations
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor

from dsposer_ros.ros.conversions import stamp_ns
from dsposer_ros.ros.qos import sensor_qos
from dsposer_ros.signals.conventions import CONVENTIONS
from dsposer_ros.signals.input_check import StreamSamples, check


class _Listener:
    def __init__(self, node: rclpy.node.Node, args: argparse.Namespace) -> None:
        self.head: list[list[float]] = []
        self.hands: dict[int, tuple[list[list[float]], list[bool]]] = {}
        node.create_subscription(PoseStamped, args.topic, self._on_head, sensor_qos())
        if args.hands_topic:
            node.create_subscription(
                HandObservations, args.hands_topic, self._on_observations, sensor_qos()
            )
        for side, topic in enumerate((args.left, args.right)):
            if topic:
                node.create_subscription(
                    PoseStamped, topic, lambda m, s=side: self._on_hand(s, m), sensor_qos()
                )

    def _on_head(self, msg: PoseStamped) -> None:
        p, o = msg.pose.position, msg.pose.orientation
        self.head.append([stamp_ns(msg.header.stamp) * 1e-9, p.x, p.y, p.z, o.x, o.y, o.z, o.w])

    def _slot(self, stamp: int) -> tuple[list[list[float]], list[bool]]:
        return self.hands.setdefault(stamp, ([[0.0] * 3, [0.0] * 3], [False, False]))

    def _on_observations(self, msg: HandObservations) -> None:
        pos, vis = self._slot(stamp_ns(msg.header.stamp))
        for side, hand in enumerate((msg.left, msg.right)):
            if hand.visible:
                p = hand.wrist_pose.position
                pos[side], vis[side] = [p.x, p.y, p.z], True

    def _on_hand(self, side: int, msg: PoseStamped) -> None:
        pos, vis = self._slot(stamp_ns(msg.header.stamp))
        p = msg.pose.position
        pos[side], vis[side] = [p.x, p.y, p.z], True

    def samples(self) -> StreamSamples:
        h = np.asarray(self.head, dtype=np.float64).reshape(-1, 8)
        order = np.argsort(h[:, 0], kind="stable")
        stamps = sorted(self.hands)
        return StreamSamples(
            h[order, 0], h[order, 1:4], h[order, 4:8],
            np.array(stamps, dtype=np.float64) * 1e-9,
            np.array([self.hands[s][0] for s in stamps]).reshape(-1, 2, 3),
            np.array([self.hands[s][1] for s in stamps], dtype=bool).reshape(-1, 2),
        )  # fmt: skip


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="dsposer check-input", description="What a headset stream looks like (rates, up "
        "axis, head height, hands) and whether its convention is the declared one.",
    )  # fmt: skip
    p.add_argument("--topic", default="/hmd/pose", help="head pose (PoseStamped)")
    p.add_argument("--hands-topic", default="", help="hands (dsposer_msgs/HandObservations)")
    p.add_argument("--left", default="", help="left hand pose (PoseStamped)")
    p.add_argument("--right", default="", help="right hand pose (PoseStamped)")
    p.add_argument("--convention", default="rep103", choices=CONVENTIONS,
                   help="the convention the stream is declared in")  # fmt: skip
    p.add_argument("--seconds", type=float, default=10.0, help="how long to listen")
    return p


def main(argv: list[str] | None = None) -> int:
    from dsposer_ros.dds import apply_dds_environment

    args = build_parser().parse_args(argv)
    apply_dds_environment()
    rclpy.init()
    try:
        node = rclpy.create_node("dsposer_check_input")
        listener = _Listener(node, args)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        print(f"listening to {args.topic} for {args.seconds:.0f} s ...", flush=True)
        deadline = time.monotonic() + args.seconds
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        report = check(listener.samples(), args.convention)
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
    print("\n".join(report.lines()))
    if not report.scores:
        return 2
    return 0 if report.ok else 1

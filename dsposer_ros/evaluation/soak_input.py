"""The soak's input: a bundled bag's frames played in a loop as a live headset, faults mixed in.

`load_frames` takes the bag's head poses at the head rate (bench_graph's resampling) with the
ground-truth hands of the nearest head pose; `HeadsetInput` publishes frame k on /hmd/pose and
(where it has hands) /ground_truth/hands stamped `base + k / head_hz + offset` (the recording
loops, stamps keep increasing; a time jump moves `offset`), and makes a message bad on request.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from dsposer_ros.evaluation.bench_graph import PLAYED, resample_bag

HEAD_TOPIC = "/hmd/pose"
HANDS_TOPIC = "/ground_truth/hands"  # hand_detection's simulated_fov input
HAND_HZ = 30.0  # the bag's (and the models') rate


def load_frames(bag: Path, work_dir: Path, head_hz: float) -> list[tuple[Any, Any | None]]:
    """(head pose, the hands nearest it or None) per head period, in order; the takes' gaps left
    out. HeadsetInput sends the hands at HAND_HZ only, in one phase with the head ticks."""
    from dsposer_msgs.msg import HandObservations
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import deserialize_message

    from dsposer_ros.bags.io import BagReader
    from dsposer_ros.ros.conversions import stamp_ns

    resampled = work_dir / f"bag_{head_hz:g}hz"
    resample_bag(bag, resampled, head_hz)
    heads, hands = [], []
    with BagReader(resampled) as reader:
        for m in reader.messages(PLAYED):
            if m.topic == HEAD_TOPIC:
                heads.append(deserialize_message(m.data, PoseStamped))
            else:
                hands.append(deserialize_message(m.data, HandObservations))
    heads.sort(key=lambda h: stamp_ns(h.header.stamp))
    stamps = np.array([stamp_ns(h.header.stamp) for h in heads])
    hand_stamps = np.array([stamp_ns(h.header.stamp) for h in hands])
    paired: list[Any | None] = []
    for s in stamps:
        i = int(np.searchsorted(hand_stamps, s))
        near = min((j for j in (i - 1, i) if 0 <= j < len(hands)),
                   key=lambda j: abs(int(hand_stamps[j]) - s))  # fmt: skip
        paired.append(hands[near] if abs(int(hand_stamps[near]) - s) <= 0.5e9 / HAND_HZ else None)
    return list(zip(heads, paired, strict=True))


def _bad_pose(pose: Any, kind: str) -> None:
    if kind == "nan_pose":
        pose.position.x = math.nan
    else:  # zero_quaternion
        o = pose.orientation
        o.x = o.y = o.z = o.w = 0.0


class HeadsetInput:
    """Publishers on a node of the caller's; `publish(k, ...)` sends frame k (or buffers it)."""

    def __init__(self, node: Any, frames: list[tuple[Any, Any | None]], head_hz: float) -> None:
        from dsposer_msgs.msg import HandObservations
        from geometry_msgs.msg import PoseStamped
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        # reliable and deep, like the bag player: a burst is queued, not overwritten here
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.head_pub = node.create_publisher(PoseStamped, HEAD_TOPIC, qos)
        self.hands_pub = node.create_publisher(HandObservations, HANDS_TOPIC, qos)
        self.frames = frames
        self.head_hz = head_hz
        self.period_ns = round(1e9 / head_hz)
        self.base_ns = 0
        self.offset_ns = 0
        self.buffer: list[tuple[int, Any, Any | None]] = []  # a burst: held back, sent at once

    def hands_due(self, k: int) -> bool:
        """Whether head tick k carries hands: the tick nearest each HAND_HZ grid point, so the
        hands keep one phase with the head poses however the recording's takes and loop fall
        (60 Hz: the even ticks)."""
        if self.frames[k % len(self.frames)][1] is None:
            return False
        return round(round(k * HAND_HZ / self.head_hz) * self.head_hz / HAND_HZ) == k

    def stamp(self, k: int) -> int:
        return self.base_ns + k * self.period_ns + self.offset_ns

    def publish(
        self, k: int, *, bad: str = "", hands: bool = True, hold: bool = False
    ) -> list[int]:
        """Frame k, its poses made `bad` ("nan_pose" / "zero_quaternion"), without its hands,
        or held back for a burst; -> the head stamps that went out (a flush sends many)."""
        from rclpy.serialization import deserialize_message, serialize_message

        from dsposer_ros.ros.conversions import to_stamp

        head, gt_hands = self.frames[k % len(self.frames)]
        stamp = self.stamp(k)
        head.header.stamp = to_stamp(stamp)
        head_msg: Any = head
        hands_msg: Any = gt_hands if hands and self.hands_due(k) else None
        if hands_msg is not None:
            hands_msg.header.stamp = to_stamp(stamp)
        if bad:  # on copies: the frames come round again
            head_msg = deserialize_message(serialize_message(head), type(head))
            _bad_pose(head_msg.pose, bad)
            if hands_msg is not None:
                hands_msg = deserialize_message(serialize_message(hands_msg), type(hands_msg))
                for hand in (hands_msg.left, hands_msg.right):
                    _bad_pose(hand.wrist_pose, bad)
        if hold:
            held_hands = None if hands_msg is None else serialize_message(hands_msg)
            self.buffer.append((stamp, serialize_message(head_msg), held_hands))
            return []
        self.head_pub.publish(head_msg)
        if hands_msg is not None:
            self.hands_pub.publish(hands_msg)
        return [stamp]

    def flush(self) -> list[int]:
        """Send what a burst held back, all at once, in order; -> its head stamps."""
        held, self.buffer = self.buffer, []
        for _, head, hands in held:
            self.head_pub.publish(head)
            if hands is not None:
                self.hands_pub.publish(hands)
        return [stamp for stamp, _, _ in held]

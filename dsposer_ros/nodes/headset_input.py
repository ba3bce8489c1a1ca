"""Headset input node: a driver's head and hand poses, in its own convention -> the graph's input.

Subscribes the driver's head pose and, optionally, one pose topic per hand (all
geometry_msgs/PoseStamped, in the convention named by `convention`: rep103, openxr, steamvr or
unity; signals/conventions.py) and publishes, converted once here and nowhere else:
    /hmd/pose      geometry_msgs/PoseStamped, REP 103, frame `world_frame`
    /hands/device  dsposer_msgs/HandObservations (SOURCE_DEVICE_TRACKING), one per head pose: a
                   hand is visible when it has a pose within `hand_tolerance_s` of the head's stamp
A head pose waits (at most `hand_wait_s` of steady time) until each hand stream has passed its
stamp, so the pairing does not depend on which topic's message arrives first; a hand stream
silent for that long (the driver stopped tracking it) is not waited for.
The first `calibration_s` of head poses find the floor (and, with `align_forward`, turn the world
so the wearer starts facing +x): signals/headset_calibration.py. Those poses are held, not lost:
they are published, calibrated, once the calibration is done. Bad poses are dropped and counted.
Outputs are reliable (inputs best effort or reliable): the graph and recorders lose nothing.
"""

from __future__ import annotations

import sys
import time
from collections import deque

import numpy as np
from dsposer_msgs.msg import HandObservation, HandObservations
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node

from dsposer_ros.errors import InvalidInputError
from dsposer_ros.ros.conversions import checked_head_pose, hand_observation, numpy_to_pose
from dsposer_ros.ros.diagnostics import DiagnosticsReporter
from dsposer_ros.ros.inputs import subscribe_input
from dsposer_ros.ros.node_main import run_node
from dsposer_ros.ros.params import declare, steady_timer
from dsposer_ros.ros.qos import chain_qos, sensor_qos
from dsposer_ros.signals.conventions import CONVENTIONS, ConventionError, basis, to_rep103
from dsposer_ros.signals.headset_calibration import HeadsetCalibration, calibrate
from dsposer_ros.signals.rate_slots import RateSlots

_HELD_MAX = 2000  # head poses held during calibration (~30 s at 60 Hz)


class HeadsetInputNode(Node):
    def __init__(self) -> None:
        super().__init__("headset_input")
        self.convention = declare(
            self, "convention", "rep103", f"Convention of every input: {', '.join(CONVENTIONS)}."
        )
        self.hands_convention = declare(
            self, "hands_convention", "",
            "Convention of the hand poses where it is not the head's (hands from another "
            "driver); empty: `convention`.",
        )  # fmt: skip
        self.world_frame = declare(self, "world_frame", "world", "Frame of the outputs.")
        head_topic = declare(self, "head_input_topic", "/headset/head", "Driver's head pose.")
        left = declare(self, "left_hand_topic", "", "Driver's left hand pose (empty: none).")
        right = declare(self, "right_hand_topic", "", "Driver's right hand pose (empty: none).")
        self.head_output = declare(self, "head_output_topic", "/hmd/pose", "Head pose out.")
        hands_output = declare(self, "hands_output_topic", "/hands/device", "Hands out.")
        self.tolerance_ns = int(
            1e9
            * declare(
                self, "hand_tolerance_s", 0.05,
                "A hand pose at most this far from the head pose's stamp counts as seen.",
                min_value=0.0,
            )
        )  # fmt: skip
        self.hand_wait_s = declare(
            self, "hand_wait_s", 0.1,
            "Longest wait (steady time) of a head pose for the hand streams to pass its stamp.",
            min_value=0.0,
        )  # fmt: skip
        self.calibration_s = declare(
            self, "calibration_s", 3.0,
            "Seconds of standing at the start that find the floor (0: trust the tracking space).",
            min_value=0.0,
        )  # fmt: skip
        self.wearer_head_height_m = declare(
            self, "wearer_head_height_m", 1.6,
            "Standing head height, used when the tracking space has no floor (LOCAL space).",
            min_value=0.5, max_value=2.5,
        )  # fmt: skip
        self.align_forward = declare(
            self, "align_forward", False, "Turn the world so the wearer starts facing +x."
        )
        self.head_slots = RateSlots(declare(
            self, "max_rate_hz", 0.0,
            "Pass on at most this many head poses a second, one per 1/rate slot of their stamps "
            "(the rest counted as skips), so a 250 Hz - 1 kHz driver costs the graph this rate; "
            "headset_input.yaml: 150. 0: every head pose.",
            min_value=0.0,
        ))  # fmt: skip
        self.diagnostics = DiagnosticsReporter(self)
        self.hands_convention = self.hands_convention or self.convention
        try:
            basis(self.convention)
            basis(self.hands_convention)
        except ConventionError as err:
            self.diagnostics.error(str(err))
            self.get_logger().error(f"{err}: passing nothing on")
            self.convention = self.hands_convention = ""
        self.calibration: HeadsetCalibration | None = (
            HeadsetCalibration(floor_source="not calibrated") if self.calibration_s <= 0 else None
        )
        self.held: deque[tuple[int, np.ndarray, np.ndarray]] = deque(maxlen=_HELD_MAX)
        self.hand_topics = (left, right)
        self.hands: list[deque[tuple[int, np.ndarray, np.ndarray]]] = [
            deque(maxlen=64),
            deque(maxlen=64),
        ]
        self.hand_arrival = [0.0, 0.0]  # monotonic time of each side's newest pose
        self.pending: deque[tuple[float, int, np.ndarray, np.ndarray]] = deque(maxlen=_HELD_MAX)
        self.head_pub = self.create_publisher(PoseStamped, self.head_output, chain_qos())
        self.hands_pub = (
            self.create_publisher(HandObservations, hands_output, chain_qos())
            if left or right
            else None
        )
        self.inputs = [
            subscribe_input(
                self, PoseStamped, head_topic, self._on_head, sensor_qos(), self.diagnostics,
                sensor=True, drain=True,
            )
        ]  # fmt: skip
        for side, topic in enumerate((left, right)):
            if topic:
                self.inputs.append(
                    subscribe_input(
                        self, PoseStamped, topic, lambda m, s=side: self._on_hand(s, m),
                        sensor_qos(), self.diagnostics, sensor=True, drain=True,
                    )
                )  # fmt: skip
        steady_timer(self, 0.02, self.diagnostics.guard(self._release))
        self.diagnostics.set_value("convention", self.convention or "invalid")
        self.diagnostics.set_value("hands convention", self.hands_convention or "invalid")
        self.get_logger().info(
            f"{head_topic} ({self.convention}) -> {self.head_output}"
            + (
                f", hands {left or '-'} / {right or '-'} ({self.hands_convention}) -> "
                f"{hands_output}"
                if self.hands_pub
                else ""
            )
        )

    def _on_hand(self, side: int, msg: PoseStamped) -> None:
        if not self.convention:
            return
        try:
            stamp, position, quat = checked_head_pose(msg)
        except InvalidInputError as err:
            self.diagnostics.drop(f"hand pose: {err.reason}")
            return
        pos, q = to_rep103(position, quat, self.hands_convention)
        self.hands[side].append((stamp, pos, q))
        self.hand_arrival[side] = time.monotonic()
        self._release()

    def _on_head(self, msg: PoseStamped) -> None:
        if not self.convention:
            self.diagnostics.drop("invalid convention")
            return
        try:
            stamp, position, quat = checked_head_pose(msg)
        except InvalidInputError as err:
            self.diagnostics.drop(err.reason)
            return
        if not self.head_slots.take(stamp):
            self.diagnostics.skip("head pose above max_rate_hz")
            return
        pos, q = to_rep103(position, quat, self.convention)
        if self.calibration is None:
            self.held.append((stamp, pos, q))
            if (stamp - self.held[0][0]) * 1e-9 < self.calibration_s:
                return
            self._calibrate()
        self._publish(stamp, pos, q)

    def _calibrate(self) -> None:
        stamps = np.array([h[0] for h in self.held]) * 1e-9
        cal = calibrate(
            stamps, np.array([h[1] for h in self.held]), np.array([h[2] for h in self.held]),
            self.wearer_head_height_m, self.align_forward,
        )  # fmt: skip
        self.calibration = cal
        self.diagnostics.set_value("calibration", cal.describe())
        self.get_logger().info(f"calibrated: {cal.describe()}")
        if not cal.standing:
            self.diagnostics.warn("calibration", "the wearer moved while calibrating")
        held, self.held = list(self.held)[:-1], deque()
        for stamp, pos, q in held:
            self._publish(stamp, pos, q)

    def _publish(self, stamp: int, pos: np.ndarray, q: np.ndarray) -> None:
        if self.hands_pub is None:
            self._send(stamp, pos, q)
            return
        self.pending.append((time.monotonic(), stamp, pos, q))
        self._release()

    def _hands_passed(self, stamp: int, since: float, now: float) -> bool:
        for side, topic in enumerate(self.hand_topics):
            if not topic or now - since >= self.hand_wait_s:
                continue
            if now - self.hand_arrival[side] >= self.hand_wait_s:
                continue  # silent: not tracked now
            if not self.hands[side] or self.hands[side][-1][0] < stamp:
                return False
        return True

    def _release(self) -> None:
        now = time.monotonic()
        while self.pending and self._hands_passed(self.pending[0][1], self.pending[0][0], now):
            _, stamp, pos, q = self.pending.popleft()
            self._send(stamp, pos, q)

    def _send(self, stamp: int, pos: np.ndarray, q: np.ndarray) -> None:
        assert self.calibration is not None
        pos, q = self.calibration.apply(pos, q)
        out = PoseStamped()
        out.header.stamp.sec, out.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        out.header.frame_id = self.world_frame
        out.pose = numpy_to_pose(pos, q)
        self.head_pub.publish(out)
        self.diagnostics.published(self.head_output, stamp)
        if self.hands_pub is not None:
            self.hands_pub.publish(self._hands_at(stamp, out.header))

    def _hands_at(self, stamp: int, header: object) -> HandObservations:
        msg = HandObservations(header=header)
        assert self.calibration is not None
        sides = []
        for history in self.hands:
            near = min(history, key=lambda h: abs(h[0] - stamp), default=None)
            if near is None or abs(near[0] - stamp) > self.tolerance_ns:
                sides.append(hand_observation(False, source=HandObservation.SOURCE_DEVICE_TRACKING))
                continue
            pos, q = self.calibration.apply(near[1], near[2])
            sides.append(
                hand_observation(True, pos, q, source=HandObservation.SOURCE_DEVICE_TRACKING)
            )
        msg.left, msg.right = sides
        return msg


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(HeadsetInputNode, args))


if __name__ == "__main__":
    main()

"""Hand detection node: whatever the headset sees of the hands -> /hands/observations.

Modes (parameter `mode`):
- `simulated_fov`: ground-truth hands of a recording (/ground_truth/hands) gated by the headset's
  field of view (cone and/or camera rectangle), as the datasets do. Source SIMULATED_FOV.
- `device`: the headset's own hand tracking (/hands/device), gated by confidence and optionally by
  the field of view. Source DEVICE_TRACKING.
- `video`: hands detected in the egocentric camera image and lifted to 3D (see
  dsposer_ros/nodes/video_hands.py). Source EGOCENTRIC_VIDEO.
Every output frame carries both hands, visible or not, stamped like its input, and outputs come
in input order: downstream, the newest stamp on /hands/observations says how far detection got.

Ground-truth and device hands are gated with the head pose nearest their stamp. They wait until
the head stream has passed their stamp (dsposer_ros/detection/head_pairing.py), so the pairing is
the same whatever the order and speed in which the two topics arrive; only when no head pose comes
for `head_wait_s` (steady time) are waiting hands decided with the poses there are.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from dsposer_msgs.msg import HandObservation, HandObservations
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node

from dsposer_ros.detection.fov_gate import FovGate
from dsposer_ros.detection.head_pairing import HeadPairing, HeadPose, PairingEvents
from dsposer_ros.errors import InvalidInputError
from dsposer_ros.ros.conversions import (
    checked_hand,
    checked_head_pose,
    numpy_to_pose,
    pose_to_numpy,
    stamp_ns,
)
from dsposer_ros.ros.diagnostics import DiagnosticsReporter
from dsposer_ros.ros.inputs import subscribe_input
from dsposer_ros.ros.node_main import run_node
from dsposer_ros.ros.params import declare, steady_timer
from dsposer_ros.ros.qos import chain_qos, sensor_qos
from dsposer_ros.signals.visibility import FovConfig, RectFov

MODES = ("simulated_fov", "device", "video")


class HandDetectionNode(Node):
    def __init__(self) -> None:
        super().__init__("hand_detection")
        self.mode = declare(self, "mode", "simulated_fov", f"One of {', '.join(MODES)}.")
        self.world_frame = declare(self, "world_frame", "world", "Frame of every pose.")
        self.head_topic = declare(self, "head_topic", "/hmd/pose", "Head pose input.")
        self.output_topic = declare(self, "output_topic", "/hands/observations", "Output.")
        self.cone_deg = declare(
            self,
            "fov.cone_deg",
            90.0,
            "Full angle of the visibility cone; <= 0 disables it.",
            max_value=360.0,
        )
        self.rect_h_deg = declare(
            self,
            "fov.camera_horizontal_deg",
            0.0,
            "Camera rectangle, full horizontal angle; 0 disables the rectangle.",
            min_value=0.0,
        )
        self.rect_v_deg = declare(
            self,
            "fov.camera_vertical_deg",
            0.0,
            "Camera rectangle, full vertical angle.",
            min_value=0.0,
        )
        self.rect_pitch_deg = declare(
            self, "fov.camera_pitch_down_deg", 0.0, "Camera tilt below the headset's forward axis."
        )
        self.head_tolerance_s = declare(
            self,
            "head_tolerance_s",
            0.02,
            "Largest stamp difference between hands and head pose.",
            min_value=0.0,
        )
        self.queue_depth = declare(
            self, "queue_depth", 100,
            "Head poses and hands queued in each reader; live.yaml: 30 (0.5 s at 60 Hz: of a "
            "burst the newest are kept, the rest lost in the reader, counted, instead of taken "
            "one by one).",
            min_value=1,
        )  # fmt: skip
        self.head_wait_s = declare(
            self,
            "head_wait_s",
            1.0,
            "Hands wait for the head stream to pass their stamp; only when no head pose has come "
            "for this long (steady time) are they gated with the poses there are.",
            min_value=0.0,
        )
        self.min_confidence = declare(
            self,
            "device.min_confidence",
            0.5,
            "Device hands below this are not visible.",
            min_value=0.0,
            max_value=1.0,
        )
        self.device_fov = declare(
            self, "device.apply_fov", False, "Also gate device hands by the field of view."
        )
        self.diagnostics = DiagnosticsReporter(self)
        self.diagnostics.latency_reference_topic = self.head_topic
        self.diagnostics.set_value("state", f"running ({self.mode})")
        self.exit_code = 0
        rect = None
        if self.rect_h_deg > 0 and self.rect_v_deg > 0:
            rect = RectFov(self.rect_h_deg, self.rect_v_deg, pitch_down_deg=self.rect_pitch_deg)
        self.gate = FovGate(FovConfig(self.cone_deg if self.cone_deg > 0 else None, rect))
        # Images are large: fewer of them wait for their head pose.
        waiting = 64 if self.mode == "video" else 1024
        self.pairing = HeadPairing(int(self.head_tolerance_s * 1e9), max_waiting=waiting)
        reliable = chain_qos()
        self.publisher = self.create_publisher(HandObservations, self.output_topic, reliable)
        # In video mode each image's detection is a slow callback: the head reader is drained
        # (docs/architecture.md) so images find their head poses. Not with hands from a topic:
        # those readers wait 1-3 ms, and there the pairing wants the two streams interleaved.
        self.inputs = [
            subscribe_input(
                self, PoseStamped, self.head_topic, self._on_head, sensor_qos(self.queue_depth),
                self.diagnostics, sensor=True, drain=self.mode == "video",
            )
        ]  # fmt: skip
        self._last_head_arrival = time.monotonic()
        self._heads_seen = self._heads_at_last_tick = 0
        steady_timer(self, 0.25, self.diagnostics.guard(self._on_head_silence))
        if self.mode == "simulated_fov":
            topic = declare(self, "input_topic", "/ground_truth/hands", "Ground-truth hands.")
            self._subscribe_world_hands(topic)
        elif self.mode == "device":
            topic = declare(self, "input_topic", "/hands/device", "Device hand tracking.")
            self._subscribe_world_hands(topic)
        elif self.mode == "video":
            from dsposer_ros.nodes.video_hands import VideoHandSource

            self.video = VideoHandSource(
                self, lambda stamp, job: self._handle(self.pairing.add_hands(stamp, job)),
                self._publish,
            )  # fmt: skip
        else:
            self.diagnostics.error(f"unknown mode {self.mode!r}; expected one of {MODES}")
            self.diagnostics.set_value("state", f"stopped: unknown mode {self.mode!r}")
            self.exit_code = 2
        self.get_logger().info(f"mode {self.mode} -> {self.output_topic}")

    def _subscribe_world_hands(self, topic: str) -> None:
        self.inputs.append(
            subscribe_input(
                self, HandObservations, topic, self._on_world_hands, sensor_qos(self.queue_depth),
                self.diagnostics, sensor=True,
            )
        )  # fmt: skip

    def finished(self) -> bool:
        return self.exit_code == 2

    def _on_head(self, msg: PoseStamped) -> None:
        if msg.header.frame_id and msg.header.frame_id != self.world_frame:
            self.diagnostics.drop("head pose in the wrong frame", msg.header.frame_id)
            return
        try:
            stamp, position, quat = checked_head_pose(msg)
        except InvalidInputError as err:
            self.diagnostics.drop(err.reason)
            return
        events = self.pairing.add_head(stamp, position, quat)
        if events.time_jumped:
            self.diagnostics.warn("time jump", "time jumped backwards: resetting")
            self.diagnostics.count("time jumps")
        self._last_head_arrival = time.monotonic()
        self._heads_seen += 1
        self._handle(events)

    def _on_head_silence(self) -> None:
        # Only after a whole timer period without a head pose (not just this node being busy).
        quiet = self._heads_seen == self._heads_at_last_tick
        self._heads_at_last_tick = self._heads_seen
        silent_s = time.monotonic() - self._last_head_arrival
        if quiet and self.pairing.waiting and silent_s >= self.head_wait_s:
            self._handle(self.pairing.flush())  # the head stream stopped: decide with what there is

    def _on_world_hands(self, msg: HandObservations) -> None:
        if msg.header.frame_id and msg.header.frame_id != self.world_frame:
            self.diagnostics.drop("hands in the wrong frame", msg.header.frame_id)
            return
        self._check_hands(msg)
        if self.mode == "device" and not self.device_fov:
            self._gate_world_hands(msg, None)  # no head pose needed
            return
        self._handle(self.pairing.add_hands(stamp_ns(msg.header.stamp), msg))
        self.diagnostics.set_value("hands waiting for a head pose", self.pairing.waiting)

    def _check_hands(self, msg: HandObservations) -> None:
        """A visible hand with an unusable pose becomes not visible (counted); a nearly unit
        orientation is renormalised."""
        for hand in (msg.left, msg.right):
            if not hand.visible:
                continue
            try:
                position, quat = checked_hand(hand)
            except InvalidInputError as err:
                self.diagnostics.drop(err.reason)
                hand.visible = False
                continue
            if quat is not None:
                hand.wrist_pose = numpy_to_pose(position, quat)

    def _handle(self, events: PairingEvents) -> None:
        for reason in events.drops:
            self.diagnostics.drop(reason)
        for msg, head in events.decided:
            if self.mode == "video":
                self.video.detect(msg, head)
            elif head is None:
                self.diagnostics.drop("no head pose near the hands' stamp")
            else:
                self._gate_world_hands(msg, head)

    def _gate_world_hands(self, msg: HandObservations, head: HeadPose | None) -> None:
        """Publish the hands, gated by the field of view seen from `head` (None: no gate)."""
        hands = [msg.left, msg.right]
        positions = np.array([pose_to_numpy(h.wrist_pose)[0] for h in hands])
        known = np.array([h.visible for h in hands]) & np.isfinite(positions).all(axis=1)
        if self.mode == "device":
            known &= np.array([h.confidence >= self.min_confidence for h in hands])
            source = HandObservation.SOURCE_DEVICE_TRACKING
        else:
            source = HandObservation.SOURCE_SIMULATED_FOV
        if head is not None:
            known &= self.gate.visible(head[0], head[1], np.where(known[:, None], positions, 0.0))
        out = HandObservations(header=msg.header)
        out.left, out.right = (
            _observed(h, bool(v), source) for h, v in zip(hands, known, strict=True)
        )
        self._publish(out, int(known.sum()))

    def _publish(self, msg: HandObservations, n_visible: int) -> None:
        self.publisher.publish(msg)
        self.diagnostics.published(self.output_topic, stamp_ns(msg.header.stamp))
        self.diagnostics.count("frames")
        self.diagnostics.count(f"frames with {n_visible} hands visible")


def _observed(hand: HandObservation, visible: bool, source: int) -> HandObservation:
    if not visible:
        out = HandObservation(visible=False, source=source)
        out.wrist_pose.orientation.w = 1.0
        return out
    return HandObservation(
        visible=True,
        confidence=hand.confidence if hand.confidence > 0 else 1.0,
        source=source,
        wrist_pose=hand.wrist_pose,
        has_orientation=hand.has_orientation,
        keypoints=hand.keypoints,
    )


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(HandDetectionNode, args))


if __name__ == "__main__":
    main()

"""The hand detection node across processes: simulated field of view, device gating, bad video."""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from dsposer_msgs.msg import HandObservation, HandObservations
from geometry_msgs.msg import PoseStamped
from helpers.ros_probe import Probe, diagnostics_of, level, stamped, values
from sensor_msgs.msg import CameraInfo, Image

from dsposer_ros.launching import ProcessGraph
from dsposer_ros.ros.conversions import hand_observation, numpy_to_pose

PERIOD_NS = 33_333_333
BASE_NS = 1_700_000_000_000_000_000
QUAT = np.array([0.0, 0.0, 0.0, 1.0])
# Headset at 1.6 m looking along +x: a hand 0.5 m ahead and 0.3 m down is in the 90 deg cone,
# one hanging at the side (0.6 m below the head, 0.2 m left) is not.
IN_VIEW = np.array([0.5, 0.1, 1.3])
OUT_OF_VIEW = np.array([0.0, -0.2, 1.0])


def head(i: int) -> PoseStamped:
    msg = PoseStamped()
    msg.pose = numpy_to_pose(np.array([0.0, 0.0, 1.6]), QUAT)
    return stamped(msg, BASE_NS + i * PERIOD_NS)


def world_hands(i: int, confidence: float = 1.0) -> HandObservations:
    msg = HandObservations()
    msg.left = hand_observation(True, IN_VIEW, QUAT, confidence=confidence)
    msg.right = hand_observation(True, OUT_OF_VIEW, QUAT, confidence=confidence)
    return stamped(msg, BASE_NS + i * PERIOD_NS)


def replay_simulated_fov(
    tmp_path, context, frames: list[int], hands_first: object, expected: int
) -> tuple[list[HandObservations], str]:
    """Publish head poses and ground-truth hands of the given frame indices (hands before the
    head where hands_first(n) says so) to a simulated_fov node; -> its outputs and its log."""
    probe = Probe(context)
    heads = probe.publisher(PoseStamped, "/hmd/pose")
    truth = probe.publisher(HandObservations, "/ground_truth/hands")
    out = probe.collect(HandObservations, "/hands/observations")
    with ProcessGraph(tmp_path / "logs") as graph:
        node = graph.start("hand_detection", {"mode": "simulated_fov"})
        assert probe.wait_for_subscribers(), node.log()
        for n, i in enumerate(frames):
            if hands_first(n):  # the hands must wait for the head pose of their stamp
                truth.publish(world_hands(i))
                heads.publish(head(i))
            else:
                heads.publish(head(i))
                truth.publish(world_hands(i))
            probe.spin_for(0.01)
        assert probe.spin_until(lambda: len(out) >= expected, 10), node.log()
    return list(out), node.log()


def test_simulated_fov_gates_ground_truth(tmp_path, rclpy_context) -> None:
    out, _ = replay_simulated_fov(tmp_path, rclpy_context, list(range(20)), lambda n: n % 2, 19)
    assert all(m.left.visible and not m.right.visible for m in out)
    assert all(m.left.source == HandObservation.SOURCE_SIMULATED_FOV for m in out)
    assert np.isclose(out[0].left.wrist_pose.position.x, IN_VIEW[0])
    stamps = [m.header.stamp.nanosec for m in out]
    assert stamps == sorted(stamps)


def test_simulated_fov_survives_a_bag_loop(tmp_path, rclpy_context) -> None:
    frames = [*range(10), *range(10)]  # the second pass jumps back in time
    out, log = replay_simulated_fov(tmp_path, rclpy_context, frames, lambda n: True, 20)
    assert all(m.left.visible and not m.right.visible for m in out)
    assert "time jumped backwards" in log


def test_device_hands_gated_by_confidence(tmp_path, rclpy_context) -> None:
    probe = Probe(rclpy_context)
    device = probe.publisher(HandObservations, "/hands/device")
    out = probe.collect(HandObservations, "/hands/observations")
    with ProcessGraph(tmp_path / "logs") as graph:
        node = graph.start("hand_detection", {"mode": "device", "device.min_confidence": 0.6})
        assert probe.wait_for_subscribers(), node.log()
        device.publish(world_hands(0, confidence=0.9))
        device.publish(world_hands(1, confidence=0.3))
        assert probe.spin_until(lambda: len(out) >= 2, 10), node.log()
    assert out[0].left.visible and out[0].right.visible  # no field-of-view gate by default
    assert out[0].left.source == HandObservation.SOURCE_DEVICE_TRACKING
    assert not out[1].left.visible and not out[1].right.visible


def image(width: int, height: int, encoding: str = "rgb8", channels: int = 3) -> Image:
    msg = Image(width=width, height=height, encoding=encoding, step=width * channels)
    msg.data = bytes(width * height * channels)
    return stamped(msg, BASE_NS)


def camera_info(k: list[float]) -> CameraInfo:
    return stamped(CameraInfo(width=640, height=480, k=k, distortion_model="plumb_bob"), BASE_NS)


def test_video_mode_survives_bad_input(tmp_path, rclpy_context) -> None:
    probe = Probe(rclpy_context)
    heads = probe.publisher(PoseStamped, "/hmd/pose")
    images = probe.publisher(Image, "/camera/image_raw")
    infos = probe.publisher(CameraInfo, "/camera/camera_info")
    out = probe.collect(HandObservations, "/hands/observations")
    diags = probe.collect(DiagnosticArray, "/diagnostics")
    with ProcessGraph(tmp_path / "logs") as graph:
        node = graph.start("hand_detection", {"mode": "video"})
        assert probe.wait_for_subscribers(), node.log()
        heads.publish(head(0))

        def reported() -> set[str]:
            return {k for st in diagnostics_of(diags, "/hand_detection") for k in values(st)}

        def until_reported(key: str, action) -> bool:
            # Sensor-data QoS is best effort: repeat the input until the node has reported it.
            def step() -> bool:
                heads.publish(head(0))
                action()
                return probe.spin_until(lambda: key in reported(), 1.2)

            return probe.spin_until(step, 20)

        assert until_reported(
            "dropped: no valid camera_info yet", lambda: images.publish(image(640, 480))
        )
        assert until_reported(
            "dropped: bad camera_info", lambda: infos.publish(camera_info([0.0] * 9))
        )
        infos.publish(camera_info([500.0, 0, 320, 0, 500, 240, 0, 0, 1]))
        probe.spin_for(0.3)
        bad = image(640, 480)
        bad.data = bytes(100)  # truncated
        weird = image(640, 480, encoding="weird42")
        huge = image(20000, 20000, encoding="mono8", channels=1)
        huge.data = bytes(1000)  # claims 400 Mpx

        def unusable() -> int:
            statuses = diagnostics_of(diags, "/hand_detection")
            return int(values(statuses[-1]).get("dropped: image not usable", 0)) if statuses else 0

        for msg in (bad, weird, huge):
            before = unusable()

            def counted(msg=msg, before=before) -> bool:
                heads.publish(head(0))
                images.publish(msg)
                return probe.spin_until(lambda: unusable() > before, 1.2)

            assert probe.spin_until(counted, 20), node.log()
        images.publish(image(3000, 3000, encoding="mono8", channels=1))  # large but valid
        probe.spin_for(0.5)

        def black_frame_answered() -> bool:
            heads.publish(head(0))
            images.publish(image(640, 480))  # no hand may be invented on a black frame
            return probe.spin_until(lambda: len(out) >= 1, 1.0)

        assert probe.spin_until(black_frame_answered, 30), node.log()
        probe.spin_for(1.2)  # one more /diagnostics with every count
        assert node.popen.poll() is None, node.log()
    assert not out[-1].left.visible and not out[-1].right.visible
    assert (
        int(values(diagnostics_of(diags, "/hand_detection")[-1])["dropped: image not usable"]) >= 3
    )
    assert "Traceback" not in node.log()


def test_video_mode_without_model_keeps_serving(tmp_path, rclpy_context) -> None:
    probe = Probe(rclpy_context)
    diags = probe.collect(DiagnosticArray, "/diagnostics")
    with ProcessGraph(tmp_path / "logs") as graph:
        graph.env["DSPOSER_HAND_MODEL_DIR"] = str(tmp_path / "no_model")
        node = graph.start("hand_detection", {"mode": "video"})
        assert probe.spin_until(
            lambda: any(level(s) == 2 for s in diagnostics_of(diags, "/hand_detection")), 20
        ), node.log()
        assert node.popen.poll() is None
    assert "Traceback" not in node.log()
    assert "hand keypoint model unavailable" in node.log()

"""What reaches hand_detection across processes: best-effort publishers that come late, a flood
whose every message is accounted for, invalid rotations, rate-limited warnings, /diagnostics
under use_sim_time."""

from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from dsposer_msgs.msg import HandObservations
from geometry_msgs.msg import PoseStamped
from helpers.ros_probe import Probe, diagnostics_of, values
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock

from dsposer_ros.launching import ProcessGraph
from dsposer_ros.ros.conversions import hand_observation, numpy_to_pose, to_stamp
from dsposer_ros.ros.inputs import SequenceGaps

BASE_NS = 1_700_000_000_000_000_000
QUAT = np.array([0.0, 0.0, 0.0, 1.0])
IN_VIEW = np.array([0.5, 0.1, 1.3])


def head(stamp_ns: int) -> PoseStamped:
    msg = PoseStamped()
    msg.header.stamp = to_stamp(stamp_ns)
    msg.header.frame_id = "world"
    msg.pose = numpy_to_pose(np.array([0.0, 0.0, 1.6]), QUAT)
    return msg


def hands(stamp_ns: int, quat: np.ndarray = QUAT) -> HandObservations:
    msg = HandObservations()
    msg.header.stamp = to_stamp(stamp_ns)
    msg.header.frame_id = "world"
    msg.left = hand_observation(True, IN_VIEW, quat)
    msg.right = hand_observation(True, IN_VIEW, QUAT)
    return msg


def last_values(diags: list, name: str = "/hand_detection") -> dict[str, str]:
    statuses = diagnostics_of(diags, name)
    return values(statuses[-1]) if statuses else {}


def test_sequence_gaps_follow_each_publisher() -> None:
    gaps = SequenceGaps()
    assert [gaps.lost(s) for s in (1, 2, 5, 6)] == [0, 0, 2, 0]
    # A second publisher starts at 1 (below every known number): a new stream, no loss.
    assert [gaps.lost(s) for s in (1, 7, 2, 9, 4)] == [0, 0, 0, 1, 1]
    assert gaps.lost(4) == 0  # duplicate
    assert gaps.lost(None) == 0 and not gaps.supported


def test_late_best_effort_publishers_are_heard(tmp_path, rclpy_context) -> None:
    """A headset driver publishing SensorDataQoS, started after the node, is received."""
    probe = Probe(rclpy_context)
    out = probe.collect(HandObservations, "/hands/observations")
    with ProcessGraph(tmp_path / "logs") as graph:
        node = graph.start("hand_detection", {"mode": "device", "device.apply_fov": True})
        assert probe.spin_until(
            lambda: (
                probe.node.count_subscribers("/hands/device") > 0
                and probe.node.count_subscribers("/hmd/pose") > 0
            ),
            20,
        ), node.log()
        for topic, msg_type in (("/hmd/pose", PoseStamped), ("/hands/device", HandObservations)):
            probe.pubs[topic] = probe.node.create_publisher(
                msg_type, topic, qos_profile_sensor_data
            )
        assert probe.wait_for_subscribers(), node.log()

        def answered() -> bool:  # best effort: repeat until one pair has gone through
            stamp = BASE_NS + int(time.monotonic() * 1e9) % 10**9
            probe.pubs["/hmd/pose"].publish(head(stamp))
            probe.pubs["/hands/device"].publish(hands(stamp))
            return probe.spin_until(lambda: len(out) > 0, 0.5)

        assert probe.spin_until(answered, 20), node.log()
    assert out[0].left.visible
    assert "subscribing best effort" in node.log()


def test_flood_every_hand_message_is_accounted_for(tmp_path, rclpy_context) -> None:
    """Hands and head poses as fast as the probe can publish (a few kHz): what the node did not
    publish is counted by reason, lost-before-the-node included."""
    n = 3000
    probe = Probe(rclpy_context)
    heads = probe.publisher(PoseStamped, "/hmd/pose")
    truth = probe.publisher(HandObservations, "/ground_truth/hands")
    diags = probe.collect(DiagnosticArray, "/diagnostics")
    with ProcessGraph(tmp_path / "logs") as graph:
        node = graph.start("hand_detection", {"mode": "simulated_fov"})
        assert probe.wait_for_subscribers(), node.log()
        for i in range(n):
            stamp = BASE_NS + i * 1_000_000  # a 1 kHz stream
            heads.publish(head(stamp))
            truth.publish(hands(stamp))
        for i in range(n, n + 50):  # head poses past the last hands release every waiting one
            heads.publish(head(BASE_NS + i * 1_000_000))
            probe.spin_for(0.002)

        def settled() -> bool:
            v = last_values(diags)
            return (
                v.get("hands waiting for a head pose") == "0"
                and int(v.get("frames", 0)) + sum(int(c) for k, c in v.items() if _hand_drop(k))
                >= n
            )

        probe.spin_until(settled, 30)
        probe.spin_for(1.2)
        assert node.popen.poll() is None, node.log()
    v = last_values(diags)
    dropped = {k: int(c) for k, c in v.items() if _hand_drop(k)}
    print(f"published {v.get('frames')} of {n}; dropped {dropped}")
    assert int(v["frames"]) + sum(dropped.values()) == n, (v, node.log())
    assert "RuntimeWarning" not in node.log()


def _hand_drop(key: str) -> bool:
    return key.startswith("dropped: ") and "hands" in key and "/hmd/pose" not in key


def test_invalid_rotations_are_dropped_and_warnings_rate_limited(tmp_path, rclpy_context) -> None:
    probe = Probe(rclpy_context)
    heads = probe.publisher(PoseStamped, "/hmd/pose")
    truth = probe.publisher(HandObservations, "/ground_truth/hands")
    out = probe.collect(HandObservations, "/hands/observations")
    diags = probe.collect(DiagnosticArray, "/diagnostics")
    period = 33_333_333
    with ProcessGraph(tmp_path / "logs") as graph:
        node = graph.start("hand_detection", {"mode": "simulated_fov"})
        assert probe.wait_for_subscribers(), node.log()
        bad_heads = []
        for quat in ((0, 0, 0, 0), (0, 0, 1, 1), (np.nan, 0, 0, 1)):
            msg = head(BASE_NS)
            o = msg.pose.orientation
            o.x, o.y, o.z, o.w = (float(v) for v in quat)
            bad_heads.append(msg)
        for msg in bad_heads:
            heads.publish(msg)
        heads.publish(head(BASE_NS))
        truth.publish(hands(BASE_NS, np.zeros(4)))  # left: a zero quaternion
        truth.publish(hands(BASE_NS + period, np.array([0.0, 0.0, 0.0, 1.004])))  # renormalised
        heads.publish(head(BASE_NS + period))
        # A shuffled burst: 30 jumps back in time.
        order = [i for k in range(30) for i in (k + 10, k)]
        for i in order:
            heads.publish(head(BASE_NS + i * period))
        assert probe.spin_until(lambda: len(out) >= 2, 10), node.log()
        assert probe.spin_until(lambda: int(last_values(diags).get("time jumps", 0)) >= 30, 10)
        probe.spin_for(1.2)
    v = last_values(diags)
    assert v["dropped: head pose zero quaternion"] == "1"
    assert v["dropped: head pose quaternion not unit"] == "1"
    assert v["dropped: head pose quaternion not finite"] == "1"
    assert v["dropped: hand zero quaternion"] == "1"
    assert not out[0].left.visible and out[0].right.visible
    assert out[1].left.visible and out[1].left.wrist_pose.orientation.w == 1.0
    log = node.log()
    assert 1 <= log.count("time jumped backwards") <= 3, log
    assert "RuntimeWarning" not in log


def test_no_diagnostics_before_the_first_clock(tmp_path, rclpy_context) -> None:
    probe = Probe(rclpy_context)
    clock = probe.publisher(Clock, "/clock")
    diags = probe.collect(DiagnosticArray, "/diagnostics", wait=False)
    with ProcessGraph(tmp_path / "logs") as graph:
        node = graph.start("hand_detection", {"use_sim_time": True})
        assert probe.wait_for_subscribers(), node.log()
        probe.spin_for(2.5)  # the reporter's timer fires on the steady clock
        assert diags == []
        clock.publish(Clock(clock=to_stamp(BASE_NS)))
        assert probe.spin_until(lambda: len(diags) > 0, 10), node.log()
    assert all(m.header.stamp.sec >= BASE_NS // 10**9 for m in diags)

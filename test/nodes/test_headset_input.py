"""headset_input across processes: driver streams in each convention give the graph's input back,
and `dsposer check-input` tells a mis-converted stream."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from dsposer_msgs.msg import HandObservations
from geometry_msgs.msg import PoseStamped
from helpers.ros_probe import Probe, stamped

from dsposer_ros.geometry import quat_to_matrix
from dsposer_ros.launching import ProcessGraph
from dsposer_ros.resources import find_resource
from dsposer_ros.ros.conversions import numpy_to_pose, stamp_ns
from dsposer_ros.signals.conventions import from_rep103
from dsposer_ros.signals.input_check import StreamSamples, samples_from_bag

SECONDS = 4.0


@pytest.fixture(scope="module")
def walk() -> StreamSamples:
    return samples_from_bag(str(find_resource("bags/bandai_test_walk")), max_seconds=SECONDS)


def _pose(t_s: float, pos: np.ndarray, quat: np.ndarray | None) -> PoseStamped:
    msg = PoseStamped()
    msg.pose = numpy_to_pose(pos, quat)
    return stamped(msg, round(t_s * 1e9), "driver")


def _publish_driver_stream(
    probe: Probe, s: StreamSamples, convention: str, lift: float, hands_convention: str = ""
) -> None:
    head = probe.publisher(PoseStamped, "/headset/head")
    hands = [probe.publisher(PoseStamped, t) for t in ("/headset/left", "/headset/right")]
    pos, quat = from_rep103(s.positions - [0, 0, lift], s.quats_xyzw, convention)
    wrists, _ = from_rep103(s.hand_positions - [0, 0, lift], None, hands_convention or convention)
    rng = np.random.default_rng(0)
    assert probe.wait_for_subscribers()
    for i, t in enumerate(s.stamps_s):
        sends = [(head, _pose(t, pos[i], quat[i]))]
        sends += [(hands[h], _pose(t, wrists[i, h], None)) for h in (0, 1) if s.hand_visible[i, h]]
        for k in rng.permutation(len(sends)):  # the driver's topics arrive in any order
            sends[k][0].publish(sends[k][1])
        probe.spin_for(0.004)


@pytest.mark.parametrize(("convention", "hands_convention", "lift"),
                         [("openxr", "", 0.0), ("unity", "", 1.5), ("steamvr", "rep103", 0.0)])
def test_driver_streams_in_any_convention_give_the_same_input(
    tmp_path, rclpy_context, walk, convention: str, hands_convention: str, lift: float
) -> None:
    """lift: the driver's tracking space is LOCAL (head ~0.1 m): calibration lifts it by the
    wearer's height, so the output is the original up to one constant height.
    hands_convention: the hands from another driver than the head (its own convention)."""
    probe = Probe(rclpy_context)
    heads = probe.collect(PoseStamped, "/hmd/pose")
    hands = probe.collect(HandObservations, "/hands/device")
    params = {
        "convention": convention, "left_hand_topic": "/headset/left",
        "right_hand_topic": "/headset/right", "calibration_s": 1.0, "hand_wait_s": 0.5,
        "hands_convention": hands_convention,  # "" (the head's) passed as such
    }  # fmt: skip
    with ProcessGraph(tmp_path / "logs") as graph:
        node = graph.start("headset_input", params)
        _publish_driver_stream(probe, walk, convention, lift, hands_convention)
        n = len(walk.stamps_s)
        assert probe.spin_until(lambda: len(heads) >= n and len(hands) >= n, 20), node.log()
        assert node.popen.poll() is None
    probe.close()
    assert [stamp_ns(m.header.stamp) for m in heads] == [round(t * 1e9) for t in walk.stamps_s]
    assert all(m.header.frame_id == "world" for m in heads)
    got = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for m in heads])
    q = np.array([[m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
                   m.pose.orientation.w] for m in heads])  # fmt: skip
    # calibration: median head height of the first second, lifted to the wearer's 1.6 m
    local = walk.positions[:, 2] - lift
    expected_z = local + (1.6 - np.median(local[:30]) if lift else 0.0)
    assert np.abs(got[:, :2] - walk.positions[:, :2]).max() < 1e-6
    assert np.abs(got[:, 2] - expected_z).max() < 0.02  # the median of the held poses
    assert np.ptp(got[:, 2] - walk.positions[:, 2]) < 1e-6  # one constant height
    assert np.allclose(quat_to_matrix(q), quat_to_matrix(walk.quats_xyzw), atol=1e-6)
    vis = np.array([[m.left.visible, m.right.visible] for m in hands])
    assert np.array_equal(vis, walk.hand_visible)
    wrist = np.array([[[h.wrist_pose.position.x, h.wrist_pose.position.y, h.wrist_pose.position.z]
                       for h in (m.left, m.right)] for m in hands])  # fmt: skip
    shift = got[:, None, :] - walk.positions[:, None, :]
    assert np.abs((wrist - shift - walk.hand_positions)[vis]).max() < 1e-6


def test_a_250_hz_driver_is_passed_on_at_max_rate_hz(tmp_path, rclpy_context) -> None:
    """One head pose per 1/150 s slot of the stamps goes on, the rest are counted skips."""
    probe = Probe(rclpy_context)
    heads = probe.collect(PoseStamped, "/hmd/pose")
    with ProcessGraph(tmp_path / "logs") as graph:
        node = graph.start("headset_input", {"calibration_s": 0.0, "max_rate_hz": 150.0})
        head = probe.publisher(PoseStamped, "/headset/head")
        assert probe.wait_for_subscribers(), node.log()
        stamps = [round(1.0e9 + i * 4e6) for i in range(250)]  # 250 Hz for a second
        for t in stamps:
            head.publish(_pose(t / 1e9, np.array([0.0, 0.0, 1.6]), np.array([0, 0, 0, 1.0])))
            probe.spin_for(0.002)
        slot = 1e9 / 150
        expected = len({t // slot for t in stamps})
        assert probe.spin_until(lambda: len(heads) >= expected, 20), node.log()
        probe.spin_for(0.5)
        assert node.popen.poll() is None
    probe.close()
    out = [stamp_ns(m.header.stamp) for m in heads]
    assert len(out) == expected and len({t // slot for t in out}) == len(out)


def test_check_input_tells_a_mis_converted_stream(tmp_path, rclpy_context, walk) -> None:
    probe = Probe(rclpy_context)
    head = probe.publisher(PoseStamped, "/check/head")
    pos, quat = from_rep103(walk.positions, walk.quats_xyzw, "openxr")
    cmd = [sys.executable, "-m", "dsposer_ros.cli", "check-input", "--topic", "/check/head",
           "--convention", "rep103", "--seconds", "6"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=os.environ.copy())  # fmt: skip
    try:
        probe.wait_for_subscribers()
        for i, t in enumerate(walk.stamps_s):
            head.publish(_pose(t, pos[i], quat[i]))
            probe.spin_for(0.01)
        out, _ = proc.communicate(timeout=30)
    finally:
        proc.kill()
        probe.close()
    assert proc.returncode == 1, out
    assert "MIS-CONVERTED" in out and "set convention to 'openxr'" in out, out
    assert "head: 30.0 Hz" in out or "head: 29." in out or "head: 30." in out, out

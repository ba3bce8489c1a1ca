"""DDS stays on 127.0.0.1; custom messages cross processes and survive recording."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
from dsposer_msgs.msg import BodyPose, HandObservation, HandObservations, ImputedHandTrajectory
from helpers.sample_bags import write_sample_bag
from rclpy.duration import Duration
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

from dsposer_ros.bags.io import BagReader
from dsposer_ros.launching import ProcessGraph, wait_until
from dsposer_ros.netcheck import shared_memory_files, udp_sockets

CUSTOM_TOPICS = ["/hands/observations", "/hands/imputed", "/body/pose"]


def sample_messages() -> list[tuple[str, object]]:
    hands = HandObservations()
    hands.header.frame_id = "world"
    hands.header.stamp.sec = 1_700_000_001
    hands.left = HandObservation(
        visible=True, confidence=0.75, source=HandObservation.SOURCE_EGOCENTRIC_VIDEO
    )
    hands.left.wrist_pose.position.x = 0.25
    imputed = ImputedHandTrajectory(representation="position", hand_dimensions=3, ensemble_size=4)
    imputed.dimension_names = ["x", "y", "z"]
    imputed.mean = np.arange(2 * 2 * 3, dtype=np.float32).tolist()
    imputed.aleatoric_variance = [0.01] * 12
    imputed.epistemic_variance = [0.002] * 12
    imputed.observed = [True, False, False, True]
    body = BodyPose(
        body_id="1", skeleton="dsposer22", joint_names=["pelvis", "head"], num_samples=8
    )
    body.poses = [_pose(z) for z in (0.9, 1.6)]
    body.position_std = [0.02, 0.01]
    return [("/hands/observations", hands), ("/hands/imputed", imputed), ("/body/pose", body)]


def _pose(z: float):
    from geometry_msgs.msg import Pose

    pose = Pose()
    pose.position.z = z
    pose.orientation.w = 1.0
    return pose


def test_custom_messages_survive_publish_subscribe_record(tmp_path: Path) -> None:
    import rclpy
    from rclpy.context import Context

    # A domain of its own: in the suite's, a publisher of an earlier test's killed process can
    # linger in discovery, and one best-effort publisher makes the recorder subscribe best effort,
    # where a sample sent before the reader matched back is lost (CI, once in 549 tests).
    domain = 200 + os.getpid() % 30  # the suite's are 100-199
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    out = tmp_path / "recorded"
    node = rclpy.create_node("custom_publisher", context=context)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    messages = sample_messages()
    pubs = {topic: node.create_publisher(type(msg), topic, qos) for topic, msg in messages}
    with ProcessGraph(tmp_path / "logs", domain_id=domain) as graph:
        recorder = graph.start(
            "bag_recorder", {"output": str(out), "topics": CUSTOM_TOPICS, "max_messages": 3}
        )
        assert wait_until(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), 20)
        for topic, msg in messages:
            pubs[topic].publish(msg)
        # A writer can count a reader before that reader has matched it back (seen on a loaded
        # machine): reliable delivery is only certain once every reader acknowledged.
        for topic, pub in pubs.items():
            assert pub.wait_for_all_acked(Duration(seconds=15)), topic
        assert graph.wait(recorder, 60) == 0, recorder.log()  # a bound: slow CI machines
    node.destroy_node()
    rclpy.try_shutdown(context=context)
    assert recorder.log().count("reliable)") == 3, recorder.log()
    with BagReader(out) as bag:
        got = {
            m.topic: deserialize_message(m.data, type(dict(messages)[m.topic]))
            for m in bag.messages()
        }
    for topic, msg in messages:
        assert got[topic] == msg, topic


def test_every_udp_socket_of_the_graph_is_on_loopback(tmp_path: Path, rclpy_context) -> None:
    import rclpy

    source = write_sample_bag(tmp_path / "source", frames=300)
    node = rclpy.create_node("socket_probe", context=rclpy_context)
    with ProcessGraph(tmp_path / "logs") as graph:
        recorder = graph.start("bag_recorder", {"output": str(tmp_path / "rec")})
        player = graph.start("bag_player", {"bag": str(source), "rate": 1.0, "loop": True})
        # Let discovery and data flow run before looking.
        assert wait_until(lambda: len(node.get_topic_names_and_types()) >= 4, 20)
        time.sleep(2.0)
        pids = [os.getpid(), recorder.pid, player.pid]
        sockets = [s for pid in pids for s in udp_sockets(pid)]
        shm = {pid: shared_memory_files(pid) for pid in pids}
        assert player.popen.poll() is None and recorder.popen.poll() is None
    node.destroy_node()
    assert len({s.pid for s in sockets}) == 3, sockets
    assert sockets and all(s.family == "udp" and s.address == "127.0.0.1" for s in sockets), sockets
    assert all(
        not any("fastrtps" in f or "fast_datasharing" in f for f in files) for files in shm.values()
    ), shm

"""The bag player's flow control across processes: it waits for the graph, and a dead graph does
not hang it."""

from __future__ import annotations

from dsposer_msgs.msg import HandObservations
from geometry_msgs.msg import PoseStamped
from helpers.ros_probe import RELIABLE, Probe, stamped
from helpers.sample_bags import PERIOD_NS, write_sample_bag

from dsposer_ros.launching import ProcessGraph
from dsposer_ros.ros.conversions import stamp_ns

FRAMES = 200
LEAD_S = 0.5


def test_player_keeps_its_lead_and_plays_on_when_the_graph_dies(tmp_path, rclpy_context) -> None:
    bag = write_sample_bag(tmp_path / "bag", frames=FRAMES)
    probe = Probe(rclpy_context)
    answers = probe.publisher(HandObservations, "/test/progress")  # the "graph"
    poses: list[PoseStamped] = []
    answering = {"until": 60}

    def on_pose(msg: PoseStamped) -> None:
        poses.append(msg)
        if len(poses) <= answering["until"]:
            answers.publish(stamped(HandObservations(), stamp_ns(msg.header.stamp)))

    probe.node.create_subscription(PoseStamped, "/hmd/pose", on_pose, RELIABLE)
    with ProcessGraph(tmp_path / "logs") as graph:
        player = graph.start("bag_player", {
            "bag": str(bag), "rate": 0.0, "topics": ["/hmd/pose"], "wait_for_subscribers_s": 20.0,
            "flow.progress_topics": ["/test/progress"], "flow.max_lead_s": [LEAD_S],
            "flow.stall_timeout_s": 3.0,
        })  # fmt: skip
        assert probe.spin_until(lambda: len(poses) >= 60, 30), player.log()
        probe.spin_for(1.0)  # the graph lags: the player waits for it
        lead_frames = round(LEAD_S * 1e9 / PERIOD_NS)
        assert 60 <= len(poses) <= 60 + lead_frames + 1, len(poses)
        answering["until"] = 120  # it catches up for a while, then dies
        for msg in list(poses[60:]):
            answers.publish(stamped(HandObservations(), stamp_ns(msg.header.stamp)))
        assert probe.spin_until(lambda: player.popen.poll() is not None, 30), player.log()
        assert player.popen.returncode == 0, player.log()
        probe.spin_for(0.3)
    assert len(poses) == FRAMES  # unpaced after the stall: nothing lost, nothing hung
    log = player.log()
    assert "stopped answering" in log and "Traceback" not in log
    probe.close()

"""The bag player's flow control across processes: it waits for the graph, and a dead graph does
not hang it."""

from __future__ import annotations

from dsposer_msgs.msg import HandObservations
from geometry_msgs.msg import PoseStamped
from helpers.ros_probe import RELIABLE, Probe, stamped
from helpers.sample_bags import PERIOD_NS, write_sample_bag
from rclpy.qos import QoSProfile, ReliabilityPolicy

from dsposer_ros.launching import ProcessGraph
from dsposer_ros.ros.conversions import stamp_ns

FRAMES = 200
LEAD_S = 0.5
BEST_EFFORT = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)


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


FRAMES_1X = 45  # 1.5 s at 1x: best effort, so no faster than a reader keeps up


def _bag_and_a_first_reader(tmp_path, rclpy_context) -> tuple:
    """A short bag, a probe reading /hmd/pose best effort (-> first) and a list for a second."""
    bag = write_sample_bag(tmp_path / "bag", frames=FRAMES_1X)
    probe = Probe(rclpy_context)
    first: list[PoseStamped] = []
    late: list[PoseStamped] = []
    probe.node.create_subscription(PoseStamped, "/hmd/pose", first.append, BEST_EFFORT)
    return bag, probe, first, late


def test_a_subscriber_that_joins_a_moment_late_still_gets_the_first_messages(
    tmp_path, rclpy_context
) -> None:
    """The graph's processes are discovered one at a time: the player waits until no subscriber
    has joined for `wait_settle_s` before it plays, so a best-effort reader found second (it
    would drop anything sent before it matched) misses nothing."""
    bag, probe, first, late = _bag_and_a_first_reader(tmp_path, rclpy_context)
    with ProcessGraph(tmp_path / "logs") as graph:
        player = graph.start("bag_player", {
            "bag": str(bag), "rate": 1.0, "topics": ["/hmd/pose"], "wait_for_subscribers_s": 20.0,
            "wait_settle_s": 2.0,
        })  # fmt: skip
        assert probe.spin_until(lambda: probe.node.count_publishers("/hmd/pose") > 0, 30)
        probe.spin_for(0.2)
        probe.node.create_subscription(
            PoseStamped, "/hmd/pose", late.append, BEST_EFFORT
        )
        assert probe.spin_until(lambda: player.popen.poll() is not None, 30), player.log()
        probe.spin_for(0.3)
    probe.close()
    assert len(first) == FRAMES_1X and len(late) == FRAMES_1X, (len(first), len(late))


def test_the_player_waits_for_as_many_subscribers_as_asked(tmp_path, rclpy_context) -> None:
    """Two nodes on one best-effort topic, the second subscribing seconds after the first (a
    model loading on a busy machine): the settle time alone would start the bag without it;
    `wait_min_subscribers: 2` holds the bag until it is there, so it misses nothing."""
    bag, probe, first, late = _bag_and_a_first_reader(tmp_path, rclpy_context)
    with ProcessGraph(tmp_path / "logs") as graph:
        player = graph.start("bag_player", {
            "bag": str(bag), "rate": 1.0, "topics": ["/hmd/pose"], "wait_for_subscribers_s": 30.0,
            "wait_settle_s": 0.3, "wait_min_subscribers": 2,
        })  # fmt: skip
        assert probe.spin_until(lambda: probe.node.count_publishers("/hmd/pose") > 0, 30)
        probe.spin_for(2.0)  # several settle times with one subscriber: still waiting
        assert not first, "played with one subscriber of the two asked for"
        probe.node.create_subscription(PoseStamped, "/hmd/pose", late.append, BEST_EFFORT)
        assert probe.spin_until(lambda: player.popen.poll() is not None, 30), player.log()
        probe.spin_for(0.3)
    probe.close()
    assert len(first) == FRAMES_1X and len(late) == FRAMES_1X, (len(first), len(late))
    assert "starting with" not in player.log()


def replay_paced(tmp_path, probe, bag, progress_topics: list[str], stall_timeout_s: float,
                 timeout_s: float) -> str:  # fmt: skip
    """Play `bag`'s head poses as fast as the probe's answers on `progress_topics` allow; ->
    the player's log, once it has ended well."""
    with ProcessGraph(tmp_path / "logs") as graph:
        player = graph.start("bag_player", {
            "bag": str(bag), "rate": 0.0, "topics": ["/hmd/pose"], "wait_for_subscribers_s": 20.0,
            "flow.progress_topics": progress_topics,
            "flow.max_lead_s": [LEAD_S], "flow.stall_timeout_s": stall_timeout_s,
        })  # fmt: skip
        assert probe.spin_until(lambda: player.popen.poll() is not None, timeout_s), player.log()
        assert player.popen.returncode == 0, player.log()
        probe.spin_for(0.3)
    return player.log()


def test_a_topic_that_stops_answering_does_not_stall_the_others(tmp_path, rclpy_context) -> None:
    """A node downstream dies (its topic goes quiet) while the rest of the graph answers: the
    player stalls once, then goes on paced by the topics that answer (a restarted node needs a
    steady stream to fill its window), and waits on the quiet topic again once it answers."""
    bag = write_sample_bag(tmp_path / "bag", frames=FRAMES)
    probe = Probe(rclpy_context)
    every = probe.publisher(HandObservations, "/test/every_frame")
    windows = probe.publisher(HandObservations, "/test/windows")
    poses: list[PoseStamped] = []

    def on_pose(msg: PoseStamped) -> None:
        poses.append(msg)
        every.publish(stamped(HandObservations(), stamp_ns(msg.header.stamp)))
        if len(poses) <= 40 or len(poses) >= 150:  # dead from frame 41 to 149, then back
            windows.publish(stamped(HandObservations(), stamp_ns(msg.header.stamp)))

    probe.node.create_subscription(PoseStamped, "/hmd/pose", on_pose, RELIABLE)
    log = replay_paced(tmp_path, probe, bag, ["/test/every_frame", "/test/windows"], 1.0, 60)
    assert len(poses) == FRAMES
    assert "stopped answering" in log and "['/test/windows']" in log, log
    # one stall: the player did not go back to waiting on the quiet topic at each answer of the
    # other (that made it stall every flow.stall_timeout_s while the node was away)
    assert "1 so far" in log and "2 so far" not in log, log
    probe.close()


def test_a_restarted_node_is_not_waited_for_until_the_stall_timeout(
    tmp_path, rclpy_context
) -> None:
    """A node killed and started again: its new publisher shows, the old one stays matched (a
    killed participant's lease runs on), and it answers only once it has input, as does the node
    after it. The player plays on at once instead of stalling flow.stall_timeout_s (here 60 s)
    on either, and waits on them again once they answer."""
    bag = write_sample_bag(tmp_path / "bag", frames=FRAMES)
    probe = Probe(rclpy_context)
    every = probe.publisher(HandObservations, "/test/every_frame")
    windows = {"pub": probe.publisher(HandObservations, "/test/windows")}
    bodies = probe.publisher(HandObservations, "/test/bodies")  # after the restarted node
    poses: list[PoseStamped] = []

    def start_again() -> None:  # a new node, 0.3 s after the old one "died" (still matched)
        restart.cancel()
        windows["pub"] = probe.publisher(HandObservations, "/test/windows")
        windows["new"] = True

    restart = probe.node.create_timer(0.3, start_again)
    restart.cancel()

    def on_pose(msg: PoseStamped) -> None:
        poses.append(msg)
        every.publish(stamped(HandObservations(), stamp_ns(msg.header.stamp)))
        if len(poses) == 41:
            restart.reset()
        # the new node answers once it has had input for a while
        if len(poses) <= 40 or (windows.get("new") and len(poses) >= 60):
            windows["pub"].publish(stamped(HandObservations(), stamp_ns(msg.header.stamp)))
            bodies.publish(stamped(HandObservations(), stamp_ns(msg.header.stamp)))

    probe.node.create_subscription(PoseStamped, "/hmd/pose", on_pose, RELIABLE)
    topics = ["/test/every_frame", "/test/windows", "/test/bodies"]
    log = replay_paced(tmp_path, probe, bag, topics, 60.0, 40)
    assert len(poses) == FRAMES
    assert "a node restarted" in log and "a new publisher on ['/test/windows']" in log, log
    assert "'/test/bodies'" in log and "1 so far" in log and "2 so far" not in log, log
    assert "stopped answering" not in log, log
    probe.close()

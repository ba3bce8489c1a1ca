"""The recorder as a real process: messages before /clock, SIGKILL, SIGINT, recorded QoS."""

from __future__ import annotations

import time
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from dsposer_ros.bags.io import BagReader
from dsposer_ros.bags.reindex import reindex
from dsposer_ros.bags.typestore import definition
from dsposer_ros.launching import ProcessGraph, wait_until

T0_NS = 1_700_000_000_000_000_000
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def no_note(text: str) -> None:
    raise AssertionError(f"unexpected note: {text}")


def quiet_reader(bag: Path) -> BagReader:
    return BagReader(bag, on_note=lambda _: None)


def count_in(bag: Path) -> int:
    try:
        return sum(1 for _ in quiet_reader(bag).messages())
    except Exception:  # not written yet
        return -1


class Publisher:
    def __init__(self, context, topic: str, qos: QoSProfile | int = 100) -> None:
        self.node = rclpy.create_node("test_publisher", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.pub = self.node.create_publisher(String, topic, qos)
        self.clock = self.node.create_publisher(Clock, "/clock", 10)

    def send(self, text: str) -> None:
        self.pub.publish(String(data=text))
        self.executor.spin_once(timeout_sec=0.0)

    def send_clock(self, ns: int) -> None:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(ns, 1_000_000_000)
        self.clock.publish(msg)

    def wait_for_recorder(self, timeout_s: float = 20.0) -> None:
        assert wait_until(lambda: self.pub.get_subscription_count() > 0, timeout_s)

    def delivered(self) -> None:
        assert self.pub.wait_for_all_acked(rclpy.duration.Duration(seconds=5.0))


def test_messages_before_the_first_clock_get_its_time(tmp_path: Path, rclpy_context) -> None:
    out = tmp_path / "bag"
    pub = Publisher(rclpy_context, "/test/early")
    with ProcessGraph(tmp_path / "logs") as graph:
        recorder = graph.start(
            "bag_recorder", {"output": str(out), "topics": ["/test/early"], "use_sim_time": True}
        )
        pub.wait_for_recorder()
        for i in range(5):  # no /clock exists yet: the recorder's clock reads 0
            pub.send(f"early {i}")
        pub.delivered()
        time.sleep(0.5)
        for i in range(5):
            pub.send_clock(T0_NS + i * 10_000_000)
            time.sleep(0.05)
            pub.send(f"late {i}")
        pub.delivered()
        assert wait_until(lambda: count_in(out) == 10, 10.0)
        assert graph.stop(recorder) == 0  # SIGINT
    log = recorder.log()
    assert "Failed to publish" not in log and "Traceback" not in log
    with BagReader(out, on_note=no_note) as bag:
        messages = list(bag.messages())
        assert bag.start_time_ns >= T0_NS
    texts = [m.data for m in messages]
    assert [t[8:].rstrip(b"\x00").decode() for t in texts[:5]] == [f"early {i}" for i in range(5)]
    assert all(m.log_time_ns >= T0_NS for m in messages)
    assert len({m.log_time_ns for m in messages[:5]}) == 1  # all held until the same first time
    assert "nanoseconds_since_epoch: 0\n" not in (out / "metadata.yaml").read_text()


def test_sigkill_keeps_everything_flushed(tmp_path: Path, rclpy_context, capsys) -> None:
    out = tmp_path / "bag"
    pub = Publisher(rclpy_context, "/test/counter")
    with ProcessGraph(tmp_path / "logs") as graph:
        recorder = graph.start("bag_recorder", {"output": str(out), "topics": ["/test/counter"]})
        pub.wait_for_recorder()
        for i in range(60):
            pub.send(f"message {i}")
            time.sleep(0.02)
        pub.delivered()
        # No further message is needed to get these to disk: the periodic flush does it.
        assert wait_until(lambda: count_in(out) == 60, 10.0)
        recorder.popen.kill()  # SIGKILL: no footer, no final metadata.yaml
        assert recorder.popen.wait(10) == -9
    capsys.readouterr()
    with BagReader(out) as bag:
        got = [m.data[8:].rstrip(b"\x00").decode() for m in bag.messages()]
        assert bag.recovered
    assert "not closed properly" in capsys.readouterr().err
    assert got == [f"message {i}" for i in range(60)]
    summary, problems = reindex(out)
    assert problems == [] and "60 messages" in summary
    with BagReader(out, on_note=no_note) as bag:
        assert bag.message_count == 60 and not bag.recovered


def test_offered_qos_is_recorded_and_replayed(tmp_path: Path, rclpy_context) -> None:
    out = tmp_path / "bag"
    pub = Publisher(rclpy_context, "/test/latched", LATCHED)
    pub.send("latched once")  # before the recorder exists: it must ask for transient local
    with ProcessGraph(tmp_path / "logs") as graph:
        recorder = graph.start("bag_recorder", {"output": str(out), "topics": ["/test/latched"]})
        assert wait_until(lambda: count_in(out) == 1, 20.0)
        assert graph.stop(recorder) == 0
    info = quiet_reader(out).topics()["/test/latched"]
    assert [q.durability for q in info.offered_qos] == ["transient_local"]
    assert info.type_hash == definition("std_msgs/msg/String")[1]
    with ProcessGraph(tmp_path / "logs") as graph:
        player = graph.start("bag_player", {"bag": str(out), "wait_for_subscribers_s": 30.0})

        def offered() -> list:
            pub.executor.spin_once(timeout_sec=0.05)
            return pub.node.get_publishers_info_by_topic("/test/latched")

        assert wait_until(lambda: any(i.node_name == "bag_player" for i in offered()), 20.0)
        players = [i for i in offered() if i.node_name == "bag_player"]
        assert players[0].qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        graph.stop(player)

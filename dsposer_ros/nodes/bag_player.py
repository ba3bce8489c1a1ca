"""Bag player: publishes a bag's messages as recorded (raw CDR), with /clock for use_sim_time.

What `ros2 bag play` does where rosbag2 is missing: original timing scaled by `rate` (rate <= 0:
as fast as possible), optional loop (the clock then jumps back; downstream nodes reset), optional
wait for subscribers so a test or a demo loses no first message. Exits when the bag is done
unless `loop` is set.
"""

from __future__ import annotations

import sys
import threading
import time

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from rosgraph_msgs.msg import Clock

from dsposer_ros.bags.io import BagMessage, BagReader
from dsposer_ros.errors import DsposerError
from dsposer_ros.ros.bag_qos import replay_profile
from dsposer_ros.ros.diagnostics import DiagnosticsReporter
from dsposer_ros.ros.msg_types import message_class
from dsposer_ros.ros.node_main import run_node
from dsposer_ros.ros.params import declare

LATCHED_TOPICS = ("/tf_static",)


class BagPlayer(Node):
    def __init__(self) -> None:
        super().__init__("bag_player")
        self.bag_path = declare(self, "bag", "", "Bag to play: rosbag2 folder or .mcap file.")
        self.rate = declare(self, "rate", 1.0, "Speed factor; <= 0 plays as fast as possible.")
        self.loop = declare(self, "loop", False, "Start again at the end (the clock jumps back).")
        self.only_topics = declare(
            self, "topics", [], "Topics to play; empty plays all.", string_array=True
        )
        self.publish_clock = declare(self, "publish_clock", True, "Publish /clock from bag time.")
        self.wait_for_subscribers_s = declare(
            self,
            "wait_for_subscribers_s",
            0.0,
            "Wait up to this long until every played topic has a subscriber.",
            min_value=0.0,
        )
        self.start_delay_s = declare(
            self, "start_delay_s", 0.0, "Pause before the first message.", min_value=0.0
        )
        self.queue_depth = declare(
            self, "queue_depth", 1000, "Publisher history depth (reliable).", min_value=1
        )
        self.diagnostics = DiagnosticsReporter(self)
        self.exit_code = 0
        self._done = threading.Event()
        self._stop = threading.Event()
        self._topic_publishers: dict[str, object] = {}
        self._clock_pub = self.create_publisher(Clock, "/clock", QoSProfile(depth=10))
        try:
            self._reader = BagReader(self.bag_path, on_note=self.get_logger().warning)
            self._create_publishers()
        except DsposerError as err:
            self.diagnostics.error(str(err))  # logs it too
            self.exit_code = 1
            self._done.set()
            return
        self._thread = threading.Thread(target=self._play, name="bag_player", daemon=True)
        self._thread.start()

    def _create_publishers(self) -> None:
        wanted = set(self.only_topics)
        for info in self._reader.topics().values():
            if wanted and info.topic not in wanted:
                continue
            qos = replay_profile(info.offered_qos, self.queue_depth)
            if info.topic in LATCHED_TOPICS:  # bags that did not record their QoS
                qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
            self._topic_publishers[info.topic] = self.create_publisher(
                message_class(info.msgtype), info.topic, qos
            )
        missing = wanted - set(self._topic_publishers)
        if missing:
            self.get_logger().warning(f"topics not in the bag: {sorted(missing)}")
        self.get_logger().info(
            f"playing {self.bag_path}: {self._reader.message_count} messages on "
            f"{len(self._topic_publishers)} topics at rate {self.rate}"
        )

    def finished(self) -> bool:
        return self._done.is_set()

    def close(self) -> None:
        self._stop.set()

    def _wait_for_subscribers(self) -> None:
        deadline = time.monotonic() + self.wait_for_subscribers_s
        while time.monotonic() < deadline and not self._stop.is_set():
            if all(p.get_subscription_count() > 0 for p in self._topic_publishers.values()):
                return
            time.sleep(0.05)
        lonely = [t for t, p in self._topic_publishers.items() if p.get_subscription_count() == 0]
        if lonely:
            self.get_logger().warning(f"starting without subscribers on {lonely}")

    def _play(self) -> None:
        try:
            if self.wait_for_subscribers_s > 0:
                self._wait_for_subscribers()
            time.sleep(self.start_delay_s)
            while not self._stop.is_set():
                self._play_once()
                if not self.loop:
                    break
                self.get_logger().info("looping: bag time jumps back to the start")
        except DsposerError as err:
            self.diagnostics.error(f"playback stopped: {err}")
            self.exit_code = 1
        finally:
            self._flush()
            self.diagnostics.publish()
            self._done.set()

    def _flush(self) -> None:
        """Reliable messages still in flight die with the process: wait until they are acked."""
        for topic, publisher in self._topic_publishers.items():
            if not publisher.wait_for_all_acked(Duration(seconds=5.0)):
                self.get_logger().warning(f"{topic}: not every subscriber acknowledged in 5 s")

    def _play_once(self) -> None:
        topics = list(self._topic_publishers)
        wall_start = time.monotonic()
        bag_start: int | None = None
        for message in self._reader.messages(topics):
            if self._stop.is_set():
                return
            if bag_start is None:
                bag_start = message.log_time_ns
            if self.rate > 0:
                due = wall_start + (message.log_time_ns - bag_start) * 1e-9 / self.rate
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            self._publish(message)
        self.get_logger().info(f"played {self.diagnostics.counts['played']} messages")

    def _publish(self, message: BagMessage) -> None:
        if self.publish_clock:
            clock = Clock()
            clock.clock.sec, clock.clock.nanosec = divmod(message.log_time_ns, 1_000_000_000)
            self._clock_pub.publish(clock)
        self._topic_publishers[message.topic].publish(message.data)
        self.diagnostics.count("played")


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(BagPlayer, args))


if __name__ == "__main__":
    main()

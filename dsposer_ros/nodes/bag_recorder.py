"""Bag recorder: writes chosen topics (or every topic it discovers) to a new rosbag2 MCAP bag.

Messages are stored as the raw CDR bytes that arrived, so a play -> record round trip is
byte-identical. The log time is the node's clock at reception; with use_sim_time it is the sim
time of the newest /clock tick published before the message (by the DDS source timestamps, see
bags/sim_log_time.py), so replayed bags keep their timeline exactly, however late the executor
takes a message. Messages published before the first /clock are logged at the first valid clock
time, so a bag never starts in 1970; those still without a clock when recording stops are
dropped with a warning.
The QoS of each subscription follows the publishers' (best effort if any publisher is), and
their offered profiles and type hash go into the bag, as `ros2 bag record` does.

Every `flush_period_s` the current chunk is closed and handed to the OS: a recorder killed with
SIGKILL loses at most that much (the readers and `dsposer reindex` recover the rest).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import rclpy.logging
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rosgraph_msgs.msg import Clock

from dsposer_ros.bags.io import BagWriter
from dsposer_ros.bags.sim_log_time import SimLogTimes
from dsposer_ros.errors import DsposerError
from dsposer_ros.ros.bag_qos import offered_qos
from dsposer_ros.ros.diagnostics import DiagnosticsReporter
from dsposer_ros.ros.msg_types import message_class
from dsposer_ros.ros.node_main import run_node
from dsposer_ros.ros.params import declare, steady_timer

# Never worth recording: the graph's own chatter.
SKIPPED_TOPICS = ("/rosout", "/parameter_events")
# At most this many messages wait for the first /clock; more are dropped (and counted).
MAX_HELD_MESSAGES = 10_000


class BagRecorder(Node):
    def __init__(self) -> None:
        super().__init__("bag_recorder")
        self.output = declare(self, "output", "", "New bag folder to write (must not exist).")
        self.topics = declare(
            self,
            "topics",
            [],
            "Topics to record; empty records every topic seen.",
            string_array=True,
        )
        self.overwrite = declare(self, "overwrite", False, "Replace an existing bag at output.")
        self.discovery_period_s = declare(
            self, "discovery_period_s", 0.5, "How often to look for new topics.", min_value=0.05
        )
        self.max_messages = declare(
            self, "max_messages", 0, "Stop after this many messages (0: never).", min_value=0
        )
        self.flush_period_s = declare(
            self,
            "flush_period_s",
            0.5,
            "Close the chunk and flush the file this often: what a crash can lose.",
            min_value=0.05,
        )
        self.diagnostics = DiagnosticsReporter(self)
        self.exit_code = 0
        self._recorded_topics: dict[str, object] = {}
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        self._log_times: SimLogTimes[tuple[str, bytes]] = SimLogTimes()
        self._writer: BagWriter | None = None
        self._done = False
        if not self.output:
            self._fail("parameter 'output' is empty: where should the bag go?")
            return
        try:
            self._writer = BagWriter(Path(self.output), overwrite=self.overwrite)
        except DsposerError as err:
            self._fail(str(err))
            return
        self.get_logger().info(f"recording {self.topics or 'every topic'} to {self.output}")
        if self._sim_time:
            self.create_subscription(Clock, "/clock", self._on_clock_tick, QoSProfile(depth=1000))
        self._discover()
        steady_timer(self, self.discovery_period_s, self._discover)
        steady_timer(self, self.flush_period_s, self._flush)

    def _fail(self, text: str) -> None:
        self.diagnostics.error(text)
        self.exit_code = 1
        self._done = True

    def finished(self) -> bool:
        return self._done

    def _discover(self) -> None:
        wanted = set(self.topics)
        for topic, types in self.get_topic_names_and_types():
            if topic in self._recorded_topics or topic in SKIPPED_TOPICS:
                continue
            if wanted and topic not in wanted:
                continue
            if len(types) != 1:
                self.diagnostics.drop("topic with several types", topic)
                continue
            self._subscribe(topic, types[0])

    def _qos_for(self, topic: str) -> QoSProfile:
        infos = self.get_publishers_info_by_topic(topic)
        best_effort = any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos)
        latched = bool(infos) and all(
            i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos
        )
        reliability = ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=1000,
            reliability=reliability,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        )

    def _subscribe(self, topic: str, msgtype: str) -> None:
        assert self._writer is not None
        publishers = self.get_publishers_info_by_topic(topic)
        type_hashes = {str(p.topic_type_hash) for p in publishers}
        try:
            cls = message_class(msgtype)
            self._writer.add_topic(
                topic,
                msgtype,
                # A hash the publishers agree on is the one they use; else the local definition's.
                rihs01=type_hashes.pop() if len(type_hashes) == 1 else None,
                offered_qos=tuple(offered_qos(p.qos_profile) for p in publishers),
            )
        except DsposerError as err:
            self.diagnostics.drop("type not recordable", f"{topic}: {err}")
            self._recorded_topics[topic] = None
            return

        guarded = self.diagnostics.guard(self._write)

        # Two parameters, so that rclpy passes the MessageInfo (its source timestamp).
        def on_message(data: bytes, info: dict[str, Any], topic: str = topic) -> None:
            self.diagnostics.received(topic)
            guarded(topic, data, info)

        qos = self._qos_for(topic)
        self._recorded_topics[topic] = self.create_subscription(
            cls, topic, on_message, qos, raw=True
        )
        # the QoS follows the publishers seen now (one best-effort one makes it best effort)
        kind = "best effort" if qos.reliability == ReliabilityPolicy.BEST_EFFORT else "reliable"
        self.get_logger().info(f"recording {topic} ({msgtype}, {kind})")
        self.diagnostics.set_value("state", f"recording {len(self._recorded_topics)} topics")

    def _write(self, topic: str, data: bytes, info: dict[str, Any]) -> None:
        if self._writer is None or self._done:
            return
        if not self._sim_time:
            self._record(topic, data, self.get_clock().now().nanoseconds)
            return
        if self._log_times.waiting >= MAX_HELD_MESSAGES:
            self.diagnostics.drop("waiting for /clock, too many held", topic)
            return
        source_ns = int(info.get("source_timestamp", 0)) or time.time_ns()
        for stamp_ns, (t, d) in self._log_times.add(source_ns, time.monotonic_ns(), (topic, data)):
            self._record(t, d, stamp_ns)

    def _on_clock_tick(self, msg: Clock, info: dict[str, Any]) -> None:
        sim_ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
        source_ns = int(info.get("source_timestamp", 0)) or time.time_ns()
        for stamp_ns, (t, d) in self._log_times.add_tick(source_ns, sim_ns):
            self._record(t, d, stamp_ns)

    def _record(self, topic: str, data: bytes, stamp_ns: int, stop_at_max: bool = True) -> None:
        if self._writer is None or (self._done and stop_at_max):
            return
        self._writer.write_raw(topic, data, stamp_ns)
        self.diagnostics.count("recorded")
        if self.max_messages and self.diagnostics.counts["recorded"] >= self.max_messages:
            self._done = True

    def _flush(self) -> None:
        if self._writer is None:
            return
        for stamp_ns, (t, d) in self._log_times.expire(time.monotonic_ns()):
            self._record(t, d, stamp_ns)
        self._writer.flush()

    def close(self) -> None:
        if self._writer is None:
            return
        # After Ctrl-C the context is gone; the node's logger would fail to publish to /rosout.
        logger = self.get_logger() if self.context.ok() else _closing_logger(self)
        for stamp_ns, (t, d) in self._log_times.drain():
            self._record(t, d, stamp_ns, stop_at_max=False)
        if self._log_times.waiting:
            logger.warning(
                f"{self._log_times.waiting} messages came before any /clock and were not recorded"
            )
        self._writer.close()
        logger.info(f"wrote {self.diagnostics.counts['recorded']} messages to {self.output}")
        self._writer = None


def _closing_logger(node: Node) -> rclpy.logging.RcutilsLogger:
    """A logger that prints like the node's but is not tied to its (shut down) /rosout."""
    return rclpy.logging.get_logger(f"{node.get_name()}.closed")


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(BagRecorder, args))


if __name__ == "__main__":
    main()

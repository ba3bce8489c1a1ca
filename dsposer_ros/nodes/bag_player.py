"""Bag player: publishes a bag's messages as recorded (raw CDR), with /clock for use_sim_time.

What `ros2 bag play` does where rosbag2 is missing: original timing scaled by `rate` (rate <= 0:
as fast as possible), optional loop (the clock then jumps back; downstream nodes reset), optional
wait for subscribers (on every played topic, or on `wait_for_topics`) so a test or a demo loses no
first message. Exits when the bag is done unless `loop` is set.

Flow control (`flow.progress_topics`): the player reads the header stamps the graph publishes on
those topics and keeps its bag time at most `flow.max_lead_s` ahead of the graph's answer on each
(dsposer_ros/bags/pacing.py), so a replay as fast as possible goes as fast as the graph can take
and no queue overflows: the graph computes what it computes at 1x. If the graph stops answering
on a topic for `flow.stall_timeout_s`, the player warns and plays on without waiting for that
topic until it answers again; the topics that still answer go on pacing it. When a progress topic
gains a publisher (a node restarted), the topics holding playback up are not waited for at once.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from dsposer_ros.bags.io import BagMessage, BagReader
from dsposer_ros.bags.pacing import LeadLimiter
from dsposer_ros.errors import DsposerError
from dsposer_ros.ros.bag_qos import replay_profile
from dsposer_ros.ros.diagnostics import DiagnosticsReporter
from dsposer_ros.ros.msg_types import message_class
from dsposer_ros.ros.node_main import run_node
from dsposer_ros.ros.params import declare

LATCHED_TOPICS = ("/tf_static",)
# After a node restarted, a progress topic that has not answered for this long is taken to be
# after it in the chain (it cannot answer before the new node has input); the others answer
# every frame well within it.
RESTART_GRACE_S = 0.25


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
            "Wait up to this long until every played topic (or every wait_for_topics topic) has "
            "a subscriber, and every flow.progress_topics topic a publisher.",
            min_value=0.0,
        )
        self.wait_settle_s = declare(
            self, "wait_settle_s", 0.5,
            "Then wait until no subscriber has joined for this long: the graph's other "
            "processes are discovered one by one, and a best-effort reader found late loses "
            "the first messages.",
            min_value=0.0,
        )  # fmt: skip
        self.wait_min_subscribers = declare(
            self, "wait_min_subscribers", 1,
            "Subscribers each waited topic must have before playing (e.g. 2 when two nodes take "
            "the same best-effort images: with 1 the second, matched late, loses the first).",
            min_value=1, max_value=1000,
        )  # fmt: skip
        self.wait_for_topics = declare(
            self, "wait_for_topics", [],
            "Played topics to wait for subscribers on; empty: every played topic.",
            string_array=True,
        )  # fmt: skip
        self.progress_topics = declare(
            self, "flow.progress_topics", [],
            "Flow control: topics whose header stamps say how far the graph has got (e.g. "
            "/hands/observations, /hands/imputed); empty: no flow control.",
            string_array=True,
        )  # fmt: skip
        self.max_lead_s = declare(
            self, "flow.max_lead_s", [1.0],
            "Flow control: play at most this much bag time ahead of the graph's answer on each "
            "progress topic (one value per topic, or one for all); more than the longest the "
            "topic goes without an answer (a stride for windows), small for per-frame answers.",
        )  # fmt: skip
        self.pause_s = declare(
            self, "flow.pause_s", 0.25,
            "Flow control: after a pause in the bag longer than this the lead counts afresh "
            "(nodes reset at gaps and never answer the frames before them).",
            min_value=0.0,
        )  # fmt: skip
        self.stall_timeout_s = declare(
            self, "flow.stall_timeout_s", 2.0,
            "Flow control: if a progress topic holding playback up gets no answer for this long "
            "(steady time), play on without waiting for it until it answers again.",
            min_value=0.1,
        )  # fmt: skip
        self.start_delay_s = declare(
            self, "start_delay_s", 0.0, "Pause before the first message.", min_value=0.0
        )
        self.queue_depth = declare(
            self, "queue_depth", 1000, "Publisher history depth (reliable).", min_value=1
        )
        self.diagnostics = DiagnosticsReporter(self)
        self.exit_code = 0
        self.drain_on_stop = False  # Ctrl-C stops playback at once
        self._done = threading.Event()
        self._stop = threading.Event()
        self._topic_publishers: dict[str, Any] = {}
        self._limiters: dict[str, LeadLimiter] = {}
        self._progress = threading.Condition()
        self._last_answer = time.monotonic()
        # progress topics that stopped answering: not waited for until they answer again (a node
        # that died and is starting again, a graph without a body model)
        self._stalled: set[str] = set()
        self._progress_subs: dict[str, Any] = {}
        # publishers each progress topic had at its last answer: one more while the graph is
        # silent is a node that restarted (a killed one's stays matched until its lease ends)
        self._publishers_at_answer: dict[str, int] = {}
        self._answered_at: dict[str, float] = {}  # steady time of each topic's last answer
        self._restart: tuple[float, list[str]] = (-float("inf"), [])  # when seen, which topics
        self._clock_ns: int | None = None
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
        with self._progress:
            self._progress.notify_all()
        # The playback thread still uses the publishers (its acks, a last status): let it end
        # before the node is destroyed.
        thread = getattr(self, "_thread", None)
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=10.0)

    def _wait_for_subscribers(self) -> None:
        waited = {
            t: p
            for t, p in self._topic_publishers.items()
            if not self.wait_for_topics or t in self.wait_for_topics
        }
        deadline = time.monotonic() + self.wait_for_subscribers_s
        counts: tuple[int, ...] = ()
        steady_since = time.monotonic()
        while time.monotonic() < deadline and not self._stop.is_set():
            now_counts = tuple(p.get_subscription_count() for p in waited.values())
            if now_counts != counts:
                counts, steady_since = now_counts, time.monotonic()
            steady = time.monotonic() - steady_since >= self.wait_settle_s
            if steady and all(n >= self.wait_min_subscribers for n in counts):
                return
            time.sleep(0.05)
        lonely = [t for t, p in waited.items() if p.get_subscription_count() == 0]
        if lonely:
            self.get_logger().warning(f"starting without subscribers on {lonely}")
        short = [t for t, p in waited.items()
                 if 0 < p.get_subscription_count() < self.wait_min_subscribers]  # fmt: skip
        if short:
            self.get_logger().warning(
                f"starting with fewer than {self.wait_min_subscribers} subscribers on {short}"
            )

    # -- flow control ----------------------------------------------------------------------

    def _subscribe_progress(self) -> None:
        """Subscribe to each progress topic once its publisher is there (its type comes from
        the graph)."""
        leads = list(self.max_lead_s)
        if len(leads) == 1:
            leads *= len(self.progress_topics)
        if len(leads) != len(self.progress_topics) or min(leads) <= 0:
            self.get_logger().error(
                f"flow.max_lead_s {list(self.max_lead_s)}: give one positive value, or one per "
                f"flow.progress_topics topic; using {max(leads, default=1.0)} s for each"
            )
            leads = [max(max(leads, default=1.0), 0.01)] * len(self.progress_topics)
        lead_of = dict(zip(self.progress_topics, leads, strict=True))
        deadline = time.monotonic() + max(self.wait_for_subscribers_s, 1.0)
        pending = set(self.progress_topics)
        subscriptions = []
        while pending and not self._stop.is_set():
            types = dict(self.get_topic_names_and_types())
            for topic in sorted(pending):
                if len(types.get(topic, [])) == 1:
                    subscriptions.append(
                        self._subscribe_one(topic, types[topic][0], lead_of[topic])
                    )
                    pending.discard(topic)
            if not pending or time.monotonic() > deadline:
                break
            time.sleep(0.05)
        if pending:
            self.get_logger().warning(f"no flow control on {sorted(pending)}: no publisher")
        while time.monotonic() < deadline and not self._stop.is_set():
            if all(s.get_publisher_count() > 0 for s in subscriptions):
                break
            time.sleep(0.05)
        time.sleep(0.2)  # matching completes on the publishers' side a moment later
        with self._progress:  # the graph's publishers as matched now, before any answer
            for topic, sub in self._progress_subs.items():
                self._publishers_at_answer[topic] = sub.get_publisher_count()
        if self._limiters:
            leads = {t: lim.max_lead_ns / 1e9 for t, lim in self._limiters.items()}
            self.get_logger().info(f"flow control: at most this many s ahead of each: {leads}")

    def _subscribe_one(self, topic: str, msgtype: str, lead_s: float) -> Any:
        infos = self.get_publishers_info_by_topic(topic)
        best_effort = any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos)
        reliability = ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE
        qos = QoSProfile(depth=100, reliability=reliability)
        self._limiters[topic] = LeadLimiter(int(lead_s * 1e9), int(self.pause_s * 1e9))

        def on_answer(msg: Any, topic: str = topic) -> None:
            stamp = msg.header.stamp
            with self._progress:
                self._limiters[topic].answered(stamp.sec * 1_000_000_000 + stamp.nanosec)
                self._last_answer = time.monotonic()
                self._stalled.discard(topic)
                self._answered_at[topic] = self._last_answer
                sub = self._progress_subs.get(topic)
                if sub is not None:
                    self._publishers_at_answer[topic] = sub.get_publisher_count()
                self._progress.notify_all()

        sub = self.create_subscription(
            message_class(msgtype), topic, self.diagnostics.guard(on_answer), qos
        )
        self._progress_subs[topic] = sub
        self._publishers_at_answer[topic] = sub.get_publisher_count()  # matched later: above
        return sub

    def _restarted(self) -> list[str]:
        """Progress topics with more publishers than at their last answer or at the last look
        (a node that stopped cleanly left first): each restart is seen once."""
        out = []
        for topic, sub in self._progress_subs.items():
            now = sub.get_publisher_count()
            if now > self._publishers_at_answer[topic]:
                out.append(topic)
            self._publishers_at_answer[topic] = now
        return out

    def _quiet_since_restart(self, blocking: list[str]) -> list[str]:
        """Of the topics holding playback up: the restarted ones, and those that have not
        answered for RESTART_GRACE_S since (downstream of it; the others answer meanwhile)."""
        restarted = self._restarted()
        now = time.monotonic()
        if restarted:
            self._restart = (now, restarted)
        seen_at, who = self._restart
        if now - seen_at > self.stall_timeout_s:
            return []  # long past: the stall rule decides
        grace_over = now - seen_at >= RESTART_GRACE_S
        return [t for t in blocking
                if t in who or (grace_over and self._answered_at.get(t, 0.0) < seen_at)]

    def _wait_for_graph(self, log_time_ns: int) -> float:
        """Block until every progress topic allows this message; -> seconds waited."""
        start = time.monotonic()
        with self._progress:
            while not self._stop.is_set():
                blocking = sorted(t for t, lim in self._limiters.items()
                                  if t not in self._stalled and not lim.may_play(log_time_ns))
                if not blocking:
                    break
                quiet = self._quiet_since_restart(blocking)
                if quiet:
                    # The new node answers only once it has input, and the nodes after it only
                    # after it: waiting for them would stall the replay for flow.stall_timeout_s
                    # after every restart.
                    self._stalled.update(quiet)
                    self.diagnostics.drop(
                        "flow control: a node restarted; playing on without waiting for the "
                        "topics it holds up until they answer again",
                        f"a new publisher on {self._restart[1]}; not waiting for {quiet}",
                    )  # fmt: skip
                    continue
                silent = time.monotonic() - max(self._last_answer, start)
                if silent >= self.stall_timeout_s:
                    # only these: the topics that still answer keep pacing the replay (a restarted
                    # node needs a steady stream, not one paused at each stall)
                    self._stalled.update(blocking)
                    self.diagnostics.drop(
                        "flow control: the graph stopped answering; playing on without waiting "
                        "for those topics until they answer again",
                        f"no answer on {blocking} for {self.stall_timeout_s} s",
                    )  # fmt: skip
                    break
                # short waits: a restarted node shows only as a new publisher, not a notification
                self._progress.wait(min(self.stall_timeout_s - silent, 0.1))
            for limiter in self._limiters.values():
                limiter.played(log_time_ns)
        return time.monotonic() - start

    # -- playback --------------------------------------------------------------------------

    def _play(self) -> None:
        try:
            self.diagnostics.set_value("state", "waiting for subscribers")
            if self.wait_for_subscribers_s > 0:
                self._wait_for_subscribers()
            self.diagnostics.set_value("state", "playing")
            if self.progress_topics:
                self._subscribe_progress()
            time.sleep(self.start_delay_s)
            while not self._stop.is_set():
                with self._progress:
                    for limiter in self._limiters.values():
                        limiter.restart()
                self._play_once()
                if not self.loop:
                    break
                self.get_logger().info("looping: bag time jumps back to the start")
        except DsposerError as err:
            self.diagnostics.error(f"playback stopped: {err}")
            self.exit_code = 1
        finally:
            self._flush()
            self.diagnostics.set_value("state", "done" if self.exit_code == 0 else "failed")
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
            if self._limiters:
                # Time spent waiting for the graph does not count against the rate.
                wall_start += self._wait_for_graph(message.log_time_ns)
            if self.rate > 0:
                due = wall_start + (message.log_time_ns - bag_start) * 1e-9 / self.rate
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            self._publish(message)
        self.get_logger().info(f"played {self.diagnostics.counts['played']} messages")

    def _publish(self, message: BagMessage) -> None:
        # Once per bag time: messages recorded together need one tick, not one each.
        if self.publish_clock and message.log_time_ns != self._clock_ns:
            self._clock_ns = message.log_time_ns
            clock = Clock()
            clock.clock.sec, clock.clock.nanosec = divmod(message.log_time_ns, 1_000_000_000)
            self._clock_pub.publish(clock)
        self._topic_publishers[message.topic].publish(message.data)
        self.diagnostics.count("played")
        self.diagnostics.published(message.topic)


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(BagPlayer, args))


if __name__ == "__main__":
    main()

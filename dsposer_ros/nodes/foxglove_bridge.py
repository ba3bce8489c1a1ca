"""Foxglove live where foxglove_bridge is not installed (pip installs): the graph's topics over the
Foxglove WebSocket protocol (ros/foxglove_live.py: foxglove-sdk, CDR payloads, ros2msg schemas).

Like foxglove_bridge it looks for topics every `discovery_period_s` and advertises each one that
has a publisher (all of them, or those matching `topics`), and subscribes to a ROS topic only while
a Foxglove client subscribes to it, so an idle bridge costs nothing. Subscriptions are raw: the
CDR bytes go out as they arrived, with the node's clock at reception as log time (sim time under
use_sim_time; nothing is sent before the first /clock). Their QoS follows the publishers' (best
effort if any publisher is, latched where all are); a publisher with an incompatible QoS that
appears later makes the subscription best effort and volatile, which matches every publisher.
Binds 127.0.0.1:8765 unless `host` / `port` say otherwise: the protocol has no authentication.
"""

from __future__ import annotations

import sys
from typing import Any

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from dsposer_ros.errors import DsposerError
from dsposer_ros.resources import find_resource
from dsposer_ros.ros.diagnostics import DiagnosticsReporter
from dsposer_ros.ros.foxglove_live import (
    DEFAULT_HOST,
    DEFAULT_PORT,
    LAYOUT,
    FoxgloveLiveServer,
    TopicFilter,
)
from dsposer_ros.ros.msg_types import message_class
from dsposer_ros.ros.node_main import run_node
from dsposer_ros.ros.params import declare, steady_timer


class FoxgloveBridge(Node):
    def __init__(self) -> None:
        super().__init__("foxglove_bridge")
        host = declare(
            self,
            "host",
            DEFAULT_HOST,
            "Address the WebSocket server binds (127.0.0.1: this machine only; "
            "0.0.0.0: every interface, unauthenticated).",
            read_only=True,
        )
        port = declare(
            self,
            "port",
            DEFAULT_PORT,
            "TCP port of the WebSocket server (0: a free one, logged).",
            min_value=0,
            max_value=65535,
            read_only=True,
        )
        patterns = declare(
            self,
            "topics",
            [],
            "Regular expressions; a topic is served when one matches it whole. Empty: every topic.",
            string_array=True,
            read_only=True,
        )
        period_s = declare(
            self, "discovery_period_s", 0.5, "How often to look for new topics (s).", min_value=0.05
        )
        self.queue_depth = declare(self, "queue_depth", 10,
                                   "Messages each ROS subscription holds for the bridge.",
                                   min_value=1)  # fmt: skip
        self.exit_code = 0
        self._done = False
        self._closed = False
        self._ros_subscriptions: dict[str, Any] = {}
        self._fell_back: set[str] = set()
        self._refused: set[tuple[str, tuple[str, ...]]] = set()
        self._server: FoxgloveLiveServer | None = None
        self.diagnostics = DiagnosticsReporter(self)
        # Client (un)subscriptions arrive on the server's thread; the executor acts on them.
        self._wake = self.create_guard_condition(self.diagnostics.guard(self._sync_subscriptions))
        try:
            self._filter = TopicFilter(patterns)
            self._server = FoxgloveLiveServer(
                host, port, name="dsposer_ros", on_subscriptions_changed=self._wake_up
            )
        except DsposerError as err:
            self.diagnostics.error(str(err))
            self.exit_code, self._done = 1, True
            return
        self.get_logger().info(
            f"Foxglove WebSocket server on {self._server.url}: serving "
            f"{'topics matching ' + ', '.join(patterns) if patterns else 'every topic'}"
        )
        self.diagnostics.set_value("url", self._server.url)
        try:
            self.get_logger().info(f"Foxglove layout for this graph: {find_resource(LAYOUT)}")
        except DsposerError:
            pass  # an install without the layout still serves
        self._discover()
        steady_timer(self, period_s, self.diagnostics.guard(self._discover))

    def finished(self) -> bool:
        return self._done

    @property
    def server(self) -> FoxgloveLiveServer | None:
        return self._server

    def _wake_up(self) -> None:
        if not self._closed:
            self._wake.trigger()

    def _discover(self) -> None:
        if self._server is None:
            return
        served = self._server.topics
        for topic, types in self.get_topic_names_and_types():
            if topic in served or not self._filter(topic) or self.count_publishers(topic) == 0:
                continue
            if (topic, tuple(types)) in self._refused:
                continue
            try:
                if len(types) != 1:
                    raise DsposerError(f"several types {types}")
                message_class(types[0])  # raw subscriptions still need the type support
                self._server.advertise(topic, types[0])
            except DsposerError as err:
                self._refused.add((topic, tuple(types)))
                self.diagnostics.drop("topic not servable", f"{topic}: {err}")
                continue
            self.get_logger().info(f"serving {topic} ({types[0]})")
        for topic in served:
            if self.count_publishers(topic) == 0:  # the publishers are gone (our subscription
                self._unsubscribe(topic)  # alone keeps the name in the graph)
                self._server.unadvertise(topic)
                self._fell_back.discard(topic)
                self.get_logger().info(f"no publisher on {topic} any more: not serving it")
        self.diagnostics.set_value("topics served", len(self._server.topics))
        self._sync_subscriptions()

    def _sync_subscriptions(self) -> None:
        """Subscribe to the topics a client subscribes to, and only those."""
        if self._server is None or self._closed:
            return
        for topic, msgtype in self._server.topics.items():
            wanted = self._server.subscribed(topic)
            if wanted and topic not in self._ros_subscriptions:
                self._subscribe(topic, msgtype)
            elif not wanted and topic in self._ros_subscriptions:
                self._unsubscribe(topic)
        self.diagnostics.set_value("topics subscribed by clients", len(self._ros_subscriptions))

    def _qos_for(self, topic: str) -> QoSProfile:
        infos = self.get_publishers_info_by_topic(topic)
        best_effort = topic in self._fell_back or any(
            i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos
        )
        latched = (
            topic not in self._fell_back
            and bool(infos)
            and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
        )
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.queue_depth,
            reliability=ReliabilityPolicy.BEST_EFFORT
            if best_effort
            else ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        )

    def _subscribe(self, topic: str, msgtype: str) -> None:
        forward = self.diagnostics.guard(self._forward)

        def on_message(data: bytes, topic: str = topic) -> None:
            forward(topic, data)

        def on_incompatible(event: Any, topic: str = topic) -> None:
            if topic in self._fell_back:
                return
            self._fell_back.add(topic)
            self.get_logger().info(f"a publisher on {topic} offers another QoS: best effort now")
            self._unsubscribe(topic)
            self._sync_subscriptions()

        events = SubscriptionEventCallbacks(
            incompatible_qos=self.diagnostics.guard(on_incompatible)
        )
        self._ros_subscriptions[topic] = self.create_subscription(
            message_class(msgtype), topic, on_message, self._qos_for(topic),
            raw=True, event_callbacks=events,
        )  # fmt: skip

    def _unsubscribe(self, topic: str) -> None:
        subscription = self._ros_subscriptions.pop(topic, None)
        if subscription is not None:
            self.destroy_subscription(subscription)

    def _forward(self, topic: str, data: bytes) -> None:
        self.diagnostics.received(topic)
        now_ns = self.get_clock().now().nanoseconds
        if now_ns == 0:  # use_sim_time before the first /clock: no time to give it
            self.diagnostics.skip("before the first /clock")
            return
        if self._server is not None:
            self._server.log(topic, data, now_ns)
            self.diagnostics.count("forwarded")

    def close(self) -> None:
        self._closed = True
        if self._server is not None:
            self._server.close()
            self._server = None


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(FoxgloveBridge, args))


if __name__ == "__main__":
    main()

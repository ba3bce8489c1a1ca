"""The Foxglove side of the live bridge (nodes/foxglove_bridge.py), without rclpy.

A WebSocket server on the Foxglove protocol (foxglove-sdk) with one channel per ROS topic, served
as foxglove_bridge serves them: CDR payloads as they came off DDS, `ros2msg` schemas named
`pkg/msg/Type` whose text is the full definition with its dependencies (the "=====\\nMSG:
pkg/Type" format MCAP bags carry: bags/typestore.py, as the bag writer uses it). The server has a
context of its own, so a channel has a sink exactly while a Foxglove client subscribes to it: the
node subscribes to a ROS topic only then, and `on_subscriptions_changed` tells it when to look.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from typing import Any

import foxglove
from foxglove.websocket import ChannelView, Client

from dsposer_ros.bags.typestore import definition
from dsposer_ros.errors import BagError, DsposerError

DEFAULT_HOST = "127.0.0.1"  # this machine only: the protocol has no authentication
DEFAULT_PORT = 8765  # foxglove_bridge's
MESSAGE_ENCODING = "cdr"
SCHEMA_ENCODING = "ros2msg"
LAYOUT = "config/foxglove/dsposer_layout.json"  # skeleton, hands, sigma and latency plots


class TopicFilter:
    """Which topics are served: all (no patterns), or those a regular expression matches whole."""

    def __init__(self, patterns: Sequence[str]) -> None:
        try:
            self._patterns = [re.compile(p) for p in patterns]
        except re.error as err:
            raise DsposerError(f"topic pattern {err.pattern!r}: {err}") from err

    def __call__(self, topic: str) -> bool:
        return not self._patterns or any(p.fullmatch(topic) for p in self._patterns)


def ros2msg_schema(msgtype: str) -> foxglove.Schema:
    """The schema of a message type ("pkg/msg/Type") as foxglove_bridge advertises it."""
    try:
        text, _ = definition(msgtype)
    except BagError as err:
        raise DsposerError(f"no definition of {msgtype} to serve: {err}") from err
    return foxglove.Schema(name=msgtype, encoding=SCHEMA_ENCODING, data=text.encode())


class _Listener:
    """Client (un)subscriptions, reported from the server's own thread."""

    def __init__(self, changed: Callable[[], None]) -> None:
        self._changed = changed

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self._changed()

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        self._changed()


class FoxgloveLiveServer:
    """The WebSocket server and its channels, one per served topic."""

    def __init__(
        self,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        *,
        name: str = "dsposer_ros",
        on_subscriptions_changed: Callable[[], None] | None = None,
    ) -> None:
        self._context = foxglove.Context()
        self._channels: dict[str, foxglove.Channel] = {}
        listener = _Listener(on_subscriptions_changed) if on_subscriptions_changed else None
        try:
            self._server = foxglove.start_server(
                name=name, host=host, port=port, context=self._context,
                server_listener=listener, supported_encodings=[MESSAGE_ENCODING],
            )  # fmt: skip
        except Exception as err:  # the SDK raises its own types (address in use, bad host)
            raise DsposerError(f"cannot serve Foxglove on {host}:{port}: {err}") from err
        self.host = host

    @property
    def port(self) -> int:
        return int(self._server.port)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    @property
    def topics(self) -> dict[str, str]:
        """Served topic -> its message type."""
        return {topic: str(ch.schema_name()) for topic, ch in self._channels.items()}

    def advertise(self, topic: str, msgtype: str) -> None:
        """Serve `topic`; raises DsposerError for a type without a known definition."""
        if topic in self._channels:
            return
        self._channels[topic] = foxglove.Channel(
            topic,
            message_encoding=MESSAGE_ENCODING,
            schema=ros2msg_schema(msgtype),
            context=self._context,
        )

    def unadvertise(self, topic: str) -> None:
        channel = self._channels.pop(topic, None)
        if channel is not None:
            channel.close()

    def subscribed(self, topic: str) -> bool:
        """Whether a client subscribes to `topic` now."""
        channel = self._channels.get(topic)
        return channel is not None and channel.has_sinks()

    def log(self, topic: str, data: bytes | memoryview, log_time_ns: int) -> None:
        """Send one message's CDR bytes to the clients subscribed to `topic`."""
        channel = self._channels.get(topic)
        if channel is not None:
            channel.log(bytes(data), log_time=log_time_ns)

    def close(self) -> None:
        for topic in list(self._channels):
            self.unadvertise(topic)
        self._server.stop()

    def __enter__(self) -> FoxgloveLiveServer:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

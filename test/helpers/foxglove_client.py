"""A minimal client of the Foxglove WebSocket protocol (the `websockets` library), as Foxglove is.

It reads serverInfo and advertise / unadvertise, subscribes to channels by topic and keeps every
message frame (opcode 0x01: subscription id u32 LE, log time u64 LE, then the payload). Payloads
are decoded by the advertised schema name with rclpy's own CDR deserializer, so a test checks the
bytes that a Foxglove app would decode, independently of the bridge's serializer.

The subprotocol was renamed: foxglove-sdk servers (and foxglove_bridge 3.x) accept
"foxglove.sdk.v1", older servers "foxglove.websocket.v1"; both are offered, as Foxglove does.
"""

from __future__ import annotations

import contextlib
import json
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rclpy.serialization import deserialize_message
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from dsposer_ros.ros.msg_types import message_class

SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")
MESSAGE_DATA = 0x01
MESSAGE_HEADER = struct.Struct("<BIQ")  # opcode, subscription id, log time (ns)


@dataclass(frozen=True)
class MessageFrame:
    subscription_id: int
    log_time_ns: int
    payload: bytes


class FoxgloveClient:
    def __init__(self, url: str, timeout_s: float = 10.0) -> None:
        self._stack = contextlib.ExitStack()
        websocket = connect(
            url, subprotocols=list(SUBPROTOCOLS), proxy=None, open_timeout=timeout_s,
            max_size=None, compression=None,
        )  # fmt: skip
        self.ws = self._stack.enter_context(websocket)
        self.subprotocol = self.ws.subprotocol
        self.server_info: dict[str, Any] | None = None
        self.channels: dict[int, dict[str, Any]] = {}  # advertised now, by channel id
        self.ever_advertised: list[str] = []  # topics, in advertisement order
        self.frames: list[MessageFrame] = []
        self._subscriptions: dict[int, int] = {}  # subscription id -> channel id
        self._next_id = 1
        self._lock = threading.RLock()  # predicates of wait_until may call back in
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        try:
            for frame in self.ws:
                with self._lock:
                    if isinstance(frame, bytes):
                        self._on_binary(frame)
                    else:
                        self._on_json(json.loads(frame))
        except ConnectionClosed:
            pass

    def _on_binary(self, frame: bytes) -> None:
        if frame[0] != MESSAGE_DATA:
            return  # time and service frames: not used here
        _, sub_id, log_time = MESSAGE_HEADER.unpack_from(frame)
        self.frames.append(MessageFrame(sub_id, log_time, frame[MESSAGE_HEADER.size :]))

    def _on_json(self, msg: dict[str, Any]) -> None:
        if msg["op"] == "serverInfo":
            self.server_info = msg
        elif msg["op"] == "advertise":
            for channel in msg["channels"]:
                self.channels[channel["id"]] = channel
                self.ever_advertised.append(channel["topic"])
        elif msg["op"] == "unadvertise":
            for channel_id in msg["channelIds"]:
                self.channels.pop(channel_id, None)

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if predicate():
                    return True
            time.sleep(0.02)
        with self._lock:
            return bool(predicate())

    def topics(self) -> set[str]:
        """The topics advertised now."""
        with self._lock:
            return {c["topic"] for c in self.channels.values()}

    def channel(self, topic: str) -> dict[str, Any] | None:
        with self._lock:
            return next((c for c in self.channels.values() if c["topic"] == topic), None)

    def subscribe(self, topic: str) -> int:
        channel = self.channel(topic)
        if channel is None:
            raise KeyError(f"{topic} is not advertised")
        with self._lock:
            sub_id = self._next_id
            self._next_id += 1
            self._subscriptions[sub_id] = channel["id"]
        request = {"op": "subscribe", "subscriptions": [{"id": sub_id, "channelId": channel["id"]}]}
        self.ws.send(json.dumps(request))
        return sub_id

    def received(self, topic: str) -> list[MessageFrame]:
        with self._lock:
            ids = {
                s for s, c in self._subscriptions.items()
                if c in self.channels and self.channels[c]["topic"] == topic
            }  # fmt: skip
            return [f for f in self.frames if f.subscription_id in ids]

    def decoded(self, topic: str) -> list[Any]:
        """The messages received on `topic`, deserialized by the advertised schema name."""
        channel = self.channel(topic)
        if channel is None:
            return []
        cls = message_class(channel["schemaName"])
        return [deserialize_message(f.payload, cls) for f in self.received(topic)]

    def close(self) -> None:
        self._stack.close()
        self._reader.join(timeout=5.0)

    def __enter__(self) -> FoxgloveClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""rosbag2-compatible MCAP bags without rosbag2: read, write and serialise with rosbags.

What we write is what `ros2 bag record` writes in Jazzy: a folder with metadata.yaml (version 9)
and one .mcap file (profile ros2, schema encoding ros2msg, message encoding cdr). We read such a
folder or a single .mcap file. No rclpy here: messages are rosbags typestore objects or raw CDR.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Self

from rosbags.interfaces import Connection
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg
from rosbags.typesys import get_typestore as _rosbags_typestore
from rosbags.typesys.store import Typestore

from dsposer_ros.errors import BagError
from dsposer_ros.resources import message_definition_dir

# Interface packages of ours that a bag may carry; tf2_msgs is already in the Jazzy store.
CUSTOM_MESSAGE_PACKAGES = ("dsposer_msgs",)


@dataclass(frozen=True)
class BagMessage:
    """One recorded message: raw CDR bytes and when it was received (ns since the epoch)."""

    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes


@dataclass(frozen=True)
class TopicInfo:
    topic: str
    msgtype: str
    count: int
    offered_qos_profiles: str


@functools.cache
def get_typestore() -> Typestore:
    """The Jazzy message types plus this project's own (read from their installed .msg files)."""
    store = _rosbags_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for package in CUSTOM_MESSAGE_PACKAGES:
        folder = message_definition_dir(package)
        if folder is None:
            raise BagError(f"message definitions of {package} not found (is it built/installed?)")
        for path in sorted(folder.glob("*.msg")):
            types.update(get_types_from_msg(path.read_text(), f"{package}/msg/{path.stem}"))
    store.register(types)
    return store


def serialize(msg: object, msgtype: str) -> bytes:
    return bytes(get_typestore().serialize_cdr(msg, msgtype))


def deserialize(data: bytes | memoryview, msgtype: str) -> Any:
    try:
        return get_typestore().deserialize_cdr(data, msgtype)
    except Exception as err:  # rosbags raises several low-level types on bad bytes
        raise BagError(f"cannot decode a {msgtype} message: {err}") from err


def _bag_error(path: Path, err: Exception) -> BagError:
    return BagError(f"cannot read bag {path}: {type(err).__name__}: {err}")


class _Closing:
    """`with` support for the reader and the writer: close on leaving the block."""

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        raise NotImplementedError


class BagReader(_Closing):
    """Reads a rosbag2 folder (metadata.yaml + .mcap) or a single .mcap file.

    Every failure (missing, truncated, corrupt, unknown storage) is a BagError naming the path.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f"bag {self.path} does not exist")
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except Exception as err:
            raise _bag_error(self.path, err) from err


    def close(self) -> None:
        self._reader.close()

    @property
    def connections(self) -> list[Connection]:
        return list(self._reader.connections)

    def topics(self) -> dict[str, TopicInfo]:
        infos: dict[str, TopicInfo] = {}
        for c in self._reader.connections:
            qos = getattr(c.ext, "offered_qos_profiles", "")
            old = infos.get(c.topic)
            count = c.msgcount + (old.count if old else 0)
            qos_text = qos if isinstance(qos, str) else ""
            infos[c.topic] = TopicInfo(c.topic, c.msgtype, count, qos_text)
        return infos

    @property
    def start_time_ns(self) -> int:
        return int(self._reader.start_time)

    @property
    def end_time_ns(self) -> int:
        return int(self._reader.end_time)

    @property
    def message_count(self) -> int:
        return int(self._reader.message_count)

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Messages in log-time order, optionally only those of the given topics."""
        wanted = set(topics) if topics is not None else None
        conns = [c for c in self._reader.connections if wanted is None or c.topic in wanted]
        try:
            for conn, stamp, data in self._reader.messages(connections=conns):
                yield BagMessage(conn.topic, conn.msgtype, int(stamp), bytes(data))
        except BagError:
            raise
        except Exception as err:
            raise _bag_error(self.path, err) from err

    def decoded(self, topics: Iterable[str] | None = None) -> Iterator[tuple[BagMessage, Any]]:
        for m in self.messages(topics):
            yield m, deserialize(m.data, m.msgtype)


class BagWriter(_Closing):
    """Writes a new rosbag2 folder with one MCAP file, like `ros2 bag record -s mcap`."""

    def __init__(self, path: str | Path, *, overwrite: bool = False) -> None:
        self.path = Path(path)
        if self.path.exists():
            if not overwrite:
                raise BagError(f"bag {self.path} exists already; not overwriting")
            _remove_bag(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._connections: dict[str, Connection] = {}
        try:
            self._writer.open()
        except Exception as err:
            raise BagError(f"cannot create bag {self.path}: {err}") from err


    def close(self) -> None:
        self._writer.close()

    def add_topic(
        self,
        topic: str,
        msgtype: str,
        *,
        msgdef: str | None = None,
        rihs01: str | None = None,
    ) -> None:
        """Declare a topic; msgdef + rihs01 keep the definition a source bag carried."""
        if topic in self._connections:
            if self._connections[topic].msgtype != msgtype:
                known = self._connections[topic].msgtype
                raise BagError(f"topic {topic} already added with type {known}")
            return
        kwargs: dict[str, Any] = {}
        if msgdef is not None and rihs01 is not None:
            kwargs.update(msgdef=msgdef, rihs01=rihs01)
        else:
            kwargs["typestore"] = get_typestore()
        try:
            conn = self._writer.add_connection(topic, msgtype, **kwargs)
        except Exception as err:
            raise BagError(f"cannot add topic {topic} ({msgtype}) to {self.path}: {err}") from err
        self._connections[topic] = conn

    def has_topic(self, topic: str) -> bool:
        return topic in self._connections

    def write(self, topic: str, msg: object, stamp_ns: int) -> None:
        """Serialise a typestore message and write it (adds the topic on first use)."""
        msgtype = getattr(msg, "__msgtype__", None)
        if msgtype is None:
            raise BagError(f"{type(msg).__name__} is not a typestore message")
        self.add_topic(topic, msgtype)
        self.write_raw(topic, serialize(msg, msgtype), stamp_ns)

    def write_raw(self, topic: str, data: bytes, stamp_ns: int) -> None:
        conn = self._connections.get(topic)
        if conn is None:
            raise BagError(f"topic {topic} was not added to {self.path}")
        self._writer.write(conn, int(stamp_ns), data)


def _remove_bag(path: Path) -> None:
    if path.is_dir():
        for child in path.iterdir():
            if child.suffix in {".mcap", ".yaml", ".db3"}:
                child.unlink()
        path.rmdir()
    else:
        path.unlink()

"""Writes a rosbag2 folder as `ros2 bag record -s mcap` (Jazzy) does, so that a crash loses little.

The folder holds metadata.yaml (version 9) and one .mcap file (profile ros2, schemas ros2msg,
messages cdr, chunk CRCs on, no compression). Each channel carries the topic's offered QoS and
type hash in its metadata, as rosbag2 writes them. `flush()` closes the current chunk and hands
it to the operating system and rewrites metadata.yaml: a process killed after a flush keeps
everything written before it (the readers recover a file that has no footer).
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from pathlib import Path
from typing import IO

from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from dsposer_ros.bags.metadata import ROS_DISTRO, TopicRecord, write_metadata
from dsposer_ros.bags.qos import OfferedQos, dump_profiles
from dsposer_ros.bags.typestore import definition, serialize
from dsposer_ros.errors import BagError

# rosbag2's MCAP default chunk size; a flush may close a chunk earlier.
CHUNK_SIZE = 768 * 1024
LIBRARY = "dsposer_ros"


class BagWriter:
    """Writes a new rosbag2 folder with one MCAP file. Use as a context manager or close()."""

    def __init__(
        self, path: str | Path, *, overwrite: bool = False, file_name: str | None = None
    ) -> None:
        self.path = Path(path)
        if self.path.exists():
            if not overwrite:
                raise BagError(f"bag {self.path} exists already; not overwriting")
            remove_bag(self.path)
        self.file_name = file_name or f"{self.path.name}.mcap"
        self._topics: dict[str, TopicRecord] = {}
        self._counts: Counter[str] = Counter()
        self._channel_ids: dict[str, int] = {}
        self._schema_ids: dict[str, int] = {}
        self._start_ns: int | None = None
        self._end_ns = 0
        self._written_count = -1  # message count in the last metadata.yaml
        try:
            self.path.mkdir(parents=True)
            self._file: IO[bytes] | None = (self.path / self.file_name).open("wb")
            self._mcap = McapWriter(
                self._file, chunk_size=CHUNK_SIZE, compression=CompressionType.NONE
            )
            self._mcap.start(profile="ros2", library=LIBRARY)
            # rosbag2 keeps the distribution in a metadata record named rosbag2.
            self._mcap.add_metadata("rosbag2", {"ROS_DISTRO": ROS_DISTRO})
            self._write_metadata()
        except OSError as err:
            raise BagError(f"cannot create bag {self.path}: {err.strerror or err}") from err

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def add_topic(
        self,
        topic: str,
        msgtype: str,
        *,
        msgdef: str | None = None,
        rihs01: str | None = None,
        offered_qos: tuple[OfferedQos, ...] = (),
    ) -> None:
        """Declare a topic; msgdef + rihs01 keep the definition a source bag carried."""
        if topic in self._topics:
            if self._topics[topic].msgtype != msgtype:
                known = self._topics[topic].msgtype
                raise BagError(f"topic {topic} already added with type {known}")
            return
        if msgdef is None or not rihs01:
            text, type_hash = definition(msgtype)
            msgdef, rihs01 = msgdef or text, rihs01 or type_hash
        if msgtype not in self._schema_ids:
            self._schema_ids[msgtype] = self._mcap.register_schema(
                msgtype, "ros2msg", msgdef.encode()
            )
        self._channel_ids[topic] = self._mcap.register_channel(
            topic,
            "cdr",
            self._schema_ids[msgtype],
            {"offered_qos_profiles": dump_profiles(offered_qos), "topic_type_hash": rihs01},
        )
        self._topics[topic] = TopicRecord(topic, msgtype, 0, offered_qos, rihs01)
        self._write_metadata()

    def has_topic(self, topic: str) -> bool:
        return topic in self._topics

    def write(self, topic: str, msg: object, stamp_ns: int) -> None:
        """Serialise a typestore message and write it (adds the topic on first use)."""
        msgtype = getattr(msg, "__msgtype__", None)
        if msgtype is None:
            raise BagError(f"{type(msg).__name__} is not a typestore message")
        self.add_topic(topic, msgtype)
        self.write_raw(topic, serialize(msg, msgtype), stamp_ns)

    def write_raw(self, topic: str, data: bytes, stamp_ns: int) -> None:
        channel_id = self._channel_ids.get(topic)
        if channel_id is None:
            raise BagError(f"topic {topic} was not added to {self.path}")
        stamp_ns = int(stamp_ns)
        self._mcap.add_message(channel_id, stamp_ns, data, stamp_ns)
        self._counts[topic] += 1
        self._start_ns = stamp_ns if self._start_ns is None else min(self._start_ns, stamp_ns)
        self._end_ns = max(self._end_ns, stamp_ns)

    @property
    def message_count(self) -> int:
        return sum(self._counts.values())

    def flush(self) -> None:
        """Close the current chunk, hand the file to the OS, bring metadata.yaml up to date."""
        if self._file is None:
            return
        self._mcap.flush()
        if self.message_count != self._written_count:
            self._write_metadata()

    def close(self) -> None:
        if self._file is None:
            return
        try:
            self._mcap.finish()
            self._file.close()
            self._write_metadata()
        except OSError as err:
            raise BagError(f"cannot finish bag {self.path}: {err.strerror or err}") from err
        finally:
            self._file = None

    def _write_metadata(self) -> None:
        start = self._start_ns if self._start_ns is not None else 0
        topics = [
            dataclasses.replace(t, message_count=self._counts[name])
            for name, t in self._topics.items()
        ]
        write_metadata(self.path, self.file_name, topics, start, self._end_ns)
        self._written_count = self.message_count


def remove_bag(path: Path) -> None:
    """Delete a bag folder we could have written (only bag files, then the folder) or a file."""
    if path.is_dir():
        for child in path.iterdir():
            if child.suffix in {".mcap", ".yaml", ".db3", ".tmp"}:
                child.unlink()
        path.rmdir()
    else:
        path.unlink()

"""Reads a rosbag2 folder (metadata.yaml + .mcap) or a single .mcap file, and trusts none of it.

- A file its writer never finished (no footer: the recorder was killed) is read as far as its
  records are complete; one note says so (stderr by default) and `dsposer reindex` makes it whole.
- A damaged chunk is never read short in silence: `messages()` raises a BagError naming the chunk
  (byte offset, log time) when it gets there, or with strict=False skips it and lists it in
  `problems`; `verify()` checks every chunk up front.
- Every failure is a BagError in one line naming the path.
"""

from __future__ import annotations

import dataclasses
import heapq
import sys
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

from dsposer_ros.bags.mcap_index import (
    Block,
    CorruptBlockError,
    McapIndex,
    expected_messages,
    open_index,
    read_block,
)
from dsposer_ros.bags.metadata import (
    METADATA_FILE,
    TopicRecord,
    metadata_topics,
    read_metadata,
    storage_files,
)
from dsposer_ros.bags.qos import OfferedQos, parse_profiles
from dsposer_ros.bags.typestore import deserialize
from dsposer_ros.errors import BagError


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
    offered_qos: tuple[OfferedQos, ...] = ()
    type_hash: str = ""
    msgdef: str = ""  # the ros2msg schema text the bag carries


def note_on_stderr(text: str) -> None:
    print(f"dsposer: warning: {text}", file=sys.stderr)


class BagReader:
    """Use as a context manager (or just iterate: files are opened per `messages()` call)."""

    def __init__(self, path: str | Path, *, on_note: Callable[[str], None] = note_on_stderr):
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f"bag {self.path} does not exist")
        files, info = _locate(self.path)
        self._indexes = [open_index(f) for f in files]
        listed = metadata_topics(info) if info else {}
        self._channels: dict[tuple[int, int], tuple[str, str]] = {}
        self._topics = self._collect_topics(listed)
        self._scan_problems = [f"{i.path}: {p}" for i in self._indexes for p in i.problems]
        self.problems: list[str] = list(self._scan_problems)
        self.recovered = any(i.unfinished for i in self._indexes)
        for index in self._indexes:
            if index.unfinished:
                on_note(self._recovery_note(index))

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Nothing stays open between calls; kept for `with` and the old interface."""

    def _collect_topics(self, listed: dict[str, TopicRecord]) -> dict[str, TopicInfo]:
        topics: dict[str, TopicInfo] = {}
        for file_no, index in enumerate(self._indexes):
            for channel in index.channels.values():
                schema = index.schemas.get(channel.schema_id)
                msgtype = schema.name if schema else listed.get(channel.topic, _NO_TOPIC).msgtype
                if not msgtype:
                    raise BagError(f"{index.path}: topic {channel.topic} has no message type")
                self._channels[(file_no, channel.id)] = (channel.topic, msgtype)
                old = topics.get(channel.topic)
                count = index.counts[channel.id] + (old.count if old else 0)
                if old is not None:
                    topics[channel.topic] = dataclasses.replace(old, count=count)
                    continue
                topics[channel.topic] = _topic_info(
                    channel.topic,
                    msgtype,
                    count,
                    channel.metadata,
                    listed.get(channel.topic),
                    schema.data.decode(errors="replace") if schema else "",
                )
        return topics

    def _recovery_note(self, index: McapIndex) -> str:
        topics = {c.topic for c in index.channels.values() if index.counts[c.id]}
        duration = _duration_s(index.blocks)
        lost = f"; skipped {index.lost_tail}" if index.lost_tail else ""
        return (
            f"{index.path} was not closed properly ({index.unfinished}): read "
            f"{index.message_count} messages on {len(topics)} topic(s) ({duration:.3f} s){lost}; "
            f"`dsposer reindex {self.path}` rewrites it as a finished bag"
        )

    @property
    def storage_files(self) -> list[Path]:
        return [i.path for i in self._indexes]

    def topics(self) -> dict[str, TopicInfo]:
        return dict(self._topics)

    @property
    def start_time_ns(self) -> int:
        return min((b.start_ns for i in self._indexes for b in i.blocks), default=0)

    @property
    def end_time_ns(self) -> int:
        return max((b.end_ns for i in self._indexes for b in i.blocks), default=0)

    @property
    def message_count(self) -> int:
        return sum(i.message_count for i in self._indexes)

    def messages(
        self, topics: Iterable[str] | None = None, *, strict: bool = True
    ) -> Iterator[BagMessage]:
        """Messages in log-time order (file order among equal times), optionally some topics.

        strict: a damaged chunk raises a BagError when reached; otherwise it is skipped and
        listed in `problems`.
        """
        wanted = set(topics) if topics is not None else None
        handles: list[BinaryIO] = []
        try:
            handles = [i.path.open("rb") for i in self._indexes]
            # Entries (time, block number, message number or -1 for a block not yet read, ...):
            # a block is read when its start time comes up, so memory holds a few chunks at most.
            queue: list[tuple[int, int, int, int, Any]] = []
            number = 0
            for file_no, index in enumerate(self._indexes):
                for block in index.blocks:
                    queue.append((block.start_ns, number, -1, file_no, block))
                    number += 1
            heapq.heapify(queue)
            while queue:
                _, block_no, message_no, file_no, item = heapq.heappop(queue)
                if message_no >= 0:
                    yield item
                    continue
                index = self._indexes[file_no]
                try:
                    messages = read_block(index, handles[file_no], item)
                except CorruptBlockError as err:
                    self._damaged(index, handles[file_no], err, strict)
                    continue
                for n, (log_time, channel_id, data) in enumerate(messages):
                    topic, msgtype = self._channels[(file_no, channel_id)]
                    if wanted is None or topic in wanted:
                        message = BagMessage(topic, msgtype, log_time, data)
                        heapq.heappush(queue, (log_time, block_no, n, file_no, message))
        except OSError as err:
            raise BagError(f"cannot read bag {self.path}: {err.strerror or err}") from err
        finally:
            for handle in handles:
                handle.close()
        if strict and self._scan_problems:
            others = len(self._scan_problems) - 1
            more = f" (and {others} more)" if others else ""
            raise BagError(f"bag {self.path} is damaged: {self._scan_problems[0]}{more}")

    def _damaged(self, index: McapIndex, f: BinaryIO, err: CorruptBlockError, strict: bool) -> None:
        text = self._describe(index, f, err.block, err.reason)
        if strict:
            raise BagError(f"bag {self.path} is damaged: {text}")
        if text not in self.problems:
            self.problems.append(text)

    def _describe(self, index: McapIndex, f: BinaryIO, block: Block, reason: str) -> str:
        start = self.start_time_ns
        count = expected_messages(f, block)
        held = f", {count} messages" if count is not None else ""
        return (
            f"{index.path}: chunk at byte {block.offset} (log time "
            f"{(block.start_ns - start) / 1e9:.3f}-{(block.end_ns - start) / 1e9:.3f} s"
            f"{held}) is corrupt: {reason}"
        )

    def verify(self) -> list[str]:
        """Read every chunk once; the problems found (empty: the bag is intact)."""
        for _ in self.messages(strict=False):
            pass
        return list(self.problems)

    def decoded(self, topics: Iterable[str] | None = None) -> Iterator[tuple[BagMessage, Any]]:
        for m in self.messages(topics):
            yield m, deserialize(m.data, m.msgtype)


_NO_TOPIC = TopicRecord("", "")


def _topic_info(
    topic: str,
    msgtype: str,
    count: int,
    channel_metadata: dict[str, str],
    listed: TopicRecord | None,
    msgdef: str,
) -> TopicInfo:
    """The channel's own QoS and hash where it has them, else what metadata.yaml lists."""
    try:
        qos = parse_profiles(channel_metadata.get("offered_qos_profiles"))
    except BagError:
        qos = ()
    type_hash = channel_metadata.get("topic_type_hash", "")
    if listed is not None:
        qos = qos or listed.offered_qos
        type_hash = type_hash or listed.type_hash
    return TopicInfo(topic, msgtype, count, qos, type_hash, msgdef)


def _duration_s(blocks: list[Block]) -> float:
    if not blocks:
        return 0.0
    return (max(b.end_ns for b in blocks) - min(b.start_ns for b in blocks)) / 1e9


def _locate(path: Path) -> tuple[list[Path], dict[str, Any] | None]:
    """The .mcap files of a bag and its metadata (None for a lone .mcap file)."""
    if path.is_file() and path.name == METADATA_FILE:
        path = path.parent
    if path.is_file():
        return [path], None
    if (path / METADATA_FILE).is_file():
        info = read_metadata(path)
        files = storage_files(path, info)
        if files:
            return files, info
    files = sorted(path.glob("*.mcap"))
    if files:
        return files, None
    if any(path.glob("*.db3")):
        raise BagError(f"bag {path} is an sqlite3 bag; only mcap bags are supported")
    raise BagError(f"bag {path}: the folder has no {METADATA_FILE} and no .mcap file")

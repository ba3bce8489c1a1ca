"""Where the messages of one .mcap file are, and reading them back with every check we can make.

A finished file says where its chunks are in its summary (found through the footer). A file whose
writer was killed has no footer; `scan` then walks the records from the start and keeps every
complete one, as `ros2 bag reindex` does. Reading a chunk checks its CRC (when the writer stored
one), that its records tile it exactly, and that they agree with the chunk's message index, so a
damaged file is reported with the byte offset of the damage instead of being read short.
"""

from __future__ import annotations

import struct
import zlib
from collections import Counter
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import BinaryIO

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex, Footer, MessageIndex, Schema, Statistics

from dsposer_ros.errors import BagError

MAGIC = b"\x89MCAP0\r\n"
RECORD_HEADER = struct.Struct("<BQ")  # opcode, length of the body
MESSAGE_HEADER = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
CHUNK_HEADER = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
FOOTER_LENGTH = RECORD_HEADER.size + 20  # summary start, summary offset start, summary crc
KNOWN_OPCODES = {int(op) for op in Opcode}


class CorruptBlockError(Exception):
    """A chunk (or message) failed a check; `reason` says which."""

    def __init__(self, block: Block, reason: str) -> None:
        super().__init__(reason)
        self.block = block
        self.reason = reason


@dataclass
class Block:
    """A chunk, or one message outside any chunk: what is read and checked in one go.

    Offsets are byte offsets in the file; `index_*` is the chunk's message index records, if any.
    """

    offset: int
    length: int
    start_ns: int
    end_ns: int
    index_offset: int = 0
    index_length: int = 0


@dataclass
class McapIndex:
    path: Path
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    counts: Counter[int] = field(default_factory=Counter)  # messages per channel id
    blocks: list[Block] = field(default_factory=list)
    # Why the file had no usable summary (None: it had one), the incomplete record the scan of
    # such a file stopped at (a killed writer leaves one) and what it found damaged.
    unfinished: str | None = None
    lost_tail: str | None = None
    problems: list[str] = field(default_factory=list)

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())


class _StrictStream(ReadDataStream):
    """mcap's stream, but a short read is an error (the library returns fewer bytes)."""

    def read(self, length: int) -> bytes:
        data = super().read(length)
        if len(data) != length:
            raise ValueError(f"record ends {length - len(data)} bytes early")
        return data


def _stream(data: bytes) -> _StrictStream:
    return _StrictStream(BytesIO(data))


def _read_at(f: BinaryIO, offset: int, size: int) -> bytes:
    f.seek(offset)
    data = f.read(size)
    if len(data) != size:
        raise ValueError(f"file ends {size - len(data)} bytes early")
    return data


def open_index(path: Path) -> McapIndex:
    """The index of one .mcap file: from its summary, or by scanning a file that has none."""
    try:
        size = path.stat().st_size
        with path.open("rb") as f:
            if f.read(len(MAGIC)) != MAGIC:
                raise BagError(f"{path} is not an MCAP file (it does not start with MCAP magic)")
            index, why = _from_summary(path, f, size)
            if index is None:
                index = _scan(path, f, size)
                index.unfinished = why
            return index
    except OSError as err:
        raise BagError(f"cannot read {path}: {err.strerror or err}") from err


def _from_summary(path: Path, f: BinaryIO, size: int) -> tuple[McapIndex | None, str]:
    if size < len(MAGIC) * 2 + FOOTER_LENGTH:
        return None, "the file ends before its footer"
    if _read_at(f, size - len(MAGIC), len(MAGIC)) != MAGIC:
        return None, "no end magic: the writer did not finish the file"
    footer_at = size - len(MAGIC) - FOOTER_LENGTH
    try:
        opcode, length = RECORD_HEADER.unpack(_read_at(f, footer_at, RECORD_HEADER.size))
        if opcode != Opcode.FOOTER:
            return None, "no footer record before the end magic"
        footer = Footer.read(_stream(_read_at(f, footer_at + RECORD_HEADER.size, length)))
        if footer.summary_start == 0 or footer.summary_start >= footer_at:
            return None, "the file has no summary"
        summary = _read_at(f, footer.summary_start, footer_at - footer.summary_start)
        index = McapIndex(path)
        statistics = None
        for opcode, body in _records(summary):
            if opcode == Opcode.SCHEMA:
                schema = Schema.read(_stream(body))
                index.schemas[schema.id] = schema
            elif opcode == Opcode.CHANNEL:
                channel = Channel.read(_stream(body))
                index.channels[channel.id] = channel
            elif opcode == Opcode.STATISTICS:
                statistics = Statistics.read(_stream(body))
            elif opcode == Opcode.CHUNK_INDEX:
                chunk = ChunkIndex.read(_stream(body))
                index.blocks.append(
                    Block(
                        chunk.chunk_start_offset,
                        chunk.chunk_length,
                        chunk.message_start_time,
                        chunk.message_end_time,
                        chunk.chunk_start_offset + chunk.chunk_length,
                        chunk.message_index_length,
                    )
                )
    except (ValueError, struct.error, UnicodeDecodeError) as err:
        return None, f"its summary is unreadable ({err})"
    if statistics is None or (statistics.message_count and not index.blocks):
        return None, "its summary has no statistics or no chunk index"
    index.counts.update(statistics.channel_message_counts)
    return index, ""


def _records(data: bytes) -> list[tuple[int, bytes]]:
    """The (opcode, body) records that tile `data` exactly (ValueError if they do not)."""
    records, pos = [], 0
    while pos < len(data):
        if len(data) - pos < RECORD_HEADER.size:
            raise ValueError(f"{len(data) - pos} stray bytes at offset {pos}")
        opcode, length = RECORD_HEADER.unpack_from(data, pos)
        start = pos + RECORD_HEADER.size
        if opcode not in KNOWN_OPCODES or start + length > len(data):
            raise ValueError(f"no valid record at offset {pos} (opcode {opcode}, length {length})")
        records.append((opcode, data[start : start + length]))
        pos = start + length
    return records


def _scan(path: Path, f: BinaryIO, size: int) -> McapIndex:
    """Every complete record from the start: what `ros2 bag reindex` recovers."""
    index = McapIndex(path)
    pos = len(MAGIC)
    while pos < size:
        if size - pos < RECORD_HEADER.size:
            index.lost_tail = f"{size - pos} bytes of an incomplete record at the end"
            break
        opcode, length = RECORD_HEADER.unpack(_read_at(f, pos, RECORD_HEADER.size))
        end = pos + RECORD_HEADER.size + length
        if opcode not in KNOWN_OPCODES:
            index.problems.append(f"no valid record at byte {pos}: the rest is unreadable")
            break
        if end > size:
            index.lost_tail = f"an incomplete record of {size - pos} bytes at the end"
            break
        if opcode in (Opcode.FOOTER, Opcode.DATA_END):
            break
        if opcode == Opcode.MESSAGE_INDEX and index.blocks and _follows(index.blocks[-1], pos):
            last = index.blocks[-1]
            last.index_offset = last.index_offset or pos
            last.index_length = end - last.index_offset
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE, Opcode.CHUNK):
            _scan_data_record(index, f, Block(pos, end - pos, 0, 0), opcode)
        pos = end
    return index


def _follows(block: Block, pos: int) -> bool:
    """Whether a message index record at pos belongs to block (it comes right after it)."""
    if block.index_offset:
        return block.index_offset + block.index_length == pos
    return block.offset + block.length == pos


def _scan_data_record(index: McapIndex, f: BinaryIO, block: Block, opcode: int) -> None:
    body = _read_at(f, block.offset + RECORD_HEADER.size, block.length - RECORD_HEADER.size)
    try:
        if opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            _register(index, opcode, body)
            return
        if opcode == Opcode.MESSAGE:
            records = [(Opcode.MESSAGE, body)]
        else:
            start, end, records = _chunk_records(body)
            block.start_ns, block.end_ns = start, end
        for op, rec in records:
            if op == Opcode.MESSAGE:
                channel_id, _, log_time, _ = MESSAGE_HEADER.unpack_from(rec)
                index.counts[channel_id] += 1
                if opcode == Opcode.MESSAGE:
                    block.start_ns = block.end_ns = log_time
            else:
                _register(index, op, rec)
    except (ValueError, struct.error, zlib.error, UnicodeDecodeError) as err:
        index.problems.append(f"chunk at byte {block.offset} is corrupt: {err}")
        return
    index.blocks.append(block)


def _register(index: McapIndex, opcode: int, body: bytes) -> None:
    if opcode == Opcode.SCHEMA:
        schema = Schema.read(_stream(body))
        index.schemas[schema.id] = schema
    else:
        channel = Channel.read(_stream(body))
        index.channels[channel.id] = channel


def _chunk_records(body: bytes) -> tuple[int, int, list[tuple[int, bytes]]]:
    """(start, end, records) of a chunk record's body, after its size and CRC checks."""
    start, end, size, crc, name_length = CHUNK_HEADER.unpack_from(body)
    pos = CHUNK_HEADER.size
    compression = body[pos : pos + name_length].decode()
    pos += name_length
    (data_length,) = struct.unpack_from("<Q", body, pos)
    pos += 8
    if pos + data_length > len(body):
        raise ValueError("its data runs past the end of the record")
    data = _decompress(body[pos : pos + data_length], compression, size)
    if len(data) != size:
        raise ValueError(f"it holds {len(data)} bytes where its header says {size}")
    if crc and zlib.crc32(data) != crc:
        raise ValueError("CRC mismatch")
    records = _records(data)
    for opcode, _ in records:
        if opcode not in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
            raise ValueError(f"it holds a record of type {Opcode(opcode).name}")
    return start, end, records


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise ValueError(f"unsupported compression {compression!r}")


def read_block(index: McapIndex, f: BinaryIO, block: Block) -> list[tuple[int, int, bytes]]:
    """(log time, channel id, data) of a block in log-time order; CorruptBlockError on damage."""
    try:
        opcode, length = RECORD_HEADER.unpack(_read_at(f, block.offset, RECORD_HEADER.size))
        if RECORD_HEADER.size + length != block.length or opcode not in (
            Opcode.CHUNK,
            Opcode.MESSAGE,
        ):
            raise ValueError("the record there is not the one the index names")
        body = _read_at(f, block.offset + RECORD_HEADER.size, length)
        if opcode == Opcode.MESSAGE:
            channel_id, _, log_time, _ = MESSAGE_HEADER.unpack_from(body)
            return [(log_time, channel_id, body[MESSAGE_HEADER.size :])]
        start, end, records = _chunk_records(body)
        messages: list[tuple[int, int, bytes]] = []
        offsets: Counter[tuple[int, int, int]] = Counter()
        pos = 0
        for op, rec in records:
            if op == Opcode.MESSAGE:
                channel_id, _, log_time, _ = MESSAGE_HEADER.unpack_from(rec)
                if channel_id not in index.channels or not start <= log_time <= end:
                    raise ValueError(f"a message at offset {pos} has an impossible header")
                messages.append((log_time, channel_id, rec[MESSAGE_HEADER.size :]))
                offsets[(channel_id, log_time, pos)] += 1
            pos += RECORD_HEADER.size + len(rec)
        if block.index_length:
            _check_message_index(f, block, offsets)
    except (ValueError, struct.error, zlib.error, UnicodeDecodeError) as err:
        raise CorruptBlockError(block, str(err)) from err
    messages.sort(key=lambda m: m[0])
    return messages


def _check_message_index(f: BinaryIO, block: Block, found: Counter[tuple[int, int, int]]) -> None:
    indexed: Counter[tuple[int, int, int]] = Counter()
    for opcode, body in _records(_read_at(f, block.index_offset, block.index_length)):
        if opcode == Opcode.MESSAGE_INDEX:
            entry = MessageIndex.read(_stream(body))
            indexed.update((entry.channel_id, t, offset) for t, offset in entry.records)
    if indexed != found:
        missing = sum((indexed - found).values())
        total = sum(indexed.values())
        raise ValueError(f"{missing} of its {total} indexed messages are unreadable")


def expected_messages(f: BinaryIO, block: Block) -> int | None:
    """How many messages the block's message index lists (None where it has none or is bad)."""
    if not block.index_length:
        return None
    try:
        total = 0
        for opcode, body in _records(_read_at(f, block.index_offset, block.index_length)):
            if opcode == Opcode.MESSAGE_INDEX:
                total += len(MessageIndex.read(_stream(body)).records)
        return total
    except (ValueError, struct.error):
        return None

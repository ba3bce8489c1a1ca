"""Bags written in several chunks, and the damage a crash or a bad disk does to them."""

from __future__ import annotations

import random
from pathlib import Path

from dsposer_ros.bags.io import BagWriter

BASE_NS = 1_700_000_000_000_000_000
PERIOD_NS = 10_000_000
TOPIC = "/test/counter"
MSGTYPE = "std_msgs/msg/String"


def payload(i: int) -> bytes:
    """CDR of a std_msgs/String 'message <i>' padded to ~1 kB (little-endian header)."""
    text = f"message {i} ".ljust(1000, "x").encode() + b"\x00"
    return b"\x00\x01\x00\x00" + len(text).to_bytes(4, "little") + text


def write_chunked_bag(path: Path, chunks: int = 6, per_chunk: int = 20) -> Path:
    """A bag of chunks * per_chunk messages, one chunk per flush, as the recorder writes."""
    with BagWriter(path) as bag:
        bag.add_topic(TOPIC, MSGTYPE)
        for c in range(chunks):
            for k in range(per_chunk):
                i = c * per_chunk + k
                bag.write_raw(TOPIC, payload(i), BASE_NS + i * PERIOD_NS)
            bag.flush()
    return path


def mcap_file(bag: Path) -> Path:
    return next(bag.glob("*.mcap"))


def truncate(file: Path, keep_fraction: float) -> None:
    data = file.read_bytes()
    file.write_bytes(data[: int(len(data) * keep_fraction)])


def overwrite_middle(file: Path, size: int = 2048, seed: int = 0) -> None:
    data = bytearray(file.read_bytes())
    start = len(data) // 2
    data[start : start + size] = random.Random(seed).randbytes(size)
    file.write_bytes(bytes(data))

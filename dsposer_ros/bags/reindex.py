"""`dsposer reindex BAG`: rewrite a bag whose writer never finished it (or whose summary is damaged)
as a finished one, with a summary, an index and a metadata.yaml that counts what it holds, as
`ros2 bag reindex` does. What cannot be read (a damaged chunk, the record a killed writer left
half written) is left out and reported.
"""

from __future__ import annotations

import os
from pathlib import Path

from dsposer_ros.bags.metadata import METADATA_FILE
from dsposer_ros.bags.reader import BagReader
from dsposer_ros.bags.writer import BagWriter, remove_bag


def reindex(path: str | Path) -> tuple[str, list[str]]:
    """Rewrite the bag in place; (a one-line summary, the problems left out)."""
    path = Path(path)
    reader = BagReader(path, on_note=lambda _: None)
    folder = path.parent if path.is_file() else path
    old_files = reader.storage_files
    name = old_files[0].name if len(old_files) == 1 else f"{folder.name}.mcap"
    scratch = folder.parent / f".{folder.name}.reindexing"
    if scratch.exists():
        remove_bag(scratch)
    with BagWriter(scratch, file_name=name) as writer:
        for info in reader.topics().values():
            writer.add_topic(
                info.topic,
                info.msgtype,
                msgdef=info.msgdef or None,
                rihs01=info.type_hash or None,
                offered_qos=info.offered_qos,
            )
        for message in reader.messages(strict=False):
            writer.write_raw(message.topic, message.data, message.log_time_ns)
        count = writer.message_count
    target = path if path.is_file() else folder / name
    os.replace(scratch / name, target)
    for old in old_files:
        if old != target:
            old.unlink()
    if path.is_file():
        (scratch / METADATA_FILE).unlink()
    else:
        os.replace(scratch / METADATA_FILE, folder / METADATA_FILE)
    scratch.rmdir()
    duration = (reader.end_time_ns - reader.start_time_ns) / 1e9
    summary = (
        f"reindexed {path}: {count} messages on {len(reader.topics())} topics ({duration:.3f} s)"
    )
    return summary, reader.problems

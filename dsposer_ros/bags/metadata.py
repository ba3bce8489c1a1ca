"""metadata.yaml of a rosbag2 folder (version 9, as Jazzy writes it): read it and write it.

Reading is for finding the storage files and the per-topic QoS and type hash that old writers only
kept here; counts and times come from the .mcap files themselves, which are the ground truth.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from dsposer_ros.bags.qos import OfferedQos, parse_profiles, profiles_to_list
from dsposer_ros.errors import BagError

METADATA_FILE = "metadata.yaml"
VERSION = 9
ROS_DISTRO = "jazzy"


@dataclass(frozen=True)
class TopicRecord:
    """What the bag says about one topic."""

    name: str
    msgtype: str
    message_count: int = 0
    offered_qos: tuple[OfferedQos, ...] = ()
    type_hash: str = ""


def read_metadata(folder: Path) -> dict[str, Any]:
    """The `rosbag2_bagfile_information` mapping; a BagError in one line if it is unusable."""
    path = folder / METADATA_FILE
    try:
        text = path.read_text(encoding="utf-8")
        data = yaml.safe_load(text)
    except UnicodeDecodeError as err:
        raise BagError(f"{path} is not a text file (byte {err.start} is not UTF-8)") from err
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(err, "problem", None) or type(err).__name__
        raise BagError(f"{path} is not valid YAML: {problem}{where}") from err
    except OSError as err:
        raise BagError(f"cannot read {path}: {err.strerror or err}") from err
    info = data.get("rosbag2_bagfile_information") if isinstance(data, dict) else None
    if not isinstance(info, dict):
        raise BagError(f"{path} is not rosbag2 metadata (no rosbag2_bagfile_information)")
    storage = info.get("storage_identifier", "mcap")
    if storage != "mcap":
        raise BagError(f"{path}: storage {storage!r} is not supported (only mcap)")
    return info


def storage_files(folder: Path, info: dict[str, Any]) -> list[Path]:
    names = info.get("relative_file_paths") or []
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise BagError(f"{folder / METADATA_FILE}: relative_file_paths is not a list of files")
    files = [folder / name for name in names]
    missing = [f.name for f in files if not f.is_file()]
    if missing:
        raise BagError(f"bag {folder}: {', '.join(missing)} named in {METADATA_FILE} is missing")
    return files


def metadata_topics(info: dict[str, Any]) -> dict[str, TopicRecord]:
    """Topics listed in the metadata; unreadable QoS entries count as none recorded."""
    topics: dict[str, TopicRecord] = {}
    for entry in info.get("topics_with_message_count") or []:
        try:
            meta = entry["topic_metadata"]
            try:
                qos = parse_profiles(meta.get("offered_qos_profiles"))
            except BagError:
                qos = ()
            topics[meta["name"]] = TopicRecord(
                meta["name"],
                meta["type"],
                int(entry.get("message_count", 0)),
                qos,
                str(meta.get("type_description_hash") or ""),
            )
        except (KeyError, TypeError, ValueError):
            continue
    return topics


def write_metadata(
    folder: Path,
    file_name: str,
    topics: list[TopicRecord],
    start_ns: int,
    end_ns: int,
) -> None:
    """Write metadata.yaml atomically (a reader never sees half a file)."""
    count = sum(t.message_count for t in topics)
    if count == 0:
        start_ns = end_ns = 0

    def times() -> dict[str, Any]:  # fresh dicts each time: PyYAML would write aliases
        return {
            "starting_time": {"nanoseconds_since_epoch": start_ns},
            "duration": {"nanoseconds": end_ns - start_ns},
        }

    info = {
        "version": VERSION,
        "storage_identifier": "mcap",
        "relative_file_paths": [file_name],
        **times(),
        "message_count": count,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.msgtype,
                    "serialization_format": "cdr",
                    "offered_qos_profiles": profiles_to_list(t.offered_qos),
                    "type_description_hash": t.type_hash,
                },
                "message_count": t.message_count,
            }
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "files": [{"path": file_name, **times(), "message_count": count}],
        "custom_data": None,
        "ros_distro": ROS_DISTRO,
    }
    text = yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False)
    tmp = folder / f".{METADATA_FILE}.tmp"
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, folder / METADATA_FILE)

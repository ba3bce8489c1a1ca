"""rosbag2-compatible MCAP bags without rosbag2: the one import to read, write and (de)serialise.

What we write is what `ros2 bag record -s mcap` writes in Jazzy: a folder with metadata.yaml
(version 9) and one .mcap file (profile ros2, schema encoding ros2msg, message encoding cdr). We
read such a folder or a single .mcap file, including one whose writer was killed. No rclpy here:
messages are rosbags typestore objects or raw CDR.
"""

from __future__ import annotations

from dsposer_ros.bags.reader import BagMessage, BagReader, TopicInfo
from dsposer_ros.bags.typestore import (
    CUSTOM_MESSAGE_PACKAGES,
    deserialize,
    get_typestore,
    serialize,
)
from dsposer_ros.bags.writer import BagWriter

__all__ = [
    "CUSTOM_MESSAGE_PACKAGES",
    "BagMessage",
    "BagReader",
    "BagWriter",
    "TopicInfo",
    "deserialize",
    "get_typestore",
    "serialize",
]

"""Message types without rclpy: the rosbags typestore of Jazzy plus this project's own messages."""

from __future__ import annotations

import functools
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg
from rosbags.typesys import get_typestore as _rosbags_typestore
from rosbags.typesys.store import Typestore

from dsposer_ros.errors import BagError
from dsposer_ros.resources import message_definition_dir

# Interface packages of ours that a bag may carry; tf2_msgs is already in the Jazzy store.
CUSTOM_MESSAGE_PACKAGES = ("dsposer_msgs",)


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


def definition(msgtype: str) -> tuple[str, str]:
    """(ros2msg schema text with nested definitions, RIHS01 type hash) of a known type."""
    store = get_typestore()
    try:
        text, _ = store.generate_msgdef(msgtype, ros_version=2)
        return text, store.hash_rihs01(msgtype)
    except Exception as err:  # rosbags raises KeyError-like types for unknown messages
        raise BagError(f"unknown message type {msgtype}: {err}") from err

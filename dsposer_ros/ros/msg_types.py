"""Message classes by their ROS type name ("pkg/msg/Type"), without rosidl_runtime_py."""

from __future__ import annotations

import importlib
from typing import Any

from dsposer_ros.errors import DsposerError


def message_class(msgtype: str) -> Any:
    parts = msgtype.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise DsposerError(f"not a message type name: {msgtype!r}")
    package, kind, name = parts
    try:
        module = importlib.import_module(f"{package}.{kind}")
        return getattr(module, name)
    except (ImportError, AttributeError) as err:
        raise DsposerError(f"message type {msgtype} is not installed: {err}") from err

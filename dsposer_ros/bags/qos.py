"""Offered QoS profiles as rosbag2 (Jazzy) stores them, without rclpy.

rosbag2 keeps, per topic, the QoS profiles its publishers offered: in metadata.yaml (version 9) as
a YAML list of mappings with policy names as strings, and in each MCAP channel's metadata under
`offered_qos_profiles` as that list dumped to YAML text. Version 8 and older wrote the policies as
integers (the rmw enum values); we read both and write the version 9 form.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import yaml

from dsposer_ros.errors import BagError

# rmw enum values (what version <= 8 wrote) -> the names rmw_qos_*_policy_to_str gives.
HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
RELIABILITY = {
    0: "system_default",
    1: "reliable",
    2: "best_effort",
    3: "unknown",
    4: "best_available",
}
DURABILITY = {
    0: "system_default",
    1: "transient_local",
    2: "volatile",
    3: "unknown",
    4: "best_available",
}
LIVELINESS = {
    0: "system_default",
    1: "automatic",
    2: "manual_by_node",
    3: "manual_by_topic",
    4: "unknown",
    5: "best_available",
}

# rmw's "infinite" duration (RMW_DURATION_INFINITE), what Jazzy reports for an unset deadline.
INFINITE_NS = 2**63 - 1


@dataclass(frozen=True)
class OfferedQos:
    """One publisher's offered QoS; durations in nanoseconds, policies by rmw name."""

    history: str = "keep_last"
    depth: int = 10
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline_ns: int = INFINITE_NS
    lifespan_ns: int = INFINITE_NS
    liveliness: str = "automatic"
    liveliness_lease_duration_ns: int = INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    def to_dict(self) -> dict[str, Any]:
        """The version 9 mapping, keys in rosbag2's order."""
        return {
            "history": self.history,
            "depth": self.depth,
            "reliability": self.reliability,
            "durability": self.durability,
            "deadline": _time_dict(self.deadline_ns),
            "lifespan": _time_dict(self.lifespan_ns),
            "liveliness": self.liveliness,
            "liveliness_lease_duration": _time_dict(self.liveliness_lease_duration_ns),
            "avoid_ros_namespace_conventions": self.avoid_ros_namespace_conventions,
        }

    @classmethod
    def from_dict(cls, item: dict[str, Any]) -> OfferedQos:
        return cls(
            history=_policy(item["history"], HISTORY),
            depth=int(item.get("depth", 0)),
            reliability=_policy(item["reliability"], RELIABILITY),
            durability=_policy(item["durability"], DURABILITY),
            deadline_ns=_time_ns(item["deadline"]),
            lifespan_ns=_time_ns(item["lifespan"]),
            liveliness=_policy(item["liveliness"], LIVELINESS),
            liveliness_lease_duration_ns=_time_ns(item["liveliness_lease_duration"]),
            avoid_ros_namespace_conventions=bool(item.get("avoid_ros_namespace_conventions")),
        )


def _time_dict(ns: int) -> dict[str, int]:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _time_ns(value: dict[str, Any]) -> int:
    return min(int(value["sec"]) * 1_000_000_000 + int(value["nsec"]), INFINITE_NS)


def _policy(value: object, names: dict[int, str]) -> str:
    if isinstance(value, bool):
        raise ValueError(f"policy {value!r} is not a name or a number")
    if isinstance(value, int):
        return names.get(value, "unknown")
    name = str(value).lower()
    return name if name in names.values() else "unknown"


def profiles_to_list(profiles: tuple[OfferedQos, ...]) -> list[dict[str, Any]]:
    """What metadata.yaml version 9 holds under offered_qos_profiles."""
    return [p.to_dict() for p in profiles]


def dump_profiles(profiles: tuple[OfferedQos, ...]) -> str:
    """What an MCAP channel holds under offered_qos_profiles: the list as YAML text."""
    return yaml.safe_dump(profiles_to_list(profiles), sort_keys=False).strip()


def parse_profiles(value: object) -> tuple[OfferedQos, ...]:
    """Profiles from YAML text (MCAP channel), a list (metadata.yaml v9) or '' (none recorded)."""
    if value is None or value == "":
        return ()
    try:
        items = yaml.safe_load(value) if isinstance(value, str) else value
        if items is None:
            return ()
        if not isinstance(items, list):
            raise ValueError("not a list")
        return tuple(OfferedQos.from_dict(item) for item in items)
    except (yaml.YAMLError, ValueError, KeyError, TypeError, AttributeError) as err:
        raise BagError(f"unreadable offered_qos_profiles: {type(err).__name__}: {err}") from err


def replay_durability(profiles: tuple[OfferedQos, ...]) -> str:
    """Latched (transient_local) only if every recorded publisher was, as rosbag2 replays."""
    if profiles and all(p.durability == "transient_local" for p in profiles):
        return "transient_local"
    return "volatile"

"""rclpy QoS profiles <-> the offered QoS that bags store (dsposer_ros.bags.qos)."""

from __future__ import annotations

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

from dsposer_ros.bags.qos import OfferedQos, replay_durability


def offered_qos(profile: QoSProfile) -> OfferedQos:
    """What a discovered publisher offers, as rosbag2 records it (history and depth are not
    carried by discovery: rmw reports them as unknown and 0)."""
    return OfferedQos(
        history=HistoryPolicy(profile.history).name.lower(),
        depth=int(profile.depth),
        reliability=ReliabilityPolicy(profile.reliability).name.lower(),
        durability=DurabilityPolicy(profile.durability).name.lower(),
        deadline_ns=profile.deadline.nanoseconds,
        lifespan_ns=profile.lifespan.nanoseconds,
        liveliness=LivelinessPolicy(profile.liveliness).name.lower(),
        liveliness_lease_duration_ns=profile.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def replay_profile(recorded: tuple[OfferedQos, ...], depth: int) -> QoSProfile:
    """A player's publisher: reliable (every subscriber can connect), latched where every
    recorded publisher was (e.g. /tf_static), keep-last `depth`."""
    durable = replay_durability(recorded) == "transient_local"
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if durable else DurabilityPolicy.VOLATILE,
    )

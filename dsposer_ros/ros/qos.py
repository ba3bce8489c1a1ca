"""QoS profiles of the chain, in one place."""

from __future__ import annotations

from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data


def sensor_qos(depth: int = 100) -> QoSProfile:
    """qos_profile_sensor_data (best effort: matches any publisher) with a deeper history, so a
    burst (a bag played fast, a busy executor) is queued rather than overwritten."""
    profile = QoSProfile(depth=depth)
    profile.reliability = qos_profile_sensor_data.reliability
    profile.durability = qos_profile_sensor_data.durability
    profile.history = qos_profile_sensor_data.history
    return profile


def chain_qos(depth: int = 50) -> QoSProfile:
    """Reliable, for the chain's own derived topics (observations, trajectories, body poses)."""
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)

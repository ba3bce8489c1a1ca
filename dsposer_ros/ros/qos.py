"""QoS profiles of the chain, in one place (choices and measurements: docs/architecture.md)."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def sensor_qos(depth: int = 100) -> QoSProfile:
    """Inputs a driver may publish (head pose, IMU, hands, camera): BEST_AVAILABLE, so reliable
    publishers (the bag player) stay reliable and best-effort ones (SensorDataQoS drivers) match;
    subscribe with dsposer_ros.ros.inputs.subscribe_input(sensor=True), which falls back to best
    effort when a best-effort publisher appears after the subscription. The deep history queues
    a burst (a bag played fast, a busy executor) rather than overwriting it."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.BEST_AVAILABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def image_qos(depth: int = 30) -> QoSProfile:
    """Camera images: as sensor_qos, with a history of about a second at 30 Hz (a slow detector
    works on recent frames; what overflows is counted as lost)."""
    return sensor_qos(depth)


def chain_qos(depth: int = 50) -> QoSProfile:
    """Reliable, for the chain's own derived topics (observations, trajectories, body poses)."""
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)

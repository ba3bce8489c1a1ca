"""Subscriptions that take what any publisher offers and count what never reached the callback.

`subscribe_input` is how every node subscribes: the callback is guarded (an exception becomes an
ERROR on /diagnostics), and the publishers' sequence numbers (rmw MessageInfo
`publication_sequence_number`) show the messages lost on the way, in transport or by an
overflowing subscription queue; they are counted as the drop reason
`lost before the node (<topic>)`.

With `sensor=True` (inputs a driver may publish: head pose, IMU, hands, camera) the subscription
starts BEST_AVAILABLE: reliable if every publisher found then is reliable (the bag player: lost
UDP fragments are resent), best effort if one is not. A best-effort publisher that appears later is
incompatible with a reliable subscription and would deliver nothing, so on the first
"incompatible QoS" event the subscription is made again as best effort, which matches every
publisher.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import InvalidHandle
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from dsposer_ros.ros.diagnostics import DiagnosticsReporter

# Publishers of one topic whose sequence numbers are followed (the least recently seen go first).
MAX_PUBLISHERS = 8


class SequenceGaps:
    """Messages missing between consecutive publication sequence numbers of one topic.

    MessageInfo carries no publisher id in rclpy, so a message is taken to continue the publisher
    whose last number is the nearest below its own; a number below all of them starts a new
    publisher (a late joiner or a restart). Exact with one publisher; with several on one topic
    a loss right where their numbers cross can be attributed to the wrong one.
    """

    def __init__(self, max_publishers: int = MAX_PUBLISHERS) -> None:
        self.max_publishers = max_publishers
        self._last: list[int] = []  # last sequence number per publisher, most recently seen last
        self.supported = True

    def lost(self, sequence: int | None) -> int:
        """Register one received sequence number; -> how many were skipped before it."""
        if not sequence:  # None or 0: the rmw does not provide them
            self.supported = False
            return 0
        if sequence in self._last:
            return 0  # a duplicate delivery: nothing lost
        below = [s for s in self._last if s < sequence]
        gap = 0
        if below:
            previous = max(below)
            self._last.remove(previous)
            gap = sequence - previous - 1
        self._last.append(sequence)
        del self._last[: -self.max_publishers]
        return gap


def sensor_fallback_qos(qos: QoSProfile) -> QoSProfile:
    """The same profile, best effort (matches every publisher)."""
    return QoSProfile(
        history=qos.history,
        depth=qos.depth,
        reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=qos.durability,
    )


class InputSubscription:
    """One input topic: guarded callback, losses counted, best-effort fallback for sensors."""

    def __init__(
        self,
        node: Node,
        msg_type: Any,
        topic: str,
        callback: Callable[[Any], None],
        qos: QoSProfile,
        diagnostics: DiagnosticsReporter,
        *,
        sensor: bool,
        lost_reason: str | None = None,
        drain: bool = False,
        after: Callable[[], None] | None = None,
    ) -> None:
        self.node, self.msg_type, self.topic = node, msg_type, topic
        self.lost_reason = lost_reason or f"lost before the node ({topic})"
        self.diagnostics = diagnostics
        self.gaps = SequenceGaps()
        self._callback = diagnostics.guard(callback)
        self._sensor = sensor
        self.drain = drain
        self._after = None if after is None else diagnostics.guard(after)
        # BEST_AVAILABLE resolves inside the middleware; rclpy keeps the requested policy.
        self.fell_back = False
        # When the middleware received the message being handled (system clock, ns; 0: not
        # known): a node busy elsewhere takes it later, and only this says when it came.
        self.received_ns = 0
        self.subscription = self._create(qos)

    def _create(self, qos: QoSProfile) -> Any:
        events = SubscriptionEventCallbacks(incompatible_qos=self._on_incompatible)
        return self.node.create_subscription(
            self.msg_type, self.topic, self._on_message, qos, event_callbacks=events
        )

    def _on_message(self, msg: Any, info: dict[str, Any]) -> None:
        self._handle(msg, info)
        if self.drain:
            self._drain()
        if self._after is not None:
            self._after()

    def _drain(self) -> None:
        # The executor takes one message per reader per wait, so behind a slow callback (an
        # inference) a 60 Hz head reader is emptied at the inference rate and its poses wait
        # there ever longer (bench-graph: 0.5-0.7 s). Take what it holds now instead, at most
        # a queue's worth, so a publisher faster than the callback cannot hold the node here.
        sub = self.subscription
        for _ in range(max(sub.qos_profile.depth, 1)):
            try:
                with sub.handle:  # rclpy's executors take messages the same way
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
            except Exception as err:  # destroyed meanwhile, or an rclpy without this call
                if not isinstance(err, InvalidHandle):
                    self.drain = False
                    self.node.get_logger().warning(f"cannot drain {self.topic}: {err!r}")
                return
            if taken is None:
                return
            self._handle(*taken)

    def _handle(self, msg: Any, info: dict[str, Any]) -> None:
        self.received_ns = int(info.get("received_timestamp") or 0)
        self.diagnostics.received(self.topic, msg, self.received_ns)
        lost = self.gaps.lost(info.get("publication_sequence_number"))
        if lost:
            self.diagnostics.drop(self.lost_reason, n=lost)
        self._callback(msg)

    def _on_incompatible(self, event: Any) -> None:
        if not self._sensor or self.fell_back:
            self.diagnostics.warn(
                f"incompatible QoS on {self.topic}",
                f"a publisher on {self.topic} offers an incompatible QoS "
                f"(policy {event.last_policy_kind}); nothing is received from it",
            )
            return
        old = self.subscription
        self.fell_back = True
        self.subscription = self._create(sensor_fallback_qos(old.qos_profile))
        self.node.destroy_subscription(old)
        self.node.get_logger().info(
            f"a best-effort publisher appeared on {self.topic}: subscribing best effort"
        )


def subscribe_input(
    node: Node,
    msg_type: Any,
    topic: str,
    callback: Callable[[Any], None],
    qos: QoSProfile,
    diagnostics: DiagnosticsReporter,
    *,
    sensor: bool = False,
    lost_reason: str | None = None,
    drain: bool = False,
    after: Callable[[], None] | None = None,
) -> InputSubscription:
    """Subscribe `callback` to `topic` (see the module docstring); keep the returned object.
    `lost_reason`: the drop reason for lost messages where a short queue loses them on purpose.
    `drain`: each time the executor hands over a message, the messages queued behind it are
    handled too (for cheap, fast inputs such as head poses beside a slow callback); `after`
    (guarded like the callback) runs once they all are."""
    return InputSubscription(node, msg_type, topic, callback, qos, diagnostics, sensor=sensor,
                             lost_reason=lost_reason, drain=drain, after=after)  # fmt: skip

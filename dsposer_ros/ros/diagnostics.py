"""A small /diagnostics reporter (diagnostic_updater is not on PyPI): counts, drops and last error.

Each node owns one. Callbacks call `count(what)`, `drop(reason)` or `error(text)`; the reporter
publishes a DiagnosticArray once a second with the counts, the drop reasons and the worst recent
level, and logs each drop reason once, then every 100th time, so bad input cannot flood the log.
"""

from __future__ import annotations

import functools
import time
import traceback
from collections import Counter
from collections.abc import Callable
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import QoSProfile

from dsposer_ros.ros.params import steady_timer

# DiagnosticStatus levels (the message constants are bytes in rclpy; we compare ints).
OK = 0
WARN = 1
ERROR = 2

# A warning stays on /diagnostics this long after the last drop, so a glance at it sees the problem.
STICKY_S = 5.0


class DiagnosticsReporter:
    def __init__(self, node: Node, name: str | None = None, period_s: float = 1.0) -> None:
        self._node = node
        self._name = name or f"{node.get_namespace().rstrip('/')}/{node.get_name()}"
        self._pub = node.create_publisher(DiagnosticArray, "/diagnostics", QoSProfile(depth=10))
        self.counts: Counter[str] = Counter()
        self.drops: Counter[str] = Counter()
        self.values: dict[str, str] = {}
        self._last_problem_level = OK
        self._last_problem_text = ""
        self._last_problem_time = -1e9
        self._timer = steady_timer(node, period_s, self.publish)

    def count(self, what: str, n: int = 1) -> None:
        self.counts[what] += n

    def set_value(self, key: str, value: object) -> None:
        self.values[key] = str(value)

    def drop(self, reason: str, detail: str = "") -> None:
        """Something was dropped; warn (rate-limited) and show it on /diagnostics."""
        self.drops[reason] += 1
        n = self.drops[reason]
        if n == 1 or n % 100 == 0:
            extra = f": {detail}" if detail else ""
            self._node.get_logger().warning(f"dropped ({reason}, {n} so far){extra}")
        self._problem(WARN, f"dropped: {reason}")

    def error(self, text: str) -> None:
        self._node.get_logger().error(text)
        self._problem(ERROR, text)

    def guard(self, callback: Callable[..., None]) -> Callable[..., None]:
        """The callback, made unable to kill the node: an exception becomes an ERROR on
        /diagnostics and one logged traceback per kind (it is a bug to fix, not input to drop)."""

        @functools.wraps(callback)
        def guarded(*args: Any) -> None:
            try:
                callback(*args)
            except Exception as err:
                kind = f"{getattr(callback, '__name__', 'callback')}: {type(err).__name__}"
                self.counts[f"internal errors ({kind})"] += 1
                if self.counts[f"internal errors ({kind})"] == 1:
                    self._node.get_logger().error(traceback.format_exc())
                self._problem(ERROR, f"internal error in {kind}: {err}")

        return guarded

    def clear_error(self) -> None:
        self._last_problem_level = OK
        self._last_problem_text = ""

    def _problem(self, level: int, text: str) -> None:
        if level >= self._last_problem_level or self._stale():
            self._last_problem_level = level
            self._last_problem_text = text
        self._last_problem_time = time.monotonic()

    def _stale(self) -> bool:
        return time.monotonic() - self._last_problem_time > STICKY_S

    def status(self) -> DiagnosticStatus:
        level, text = OK, "ok"
        if self._last_problem_level == ERROR:
            level, text = ERROR, self._last_problem_text
        elif self._last_problem_level == WARN and not self._stale():
            level, text = WARN, self._last_problem_text
        values = [KeyValue(key=k, value=str(v)) for k, v in sorted(self.counts.items())]
        values += [KeyValue(key=f"dropped: {k}", value=str(v))
                   for k, v in sorted(self.drops.items())]
        values += [KeyValue(key=k, value=v) for k, v in sorted(self.values.items())]
        return DiagnosticStatus(
            level=bytes([level]), name=self._name, message=text, hardware_id="dsposer_ros",
            values=values,
        )

    def publish(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        msg.status = [self.status()]
        self._pub.publish(msg)

"""A small /diagnostics reporter (diagnostic_updater is not on PyPI): counts, drops and last error.

Each node owns one. Callbacks call `count(what)`, `drop(reason)` (an input lost, with a WARN),
`skip(reason)` (an input left out on purpose, e.g. decimated: counted, not a warning), `warn(key,
text)` or `error(text)`; the reporter publishes a DiagnosticArray once a second with the counts,
the drop and skip reasons and the worst recent level. Rates and latency (dsposer_ros/metering.py,
steady time, over the last RATE_WINDOW_S): `received(topic, msg)` per input message (ros/inputs.py
calls it) and `published(topic, stamp_ns)` per output give `input rate (Hz) <topic>` and `output
rate (Hz) <topic>`; an output whose stamp is that of a head pose received on
`latency_reference_topic` adds `latency (ms) <topic>` (p50 / p95 / max from that head pose's
arrival to the output: the time the node took, queueing included) and `p95 latency (ms) <topic>`
(that p95 alone, a number a plot draws); arrival is when the middleware received the message,
and `reader delay (ms) <topic>` how long inputs waited in the reader before the node took
them (a node that cannot keep up shows it here first). `state` (a callable) gives the
node's state (`state` value, e.g. a lifecycle node's). Every warning and drop reason is logged the
first time, then at most once per LOG_EVERY_S with how many happened since ("(x29 since)"), so
bad input cannot flood the log. Under use_sim_time nothing is published before the first /clock
(a stamp of 0 would be a lie on a recording).
"""

from __future__ import annotations

import functools
import threading
import time
import traceback
from collections import Counter
from collections.abc import Callable
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import QoSProfile

from dsposer_ros.metering import ArrivalTimes, LatencyWindow, RateMeter, format_percentiles
from dsposer_ros.ros.params import steady_timer

# DiagnosticStatus levels (the message constants are bytes in rclpy; we compare ints).
OK = 0
WARN = 1
ERROR = 2

# A warning stays on /diagnostics this long after the last drop, so a glance at it sees the problem.
STICKY_S = 5.0
# A repeated warning is logged again at most this often, with the number since the last line.
LOG_EVERY_S = 5.0
# Rates and latency percentiles are over this much steady time.
RATE_WINDOW_S = 5.0
# A reader delay beyond this (or below 0) says the system clock stepped, not that input waited.
MAX_READER_DELAY_S = 60.0


class DiagnosticsReporter:
    def __init__(self, node: Node, name: str | None = None, period_s: float = 1.0) -> None:
        self._node = node
        self._name = name or f"{node.get_namespace().rstrip('/')}/{node.get_name()}"
        self._pub = node.create_publisher(DiagnosticArray, "/diagnostics", QoSProfile(depth=10))
        self.counts: Counter[str] = Counter()
        self.drops: Counter[str] = Counter()
        self.skips: Counter[str] = Counter()
        self._log_times: dict[str, float] = {}
        self._log_texts: dict[str, str] = {}
        self._unlogged: Counter[str] = Counter()
        self.values: dict[str, str] = {}
        self._last_problem_level = OK
        self._last_problem_text = ""
        self._last_problem_time = -1e9
        self.latency_reference_topic = ""
        self.state: Callable[[], str] | None = None
        self._inputs: dict[str, RateMeter] = {}
        self._outputs: dict[str, RateMeter] = {}
        self._latency: dict[str, LatencyWindow] = {}
        self._reader_delay: dict[str, LatencyWindow] = {}
        self._head_arrivals = ArrivalTimes()
        self._meter_lock = threading.Lock()  # the bag player publishes from its own thread
        self._timer = steady_timer(node, period_s, self.publish)

    def count(self, what: str, n: int = 1) -> None:
        self.counts[what] += n

    def received(self, topic: str, msg: Any = None, received_ns: int = 0) -> None:
        """One input message arrived on `topic` (before any check); `received_ns`: when the
        middleware received it (system clock; 0: not known), so the time it then waited in the
        reader counts as `reader delay (ms) <topic>` and as part of the node's latency."""
        now = time.monotonic()
        header = getattr(msg, "header", None)
        waited = (time.time_ns() - received_ns) / 1e9 if received_ns > 0 else 0.0
        known = 0.0 <= waited < MAX_READER_DELAY_S  # a system clock stepped meanwhile: unknown
        waited = waited if known else 0.0
        with self._meter_lock:
            self._inputs.setdefault(topic, RateMeter(RATE_WINDOW_S)).tick(now)
            if received_ns > 0 and known:
                self._reader_delay.setdefault(topic, LatencyWindow(RATE_WINDOW_S)).add(now, waited)
            if topic == self.latency_reference_topic and header is not None:
                stamp = header.stamp
                self._head_arrivals.arrived(
                    stamp.sec * 1_000_000_000 + stamp.nanosec, now - waited
                )

    def published(self, topic: str, stamp_ns: int | None = None) -> None:
        """One output message went out on `topic`, answering the head pose of `stamp_ns`."""
        now = time.monotonic()
        with self._meter_lock:
            self._outputs.setdefault(topic, RateMeter(RATE_WINDOW_S)).tick(now)
            arrival = None if stamp_ns is None else self._head_arrivals.arrival(stamp_ns)
            if arrival is not None:
                window = self._latency.setdefault(topic, LatencyWindow(RATE_WINDOW_S))
                window.add(now, now - arrival)

    def set_value(self, key: str, value: object) -> None:
        self.values[key] = str(value)

    def drop(self, reason: str, detail: str = "", n: int = 1) -> None:
        """`n` inputs were dropped; warn (rate-limited) and show it on /diagnostics."""
        self.drops[reason] += n
        extra = f": {detail}" if detail else ""
        self._log(f"drop: {reason}", f"dropped ({reason}, {self.drops[reason]} so far){extra}", n)
        self._problem(WARN, f"dropped: {reason}")

    def skip(self, reason: str, n: int = 1) -> None:
        """`n` inputs were left out by design (decimation): counted, no warning."""
        self.skips[reason] += n

    def warn(self, key: str, text: str) -> None:
        """Log a warning (rate-limited per key) and show it on /diagnostics."""
        self._log(key, text)
        self._problem(WARN, text)

    def _log(self, key: str, text: str, n: int = 1) -> None:
        self._log_texts[key] = text
        last = self._log_times.get(key)
        if last is not None and time.monotonic() - last < LOG_EVERY_S:
            self._unlogged[key] += n
            return
        self._write_log(key)

    def _write_log(self, key: str) -> None:
        since = self._unlogged.pop(key, 0)
        self._log_times[key] = time.monotonic()
        suffix = f" (x{since} since the last such message)" if since else ""
        self._node.get_logger().warning(self._log_texts[key] + suffix)

    def _flush_logs(self) -> None:
        """Say how often a suppressed warning recurred, once its quiet period is over."""
        now = time.monotonic()
        for key in [k for k in self._unlogged if now - self._log_times[k] >= LOG_EVERY_S]:
            self._write_log(key)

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
        values += [
            KeyValue(key=f"dropped: {k}", value=str(v)) for k, v in sorted(self.drops.items())
        ]
        values += [
            KeyValue(key=f"skipped: {k}", value=str(v)) for k, v in sorted(self.skips.items())
        ]
        values += [KeyValue(key=k, value=v) for k, v in sorted(self.values.items())]
        values += self._meter_values()
        return DiagnosticStatus(
            level=bytes([level]),
            name=self._name,
            message=text,
            hardware_id="dsposer_ros",
            values=values,
        )

    def _meter_values(self) -> list[KeyValue]:
        with self._meter_lock:
            return self._meter_values_unlocked()

    def _meter_values_unlocked(self) -> list[KeyValue]:
        now = time.monotonic()
        values = [KeyValue(key="state", value=self.state())] if self.state is not None else []
        for kind, meters in (("input", self._inputs), ("output", self._outputs)):
            values += [
                KeyValue(key=f"{kind} rate (Hz) {topic}", value=f"{meter.rate(now):.1f}")
                for topic, meter in sorted(meters.items())
            ]
        for topic, window in sorted(self._reader_delay.items()):
            p = window.percentiles(now)
            values.append(KeyValue(key=f"reader delay (ms) {topic}", value=format_percentiles(p)))
        for topic, window in sorted(self._latency.items()):
            p = window.percentiles(now)
            values.append(KeyValue(key=f"latency (ms) {topic}", value=format_percentiles(p)))
            # One number a plot can draw (Foxglove plots numeric strings; the layout does).
            p95 = "nan" if p is None else f"{p.p95 * 1000:.1f}"
            values.append(KeyValue(key=f"p95 latency (ms) {topic}", value=p95))
        return values

    def publish(self) -> None:
        self._flush_logs()
        now = self._node.get_clock().now()
        if now.nanoseconds == 0:
            return  # use_sim_time before the first /clock
        msg = DiagnosticArray()
        msg.header.stamp = now.to_msg()
        msg.status = [self.status()]
        self._pub.publish(msg)

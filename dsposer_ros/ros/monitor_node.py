"""`dsposer monitor`: subscribes /diagnostics, /clock and the chain's topics (dsposer_ros/graph.py
TOPICS) and prints dsposer_ros/monitor.py's report, refreshed in place on a terminal (ANSI), as
periodic blocks otherwise. Ctrl-C, `--duration` or `--once` end it with the last report.

Chain messages are taken raw: their header stamp is read from the CDR bytes (a stamped message
starts with its Header), so watching a topic costs no deserialisation.
"""

from __future__ import annotations

import os
import signal
import struct
import sys
import time
from types import FrameType

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from dsposer_ros.dds import apply_dds_environment
from dsposer_ros.graph import TOPICS
from dsposer_ros.monitor import MonitorState
from dsposer_ros.ros.msg_types import message_class

CLEAR = "\x1b[H\x1b[J"  # cursor home, clear to the end: redraw in place
# Best effort matches every publisher (reliable ones too): a monitor must not change the graph.
WATCH_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
ONCE_LISTEN_S = 2.0


def header_stamp_ns(cdr: bytes) -> int | None:
    """The header stamp of a serialised stamped message (CDR: 4-byte encapsulation, then
    int32 sec, uint32 nanosec), or None if it is too short."""
    if len(cdr) < 12:
        return None
    order = "<" if cdr[1] & 1 else ">"
    sec, nanosec = struct.unpack_from(f"{order}iI", cdr, 4)
    return sec * 1_000_000_000 + nanosec


def run_monitor(
    duration_s: float = 0.0, once: bool = False, period_s: float = 1.0, window_s: float = 5.0
) -> int:
    apply_dds_environment()
    stop = {"requested": False}

    def request_stop(signum: int, frame: FrameType | None) -> None:
        stop["requested"] = True

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, request_stop)
    state = MonitorState([t.name for t in TOPICS], window_s)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(f"dsposer_monitor_{os.getpid()}")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    for topic in TOPICS:
        node.create_subscription(
            message_class(topic.msgtype), topic.name,
            lambda data, t=topic.name: state.on_message(
                t, header_stamp_ns(data), time.monotonic(), time.time_ns()
            ),
            WATCH_QOS, raw=True,
        )  # fmt: skip
    node.create_subscription(
        Clock, "/clock",
        lambda m: state.on_clock(m.clock.sec * 1_000_000_000 + m.clock.nanosec, time.monotonic()),
        WATCH_QOS,
    )  # fmt: skip

    def on_diagnostics(msg: DiagnosticArray) -> None:
        now = time.monotonic()
        for s in msg.status:
            level = s.level[0] if isinstance(s.level, bytes) else int(s.level)
            state.on_status(s.name, level, s.message, {kv.key: kv.value for kv in s.values}, now)

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, QoSProfile(depth=50))
    tty = sys.stdout.isatty()
    start = time.monotonic()
    if once:
        duration_s = max(period_s, ONCE_LISTEN_S)
    next_report = start + period_s
    try:
        while not stop["requested"]:
            now = time.monotonic()
            if duration_s > 0 and now - start >= duration_s:
                break
            executor.spin_once(timeout_sec=min(0.05, max(next_report - now, 0.0)))
            if not once and time.monotonic() >= next_report:
                _show(state.render(time.monotonic()), tty)
                next_report += period_s
    finally:
        _show(state.render(time.monotonic()), tty)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _show(report: str, tty: bool) -> None:
    if tty:
        sys.stdout.write(CLEAR + report + "\n")
    else:
        sys.stdout.write(f"--- {time.strftime('%H:%M:%S')}\n{report}\n\n")
    sys.stdout.flush()

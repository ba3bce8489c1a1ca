"""The Jazzy entry-point pattern shared by every node's main().

Ctrl-C / SIGTERM does not drop what is already queued: the node first handles the messages that
have arrived and waits (briefly) until its reliable subscribers have acknowledged what it
published, then closes. Stopping a chain of nodes one after the other, upstream first (as
`dsposer demo` does), thus passes every message through to the end, however far behind a node was.
A node that produces on its own (the bag player) sets `drain_on_stop = False` and stops at once.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable
from types import FrameType

import rclpy
from rclpy.duration import Duration
from rclpy.executors import (
    ExternalShutdownException,
    SingleThreadedExecutor,
    TimeoutException,
)
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

DRAIN_QUIET_S = 0.05  # nothing more arrived for this long: the queues are empty
DRAIN_MAX_S = 10.0
ACK_TIMEOUT_S = 2.0


def run_node(make_node: Callable[[], Node], args: list[str] | None = None) -> int:
    """init, spin until Ctrl-C / SIGTERM (or until a node with `finished()` says so), drain,
    clean up. Returns the node's `exit_code` attribute (0 when it has none) for sys.exit."""
    stop = _StopSignal()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node: Node | None = None
    try:
        node = make_node()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        finished = getattr(node, "finished", None)
        while rclpy.ok() and not stop.requested and not (callable(finished) and finished()):
            executor.spin_once(timeout_sec=0.1)
        if stop.requested and rclpy.ok() and getattr(node, "drain_on_stop", True):
            _drain(executor, node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return int(getattr(node, "exit_code", 0) or 0)


class _StopSignal:
    """SIGINT / SIGTERM ask the spin loop to stop (a second one stops at once)."""

    def __init__(self) -> None:
        self.requested = False
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True


def _drain(executor: SingleThreadedExecutor, node: Node) -> None:
    """Handle what has already arrived, then let reliable subscribers acknowledge our output."""
    deadline = time.monotonic() + DRAIN_MAX_S
    while time.monotonic() < deadline:
        try:
            handler, _, _ = executor.wait_for_ready_callbacks(timeout_sec=DRAIN_QUIET_S)
        except TimeoutException:
            break
        handler()  # node callbacks report their own errors (DiagnosticsReporter.guard)
    deadline = time.monotonic() + ACK_TIMEOUT_S
    for publisher in node.publishers:
        left = deadline - time.monotonic()
        if left <= 0:
            break
        publisher.wait_for_all_acked(Duration(seconds=left))

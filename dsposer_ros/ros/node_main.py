"""The Jazzy entry-point pattern shared by every node's main()."""

from __future__ import annotations

from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node


def run_node(make_node: Callable[[], Node], args: list[str] | None = None) -> int:
    """init, spin until Ctrl-C / SIGTERM (or until a node with `finished()` says so), clean up.

    Returns the node's `exit_code` attribute (0 when it has none) for sys.exit.
    """
    rclpy.init(args=args)
    node: Node | None = None
    try:
        node = make_node()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        finished = getattr(node, "finished", None)
        while rclpy.ok() and not (callable(finished) and finished()):
            executor.spin_once(timeout_sec=0.1)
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

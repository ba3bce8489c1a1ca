"""A node's process started ahead of need, for `dsposer up --standby`.

    python -m dsposer_ros.standby [--preload onnxruntime]... MODULE [NODE ARGS...]

imports the node's module and what it will load (rclpy, the messages, numpy; with --preload,
modules it imports only when it loads a model): most of a node's start, ~0.7 s of its ~0.8 s
here. Then it waits with no ROS participant, so it is not
part of the graph. SIGUSR1 makes it the node: it runs MODULE's main with the node's arguments,
as the node's own command would. SIGINT / SIGTERM while it waits end it quietly (exit 0).
"""

from __future__ import annotations

import importlib
import signal
import sys

TAKE_OVER = signal.SIGUSR1
_WAITED = {TAKE_OVER, signal.SIGINT, signal.SIGTERM}
# The next standby starts this long after a takeover, not while the node that took over is
# catching up: a standby's imports take most of a core for ~0.7 s.
NEXT_STANDBY_AFTER_S = 5.0


def main(argv: list[str] | None = None) -> int:
    # Before the node's imports, so a takeover (or a stop) sent while they run waits for sigwait
    # below instead of killing the process (SIGUSR1's default action). `up` blocks them already
    # in the child before exec (launching.ProcessGraph.start_command(standby=True)), which also
    # covers Python's own start.
    signal.pthread_sigmask(signal.SIG_BLOCK, _WAITED)
    argv = sys.argv[1:] if argv is None else argv
    preload = []
    while argv and argv[0] == "--preload" and len(argv) > 1:
        preload.append(argv[1])
        argv = argv[2:]
    if not argv:
        print("usage: python -m dsposer_ros.standby [--preload M]... MODULE [ARGS...]",
              file=sys.stderr)  # fmt: skip
        return 2
    module_name, node_args = argv[0], argv[1:]
    module = importlib.import_module(module_name)
    for name in preload:  # what the node imports only when it loads its model
        importlib.import_module(name)
    print(f"standby for {module_name}: ready", flush=True)
    got = signal.sigwait(_WAITED)
    if got != TAKE_OVER:
        return 0
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _WAITED)
    sys.argv = [module_name, *node_args]
    print(f"standby for {module_name}: taking over", flush=True)
    module.main()
    return 0


if __name__ == "__main__":
    sys.exit(main())

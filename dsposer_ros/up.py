"""`dsposer up`: the live graph (dsposer_ros/graph.py) without `launch`.

Each node its own process (as `ros2 launch dsposer_ros dsposer.launch.py` starts them), with its
config file and the run's parameter file, its output on our stdout prefixed `[node] `; or, with
`one_process`, every node in this process on a multi-threaded executor (no hops between
processes: lower median latency, but one interpreter lock, so longer tails on few cores; figures
in the README). Ctrl-C / SIGTERM stops the nodes upstream
first, each handling what it was sent before it exits. A node that exits with an error stops the
graph; the exit code is then 1. The bag player finishing its bag is not an error: the rest of the
graph runs on until stopped.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path
from types import FrameType

from dsposer_ros.graph import PlannedNode
from dsposer_ros.launching import NodeProcess, ProcessGraph, node_command


class _Stop:
    def __init__(self) -> None:
        self.requested = False
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.requested = True


def say(text: str) -> None:
    print(f"[up] {text}", flush=True)


def run_processes(nodes: list[PlannedNode], log_dir: Path) -> int:
    stop = _Stop()
    failed = False
    graph = ProcessGraph(log_dir)
    procs: dict[str, tuple[PlannedNode, NodeProcess]] = {}
    try:
        for node in nodes:
            procs[node.name] = (node, graph.start_command(node.name, node_command(node)))
        say(f"started {', '.join(procs)} (logs in {log_dir}); Ctrl-C stops")
        running = dict(procs)
        while running and not stop.requested and not failed:
            time.sleep(0.1)
            for name, (_, proc) in list(running.items()):
                code = proc.popen.poll()
                if code is None:
                    continue
                del running[name]
                if code != 0:
                    say(f"{name} exited with code {code}: stopping the graph")
                    failed = True
                else:
                    say(f"{name} finished")
    finally:
        if stop.requested:
            say("stopping (upstream first; each node handles what it was sent)")
        codes = {}
        for node, proc in sorted(procs.values(), key=lambda np: np[0].stop_order):
            codes[node.name] = graph.stop(proc, timeout_s=30.0)
    bad = {name: code for name, code in codes.items() if code != 0}
    if bad:
        say(f"exit codes: {bad}")
    return 1 if failed or bad else 0


def run(nodes: list[PlannedNode], log_dir: Path, one_process: bool = False) -> int:
    if one_process:
        from dsposer_ros.ros.one_process import run_nodes

        return run_nodes(nodes, log_dir)
    return run_processes(nodes, log_dir)

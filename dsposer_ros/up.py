"""`dsposer up`: the live graph (dsposer_ros/graph.py) without `launch`.

Each node its own process (as `ros2 launch dsposer_ros dsposer.launch.py` starts them), with its
config file and the run's parameter file, its output on our stdout prefixed `[node] `; or, with
`one_process`, every node in this process on a multi-threaded executor (no hops between
processes: lower median latency, but one interpreter lock, so longer tails on few cores; figures
in the README). Ctrl-C / SIGTERM stops the nodes upstream
first, each handling what it was sent before it exits. A node that exits with an error stops the
graph (the exit code is then 1) or, with `respawn`, is started again (not the player or the
recorder; a node that keeps dying right after its start still stops the graph). With `standby`
as well, each of those nodes has a spare process that has done its imports and waits
(dsposer_ros.standby): when the node dies the spare takes over at once, without the delay, and a
new spare is started 5 s later (not while the node that took over catches up). The bag player
finishing its bag is not an error: the rest of the graph runs on until stopped.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import FrameType

from dsposer_ros.errors import DsposerError
from dsposer_ros.graph import PlannedNode
from dsposer_ros.launching import NodeProcess, ProcessGraph, node_command, standby_command
from dsposer_ros.standby import NEXT_STANDBY_AFTER_S, TAKE_OVER


class _Stop:
    def __init__(self) -> None:
        self.requested = False
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.requested = True


def say(text: str) -> None:
    print(f"[up] {text}", flush=True)


# A node that dies this soon after its start, this many times in a row, is in a crash loop (a
# bad parameter, a missing library): starting it again would only repeat the error.
CRASH_LOOP_S = 10.0
CRASH_LOOP_STARTS = 3


@dataclass
class _Supervised:
    node: PlannedNode
    proc: NodeProcess
    started: float
    quick_exits: int = 0  # consecutive exits within CRASH_LOOP_S of the start
    restarts: int = 0
    due: float | None = None  # when to start it again (respawn)
    spare: NodeProcess | None = None  # its standby, waiting to take over
    spare_due: float | None = None  # when to start a standby
    spare_deaths: int = 0  # standbys that exited while waiting (an import error)


# Standbys that die while they wait (they only import) point at a broken install: after this many,
# the node goes on without one (the respawn path still starts it again).
SPARE_DEATHS = 3


def _tend_spare(graph: ProcessGraph, s: _Supervised, now: float,
                command: Callable[[PlannedNode], list[str]]) -> None:
    """Start the node's standby when due; notice one that died while it waited."""
    name = s.node.name
    if s.spare is not None and (code := s.spare.popen.poll()) is not None:
        s.spare, s.spare_deaths = None, s.spare_deaths + 1
        more = s.spare_deaths < SPARE_DEATHS
        say(f"the standby of {name} exited with code {code} while it waited: "
            + (f"starting another in {s.node.respawn_delay_s:g} s" if more else
               "going on without one (its log says why)"))  # fmt: skip
        s.spare_due = now + (s.node.respawn_delay_s or 0.0) if more else None
    if s.spare is None and s.spare_due is not None and now >= s.spare_due:
        s.spare, s.spare_due = graph.start_command(name, command(s.node), standby=True), None


def run_processes(
    nodes: list[PlannedNode], log_dir: Path,
    command: Callable[[PlannedNode], list[str]] = node_command, standby: bool = False,
    spare_command: Callable[[PlannedNode], list[str]] = standby_command,
) -> int:  # fmt: skip
    """Each node its own process until Ctrl-C / SIGTERM, the graph's end or a node's failure.
    A node with respawn_delay_s set is started again when it dies with an error (with standby:
    its spare takes over), unless it is in a crash loop; any other non-zero exit stops the
    graph."""
    stop = _Stop()
    failed = False
    graph = ProcessGraph(log_dir)
    nodes_by_name: dict[str, _Supervised] = {}
    try:
        for node in nodes:
            proc = graph.start_command(node.name, command(node))
            nodes_by_name[node.name] = _Supervised(node, proc, time.monotonic())
        respawned = [n.name for n in nodes if n.respawn_delay_s is not None]
        if standby:
            for name in respawned:
                nodes_by_name[name].spare_due = time.monotonic()
        say(f"started {', '.join(nodes_by_name)} (logs in {log_dir}); Ctrl-C stops"
            + (f"; {', '.join(respawned)} start again if they die" if respawned else "")
            + (" (each with a standby)" if standby and respawned else ""))
        running = set(nodes_by_name)
        while running and not stop.requested and not failed:
            time.sleep(0.05)
            now = time.monotonic()
            for name in sorted(running):
                s = nodes_by_name[name]
                _tend_spare(graph, s, now, spare_command)
                if s.due is not None:
                    if now >= s.due:
                        s.proc = graph.start_command(name, command(s.node))
                        s.started, s.due, s.restarts = now, None, s.restarts + 1
                        say(f"{name} started again (pid {s.proc.pid}, restart {s.restarts})")
                    continue
                code = s.proc.popen.poll()
                if code is None:
                    continue
                if code == 0:
                    say(f"{name} finished")
                    running.discard(name)
                    continue
                lived = now - s.started
                s.quick_exits = s.quick_exits + 1 if lived < CRASH_LOOP_S else 0
                if s.node.respawn_delay_s is None:
                    say(f"{name} exited with code {code}: stopping the graph")
                    failed = True
                elif s.quick_exits >= CRASH_LOOP_STARTS:
                    say(f"{name} exited with code {code}, {s.quick_exits} times within "
                        f"{CRASH_LOOP_S:g} s of its start: not starting it again; stopping the "
                        "graph (its log says why)")  # fmt: skip
                    failed = True
                elif s.spare is not None:
                    s.proc.popen.wait()  # reaped: its exit code is already known
                    s.spare.popen.send_signal(TAKE_OVER)
                    s.proc, s.spare, s.started = s.spare, None, now
                    s.restarts += 1
                    say(f"{name} exited with code {code} after {lived:.1f} s: its standby (pid "
                        f"{s.proc.pid}) takes over (restart {s.restarts})")  # fmt: skip
                    s.spare_due = now + max(s.node.respawn_delay_s, NEXT_STANDBY_AFTER_S)
                else:
                    say(f"{name} exited with code {code} after {lived:.1f} s: starting it "
                        f"again in {s.node.respawn_delay_s:g} s")  # fmt: skip
                    s.due = now + s.node.respawn_delay_s
                    if standby:  # as after a takeover: not while the new node starts
                        s.spare_due = s.due + NEXT_STANDBY_AFTER_S
    finally:
        if stop.requested:
            say("stopping (upstream first; each node handles what it was sent)")
        codes = {}
        for s in sorted(nodes_by_name.values(), key=lambda s: s.node.stop_order):
            codes[s.node.name] = graph.stop(s.proc, timeout_s=30.0)
            if s.spare is not None:
                graph.stop(s.spare, timeout_s=10.0)
    # a node that died and was waiting to start again is not an error of the stop
    bad = {name: code for name, code in codes.items()
           if code != 0 and nodes_by_name[name].due is None}  # fmt: skip
    if bad:
        say(f"exit codes: {bad}")
    return 1 if failed or bad else 0


def run(nodes: list[PlannedNode], log_dir: Path, one_process: bool = False,
        standby: bool = False) -> int:
    if one_process and any(n.respawn_delay_s is not None for n in nodes):
        raise DsposerError("respawn needs each node in its own process (not --one-process)")
    if standby and not any(n.respawn_delay_s is not None for n in nodes):
        raise DsposerError("a standby takes over a node that died: it needs --respawn")
    if one_process:
        from dsposer_ros.ros.one_process import run_nodes

        return run_nodes(nodes, log_dir)
    return run_processes(nodes, log_dir, standby=standby)

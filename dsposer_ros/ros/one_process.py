"""Every node of the graph in one process on a multi-threaded executor (`dsposer up --one-process`).

Parameters reach each node as in separate processes: its config file, then the run's parameter
file, then the run's parameters. A config file's `/**` section would reach every node of the
process, so each is rewritten under its node's fully qualified name first. Remaps and the namespace
are global arguments (every node gets them, as every process would). Callbacks of one node stay
serial (each node's default callback group is mutually exclusive); nodes run in parallel.
"""

from __future__ import annotations

import importlib
import time
from pathlib import Path
from typing import Any

import rclpy
import yaml
from rclpy.duration import Duration
from rclpy.executors import MultiThreadedExecutor, TimeoutException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from dsposer_ros.graph import PlannedNode
from dsposer_ros.ros.node_main import ACK_TIMEOUT_S, DRAIN_MAX_S, DRAIN_QUIET_S, _StopSignal

CLOSE_TIMEOUT_S = 10.0


def _nested(flat: dict[str, Any]) -> dict[str, Any]:
    """{'flow.max_lead_s': x} -> {'flow': {'max_lead_s': x}} (parameter files nest on dots)."""
    out: dict[str, Any] = {}
    for key, value in flat.items():
        *parents, leaf = key.split(".")
        level = out
        for part in parents:
            level = level.setdefault(part, {})
        level[leaf] = value
    return out


def _own_section(path: Path, node: PlannedNode) -> dict[str, Any]:
    """The parameters a config file gives `node` (its wildcard and its own sections)."""
    content = yaml.safe_load(path.read_text()) or {}
    names = {"/**", "**", node.name, f"/{node.name}", node.fully_qualified_name}
    params: dict[str, Any] = {}
    for key, section in content.items():
        if key in names and isinstance(section, dict):
            params.update(section.get("ros__parameters", {}))
    return params


def parameter_files(nodes: list[PlannedNode], folder: Path) -> list[Path]:
    """The global --params-file list for one process: configs, run file, run parameters."""
    folder.mkdir(parents=True, exist_ok=True)
    configs, run_params, shared = {}, {}, []
    for node in nodes:
        own = {}
        for path in node.params_files:
            if path.parent.name == "config" and path.stem == node.name:
                own.update(_own_section(path, node))
            elif path not in shared:
                shared.append(path)
        configs[node.fully_qualified_name] = {"ros__parameters": own}
        run_params[node.fully_qualified_name] = {"ros__parameters": _nested(node.params)}
    files = [folder / "configs.yaml", *shared, folder / "run.yaml"]
    files[0].write_text(yaml.safe_dump(configs))
    files[-1].write_text(yaml.safe_dump(run_params))
    return files


def _make(node: PlannedNode) -> Node:
    module, _, cls = node.node_class.partition(":")
    return getattr(importlib.import_module(module), cls)()


def run_nodes(nodes: list[PlannedNode], log_dir: Path) -> int:
    """Spin every node until Ctrl-C / SIGTERM or a failure; drain; -> exit code."""
    args = ["--ros-args"]
    for path in parameter_files(nodes, log_dir / "params"):
        args += ["--params-file", str(path)]
    for source, target in nodes[0].remaps if nodes else []:
        args += ["-r", f"{source}:={target}"]
    if nodes and nodes[0].namespace.strip("/"):
        args += ["-r", f"__ns:=/{nodes[0].namespace.strip('/')}"]
    stop = _StopSignal()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    executor = MultiThreadedExecutor()
    live: dict[str, Node] = {}
    failed = False
    try:
        for planned in sorted(nodes, key=lambda n: n.executable == "bag_player"):
            live[planned.name] = _make(planned)
            executor.add_node(live[planned.name])
        print(f"[up] {', '.join(live)} in one process; Ctrl-C stops", flush=True)
        while rclpy.ok() and not stop.requested and not failed:
            executor.spin_once(timeout_sec=0.1)
            for name, node in list(live.items()):
                finished = getattr(node, "finished", None)
                if callable(finished) and finished():
                    code = int(getattr(node, "exit_code", 0) or 0)
                    print(f"[up] {name} finished (exit code {code})", flush=True)
                    failed = failed or code != 0
                    _close(executor, live.pop(name))
        for name in [n for n, node in live.items() if not getattr(node, "drain_on_stop", True)]:
            _close(executor, live.pop(name))
        if rclpy.ok():
            _drain(executor, list(live.values()))
    except KeyboardInterrupt:
        pass
    finally:
        codes = [int(getattr(node, "exit_code", 0) or 0) for node in live.values()]
        # First let the callbacks in flight finish: a node destroyed under a running callback
        # fails in it (a body being published as its publisher goes). Executor.shutdown waits
        # for spin calls only; the callbacks run in the executor's thread pool (rclpy keeps it
        # in `_executor`), so wait for that too.
        executor.shutdown()
        pool = getattr(executor, "_executor", None)
        if pool is not None:
            pool.shutdown(wait=True)
        for node in list(live.values()):
            _close(None, node)
        rclpy.try_shutdown()
    return 1 if failed or any(codes) else 0


def _close(executor: MultiThreadedExecutor | None, node: Node) -> None:
    if executor is not None:
        executor.remove_node(node)
    close = getattr(node, "close", None)
    if callable(close):
        close()
    # A node producing in a thread of its own (the player: drain_on_stop False) ends it before
    # its publishers go.
    finished = getattr(node, "finished", None)
    own_thread = not getattr(node, "drain_on_stop", True) and callable(finished)
    deadline = time.monotonic() + CLOSE_TIMEOUT_S
    while own_thread and not finished() and time.monotonic() < deadline:
        time.sleep(0.02)
    node.destroy_node()


def _drain(executor: MultiThreadedExecutor, nodes: list[Node]) -> None:
    """What node_main does for one node, for all: handle what arrived, wait for the acks."""
    deadline = time.monotonic() + DRAIN_MAX_S
    while time.monotonic() < deadline:
        try:
            handler, _, _ = executor.wait_for_ready_callbacks(timeout_sec=DRAIN_QUIET_S)
        except TimeoutException:
            break
        handler()
    deadline = time.monotonic() + ACK_TIMEOUT_S
    for publisher in [p for node in nodes for p in node.publishers]:
        left = deadline - time.monotonic()
        if left <= 0:
            break
        publisher.wait_for_all_acked(Duration(seconds=left))

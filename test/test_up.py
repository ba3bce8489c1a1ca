"""`dsposer up`: the graph from dsposer_ros/graph.py, as processes and in one process."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from dsposer_msgs.msg import ImputedHandTrajectory
from helpers.ros_probe import Probe

from dsposer_ros.resources import find_resource


def children_of(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(entry.name))
    return found


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def start_up(tmp_path: Path, *extra: str) -> tuple[subprocess.Popen[str], list[str]]:
    bag = find_resource("bags/bandai_test_walk")
    cmd = [sys.executable, "-m", "dsposer_ros.cli", "up", "--bag", str(bag),
           "--log-dir", str(tmp_path / "logs"), *extra]  # fmt: skip
    up = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    assert up.stdout is not None
    threading.Thread(target=lambda: lines.extend(up.stdout), daemon=True).start()
    return up, lines


@contextmanager
def replaying(
    tmp_path: Path, rclpy_context: object, *extra: str
) -> Iterator[tuple[subprocess.Popen[str], list[str], Probe, list[ImputedHandTrajectory]]]:
    """`dsposer up` replaying the walk bag, once its first windows are in; Ctrl-C after the
    block, which must end it with exit code 0."""
    probe = Probe(rclpy_context)
    imputed = probe.collect(ImputedHandTrajectory, "/hands/imputed")
    up, lines = start_up(tmp_path, *extra)
    try:
        assert probe.spin_until(lambda: len(imputed) >= 2, 60.0), "".join(lines)
        yield up, lines, probe, imputed
        up.send_signal(signal.SIGINT)
        assert up.wait(timeout=30) == 0, "".join(lines)
    finally:
        if up.poll() is None:
            up.kill()
        probe.close()


@pytest.mark.parametrize("one_process", [False, True], ids=["processes", "one_process"])
def test_up_replays_a_bag_and_stops_cleanly_on_ctrl_c(
    tmp_path: Path, rclpy_context: object, one_process: bool
) -> None:
    extra = ["--one-process"] if one_process else []
    with replaying(tmp_path, rclpy_context, *extra) as (up, lines, _, imputed):
        nodes = children_of(up.pid)
        assert len(nodes) == (0 if one_process else 4), nodes
    output = "".join(lines)
    assert not [pid for pid in nodes if alive(pid)]
    if one_process:
        assert "in one process" in output and "[imputation]: active" in output
    else:
        for name in ("hand_detection", "imputation", "bag_player"):
            assert f"\n[{name}] [INFO]" in output, output
        assert "\n[body_generator] [" in output, output  # up, with its model or saying why not
    assert "Traceback" not in output, output
    # Stamps of the windows are head pose stamps of the bag (sim time), newest last.
    assert imputed[0].header.stamp == imputed[0].stamps[-1]


def test_up_exits_non_zero_when_a_node_fails(tmp_path: Path) -> None:
    params = tmp_path / "bad.yaml"
    params.write_text("/**:\n  ros__parameters:\n    rate: 1.0\n")
    cmd = [sys.executable, "-m", "dsposer_ros.cli", "up", "--bag", str(tmp_path / "missing"),
           "--log-dir", str(tmp_path / "logs"), "--params-file", str(params)]  # fmt: skip
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=60, env=os.environ)
    assert result.returncode == 1, result.stdout + result.stderr
    assert "[up] bag_player exited with code 1" in result.stdout


def node_pid(up: subprocess.Popen[str], name: str) -> int | None:
    for pid in children_of(up.pid):
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if alive(pid) and any(Path(a.decode()).name == name for a in argv[:2]):
            return pid
    return None


def test_up_respawn_brings_a_killed_node_back_into_the_chain(
    tmp_path: Path, rclpy_context: object
) -> None:
    with replaying(tmp_path, rclpy_context, "--respawn", "--respawn-delay", "0.2") as (
        up, lines, probe, imputed
    ):  # fmt: skip
        first = node_pid(up, "imputation")
        assert first is not None, "".join(lines)
        os.kill(first, signal.SIGKILL)
        before = len(imputed)
        assert probe.spin_until(lambda: "imputation started again" in "".join(lines), 20.0), (
            "".join(lines))  # fmt: skip
        # the new process joins the chain: windows come again, stamped with the bag's poses
        assert probe.spin_until(lambda: len(imputed) >= before + 2, 60.0), "".join(lines)
        second = node_pid(up, "imputation")
        assert second is not None and second != first
        assert up.poll() is None, "".join(lines)  # the graph did not stop
    output = "".join(lines)
    assert "[up] imputation exited with code -9" in output, output
    assert "starting it again in 0.2 s" in output
    stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in imputed]
    assert stamps[-1] > stamps[before - 1]


def standby_pids(up: subprocess.Popen[str], module: str) -> list[int]:
    """Processes started as standbys of `module` (one that took over is among them)."""
    found = []
    for pid in children_of(up.pid):
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if alive(pid) and argv[2] == b"dsposer_ros.standby" and module.encode() in argv:
            found.append(pid)
    return found


def test_up_standby_takes_over_a_killed_node(tmp_path: Path, rclpy_context: object) -> None:
    module = "dsposer_ros.nodes.imputation"
    ready = f"[imputation] standby for {module}: ready"
    with replaying(tmp_path, rclpy_context, "--respawn", "--standby") as (
        up, lines, probe, imputed
    ):  # fmt: skip
        assert probe.spin_until(lambda: ready in "".join(lines), 30.0), "".join(lines)
        first, spares = node_pid(up, "imputation"), standby_pids(up, module)
        assert first is not None and len(spares) == 1, "".join(lines)
        spare = spares[0]
        os.kill(first, signal.SIGKILL)
        before = len(imputed)
        took = f"its standby (pid {spare}) takes over (restart 1)"
        assert probe.spin_until(lambda: took in "".join(lines), 20.0), "".join(lines)
        # the standby is the node now: windows come again, from it
        assert probe.spin_until(lambda: len(imputed) >= before + 2, 60.0), "".join(lines)
        assert alive(spare) and not alive(first)
        # and the node has a new standby
        assert probe.spin_until(lambda: "".join(lines).count(ready) >= 2, 30.0), "".join(lines)
        assert len(set(standby_pids(up, module)) - {spare}) == 1
        assert up.poll() is None, "".join(lines)
        children = children_of(up.pid)
    output = "".join(lines)
    assert "starting it again" not in output, output  # the standby, not a delayed start
    assert "[imputation] standby for dsposer_ros.nodes.imputation: taking over" in output
    assert not [pid for pid in children if alive(pid)]  # Ctrl-C stopped the standbys too
    assert "Traceback" not in output, output


def test_a_node_that_keeps_dying_at_its_start_stops_the_graph(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from dsposer_ros.graph import GraphOptions, plan
    from dsposer_ros.up import CRASH_LOOP_STARTS, run_processes

    node = next(n for n in plan(GraphOptions(respawn=True, respawn_delay_s=0.05))
                if n.name == "imputation")  # fmt: skip
    started = []

    def failing(n: object) -> list[str]:
        started.append(n)
        return [sys.executable, "-c", "import sys; print('bad parameter'); sys.exit(3)"]

    assert run_processes([node], tmp_path / "logs", command=failing) == 1
    assert len(started) == CRASH_LOOP_STARTS
    out = capsys.readouterr().out
    assert f"imputation exited with code 3, {CRASH_LOOP_STARTS} times" in out, out
    assert out.count("[imputation] bad parameter") == CRASH_LOOP_STARTS


def test_respawn_needs_separate_processes(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "dsposer_ros.cli", "up", "--one-process", "--respawn",
           "--log-dir", str(tmp_path / "logs")]  # fmt: skip
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert result.returncode != 0
    assert "respawn needs each node in its own process" in result.stdout + result.stderr

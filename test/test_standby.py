"""dsposer_ros.standby (a node's process imported ahead of need) and `up`'s use of it, with a
stand-in node module (no ROS: what is tested is the handover)."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

NODE = textwrap.dedent(
    """
    import sys, time
    print("imported", flush=True)

    def main():
        print("main ran with", sys.argv[1:], flush=True)
        time.sleep(float(sys.argv[-1]) if sys.argv[-1][0].isdigit() else 0)
    """
)


@pytest.fixture
def node_module(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    (tmp_path / "fake_node.py").write_text(NODE)
    monkeypatch.setenv("PYTHONPATH", f"{tmp_path}:{':'.join(sys.path)}")
    return "fake_node"


def spare(module: str, *args: str) -> subprocess.Popen[str]:
    """Started as `up` starts one (its signals blocked from before exec)."""
    from dsposer_ros.launching import _standby_child

    return subprocess.Popen([sys.executable, "-m", "dsposer_ros.standby", module, *args],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=_standby_child)  # fmt: skip


def wait_ready(p: subprocess.Popen[str]) -> list[str]:
    assert p.stdout is not None
    lines = []
    for line in p.stdout:
        lines.append(line)
        if "ready" in line:
            return lines
    raise AssertionError(f"no ready line: {lines}")


def test_a_standby_imports_then_runs_the_node_on_the_takeover_signal(node_module: str) -> None:
    p = spare(node_module, "--ros-args", "-p", "x:=1")
    lines = wait_ready(p)
    assert lines == ["imported\n", f"standby for {node_module}: ready\n"]
    time.sleep(0.3)
    assert p.poll() is None  # it waits: the node has not run
    p.send_signal(signal.SIGUSR1)
    out, _ = p.communicate(timeout=20)
    assert p.returncode == 0, out
    assert "main ran with ['--ros-args', '-p', 'x:=1']" in out, out


def test_a_takeover_sent_during_the_imports_is_kept(node_module: str) -> None:
    p = spare(node_module)
    p.send_signal(signal.SIGUSR1)  # before it is ready: it must neither die nor miss it
    out, _ = p.communicate(timeout=20)
    assert p.returncode == 0, out
    assert "main ran with []" in out, out


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_standby_stopped_while_waiting_exits_quietly(node_module: str, sig: int) -> None:
    p = spare(node_module)
    wait_ready(p)
    p.send_signal(sig)
    out, _ = p.communicate(timeout=20)
    assert p.returncode == 0 and "main ran" not in out and "Traceback" not in out, out


def test_up_hands_a_dead_node_to_its_standby(
    tmp_path: Path, node_module: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from dsposer_ros.graph import GraphOptions, plan
    from dsposer_ros.up import run_processes

    node = next(n for n in plan(GraphOptions(respawn=True, respawn_delay_s=0.05))
                if n.name == "imputation")  # fmt: skip
    primary = [sys.executable, "-c", "import time, sys; time.sleep(1.0); sys.exit(4)"]
    spares = []

    def spare_command(n: object) -> list[str]:
        spares.append(n)
        return [sys.executable, "-m", "dsposer_ros.standby", node_module, "0.5"]

    # the primary dies after 1 s, the standby takes over and finishes: the graph ends, exit 0
    assert run_processes([node], tmp_path / "logs", command=lambda n: primary, standby=True,
                         spare_command=spare_command) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "[up] imputation exited with code 4 after" in out, out
    assert "its standby (pid" in out and "takes over (restart 1)" in out, out
    assert "[imputation] main ran with ['0.5']" in out, out
    assert "starting it again" not in out  # no delayed start: the standby took its place
    assert len(spares) == 1  # the next would come NEXT_STANDBY_AFTER_S after the takeover
    log = (tmp_path / "logs" / "imputation.log").read_text()
    assert log.index("imported") < log.index("main ran")  # one log, the standby's lines added


def test_standby_needs_respawn(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "dsposer_ros.cli", "up", "--standby",
           "--log-dir", str(tmp_path / "logs")]  # fmt: skip
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert result.returncode != 0
    assert "it needs --respawn" in result.stdout + result.stderr


def test_the_standby_command_preloads_onnxruntime_where_a_model_is_loaded() -> None:
    from dsposer_ros.graph import GraphOptions, plan
    from dsposer_ros.launching import node_command, standby_command

    for mode, with_models in (("simulated_fov", {"imputation", "body_generator"}),
                              ("video", {"imputation", "body_generator", "hand_detection"})):
        for node in plan(GraphOptions(mode=mode, respawn=True)):
            cmd = standby_command(node)
            assert cmd[1:3] == ["-m", "dsposer_ros.standby"]
            assert ("onnxruntime" in cmd) == (node.name in with_models), (mode, node.name)
            assert cmd[-len(node_command(node)) + 1:] == node_command(node)[1:]

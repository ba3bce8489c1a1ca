"""`dsposer monitor`: the report (no ROS), and the command against a replayed bag."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from helpers.ros_probe import Probe, diagnostics_of, stamped, values

from dsposer_ros.monitor import MonitorState
from dsposer_ros.resources import find_resource

NS = 1_000_000_000
BAG_T0 = 1_700_000_000 * NS  # stamps of a replayed bag: years before the system clock


def test_latency_under_a_bag_clock_is_wall_time_since_the_clock_reached_the_stamp() -> None:
    state = MonitorState(["/hmd/pose", "/hands/imputed"], window_s=5.0)
    for k in range(60):  # 30 Hz bag, clock ticks at the frames' times
        now = 100.0 + k / 30
        state.on_clock(BAG_T0 + k * NS // 30, now)
        state.on_message("/hmd/pose", BAG_T0 + k * NS // 30, now + 0.001, 0)
        if k % 20 == 19:  # a window answering frame k, 25 ms after its head pose
            state.on_message("/hands/imputed", BAG_T0 + k * NS // 30, now + 0.025, 0)
    state.on_message("/hmd/pose", BAG_T0 + 60 * NS // 30, 102.0, 0)  # before its clock tick
    # Long after the bag stopped (the /clock is silent) a last window is still on bag time.
    state.on_message("/hands/imputed", BAG_T0 + 59 * NS // 30, 104.0, 2_000_000_000 * NS)
    assert state.stats["/hands/imputed"].latency.percentiles(104.0).max < 3.0
    now = 102.0
    assert state.sim_time(now)
    head = state.stats["/hmd/pose"].latency.percentiles(now)
    assert head.max < 0.0015 and head.count == 61
    imputed = state.stats["/hands/imputed"].latency.percentiles(now)
    assert abs(imputed.p50 - 0.025) < 1e-6
    assert abs(state.stats["/hmd/pose"].rate.rate(now) - 30.0) < 1.0


def test_latency_live_is_system_time_minus_stamp_and_the_report_names_everything() -> None:
    state = MonitorState(["/hmd/pose"], window_s=5.0)
    state.on_message("/hmd/pose", 5 * NS, 10.0, 5 * NS + 3_000_000)
    state.on_status(
        "/imputation", 1, "dropped: wrong frame_id",
        {"state": "active", "dropped: wrong frame_id": "2", "window fill": "40/40",
         "reader delay (ms) /hmd/pose": "p50 1.0 / p95 2.0 / max 3.0"}, 10.0,
    )  # fmt: skip
    state.on_status("/gone", 0, "ok", {}, 1.0)
    report = state.render(10.5)
    assert not state.sim_time(10.5) and "system clock" in report
    assert "p50 3.0 / p95 3.0 / max 3.0" in report
    assert re.search(r"/imputation\s+WARN\s+active", report)
    assert re.search(r"/gone\s+STALE", report)
    assert re.search(r"/imputation\s+dropped: wrong frame_id\s+2", report)
    assert re.search(r"/imputation\s+window fill\s+40/40", report)
    assert re.search(r"/imputation\s+reader delay \(ms\) /hmd/pose\s+p50 1.0 / p95 2.0", report)


def dsposer(*args: str) -> subprocess.Popen[str]:
    cmd = [sys.executable, "-m", "dsposer_ros.cli", *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def collect(proc: subprocess.Popen[str]) -> list[str]:
    lines: list[str] = []
    assert proc.stdout is not None
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    return lines


def rates(output: str, topic: str) -> list[float]:
    return [float(r) for r in re.findall(rf"^{re.escape(topic)}\s+([\d.]+)\s", output, re.M)]


def test_monitor_against_a_replayed_bag(tmp_path: Path, rclpy_context: object) -> None:
    monitor = dsposer("monitor", "--duration", "40", "--period", "1", "--window", "2")
    monitor_out = collect(monitor)
    up = dsposer("up", "--bag", str(find_resource("bags/bandai_test_walk")),
                 "--log-dir", str(tmp_path / "logs"))  # fmt: skip
    up_out = collect(up)
    probe = Probe(rclpy_context)
    bad_head = probe.publisher(PoseStamped, "/hmd/pose")
    diags = probe.collect(DiagnosticArray, "/diagnostics", wait=False)

    def counted(node: str, reason: str) -> bool:
        return any(reason in values(s) for s in diagnostics_of(diags, node))

    try:
        # Head poses in the wrong frame: a drop reason for the report. The nodes read
        # /hmd/pose best effort, so a pose sent before a reader has matched is lost:
        # resend (a few, well under the bag's 30 Hz) until each node's /diagnostics counts one.
        sent = 0
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not (
            counted("/hand_detection", "dropped: head pose in the wrong frame")
            and counted("/imputation", "dropped: wrong frame_id")
        ):
            bad_head.publish(stamped(PoseStamped(), BAG_T0 + sent, frame_id="map"))
            sent += 1
            probe.spin_for(1.0)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and "[up] bag_player finished" not in "".join(up_out):
            probe.spin_for(0.2)
        probe.spin_for(1.5)  # one more report with the last /diagnostics
        monitor.send_signal(signal.SIGINT)
        assert monitor.wait(timeout=20) == 0
        up.send_signal(signal.SIGINT)
        assert up.wait(timeout=30) == 0, "".join(up_out)
    finally:
        probe.close()
        for proc in (monitor, up):
            if proc.poll() is None:
                proc.kill()
    output = "".join(monitor_out)
    for node in ("/bag_player", "/hand_detection", "/imputation", "/body_generator"):
        assert re.search(rf"^{node}\s+(OK|WARN)\s", output, re.M), output
    # The bag's 30 Hz while it plays (a 2 s window: some report falls inside the playback).
    assert any(25 < r < 35 for r in rates(output, "/hmd/pose")), output
    assert any(25 < r < 35 for r in rates(output, "/hands/observations")), output
    assert re.search(
        r"/hand_detection\s+output rate \(Hz\) /hands/observations\s+(2\d|3\d)\.", output
    )
    assert re.search(r"/imputation\s+dropped: wrong frame_id\s+\d+", output), output
    assert "latency from the head pose stamp (bag time (/clock))" in output
    assert re.search(r"^/hands/imputed\s+[\d.]+\s+\d+\s+p50 [\d.]+ / p95", output, re.M)
    # What the nodes report on /diagnostics: state, window fill, their own latency.
    assert re.search(r"^/imputation\s+(OK|WARN)\s+active", output, re.M), output
    assert re.search(r"/imputation\s+window fill\s+40/40", output), output
    assert re.search(r"/imputation\s+latency \(ms\) /hands/imputed\s+p50", output), output
    # the chain's end: a body per head pose, its latency from the head pose's stamp
    assert any(25 < r < 35 for r in rates(output, "/body/pose")), output
    assert re.search(r"^/body/pose\s+[\d.]+\s+\d+\s+p50 [\d.]+ / p95", output, re.M), output
    assert re.search(r"/body_generator\s+latency \(ms\) /body/pose\s+p50", output), output


def test_monitor_once_without_a_graph_reports_and_exits() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "dsposer_ros.cli", "monitor", "--once"],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert result.stdout.count("dsposer monitor:") == 1  # one report, not a refresh
    assert "(no /diagnostics yet)" in result.stdout and "/hands/imputed" in result.stdout

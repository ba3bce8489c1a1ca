"""The Foxglove bridge node against a real Foxglove protocol client, on loopback."""

from __future__ import annotations

import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from dsposer_msgs.msg import ImputedHandTrajectory
from geometry_msgs.msg import PoseStamped
from helpers.foxglove_client import FoxgloveClient
from helpers.foxglove_layout import diagnostic_values, load_layout, marker_namespaces
from helpers.ros_probe import Probe, stamped
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from dsposer_ros.launching import NodeProcess, ProcessGraph, wait_until
from dsposer_ros.resources import REPO_ROOT, find_resource
from dsposer_ros.ros.conversions import imputed_trajectory_msg
from dsposer_ros.ros.foxglove_live import DEFAULT_HOST, DEFAULT_PORT
from dsposer_ros.ros.markers import imputed_hand_markers

URL_LINE = re.compile(r"Foxglove WebSocket server on (ws://[\d.]+:(\d+))")
LISTEN = "0A"  # TCP state in /proc/net/tcp


def start_bridge(graph: ProcessGraph, *params: str) -> tuple[NodeProcess, str, int]:
    """The bridge as a process with the node's own defaults (no config file), on a free port."""
    cmd = [sys.executable, "-m", "dsposer_ros.nodes.foxglove_bridge", "--ros-args",
           "-p", "port:=0", "-p", "discovery_period_s:=0.1", *params]  # fmt: skip
    proc = graph.start_command("foxglove_bridge", cmd)
    found: list[re.Match[str]] = []
    assert wait_until(lambda: found.extend(URL_LINE.finditer(proc.log())) or found, 30.0), (
        proc.log()
    )
    return proc, found[0].group(1), int(found[0].group(2))


def listening_addresses(port: int) -> set[str]:
    """Local addresses with a TCP socket listening on `port` (IPv4 as dotted, IPv6 as hex)."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            address, _, port_hex = local.partition(":")
            if state == LISTEN and int(port_hex, 16) == port:
                if len(address) == 8:
                    address = ".".join(str(b) for b in bytes.fromhex(address)[::-1])
                found.add(address)
    return found


def chain_messages(stamp_ns: int) -> dict[str, Any]:
    """One message per served type, stamped `stamp_ns` (so sent and received pair up)."""
    t = 3
    rng = np.random.default_rng(stamp_ns % 1000)
    mean = rng.normal(size=(t, 2, 3))
    variance = rng.uniform(0.001, 0.01, size=(t, 2, 3))
    observed = np.array([[True, False]] * t)
    stamps = stamp_ns - np.arange(t)[::-1] * 33_000_000
    trajectory = imputed_trajectory_msg(
        stamps, mean, variance, variance / 2, observed, frame_id="world",
        representation="position", dimension_names=["x", "y", "z"], ensemble_size=4,
    )  # fmt: skip
    pose = stamped(PoseStamped(), stamp_ns)
    pose.pose.position.x = float(stamp_ns % 997) / 100.0
    pose.pose.orientation.w = 1.0
    diagnostics = stamped(DiagnosticArray(), stamp_ns)
    diagnostics.status = [
        DiagnosticStatus(
            name="/probe", message="ok", values=[KeyValue(key="n", value=str(stamp_ns))]
        )
    ]
    return {
        "/hmd/pose": pose,
        "/hands/imputed": trajectory,
        "/hands/imputed/markers": imputed_hand_markers(trajectory.header, mean, variance, observed),
        "/diagnostics": diagnostics,
    }


def as_received(msg: Any) -> Any:
    """`msg` after a trip through CDR (float32 fields rounded), by rclpy alone."""
    return deserialize_message(serialize_message(msg), type(msg))


def stamp_of(msg: Any) -> int:
    header = msg.header if hasattr(msg, "header") else msg.markers[0].header
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def test_bridge_serves_the_chain_to_a_foxglove_client(tmp_path: Path, rclpy_context: Any) -> None:
    probe = Probe(rclpy_context)
    types = {"/hmd/pose": PoseStamped, "/hands/imputed": ImputedHandTrajectory,
             "/hands/imputed/markers": MarkerArray, "/diagnostics": DiagnosticArray}  # fmt: skip
    pubs = {topic: probe.publisher(cls, topic) for topic, cls in types.items()}
    sent: dict[str, dict[int, Any]] = {topic: {} for topic in types}
    with ProcessGraph(tmp_path / "logs") as graph:
        proc, url, port = start_bridge(graph)
        # Bound to this machine only, by default.
        assert url.startswith(f"ws://{DEFAULT_HOST}:")
        assert listening_addresses(port) == {"127.0.0.1"}, proc.log()
        with FoxgloveClient(url) as client:
            assert client.wait_until(lambda: client.server_info is not None, 10.0)
            assert probe.spin_until(lambda: set(types) <= client.topics(), 20.0), (
                client.topics(),
                proc.log(),
            )
            for topic, cls in types.items():
                channel = client.channel(topic)
                assert channel is not None
                assert channel["encoding"] == "cdr" and channel["schemaEncoding"] == "ros2msg"
                assert channel["schemaName"] == f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"
                client.subscribe(topic)
            pose_schema = client.channel("/hmd/pose")["schema"]
            assert pose_schema.startswith("std_msgs/Header header\ngeometry_msgs/Pose pose\n")
            assert "\nMSG: geometry_msgs/Quaternion\n" in pose_schema

            # Publish until every topic has come through (the bridge subscribes on demand).
            def publish_round() -> None:
                stamp = time.time_ns()
                for topic, msg in chain_messages(stamp).items():
                    sent[topic][stamp] = msg
                    pubs[topic].publish(msg)

            def all_arrived() -> bool:
                publish_round()
                probe.spin_for(0.05)
                return all(
                    any(stamp_of(m) in sent[t] for m in client.decoded(t) if t != "/diagnostics"
                        or m.status[0].name == "/probe")
                    for t in types
                )  # fmt: skip

            assert probe.spin_until(all_arrived, 30.0), proc.log()
            for topic in types:
                ours = [m for m in client.decoded(topic)
                        if topic != "/diagnostics" or m.status[0].name == "/probe"]  # fmt: skip
                assert ours and all(m == as_received(sent[topic][stamp_of(m)]) for m in ours), topic
            frames = client.received("/hmd/pose")
            assert all(f.log_time_ns >= min(sent["/hmd/pose"]) for f in frames)

            # A topic that appears after the start is advertised, and served; and when its
            # publisher goes, it is unadvertised.
            late = probe.node.create_publisher(String, "/late/topic", 10)
            assert probe.spin_until(lambda: client.channel("/late/topic") is not None, 20.0)
            client.subscribe("/late/topic")
            assert probe.spin_until(
                lambda: late.publish(String(data="late")) or bool(client.decoded("/late/topic")),
                20.0,
            )  # fmt: skip
            assert client.decoded("/late/topic")[0] == String(data="late")
            probe.node.destroy_publisher(late)
            assert probe.spin_until(lambda: client.channel("/late/topic") is None, 20.0)
        assert graph.stop(proc) == 0, proc.log()
    probe.close()


def test_topics_parameter_limits_what_is_served(tmp_path: Path, rclpy_context: Any) -> None:
    probe = Probe(rclpy_context)
    probe.publisher(PoseStamped, "/hmd/pose")
    probe.publisher(String, "/other")
    with ProcessGraph(tmp_path / "logs") as graph:
        proc, url, _ = start_bridge(graph, "-p", "topics:=['/hmd/.*']")
        with FoxgloveClient(url) as client:
            assert probe.spin_until(lambda: client.channel("/hmd/pose") is not None, 20.0)
            probe.spin_for(0.5)  # several discovery rounds
            assert "/other" not in client.ever_advertised
            assert "/diagnostics" not in client.ever_advertised
        assert graph.stop(proc) == 0, proc.log()
    probe.close()


def test_config_binds_loopback_on_the_usual_port() -> None:
    config = yaml.safe_load((REPO_ROOT / "config" / "foxglove_bridge.yaml").read_text())
    params = config["/**"]["ros__parameters"]
    assert (params["host"], params["port"]) == (DEFAULT_HOST, DEFAULT_PORT) == ("127.0.0.1", 8765)


def test_up_foxglove_serves_the_running_graph(tmp_path: Path, rclpy_context: Any) -> None:
    """`dsposer up --foxglove` on a bundled bag: a client decodes the skeleton, hands and
    diagnostics of the real nodes, equal to what a DDS subscriber receives."""
    probe = Probe(rclpy_context)
    imputed = probe.collect(ImputedHandTrajectory, "/hands/imputed", wait=False)
    params = tmp_path / "free_port.yaml"
    params.write_text("foxglove_bridge:\n  ros__parameters:\n    port: 0\n")
    cmd = [sys.executable, "-m", "dsposer_ros.cli", "up", "--foxglove",
           "--bag", str(find_resource("bags/bandai_test_walk")), "--params-file", str(params),
           "--log-dir", str(tmp_path / "logs")]  # fmt: skip
    up = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    assert up.stdout is not None
    threading.Thread(target=lambda: lines.extend(up.stdout), daemon=True).start()
    wanted = ("/hands/imputed", "/hands/imputed/markers", "/body/pose", "/body/markers",
              "/diagnostics")  # fmt: skip
    try:
        url = []
        assert wait_until(lambda: url.extend(URL_LINE.findall("".join(lines))) or url, 60.0), (
            "".join(lines)
        )
        with FoxgloveClient(url[0][0]) as client:
            assert client.wait_until(lambda: set(wanted) <= client.topics(), 30.0), lines
            for topic in wanted:
                client.subscribe(topic)

            # What the shipped layout plots: these values and marker namespaces of the nodes.
            layout = load_layout()
            plotted = diagnostic_values(layout)
            namespaces = marker_namespaces(layout, "/hands/imputed/markers")

            def reported() -> set[tuple[str, str]]:
                return {(s.name, kv.key) for m in client.decoded("/diagnostics")
                        for s in m.status for kv in s.values}  # fmt: skip

            def arrived() -> bool:
                return plotted <= reported() and all(client.decoded(t) for t in wanted[:4])

            assert probe.spin_until(arrived, 60.0), (plotted - reported(), "".join(lines))
            markers = client.decoded("/hands/imputed/markers")
            assert {m.header.frame_id for a in markers for m in a.markers} == {"world"}
            assert namespaces <= {m.ns for a in markers for m in a.markers}
            # the skeleton: 22 joints per body, drawn in the world frame
            bodies = client.decoded("/body/pose")
            assert all(len(b.poses) == len(b.joint_names) == 22 for b in bodies)
            assert all(len(b.position_std) == 22 for b in bodies)
            skeleton = client.decoded("/body/markers")
            assert {m.header.frame_id for a in skeleton for m in a.markers} == {"world"}
            assert all(np.isfinite(p.x) for a in skeleton for m in a.markers for p in m.points)

            # The same windows reach a DDS subscriber (the probe) and the Foxglove client.
            def both() -> set[int]:
                served = {stamp_of(m) for m in client.decoded("/hands/imputed")}
                return {stamp_of(m) for m in imputed} & served

            assert probe.spin_until(both, 20.0), (len(imputed), "".join(lines))
            windows = {stamp_of(m): m for m in imputed}
            served = client.decoded("/hands/imputed")
            assert all(windows[stamp_of(m)] == m for m in served if stamp_of(m) in windows)
        up.send_signal(signal.SIGINT)
        assert up.wait(timeout=30) == 0, "".join(lines)
    finally:
        if up.poll() is None:
            up.kill()
        probe.close()
    assert "Traceback" not in "".join(lines)


def test_a_taken_port_stops_the_bridge_with_an_error(tmp_path: Path) -> None:
    with socket.socket() as taken, ProcessGraph(tmp_path / "logs") as graph:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        cmd = [sys.executable, "-m", "dsposer_ros.nodes.foxglove_bridge", "--ros-args",
               "-p", f"port:={port}"]  # fmt: skip
        proc = graph.start_command("foxglove_bridge", cmd)
        assert graph.wait(proc, 30.0) == 1
        assert f"cannot serve Foxglove on 127.0.0.1:{port}" in proc.log()

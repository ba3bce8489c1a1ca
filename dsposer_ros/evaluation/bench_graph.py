"""Latency of the live graph, head pose to body (a benchmark, not a test).

    python -m dsposer_ros.evaluation.bench_graph [--head-hz 30 60] [--bag BAG] [--out DIR]
    python -m dsposer_ros.evaluation.bench_graph --mode video   # image to body, egocentric bag

For each head rate: a bundled bag's head poses resampled to that rate (positions interpolated,
orientations slerped; hands stay at 30 Hz) are replayed at 1x through the whole graph in live
mode (config/live.yaml: a window per model frame), each node its own process, as `dsposer up`
starts them. This process listens to /clock, /hmd/pose and /body/pose and measures,
for every body, the time from the moment the bag clock reached its head pose's stamp to its
arrival here (steady clock); whether a body came for every head pose; the CPU each node used
(/proc, user + system) over the replay; the drops and skips the nodes count on /diagnostics.
Prints a summary and a JSON line last, and writes the JSON to --out. Targets (issue 11): a body
for every head pose at 60 Hz, p95 <= 50 ms, p99 <= 80 ms; the whole graph under 1.5 cores at 30 Hz.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from dsposer_ros.geometry import matrix_to_quat, quat_to_matrix
from dsposer_ros.resources import find_resource

DEFAULT_BAG = "bags/bandai_demo_hands"
VIDEO_BAG = "bags/bandai_test_egocentric"
PLAYED = ("/hmd/pose", "/ground_truth/hands")
# the stages before the body, heard here as well: where along the chain the latency accrues
STAGES = {"/hands/observations": "dsposer_msgs/msg/HandObservations",
          "/hands/imputed": "dsposer_msgs/msg/ImputedHandTrajectory"}  # fmt: skip
_TICKS = os.sysconf("SC_CLK_TCK")


def _slerp(q0: np.ndarray, q1: np.ndarray, t: float) -> np.ndarray:
    if float(np.dot(q0, q1)) < 0:
        q1 = -q1
    r0, r1 = quat_to_matrix(q0), quat_to_matrix(q1)
    rel = r0.T @ r1
    angle = np.arccos(np.clip((np.trace(rel) - 1) / 2, -1.0, 1.0))
    if angle < 1e-9:
        return q0
    axis = np.array([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]])
    axis /= 2 * np.sin(angle)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    a = angle * t
    step = np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * (k @ k)
    return matrix_to_quat(r0 @ step)


def resample_bag(source: Path, target: Path, head_hz: float) -> list[int]:
    """Copy the played topics of `source`, /hmd/pose resampled to head_hz; -> the head stamps."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import deserialize_message, serialize_message

    from dsposer_ros.bags.io import BagReader
    from dsposer_ros.bags.writer import BagWriter

    heads: list[tuple[int, Any]] = []
    others: list[tuple[str, str, int, bytes]] = []
    with BagReader(source) as reader:
        for m in reader.messages(PLAYED):
            if m.topic == "/hmd/pose":
                heads.append((m.log_time_ns, deserialize_message(m.data, PoseStamped)))
            else:
                others.append((m.topic, m.msgtype, m.log_time_ns, m.data))
    stamps = np.array([h[1].header.stamp.sec * 10**9 + h[1].header.stamp.nanosec for h in heads])
    step = round(1e9 / head_hz)
    grid = np.arange(stamps[0], stamps[-1] + step, step)
    out: list[tuple[str, str, int, bytes]] = list(others)
    period = float(np.median(np.diff(stamps)))
    if abs(1e9 / period - head_hz) < 0.5:  # the bag's own rate: its poses as they are
        grid = np.zeros(0, dtype=np.int64)
        out += [("/hmd/pose", "geometry_msgs/msg/PoseStamped", log, serialize_message(msg))
                for log, msg in heads]  # fmt: skip
    played = [int(x) for x in stamps] if not grid.size else []
    for t in grid:
        i = int(np.searchsorted(stamps, t, side="right")) - 1
        last = i == len(stamps) - 1 or stamps[i + 1] - stamps[i] > 2 * period
        if last and t - stamps[i] >= step:
            continue  # a gap between takes stays a gap
        played.append(int(t))
        # A take's last pose is held for one head period past it, as a headset streams on: the
        # hands of its last frame otherwise wait for the next take's first pose to be paired.
        a, b = heads[i][1], heads[i if last else i + 1][1]
        w = 0.0 if last else (t - stamps[i]) / max(stamps[i + 1] - stamps[i], 1)
        msg = PoseStamped()
        msg.header.frame_id = a.header.frame_id
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(t), 10**9)
        pa, pb = a.pose.position, b.pose.position
        msg.pose.position.x = pa.x + w * (pb.x - pa.x)
        msg.pose.position.y = pa.y + w * (pb.y - pa.y)
        msg.pose.position.z = pa.z + w * (pb.z - pa.z)
        qa, qb = ([o.x, o.y, o.z, o.w] for o in (a.pose.orientation, b.pose.orientation))
        q = _slerp(np.array(qa), np.array(qb), float(w))
        o = msg.pose.orientation
        o.x, o.y, o.z, o.w = (float(v) for v in q)
        log = heads[0][0] + int(t - stamps[0])
        out.append(("/hmd/pose", "geometry_msgs/msg/PoseStamped", log, serialize_message(msg)))
    out.sort(key=lambda x: x[2])
    with BagWriter(target, overwrite=True) as writer:
        for topic, msgtype in dict.fromkeys((t, m) for t, m, _, _ in out):
            writer.add_topic(topic, msgtype)
        for topic, _, log, data in out:
            writer.write_raw(topic, data, log)
    return played


def _bag_head_stamps(bag: Path) -> list[int]:
    from dsposer_ros.bags.io import BagReader
    from dsposer_ros.ros.monitor_node import header_stamp_ns

    with BagReader(bag) as reader:
        return sorted(header_stamp_ns(m.data) or 0 for m in reader.messages(["/hmd/pose"]))


def _model_frame_stamps(bag: Path, played: set[int], tolerance_ns: int = 1_000_000) -> set[int]:
    """The played head stamps within 1 ms of one of the bag's own (30 Hz) head poses."""
    own = np.array(_bag_head_stamps(bag))
    out = set()
    for s in played:
        i = int(np.searchsorted(own, s))
        near = [own[j] for j in (i - 1, i) if 0 <= j < len(own)]
        if near and min(abs(int(x) - s) for x in near) <= tolerance_ns:
            out.add(s)
    return out


def _since_take_start(stamps: list[int], gap_ns: int = 500_000_000) -> dict[int, float]:
    """Stamp -> seconds since the start of its take (the stream's start or a gap > gap_ns)."""
    out, start = {}, 0
    for i, s in enumerate(stamps):
        if i == 0 or s - stamps[i - 1] > gap_ns:
            start = s
        out[s] = (s - start) / 1e9
    return out


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process so far (0 once it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / _TICKS


class BodyWatch:
    """This process on the graph: /clock, head poses and bodies (raw: no deserialisation)."""

    def __init__(self, name: str = "bench_graph") -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock

        from dsposer_ros.monitor import ClockTrack
        from dsposer_ros.ros.monitor_node import header_stamp_ns
        from dsposer_ros.ros.msg_types import message_class

        self.clock = ClockTrack(keep=200_000)
        self.heads: list[int] = []
        self.bodies: list[tuple[int, float]] = []  # (head stamp, arrival steady s)
        self.latency_s: list[float] = []
        self.latency_by_stamp: dict[int, float] = {}
        self.status: dict[str, dict[str, str]] = {}
        self.stage_latency_s: dict[str, list[float]] = {t: [] for t in STAGES}
        self._context = Context()
        rclpy.init(context=self._context)
        self.node = rclpy.create_node(f"{name}_{os.getpid()}", context=self._context)
        # reliable, deep: a best-effort listener here lost up to 7 % of bodies and head poses in
        # the bursts of a window's bodies, which would read as bodies the graph never made
        qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)

        def on_clock(msg: Any) -> None:
            self.clock.tick(msg.clock.sec * 10**9 + msg.clock.nanosec, time.monotonic())

        def on_body(data: bytes) -> None:
            now = time.monotonic()
            stamp = header_stamp_ns(data)
            if stamp is None:
                return
            reached = self.clock.reached(stamp, now)
            self.bodies.append((stamp, now))
            if reached is not None:
                self.latency_s.append(max(now - reached, 0.0))
                self.latency_by_stamp[stamp] = max(now - reached, 0.0)

        def on_stage(topic: str, data: bytes) -> None:
            now = time.monotonic()
            stamp = header_stamp_ns(data)
            reached = None if stamp is None else self.clock.reached(stamp, now)
            if reached is not None:
                self.stage_latency_s[topic].append(max(now - reached, 0.0))

        def on_diagnostics(msg: Any) -> None:
            for s in msg.status:
                # meters fall to "-" once their window is past the replay's end: keep the last
                # figures they had
                kept = self.status.setdefault(s.name, {})
                kept.update({kv.key: kv.value for kv in s.values if kv.value not in ("-", "nan")})

        self.node.create_subscription(Clock, "/clock", on_clock, qos)
        self.node.create_subscription(
            message_class("geometry_msgs/msg/PoseStamped"), "/hmd/pose",
            lambda d: self.heads.append(header_stamp_ns(d) or 0), qos, raw=True,
        )  # fmt: skip
        self.node.create_subscription(
            message_class("dsposer_msgs/msg/BodyPose"), "/body/pose", on_body, qos, raw=True
        )
        for topic, msgtype in STAGES.items():
            self.node.create_subscription(
                message_class(msgtype), topic, lambda d, t=topic: on_stage(t, d), qos, raw=True
            )
        self.node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, qos)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self._executor.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        import rclpy

        self._stop.set()
        self._thread.join()
        self._executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self._context)


def _percentiles_ms(values: list[float]) -> dict[str, float]:
    if not values:
        return {"p50": float("nan"), "p95": float("nan"), "p99": float("nan"), "max": float("nan")}
    v = np.asarray(values) * 1e3
    return {k: float(np.percentile(v, q)) for k, q in (("p50", 50), ("p95", 95), ("p99", 99))} | {
        "max": float(v.max())
    }


def serve_one_process(options_json: str) -> int:
    """The graph but the player in this process (`dsposer up --one-process`'s executor)."""
    from dsposer_ros.graph import GraphOptions, plan
    from dsposer_ros.ros.one_process import run_nodes

    o = json.loads(options_json)
    nodes = plan(GraphOptions(bag=o["bag"], rate=1.0, mode=o["mode"], params_file=o["live"],
                              overrides=o["overrides"]))  # fmt: skip
    return run_nodes([n for n in nodes if n.name != "bag_player"], Path(o["log_dir"]))


def bench_rate(bag: Path, head_hz: float, out_dir: Path, mode: str = "simulated_fov",
               one_process: bool = False) -> dict[str, Any]:  # fmt: skip
    """One replay; mode "video": the bag's camera through hand detection (image to body), the
    bag played as it is (its own head rate; head_hz is then only the label). one_process: the
    nodes but the player in one process on a multi-threaded executor."""
    from dsposer_ros.dds import apply_dds_environment
    from dsposer_ros.demo import video_params_from_bag
    from dsposer_ros.graph import GraphOptions, plan
    from dsposer_ros.launching import ProcessGraph, node_command, wait_until

    apply_dds_environment()
    overrides: dict[str, dict[str, Any]] = {}
    if mode == "video":
        played, tag = bag, "video"
        head_stamps = set(_bag_head_stamps(bag))
        # video gives wrist positions only, as in `dsposer demo --mode video`
        overrides = {"hand_detection": video_params_from_bag(bag),
                     "imputation": {"model": "hand_imputer_position"}}  # fmt: skip
    else:
        played, tag = out_dir / f"bag_{head_hz:g}hz", f"{head_hz:g}hz"
        head_stamps = set(resample_bag(bag, played, head_hz))
    model_frames = _model_frame_stamps(bag, head_stamps)
    since = _since_take_start(sorted(head_stamps))
    warming = {s for s, t in since.items() if t < 0.5}  # each take's first half second
    live = find_resource("config/live.yaml")
    nodes = plan(GraphOptions(bag=str(played), rate=1.0, mode=mode, params_file=str(live),
                              overrides=overrides))  # fmt: skip
    watch = BodyWatch()
    graph = ProcessGraph(out_dir / f"logs_{tag}")
    load_before = os.getloadavg()
    try:
        graph_nodes = [n for n in nodes if n.name != "bag_player"]
        if one_process:
            options = json.dumps({"bag": str(played), "mode": mode, "live": str(live),
                                  "overrides": overrides, "log_dir": str(graph.log_dir)})
            code = ("import sys; from dsposer_ros.evaluation.bench_graph import "
                    f"serve_one_process as s; sys.exit(s({options!r}))")  # fmt: skip
            procs = {"graph": graph.start_command("graph", [sys.executable, "-c", code])}
        else:
            procs = {n.name: graph.start_command(n.name, node_command(n)) for n in graph_nodes}
        # the player last, once this process hears the body generator (what is published
        # before both ends have matched is lost, and would read as bodies never made)
        if not wait_until(lambda: watch.node.count_publishers("/body/pose") > 0, 60):
            raise SystemExit(f"bench-graph: no /body/pose publisher; logs in {graph.log_dir}")
        time.sleep(1.0)
        (player_node,) = [n for n in nodes if n.name == "bag_player"]
        player = procs["bag_player"] = graph.start_command("bag_player", node_command(player_node))
        if not wait_until(lambda: bool(watch.heads), 60):
            raise SystemExit(f"bench-graph: no head pose within 60 s; logs in {graph.log_dir}")
        cpu0 = {k: cpu_seconds(p.pid) for k, p in procs.items()}
        t0 = time.monotonic()
        graph.wait(player, timeout_s=600)
        wall = time.monotonic() - t0
        cpu1 = {k: cpu_seconds(p.pid) for k, p in procs.items() if k != "bag_player"}
        wait_until(lambda: len(watch.bodies) >= len(head_stamps), 5)
    finally:
        for proc in reversed(graph.processes):
            graph.stop(proc, timeout_s=20)
        watch.close()
    cpu = {k: (cpu1[k] - cpu0[k]) / wall for k in cpu1}
    bodies = {s for s, _ in watch.bodies}
    drops = {
        name: {k: v for k, v in values.items() if k.startswith(("dropped", "drop"))}
        for name, values in watch.status.items()
    }
    skips = {  # by design (decimation, windows superseded while catching up)
        name: {k: v for k, v in values.items() if k.startswith("skipped")}
        for name, values in watch.status.items()
    }
    return {
        "mode": mode,
        "one_process": one_process,
        "head_hz": head_hz,
        "bag": str(bag),
        "head_poses_played": len(head_stamps),
        # heard here (this process may match the player a moment after it starts)
        "head_poses_heard_here": len(set(watch.heads)),
        "bodies_heard": len(watch.bodies),
        "head_poses_with_a_body": len(head_stamps & bodies),
        "body_for_every_head_pose": bool(head_stamps) and head_stamps <= bodies,
        "latency_ms": _percentiles_ms(watch.latency_s),
        # head poses on the model's 30 fps frames (they wait for their hands and their window)
        # and the poses between them (answered from the newest window, carried with the head)
        # after the first half second of each take: where the imputer's first window waits
        # for min_frames frames after a gap (10 offline, 0.33 s; 1 in live.yaml), every take
        # start is a latency spike
        "latency_ms_steady": _percentiles_ms(
            [v for k, v in watch.latency_by_stamp.items() if k not in warming]),
        # where in a take the latency is (its first frames: the imputer starts afresh)
        "latency_ms_by_seconds_into_take": {
            f"{lo:g}-{hi:g}": _percentiles_ms(
                [v for k, v in watch.latency_by_stamp.items() if lo <= since[k] < hi])
            for lo, hi in ((0, 0.1), (0.1, 0.25), (0.25, 0.5), (0.5, 1.0), (1.0, 1e9))
        },
        "latency_ms_model_frames": _percentiles_ms(
            [v for k, v in watch.latency_by_stamp.items() if k in model_frames]),
        "latency_ms_between_frames": _percentiles_ms(
            [v for k, v in watch.latency_by_stamp.items() if k not in model_frames]),
        # head stamp to arrival here of each stage's output (its header stamp: the newest head
        # frame it answers), the body's as latency_ms
        "latency_ms_by_stage": {t: _percentiles_ms(v) for t, v in watch.stage_latency_s.items()}
        | {"/body/pose": _percentiles_ms(watch.latency_s)},
        "cpu_cores_per_node": {k: round(v, 3) for k, v in cpu.items()},
        "cpu_cores_graph": round(sum(cpu.values()), 3),
        "replay_wall_s": round(wall, 2),
        "drops": {k: v for k, v in drops.items() if v},
        "skips": {k: v for k, v in skips.items() if v},
        # each node's own figures at the end (its /diagnostics: the last seconds of the replay),
        # to see which stage the latency accrues in
        "node_latency_ms": {
            name: {k: v for k, v in values.items() if "latency" in k or "delay" in k}
            for name, values in watch.status.items()
        },
        "cpu_count": os.cpu_count(),
        "load_avg_before": [round(x, 2) for x in load_before],
        "load_avg_after": [round(x, 2) for x in os.getloadavg()],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Head pose -> body latency of the live graph.")
    p.add_argument("--bag", type=Path, default=None, help=f"default: the bundled {DEFAULT_BAG}")
    p.add_argument("--head-hz", type=float, nargs="+", default=[30.0, 60.0])
    p.add_argument("--out", type=Path, default=Path("out/bench_graph"))
    p.add_argument("--mode", choices=["simulated_fov", "video"], default="simulated_fov",
                   help=f"video: image to body on the bag's camera (default bag {VIDEO_BAG}, "
                   "played at its own head rate)")
    p.add_argument("--one-process", action="store_true",
                   help="the nodes in one process (dsposer up --one-process), the player apart")
    args = p.parse_args(argv)
    if args.mode == "video":
        bag = args.bag or find_resource(VIDEO_BAG)
        args.head_hz = [30.0]
    else:
        bag = args.bag or find_resource(DEFAULT_BAG)
    args.out.mkdir(parents=True, exist_ok=True)
    runs = [bench_rate(bag, hz, args.out, args.mode, args.one_process) for hz in args.head_hz]
    for r in runs:
        lat = r["latency_ms"]
        print(
            f"{r['head_hz']:g} Hz head: {r['head_poses_with_a_body']} of {r['head_poses_played']} "
            f"head poses got a body (every one: {r['body_for_every_head_pose']}); latency p50 / "
            f"p95 / p99 "
            f"{lat['p50']:.1f} / {lat['p95']:.1f} / {lat['p99']:.1f} ms (after each take's first "
            f"0.5 s: {r['latency_ms_steady']['p95']:.1f} / {r['latency_ms_steady']['p99']:.1f}"
            f" ms p95 / p99); graph "
            f"{r['cpu_cores_graph']:.2f} cores {r['cpu_cores_per_node']}; load "
            f"{r['load_avg_before'][0]:.1f}"
        )
    report = {"benchmark": "bench_graph", "runs": runs}
    name = "bench_graph_video" if args.mode == "video" else "bench_graph"
    path = args.out / (name + ("_one_process" if args.one_process else "") + ".json")
    path.write_text(json.dumps(report, indent=1) + "\n")
    print(f"wrote {path}")
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""How fast a killed node is back: `dsposer up --respawn` against `--respawn --standby`.

    dsposer bench-restart [--node imputation] [--kills 5] [--modes respawn standby]

For each mode, `dsposer up` replays the bundled demo bag in a loop at 1x and the node is
SIGKILLed `kills` times, 12 s apart (beyond up's crash-loop window of 10 s, so every kill is
answered). Per kill: seconds from the kill to the new process's "active" log line, and to the
first message it publishes on the node's output topic. A benchmark, not a test (the figures
depend on the machine's load); JSON line last, and --out/bench_restart.json.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from dsposer_ros.evaluation.bench_graph import cpu_seconds
from dsposer_ros.resources import find_resource

DEFAULT_BAG = "bags/bandai_demo_hands"
OUTPUTS = {"imputation": ("/hands/imputed", "dsposer_msgs/msg/ImputedHandTrajectory"),
           "body_generator": ("/body/pose", "dsposer_msgs/msg/BodyPose"),
           "hand_detection": ("/hands/observations", "dsposer_msgs/msg/HandObservations")}
KILL_SPACING_S = 12.0


def _children(pid: int) -> dict[int, list[bytes]]:
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if int(state[1]) == pid and state[0] != "Z":
            found[int(entry.name)] = argv
    return found


def _message_class(type_name: str) -> Any:
    """'pkg/msg/Name' -> the message class."""
    package, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


class _Listener:
    """Arrival times of the node's output messages (rclpy on the project's DDS profile)."""

    def __init__(self, topic: str, type_name: str) -> None:
        from dsposer_ros.dds import apply_dds_environment

        apply_dds_environment(os.environ)
        import rclpy
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        rclpy.init()
        self.node = rclpy.create_node(f"bench_restart_{os.getpid()}")
        self.arrivals: list[float] = []
        self.node.create_subscription(
            _message_class(type_name), topic, lambda _: self.arrivals.append(time.monotonic()),
            QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))  # fmt: skip

    def spin(self, seconds: float) -> None:
        import rclpy

        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.02)

    def close(self) -> None:
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown()


def bench_mode(mode: str, node: str, kills: int, bag: Path, out: Path,
               listener: _Listener) -> dict[str, Any]:
    params = out / "loop.yaml"
    params.write_text("bag_player:\n  ros__parameters:\n    loop: true\n")
    cmd = [sys.executable, "-m", "dsposer_ros.cli", "up", "--bag", str(bag), "--params-file",
           str(params), "--log-dir", str(out / f"logs_{mode}"), "--respawn",
           *(["--standby"] if mode == "standby" else [])]  # fmt: skip
    up = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[tuple[float, str]] = []
    assert up.stdout is not None
    stream = up.stdout
    threading.Thread(target=lambda: lines.extend((time.monotonic(), ln) for ln in stream),
                     daemon=True).start()  # fmt: skip
    load = os.getloadavg()
    current: int | None = None  # the node's process (a standby that took over keeps its argv)
    records = []
    try:
        listener.spin(15.0)
        for _ in range(kills):
            kids = _children(up.pid)
            if current not in kids:
                current = next((p for p, argv in kids.items()
                                if any(Path(a.decode()).name == node for a in argv[:2])), None)
            if current is None:
                records.append({"error": f"no {node} process"})
                break
            listener.spin(0.3)
            t0, n0 = time.monotonic(), len(lines)
            os.kill(current, signal.SIGKILL)
            listener.spin(KILL_SPACING_S)
            new = lines[n0:]
            active = next((t for t, ln in new if ln.startswith(f"[{node}]")
                           and ln.rstrip().endswith(": active")), None)  # fmt: skip
            first = None if active is None else next(
                (t for t in listener.arrivals if t > active), None)
            took = next((ln for _, ln in new if "takes over" in ln), "")
            current = int(took.split("(pid ")[1].split(")")[0]) if "(pid " in took else None
            records.append({
                "active_s": None if active is None else round(active - t0, 3),
                "first_output_s": None if first is None else round(first - t0, 3),
                "standby_took_over": bool(took)})
    finally:
        up.send_signal(signal.SIGINT)
        try:
            code = up.wait(timeout=60)
        except subprocess.TimeoutExpired:
            up.kill()
            code = None
    done = [r for r in records if r.get("first_output_s") is not None]
    return {"mode": mode, "node": node, "kills": records, "exit_code": code,
            "load_avg_before": [round(x, 2) for x in load],
            "first_output_s_max": max((r["first_output_s"] for r in done), default=None)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Kill a node of the live graph: how fast it is back.")
    p.add_argument("--node", choices=sorted(OUTPUTS), default="imputation")
    p.add_argument("--kills", type=int, default=5)
    p.add_argument("--modes", nargs="+", choices=["respawn", "standby"],
                   default=["respawn", "standby"])
    p.add_argument("--bag", type=Path, default=None, help=f"default: the bundled {DEFAULT_BAG}")
    p.add_argument("--out", type=Path, default=Path("out/bench_restart"))
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    bag = args.bag or find_resource(DEFAULT_BAG)
    listener = _Listener(*OUTPUTS[args.node])
    try:
        runs = [bench_mode(m, args.node, args.kills, bag, args.out, listener) for m in args.modes]
    finally:
        listener.close()
    for r in runs:
        ok = [k for k in r["kills"] if "active_s" in k]
        print(f"{r['mode']:8s} {args.node}: active after "
              + ", ".join(f"{k['active_s']}" for k in ok) + " s; first output after "
              + ", ".join(f"{k['first_output_s']}" for k in ok)
              + f" s; load {r['load_avg_before'][0]:.1f}; exit {r['exit_code']}")
    report = {"benchmark": "bench_restart", "cpu_s_self": round(cpu_seconds(os.getpid()), 2),
              "runs": runs}
    path = args.out / "bench_restart.json"
    path.write_text(json.dumps(report, indent=1) + "\n")
    print(f"wrote {path}")
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""How soon a process that joins a running graph gets data, and what discovery costs.

`python -m dsposer_ros.ros.bench_discovery` starts, per Fast DDS profile, a publisher process
(a Header on `--topic` at `--rate` Hz, like the headset driver) and `--idle` participants with a
few topics each (the rest of a graph), then starts a fresh subscriber process `--starts` times,
one after the other, as a restarted node or a standby taking over would: each reports the
seconds from its subscription being made to its first message. While the graph is idle it also
measures the CPU of the idle participants (discovery's periodic traffic is all they do).
`--profile` compares another profile (e.g. config/fastdds_loopback.xml without its
`leaseAnnouncement`) with the project's. Prints a line per profile and writes the figures as JSON
(last line of the file). Not a test: the figures depend on the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from dsposer_ros.dds import apply_dds_environment, loopback_profile

TOPICS_PER_IDLE = 5
FIRST_MESSAGE_TIMEOUT_S = 10.0


def run_subscriber(args: argparse.Namespace) -> None:
    import rclpy
    from std_msgs.msg import Header

    rclpy.init()
    node = rclpy.create_node("bench_discovery_subscriber")
    first: list[float] = []
    node.create_subscription(Header, args.topic, lambda _: first.append(time.monotonic()), 10)
    subscribed = time.monotonic()
    while not first and time.monotonic() - subscribed < FIRST_MESSAGE_TIMEOUT_S:
        rclpy.spin_once(node, timeout_sec=0.01)
    print(json.dumps({"first_message_s": first[0] - subscribed if first else None}), flush=True)
    node.destroy_node()
    rclpy.shutdown()


def run_publisher(args: argparse.Namespace) -> None:
    import rclpy
    from std_msgs.msg import Header

    rclpy.init()
    node = rclpy.create_node("bench_discovery_publisher")
    publisher = node.create_publisher(Header, args.topic, 10)
    node.create_timer(1.0 / args.rate, lambda: publisher.publish(Header()))
    rclpy.spin(node)


def run_idle(args: argparse.Namespace) -> None:
    import rclpy
    from std_msgs.msg import Header

    rclpy.init()
    node = rclpy.create_node(f"bench_discovery_idle_{os.getpid()}")
    for k in range(TOPICS_PER_IDLE):
        node.create_publisher(Header, f"/bench_discovery/idle{k}", 10)
        node.create_subscription(Header, f"/bench_discovery/idle{k}", lambda _: None, 10)
    rclpy.spin(node)


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run_profile(profile: str, args: argparse.Namespace, domain: int) -> dict[str, Any]:
    env = apply_dds_environment({**os.environ, "DSPOSER_DDS_PROFILE": profile})
    env["ROS_DOMAIN_ID"] = str(domain)
    me = [sys.executable, "-m", "dsposer_ros.ros.bench_discovery", "--topic", args.topic,
          "--rate", str(args.rate)]  # fmt: skip
    graph = [subprocess.Popen([*me, "--role", "publisher"], env=env)]
    graph += [subprocess.Popen([*me, "--role", "idle"], env=env) for _ in range(args.idle)]
    try:
        time.sleep(args.settle_s)
        idle = [p.pid for p in graph[1:]]
        before = sum(_cpu_s(pid) for pid in idle)
        time.sleep(args.cpu_window_s)
        cpu = (sum(_cpu_s(pid) for pid in idle) - before) / args.cpu_window_s / max(len(idle), 1)
        waits = []
        for _ in range(args.starts):
            out = subprocess.run([*me, "--role", "subscriber"], env=env, capture_output=True,
                                 text=True, timeout=60)  # fmt: skip
            lines = [line for line in out.stdout.splitlines() if line.startswith("{")]
            waits.append(json.loads(lines[-1])["first_message_s"] if lines else None)
    finally:
        for p in graph:
            p.kill()
            p.wait()
    got = sorted(w for w in waits if w is not None)
    return {
        "profile": profile, "idle_participants": args.idle, "starts": args.starts,
        "first_message_s": [None if w is None else round(w, 3) for w in waits],
        "first_message_s_p50": round(got[len(got) // 2], 3) if got else None,
        "first_message_s_max": round(got[-1], 3) if got else None,
        "never": sum(w is None for w in waits),
        "idle_cpu_share_per_participant": round(cpu, 5),
    }  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--role", choices=("bench", "publisher", "subscriber", "idle"),
                        default="bench")  # fmt: skip
    parser.add_argument("--profile", action="append", default=None,
                        help="Fast DDS profile(s) to compare (default: the project's)")  # fmt: skip
    parser.add_argument("--idle", type=int, default=6, help="idle participants")
    parser.add_argument("--starts", type=int, default=20, help="fresh subscribers, one by one")
    parser.add_argument("--rate", type=float, default=60.0, help="publisher rate (Hz)")
    parser.add_argument("--settle-s", type=float, default=5.0)
    parser.add_argument("--cpu-window-s", type=float, default=20.0)
    parser.add_argument("--topic", default="/bench_discovery/head")
    parser.add_argument("--out", type=Path, default=Path("out/bench_discovery.json"))
    args = parser.parse_args(argv)
    roles = {"publisher": run_publisher, "subscriber": run_subscriber, "idle": run_idle}
    if args.role in roles:
        return roles[args.role](args)
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0"))
    results = []
    for profile in args.profile or [loopback_profile()]:
        case = run_profile(os.path.abspath(profile), args, domain)
        results.append(case)
        print(f"{case['profile']}: first message {case['first_message_s_p50']} s p50, "
              f"{case['first_message_s_max']} s max over {args.starts} starts "
              f"({case['never']} never); idle participant "
              f"{100 * case['idle_cpu_share_per_participant']:.2f} % of a core",
              flush=True)  # fmt: skip
    line = json.dumps({"bench": "discovery", "results": results})
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(line + "\n")
    print(line)


if __name__ == "__main__":
    main()

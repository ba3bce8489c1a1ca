"""How many raw images cross loopback DDS: the delivery ratio per size, rate, QoS and profile.

`python -m dsposer_ros.ros.bench_images` starts, for each case, a subscriber process and a
publisher process (separate participants, like a camera driver or the bag player and
hand_detection), publishes `--frames` bgr8 images at `--rate` Hz and counts what the subscriber's
callback got. The publisher side is a driver (best effort, SensorDataQoS depth 5) or the bag player
(reliable, depth 1000); the subscriber side is what hand_detection does for images (`image_qos`
through `subscribe_input`: BEST_AVAILABLE, best effort once a best-effort publisher appears, losses
counted from sequence numbers) or plain best effort. `--profile` compares another Fast DDS profile
(e.g. the old one) with the project's. Prints a table and writes the figures as JSON (last line of
the file); `counted_lost` is what the subscriber's /diagnostics would say was lost (a loss after
the last received frame cannot be seen).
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

PUBLISHERS = ("driver", "bag_player")
SUBSCRIBERS = ("image_qos", "best_effort")


def _publisher_qos(kind: str) -> Any:
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

    if kind == "driver":
        return qos_profile_sensor_data
    return QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def _subscribe(node: Any, kind: str, topic: str, callback: Any) -> Any:
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image

    from dsposer_ros.ros.diagnostics import DiagnosticsReporter
    from dsposer_ros.ros.inputs import subscribe_input
    from dsposer_ros.ros.qos import image_qos

    diagnostics = DiagnosticsReporter(node)
    if kind == "image_qos":
        return subscribe_input(node, Image, topic, callback, image_qos(), diagnostics, sensor=True)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    return subscribe_input(node, Image, topic, callback, qos, diagnostics)


def _make_image(width: int, height: int) -> Any:
    import numpy as np
    from sensor_msgs.msg import Image

    msg = Image(width=width, height=height, encoding="bgr8", step=width * 3)
    msg.data = np.random.default_rng(0).integers(0, 255, width * height * 3, np.uint8).tobytes()
    return msg


def run_publisher(args: argparse.Namespace) -> None:
    import rclpy
    from sensor_msgs.msg import Image

    from dsposer_ros.ros.conversions import to_stamp

    rclpy.init()
    node = rclpy.create_node("bench_image_publisher")
    pub = node.create_publisher(Image, args.topic, _publisher_qos(args.publisher))
    deadline = time.monotonic() + 20
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(0.5)  # both ends matched
    msg = _make_image(args.width, args.height)
    period = 1.0 / args.rate
    start = time.monotonic()
    for i in range(args.frames):
        time.sleep(max(0.0, start + i * period - time.monotonic()))
        msg.header.stamp = to_stamp(i + 1)
        msg.header.frame_id = str(time.time_ns())  # the send time, for the latency
        pub.publish(msg)
    time.sleep(2.0)  # let a reliable writer finish repairs
    node.destroy_node()
    rclpy.try_shutdown()


def run_subscriber(args: argparse.Namespace) -> None:
    import rclpy
    from sensor_msgs.msg import Image

    rclpy.init()
    node = rclpy.create_node("bench_image_subscriber")
    stamps: set[int] = set()
    latencies: list[float] = []

    def on_image(msg: Image) -> None:
        stamps.add(int(msg.header.stamp.nanosec))
        latencies.append((time.time_ns() - int(msg.header.frame_id)) / 1e6)

    subscription = _subscribe(node, args.subscriber, args.topic, on_image)
    print("ready", flush=True)
    deadline = time.monotonic() + args.frames / args.rate + 25
    last_count, last_change = 0, time.monotonic()
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
        if len(stamps) != last_count:
            last_count, last_change = len(stamps), time.monotonic()
        if last_count and time.monotonic() - last_change > 3.0:
            break
        if last_count >= args.frames:
            break
    latencies.sort()
    p50 = latencies[len(latencies) // 2] if latencies else None
    lost = subscription.diagnostics.drops[f"lost before the node ({args.topic})"]
    result = {"received": len(stamps), "counted_lost": lost, "latency_p50_ms": p50}
    print(json.dumps(result), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


def run_case(
    width: int, height: int, rate: float, frames: int, publisher: str, subscriber: str,
    profile: str, domain: int,
) -> dict[str, Any]:  # fmt: skip
    """One publisher + one subscriber process; -> the figures of the case."""
    env = dict(os.environ)
    env["DSPOSER_DDS_PROFILE"] = profile
    apply_dds_environment(env)
    env["ROS_DOMAIN_ID"] = str(domain)
    common = [
        sys.executable, "-m", "dsposer_ros.ros.bench_images", "--width", str(width),
        "--height", str(height), "--rate", str(rate), "--frames", str(frames),
        "--publisher", publisher, "--subscriber", subscriber,
    ]  # fmt: skip
    sub = subprocess.Popen(
        [*common, "--role", "subscriber"], env=env, stdout=subprocess.PIPE, text=True
    )
    assert sub.stdout is not None
    sub.stdout.readline()  # "ready"
    pub = subprocess.Popen([*common, "--role", "publisher"], env=env)
    out, _ = sub.communicate(timeout=frames / rate + 60)
    pub.wait(timeout=30)
    result = json.loads(out.strip().splitlines()[-1])
    return {
        "size": f"{width}x{height}", "rate_hz": rate, "frames": frames, "publisher": publisher,
        "subscriber": subscriber, "profile": Path(profile).name, **result,
        "delivered": result["received"] / frames,
    }  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--role", choices=("bench", "publisher", "subscriber"), default="bench")
    parser.add_argument("--sizes", default="640x480,1280x720", help="WxH,WxH,...")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--rate", type=float, default=30.0, help="images per second")
    parser.add_argument("--frames", type=int, default=150, help="images per case")
    parser.add_argument("--publisher", choices=PUBLISHERS, default="driver")
    parser.add_argument("--subscriber", choices=SUBSCRIBERS, default="image_qos")
    parser.add_argument("--publishers", default=",".join(PUBLISHERS))
    parser.add_argument("--subscribers", default=",".join(SUBSCRIBERS))
    parser.add_argument(
        "--profile", action="append", default=None,
        help="Fast DDS profile(s) to compare (default: the project's loopback profile)",
    )  # fmt: skip
    parser.add_argument("--topic", default="/bench/image_raw")
    parser.add_argument("--out", type=Path, default=Path("out/bench_images.json"))
    args = parser.parse_args(argv)
    if args.role == "publisher":
        return run_publisher(args)
    if args.role == "subscriber":
        return run_subscriber(args)
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0"))
    results = []
    for profile in args.profile or [loopback_profile()]:
        for size in args.sizes.split(","):
            width, height = (int(v) for v in size.split("x"))
            for publisher in args.publishers.split(","):
                for subscriber in args.subscribers.split(","):
                    case = run_case(
                        width, height, args.rate, args.frames, publisher, subscriber,
                        os.path.abspath(profile), domain,
                    )  # fmt: skip
                    results.append(case)
                    print(
                        f"{case['profile']:>28} {case['size']:>9} {args.rate:5.1f} Hz "
                        f"{publisher:>10} -> {subscriber:<11} {100 * case['delivered']:6.1f} % "
                        f"(counted lost {case['counted_lost']}, "
                        f"p50 {case['latency_p50_ms'] or float('nan'):.1f} ms)",
                        flush=True,
                    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    line = json.dumps({"bench": "images", "results": results})
    args.out.write_text(line + "\n")
    print(line)


if __name__ == "__main__":
    main()

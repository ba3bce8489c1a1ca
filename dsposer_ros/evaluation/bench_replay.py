"""How fast a bag replays through the whole graph as fast as possible (a benchmark, not a test).

    python -m dsposer_ros.evaluation.bench_replay [--bag BAG] [--rate 0] [--out out/bench_replay]

Runs `dsposer demo` (player with flow control -> hand_detection -> imputation -> recorder, each
its own process) and watches the graph's outputs from this process: the replay takes from the
first hand observation to the last output (observation or imputed window) the graph publishes.
Prints the real-time factor (bag seconds per replay second), end to end through the graph and
including process start-up, and writes every figure to a JSON file (the JSON line is printed last).
The machine's load is in the figures: timing on a shared machine is noisy.
"""

from __future__ import annotations

import argparse
import json
import os
import threading
import time
from pathlib import Path
from typing import Any

from dsposer_ros.bags.io import BagReader
from dsposer_ros.demo import DEFAULT_BAG, run_demo
from dsposer_ros.resources import find_resource

OUTPUT_TOPICS = ("/hands/observations", "/hands/imputed")


class OutputWatch:
    """An rclpy node in this process noting when each graph output arrives (steady clock)."""

    def __init__(self) -> None:
        import rclpy
        from dsposer_msgs.msg import HandObservations, ImputedHandTrajectory
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        self.arrivals: dict[str, list[float]] = {t: [] for t in OUTPUT_TOPICS}
        self._context = Context()
        rclpy.init(context=self._context)
        self._node = rclpy.create_node("bench_replay_watch", context=self._context)
        qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
        types = (HandObservations, ImputedHandTrajectory)
        for topic, cls in zip(OUTPUT_TOPICS, types, strict=True):
            self._node.create_subscription(
                cls, topic, lambda _msg, t=topic: self.arrivals[t].append(time.monotonic()), qos
            )
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def wait_until_matched(self, timeout_s: float = 30.0) -> None:
        """Until every output topic has a publisher matched here (what comes earlier is lost)."""
        deadline = time.monotonic() + timeout_s
        subs = list(self._node.subscriptions)
        while not all(s.get_publisher_count() > 0 for s in subs):
            if time.monotonic() > deadline:
                raise SystemExit(f"bench-replay: no publisher on {OUTPUT_TOPICS} in {timeout_s} s")
            time.sleep(0.05)
        time.sleep(0.3)  # matching completes on the publishers' side a moment later

    def _spin(self) -> None:
        while not self._stop.is_set():
            self._executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        import rclpy

        self._stop.set()
        self._thread.join()
        self._executor.shutdown()
        self._node.destroy_node()
        rclpy.try_shutdown(context=self._context)


def bench(bag: Path, out_dir: Path, rate: float) -> dict[str, Any]:
    from dsposer_ros.dds import apply_dds_environment

    apply_dds_environment()  # this process joins the graph on the same (loopback) DDS
    with BagReader(bag) as reader:
        bag_s = (reader.end_time_ns - reader.start_time_ns) / 1e9
    load_before = os.getloadavg()
    watch = OutputWatch()
    start = time.monotonic()
    try:
        run_demo(bag=bag, out_dir=out_dir, rate=rate, before_play=watch.wait_until_matched)
        total_s = time.monotonic() - start
    finally:
        watch.close()
    observations, windows = (watch.arrivals[t] for t in OUTPUT_TOPICS)
    metrics = json.loads((out_dir / "metrics.json").read_text())
    if len(observations) != metrics["frames"] or len(windows) != metrics["windows_published"]:
        raise SystemExit(
            f"bench-replay: watched {len(observations)} observations and {len(windows)} windows, "
            f"recorded {metrics['frames']} frames and {metrics['windows_published']} windows: "
            "the timing would be wrong"
        )
    replay_s = max(observations + windows) - observations[0]
    return {
        "bag": str(bag),
        "rate": rate,
        "bag_s": bag_s,
        "replay_s": replay_s,
        "real_time_factor": bag_s / replay_s,
        "total_s_with_startup": total_s,
        "real_time_factor_with_startup": bag_s / total_s,
        "observations_received": len(observations),
        "windows_received": len(windows),
        "windows_recorded": metrics["windows_published"],
        "frames": metrics["frames"],
        "cpu_count": os.cpu_count(),
        "load_avg_1_5_15_before": [round(x, 2) for x in load_before],
        "load_avg_1_5_15_after": [round(x, 2) for x in os.getloadavg()],
    }


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description="Time a replay through the whole graph.")
    p.add_argument("--bag", type=Path, default=None, help=f"default: the bundled {DEFAULT_BAG}")
    p.add_argument("--rate", type=float, default=0.0, help="player rate (0: as fast as possible)")
    p.add_argument("--out", type=Path, default=Path("out/bench_replay"), help="demo output folder")
    p.add_argument("--json", type=Path, default=None, help="default: <out>/bench_replay.json")
    args = p.parse_args(argv)
    bag = args.bag if args.bag is not None else find_resource(DEFAULT_BAG)
    report = bench(bag, args.out, args.rate)
    print(
        f"replay of {report['bag_s']:.1f} s of bag at rate {args.rate:g}: "
        f"{report['replay_s']:.2f} s through the graph = {report['real_time_factor']:.1f}x real "
        f"time ({report['total_s_with_startup']:.1f} s with process start-up = "
        f"{report['real_time_factor_with_startup']:.1f}x); {report['windows_recorded']} windows; "
        f"load {report['load_avg_1_5_15_before'][0]:.2f} on {report['cpu_count']} cores"
    )
    path = args.json or args.out / "bench_replay.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=1) + "\n")
    print(f"wrote {path}")
    print(json.dumps(report))


if __name__ == "__main__":
    main()

"""`dsposer demo`: replay a bag through the whole graph and leave results a person can look at.

bag_player -> hand_detection (simulated field of view) -> imputation -> body_generator ->
bag_recorder, each its own process on loopback DDS. Afterwards the recorded bag (it opens in
Foxglove: skeleton markers, TF, hands with their uncertainty) is turned into figures (the hands
with their uncertainty; generated vs ground-truth skeletons as a PNG and an animated GIF),
metrics against the bag's ground truth, the body generator's latency and a short summary.

Any rate gives the same result: the player plays only what the graph uses, keeps at most a second
of bag time ahead of the graph's answers (flow control on /hands/observations and /hands/imputed),
and at the end the nodes are stopped upstream first, each handling what it has queued before it
exits, so every message reaches the recording.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from dsposer_ros.bags.io import BagReader
from dsposer_ros.errors import DsposerError
from dsposer_ros.graph import EVALUATION_TOPICS, PLAYED_TOPICS, GraphOptions, plan
from dsposer_ros.launching import NodeProcess, ProcessGraph
from dsposer_ros.resources import find_resource

DEFAULT_BAG = "bags/bandai_demo_hands"


def run_demo(
    bag: Path | None = None,
    out_dir: Path = Path("out/demo"),
    rate: float = 1.0,
    mode: str = "simulated_fov",
    model_dir: Path | None = None,
    generator_dir: Path | None = None,
    startup_timeout_s: float = 60.0,
    before_play: Callable[[], None] | None = None,
) -> str:
    """-> the summary; `before_play` runs once the graph is up, just before the bag starts."""
    from dsposer_ros.evaluation.replay_report import write_replay_report

    source = Path(bag) if bag is not None else find_resource(DEFAULT_BAG)
    with BagReader(source) as reader:
        duration_s = (reader.end_time_ns - reader.start_time_ns) / 1e9
        in_bag = set(reader.topics())
    played = [t for t in dict.fromkeys(PLAYED_TOPICS[mode] + EVALUATION_TOPICS) if t in in_bag]
    out_dir = Path(out_dir)
    recorded = out_dir / "recorded"
    out_dir.mkdir(parents=True, exist_ok=True)
    print(f"demo: replaying {source} ({duration_s:.1f} s); logs in {out_dir}/logs")
    # One onnxruntime thread per model node: the graph's processes share the cores, and a
    # second spinning intra-op thread only takes them from the other nodes.
    overrides: dict[str, dict[str, object]] = {
        # every topic it plays waited for (the bag has one image topic at most)
        "bag_player": {"topics": played, "wait_for_topics": played}, "imputation": {"threads": 1},
        "body_generator": {"threads": 1},
    }  # fmt: skip
    if mode == "video":
        overrides["hand_detection"] = video_params_from_bag(source)
    if model_dir is not None:
        overrides["imputation"]["model_dir"] = str(model_dir)
    elif mode == "device" and position_only_hands(source):
        # Some devices' hand tracking and Ego-Exo4D's annotations (`dsposer convert egoexo`)
        # give wrist positions only, as video does (graph.py picks that model for video).
        overrides["imputation"]["model"] = "hand_imputer_position"
    if generator_dir is not None:
        overrides["body_generator"]["model_dir"] = str(generator_dir)
    # The graph `dsposer up --bag --record` starts (graph.py, one description of it), the
    # player started last, once the nodes are up.
    nodes = {n.name: n for n in plan(GraphOptions(
        bag=str(source), rate=rate, mode=mode, record=str(recorded), overrides=overrides,
    ))}  # fmt: skip
    with ProcessGraph(out_dir / "logs") as graph:
        recorder = graph.start_planned(nodes["bag_recorder"])
        detection = graph.start_planned(nodes["hand_detection"])
        imputation = graph.start_planned(nodes["imputation"])
        generator = graph.start_planned(nodes["body_generator"])
        _wait_for_log(imputation, "active", startup_timeout_s)
        _wait_for_log(generator, "active", startup_timeout_s)
        _wait_for_log(recorder, "recording /body/pose", startup_timeout_s)
        if before_play is not None:
            before_play()
        player = graph.start_planned(nodes["bag_player"])
        limit = startup_timeout_s + (duration_s / rate if rate > 0 else duration_s) * 3
        if graph.wait(player, limit) != 0:
            raise DsposerError(f"bag_player failed; log:\n{player.log()[-2000:]}")
        # upstream first: each drains its queue
        for proc in (detection, imputation, generator, recorder):
            graph.stop(proc, timeout_s=30.0)
        for proc in graph.processes:
            if "Traceback" in proc.log():
                raise DsposerError(f"{proc.name} crashed; log: {proc.log_path}")
    report = write_replay_report(recorded, out_dir)
    return report


def position_only_hands(bag: Path, topic: str = "/hands/device", look: int = 600) -> bool:
    """Whether the bag's device hands come without orientation (the first visible ones of the
    first `look` messages tell; a bag without visible hands counts as with)."""
    with BagReader(bag) as reader:
        if topic not in set(reader.topics()):
            return False
        for n, (_, msg) in enumerate(reader.decoded([topic])):
            for hand in (msg.left, msg.right):
                if hand.visible:
                    return not hand.has_orientation
            if n >= look:
                break
    return False


def video_params_from_bag(bag: Path) -> dict[str, object]:
    """Video mode's camera parameters from what the bag carries: the head -> camera transform on
    /tf and whether the images are compressed."""
    with BagReader(bag) as reader:
        topics = reader.topics()
        if "/camera/image_raw/compressed" not in topics and "/camera/image_raw" not in topics:
            raise DsposerError(f"{bag} has no /camera/image_raw(/compressed): no video")
        params: dict[str, object] = {"video.compressed": "/camera/image_raw/compressed" in topics}
        for _, msg in reader.decoded(["/tf"]):
            for t in msg.transforms:
                if t.header.frame_id == "head" and t.child_frame_id == "camera":
                    p, q = t.transform.translation, t.transform.rotation
                    params["video.camera_in_head"] = [p.x, p.y, p.z, q.x, q.y, q.z, q.w]
                    return params
    raise DsposerError(f"{bag}: no head -> camera transform on /tf; set video.camera_in_head")


def _wait_for_log(proc: NodeProcess, text: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if text in proc.log():
            return
        if proc.popen.poll() is not None:
            break
        time.sleep(0.1)
    raise DsposerError(
        f"{proc.name} did not report '{text}' in {timeout_s} s; log:\n{proc.log()[-2000:]}"
    )

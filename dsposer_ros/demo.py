"""`dsposer demo`: replay a bag through the whole graph and leave results a person can look at.

bag_player -> hand_detection (simulated field of view) -> imputation -> bag_recorder, each its own
process on loopback DDS. Afterwards the recorded bag is turned into a figure (ground truth,
observations and imputed hands with their uncertainty), metrics and a short summary.
"""

from __future__ import annotations

import time
from pathlib import Path

from dsposer_ros.bags.io import BagReader
from dsposer_ros.errors import DsposerError
from dsposer_ros.launching import NodeProcess, ProcessGraph
from dsposer_ros.resources import find_resource

DEFAULT_BAG = "bags/bandai_demo_hands"
RECORDED_TOPICS = [
    "/hmd/pose",
    "/ground_truth/hands",
    "/ground_truth/body",
    "/hands/observations",
    "/hands/imputed",
    "/diagnostics",
]
# Topics of the graph's own nodes that must be up before the bag starts.
GRAPH_TOPICS = ["/hands/observations", "/hands/imputed"]


def run_demo(
    bag: Path | None = None,
    out_dir: Path = Path("out/demo"),
    rate: float = 1.0,
    mode: str = "simulated_fov",
    model_dir: Path | None = None,
    startup_timeout_s: float = 60.0,
) -> str:
    from dsposer_ros.evaluation.replay_report import write_replay_report

    source = Path(bag) if bag is not None else find_resource(DEFAULT_BAG)
    with BagReader(source) as reader:
        duration_s = (reader.end_time_ns - reader.start_time_ns) / 1e9
    out_dir = Path(out_dir)
    recorded = out_dir / "recorded"
    out_dir.mkdir(parents=True, exist_ok=True)
    print(f"demo: replaying {source} ({duration_s:.1f} s); logs in {out_dir}/logs")
    with ProcessGraph(out_dir / "logs") as graph:
        recorder = graph.start(
            "bag_recorder",
            {"output": str(recorded), "topics": RECORDED_TOPICS, "overwrite": True,
             "use_sim_time": True},
        )  # fmt: skip
        graph.start("hand_detection", {"mode": mode, "use_sim_time": True})
        imputation_params: dict[str, object] = {"use_sim_time": True}
        if model_dir is not None:
            imputation_params["model_dir"] = str(model_dir)
        imputation = graph.start("imputation", imputation_params)
        _wait_for_log(imputation, "active", startup_timeout_s)
        _wait_for_log(recorder, "recording /hands/imputed", startup_timeout_s)
        player = graph.start(
            "bag_player", {"bag": str(source), "rate": rate, "wait_for_subscribers_s": 20.0}
        )
        limit = startup_timeout_s + (duration_s / rate if rate > 0 else duration_s) * 3
        if graph.wait(player, limit) != 0:
            raise DsposerError(f"bag_player failed; log:\n{player.log()[-2000:]}")
        time.sleep(1.0)  # the last window travels through imputation and into the recorder
        graph.stop_all()
        for proc in graph.processes:
            if "Traceback" in proc.log():
                raise DsposerError(f"{proc.name} crashed; log: {proc.log_path}")
    report = write_replay_report(recorded, out_dir)
    return report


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

"""The one description of the live graph: which nodes run, with which config and arguments.

Read by `launch/dsposer.launch.py` (native ROS installs) and by `dsposer up` (processes, or one
process with a multi-threaded executor), so the two start the same nodes the same way. No rclpy.

A node is an entry of NODES: its name, console script, node class (for the one-process run),
config file `config/<name>.yaml`, the condition that selects it and the parameters a run gives it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from dsposer_ros.errors import DsposerError

HAND_DETECTION_MODES = ("simulated_fov", "device", "video")

# What each hand_detection mode takes from a bag (ground truth is for evaluation).
PLAYED_TOPICS = {
    "simulated_fov": ["/hmd/pose", "/ground_truth/hands"],
    "device": ["/hmd/pose", "/hands/device"],
    "video": ["/hmd/pose", "/camera/image_raw", "/camera/image_raw/compressed",
              "/camera/camera_info"],
}  # fmt: skip
EVALUATION_TOPICS = ["/ground_truth/hands", "/ground_truth/body"]
# Flow control of a bag replay: topic -> how far (s of bag time) the player may run ahead of the
# graph's newest answer there (docs/architecture.md, "Flow control"). Observations answer every
# frame: a short lead keeps bursts small (camera images are large, their queue holds 30). Windows
# answer every stride (20 frames, 0.67 s): their lead must be longer; bodies come with the
# windows. (A graph without a body model answers nothing there: the player waits
# flow.stall_timeout_s, warns and plays on without waiting for it.)
PROGRESS_TOPICS = {"/hands/observations": 0.2, "/hands/imputed": 1.0, "/body/pose": 1.0}


@dataclass(frozen=True)
class Topic:
    """A topic of the chain. Every message's header stamp is that of the head pose it answers,
    so any subscriber can compute the latency (the monitor does)."""

    name: str
    msgtype: str  # package/msg/Type


# The chain, source first: what `dsposer monitor` watches.
TOPICS = [
    Topic("/hmd/pose", "geometry_msgs/msg/PoseStamped"),
    Topic("/hands/observations", "dsposer_msgs/msg/HandObservations"),
    Topic("/hands/imputed", "dsposer_msgs/msg/ImputedHandTrajectory"),
    Topic("/body/pose", "dsposer_msgs/msg/BodyPose"),
]
RECORDED_TOPICS = [
    "/hmd/pose", "/ground_truth/hands", "/ground_truth/body", "/hands/observations",
    "/hands/imputed", "/hands/imputed/markers", "/body/pose", "/body/markers", "/tf",
    "/diagnostics",
]  # fmt: skip


@dataclass(frozen=True)
class GraphOptions:
    """What a run chooses: the launch file's arguments and `dsposer up`'s options."""

    bag: str = ""  # a bag to replay; empty: live (a headset driver publishes /hmd/pose)
    rate: float = 1.0
    mode: str = ""  # hand_detection mode; empty: config/hand_detection.yaml's
    record: str = ""  # a bag folder to record the chain into; empty: no recorder
    params_file: str = ""  # a parameter file for every node, after its own config file
    namespace: str = ""
    remaps: tuple[tuple[str, str], ...] = ()
    # A headset driver's convention (rep103, openxr, steamvr, unity): start headset_input,
    # which converts the driver's poses into /hmd/pose and /hands/device. Empty: none.
    headset: str = ""
    # Follow /clock; None: with a bag (set it for `ros2 bag play --clock` beside the graph).
    use_sim_time: bool | None = None
    foxglove: bool = False  # serve the topics to Foxglove (nodes/foxglove_bridge.py)
    # Of the nodes the options select, start only these (the graph split across hosts: each
    # host starts its share with its own DDS profile). Empty: all.
    only: tuple[str, ...] = ()
    # node name -> more parameters (e.g. video mode's camera parameters read from the bag)
    overrides: dict[str, dict[str, Any]] = field(default_factory=dict)
    # Start a node again when it dies (the processing nodes; not the player, whose bag would
    # start over, nor the recorder, whose bag it would overwrite), after this many seconds.
    respawn: bool = False
    respawn_delay_s: float = 0.5

    @property
    def sim_time(self) -> bool:
        return bool(self.bag) if self.use_sim_time is None else self.use_sim_time


def configured_mode(files: list[Path]) -> str:
    """hand_detection's `mode` as its parameter files set it (the last one that sets it wins):
    a `hand_detection` or `/**` section's ros__parameters."""
    import yaml

    mode = "simulated_fov"
    for path in files:
        try:
            doc = yaml.safe_load(Path(path).read_text()) or {}
        except (OSError, yaml.YAMLError):
            continue
        for key in ("/**", "hand_detection", "/hand_detection"):
            section = doc.get(key) if isinstance(doc, dict) else None
            params = section.get("ros__parameters", {}) if isinstance(section, dict) else {}
            if isinstance(params, dict) and params.get("mode") in HAND_DETECTION_MODES:
                mode = params["mode"]
    return mode


def _player_params(o: GraphOptions) -> dict[str, Any]:
    inputs = PLAYED_TOPICS[o.mode or "simulated_fov"]
    played = list(dict.fromkeys(inputs + (EVALUATION_TOPICS if o.record else [])))
    # Wait until the graph listens (volatile topics lose what comes before); of the two image
    # topics hand_detection takes one.
    waited = [t for t in played if not t.startswith("/camera/image_raw")]
    return {
        "bag": o.bag, "rate": o.rate, "topics": played,
        "wait_for_subscribers_s": 20.0, "wait_for_topics": waited,
        "flow.progress_topics": list(PROGRESS_TOPICS),
        "flow.max_lead_s": list(PROGRESS_TOPICS.values()),
    }  # fmt: skip


def _headset_params(o: GraphOptions) -> dict[str, Any]:
    return {"convention": o.headset}


def _detection_params(o: GraphOptions) -> dict[str, Any]:
    # A headset driver's own hand tracking comes in on /hands/device.
    mode = o.mode or ("device" if o.headset else "")
    return {"mode": mode} if mode else {}


def _imputation_params(o: GraphOptions) -> dict[str, Any]:
    # Video gives wrist positions only (hand_detection's video.publish_orientation is off): the
    # 9-D model would drop every visible hand as lacking its orientation.
    return {"model": "hand_imputer_position"} if o.mode == "video" else {}


def _recorder_params(o: GraphOptions) -> dict[str, Any]:
    return {"output": o.record, "topics": RECORDED_TOPICS, "overwrite": True}


@dataclass(frozen=True)
class NodeEntry:
    name: str  # node name, log prefix, config/<name>.yaml
    executable: str  # console script (setup.py) that `ros2 run` / a process starts
    node_class: str  # module:Class, for the one-process run
    selected: Callable[[GraphOptions], bool] = lambda o: True
    params: Callable[[GraphOptions], dict[str, Any]] = lambda o: {}
    # Stopping order: lower first. Upstream first, so each node drains what it was sent.
    stop_order: int = 50
    respawnable: bool = True  # with GraphOptions.respawn
    # Whether the node, with these parameters, loads an ONNX model: its standby then imports
    # onnxruntime too (~20 MB in a process that does not need it).
    loads_model: Callable[[dict[str, Any]], bool] = lambda params: False


NODES = [
    NodeEntry("bag_player", "bag_player", "dsposer_ros.nodes.bag_player:BagPlayer",
              selected=lambda o: bool(o.bag), params=_player_params, stop_order=0,
              respawnable=False),
    NodeEntry("headset_input", "headset_input",
              "dsposer_ros.nodes.headset_input:HeadsetInputNode",
              selected=lambda o: bool(o.headset), params=_headset_params, stop_order=5),
    NodeEntry("hand_detection", "hand_detection",
              "dsposer_ros.nodes.hand_detection:HandDetectionNode", params=_detection_params,
              stop_order=10, loads_model=lambda params: params.get("mode") == "video"),
    NodeEntry("imputation", "imputation", "dsposer_ros.nodes.imputation:ImputationNode",
              params=_imputation_params, stop_order=20, loads_model=lambda params: True),
    NodeEntry("body_generator", "body_generator",
              "dsposer_ros.nodes.body_generator:BodyGeneratorNode", stop_order=30,
              loads_model=lambda params: True),
    NodeEntry("bag_recorder", "bag_recorder", "dsposer_ros.nodes.bag_recorder:BagRecorder",
              selected=lambda o: bool(o.record), params=_recorder_params, stop_order=90,
              respawnable=False),
    NodeEntry("foxglove_bridge", "foxglove_bridge",
              "dsposer_ros.nodes.foxglove_bridge:FoxgloveBridge",
              selected=lambda o: o.foxglove, stop_order=95),
]  # fmt: skip


@dataclass(frozen=True)
class PlannedNode:
    """One node of a run, fully decided: what the launch file's Node() and a process need."""

    name: str
    executable: str
    node_class: str
    params_files: list[Path]
    params: dict[str, Any]
    stop_order: int
    remaps: list[tuple[str, str]] = field(default_factory=list)
    namespace: str = ""
    respawn_delay_s: float | None = None  # None: not started again when it dies

    @property
    def fully_qualified_name(self) -> str:
        ns = "/" + self.namespace.strip("/") if self.namespace.strip("/") else ""
        return f"{ns}/{self.name}"


def plan(options: GraphOptions, config_dir: Path | None = None) -> list[PlannedNode]:
    """The nodes `options` select, in start order (the player last: it waits for the graph)."""
    if options.mode and options.mode not in HAND_DETECTION_MODES:
        raise DsposerError(f"mode {options.mode!r}: expected one of {HAND_DETECTION_MODES}")
    if options.headset:
        from dsposer_ros.signals.conventions import basis

        basis(options.headset)  # an unknown convention is an error before anything starts
    unknown = sorted(set(options.only) - {e.name for e in NODES})
    if unknown:
        raise DsposerError(f"nodes {unknown}: expected names of {[e.name for e in NODES]}")
    if config_dir is None:
        from dsposer_ros.resources import find_resource

        config_dir = find_resource("config")
    planned = []
    # The player plays what hand_detection will read: without a mode on the command line, the
    # one its config file and the run's parameter file set.
    detection_files = [Path(config_dir) / "hand_detection.yaml"]
    if options.params_file:
        detection_files.append(Path(options.params_file))
    player_options = replace(options, mode=options.mode or configured_mode(detection_files))
    chosen_nodes = [e for e in NODES if e.selected(options)]
    missing = sorted(set(options.only) - {e.name for e in chosen_nodes})
    if missing:
        raise DsposerError(f"nodes {missing} are not part of this run (bag_player needs a bag, "
                           "bag_recorder a recording, headset_input a headset, foxglove_bridge "
                           "foxglove)")  # fmt: skip
    for entry in chosen_nodes:
        if options.only and entry.name not in options.only:
            continue
        files = [Path(config_dir) / f"{entry.name}.yaml"]
        files = [f for f in files if f.is_file()]
        if options.params_file:
            files.append(Path(options.params_file))
        chosen = player_options if entry.name == "bag_player" else options
        params = {**entry.params(chosen), **options.overrides.get(entry.name, {})}
        if options.sim_time:
            params["use_sim_time"] = True
        if entry.name == "bag_player":
            params.pop("use_sim_time", None)  # the player makes the clock
        respawn = options.respawn and entry.respawnable
        planned.append(
            PlannedNode(entry.name, entry.executable, entry.node_class, files, params,
                        entry.stop_order, list(options.remaps), options.namespace,
                        options.respawn_delay_s if respawn else None)
        )  # fmt: skip
    return sorted(planned, key=lambda n: n.executable == "bag_player")


def parse_remap(text: str) -> tuple[str, str]:
    """'from:=to' -> (from, to), as `-r` and launch's remappings take it."""
    source, sep, target = text.partition(":=")
    if not sep or not source or not target:
        raise DsposerError(f"remap {text!r}: expected FROM:=TO")
    return source, target


def options_from_launch(arguments: dict[str, str]) -> GraphOptions:
    """The launch file's argument strings (LaunchConfiguration values) -> GraphOptions."""
    remaps = tuple(parse_remap(r) for r in arguments.get("remaps", "").split() if r)
    sim_time = arguments.get("use_sim_time", "").strip().lower()
    return GraphOptions(
        use_sim_time=None if not sim_time else sim_time in ("true", "1", "yes"),
        bag=arguments.get("bag", ""), rate=float(arguments.get("rate", "") or 1.0),
        mode=arguments.get("mode", ""), record=arguments.get("record", ""),
        params_file=arguments.get("params_file", ""), namespace=arguments.get("namespace", ""),
        remaps=remaps, headset=arguments.get("headset", ""),
        foxglove=arguments.get("foxglove", "").strip().lower() in ("true", "1"),
        only=tuple(arguments.get("nodes", "").replace(",", " ").split()),
        respawn=arguments.get("respawn", "").strip().lower() in ("true", "1", "yes"),
        respawn_delay_s=float(arguments.get("respawn_delay", "") or 0.5),
    )  # fmt: skip


# The launch file's arguments: name -> (default, description).
LAUNCH_ARGUMENTS = {
    "bag": ("", "bag to replay (folder or .mcap); empty: live input from a headset driver"),
    "rate": ("1.0", "replay speed (<= 0: as fast as the graph goes)"),
    "mode": ("", f"hand_detection mode: {', '.join(HAND_DETECTION_MODES)} "
                 "(empty: config/hand_detection.yaml's)"),
    "record": ("", "bag folder to record the chain into; empty: no recorder"),
    "params_file": ("", "parameter file for every node, applied after config/<node>.yaml"),
    "namespace": ("", "namespace of the nodes (topics are absolute: move them with remaps)"),
    "remaps": ("", "space-separated FROM:=TO topic remaps for every node"),
    "use_sim_time": ("", "follow /clock: true or false (empty: true with a bag)"),
    "security": ("false", "SROS2: run each node in its enclave /dsposer/<node> (set "
                          "ROS_SECURITY_KEYSTORE, ROS_SECURITY_ENABLE=true, "
                          "ROS_SECURITY_STRATEGY=Enforce; see README)"),
    "headset": ("", "a headset driver's convention (rep103, openxr, steamvr, unity): start "
                    "headset_input to convert its poses (config/headset_input.yaml); empty: none"),
    "foxglove": ("false", "true: serve the topics to Foxglove on ws://127.0.0.1:8765"),
    "respawn": ("false", "true: start a processing node again when it dies (not the player or "
                         "the recorder)"),
    "respawn_delay": ("0.5", "seconds before a dead node is started again (with respawn)"),
    "nodes": ("", "start only these nodes (comma-separated names, e.g. hand_detection,imputation "
                  "on the headset's host); empty: all"),
}  # fmt: skip

"""The one graph description: what `dsposer up` and the launch file start from it."""

from __future__ import annotations

import importlib.util
import py_compile
import re
from pathlib import Path

import pytest
import yaml

from dsposer_ros.errors import DsposerError
from dsposer_ros.graph import NODES, GraphOptions, plan
from dsposer_ros.launching import node_command
from dsposer_ros.resources import REPO_ROOT
from dsposer_ros.ros.one_process import parameter_files

LAUNCH_FILE = REPO_ROOT / "launch" / "dsposer.launch.py"


def load_launch_file():
    spec = importlib.util.spec_from_file_location("dsposer_launch", LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_node_is_a_console_script_with_a_config_file() -> None:
    scripts = re.findall(r'"(\w+)": "dsposer_ros\.nodes', (REPO_ROOT / "setup.py").read_text())
    for entry in NODES:
        assert entry.executable in scripts
        assert (REPO_ROOT / "config" / f"{entry.name}.yaml").is_file()
        module, _, cls = entry.node_class.partition(":")
        assert f"class {cls}(" in (REPO_ROOT / (module.replace(".", "/") + ".py")).read_text()


def test_live_input_has_no_player_and_no_sim_time() -> None:
    nodes = {n.name: n for n in plan(GraphOptions())}
    assert set(nodes) == {"hand_detection", "imputation", "body_generator"}
    assert all("use_sim_time" not in n.params for n in nodes.values())
    assert nodes["hand_detection"].params == {}  # mode from its config file


def test_a_bag_adds_the_player_last_and_sim_time() -> None:
    nodes = plan(GraphOptions(bag="b", mode="device", record="out", rate=0.0))
    assert [n.name for n in nodes] == [
        "hand_detection", "imputation", "body_generator", "bag_recorder", "bag_player",
    ]  # fmt: skip
    by_name = {n.name: n for n in nodes}
    player = by_name["bag_player"].params
    assert player["bag"] == "b" and player["rate"] == 0.0 and "use_sim_time" not in player
    assert "/hands/device" in player["topics"] and "/ground_truth/body" in player["topics"]
    assert by_name["hand_detection"].params == {"mode": "device", "use_sim_time": True}
    assert [n.name for n in sorted(nodes, key=lambda n: n.stop_order)] == [
        "bag_player", "hand_detection", "imputation", "body_generator", "bag_recorder",
    ]  # fmt: skip
    assert "/body/pose" in by_name["bag_recorder"].params["topics"]


def test_command_line_has_config_then_run_file_then_parameters(tmp_path: Path) -> None:
    options = GraphOptions(
        bag="b", params_file=str(tmp_path / "p.yaml"), namespace="user1",
        remaps=(("/hmd/pose", "/quest/pose"),),
    )  # fmt: skip
    node = next(n for n in plan(options) if n.name == "hand_detection")
    cmd = node_command(node)
    files = [cmd[i + 1] for i, a in enumerate(cmd) if a == "--params-file"]
    assert files == [str(REPO_ROOT / "config" / "hand_detection.yaml"), str(tmp_path / "p.yaml")]
    assert cmd.index("-p") > cmd.index(str(tmp_path / "p.yaml"))
    assert "use_sim_time:=true" in cmd and "/hmd/pose:=/quest/pose" in cmd
    assert "__ns:=/user1" in cmd and node.fully_qualified_name == "/user1/hand_detection"


def test_one_process_parameters_are_keyed_by_node(tmp_path: Path) -> None:
    nodes = plan(GraphOptions(bag="b", namespace="ns"))
    files = parameter_files(nodes, tmp_path)
    configs = yaml.safe_load(files[0].read_text())
    run = yaml.safe_load(files[-1].read_text())
    # Each config reaches only its own node (both declare output_topic).
    assert configs["/ns/imputation"]["ros__parameters"]["output_topic"] == "/hands/imputed"
    assert configs["/ns/body_generator"]["ros__parameters"]["output_topic"] == "/body/pose"
    detection = configs["/ns/hand_detection"]["ros__parameters"]
    assert detection["output_topic"] == "/hands/observations"
    assert run["/ns/bag_player"]["ros__parameters"]["flow"]["max_lead_s"] == [0.2, 1.0, 1.0]


def test_launch_file_builds_its_nodes_from_the_description() -> None:
    py_compile.compile(str(LAUNCH_FILE), doraise=True)
    launch = load_launch_file()
    defaults = {"bag": "", "mode": "", "rate": "1.0"}
    assert [n["executable"] for n in launch.launch_nodes(defaults)] == [
        "hand_detection", "imputation", "body_generator",
    ]  # fmt: skip
    nodes = launch.launch_nodes(
        {"bag": "x", "mode": "video", "remaps": "/a:=/b /c:=/d", "namespace": "/u/",
         "use_sim_time": ""}
    )  # fmt: skip
    assert [n["name"] for n in nodes][-1] == "bag_player"
    detection = nodes[0]
    assert detection["namespace"] == "u" and detection["remappings"] == [("/a", "/b"), ("/c", "/d")]
    assert detection["parameters"][0].endswith("config/hand_detection.yaml")
    assert detection["parameters"][-1] == {"mode": "video", "use_sim_time": True}
    live = launch.launch_nodes({"use_sim_time": "true"})
    assert all(n["parameters"][-1] == {"use_sim_time": True} for n in live)


def test_launch_description_with_launch_installed() -> None:
    pytest.importorskip("launch")
    pytest.importorskip("launch_ros")
    description = load_launch_file().generate_launch_description()
    names = {getattr(a, "name", None) for a in description.entities}
    assert {"bag", "mode", "params_file", "namespace", "remaps"} <= names


def test_a_headset_driver_adds_headset_input_and_device_hands() -> None:
    nodes = {n.name: n for n in plan(GraphOptions(headset="openxr"))}
    assert nodes["headset_input"].params == {"convention": "openxr"}
    assert nodes["hand_detection"].params == {"mode": "device"}
    assert plan(GraphOptions(headset="openxr", mode="video"))[1].params == {"mode": "video"}
    launch = load_launch_file().launch_nodes({"headset": "unity"})
    assert launch[0]["executable"] == "headset_input"
    assert launch[0]["parameters"][-1] == {"convention": "unity"}
    with pytest.raises(Exception, match="unknown convention"):
        plan(GraphOptions(headset="ue5"))


def test_the_player_plays_the_topics_of_the_mode_a_params_file_sets(tmp_path: Path) -> None:
    run_file = tmp_path / "run.yaml"
    run_file.write_text("hand_detection:\n  ros__parameters:\n    mode: device\n")
    nodes = {n.name: n for n in plan(GraphOptions(bag="b", params_file=str(run_file)))}
    assert "/hands/device" in nodes["bag_player"].params["topics"]
    assert "/ground_truth/hands" not in nodes["bag_player"].params["topics"]
    assert nodes["hand_detection"].params == {"use_sim_time": True}  # the file still decides
    default = {n.name: n for n in plan(GraphOptions(bag="b"))}
    assert "/ground_truth/hands" in default["bag_player"].params["topics"]


def test_security_gives_every_node_its_own_enclave() -> None:
    launch = load_launch_file()
    plain = launch.launch_nodes({"bag": "b"})
    assert all("ros_arguments" not in n for n in plain)
    secure = launch.launch_nodes({"bag": "b", "security": "true"})
    enclaves = [n["ros_arguments"] for n in secure]
    assert enclaves == [["--enclave", f"/dsposer/{n['name']}"] for n in secure]
    assert len({e[1] for e in enclaves}) == len(secure)  # one per node


def test_respawn_restarts_the_processing_nodes_not_the_player_or_the_recorder() -> None:
    assert all(n.respawn_delay_s is None for n in plan(GraphOptions(bag="b", record="r")))
    nodes = {n.name: n for n in plan(GraphOptions(bag="b", record="r", respawn=True,
                                                  respawn_delay_s=0.25))}  # fmt: skip
    assert nodes.pop("bag_player").respawn_delay_s is None  # its bag would start over
    assert nodes.pop("bag_recorder").respawn_delay_s is None  # it would overwrite its bag
    assert {n.respawn_delay_s for n in nodes.values()} == {0.25}
    launch = load_launch_file()
    assert all("respawn" not in n for n in launch.launch_nodes({"bag": "b"}))
    launched = {n["name"]: n for n in launch.launch_nodes(
        {"bag": "b", "record": "r", "respawn": "true", "respawn_delay": "2"})}  # fmt: skip
    assert "respawn" not in launched.pop("bag_player")
    assert "respawn" not in launched.pop("bag_recorder")
    assert {(n["respawn"], n["respawn_delay"]) for n in launched.values()} == {(True, 2.0)}


def test_foxglove_adds_the_bridge_on_loopback() -> None:
    assert "foxglove_bridge" not in {n.name for n in plan(GraphOptions(bag="b"))}
    nodes = {n.name: n for n in plan(GraphOptions(bag="b", foxglove=True))}
    bridge = nodes["foxglove_bridge"]
    assert bridge.params_files == [REPO_ROOT / "config" / "foxglove_bridge.yaml"]
    assert bridge.params == {"use_sim_time": True}  # log times on the bag's clock
    config = yaml.safe_load(bridge.params_files[0].read_text())["/**"]["ros__parameters"]
    assert config["host"] == "127.0.0.1"
    launched = load_launch_file().launch_nodes({"foxglove": "true"})
    assert "foxglove_bridge" in [n["executable"] for n in launched]


def test_video_mode_takes_the_position_only_imputer() -> None:
    nodes = {n.name: n for n in plan(GraphOptions(mode="video"))}
    assert nodes["imputation"].params == {"model": "hand_imputer_position"}
    assert {n.name: n for n in plan(GraphOptions())}["imputation"].params == {}
    launch = {n["name"]: n for n in load_launch_file().launch_nodes({"mode": "video"})}
    assert launch["imputation"]["parameters"][-1] == {"model": "hand_imputer_position"}


def test_the_readme_creates_an_enclave_for_every_node() -> None:
    from dsposer_ros.graph import NODES

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    loop = next(line for line in text.splitlines()
                if line.startswith("for n in ") and "create_enclave" in text)  # fmt: skip
    listed = loop.removeprefix("for n in ").removesuffix("; do").split()
    assert sorted(listed) == sorted(n.name for n in NODES)


def test_parameter_values_on_the_command_line_keep_their_type() -> None:
    from dsposer_ros.launching import ros_arg

    assert ros_arg("") == "''"  # an empty string, not a missing value
    assert ros_arg("true") == "'true'" and ros_arg("1.5") == "'1.5'"  # strings, not bool/double
    assert ros_arg("/hmd/pose") == "/hmd/pose" and ros_arg("openxr") == "openxr"
    assert ros_arg("a: b") == "'a: b'" and ros_arg("it's") == "it's"
    assert ros_arg(True) == "true" and ros_arg(2) == "2" and ros_arg(["a", 1]) == "['a',1]"


def test_a_host_starts_only_its_share_of_the_graph() -> None:
    headset_side = plan(GraphOptions(mode="device", only=("hand_detection", "imputation")))
    assert [n.name for n in headset_side] == ["hand_detection", "imputation"]
    assert [n.name for n in plan(GraphOptions(only=("body_generator",)))] == ["body_generator"]
    with pytest.raises(DsposerError, match="expected names"):
        plan(GraphOptions(only=("body_gen",)))
    with pytest.raises(DsposerError, match="not part of this run"):
        plan(GraphOptions(only=("bag_player",)))  # no bag to play
    launch = load_launch_file()
    assert [n["name"] for n in launch.launch_nodes({"nodes": "hand_detection,imputation"})] == [
        "hand_detection", "imputation"]  # fmt: skip

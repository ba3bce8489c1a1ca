"""The README's native workspace recipe, run with colcon from PyPI against the pip ROS install.

This repository (its tracked files, as a clone has them) goes to <ws>/src/dsposer_ros, the
README's link step puts the message package beside it, and `colcon build` must install both
packages so that a node runs on the messages of the install space. The only additions to the
README's commands are the pip-install ones: colcon comes from requirements/colcon.txt in
build/colcon-tools/ (never the venv: it pins setuptools<80), AMENT_PREFIX_PATH names the venv, and
cmake loads scripts/cmake/pip_ros_fixups.cmake. rosdep is not run (it needs its online database);
the crawler it uses for --from-paths (catkin_pkg) is checked instead.
"""

from __future__ import annotations

import hashlib
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from catkin_pkg.packages import find_packages
from dsposer_msgs.msg import HandObservations
from geometry_msgs.msg import PoseStamped
from helpers.ros_probe import Probe, stamped

from dsposer_ros.ros.conversions import hand_observation, numpy_to_pose

REPO = Path(__file__).resolve().parents[1]
REQUIREMENTS = REPO / "requirements" / "colcon.txt"
FIXUPS = "scripts/cmake/pip_ros_fixups.cmake"
# The README's commands, verbatim (test_readme_runs_these_commands keeps them in step).
LINK = "ln -s dsposer_ros/msg_defs/dsposer_msgs dsposer_msgs"
LIST = "colcon list"
BUILD = "colcon build --packages-up-to dsposer_ros"
SOURCE = "source install/setup.bash"
RUN = "ros2 run dsposer_ros hand_detection"

IMPORT_CHECK = """
import json
import dsposer_msgs.msg as msgs
import dsposer_ros.nodes.hand_detection as node
from ament_index_python.packages import get_package_prefix
from rclpy.type_support import check_for_type_support
check_for_type_support(msgs.HandObservations)  # loads the C type support libraries
libraries = sorted({line.split()[-1] for line in open("/proc/self/maps") if "dsposer_msgs" in line})
print(json.dumps({"msgs": msgs.__file__, "node": node.__file__, "libraries": libraries,
                  "prefix": get_package_prefix("dsposer_ros")}))
"""


def colcon_tools() -> Path:
    """requirements/colcon.txt installed once per content under build/colcon-tools/."""
    key = hashlib.sha256(REQUIREMENTS.read_bytes() + sys.version.encode()).hexdigest()[:16]
    tools = REPO / "build" / "colcon-tools" / key
    if (tools / "bin" / "colcon").is_file():
        return tools
    partial = tools.with_name(f"{key}.partial-{os.getpid()}")
    shutil.rmtree(partial, ignore_errors=True)
    pip = [sys.executable, "-m", "pip", "install", "--disable-pip-version-check", "-q"]
    result = subprocess.run(
        [*pip, "--no-deps", "--target", str(partial), "-r", str(REQUIREMENTS)],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, f"installing {REQUIREMENTS} failed:\n{result.stderr[-3000:]}"
    try:
        partial.rename(tools)
    except OSError:  # another run got there first
        shutil.rmtree(partial, ignore_errors=True)
    return tools


def copy_checkout(dest: Path) -> None:
    """The tracked files of this checkout as they are now (what a clone of a commit of it has)."""
    listed = subprocess.run(
        ["git", "ls-files", "-z"], cwd=REPO, capture_output=True, check=True
    ).stdout.decode()
    for rel in filter(None, listed.split("\0")):
        src = REPO / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)


def base_env() -> dict[str, str]:
    """This process's environment (DDS on loopback, its domain) without its PYTHONPATH, which
    points at this checkout."""
    env = dict(os.environ)
    for name in ("PYTHONPATH", "AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH", "CMAKE_PREFIX_PATH"):
        env.pop(name, None)
    return env


class Workspace:
    def __init__(self, root: Path, tools: Path) -> None:
        self.root = root
        self.colcon_env = base_env()
        # As with the venv active: its interpreter and ROS prefix first, colcon beside them.
        self.colcon_env.update(
            PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
            VIRTUAL_ENV=sys.prefix,
            AMENT_PREFIX_PATH=sys.prefix,
            PYTHONPATH=str(tools),
            COLCON_HOME=str(root / ".colcon-home"),  # no user defaults
        )
        self.colcon_script = str(tools / "bin" / "colcon")

    def colcon(self, command: str, *extra: str) -> str:
        args = shlex.split(command)
        assert args[0] == "colcon"
        result = subprocess.run(
            [sys.executable, self.colcon_script, *args[1:], *extra],
            cwd=self.root,
            env=self.colcon_env,
            capture_output=True,
            text=True,
        )
        assert result.returncode == 0, f"{command}:\n{result.stdout[-3000:]}{result.stderr[-3000:]}"
        return result.stdout

    def listed(self) -> dict[str, str]:
        """colcon list: package name -> path."""
        return {line.split("\t")[0]: line.split("\t")[1] for line in self.colcon(LIST).splitlines()}

    def sourced(self, *cmd: str) -> list[str]:
        """cmd in a shell that ran the README's `source install/setup.bash`."""
        return ["bash", "-c", f'{SOURCE} && exec "$@"', "bash", *cmd]


@dataclass
class Built:
    ws: Workspace
    listed_before_link: dict[str, str]
    listed: dict[str, str]
    rosdep_finds: list[str]  # what `rosdep install --from-paths src` takes as workspace packages


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Built:
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("needs a git checkout of the repository")
    ws = Workspace(tmp_path_factory.mktemp("ws"), colcon_tools())
    src = ws.root / "src"
    copy_checkout(src / "dsposer_ros")
    before = ws.listed()
    subprocess.run(shlex.split(LINK), cwd=src, check=True)
    listed = ws.listed()
    rosdep_finds = sorted(p.name for p in find_packages(str(src)).values())
    ws.colcon(BUILD, "--cmake-args", f"-DCMAKE_PROJECT_INCLUDE={src / 'dsposer_ros' / FIXUPS}")
    return Built(ws, before, listed, rosdep_finds)


def test_readme_runs_these_commands() -> None:
    readme = (REPO / "README.md").read_text()
    section = readme.split("## With a native ROS 2 Jazzy install", 1)[1].split("\n## ", 1)[0]
    for command in (LINK, LIST, BUILD, SOURCE, RUN):
        assert command in section, command


def test_colcon_and_rosdep_find_both_packages(built: Built) -> None:
    # Without the link, crawling stops at the repository's own package.xml.
    assert set(built.listed_before_link) == {"dsposer_ros"}
    assert built.listed == {name: f"src/{name}" for name in ("dsposer_msgs", "dsposer_ros")}
    # rosdep --from-paths src sees the same two, so --ignore-src skips dsposer_msgs; tf2_msgs
    # (for pip installs only) stays ignored.
    assert built.rosdep_finds == ["dsposer_msgs", "dsposer_ros"]


def test_install_space_provides_messages_and_node(built: Built) -> None:
    ws = built.ws
    install = ws.root / "install"
    assert (install / "dsposer_msgs/share/dsposer_msgs/msg/HandObservation.msg").is_file()
    result = subprocess.run(
        ws.sourced(sys.executable, "-c", IMPORT_CHECK),
        cwd=ws.root,
        env=base_env(),
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    seen = json.loads(result.stdout.splitlines()[-1])
    # From the workspace, not from the venv (which has its own dsposer_msgs from scripts/setup.sh).
    assert Path(seen["msgs"]).is_relative_to(install / "dsposer_msgs"), seen
    assert Path(seen["node"]).is_relative_to(install / "dsposer_ros"), seen
    assert seen["libraries"], seen
    assert all(Path(p).is_relative_to(install / "dsposer_msgs") for p in seen["libraries"]), seen
    assert seen["prefix"] == str(install / "dsposer_ros")


def test_installed_node_runs(built: Built, rclpy_context) -> None:
    """What the README's `ros2 run dsposer_ros hand_detection ...` starts (ros2cli is not on
    PyPI): <prefix>/lib/dsposer_ros/hand_detection; it must turn ground-truth hands into
    observations."""
    ws = built.ws
    program = ws.root / "install/dsposer_ros/lib/dsposer_ros/hand_detection"
    args = ["--ros-args", "--params-file", "src/dsposer_ros/config/hand_detection.yaml"]
    probe = Probe(rclpy_context)
    heads = probe.publisher(PoseStamped, "/hmd/pose")
    truth = probe.publisher(HandObservations, "/ground_truth/hands")
    out = probe.collect(HandObservations, "/hands/observations")
    log = ws.root / "hand_detection.log"
    with log.open("wb") as sink:
        node = subprocess.Popen(
            ws.sourced(str(program), *args), cwd=ws.root, env=base_env(), stdout=sink, stderr=sink
        )
    try:
        assert probe.wait_for_subscribers(), log.read_text()
        quat = np.array([0.0, 0.0, 0.0, 1.0])
        for i in range(5):
            stamp = 1_700_000_000_000_000_000 + i * 33_333_333
            head = PoseStamped()
            head.pose = numpy_to_pose(np.array([0.0, 0.0, 1.6]), quat)
            heads.publish(stamped(head, stamp))
            hands = HandObservations()
            hands.left = hand_observation(True, np.array([0.5, 0.1, 1.3]), quat)  # in view
            hands.right = hand_observation(True, np.array([0.0, -0.2, 1.0]), quat)  # not
            truth.publish(stamped(hands, stamp))
            probe.spin_for(0.02)
        assert probe.spin_until(lambda: len(out) >= 4, 10), log.read_text()
        assert all(m.left.visible and not m.right.visible for m in out)
    finally:
        probe.close()
        node.send_signal(signal.SIGINT)
        try:
            node.wait(timeout=10)
        except subprocess.TimeoutExpired:
            node.kill()
            node.wait()

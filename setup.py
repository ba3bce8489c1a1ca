"""ament_python package dsposer_ros (colcon on a native Jazzy, or pip into the project's venv)."""

from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "dsposer_ros"
HERE = Path(__file__).resolve().parent
# Folders installed under share/dsposer_ros/, as ROS tools expect to find them.
SHARE_DIRS = ("config", "launch", "bags", "models")


def share_files() -> list[tuple[str, list[str]]]:
    entries: dict[str, list[str]] = {}
    for top in SHARE_DIRS:
        for path in sorted((HERE / top).rglob("*")):
            if path.is_file() and "__pycache__" not in path.parts:
                rel = path.relative_to(HERE)
                entries.setdefault(f"share/{PACKAGE}/{rel.parent}", []).append(str(rel))
    return sorted(entries.items())


NODES = {
    "bag_player": "dsposer_ros.nodes.bag_player:main",
    "bag_recorder": "dsposer_ros.nodes.bag_recorder:main",
    "body_generator": "dsposer_ros.nodes.body_generator:main",
    "foxglove_bridge": "dsposer_ros.nodes.foxglove_bridge:main",
    "hand_detection": "dsposer_ros.nodes.hand_detection:main",
    "headset_input": "dsposer_ros.nodes.headset_input:main",
    "imputation": "dsposer_ros.nodes.imputation:main",
}

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        *share_files(),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="dsposer_ros developers",
    maintainer_email="dsposer@example.com",
    description="DSPoser whole-body tracking from head tracking and sparse hands, for ROS 2 Jazzy.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            *(f"{name} = {target}" for name, target in NODES.items()),
            "dsposer = dsposer_ros.cli:main",
        ],
    },
)

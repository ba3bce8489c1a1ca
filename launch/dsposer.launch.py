"""Native ROS 2 Jazzy: the live graph of dsposer_ros/graph.py (what `dsposer up` starts).

    ros2 launch dsposer_ros dsposer.launch.py bag:=<bag>           # replay (player, sim time)
    ros2 launch dsposer_ros dsposer.launch.py mode:=device         # live: a headset driver
    ros2 launch dsposer_ros dsposer.launch.py use_sim_time:=true   # beside ros2 bag play --clock
    ... params_file:=my.yaml namespace:=user1 remaps:="/hmd/pose:=/quest/pose" record:=out/bag
    ros2 launch dsposer_ros dsposer.launch.py security:=true       # SROS2: one enclave per node
    ros2 launch dsposer_ros dsposer.launch.py foxglove:=true      # + Foxglove on 127.0.0.1:8765
    ros2 launch dsposer_ros dsposer.launch.py respawn:=true       # a node that dies starts again

Every node gets config/<node>.yaml, then `params_file`, then the run's parameters. The nodes come
from `launch_nodes`, which needs no `launch` (the tests call it where launch is not installed).
"""

from __future__ import annotations

from typing import Any

from dsposer_ros.graph import LAUNCH_ARGUMENTS, options_from_launch, plan


def enclave(node_name: str) -> str:
    """The SROS2 enclave of a node: one per node, so each can be given only its own permissions
    (create_enclave's defaults allow every topic: README, SROS2)."""
    return f"/dsposer/{node_name}"


def launch_nodes(arguments: dict[str, str]) -> list[dict[str, Any]]:
    """Launch argument values -> keyword arguments of one launch_ros Node per graph node."""
    secure = arguments.get("security", "").strip().lower() in ("true", "1", "yes")
    return [
        {
            "package": "dsposer_ros",
            "executable": node.executable,
            "name": node.name,
            "namespace": node.namespace.strip("/") or None,
            "parameters": [*(str(p) for p in node.params_files), node.params],
            "remappings": list(node.remaps),
            "output": "screen",
            **({"respawn": True, "respawn_delay": node.respawn_delay_s}
               if node.respawn_delay_s is not None else {}),
            **({"ros_arguments": ["--enclave", enclave(node.name)]} if secure else {}),
        }
        for node in plan(options_from_launch(arguments))
    ]


def _nodes(context: Any) -> list[Any]:
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    arguments = {name: LaunchConfiguration(name).perform(context) for name in LAUNCH_ARGUMENTS}
    return [Node(**kwargs) for kwargs in launch_nodes(arguments)]


def generate_launch_description() -> Any:
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    return LaunchDescription(
        [
            *(
                DeclareLaunchArgument(name, default_value=default, description=text)
                for name, (default, text) in LAUNCH_ARGUMENTS.items()
            ),
            OpaqueFunction(function=_nodes),
        ]
    )

"""Native ROS 2 Jazzy: hand detection + imputation with their config files.

    ros2 launch dsposer_ros dsposer.launch.py mode:=simulated_fov use_sim_time:=true
    ros2 bag play <bag> --clock     # in another terminal

(launch is not on PyPI: without a native install, `dsposer demo` starts the same graph.)
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    config = os.path.join(get_package_share_directory("dsposer_ros"), "config")
    use_sim_time = LaunchConfiguration("use_sim_time")
    return LaunchDescription([
        DeclareLaunchArgument("mode", default_value="simulated_fov",
                              description="hand_detection mode: simulated_fov, device or video"),
        DeclareLaunchArgument("use_sim_time", default_value="true",
                              description="follow /clock (bag replay)"),
        Node(package="dsposer_ros", executable="hand_detection", name="hand_detection",
             parameters=[os.path.join(config, "hand_detection.yaml"),
                         {"mode": LaunchConfiguration("mode"), "use_sim_time": use_sim_time}]),
        Node(package="dsposer_ros", executable="imputation", name="imputation",
             parameters=[os.path.join(config, "imputation.yaml"), {"use_sim_time": use_sim_time}]),
    ])  # fmt: skip

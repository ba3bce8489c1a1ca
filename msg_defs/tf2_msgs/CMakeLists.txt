# A TFMessage-only tf2_msgs for machines whose ROS 2 comes from PyPI, where tf2_msgs is missing.
# On a native Jazzy install the real tf2_msgs exists: COLCON_IGNORE makes colcon skip this folder,
# and scripts/setup.sh builds it with plain cmake only where no tf2_msgs is installed.
cmake_minimum_required(VERSION 3.8)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

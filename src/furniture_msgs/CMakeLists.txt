cmake_minimum_required(VERSION 3.16)
project(furniture_msgs)

# The messages of the furniture_dsm agents (docs/ros.md). Interfaces only: the generators build the
# C, C++ and Python type support; no code of our own.
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/AgentDescription.msg"
  "msg/WardState.msg"
  "msg/Walls.msg"
  DEPENDENCIES geometry_msgs std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

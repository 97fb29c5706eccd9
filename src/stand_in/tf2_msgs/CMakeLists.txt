cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)

# A stand-in for ROS 2's tf2_msgs where no tf2_msgs package is importable (there is no tf2_msgs
# wheel): only TFMessage, with upstream's exact definition, so its type hash (RIHS01) is upstream's
# and RViz, Foxglove, tf2 listeners and bag readers take /tf from us as from any ROS 2 node.
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

cmake_minimum_required(VERSION 3.8)
project(tf2_msgs)

# A stand-in for upstream tf2_msgs (ros2/geometry2), which has no PyPI wheel: the same
# package name, message name and fields, so the type (and its RIHS01 type hash) is the one
# tf2_ros, RViz and Foxglove expect on /tf and /tf_static. Only TFMessage is built; the
# TF2Error message, services and action of upstream are not used here. tools/setup.sh skips
# this package when a real tf2_msgs is installed.
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

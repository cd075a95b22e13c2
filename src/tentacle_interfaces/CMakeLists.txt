cmake_minimum_required(VERSION 3.8)
project(tentacle_interfaces)

find_package(ament_cmake REQUIRED)
find_package(ament_cmake_python REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TendonDesign.msg"
  "msg/Episode.msg"
  "srv/SetDesign.srv"
  "srv/StartEpisode.srv"
  DEPENDENCIES builtin_interfaces geometry_msgs
)

# The topic contract (pure Python) goes into the generated Python package, so it imports as
# tentacle_interfaces.contract. A module, not ament_python_install_package(tentacle_interfaces):
# rosidl_generator_py already installs that package, and a second one of the name is an error.
ament_python_install_module(tentacle_interfaces/contract.py DESTINATION_SUFFIX ${PROJECT_NAME})

ament_export_dependencies(rosidl_default_runtime)
ament_package()

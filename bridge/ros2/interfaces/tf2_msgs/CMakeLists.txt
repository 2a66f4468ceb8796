# tf2_msgs/msg/TFMessage for ROS 2 Jazzy, generated with the rosidl generators of the
# ros-jazzy-* PyPI wheels (there is no tf2_msgs wheel). Built by
# scripts/build-ros2-interfaces.sh into the venv prefix, next to the wheels' packages.
cmake_minimum_required(VERSION 3.20)
project(tf2_msgs C CXX)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
find_package(geometry_msgs REQUIRED)

# The wheels' exported *__rosidl_generator_py targets name the include directories of
# the machine that built them (/opt/python/...); point them at this interpreter's.
get_property(_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_target IN LISTS _imported)
  get_target_property(_includes ${_target} INTERFACE_INCLUDE_DIRECTORIES)
  if(_includes MATCHES "^/opt/python/")
    set_target_properties(${_target} PROPERTIES
      INTERFACE_INCLUDE_DIRECTORIES "${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
  endif()
endforeach()

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

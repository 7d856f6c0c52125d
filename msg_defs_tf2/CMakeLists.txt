# tf2_msgs/TFMessage only (the message of /tf and /tf_static), for machines where ROS 2 comes as
# wheels and tf2_msgs has none. In a regular ROS 2 install use the distribution's tf2_msgs.
cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

# As in msg_defs/CMakeLists.txt: the wheels' python generator targets name their build
# machine's include directories; point them at this interpreter's.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
foreach(dep builtin_interfaces std_msgs geometry_msgs service_msgs)
  if(TARGET ${dep}::${dep}__rosidl_generator_py)
    set_target_properties(${dep}::${dep}__rosidl_generator_py PROPERTIES
      INTERFACE_INCLUDE_DIRECTORIES "${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
  endif()
endforeach()

# As vgd_msgs' VGD_MSGS_PYTHON_ONLY (`make setup`): the C and Python interfaces only.
option(VGD_MSGS_PYTHON_ONLY "generate the C and Python interfaces only" OFF)
if(VGD_MSGS_PYTHON_ONLY)
  list(FILTER AMENT_EXTENSIONS_rosidl_generate_idl_interfaces
    EXCLUDE REGEX "^rosidl_[a-z_]*_cpp:")
endif()

rosidl_generate_interfaces(${PROJECT_NAME}
  msg/TFMessage.msg
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

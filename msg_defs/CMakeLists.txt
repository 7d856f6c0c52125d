cmake_minimum_required(VERSION 3.16)
project(vgd_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)

# The message packages installed from wheels export python generator targets whose include
# directories name the wheels' build machine. Point them at this interpreter's headers so that
# the generate step finds real directories (harmless in a regular ROS 2 install).
find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
foreach(dep builtin_interfaces std_msgs geometry_msgs sensor_msgs service_msgs)
  if(TARGET ${dep}::${dep}__rosidl_generator_py)
    set_target_properties(${dep}::${dep}__rosidl_generator_py PROPERTIES
      INTERFACE_INCLUDE_DIRECTORIES "${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
  endif()
endforeach()

file(GLOB msg_paths RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}" "${CMAKE_CURRENT_SOURCE_DIR}/msg/*.msg")
list(SORT msg_paths)

# VGD_MSGS_PYTHON_ONLY (`make setup`, whose only client is rclpy): the C++ generator and type
# supports are left out, the C and Python ones built. The C++ ones are registered by the
# dependencies' packages as well, so they are taken off the generators' extension list.
option(VGD_MSGS_PYTHON_ONLY "generate the C and Python interfaces only" OFF)
if(VGD_MSGS_PYTHON_ONLY)
  list(FILTER AMENT_EXTENSIONS_rosidl_generate_idl_interfaces
    EXCLUDE REGEX "^rosidl_[a-z_]*_cpp:")
  message(STATUS "vgd_msgs generators: ${AMENT_EXTENSIONS_rosidl_generate_idl_interfaces}")
endif()

rosidl_generate_interfaces(${PROJECT_NAME}
  ${msg_paths}
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs sensor_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

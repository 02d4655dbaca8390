cmake_minimum_required(VERSION 3.8)
project(sma_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

set(msg_files
  "msg/StrainMeasurement.msg"
  "msg/VoltageCommand.msg"
  "msg/ActuatorState.msg"
  "msg/EstimatedState.msg"
  "msg/ControlZone.msg"
  "msg/StrainReference.msg"
  "msg/ControllerStatus.msg"
)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${msg_files}
  DEPENDENCIES builtin_interfaces std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

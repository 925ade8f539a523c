cmake_minimum_required(VERSION 3.8)
project(eha_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/EncoderReading.msg"
  "msg/EncoderCount.msg"
  "msg/MotorCommand.msg"
  "msg/ControllerState.msg"
  "msg/Reference.msg"
  "msg/PlantTruth.msg"
  "msg/AmplifierStatus.msg"
  "msg/PressureReading.msg"
  DEPENDENCIES builtin_interfaces std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

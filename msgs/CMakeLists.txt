cmake_minimum_required(VERSION 3.8)
project(liayn_msgs)

# `colcon build` generates the C, C++ and Python types of liayn_msgs from msg/*.msg.
# The same folder is also the Rust crate `liayn_msgs` (Cargo.toml, src/), which reads the
# very same .msg files; CMake ignores it.

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
include(cmake/relocate_wheel_targets.cmake)

set(msg_files
  "msg/Action.msg"
  "msg/EnvStep.msg"
  "msg/Evaluation.msg"
  "msg/LipschitzDiagnostics.msg"
  "msg/Reset.msg"
  "msg/Tensor.msg"
  "msg/TransitionBatch.msg"
  "msg/Weights.msg"
)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${msg_files}
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

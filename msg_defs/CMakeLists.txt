cmake_minimum_required(VERSION 3.16)
project(dimopt_msgs C CXX)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/CartesianPath.msg"
  "msg/DesignCandidate.msg"
  "msg/TorqueProfile.msg"
  "msg/CandidateBatch.msg"
  "msg/ProfileBatch.msg"
  "msg/OptimizationStatus.msg"
  "msg/OptimizationResult.msg"
  "msg/RunRequest.msg"
  "msg/EvaluatedDesign.msg"
  "msg/PathResult.msg"
  "msg/RunSettings.msg"
  "msg/PathInfo.msg"
  "msg/PathIndex.msg"
  "action/Optimize.action"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

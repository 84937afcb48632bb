cmake_minimum_required(VERSION 3.8)
project(latent_policy_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Float32Tensor.msg"
  "msg/ModelInfo.msg"
  "msg/Episode.msg"
  "msg/EvaluationSamples.msg"
  "msg/ModelMetrics.msg"
  "msg/SceneOutcome.msg"
  "msg/ItemStatus.msg"
  "srv/ResetScene.srv"
  "srv/ResetScenes.srv"
  "srv/ExecuteTrajectories.srv"
  "srv/GenerateTrajectories.srv"
  "srv/SelectModel.srv"
  "srv/ManageLifecycleNodes.srv"
  "action/TrainPolicy.action"
  "action/EvaluateModel.action"
  "action/PickObject.action"
  DEPENDENCIES builtin_interfaces std_msgs sensor_msgs geometry_msgs trajectory_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

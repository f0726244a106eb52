cmake_minimum_required(VERSION 3.8)
project(glassloc_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/LightField.msg"
  "msg/DepthLikelihoodVolume.msg"
  "msg/Grasp.msg"
  "msg/GraspArray.msg"
  "msg/ArmState.msg"
  "srv/Capture.srv"
  "srv/BuildVolume.srv"
  "srv/DetectGrasps.srv"
  "srv/MoveToViewpoint.srv"
  "srv/ExecuteGrasp.srv"
  "action/Pick.action"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs sensor_msgs action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

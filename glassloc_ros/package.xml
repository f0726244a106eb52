<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>glassloc_ros</name>
  <version>0.1.0</version>
  <description>GlassLoc grasp detection for transparent objects from multi-view light fields: the ROS-free core (light fields, Depth Likelihood Volume, grasp features and search, Fetch kinematics, Lytro protocol) and its nodes.</description>
  <maintainer email="glassloc@example.com">GlassLoc ROS developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every import of glassloc_ros/glassloc_ros has a key here. Keys ending in -pip name PyPI-only packages
       (rosdep's convention for pip installs); scripts/setup installs the pinned set from requirements.lock. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>glassloc_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-pytorch-pip</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <!-- ducc0 (the DLV's CPU FFTs, a hard import of dlv/shift.py) is on PyPI only -->
  <exec_depend>python3-ducc0-pip</exec_depend>
  <!-- pinocchio brings its collision library coal (imported by arm/kinematics.py) -->
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>coal</exec_depend>
  <exec_depend>ruckig</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>glassloc_sim</name>
  <version>0.1.0</version>
  <description>Simulation for GlassLoc ROS: glassware and tabletop scenes, a Mitsuba plenoptic renderer with exact ground truth, a Lytro camera emulator, the pybullet Fetch bridge, and benchmarks.</description>
  <maintainer email="glassloc@example.com">GlassLoc ROS developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every import of glassloc_sim/glassloc_sim has a key here. Keys ending in -pip name PyPI-only packages
       (rosdep's convention for pip installs); scripts/setup installs the pinned set from requirements.lock. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>glassloc_msgs</exec_depend>
  <exec_depend>glassloc_ros</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-pytorch-pip</exec_depend>
  <exec_depend>python3-pybullet-pip</exec_depend>
  <!-- mitsuba's wheel brings drjit, which render/ imports too -->
  <exec_depend>python3-mitsuba-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

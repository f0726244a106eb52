<?xml version="1.0"?>
<robot name="fetch_glassloc">
  <link name="base_link">
    <inertial><origin xyz="-0.02 0 0.18" rpy="0 0 0"/><mass value="70.0"/><inertia ixx="2.128" ixy="0" ixz="0" iyy="2.128" iyz="0" izz="2.744"/></inertial>
    <visual><origin xyz="-0.02 0 0.18" rpy="0 0 0"/><geometry><cylinder radius="0.28" length="0.36"/></geometry><material name="base_link_mat"><color rgba="0.6 0.6 0.6 1"/></material></visual>
    <collision><origin xyz="-0.02 0 0.18" rpy="0 0 0"/><geometry><cylinder radius="0.28" length="0.36"/></geometry></collision>
  </link>
  <link name="torso_fixed_link">
    <inertial><origin xyz="-0.09 0 0.69" rpy="0 0 0"/><mass value="10.0"/><inertia ixx="0.438" ixy="0" ixz="0" iyy="0.419333" iyz="0" izz="0.131333"/></inertial>
    <visual><origin xyz="-0.09 0 0.69" rpy="0 0 0"/><geometry><box size="0.26 0.3 0.66"/></geometry><material name="torso_fixed_link_mat"><color rgba="0.9 0.9 0.9 1"/></material></visual>
    <collision><origin xyz="-0.09 0 0.69" rpy="0 0 0"/><geometry><box size="0.26 0.3 0.66"/></geometry></collision>
  </link>
  <link name="torso_lift_link">
    <inertial><origin xyz="-0.02 0 0.18" rpy="0 0 0"/><mass value="10.0"/><inertia ixx="0.189667" ixy="0" ixz="0" iyy="0.173667" iyz="0" izz="0.0966667"/></inertial>
    <visual><origin xyz="-0.02 0 0.18" rpy="0 0 0"/><geometry><box size="0.22 0.26 0.4"/></geometry><material name="torso_lift_link_mat"><color rgba="0.9 0.9 0.9 1"/></material></visual>
    <collision><origin xyz="-0.02 0 0.18" rpy="0 0 0"/><geometry><box size="0.22 0.26 0.4"/></geometry></collision>
  </link>
  <link name="shoulder_pan_link">
    <inertial><origin xyz="0.06 0 0.04" rpy="0 0 0"/><mass value="2.5"/><inertia ixx="0.00708333" ixy="0" ixz="0" iyy="0.00941667" iyz="0" izz="0.00833333"/></inertial>
    <visual><origin xyz="0.06 0 0.04" rpy="0 0 0"/><geometry><box size="0.16 0.12 0.14"/></geometry><material name="shoulder_pan_link_mat"><color rgba="0.85 0.85 0.85 1"/></material></visual>
    <collision><origin xyz="0.06 0 0.04" rpy="0 0 0"/><geometry><box size="0.16 0.12 0.14"/></geometry></collision>
  </link>
  <link name="shoulder_lift_link">
    <inertial><origin xyz="0.11 0 0" rpy="0 1.57079633 0"/><mass value="2.8"/><inertia ixx="0.0114508" ixy="0" ixz="0" iyy="0.0114508" iyz="0" izz="0.004235"/></inertial>
    <visual><origin xyz="0.11 0 0" rpy="0 1.57079633 0"/><geometry><cylinder radius="0.055" length="0.2"/></geometry><material name="shoulder_lift_link_mat"><color rgba="0.85 0.85 0.85 1"/></material></visual>
    <collision><origin xyz="0.11 0 0" rpy="0 1.57079633 0"/><geometry><cylinder radius="0.055" length="0.2"/></geometry></collision>
  </link>
  <link name="upperarm_roll_link">
    <inertial><origin xyz="0.07 0 0" rpy="0 1.57079633 0"/><mass value="2.3"/><inertia ixx="0.0041975" ixy="0" ixz="0" iyy="0.0041975" iyz="0" izz="0.002875"/></inertial>
    <visual><origin xyz="0.07 0 0" rpy="0 1.57079633 0"/><geometry><cylinder radius="0.05" length="0.12"/></geometry><material name="upperarm_roll_link_mat"><color rgba="0.85 0.85 0.85 1"/></material></visual>
    <collision><origin xyz="0.07 0 0" rpy="0 1.57079633 0"/><geometry><cylinder radius="0.05" length="0.12"/></geometry></collision>
  </link>
  <link name="elbow_flex_link">
    <inertial><origin xyz="0.1 0 0" rpy="0 1.57079633 0"/><mass value="2.1"/><inertia ixx="0.0069825" ixy="0" ixz="0" iyy="0.0069825" iyz="0" izz="0.002625"/></inertial>
    <visual><origin xyz="0.1 0 0" rpy="0 1.57079633 0"/><geometry><cylinder radius="0.05" length="0.18"/></geometry><material name="elbow_flex_link_mat"><color rgba="0.85 0.85 0.85 1"/></material></visual>
    <collision><origin xyz="0.1 0 0" rpy="0 1.57079633 0"/><geometry><cylinder radius="0.05" length="0.18"/></geometry></collision>
  </link>
  <link name="forearm_roll_link">
    <inertial><origin xyz="0.06 0 0" rpy="0 1.57079633 0"/><mass value="1.7"/><inertia ixx="0.00227729" ixy="0" ixz="0" iyy="0.00227729" iyz="0" izz="0.00172125"/></inertial>
    <visual><origin xyz="0.06 0 0" rpy="0 1.57079633 0"/><geometry><cylinder radius="0.045" length="0.1"/></geometry><material name="forearm_roll_link_mat"><color rgba="0.85 0.85 0.85 1"/></material></visual>
    <collision><origin xyz="0.06 0 0" rpy="0 1.57079633 0"/><geometry><cylinder radius="0.045" length="0.1"/></geometry></collision>
  </link>
  <link name="wrist_flex_link">
    <inertial><origin xyz="0.07 0 0" rpy="0 1.57079633 0"/><mass value="1.6"/><inertia ixx="0.00273" ixy="0" ixz="0" iyy="0.00273" iyz="0" izz="0.00162"/></inertial>
    <visual><origin xyz="0.07 0 0" rpy="0 1.57079633 0"/><geometry><cylinder radius="0.045" length="0.12"/></geometry><material name="wrist_flex_link_mat"><color rgba="0.85 0.85 0.85 1"/></material></visual>
    <collision><origin xyz="0.07 0 0" rpy="0 1.57079633 0"/><geometry><cylinder radius="0.045" length="0.12"/></geometry></collision>
  </link>
  <link name="wrist_roll_link">
    <inertial><origin xyz="0.03 0 0" rpy="0 1.57079633 0"/><mass value="1.4"/><inertia ixx="0.000851667" ixy="0" ixz="0" iyy="0.000851667" iyz="0" izz="0.00112"/></inertial>
    <visual><origin xyz="0.03 0 0" rpy="0 1.57079633 0"/><geometry><cylinder radius="0.04" length="0.05"/></geometry><material name="wrist_roll_link_mat"><color rgba="0.85 0.85 0.85 1"/></material></visual>
    <collision><origin xyz="0.03 0 0" rpy="0 1.57079633 0"/><geometry><cylinder radius="0.04" length="0.05"/></geometry></collision>
  </link>
  <link name="l_gripper_finger_link">
    <inertial><origin xyz="0 -0.008425 0" rpy="0 0 0"/><mass value="0.08"/><inertia ixx="5.81333e-06" ixy="0" ixz="0" iyy="2.85067e-05" iyz="0" izz="2.53067e-05"/></inertial>
    <visual><origin xyz="0 -0.008425 0" rpy="0 0 0"/><geometry><box size="0.06 0.014 0.026"/></geometry><material name="l_gripper_finger_link_mat"><color rgba="0.85 0.85 0.85 1"/></material></visual>
    <collision><origin xyz="0 -0.008425 0" rpy="0 0 0"/><geometry><box size="0.06 0.014 0.026"/></geometry></collision>
  </link>
  <link name="r_gripper_finger_link">
    <inertial><origin xyz="0 0.008425 0" rpy="0 0 0"/><mass value="0.08"/><inertia ixx="5.81333e-06" ixy="0" ixz="0" iyy="2.85067e-05" iyz="0" izz="2.53067e-05"/></inertial>
    <visual><origin xyz="0 0.008425 0" rpy="0 0 0"/><geometry><box size="0.06 0.014 0.026"/></geometry><material name="r_gripper_finger_link_mat"><color rgba="0.85 0.85 0.85 1"/></material></visual>
    <collision><origin xyz="0 0.008425 0" rpy="0 0 0"/><geometry><box size="0.06 0.014 0.026"/></geometry></collision>
  </link>
  <link name="gripper_link">
    <inertial><origin xyz="-0.07 0 0" rpy="0 0 0"/><mass value="1.5"/><inertia ixx="0.0025625" ixy="0" ixz="0" iyy="0.00125" iyz="0" izz="0.0029125"/></inertial>
    <visual><origin xyz="-0.07 0 0" rpy="0 0 0"/><geometry><box size="0.08 0.13 0.06"/></geometry><material name="gripper_link_mat"><color rgba="0.85 0.85 0.85 1"/></material></visual>
    <collision><origin xyz="-0.07 0 0" rpy="0 0 0"/><geometry><box size="0.08 0.13 0.06"/></geometry></collision>
  </link>
  <link name="grasp_link"><inertial><mass value="0.001"/><inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/></inertial></link>
  <link name="lf_camera_link">
    <inertial><origin xyz="-0.056 0 0" rpy="0 0 0"/><mass value="0.2"/><inertia ixx="5.60333e-05" ixy="0" ixz="0" iyy="0.000237083" iyz="0" izz="0.000237083"/></inertial>
    <visual><origin xyz="-0.056 0 0" rpy="0 0 0"/><geometry><box size="0.112 0.041 0.041"/></geometry><material name="lf_camera_link_mat"><color rgba="0.2 0.3 0.8 1"/></material></visual>
    <collision><origin xyz="-0.056 0 0" rpy="0 0 0"/><geometry><box size="0.112 0.041 0.041"/></geometry></collision>
  </link>
  <link name="lf_camera_optical"><inertial><mass value="0.001"/><inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/></inertial></link>
  <joint name="torso_fixed_joint" type="fixed"><parent link="base_link"/><child link="torso_fixed_link"/><origin xyz="0 0 0" rpy="0 0 0"/></joint>
  <joint name="torso_lift_joint" type="prismatic"><parent link="base_link"/><child link="torso_lift_link"/><origin xyz="-0.086875 0 0.37743" rpy="0 0 0"/><axis xyz="0 0 1"/><limit effort="450.0" velocity="0.1" lower="0" upper="0.38615"/></joint>
  <joint name="shoulder_pan_joint" type="revolute"><parent link="torso_lift_link"/><child link="shoulder_pan_link"/><origin xyz="0.119525 0 0.34858" rpy="0 0 0"/><axis xyz="0 0 1"/><limit effort="33.82" velocity="1.256" lower="-1.6056" upper="1.6056"/></joint>
  <joint name="shoulder_lift_joint" type="revolute"><parent link="shoulder_pan_link"/><child link="shoulder_lift_link"/><origin xyz="0.117 0 0.06" rpy="0 0 0"/><axis xyz="0 1 0"/><limit effort="131.76" velocity="1.454" lower="-1.221" upper="1.518"/></joint>
  <joint name="upperarm_roll_joint" type="continuous"><parent link="shoulder_lift_link"/><child link="upperarm_roll_link"/><origin xyz="0.219 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit effort="76.94" velocity="1.571"/></joint>
  <joint name="elbow_flex_joint" type="revolute"><parent link="upperarm_roll_link"/><child link="elbow_flex_link"/><origin xyz="0.133 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit effort="66.18" velocity="1.521" lower="-2.251" upper="2.251"/></joint>
  <joint name="forearm_roll_joint" type="continuous"><parent link="elbow_flex_link"/><child link="forearm_roll_link"/><origin xyz="0.197 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit effort="29.35" velocity="1.571"/></joint>
  <joint name="wrist_flex_joint" type="revolute"><parent link="forearm_roll_link"/><child link="wrist_flex_link"/><origin xyz="0.1245 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit effort="25.7" velocity="2.268" lower="-2.16" upper="2.16"/></joint>
  <joint name="wrist_roll_joint" type="continuous"><parent link="wrist_flex_link"/><child link="wrist_roll_link"/><origin xyz="0.1385 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit effort="7.36" velocity="2.268"/></joint>
  <joint name="gripper_axis" type="fixed"><parent link="wrist_roll_link"/><child link="gripper_link"/><origin xyz="0.16645 0 0" rpy="0 0 0"/></joint>
  <joint name="l_gripper_finger_joint" type="prismatic"><parent link="gripper_link"/><child link="l_gripper_finger_link"/><origin xyz="0 0.015425 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit effort="60.0" velocity="0.05" lower="0" upper="0.05"/></joint>
  <joint name="r_gripper_finger_joint" type="prismatic"><parent link="gripper_link"/><child link="r_gripper_finger_link"/><origin xyz="0 -0.015425 0" rpy="0 0 0"/><axis xyz="0 -1 0"/><limit effort="60.0" velocity="0.05" lower="0" upper="0.05"/></joint>
  <joint name="grasp_joint" type="fixed"><parent link="gripper_link"/><child link="grasp_link"/><origin xyz="0 0 0" rpy="-1.57079633 0 0"/></joint>
  <joint name="lf_camera_optical_joint" type="fixed"><parent link="gripper_link"/><child link="lf_camera_optical"/><origin xyz="-0.08 0 0.07" rpy="-1.57079633 0 -1.57079633"/></joint>
  <joint name="lf_camera_joint" type="fixed"><parent link="gripper_link"/><child link="lf_camera_link"/><origin xyz="-0.08 0 0.07" rpy="1.50403894e-49 -0 0"/></joint>
</robot>

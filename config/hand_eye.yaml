# Hand-eye extrinsics of the wrist light-field camera (Lytro-sized box on top of the Fetch gripper).
# The body sits 8 cm back from the pads (above the palm) so that it clears cups taller than the grasp height.
# Pose of the centre-view optical frame lf_camera_optical (x right, y down, z forward) in parent_frame.
# xyz in metres, rpy = URDF roll-pitch-yaw in radians. rpy (-pi/2, 0, -pi/2) points the optical axis along the
# gripper's approach (gripper_link x), image x along -y, image y along -z (down, towards the fingers).
# Read by glassloc_ros.arm (camera_pose, the URDF) and the lytro driver; replace with a calibration result.
/**:
  ros__parameters:
    hand_eye:
      parent_frame: gripper_link
      xyz: [-0.08, 0.0, 0.07]
      rpy: [-1.5707963267948966, 0.0, -1.5707963267948966]

# A 6-DoF parallel-jaw grasp. Gripper frame (GlassLoc section IV-C): x = approach direction, z = the direction
# the fingers close along, y = z cross x. The origin is the centre of the closed fingers' graspable volume.

# T_frame_gripper in the frame of the enclosing header (metres, unit quaternion).
geometry_msgs/Pose pose
# Finger opening to use before closing (metres).
float64 width_m
# Classifier confidence that the grasp succeeds, 0..1.
float64 score

# What the arm executor is doing, published on every change and at a steady rate.
uint8 IDLE=0
uint8 PLANNING=1
uint8 MOVING=2
uint8 GRASPING=3
uint8 ERROR=4

std_msgs/Header header
uint8 state
# Human-readable activity, e.g. "approach", "lift", "moving to viewpoint 'left'".
string activity
# Last error (empty when none).
string last_error
# Gripper finger opening (metres) and whether the gripper holds an object.
float64 gripper_width_m
bool holding_object

# Ranked grasps (best first). header.frame_id is the frame of every grasp pose.
std_msgs/Header header
glassloc_msgs/Grasp[] grasps

"""The Fetch arm (ROS-free): robot description, Pinocchio FK/IK with collision checks, Ruckig trajectories,
grasp execution planning and capture viewpoints.

``camera_pose(joint_names, positions) -> (4, 4) T_base_cam`` is the FK other capabilities use to stamp
light fields (see docs/arm.md).
"""

from glassloc_ros.arm.description import ARM_JOINTS, FINGER_JOINTS, HandEye, fetch_urdf, load_hand_eye
from glassloc_ros.arm.kinematics import (
    ArmInputError,
    FetchKinematics,
    IKResult,
    IKStatus,
    Obstacle,
    camera_pose,
    default_kinematics,
)

__all__ = [
    "ARM_JOINTS",
    "FINGER_JOINTS",
    "ArmInputError",
    "FetchKinematics",
    "HandEye",
    "IKResult",
    "IKStatus",
    "Obstacle",
    "camera_pose",
    "default_kinematics",
    "fetch_urdf",
    "load_hand_eye",
]

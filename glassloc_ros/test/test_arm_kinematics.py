"""Fetch model, FK, IK and collision checks (ROS-free)."""

import numpy as np
import pytest

from glassloc_ros.arm import ARM_JOINTS, ArmInputError, FetchKinematics, IKStatus, Obstacle, camera_pose
from glassloc_ros.arm.description import HandEye, load_hand_eye


@pytest.fixture(scope="module")
def kin():
    return FetchKinematics()


def test_zero_configuration_matches_published_fetch(kin):
    # references.md: gripper_link at (1.1281, 0, 0.7860) in base_link at the zero configuration.
    T = kin.frame_pose(np.zeros(8), "gripper_link")
    np.testing.assert_allclose(T[:3, 3], [1.1281, 0.0, 0.7860], atol=1e-4)
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-12)


def test_camera_pose_api_uses_hand_eye(kin):
    names = [*ARM_JOINTS, "l_gripper_finger_joint", "head_pan_joint"]
    q = np.array([0.1, 0.3, -0.2, 0.5, 1.0, -0.4, 0.7, 0.2, 0.04, 0.0])
    T = camera_pose(names, q)
    he = load_hand_eye()
    expected = kin.frame_pose(q[:8], he.parent_frame) @ he.matrix
    np.testing.assert_allclose(T, expected, atol=1e-12)
    # optical z is the approach axis (gripper x) for the shipped extrinsics
    G = kin.frame_pose(q[:8], "gripper_link")
    assert np.dot(T[:3, 2], G[:3, 0]) > 0.999


def test_camera_pose_rejects_bad_input():
    with pytest.raises(ArmInputError, match="lacks arm joints"):
        camera_pose(["torso_lift_joint"], [0.1])
    with pytest.raises(ArmInputError, match="NaN"):
        camera_pose(list(ARM_JOINTS), [np.nan] * 8)
    with pytest.raises(ArmInputError):
        camera_pose(list(ARM_JOINTS), [0.0] * 7)


def test_hand_eye_file_roundtrip(tmp_path):
    f = tmp_path / "he.yaml"
    f.write_text("hand_eye:\n  parent_frame: wrist_roll_link\n  xyz: [0.1, 0.0, 0.05]\n  rpy: [0, 0, 0]\n")
    he = load_hand_eye(f)
    assert he.parent_frame == "wrist_roll_link"
    k = FetchKinematics(he)
    T = k.camera_pose(np.zeros(8))
    np.testing.assert_allclose(T[:3, 3], k.frame_pose(np.zeros(8), "wrist_roll_link")[:3, 3] + [0.1, 0, 0.05])
    with pytest.raises(ValueError):
        HandEye(xyz=(np.nan, 0, 0))


def test_ik_solves_random_reachable_targets(kin):
    rng = np.random.default_rng(1234)
    ok = n = 0
    while n < 60:
        q = kin.random_configuration(rng)
        if kin.in_collision(q):
            continue
        n += 1
        r = kin.solve_ik(kin.frame_pose(q), q_seed=np.zeros(8), rng=rng)
        if r.success:
            ok += 1
            np.testing.assert_allclose(kin.frame_pose(r.q)[:3, 3], kin.frame_pose(q)[:3, 3], atol=2e-4)
            assert kin.limits.within(r.q)
    assert ok / n >= 0.98


def test_ik_unreachable_is_a_value_with_reason(kin):
    T = np.eye(4)
    T[:3, 3] = [2.5, 0.0, 1.0]
    r = kin.solve_ik(T, restarts=3)
    assert r.status is IKStatus.UNREACHABLE and r.q is None
    assert "not reached" in r.reason


def test_ik_collision_with_table(kin):
    k = FetchKinematics()
    T_tab = np.eye(4)
    T_tab[:3, 3] = [0.8, 0.0, 0.5]
    k.set_obstacles([Obstacle("table", "box", (0.6, 1.0, 0.6), T_tab)])
    target = np.eye(4)
    target[:3, 3] = [0.8, 0.0, 0.6]  # inside the box
    r = k.solve_ik(target, restarts=5)
    assert r.status is IKStatus.COLLISION and "table" in r.reason
    assert k.collisions(np.zeros(8)) == [] or all("table" in b for _, b in k.collisions(np.zeros(8)))


def test_roll_joints_wrap_to_seed(kin):
    q = np.array([0.2, 0.3, 0.1, 0.4, 0.8, -0.3, 0.6, 0.5])
    seed = q.copy()
    seed[7] += 2 * np.pi  # the wrist has turned once more on the robot
    r = kin.solve_ik(kin.frame_pose(q), q_seed=seed)
    assert r.success and abs(r.q[7] - seed[7]) < np.pi


def test_bad_targets_raise(kin):
    with pytest.raises(ArmInputError):
        kin.solve_ik(np.full((4, 4), np.nan))
    with pytest.raises(ArmInputError):
        kin.solve_ik(np.eye(4), frame="no_such_frame")

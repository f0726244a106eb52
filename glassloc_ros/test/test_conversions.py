"""Message conversions at the ROS boundary (message types only; no graph)."""

import numpy as np
import pytest

from glassloc_ros.geometry import look_at
from glassloc_ros.lightfield import LightField, LightFieldCamera
from glassloc_ros.lightfield.lightfield import LightFieldFormatError
from glassloc_ros.nodes.conversions import (
    checked_pose_to_matrix,
    lightfield_from_msg,
    lightfield_to_msg,
    matrix_to_pose,
    pose_to_matrix,
    volume_from_msg,
    volume_to_msg,
)


def make_lightfield() -> LightField:
    cam = LightFieldCamera(width=16, height=12, fx=30.0, fy=30.0, cx=7.5, cy=5.5, grid=3)
    views = np.random.default_rng(1234).random((3, 3, 12, 16, 3), dtype=np.float32)
    return LightField(views=views, camera=cam, T_world_cam=look_at([0.2, -0.1, 0.5], [0, 0, 0]), stamp_ns=5_000_000_001)


@pytest.mark.parametrize(("encoding", "tol"), [("32FC3", 0.0), ("rgb16", 0.5 / 65535), ("rgb8", 0.5 / 255)])
def test_lightfield_roundtrip(encoding, tol):
    lf = make_lightfield()
    msg = lightfield_to_msg(lf, encoding=encoding)
    assert len(msg.views) == 9 and msg.views[0].encoding == encoding
    back = lightfield_from_msg(msg)
    np.testing.assert_allclose(back.views, lf.views, atol=tol + 1e-7)
    np.testing.assert_allclose(back.T_world_cam, lf.T_world_cam, atol=1e-12)
    assert back.camera == lf.camera and back.stamp_ns == lf.stamp_ns


def test_views_are_row_major_s_then_t():
    lf = make_lightfield()
    msg = lightfield_to_msg(lf, encoding="32FC3")
    img = np.frombuffer(msg.views[1 * 3 + 2].data, np.float32).reshape(12, 16, 3)
    np.testing.assert_array_equal(img, lf.views[1, 2])


def test_malformed_lightfield_messages_are_rejected():
    msg = lightfield_to_msg(make_lightfield())
    msg.views = msg.views[:-1]
    with pytest.raises(LightFieldFormatError, match="views"):
        lightfield_from_msg(msg)
    msg = lightfield_to_msg(make_lightfield())
    msg.camera_pose.position.x = float("nan")
    with pytest.raises(LightFieldFormatError, match="pose"):
        lightfield_from_msg(msg)
    msg = lightfield_to_msg(make_lightfield())
    msg.views[4].encoding = "bgr8"
    with pytest.raises(LightFieldFormatError, match="encoding"):
        lightfield_from_msg(msg)


def test_pose_and_volume_roundtrip():
    T = look_at([0.5, 0.2, 0.9], [0.1, 0.0, 0.0])
    np.testing.assert_allclose(pose_to_matrix(matrix_to_pose(T)), T, atol=1e-12)
    vol = np.random.default_rng(1234).random((4, 5, 6), dtype=np.float32)
    msg = volume_to_msg(vol, T_world_grid=T, voxel_size_m=0.002, frame_id="world", capture_ids=["a", "b"])
    back, _, voxel = volume_from_msg(msg)
    np.testing.assert_array_equal(back, vol)
    assert back[1, 2, 3] == msg.data[(1 * 5 + 2) * 6 + 3]
    assert voxel == 0.002 and list(msg.capture_ids) == ["a", "b"]
    assert msg.normalisation == ""  # not stated unless the producer says so
    stated = volume_to_msg(vol, T_world_grid=T, voxel_size_m=0.002, frame_id="world", normalisation="eq3")
    assert stated.normalisation == "eq3"
    assert (msg.ray_range, msg.cost_window_px, msg.fusion) == ("", 0, "")  # not stated either
    built = volume_to_msg(vol, T_world_grid=T, voxel_size_m=0.002, frame_id="world", ray_range="workspace",
                          cost_window_px=3, fusion="mean")  # fmt: skip
    assert (built.ray_range, built.cost_window_px, built.fusion) == ("workspace", 3, "mean")


@pytest.mark.parametrize(
    ("q", "words"),
    [((0, 0, 0, 0), "zero"), ((0, 0, 0, 2.0), "norm is 2"), ((0.5, 0, 0, 0), "norm is 0.5"),
     ((0, 1.5708, 3.1416, 0), "not 1"), ((0, 0, 0, float("nan")), "NaN")],
)  # fmt: skip
def test_request_poses_need_a_unit_quaternion(q, words):
    """pose_to_matrix normalises any non-zero quaternion; a request's pose is refused, naming it and the problem."""
    pose = matrix_to_pose(np.eye(4))
    pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = q
    with pytest.raises(ValueError, match=words) as err:
        checked_pose_to_matrix(pose, "place_pose")
    assert str(err.value).startswith("place_pose: ")
    pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = 0, 0, 0, 1.005  # within 1 %
    np.testing.assert_allclose(checked_pose_to_matrix(pose, "place_pose"), np.eye(4), atol=1e-12)

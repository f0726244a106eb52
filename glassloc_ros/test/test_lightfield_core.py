"""Core light-field camera model and on-disk format (no ROS)."""

import numpy as np
import pytest

from glassloc_ros.geometry import look_at
from glassloc_ros.lightfield import LightField, LightFieldCamera
from glassloc_ros.lightfield.lightfield import LightFieldFormatError


def small_camera() -> LightFieldCamera:
    return LightFieldCamera(width=24, height=20, fx=40.0, fy=40.0, cx=11.5, cy=9.5, grid=5)


def test_zero_disparity_at_focal_plane_and_linear_in_inverse_depth():
    cam = LightFieldCamera()
    rng = np.random.default_rng(1234)
    for depth in (0.3, cam.focal_plane_depth_m, 0.9):
        p = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), depth])
        centre = cam.project(p)
        dx, dy = cam.disparity_per_step(depth)
        for s, t in [(0, 0), (2, 5), (6, 6)]:
            uv = cam.project(p, s, t)
            expected = centre + np.array([(t - cam.centre) * dx, (s - cam.centre) * dy])
            np.testing.assert_allclose(uv, expected, atol=1e-9)
    assert cam.disparity_per_step(cam.focal_plane_depth_m)[0] == pytest.approx(0.0)
    assert cam.depth_from_disparity(cam.disparity_per_step(0.42)[0]) == pytest.approx(0.42)


def test_depth_resolution_is_the_first_order_depth_change_for_a_given_outer_view_shift():
    cam = LightFieldCamera()
    z = 0.5
    # First order: a tiny pixel error, so the linearisation is exact to well below 1 %.
    dz = cam.depth_resolution(z, pixel_error=1e-3)
    shift = cam.centre * (cam.disparity_per_step(z + dz / 2)[0] - cam.disparity_per_step(z - dz / 2)[0])
    assert shift == pytest.approx(1e-3, rel=1e-4)
    # Lytro-like: a 0.1 px error at 0.5 m is centimetres of depth.
    assert 0.02 < cam.depth_resolution(z) < 0.1


def test_pixel_rays_hit_the_pixel_they_start_from():
    cam = small_camera()
    origin, dirs = cam.pixel_rays(1, 3)
    points = origin + 0.7 * dirs  # depth 0.7 along the optical axis
    uv = cam.project(points, 1, 3)
    v, u = np.mgrid[0 : cam.height, 0 : cam.width]
    np.testing.assert_allclose(uv[..., 0], u, atol=1e-9)
    np.testing.assert_allclose(uv[..., 1], v, atol=1e-9)


def test_scaled_camera_keeps_the_default_field_of_view():
    assert LightFieldCamera.scaled(320) == LightFieldCamera()
    cam = LightFieldCamera.scaled(96, grid=5)
    assert (cam.width, cam.height, cam.grid) == (96, 96, 5)
    assert cam.fx == cam.fy == 440.0 * 96 / 320 and cam.cx == cam.cy == 47.5
    assert np.isclose(cam.width / cam.fx, LightFieldCamera().width / LightFieldCamera().fx)


def test_camera_rejects_bad_parameters():
    with pytest.raises(ValueError, match="odd"):
        LightFieldCamera(grid=4)
    with pytest.raises(ValueError, match="finite"):
        LightFieldCamera(cx=float("nan"))


def test_save_load_roundtrip_is_exact(tmp_path):
    cam = small_camera()
    rng = np.random.default_rng(1234)
    views = rng.random((5, 5, 20, 24, 3), dtype=np.float32)
    T = look_at([0.3, 0.1, 0.6], [0.0, 0.0, 0.0])
    lf = LightField(views=views, camera=cam, T_world_cam=T, stamp_ns=123456789, capture_id="cap-1", extra={"seed": 7})
    path = lf.save(tmp_path / "a.npz")
    assert not list(tmp_path.glob(".*tmp")), "no temporary file left behind"
    back = LightField.load(path)
    np.testing.assert_array_equal(back.views, views)
    np.testing.assert_array_equal(back.T_world_cam, T)
    assert back.camera == cam and back.stamp_ns == 123456789 and back.capture_id == "cap-1"
    assert back.extra == {"seed": 7}


def test_bad_light_fields_raise_typed_errors(tmp_path):
    cam = small_camera()
    with pytest.raises(LightFieldFormatError, match="shape"):
        LightField(views=np.zeros((5, 5, 20, 23, 3), np.float32), camera=cam)
    T = np.eye(4)
    T[0, 3] = np.nan
    with pytest.raises(LightFieldFormatError, match="NaN"):
        LightField(views=np.zeros((5, 5, 20, 24, 3), np.float32), camera=cam, T_world_cam=T)
    bad = tmp_path / "truncated.npz"
    LightField(views=np.zeros((5, 5, 20, 24, 3), np.float32), camera=cam).save(bad)
    bad.write_bytes(bad.read_bytes()[:100])
    with pytest.raises(LightFieldFormatError, match="cannot read"):
        LightField.load(bad)


def test_saved_files_get_ordinary_permissions(tmp_path):
    import os

    umask = os.umask(0)
    os.umask(umask)
    cam = small_camera()
    path = LightField(views=np.zeros((5, 5, 20, 24, 3), np.float32), camera=cam).save(tmp_path / "p.npz")
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask

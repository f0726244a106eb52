"""glassloc-render CLI on a tiny spec (files, readable PNGs), the pictures module and measure.estimate_shift."""

import cv2
import numpy as np
import pytest
from scipy import ndimage

from glassloc_ros.lightfield import LightField, LightFieldCamera
from glassloc_sim.render import GroundTruth, select_variant
from glassloc_sim.render.cli import main
from glassloc_sim.render.measure import estimate_shift
from glassloc_sim.render.pictures import depth_picture, epi, mosaic, to_srgb8, write_pictures
from glassloc_sim.scenes import LightingSpec, ObjectSpec, Pose, SceneSpec, TableSpec, TraySpec, save_scene

needs_llvm = pytest.mark.skipif(not select_variant().startswith("llvm"), reason="needs Mitsuba llvm variant")


def _tiny_spec() -> SceneSpec:
    spec = SceneSpec(
        "tiny", [ObjectSpec("short_cup", Pose((0.0, 0.0, 1e-4)), 1)],
        table=TableSpec(size_xy=(0.5, 0.5), texture="noise", texture_resolution=128),
        tray=TraySpec(enabled=False), lighting=LightingSpec(environment=0.8, area_light_radiance=4.0), seed=4,
    )  # fmt: skip
    spec.__post_init__()
    return spec


@needs_llvm
def test_cli_writes_light_fields_ground_truth_and_readable_pictures(tmp_path, capsys):
    spec_path = save_scene(_tiny_spec(), tmp_path / "tiny.yaml")
    out = tmp_path / "out"
    argv = [str(spec_path), "--out", str(out), "--size", "ci", "--grid", "3", "--spp", "1"]
    argv += [
        "--eye-target",
        "0",
        "-0.3",
        "0.3",
        "0",
        "0",
        "0.04",
        "--eye-target",
        "0.1",
        "-0.3",
        "0.3",
        "0",
        "0",
        "0.04",
    ]
    assert main(argv) == 0
    log = capsys.readouterr().out
    assert "view 9/9" in log and "viewpoint 2/2" in log and "integrator glass" in log
    for k in (0, 1):
        lf = LightField.load(out / f"tiny_v{k}.npz")
        gt = GroundTruth.load(out / f"tiny_v{k}.gt.npz")
        assert lf.views.shape == (3, 3, 128, 128, 3) and gt.depth.shape == (3, 3, 128, 128)
        assert lf.capture_id == f"tiny_v{k}" and lf.extra["spp"] == 1 and lf.extra["seed"] == 4 + 1000 * k
        assert gt.glass_mask.any() and (gt.object_id == -1).any()
        for pic, shape in [("centre", (128, 128, 3)), ("depth", (128, 128, 3)), ("glass", (128, 128))]:
            img = cv2.imread(str(out / f"tiny_v{k}_{pic}.png"), cv2.IMREAD_UNCHANGED)
            assert img is not None and img.shape == shape and img.dtype == np.uint8, pic
        assert cv2.imread(str(out / f"tiny_v{k}_mosaic.png")).shape == (3 * 129, 3 * 129, 3)
        assert cv2.imread(str(out / f"tiny_v{k}_epi.png")).shape == (3 * 12, 4 * 128, 3)
    # The two viewpoints differ; the glass PNG is the mask.
    v0, v1 = (LightField.load(out / f"tiny_v{k}.npz").views for k in (0, 1))
    assert not np.array_equal(v0, v1)
    g = cv2.imread(str(out / "tiny_v0_glass.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(g > 0, GroundTruth.load(out / "tiny_v0.gt.npz").glass_mask[1, 1])


def test_cli_rejects_a_bad_spec(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nobjects: [{name: teapot, id: 1}]\n")
    assert main([str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "glassloc-render:" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_srgb_and_depth_pictures():
    rgb = np.array([[[0.0, 0.5, 1.0], [2.0, -1.0, 0.25]]], np.float32)
    u8 = to_srgb8(rgb)
    assert u8.dtype == np.uint8 and u8.shape == (1, 2, 3)
    # BGR order, gamma 2.2, clipped.
    np.testing.assert_array_equal(u8[0, 0], [255, round(255 * 0.5 ** (1 / 2.2)), 0])
    np.testing.assert_array_equal(u8[0, 1], [round(255 * 0.25 ** (1 / 2.2)), 0, 255])
    d = np.tile(np.linspace(0.3, 0.9, 50), (10, 1))
    d[0, 0] = np.inf
    img = depth_picture(d)
    assert img.shape == (10, 50, 3) and np.all(img[0, 0] == 0) and img[5].std() > 0
    near, far = img[5, 2].astype(int), img[5, -3].astype(int)
    assert near[0] > near[2] and far[2] > far[0]  # turbo: near blue (B high), far red (R high), in BGR
    assert np.all(depth_picture(np.full((4, 4), np.inf)) == 0)


def test_mosaic_epi_and_write_pictures(tmp_path):
    rng = np.random.default_rng(1234)
    cam = LightFieldCamera(width=20, height=16, fx=30.0, fy=30.0, cx=9.5, cy=7.5, grid=3)
    base = ndimage.gaussian_filter(rng.random((16, 40)), 1.0)
    views = np.zeros((3, 3, 16, 20, 3), np.float32)
    for s in range(3):
        for t in range(3):
            views[s, t] = base[:, 10 + t * 2 : 30 + t * 2, None]  # 2 px shift per step along t
    m = mosaic(views)
    assert m.shape == (3 * 17, 3 * 21, 3)
    np.testing.assert_array_equal(m[17 : 17 + 16, 21 : 21 + 20], to_srgb8(views[1, 1]))
    assert mosaic(views, max_size=30).shape[1] == 30
    e = epi(views, row=8, zoom=1, stretch=2)
    assert e.shape == (3 * 2, 20, 3)
    # EPI row t is image row 8 of view (1, t): the 2 px/step parallax is there.
    np.testing.assert_array_equal(e[2 * 2], to_srgb8(views[1, 2, 8]))
    np.testing.assert_array_equal(e[2 * 2, :-4], to_srgb8(views[1, 0, 8, 4:]))
    lf = LightField(views=views, camera=cam, T_world_cam=np.eye(4))
    paths = write_pictures(lf, None, tmp_path, "x")
    assert sorted(p.name for p in paths) == ["x_centre.png", "x_epi.png", "x_mosaic.png"]
    assert all(cv2.imread(str(p)) is not None for p in paths)


@pytest.mark.parametrize("shift", [(0.37, -0.21), (-1.6, 0.8)])
def test_estimate_shift_recovers_a_known_subpixel_shift(shift):
    rng = np.random.default_rng(1234)
    ref = ndimage.gaussian_filter(rng.random((64, 64)), 2.0)
    dx, dy = shift
    img = ndimage.shift(ref, (dy, dx), order=3, mode="nearest")  # img(x + d) = ref(x)
    np.testing.assert_allclose(estimate_shift(ref, img), shift, atol=0.01)
    with pytest.raises(ValueError, match="equal"):
        estimate_shift(ref, img[:, :-1])

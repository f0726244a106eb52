"""Core tests of the Depth Likelihood Volume (GlassLoc eqs. 1-6) on exactly known Lambertian light fields."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from glassloc_ros.dlv import DLVConfig, DLVInputError, VolumeTooLargeError, WorkspaceGrid, build_dlv
from glassloc_ros.dlv.cost import normalise, ray_difference_volume
from glassloc_ros.dlv.fusion import ViewProjection, sample_along_rays
from glassloc_ros.dlv.grid import DepthHypotheses
from glassloc_ros.dlv.reference import reference_dlv
from glassloc_ros.dlv.shift import subpixel_shift
from glassloc_ros.dlv.suppression import high_likelihood_threshold, saturated_voxel_mask
from glassloc_ros.dlv.synthetic import (
    Box,
    LambertianScene,
    Plane,
    SolidTexture,
    look_at,
    mirrored_light_views,
    render_lambertian,
)
from glassloc_ros.lightfield import LightField, LightFieldCamera

# The default Lytro-like camera (7x7 views, fx 440 px, 0.3 mm baseline, focal plane 0.5 m), cropped to the central
# 64x64 pixels to keep the tests small: same optics, hence the same depth resolution.
CAM = LightFieldCamera(width=64, height=64, cx=31.5, cy=31.5)
EYES = ([0.02, 0.01, 0.5], [0.25, 0.05, 0.42])


def scene(kind: str) -> LambertianScene:
    tex = SolidTexture.random(np.random.default_rng(1234))
    boxes = [Box((-0.02, -0.02, 0.0), (0.02, 0.02, 0.04))] if kind == "box" else []
    return LambertianScene(tex, planes=[Plane((0, 0, 0), (0, 0, 1))], boxes=boxes)


def test_subpixel_shift_is_exact_for_a_band_limited_image():
    """I(x + dx, y + dy) of a periodic band-limited image is exact; the sign convention is the camera model's."""
    y, x = np.mgrid[0:48, 0:40].astype(np.float64)

    def img(dx, dy):
        return np.sin(2 * np.pi * ((x + dx) / 8.0 + (y + dy) / 12.0)) + 0.5 * np.cos(2 * np.pi * (x + dx) / 5.0)

    got = subpixel_shift(img(0, 0), 0.37, -0.21, pad=0)
    np.testing.assert_allclose(got, img(0.37, -0.21), atol=1e-5)
    # Non-periodic content: reflect padding keeps the error small away from the border.
    y, x = np.mgrid[0:64, 0:64].astype(np.float64)
    smooth = np.exp(-((x - 30.3) ** 2 + (y - 33.1) ** 2) / 60.0)
    shifted = np.exp(-((x + 0.3 - 30.3) ** 2 + (y - 0.2 - 33.1) ** 2) / 60.0)
    assert np.abs(subpixel_shift(smooth, 0.3, -0.2, pad=8) - shifted)[8:-8, 8:-8].max() < 1e-3


def test_hypotheses_and_grid_index_round_trip():
    for spacing in ("inverse", "linear"):
        h = DepthHypotheses(0.3, 0.7, 50, spacing)
        np.testing.assert_allclose(h.index(h.depths), np.arange(50), atol=1e-9)
        a, b, inv = h.index_coefficients()
        z = np.array([0.33, 0.5, 0.69])
        np.testing.assert_allclose(a + b * (1 / z if inv else z), h.index(z), rtol=1e-12)
    g = WorkspaceGrid.from_box([-0.3, -0.3, 0.0], [0.3, 0.3, 0.3], 0.002)
    assert g.shape == (300, 300, 150)
    p = g.index_to_world(np.array([[10.0, 20.5, 3.0]]))
    np.testing.assert_allclose(g.world_to_index(p), [[10.0, 20.5, 3.0]], atol=1e-9)


def test_normalisation_eq3():
    S = torch.tensor([[[1.0, 0.0]], [[3.0, 0.0]], [[2.0, 0.0]]])  # (K=3, H=1, W=2); second pixel has no cost
    F = normalise(S)
    np.testing.assert_allclose(F[:, 0, 0].numpy(), [2 / 6, 0.0, 1 / 6], rtol=1e-6)
    assert torch.all(F[:, 0, 1] == 0)


@pytest.mark.parametrize("ray_range", ["viewpoint", "workspace"])
def test_fast_path_matches_reference_implementation(ray_range):
    """Eqs. 1-3 done per point, per view, per depth with direct DFT sums agree with the fast path; with the
    workspace ray range, the reference normalises each ray over the fast path's ranges."""
    cam = LightFieldCamera(width=12, height=12, cx=5.5, cy=5.5, fx=40.0, fy=40.0, grid=3, baseline_m=3e-3)
    sc = LambertianScene(
        SolidTexture.random(np.random.default_rng(1234), wavelength_m=(0.04, 0.1)),
        planes=[Plane((0, 0, 0), (0, 0, 1))],
        boxes=[Box((-0.03, -0.03, 0.0), (0.03, 0.03, 0.05))],
    )
    lfs = [
        render_lambertian(sc, cam, look_at(eye, [0, 0, 0.02]), capture_id=f"v{i}")[0]
        for i, eye in enumerate(([0.02, 0.01, 0.5], [0.25, 0.0, 0.45]))
    ]
    grid = WorkspaceGrid.from_box([-0.05, -0.05, -0.01], [0.05, 0.05, 0.06], 0.025)
    # Float tolerance: shifts within 1e-7 (with so few depths every view is shifted exactly anyway).
    cfg = DLVConfig(num_depths=10, suppress_reflections=False, pad_px=3, shift_tolerance=1e-7, ray_range=ray_range)
    res = build_dlv(lfs, grid, cfg, keep_cost_volumes=True)
    ranges = [cv.ray_range for cv in res.cost_volumes] if ray_range == "workspace" else None
    if ranges is not None:  # the ranges do leave hypotheses out
        assert np.mean([np.clip(hi - lo, 0, None).mean() for lo, hi in ranges]) < 0.9 * cfg.num_depths
    ref = reference_dlv(lfs, res.hypotheses, grid.voxel_centres().reshape(-1, 3), pad=3, ray_ranges=ranges)
    assert np.count_nonzero(ref) > 10
    np.testing.assert_allclose(res.volume.reshape(-1), ref, rtol=1e-4, atol=1e-6)


@pytest.fixture(scope="module", params=["plane", "box"])
def rendered(request):
    sc = scene(request.param)
    out = [render_lambertian(sc, CAM, look_at(eye, [0, 0, 0]), capture_id=f"v{i}") for i, eye in enumerate(EYES)]
    return [lf for lf, _ in out], [d for _, d in out]


def test_depth_within_light_field_resolution_single_and_fused(rendered):
    lfs, depths = rendered
    resolution = CAM.depth_resolution(0.5)  # 0.1 px at the outermost view: about 6.3 cm
    assert 0.06 < resolution < 0.065
    textured = np.isfinite(depths[0])
    # Single viewpoint, on the cost volume itself: argmax of eq. 3 along every centre ray.
    hyp = DepthHypotheses(0.4, 0.6, 100)
    cv = ray_difference_volume(lfs[0], hyp, keep_squares=False)
    est = hyp.depths[cv.normalised().argmax(dim=0).numpy()]
    single = np.mean(np.abs(est - depths[0])[textured] < resolution)
    # Fused on the world grid (eq. 1): argmax along the centre rays of viewpoint 0.
    grid = WorkspaceGrid.from_box([-0.05, -0.05, -0.03], [0.05, 0.05, 0.07], 0.002)
    ray_depths = np.linspace(0.4, 0.6, 201)
    fractions = []
    for n in (1, 2):
        res = build_dlv(lfs[:n], grid, DLVConfig(suppress_reflections=False))
        s = sample_along_rays(res.volume, grid, CAM, lfs[0].T_world_cam, ray_depths)
        est = ray_depths[np.nanargmax(np.where(np.isnan(s), -1.0, s), axis=0)].reshape(CAM.height, CAM.width)
        fractions.append(np.mean(np.abs(est - depths[0])[textured] < resolution))
    assert single >= 0.9 and fractions[0] >= 0.9 and fractions[1] >= 0.9, (single, fractions)
    assert fractions[1] >= fractions[0] - 0.01  # a second viewpoint does not make it worse


def test_voxels_outside_every_frustum_are_zero():
    lf, _ = render_lambertian(scene("plane"), CAM, look_at(EYES[0], [0, 0, 0]))
    # A grid reaching far to the side: its +x part projects outside the 64 px image.
    grid = WorkspaceGrid.from_box([-0.02, -0.02, -0.01], [0.3, 0.02, 0.01], 0.004)
    res = build_dlv([lf], grid, DLVConfig(num_depths=20, suppress_reflections=False))
    assert res.seen.max() == 1 and res.seen.min() == 0
    assert np.all(res.volume[res.seen == 0] == 0)
    assert np.all(res.volume >= 0)


@pytest.mark.parametrize("ray_range", ["viewpoint", "workspace"])
def test_reflection_suppression_removes_highlight_voxels_keeps_surface(ray_range):
    lfs = mirrored_light_views(CAM, EYES)  # a light's mirror image behind the surface, moving with the viewpoint
    grid = WorkspaceGrid.from_box([-0.04, -0.04, -0.07], [0.04, 0.04, 0.03], 0.002)
    res = build_dlv(lfs, grid, DLVConfig(tau=1e-4, ray_range=ray_range))
    views = [ViewProjection(lf.camera, lf.T_world_cam, h) for lf, h in zip(lfs, res.hypotheses, strict=True)]
    at_highlight = saturated_voxel_mask(grid, views, [lf.centre_view for lf in lfs])
    dist = np.abs(grid.voxel_centres()[..., 2])
    high = 0.5 * res.volume_before_suppression.max()
    false_before = np.sum((res.volume_before_suppression >= high) & (dist >= 0.01) & at_highlight)
    false_after = np.sum((res.volume >= high) & (dist >= 0.01) & at_highlight)
    true_before = np.sum((res.volume_before_suppression >= high) & (dist < 0.004))
    true_after = np.sum((res.volume >= high) & (dist < 0.004))
    assert res.suppression.excluded_rays > 0
    assert false_after < 0.5 * false_before, (false_before, false_after)
    assert true_after >= 0.97 * true_before, (true_before, true_after)


def test_high_likelihood_reference_is_the_max_or_a_quantile_of_the_seen_voxels():
    volume = np.arange(12, dtype=np.float32).reshape(2, 2, 3)
    seen = np.ones(volume.shape, np.uint8)
    seen[1, 1, 2] = 0  # the max (11) is not seen
    assert high_likelihood_threshold(volume, seen, 0.5) == 5.5  # quantile 1: the max, seen or not (as before)
    assert high_likelihood_threshold(volume, seen, 0.5, 0.5) == 2.5  # median of the 11 seen values 0..10
    assert high_likelihood_threshold(volume, None, 1.0, 0.999) == 10.0
    with pytest.raises(DLVInputError, match="high_likelihood_quantile"):
        DLVConfig(high_likelihood_quantile=0.0).validate()
    # On the highlight scene a quantile reference admits more candidates, and suppression still works.
    lfs = mirrored_light_views(CAM, EYES)
    grid = WorkspaceGrid.from_box([-0.04, -0.04, -0.07], [0.04, 0.04, 0.03], 0.002)
    by_max = build_dlv(lfs, grid, DLVConfig(tau=1e-4))
    by_quantile = build_dlv(lfs, grid, DLVConfig(tau=1e-4, high_likelihood_quantile=0.999))
    assert by_quantile.suppression.candidates > by_max.suppression.candidates
    assert by_quantile.suppression.excluded_rays >= by_max.suppression.excluded_rays > 0


def test_no_suppression_without_saturation():
    lf, _ = render_lambertian(scene("plane"), CAM, look_at(EYES[0], [0, 0, 0]))
    assert lf.views.max() < 0.98
    grid = WorkspaceGrid.from_box([-0.02, -0.02, -0.02], [0.02, 0.02, 0.02], 0.004)
    res = build_dlv([lf], grid, DLVConfig(num_depths=20, tau=0.0))
    assert res.suppression.excluded_rays == 0
    np.testing.assert_array_equal(res.volume, res.volume_before_suppression)
    # Nothing excluded: the "before" volume is a read-only view of the result, not a second copy of the grid.
    assert np.shares_memory(res.volume, res.volume_before_suppression)
    assert not res.volume_before_suppression.flags.writeable


def test_bad_input_raises_typed_errors():
    lf, _ = render_lambertian(scene("plane"), LightFieldCamera(width=16, height=16, cx=7.5, cy=7.5, grid=3), np.eye(4))
    grid = WorkspaceGrid.from_box([-0.01, -0.01, 0.4], [0.01, 0.01, 0.6], 0.01)
    with pytest.raises(DLVInputError, match="zero viewpoints"):
        build_dlv([], grid)
    other = LightField(
        views=np.zeros((3, 3, 20, 16, 3), np.float32),
        camera=LightFieldCamera(width=16, height=20, cx=7.5, cy=9.5, grid=3),
    )
    with pytest.raises(DLVInputError, match="mismatched"):
        build_dlv([lf, other], grid)
    with pytest.raises(VolumeTooLargeError, match="budget"):
        build_dlv([lf], WorkspaceGrid.from_box([-1, -1, 0], [1, 1, 1], 0.001), DLVConfig(memory_budget_bytes=2**30))
    with pytest.raises(DLVInputError, match="num_depths"):
        build_dlv([lf], grid, DLVConfig(num_depths=1))
    with pytest.raises(DLVInputError, match="frames"):
        build_dlv([lf], WorkspaceGrid(np.eye(4), 0.01, (2, 2, 2), frame_id="base_link"))
    with pytest.raises(DLVInputError, match="behind"):
        build_dlv([lf], WorkspaceGrid.from_box([-0.01, -0.01, -0.6], [0.01, 0.01, -0.4], 0.01))
    with pytest.raises(DLVInputError):
        WorkspaceGrid.from_box([0, 0, 0], [0, 1, 1], 0.01)

"""Tests of the DLV's evaluation labels, pictures, crude integer-shift baseline and fusion option."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from glassloc_ros.dlv import DLVConfig, WorkspaceGrid, build_dlv
from glassloc_ros.dlv import evaluation as ev
from glassloc_ros.dlv.builder import hypotheses_for
from glassloc_ros.dlv.cost import ray_difference_volume
from glassloc_ros.dlv.errors import DLVInputError
from glassloc_ros.dlv.evaluation import ArgmaxLanding, depth_errors, landing_classes, roc_auc, voxel_labels
from glassloc_ros.dlv.grid import DepthHypotheses
from glassloc_ros.dlv.pictures import height_slice_indices, height_slices, projections, vertical_slice
from glassloc_ros.dlv.synthetic import LambertianScene, Plane, SolidTexture, look_at, render_lambertian
from glassloc_ros.lightfield import LightField, LightFieldCamera


def cube_mesh(lo, hi):
    """Closed axis-aligned box as 8 vertices and 12 outward triangles."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    v = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    f = np.array(
        [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
         [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
    )  # fmt: skip
    return (1, "cube", v, f)


def test_roc_auc_counts_ties_half():
    assert roc_auc(np.array([2.0, 3.0]), np.array([1.0, 2.0])) == pytest.approx(0.875)
    assert roc_auc(np.array([1.0]), np.array([0.0])) == 1.0
    assert np.isnan(roc_auc(np.array([]), np.array([1.0])))


def test_voxel_labels_follow_the_issue_definition():
    grid = WorkspaceGrid.from_box([-0.1, -0.1, -0.02], [0.1, 0.1, 0.14], 0.004)
    glass = cube_mesh([-0.03, -0.03, 0.0], [0.03, 0.03, 0.06])  # a closed glass block on the table
    tray = ((0.05, 0.05, 0.0), (0.1, 0.1, 0.03))
    seen = np.ones(grid.shape, np.uint8)
    seen[:, :, -3:] = 0  # the top layers are seen by nobody
    lab = voxel_labels(grid, seen, [glass], opaque_boxes=[tray])
    p = grid.voxel_centres()
    # distance to the block surface (outside or inside) and to the other surfaces, analytically
    q = np.abs(p - [0.0, 0.0, 0.03]) - [0.03, 0.03, 0.03]
    outside = np.linalg.norm(np.maximum(q, 0), axis=-1)
    inside_block = np.all(q < 0, axis=-1)
    d_glass = np.where(inside_block, -q.max(axis=-1), outside)
    d_tray = np.linalg.norm(np.maximum(np.maximum(np.array(tray[0]) - p, p - np.array(tray[1])), 0), axis=-1)
    ok = seen > 0
    # sampled surface points are ~1 mm apart: compare away from the thresholds
    firm = np.abs(d_glass - 0.01) > 0.002
    np.testing.assert_array_equal(lab.positive[firm], (ok & (d_glass <= 0.01))[firm])
    assert not np.any(lab.negative & inside_block)  # inside the hull is never free space
    assert not np.any(lab.negative & (p[..., 2] < 0.02))  # table and below-table space excluded
    assert not np.any(lab.negative & (d_tray < 0.02))
    assert not np.any((lab.negative | lab.positive) & ~ok)
    firm = (np.abs(d_glass - 0.02) > 0.002) & (np.abs(p[..., 2] - 0.02) > 1e-9)
    expect = ok & (d_glass >= 0.02) & ~inside_block & (p[..., 2] >= 0.02) & (d_tray >= 0.02)
    np.testing.assert_array_equal(lab.negative[firm], expect[firm])
    assert lab.negative.sum() > 100 and lab.positive.sum() > 100


def test_argmax_landing_classifies_points_near_glass_opaque_both_and_free_space():
    # A camera 0.5 m above the table looking straight down (optical z = world -z) at a 6 cm glass block whose
    # top is at z = 0.06 and a tray beside it; each masked pixel gets a depth that puts its ray point at a height.
    cam = LightFieldCamera(width=9, height=9, cx=4.0, cy=4.0, fx=200.0, fy=200.0)
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = 0.5
    glass = cube_mesh([-0.05, -0.05, 0.0], [0.05, 0.05, 0.06])
    tray = ((0.3, 0.3, 0.0), (0.4, 0.4, 0.03))  # far outside the view: must not count
    mask = np.zeros((9, 9), bool)
    mask[2:7, 2:7] = True  # 25 rays, all over the block's top face (|x|, |y| <= 0.005 m at z ~ 0.5)
    heights = np.full((9, 9), 0.06)  # on the top face: glass
    heights[2, 2:7] = 0.003  # 3 mm above the table inside the block: near its bottom face and the table (both)
    heights[3, 2:7] = 0.15  # 9 cm above the block: free space
    heights[4, 2:4] = -0.0  # exactly on the table under the block: both
    depth = 0.5 - heights  # the optical axis is vertical, so depth = camera height - point height
    r = ArgmaxLanding.from_classes(*landing_classes(depth, cam, T, mask, [glass], opaque_boxes=[tray]))
    assert r.rays == 25
    assert r.both == pytest.approx(7 / 25)  # row 2 (5) + the two table points of row 4
    assert r.elsewhere == pytest.approx(5 / 25)
    assert r.glass == pytest.approx(13 / 25)
    assert r.opaque == 0.0
    assert r.nearer_opaque == pytest.approx(7 / 25)  # the table points: 0-3 mm from the table, 3 mm+ from the glass
    classes, nearer = landing_classes(depth, cam, T, mask, [glass], opaque_boxes=[tray])
    assert (classes[~mask] == ev.LANDING_OFF_MASK).all() and not nearer[~mask].any()
    assert (classes[2, 2:7] == ev.LANDING_BOTH).all() and (classes[3, 2:7] == ev.LANDING_ELSEWHERE).all()
    assert (classes[4, 2:4] == ev.LANDING_BOTH).all() and (classes[4:7, 4:7] == ev.LANDING_GLASS).all()
    # Without the block every point near the table is opaque-only and the others are elsewhere.
    r0 = ArgmaxLanding.from_classes(*landing_classes(depth, cam, T, mask, [], opaque_boxes=[tray]))
    assert (r0.opaque, r0.glass, r0.both) == (pytest.approx(7 / 25), 0.0, 0.0)
    assert r0.nearer_opaque == 1.0
    # NaN estimates (rays that left the grid) are not counted.
    depth[2:4, :] = np.nan
    assert ArgmaxLanding.from_classes(*landing_classes(depth, cam, T, mask, [glass])).rays == 15
    assert ArgmaxLanding.from_classes(*landing_classes(depth, cam, T, ~np.ones_like(mask), [glass])).rays == 0


def test_cost_aggregation_is_a_box_mean_per_depth_slice():
    from scipy.ndimage import uniform_filter

    from glassloc_ros.dlv.cost import aggregate

    S = torch.rand(6, 17, 23, generator=torch.Generator().manual_seed(1234))
    assert aggregate(S, 1) is S
    want = uniform_filter(S.numpy(), size=(1, 5, 5), mode="nearest")
    np.testing.assert_allclose(aggregate(S, 5).numpy(), want, atol=1e-6)  # OpenCV path (CPU float32)
    np.testing.assert_allclose(aggregate(S.double(), 5).numpy(), want, atol=1e-6)  # torch path (other tensors)
    with pytest.raises(ValueError, match="odd"):
        aggregate(S, 4)
    with pytest.raises(DLVInputError, match="cost_window_px"):
        DLVConfig(cost_window_px=0).validate()


def test_cost_aggregation_recovers_depth_on_a_noisy_plane():
    """With render-like noise on the sub-apertures, a 5 x 5 cost window keeps the plane within the resolution."""
    cam = LightFieldCamera(width=64, height=64, cx=31.5, cy=31.5)
    sc = LambertianScene(SolidTexture.random(np.random.default_rng(1234)), planes=[Plane((0, 0, 0), (0, 0, 1))])
    lf, depth = render_lambertian(sc, cam, look_at([0.02, 0.01, 0.5], [0, 0, 0]), capture_id="noisy")
    noise = np.random.default_rng(1234).normal(0.0, 0.02, lf.views.shape).astype(np.float32)
    lf.views = np.clip(lf.views + noise, 0.0, 1.0)
    hyp = DepthHypotheses(0.4, 0.6, 100)
    cv = ray_difference_volume(lf, hyp, keep_squares=False)
    within = {}
    for window in (1, 5):
        est = hyp.depths[cv.normalised("ray_distribution", window).argmax(dim=0).numpy()]
        within[window] = float(np.mean(np.abs(est - depth) < cam.depth_resolution(0.5)))
    assert within[5] >= 0.95 and within[5] > within[1] + 0.05, within


def test_depth_errors():
    gt = np.array([[0.5, 0.5], [0.4, np.inf]])
    est = np.array([[0.5, 0.52], [0.5, 0.4]])
    e = depth_errors(est, gt, np.ones_like(gt, bool))
    assert e["pixels"] == 3
    assert e["mae_m"] == pytest.approx((0.0 + 0.02 + 0.1) / 3)
    assert e["delta_1_05"] == pytest.approx(2 / 3)


def test_pictures_orientation_and_heights():
    grid = WorkspaceGrid.from_box([0.0, 0.0, 0.0], [0.1, 0.08, 0.06], 0.01)  # 10 x 8 x 6
    vol = np.zeros(grid.shape, np.float32)
    vol[2, 1, 3] = 2.0  # x = 0.025, y = 0.015, z = 0.035
    vol[9, 7, 0] = 1.0
    (sl,) = height_slices(vol, grid, [0.035])
    assert sl.shape == (8, 10) and sl[8 - 1 - 1, 2] == 255 and sl.sum() == 255  # rows = y from the top
    assert height_slice_indices(grid, [0.005, 0.055]) == [0, 5]
    with pytest.raises(ValueError, match="outside"):
        height_slices(vol, grid, [0.2])
    mips = projections(vol)
    assert mips["mip_xy"].shape == (8, 10) and mips["mip_xy"][0, 9] == 128
    assert mips["mip_xz"].shape == (6, 10) and mips["mip_xz"][6 - 1 - 3, 2] == 255
    assert vertical_slice(vol, 1, 2.0)[6 - 1 - 3, 2] == 255


def test_integer_shift_baseline_matches_hand_computed_sweep():
    """With a baseline giving exactly 1 px per view step at a depth, the integer sweep is a plain slice diff."""
    cam = LightFieldCamera(width=24, height=20, cx=11.5, cy=9.5, fx=60.0, fy=60.0, grid=3, baseline_m=2e-3)
    sc = LambertianScene(SolidTexture.random(np.random.default_rng(1234)), planes=[Plane((0, 0, 0), (0, 0, 1))])
    lf, _ = render_lambertian(sc, cam, look_at([0.01, 0.0, 0.3], [0, 0, 0]))
    # fx b (1/Zf - 1/Z) = -1 px per step
    z = 1.0 / (1.0 / cam.focal_plane_depth_m + 1.0 / (cam.fx * cam.baseline_m))
    hyp = DepthHypotheses(z, z * 1.5, 2, "linear")
    cv = ray_difference_volume(lf, hyp, gradient_weight=0.5, pad=4, integer_shifts=True, keep_squares=False)
    v = np.pad(lf.views, ((0, 0), (0, 0), (4, 4), (4, 4), (0, 0)), mode="reflect")
    c0 = v[1, 1]
    expect = np.zeros((cam.height, cam.width))
    for s in range(3):
        for t in range(3):
            if s == t == 1:
                continue
            sh = v[s, t, 4 - (s - 1) - 1 : 4 - (s - 1) + cam.height + 1, 4 - (t - 1) - 1 : 4 - (t - 1) + cam.width + 1]
            d = sh - c0[3 : 3 + cam.height + 2, 3 : 3 + cam.width + 2]
            g = d.mean(axis=-1)
            colour = np.abs(d[1:-1, 1:-1]).mean(axis=-1)
            grad = 0.5 * (np.abs(g[1:-1, 2:] - g[1:-1, :-2]) + np.abs(g[2:, 1:-1] - g[:-2, 1:-1]))
            expect += 0.5 * colour + 0.5 * 0.5 * grad
    np.testing.assert_allclose(cv.S[0].numpy(), expect, rtol=1e-5, atol=1e-6)


def test_mean_fusion_is_the_sum_over_seeing_viewpoints():
    cam = LightFieldCamera(width=32, height=32, cx=15.5, cy=15.5, grid=3)
    sc = LambertianScene(SolidTexture.random(np.random.default_rng(1234)), planes=[Plane((0, 0, 0), (0, 0, 1))])
    lfs = [render_lambertian(sc, cam, look_at(e, [0, 0, 0]))[0] for e in ([0.0, 0.01, 0.5], [0.08, 0.0, 0.45])]
    grid = WorkspaceGrid.from_box([-0.04, -0.04, -0.03], [0.06, 0.04, 0.03], 0.004)
    total = build_dlv(lfs, grid, DLVConfig(num_depths=12, suppress_reflections=False))
    mean = build_dlv(lfs, grid, DLVConfig(num_depths=12, suppress_reflections=False, fusion="mean"))
    assert set(np.unique(total.seen)) == {0, 1, 2}
    np.testing.assert_allclose(mean.volume * np.maximum(mean.seen, 1), total.volume, rtol=1e-5, atol=1e-7)


def test_ray_distribution_normalisation_sums_to_one_and_keeps_the_argmax():
    import torch

    from glassloc_ros.dlv.cost import normalise

    S = torch.tensor([[[1.0, 2.0]], [[3.0, 2.0]], [[2.0, 2.0]]])  # second ray: constant cost
    eq3 = normalise(S)
    dist = normalise(S, "ray_distribution")
    np.testing.assert_allclose(dist[:, 0, 0].numpy(), [2 / 3, 0.0, 1 / 3], rtol=1e-6)
    assert torch.all(dist[:, 0, 1] == 0) and torch.all(eq3[:, 0, 1] == 0)
    assert int(eq3[:, 0, 0].argmax()) == int(dist[:, 0, 0].argmax())
    with pytest.raises(ValueError, match="normalisation"):
        normalise(S, "softmax")


def test_refusing_cost_volumes_reproduces_the_build_and_subsets():
    from glassloc_ros.dlv import fuse_cost_volumes

    cam = LightFieldCamera(width=32, height=32, cx=15.5, cy=15.5, grid=3)
    sc = LambertianScene(SolidTexture.random(np.random.default_rng(1234)), planes=[Plane((0, 0, 0), (0, 0, 1))])
    lfs = [render_lambertian(sc, cam, look_at(e, [0, 0, 0]))[0] for e in ([0.0, 0.01, 0.5], [0.08, 0.0, 0.45])]
    grid = WorkspaceGrid.from_box([-0.04, -0.04, -0.03], [0.06, 0.04, 0.03], 0.004)
    cfg = DLVConfig(num_depths=12)
    res = build_dlv(lfs, grid, cfg, keep_cost_volumes=True)
    again = fuse_cost_volumes(res.cost_volumes, lfs, grid, cfg)
    np.testing.assert_array_equal(again.volume, res.volume)
    one = fuse_cost_volumes(res.cost_volumes[:1], lfs[:1], grid, cfg)
    np.testing.assert_array_equal(one.volume, build_dlv(lfs[:1], grid, cfg).volume)
    with pytest.raises(ValueError, match="one cost volume per light field"):
        fuse_cost_volumes(res.cost_volumes, lfs[:1], grid, cfg)


def test_automatic_depth_range_is_the_workspace_inside_the_view():
    """The hypotheses span exactly the depths of the voxel centres the viewpoint sees (not the box corners')."""
    cam = LightFieldCamera(width=40, height=30, cx=19.5, cy=14.5, fx=40.0, fy=40.0, grid=3)
    grid = WorkspaceGrid.from_box([-0.3, -0.3, -0.02], [0.3, 0.3, 0.28], 0.01)
    lf = LightField(views=np.zeros((3, 3, 30, 40, 3), np.float32), camera=cam, T_world_cam=look_at(
        [-0.15, 0.08, 0.46], [0.0, 0.0, 0.03]))  # fmt: skip
    hyp = hypotheses_for(lf, grid, DLVConfig())
    T_cw = np.linalg.inv(lf.T_world_cam)
    pc = grid.voxel_centres().reshape(-1, 3) @ T_cw[:3, :3].T + T_cw[:3, 3]
    Z = pc[:, 2]
    front = Z > 0.05
    u = cam.fx * pc[:, 0] / np.where(front, Z, 1) + cam.cx
    v = cam.fy * pc[:, 1] / np.where(front, Z, 1) + cam.cy
    seen = front & (u >= 0) & (u <= cam.width - 1) & (v >= 0) & (v <= cam.height - 1)
    # The LP bounds the continuous hull, the voxel centres sample it: within one voxel diagonal.
    assert Z[seen].min() - 0.0174 <= hyp.z_min <= Z[seen].min() + 1e-9
    assert Z[seen].max() - 1e-9 <= hyp.z_max <= Z[seen].max() + 0.0174
    corners_z = grid.corners() @ T_cw[:3, :3].T[:, 2] + T_cw[2, 3]
    assert hyp.z_min > corners_z.min() + 0.05  # the nearest corner is out of view: the range is tighter
    # A workspace beside the view (in front of the camera, outside the frustum) is refused clearly.
    beside = WorkspaceGrid.from_box([2.0, 2.0, -0.02], [2.2, 2.2, 0.1], 0.01)
    with pytest.raises(DLVInputError, match="outside the view"):
        hypotheses_for(lf, beside, DLVConfig())
    with pytest.raises(DLVInputError, match="shift_method"):
        DLVConfig(shift_method="fast").validate()
    with pytest.raises(DLVInputError, match="kernel"):
        DLVConfig(kernel="cuda").validate()

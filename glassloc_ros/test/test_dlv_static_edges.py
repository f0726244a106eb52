"""The fixed scene's outlines in a view (glassloc_ros.dlv.static_edges) and the cue's masked back-projection."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from glassloc_ros.dlv import DLVConfig, WorkspaceGrid, build_dlv, fuse_cost_volumes
from glassloc_ros.dlv.cue import backproject
from glassloc_ros.dlv.errors import DLVInputError
from glassloc_ros.dlv.fusion import ViewProjection, project_points
from glassloc_ros.dlv.grid import DepthHypotheses
from glassloc_ros.dlv.static_edges import face_labels, static_edge_mask
from glassloc_ros.dlv.synthetic import look_at
from glassloc_ros.lightfield import LightFieldCamera

CAM = LightFieldCamera(width=64, height=64, fx=64.0, fy=64.0, cx=31.5, cy=31.5, grid=3)


def _box(size, centre, yaw=0.0):
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = centre
    return np.asarray(size, dtype=np.float64), T


def test_face_labels_and_outline_of_a_box_seen_from_above():
    """A camera 1 m above a 0.4 m square plate looking straight down sees its top face over the square the
    pinhole model gives (u, v in 31.5 +- 64 * 0.2 / (1 - 0.01)), nothing around it; the outline is the
    square's border, ``radius_px`` wide on each side."""
    T_wc = look_at([0.0, 0.0, 1.0], [0.0, 0.0, 0.0])
    plate = _box((0.4, 0.4, 0.02), (0.0, 0.0, 0.0))
    labels = face_labels(CAM, T_wc, [plate])
    half = 64.0 * 0.2 / 0.99
    v, u = np.mgrid[0:64, 0:64]
    inside = (np.abs(u - 31.5) < half - 0.5) & (np.abs(v - 31.5) < half - 0.5)
    outside = (np.abs(u - 31.5) > half + 0.5) | (np.abs(v - 31.5) > half + 0.5)
    top = labels[32, 32]
    assert top == 2 * 2 + 1  # box 0, the z axis, entered going down (the +z face)
    assert np.all(labels[inside] == top) and np.all(labels[outside] == -1)
    mask = static_edge_mask(CAM, T_wc, [plate], 2)
    d_edge = np.abs(np.maximum(np.abs(u - 31.5), np.abs(v - 31.5)) - half)  # square-window distance to the outline
    assert np.all(mask[d_edge < 1.5]) and not np.any(mask[d_edge > 3.5])
    assert not static_edge_mask(CAM, T_wc, [plate], 0).any()
    assert not static_edge_mask(CAM, T_wc, [], 2).any()


def test_a_nearer_box_occludes_and_turned_boxes_are_traced_in_their_frame():
    T_wc = look_at([0.0, 0.0, 1.0], [0.0, 0.0, 0.0])
    table = _box((1.0, 1.0, 0.03), (0.0, 0.0, -0.015))
    block = _box((0.1, 0.1, 0.1), (0.0, 0.0, 0.05), yaw=np.pi / 4)
    labels = face_labels(CAM, T_wc, [table, block])
    assert labels[32, 32] == 6 + 2 * 2 + 1  # the block's top, in front of the table
    assert labels[5, 5] == 2 * 2 + 1  # the table around it
    # Turned 45 degrees, the block's top reaches 0.05 * sqrt(2) m along the image axes' diagonals' normals:
    # at 0.9 m, 64 * 0.0707 / 0.9 = 5.0 px right of the centre on the centre row, not 0.05 -> 3.6 px.
    row = labels[32]
    assert row[31 + 4] == labels[32, 32] and row[31 + 6] != labels[32, 32]


def _views():
    hyp = DepthHypotheses(0.3, 0.7, 4, "linear")
    eyes = ([0.0, 0.01, 0.5], [0.08, 0.0, 0.45])
    return [ViewProjection(CAM, look_at(e, [0, 0, 0]), hyp) for e in eyes]


def test_masked_pixels_leave_their_voxels_to_the_other_view():
    views = _views()
    grid = WorkspaceGrid.from_box([-0.1, -0.1, -0.05], [0.1, 0.1, 0.05], 0.01)
    maps = [np.full((64, 64), 0.2, np.float32), np.full((64, 64), 0.8, np.float32)]
    base, seen0 = backproject(maps, views, grid)
    same, seen1 = backproject(maps, views, grid, masks=[np.zeros((64, 64), bool), None])
    np.testing.assert_array_equal(same, base)
    np.testing.assert_array_equal(seen1, seen0)
    mask = np.zeros((64, 64), bool)
    mask[:, :32] = True  # the left half of view 0
    vol, seen = backproject(maps, views, grid, masks=[mask, None])
    pts = torch.as_tensor(grid.voxel_centres().reshape(-1, 3), dtype=torch.float32)
    u0, _, _, valid0 = project_points(views[0], pts)
    _, _, _, valid1 = project_points(views[1], pts)
    u0, valid0, valid1 = u0.numpy(), valid0.numpy(), valid1.numpy()
    left, right = valid0 & (u0 < 30.5), valid0 & (u0 > 32.5)  # clear of the mask's edge, where the weight decides
    s, v = seen.reshape(-1), vol.reshape(-1)
    assert left.sum() > 20 and right.sum() > 20
    np.testing.assert_array_equal(s[left], valid1[left].astype(np.uint8))  # view 0 no longer counts there
    np.testing.assert_allclose(v[left & valid1], 0.8, atol=1e-6)  # view 1's value alone
    assert np.all(v[left & ~valid1] == 0.0)
    np.testing.assert_array_equal(s[right], seen0.reshape(-1)[right])
    np.testing.assert_allclose(v[right & valid1], 0.5, atol=1e-6)  # both views, as without the mask
    with pytest.raises(ValueError, match="mask"):
        backproject(maps, views, grid, masks=[mask])


def test_the_build_option_needs_the_fixed_scene_and_masks_its_outlines():
    from glassloc_ros.dlv.synthetic import LambertianScene, Plane, SolidTexture, render_lambertian

    sc = LambertianScene(SolidTexture.random(np.random.default_rng(3)), planes=[Plane((0, 0, 0), (0, 0, 1))])
    cam = LightFieldCamera(width=32, height=32, fx=40.0, fy=40.0, cx=15.5, cy=15.5, grid=3)
    lfs = [render_lambertian(sc, cam, look_at(e, [0, 0, 0]))[0] for e in ([0.0, 0.01, 0.5], [0.08, 0.0, 0.45])]
    grid = WorkspaceGrid.from_box([-0.06, -0.06, -0.001], [0.06, 0.06, 0.03], 0.003)
    cfg = DLVConfig(num_depths=8, fusion="nofit", cue_static_edge_px=1)
    with pytest.raises(DLVInputError, match="static_boxes"):
        build_dlv(lfs, grid, cfg)
    for bad in (-1, 1.0, True):
        with pytest.raises(DLVInputError, match="cue_static_edge_px"):
            DLVConfig(fusion="nofit", cue_static_edge_px=bad).validate()
    plate = _box((0.04, 0.04, 0.02), (0.0, 0.0, 0.01))  # a fixed block in the middle of the plane
    res = build_dlv(lfs, grid, DLVConfig(num_depths=8, fusion="nofit"), keep_cost_volumes=True)
    off = fuse_cost_volumes(res.cost_volumes, lfs, grid, DLVConfig(num_depths=8, fusion="nofit"), static_boxes=[plate])
    np.testing.assert_array_equal(off.volume, res.volume)  # the option off: the boxes are not read
    on = fuse_cost_volumes(res.cost_volumes, lfs, grid, cfg, static_boxes=[plate])
    assert np.all(on.seen <= res.seen) and (on.seen < res.seen).sum() > 0
    rim = on.seen < res.seen  # voxels some view now leaves out: those that project onto the block's outline
    masks = [static_edge_mask(lf.camera, lf.T_world_cam, [plate], 1) for lf in lfs]
    pts = torch.as_tensor(grid.voxel_centres().reshape(-1, 3), dtype=torch.float32)
    near = np.zeros(len(pts), bool)
    for lf, h, m in zip(lfs, res.hypotheses, masks, strict=True):
        u, v, _, valid = project_points(ViewProjection(lf.camera, lf.T_world_cam, h), pts)
        ui = np.clip(np.round(u.numpy()).astype(int), 0, 31)
        vi = np.clip(np.round(v.numpy()).astype(int), 0, 31)
        grown = m | np.roll(m, 1, 0) | np.roll(m, -1, 0) | np.roll(m, 1, 1) | np.roll(m, -1, 1)
        near |= valid.numpy() & grown[vi, ui]
    assert np.all(near[rim.reshape(-1)])

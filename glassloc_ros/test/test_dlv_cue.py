"""Tests of the "no depth fits" cue (glassloc_ros.dlv.cue) and its build option ``fusion: nofit``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from glassloc_ros.dlv import DLVConfig, WorkspaceGrid, build_dlv, fuse_cost_volumes
from glassloc_ros.dlv.cost import CostVolume
from glassloc_ros.dlv.cue import backproject, cue_volume, nofit_map, rank_normalise
from glassloc_ros.dlv.errors import DLVInputError
from glassloc_ros.dlv.evaluation import roc_auc
from glassloc_ros.dlv.fusion import ViewProjection, project_points
from glassloc_ros.dlv.grid import DepthHypotheses
from glassloc_ros.dlv.synthetic import LambertianScene, Plane, SolidTexture, look_at, render_lambertian
from glassloc_ros.grasp.classifier import check_dlv_options
from glassloc_ros.lightfield import LightFieldCamera

CAM = LightFieldCamera(width=32, height=32, cx=15.5, cy=15.5, grid=3)
EYES = ([0.0, 0.01, 0.5], [0.08, 0.0, 0.45])


def test_nofit_map_is_the_smallest_cost_over_each_pixels_own_hypotheses():
    rng = np.random.default_rng(0)
    S = torch.as_tensor(rng.random((5, 2, 3)), dtype=torch.float32)
    cv = CostVolume(DepthHypotheses(0.3, 0.6, 5), S, None, 8)
    np.testing.assert_array_equal(nofit_map(cv), S.min(dim=0).values.numpy())
    lo = np.array([[0, 1, 2], [3, 0, 4]])
    hi = np.array([[5, 3, 4], [3, 2, 5]])  # pixel (1, 0) has an empty range
    ranged = dataclasses.replace(cv, ray_range=(lo, hi))
    got = nofit_map(ranged)
    for r in range(2):
        for c in range(3):
            if lo[r, c] < hi[r, c]:
                assert got[r, c] == pytest.approx(float(S[lo[r, c] : hi[r, c], r, c].min()))
    assert np.isnan(got[1, 0])


def test_rank_normalise_keeps_the_order_in_zero_one_and_puts_missing_values_at_zero():
    v = np.array([[3.0, 1.0, np.nan], [2.0, 2.0, 10.0]])
    r = rank_normalise(v)
    assert r[0, 2] == 0.0
    ok = np.isfinite(v)
    assert np.all((r[ok] > 0) & (r[ok] < 1))
    assert r[0, 1] < r[1, 0] == r[1, 1] < r[0, 0] < r[1, 2]  # ties share their rank
    np.testing.assert_allclose(np.sort(r[ok]), [0.1, 0.4, 0.4, 0.7, 0.9])


def test_backproject_samples_each_seeing_viewpoint_and_averages():
    hyp = DepthHypotheses(0.3, 0.7, 4, "linear")
    views = [ViewProjection(CAM, look_at(e, [0, 0, 0]), hyp) for e in EYES]
    grid = WorkspaceGrid.from_box([-0.1, -0.1, -0.05], [0.1, 0.1, 0.05], 0.01)
    # Maps linear in (u, v): a bilinear read returns the linear function at the projected point exactly.
    vv, uu = np.mgrid[0 : CAM.height, 0 : CAM.width].astype(np.float32)
    maps = [uu / 31.0, vv / 62.0 + 0.25]
    vol, seen = backproject(maps, views, grid, kernel="torch")
    vol_nb, _ = backproject(maps, views, grid, kernel="auto")
    np.testing.assert_allclose(vol_nb, vol, atol=1e-5)
    pts = torch.as_tensor(grid.voxel_centres().reshape(-1, 3), dtype=torch.float32)
    want, count = np.zeros(len(pts)), np.zeros(len(pts))
    for (u_map, v_map), view in zip(((1 / 31.0, 0.0), (0.0, 1 / 62.0)), views, strict=True):
        u, v, _, valid = project_points(view, pts)
        value = u.numpy() * u_map + v.numpy() * v_map + (0.25 if v_map else 0.0)
        want += np.where(valid.numpy(), value, 0.0)
        count += valid.numpy()
    assert set(np.unique(count)) == {0, 1, 2}  # the grid reaches outside both frusta
    np.testing.assert_array_equal(seen.reshape(-1), count)
    np.testing.assert_allclose(vol.reshape(-1), want / np.maximum(count, 1), atol=1e-5)
    with pytest.raises(ValueError, match="shape"):
        backproject([maps[0][:-1]], views[:1], grid)


def _plane_views(glass_patch: bool):
    """Two light fields of a textured plane; with ``glass_patch`` a disc of every sub-aperture view shows the
    texture displaced by a different random offset per view (rays bent differently: no depth fits them)."""
    sc = LambertianScene(SolidTexture.random(np.random.default_rng(1234)), planes=[Plane((0, 0, 0), (0, 0, 1))])
    rng = np.random.default_rng(7)
    lfs = []
    for e in EYES:
        lf = render_lambertian(sc, CAM, look_at(e, [0, 0, 0]))[0]
        if glass_patch:
            views = lf.views.copy()
            rr, cc = np.mgrid[0 : CAM.height, 0 : CAM.width]
            disc = (rr - 15.5) ** 2 + (cc - 15.5) ** 2 < 6.0**2
            for s in range(CAM.grid):
                for t in range(CAM.grid):
                    dy, dx = rng.integers(-3, 4, size=2)
                    views[s, t][disc] = np.roll(lf.views[s, t], (dy, dx), axis=(0, 1))[disc]
            lf = dataclasses.replace(lf, views=views)
        lfs.append(lf)
    return lfs


def test_nofit_build_marks_where_no_depth_fits():
    """The cue is high on the voxels of the plane inside the bent-ray disc, low on the rest of the plane; the
    build option equals the core function on the same ray differences and is one float volume in [0, 1)."""
    lfs = _plane_views(glass_patch=True)
    grid = WorkspaceGrid.from_box([-0.06, -0.06, -0.001], [0.06, 0.06, 0.001], 0.002)
    cfg = DLVConfig(num_depths=12, fusion="nofit")
    res = build_dlv(lfs, grid, cfg, keep_cost_volumes=True)
    assert not res.reflection_suppressed and res.suppression is None
    assert res.volume.dtype == np.float32 and res.volume.shape == grid.shape
    assert res.volume.min() >= 0.0 and res.volume.max() < 1.0
    views = [ViewProjection(lf.camera, lf.T_world_cam, h) for lf, h in zip(lfs, res.hypotheses, strict=True)]
    direct, seen = cue_volume(res.cost_volumes, views, grid)
    np.testing.assert_array_equal(res.volume, direct)
    np.testing.assert_array_equal(res.seen, seen)
    # Voxels of the plane (the z = 0 layer) whose centre-view pixel in viewpoint 0 is inside the disc vs outside.
    pts = torch.as_tensor(grid.voxel_centres().reshape(-1, 3), dtype=torch.float32)
    u, v, _, valid = project_points(views[0], pts)
    r2 = (u.numpy() - 15.5) ** 2 + (v.numpy() - 15.5) ** 2
    on_plane = np.abs(pts[:, 2].numpy()) < 1e-6
    both = (res.seen.reshape(-1) == 2) & valid.numpy() & on_plane
    inside, outside = both & (r2 < 4.0**2), both & (r2 > 9.0**2)
    assert inside.sum() > 5 and outside.sum() > 20
    flat = res.volume.reshape(-1)
    assert roc_auc(flat[inside], flat[outside]) > 0.9
    # Without the disc the same voxels are not singled out.
    plain = build_dlv(_plane_views(glass_patch=False), grid, cfg).volume.reshape(-1)
    assert roc_auc(plain[inside], plain[outside]) < 0.75
    # Re-fusing the same ray differences under the paper's eq. 1 gives the DLV (no suppression: no squares kept).
    dlv = fuse_cost_volumes(
        res.cost_volumes, lfs, grid, dataclasses.replace(cfg, fusion="sum", suppress_reflections=False)
    )
    assert not np.array_equal(dlv.volume, res.volume)
    with pytest.raises(DLVInputError, match="reflection suppression needs"):
        fuse_cost_volumes(res.cost_volumes, lfs, grid, dataclasses.replace(cfg, fusion="sum"))


def test_fusion_option_is_validated_and_recorded_like_the_others():
    with pytest.raises(DLVInputError, match="fusion must be one of"):
        DLVConfig(fusion="nofit_product").validate()
    DLVConfig(fusion="nofit").validate()
    assert check_dlv_options({"fusion": "nofit"})["fusion"] == "nofit"  # a model trained on it can say so


def test_cue_min_views_zeroes_what_fewer_viewpoints_see():
    lfs = _plane_views(glass_patch=True)
    grid = WorkspaceGrid.from_box([-0.09, -0.09, -0.001], [0.09, 0.09, 0.001], 0.002)
    one = build_dlv(lfs, grid, DLVConfig(num_depths=12, fusion="nofit"))
    two = build_dlv(lfs, grid, DLVConfig(num_depths=12, fusion="nofit", cue_min_views=2))
    single = one.seen == 1
    assert single.any() and (one.volume[single] > 0).any()  # one view alone gives these voxels its rank
    assert np.all(two.volume[single] == 0.0)
    np.testing.assert_array_equal(two.volume[one.seen == 2], one.volume[one.seen == 2])
    for bad in (0, 1.5, True):
        with pytest.raises(DLVInputError, match="cue_min_views"):
            DLVConfig(fusion="nofit", cue_min_views=bad).validate()

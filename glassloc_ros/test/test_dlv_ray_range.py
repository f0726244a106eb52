"""The "workspace" ray range: each pixel's ray normalised over its hypotheses inside the workspace, and the cost
kernel skipping the others. Checked against the full computation, the per-point reference and fusion's reads."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from glassloc_ros.dlv import DLVConfig, DLVInputError, WorkspaceGrid, build_dlv, fuse_cost_volumes, kernels
from glassloc_ros.dlv.builder import hypotheses_for
from glassloc_ros.dlv.cost import aggregate, normalise
from glassloc_ros.dlv.fusion import ViewProjection, fuse, project_points
from glassloc_ros.dlv.ray_range import in_range_mask, row_ranges, workspace_ray_ranges
from glassloc_ros.dlv.synthetic import (
    plane_and_box_views,
)
from glassloc_ros.lightfield import LightFieldCamera

CAM = LightFieldCamera(width=64, height=64, cx=31.5, cy=31.5)
EYES = ([0.02, 0.01, 0.5], [0.25, 0.05, 0.42])
GRID = WorkspaceGrid.from_box([-0.03, -0.03, -0.01], [0.03, 0.03, 0.05], 0.002)
needs_numba = pytest.mark.skipif(not kernels.available(), reason="numba not installed")


@pytest.fixture(scope="module")
def light_fields():
    return plane_and_box_views(CAM, EYES)


def _trilinear_reads(view: ViewProjection, pts: np.ndarray, dtype) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(k, v, u) of every node a fusion read of the points touches with a non-zero weight (fusion's clamping)."""
    u, v, k, valid = (t.numpy().astype(np.float64) for t in project_points(view, torch.as_tensor(pts, dtype=dtype)))
    valid = valid.astype(bool)
    u, v, k = u[valid], v[valid], np.clip(k[valid], 0, view.hypotheses.count - 1)
    W, H, K = view.camera.width, view.camera.height, view.hypotheses.count
    u0, v0, k0 = np.minimum(u.astype(int), W - 2), np.minimum(v.astype(int), H - 2), np.minimum(k.astype(int), K - 2)
    reads = []
    for du in (0, 1):
        for dv in (0, 1):
            for dk in (0, 1):
                w = (
                    np.where(du, u - u0, 1 - (u - u0))
                    * np.where(dv, v - v0, 1 - (v - v0))
                    * np.where(dk, k - k0, 1 - (k - k0))
                )
                nz = w > 0
                reads.append((k0[nz] + dk, v0[nz] + dv, u0[nz] + du))
    return tuple(np.concatenate(r) for r in zip(*reads, strict=True))


def test_workspace_ranges_hold_every_read_of_fusion_and_skip_the_rest(light_fields):
    """Every (depth, pixel) node that fusion reads for a voxel centre, in float64 (numba) or float32 (torch), lies
    in its pixel's range, and the ranges leave out a good part of the hypotheses; a rotated grid too."""
    rotated = np.eye(4)
    c, s = np.cos(0.4), np.sin(0.4)
    rotated[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    rotated[:3, 3] = [-0.02, -0.035, -0.01]
    for grid in (GRID, WorkspaceGrid(rotated, 0.002, (28, 26, 30))):
        pts = grid.voxel_centres().reshape(-1, 3)
        for lf in light_fields:
            hyp = hypotheses_for(lf, grid, DLVConfig(num_depths=40))
            lo, hi = workspace_ray_ranges(lf.camera, lf.T_world_cam, hyp, grid)
            view = ViewProjection(lf.camera, lf.T_world_cam, hyp)
            for dtype in (torch.float64, torch.float32):
                k, v, u = _trilinear_reads(view, pts, dtype)
                assert k.size > 1000
                assert np.all((k >= lo[v, u]) & (k < hi[v, u]))
            used = np.clip(hi - lo, 0, None).mean() / hyp.count
            assert 0.3 < used < 0.9, used


def test_row_ranges_are_the_union_within_the_margin():
    lo = np.array([[5, 3, 9], [9, 9, 9], [2, 4, 6], [7, 7, 7]])
    hi = np.array([[8, 6, 9], [0, 0, 0], [3, 8, 9], [9, 8, 7]])  # row 1 and pixels (0, 2), (3, 2) are empty
    assert [r.tolist() for r in row_ranges(lo, hi, 0, 10)] == [[3, 10, 2, 7], [8, 0, 9, 9]]
    assert [r.tolist() for r in row_ranges(lo, hi, 1, 10)] == [[3, 2, 2, 2], [8, 9, 9, 9]]


@needs_numba
def test_kernel_computes_only_each_row_blocks_depths():
    """With per-row depth ranges the kernel leaves S and Q at 0 outside each block's union and gives the full
    computation inside; the block order spreads unequal blocks evenly over the threads."""
    rng = np.random.default_rng(1234)
    K, H, W, n = 12, 37, 20, 3
    nodes = rng.random((2 * n, 3, H + 2, W + 2), dtype=np.float32)
    centre = rng.random((3, H + 2, W + 2), dtype=np.float32)
    w = rng.standard_normal((2, K, n)).astype(np.float32)
    start, count = np.array([0, n]), np.array([n, n])
    S0, Q0, S1, Q1 = (np.zeros((K, H, W), np.float32) for _ in range(4))
    kernels.accumulate_ray_differences(nodes, start, count, w, centre, 0.5, S0, Q0, rows_per_block=8)
    r_lo, r_hi = rng.integers(0, K, H), rng.integers(0, K + 1, H)
    r_hi[10:16] = 0  # a block (rows 8-15) whose rows are mostly empty
    kernels.accumulate_ray_differences(
        nodes, start, count, w, centre, 0.5, S1, Q1, rows_per_block=8, depth_rows=(r_lo, r_hi)
    )
    done = np.zeros((K, H), bool)
    for r0 in range(0, H, 8):
        rows = slice(r0, min(H, r0 + 8))
        own = r_hi[rows] > r_lo[rows]
        if own.any():
            done[r_lo[rows][own].min() : r_hi[rows][own].max(), rows] = True
    assert 0.2 < done.mean() < 0.95
    np.testing.assert_allclose(S1[done], S0[done], rtol=1e-5)
    np.testing.assert_allclose(Q1[done], Q0[done], rtol=1e-5)
    assert not S1[~done].any() and not Q1[~done].any()
    work = np.array([9, 1, 8, 2, 7, 3, 6, 4, 5, 5])
    order = kernels.balanced_order(work, 2)
    assert sorted(order.tolist()) == list(range(10))
    assert abs(int(work[order[:5]].sum()) - int(work[order[5:]].sum())) <= 1


@pytest.mark.parametrize(
    ("normalisation", "window", "kernel"),
    [
        ("ray_distribution", 3, "auto"),
        ("eq3", 1, "auto"),
        ("ray_distribution", 3, "torch"),
    ],
)
def test_workspace_build_is_the_full_cost_normalised_over_each_rays_range(light_fields, normalisation, window, kernel):
    """The build with ray_range "workspace" equals the ray differences of every depth, normalised over each
    pixel's own range (an independent masked normalisation), and fused; its S equals the full S where computed."""
    cfg = DLVConfig(num_depths=40, normalisation=normalisation, cost_window_px=window, suppress_reflections=False,
                    kernel=kernel)  # fmt: skip
    full = build_dlv(light_fields, GRID, cfg, keep_cost_volumes=True)
    ranged = build_dlv(light_fields, GRID, dataclasses.replace(cfg, ray_range="workspace"), keep_cost_volumes=True)
    expected = []
    for cv_f, cv_w in zip(full.cost_volumes, ranged.cost_volumes, strict=True):
        inside = torch.from_numpy(in_range_mask(cv_w.ray_range, cv_w.hypotheses.count))
        assert 0.3 < inside.float().mean() < 0.95
        computed = cv_w.S != 0
        assert computed[inside].all()
        np.testing.assert_allclose(cv_w.S[computed].numpy(), cv_f.S[computed].numpy(), rtol=1e-5)
        S = aggregate(cv_f.S, window).double()
        top = torch.where(inside, S, -torch.inf).max(dim=0).values
        num = torch.where(inside, top - S, 0.0)
        total = num.sum(0) if normalisation == "ray_distribution" else torch.where(inside, S, 0.0).sum(0)
        n = inside.sum(0)
        total = total * cfg.num_depths / n.clamp(min=1)  # the sum over the whole ray, from its part in range
        F = torch.where(total > 0, num / torch.where(total > 0, total, 1.0), 0.0)
        if normalisation == "ray_distribution":  # each ray holds the share of its hypotheses in the workspace
            crossing = (n > 0) & (total > 0)
            share = (n / cfg.num_depths)[crossing].numpy()
            np.testing.assert_allclose(F.sum(0)[crossing].numpy(), share, rtol=1e-6)
        expected.append(F.float())
    views = [
        ViewProjection(lf.camera, lf.T_world_cam, h) for lf, h in zip(light_fields, ranged.hypotheses, strict=True)
    ]
    want, _ = fuse(expected, views, GRID, kernel="torch")
    assert np.abs(ranged.volume - full.volume).max() > 0.05 * full.volume.max()  # another reading, not a no-op
    np.testing.assert_allclose(ranged.volume, want, rtol=1e-4, atol=1e-6 * want.max())


def test_workspace_range_refuses_what_it_cannot_answer(light_fields):
    with pytest.raises(DLVInputError, match="ray_range"):
        DLVConfig(ray_range="box").validate()
    cfg = DLVConfig(num_depths=24, suppress_reflections=False, ray_range="workspace")
    costs = build_dlv(light_fields, GRID, cfg, keep_cost_volumes=True).cost_volumes
    assert costs[0].range_margin_px == 4
    other = WorkspaceGrid.from_box([-0.05, -0.05, -0.01], [0.05, 0.05, 0.05], 0.002)
    with pytest.raises(DLVInputError, match="workspace it was built for"):
        fuse_cost_volumes(costs, light_fields, other, cfg)
    with pytest.raises(DLVInputError, match="cost_window_px 11"):
        fuse_cost_volumes(costs, light_fields, GRID, dataclasses.replace(cfg, cost_window_px=11))
    with pytest.raises(ValueError, match="cost window 11"):
        costs[0].normalised("eq3", 11)
    again = fuse_cost_volumes(costs, light_fields, GRID, dataclasses.replace(cfg, cost_window_px=9))
    assert again.volume.max() > 0
    F = normalise(costs[0].S, "eq3", costs[0].ray_range)
    assert not F[~torch.from_numpy(in_range_mask(costs[0].ray_range, 24))].any()


@needs_numba
@pytest.mark.parametrize("mode", ["eq3", "ray_distribution"])
def test_ranged_normalisation_numba_matches_torch(mode, monkeypatch):
    rng = np.random.default_rng(1234)
    S = rng.random((10, 4, 5), dtype=np.float32)
    lo = rng.integers(0, 5, (4, 5))
    hi = lo + rng.integers(0, 6, (4, 5))  # some empty
    fast = normalise(torch.from_numpy(S), mode, (lo, hi))
    monkeypatch.setattr(kernels, "available", lambda: False)
    slow = normalise(torch.from_numpy(S), mode, (lo, hi))
    np.testing.assert_allclose(fast.numpy(), slow.numpy(), rtol=1e-5, atol=1e-7)
    assert not fast.numpy()[~in_range_mask((lo, hi), 10)].any()

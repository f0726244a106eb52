"""The fast paths of the DLV agree with the exact ones: Chebyshev-interpolated shifts (with their error bound), the
fused numba kernels (ray differences, fusion, the suppression pre-filter) against the torch code.

Small sizes only (64x64 views); the speed itself is measured by ``glassloc-bench dlv``, not here.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.fft
import torch

from glassloc_ros.dlv import (
    DLVConfig,
    DLVInputError,
    WorkspaceGrid,
    build_dlv,
    chebyshev,
    cost,
    fuse_cost_volumes,
    kernels,
    shift,
)
from glassloc_ros.dlv import suppression as suppression_mod
from glassloc_ros.dlv.builder import hypotheses_for
from glassloc_ros.dlv.cost import ray_difference_volume
from glassloc_ros.dlv.fusion import ViewProjection, fuse, project_points
from glassloc_ros.dlv.grid import DepthHypotheses
from glassloc_ros.dlv.shift import pad_images, spectra, subpixel_shift
from glassloc_ros.dlv.synthetic import (
    mirrored_light_views,
    plane_and_box_views,
)
from glassloc_ros.lightfield import LightFieldCamera

CAM = LightFieldCamera(width=64, height=64, cx=31.5, cy=31.5)
EYES = ([0.02, 0.01, 0.5], [0.25, 0.05, 0.42])
needs_numba = pytest.mark.skipif(not kernels.available(), reason="numba not installed")


@pytest.fixture(scope="module")
def light_fields():
    return plane_and_box_views(CAM, EYES)


def test_lagrange_weights_reproduce_polynomials_and_nodes():
    nodes = chebyshev.lobatto_nodes(7)
    tau = np.linspace(-1, 1, 33)
    w = chebyshev.lagrange_weights(nodes, tau)
    coeffs = np.random.default_rng(1234).standard_normal(7)  # degree 6 = n - 1: reproduced exactly
    np.testing.assert_allclose(w @ np.polyval(coeffs, nodes), np.polyval(coeffs, tau), atol=1e-12)
    np.testing.assert_array_equal(chebyshev.lagrange_weights(nodes, nodes[[2, 5]]), np.eye(7)[[2, 5]])
    with pytest.raises(ValueError, match="at least one node"):
        chebyshev.lobatto_nodes(0)


@pytest.mark.parametrize("omega", [0.3, 2.0, 6.5, 13.0])
def test_tail_bound_holds_for_a_complex_exponential(omega):
    tau = np.linspace(-1, 1, 2001)
    for n in (4, 8, 12, 20, 28):
        nodes = chebyshev.lobatto_nodes(n)
        err = np.abs(chebyshev.lagrange_weights(nodes, tau) @ np.exp(1j * omega * nodes) - np.exp(1j * omega * tau))
        bound = float(chebyshev.tail_bound(np.array([omega]), n)[0])
        assert err.max() <= bound + 1e-13, (n, err.max(), bound)


def test_image_error_bound_is_honoured_and_picks_the_fewest_nodes():
    """Interpolated phase shifts of a real image stay within the bound; one node fewer would break it."""
    rng = np.random.default_rng(1234)
    img = torch.as_tensor(rng.random((1, 40, 48), dtype=np.float32))
    padded, _, _ = pad_images(img, 4)
    X = spectra(padded)
    size = tuple(padded.shape[-2:])
    c, r = np.array([0.4, -0.3]), np.array([1.1, 0.8])  # segment s(tau) = c + tau r (pixels)
    tol = 1e-3
    n, bound = chebyshev.nodes_for_tolerance(X.abs().numpy(), tuple(r), tol, full_size=size, max_nodes=40)
    assert 2 <= n <= 40 and bound <= tol
    # The search bins |omega| conservatively: its bound is at or just above the per-frequency sum.
    per_freq = chebyshev.interpolation_error_bound(X.abs().numpy(), tuple(r), n, full_size=size)
    assert per_freq <= bound <= 1.1 * per_freq
    fewer = chebyshev.nodes_for_tolerance(X.abs().numpy(), tuple(r), tol, full_size=size, max_nodes=n - 1)
    assert fewer[0] == n and fewer[1] > tol  # n - 1 nodes do not reach the tolerance
    nodes = chebyshev.lobatto_nodes(n)
    base = img[0].numpy().astype(np.float64)
    node_imgs = np.stack([subpixel_shift(base, *(c + t * r), pad=4) for t in nodes])
    tau = np.linspace(-1, 1, 17)
    interp = np.tensordot(chebyshev.lagrange_weights(nodes, tau), node_imgs, axes=1)
    exact = np.stack([subpixel_shift(base, *(c + t * r), pad=4) for t in tau])
    err = np.abs(interp - exact).max()
    assert err <= bound + 1e-6, (err, bound)  # + float32 rounding of the transforms
    with pytest.raises(ValueError, match="tolerance"):
        chebyshev.nodes_for_tolerance(X.abs().numpy(), tuple(r), 0.0, full_size=size, max_nodes=40)


@pytest.mark.parametrize("kernel", ["torch", pytest.param("numba", marks=needs_numba)])
def test_chebyshev_shifts_match_exact_shifts(light_fields, kernel):
    hyp = DepthHypotheses(0.3, 0.7, 30)
    exact = ray_difference_volume(light_fields[0], hyp, shift_method="exact", kernel="torch")
    cheb = ray_difference_volume(light_fields[0], hyp, shift_method="chebyshev", shift_tolerance=1e-6, kernel=kernel)
    assert cheb.shift_error_bound <= 1e-6
    assert cheb.shift_nodes.max() < hyp.count and cheb.shift_nodes.sum() < 0.5 * 48 * hyp.count
    scale = float(exact.S.max())
    # S sums 48 ray differences, each off by at most ~2 x the shift bound; float32 rounding adds ~1e-7 relative.
    np.testing.assert_allclose(cheb.S.numpy(), exact.S.numpy(), atol=2e-6 * scale, rtol=0)
    np.testing.assert_allclose(cheb.Q.numpy(), exact.Q.numpy(), atol=2e-6 * float(exact.Q.max()), rtol=0)
    assert (cheb.normalised().argmax(0) != exact.normalised().argmax(0)).float().mean() < 1e-3


def test_default_tolerance_keeps_its_bound_and_the_ray_maxima(light_fields):
    """The default bound (1e-3 of the image range) holds for S, and only tied ray maxima move, by one hypothesis.

    Each ray difference moves by at most 2 x the shift bound (colour and gradient terms), so S, a sum over 48
    sub-apertures, by at most 96 x the bound. Measured on this field: S moved by 6.4e-4 (the bound allows
    96 x 9.6e-4); 9 of 4096 rays moved their maximum, each to the next hypothesis, and each had its two largest
    likelihoods within 7e-5 of each other (relative; the median ray's gap is 4.8e-3).
    """
    hyp = DepthHypotheses(0.3, 0.7, 30)
    exact = ray_difference_volume(light_fields[0], hyp, shift_method="exact")
    default = ray_difference_volume(light_fields[0], hyp)
    assert default.shift_error_bound <= DLVConfig().shift_tolerance
    fewer = ray_difference_volume(light_fields[0], hyp, shift_tolerance=1e-6).shift_nodes.sum()
    assert default.shift_nodes.sum() < fewer
    err = float((default.S - exact.S).abs().max())
    assert err <= 2 * 48 * default.shift_error_bound
    F, Fd = exact.normalised(), default.normalised()
    moved = Fd.argmax(0) != F.argmax(0)
    assert moved.float().mean() < 0.01
    top2 = F.topk(2, dim=0).values
    gap = (top2[0] - top2[1]) / top2[0].clamp_min(1e-30)
    if moved.any():  # only ties move
        assert float(gap[moved].max()) < 1e-4
    assert int((Fd.argmax(0) - F.argmax(0)).abs().max()) <= 1


@needs_numba
def test_exact_shifts_numba_kernel_matches_torch(light_fields):
    hyp = DepthHypotheses(0.4, 0.6, 12)
    a = ray_difference_volume(light_fields[1], hyp, shift_method="exact", kernel="torch", keep_squares=False)
    b = ray_difference_volume(
        light_fields[1], hyp, shift_method="exact", kernel="numba", keep_squares=False, memory_budget_bytes=2**24
    )
    assert b.Q is None
    np.testing.assert_allclose(b.S.numpy(), a.S.numpy(), atol=1e-6 * float(a.S.max()), rtol=0)


def test_tolerance_too_tight_falls_back_to_exact_shifts(light_fields):
    """A view that would need as many nodes as depths is shifted exactly at every depth (one-hot weights)."""
    hyp = DepthHypotheses(0.3, 0.7, 6)
    exact = ray_difference_volume(light_fields[0], hyp, shift_method="exact")
    tight = ray_difference_volume(light_fields[0], hyp, shift_tolerance=1e-12)
    assert tight.shift_nodes.max() == hyp.count and tight.shift_error_bound <= 1e-12
    np.testing.assert_allclose(tight.S.numpy(), exact.S.numpy(), atol=1e-6 * float(exact.S.max()), rtol=0)


def test_bad_speed_options_raise_typed_errors(light_fields):
    hyp = DepthHypotheses(0.4, 0.6, 4)
    with pytest.raises(ValueError, match="shift_method"):
        ray_difference_volume(light_fields[0], hyp, shift_method="lagrange")
    for tol in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="shift_tolerance"):
            ray_difference_volume(light_fields[0], hyp, shift_tolerance=tol)
    with pytest.raises(ValueError, match="kernel"):
        ray_difference_volume(light_fields[0], hyp, kernel="cuda")
    with pytest.raises(ValueError, match="numba"):
        ray_difference_volume(light_fields[0], hyp, kernel="numba", device="meta")
    with pytest.raises(ValueError, match="kernel"):
        fuse(
            [torch.zeros(4, 64, 64)],
            [ViewProjection(CAM, np.eye(4), hyp)],
            WorkspaceGrid(np.eye(4), 0.01, (2, 2, 2)),
            kernel="fast",
        )


@needs_numba
def test_ray_difference_kernel_rejects_bad_arrays():
    S = np.zeros((2, 4, 4), np.float32)
    nodes = np.zeros((2, 3, 6, 6), np.float32)
    w = np.ones((1, 2, 2), np.float32)
    with pytest.raises(TypeError, match="float32"):
        kernels.accumulate_ray_differences(
            nodes.astype(np.float64), np.array([0]), np.array([2]), w, np.zeros((3, 6, 6), np.float32), 0.5, S, None
        )
    with pytest.raises(ValueError, match="outside"):
        kernels.accumulate_ray_differences(
            nodes, np.array([1]), np.array([2]), w, np.zeros((3, 6, 6), np.float32), 0.5, S, None
        )


def test_ducc0_inverse_transform_matches_scipy():
    """The CPU inverse real FFT (ducc0, in place into a caller's buffer, input as scratch) is scipy's irfft2."""
    rng = np.random.default_rng(1234)
    img = rng.random((2, 3, 36, 40), dtype=np.float32)
    X = scipy.fft.rfft2(img)
    want = scipy.fft.irfft2(X, s=(36, 40))
    np.testing.assert_allclose(shift.irfft2_cpu(X.copy(), (36, 40)), want, atol=1e-6)
    out = np.full((2, 3, 36, 40), np.nan, np.float32)
    got = shift.irfft2_cpu(X.copy(), (36, 40), out=out, overwrite_input=True)
    assert got is out
    np.testing.assert_allclose(out, img, atol=1e-6)
    with pytest.raises(ValueError, match="do not match"):
        shift.irfft2_cpu(X, (36, 42))


@needs_numba
def test_omega_histograms_match_the_per_view_search():
    """The one-pass numba histograms give every view the same node count and bound as nodes_for_tolerance."""
    rng = np.random.default_rng(1234)
    Hp, Wp = 20, 18  # even width: the last rfft column stands for one frequency
    X = (rng.standard_normal((5, 3, Hp, Wp // 2 + 1)) + 1j * rng.standard_normal((5, 3, Hp, Wp // 2 + 1))).astype(
        np.complex64
    )
    half = np.array([[1.1, 0.8], [0.0, 0.0], [-0.3, 0.05], [2.5, -1.0], [0.0, 0.4]])
    hist, xmax = kernels.omega_histograms(X, half, (Hp, Wp))
    assert hist.shape == (5, 3, chebyshev.HISTOGRAM_BINS)
    for a in range(len(half)):
        ref_hist, ref_xmax = chebyshev.omega_histogram(np.abs(X[a]), tuple(half[a]), full_size=(Hp, Wp))
        assert xmax[a] == ref_xmax
        np.testing.assert_allclose(hist[a], ref_hist, rtol=1e-6, atol=1e-12)
        for tol in (1e-2, 1e-4):
            want = chebyshev.nodes_for_tolerance(np.abs(X[a]), tuple(half[a]), tol, full_size=(Hp, Wp), max_nodes=30)
            got = chebyshev.nodes_from_histogram(hist[a], float(xmax[a]), tol, max_nodes=30)
            assert got[0] == want[0] and got[1] == pytest.approx(want[1], rel=1e-6, abs=0.0)
    assert chebyshev.nodes_from_histogram(hist[1], float(xmax[1]), 1e-4, max_nodes=30) == (1, 0.0)  # does not move
    with pytest.raises(ValueError, match="complex64"):
        kernels.omega_histograms(X.astype(np.complex128), half, (Hp, Wp), 64)


@needs_numba
def test_phase_products_match_numpy():
    rng = np.random.default_rng(1234)
    X = (rng.standard_normal((4, 3, 10, 6)) + 1j * rng.standard_normal((4, 3, 10, 6))).astype(np.complex64)
    ey = np.exp(1j * rng.random((5, 10))).astype(np.complex64)
    ex = np.exp(1j * rng.random((5, 6))).astype(np.complex64)
    view = np.array([3, 0, 0, 2, 1])
    out = np.zeros((7, 3, 10, 6), np.complex64)
    kernels.phase_products(X, view, ey, ex, out)
    want = X[view] * (ey[:, :, None] * ex[:, None, :])[:, None]
    np.testing.assert_allclose(out[:5], want, rtol=1e-6, atol=1e-6)
    assert not out[5:].any()
    with pytest.raises(ValueError, match="do not fit"):
        kernels.phase_products(X, np.array([0, 1, 2, 3, 4]), ey, ex, out)


@needs_numba
def test_ray_difference_kernel_reads_the_ring_at_its_origin():
    """Padded node images read in place at ``origin`` give the sums of the cropped ring images."""
    rng = np.random.default_rng(1234)
    K, H, W, n = 5, 20, 24, 3
    padded = rng.random((2 * n, 3, H + 8, W + 6), dtype=np.float32)
    ring = np.ascontiguousarray(padded[:, :, 3 : 3 + H + 2, 2 : 2 + W + 2])
    centre = rng.random((3, H + 2, W + 2), dtype=np.float32)
    w = rng.standard_normal((2, K, n)).astype(np.float32)
    start, count = np.array([0, n]), np.array([n, n])
    S0, Q0, S1, Q1 = (np.zeros((K, H, W), np.float32) for _ in range(4))
    kernels.accumulate_ray_differences(ring, start, count, w, centre, 0.5, S0, Q0)
    scratch = kernels.ray_difference_scratch(H, W)
    kernels.accumulate_ray_differences(padded, start, count, w, centre, 0.5, S1, Q1, origin=(3, 2), scratch=scratch)
    np.testing.assert_allclose(S1, S0, rtol=1e-6)
    np.testing.assert_allclose(Q1, Q0, rtol=1e-6)
    with pytest.raises(ValueError, match="ring"):
        kernels.accumulate_ray_differences(padded, start, count, w, centre, 0.5, S1, Q1, origin=(7, 2))
    with pytest.raises(ValueError, match="scratch"):
        kernels.accumulate_ray_differences(
            ring, start, count, w, centre, 0.5, S1, Q1, scratch=kernels.ray_difference_scratch(H + 16, W)
        )


@needs_numba
def test_node_image_groups_do_not_change_the_cost(light_fields, monkeypatch):
    """One view per group (the reused node buffer overwritten for every view) gives the same sums as one group."""
    hyp = DepthHypotheses(0.3, 0.7, 20)
    whole = ray_difference_volume(light_fields[0], hyp)
    monkeypatch.setattr(cost, "NODE_GROUP_BYTES", 1)
    split = ray_difference_volume(light_fields[0], hyp)
    # Batches of the inverse FFTs cross view boundaries differently, which moves the last float32 bit.
    np.testing.assert_allclose(split.S.numpy(), whole.S.numpy(), atol=1e-6 * float(whole.S.max()), rtol=0)
    np.testing.assert_allclose(split.Q.numpy(), whole.Q.numpy(), atol=1e-6 * float(whole.Q.max()), rtol=0)


@needs_numba
@pytest.mark.parametrize("mode", ["sum", "mean"])
def test_numba_fusion_matches_torch_fusion(light_fields, mode):
    grid = WorkspaceGrid.from_box([-0.06, -0.06, -0.03], [0.06, 0.06, 0.07], 0.004)
    rng = np.random.default_rng(1234)
    views, vols = [], []
    for lf, (z0, z1, spacing) in zip(light_fields, [(0.42, 0.58, "linear"), (0.35, 0.5, "inverse")], strict=True):
        hyp = DepthHypotheses(z0, z1, 9, spacing)
        views.append(ViewProjection(lf.camera, lf.T_world_cam, hyp))
        vols.append(torch.as_tensor(rng.random((9, CAM.height, CAM.width), dtype=np.float32)))
    a, sa = fuse(vols, views, grid, kernel="torch", mode=mode, voxel_chunk=5000)
    b, sb = fuse(vols, views, grid, kernel="numba", mode=mode)
    assert sa.max() == 2 and sa.min() == 0  # both frustum edges and both depth-range ends cross the grid
    same = sa == sb
    assert same.mean() > 0.999  # a voxel exactly on a frustum boundary may flip (float64 vs float32 projection)
    # Random volumes change by up to ~1 per pixel/index; torch's float32 coordinates (normalised to [-1, 1] for
    # grid_sample) are good to ~1e-5 px, the kernel's float64 ones much better: values agree to ~1e-5.
    np.testing.assert_allclose(b[same], a[same], atol=5e-5, rtol=0)
    assert np.all(b[sb == 0] == 0)


@needs_numba
def test_suppression_prefilter_changes_nothing(monkeypatch):
    """The numba pre-filter (near a saturated pixel) gives the same exclusions as the plain torch path."""
    lfs = mirrored_light_views(CAM, EYES)
    grid = WorkspaceGrid.from_box([-0.04, -0.04, -0.07], [0.04, 0.04, 0.03], 0.004)
    cfg = DLVConfig(num_depths=24, tau=1e-4)
    res = build_dlv(lfs, grid, cfg, keep_cost_volumes=True)
    views = [ViewProjection(lf.camera, lf.T_world_cam, h) for lf, h in zip(lfs, res.hypotheses, strict=True)]
    args = (
        res.volume_before_suppression,
        grid,
        views,
        [cv.S for cv in res.cost_volumes],
        [cv.Q for cv in res.cost_volumes],
        [lf.centre_view for lf in lfs],
        48,
    )
    fast = suppression_mod.suppress_reflections(*args, tau=1e-4)
    monkeypatch.setattr(kernels, "available", lambda: False)
    plain = suppression_mod.suppress_reflections(*args, tau=1e-4)
    assert plain.excluded_rays > 0
    assert (fast.candidates, fast.high_variance) == (plain.candidates, plain.high_variance)
    for m_fast, m_plain in zip(fast.excluded, plain.excluded, strict=True):
        np.testing.assert_array_equal(m_fast, m_plain)
    np.testing.assert_allclose(fast.variance, plain.variance, rtol=1e-12)


def test_torch_fallback_without_numba_matches(light_fields, monkeypatch):
    """With numba absent ("auto" falls back to torch everywhere) a build gives the same volume."""
    grid = WorkspaceGrid.from_box([-0.04, -0.04, -0.02], [0.04, 0.04, 0.05], 0.004)
    cfg = DLVConfig(num_depths=16, suppress_reflections=False, normalisation="ray_distribution")
    fast = build_dlv(light_fields, grid, cfg)
    monkeypatch.setattr(kernels, "available", lambda: False)
    plain = build_dlv(light_fields, grid, cfg)
    same = fast.seen == plain.seen
    assert same.mean() > 0.999
    # Both paths use the same nodes (same shifts); fusion coordinates differ by float32 rounding (~1e-5 px, see the
    # fusion test).
    np.testing.assert_allclose(fast.volume[same], plain.volume[same], atol=5e-5 * float(plain.volume.max()), rtol=0)


@needs_numba
@pytest.mark.parametrize("mode", ["eq3", "ray_distribution"])
def test_numba_normalisation_matches_torch(light_fields, mode, monkeypatch):
    from glassloc_ros.dlv.cost import normalise

    S = ray_difference_volume(light_fields[0], DepthHypotheses(0.3, 0.7, 12), keep_squares=False).S
    S[:, 0, 0] = 0.0  # a ray with zero cost: likelihood 0, not NaN
    S[:, 0, 1] = 0.25  # a constant ray: likelihood 0
    fast = normalise(S, mode)
    monkeypatch.setattr(kernels, "available", lambda: False)
    plain = normalise(S, mode)
    np.testing.assert_allclose(fast.numpy(), plain.numpy(), rtol=1e-5, atol=1e-7)
    assert not fast[:, 0, :2].any()


@pytest.mark.parametrize("pad", [1, 3, 8])
def test_padded_subapertures_match_pad_images(light_fields, pad):
    """The in-place padding of the CPU path equals the torch reflect padding of the channel-first views."""
    views = light_fields[0].views
    g = views.shape[0]
    keep = [i for i in range(g * g) if i != (g // 2) * g + g // 2]
    got, top, left = shift.pad_subapertures(views, keep, pad)
    flat = torch.as_tensor(views).permute(0, 1, 4, 2, 3).reshape(g * g, 3, *views.shape[2:4])[keep]
    want, top2, left2 = pad_images(flat, pad)
    assert (top, left) == (top2, left2) == (pad, pad)
    np.testing.assert_array_equal(got, want.numpy())


def test_ray_difference_kernel_squares_only_in_the_column_spans():
    """With per-row column spans the kernel gives the same S, the same Q inside the spans and no Q outside."""
    rng = np.random.default_rng(1234)
    K, H, W, n = 6, 21, 24, 3
    nodes = rng.random((2 * n, 3, H + 2, W + 2), dtype=np.float32)
    centre = rng.random((3, H + 2, W + 2), dtype=np.float32)
    w = rng.standard_normal((2, K, n)).astype(np.float32)
    start, count = np.array([0, n]), np.array([n, n])
    S0, Q0, S1, Q1 = (np.zeros((K, H, W), np.float32) for _ in range(4))
    kernels.accumulate_ray_differences(nodes, start, count, w, centre, 0.5, S0, Q0)
    lo, hi = rng.integers(0, W, H), rng.integers(0, W + 1, H)  # some rows empty (hi <= lo)
    kernels.accumulate_ray_differences(nodes, start, count, w, centre, 0.5, S1, Q1, squares_columns=(lo, hi))
    inside = (np.arange(W)[None, :] >= lo[:, None]) & (np.arange(W)[None, :] < hi[:, None])
    assert 0 < inside.sum() < inside.size
    np.testing.assert_allclose(S1, S0, rtol=1e-6)  # fastmath: the two loop forms may round differently
    np.testing.assert_allclose(Q1[:, inside], Q0[:, inside], rtol=1e-6)
    assert not Q1[:, ~inside].any()
    with pytest.raises(ValueError, match="squares_columns"):
        kernels.accumulate_ray_differences(nodes, start, count, w, centre, 0.5, S1, Q1, squares_columns=(lo[:3], hi))


@pytest.fixture(scope="module")
def highlight_scene():
    """Two viewpoints of a textured plane with a mirror image of a light behind it (saturated pixels in both)."""
    lfs = mirrored_light_views(CAM, EYES)
    grid = WorkspaceGrid.from_box([-0.04, -0.04, -0.07], [0.04, 0.04, 0.03], 0.002)
    return lfs, grid


def test_squares_masks_hold_every_pixel_suppression_can_read(highlight_scene):
    """Every voxel saturated in some viewpoint projects, in every viewpoint that sees it, into that viewpoint's
    mask (the float32 rounding of the suppression code), and the masks are far from the whole image."""
    lfs, grid = highlight_scene
    cfg = DLVConfig(num_depths=24)
    views = [ViewProjection(lf.camera, lf.T_world_cam, hypotheses_for(lf, grid, cfg)) for lf in lfs]
    centres = [lf.centre_view for lf in lfs]
    masks = suppression_mod.squares_masks(views, centres)
    saturated = suppression_mod.saturated_voxel_mask(grid, views, centres)
    assert saturated.sum() > 100
    pts = torch.as_tensor(grid.index_to_world(np.argwhere(saturated)), dtype=torch.float32)
    for view, mask, img in zip(views, masks, centres, strict=True):
        u, v, _, valid = project_points(view, pts)
        ui, vi = u.round().long()[valid].numpy(), v.round().long()[valid].numpy()
        assert valid.any() and mask[vi, ui].all()
        assert (img.max(axis=-1) >= 0.98)[mask].mean() < 1.0  # more than its own highlight ...
        assert mask.mean() < 0.5, mask.mean()  # ... and far from everything


@needs_numba
def test_squares_only_where_needed_change_nothing(highlight_scene):
    """The build's masked squares give the same S (to float rounding), the same suppression and the same volume
    as squares at every pixel; cost volumes built for single viewpoints are refused when fused with each other's
    highlights."""
    lfs, grid = highlight_scene
    cfg = DLVConfig(num_depths=24, tau=1e-4)
    masked = build_dlv(lfs, grid, cfg, keep_cost_volumes=True)
    full = [ray_difference_volume(lf, h) for lf, h in zip(lfs, masked.hypotheses, strict=True)]
    ref = fuse_cost_volumes(full, lfs, grid, cfg)
    assert ref.suppression.excluded_rays > 0
    for cv_m, cv_f in zip(masked.cost_volumes, full, strict=True):
        assert cv_f.Q_region is None and 0 < cv_m.Q_region.mean() < 0.5
        np.testing.assert_allclose(cv_m.S.numpy(), cv_f.S.numpy(), rtol=1e-6)
        np.testing.assert_allclose(cv_m.Q.numpy()[:, cv_m.Q_region], cv_f.Q.numpy()[:, cv_m.Q_region], rtol=1e-6)
    assert (masked.suppression.candidates, masked.suppression.high_variance) == (
        ref.suppression.candidates,
        ref.suppression.high_variance,
    )
    for a, b in zip(masked.suppression.excluded, ref.suppression.excluded, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(masked.volume, ref.volume, rtol=1e-5, atol=1e-7)
    alone = [build_dlv([lf], grid, cfg, keep_cost_volumes=True).cost_volumes[0] for lf in lfs]
    with pytest.raises(DLVInputError, match="keep_squares"):
        fuse_cost_volumes(alone, lfs, grid, cfg)

"""Grasp features (eqs. 7-9): both FeatureExtractor backends against the plain per-grasp reference and each other,
analytic cases, and the fused kernel's resize weights, output buffer and warm-up."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F  # noqa: N812 (torch convention)
from scipy.spatial.transform import Rotation

from glassloc_ros.grasp import FeatureConfig, FeatureExtractor, GraspInputError, LikelihoodVolume, kernels
from glassloc_ros.grasp.features import cuboid_points, extract_features_reference, trilinear_reference
from glassloc_ros.grasp.synthetic import make_scene

SMALL = FeatureConfig(size_m=(0.10, 0.06, 0.10), points=(20, 12, 20), image_size=24)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def random_poses(rng, n, lo, hi):
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=rng).as_matrix()
    T[:, :3, 3] = rng.uniform(lo, hi, size=(n, 3))
    return T


@pytest.mark.parametrize("backend", ["numba", "torch"])
def test_fast_matches_reference_on_a_rotated_grid(backend):
    rng = np.random.default_rng(1234)
    scene = make_scene(rng, cups=2, voxel_size_m=0.005)
    # Rotate and shift the grid: the fast path must handle any T_world_grid.
    Tg = np.eye(4)
    Tg[:3, :3] = Rotation.from_euler("xyz", [0.2, -0.1, 0.7]).as_matrix()
    Tg[:3, 3] = [0.3, -0.2, 0.1]
    vol = LikelihoodVolume(scene.volume.data, Tg, 0.005)
    lo, hi = vol.bounds_world()
    T = random_poses(rng, 7, lo, hi)
    ex = FeatureExtractor(vol, SMALL, chunk=3, backend=backend)
    assert ex.backend == backend
    fast = ex.extract(T).numpy()
    ref = extract_features_reference(vol, T, SMALL)
    assert fast.shape == (7, 9, 24, 24)
    assert ref.max() > 0.1  # the grasps see some likelihood, so the comparison is not 0 == 0
    np.testing.assert_allclose(fast, ref, atol=2e-5)


@pytest.mark.parametrize("points", [(50, 30, 50), (21, 13, 7), (64, 40, 57)])
def test_numba_backend_equals_torch_backend_on_random_volumes_and_poses(points):
    """The fused kernel against grid_sample + projections + interpolate: random volumes (with empty borders and a
    rotated grid), random poses half inside and half sticking out of the volume, even and odd sample counts, and
    images resized up, not at all and down."""
    rng = np.random.default_rng(7)
    cfg = FeatureConfig(size_m=(0.10, 0.06, 0.10), points=points, image_size=50)
    for trial in range(3):
        data = rng.random((40 + 5 * trial, 37, 30)).astype(np.float32) ** 3
        Tg = np.eye(4)
        Tg[:3, :3] = Rotation.random(random_state=rng).as_matrix()
        Tg[:3, 3] = rng.uniform(-0.1, 0.1, 3)
        vol = LikelihoodVolume(data, Tg, 0.002 + 0.001 * trial)
        lo, hi = vol.bounds_world()
        T = random_poses(rng, 24, lo - 0.03, hi + 0.03)
        numba_f = FeatureExtractor(vol, cfg, chunk=10, backend="numba").extract(T).numpy()
        torch_f = FeatureExtractor(vol, cfg, chunk=10, backend="torch").extract(T).numpy()
        assert np.abs(torch_f).max() > 0.1 and (torch_f == 0).any()  # seen likelihood and cuboids outside
        np.testing.assert_allclose(numba_f, torch_f, rtol=0, atol=2e-5)


def test_backend_choice_and_bad_backends():
    vol = LikelihoodVolume(np.zeros((3, 3, 3)), np.eye(4), 0.01)
    assert FeatureExtractor(vol, SMALL).backend == "numba"  # the default on a CPU device
    assert FeatureExtractor(vol, SMALL, device="cpu", backend="torch").device.type == "cpu"
    with pytest.raises(GraspInputError, match="backend must be one of"):
        FeatureExtractor(vol, SMALL, backend="onnx")
    assert FeatureExtractor(vol, SMALL).extract(np.zeros((0, 4, 4))).shape == (0, 9, 24, 24)


def test_trilinear_reference_is_exact_for_linear_fields_and_zero_outside():
    rng = np.random.default_rng(1234)
    ix, iy, iz = np.meshgrid(np.arange(6), np.arange(5), np.arange(4), indexing="ij")
    data = 0.1 * ix + 0.2 * iy - 0.05 * iz + 1.0
    q = rng.uniform(0, 3, size=(50, 3))
    np.testing.assert_allclose(trilinear_reference(data, q), 0.1 * q[:, 0] + 0.2 * q[:, 1] - 0.05 * q[:, 2] + 1.0)
    assert trilinear_reference(data, np.array([[-2.0, 0, 0], [10.0, 1, 1]])).tolist() == [0.0, 0.0]


def test_channels_of_a_plane_across_the_closing_axis():
    """A likelihood slab at z_grasp = 0 (normal along the closing direction): analytic channel values."""
    n = 60
    vox = 0.002
    idx = np.arange(n)
    z_world = idx * vox - (n - 1) * vox / 2  # grid centred on the origin
    data = np.zeros((n, n, n), np.float32)
    data[:, :, np.abs(z_world) < 1e-9 + vox / 2] = 1.0  # one slab of voxels at world z = +-vox/2 around 0
    Tg = np.eye(4)
    Tg[:3, 3] = [-(n - 1) * vox / 2] * 3
    vol = LikelihoodVolume(data, Tg, vox)
    cfg = FeatureConfig(size_m=(0.04, 0.04, 0.04), points=(20, 20, 21), image_size=20)
    f = FeatureExtractor(vol, cfg).extract(np.eye(4)[None]).numpy()[0]
    # Collapsing z: the centre slice (odd count: index 10 at z = 0) lies in the slab.
    np.testing.assert_allclose(f[6], 1.0, atol=1e-5)
    # Collapsing x: every (y, z) image shows the slab as one bright row at z = 0 and is constant along y.
    assert np.allclose(f[0].std(axis=0), 0, atol=1e-6) and f[0].max() > 0.5
    # Mean over z (eq. 8) equals the slab's integral / 21 samples, slice differences (eq. 9) are 2 * that.
    cube = FeatureExtractor(vol, cfg).sample_cuboids(np.eye(4)[None]).numpy()[0]
    np.testing.assert_allclose(f[7], cube.sum(axis=2).mean() / 21, atol=1e-5)
    np.testing.assert_allclose(f[8], np.abs(np.diff(cube, axis=2)).sum(axis=2).mean() / 21, atol=1e-5)


def test_cuboid_points_are_centred_cell_centres():
    pts = cuboid_points(FeatureConfig())
    assert pts.shape == (100, 60, 100, 3)
    np.testing.assert_allclose(pts.reshape(-1, 3).mean(axis=0), 0, atol=1e-12)
    np.testing.assert_allclose(pts[..., 0].max(), 0.05 - 0.0005)


def test_bad_input_raises_typed_errors():
    with pytest.raises(GraspInputError, match="3-D"):
        LikelihoodVolume(np.zeros((4, 4)), np.eye(4), 0.01)
    with pytest.raises(GraspInputError, match="NaN"):
        LikelihoodVolume(np.full((3, 3, 3), np.nan), np.eye(4), 0.01)
    with pytest.raises(GraspInputError, match="voxel_size"):
        LikelihoodVolume(np.zeros((3, 3, 3)), np.eye(4), 0.0)
    with pytest.raises(GraspInputError, match="points"):
        FeatureConfig(points=(1, 10, 10))
    vol = LikelihoodVolume(np.zeros((3, 3, 3)), np.eye(4), 0.01)
    bad = np.eye(4)[None].copy()
    bad[0, 0, 0] = 2.0
    with pytest.raises(GraspInputError, match="rotation"):
        FeatureExtractor(vol, SMALL).extract(bad)
    with pytest.raises(GraspInputError, match=r"\(N, 4, 4\)"):
        FeatureExtractor(vol, SMALL).extract(np.eye(3))


def test_half_turn_features_equal_features_of_the_turned_grasp():
    from glassloc_ros.grasp.features import half_turn_features

    rng = np.random.default_rng(1234)
    scene = make_scene(rng, cups=1, voxel_size_m=0.005)
    lo, hi = scene.volume.bounds_world()
    T = random_poses(rng, 4, lo, hi)
    turned = T.copy()
    turned[:, :3, :3] = T[:, :3, :3] @ Rotation.from_rotvec([np.pi, 0, 0]).as_matrix()
    ex = FeatureExtractor(scene.volume, SMALL)
    a, b = ex.extract(T).numpy(), ex.extract(turned).numpy()  # numba backend (the default on CPU)
    assert a.max() > 0.1
    np.testing.assert_allclose(half_turn_features(a), b, atol=2e-5)


needs_numba = pytest.mark.skipif(not kernels.available(), reason="numba not installed")


@pytest.mark.parametrize(("n_in", "n_out"), [(30, 50), (50, 50), (64, 50), (7, 24), (13, 100), (57, 8)])
def test_resize_weights_reproduce_torch_bilinear_interpolate(n_in, n_out):
    """Two source samples and weights per output pixel, applied along both axes, give F.interpolate's image."""
    rng = np.random.default_rng(n_in * 1000 + n_out)
    img = rng.random((3, n_in, 11)).astype(np.float32)
    src, w = kernels.resize_weights(n_in, n_out)
    cols, wc = kernels.resize_weights(11, 17)
    rows = w[0][:, None] * img[:, src[0]] + w[1][:, None] * img[:, src[1]]  # (3, n_out, 11)
    ours = wc[0] * rows[..., cols[0]] + wc[1] * rows[..., cols[1]]
    ref = F.interpolate(torch.from_numpy(img)[None], size=(n_out, 17), mode="bilinear", align_corners=False)
    np.testing.assert_allclose(ours, ref[0].numpy(), rtol=0, atol=1e-6)
    assert src.min() >= 0 and src.max() <= n_in - 1
    if n_in == n_out:  # the identity: each pixel from itself
        assert np.array_equal(src[0], np.arange(n_in)) and np.all(w[0] == 1) and np.all(w[1] == 0)


@needs_numba
def test_cuboid_features_write_into_the_given_buffer_and_refuse_a_wrong_one():
    rng = np.random.default_rng(2)
    data = rng.random((30, 30, 30)).astype(np.float32)
    vol = LikelihoodVolume(data, np.eye(4), 0.004)
    lo, hi = vol.bounds_world()
    T = random_poses(rng, 5, lo, hi)
    ex = FeatureExtractor(vol, SMALL, backend="numba")
    A, b = ex._index_affine(T)
    padded = kernels.pad_volume(data)
    out = np.full((5, 9, 24, 24), np.nan, dtype=np.float32)
    got = kernels.cuboid_features(padded, vol.shape, A, b, ex._axes_np, 24, out)
    assert got is out and np.isfinite(out).all()
    features = ex.extract(T)
    assert features.shape == (5, 9, 24, 24) and features.is_contiguous()
    np.testing.assert_array_equal(out, features.numpy())
    for bad in (np.zeros((5, 9, 24, 24)), np.zeros((4, 9, 24, 24), np.float32), np.zeros((5, 24, 24, 9), np.float32)):
        with pytest.raises(ValueError, match="C-contiguous float32"):
            kernels.cuboid_features(padded, vol.shape, A, b, ex._axes_np, 24, bad)


@needs_numba
def test_warm_up_compiles_the_specialisation_that_extraction_uses():
    """After warm_up (here in its background thread) a real extraction adds no compiled signature."""
    thread = kernels.warm_up(background=True)
    thread.join(timeout=300)
    assert not thread.is_alive()
    seconds = kernels.warm_up()
    assert isinstance(seconds, float) and seconds >= 0
    signatures = list(kernels._cuboid_features.signatures)
    assert len(signatures) >= 1
    scene = make_scene(np.random.default_rng(8), cups=1, voxel_size_m=0.005)
    lo, hi = scene.volume.bounds_world()
    FeatureExtractor(scene.volume, SMALL, chunk=3, backend="numba").extract(
        random_poses(np.random.default_rng(8), 7, lo, hi)
    )
    assert list(kernels._cuboid_features.signatures) == signatures


WARM_UP_CHILD = """
import json
from glassloc_ros.grasp import kernels
kernels.warm_up()
stats = kernels._cuboid_features.stats
print(json.dumps({"hits": sum(stats.cache_hits.values()), "misses": sum(stats.cache_misses.values())}))
"""


@needs_numba
@pytest.mark.e2e
def test_the_kernel_is_compiled_once_and_loaded_from_the_disk_cache_by_a_fresh_process(tmp_path):
    """Two fresh processes sharing a NUMBA_CACHE_DIR: the first compiles and writes the cache, the second loads
    it and compiles nothing (the first takes tens of seconds: e2e)."""
    source = str(Path(kernels.__file__).parents[2])  # the children import the glassloc_ros this test imported
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    env["PYTHONPATH"] = os.pathsep.join([source, *filter(None, [os.environ.get("PYTHONPATH")])])
    runs = []
    for _ in range(2):
        run = subprocess.run(
            [sys.executable, "-c", WARM_UP_CHILD], env=env, capture_output=True, text=True, check=True, timeout=600
        )
        runs.append(json.loads(run.stdout.strip().splitlines()[-1]))
    assert runs[0] == {"hits": 0, "misses": 1}
    assert runs[1] == {"hits": 1, "misses": 0}
    assert any(p.suffix == ".nbi" for p in tmp_path.rglob("*"))

"""The seeded (GPG-like) sampler's fast neighbourhood statistics: the flat gather from a zero-padded volume and the
matrix-product covariance give the values of the plain formulas (clipped gather, einsum covariance), and the
sampler built on them returns the same poses."""

import numpy as np
import pytest

from glassloc_ros.grasp import LikelihoodVolume, Workspace, sampling
from glassloc_ros.grasp.sampling import sample_seeded
from glassloc_ros.grasp.synthetic import make_scene


def clipped_weights(padded, r, seed_idx, offs):
    """The plain gather: neighbours clipped into the volume, those outside weighted 0."""
    data = padded[r:-r, r:-r, r:-r]
    nb = seed_idx[:, None] + offs[None]
    inside = np.all((nb >= 0) & (nb < np.array(data.shape)), axis=-1)
    nbc = np.clip(nb, 0, np.array(data.shape) - 1)
    return data[nbc[..., 0], nbc[..., 1], nbc[..., 2]] * inside


def einsum_moments(w, d):
    """The plain weighted mean and centred covariance, as one einsum."""
    wsum = np.maximum(w.sum(axis=1, keepdims=True), 1e-12)
    mean = (w[..., None] * d[None]).sum(axis=1) / wsum
    dc = d[None] - mean[:, None]
    return mean, np.einsum("nk,nki,nkj->nij", w, dc, dc) / wsum[..., None]


def ball(r):
    offs = np.stack(np.meshgrid(*[np.arange(-r, r + 1)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    return offs[np.linalg.norm(offs, axis=1) <= r]


def test_neighbour_weights_equal_the_clipped_gather_also_across_the_border():
    rng = np.random.default_rng(3)
    data = rng.random((9, 7, 11)).astype(np.float32)
    r = 3
    offs = ball(r)
    # every corner and face of the volume, and random voxels inside
    seeds = np.concatenate(
        [np.array([[i, j, k] for i in (0, 8) for j in (0, 6) for k in (0, 10)]), rng.integers(0, (9, 7, 11), (20, 3))]
    )
    padded = np.pad(data, r)
    fast = sampling._neighbour_weights(padded, r, seeds, offs)
    plain = clipped_weights(padded, r, seeds, offs)
    assert fast.shape == (len(seeds), len(offs)) and fast.dtype == np.float32
    assert (plain == 0).any() and plain.max() > 0.9  # neighbours outside (0) and inside both present
    np.testing.assert_array_equal(fast, plain)


def test_weighted_moments_equal_the_einsum_form_and_numpy_cov():
    rng = np.random.default_rng(4)
    d = ball(4).astype(np.float64) * 0.002
    w = (rng.random((30, len(d))) ** 4).astype(np.float32)
    w[0] = 0.0  # no mass: the 1e-12 floor, mean and covariance 0
    w[1, :] = 0.0
    w[1, 5] = 1.0  # one voxel: mean at it, covariance 0
    mean, cov = sampling._weighted_moments(w, d)
    ref_mean, ref_cov = einsum_moments(w, d)
    np.testing.assert_allclose(mean, ref_mean, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(cov, ref_cov, rtol=1e-12, atol=1e-18)
    assert np.all(cov[0] == 0) and np.allclose(mean[1], d[5]) and np.allclose(cov[1], 0, atol=1e-20)
    for n in range(2, 6):  # numpy's weighted covariance (population form) of the same offsets
        np.testing.assert_allclose(cov[n], np.cov(d.T, aweights=w[n].astype(np.float64), bias=True), rtol=1e-6)


@pytest.mark.parametrize("voxel", [0.005, 0.004])
def test_seeded_sampler_equals_the_plain_formulas(voxel, monkeypatch):
    """The sampler with the fast statistics against the same sampler with the plain ones: same poses to 1e-6."""
    scene = make_scene(np.random.default_rng(11), cups=2, voxel_size_m=voxel)
    # a grid turned about z and shifted, and a workspace up to the volume's edges (seeds near the border)
    Tg = np.eye(4)
    c, s = np.cos(0.4), np.sin(0.4)
    Tg[:2, :2] = [[c, -s], [s, c]]
    Tg[:3, 3] = [0.1, -0.05, 0.0]
    vol = LikelihoodVolume(scene.volume.data, Tg, voxel)
    ws = Workspace.around(vol, table_height_m=0.0)
    fast = sample_seeded(120, vol, ws, rng=np.random.default_rng(5), neighbourhood_m=0.02)
    crossed = []

    def plain_weights(padded, r, seed_idx, offs):
        w = clipped_weights(padded, r, seed_idx, offs)
        nb = seed_idx[:, None] + offs[None]
        crossed.append(np.any((nb < 0) | (nb >= np.array(vol.shape))))
        return w

    monkeypatch.setattr(sampling, "_neighbour_weights", plain_weights)
    monkeypatch.setattr(sampling, "_weighted_moments", einsum_moments)
    plain = sample_seeded(120, vol, ws, rng=np.random.default_rng(5), neighbourhood_m=0.02)
    assert len(fast) == len(plain) > 50
    assert any(crossed)  # some seed's neighbourhood left the volume
    np.testing.assert_allclose(fast, plain, rtol=0, atol=1e-6)


@pytest.mark.parametrize("turned", [False, True])
def test_seed_voxels_in_the_workspace_equal_the_test_of_every_centre(turned):
    rng = np.random.default_rng(6)
    Tg = np.eye(4)
    Tg[:3, 3] = [-0.11, 0.037, 0.002]
    if turned:
        c, s = np.cos(0.3), np.sin(0.3)
        Tg[:2, :2] = [[c, -s], [s, c]]
    vol = LikelihoodVolume(rng.random((40, 33, 21)).astype(np.float32), Tg, 0.002)
    lo, hi = vol.bounds_world()
    # a box cutting every axis, with faces on voxel centres (the <= / >= edges)
    edge = vol.index_to_world(np.array([[5.0, 7.0, 3.0], [30.0, 25.0, 15.0]]))
    ws = Workspace(tuple(np.minimum(edge[0], edge[1])), tuple(np.maximum(edge[0], edge[1])))
    flat = np.flatnonzero(vol.data.ravel() > 0.2)
    plain = ws.contains(vol.index_to_world(np.stack(np.unravel_index(flat, vol.shape), axis=-1)))
    fast = sampling._in_workspace(vol, ws, flat)
    assert 0 < plain.sum() < len(flat) and np.all(hi > lo)
    np.testing.assert_array_equal(fast, plain)
    assert sampling._in_workspace(vol, ws, flat[:0]).shape == (0,)

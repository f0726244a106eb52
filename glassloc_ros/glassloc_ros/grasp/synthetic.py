"""Synthetic DLVs with known geometry, for tests, benchmarks and CI-sized training (a simplified, named model).

A *shell volume* puts likelihood ``exp(-d^2 / 2 sigma^2)`` at distance ``d`` from the surface of thin-walled
cups (open cylinders with a base) standing on a table, plus uniform noise: it mimics a DLV, which is high on
transparent surfaces and low elsewhere, without any light-field rendering. The same analytic surfaces give
ground-truth points and outward normals for :func:`glassloc_ros.grasp.labels.label_grasps`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from glassloc_ros.grasp.volume import LikelihoodVolume


@dataclass(frozen=True)
class Cup:
    """A thin-walled open cup standing on the table: axis along world z (metres)."""

    centre_xy: tuple[float, float]
    radius_m: float
    height_m: float
    wall_m: float = 0.002

    def surface(self, base_z: float, *, spacing_m: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Outer wall, inner wall, rim, outer and inner base: (P, 3) points and (P, 3) outward unit normals."""
        cx, cy = self.centre_xy
        r_out, r_in, h, wall = self.radius_m, self.radius_m - self.wall_m, self.height_m, self.wall_m
        pts, nrm = [], []
        for radius, sign in ((r_out, 1.0), (r_in, -1.0)):
            n = max(8, int(2 * np.pi * radius * (h - wall) / spacing_m**2))
            a = rng.uniform(0, 2 * np.pi, n)
            z = rng.uniform(base_z + (wall if sign < 0 else 0.0), base_z + h, n)
            dirs = np.stack([np.cos(a), np.sin(a), np.zeros(n)], axis=1)
            pts.append(np.stack([cx + radius * dirs[:, 0], cy + radius * dirs[:, 1], z], axis=1))
            nrm.append(sign * dirs)
        discs = ((base_z, -1.0, r_out, 0.0), (base_z + wall, 1.0, r_in, 0.0), (base_z + h, 1.0, r_out, r_in))
        for z0, nz, r_hi, r_lo in discs:
            n = max(8, int(np.pi * (r_hi**2 - r_lo**2) / spacing_m**2))
            a = rng.uniform(0, 2 * np.pi, n)
            rr = np.sqrt(rng.uniform(r_lo**2, r_hi**2, n))
            pts.append(np.stack([cx + rr * np.cos(a), cy + rr * np.sin(a), np.full(n, z0)], axis=1))
            nrm.append(np.tile([0.0, 0.0, nz], (n, 1)))
        return np.concatenate(pts), np.concatenate(nrm)


@dataclass(frozen=True)
class SyntheticScene:
    """Cups on a table, the shell DLV over a box above it, and the ground-truth surface samples."""

    cups: tuple[Cup, ...]
    table_height_m: float
    volume: LikelihoodVolume
    points: np.ndarray
    normals: np.ndarray


def shell_volume(
    points: np.ndarray,
    box_min: np.ndarray,
    box_max: np.ndarray,
    voxel_size_m: float,
    *,
    sigma_m: float = 0.002,
    noise: float = 0.05,
    rng: np.random.Generator,
    frame_id: str = "world",
) -> LikelihoodVolume:
    """DLV-like volume: ``exp(-d^2 / 2 sigma^2)`` of the distance to the nearest surface sample, plus noise."""
    lo = np.asarray(box_min, dtype=np.float64)
    hi = np.asarray(box_max, dtype=np.float64)
    shape = np.maximum(2, np.floor((hi - lo) / voxel_size_m + 1e-6).astype(int))
    T = np.eye(4)
    T[:3, 3] = lo + 0.5 * voxel_size_m
    idx = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), axis=-1).reshape(-1, 3)
    centres = idx * voxel_size_m + T[:3, 3]
    d, _ = cKDTree(points).query(centres, distance_upper_bound=6 * sigma_m + voxel_size_m)
    like = np.exp(-0.5 * (np.minimum(d, 1.0) / sigma_m) ** 2)
    like = np.clip(like + noise * rng.random(like.shape), 0.0, 1.0)
    return LikelihoodVolume(like.reshape(tuple(shape)).astype(np.float32), T, voxel_size_m, frame_id)


def make_scene(
    rng: np.random.Generator,
    *,
    cups: int = 1,
    voxel_size_m: float = 0.004,
    table_height_m: float = 0.0,
    half_extent_m: float = 0.12,
    height_m: float = 0.16,
    sigma_m: float | None = None,
    noise: float = 0.05,
    spacing_m: float = 0.003,
) -> SyntheticScene:
    """Random non-overlapping cups (radius 2-3.5 cm, height 6-14 cm) in a square box over the table."""
    placed: list[Cup] = []
    for _ in range(200):
        if len(placed) == cups:
            break
        r = rng.uniform(0.02, 0.035)
        c = rng.uniform(-half_extent_m + r + 0.02, half_extent_m - r - 0.02, size=2)
        if all(np.hypot(*(c - np.array(p.centre_xy))) > r + p.radius_m + 0.01 for p in placed):
            placed.append(Cup((float(c[0]), float(c[1])), float(r), float(rng.uniform(0.06, 0.14))))
    surf = [cup.surface(table_height_m, spacing_m=spacing_m, rng=rng) for cup in placed]
    pts = np.concatenate([s[0] for s in surf])
    nrm = np.concatenate([s[1] for s in surf])
    vol = shell_volume(
        pts,
        (-half_extent_m, -half_extent_m, table_height_m),
        (half_extent_m, half_extent_m, table_height_m + height_m),
        voxel_size_m,
        sigma_m=sigma_m if sigma_m is not None else max(0.002, voxel_size_m * 0.75),
        noise=noise,
        rng=rng,
    )
    return SyntheticScene(tuple(placed), table_height_m, vol, pts, nrm)


def side_grasp_score(
    T_world_grasp: np.ndarray,
    centre: np.ndarray,
    *,
    axis: np.ndarray = (0.0, 0.0, 1.0),
    sigma_t_m: float = 0.01,
    sigma_r: float = 0.25,
) -> np.ndarray:
    """An analytic grasp score of a cylinder: 1 for a grasp centred at ``centre`` approaching and closing
    perpendicular to the cylinder ``axis``, falling off as a Gaussian in distance and in the axis components.

    (N, 4, 4) -> (N,) in [0, 1]. The exact maximiser set is known, which makes it a test of the search alone.
    """
    T = np.asarray(T_world_grasp, dtype=np.float64)
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    d2 = np.sum((T[:, :3, 3] - np.asarray(centre)) ** 2, axis=1)
    ax = T[:, :3, 0] @ a
    az = T[:, :3, 2] @ a
    return np.exp(-0.5 * d2 / sigma_t_m**2) * np.exp(-0.5 * (ax**2 + az**2) / sigma_r**2)


def make_training_set(
    rng: np.random.Generator,
    *,
    scenes: int,
    per_scene: int,
    feature_config,
    voxel_size_m: float = 0.004,
    device: str = "cpu",
    progress=None,
) -> tuple[np.ndarray, np.ndarray]:
    """Labelled features from synthetic cup scenes: GPG-like and uniform candidates, geometric labels.

    Positives are kept with all negatives up to 1.5x their number (the paper's ~10k : 15k ratio) when
    there are enough. Returns (N, 9, S, S) float32 features and (N,) {0, 1} labels.
    """
    from glassloc_ros.grasp.features import FeatureExtractor
    from glassloc_ros.grasp.labels import GraspLabel, LabelConfig, label_grasps
    from glassloc_ros.grasp.sampling import Workspace, sample_seeded, sample_uniform

    feats, labs = [], []
    for k in range(scenes):
        scene = make_scene(rng, cups=int(rng.integers(1, 3)), voxel_size_m=voxel_size_m)
        ws = Workspace.around(scene.volume, table_height_m=scene.table_height_m)
        T = np.concatenate(
            [
                sample_seeded(per_scene * 3 // 4, scene.volume, ws, rng=rng),
                sample_uniform(per_scene - per_scene * 3 // 4, ws, rng=rng),
            ]
        )
        lab, _ = label_grasps(T, scene.points, scene.normals, config=LabelConfig(table_height_m=scene.table_height_m))
        y = (lab == GraspLabel.SUCCESS).astype(np.int64)
        pos = np.flatnonzero(y == 1)
        neg = np.flatnonzero(y == 0)
        n_neg = min(len(neg), max(int(1.5 * len(pos)), per_scene // 4))
        sel = np.concatenate([pos, rng.choice(neg, size=n_neg, replace=False)]) if len(neg) else pos
        feats.append(FeatureExtractor(scene.volume, feature_config, device=device).extract(T[sel]).cpu().numpy())
        labs.append(y[sel])
        if progress is not None:
            progress(f"scene {k + 1}/{scenes}: {len(pos)} positive, {n_neg} negative samples")
    return np.concatenate(feats), np.concatenate(labs)

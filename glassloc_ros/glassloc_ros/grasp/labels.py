"""Geometric grasp-success labels from ground-truth surfaces (training data, GlassLoc IV-D).

A simplified, named model of a parallel-jaw grasp (no dynamics): with the fingers open at ``width``, a grasp
succeeds when (1) no surface point lies inside the palm or finger boxes and no box goes below the table,
(2) some surface lies in the region the pads sweep while closing, (3) the first points each pad meets (the
extreme points along +z and -z in that region) have outward surface normals inside the friction cone around the
pad's closing direction (antipodal), and (4) the closed width is at least ``min_width_m``. Surfaces are given as
sampled points with outward normals (e.g. :func:`sample_mesh_surface` of watertight meshes).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from scipy.spatial import cKDTree

from glassloc_ros.grasp.errors import GraspInputError
from glassloc_ros.grasp.gripper import GripperGeometry, check_poses, table_collision


class GraspLabel(IntEnum):
    """Outcome of the geometric grasp check; only SUCCESS is a positive training label."""

    SUCCESS = 0
    COLLISION = 1
    TABLE_COLLISION = 2
    NO_OBJECT = 3
    NOT_ANTIPODAL = 4
    TOO_NARROW = 5


@dataclass(frozen=True)
class LabelConfig:
    """Parameters of the check: friction coefficient, minimum closed width, contact-averaging band (metres)."""

    friction: float = 0.5
    min_width_m: float = 0.004
    contact_band_m: float = 0.002
    table_height_m: float | None = None
    table_margin_m: float = 0.002


def sample_mesh_surface(
    vertices: np.ndarray, faces: np.ndarray, *, spacing_m: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Area-uniform random points on a triangle mesh, about one per ``spacing_m**2``, with face normals.

    Returns (P, 3) points and (P, 3) unit normals (outward for a consistently wound, positive-volume mesh).
    """
    V = np.asarray(vertices, dtype=np.float64)
    Fc = np.asarray(faces, dtype=np.int64)
    if V.ndim != 2 or V.shape[1] != 3 or Fc.ndim != 2 or Fc.shape[1] != 3 or len(Fc) == 0:
        raise GraspInputError(f"mesh must be (V, 3) vertices and (F, 3) faces, got {V.shape} and {Fc.shape}")
    a, b, c = V[Fc[:, 0]], V[Fc[:, 1]], V[Fc[:, 2]]
    cross = np.cross(b - a, c - a)
    area2 = np.linalg.norm(cross, axis=1)
    count = max(1, round(float(area2.sum()) / 2 / spacing_m**2))
    face = rng.choice(len(Fc), size=count, p=area2 / area2.sum())
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    pts = a[face] + u[:, None] * (b - a)[face] + v[:, None] * (c - a)[face]
    normals = cross[face] / np.maximum(area2[face, None], 1e-18)
    return pts, normals


def label_grasps(
    T_world_grasp: np.ndarray,
    points: np.ndarray,
    normals: np.ndarray,
    *,
    gripper: GripperGeometry | None = None,
    config: LabelConfig | None = None,
    width_m: float | None = None,
    chunk: int = 64,
) -> tuple[np.ndarray, np.ndarray]:
    """Label grasps against surface points.

    Parameters
    ----------
    T_world_grasp : (N, 4, 4) grasp poses (world frame).
    points, normals : (P, 3) surface samples and outward unit normals (world frame).
    width_m : finger opening before closing (default: the gripper's maximum).

    Returns
    -------
    labels : (N,) int GraspLabel codes.
    closed_width_m : (N,) distance between the two contacts along z (NaN where nothing is grasped).
    """
    gripper = gripper or GripperGeometry()
    config = config or LabelConfig()
    T = check_poses(T_world_grasp)
    P = np.asarray(points, dtype=np.float64)
    Nrm = np.asarray(normals, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or Nrm.shape != P.shape or len(P) == 0:
        raise GraspInputError(
            f"points and normals must be matching non-empty (P, 3) arrays, got {P.shape}, {Nrm.shape}"
        )
    w = gripper.max_opening_m if width_m is None else float(width_m)
    boxes = gripper.boxes(w)
    region = gripper.closing_region(w)
    cos_cone = np.cos(np.arctan(config.friction))
    labels = np.full(len(T), int(GraspLabel.SUCCESS), dtype=np.int64)
    widths = np.full(len(T), np.nan)
    # Exact pruning: a surface point farther from the grasp origin than the farthest box corner cannot be in any
    # box or in the closing region. Grasps are processed in spatially sorted chunks, each against the points
    # within that radius of any of its origins (a k-d tree query), instead of against every point.
    reach = float(np.linalg.norm(np.abs(np.concatenate([boxes.reshape(-1, 3), region])).max(axis=0))) + 1e-9
    tree = cKDTree(P)
    cell = np.floor(T[:, :3, 3] / reach).astype(np.int64)
    order = np.lexsort((cell[:, 2], cell[:, 1], cell[:, 0]))
    for s in range(0, len(T), chunk):
        ids = order[s : s + chunk]
        Tc = T[ids]
        near = np.unique(np.concatenate([*tree.query_ball_point(Tc[:, :3, 3], reach), np.zeros(0, np.int64)]))
        near = near.astype(np.int64)
        if len(near) == 0:
            near = np.zeros(1, np.int64)  # keep shapes non-empty; a far point changes nothing
        Pc, Nc = P[near], Nrm[near]
        R, t = Tc[:, :3, :3], Tc[:, :3, 3]
        local = np.einsum("nji,npj->npi", R, Pc[None] - t[:, None])  # (n, P, 3) = R^T (p - t)
        nloc_z = np.einsum("nj,pj->np", R[:, :, 2], Nc)  # normal . z_grasp
        hit = np.zeros(local.shape[:2], dtype=bool)
        for lo, hi in boxes:
            hit |= np.all((local > lo) & (local < hi), axis=-1)
        collide = hit.any(axis=1)
        inside = np.all((local > region[0]) & (local < region[1]), axis=-1)
        any_inside = inside.any(axis=1)
        z = local[..., 2]
        zmax = np.where(inside, z, -np.inf).max(axis=1)
        zmin = np.where(inside, z, np.inf).min(axis=1)
        band = config.contact_band_m
        top = inside & (z > zmax[:, None] - band)
        bot = inside & (z < zmin[:, None] + band)
        n_top = (nloc_z * top).sum(axis=1) / np.maximum(top.sum(axis=1), 1)
        n_bot = (nloc_z * bot).sum(axis=1) / np.maximum(bot.sum(axis=1), 1)
        antipodal = (n_top >= cos_cone) & (-n_bot >= cos_cone)
        closed = np.where(any_inside, zmax - zmin, np.nan)
        lab = np.full(len(Tc), int(GraspLabel.SUCCESS))
        lab[np.nan_to_num(closed, nan=0.0) < config.min_width_m] = GraspLabel.TOO_NARROW
        lab[~antipodal & any_inside & (lab == GraspLabel.SUCCESS)] = GraspLabel.NOT_ANTIPODAL
        lab[~any_inside] = GraspLabel.NO_OBJECT
        if config.table_height_m is not None:
            on_table = table_collision(
                Tc, gripper, table_height_m=config.table_height_m, margin_m=config.table_margin_m, width_m=w
            )
            lab[on_table] = GraspLabel.TABLE_COLLISION
        lab[collide] = GraspLabel.COLLISION
        labels[ids] = lab
        widths[ids] = closed
    return labels, widths

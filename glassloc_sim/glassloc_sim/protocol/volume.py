"""The volume source of the protocol's ``gt-volume`` oracle: the glass cue as it would be if it were perfect.

The "no depth fits" cue (``fusion: nofit``) is high where every capture viewpoint's ray through a voxel crosses
glass: a soft visual hull of the glassware from those viewpoints. :func:`ground_truth_volume` makes that hull
exactly from the ground truth, on the DLV builder's grid: per viewpoint, the silhouettes of the objects still on
the table (their true meshes projected through the centre view of the capture camera), and a voxel is at glass
level (:data:`GLASS_VALUE`) where it projects inside a silhouette in every viewpoint that sees it,
:data:`FREE_VALUE` where it does not, and 0 (unseen) where fewer than ``min_views`` viewpoints see it, as the
builder's ``cue_min_views`` leaves it. So it shows the glass as well as these viewpoints allow, no better (the
rays of two objects still cross in a ghost). The volume goes through the same grasp detector and executor as the
system's: ``gt-volume`` measures the ceiling that the volume sets. An oracle: reported as a ceiling, never as
the system.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from glassloc_ros.dlv.grid import WorkspaceGrid
from glassloc_ros.lightfield import LightFieldCamera
from glassloc_sim.protocol.table import ObjectState

#: Cue values: inside the glass's hull from every viewpoint, seen but not inside it.
GLASS_VALUE, FREE_VALUE = 0.95, 0.3
#: Silhouettes are drawn at this many times the camera's resolution (sub-pixel voxel tests).
SILHOUETTE_SCALE = 4


def _pixels(camera: LightFieldCamera, T_world_cam: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((N, 2) centre-view pixel coordinates at :data:`SILHOUETTE_SCALE`, (N,) in front of the camera) of (N, 3)
    world points; the coordinates of points behind it are NaN."""
    T_cam_world = np.linalg.inv(np.asarray(T_world_cam, dtype=np.float64))
    pc = np.asarray(points, dtype=np.float64) @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    front = pc[:, 2] > 1e-3
    uv = np.full((len(pc), 2), np.nan)
    uv[front] = (camera.project(pc[front]) + 0.5) * SILHOUETTE_SCALE
    return uv, front


def silhouette(camera: LightFieldCamera, T_world_cam: np.ndarray, meshes: Sequence[tuple]) -> np.ndarray:
    """(H * s, W * s) bool mask of the meshes ``(..., vertices (V, 3) world, faces (F, 3))`` in the camera's
    centre view at :data:`SILHOUETTE_SCALE` ``s``; triangles with a vertex behind the camera are left out."""
    import cv2

    s = SILHOUETTE_SCALE
    mask = np.zeros((camera.height * s, camera.width * s), dtype=np.uint8)
    for mesh in meshes:
        uv, front = _pixels(camera, T_world_cam, mesh[-2])
        f = np.asarray(mesh[-1])
        tri = f[np.all(front[f], axis=1)]
        cv2.fillPoly(mask, list(np.round(uv[tri] - 0.5).astype(np.int32)), 1)  # (T, 3, 2) pixel corners
    return mask > 0


def ground_truth_volume(
    grid: WorkspaceGrid,
    poses: Mapping[str, np.ndarray],
    state: Mapping[str, ObjectState],
    camera: LightFieldCamera,
    viewpoints: Sequence[np.ndarray],
    *,
    min_views: int = 2,
) -> np.ndarray:
    """(X, Y, Z) float32 ideal cue on ``grid`` for the objects still on the table (``poses``: the simulator's
    world poses by key), seen from ``viewpoints`` (T_world_cam each) through ``camera``'s centre view."""
    from glassloc_sim.bridge.pick import object_name
    from glassloc_sim.render.ground_truth import glass_world_mesh

    meshes = [glass_world_mesh(i, object_name(k), poses[k]) for i, k in enumerate(sorted(poses))
              if k in state and state[k].on_table]  # fmt: skip
    ii = np.stack(np.meshgrid(*(np.arange(n) for n in grid.shape), indexing="ij"), -1).reshape(-1, 3)
    centres = grid.index_to_world(ii)
    seen = np.zeros(len(centres), dtype=np.int32)
    inside = np.ones(len(centres), dtype=bool)
    s = SILHOUETTE_SCALE
    for T_world_cam in viewpoints:
        uv, front = _pixels(camera, T_world_cam, centres)
        u, v = np.floor(uv[:, 0]), np.floor(uv[:, 1])
        ok = front & (u >= 0) & (u < camera.width * s) & (v >= 0) & (v < camera.height * s)
        seen += ok
        hit = np.zeros(len(centres), dtype=bool)
        if meshes:
            hit[ok] = silhouette(camera, T_world_cam, meshes)[v[ok].astype(np.int64), u[ok].astype(np.int64)]
        inside &= hit | ~ok  # a viewpoint that does not see the voxel does not contradict it
    vol = np.where(inside, GLASS_VALUE, FREE_VALUE).astype(np.float32)
    vol[seen < min_views] = 0.0
    return vol.reshape(grid.shape)

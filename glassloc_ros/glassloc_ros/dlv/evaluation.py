"""Accuracy measures of a DLV against ground truth (ROS-free; used by the benchmark and the tests).

* :func:`roc_auc` - Mann-Whitney ROC AUC of scores of positives against negatives (ties count half).
* :func:`voxel_labels` - the benchmark's voxel classes: *positive* = within ``pos_m`` (1 cm) of a glass surface;
  *negative* = free space at least ``neg_m`` (2 cm) from ANY surface (glass, the table top, opaque boxes such as the
  tray), outside every object's convex hull (a cup's cavity is not free space one can label from outside), above
  the table; voxels that no viewpoint sees are neither.
* :func:`ray_argmax_depth` - the DLV's depth estimate along each centre ray (argmax of samples along the ray).
* :func:`landing_classes` / :class:`ArgmaxLanding` - where those argmax points lie in 3D, per pixel / as
  fractions: near a glass surface (any interface, not only the first one the ray meets), near an opaque surface
  (table, tray), both, or in free space.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial import ConvexHull, cKDTree
from scipy.stats import rankdata

from glassloc_ros.dlv.fusion import sample_along_rays
from glassloc_ros.dlv.grid import WorkspaceGrid
from glassloc_ros.lightfield import LightFieldCamera


def roc_auc(pos: np.ndarray, neg: np.ndarray) -> float:
    """Mann-Whitney ROC AUC of ``pos`` scores against ``neg`` scores (ties count half); NaN if a class is empty."""
    pos, neg = np.ravel(pos), np.ravel(neg)
    if len(pos) == 0 or len(neg) == 0:
        return float("nan")
    r = rankdata(np.concatenate([pos, neg]))
    return float((r[: len(pos)].sum() - len(pos) * (len(pos) + 1) / 2) / (len(pos) * len(neg)))


def surface_points(meshes: Sequence[tuple], spacing_m: float = 0.001, seed: int = 1234) -> np.ndarray:
    """Points sampled uniformly on triangle meshes, about ``spacing_m`` apart.

    ``meshes``: items ``(..., vertices (V, 3), faces (F, 3))`` (as ``GroundTruth.world_meshes()`` gives).
    Returns (P, 3) float64 world points.
    """
    pts = surface_points_per_mesh(meshes, spacing_m, seed)
    return np.concatenate(pts) if pts else np.zeros((0, 3))


def surface_points_per_mesh(meshes: Sequence[tuple], spacing_m: float = 0.001, seed: int = 1234) -> list[np.ndarray]:
    """:func:`surface_points`, one (P_i, 3) array per mesh (the same points)."""
    rng = np.random.default_rng(seed)
    pts = []
    for mesh in meshes:
        v, f = np.asarray(mesh[-2], dtype=np.float64), np.asarray(mesh[-1])
        tri = v[f]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        n = np.maximum(1, np.ceil(area / spacing_m**2 * 2).astype(int))
        idx = np.repeat(np.arange(len(f)), n)
        a, b = rng.random((2, len(idx)))
        flip = a + b > 1
        a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
        t = tri[idx]
        pts.append(t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0]))
    return pts


@dataclass
class VoxelLabels:
    """Boolean (nx, ny, nz) classes of :func:`voxel_labels` and the distances they came from."""

    positive: np.ndarray
    negative: np.ndarray
    distance_glass_m: np.ndarray  # capped at 5 cm
    inside_hull: np.ndarray


def _box_distance(p: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Euclidean distance of (M, 3) points to an axis-aligned solid box (0 inside)."""
    d = np.maximum(np.maximum(lo - p, p - hi), 0.0)
    return np.linalg.norm(d, axis=-1)


_DISTANCE_CAP_M = 0.05  # distance_glass_m is capped here


def _glass_distance(centres: np.ndarray, mask: np.ndarray, glass_meshes: Sequence[tuple], reach: float) -> np.ndarray:
    """Distance (metres, capped at 5 cm; exact up to ``reach``, "at least ``reach``" beyond) of each of the
    (M, 3) ``centres`` where ``mask`` holds to the glass surfaces; the cap elsewhere."""
    d_glass = np.full(len(centres), _DISTANCE_CAP_M)
    pts = surface_points(glass_meshes)
    if len(pts):
        # Only voxels near an object's bounding box can be within ``reach`` of its surface (keeps queries few).
        near = np.zeros(len(centres), dtype=bool)
        for mesh in glass_meshes:
            v = np.asarray(mesh[-2], dtype=np.float64)
            near |= np.all((centres >= v.min(axis=0) - reach) & (centres <= v.max(axis=0) + reach), axis=1)
        q = np.flatnonzero(mask & near)
        d = cKDTree(pts).query(centres[q], distance_upper_bound=reach, workers=-1)[0]
        d_glass[q] = np.minimum(d, _DISTANCE_CAP_M)
    return d_glass


def voxel_labels(
    grid: WorkspaceGrid,
    seen: np.ndarray,
    glass_meshes: Sequence[tuple],
    *,
    table_z: float = 0.0,
    opaque_boxes: Sequence[tuple[np.ndarray, np.ndarray]] = (),
    pos_m: float = 0.01,
    neg_m: float = 0.02,
) -> VoxelLabels:
    """Positive/negative voxels for the glass ROC (see the module docstring).

    Parameters
    ----------
    grid : WorkspaceGrid
        Axis-aligned world grid (frame z up, table top at ``table_z``).
    seen : (nx, ny, nz) integer
        Viewpoints seeing each voxel (``DLVResult.seen``); 0 = excluded.
    glass_meshes : sequence of (..., vertices (V, 3), faces (F, 3))
        Glass objects in the world frame.
    opaque_boxes : sequence of (min (3,), max (3,))
        Other opaque solids (the tray) as world axis-aligned boxes.
    """
    centres = grid.voxel_centres().reshape(-1, 3)
    seen_f = np.asarray(seen).reshape(-1) > 0
    d_glass = _glass_distance(centres, seen_f, glass_meshes, max(pos_m, neg_m) + 1e-3)
    d_other = centres[:, 2] - table_z  # signed: negative below the table
    for lo, hi in opaque_boxes:
        d_other = np.minimum(d_other, _box_distance(centres, np.asarray(lo, float), np.asarray(hi, float)))
    inside = np.zeros(len(centres), dtype=bool)
    for mesh in glass_meshes:
        v = np.asarray(mesh[-2], dtype=np.float64)
        lo, hi = v.min(axis=0), v.max(axis=0)
        box = np.flatnonzero(np.all((centres >= lo) & (centres <= hi), axis=1))
        if len(box):
            eq = ConvexHull(v).equations  # (F, 4): n . p + c <= 0 inside
            for i0 in range(0, len(box), 65536):
                sel = box[i0 : i0 + 65536]
                inside[sel] |= np.all(centres[sel] @ eq[:, :3].T + eq[:, 3] <= 1e-9, axis=1)
    positive = seen_f & (d_glass <= pos_m)
    negative = seen_f & (d_glass >= neg_m) & (d_other >= neg_m) & ~inside
    shape = grid.shape
    return VoxelLabels(
        positive.reshape(shape),
        negative.reshape(shape),
        d_glass.reshape(shape).astype(np.float32),
        inside.reshape(shape),
    )


def ray_argmax_depth(
    volume: np.ndarray,
    grid: WorkspaceGrid,
    camera: LightFieldCamera,
    T_world_cam: np.ndarray,
    z_lo: float,
    z_hi: float,
    step_m: float = 0.001,
) -> np.ndarray:
    """(H, W) depth (metres, centre optical axis) of the DLV maximum along each centre ray; NaN if it misses."""
    depths = np.arange(z_lo, z_hi, step_m)
    s = sample_along_rays(volume, grid, camera, T_world_cam, depths)
    miss = np.all(np.isnan(s), axis=0)
    est = depths[np.nanargmax(np.where(np.isnan(s), -1.0, s), axis=0)]
    est[miss] = np.nan
    return est.reshape(camera.height, camera.width)


def depth_errors(est: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> dict[str, float]:
    """RMSE, MAE (metres) and delta_1.05 (fraction with max(est/gt, gt/est) < 1.05) on ``mask`` & finite."""
    ok = mask & np.isfinite(est) & np.isfinite(gt) & (gt > 0)
    if not ok.any():
        return {"rmse_m": float("nan"), "mae_m": float("nan"), "delta_1_05": float("nan"), "pixels": 0}
    e, g = est[ok], gt[ok]
    ratio = np.maximum(e / g, g / e)
    return {
        "rmse_m": float(np.sqrt(np.mean((e - g) ** 2))),
        "mae_m": float(np.mean(np.abs(e - g))),
        "delta_1_05": float(np.mean(ratio < 1.05)),
        "pixels": int(ok.sum()),
    }


@dataclass
class ArgmaxLanding:
    """Fractions of the masked rays whose argmax point lies near glass / near opaque / near both / elsewhere.

    ``nearer_opaque`` is the 3D reading of "the maximum fell on the background": the argmax point is closer to an
    opaque surface than to any glass surface. Unlike a comparison with the ray's *first* glass surface, it does
    not count a maximum on a cup's far wall (glass, the ray's second or third interface) as background.
    """

    glass: float
    opaque: float
    both: float
    elsewhere: float
    nearer_opaque: float
    rays: int

    @classmethod
    def from_classes(cls, classes: np.ndarray, nearer: np.ndarray) -> ArgmaxLanding:
        """Fractions over the rays :func:`landing_classes` classified (``ArgmaxLanding.from_classes(*landing_classes(
        ...))``); NaN fractions and ``rays`` 0 when there are none."""
        on = classes != LANDING_OFF_MASK
        n = int(on.sum())
        if n == 0:
            nan = float("nan")
            return cls(nan, nan, nan, nan, nan, 0)
        c = classes[on]
        return cls(
            glass=float(np.mean(c == LANDING_GLASS)),
            opaque=float(np.mean(c == LANDING_OPAQUE)),
            both=float(np.mean(c == LANDING_BOTH)),
            elsewhere=float(np.mean(c == LANDING_ELSEWHERE)),
            nearer_opaque=float(np.mean(nearer[on])),
            rays=n,
        )

    def as_dict(self) -> dict[str, float]:
        return {
            "argmax_near_glass": self.glass,
            "argmax_near_opaque": self.opaque,
            "argmax_near_both": self.both,
            "argmax_elsewhere": self.elsewhere,
            "argmax_nearer_opaque_than_glass": self.nearer_opaque,
            "rays": self.rays,
        }


# Classes of :func:`landing_classes` (int8 per centre pixel).
LANDING_OFF_MASK, LANDING_ELSEWHERE, LANDING_GLASS, LANDING_OPAQUE, LANDING_BOTH = -1, 0, 1, 2, 3


def landing_classes(
    est_depth: np.ndarray,
    camera: LightFieldCamera,
    T_world_cam: np.ndarray,
    mask: np.ndarray,
    glass_meshes: Sequence[tuple],
    *,
    table_z: float = 0.0,
    opaque_boxes: Sequence[tuple[np.ndarray, np.ndarray]] = (),
    near_m: float = 0.01,
) -> tuple[np.ndarray, np.ndarray]:
    """Per centre pixel, where its argmax point lies: (H, W) int8 ``LANDING_*`` class and (H, W) bool "nearer an
    opaque surface than any glass surface" (False off the mask and for NaN estimates, class ``LANDING_OFF_MASK``).

    "Near" = within ``near_m`` (1 cm, the positive voxels' distance) of the glass meshes' surfaces or of the
    opaque surfaces (the table plane z = ``table_z``, the ``opaque_boxes``).
    """
    ok = np.asarray(mask, bool) & np.isfinite(est_depth)
    classes = np.full(ok.shape, LANDING_OFF_MASK, dtype=np.int8)
    nearer = np.zeros(ok.shape, dtype=bool)
    rows, cols = np.nonzero(ok)
    if len(rows) == 0:
        return classes, nearer
    dirs = np.stack([(cols - camera.cx) / camera.fx, (rows - camera.cy) / camera.fy, np.ones(len(rows))], -1)
    T = np.asarray(T_world_cam, dtype=np.float64)
    p = (est_depth[rows, cols][:, None] * dirs) @ T[:3, :3].T + T[:3, 3]
    pts = surface_points(glass_meshes)
    d_glass = cKDTree(pts).query(p)[0] if len(pts) else np.full(len(p), np.inf)
    d_opaque = np.abs(p[:, 2] - table_z)
    for lo, hi in opaque_boxes:
        d_opaque = np.minimum(d_opaque, _box_distance(p, np.asarray(lo, float), np.asarray(hi, float)))
    g, o = d_glass <= near_m, d_opaque <= near_m
    classes[rows, cols] = np.select([g & o, g, o], [LANDING_BOTH, LANDING_GLASS, LANDING_OPAQUE], LANDING_ELSEWHERE)
    nearer[rows, cols] = d_opaque < d_glass
    return classes, nearer


def glass_auc_classes(
    grid: WorkspaceGrid,
    glass_meshes: Sequence[tuple],
    *,
    table_z: float = 0.0,
    pos_m: float = 0.01,
    neg_m: float = 0.02,
) -> tuple[np.ndarray, np.ndarray]:
    """The classes of the *deployed* glass AUC: positives within ``pos_m`` (1 cm) of a glass surface, negatives at
    least ``neg_m`` (2 cm) from every glass surface, both above the table (z > ``table_z``; the grid's frame is
    z up). Unlike :func:`voxel_labels` every voxel counts, seen or not, and negatives may lie near the table, the
    tray or inside a cup: every voxel the grasp detector could put a grasp in. Boolean (nx, ny, nz) each."""
    d = np.full(grid.shape, np.inf)
    vs = grid.voxel_size_m
    slack = 0.5 * np.sqrt(3.0) * vs  # a surface point lies within half a voxel diagonal of its voxel's centre
    reach = max(pos_m, neg_m) + slack + vs
    for pts in surface_points_per_mesh(glass_meshes):
        if not len(pts):
            continue
        # On the grid's lattice around the mesh (beyond the grid where the mesh is): the distance to the nearest
        # voxel holding a surface point (a Euclidean distance transform), within ``slack`` of the distance to the
        # points; the voxels within ``slack`` of a class boundary get the exact distance (a k-d tree query).
        idx = grid.world_to_index(pts)
        lo = np.floor(idx.min(axis=0) - reach / vs).astype(int)
        hi = np.ceil(idx.max(axis=0) + reach / vs).astype(int) + 1
        g_lo, g_hi = np.maximum(lo, 0), np.minimum(hi, grid.shape)
        if np.any(g_hi <= g_lo):
            continue
        occupied = np.zeros(hi - lo, dtype=bool)
        cell = np.rint(idx).astype(int) - lo
        occupied[cell[:, 0], cell[:, 1], cell[:, 2]] = True
        dist = ndimage.distance_transform_edt(~occupied)[
            tuple(slice(a - o, c - o) for a, o, c in zip(g_lo, lo, g_hi, strict=True))
        ]
        dist *= vs
        unsure = (np.abs(dist - pos_m) <= slack) | (np.abs(dist - neg_m) <= slack)
        if np.any(unsure):
            centres = grid.index_to_world(np.argwhere(unsure) + g_lo)
            dist[unsure] = cKDTree(pts).query(centres, distance_upper_bound=neg_m + slack)[0]
        box = tuple(slice(a, c) for a, c in zip(g_lo, g_hi, strict=True))
        d[box] = np.minimum(d[box], dist)
    i, j, k = np.ogrid[: grid.shape[0], : grid.shape[1], : grid.shape[2]]
    R, t = grid.T_world_grid[:3, :3], grid.T_world_grid[:3, 3]
    above = vs * (R[2, 0] * i + R[2, 1] * j + R[2, 2] * k) + t[2] > table_z  # voxel centres above the table
    return (d <= pos_m) & above, (d >= neg_m) & above


def glass_voxel_auc(volume: np.ndarray, grid: WorkspaceGrid, glass_meshes: Sequence[tuple], **kw) -> float:
    """ROC AUC of ``volume``'s values on glass voxels against free-space voxels (:func:`glass_auc_classes`);
    NaN when the box holds no glass voxel."""
    pos, neg = glass_auc_classes(grid, glass_meshes, **kw)
    v = np.asarray(volume)
    return roc_auc(v[pos], v[neg])

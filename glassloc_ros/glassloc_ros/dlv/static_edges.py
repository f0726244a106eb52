"""Where the outlines of the fixed scene fall in a view: pixels the glass cue leaves to the other viewpoints.

The "no depth fits" cue (:mod:`glassloc_ros.dlv.cue`) is high wherever a pixel's sub-aperture rays see different
surfaces: on glass, and also on every occlusion edge of the opaque scene. The table and the tray do not move, so
their edges are known: the tray's rim and walls, seen from two viewpoints, put two high lines in the images whose
rays cross in front of the tray, and the averaged cue there reads as a glass column that is not on the table.

:func:`static_edge_mask` casts each centre-view pixel's ray against the fixed scene's boxes
(:meth:`glassloc_ros.world.World.static_boxes`: the table top, the tray's floor and walls), labels the face it
enters first, and marks the pixels within ``radius_px`` of a change of label: the outline of every box face as
the view sees it, occlusion edges and creases alike. :func:`glassloc_ros.dlv.cue.cue_volume` treats those pixels as
unseen by that view. An option of the build (``DLVConfig.cue_static_edge_px``), not in GlassLoc.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import ndimage

from glassloc_ros.lightfield import LightFieldCamera


def face_labels(
    camera: LightFieldCamera, T_world_cam: np.ndarray, boxes: Sequence[tuple[np.ndarray, np.ndarray]]
) -> np.ndarray:
    """(H, W) int32: ``6 k + 2 axis + side`` of the face of box ``k`` that each centre-view pixel's ray enters
    first, -1 where it meets none. ``boxes``: (size (3,), T_world_box (4, 4) at the box's centre), metres."""
    origin_cam, d_cam = camera.pixel_rays()
    R, t = np.asarray(T_world_cam, dtype=np.float64)[:3, :3], np.asarray(T_world_cam, dtype=np.float64)[:3, 3]
    o_w = R @ origin_cam + t
    d_w = d_cam @ R.T
    best = np.full(d_w.shape[:2], np.inf)
    label = np.full(d_w.shape[:2], -1, dtype=np.int32)
    for k, (size, T_world_box) in enumerate(boxes):
        T = np.asarray(T_world_box, dtype=np.float64)
        o = T[:3, :3].T @ (o_w - T[:3, 3])  # the ray in the box frame
        d = d_w @ T[:3, :3]
        half = np.asarray(size, dtype=np.float64) / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (-half - o) / d, (half - o) / d
        near = np.where(np.isnan(t1), -np.inf, np.minimum(t1, t2))  # a ray parallel to a slab: inside or never
        far = np.where(np.isnan(t1), np.inf, np.maximum(t1, t2))
        parallel_out = (d == 0) & (np.abs(o) > half)
        t_in, t_out = near.max(axis=-1), far.min(axis=-1)
        axis = near.argmax(axis=-1)
        hit = (t_in <= t_out) & (t_in > 0) & ~parallel_out.any(axis=-1) & (t_in < best)
        side = (np.take_along_axis(d, axis[..., None], axis=-1)[..., 0] < 0).astype(np.int32)
        best = np.where(hit, t_in, best)
        label = np.where(hit, 6 * k + 2 * axis + side, label)
    return label


def static_edge_mask(
    camera: LightFieldCamera,
    T_world_cam: np.ndarray,
    boxes: Sequence[tuple[np.ndarray, np.ndarray]],
    radius_px: int,
) -> np.ndarray:
    """(H, W) bool: pixels within ``radius_px`` (a square window) of an outline of :func:`face_labels`."""
    labels = face_labels(camera, T_world_cam, boxes)
    if radius_px <= 0 or not len(boxes):
        return np.zeros(labels.shape, dtype=bool)
    size = 2 * int(radius_px) + 1
    return ndimage.maximum_filter(labels, size, mode="nearest") != ndimage.minimum_filter(labels, size, mode="nearest")
